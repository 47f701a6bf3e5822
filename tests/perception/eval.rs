//! `nuni eval` as an installer runs it: a labels file of the project's own
//! material (synthetic keypoint scripts and a video rendered here), the
//! table, the JSON, the keypoint cache, and thresholds that fail the run.

use crate::common::*;
use std::path::Path;

fn eval(args: &[&str]) -> std::process::Output {
    nuni().arg("eval").args(args).output().unwrap()
}

/// `LABELS --config CFG --cache CACHE`.
fn with_cache(labels: &Path, cfg: &Path, cache: &Path) -> [String; 5] {
    let s = |p: &Path| p.display().to_string();
    [
        s(labels),
        "--config".into(),
        s(cfg),
        "--cache".into(),
        s(cache),
    ]
}

fn setup(dir: &Path, video: Option<&Path>) -> std::path::PathBuf {
    std::fs::write(dir.join("fall.jsonl"), person_jsonl(8.0, Some(2.0))).unwrap();
    std::fs::write(dir.join("still.jsonl"), person_jsonl(8.0, None)).unwrap();
    let mut labels = String::from(
        "[[clip]]\npath = \"fall.jsonl\"\nlabel = \"fall\"\nonset_s = 2.0\nend_s = 2.8\nnotes = \"falls sideways\"\n\n\
         [[clip]]\npath = \"still.jsonl\"\nlabel = \"normal\"\n",
    );
    if let Some(v) = video {
        labels.push_str(&format!(
            "\n[[clip]]\npath = \"{}\"\nlabel = \"normal\"\nnotes = \"a test pattern: nobody\"\n",
            v.display()
        ));
    }
    let p = dir.join("labels.toml");
    std::fs::write(&p, labels).unwrap();
    p
}

