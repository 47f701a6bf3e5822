use super::*;
use crate::perception::pose::PoseFrame;

/// A person who stands, then from `fall_at` tilts to the floor in 0.8 s
/// (never, for `None`), at 15 fps, for `secs`.
fn clip(secs: f64, fall_at: Option<f64>) -> Vec<PoseFrame> {
    (0..(secs * 15.0) as usize)
        .map(|i| {
            let t = i as f64 / 15.0;
            let deg = fall_at.map_or(0.0, |f| 90.0 * ((t - f) / 0.8).clamp(0.0, 1.0));
            PoseFrame {
                t,
                width: 640,
                height: 360,
                persons: vec![crate::demo::pose(320.0, deg, 0.0)],
            }
        })
        .collect()
}

fn label(path: &str, label: Label, onset: Option<f64>) -> ClipLabel {
    ClipLabel {
        path: path.into(),
        label,
        onset_s: onset,
        end_s: onset.map(|o| o + 0.8),
        duration_s: None,
        view: Some("test".into()),
        notes: String::new(),
    }
}

fn run(l: &ClipLabel, frames: &[PoseFrame]) -> ClipResult {
    let cfg = Config::default();
    let pl = crate::perception::build::pipeline(&cfg, None).unwrap();
    evaluate(&cfg, pl, l, frames).unwrap()
}

#[test]
fn a_fall_is_asked_about_with_its_latency_from_the_onset() {
    let r = run(
        &label("fall.jsonl", Label::Fall, Some(2.0)),
        &clip(8.0, Some(2.0)),
    );
    assert_eq!(r.frames, 120);
    let first = r
        .cues
        .iter()
        .find(|c| c.cue == Cue::PossibleCollapse)
        .unwrap();
    let asked = r.asked_at.expect("a question");
    assert!(
        (asked - first.t).abs() < 1e-9,
        "asked at the cue: {asked} vs {}",
        first.t
    );
    let lat = r.latency_s.unwrap();
    assert!((0.0..2.0).contains(&lat), "latency {lat}");
    assert!(r.correct());
}

#[test]
fn standing_still_is_not_asked_about_and_counts_as_correct_daily_life() {
    let r = run(&label("still.jsonl", Label::Normal, None), &clip(8.0, None));
    assert!(r.cues.is_empty(), "{:?}", r.cues);
    assert_eq!((r.asked_at, r.latency_s), (None, None));
    assert!(r.correct());
    // The same poses labelled as a fall are a silent miss.
    let miss = run(
        &label("still.jsonl", Label::Fall, Some(1.0)),
        &clip(8.0, None),
    );
    assert!(!miss.correct());
}

#[test]
fn totals_count_as_table_one_and_thresholds_say_what_failed() {
    let results = vec![
        run(&label("a", Label::Fall, Some(2.0)), &clip(8.0, Some(2.0))),
        run(&label("b", Label::Fall, Some(1.0)), &clip(8.0, None)),
        // A daily-life clip that gets a question: someone lying down fast.
        run(&label("c", Label::Normal, None), &clip(8.0, Some(3.0))),
        run(&label("d", Label::Normal, None), &clip(8.0, None)),
    ];
    let t = totals(&results);
    assert_eq!((t.falls, t.triggers, t.silent_misses), (2, 1, 1));
    assert_eq!(
        (t.daily_life, t.unnecessary, t.palm_on_daily_life),
        (2, 1, 0)
    );
    let collapse = &t.cues["possible_collapse"];
    assert_eq!((collapse.expected, collapse.unexpected), (1, 1));
    // Falls: 1 of 2 right; daily life: 1 of 2 right.
    assert!((t.macro_recall - 0.5).abs() < 1e-9, "{}", t.macro_recall);
    assert_eq!(t.median_latency_s, t.worst_latency_s);
    let v = &t.by_view["test"];
    assert_eq!(
        (v.falls, v.triggers, v.daily_life, v.unnecessary),
        (2, 1, 2, 1)
    );

    let ok = Thresholds {
        min_triggers: Some(1),
        max_unnecessary: Some(1),
        ..Thresholds::default()
    };
    assert!(ok.failures(&t).is_empty());
    let strict = Thresholds::parse(
        "th.toml",
        "min_triggers = 2\nmax_unnecessary = 0\nmax_median_latency_s = 0.01\n",
    )
    .unwrap();
    assert_eq!(
        strict.failures(&t)[..2],
        [
            "question triggers: 1, needs at least 2".to_owned(),
            "unnecessary questions: 1, allows at most 0".to_owned()
        ]
    );
    assert!(strict.failures(&t)[2].starts_with("median latency: "));
    // A flag wins over the file.
    let merged = Thresholds {
        min_triggers: Some(1),
        ..Thresholds::default()
    }
    .or(strict);
    assert_eq!(merged.min_triggers, Some(1));
    assert_eq!(merged.max_unnecessary, Some(0));

    let text = render(&results, &t);
    assert!(
        text.contains("question triggers     1/2 falls   (silent misses 1)"),
        "{text}"
    );
    assert!(
        text.contains("unnecessary questions 1/2 daily-life clips"),
        "{text}"
    );
}

#[test]
fn labels_files_are_checked_with_the_clip_named() {
    let ok = Labels::parse(
        "l.toml",
        "[[clip]]\npath = \"a.mp4\"\nlabel = \"fall\"\nonset_s = 1.0\nend_s = 1.5\nnotes = \"x\"\n",
    )
    .unwrap();
    assert_eq!(ok.clip[0].label, Label::Fall);
    for (text, want) in [
        (
            "[[clip]]\npath = \"a.mp4\"\nlabel = \"fall\"\n",
            "clip 1 (a.mp4): a fall needs onset_s",
        ),
        (
            "[[clip]]\npath = \"a.mp4\"\nlabel = \"normal\"\nonset_s = 2.0\nend_s = 1.0\n",
            "clip 1 (a.mp4): end_s is before onset_s",
        ),
        (
            "[[clip]]\npath = \"a.mp4\"\nlabel = \"slip\"\n",
            "unknown variant `slip`",
        ),
        (
            "[[clip]]\npath = \"a.mp4\"\nlabel = \"fall\"\nonset = 1\n",
            "unknown field `onset`",
        ),
        ("", "no [[clip]] in it"),
    ] {
        let e = Labels::parse("l.toml", text).unwrap_err().to_string();
        assert!(e.starts_with("l.toml: ") && e.contains(want), "{e}");
    }
}
