//! The escalation ladder on the real clock: the release daemon with a
//! three-step ladder (2 s each) to three receivers on loopback, a cue
//! injected, and the time from the alert to each step as the receivers
//! see it; then an acknowledgement through the API (`{"by": "Anna"}`)
//! and the time until the bedside page's event stream says "Anna is on
//! the way.". Five episodes.
//!
//!     cargo bench --bench ladder
//!
//! (without --bench, as `cargo test --all-targets` runs it: one episode).

mod support;

use axum::Router;
use axum::http::HeaderMap;
use axum::routing::post;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

type Arrivals = Arc<Mutex<Vec<(String, Instant)>>>;

async fn receiver(arrivals: Arrivals) -> u16 {
    let app = Router::new().route(
        "/hook",
        post(move |headers: HeaderMap| {
            let arrivals = arrivals.clone();
            async move {
                let id = headers
                    .get("webhook-id")
                    .and_then(|v| v.to_str().ok())
                    .unwrap_or("")
                    .to_owned();
                arrivals
                    .lock()
                    .expect("the list")
                    .push((id, Instant::now()));
                axum::http::StatusCode::NO_CONTENT
            }
        }),
    );
    let l = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("a port");
    let port = l.local_addr().expect("an address").port();
    tokio::spawn(async move { axum::serve(l, app).await });
    port
}

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let rounds = if full { 5 } else { 1 };
    let dir = tempfile::tempdir().expect("a temporary directory");
    let rt = support::runtime();
    rt.block_on(async {
        let arrivals: Arrivals = Arc::default();
        let mut cfg = format!(
            "[daemon]\nstate_dir = \"{}\"\n[api]\nlisten = \"127.0.0.1:0\"\ntoken = {{ value = \"tok\" }}\n\
             [controller]\nask_s = 0.3\nwait_s = 1.0\nalert_cooldown_s = 1\n",
            dir.path().join("state").display()
        );
        for name in ["a", "b", "c"] {
            let port = receiver(arrivals.clone()).await;
            cfg.push_str(&format!(
                "[[alerts.webhook]]\nname = \"{name}\"\nurl = \"http://127.0.0.1:{port}/hook\"\nsecret = {{ value = \"whsec_MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw\" }}\n"
            ));
        }
        for name in ["a", "b", "c"] {
            cfg.push_str(&format!("[[alerts.ladder]]\ntargets = [\"{name}\"]\nack_within_s = 2\n"));
        }
        let path = dir.path().join("nuni.toml");
        std::fs::write(&path, cfg).expect("the config");
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_nuni"))
            .args(["--log-format", "json", "run", "--config"])
            .arg(&path)
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("nuni starts");
        let base = {
            use std::io::BufRead as _;
            let err = child.stderr.take().expect("stderr");
            let mut lines = std::io::BufReader::new(err).lines();
            let addr = loop {
                let l = lines.next().expect("the daemon's log").expect("a line");
                if l.contains("local API listening") {
                    let v: serde_json::Value = serde_json::from_str(&l).expect("json");
                    break v["address"].as_str().expect("the address").to_owned();
                }
            };
            std::thread::spawn(move || for _ in lines {});
            format!("http://{addr}")
        };
        eprintln!("ladder bench: daemon at {base}");
        let http = reqwest::Client::new();
        let (mut s2, mut s3, mut page) = (Vec::new(), Vec::new(), Vec::new());
        for round in 0..rounds {
            arrivals.lock().expect("the list").clear();
            http.post(format!("{base}/api/v1/inject"))
                .bearer_auth("tok")
                .header("content-type", "application/json")
                .body(r#"{"event":"cue","cue":"possible_collapse","path":"injected"}"#)
                .send()
                .await
                .expect("inject");
            let when = |suffix: &str| {
                arrivals
                    .lock()
                    .expect("the list")
                    .iter()
                    .find(|(id, _)| id.ends_with(suffix) || (suffix.is_empty() && !id.contains("-s")))
                    .map(|(_, t)| *t)
            };
            let deadline = Instant::now() + Duration::from_secs(30);
            while when("-s3").is_none() {
                assert!(Instant::now() < deadline, "no step 3; arrived: {:?}", arrivals.lock().expect("the list"));
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
            eprintln!("ladder bench: round {round}: three steps arrived");
            let t0 = when("").expect("the alert");
            let (d2, d3) = (when("-s2").expect("step 2") - t0, when("-s3").expect("step 3") - t0);
            // The figures it prints must be the ladder's: a step late by
            // half its wait, or early, fails the bench (and the test run).
            assert!(
                (Duration::from_millis(1_900)..Duration::from_millis(2_700)).contains(&d2),
                "round {round}: step 2 {d2:?} after the alert, not 2 s"
            );
            assert!(
                (Duration::from_millis(3_800)..Duration::from_millis(5_000)).contains(&d3),
                "round {round}: step 3 {d3:?} after the alert, not 4 s"
            );
            s2.push(d2);
            s3.push(d3);
            // The page's event stream, then the acknowledgement.
            let mut events = http.get(format!("{base}/api/v1/events")).send().await.expect("events");
            let _first = events.chunk().await;
            let sent = Instant::now();
            http.post(format!("{base}/api/v1/ack"))
                .bearer_auth("tok")
                .header("content-type", "application/json")
                .body(format!(r#"{{"by":"Anna {round}"}}"#))
                .send()
                .await
                .expect("ack");
            loop {
                let chunk = events.chunk().await.expect("the stream").expect("an event");
                if String::from_utf8_lossy(&chunk).contains(&format!("Anna {round} is on the way.")) {
                    break;
                }
            }
            page.push(sent.elapsed());
            eprintln!("ladder bench: round {round}: the page shows who");
            tokio::time::sleep(Duration::from_millis(300)).await;
        }
        let _ = child.kill();
        let _ = child.wait();
        println!("ladder on the real clock (steps 2 s apart, {rounds} episode(s), release daemon):");
        support::summary("  alert -> step 2 (nominal 2000 ms)", s2);
        support::summary("  alert -> step 3 (nominal 4000 ms)", s3);
        support::summary("  acknowledgement sent -> the page's event stream shows who", page);
    });
}
