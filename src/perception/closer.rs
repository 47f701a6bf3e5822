//! A closer look where the pose model lost someone falling.
//!
//! A person going down can drop out of the model's sight: small and dark
//! in a far corner, half out of the picture at its bottom edge, curled
//! against a cart. At the substream's 640×360 a body lying far away is a
//! few dozen pixels, and the model's score for it falls under the box
//! threshold. So where someone falling was lost, the frame is cropped
//! around where they were last seen, enlarged to the model's input, and
//! looked at again with a lower threshold, for a few seconds: a person
//! found there is one of the frame's people again, and the rules that
//! watch a person on the floor can do their work.
//!
//! Only the model's own view decides when to look (no rule's state), so
//! `nuni extract` and the daemon look at the same frames.

use super::pose::{Person, inside, iou};
use std::collections::VecDeque;

/// Seconds of a person's boxes looked at before they were lost: a fall
/// takes about a second from upright to the floor (the lost-fall rule's
/// window).
const WINDOW_S: f64 = 1.5;
/// How far the top of the box must have come down, in shares of its
/// tallest, for its loss to be a fall's (the lost-fall rule's threshold).
/// A box that only grew wide is not enough here, unlike for that rule: a
/// person walking across the far side of a room widens too as they turn,
/// and a closer look there finds shapes that are asked about.
const DROP_SHARE: f32 = 0.25;
/// Seconds a region is looked at after the person was last seen there: a
/// little longer than `perception.down_s` (4 s), so a person found lying
/// is seen for long enough to be asked about.
const LOOK_S: f64 = 6.0;
/// The crop's height in heights of the last box seen (a body lying takes
/// about as much room sideways as it did upright), at least this many
/// pixels, at most the frame.
const CROP_BOXES: f32 = 2.0;
const CROP_MIN_PX: f32 = 96.0;
/// Boxes at or above this overlap are one person seen twice.
const SAME: f32 = 0.3;
/// A person found by a closer look overlaps where the one lost was last
/// seen by at least this share of the smaller box: they are found where
/// they went down. (A low threshold finds shapes anywhere in a crop; one
/// above the fallen person, taken for them standing, ended a lost fall.)
const NEAR: f32 = 0.2;
/// At most this many regions looked at at once, and boxes kept per person
/// (a stream repeating one timestamp would otherwise never age any out).
const MAX_LOOKS: usize = 2;
const MAX_BOXES: usize = 256;

/// A rectangle of the frame to look at again: `x`, `y`, width, height in
/// whole pixels, inside the frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Crop {
    pub x: usize,
    pub y: usize,
    pub w: usize,
    pub h: usize,
}

impl Crop {
    /// Around `b` in a `w`×`h` frame: `CROP_BOXES` of its larger side, of
    /// the frame's aspect, moved inside the frame. `None` for a frame of
    /// no size.
    fn around(b: &[f32; 4], w: usize, h: usize) -> Option<Crop> {
        if w < 2 || h < 2 {
            return None;
        }
        let (fw, fh) = (w as f32, h as f32);
        let side = (b[2] - b[0]).max(b[3] - b[1]).max(1.0);
        let ch = (side * CROP_BOXES).clamp(CROP_MIN_PX.min(fh), fh);
        let cw = (ch * fw / fh).min(fw);
        let (cx, cy) = ((b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0);
        let x = (cx - cw / 2.0).clamp(0.0, fw - cw);
        let y = (cy - ch / 2.0).clamp(0.0, fh - ch);
        let (x, y) = (x.floor() as usize, y.floor() as usize);
        let (cw, ch) = (cw.round() as usize, ch.round() as usize);
        Some(Crop {
            x,
            y,
            w: cw.clamp(1, w - x),
            h: ch.clamp(1, h - y),
        })
    }

    /// The crop's pixels, copied out of a packed RGB frame `w` wide.
    fn pixels(&self, rgb: &[u8], w: usize) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.w * self.h * 3);
        for row in self.y..self.y + self.h {
            let start = (row * w + self.x) * 3;
            out.extend_from_slice(&rgb[start..start + self.w * 3]);
        }
        out
    }

    /// A person found in the crop, in the frame's pixels.
    fn into_frame(self, mut p: Person) -> Person {
        let (dx, dy) = (self.x as f32, self.y as f32);
        p.bbox = [
            p.bbox[0] + dx,
            p.bbox[1] + dy,
            p.bbox[2] + dx,
            p.bbox[3] + dy,
        ];
        for k in &mut p.keypoints {
            k[0] += dx;
            k[1] += dy;
        }
        p
    }
}

