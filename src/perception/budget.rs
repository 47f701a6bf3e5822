//! The inference budget: whether the pose model runs on this camera frame
//! (SPEC §3's pose path, at the rate the scene needs). Pure.
//!
//! Most of a night is a still room or a person asleep, and the pose model
//! is nearly all of nuni's CPU. So each decoded frame is first reduced to a
//! 32×18 luma thumbnail ([`Thumb`]), and compared with the thumbnail of the
//! last frame the model saw: if enough of it changed, something moved, and
//! the model runs on this very frame. It also runs on every frame while a
//! person is upright in view (standing, walking: a fall starts there),
//! through the fall window after either (`perception.collapse_window_s`),
//! and through every state of an episode. Otherwise — a still room, a still
//! person lying down — it runs at the floor rate (`inference.floor_fps`),
//! and the frames between go through the cue pipeline with the poses the
//! model found last: every rule still sees every frame at its time, so the
//! person-down rule, presence and the sweep keep their timing.

use super::pose::{Person, PoseModel};
use crate::onnx::RuntimeError;

/// The thumbnail's size: a cell is 20×20 pixels of the 640×360 substream,
/// so sensor noise averages out and a moving arm still shows.
pub const THUMB_W: usize = 32;
pub const THUMB_H: usize = 18;

/// A cell whose mean luma moved by more than this (of 255) has changed.
const CELL_DELTA: u8 = 12;

/// A frame's mean luma per cell, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Thumb(Box<[u8; THUMB_W * THUMB_H]>);

impl Thumb {
    /// The thumbnail of a packed RGB24 frame (`None` for a frame smaller
    /// than the thumbnail or a buffer that does not hold it). Every other
    /// pixel of every other row: a quarter of the frame's pixels, a few
    /// hundred microseconds at 640×360.
    pub fn of(rgb: &[u8], w: usize, h: usize) -> Option<Thumb> {
        if w < THUMB_W || h < THUMB_H || rgb.len() < w * h * 3 {
            return None;
        }
        let mut sums = [0u32; THUMB_W * THUMB_H];
        let mut counts = [0u32; THUMB_W * THUMB_H];
        for y in (0..h).step_by(2) {
            let row = &rgb[y * w * 3..(y + 1) * w * 3];
            let cy = y * THUMB_H / h;
            for x in (0..w).step_by(2) {
                let p = &row[x * 3..x * 3 + 3];
                let luma =
                    (u32::from(p[0]) * 77 + u32::from(p[1]) * 150 + u32::from(p[2]) * 29) >> 8;
                let cell = cy * THUMB_W + x * THUMB_W / w;
                sums[cell] += luma;
                counts[cell] += 1;
            }
        }
        let mut cells = Box::new([0u8; THUMB_W * THUMB_H]);
        for (i, c) in cells.iter_mut().enumerate() {
            *c = (sums[i] / counts[i].max(1)) as u8;
        }
        Some(Thumb(cells))
    }

    /// The share of cells that changed from `other`, 0 to 1.
    pub fn changed(&self, other: &Thumb) -> f64 {
        let n = self
            .0
            .iter()
            .zip(other.0.iter())
            .filter(|(a, b)| a.abs_diff(**b) > CELL_DELTA)
            .count();
        n as f64 / (THUMB_W * THUMB_H) as f64
    }
}

/// The budget's tunables (`[inference]`, and the fall window from
/// `[perception]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BudgetSettings {
    /// Off: the model runs on every frame.
    pub on: bool,
    /// The model's rate in a still scene, frames a second.
    pub floor_fps: f64,
    /// The share of the thumbnail that must change to count as motion.
    pub motion_share: f64,
    /// How long full rate holds after motion or an upright person.
    pub hold_s: f64,
}

impl BudgetSettings {
    pub fn from_config(c: &crate::config::Config) -> BudgetSettings {
        BudgetSettings {
            on: c.inference.budget,
            floor_fps: c.inference.floor_fps,
            motion_share: c.inference.motion_share,
            hold_s: c.perception.collapse_window_s,
        }
    }

    /// Every frame through the model.
    pub fn off() -> BudgetSettings {
        BudgetSettings {
            on: false,
            ..BudgetSettings::from_config(&crate::config::Config::default())
        }
    }
}