#[test]
fn eval_prints_table_one_for_keypoint_clips() {
    let dir = tempfile::tempdir().unwrap();
    let labels = setup(dir.path(), None);
    let out = eval(&[labels.to_str().unwrap(), "--no-cache"]);
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(
        stdout.contains("question triggers     1/1 falls   (silent misses 0)"),
        "{stdout}"
    );
    assert!(
        stdout.contains("unnecessary questions 0/1 daily-life clips"),
        "{stdout}"
    );
    let fall = stdout
        .lines()
        .find(|l| l.starts_with("fall.jsonl"))
        .unwrap();
    assert!(fall.contains("possible_collapse@"), "{fall}");
    assert!(fall.contains(" yes "), "{fall}");
    assert!(
        stderr.contains("[1/2] fall.jsonl: 120 frames (keypoints"),
        "{stderr}"
    );

    let out = eval(&[labels.to_str().unwrap(), "--no-cache", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["totals"]["triggers"], 1);
    assert_eq!(v["totals"]["unnecessary"], 0);
    assert_eq!(v["clips"][0]["label"], "fall");
    assert!(v["clips"][0]["latency_s"].as_f64().unwrap() < 2.0);
    assert_eq!(v["clips"][1]["asked_at"], serde_json::Value::Null);
}

#[test]
fn thresholds_that_are_not_met_fail_the_run_and_say_which() {
    let dir = tempfile::tempdir().unwrap();
    let labels = setup(dir.path(), None);
    let th = dir.path().join("th.toml");
    std::fs::write(&th, "min_triggers = 1\nmax_unnecessary = 0\n").unwrap();
    let met = eval(&[
        labels.to_str().unwrap(),
        "--no-cache",
        "--thresholds",
        th.to_str().unwrap(),
    ]);
    assert_eq!(met.status.code(), Some(0));
    // A flag wins over the file.
    let out = eval(&[
        labels.to_str().unwrap(),
        "--no-cache",
        "--thresholds",
        th.to_str().unwrap(),
        "--min-triggers",
        "2",
        "--max-median-latency-s",
        "0.001",
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("nuni eval: below threshold: question triggers: 1, needs at least 2"),
        "{err}"
    );
    assert!(
        err.contains("nuni eval: below threshold: median latency: "),
        "{err}"
    );
    // A bad labels file names itself.
    std::fs::write(
        dir.path().join("bad.toml"),
        "[[clip]]\npath = \"x.mp4\"\nlabel = \"fall\"\n",
    )
    .unwrap();
    let out = eval(&[dir.path().join("bad.toml").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&out.stderr)
            .contains("bad.toml: clip 1 (x.mp4): a fall needs onset_s")
    );
}

#[test]
fn a_video_goes_through_the_pose_model_once_then_comes_from_the_cache() {
    let video = test_video("testsrc-640x360-h264-2s.mp4", "libx264", 2);
    let dir = tempfile::tempdir().unwrap();
    let labels = setup(dir.path(), Some(&video));
    let cfg = dir.path().join("nuni.toml");
    std::fs::write(
        &cfg,
        format!(
            "[inference]\npose_model = \"{}/models/yolo11n-pose.onnx\"\nproviders = [\"cpu\"]\n",
            env!("CARGO_MANIFEST_DIR")
        ),
    )
    .unwrap();
    let cache = dir.path().join("cache");
    let args = with_cache(&labels, &cfg, &cache);
    let args = args.each_ref().map(String::as_str);
    let first = eval(&args);
    let err = String::from_utf8_lossy(&first.stderr);
    assert_eq!(first.status.code(), Some(0), "{err}");
    let name = video.display().to_string();
    assert!(
        err.contains(&format!("[3/3] {name}: 30 frames (extracted")),
        "{err}"
    );
    let entries: Vec<_> = std::fs::read_dir(&cache).unwrap().collect();
    assert_eq!(entries.len(), 1, "one cache entry per video and model");

    let second = eval(&args);
    let err = String::from_utf8_lossy(&second.stderr);
    assert!(
        err.contains(&format!("[3/3] {name}: 30 frames (cached")),
        "{err}"
    );
    // The same figures either way.
    assert_eq!(first.stdout, second.stdout);
    let table = String::from_utf8_lossy(&second.stdout);
    assert!(
        table.contains("unnecessary questions 0/2 daily-life clips"),
        "{table}"
    );
}

#[test]
fn a_carer_moving_about_snoozes_the_question_and_a_still_visitor_does_not() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // From 0.5 s a carer paces between x = 40 and 200 (40 px/s), left of
    // the resident; a visitor sits still at x = 120. The resident falls at 6 s.
    let pacing = |t: f64| {
        (t >= 0.5).then(|| {
            let leg = ((t - 0.5) * 40.0) % 320.0;
            40.0 + if leg < 160.0 { leg } else { 320.0 - leg }
        })
    };
    std::fs::write(d.join("carer.jsonl"), scene_jsonl(10.0, Some(6.0), pacing)).unwrap();
    std::fs::write(
        d.join("visitor.jsonl"),
        scene_jsonl(10.0, Some(6.0), |t| (t >= 0.5).then_some(120.0)),
    )
    .unwrap();
    let labels = d.join("labels.toml");
    std::fs::write(
        &labels,
        "[[clip]]\npath = \"carer.jsonl\"\nlabel = \"fall\"\nonset_s = 6.0\n\n\
         [[clip]]\npath = \"visitor.jsonl\"\nlabel = \"fall\"\nonset_s = 6.0\n",
    )
    .unwrap();
    let out = eval(&[labels.to_str().unwrap(), "--no-cache", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let (carer, visitor) = (&v["clips"][0], &v["clips"][1]);
    assert_eq!(carer["asked_at"], serde_json::Value::Null, "{carer}");
    assert!(carer["snoozed"].as_u64().unwrap() >= 1, "{carer}");
    let from = carer["company"][0][0].as_f64().unwrap();
    assert!((3.5..4.5).contains(&from), "{carer}");
    assert!(visitor["asked_at"].as_f64().unwrap() > 6.0, "{visitor}");
    assert_eq!(visitor["company"], serde_json::json!([]), "{visitor}");
    let table = eval(&[labels.to_str().unwrap(), "--no-cache"]);
    let table = String::from_utf8_lossy(&table.stdout);
    let line = table
        .lines()
        .find(|l| l.starts_with("carer.jsonl"))
        .unwrap();
    assert!(line.contains("[company 3."), "{line}");
    assert!(line.contains("cue(s) snoozed]"), "{line}");

    // With the snooze off, the carer's presence changes nothing.
    let cfg = d.join("nuni.toml");
    std::fs::write(&cfg, "[perception]\ncompany_snooze = false\n").unwrap();
    let out = eval(&[
        labels.to_str().unwrap(),
        "--no-cache",
        "--json",
        "--config",
        cfg.to_str().unwrap(),
    ]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["clips"][0]["asked_at"].as_f64().unwrap() > 6.0, "{v}");
    assert_eq!(v["totals"]["triggers"], 2);
}

#[test]
fn with_the_rgb_path_on_eval_reports_each_path_and_both() {
    // The keypoint clips (pose path only: no pixels) and a real person on
    // video, labelled daily life, beside a video model that always says
    // "possible_collapse": the RGB path's unnecessary question, and only
    // its.
    let dir = tempfile::tempdir().unwrap();
    let video = person_video(dir.path(), 4);
    let labels = setup(dir.path(), Some(&video));
    let cfg = dir.path().join("nuni.toml");
    std::fs::write(
        &cfg,
        format!(
            "[inference]\npose_model = \"{root}/models/yolo11n-pose.onnx\"\nproviders = [\"cpu\"]\n\
             [rgb]\nmodel = \"{root}/tests/fixtures/rgb-constant.onnx\"\nframes = 4\nspan_frames = 8\n\
             stride_frames = 4\nsize = 32\nlabels = [\"normal\", \"possible_collapse\"]\nconfirmations = 2\n",
            root = env!("CARGO_MANIFEST_DIR")
        ),
    )
    .unwrap();
    let cache = dir.path().join("cache");
    let args = with_cache(&labels, &cfg, &cache);
    let args = args.each_ref().map(String::as_str);
    let first = eval(&args);
    let (table, err) = (
        String::from_utf8_lossy(&first.stdout),
        String::from_utf8_lossy(&first.stderr),
    );
    // 60 frames: the first clip at the 8th frame, then every 4th.
    assert!(
        err.contains("[3/3]") && err.contains("14 rgb clips scored"),
        "{err}"
    );
    let row = |name: &str| {
        table
            .lines()
            .find(|l| l.split_whitespace().next() == Some(name))
            .map(|l| l.split_whitespace().skip(1).collect::<Vec<_>>())
            .unwrap_or_else(|| panic!("no {name} row in\n{table}"))
    };
    assert_eq!(row("pose"), ["1/1", "0/2", "0/0"], "{table}");
    assert_eq!(row("rgb"), ["0/0", "1/1", "0/0"], "{table}");
    assert_eq!(row("both"), ["1/1", "1/2", "0/0"], "{table}");
    let video_row = table
        .lines()
        .find(|l| l.starts_with(&video.display().to_string()))
        .unwrap();
    assert!(
        video_row.contains("possible_collapse@") && video_row.contains("/rgb"),
        "{video_row}"
    );
    // Scored once: the second run reads the model's outputs from the cache.
    let second = eval(&args);
    assert!(String::from_utf8_lossy(&second.stderr).contains("14 rgb clips cached"));
    assert_eq!(first.stdout, second.stdout);
}
