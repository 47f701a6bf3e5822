//! Property tests of the pure controller over random event sequences,
//! random timings and random configurations, fed the way the driver feeds
//! it (every deadline before the next event).

use chrono::{TimeZone, Utc};
use nuni::controller::{
    Action, Controller, ControllerConfig, EpisodeId, Event, Heard, Now, RecordKind, ResponseSource,
    State, Timings, VoiceTaken,
};
use nuni::cue::{CuePath, DistressCue};
use proptest::prelude::*;
use std::collections::{HashMap, HashSet};
use std::time::Duration;

fn now(ms: u64) -> Now {
    Now {
        mono: Duration::from_millis(ms),
        wall: Utc.with_ymd_and_hms(2026, 12, 13, 2, 0, 0).unwrap()
            + chrono::Duration::milliseconds(ms as i64),
    }
}

fn event() -> impl Strategy<Value = Event> {
    prop_oneof![
        4 => (0usize..4, prop_oneof![Just(CuePath::Pose), Just(CuePath::Rgb), Just(CuePath::Injected)])
            .prop_map(|(i, path)| Event::Cue { cue: DistressCue::ALL[i], path }),
        4 => prop_oneof![Just(ResponseSource::Button), Just(ResponseSource::Waving), Just(ResponseSource::Api)]
            .prop_map(|source| Event::Response { source }),
        2 => Just(Event::PersonPresent),
        2 => Just(Event::PersonAbsent),
        1 => Just(Event::PrivacyGesture),
        2 => Just(Event::CaregiverAck),
        // Spurious timer wake-ups must be harmless too.
        1 => Just(Event::DeadlineReached),
        3 => (0usize..3, 0u32..12_000).prop_map(|(k, began_ms_ago)| {
            let words = String::from("words");
            let heard = match k {
                0 => Heard::Help { words },
                1 => Heard::Okay { words },
                _ => Heard::Speech { words },
            };
            Event::Voice { heard, began_ms_ago }
        }),
    ]
}

fn config() -> impl Strategy<Value = ControllerConfig> {
    (
        (1u64..3_000, 1u64..10_000, 1u64..3_000, 0u64..40_000),
        (1u64..20_000, 1u64..60_000, 1u64..60_000, any::<bool>()),
    )
        .prop_map(
            |((ask, wait, standdown, cooldown), (absent, stay, privacy, confirm_by_voice))| {
                let ms = Duration::from_millis;
                ControllerConfig {
                    timings: Timings {
                        ask: ms(ask),
                        wait: ms(wait),
                        standdown: ms(standdown),
                        alert_cooldown: ms(cooldown),
                        attend_absent: ms(absent),
                        stay_timeout: ms(stay),
                        privacy: ms(privacy),
                    },
                    voice: true,
                    confirm_by_voice,
                    ..ControllerConfig::default()
                }
            },
        )
}

/// Everything the checks need to remember while the sequence runs.
#[derive(Default)]
struct Log {
    alert_times: Vec<Duration>,
    alerted: HashSet<EpisodeId>,
    answered: HashSet<EpisodeId>,
    started: Vec<EpisodeId>,
    ended: HashMap<EpisodeId, usize>,
    /// Episodes asked to confirm a spoken okay.
    asked_to_confirm: HashSet<EpisodeId>,
}

impl Log {
    fn take(
        &mut self,
        at: Duration,
        episode_before: Option<EpisodeId>,
        actions: &[Action],
    ) -> Result<(), TestCaseError> {
        for a in actions {
            match a {
                Action::PublishAlert { alert } => {
                    prop_assert!(
                        !self.answered.contains(&alert.episode_id),
                        "alert for episode {} that got a valid answer",
                        alert.episode_id
                    );
                    prop_assert!(
                        self.alerted.insert(alert.episode_id),
                        "two alerts in one episode"
                    );
                    self.alert_times.push(at);
                }
                Action::Record { record } => match &record.kind {
                    RecordKind::EpisodeStarted { .. } => {
                        prop_assert_eq!(episode_before, None, "episode started inside another");
                        self.started
                            .push(record.episode.expect("started record names its episode"));
                    }
                    RecordKind::EpisodeEnded { .. } => {
                        *self
                            .ended
                            .entry(record.episode.expect("ended record names its episode"))
                            .or_default() += 1;
                    }
                    RecordKind::VoiceAnswer {
                        taken: VoiceTaken::AskedToConfirm,
                        ..
                    } => {
                        self.asked_to_confirm
                            .insert(record.episode.expect("a voice answer has an episode"));
                    }
                    RecordKind::ResponseAccepted { source, .. } => {
                        let ep = record.episode.expect("accepted answer has an episode");
                        // The dangerous error: one spoken okay standing down.
                        prop_assert!(
                            *source != ResponseSource::Voice || self.asked_to_confirm.contains(&ep),
                            "a spoken okay stood down without being confirmed"
                        );
                        self.answered.insert(ep);
                    }
                    _ => {}
                },
                _ => {}
            }
        }
        Ok(())
    }
}