/// What the budget knows of the scene besides the pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Scene {
    /// An episode is running (asking, waiting, standing down, staying):
    /// full rate until it ends.
    pub episode: bool,
    /// Someone in the last poses is upright (taller than wide).
    pub upright: bool,
}

impl Scene {
    /// Whether anyone in `persons` is upright.
    pub fn upright(persons: &[Person]) -> bool {
        persons
            .iter()
            .any(|p| p.bbox[3] - p.bbox[1] > p.bbox[2] - p.bbox[0])
    }
}

/// Why the model runs on a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Run {
    /// The budget is off.
    Always,
    /// Nothing to compare with yet (the first frame, or one the thumbnail
    /// could not be made of).
    Unknown,
    Motion,
    Episode,
    Upright,
    /// Within the fall window after motion or an upright person.
    Hold,
    /// The floor rate's turn.
    Floor,
}

/// What to do with a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decision {
    Run(Run),
    /// Reuse the last poses.
    Skip,
}

#[derive(Debug, Clone)]
pub struct Budget {
    s: BudgetSettings,
    /// The thumbnail of the last frame the model ran on.
    reference: Option<Thumb>,
    last_run: Option<f64>,
    full_until: f64,
}

impl Budget {
    pub fn new(s: BudgetSettings) -> Budget {
        Budget {
            s,
            reference: None,
            last_run: None,
            full_until: f64::NEG_INFINITY,
        }
    }

    /// Whether the model runs on the frame at `t` (seconds) with this
    /// thumbnail. Motion and upright people extend the fall window.
    pub fn decide(&mut self, t: f64, thumb: Option<&Thumb>, scene: Scene) -> Decision {
        if !self.s.on {
            return Decision::Run(Run::Always);
        }
        let (Some(now), Some(before)) = (thumb, self.reference.as_ref()) else {
            return Decision::Run(Run::Unknown);
        };
        let why = if now.changed(before) >= self.s.motion_share {
            Some(Run::Motion)
        } else if scene.upright {
            Some(Run::Upright)
        } else {
            None
        };
        if let Some(why) = why {
            self.full_until = t + self.s.hold_s;
            return Decision::Run(why);
        }
        if scene.episode {
            return Decision::Run(Run::Episode);
        }
        if t < self.full_until {
            return Decision::Run(Run::Hold);
        }
        // A clock that stepped back (a new stream) is the floor's turn too.
        let due = self
            .last_run
            .is_none_or(|last| t - last >= 1.0 / self.s.floor_fps || t < last);
        if due {
            Decision::Run(Run::Floor)
        } else {
            Decision::Skip
        }
    }

    /// The model ran on the frame at `t`: motion is measured against it
    /// from now on.
    pub fn ran(&mut self, t: f64, thumb: Option<Thumb>) {
        self.reference = thumb;
        self.last_run = Some(t);
    }
}

/// The model's rate over the last few seconds, for `/metrics`.
#[derive(Debug, Default)]
pub struct Rate {
    runs: std::collections::VecDeque<f64>,
}

/// The span the rate is measured over.
const RATE_SPAN_S: f64 = 5.0;

impl Rate {
    /// One inference at `t`; the rate (per second) as of then.
    pub fn ran(&mut self, t: f64) -> f64 {
        self.runs.push_back(t);
        self.per_s(t)
    }

    /// The rate as of `t`.
    pub fn per_s(&mut self, t: f64) -> f64 {
        while self
            .runs
            .front()
            .is_some_and(|&r| t - r >= RATE_SPAN_S || r > t)
        {
            self.runs.pop_front();
        }
        self.runs.len() as f64 / RATE_SPAN_S
    }
}

/// What the pose thread keeps between frames to decide when the model
/// runs: the budget, the rate it ran at, and the poses it found last.
#[derive(Debug)]
pub struct Posing {
    budget: Budget,
    rate: Rate,
    last: Vec<Person>,
    closer: super::closer::Closer,
}

/// A frame's poses, and whether the model found them on it.
#[derive(Debug, Clone, PartialEq)]
pub enum Poses {
    Inferred(Vec<Person>),
    /// The last poses again: the budget passed this frame on.
    Reused(Vec<Person>),
}

impl Posing {
    pub fn new(s: BudgetSettings) -> Posing {
        Posing {
            budget: Budget::new(s),
            rate: Rate::default(),
            last: Vec::new(),
            closer: Default::default(),
        }
    }

