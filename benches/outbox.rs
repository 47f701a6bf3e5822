//! Alert path latency on this machine: controller decision → committed
//! outbox row (durable, fsync'd), and → first delivery attempt arriving at
//! a receiver on loopback. `cargo bench --bench outbox`.
//! Goals (alerts issue): under 10 ms and under 50 ms.

mod support;
use support::summary;

use chrono::Utc;
use nuni::alert::sender::{Counters, Sender};
use nuni::alert::sign::WebhookKey;
use nuni::alert::target::{Policy, Target};
use nuni::alert::{self, Outbox};
use nuni::clock::SystemClock;
use nuni::config::WebhookKind;
use nuni::controller::{Alert, EpisodeId};
use nuni::cue::{CuePath, DistressCue};
use nuni::store::Store;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::mpsc;

fn alert(i: u64) -> Alert {
    Alert {
        alert_id: format!("bench-{i}-{}", std::process::id()),
        episode_id: EpisodeId(i),
        label: Alert::LABEL.into(),
        cue: DistressCue::PossibleCollapse,
        path: CuePath::Pose,
        cue_at: Utc::now(),
        alert_at: Utc::now(),
        prompts: vec![],
        reason: Default::default(),
        voice: None,
    }
}

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let n = if full { 200 } else { 5 };
    // On the build's disk, not a tmpfs, so fsync costs what it will cost.
    let dir = tempfile::tempdir_in(env!("CARGO_TARGET_TMPDIR")).unwrap();
    let store = Store::open_in(dir.path()).unwrap();
    let outbox = Outbox::new(store);

    let mut commits = Vec::new();
    for i in 0..n {
        let a = alert(i);
        let t = Instant::now();
        let body = alert::body(&a, "bench", "bench");
        outbox
            .commit(&a, &body, &["sink".into()], Utc::now())
            .unwrap();
        commits.push(t.elapsed());
    }
    summary("decision -> committed outbox row", commits);

    let rt = support::runtime();
    rt.block_on(async {
        let (tx, mut arrivals) = mpsc::unbounded_channel::<Instant>();
        let app = axum::Router::new().route(
            "/hook",
            axum::routing::post(move || {
                let tx = tx.clone();
                async move {
                    let _ = tx.send(Instant::now());
                    axum::http::StatusCode::NO_CONTENT
                }
            }),
        );
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let url = format!("http://{}/hook", listener.local_addr().unwrap());
        tokio::spawn(async move { axum::serve(listener, app).await.unwrap() });

        let dir = tempfile::tempdir_in(env!("CARGO_TARGET_TMPDIR")).unwrap();
        let outbox = Outbox::new(Store::open_in(dir.path()).unwrap());
        let stop = tokio_util::sync::CancellationToken::new();
        let policy = Policy {
            timeout: Duration::from_secs(5),
            initial: Duration::from_secs(1),
            max: Duration::from_secs(60),
            max_age: Duration::from_secs(3600),
        };
        tokio::spawn(
            Sender {
                client: Sender::client(&policy).unwrap(),
                outbox: outbox.clone(),
                targets: vec![Target {
                    name: "sink".into(),
                    kind: WebhookKind::Standard,
                    url: url.parse().unwrap(),
                    key: Some(WebhookKey::parse("whsec_MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw").unwrap()),
                    reply: None,
                    pushover: None,
                    token: None,
                }],
                policy,
                clock: Arc::new(SystemClock::new()),
                counters: Arc::new(Counters::default()),
            }
            .run(stop.clone()),
        );
        let mut firsts = Vec::new();
        for i in 0..n.min(100) {
            let a = alert(10_000 + i);
            let t = Instant::now();
            // What the dispatcher does: build, commit off the runtime (which wakes the sender).
            let ob = outbox.clone();
            tokio::task::spawn_blocking(move || {
                let body = alert::body(&a, "bench", "bench");
                ob.commit(&a, &body, &["sink".into()], Utc::now()).unwrap();
            })
            .await
            .unwrap();
            let arrived = arrivals.recv().await.unwrap();
            firsts.push(arrived - t);
        }
        summary("decision -> first delivery attempt received", firsts);
        stop.cancel();
    });
}
