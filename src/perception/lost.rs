//! A person the pose model loses while falling has not left.
//!
//! People leave upright, through an edge of the picture or a doorway. A
//! person whose box was standing and then dropping, and whom the model then
//! stops seeing (in the dark, half out of the picture at its bottom edge,
//! in dark clothes against a dark floor), is most likely on the floor: the
//! person-down rule cannot help, because there is nobody to be down. If
//! nobody is seen again within `down_s`, the fall is asked about.

use super::pose::upright_box;
use std::collections::VecDeque;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LostConfig {
    /// Seconds of the main person's boxes looked at before they were lost:
    /// a fall takes about a second from upright to the floor.
    pub window_s: f64,
    /// How far the top of the box must have come down over that window, in
    /// shares of the standing box's height (walking out keeps it level;
    /// a fall brings it down by a quarter once past 40 degrees).
    pub drop_share: f32,
    /// Seconds without anyone seen before the fall is asked about (the
    /// person-down rule's `perception.down_s`).
    pub down_s: f64,
}

impl Default for LostConfig {
    fn default() -> Self {
        LostConfig {
            window_s: 1.5,
            drop_share: 0.25,
            down_s: 4.0,
        }
    }
}

/// Box width over height at or above which a box that was standing has
/// tipped over (a body falling sideways is as wide as tall past 45
/// degrees).
const TIPPED: f32 = 0.8;
/// Seen again sooner than this, in any posture, a person was not lost: a
/// detection missed for a frame or two while someone sits down or
/// crouches is no fall, and the other rules see them again.
const SEEN_AGAIN_S: f64 = 1.0;
/// At most this many boxes kept (a stream repeating one timestamp would
/// otherwise never age any out).
const MAX_RECENT: usize = 256;

#[derive(Debug, Clone)]
pub struct LostFall {
    cfg: LostConfig,
    /// The main person's boxes over the last `window_s` while seen.
    recent: VecDeque<(f64, [f32; 4])>,
    /// When and where a person dropping out of the model's sight was last
    /// seen, and whether they were asked about: they are still lost, until
    /// seen standing.
    lost_at: Option<(f64, [f32; 4], bool)>,
}

impl LostFall {
    pub fn new(cfg: LostConfig) -> LostFall {
        LostFall {
            cfg,
            recent: VecDeque::new(),
            lost_at: None,
        }
    }

    /// One frame: the main person's box if seen (whoever the tracker
    /// follows: never a ghost, so a coat on a rack does not stand up for
    /// them), and whether a fall was already confirmed for them (then
    /// nothing more is to be asked). True exactly once per loss, when the
    /// fall is to be asked about.
    pub fn update(&mut self, t: f64, main: Option<[f32; 4]>, asked: bool) -> bool {
        if asked {
            // The fall was seen: what came before it is no lost fall.
            self.recent.clear();
            self.lost_at = None;
            return false;
        }
        match main {
            Some(b) => {
                // Seen up again ends it, and so does being seen again at
                // once; seen lying later (the camera turned to them, the
                // model found them again) does not.
                let soon = self
                    .lost_at
                    .is_some_and(|(at, _, _)| t - at < SEEN_AGAIN_S && t >= at);
                if upright_box(&b) || soon {
                    self.lost_at = None;
                }
                if self.recent.back().is_some_and(|(at, _)| t < *at) {
                    self.recent.clear();
                }
                self.recent.push_back((t, b));
                while self
                    .recent
                    .front()
                    .is_some_and(|(at, _)| t - at > self.cfg.window_s)
                    || self.recent.len() > MAX_RECENT
                {
                    self.recent.pop_front();
                }
            }
            None => {
                if let Some(&last) = self.recent.back() {
                    if self.dropping() {
                        self.lost_at = Some((last.0, last.1, false));
                    }
                    self.recent.clear();
                }
            }
        }
        match &mut self.lost_at {
            Some((at, _, asked)) if !*asked && t - *at >= self.cfg.down_s => {
                *asked = true;
                true
            }
            _ => false,
        }
    }

    /// Someone else is the main person now: their boxes are not the
    /// previous person's fall. (A loss already noticed stays: the person
    /// found again lying is often a new track.)
    pub fn forget_recent(&mut self) {
        self.recent.clear();
    }

    /// Where the person lost while falling was last seen, until they are
    /// seen standing or another rule confirmed their fall: the camera looks
    /// that way, and they are not absent.
    pub fn last_seen(&self) -> Option<[f32; 4]> {
        self.lost_at.map(|l| l.1)
    }

    /// Where to look for the person lost while falling, in shares of a
    /// `w`×`h` picture, when they went out of it at an edge (the bottom, a
    /// side): that edge, level with where they were. `None` while nobody
    /// is lost, or when they went out of sight inside the picture.
    pub fn edge_bearing(&self, w: f32, h: f32) -> Option<(f64, f64)> {
        // A box this close to an edge (a share of the picture's size) went
        // out of it there.
        const EDGE_SHARE: f32 = 0.03;
        let b = self.last_seen()?;
        if w < 1.0 || h < 1.0 {
            return None;
        }
        let (left, right) = (b[0] <= EDGE_SHARE * w, b[2] >= (1.0 - EDGE_SHARE) * w);
        let bottom = b[3] >= (1.0 - EDGE_SHARE) * h;
        if !(left || right || bottom) {
            return None;
        }
        let centre =
            |lo: f32, hi: f32, size: f32| f64::from(((lo + hi) / 2.0 / size).clamp(0.0, 1.0));
        let x = if left {
            0.0
        } else if right {
            1.0
        } else {
            centre(b[0], b[2], w)
        };
        let y = if bottom { 1.0 } else { centre(b[1], b[3], h) };
        Some((x, y))
    }

