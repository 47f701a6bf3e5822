//! The daemon with a Tapo camera configured: a privacy gesture sent to the
//! running `nuni run` ends with the camera facing the wall and masked, and
//! /healthz and /metrics report the camera.

use std::process::Stdio;
use std::time::Duration;

use crate::common::{self, stderr_lines, wait_for};
use crate::tapo_emu::{Config, Emulator, Login};

const PW: &str = "cloud-Pass-123";

struct Daemon(std::process::Child);

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_daemon_drives_the_camera_and_reports_it() {
    let emu = Emulator::start(Config::new(Login::Tpap, PW)).await;
    emu.dev().presets = vec![
        ("1".into(), "home".into(), 0.0, 0.0),
        ("2".into(), "wall".into(), 170.0, 0.0),
    ];
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("config.toml");
    std::fs::write(
        &cfg,
        format!(
            "[daemon]\nstate_dir = \"{}\"\n\n[api]\nlisten = \"127.0.0.1:0\"\ntoken = {{ value = \"tok\" }}\n\n[controller]\nprivacy_timeout_s = 3\n\n\
             [camera]\nbackend = \"tapo\"\nhost = \"127.0.0.1\"\nport = {}\npassword = {{ env = \"NUNI_TEST_CAMERA_PW\" }}\nstep_pause_s = 0.05\n",
            dir.path().display(),
            emu.port()
        ),
    )
    .unwrap();
    let mut child = common::nuni()
        .args(["--log-format", "json", "run", "--config"])
        .arg(&cfg)
        .env("NUNI_TEST_CAMERA_PW", PW)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let lines = stderr_lines(&mut child);
    let daemon = Daemon(child);
    let mut seen = Vec::new();
    let l = wait_for(&lines, "local API listening", &mut seen);
    let v: serde_json::Value = serde_json::from_str(&l).unwrap();
    let base = format!("http://{}", v["address"].as_str().unwrap());
    let http = reqwest::Client::new();
    // At start the executor turns the camera toward the room (home).
    let end = std::time::Instant::now() + Duration::from_secs(20);
    while !emu
        .dev()
        .calls
        .iter()
        .any(|c| c.method == "motorMoveToPreset")
    {
        assert!(std::time::Instant::now() < end, "never went home at start");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }

    let r = http
        .post(format!("{base}/api/v1/inject"))
        .header("Content-Type", "application/json")
        .bearer_auth("tok")
        .body(r#"{"event":"privacy_gesture"}"#)
        .send()
        .await
        .unwrap();
    assert!(r.status().is_success(), "{:?}", r.text().await);
    let end = std::time::Instant::now() + Duration::from_secs(20);
    while !emu.dev().lens_mask {
        assert!(
            std::time::Instant::now() < end,
            "the lens mask never went on:\n{}",
            seen.join("\n")
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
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
    let end = std::time::Instant::now() + Duration::from_secs(20);
    let health = loop {
        let h: serde_json::Value = http
            .get(format!("{base}/healthz"))
            .send()
            .await
            .unwrap()
            .json_value()
            .await;
        if h["camera"]["ok"] == true && h["camera"]["privacy"] == true {
            break h;
        }
        assert!(
            std::time::Instant::now() < end,
            "camera state never reported: {h}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert_eq!(health["camera"]["behaviour"], "privacy", "{health}");
    let metrics = http
        .get(format!("{base}/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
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
    let end = std::time::Instant::now() + Duration::from_secs(30);
    let health = loop {
        let h: serde_json::Value = http
            .get(format!("{base}/healthz"))
            .send()
            .await
            .unwrap()
            .json_value()
            .await;
        if h["camera"]["ok"] == false {
            break h;
        }
        assert!(
            std::time::Instant::now() < end,
            "camera failure never reported: {h}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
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

trait JsonValue {
    async fn json_value(self) -> serde_json::Value;
}

impl JsonValue for reqwest::Response {
    async fn json_value(self) -> serde_json::Value {
        serde_json::from_str(&self.text().await.unwrap()).unwrap()
    }
}
