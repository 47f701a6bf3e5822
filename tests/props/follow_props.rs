//! Property tests of the pure follow controller over random behaviours,
//! recipe moves, bearings and timings, fed the way the executor feeds it:
//! never a move under privacy (or in any behaviour that does not follow),
//! never a move while the last one may still be turning, never from a
//! frame taken before it settled, and the offset from home bounded.

use nuni::camera::follow::{Bearing, Decision, Follow, FollowSettings};
use nuni::controller::Behaviour;
use proptest::prelude::*;
use std::time::Duration;

#[derive(Debug, Clone)]
enum Op {
    Behave(Behaviour),
    /// A recipe's own move (a nod, the double-take, the lean).
    Recipe(f64, f64),
    /// A bearing captured `lag_ms` before now.
    See {
        x: f64,
        y: f64,
        head: Option<(f64, f64)>,
        lag_ms: u64,
    },
    Advance(u64),
}

const BEHAVIOURS: [Behaviour; 7] = [
    Behaviour::Ambient,
    Behaviour::Attending,
    Behaviour::HesitateThenAsk,
    Behaviour::Waiting,
    Behaviour::StandDown,
    Behaviour::Reassurance,
    Behaviour::Privacy,
];

fn op() -> impl Strategy<Value = Op> {
    let frac = || -0.2f64..1.2;
    prop_oneof![
        2 => (0usize..7).prop_map(|i| Op::Behave(BEHAVIOURS[i])),
        1 => (-10.0f64..10.0, -10.0f64..10.0).prop_map(|(p, t)| Op::Recipe(p.round(), t.round())),
        6 => (frac(), frac(), proptest::option::of((frac(), frac())), 0u64..3_000)
            .prop_map(|(x, y, head, lag_ms)| Op::See { x, y, head, lag_ms }),
        4 => (0u64..2_000).prop_map(Op::Advance),
    ]
}

fn settings() -> impl Strategy<Value = FollowSettings> {
    (
        (30.0f64..180.0, 20.0f64..120.0, 0.0f64..0.9, 0.05f64..1.0),
        (
            1.0f64..90.0,
            0u64..5_000,
            1.0f64..360.0,
            0u64..2_000,
            100u64..5_000,
        ),
        (0.0f64..180.0, 0.0f64..90.0),
    )
        .prop_map(
            |((hfov, vfov, dead_band, gain), (step, interval, speed, settle, age), (pan, tilt))| {
                FollowSettings {
                    on: true,
                    hfov_deg: hfov,
                    vfov_deg: vfov,
                    dead_band,
                    gain,
                    max_step_deg: step,
                    min_interval: Duration::from_millis(interval),
                    speed_deg_s: speed,
                    settle: Duration::from_millis(settle),
                    max_age: Duration::from_millis(age),
                    pan_limit_deg: pan,
                    tilt_limit_deg: tilt,
                }
            },
        )
}

/// When a move of (`pan`, `tilt`) sent at `at` is over and settled, by
/// the test's own reckoning.
fn settled(s: &FollowSettings, at: Duration, pan: f64, tilt: f64) -> Duration {
    at + Duration::from_secs_f64((pan.abs() + tilt.abs()) / s.speed_deg_s) + s.settle
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn follow_invariants(s in settings(), ops in proptest::collection::vec(op(), 1..200)) {
        let mut f = Follow::new(s.clone());
        let mut now = Duration::from_secs(100);
        let mut behaviour = None;
        let mut offset = (0.0f64, 0.0f64);
        let mut still_from = Duration::ZERO;
        let mut last_follow: Option<Duration> = None;
        for op in ops {
            match op {
                Op::Behave(b) => {
                    behaviour = Some(b);
                    f.set_behaviour(b);
                }
                Op::Recipe(pan, tilt) => {
                    // The executor pauses following around a recipe.
                    f.pause(true);
                    let b = Bearing { x: 0.99, y: 0.5, head: None, captured: now };
                    prop_assert!(!matches!(f.decide(now, &b, offset), Decision::Move { .. }),
                        "a move while a recipe has the motor");
                    f.moved(now, pan, tilt);
                    f.pause(false);
                    offset = (offset.0 + pan, offset.1 + tilt);
                    still_from = still_from.max(settled(&s, now, pan, tilt));
                }
                Op::See { x, y, head, lag_ms } => {
                    let captured = now.saturating_sub(Duration::from_millis(lag_ms));
                    let b = Bearing { x, y, head, captured };
                    if let Decision::Move { pan, tilt } = f.decide(now, &b, offset) {
                        let b = behaviour.expect("a move before any behaviour");
                        prop_assert!(
                            !matches!(b, Behaviour::Privacy | Behaviour::StandDown | Behaviour::Ambient),
                            "a move in {b:?}"
                        );
                        prop_assert!(now >= still_from, "a move while the last may still turn");
                        prop_assert!(captured >= still_from, "a move from a frame taken mid-move");
                        prop_assert!(now - captured <= s.max_age, "a move from an old frame");
                        if let Some(l) = last_follow {
                            prop_assert!(now - l >= s.min_interval, "moves closer than the interval");
                        }
                        prop_assert!(pan.abs() <= s.max_step_deg && tilt.abs() <= s.max_step_deg);
                        prop_assert!(pan.fract() == 0.0 && tilt.fract() == 0.0, "whole degrees");
                        prop_assert!(pan != 0.0 || tilt != 0.0, "an empty move");
                        // Towards the person, never away.
                        let err_y = head.map_or(y - 0.5, |(_, hy)| hy - 1.0 / 3.0);
                        prop_assert!(pan == 0.0 || pan.signum() == (x - 0.5).signum(), "pan {pan} for x {x}");
                        prop_assert!(tilt == 0.0 || tilt.signum() == -err_y.signum(), "tilt {tilt} for {err_y}");
                        let next = (offset.0 + pan, offset.1 + tilt);
                        // Never further past a limit than it already was.
                        prop_assert!(next.0.abs() <= s.pan_limit_deg.max(offset.0.abs()) + 1e-9, "{next:?}");
                        prop_assert!(next.1.abs() <= s.tilt_limit_deg.max(offset.1.abs()) + 1e-9, "{next:?}");
                        f.followed(now, pan, tilt);
                        offset = next;
                        last_follow = Some(now);
                        still_from = still_from.max(settled(&s, now, pan, tilt));
                    }
                }
                Op::Advance(ms) => now += Duration::from_millis(ms),
            }
        }
    }
}
