//! Instantaneous pose rules (SPEC §3): the `waving` and `palm` gestures and
//! the `possible_collapse` geometry. Pure: a person's pose and a time in,
//! a yes or no out, with a few seconds of history.
//!
//! Lengths are measured in shoulder widths, so the rules do not depend on
//! how far the person is from the camera.

use super::pose::{Person, kp};
use std::collections::VecDeque;

/// Body geometry of one frame, with missing keypoints as `None`.
#[derive(Debug, Clone, Copy)]
pub struct Body {
    pub shoulder_mid: (f32, f32),
    pub shoulder_width: f32,
    /// The unit of a hand's movements: the shoulder width, or half the
    /// torso's length when that is more (a person turned side-on).
    pub reach: f32,
    pub hip_mid: Option<(f32, f32)>,
    pub nose: Option<(f32, f32)>,
    pub ears: [Option<(f32, f32)>; 2],
    pub eyes: [Option<(f32, f32)>; 2],
    pub wrists: [Option<(f32, f32)>; 2],
}

fn mid(a: (f32, f32), b: (f32, f32)) -> (f32, f32) {
    ((a.0 + b.0) / 2.0, (a.1 + b.1) / 2.0)
}

pub fn dist(a: (f32, f32), b: (f32, f32)) -> f32 {
    ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt()
}

impl Body {
    /// Needs both shoulders; everything else may be missing.
    pub fn of(p: &Person, min_conf: f32) -> Option<Body> {
        let ls = p.point(kp::LEFT_SHOULDER, min_conf)?;
        let rs = p.point(kp::RIGHT_SHOULDER, min_conf)?;
        let pt = |i| p.point(i, min_conf);
        let hip_mid = match (pt(kp::LEFT_HIP), pt(kp::RIGHT_HIP)) {
            (Some(a), Some(b)) => Some(mid(a, b)),
            (a, b) => a.or(b),
        };
        let sw = dist(ls, rs).max(p.width() * 0.25).max(1.0);
        // Turned side-on, the shoulders are a few pixels apart, and a
        // hand's swing or its distance from the face measured in them
        // becomes huge (a hand raising a bottle to drink "waves"): the
        // torso's half length is the least such a length may be measured
        // in (facing the camera, the shoulders are wider than that, and
        // nothing changes).
        let half_torso = hip_mid.map_or(0.0, |h| dist(mid(ls, rs), h) * SIDE_ON_FLOOR);
        Some(Body {
            shoulder_mid: mid(ls, rs),
            shoulder_width: sw,
            reach: sw.max(half_torso),
            hip_mid,
            nose: pt(kp::NOSE),
            ears: [pt(kp::LEFT_EAR), pt(kp::RIGHT_EAR)],
            eyes: [pt(kp::LEFT_EYE), pt(kp::RIGHT_EYE)],
            wrists: [pt(kp::LEFT_WRIST), pt(kp::RIGHT_WRIST)],
        })
    }

    /// Where the head is: the nose, or the eyes or ears around it.
    pub fn head(&self) -> Option<(f32, f32)> {
        self.nose
            .or_else(|| match self.eyes {
                [Some(a), Some(b)] => Some(mid(a, b)),
                [a, b] => a.or(b),
            })
            .or_else(|| self.ears[0].or(self.ears[1]))
    }

    /// Whether the torso is roughly vertical (within 45 degrees), so that
    /// "up" in the image is up for the person. Lying down, a hand "above"
    /// the shoulders in the image is nothing of the sort.
    pub fn upright(&self) -> bool {
        match self.hip_mid {
            Some(h) => {
                let (dx, dy) = (h.0 - self.shoulder_mid.0, h.1 - self.shoulder_mid.1);
                dy > 0.0 && dx.abs() <= dy
            }
            None => self
                .head()
                .is_some_and(|h| h.1 < self.shoulder_mid.1 - 0.3 * self.shoulder_width),
        }
    }

    /// A wrist up at shoulder height or above, away from the face (a hand
    /// at the face is scratching, drinking or holding the head, not a
    /// gesture to the device), on an upright torso.
    pub fn raised_hand(&self, side: usize) -> Option<(f32, f32)> {
        if !self.upright() {
            return None;
        }
        let w = self.wrists[side]?;
        let above = w.1 < self.shoulder_mid.1 - 0.1 * self.shoulder_width;
        let face_clear = self.head().is_none_or(|h| dist(w, h) > 0.6 * self.reach);
        (above && face_clear).then_some(w)
    }

