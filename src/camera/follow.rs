//! Keeping the person in view, as pure decisions: where perception last
//! saw the main person (a [`Bearing`]) becomes a relative pan/tilt move or
//! a reason to hold still ([`Follow`]); an empty room becomes a slow sweep
//! around home ([`Sweep`], [`Hours`]). The executor owns the clock and the
//! camera and asks these what to do.
//!
//! Why each rule is there:
//! - *Dead band*: a person inside the middle of the picture is in view; a
//!   camera that chases every shift of weight is noise in a bedroom.
//! - *Proportional step with a cap*: one move corrects most of the offset
//!   without overshooting when the field of view is only roughly known.
//! - *Minimum interval, one move at a time*: the motor answers before it
//!   stops; a second command on top of a running one lands somewhere else.
//! - *Stale bearings are dropped*: a frame captured while the camera was
//!   turning shows the person where they no longer are on the new picture,
//!   and would make the camera turn twice for one offset.
//! - *Limits*: the dead-reckoned offset from home stays within the pan and
//!   tilt range, so the camera can always find its way home.

use std::time::Duration;

use crate::controller::Behaviour;

/// Where perception last saw the main person, in fractions of the frame
/// ((0, 0) top left, (1, 1) bottom right). Nothing else about the image
/// leaves perception.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bearing {
    /// The centre of the person's box.
    pub x: f64,
    pub y: f64,
    /// The head (nose, or the eyes' and ears' mean) when it is visible.
    pub head: Option<(f64, f64)>,
    /// When the camera took the frame, on the executor's monotonic clock
    /// (decoded, less the stream's delay, `camera.stream_delay_s`).
    pub captured: Duration,
}

/// The follow loop's tunables (`[camera]` in the config).
#[derive(Debug, Clone, PartialEq)]
pub struct FollowSettings {
    pub on: bool,
    /// The picture's horizontal and vertical field of view, degrees.
    pub hfov_deg: f64,
    pub vfov_deg: f64,
    /// The share of the frame around its centre where the person may be
    /// without the camera moving (1/3: the middle third).
    pub dead_band: f64,
    /// The share of the offset one move corrects.
    pub gain: f64,
    /// The largest single move on either axis, degrees.
    pub max_step_deg: f64,
    /// The shortest time from one move to the next.
    pub min_interval: Duration,
    /// How fast the motor turns, degrees per second: how long a move lasts.
    pub speed_deg_s: f64,
    /// After the motor stops, before a frame shows the new view.
    pub settle: Duration,
    /// A bearing older than this says where someone was, not where they are.
    pub max_age: Duration,
    /// The offset from home the camera never goes past, degrees.
    pub pan_limit_deg: f64,
    pub tilt_limit_deg: f64,
}

/// Where the head sits in a well-framed picture (the upper third): the
/// tilt aims for it when the head is seen, else for the box's centre.
const HEAD_ROW: f64 = 1.0 / 3.0;

/// The motor works in whole degrees (Tapo); a smaller correction is none.
const LEAST_MOVE_DEG: f64 = 1.0;

/// Why the camera holds still.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hold {
    /// The behaviour does not follow (idle, stand-down, privacy), or
    /// following is off in the config.
    Off,
    /// A behaviour's own moves (a nod, the double-take) are running.
    Paused,
    /// The last move may still be turning the camera.
    Moving,
    /// Captured before the last move had settled.
    Stale,
    /// Too old to say where the person is now.
    Old,
    /// Too soon after the last move.
    TooSoon,
    /// The person is in the middle of the picture.
    Centred,
    /// Off centre, but the camera is at its limit that way.
    AtLimit,
}

/// What to do about one bearing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decision {
    /// A relative move: +pan right, +tilt up, degrees.
    Move {
        pan: f64,
        tilt: f64,
    },
    Hold(Hold),
}

