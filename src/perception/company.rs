//! Company in the room: a second person who moves (a carer, a visitor
//! walking about). In a single-occupancy room someone else on the floor
//! with the resident is help already there, not a fall nobody saw, so while
//! company is present distress cues are recorded but start no question.
//!
//! Only movement counts: a painting, a poster or a seated visitor who sits
//! still is detected as a person but never becomes company, and a
//! passer-by must stay in view for `after_s` before they do.
//!
//! Pure: boxes and times in, a change of "company present" out.

use super::pose::iou;
use std::collections::VecDeque;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CompanyConfig {
    /// Seconds a second person must be tracked, and moving, before they
    /// count as company.
    pub after_s: f64,
}

impl Default for CompanyConfig {
    fn default() -> Self {
        CompanyConfig { after_s: 3.0 }
    }
}

/// Seconds of a track's boxes its movement is judged on; company also
/// lasts this long after the person stops moving.
const MOTION_WINDOW_S: f64 = 3.0;
/// How far the box must travel or change within that window, in its own
/// heights: a seated person talking moves their box 0.05-0.1, a person
/// walking, bending or kneeling well over 0.3.
const MIN_MOTION: f32 = 0.25;
/// Overlap that continues a track from one frame to the next.
const MIN_IOU: f32 = 0.2;
/// Seconds a track may go unseen (occluded by the resident) and continue.
const LOST_AFTER_S: f64 = 1.0;
/// The most a box may change from one frame to the next and still be the
/// same person, in its heights: someone walking moves a few hundredths a
/// frame; a jump is the detector merging them with the resident passing
/// in front, which is not the still figure moving.
const MAX_JUMP: f32 = 0.2;

/// Share of the window's frames a track must be seen in: a person in the
/// room is detected nearly every frame; a flickering partial detection
/// (the detector's passing guess at a limb or a shadow) is not.
const MIN_SEEN: f32 = 0.7;
/// Share of a box inside a larger one that makes it a duplicate.
const NESTED: f32 = 0.7;

fn area(b: &[f32; 4]) -> f32 {
    (b[2] - b[0]).max(0.0) * (b[3] - b[1]).max(0.0)
}

/// The share of `a` that lies inside `b`.
fn inside(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    iw * ih / area(a).max(1.0)
}

#[derive(Debug, Clone)]
struct Other {
    bbox: [f32; 4],
    first_seen: f64,
    last_seen: f64,
    /// Recent boxes: time, centre x, centre y, height.
    boxes: VecDeque<(f64, f32, f32, f32)>,
}

impl Other {
    fn new(t: f64, bbox: [f32; 4]) -> Other {
        let mut o = Other {
            bbox,
            first_seen: t,
            last_seen: t,
            boxes: VecDeque::new(),
        };
        o.see(t, bbox);
        o
    }

    /// Whether `bbox` can be this track's next box.
    fn continues(&self, bbox: &[f32; 4]) -> bool {
        let (a, b) = (&self.bbox, bbox);
        let h = (a[3] - a[1]).max(1.0);
        let travel = (((a[0] + a[2]) - (b[0] + b[2])).powi(2)
            + ((a[1] + a[3]) - (b[1] + b[3])).powi(2))
        .sqrt()
            / 2.0;
        iou(a, b) >= MIN_IOU && (travel + ((b[3] - b[1]) - h).abs()) / h <= MAX_JUMP
    }

    fn see(&mut self, t: f64, bbox: [f32; 4]) {
        self.bbox = bbox;
        self.last_seen = t;
        let h = (bbox[3] - bbox[1]).max(1.0);
        self.boxes
            .push_back((t, (bbox[0] + bbox[2]) / 2.0, (bbox[1] + bbox[3]) / 2.0, h));
        while self
            .boxes
            .front()
            .is_some_and(|b| t - b.0 > MOTION_WINDOW_S)
        {
            self.boxes.pop_front();
        }
    }

    /// The largest change between any two of the recent boxes (centre
    /// travel plus change of height), in the track's typical height.
    fn motion(&self) -> f32 {
        let tall = self.boxes.iter().map(|b| b.3).fold(1.0, f32::max);
        let mut most = 0.0f32;
        for (i, a) in self.boxes.iter().enumerate() {
            for b in self.boxes.iter().skip(i + 1) {
                let travel = ((a.1 - b.1).powi(2) + (a.2 - b.2).powi(2)).sqrt();
                most = most.max((travel + (a.3 - b.3).abs()) / tall);
            }
        }
        most
    }
}

#[derive(Debug, Clone, Default)]
pub struct CompanyWatch {
    cfg: CompanyConfig,
    others: Vec<Other>,
    /// Times of the frames within the motion window.
    frames: VecDeque<f64>,
    present: bool,
}

impl CompanyWatch {
    pub fn new(cfg: CompanyConfig) -> CompanyWatch {
        CompanyWatch {
            cfg,
            others: Vec::new(),
            frames: VecDeque::new(),
            present: false,
        }
    }

    pub fn present(&self) -> bool {
        self.present
    }

