//! The paper's controller protocol (Table III) as runnable trials.
//!
//! Each trial spawns its own real tokio [`driver`](crate::controller::driver),
//! injects events at scheduled offsets, and watches the actions come out,
//! stamping each with the time it was *received*, the way an outside
//! observer (the paper's ROS logger) would. `nuni trials` runs them on the
//! real clock; `tests/trials.rs` runs the very same code with tokio's clock
//! paused and asserts the nominal timings exactly.

use crate::clock::TokioClock;
use crate::controller::driver;
use crate::controller::{
    Action, ControllerConfig, Event, RecordKind, ResponseSource, State, Timings,
};
use crate::cue::{CuePath, DistressCue};
use chrono::{TimeZone, Utc};
use serde::Serialize;
use std::fmt::Write as _;
use std::sync::Arc;
use std::time::Duration;
use tokio::task::JoinSet;
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Scenario {
    ResponseAfterFirstPrompt,
    SilenceAfterBothPrompts,
    Boundary,
}

impl Scenario {
    pub fn title(self) -> &'static str {
        match self {
            Scenario::ResponseAfterFirstPrompt => "Response after first prompt",
            Scenario::SilenceAfterBothPrompts => "Silence after both prompts",
            Scenario::Boundary => "Boundary conditions",
        }
    }
}

/// A record the trial must see (matched on its kind's shape).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum MustRecord {
    ResponseIgnoredIn(State),
    DuplicateSuppressed,
}

#[derive(Debug, Clone)]
pub struct Trial {
    pub name: String,
    pub scenario: Scenario,
    steps: Vec<(Duration, Event)>,
    /// Index into `steps` of the answer that should be accepted, if any.
    valid_response: Option<usize>,
    end: Duration,
    states: Vec<State>,
    alerts: usize,
    records: Vec<MustRecord>,
}

/// The 13 trials, with offsets derived from the timings so that they stay
/// meaningful if `--config` changes them.
pub fn protocol(cfg: &ControllerConfig) -> Vec<Trial> {
    let t = cfg.timings;
    let alert_at = 2 * (t.ask + t.wait);
    let escalation = vec![
        State::Ask1,
        State::Wait1,
        State::Ask2,
        State::Wait2,
        State::Stay,
        State::Idle,
    ];
    let cue = |i: usize| Event::Cue {
        cue: DistressCue::ALL[i % 4],
        path: if i % 2 == 0 {
            CuePath::Pose
        } else {
            CuePath::Rgb
        },
    };
    let answer = |source| Event::Response { source };
    let sources = [
        ResponseSource::Button,
        ResponseSource::Api,
        ResponseSource::Waving,
        ResponseSource::Button,
        ResponseSource::Api,
    ];
    let mut trials = Vec::new();
    for (i, source) in sources.into_iter().enumerate() {
        // Spread across the first window: 10 %, 30 %, ... 90 % of it.
        let at = t.ask + t.wait.mul_f64(0.1 + 0.2 * i as f64);
        trials.push(Trial {
            name: format!("response-{}", i + 1),
            scenario: Scenario::ResponseAfterFirstPrompt,
            steps: vec![(Duration::ZERO, cue(i)), (at, answer(source))],
            valid_response: Some(1),
            end: at + t.standdown + Duration::from_millis(500),
            states: vec![State::Ask1, State::Wait1, State::Standdown, State::Idle],
            alerts: 0,
            records: vec![],
        });
    }
    for i in 0..5 {
        let ack = alert_at + Duration::from_secs(1);
        trials.push(Trial {
            name: format!("silence-{}", i + 1),
            scenario: Scenario::SilenceAfterBothPrompts,
            steps: vec![(Duration::ZERO, cue(i + 1)), (ack, Event::CaregiverAck)],
            valid_response: None,
            end: ack + Duration::from_millis(500),
            states: escalation.clone(),
            alerts: 1,
            records: vec![],
        });
    }
    let ack = alert_at + Duration::from_secs(1);
    trials.push(Trial {
        name: "early-response-in-ask1".into(),
        scenario: Scenario::Boundary,
        steps: vec![
            (Duration::ZERO, cue(0)),
            (t.ask.mul_f64(0.4), answer(ResponseSource::Button)),
            (ack, Event::CaregiverAck),
        ],
        valid_response: None,
        end: ack + Duration::from_millis(500),
        states: escalation.clone(),
        alerts: 1,
        records: vec![MustRecord::ResponseIgnoredIn(State::Ask1)],
    });
    let in_wait2 = 2 * t.ask + t.wait + t.wait / 4;
    trials.push(Trial {
        name: "response-in-wait2".into(),
        scenario: Scenario::Boundary,
        steps: vec![
            (Duration::ZERO, cue(1)),
            (in_wait2, answer(ResponseSource::Button)),
        ],
        valid_response: Some(1),
        end: in_wait2 + t.standdown + Duration::from_millis(500),
        states: vec![
            State::Ask1,
            State::Wait1,
            State::Ask2,
            State::Wait2,
            State::Standdown,
            State::Idle,
        ],
        alerts: 0,
        records: vec![],
    });
    let repeat = alert_at + t.alert_cooldown / 5;
    let ack = repeat + Duration::from_secs(1);
    trials.push(Trial {
        name: "duplicate-alert-in-cooldown".into(),
        scenario: Scenario::Boundary,
        steps: vec![
            (Duration::ZERO, cue(2)),
            (repeat, cue(2)),
            (ack, Event::CaregiverAck),
        ],
        valid_response: None,
        end: ack + Duration::from_millis(500),
        states: escalation,
        alerts: 1,
        records: vec![MustRecord::DuplicateSuppressed],
    });
    trials
}