    /// Whether the boxes went from standing to dropping: the first of the
    /// window upright, and the last one tipped over or its top lower by
    /// `drop_share` of the tallest (a fall toward or away from the camera
    /// keeps the box narrow). Someone walking out of the picture keeps the
    /// top level, and the edge narrows the box.
    fn dropping(&self) -> bool {
        let (Some((_, first)), Some((_, last))) = (self.recent.front(), self.recent.back()) else {
            return false;
        };
        let tipped = (last[2] - last[0]) >= TIPPED * (last[3] - last[1]).max(1.0);
        upright_box(first) && (tipped || came_down(&self.recent, self.cfg.drop_share))
    }
}

/// Whether the boxes (oldest first) went from standing to their top come
/// down by `share` of the tallest: a fall, not a walk out of the picture.
pub(super) fn came_down(boxes: &VecDeque<(f64, [f32; 4])>, share: f32) -> bool {
    let (Some((_, first)), Some((_, last))) = (boxes.front(), boxes.back()) else {
        return false;
    };
    let tallest = boxes
        .iter()
        .map(|(_, b)| (b[3] - b[1]).max(1.0))
        .fold(0.0, f32::max);
    upright_box(first) && last[1] - first[1] >= share * tallest
}

#[cfg(test)]
mod tests {
    use super::*;

    fn standing(x: f32) -> [f32; 4] {
        [x, 60.0, x + 80.0, 300.0]
    }

    /// Frames at 15 fps from `from` to `to`, with the box `at(t)`.
    fn run(l: &mut LostFall, from: f64, to: f64, at: impl Fn(f64) -> Option<[f32; 4]>) -> Vec<f64> {
        let mut fired = Vec::new();
        let mut i = 0;
        loop {
            let t = from + f64::from(i) / 15.0;
            if t >= to {
                return fired;
            }
            if l.update(t, at(t), false) {
                fired.push(t);
            }
            i += 1;
        }
    }

    /// Standing until 5 s, then half a second of the box coming down, then
    /// nothing until `back` (standing again).
    fn falling(t: f64, back: f64) -> Option<[f32; 4]> {
        if t < 5.0 || t >= back {
            Some(standing(300.0))
        } else if t < 5.5 {
            let d = (t - 5.0) as f32 * 300.0;
            Some([280.0, 60.0 + d, 400.0, 300.0])
        } else {
            None
        }
    }

    #[test]
    fn a_person_lost_while_falling_is_asked_about_after_down_s() {
        let mut l = LostFall::new(LostConfig::default());
        let fired = run(&mut l, 0.0, 20.0, |t| falling(t, f64::INFINITY));
        assert_eq!(fired.len(), 1, "{fired:?}");
        assert!((fired[0] - (5.5 + 4.0)).abs() < 0.1, "{fired:?}");
    }

    #[test]
    fn walking_out_of_the_picture_is_leaving() {
        let mut l = LostFall::new(LostConfig::default());
        let fired = run(&mut l, 0.0, 20.0, |t| {
            let x = 300.0 + 150.0 * t as f32;
            (x < 640.0).then(|| standing(x))
        });
        assert!(fired.is_empty(), "{fired:?}");
    }

    #[test]
    fn someone_seen_again_before_down_s_ends_it() {
        let mut l = LostFall::new(LostConfig::default());
        let fired = run(&mut l, 0.0, 20.0, |t| falling(t, 7.0));
        assert!(fired.is_empty(), "{fired:?}");
    }

    #[test]
    fn sitting_down_through_a_missed_detection_is_no_lost_fall() {
        // Standing, then sitting down (the box's top comes down by a third
        // and the box widens past standing), the model missing the frame
        // at 5.6 s, then seated for good.
        let seated = [280.0, 140.0, 400.0, 300.0];
        let fired = run(&mut LostFall::new(LostConfig::default()), 0.0, 20.0, |t| {
            if t < 5.0 {
                Some(standing(300.0))
            } else if (5.58..5.62).contains(&t) {
                None
            } else if t < 5.6 {
                let d = (t - 5.0) as f32 / 0.6 * 80.0;
                Some([280.0, 60.0 + d, 400.0, 300.0])
            } else {
                Some(seated)
            }
        });
        assert!(fired.is_empty(), "{fired:?}");
    }

    #[test]
    fn found_again_lying_is_still_asked_about() {
        let mut l = LostFall::new(LostConfig::default());
        // Lost at 5.5 s; from 7 s the model finds them again, lying.
        let fired = run(&mut l, 0.0, 20.0, |t| {
            if t >= 7.0 {
                Some([200.0, 260.0, 440.0, 340.0])
            } else {
                falling(t, f64::INFINITY)
            }
        });
        assert_eq!(fired.len(), 1, "{fired:?}");
        assert!((fired[0] - 9.5).abs() < 0.1, "{fired:?}");
    }

    #[test]
    fn a_fall_already_asked_about_is_not_asked_again() {
        let mut l = LostFall::new(LostConfig::default());
        let mut fired = Vec::new();
        for i in 0..300 {
            let t = f64::from(i) / 15.0;
            let d = if t < 4.5 {
                0.0
            } else {
                (t - 4.5) as f32 * 300.0
            };
            let seen = (t < 5.0).then_some([280.0, 60.0 + d, 400.0, 300.0]);
            // The motion rule confirmed the fall as the box came down.
            let asked = (4.8..5.0).contains(&t);
            if l.update(t, seen, asked) {
                fired.push(t);
            }
        }
        assert!(fired.is_empty(), "{fired:?}");
    }
}
