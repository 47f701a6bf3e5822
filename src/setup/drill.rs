//! "Send a test alert": the contacts called in ladder order, the way an
//! alert calls them (the same requests, the same "I'm on my way" button,
//! the same waits), every message marked as a test; and each contact
//! waited for until they press the button (ntfy) or acknowledge in the app
//! (Pushover), so a silenced phone or a mistyped topic is found on
//! installation day, not at 3 a.m.
//!
//! Unlike an alert, one press does not stop the calling: every contact is
//! tested. A step goes out when the one before it was acknowledged or
//! waited out, as the ladder would; at the end everyone reached is told
//! that the test is over.

use super::contacts::Checked;
use crate::alert::ack::{Signal, Which};
use crate::alert::ntfy::{AckKey, Reply, Subscriber};
use crate::alert::outbox::Due;
use crate::alert::post::{self, Verdict};
use crate::alert::target::{self, Target};
use crate::clock::SharedClock;
use crate::config::WebhookKind;
use crate::config::secret::Secret;
use chrono::{DateTime, Utc};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::mpsc;
use tokio_util::sync::CancellationToken;

/// How often Pushover is asked whether its message was acknowledged.
const RECEIPT_POLL: Duration = Duration::from_secs(5);

/// Where one contact's test is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum State {
    /// Their step has not come yet.
    Queued,
    /// Being sent (again, after a failed attempt).
    Sending,
    /// Delivered; waiting for them to press.
    Delivered,
    Acknowledged,
    /// Delivered, and nobody pressed within their wait.
    Unanswered,
    /// The receiver refused it (a wrong token, a topic not theirs).
    Refused,
    /// Never delivered within their wait (no network, a wrong address).
    Unreachable,
    /// Delivered to a receiver that has no button to press.
    Reached,
}

/// One contact's test, as the page shows it.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Reached {
    pub person: String,
    pub channel: WebhookKind,
    pub state: State,
    /// What happened, in words.
    pub words: String,
    pub sent_at: Option<DateTime<Utc>>,
    /// Seconds from the message's delivery to their press.
    pub acknowledged_after_s: Option<f64>,
}

/// The whole test, as the page shows it.
#[derive(Debug, Clone, serde::Serialize)]
pub struct View {
    pub started: DateTime<Utc>,
    pub over: bool,
    pub contacts: Vec<Reached>,
}

/// One contact while the test runs.
struct Call {
    target: Target,
    wait: Duration,
    message_id: String,
    /// When its next attempt is due (monotonic), while it is being sent.
    next_try: Option<Duration>,
    attempts: u32,
    /// Why its last attempt failed.
    last_error: Option<String>,
    /// When it went out, or its step began (monotonic): its wait runs
    /// from there.
    since: Option<Duration>,
    receipt: Option<String>,
}

/// A running test: its view, and the task that owns it.
#[derive(Debug)]
pub struct Drill {
    pub view: Arc<Mutex<View>>,
    pub task: tokio::task::JoinHandle<()>,
    stop: CancellationToken,
}

impl Drill {
    /// Ends the test early: everyone reached is still told it is over.
    pub fn stop(&self) {
        self.stop.cancel();
    }
}

/// Starts the test of `contacts` (in ladder order), from `device` in
/// `room`; it ends by itself once every contact is settled, or at `stop`.
pub fn start(
    contacts: Vec<Checked>,
    device: String,
    room: String,
    policy: target::Policy,
    clock: SharedClock,
    stop: CancellationToken,
) -> Result<Drill, String> {
    let mut key = vec![0u8; 32];
    getrandom::fill(&mut key).map_err(|e| format!("no random source for the test's key: {e}"))?;
    let key = Arc::new(AckKey::new(key));
    let client = crate::alert::sender::Sender::client(&policy)
        .map_err(|e| format!("cannot make an HTTP client: {e}"))?;
    let base = format!("nuni-test-{}", clock.now().timestamp_millis());
    let mut calls = Vec::new();
    for (i, c) in contacts.iter().enumerate() {
        let target = target_of(c, &key).map_err(|e| format!("{}: {e}", c.contact.person))?;
        let message_id = if i == 0 {
            base.clone()
        } else {
            format!("{base}-s{}", i + 1)
        };
        calls.push(Call {
            target,
            wait: Duration::from_secs_f64(c.contact.wait_s),
            message_id,
            next_try: None,
            attempts: 0,
            last_error: None,
            since: None,
            receipt: None,
        });
    }
    let view = Arc::new(Mutex::new(View {
        started: clock.now(),
        over: false,
        contacts: contacts
            .iter()
            .map(|c| Reached {
                person: c.contact.person.clone(),
                channel: c.contact.kind,
                state: State::Queued,
                words: "waits for the people before them".into(),
                sent_at: None,
                acknowledged_after_s: None,
            })
            .collect(),
    }));
    let run = Run {
        calls,
        base,
        device,
        room,
        policy,
        client,
        clock,
        key,
        view: view.clone(),
        stop: stop.clone(),
    };
    let task = tokio::spawn(run.run());
    Ok(Drill { view, task, stop })
}