#[derive(Debug, Clone, Serialize)]
pub struct TrialResult {
    pub name: String,
    pub scenario: Scenario,
    pub correct: bool,
    pub failures: Vec<String>,
    pub alerts: usize,
    pub states: Vec<State>,
    /// Cue injected → `Wait1` observed.
    #[serde(serialize_with = "secs_opt")]
    pub window_open: Option<Duration>,
    /// Valid answer injected → `Standdown` observed.
    #[serde(serialize_with = "secs_opt")]
    pub standdown: Option<Duration>,
    /// Cue injected → alert observed.
    #[serde(serialize_with = "secs_opt")]
    pub cue_to_alert: Option<Duration>,
}

fn secs_opt<S: serde::Serializer>(d: &Option<Duration>, s: S) -> Result<S::Ok, S::Error> {
    match d {
        Some(d) => s.serialize_some(&d.as_secs_f64()),
        None => s.serialize_none(),
    }
}

/// Runs one trial to its end. `tolerance` is how late (never early) an
/// observed timing may be and still count as correct.
pub async fn run_trial(trial: Trial, cfg: ControllerConfig, tolerance: Duration) -> TrialResult {
    let timings = cfg.timings;
    let played = play(&trial, cfg).await;
    judge(trial, played, timings, tolerance)
}

/// What a trial's run showed: every action as it left the controller, when
/// each step went in, and the controller as it ended (`None`: it panicked).
struct Played {
    seen: Vec<(Instant, Action)>,
    injected: Vec<Instant>,
    controller: Option<crate::controller::Controller>,
}

/// The trial's steps into a fresh controller at their offsets, on tokio's
/// (paused) clock, until its end.
async fn play(trial: &Trial, cfg: ControllerConfig) -> Played {
    let shutdown = CancellationToken::new();
    let wall = Arc::new(TokioClock::new(
        Utc.with_ymd_and_hms(2026, 1, 1, 3, 0, 0).unwrap(),
    ));
    let driver::Spawned {
        handle,
        mut outputs,
        task,
    } = driver::spawn(cfg, wall, 1, shutdown.clone());
    let observer = tokio::spawn(async move {
        let mut seen = Vec::new();
        while let Some(out) = outputs.recv().await {
            seen.push((Instant::now(), out.action));
        }
        seen
    });
    let start = Instant::now();
    let mut injected = Vec::with_capacity(trial.steps.len());
    for (offset, event) in &trial.steps {
        tokio::time::sleep_until(start + *offset).await;
        injected.push(Instant::now());
        if handle.send(event.clone()).await.is_err() {
            break;
        }
    }
    tokio::time::sleep_until(start + trial.end).await;
    shutdown.cancel();
    drop(handle);
    let controller = task.await.ok();
    let seen = observer.await.unwrap_or_default();
    Played {
        seen,
        injected,
        controller,
    }
}