/// A region being looked at: where the person was last seen, and when.
#[derive(Debug, Clone, Copy)]
struct Look {
    last: [f32; 4],
    seen_at: f64,
}

/// What the model saw of the people in the last frames, and where it is
/// looking again.
#[derive(Debug, Default)]
pub(crate) struct Closer {
    /// Each person the model sees, their boxes over the last `WINDOW_S`.
    tracks: Vec<VecDeque<(f64, [f32; 4])>>,
    looks: Vec<Look>,
}

impl Closer {
    /// After the model's pass over a frame at `t` (`rgb`, `w`×`h`) found
    /// `found`: where a person falling was lost (now, or in the last
    /// `LOOK_S` and not found since), `look` runs the model at its lower
    /// threshold on the crop around them, and the person it finds there
    /// joins `found`. A failed look is the frame's failure.
    pub(crate) fn see<E>(
        &mut self,
        t: f64,
        (rgb, w, h): (&[u8], usize, usize),
        found: &mut Vec<Person>,
        mut look: impl FnMut(&[u8], usize, usize) -> Result<Vec<Person>, E>,
    ) -> Result<(), E> {
        if rgb.len() < w * h * 3 {
            return Ok(());
        }
        self.track(t, found);
        // Seen again by the model itself, or not seen for too long: done.
        self.looks.retain(|l| {
            t - l.seen_at <= LOOK_S
                && t >= l.seen_at
                && !found.iter().any(|p| iou(&p.bbox, &l.last) >= SAME)
        });
        for l in &mut self.looks {
            let Some(crop) = Crop::around(&l.last, w, h) else {
                continue;
            };
            let seen = look(&crop.pixels(rgb, w), crop.w, crop.h)?;
            // The one most like the person lost there (the crop may hold
            // someone the model saw already: they are not found twice).
            let best = seen
                .into_iter()
                .map(|p| crop.into_frame(p))
                .filter(|p| !found.iter().any(|f| iou(&f.bbox, &p.bbox) >= SAME))
                .filter(|p| overlap(&p.bbox, &l.last) >= NEAR)
                .max_by(|a, b| {
                    let near = |p: &Person| iou(&p.bbox, &l.last) + p.score;
                    near(a).total_cmp(&near(b))
                });
            if let Some(p) = best {
                l.last = p.bbox;
                l.seen_at = t;
                found.push(p);
            }
        }
        Ok(())
    }

    /// The model's people at `t` continue the tracks they overlap most; a
    /// track that nobody continues was lost, and when its boxes were a
    /// fall's, its region is looked at.
    fn track(&mut self, t: f64, found: &[Person]) {
        let mut taken = vec![false; self.tracks.len()];
        let mut next = Vec::with_capacity(found.len());
        for p in found {
            let best = self
                .tracks
                .iter()
                .enumerate()
                .filter(|(i, tr)| !taken[*i] && tr.back().is_some())
                .map(|(i, tr)| (i, iou(&tr.back().expect("filtered").1, &p.bbox)))
                .filter(|(_, o)| *o >= SAME)
                .max_by(|a, b| a.1.total_cmp(&b.1));
            let mut tr = match best {
                Some((i, _)) => {
                    taken[i] = true;
                    std::mem::take(&mut self.tracks[i])
                }
                None => VecDeque::new(),
            };
            if tr.back().is_some_and(|(at, _)| t < *at) {
                tr.clear();
            }
            tr.push_back((t, p.bbox));
            while tr.front().is_some_and(|(at, _)| t - at > WINDOW_S) || tr.len() > MAX_BOXES {
                tr.pop_front();
            }
            next.push(tr);
        }
        for (i, tr) in self.tracks.iter().enumerate() {
            if taken[i] || !super::lost::came_down(tr, DROP_SHARE) {
                continue;
            }
            let &(at, last) = tr.back().expect("came_down has boxes");
            if self.looks.len() < MAX_LOOKS
                && !self.looks.iter().any(|l| iou(&l.last, &last) >= SAME)
            {
                self.looks.push(Look { last, seen_at: at });
            }
        }
        self.tracks = next;
    }
}