    /// The poses in the RGB frame `rgb` (`w`×`h`) at `t`: the model's, when
    /// the budget says it runs, else the last ones. `episode`: one is
    /// running. A failed model call changes nothing kept.
    pub fn poses(
        &mut self,
        model: &mut dyn PoseModel,
        rgb: &[u8],
        (w, h): (usize, usize),
        t: f64,
        episode: bool,
    ) -> Result<Poses, RuntimeError> {
        // With the budget off nothing reads the thumbnail: not made.
        let thumb = self.budget.s.on.then(|| Thumb::of(rgb, w, h)).flatten();
        let scene = Scene {
            episode,
            upright: Scene::upright(&self.last),
        };
        if self.budget.decide(t, thumb.as_ref(), scene) == Decision::Skip {
            self.rate.per_s(t);
            return Ok(Poses::Reused(self.last.clone()));
        }
        let mut found = model.detect(rgb, w, h)?;
        self.closer.see(t, (rgb, w, h), &mut found, |c, cw, ch| {
            model.look_closer(c, cw, ch)
        })?;
        self.budget.ran(t, thumb);
        self.rate.ran(t);
        self.last.clone_from(&found);
        Ok(Poses::Inferred(found))
    }

    /// The model's runs a second over the last few seconds.
    pub fn rate(&self) -> f64 {
        self.rate.runs.len() as f64 / RATE_SPAN_S
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: usize = 640;
    const H: usize = 360;

    /// A grey frame with a bright `size`-pixel square at (x, y).
    fn frame(x: usize, y: usize, size: usize) -> Vec<u8> {
        let mut rgb = vec![60u8; W * H * 3];
        for yy in y..(y + size).min(H) {
            for xx in x..(x + size).min(W) {
                rgb[(yy * W + xx) * 3..(yy * W + xx) * 3 + 3].copy_from_slice(&[220, 200, 180]);
            }
        }
        rgb
    }

    fn settings() -> BudgetSettings {
        BudgetSettings {
            on: true,
            floor_fps: 2.0,
            motion_share: 0.01,
            hold_s: 2.0,
        }
    }

    const STILL: Scene = Scene {
        episode: false,
        upright: false,
    };

    /// Frames at 15 fps through the budget: the times the model ran.
    fn runs(b: &mut Budget, frames: &[(f64, Vec<u8>, Scene)]) -> Vec<(f64, Run)> {
        let mut out = Vec::new();
        for (t, rgb, scene) in frames {
            let thumb = Thumb::of(rgb, W, H);
            if let Decision::Run(why) = b.decide(*t, thumb.as_ref(), *scene) {
                b.ran(*t, thumb);
                out.push((*t, why));
            }
        }
        out
    }

    fn at(i: usize) -> f64 {
        i as f64 / 15.0
    }

    #[test]
    fn a_still_scene_runs_at_the_floor_rate() {
        let mut b = Budget::new(settings());
        let still = frame(100, 100, 40);
        let frames: Vec<_> = (0..150).map(|i| (at(i), still.clone(), STILL)).collect();
        let ran = runs(&mut b, &frames);
        // 10 s at 15 fps: the first frame, then one every half second
        // (the floor's turn comes on the first frame at least 0.5 s on).
        assert_eq!(ran[0].1, Run::Unknown);
        assert!(
            ran[1..].iter().all(|(_, why)| *why == Run::Floor),
            "{ran:?}"
        );
        assert_eq!(ran.len(), 19, "{ran:?}");
        let gaps: Vec<f64> = ran.windows(2).map(|w| w[1].0 - w[0].0).collect();
        assert!(gaps.iter().all(|g| (0.5..0.54).contains(g)), "{gaps:?}");
    }

    #[test]
    fn motion_restores_full_rate_on_the_frame_it_starts_and_holds_the_fall_window() {
        let mut b = Budget::new(settings());
        // A person-sized block (4×4 cells): still, then from frame 30 it
        // moves 8 px a frame for a second, then stops.
        let mut frames: Vec<_> = (0..30)
            .map(|i| (at(i), frame(100, 100, 80), STILL))
            .collect();
        for i in 30..45 {
            frames.push((at(i), frame(100 + 8 * (i - 29), 100, 80), STILL));
        }
        for i in 45..120 {
            frames.push((at(i), frame(100 + 8 * 15, 100, 80), STILL));
        }
        let ran = runs(&mut b, &frames);
        let first_motion = ran.iter().find(|(_, w)| *w == Run::Motion).unwrap().0;
        assert_eq!(first_motion, at(30), "the frame it starts");
        // Every frame from there to the end of the fall window after the
        // last moving frame (44: the window ends 2 s later, at frame 74).
        for i in 30..74 {
            assert!(
                ran.iter().any(|(t, _)| *t == at(i)),
                "frame {i} skipped: {ran:?}"
            );
        }
        // Then the floor rate again.
        let after: Vec<_> = ran.iter().filter(|(t, _)| *t > at(75)).collect();
        // 2.9 s of it at 2 a second.
        assert!(after.iter().all(|(_, w)| *w == Run::Floor), "{after:?}");
        assert!((5..=6).contains(&after.len()), "{after:?}");
    }

    #[test]
    fn a_slow_change_is_seen_against_the_last_frame_the_model_saw() {
        let mut b = Budget::new(settings());
        // 1 px a frame (a slow slide): too little from one frame to the
        // next...
        let frames: Vec<_> = (0..60)
            .map(|i| (at(i), frame(100 + i, 100, 40), STILL))
            .collect();
        let thumbs: Vec<Thumb> = frames
            .iter()
            .map(|(_, f, _)| Thumb::of(f, W, H).unwrap())
            .collect();
        assert!(thumbs.windows(2).all(|w| w[1].changed(&w[0]) < 0.01));
        // ...but the model's last frame falls behind, and the change shows
        // before the floor's turn.
        let ran = runs(&mut b, &frames);
        assert!(ran.iter().any(|(_, w)| *w == Run::Motion), "{ran:?}");
    }

    #[test]
    fn no_frame_is_skipped_while_an_episode_runs_or_someone_stands() {
        for scene in [
            Scene {
                episode: true,
                upright: false,
            },
            Scene {
                episode: false,
                upright: true,
            },
        ] {
            let mut b = Budget::new(settings());
            let still = frame(100, 100, 40);
            let frames: Vec<_> = (0..90).map(|i| (at(i), still.clone(), scene)).collect();
            assert_eq!(runs(&mut b, &frames).len(), 90, "{scene:?}");
        }
    }

    #[test]
    fn off_runs_every_frame() {
        let mut b = Budget::new(BudgetSettings {
            on: false,
            ..settings()
        });
        let still = frame(100, 100, 40);
        let frames: Vec<_> = (0..30).map(|i| (at(i), still.clone(), STILL)).collect();
        assert_eq!(runs(&mut b, &frames).len(), 30);
    }

    #[test]
    fn the_thumbnail_sees_a_square_and_refuses_a_short_buffer() {
        let a = Thumb::of(&frame(0, 0, 40), W, H).unwrap();
        let b = Thumb::of(&frame(320, 180, 40), W, H).unwrap();
        // 40 px covers 2×2 cells (and parts of their neighbours): each
        // frame changes the cells of both squares.
        let share = a.changed(&b);
        assert!((8.0 / 576.0..=18.0 / 576.0).contains(&share), "{share}");
        assert_eq!(a.changed(&a), 0.0);
        assert!(Thumb::of(&[0; 10], W, H).is_none());
        assert!(Thumb::of(&[0; 30 * 10 * 3], 30, 10).is_none());
    }

    #[test]
    fn upright_means_taller_than_wide() {
        let p = |w: f32, h: f32| Person {
            bbox: [0.0, 0.0, w, h],
            score: 0.9,
            keypoints: vec![],
        };
        assert!(Scene::upright(&[p(50.0, 150.0)]));
        assert!(!Scene::upright(&[p(150.0, 50.0)]));
        assert!(Scene::upright(&[p(150.0, 50.0), p(40.0, 100.0)]));
        assert!(!Scene::upright(&[]));
    }

    #[test]
    fn the_rate_counts_the_last_five_seconds() {
        let mut r = Rate::default();
        for i in 0..75 {
            r.ran(at(i));
        }
        assert!((r.per_s(at(74)) - 15.0).abs() < 0.01);
        // Two seconds without a run: the oldest two seconds drop out.
        assert!(
            (r.per_s(at(74) + 2.0) - 9.0).abs() < 0.3,
            "{}",
            r.per_s(at(74) + 2.0)
        );
    }
}
