//! The RGB path's input, pure: the last `span` frames with the main
//! person's box in each ([`FrameRing`]), and from them one clip tensor
//! ([`build`]): the union of the boxes over the span, padded by a margin,
//! made square and clipped to the frame; `frames` frames sampled uniformly;
//! each cropped and resized (bilinear) to `size`; scaled; laid out as the
//! model wants (`ncthw`, SPEC §4, or `nthwc`).
//!
//! The ring lives on the pose thread; a clone of it (the frames' `Arc`s,
//! not their pixels) is what the RGB thread gets, and the clip is built
//! there, off the pose path.

use std::collections::VecDeque;
use std::sync::Arc;

use crate::source::Frame;

/// How the model wants its tensor laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// `[1, 3, T, H, W]` (X3D, SPEC §4).
    Ncthw,
    /// `[1, T, H, W, 3]` (models exported from TensorFlow, e.g. I3D).
    Nthwc,
}

/// How pixel values (0..=255) become model inputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scale {
    /// `(v / 255 - mean) / std`, per channel (RGB).
    MeanStd { mean: [f32; 3], std: [f32; 3] },
    /// `lo + v / 255 * (hi - lo)`.
    Range { lo: f32, hi: f32 },
}

impl Scale {
    fn apply(&self, c: usize, v: f32) -> f32 {
        match *self {
            Scale::MeanStd { mean, std } => (v / 255.0 - mean[c]) / std[c],
            Scale::Range { lo, hi } => lo + v / 255.0 * (hi - lo),
        }
    }
}

/// What a clip is made of.
#[derive(Debug, Clone, PartialEq)]
pub struct ClipSpec {
    /// Frames in a clip (16).
    pub frames: usize,
    /// Frames the clip is sampled from (48).
    pub span: usize,
    /// The side of each frame in the clip, pixels (224).
    pub size: usize,
    pub layout: Layout,
    pub scale: Scale,
    /// Added around the union of the boxes, as a share of its longer side.
    pub margin: f32,
}

impl ClipSpec {
    pub fn from_config(c: &crate::config::Rgb) -> ClipSpec {
        let f = |v: &[f64]| [v[0] as f32, v[1] as f32, v[2] as f32];
        ClipSpec {
            frames: c.frames as usize,
            span: c.span_frames as usize,
            size: c.size as usize,
            layout: match c.layout {
                crate::config::RgbLayout::Ncthw => Layout::Ncthw,
                crate::config::RgbLayout::Nthwc => Layout::Nthwc,
            },
            // Validated with the config: three values each, or a range.
            scale: match c.range.as_slice() {
                [lo, hi] => Scale::Range {
                    lo: *lo as f32,
                    hi: *hi as f32,
                },
                _ => Scale::MeanStd {
                    mean: f(&c.mean),
                    std: f(&c.std),
                },
            },
            margin: c.margin as f32,
        }
    }
}

/// The last `span` frames, each with the main person's box (if seen).
/// Frames are shared with the source (`Arc`), never copied.
#[derive(Debug, Clone)]
pub struct FrameRing {
    span: usize,
    frames: VecDeque<(Arc<Frame>, Option<[f32; 4]>)>,
}

impl FrameRing {
    pub fn new(span: usize) -> FrameRing {
        FrameRing {
            span: span.max(1),
            frames: VecDeque::with_capacity(span.max(1)),
        }
    }

    /// Adds the newest frame. A frame of another size than the last (the
    /// stream's resolution changed on a reconnect) starts the ring over:
    /// boxes of two resolutions have no common crop.
    pub fn push(&mut self, frame: Arc<Frame>, main_box: Option<[f32; 4]>) {
        if self
            .frames
            .back()
            .is_some_and(|(f, _)| (f.width, f.height) != (frame.width, frame.height))
        {
            self.clear();
        }
        if self.frames.len() == self.span {
            self.frames.pop_front();
        }
        self.frames.push_back((frame, main_box));
    }

    /// Forgets every frame (another main person: their boxes are not
    /// this person's).
    pub fn clear(&mut self) {
        self.frames.clear();
    }

    pub fn is_full(&self) -> bool {
        self.frames.len() == self.span
    }

    /// Each frame's sequence number and main person's box, oldest first.
    #[cfg(test)]
    pub(crate) fn contents(&self) -> Vec<(u64, Option<[f32; 4]>)> {
        self.frames.iter().map(|(f, b)| (f.seq, *b)).collect()
    }
}

/// A clip ready for the model: its shape and values, in `layout` order.
#[derive(Debug, Clone, PartialEq)]
pub struct Clip {
    pub shape: [usize; 5],
    pub data: Vec<f32>,
    /// The square crop, in frame pixels `[x1, y1, x2, y2]`.
    pub crop: [f32; 4],
    /// Which of the span's frames were sampled (0 = the oldest).
    pub sampled: Vec<usize>,
}