/// The behaviours that keep the person in view: attending, asking,
/// waiting for an answer, and staying after an alert. Never privacy (no
/// motion under the mask), never the stand-down (it goes home) and never
/// idle (nobody is there; the sweep looks for them).
pub fn follows(b: Behaviour) -> bool {
    matches!(
        b,
        Behaviour::Attending
            | Behaviour::HesitateThenAsk
            | Behaviour::Waiting
            | Behaviour::Reassurance
    )
}

/// The follow controller: the last move, the current behaviour, and
/// whether a recipe has the motor.
#[derive(Debug, Clone)]
pub struct Follow {
    s: FollowSettings,
    behaviour: Option<Behaviour>,
    paused: bool,
    last_move: Option<Duration>,
    /// When the last move (any move: a nod too) is over and settled.
    still_from: Duration,
}

impl Follow {
    pub fn new(s: FollowSettings) -> Follow {
        Follow {
            s,
            behaviour: None,
            paused: false,
            last_move: None,
            still_from: Duration::ZERO,
        }
    }

    /// The controller's current behaviour.
    pub fn set_behaviour(&mut self, b: Behaviour) {
        self.behaviour = Some(b);
    }

    /// A recipe takes the motor (`true`) or gives it back.
    pub fn pause(&mut self, paused: bool) {
        self.paused = paused;
    }

    /// The camera moved by (`pan`, `tilt`) degrees at `now` (a follow move,
    /// a nod, a preset): frames before it has settled are stale.
    pub fn moved(&mut self, now: Duration, pan: f64, tilt: f64) {
        // Pan and tilt may run one after the other (`simultaneous:
        // "disabled"` on the C200 family): the sum bounds the motion.
        let turning = (pan.abs() + tilt.abs()) / self.s.speed_deg_s.max(f64::MIN_POSITIVE);
        let done = now
            .saturating_add(Duration::try_from_secs_f64(turning).unwrap_or(Duration::MAX))
            .saturating_add(self.s.settle);
        self.still_from = self.still_from.max(done);
    }

    /// A follow move was sent at `now`.
    pub fn followed(&mut self, now: Duration, pan: f64, tilt: f64) {
        self.last_move = Some(now);
        self.moved(now, pan, tilt);
    }

    /// What to do about `b` at `now`, with the camera `offset` degrees
    /// (pan, tilt) from home.
    pub fn decide(&self, now: Duration, b: &Bearing, offset: (f64, f64)) -> Decision {
        if !self.s.on || !self.behaviour.is_some_and(follows) {
            return Decision::Hold(Hold::Off);
        }
        if self.paused {
            return Decision::Hold(Hold::Paused);
        }
        if now < self.still_from {
            return Decision::Hold(Hold::Moving);
        }
        // A frame from the future is a clock mix-up: not to be trusted.
        if b.captured < self.still_from || b.captured > now {
            return Decision::Hold(Hold::Stale);
        }
        if now.saturating_sub(b.captured) > self.s.max_age {
            return Decision::Hold(Hold::Old);
        }
        if self
            .last_move
            .is_some_and(|t| now.saturating_sub(t) < self.s.min_interval)
        {
            return Decision::Hold(Hold::TooSoon);
        }
        let (err_x, err_y) = match b.head {
            Some((_, hy)) => (b.x - 0.5, hy - HEAD_ROW),
            None => (b.x - 0.5, b.y - 0.5),
        };
        let want_pan = self.correction(err_x, self.s.hfov_deg);
        // Image rows grow downwards; tilt grows upwards.
        let want_tilt = -self.correction(err_y, self.s.vfov_deg);
        if want_pan == 0.0 && want_tilt == 0.0 {
            return Decision::Hold(Hold::Centred);
        }
        let pan = within(offset.0, want_pan, self.s.pan_limit_deg);
        let tilt = within(offset.1, want_tilt, self.s.tilt_limit_deg);
        if pan.abs() < LEAST_MOVE_DEG && tilt.abs() < LEAST_MOVE_DEG {
            return Decision::Hold(Hold::AtLimit);
        }
        Decision::Move {
            pan: whole(pan),
            tilt: whole(tilt),
        }
    }