/// The area two boxes share, in shares of the smaller one.
fn overlap(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    inside(a, b).max(inside(b, a))
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: usize = 640;
    const H: usize = 360;

    fn person(b: [f32; 4], score: f32) -> Person {
        Person {
            bbox: b,
            score,
            keypoints: vec![[b[0], b[1], 0.9]; 17],
        }
    }

    /// The person the closer look finds, in pixels from the crop's
    /// centre, and the crops it was asked to look at.
    struct Looker {
        finds: Option<[f32; 4]>,
        crops: Vec<(usize, usize)>,
    }

    impl Looker {
        fn look(&mut self, rgb: &[u8], w: usize, h: usize) -> Result<Vec<Person>, ()> {
            assert_eq!(rgb.len(), w * h * 3, "the crop's own pixels");
            self.crops.push((w, h));
            let (cx, cy) = (w as f32 / 2.0, h as f32 / 2.0);
            Ok(self
                .finds
                .iter()
                .map(|b| person([cx + b[0], cy + b[1], cx + b[2], cy + b[3]], 0.18))
                .collect())
        }
    }

    /// Frames at 15 fps from `from` to `to`, with the model seeing `at(t)`;
    /// each frame's people after the closer look.
    fn run(
        c: &mut Closer,
        looker: &mut Looker,
        from: f64,
        to: f64,
        at: impl Fn(f64) -> Vec<Person>,
    ) -> Vec<(f64, Vec<Person>)> {
        let rgb = vec![0u8; W * H * 3];
        let mut out = Vec::new();
        let mut i = 0;
        loop {
            let t = from + f64::from(i) / 15.0;
            if t >= to {
                return out;
            }
            let mut found = at(t);
            c.see(t, (&rgb, W, H), &mut found, |p, w, h| looker.look(p, w, h))
                .unwrap();
            out.push((t, found));
            i += 1;
        }
    }

    /// Standing at x = 300 until 5 s, then half a second coming down, then
    /// unseen by the model.
    fn falling_at(t: f64) -> Vec<Person> {
        if t < 5.0 {
            vec![person([300.0, 60.0, 380.0, 300.0], 0.9)]
        } else if t < 5.5 {
            let d = (t - 5.0) as f32 * 300.0;
            vec![person([280.0, 60.0 + d, 400.0, 300.0], 0.8)]
        } else {
            vec![]
        }
    }

    #[test]
    fn where_a_falling_person_was_lost_the_crop_is_looked_at_and_they_are_found() {
        let mut c = Closer::default();
        // Found lying a little below the crop's centre.
        let mut looker = Looker {
            finds: Some([-80.0, -5.0, 80.0, 45.0]),
            crops: vec![],
        };
        let frames = run(&mut c, &mut looker, 0.0, 12.0, falling_at);
        let before: Vec<_> = frames.iter().filter(|(t, _)| *t < 5.5).collect();
        assert!(before.iter().all(|(_, p)| p.len() == 1), "nothing added");
        // Every frame after the loss holds the person found closer, in the
        // frame's pixels: the crop is around the last box (its centre at
        // (340, ~270), two box heights of ~90 px tall, so 180×320).
        let after: Vec<_> = frames.iter().filter(|(t, _)| *t >= 5.5).collect();
        assert!(after.iter().all(|(_, p)| p.len() == 1));
        let (_, first) = after[0];
        let crop = Crop::around(&falling_at(5.49)[0].bbox, W, H).unwrap();
        assert_eq!((crop.w, crop.h), looker.crops[0]);
        assert!(crop.h < H && crop.w < W, "a closer look: {crop:?}");
        let (cx, cy) = (
            crop.x as f32 + crop.w as f32 / 2.0,
            crop.y as f32 + crop.h as f32 / 2.0,
        );
        assert_eq!(first[0].bbox, [cx - 80.0, cy - 5.0, cx + 80.0, cy + 45.0]);
        assert_eq!(first[0].keypoints[0][0], cx - 80.0);
        // Found every frame, so still looked at after LOOK_S.
        assert_eq!(looker.crops.len(), after.len());
    }

    #[test]
    fn a_look_that_finds_nobody_ends_after_look_s() {
        let mut c = Closer::default();
        let mut looker = Looker {
            finds: None,
            crops: vec![],
        };
        let frames = run(&mut c, &mut looker, 0.0, 15.0, falling_at);
        assert!(frames.iter().all(|(t, p)| *t < 5.5 || p.is_empty()));
        // The last box was seen at ~5.47 s: looked at until ~11.47 s.
        let n = looker.crops.len();
        assert!((89..=92).contains(&n), "{n} looks in 6 s at 15 fps");
    }

    #[test]
    fn walking_out_turning_on_the_far_side_or_a_box_missed_while_standing_is_no_look() {
        let mut c = Closer::default();
        let mut looker = Looker {
            finds: Some([0.0, 0.0, 50.0, 150.0]),
            crops: vec![],
        };
        // Walking to the right edge, level, then gone.
        run(&mut c, &mut looker, 0.0, 10.0, |t| {
            let x = (t * 60.0) as f32;
            if x > 640.0 {
                vec![]
            } else {
                vec![person([x - 40.0, 60.0, x.min(640.0), 300.0], 0.9)]
            }
        });
        // Turning on the far side: the box widens as wide as tall, its
        // top level, then the model loses them.
        run(&mut c, &mut looker, 20.0, 25.0, |t| {
            if t < 22.0 {
                let w = 30.0 + (t - 20.0) as f32 * 15.0;
                vec![person([300.0, 110.0, 300.0 + w, 172.0], 0.8)]
            } else {
                vec![]
            }
        });
        // Standing, with missed frames.
        run(&mut c, &mut looker, 10.0, 20.0, |t| {
            if (t * 15.0) as u64 % 7 == 0 {
                vec![]
            } else {
                vec![person([300.0, 60.0, 380.0, 300.0], 0.9)]
            }
        });
        assert!(looker.crops.is_empty(), "{:?}", looker.crops);
    }

    #[test]
    fn the_model_seeing_them_again_ends_the_look_and_nobody_is_found_twice() {
        let mut c = Closer::default();
        let lying = [260.0, 230.0, 420.0, 300.0];
        let mut looker = Looker {
            finds: None,
            crops: vec![],
        };
        run(&mut c, &mut looker, 0.0, 7.0, falling_at);
        let looked = looker.crops.len();
        assert!(looked > 0);
        // The model finds them lying itself: no more looks.
        let frames = run(&mut c, &mut looker, 7.0, 9.0, |_| vec![person(lying, 0.5)]);
        assert_eq!(looker.crops.len(), looked);
        assert!(frames.iter().all(|(_, p)| p.len() == 1));

        // A look whose crop holds someone the model saw already adds
        // nobody.
        let mut c = Closer::default();
        let crop = Crop::around(&falling_at(5.49)[0].bbox, W, H).unwrap();
        let other = [330.0, 230.0, 370.0, 300.0];
        let (cx, cy) = (
            crop.x as f32 + crop.w as f32 / 2.0,
            crop.y as f32 + crop.h as f32 / 2.0,
        );
        let in_crop = [other[0] - cx, other[1] - cy, other[2] - cx, other[3] - cy];
        let mut looker = Looker {
            finds: Some(in_crop),
            crops: vec![],
        };
        let frames = run(&mut c, &mut looker, 0.0, 7.0, |t| {
            let mut p = falling_at(t);
            if t >= 5.5 {
                p.push(person(other, 0.7));
            }
            p
        });
        assert!(!looker.crops.is_empty());
        assert!(frames.iter().all(|(t, p)| *t < 5.5 || p.len() == 1));
    }

    #[test]
    fn a_shape_the_closer_look_finds_away_from_where_they_went_down_is_not_them() {
        let mut c = Closer::default();
        // Above the last box (its top at 200), not touching it: the
        // crop's top rows.
        let mut looker = Looker {
            finds: Some([-25.0, -120.0, 25.0, -60.0]),
            crops: vec![],
        };
        let frames = run(&mut c, &mut looker, 0.0, 8.0, falling_at);
        assert!(!looker.crops.is_empty(), "looked");
        assert!(
            frames.iter().all(|(t, p)| *t < 5.5 || p.is_empty()),
            "nobody found"
        );
    }

    #[test]
    fn crops_stay_inside_the_frame_and_enlarge_small_people() {
        // At the bottom edge, half out of the picture.
        let c = Crop::around(&[500.0, 330.0, 640.0, 360.0], W, H).unwrap();
        assert!(c.x + c.w <= W && c.y + c.h <= H, "{c:?}");
        assert_eq!(c.h, 280);
        // A far, small person: a crop a fifth of the frame's height.
        let c = Crop::around(&[100.0, 100.0, 115.0, 130.0], W, H).unwrap();
        assert_eq!((c.w, c.h), (171, 96));
        // A big one: the whole frame, no more.
        let c = Crop::around(&[0.0, 0.0, 640.0, 360.0], W, H).unwrap();
        assert_eq!(
            c,
            Crop {
                x: 0,
                y: 0,
                w: W,
                h: H
            }
        );
        assert!(Crop::around(&[0.0, 0.0, 1.0, 1.0], 1, 1).is_none());
        // The pixels copied are the crop's.
        let rgb: Vec<u8> = (0..4 * 3 * 3).map(|i| i as u8).collect();
        let c = Crop {
            x: 1,
            y: 1,
            w: 2,
            h: 2,
        };
        assert_eq!(
            c.pixels(&rgb, 4),
            [15, 16, 17, 18, 19, 20, 27, 28, 29, 30, 31, 32]
        );
    }
}
