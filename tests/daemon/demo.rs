//! The README's run command: the embedded demo, end to end, as a newcomer
//! sees it (no configuration at all).

use crate::common::*;
use std::process::Stdio;

fn start() -> (
    Daemon,
    std::sync::mpsc::Receiver<String>,
    String,
    Vec<String>,
) {
    let mut child = nuni()
        .args(["--log-format", "json", "run", "--listen", "127.0.0.1:0"])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let lines = stderr_lines(&mut child);
    let mut seen = Vec::new();
    let l = wait_for(&lines, "local API listening", &mut seen);
    let v: serde_json::Value = serde_json::from_str(&l).unwrap();
    let addr = v["address"].as_str().unwrap().to_owned();
    (Daemon(child), lines, addr, seen)
}

#[test]
fn silence_ends_in_one_verified_alert_at_the_demo_caregiver() {
    let (child, lines, addr, mut seen) = start();
    let mode = wait_for(&lines, "nuni is watching", &mut seen);
    assert!(mode.contains("DEMO"), "{mode}");
    wait_for(&lines, "\"cue\":\"staggering\"", &mut seen);
    wait_for(&lines, "\"to\":\"ask2\"", &mut seen);
    let got = wait_for(
        &lines,
        "DEMO CAREGIVER received the alert (signature verified)",
        &mut seen,
    );
    assert!(got.contains("unresolved_distress"), "{got}");

    // /metrics as Prometheus reads it: the project's own parser accepts it,
    // and it counted what just happened.
    let out = std::process::Command::new(python())
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/support/metrics_check.py"
        ))
        .arg(format!("http://{addr}/metrics"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let m: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(
        m["content_type"]
            .as_str()
            .unwrap()
            .starts_with("application/openmetrics-text"),
        "{m}"
    );
    let sample = |k: &str| m["samples"][k].as_f64().unwrap_or(-1.0);
    assert_eq!(sample("nuni_alerts_total{}"), 1.0, "{m}");
    assert_eq!(sample("nuni_transitions_total{to=\"ask1\"}"), 1.0, "{m}");
    assert_eq!(sample("nuni_transitions_total{to=\"privacy\"}"), 0.0, "{m}");
    assert!(sample("nuni_webhook_attempts_total{}") >= 1.0, "{m}");
    assert_eq!(sample("nuni_controller_state{state=\"stay\"}"), 1.0, "{m}");
    // The demo replays keypoints: no model runs, the series is there at 0.
    assert_eq!(
        sample("nuni_inference_seconds_count{model=\"pose\"}"),
        0.0,
        "{m}"
    );
    assert_eq!(sample("nuni_inference_skipped_total{}"), 0.0, "{m}");
    assert_eq!(m["types"]["nuni_inference_rate"], "gauge", "{m}");
    assert_eq!(m["types"]["nuni_inference_seconds"], "histogram", "{m}");
    assert_eq!(m["units"]["nuni_inference_seconds"], "seconds", "{m}");
    assert_eq!(m["types"]["nuni_outbox_backlog"], "gauge", "{m}");
    let mut child = child;
    sigterm(&child.0);
    assert_eq!(child.0.wait().unwrap().code(), Some(0));
    let alerts = seen
        .iter()
        .chain(lines.try_iter().collect::<Vec<_>>().iter())
        .filter(|l| l.contains("ALERT:"))
        .count();
    assert_eq!(alerts, 1);
}

#[test]
fn pressing_im_okay_on_the_page_stands_the_demo_down() {
    let (mut child, lines, addr, mut seen) = start();
    wait_for(&lines, "answer window open", &mut seen);
    // What the page's button does: a POST from this device.
    let out = std::process::Command::new("curl")
        .args(["-s", "-X", "POST", "-d", r#"{"source":"button"}"#])
        .arg(format!("http://{addr}/api/v1/response"))
        .output();
    let answered = match out {
        Ok(o) if o.status.success() => String::from_utf8_lossy(&o.stdout).into_owned(),
        _ => {
            // No curl: speak HTTP by hand.
            use std::io::{Read, Write};
            let mut s = std::net::TcpStream::connect(&addr).unwrap();
            let body = r#"{"source":"button"}"#;
            write!(s, "POST /api/v1/response HTTP/1.1\r\nHost: x\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}", body.len()).unwrap();
            let mut r = String::new();
            s.read_to_string(&mut r).unwrap();
            r
        }
    };
    assert!(answered.contains("\"state\":\"standdown\""), "{answered}");
    wait_for(&lines, "answer accepted", &mut seen);
    wait_for(&lines, "\"to\":\"attend\"", &mut seen);
    sigterm(&child.0);
    assert_eq!(child.0.wait().unwrap().code(), Some(0));
    assert!(!seen.iter().any(|l| l.contains("ALERT:")));
}