    /// Degrees to turn for an error of `err` (a share of the frame from
    /// the aim point) across a field of view of `fov`: nothing inside the
    /// dead band, else the gain's share of it, capped.
    fn correction(&self, err: f64, fov: f64) -> f64 {
        if !err.is_finite() || err.abs() <= self.s.dead_band / 2.0 {
            return 0.0;
        }
        let deg = (err * fov * self.s.gain).clamp(-self.s.max_step_deg, self.s.max_step_deg);
        if deg.abs() < LEAST_MOVE_DEG { 0.0 } else { deg }
    }
}

/// `want` cut so that `offset + want` stays within ±`limit`; never larger
/// and never turned round (a recipe may have left the camera past a limit,
/// and the way back need not be towards the person).
fn within(offset: f64, want: f64, limit: f64) -> f64 {
    let d = (offset + want).clamp(-limit, limit) - offset;
    if d * want <= 0.0 {
        0.0
    } else {
        want.signum() * d.abs().min(want.abs())
    }
}

/// Rounded towards zero to whole degrees, so the move the motor makes is
/// never more than the one decided (and the offset never passes a limit).
fn whole(deg: f64) -> f64 {
    deg.trunc()
}

/// The ambient sweep's tunables.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepSettings {
    pub on: bool,
    /// Nobody in view this long (seconds in `Idle`) before the sweep starts.
    pub after: Duration,
    /// How far either side of home, degrees.
    pub range_deg: f64,
    /// One step of the sweep, degrees, and the time from one to the next.
    pub step_deg: f64,
    pub step_every: Duration,
    /// The rest at each end of the range.
    pub pause: Duration,
    pub hours: Hours,
}

/// The sweep across the room: from wherever the camera is, towards one end
/// of the range, a rest, then the other.
#[derive(Debug, Clone)]
pub struct Sweep {
    range: f64,
    step: f64,
    /// +1 towards the right end, -1 towards the left.
    dir: f64,
}

impl Sweep {
    pub fn new(s: &SweepSettings) -> Sweep {
        Sweep {
            range: s.range_deg.abs(),
            step: s.step_deg.abs().max(LEAST_MOVE_DEG),
            dir: 1.0,
        }
    }

    /// The next pan step from `pan` degrees off home, and whether it
    /// reaches an end of the range (rest after it, then turn back).
    pub fn next(&mut self, pan: f64) -> (f64, bool) {
        let end = self.dir * self.range;
        let d = whole((end - pan).clamp(-self.step, self.step));
        let at_end = (pan + d - end).abs() < LEAST_MOVE_DEG;
        if at_end {
            self.dir = -self.dir;
        }
        (d, at_end)
    }
}

pub use crate::config::Hours;

#[cfg(test)]
mod tests {
    use super::*;
    use chrono::NaiveTime;

    fn settings() -> FollowSettings {
        FollowSettings {
            on: true,
            hfov_deg: 100.0,
            vfov_deg: 56.0,
            dead_band: 1.0 / 3.0,
            gain: 0.7,
            max_step_deg: 20.0,
            min_interval: Duration::from_secs(1),
            speed_deg_s: 40.0,
            settle: Duration::from_millis(400),
            max_age: Duration::from_millis(1500),
            pan_limit_deg: 170.0,
            tilt_limit_deg: 30.0,
        }
    }

    fn attending() -> Follow {
        let mut f = Follow::new(settings());
        f.set_behaviour(Behaviour::Attending);
        f
    }

    fn at(x: f64, y: f64, captured_s: f64) -> Bearing {
        Bearing {
            x,
            y,
            head: None,
            captured: Duration::from_secs_f64(captured_s),
        }
    }

    const S: fn(f64) -> Duration = Duration::from_secs_f64;

