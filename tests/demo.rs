//! The README's run command: the embedded demo, end to end, as a newcomer
//! sees it (no configuration at all).

mod common;

use common::*;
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
    let (child, lines, _, mut seen) = start();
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
