//! The alert sender against real HTTP receivers on 127.0.0.1, with the
//! scheduling clock in the test's hand: every retry time is asserted, and
//! time moves only when the test moves it.

use axum::extract::State;
use axum::http::{HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use chrono::{DateTime, TimeZone, Utc};
use nuni::alert::sender::{Counters, Sender};
use nuni::alert::sign::WebhookKey;
use nuni::alert::target::{Policy, Target};
use nuni::alert::{self, Delivery, DeliveryState, Outbox};
use nuni::clock::{Clock, ManualClock};
use nuni::config::WebhookKind;
use nuni::controller::{Alert, EpisodeId, PromptKind, PromptShown};
use nuni::cue::{CuePath, DistressCue};
use nuni::store::Store;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio_util::sync::CancellationToken;

const SECRET: &str = "whsec_MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw";

#[derive(Clone, Copy)]
enum Reply {
    Status(u16),
    RetryAfter(u16, u64),
    Hang,
}

#[derive(Debug, Clone)]
struct Hit {
    headers: HeaderMap,
    body: String,
}

#[derive(Clone)]
struct Receiver {
    addr: SocketAddr,
    hits: Arc<Mutex<Vec<Hit>>>,
}

type Script = Arc<dyn Fn(usize) -> Reply + Send + Sync>;

async fn hook(
    State((hits, script)): State<(Arc<Mutex<Vec<Hit>>>, Script)>,
    headers: HeaderMap,
    body: String,
) -> Response {
    let n = {
        let mut h = hits.lock().unwrap();
        h.push(Hit { headers, body });
        h.len() - 1
    };
    match script(n) {
        Reply::Status(s) => StatusCode::from_u16(s).unwrap().into_response(),
        Reply::RetryAfter(s, secs) => (
            StatusCode::from_u16(s).unwrap(),
            [("retry-after", secs.to_string())],
        )
            .into_response(),
        Reply::Hang => std::future::pending().await,
    }
}

impl Receiver {
    async fn start_on(
        addr: SocketAddr,
        script: impl Fn(usize) -> Reply + Send + Sync + 'static,
    ) -> Receiver {
        let listener = tokio::net::TcpListener::bind(addr).await.unwrap();
        let addr = listener.local_addr().unwrap();
        let hits = Arc::new(Mutex::new(Vec::new()));
        let script: Script = Arc::new(script);
        let app = axum::Router::new()
            .route("/hook", axum::routing::post(hook))
            // ntfy's JSON publishing posts to the server's root.
            .route("/", axum::routing::post(hook))
            .with_state((hits.clone(), script));
        tokio::spawn(async move { axum::serve(listener, app).await.unwrap() });
        Receiver { addr, hits }
    }

    async fn start(script: impl Fn(usize) -> Reply + Send + Sync + 'static) -> Receiver {
        Receiver::start_on("127.0.0.1:0".parse().unwrap(), script).await
    }

    fn url(&self) -> String {
        format!("http://{}/hook", self.addr)
    }

    fn hits(&self) -> Vec<Hit> {
        self.hits.lock().unwrap().clone()
    }
}

fn t0() -> DateTime<Utc> {
    Utc.with_ymd_and_hms(2026, 12, 13, 3, 0, 0).unwrap()
}

fn alert(id: u64) -> Alert {
    Alert {
        alert_id: format!("nuni-ep{id}"),
        episode_id: EpisodeId(id),
        label: Alert::LABEL.into(),
        cue: DistressCue::PossibleCollapse,
        path: CuePath::Pose,
        cue_at: t0() - chrono::Duration::seconds(21),
        alert_at: t0(),
        prompts: vec![
            PromptShown {
                prompt: PromptKind::Ask1,
                at: t0() - chrono::Duration::seconds(21),
            },
            PromptShown {
                prompt: PromptKind::Ask2,
                at: t0() - chrono::Duration::milliseconds(10_500),
            },
        ],
        reason: Default::default(),
        voice: None,
    }
}

fn policy() -> Policy {
    Policy {
        timeout: Duration::from_millis(500),
        initial: Duration::from_secs(1),
        max: Duration::from_secs(300),
        max_age: Duration::from_secs(86_400),
    }
}

struct Rig {
    store: Store,
    outbox: Outbox,
    clock: ManualClock,
    counters: Arc<Counters>,
    stop: CancellationToken,
    sender: Option<tokio::task::JoinHandle<()>>,
    targets: Vec<Target>,
    policy: Policy,
    _dir: tempfile::TempDir,
}

impl Rig {
    fn new(targets: &[(&str, String)], policy: Policy) -> Rig {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open_in(dir.path()).unwrap();
        let outbox = Outbox::new(store.clone());
        let clock = ManualClock::new(t0());
        let targets = targets
            .iter()
            .map(|(name, url)| Target {
                name: (*name).into(),
                kind: WebhookKind::Standard,
                url: url.parse().unwrap(),
                key: Some(WebhookKey::parse(SECRET).unwrap()),
                reply: None,
                pushover: None,
                token: None,
            })
            .collect();
        let mut rig = Rig {
            store,
            outbox,
            clock,
            counters: Arc::new(Counters::default()),
            stop: CancellationToken::new(),
            sender: None,
            targets,
            policy,
            _dir: dir,
        };
        rig.start();
        rig
    }

    fn start(&mut self) {
        self.sender = Some(tokio::spawn(
            Sender {
                client: Sender::client(&self.policy).unwrap(),
                outbox: self.outbox.clone(),
                targets: self.targets.clone(),
                policy: self.policy,
                clock: Arc::new(self.clock.clone()),
                counters: self.counters.clone(),
            }
            .run(self.stop.clone()),
        ));
    }

    /// The process dies and, `down` later in the same boot, a new one
    /// starts on the same database with a fresh clock whose wall time
    /// reads `wall` (however far that is from the last one's): nothing
    /// survives but the outbox.
    async fn restart(&mut self, wall: DateTime<Utc>, down: Duration) {
        self.stop.cancel();
        // Dead before the next one starts, as a process is.
        if let Some(s) = self.sender.take() {
            s.await.unwrap();
        }
        self.new_process(wall, down);
    }

    /// The same, but the process is killed: nothing runs at its end.
    async fn kill_and_restart(&mut self, wall: DateTime<Utc>, down: Duration) {
        if let Some(s) = self.sender.take() {
            s.abort();
            let _ = s.await;
        }
        self.stop.cancel();
        self.new_process(wall, down);
    }

    fn new_process(&mut self, wall: DateTime<Utc>, down: Duration) {
        use nuni::clock::Clock as _;
        self.stop = CancellationToken::new();
        self.clock = ManualClock::in_boot(wall, self.clock.boot().since + down);
        self.start();
    }

    /// What the daemon's dispatcher does with a published alert.
    fn publish(&self, a: &Alert, targets: &[&str]) -> String {
        let body = alert::body(a, "nuni-test", "bedroom");
        let names: Vec<String> = targets.iter().map(|s| s.to_string()).collect();
        assert!(
            self.outbox
                .commit(a, &body, &names, self.clock.now())
                .unwrap()
        );
        body
    }

    fn delivery(&self, target: &str) -> Delivery {
        let all = self.outbox.recent(10).unwrap();
        all.iter()
            .flat_map(|a| a.deliveries.iter())
            .find(|d| d.target == target)
            .cloned()
            .unwrap()
    }

    /// Waits (real time, bounded) until the sender has done what `f` wants.
    async fn until(&self, what: &str, target: &str, f: impl Fn(&Delivery) -> bool) -> Delivery {
        crate::common::until(what, async || Some(self.delivery(target)).filter(|d| f(d))).await
    }

    fn advance_to(&self, t: DateTime<Utc>) {
        self.clock.set(t.max(self.clock.now()));
    }
}

impl Drop for Rig {
    fn drop(&mut self) {
        self.stop.cancel();
    }
}

fn verify(hit: &Hit) -> (String, i64) {
    let id = hit.headers["webhook-id"].to_str().unwrap().to_owned();
    let ts: i64 = hit.headers["webhook-timestamp"]
        .to_str()
        .unwrap()
        .parse()
        .unwrap();
    let sig = hit.headers["webhook-signature"].to_str().unwrap();
    assert!(
        WebhookKey::parse(SECRET)
            .unwrap()
            .verify(&id, ts, hit.body.as_bytes(), sig),
        "bad signature on {hit:?}"
    );
    assert_eq!(hit.headers["content-type"], "application/json");
    (id, ts)
}

fn within(got: DateTime<Utc>, from: DateTime<Utc>, lo_ms: i64, hi_ms: i64) {
    let d = (got - from).num_milliseconds();
    assert!(
        (lo_ms..=hi_ms).contains(&d),
        "retry after {d} ms, expected {lo_ms}..={hi_ms}"
    );
}

#[tokio::test]
async fn a_receiver_that_is_down_gets_the_alert_once_it_is_back() {
    let addr = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();
    let url = format!("http://{addr}/hook");
    let rig = Rig::new(&[("family", url)], policy());
    let body = rig.publish(&alert(1), &["family"]);
    let d = rig
        .until("a failed attempt", "family", |d| d.attempts == 1)
        .await;
    assert_eq!(d.state, DeliveryState::Pending);
    assert!(
        d.last_error
            .as_deref()
            .unwrap()
            .starts_with("cannot connect"),
        "{d:?}"
    );
    assert_eq!(d.last_status, None);
    // First retry: 1 s with equal jitter, so between 0.5 s and 1 s.
    within(d.next_attempt, t0(), 500, 1_000);

    let rx = Receiver::start_on(addr, |_| Reply::Status(204)).await;
    rig.advance_to(d.next_attempt);
    let d = rig
        .until("delivery", "family", |d| {
            d.state == DeliveryState::Delivered
        })
        .await;
    assert_eq!((d.attempts, d.last_status), (2, Some(204)));
    let hits = rx.hits();
    assert_eq!(hits.len(), 1);
    let (id, ts) = verify(&hits[0]);
    assert_eq!(id, "nuni-ep1");
    assert_eq!(
        ts,
        d.next_attempt.timestamp(),
        "signed with the attempt's time"
    );
    assert_eq!(hits[0].body, body, "the stored body is what is sent");
    let v: serde_json::Value = serde_json::from_str(&hits[0].body).unwrap();
    assert_eq!(v["type"], "nuni.alert.unresolved_distress");
    assert_eq!(v["data"]["label"], "unresolved_distress");
    assert_eq!(v["data"]["cue"], "possible_collapse");
    assert_eq!(v["data"]["path"], "pose");
    assert_eq!(v["data"]["room"], "bedroom");
    assert_eq!(v["data"]["cue_at"], "2026-12-13T02:59:39Z");
    assert_eq!(v["data"]["prompts"][1]["prompt"], "ask2");
    assert_eq!(rig.counters.delivered.get(), 1);
    assert_eq!(rig.outbox.backlog().unwrap(), 0);
}

#[tokio::test]
async fn server_errors_are_retried_with_doubling_backoff_and_the_same_id() {
    let rx = Receiver::start(|n| {
        if n < 3 {
            Reply::Status(500)
        } else {
            Reply::Status(200)
        }
    })
    .await;
    let rig = Rig::new(&[("family", rx.url())], policy());
    rig.publish(&alert(2), &["family"]);
    let mut last = t0();
    for (i, base_ms) in [(1u32, 1_000i64), (2, 2_000), (3, 4_000)] {
        let d = rig.until("a 500", "family", |d| d.attempts == i).await;
        assert_eq!(d.last_status, Some(500));
        assert_eq!(d.last_error.as_deref(), Some("HTTP 500"));
        within(d.next_attempt, last, base_ms / 2, base_ms);
        last = d.next_attempt;
        rig.advance_to(d.next_attempt);
    }
    let d = rig
        .until("delivery", "family", |d| {
            d.state == DeliveryState::Delivered
        })
        .await;
    assert_eq!(d.attempts, 4);
    let hits = rx.hits();
    assert_eq!(hits.len(), 4);
    let stamps: Vec<(String, i64)> = hits.iter().map(verify).collect();
    assert!(stamps.iter().all(|(id, _)| id == "nuni-ep2"), "{stamps:?}");
    assert!(stamps.windows(2).all(|w| w[0].1 <= w[1].1));
    assert_eq!(rig.counters.retries.get(), 3);
}

#[tokio::test]
async fn too_many_requests_waits_for_retry_after() {
    let rx = Receiver::start(|n| {
        if n == 0 {
            Reply::RetryAfter(429, 120)
        } else {
            Reply::Status(202)
        }
    })
    .await;
    let rig = Rig::new(&[("family", rx.url())], policy());
    rig.publish(&alert(3), &["family"]);
    let d = rig.until("a 429", "family", |d| d.attempts == 1).await;
    assert_eq!(d.last_status, Some(429));
    assert_eq!(d.next_attempt, t0() + chrono::Duration::seconds(120));
    // Half-way there and poked: still not due.
    rig.advance_to(t0() + chrono::Duration::seconds(60));
    rig.outbox.waker().notify_one();
    rig.advance_to(d.next_attempt);
    let d = rig
        .until("delivery", "family", |d| {
            d.state == DeliveryState::Delivered
        })
        .await;
    assert_eq!(d.last_status, Some(202));
    assert_eq!(d.last_attempt, Some(t0() + chrono::Duration::seconds(120)));
    assert_eq!(rx.hits().len(), 2);
}

#[tokio::test]
async fn a_hanging_receiver_times_out_and_is_retried() {
    let rx = Receiver::start(|n| {
        if n == 0 {
            Reply::Hang
        } else {
            Reply::Status(200)
        }
    })
    .await;
    let rig = Rig::new(&[("family", rx.url())], policy());
    rig.publish(&alert(4), &["family"]);
    let d = rig.until("a timeout", "family", |d| d.attempts == 1).await;
    assert_eq!(d.state, DeliveryState::Pending);
    assert!(
        d.last_error.as_deref().unwrap().starts_with("timed out"),
        "{d:?}"
    );
    rig.advance_to(d.next_attempt);
    rig.until("delivery", "family", |d| {
        d.state == DeliveryState::Delivered
    })
    .await;
    assert_eq!(rx.hits().len(), 2);
}

#[tokio::test]
async fn a_client_error_is_a_permanent_failure_kept_in_the_database() {
    let rx = Receiver::start(|_| Reply::Status(400)).await;
    let rig = Rig::new(&[("family", rx.url())], policy());
    rig.publish(&alert(5), &["family"]);
    let d = rig
        .until("a refusal", "family", |d| d.state == DeliveryState::Failed)
        .await;
    assert_eq!((d.attempts, d.last_status), (1, Some(400)));
    assert_eq!(rig.counters.failed.get(), 1);
    // A day later, poked: nothing more is sent.
    rig.advance_to(t0() + chrono::Duration::days(1));
    rig.outbox.waker().notify_one();
    tokio::task::yield_now().await;
    assert_eq!(rig.delivery("family").state, DeliveryState::Failed);
    assert_eq!(rx.hits().len(), 1);
    let text = alert::render(&rig.outbox.recent(5).unwrap());
    assert!(
        text.contains("family           failed    attempts 1, last HTTP 400, HTTP 400"),
        "{text}"
    );
}

#[tokio::test]
async fn an_alert_older_than_max_age_expires() {
    let rx = Receiver::start(|_| Reply::Status(503)).await;
    let mut p = policy();
    p.max_age = Duration::from_secs(10);
    let rig = Rig::new(&[("family", rx.url())], p);
    rig.publish(&alert(6), &["family"]);
    rig.until("a 503", "family", |d| d.attempts == 1).await;
    rig.advance_to(t0() + chrono::Duration::seconds(11));
    let d = rig
        .until("expiry", "family", |d| d.state == DeliveryState::Expired)
        .await;
    assert_eq!(d.attempts, 1);
    assert_eq!(
        d.last_error.as_deref(),
        Some("not delivered within alerts.max_age_s")
    );
    assert_eq!(rig.counters.expired.get(), 1);
}

#[tokio::test]
async fn one_dead_target_does_not_hold_up_another() {
    let ok = Receiver::start(|_| Reply::Status(200)).await;
    let hang = Receiver::start(|_| Reply::Hang).await;
    let rig = Rig::new(&[("nurse", hang.url()), ("family", ok.url())], policy());
    rig.publish(&alert(7), &["nurse", "family"]);
    rig.until("delivery", "family", |d| {
        d.state == DeliveryState::Delivered
    })
    .await;
    assert_eq!(ok.hits().len(), 1);
    assert_eq!(rig.delivery("nurse").state, DeliveryState::Pending);
}

#[tokio::test]
async fn committing_the_same_alert_twice_sends_it_once() {
    let rx = Receiver::start(|_| Reply::Status(200)).await;
    let rig = Rig::new(&[("family", rx.url())], policy());
    rig.publish(&alert(8), &["family"]);
    let body = alert::body(&alert(8), "nuni-test", "bedroom");
    assert!(
        !rig.outbox
            .commit(&alert(8), &body, &["family".into()], rig.clock.now())
            .unwrap()
    );
    rig.until("delivery", "family", |d| {
        d.state == DeliveryState::Delivered
    })
    .await;
    assert_eq!(rx.hits().len(), 1);
}

#[tokio::test]
async fn an_ntfy_target_gets_a_readable_push_with_its_token() {
    let rx = Receiver::start(|_| Reply::Status(200)).await;
    let target = Target {
        name: "phone".into(),
        kind: WebhookKind::Ntfy,
        url: rx.url().parse().unwrap(),
        key: None,
        reply: None,
        pushover: None,
        token: Some(
            nuni::config::secret::SecretSource::Value("tk_abc".into())
                .resolve(None)
                .unwrap(),
        ),
    };
    let a = alert(9);
    let due = alert::Due {
        alert_id: a.alert_id.clone(),
        target: "phone".into(),
        attempts: 0,
        decided: t0(),
        body: alert::body(&a, "nuni-test", "bedroom"),
        age: Duration::ZERO,
    };
    let v = nuni::alert::post::send(&Sender::client(&policy()).unwrap(), &target, &due, t0()).await;
    assert_eq!(v, nuni::alert::post::Verdict::Delivered(200, None));
    // Published as JSON to the server's root, the topic named in it.
    let hit = &rx.hits()[0];
    assert_eq!(hit.headers["content-type"], "application/json");
    assert_eq!(hit.headers["authorization"], "Bearer tk_abc");
    let m: serde_json::Value = serde_json::from_str(&hit.body).unwrap();
    assert_eq!(m["topic"], "hook");
    assert_eq!(m["title"], "Nuni (bedroom): no answer");
    assert_eq!(m["priority"], 5);
    let text = m["message"].as_str().unwrap();
    assert!(
        text.starts_with("nuni-test asked twice after seeing possible collapse (pose path)"),
        "{text}"
    );
}

#[tokio::test]
async fn a_restart_attempts_a_pending_alert_at_once_whatever_was_planned() {
    // The receiver asks for an hour; the process dies; the new one must not
    // wait out a plan that died with the old one.
    let rx = Receiver::start(|n| {
        if n == 0 {
            Reply::RetryAfter(503, 3600)
        } else {
            Reply::Status(200)
        }
    })
    .await;
    let mut rig = Rig::new(&[("family", rx.url())], policy());
    rig.publish(&alert(20), &["family"]);
    let d = rig.until("a 503", "family", |d| d.attempts == 1).await;
    assert_eq!(d.next_attempt, t0() + chrono::Duration::hours(1));
    rig.restart(t0() + chrono::Duration::seconds(5), Duration::from_secs(5))
        .await;
    // No time passes on the new clock: the attempt is made at once.
    let d = rig
        .until("delivery", "family", |d| {
            d.state == DeliveryState::Delivered
        })
        .await;
    assert_eq!(d.attempts, 2);
    assert_eq!(d.last_attempt, Some(t0() + chrono::Duration::seconds(5)));
    assert_eq!(rx.hits().len(), 2);
}

#[tokio::test]
async fn a_wall_clock_step_forward_of_days_does_not_expire_an_alert() {
    let rx = Receiver::start(|n| {
        if n == 0 {
            Reply::Status(503)
        } else {
            Reply::Status(200)
        }
    })
    .await;
    let rig = Rig::new(&[("family", rx.url())], policy());
    rig.publish(&alert(21), &["family"]);
    rig.until("a 503", "family", |d| d.attempts == 1).await;
    // NTP corrects a clock that was three days slow; max_age is one day.
    rig.clock.step_wall(t0() + chrono::Duration::days(3));
    rig.outbox.waker().notify_one();
    tokio::task::yield_now().await;
    assert_eq!(
        rig.delivery("family").attempts,
        1,
        "no retry before its backoff"
    );
    rig.clock.advance(Duration::from_secs(1));
    let d = rig
        .until("delivery", "family", |d| {
            d.state == DeliveryState::Delivered
        })
        .await;
    assert_eq!(d.attempts, 2);
    assert_eq!(rig.counters.expired.get(), 0);
}

#[tokio::test]
async fn a_wall_clock_step_back_neither_parks_an_alert_nor_spins() {
    let rx = Receiver::start(|n| {
        if n < 2 {
            Reply::Status(503)
        } else {
            Reply::Status(200)
        }
    })
    .await;
    let rig = Rig::new(&[("family", rx.url())], policy());
    rig.publish(&alert(22), &["family"]);
    rig.until("a 503", "family", |d| d.attempts == 1).await;
    // The clock goes back a day (a boot in the past corrected the wrong way).
    rig.clock.step_wall(t0() - chrono::Duration::days(1));
    for _ in 0..20 {
        rig.outbox.waker().notify_one();
        tokio::task::yield_now().await;
    }
    assert_eq!(
        rx.hits().len(),
        1,
        "no attempt before the backoff has passed"
    );
    rig.clock.advance(Duration::from_secs(1));
    rig.until("a second 503", "family", |d| d.attempts == 2)
        .await;
    rig.clock.advance(Duration::from_secs(2));
    let d = rig
        .until("delivery", "family", |d| {
            d.state == DeliveryState::Delivered
        })
        .await;
    assert_eq!(d.attempts, 3, "one attempt per backoff, no tight loop");
    assert_eq!(rx.hits().len(), 3);
}

#[tokio::test]
async fn an_age_survives_a_restart_and_still_expires_on_monotonic_time() {
    let rx = Receiver::start(|_| Reply::Status(503)).await;
    let mut p = policy();
    p.max_age = Duration::from_secs(10);
    let mut rig = Rig::new(&[("family", rx.url())], p);
    rig.publish(&alert(23), &["family"]);
    rig.until("a 503", "family", |d| d.attempts == 1).await;
    rig.clock.advance(Duration::from_secs(1));
    rig.until("a second 503", "family", |d| d.attempts == 2)
        .await;
    rig.clock.advance(Duration::from_secs(7));
    rig.until("a third 503", "family", |d| d.attempts == 3)
        .await;
    // 8 s of age stored; the new process's wall clock is years behind.
    rig.restart(t0() - chrono::Duration::days(2000), Duration::ZERO)
        .await;
    rig.until("a fourth 503", "family", |d| d.attempts == 4)
        .await;
    assert_eq!(rig.delivery("family").state, DeliveryState::Pending);
    // Due again after 4..8 s: 16 s of age in all, over the limit only if
    // the first run's 8 s were kept.
    rig.clock.advance(Duration::from_secs(8));
    let d = rig
        .until("expiry", "family", |d| d.state == DeliveryState::Expired)
        .await;
    assert_eq!(d.attempts, 4);
}

/// A pending alert across a restart with the wall clock stepped while nuni
/// was down (NTP setting a board without an RTC battery): three days
/// ahead, or a day back, with `max_age` 40 s. The time down is counted on
/// the boot clock, so neither step expires it, and it is delivered.
#[tokio::test]
async fn a_wall_clock_step_while_nuni_is_down_expires_no_pending_alert() {
    for step in [chrono::Duration::days(3), chrono::Duration::days(-1)] {
        let up = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let is_up = up.clone();
        let rx = Receiver::start(move |_| {
            if is_up.load(std::sync::atomic::Ordering::SeqCst) {
                Reply::Status(200)
            } else {
                Reply::Status(503)
            }
        })
        .await;
        let mut p = policy();
        p.max_age = Duration::from_secs(40);
        let mut rig = Rig::new(&[("family", rx.url())], p);
        rig.publish(&alert(25), &["family"]);
        rig.until("a 503", "family", |d| d.attempts == 1).await;
        rig.clock.advance(Duration::from_secs(1));
        rig.until("a second 503", "family", |d| d.attempts == 2)
            .await;
        // Killed; restarted 2 s later, the wall clock stepped meanwhile.
        let wall = rig.clock.now() + step;
        rig.kill_and_restart(wall, Duration::from_secs(2)).await;
        up.store(true, std::sync::atomic::Ordering::SeqCst);
        let d = rig
            .until("delivery", "family", |d| d.state != DeliveryState::Pending)
            .await;
        assert_eq!(
            d.state,
            DeliveryState::Delivered,
            "wall clock stepped by {step}: {d:?}"
        );
        assert_eq!(rig.counters.expired.get(), 0);
    }
}

/// Ten runs of 10 s, 1 s apart, against a receiver that never takes it:
/// the alert is 40 s old during the fourth run (7 s in), and expires then,
/// not at some later start, however the runs end (SIGTERM or SIGKILL).
#[tokio::test]
async fn an_alert_pending_across_ten_short_runs_expires_on_time() {
    let rx = Receiver::start(|_| Reply::Status(503)).await;
    let mut p = policy();
    p.max_age = Duration::from_secs(40);
    let mut rig = Rig::new(&[("family", rx.url())], p);
    rig.publish(&alert(24), &["family"]);
    rig.until("a 503", "family", |d| d.attempts == 1).await;
    let mut age = 0;
    'runs: for run in 0..10 {
        if run > 0 {
            let back = rig.clock.now() + chrono::Duration::seconds(1);
            if run % 2 == 0 {
                rig.restart(back, Duration::from_secs(1)).await;
            } else {
                rig.kill_and_restart(back, Duration::from_secs(1)).await;
            }
            age += 1;
        }
        for _ in 0..10 {
            rig.clock.advance(Duration::from_secs(1));
            age += 1;
            if age <= 40 {
                tokio::task::yield_now().await;
                assert_eq!(
                    rig.delivery("family").state,
                    DeliveryState::Pending,
                    "expired at {age} s"
                );
            } else {
                let d = rig
                    .until("expiry", "family", |d| d.state == DeliveryState::Expired)
                    .await;
                assert_eq!(run, 3, "expired in the wrong run");
                // The wall clock moved as the age did (restarts 1 s later).
                assert_eq!(d.done, Some(t0() + chrono::Duration::seconds(41)), "{d:?}");
                break 'runs;
            }
        }
    }
    assert_eq!(age, 41);
    assert_eq!(rig.counters.expired.get(), 1);
}