    #[test]
    fn offsets_become_moves_table() {
        let f = attending();
        type Row = (f64, f64, Option<(f64, f64)>, (f64, f64), Decision);
        // (x, y, head, offset, expected)
        let rows: &[Row] = &[
            // The middle third holds still, on both axes.
            (0.5, 0.5, None, (0.0, 0.0), Decision::Hold(Hold::Centred)),
            (0.66, 0.34, None, (0.0, 0.0), Decision::Hold(Hold::Centred)),
            // Right of it: pan right by 0.7 of the offset (0.25 * 100).
            (
                0.75,
                0.5,
                None,
                (0.0, 0.0),
                Decision::Move {
                    pan: 17.0,
                    tilt: 0.0,
                },
            ),
            // Left, far: capped at 20.
            (
                0.0,
                0.5,
                None,
                (0.0, 0.0),
                Decision::Move {
                    pan: -20.0,
                    tilt: 0.0,
                },
            ),
            // Low in the picture: tilt down (0.3 * 56 * 0.7 = 11.76).
            (
                0.5,
                0.8,
                None,
                (0.0, 0.0),
                Decision::Move {
                    pan: 0.0,
                    tilt: -11.0,
                },
            ),
            // The head high above the upper third: tilt up.
            (
                0.5,
                0.5,
                Some((0.5, 0.0)),
                (0.0, 0.0),
                Decision::Move {
                    pan: 0.0,
                    tilt: 13.0,
                },
            ),
            // The head in the upper third with the box low: framed.
            (
                0.5,
                0.8,
                Some((0.5, 0.35)),
                (0.0, 0.0),
                Decision::Hold(Hold::Centred),
            ),
            // Near the pan limit: only what is left of the range.
            (
                1.0,
                0.5,
                None,
                (165.0, 0.0),
                Decision::Move {
                    pan: 5.0,
                    tilt: 0.0,
                },
            ),
            (1.0, 0.5, None, (170.0, 0.0), Decision::Hold(Hold::AtLimit)),
            // At the limit the other way round, moving back is free.
            (
                0.0,
                0.5,
                None,
                (170.0, 0.0),
                Decision::Move {
                    pan: -20.0,
                    tilt: 0.0,
                },
            ),
            (0.5, 1.0, None, (0.0, -30.0), Decision::Hold(Hold::AtLimit)),
        ];
        for &(x, y, head, offset, want) in rows {
            let b = Bearing {
                head,
                ..at(x, y, 10.0)
            };
            assert_eq!(
                f.decide(S(10.0), &b, offset),
                want,
                "x {x} y {y} head {head:?} offset {offset:?}"
            );
        }
    }

    #[test]
    fn one_move_at_a_time_then_fresh_frames_only() {
        let mut f = attending();
        let now = S(10.0);
        let Decision::Move { pan, tilt } = f.decide(now, &at(0.9, 0.5, 9.9), (0.0, 0.0)) else {
            panic!("should move");
        };
        assert_eq!(pan, 20.0);
        f.followed(now, pan, tilt);
        // 20° at 40°/s is 0.5 s, then 0.4 s to settle: still from 10.9 s.
        assert_eq!(
            f.decide(S(10.5), &at(0.9, 0.5, 10.5), (20.0, 0.0)),
            Decision::Hold(Hold::Moving)
        );
        // A frame captured before the camera settled shows the old view.
        assert_eq!(
            f.decide(S(11.2), &at(0.9, 0.5, 10.8), (20.0, 0.0)),
            Decision::Hold(Hold::Stale)
        );
        // Settled, but within the minimum interval: not yet.
        let mut quick = settings();
        quick.min_interval = Duration::from_secs(2);
        let mut g = Follow::new(quick);
        g.set_behaviour(Behaviour::Waiting);
        g.followed(now, 20.0, 0.0);
        assert_eq!(
            g.decide(S(11.5), &at(0.9, 0.5, 11.4), (20.0, 0.0)),
            Decision::Hold(Hold::TooSoon)
        );
        assert!(matches!(
            g.decide(S(12.1), &at(0.9, 0.5, 12.0), (20.0, 0.0)),
            Decision::Move { .. }
        ));
        // A fresh frame after the settle moves again.
        assert!(matches!(
            f.decide(S(11.2), &at(0.9, 0.5, 11.0), (20.0, 0.0)),
            Decision::Move { .. }
        ));
    }

