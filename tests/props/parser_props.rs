//! Every parser of outside data, fed arbitrary input: it never panics, and
//! what it refuses it refuses with an error value that names the place.
//! Operator mistakes such as `"t": 1e300` or a config value of `inf` are
//! among the inputs.

use nuni::config::Config;
use proptest::prelude::*;
use std::path::Path;

const SHIPPED: &str = include_str!("../../config.toml");

/// A number as TOML can write it, from the reasonable to the absurd.
fn toml_number() -> impl Strategy<Value = String> {
    prop_oneof![
        (0.0f64..100.0).prop_map(|x| format!("{x:.3}")),
        (-1e6f64..1e6).prop_map(|x| format!("{x:?}")),
        (0u64..u64::MAX).prop_map(|x| x.to_string()),
        Just("1e300".to_owned()),
        Just("-0.0".to_owned()),
        Just("inf".to_owned()),
        Just("nan".to_owned()),
        Just("0".to_owned()),
        Just("9223372036854775807".to_owned()),
    ]
}

/// The shipped config with some numeric values replaced.
fn mutated_config() -> impl Strategy<Value = String> {
    let numeric: Vec<usize> = SHIPPED
        .lines()
        .enumerate()
        .filter(|(_, l)| {
            l.split_once(" = ")
                .is_some_and(|(_, v)| v.trim().parse::<f64>().is_ok())
        })
        .map(|(i, _)| i)
        .collect();
    proptest::collection::vec((proptest::sample::select(numeric), toml_number()), 1..6).prop_map(
        |edits| {
            let mut lines: Vec<String> = SHIPPED.lines().map(str::to_owned).collect();
            for (i, v) in edits {
                let key = lines[i].split_once(" = ").unwrap().0.to_owned();
                lines[i] = format!("{key} = {v}");
            }
            lines.join("\n")
        },
    )
}

/// Everything the daemon derives from a valid config, as `run` derives it.
fn use_config(cfg: &Config) {
    let _ = cfg.controller_config();
    let _ = nuni::alert::target::Policy::from_config(&cfg.alerts);
    let _ = nuni::source::Settings::from_config(&cfg.source, None);
    let _ = nuni::perception::pipeline::Settings::from_config(&cfg.perception);
    let _ = nuni::camera::recipe::Recipes::from_config(&cfg.camera);
}

proptest! {
    #[test]
    fn config_text_never_panics(text in "\\PC{0,300}") {
        match Config::parse(Path::new("x.toml"), &text) {
            Ok(cfg) => use_config(&cfg),
            Err(e) => prop_assert!(e.to_string().starts_with("x.toml")),
        }
    }

    #[test]
    fn a_config_that_validates_can_be_used_without_panicking(text in mutated_config()) {
        match Config::parse(Path::new("nuni.toml"), &text) {
            Ok(cfg) => use_config(&cfg),
            Err(e) => {
                let e = e.to_string();
                prop_assert!(e.starts_with("nuni.toml:"), "{}", e);
            }
        }
    }

    #[test]
    fn event_scripts_never_panic(
        lines in proptest::collection::vec(
            prop_oneof![
                "\\PC{0,60}",
                (toml_number(), prop::sample::select(vec!["cue", "response", "caregiver_ack", "person_present", "deadline_reached"]))
                    .prop_map(|(t, e)| format!(r#"{{"t": {t}, "event": "{e}", "cue": "headache", "path": "pose", "source": "button"}}"#)),
            ],
            0..8,
        )
    ) {
        if let Err(e) = nuni::script::parse("ev.jsonl", &lines.join("\n")) {
            prop_assert!(e.to_string().starts_with("ev.jsonl:"));
        }
    }

    #[test]
    fn keypoints_jsonl_never_panics(
        lines in proptest::collection::vec(
            prop_oneof![
                "\\PC{0,80}",
                (toml_number(), 0usize..20).prop_map(|(t, n)| {
                    let kp = vec!["[1.0, 2.0, 0.9]"; n].join(",");
                    format!(r#"{{"t": {t}, "width": 640, "height": 360, "persons": [{{"bbox": [0, 0, 10, 10], "score": 0.9, "keypoints": [{kp}]}}]}}"#)
                }),
            ],
            0..8,
        )
    ) {
        match nuni::perception::pose::parse_jsonl("kp.jsonl", &lines.join("\n")) {
            Ok(frames) => {
                for f in frames {
                    prop_assert!(f.t.is_finite() && (0.0..=nuni::perception::pose::MAX_T_S).contains(&f.t));
                }
            }
            Err(e) => prop_assert!(e.to_string().starts_with("kp.jsonl:")),
        }
    }

    #[test]
    fn retry_after_never_panics(v in "\\PC{0,40}|[0-9]{1,25}", secs in -10_000_000_000i64..10_000_000_000) {
        let now = chrono::DateTime::from_timestamp(secs, 0).unwrap();
        let _ = nuni::alert::post::parse_retry_after(&v, now);
        if let Some(d) = nuni::alert::post::parse_retry_after(&v, now) {
            // Whatever it says, the policy caps it.
            let p = nuni::alert::target::Policy::from_config(&nuni::config::Config::default().alerts);
            prop_assert!(p.next_delay(1, 0.5, Some(d)) <= std::time::Duration::from_secs(3600));
        }
    }
}

#[test]
fn absurd_times_are_clear_errors() {
    let e = nuni::script::parse("ev.jsonl", r#"{"t": 1e300, "event": "caregiver_ack"}"#)
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("ev.jsonl:1: t = 1000000000")
            && e.ends_with(": must be a number of seconds from 0 to 10000000"),
        "{e}"
    );
    let e = nuni::perception::pose::parse_jsonl(
        "kp.jsonl",
        r#"{"t": 1e300, "width": 640, "height": 360, "persons": []}"#,
    )
    .unwrap_err();
    assert!(e.to_string().starts_with("kp.jsonl:1: t = "), "{e}");
}