/// Found by the soak: the disk fills after the alert is committed, so the
/// delivery's result cannot be stored. It was sent again, and again (22
/// times in an hour's run); now it is sent once, and its result stored
/// when the disk is back.
#[tokio::test]
async fn a_delivered_alert_whose_result_cannot_be_stored_is_not_sent_again() {
    let rx = Receiver::start(|_| Reply::Status(200)).await;
    let rig = Rig::new(&[("family", rx.url())], policy());
    // Writes refused from now on (as on a full disk); reads still work.
    let body = alert::body(&alert(25), "nuni-test", "bedroom");
    assert!(
        rig.outbox
            .commit(&alert(25), &body, &["family".into()], rig.clock.now())
            .unwrap()
    );
    rig.store
        .with(|c| c.execute_batch("PRAGMA query_only = ON"))
        .unwrap();
    rig.outbox.waker().notify_one();
    crate::common::until("the delivery", async || {
        (rx.hits().len() == 1).then_some(())
    })
    .await;
    for _ in 0..5 {
        rig.clock.advance(Duration::from_secs(2));
        rig.outbox.waker().notify_one();
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert_eq!(
        rx.hits().len(),
        1,
        "sent again while its result could not be stored"
    );
    assert_eq!(rig.delivery("family").state, DeliveryState::Pending);
    // The disk is back: the result is stored, and still nothing is resent.
    rig.store
        .with(|c| c.execute_batch("PRAGMA query_only = OFF"))
        .unwrap();
    rig.clock.advance(Duration::from_secs(1));
    let d = rig
        .until("the result stored", "family", |d| {
            d.state == DeliveryState::Delivered
        })
        .await;
    assert_eq!(d.last_status, Some(200));
    assert_eq!(rx.hits().len(), 1);
}

#[tokio::test]
async fn two_runs_with_equal_start_up_clocks_make_two_alerts_both_delivered() {
    let rx = Receiver::start(|_| Reply::Status(200)).await;
    let mut rig = Rig::new(&[("family", rx.url())], policy());
    // Both runs boot with the clock at the same (wrong) millisecond.
    let boot_ms = 1_000;
    let mut ids = Vec::new();
    for run in 0..2 {
        if run == 1 {
            rig.restart(t0(), Duration::ZERO).await;
        }
        let first = rig
            .store
            .with(|c| nuni::records::first_episode_id(c, boot_ms))
            .unwrap();
        let mut a = alert(first);
        a.alert_id = format!("nuni-ep{first}");
        rig.publish(&a, &["family"]);
        ids.push(a.alert_id);
    }
    assert_ne!(ids[0], ids[1]);
    // At least once: the first run may have been stopped between sending
    // its alert and recording it, and the second sends it again (the
    // receiver knows it by its id).
    let delivered = || {
        let mut got: Vec<String> = rx.hits().iter().map(|h| verify(h).0).collect();
        got.dedup();
        got
    };
    crate::common::until("both alerts delivered", async || {
        (delivered().len() >= 2).then_some(())
    })
    .await;
    assert_eq!(delivered(), ids);
}