fn step(
    c: &mut Controller,
    log: &mut Log,
    t: u64,
    event: Event,
) -> Result<Vec<Action>, TestCaseError> {
    let before = c.episode();
    let window = c.state().accepts_response();
    let help = matches!(
        event,
        Event::Voice {
            heard: Heard::Help { .. },
            ..
        }
    );
    let out = c.handle(now(t), event);
    log.take(Duration::from_millis(t), before, &out)?;
    if help && window {
        // A spoken "help" in a window escalates at once, whatever else.
        prop_assert_eq!(c.state(), State::Stay);
    }
    Ok(out)
}

/// Fires every deadline strictly before `t`, as the driver's timer would.
fn run_deadlines(c: &mut Controller, log: &mut Log, t: u64) -> Result<(), TestCaseError> {
    let mut guard = 0;
    while let Some(d) = c.next_deadline() {
        let d = d.as_millis() as u64;
        if d >= t {
            break;
        }
        step(c, log, d, Event::DeadlineReached)?;
        guard += 1;
        prop_assert!(
            guard < 1_000,
            "deadlines never settle: stuck in {}",
            c.state()
        );
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2_000, ..ProptestConfig::default() })]

    #[test]
    fn controller_invariants(cfg in config(), script in prop::collection::vec((0u64..15_000, event()), 0..60)) {
        let cooldown = cfg.timings.alert_cooldown;
        let mut c = Controller::new(cfg, now(0), 1);
        let mut log = Log::default();
        let mut t = 0u64;
        for (dt, event) in script {
            t += dt;
            run_deadlines(&mut c, &mut log, t)?;
            let state = c.state();
            let deadline = c.next_deadline();
            let out = step(&mut c, &mut log, t, event.clone())?;
            if let Event::Response { .. } = event {
                // Spelled out here rather than State::accepts_response, so
                // the test does not trust the code it checks.
                if !matches!(state, State::Wait1 | State::Wait2) {
                    // An answer outside a window changes nothing but the log.
                    prop_assert_eq!(c.state(), state);
                    prop_assert_eq!(c.next_deadline(), deadline);
                    prop_assert!(out.iter().all(|a| matches!(a, Action::Record { .. })), "{:?}", out);
                } else {
                    prop_assert_eq!(c.state(), State::Standdown);
                }
            }
            if let Some(d) = c.next_deadline() {
                // No deadline is left in the past by a non-timer event.
                if event != Event::DeadlineReached {
                    prop_assert!(d.as_millis() as u64 >= t, "deadline {:?} before now {}", d, t);
                }
            }
        }

        // Never two alerts inside one cooldown window.
        for pair in log.alert_times.windows(2) {
            prop_assert!(pair[1] - pair[0] >= cooldown, "alerts at {:?} and {:?}, cooldown {:?}", pair[0], pair[1], cooldown);
        }

        // Every episode ends once time runs on with no more events.
        run_deadlines(&mut c, &mut log, u64::MAX)?;
        prop_assert!(matches!(c.state(), State::Idle | State::Attend), "ended in {}", c.state());
        prop_assert_eq!(c.episode(), None);
        prop_assert_eq!(c.next_deadline(), None);
        for ep in &log.started {
            prop_assert_eq!(log.ended.get(ep).copied(), Some(1), "episode {} ended {:?} times", ep, log.ended.get(ep));
        }
        prop_assert_eq!(log.ended.len(), log.started.len());
    }

    #[test]
    fn an_answer_in_a_window_always_spares_the_alert(
        cue in 0usize..4,
        window in 0usize..2,
        frac in 0.0f64..1.0,
        source in prop_oneof![Just(ResponseSource::Button), Just(ResponseSource::Waving), Just(ResponseSource::Api)],
    ) {
        let t = Timings::default();
        let mut c = Controller::new(ControllerConfig::default(), now(0), 1);
        let mut log = Log::default();
        step(&mut c, &mut log, 0, Event::Cue { cue: DistressCue::ALL[cue], path: CuePath::Pose })?;
        let open = t.ask + (t.ask + t.wait) * window as u32;
        let at = (open + t.wait.mul_f64(frac)).as_millis() as u64;
        // The window is open from its first millisecond on.
        run_deadlines(&mut c, &mut log, at + 1)?;
        prop_assert!(matches!(c.state(), State::Wait1 | State::Wait2), "{}", c.state());
        step(&mut c, &mut log, at, Event::Response { source })?;
        run_deadlines(&mut c, &mut log, u64::MAX)?;
        prop_assert!(log.alert_times.is_empty());
        prop_assert_eq!(c.state(), State::Idle);
    }
}