/// The trial's expectations against what its run showed.
fn judge(trial: Trial, played: Played, timings: Timings, tolerance: Duration) -> TrialResult {
    let Played {
        seen,
        injected,
        controller,
    } = played;
    let mut failures = Vec::new();
    let states: Vec<State> = seen
        .iter()
        .filter_map(|(_, a)| match a {
            Action::Transition { to, .. } => Some(*to),
            _ => None,
        })
        .collect();
    if states != trial.states {
        failures.push(format!("states {states:?}, expected {:?}", trial.states));
    }
    let alerts: Vec<_> = seen
        .iter()
        .filter_map(|(at, a)| match a {
            Action::PublishAlert { alert } => Some((*at, alert)),
            _ => None,
        })
        .collect();
    if alerts.len() != trial.alerts {
        failures.push(format!(
            "{} alerts, expected {}",
            alerts.len(),
            trial.alerts
        ));
    }
    if let (Some((_, alert)), Some((_, Event::Cue { cue, path }))) =
        (alerts.first(), trial.steps.first())
    {
        if alert.cue != *cue
            || alert.path != *path
            || alert.label != crate::controller::Alert::LABEL
        {
            failures.push(format!(
                "alert payload {alert:?} does not carry cue {cue} from {path}"
            ));
        }
    }
    for want in &trial.records {
        let found = seen.iter().any(|(_, a)| match (a, want) {
            (Action::Record { record }, MustRecord::ResponseIgnoredIn(s)) => {
                matches!(record.kind, RecordKind::ResponseIgnored { state, .. } if state == *s)
            }
            (Action::Record { record }, MustRecord::DuplicateSuppressed) => {
                matches!(record.kind, RecordKind::DuplicateSuppressed { .. })
            }
            _ => false,
        });
        if !found {
            failures.push(format!("no {want:?} record"));
        }
    }
    match controller {
        Some(c) if c.state() == State::Idle && c.episode().is_none() => {}
        Some(c) => failures.push(format!(
            "ended in {} with episode {:?}",
            c.state(),
            c.episode()
        )),
        None => failures.push("controller task panicked".into()),
    }

    let first_at = |want: State| {
        seen.iter().find_map(|(at, a)| match a {
            Action::Transition { to, .. } if *to == want => Some(*at),
            _ => None,
        })
    };
    let cue_at = injected.first().copied();
    let window_open = cue_at.zip(first_at(State::Wait1)).map(|(c, w)| w - c);
    let standdown = trial
        .valid_response
        .and_then(|i| injected.get(i).copied())
        .zip(first_at(State::Standdown))
        .map(|(r, s)| s.saturating_duration_since(r));
    let cue_to_alert = cue_at.zip(alerts.first()).map(|(c, (a, _))| *a - c);

    let mut check = |what: &str, got: Option<Duration>, nominal: Duration| {
        if let Some(got) = got {
            if got < nominal || got > nominal + tolerance {
                failures.push(format!(
                    "{what} took {:.3} s, nominal {:.3} s",
                    got.as_secs_f64(),
                    nominal.as_secs_f64()
                ));
            }
        }
    };
    check("window open", window_open, timings.ask);
    check("standdown", standdown, Duration::ZERO);
    check("alert", cue_to_alert, 2 * (timings.ask + timings.wait));

    TrialResult {
        name: trial.name,
        scenario: trial.scenario,
        correct: failures.is_empty(),
        failures,
        alerts: alerts.len(),
        states,
        window_open,
        standdown,
        cue_to_alert,
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct Stats {
    pub n: usize,
    pub nominal_s: f64,
    pub mean_s: f64,
    pub min_s: f64,
    pub max_s: f64,
}

impl Stats {
    fn of(xs: impl Iterator<Item = Duration>, nominal: Duration) -> Option<Stats> {
        let xs: Vec<f64> = xs.map(|d| d.as_secs_f64()).collect();
        if xs.is_empty() {
            return None;
        }
        Some(Stats {
            n: xs.len(),
            nominal_s: nominal.as_secs_f64(),
            mean_s: xs.iter().sum::<f64>() / xs.len() as f64,
            min_s: xs.iter().copied().fold(f64::INFINITY, f64::min),
            max_s: xs.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        })
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub trials: Vec<TrialResult>,
    pub correct: usize,
    pub total: usize,
    pub window_open: Option<Stats>,
    pub standdown: Option<Stats>,
    pub cue_to_alert: Option<Stats>,
    pub wall_time_s: f64,
}

impl Report {
    pub fn all_correct(&self) -> bool {
        self.correct == self.total
    }

    /// The paper's Table III, then the timings.
    pub fn table(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{:<30} {:>6} {:>8}  Alerts",
            "Scenario", "Trials", "Correct"
        );
        let _ = writeln!(s, "{}", "-".repeat(62));
        for scenario in [
            Scenario::ResponseAfterFirstPrompt,
            Scenario::SilenceAfterBothPrompts,
            Scenario::Boundary,
        ] {
            let rows: Vec<_> = self
                .trials
                .iter()
                .filter(|t| t.scenario == scenario)
                .collect();
            let ok = rows.iter().filter(|t| t.correct).count();
            let alerts: usize = rows.iter().map(|t| t.alerts).sum();
            let alerts = match scenario {
                Scenario::SilenceAfterBothPrompts if rows.iter().all(|t| t.alerts == 1) => {
                    format!("{alerts} (one/trial)")
                }
                Scenario::Boundary if ok == rows.len() => format!("{alerts} (as intended)"),
                _ => alerts.to_string(),
            };
            let _ = writeln!(
                s,
                "{:<30} {:>6} {:>8}  {}",
                scenario.title(),
                rows.len(),
                format!("{ok}/{}", rows.len()),
                alerts
            );
        }
        let _ = writeln!(s, "{}", "-".repeat(62));
        let dup_free = self.trials.iter().all(|t| t.alerts <= 1);
        let _ = writeln!(
            s,
            "{:<30} {:>6} {:>8}  {}",
            "Total",
            self.total,
            format!("{}/{}", self.correct, self.total),
            if dup_free {
                "no duplicates"
            } else {
                "DUPLICATES"
            }
        );
        let _ = writeln!(s);
        let _ = writeln!(
            s,
            "{:<32} {:>3} {:>9} {:>9} {:>9} {:>9}",
            "Timing (s)", "n", "nominal", "mean", "min", "max"
        );
        for (name, st) in [
            ("cue -> first response window", &self.window_open),
            ("response -> standdown", &self.standdown),
            ("cue -> alert", &self.cue_to_alert),
        ] {
            if let Some(st) = st {
                let _ = writeln!(
                    s,
                    "{:<32} {:>3} {:>9.3} {:>9.4} {:>9.4} {:>9.4}",
                    name, st.n, st.nominal_s, st.mean_s, st.min_s, st.max_s
                );
            }
        }
        for t in self.trials.iter().filter(|t| !t.correct) {
            let _ = writeln!(s, "FAILED {}: {}", t.name, t.failures.join("; "));
        }
        let _ = writeln!(
            s,
            "(all trials ran concurrently in {:.1} s)",
            self.wall_time_s
        );
        s
    }
}

/// Runs the whole protocol concurrently.
pub async fn run_all(cfg: ControllerConfig, tolerance: Duration) -> Report {
    let started = Instant::now();
    let trials = protocol(&cfg);
    let total = trials.len();
    let mut set = JoinSet::new();
    for (i, trial) in trials.into_iter().enumerate() {
        let cfg = cfg.clone();
        set.spawn(async move { (i, run_trial(trial, cfg, tolerance).await) });
    }
    let mut results = Vec::with_capacity(total);
    while let Some(done) = set.join_next().await {
        if let Ok(r) = done {
            results.push(r);
        }
    }
    results.sort_by_key(|(i, _)| *i);
    let trials: Vec<TrialResult> = results.into_iter().map(|(_, r)| r).collect();
    let t = cfg.timings;
    Report {
        correct: trials.iter().filter(|r| r.correct).count(),
        total,
        window_open: Stats::of(trials.iter().filter_map(|r| r.window_open), t.ask),
        standdown: Stats::of(trials.iter().filter_map(|r| r.standdown), Duration::ZERO),
        cue_to_alert: Stats::of(
            trials.iter().filter_map(|r| r.cue_to_alert),
            2 * (t.ask + t.wait),
        ),
        wall_time_s: started.elapsed().as_secs_f64(),
        trials,
    }
}
