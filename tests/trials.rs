//! The paper's 13 controller trials (Table III) through the real tokio
//! driver, on tokio's paused clock: every timing is asserted exactly.

use nuni::controller::ControllerConfig;
use nuni::trials::{self, Scenario};
use std::time::Duration;

#[tokio::test(start_paused = true)]
async fn all_thirteen_trials_pass_with_exact_nominal_timings() {
    let report = trials::run_all(ControllerConfig::default(), Duration::ZERO).await;
    for t in &report.trials {
        assert!(t.correct, "{}: {:?}", t.name, t.failures);
    }
    assert_eq!((report.correct, report.total), (13, 13));

    let count = |s: Scenario| report.trials.iter().filter(|t| t.scenario == s).count();
    assert_eq!(count(Scenario::ResponseAfterFirstPrompt), 5);
    assert_eq!(count(Scenario::SilenceAfterBothPrompts), 5);
    assert_eq!(count(Scenario::Boundary), 3);

    for t in &report.trials {
        // The first response window opens exactly 2.5 s after every cue.
        assert_eq!(
            t.window_open,
            Some(Duration::from_millis(2500)),
            "{}",
            t.name
        );
        match (t.scenario, t.name.as_str()) {
            (Scenario::ResponseAfterFirstPrompt, _) | (_, "response-in-wait2") => {
                assert_eq!(t.alerts, 0, "{}", t.name);
                // Stand-down at the very instant of the answer.
                assert_eq!(t.standdown, Some(Duration::ZERO), "{}", t.name);
                assert_eq!(t.cue_to_alert, None, "{}", t.name);
            }
            _ => {
                assert_eq!(t.alerts, 1, "{}", t.name);
                assert_eq!(t.cue_to_alert, Some(Duration::from_secs(21)), "{}", t.name);
                assert_eq!(t.standdown, None, "{}", t.name);
            }
        }
    }
    let alert = report.cue_to_alert.as_ref().unwrap();
    assert_eq!((alert.n, alert.min_s, alert.max_s), (7, 21.0, 21.0));
    let table = report.table();
    assert!(table.contains("13/13"), "{table}");
    assert!(table.contains("no duplicates"), "{table}");
}

#[tokio::test(start_paused = true)]
async fn trials_catch_a_controller_that_does_not_suppress_duplicates() {
    // With the cooldown off, the repeat cue inside it is no longer recorded
    // as a suppressed duplicate: that trial, and only that one, must fail.
    let mut cfg = ControllerConfig::default();
    cfg.timings.alert_cooldown = Duration::ZERO;
    let report = trials::run_all(cfg, Duration::ZERO).await;
    let failed: Vec<_> = report
        .trials
        .iter()
        .filter(|t| !t.correct)
        .map(|t| t.name.as_str())
        .collect();
    assert_eq!(failed, ["duplicate-alert-in-cooldown"]);
    assert!(!report.all_correct());
    assert!(
        report
            .table()
            .contains("FAILED duplicate-alert-in-cooldown")
    );
}

#[tokio::test(start_paused = true)]
async fn the_protocol_follows_configured_timings() {
    let mut cfg = ControllerConfig::default();
    cfg.timings.ask = Duration::from_secs(1);
    cfg.timings.wait = Duration::from_secs(4);
    let report = trials::run_all(cfg, Duration::ZERO).await;
    assert!(report.all_correct(), "{}", report.table());
    let alert = report.cue_to_alert.unwrap();
    assert_eq!((alert.min_s, alert.max_s), (10.0, 10.0));
}