fn target_of(c: &Checked, key: &Arc<AckKey>) -> Result<Target, String> {
    let k = &c.contact;
    let url = reqwest::Url::parse(&k.url).map_err(|e| e.to_string())?;
    let secret = c.secret.clone().map(Secret::typed);
    let (key_, token) = match k.kind {
        WebhookKind::Standard => {
            let s = secret.ok_or("no signing secret")?;
            let w = crate::alert::sign::WebhookKey::parse(s.expose()).map_err(|e| e.to_string())?;
            (Some(w), None)
        }
        WebhookKind::Ntfy | WebhookKind::Pushover => (None, secret),
    };
    let reply = if k.reply_url.is_empty() {
        None
    } else {
        Some(Reply {
            url: reqwest::Url::parse(&k.reply_url).map_err(|e| e.to_string())?,
            key: key.clone(),
        })
    };
    Ok(Target {
        name: k.name.clone(),
        kind: k.kind,
        url,
        key: key_,
        token,
        reply,
        // A test rings like a call, and for no longer than it waits.
        pushover: (k.kind == WebhookKind::Pushover).then(|| target::Pushover {
            user: k.user.clone(),
            retry_s: 30,
            expire_s: (k.wait_s as u32).max(30),
        }),
    })
}

struct Run {
    calls: Vec<Call>,
    base: String,
    device: String,
    room: String,
    policy: target::Policy,
    client: reqwest::Client,
    clock: SharedClock,
    key: Arc<AckKey>,
    view: Arc<Mutex<View>>,
    stop: CancellationToken,
}

impl Run {
    fn set(&self, i: usize, state: State, words: String) {
        let mut v = self.view.lock().unwrap_or_else(|p| p.into_inner());
        v.contacts[i].state = state;
        v.contacts[i].words = words;
    }

    fn state(&self, i: usize) -> State {
        self.view.lock().unwrap_or_else(|p| p.into_inner()).contacts[i].state
    }

    fn settled(&self, i: usize) -> bool {
        !matches!(
            self.state(i),
            State::Queued | State::Sending | State::Delivered
        )
    }

    async fn run(mut self) {
        let quit = self.stop.child_token();
        let (tx, mut rx) = mpsc::channel(16);
        let followers = self.follow_replies(&tx, &quit);
        let mut step = 0;
        let mut next_poll = self.clock.mono();
        loop {
            // The ladder's order: a step goes out once the one before it
            // is settled (or waited out).
            while step < self.calls.len() && (step == 0 || self.settled(step - 1)) {
                if self.state(step) == State::Queued {
                    let now = self.clock.mono();
                    self.calls[step].next_try = Some(now);
                    self.calls[step].since = Some(now);
                    self.set(step, State::Sending, "being sent".into());
                }
                if !self.settled(step) {
                    break;
                }
                step += 1;
            }
            self.send_due().await;
            if self.clock.mono() >= next_poll {
                self.poll_receipts().await;
                next_poll = self.clock.mono() + RECEIPT_POLL;
            }
            self.time_out();
            if (0..self.calls.len()).all(|i| self.settled(i)) {
                break;
            }
            let wake = self.next_wake().min(next_poll);
            tokio::select! {
                () = self.stop.cancelled() => break,
                Some(signal) = rx.recv() => self.heard(signal),
                () = self.clock.sleep_until(wake) => {}
            }
        }
        quit.cancel();
        for f in followers {
            let _ = f.await;
        }
        self.tell_over().await;
        self.view.lock().unwrap_or_else(|p| p.into_inner()).over = true;
    }