    /// The torso seen whole, upright and turned to the camera: hips found
    /// (a body cut off at the shoulders can be lying down), the torso
    /// vertical, and the shoulders broad for its length.
    pub fn facing_upright(&self) -> bool {
        let Some(h) = self.hip_mid else { return false };
        let torso = dist(h, self.shoulder_mid) / self.shoulder_width;
        // Facing: shoulders at least 0.4 of the torso's length (about 2.5
        // shoulder widths is a person turned side-on); under 0.8 is not a
        // torso but a detector's guess.
        self.upright() && (PALM_TORSO_MIN..=PALM_TORSO_MAX).contains(&torso)
    }

    /// An open hand held up to the device on purpose (the privacy gesture):
    /// a raised hand, at least `head_clearance` shoulder widths from the
    /// head, on a person upright and facing the camera. A hand resting on
    /// the head or a lying person's arm is not one.
    pub fn open_palm(&self, side: usize, head_clearance: f32) -> Option<(f32, f32)> {
        let w = self.raised_hand(side)?;
        let clear = self
            .head()
            .is_none_or(|h| dist(w, h) >= head_clearance * self.shoulder_width);
        (self.facing_upright() && clear).then_some(w)
    }
}

/// The least shoulder width, as a share of the torso's length (facing the
/// camera: 0.6-0.9; side-on: 0.1-0.3).
const SIDE_ON_FLOOR: f32 = 0.5;

/// Torso length, in shoulder widths, of someone facing the camera.
const PALM_TORSO_MIN: f32 = 0.8;
const PALM_TORSO_MAX: f32 = 2.5;

/// Recent positions of one raised hand, in shoulder widths from the
/// shoulder midpoint.
#[derive(Debug, Clone, Default)]
struct HandTrace {
    samples: VecDeque<(f64, f32, f32)>,
}

impl HandTrace {
    fn push(&mut self, t: f64, pos: Option<(f32, f32)>, horizon: f64) {
        match pos {
            Some((x, y)) => self.samples.push_back((t, x, y)),
            // Lowering the hand ends the gesture.
            None => self.samples.clear(),
        }
        while self.samples.front().is_some_and(|s| t - s.0 > horizon) {
            self.samples.pop_front();
        }
    }

    fn span(&self) -> f64 {
        match (self.samples.front(), self.samples.back()) {
            (Some(a), Some(b)) => b.0 - a.0,
            _ => 0.0,
        }
    }

    /// Side-to-side reversals whose swing is at least `amp` (a zig-zag
    /// with hysteresis, so jitter smaller than `amp` never counts).
    fn reversals(&self, amp: f32) -> usize {
        let mut xs = self.samples.iter().map(|s| s.1);
        let Some(first) = xs.next() else { return 0 };
        let (mut dir, mut extreme, mut count) = (0i8, first, 0);
        for x in xs {
            match dir {
                0 if x - first >= amp => (dir, extreme) = (1, x),
                0 if first - x >= amp => (dir, extreme) = (-1, x),
                1 if x > extreme => extreme = x,
                1 if extreme - x >= amp => (dir, extreme, count) = (-1, x, count + 1),
                -1 if x < extreme => extreme = x,
                -1 if x - extreme >= amp => (dir, extreme, count) = (1, x, count + 1),
                _ => {}
            }
        }
        count
    }