    /// Everyone in view but the main person, this frame. Returns the new
    /// value when company arrives or leaves.
    pub fn update(&mut self, t: f64, others: &[[f32; 4]]) -> Option<bool> {
        // A box mostly inside another's is the detector's second guess at
        // that person (their upper body), not someone else.
        let others: Vec<[f32; 4]> = others
            .iter()
            .enumerate()
            .filter(|(i, a)| {
                !others
                    .iter()
                    .enumerate()
                    .any(|(j, b)| j != *i && area(b) > area(a) && inside(a, b) >= NESTED)
            })
            .map(|(_, b)| *b)
            .collect();
        let others = &others[..];
        self.frames.push_back(t);
        while self.frames.front().is_some_and(|f| t - f > MOTION_WINDOW_S) {
            self.frames.pop_front();
        }
        let mut taken = vec![false; others.len()];
        for o in &mut self.others {
            let best = others
                .iter()
                .enumerate()
                .filter(|(i, b)| !taken[*i] && o.continues(b))
                .map(|(i, b)| (i, iou(&o.bbox, b)))
                .max_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((i, _)) = best {
                taken[i] = true;
                o.see(t, others[i]);
            }
        }
        self.others.retain(|o| t - o.last_seen <= LOST_AFTER_S);
        for (i, b) in others.iter().enumerate() {
            if !taken[i] {
                self.others.push(Other::new(t, *b));
            }
        }
        let frames = self.frames.len() as f32;
        let now = self.others.iter().any(|o| {
            t - o.first_seen >= self.cfg.after_s
                && o.boxes.len() as f32 >= MIN_SEEN * frames
                && o.motion() >= MIN_MOTION
        });
        (now != self.present).then(|| {
            self.present = now;
            now
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(x: f32, y: f32) -> [f32; 4] {
        [x, y, x + 60.0, y + 180.0]
    }

    /// `secs` seconds at 15 fps of the boxes `boxes(t)`; the times company
    /// changed.
    fn run(secs: f64, boxes: impl Fn(f64) -> Vec<[f32; 4]>) -> Vec<(f64, bool)> {
        let mut w = CompanyWatch::new(CompanyConfig::default());
        (0..(secs * 15.0) as usize)
            .filter_map(|i| {
                let t = i as f64 / 15.0;
                w.update(t, &boxes(t)).map(|c| (t, c))
            })
            .collect()
    }

    #[test]
    fn someone_walking_about_is_company_after_a_few_seconds_and_leaves_with_them() {
        // Walks across the room for 8 s (40 px/s), then is gone.
        let changes = run(12.0, |t| {
            if t < 8.0 {
                vec![at(40.0 * t as f32, 50.0)]
            } else {
                vec![]
            }
        });
        assert_eq!(changes.len(), 2, "{changes:?}");
        assert!(changes[0].1 && (3.0..3.2).contains(&changes[0].0));
        assert!(!changes[1].1 && (8.0..9.2).contains(&changes[1].0));
    }

    #[test]
    fn a_still_figure_is_never_company() {
        // A painting or a seated visitor: a few pixels of detector jitter.
        let changes = run(30.0, |t| {
            let j = (t * 7.0).sin() as f32 * 4.0;
            vec![at(300.0 + j, 80.0 - j)]
        });
        assert!(changes.is_empty(), "{changes:?}");
    }

    #[test]
    fn a_passer_by_crossing_in_two_seconds_is_not_company() {
        let changes = run(10.0, |t| {
            if (1.0..3.0).contains(&t) {
                vec![at(150.0 * (t - 1.0) as f32, 50.0)]
            } else {
                vec![]
            }
        });
        assert!(changes.is_empty(), "{changes:?}");
    }

    #[test]
    fn a_visitor_who_sits_down_and_stays_still_stops_being_company() {
        // Walks for 5 s, then sits still: company for as long as the last
        // movement is recent.
        let changes = run(15.0, |t| {
            let x = 40.0 * t.min(5.0) as f32;
            vec![at(x, 50.0)]
        });
        assert_eq!(changes.len(), 2, "{changes:?}");
        assert!(changes[0].1);
        assert!(!changes[1].1 && (5.0..9.0).contains(&changes[1].0));
    }

    #[test]
    fn a_flickering_detection_is_not_company() {
        // Moves, but is found in one frame of three.
        let changes = run(20.0, |t| {
            if ((t * 15.0).round() as u64) % 3 == 0 {
                vec![at(40.0 * t as f32, 50.0)]
            } else {
                vec![]
            }
        });
        assert!(changes.is_empty(), "{changes:?}");
    }

    #[test]
    fn a_second_guess_inside_a_still_figure_is_not_company() {
        // A seated visitor, and the detector's changing box for their upper
        // body inside theirs.
        let changes = run(20.0, |t| {
            let shrink = 40.0 * (t * 0.8).sin().abs() as f32;
            vec![
                [300.0, 80.0, 420.0, 300.0],
                [310.0, 80.0, 410.0, 200.0 - shrink],
            ]
        });
        assert!(changes.is_empty(), "{changes:?}");
    }

    #[test]
    fn a_box_that_jumps_is_someone_else_not_the_figure_moving() {
        // The still figure's box is matched to a passer-by for a moment
        // (they overlap): without the jump guard its track would "move".
        let changes = run(20.0, |t| {
            if (5.0..5.5).contains(&t) {
                vec![[320.0, 60.0, 440.0, 300.0]]
            } else {
                vec![at(300.0, 80.0)]
            }
        });
        assert!(changes.is_empty(), "{changes:?}");
    }
}
