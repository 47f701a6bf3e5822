//! The daemon with a Tapo camera configured: a privacy gesture sent to the
//! running `nuni run` ends with the camera facing the wall and masked, and
//! /healthz and /metrics report the camera.

use std::time::Duration;

use crate::common::{self, Daemon, stderr_lines, wait_for};
use crate::tapo_emu::{Config, Emulator, Login};
use crate::until;

const PW: &str = "cloud-Pass-123";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_daemon_drives_the_camera_and_reports_it() {
    let emu = Emulator::start(Config::new(Login::Tpap, PW)).await;
    emu.dev().presets = vec![
        ("1".into(), "home".into(), 0.0, 0.0),
        ("2".into(), "wall".into(), 170.0, 0.0),
    ];
    let dir = tempfile::tempdir().unwrap();
    let (daemon, lines, mut seen, base) = start(
        &dir,
        &emu,
        "[api]\nlisten = \"127.0.0.1:0\"\ntoken = { value = \"tok\" }\n[controller]\nprivacy_timeout_s = 3\n",
        None,
    );
    let http = reqwest::Client::new();
    // At start the executor turns the camera toward the room (home).
    until("home at start", || {
        emu.dev()
            .calls
            .iter()
            .any(|c| c.method == "motorMoveToPreset")
    })
    .await;
    let r = http
        .post(format!("{base}/api/v1/inject"))
        .header("Content-Type", "application/json")
        .bearer_auth("tok")
        .body(r#"{"event":"privacy_gesture"}"#)
        .send()
        .await
        .unwrap();
    assert!(r.status().is_success(), "{:?}", r.text().await);
    until("the lens mask on", || emu.dev().lens_mask).await;
    assert_eq!(emu.dev().pan, 170.0, "facing the wall");
    // Home at start, then the wall, then the mask.
    let moves: Vec<String> = emu
        .dev()
        .calls
        .iter()
        .filter(|c| c.method == "motorMoveToPreset" || c.method == "setLensMaskConfig")
        .map(|c| c.method.clone())
        .collect();
    assert_eq!(
        moves,
        [
            "motorMoveToPreset",
            "motorMoveToPreset",
            "setLensMaskConfig"
        ]
    );

    // The executor records its state after the camera's reply: poll.
    let health = health_until(&http, &base, "camera state", |h| {
        h["camera"]["ok"] == true && h["camera"]["privacy"] == true
    })
    .await;
    assert_eq!(health["camera"]["behaviour"], "privacy", "{health}");
    let metrics = scrape(&http, &base).await;
    assert!(
        metrics.lines().any(|l| l == "nuni_camera_commands_total 3"),
        "{metrics}"
    );
    assert!(
        metrics.lines().any(|l| l == "nuni_camera_failures_total 0"),
        "{metrics}"
    );

    // The camera goes away; the privacy timeout then asks it to unmask
    // and go home, which fails: reported, while the daemon stays healthy.
    drop(emu);
    let health = health_until(&http, &base, "camera failure", |h| {
        h["camera"]["ok"] == false
    })
    .await;
    assert_eq!(health["ok"], true, "{health}");
    assert!(
        health["camera"]["problem"]
            .as_str()
            .is_some_and(|p| !p.is_empty()),
        "{health}"
    );
    wait_for(
        &lines,
        "camera command failed; retrying with backoff",
        &mut seen,
    );
    drop(daemon);
}

/// A panic in the camera executor does not stop the daemon (asking and
/// alerting work without the camera, and a restart would end the episode
/// it is in): it is restarted in place, counted, and drives the camera.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_camera_executor_panic_restarts_it_in_place() {
    let emu = Emulator::start(Config::new(Login::Tpap, PW)).await;
    emu.dev().presets = vec![("1".into(), "home".into(), 0.0, 0.0)];
    let dir = tempfile::tempdir().unwrap();
    // Its first move panics; the next life goes on.
    let (mut daemon, lines, mut seen, base) = start(
        &dir,
        &emu,
        "[api]\nlisten = \"127.0.0.1:0\"\n",
        Some("camera-perform"),
    );
    let died = wait_for(&lines, "worker died; restarting it", &mut seen);
    assert!(died.contains("camera executor"), "{died}");
    assert!(died.contains("injected fault: camera-perform"), "{died}");
    // The new executor carries on with what was asked (home at start).
    until("home after the restart", || {
        emu.dev()
            .calls
            .iter()
            .any(|c| c.method == "motorMoveToPreset")
    })
    .await;
    let http = reqwest::Client::new();
    let health = health_until(&http, &base, "a healthy daemon", |h| h["ok"] == true).await;
    assert_eq!(health["camera"]["behaviour"], "ambient", "{health}");
    let metrics = scrape(&http, &base).await;
    assert!(
        metrics.lines().any(|l| l == "nuni_worker_restarts_total 1"),
        "{metrics}"
    );
    assert_eq!(daemon.0.try_wait().unwrap(), None, "the daemon stopped");
}

/// Polls `/healthz` until `want` holds for its JSON, for up to 30 s.
async fn health_until(
    http: &reqwest::Client,
    base: &str,
    what: &str,
    want: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    let end = std::time::Instant::now() + Duration::from_secs(30);
    loop {
        let h = http
            .get(format!("{base}/healthz"))
            .send()
            .await
            .unwrap()
            .json_value()
            .await;
        if want(&h) {
            return h;
        }
        assert!(
            std::time::Instant::now() < end,
            "{what} never reported: {h}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

trait JsonValue {
    async fn json_value(self) -> serde_json::Value;
}

impl JsonValue for reqwest::Response {
    async fn json_value(self) -> serde_json::Value {
        serde_json::from_str(&self.text().await.unwrap()).unwrap()
    }
}

/// `nuni run` with the Tapo emulator as its camera and `rest` (its [api]
/// and more) in the config, the fault `fault` injected: the daemon, its
/// log lines, the lines seen so far and the API's base URL.
fn start(
    dir: &tempfile::TempDir,
    emu: &Emulator,
    rest: &str,
    fault: Option<&str>,
) -> (
    Daemon,
    std::sync::mpsc::Receiver<String>,
    Vec<String>,
    String,
) {
    let cfg = dir.path().join("config.toml");
    std::fs::write(
        &cfg,
        format!(
            "[daemon]\nstate_dir = \"{}\"\n{rest}\n\
             [camera]\nbackend = \"tapo\"\nhost = \"127.0.0.1\"\nport = {}\npassword = {{ env = \"NUNI_TEST_CAMERA_PW\" }}\nstep_pause_s = 0.05\n",
            dir.path().display(),
            emu.port()
        ),
    )
    .unwrap();
    let mut cmd = common::json_daemon(&cfg);
    cmd.env("NUNI_TEST_CAMERA_PW", PW);
    if let Some(f) = fault {
        cmd.env("NUNI_FAULT", f);
    }
    let mut child = cmd.spawn().unwrap();
    let lines = stderr_lines(&mut child);
    let daemon = Daemon(child);
    let mut seen = Vec::new();
    let l = wait_for(&lines, "local API listening", &mut seen);
    let v: serde_json::Value = serde_json::from_str(&l).unwrap();
    let base = format!("http://{}", v["address"].as_str().unwrap());
    (daemon, lines, seen, base)
}

/// `GET /metrics`, as text.
async fn scrape(http: &reqwest::Client, base: &str) -> String {
    let resp = http.get(format!("{base}/metrics")).send().await.unwrap();
    resp.text().await.unwrap()
}