    /// One follower per reply topic, as the daemon has; each contact is
    /// known there by their webhook's name (the "person" it reports is
    /// that name, so a press finds its contact).
    fn follow_replies(
        &self,
        tx: &mpsc::Sender<Signal>,
        quit: &CancellationToken,
    ) -> Vec<tokio::task::JoinHandle<()>> {
        let mut topics: HashMap<String, Subscriber> = HashMap::new();
        for c in &self.calls {
            let Some(r) = &c.target.reply else { continue };
            let name = c.target.name.clone();
            topics
                .entry(r.url.to_string())
                .or_insert_with(|| Subscriber {
                    url: r.url.clone(),
                    token: c.target.token.clone(),
                    key: self.key.clone(),
                    persons: HashMap::new(),
                    signals: tx.clone(),
                    clock: self.clock.clone(),
                })
                .persons
                .insert(name.clone(), name);
        }
        topics
            .into_values()
            .map(|s| tokio::spawn(s.run(quit.clone())))
            .collect()
    }

    fn next_wake(&self) -> Duration {
        let far = self.clock.mono() + Duration::from_secs(3600);
        self.calls
            .iter()
            .enumerate()
            .filter(|(i, _)| !self.settled(*i))
            .flat_map(|(_, c)| [c.next_try, c.since.map(|s| s + c.wait)])
            .flatten()
            .fold(far, Duration::min)
    }

    async fn send_due(&mut self) {
        let now = self.clock.mono();
        for i in 0..self.calls.len() {
            if self.calls[i].next_try.is_none_or(|t| t > now) {
                continue;
            }
            let c = &self.calls[i];
            let at = self.clock.now();
            let due = Due {
                alert_id: c.message_id.clone(),
                target: c.target.name.clone(),
                attempts: c.attempts,
                decided: at,
                body: crate::alert::payload::test_body(&c.message_id, &self.device, &self.room, at),
                age: Duration::ZERO,
            };
            let verdict = post::send(&self.client, &c.target, &due, at).await;
            let c = &mut self.calls[i];
            c.attempts += 1;
            c.next_try = None;
            match verdict {
                Verdict::Delivered(status, receipt) => {
                    c.since = Some(self.clock.mono());
                    c.receipt = receipt;
                    let (state, words) = delivered_words(c, status);
                    self.view.lock().unwrap_or_else(|p| p.into_inner()).contacts[i].sent_at =
                        Some(at);
                    self.set(i, state, words);
                }
                Verdict::Refused { error, .. } => {
                    let words = refused_words(&c.target, &error);
                    self.set(i, State::Refused, words);
                }
                Verdict::Retry {
                    error, retry_after, ..
                } => {
                    let delay = self
                        .policy
                        .next_delay(c.attempts, fastrand::f64(), retry_after);
                    c.next_try = Some(self.clock.mono() + delay);
                    let words = format!(
                        "not delivered yet ({error}); trying again in {:.0} s",
                        delay.as_secs_f64()
                    );
                    self.set(i, State::Sending, words);
                }
            }
        }
    }

    /// A contact whose wait has passed: unanswered (delivered, nobody
    /// pressed) or unreachable (never delivered).
    fn time_out(&mut self) {
        let now = self.clock.mono();
        for i in 0..self.calls.len() {
            let c = &self.calls[i];
            let Some(since) = c.since else { continue };
            if now < since + c.wait {
                continue;
            }
            let wait = c.wait.as_secs_f64();
            match self.state(i) {
                State::Delivered => {
                    let words = unanswered_words(&c.target, wait);
                    self.set(i, State::Unanswered, words);
                }
                State::Sending => {
                    let words = format!(
                        "never delivered in {wait:.0} s ({} attempts, the last: {}): check the address, and that this device reaches the internet",
                        c.attempts,
                        c.last_error.as_deref().unwrap_or("not sent")
                    );
                    self.calls[i].next_try = None;
                    self.set(i, State::Unreachable, words);
                }
                _ => {}
            }
        }
    }

    fn heard(&mut self, signal: Signal) {
        let Signal::Ack { which, by, .. } = signal else {
            return;
        };
        // A press for another test (the topic is read back an hour) is not this one's.
        if which != Which::Alert(self.base.clone()) {
            return;
        }
        if let Some(i) = self.calls.iter().position(|c| c.target.name == by) {
            self.acknowledged(i, "pressed \"I'm on my way\"");
        }
    }