    /// How far the hand strayed from where it was on average.
    fn wander(&self) -> f32 {
        let n = self.samples.len().max(1) as f32;
        let (mx, my) = self
            .samples
            .iter()
            .fold((0.0, 0.0), |a, s| (a.0 + s.1, a.1 + s.2));
        let (mx, my) = (mx / n, my / n);
        self.samples
            .iter()
            .map(|s| dist((s.1, s.2), (mx, my)))
            .fold(0.0, f32::max)
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GestureConfig {
    /// Seconds of hand history the waving rule looks at.
    pub wave_window_s: f64,
    /// Side-to-side reversals needed in that window.
    pub wave_reversals: usize,
    /// The smallest swing that counts, in shoulder widths.
    pub wave_amplitude: f32,
    /// How long a raised open hand must stay still to be `palm`.
    pub palm_hold_s: f64,
    /// How still, in shoulder widths.
    pub palm_stillness: f32,
    /// How far from the head a palm must be held, in shoulder widths: a
    /// hand resting on the head (measured 0.6-0.7 on real clips) is not one.
    pub palm_head_clearance: f32,
}

impl Default for GestureConfig {
    fn default() -> Self {
        GestureConfig {
            wave_window_s: 1.5,
            wave_reversals: 2,
            wave_amplitude: 0.25,
            palm_hold_s: 1.0,
            palm_stillness: 0.15,
            palm_head_clearance: 0.85,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Gestures {
    pub waving: bool,
    pub palm: bool,
}

#[derive(Debug, Clone, Default)]
pub struct GestureRules {
    cfg: GestureConfig,
    hands: [HandTrace; 2],
    /// The same hands, counted only while held as a deliberate open palm.
    palms: [HandTrace; 2],
}

impl GestureRules {
    pub fn new(cfg: GestureConfig) -> GestureRules {
        GestureRules {
            cfg,
            hands: Default::default(),
            palms: Default::default(),
        }
    }

    pub fn reset(&mut self) {
        self.hands = Default::default();
        self.palms = Default::default();
    }

    pub fn update(&mut self, t: f64, body: Option<&Body>) -> Gestures {
        let horizon = self.cfg.wave_window_s.max(self.cfg.palm_hold_s);
        let mut g = Gestures::default();
        let rel = |b: &Body, w: (f32, f32)| {
            (
                (w.0 - b.shoulder_mid.0) / b.reach,
                (w.1 - b.shoulder_mid.1) / b.reach,
            )
        };
        for side in 0..2 {
            let raised = body.and_then(|b| b.raised_hand(side).map(|w| rel(b, w)));
            let h = &mut self.hands[side];
            h.push(t, raised, horizon);
            let waving = h.reversals(self.cfg.wave_amplitude) >= self.cfg.wave_reversals;
            let palm = body.and_then(|b| {
                b.open_palm(side, self.cfg.palm_head_clearance)
                    .map(|w| rel(b, w))
            });
            let p = &mut self.palms[side];
            p.push(t, palm, horizon);
            let still =
                p.span() >= self.cfg.palm_hold_s * 0.95 && p.wander() <= self.cfg.palm_stillness;
            g.waving |= waving;
            g.palm |= still && !waving;
        }
        g
    }
}

/// One value over the last moments: whether it has held still. One
/// sample at least `hold` old is kept, whatever the frame rate.
#[derive(Debug, Clone, Default)]
pub(crate) struct Still {
    samples: VecDeque<(f64, f32)>,
}

impl Still {
    /// `v` at `t`; true once the samples span `hold` seconds and stay
    /// within `within` of each other.
    pub(crate) fn held(&mut self, t: f64, v: f32, hold: f64, within: f32) -> bool {
        self.samples.push_back((t, v));
        while self.samples.len() > 2 && t - self.samples[1].0 >= hold {
            self.samples.pop_front();
        }
        let span = t - self.samples.front().map_or(t, |s| s.0);
        let (lo, hi) = self
            .samples
            .iter()
            .fold((f32::MAX, f32::MIN), |(lo, hi), s| {
                (lo.min(s.1), hi.max(s.1))
            });
        span >= hold && hi - lo <= within
    }

    pub(crate) fn clear(&mut self) {
        self.samples.clear();
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CollapseConfig {
    /// Width/height at or above which the person is lying (paper: 1.35).
    pub ratio: f32,
    /// Width/height at or below which the person is upright. 0.5 is a
    /// body tilted about 12 degrees: a person lying down deliberately over
    /// 10 s takes more than 4 s from here to 1.35, a fall well under one.
    pub upright_ratio: f32,
    /// Seconds from last upright to lying that still count as a fall
    /// (paper: 4).
    pub window_s: f64,
    /// The hips must drop by this share of the standing box height: sitting
    /// down drops them about 0.3, a fall to the floor seen from above more
    /// than 0.8 (measured on the elevated frontal clips: 0.9-1.2).
    pub hip_drop_share: f32,
    /// ...and the box must have widened to this width/height: still
    /// standing or bending over (0.35-0.65 on real clips) is not a fall.
    pub hip_drop_min_ratio: f32,
}

/// `possible_collapse`: a recent vertical-to-horizontal transition of the
/// person's box, or, for a fall toward or away from the camera (which
/// leaves the box nearly as tall as it was), the hips dropping by most of
/// the standing height within the same window while the box widens. Lying
/// still, however long, never fires.
#[derive(Debug, Clone)]
pub struct CollapseRule {
    cfg: CollapseConfig,
    last_upright: Option<f64>,
    /// Upright frames of the window: time, hip height in the image, box
    /// height.
    upright: VecDeque<(f64, f32, f32)>,
    /// The last second of a posture between upright and lying: hip
    /// height, box height.
    between: Still,
    /// Where the person sat still (time, hip height, box height) since they
    /// were last upright.
    seat: Option<(f64, f32, f32)>,
}

/// Seconds a posture between standing and lying must be held, upright and
/// with the hips still, to be sitting: a fall passes through it in about
/// half a second; someone who sits on a bed and then lies down on it
/// pauses there (0.8 s on the real clip).
const SEAT_HOLD_S: f64 = 0.7;
/// How still the hips must stay for that, in box heights.
const SEAT_STILL: f32 = 0.08;
/// From a seat, only going lower than it is a fall (off a chair or the bed
/// to the floor), by this share of the seated box height; lying back on
/// the bed keeps the hips where they were.
const SEAT_DROP: f32 = 0.3;

impl CollapseRule {
    pub fn new(cfg: CollapseConfig) -> CollapseRule {
        CollapseRule {
            cfg,
            last_upright: None,
            upright: VecDeque::new(),
            between: Still::default(),
            seat: None,
        }
    }

    pub fn reset(&mut self) {
        self.last_upright = None;
        self.upright.clear();
        self.between.clear();
        self.seat = None;
    }

    pub fn update(&mut self, t: f64, person: Option<&Person>, body: Option<&Body>) -> bool {
        let Some(p) = person else { return false };
        let r = p.width() / p.height().max(1.0);
        while self
            .upright
            .front()
            .is_some_and(|u| t - u.0 > self.cfg.window_s)
        {
            self.upright.pop_front();
        }
        let hip = body.and_then(|b| b.hip_mid).map(|h| h.1);
        if r <= self.cfg.upright_ratio {
            self.last_upright = Some(t);
            if let Some(h) = hip {
                self.upright.push_back((t, h, p.height()));
            }
            self.between.clear();
            self.seat = None;
            return false;
        }
        match hip {
            // Sitting: the torso upright, the box no longer tall.
            Some(h) if r < self.cfg.ratio && body.is_some_and(|b| b.upright()) => {
                if self
                    .between
                    .held(t, h, SEAT_HOLD_S, SEAT_STILL * p.height())
                {
                    // Sat down: what came before is not the start of a fall.
                    // The seat follows the hips: a descent slow enough to
                    // look still at every moment is lying down, not falling
                    // (as the fall window says of a slow tilt).
                    self.seat = Some((t, h, p.height()));
                    self.last_upright = None;
                    self.upright.clear();
                }
            }
            _ => self.between.clear(),
        }
        let from_seat = self.seat.is_some_and(|(at, h0, tall)| {
            t - at <= self.cfg.window_s
                && (r >= self.cfg.ratio || body.is_some_and(|b| !b.upright()))
                && hip.is_some_and(|h| h - h0 >= SEAT_DROP * tall)
        });
        let tipped = r >= self.cfg.ratio
            && self
                .last_upright
                .is_some_and(|u| t - u <= self.cfg.window_s);
        // Walking toward an elevated camera also brings the hips down the
        // image, but upright and in a tall box; a body on the floor is in
        // a wide box or has its torso tilted past 45 degrees (a box cut off
        // by the frame's edge can look tall).
        let down = r >= self.cfg.hip_drop_min_ratio || body.is_some_and(|b| !b.upright());
        let dropped = down
            && hip.is_some_and(|h| {
                self.upright
                    .iter()
                    .any(|&(_, h0, tall)| h - h0 >= self.cfg.hip_drop_share * tall)
            });
        tipped || dropped || from_seat
    }
}
