//! The daemon with perception in the loop: a keypoints JSONL source (a
//! person stands, falls, and stays silent) through the real pipeline and
//! controller to one alert; and a real video through the real pose model.

use crate::common::*;
use std::process::Stdio;

/// A standing person who falls at 2 s and lies still.
fn fall_jsonl(secs: f64) -> String {
    person_jsonl(secs, Some(2.0))
}

#[test]
fn a_fall_in_keypoints_reaches_the_controller_and_ends_in_one_alert() {
    let dir = tempfile::tempdir().unwrap();
    let kp = dir.path().join("fall.jsonl");
    std::fs::write(&kp, fall_jsonl(8.0)).unwrap();
    // replay: the same pipeline, cues on stdout.
    let out = succeeds(nuni().args(["replay", kp.to_str().unwrap()]));
    let cues: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(cues.len(), 1, "{cues:?}");
    assert_eq!(
        (cues[0]["cue"].as_str(), cues[0]["path"].as_str()),
        (Some("possible_collapse"), Some("pose"))
    );

    let cfg = crate::common::daemon_config(
        dir.path(),
        &format!(
            "[source]\nurl = \"{}\"\n[controller]\nask_s = 0.2\nwait_s = 0.4\n",
            kp.display()
        ),
    );
    let mut child = json_daemon(&cfg).spawn().unwrap();
    let lines = stderr_lines(&mut child);
    let mut seen = Vec::new();
    wait_for(&lines, "\"to\":\"attend\"", &mut seen);
    wait_for(&lines, "\"to\":\"ask1\"", &mut seen);
    let alert = wait_for(&lines, "ALERT: unresolved distress", &mut seen);
    assert!(
        alert.contains("\"cue\":\"possible_collapse\"") && alert.contains("\"path\":\"pose\""),
        "{alert}"
    );
    wait_for(&lines, "\"to\":\"stay\"", &mut seen);
    sigterm(&child);
    assert_eq!(child.wait().unwrap().code(), Some(0));
    let rest: Vec<String> = lines.try_iter().collect();
    assert_eq!(
        seen.iter()
            .chain(&rest)
            .filter(|l| l.contains("ALERT"))
            .count(),
        1
    );
}

#[test]
fn a_video_runs_through_the_real_pose_model_in_the_daemon() {
    let video = test_video("testsrc-640x360-h264-2s.mp4", "libx264", 2);
    let dir = tempfile::tempdir().unwrap();
    let cfg = video_config(dir.path(), &video);
    let mut child = json_daemon(&cfg).spawn().unwrap();
    let lines = stderr_lines(&mut child);
    let mut seen = Vec::new();
    let loaded = wait_for(&lines, "model loaded", &mut seen);
    assert!(loaded.contains("\"provider\":\"Cpu\""), "{loaded}");
    wait_for(&lines, "first frame through the pose path", &mut seen);
    wait_for(&lines, "perception stopped", &mut seen);
    sigterm(&child);
    assert_eq!(child.wait().unwrap().code(), Some(0));
}

#[test]
fn the_daemon_keeps_the_floor_it_learned_and_knows_it_after_a_restart() {
    // Pedestrians standing in a real photograph, through the real pose
    // model: where their feet are is the floor.
    let dir = tempfile::tempdir().unwrap();
    let video = crate::common::still_video(dir.path(), "vtest-510.png", 2);
    let cfg = video_config(dir.path(), &video);
    let floor = dir.path().join("state/floor.json");
    let run = |expect: &str| {
        let mut child = json_daemon(&cfg).spawn().unwrap();
        let lines = stderr_lines(&mut child);
        let mut seen = Vec::new();
        let line = wait_for(&lines, expect, &mut seen);
        wait_for(&lines, "perception stopped", &mut seen);
        sigterm(&child);
        assert_eq!(child.wait().unwrap().code(), Some(0));
        line
    };
    run("first frame through the pose path");
    let text = std::fs::read_to_string(&floor).expect("the floor is kept in the state directory");
    let prints: Vec<serde_json::Value> = serde_json::from_str(&text).unwrap();
    assert!(!prints.is_empty(), "{text}");
    for p in &prints {
        // Home-view units: 1000 per frame height, the feet low in it.
        let (y, h) = (p["y"].as_f64().unwrap(), p["height"].as_f64().unwrap());
        assert!(h > 50.0 && h <= 1000.0 && y > h * 0.5 && y <= 1100.0, "{p}");
    }
    // Restarted, it starts from that floor.
    let loaded = run("floor loaded");
    assert!(
        loaded.contains(&format!("\"footprints\":{}", prints.len())),
        "{loaded}"
    );
}

#[test]
fn a_missing_pose_model_stops_the_start_with_a_clear_message() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = crate::common::daemon_config(
        dir.path(),
        "[source]\nurl = \"rtsp://127.0.0.1:9/stream2\"\n[inference]\npose_model = \"/nonexistent/pose.onnx\"\n",
    );
    fails_with(
        nuni().args(["run", "--config", cfg.to_str().unwrap()]),
        1,
        "/nonexistent/pose.onnx: cannot load the model: no such file",
    );
}

#[test]
fn prompts_are_spoken_by_the_speech_engine_when_speech_is_on() {
    // A missing engine fails here with the hint, not as a missing WAV later.
    let v = std::process::Command::new("espeak-ng")
        .arg("--version")
        .output()
        .expect("espeak-ng not found: run scripts/setup");
    assert!(v.status.success(), "espeak-ng --version failed");
    let dir = tempfile::tempdir().unwrap();
    let wav = dir.path().join("said.wav");
    let cfg = crate::common::daemon_config(
        dir.path(),
        &format!(
            "[display]\nspeech = true\nspeech_command = [\"espeak-ng\", \"-w\", \"{}\"]\n",
            wav.display()
        ),
    );
    let ev = dir.path().join("ev.jsonl");
    std::fs::write(
        &ev,
        "{\"t\": 0, \"event\": \"cue\", \"cue\": \"headache\", \"path\": \"injected\"}\n",
    )
    .unwrap();
    let mut child = nuni()
        .args([
            "run",
            "--config",
            cfg.to_str().unwrap(),
            "--events",
            ev.to_str().unwrap(),
        ])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Real espeak-ng renders "Are you okay?" to a WAV file; read it once
    // it has stopped growing (espeak-ng writes it as it speaks).
    let mut last = 0;
    let bytes = eventually("the spoken prompt", || {
        let b = std::fs::read(&wav)
            .ok()
            .filter(|b| b.len() > 4_000 && b.starts_with(b"RIFF"))?;
        let settled = b.len() == last;
        last = b.len();
        std::thread::sleep(std::time::Duration::from_millis(150));
        settled.then_some(b)
    });
    assert_eq!(&bytes[8..12], b"WAVE");
    // A plausible length for "Are you okay?" at 140 words a minute:
    // bytes of audio over bytes per second (from the header).
    let u32_at = |i: usize| u32::from_le_bytes(bytes[i..i + 4].try_into().unwrap());
    let byte_rate = u32_at(28) as f64;
    let data = bytes
        .windows(4)
        .position(|w| w == b"data")
        .expect("no data chunk");
    let secs = u32_at(data + 4).min((bytes.len() - data - 8) as u32) as f64 / byte_rate;
    assert!(
        (0.5..4.0).contains(&secs),
        "spoken prompt lasts {secs:.2} s"
    );
    sigterm(&child);
    assert_eq!(child.wait().unwrap().code(), Some(0));
}
