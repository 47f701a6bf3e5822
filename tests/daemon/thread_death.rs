//! A thread the daemon cannot watch without never dies silently: a panic in
//! the source or the perception thread stops the daemon with a line that
//! says what died and a non-zero exit, so systemd (`Restart=on-failure`)
//! starts it afresh. Faults are injected through `NUNI_FAULT`, which only
//! debug builds read.

use crate::common::*;

/// Asserts the run ended with exit 1 and a line naming what died.
fn assert_died(code: Option<i32>, lines: &[String], what: &str) {
    assert_eq!(code, Some(1), "{}", lines.join("\n"));
    let died = lines
        .iter()
        .find(|l| l.contains("nuni cannot watch without it"))
        .unwrap();
    assert!(died.contains(what), "{died}");
}

fn run_until_exit(cfg: &std::path::Path, fault: &str) -> (Option<i32>, Vec<String>) {
    let mut child = json_daemon(cfg).env("NUNI_FAULT", fault).spawn().unwrap();
    let lines = stderr_lines(&mut child);
    let mut seen = Vec::new();
    wait_for(&lines, "nuni cannot watch without it", &mut seen);
    let mut child = Daemon(child);
    let code = child.0.wait().unwrap().code();
    seen.extend(lines.try_iter());
    (code, seen)
}

#[test]
fn a_perception_thread_panic_stops_the_daemon_non_zero_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let kp = dir.path().join("still.jsonl");
    let frame = nuni::perception::pose::PoseFrame {
        t: 0.0,
        width: 640,
        height: 360,
        persons: vec![nuni::demo::pose(320.0, 0.0, 0.0)],
        camera: None,
    };
    std::fs::write(&kp, serde_json::to_string(&frame).unwrap() + "\n").unwrap();
    let cfg = crate::common::daemon_config(
        dir.path(),
        &format!("[source]\nurl = \"{}\"\n", kp.display()),
    );
    let (code, lines) = run_until_exit(&cfg, "perception-frame");
    assert_died(
        code,
        &lines,
        "the perception thread died (panicked: injected fault: perception-frame)",
    );
    assert!(lines.iter().any(|l| l.contains("shutdown complete")));
}

#[test]
fn a_source_thread_panic_stops_the_daemon_non_zero_naming_it() {
    let video = test_video("testsrc-640x360-h264-2s.mp4", "libx264", 2);
    let dir = tempfile::tempdir().unwrap();
    let cfg = video_config(dir.path(), &video);
    let (code, lines) = run_until_exit(&cfg, "source-frame");
    assert_died(
        code,
        &lines,
        "the source thread died (panicked: injected fault: source-frame)",
    );
}