/// `frames` indices spread uniformly over `0..span`, first and last
/// included.
pub fn sample(span: usize, frames: usize) -> Vec<usize> {
    if frames <= 1 || span <= 1 {
        return vec![span.saturating_sub(1); frames];
    }
    (0..frames)
        .map(|k| ((k * (span - 1)) as f64 / (frames - 1) as f64).round() as usize)
        .collect()
}

/// The square crop around `b` padded by `margin`, clipped to a `w`×`h`
/// frame (a square cut by an edge stays as large as fits).
pub fn square_crop(b: [f32; 4], margin: f32, w: f32, h: f32) -> [f32; 4] {
    let (cx, cy) = ((b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0);
    let side = ((b[2] - b[0]).max(b[3] - b[1]) * (1.0 + 2.0 * margin))
        .min(w.min(h))
        .max(1.0);
    let x1 = (cx - side / 2.0).clamp(0.0, (w - side).max(0.0));
    let y1 = (cy - side / 2.0).clamp(0.0, (h - side).max(0.0));
    [x1, y1, x1 + side, y1 + side]
}

/// The clip for the ring as it is, or `None` when the ring is not full or
/// the main person was seen in none of its frames.
pub fn build(ring: &FrameRing, spec: &ClipSpec) -> Option<Clip> {
    if !ring.is_full() {
        return None;
    }
    let union = ring.frames.iter().filter_map(|(_, b)| *b).reduce(|a, b| {
        [
            a[0].min(b[0]),
            a[1].min(b[1]),
            a[2].max(b[2]),
            a[3].max(b[3]),
        ]
    })?;
    let (w, h) = {
        let f = &ring.frames.back()?.0;
        if f.width == 0 || f.height == 0 {
            return None;
        }
        (f.width as f32, f.height as f32)
    };
    let crop = square_crop(union, spec.margin, w, h);
    let sampled = sample(ring.span, spec.frames);
    let (t, s) = (spec.frames, spec.size);
    let shape = match spec.layout {
        Layout::Ncthw => [1, 3, t, s, s],
        Layout::Nthwc => [1, t, s, s, 3],
    };
    let mut data = vec![0.0f32; 3 * t * s * s];
    let scale = (crop[2] - crop[0]) / s as f32;
    for (ti, &fi) in sampled.iter().enumerate() {
        let f = &ring.frames[fi].0;
        let (fw, fh) = (f.width as usize, f.height as usize);
        for y in 0..s {
            // Pixel centres, as OpenCV's resize samples them.
            let sy = (crop[1] + (y as f32 + 0.5) * scale - 0.5).clamp(0.0, (fh - 1) as f32);
            let (y0, fy) = (sy.floor() as usize, sy.fract());
            let y1 = (y0 + 1).min(fh - 1);
            for x in 0..s {
                let sx = (crop[0] + (x as f32 + 0.5) * scale - 0.5).clamp(0.0, (fw - 1) as f32);
                let (x0, fx) = (sx.floor() as usize, sx.fract());
                let x1 = (x0 + 1).min(fw - 1);
                for c in 0..3 {
                    let px = |xx: usize, yy: usize| f32::from(f.rgb[(yy * fw + xx) * 3 + c]);
                    let top = px(x0, y0) * (1.0 - fx) + px(x1, y0) * fx;
                    let bottom = px(x0, y1) * (1.0 - fx) + px(x1, y1) * fx;
                    let v = spec.scale.apply(c, top * (1.0 - fy) + bottom * fy);
                    let i = match spec.layout {
                        Layout::Ncthw => ((c * t + ti) * s + y) * s + x,
                        Layout::Nthwc => ((ti * s + y) * s + x) * 3 + c,
                    };
                    data[i] = v;
                }
            }
        }
    }
    Some(Clip {
        shape,
        data,
        crop,
        sampled,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(seq: u64, w: u32, h: u32) -> Arc<Frame> {
        Arc::new(Frame::ramp(seq, w, h))
    }

    fn spec(layout: Layout) -> ClipSpec {
        ClipSpec {
            frames: 4,
            span: 10,
            size: 8,
            layout,
            scale: Scale::Range { lo: 0.0, hi: 255.0 },
            margin: 0.0,
        }
    }

    #[test]
    fn frames_are_sampled_uniformly_first_and_last_included() {
        assert_eq!(
            sample(48, 16),
            [0, 3, 6, 9, 13, 16, 19, 22, 25, 28, 31, 34, 38, 41, 44, 47]
        );
        assert_eq!(sample(10, 4), [0, 3, 6, 9]);
        assert_eq!(sample(5, 1), [4]);
    }

    #[test]
    fn the_crop_is_square_padded_and_inside_the_frame() {
        assert_eq!(
            square_crop([10.0, 10.0, 30.0, 50.0], 0.0, 100.0, 100.0),
            [0.0, 10.0, 40.0, 50.0]
        );
        // Padded by a quarter each side, then pushed back inside.
        assert_eq!(
            square_crop([60.0, 0.0, 100.0, 40.0], 0.25, 100.0, 100.0),
            [40.0, 0.0, 100.0, 60.0]
        );
        // Never larger than the frame's shorter side.
        assert_eq!(
            square_crop([0.0, 0.0, 200.0, 50.0], 0.5, 160.0, 90.0),
            [55.0, 0.0, 145.0, 90.0]
        );
    }

    #[test]
    fn no_person_in_the_span_is_no_clip_and_a_part_full_ring_neither() {
        let mut ring = FrameRing::new(10);
        for i in 0..9 {
            ring.push(frame(i, 64, 48), Some([8.0, 8.0, 24.0, 24.0]));
        }
        assert!(
            build(&ring, &spec(Layout::Ncthw)).is_none(),
            "9 of 10 frames"
        );
        ring.push(frame(9, 64, 48), None);
        assert!(build(&ring, &spec(Layout::Ncthw)).is_some());
        let mut empty = FrameRing::new(10);
        for i in 0..10 {
            empty.push(frame(i, 64, 48), None);
        }
        assert!(build(&empty, &spec(Layout::Ncthw)).is_none());
    }

    #[test]
    fn a_change_of_resolution_starts_the_ring_over() {
        let mut ring = FrameRing::new(10);
        for i in 0..10 {
            ring.push(frame(i, 64, 48), Some([8.0, 8.0, 24.0, 24.0]));
        }
        assert!(ring.is_full());
        ring.push(frame(10, 32, 24), Some([4.0, 4.0, 12.0, 12.0]));
        assert!(!ring.is_full(), "only the new size's frame is left");
        assert!(build(&ring, &spec(Layout::Ncthw)).is_none());
        for i in 11..20 {
            ring.push(frame(i, 32, 24), Some([4.0, 4.0, 12.0, 12.0]));
        }
        let c = build(&ring, &spec(Layout::Ncthw)).unwrap();
        assert!(c.crop[2] <= 32.0 && c.crop[3] <= 24.0, "{:?}", c.crop);
    }

    #[test]
    fn the_tensor_holds_the_sampled_frames_cropped_resized_and_laid_out() {
        let mut ring = FrameRing::new(10);
        for i in 0..10 {
            // The person moves right: the union spans both ends.
            let x = 8.0 + i as f32;
            ring.push(frame(100 + i, 64, 48), Some([x, 8.0, x + 8.0, 24.0]));
        }
        for layout in [Layout::Ncthw, Layout::Nthwc] {
            let c = build(&ring, &spec(layout)).unwrap();
            // Union [8, 8, 25, 24]: 17 wide, so a 17-pixel square at x 8.
            assert_eq!(c.crop, [8.0, 7.5, 25.0, 24.5]);
            assert_eq!(c.sampled, [0, 3, 6, 9]);
            let at = |ch: usize, t: usize, y: usize, x: usize| match layout {
                Layout::Ncthw => c.data[((ch * 4 + t) * 8 + y) * 8 + x],
                Layout::Nthwc => c.data[((t * 8 + y) * 8 + x) * 3 + ch],
            };
            let step = 17.0 / 8.0;
            for t in 0..4 {
                // Blue is the frame's sequence number: the sampled frames.
                assert_eq!(at(2, t, 3, 3), (100 + c.sampled[t]) as f32);
                for (y, x) in [(0, 0), (4, 5), (7, 7)] {
                    // Red is x, green is y, through the crop and resize.
                    let want_x = 8.0 + (x as f32 + 0.5) * step - 0.5;
                    let want_y = 7.5 + (y as f32 + 0.5) * step - 0.5;
                    assert!((at(0, t, y, x) - want_x).abs() < 1e-3, "{layout:?} x {x}");
                    assert!((at(1, t, y, x) - want_y).abs() < 1e-3, "{layout:?} y {y}");
                }
            }
        }
    }

    #[test]
    fn scaling_by_mean_and_std_per_channel() {
        let s = Scale::MeanStd {
            mean: [0.45, 0.45, 0.45],
            std: [0.225, 0.225, 0.225],
        };
        assert!((s.apply(0, 255.0) - (1.0 - 0.45) / 0.225).abs() < 1e-6);
        let r = Scale::Range { lo: -1.0, hi: 1.0 };
        assert_eq!(r.apply(1, 0.0), -1.0);
        assert_eq!(r.apply(1, 255.0), 1.0);
    }
}