    #[test]
    fn old_bearings_and_other_behaviours_hold_still() {
        let mut f = attending();
        assert_eq!(
            f.decide(S(10.0), &at(0.9, 0.5, 8.0), (0.0, 0.0)),
            Decision::Hold(Hold::Old)
        );
        for b in [Behaviour::Ambient, Behaviour::StandDown, Behaviour::Privacy] {
            f.set_behaviour(b);
            assert_eq!(
                f.decide(S(10.0), &at(0.9, 0.5, 10.0), (0.0, 0.0)),
                Decision::Hold(Hold::Off),
                "{b:?}"
            );
        }
        for b in [
            Behaviour::Attending,
            Behaviour::HesitateThenAsk,
            Behaviour::Waiting,
            Behaviour::Reassurance,
        ] {
            f.set_behaviour(b);
            assert!(
                matches!(
                    f.decide(S(10.0), &at(0.9, 0.5, 10.0), (0.0, 0.0)),
                    Decision::Move { .. }
                ),
                "{b:?}"
            );
        }
        f.pause(true);
        assert_eq!(
            f.decide(S(10.0), &at(0.9, 0.5, 10.0), (0.0, 0.0)),
            Decision::Hold(Hold::Paused)
        );
        f.pause(false);
        let mut off = settings();
        off.on = false;
        let mut g = Follow::new(off);
        g.set_behaviour(Behaviour::Attending);
        assert_eq!(
            g.decide(S(10.0), &at(0.9, 0.5, 10.0), (0.0, 0.0)),
            Decision::Hold(Hold::Off)
        );
    }

    #[test]
    fn a_nod_makes_earlier_frames_stale_too() {
        let mut f = attending();
        f.moved(S(10.0), 0.0, 5.0);
        assert_eq!(
            f.decide(S(11.0), &at(0.9, 0.5, 10.3), (0.0, 0.0)),
            Decision::Hold(Hold::Stale)
        );
        // A nod is not a follow move: no minimum interval after it.
        assert!(matches!(
            f.decide(S(11.0), &at(0.9, 0.5, 10.6), (0.0, 0.0)),
            Decision::Move { .. }
        ));
    }

    #[test]
    fn the_sweep_goes_end_to_end_and_back() {
        let s = SweepSettings {
            on: true,
            after: Duration::from_secs(60),
            range_deg: 25.0,
            step_deg: 10.0,
            step_every: Duration::from_secs(3),
            pause: Duration::from_secs(10),
            hours: Hours::ANY,
        };
        let mut sw = Sweep::new(&s);
        let mut pan = 0.0;
        let mut trace = Vec::new();
        for _ in 0..8 {
            let (d, end) = sw.next(pan);
            pan += d;
            trace.push((pan, end));
        }
        assert_eq!(
            trace,
            [
                (10.0, false),
                (20.0, false),
                (25.0, true),
                (15.0, false),
                (5.0, false),
                (-5.0, false),
                (-15.0, false),
                (-25.0, true)
            ]
        );
    }

    #[test]
    fn hours_parse_and_wrap() {
        let t = |h, m| NaiveTime::from_hms_opt(h, m, 0).unwrap();
        let day = Hours::parse("07:00-22:00").unwrap();
        assert!(day.allows(t(7, 0)) && day.allows(t(21, 59)));
        assert!(!day.allows(t(22, 0)) && !day.allows(t(3, 0)));
        let night = Hours::parse("22:00-06:00").unwrap();
        assert!(night.allows(t(23, 0)) && night.allows(t(5, 0)) && !night.allows(t(12, 0)));
        assert!(Hours::parse("").unwrap().allows(t(3, 0)));
        assert!(Hours::parse("00:00-24:00").unwrap().allows(t(23, 59)));
        for bad in ["7-22", "07:00", "25:00-06:00", "08:00-08:00"] {
            assert!(Hours::parse(bad).is_err(), "{bad}");
        }
    }
}