    fn acknowledged(&mut self, i: usize, how: &str) {
        if self.state(i) != State::Delivered {
            return;
        }
        let after = self.calls[i]
            .since
            .map(|s| self.clock.mono().saturating_sub(s).as_secs_f64());
        let words = format!(
            "{how} {:.0} s after the test reached them",
            after.unwrap_or(0.0)
        );
        self.view.lock().unwrap_or_else(|p| p.into_inner()).contacts[i].acknowledged_after_s =
            after;
        self.set(i, State::Acknowledged, words);
    }

    async fn poll_receipts(&mut self) {
        for i in 0..self.calls.len() {
            if self.state(i) != State::Delivered {
                continue;
            }
            let Some(receipt) = self.calls[i].receipt.clone() else {
                continue;
            };
            if crate::alert::pushover::acknowledged(&self.client, &self.calls[i].target, &receipt)
                .await
            {
                self.acknowledged(i, "acknowledged it in the Pushover app");
            }
        }
    }

    /// Everyone reached hears that the test is over, and how it went
    /// (once, not retried: it is not a call).
    async fn tell_over(&self) {
        let view = self.view.lock().unwrap_or_else(|p| p.into_inner()).clone();
        let how: Vec<String> = view
            .contacts
            .iter()
            .map(|c| match c.state {
                State::Acknowledged => format!("{} pressed", c.person),
                State::Reached => format!("{} was reached", c.person),
                _ => format!("{} did not answer", c.person),
            })
            .collect();
        let text = format!(
            "TEST over: {}. Nobody needed help; a real alert would call in this order.",
            how.join(", ")
        );
        let at = self.clock.now();
        for (i, c) in self.calls.iter().enumerate() {
            if view.contacts[i].sent_at.is_none() {
                continue;
            }
            let test =
                crate::alert::payload::test_body(&c.message_id, &self.device, &self.room, at);
            let body = crate::alert::ladder::notice_body("test_over", &test, &text, None, at);
            let due = Due {
                alert_id: format!("{}-over", c.message_id),
                target: c.target.name.clone(),
                attempts: 0,
                decided: at,
                body,
                age: Duration::ZERO,
            };
            let _ = post::send(&self.client, &c.target, &due, at).await;
        }
    }
}

fn delivered_words(c: &Call, status: u16) -> (State, String) {
    let wait = c.wait.as_secs_f64();
    match c.target.kind {
        WebhookKind::Ntfy => (
            State::Delivered,
            format!(
                "ntfy took it (HTTP {status}); waiting {wait:.0} s for them to press \"I'm on my way\""
            ),
        ),
        WebhookKind::Pushover => (
            State::Delivered,
            format!(
                "Pushover took it (HTTP {status}); waiting {wait:.0} s for them to acknowledge it in the app"
            ),
        ),
        WebhookKind::Standard => (
            State::Reached,
            format!(
                "the receiver took it (HTTP {status}); a webhook has no button: a receiver acknowledges by calling back to the running daemon (docs/alerts.md)"
            ),
        ),
    }
}

fn refused_words(t: &Target, error: &str) -> String {
    let what = match t.kind {
        WebhookKind::Ntfy => {
            "ntfy refused the message: check the topic, and the access token if the topic needs one"
        }
        WebhookKind::Pushover => {
            "Pushover refused the message: check the user key and the application's API token"
        }
        WebhookKind::Standard => {
            "the receiver refused the message: check its URL and signing secret"
        }
    };
    format!("{what} ({error})")
}

fn unanswered_words(t: &Target, wait: f64) -> String {
    match t.kind {
        WebhookKind::Pushover => format!(
            "Pushover delivered it, and nobody acknowledged it within {wait:.0} s: check that the Pushover app is logged in with this user key and that the phone may ring (not silenced, no do-not-disturb, no battery saver for the app)"
        ),
        _ => format!(
            "ntfy took it, and nobody pressed \"I'm on my way\" within {wait:.0} s: check that the ntfy app on their phone is subscribed to {} and that the phone may ring (not silenced, no do-not-disturb, no battery saver for the app)",
            t.url
        ),
    }
}
