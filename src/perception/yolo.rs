//! YOLO-pose (SPEC §3, `../shared/models/MANIFEST.md`): letterbox exactly as
//! the Ultralytics exporter expects, run, decode `[1, 56, N]`, NMS, and map
//! boxes and keypoints back to frame pixels.

use super::pose::{Keypoint, Person};
use crate::onnx::{Runtime, RuntimeError, fmt_shape, shape_of};
use ndarray::Array4;
use ort::session::Session;
use ort::value::TensorRef;
use std::path::Path;

const PAD: f32 = 114.0 / 255.0;
const KEYPOINTS: usize = 17;
const ROWS: usize = 4 + 1 + KEYPOINTS * 3;
/// A closer look's score threshold, in shares of the box threshold: a
/// person found where someone falling was just lost needs less evidence
/// than one found anywhere (0.15 at the default 0.25).
const CLOSER_CONF_SHARE: f32 = 0.6;

/// How a frame was fitted into the model input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Letterbox {
    pub gain: f32,
    pub pad_x: f32,
    pub pad_y: f32,
    pub new_w: usize,
    pub new_h: usize,
}

impl Letterbox {
    /// Ultralytics' `LetterBox(auto=False, center=True)` geometry.
    pub fn new(w: usize, h: usize, in_w: usize, in_h: usize) -> Letterbox {
        let gain = (in_h as f32 / h as f32).min(in_w as f32 / w as f32);
        let new_w = (w as f32 * gain).round() as usize;
        let new_h = (h as f32 * gain).round() as usize;
        let dw = (in_w - new_w) as f32 / 2.0;
        let dh = (in_h - new_h) as f32 / 2.0;
        Letterbox {
            gain,
            pad_x: (dw - 0.1).round(),
            pad_y: (dh - 0.1).round(),
            new_w,
            new_h,
        }
    }

    fn unmap(&self, x: f32, y: f32, w: usize, h: usize) -> (f32, f32) {
        (
            ((x - self.pad_x) / self.gain).clamp(0.0, w as f32),
            ((y - self.pad_y) / self.gain).clamp(0.0, h as f32),
        )
    }
}

/// Fills `input` (1x3xHxW, RGB, 0..1) from a packed RGB frame: OpenCV's
/// bilinear resize, then gray padding.
pub fn preprocess(rgb: &[u8], w: usize, h: usize, input: &mut Array4<f32>) -> Letterbox {
    let (in_h, in_w) = (input.shape()[2], input.shape()[3]);
    let lb = Letterbox::new(w, h, in_w, in_h);
    input.fill(PAD);
    let (px, py) = (lb.pad_x as usize, lb.pad_y as usize);
    let plane = in_h * in_w;
    let data = input.as_slice_mut().expect("a fresh array is contiguous");
    if lb.new_w == w && lb.new_h == h {
        for y in 0..h {
            let row = &rgb[y * w * 3..(y + 1) * w * 3];
            let base = (y + py) * in_w + px;
            for x in 0..w {
                for c in 0..3 {
                    data[c * plane + base + x] = f32::from(row[x * 3 + c]) / 255.0;
                }
            }
        }
        return lb;
    }
    // OpenCV's INTER_LINEAR for 8-bit images, in its fixed point (11-bit
    // weights, then the vertical pass's rounding), so the model sees the
    // pixels Ultralytics' cv2.resize would give it.
    const SCALE: f64 = 2048.0;
    let axis = |dst: usize, src: usize| -> Vec<(usize, usize, i32, i32)> {
        let scale = src as f64 / dst as f64;
        (0..dst)
            .map(|d| {
                let f = (d as f64 + 0.5) * scale - 0.5;
                let mut s0 = f.floor() as i64;
                let mut frac = f - s0 as f64;
                if s0 < 0 {
                    s0 = 0;
                    frac = 0.0;
                }
                if s0 >= src as i64 - 1 {
                    s0 = src as i64 - 1;
                    frac = 0.0;
                }
                let s0 = s0 as usize;
                let a1 = (frac * SCALE).round() as i32;
                (s0, (s0 + 1).min(src - 1), SCALE as i32 - a1, a1)
            })
            .collect()
    };
    let xs = axis(lb.new_w, w);
    let ys = axis(lb.new_h, h);
    let hrow = |y: usize, out: &mut Vec<i32>| {
        out.clear();
        let r = &rgb[y * w * 3..(y + 1) * w * 3];
        for &(x0, x1, a0, a1) in &xs {
            for c in 0..3 {
                out.push(i32::from(r[x0 * 3 + c]) * a0 + i32::from(r[x1 * 3 + c]) * a1);
            }
        }
    };
    let (mut row0, mut row1) = (
        Vec::with_capacity(lb.new_w * 3),
        Vec::with_capacity(lb.new_w * 3),
    );
    for (y, &(y0, y1, b0, b1)) in ys.iter().enumerate() {
        hrow(y0, &mut row0);
        hrow(y1, &mut row1);
        let base = (y + py) * in_w + px;
        for x in 0..lb.new_w {
            for c in 0..3 {
                let (s0, s1) = (row0[x * 3 + c], row1[x * 3 + c]);
                let v = (((b0 * (s0 >> 4)) >> 16) + ((b1 * (s1 >> 4)) >> 16) + 2) >> 2;
                data[c * plane + base + x] = v.clamp(0, 255) as f32 / 255.0;
            }
        }
    }
    lb
}

/// Detection thresholds, as Ultralytics names them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Thresholds {
    pub conf: f32,
    pub iou: f32,
    pub max_det: usize,
}

/// Decodes the raw `[56, N]` output (row-major) into people in frame
/// pixels: score threshold, class-agnostic NMS, at most `max_det`.
pub fn decode(
    out: &[f32],
    n: usize,
    lb: &Letterbox,
    w: usize,
    h: usize,
    th: Thresholds,
) -> Vec<Person> {
    let at = |row: usize, i: usize| out[row * n + i];
    let Thresholds {
        conf,
        iou: iou_thr,
        max_det,
    } = th;
    let mut cands: Vec<(f32, usize)> = (0..n)
        .filter(|&i| at(4, i) > conf)
        .map(|i| (at(4, i), i))
        .collect();
    cands.sort_by(|a, b| b.0.total_cmp(&a.0));
    let boxes: Vec<[f32; 4]> = cands
        .iter()
        .map(|&(_, i)| {
            let (cx, cy, bw, bh) = (at(0, i), at(1, i), at(2, i), at(3, i));
            [cx - bw / 2.0, cy - bh / 2.0, cx + bw / 2.0, cy + bh / 2.0]
        })
        .collect();
    let mut keep: Vec<usize> = Vec::new();
    for (k, b) in boxes.iter().enumerate() {
        if keep.len() >= max_det {
            break;
        }
        if keep
            .iter()
            .all(|&j| super::pose::iou(&boxes[j], b) <= iou_thr)
        {
            keep.push(k);
        }
    }
    keep.into_iter()
        .map(|k| {
            let (score, i) = cands[k];
            let b = boxes[k];
            let (x1, y1) = lb.unmap(b[0], b[1], w, h);
            let (x2, y2) = lb.unmap(b[2], b[3], w, h);
            let keypoints: Vec<Keypoint> = (0..KEYPOINTS)
                .map(|j| {
                    let (x, y) = lb.unmap(at(5 + j * 3, i), at(6 + j * 3, i), w, h);
                    [x, y, at(7 + j * 3, i)]
                })
                .collect();
            Person {
                bbox: [x1, y1, x2, y2],
                score,
                keypoints,
            }
        })
        .collect()
}

/// The pose model with its input buffer, ready to run frame after frame.
#[derive(Debug)]
pub struct YoloPose {
    session: Session,
    input: Array4<f32>,
    anchors: usize,
    pub conf: f32,
    pub iou: f32,
    pub max_det: usize,
}

impl YoloPose {
    /// Loads and checks the model: input `[1, 3, H, W]`, output `[1, 56, N]`.
    pub fn load(rt: &Runtime, path: &Path, conf: f32, iou: f32) -> Result<YoloPose, RuntimeError> {
        let session = rt.session(path, "pose")?;
        let bad = |what: &str, expected: &str, actual: Option<Vec<i64>>| RuntimeError::Shape {
            model: path.to_owned(),
            what: what.into(),
            expected: expected.into(),
            actual: actual.map_or("no such tensor".into(), |s| fmt_shape(&s)),
        };
        if session.inputs().len() != 1 || session.outputs().is_empty() {
            return Err(bad(
                "inputs/outputs",
                "one image input and a [1, 56, N] output",
                Some(vec![
                    session.inputs().len() as i64,
                    session.outputs().len() as i64,
                ]),
            ));
        }
        let inp = shape_of(&session, true, 0);
        let (in_h, in_w) = match inp.as_deref() {
            Some([1, 3, h, w]) if *h > 0 && *w > 0 => (*h as usize, *w as usize),
            _ => return Err(bad("input", "[1, 3, H, W] with a fixed H and W", inp)),
        };
        let outp = shape_of(&session, false, 0);
        let anchors = match outp.as_deref() {
            Some([1, rows, n]) if *rows == ROWS as i64 && *n > 0 => *n as usize,
            _ => return Err(bad("output", "[1, 56, N] (17 COCO keypoints)", outp)),
        };
        Ok(YoloPose {
            session,
            input: Array4::from_elem((1, 3, in_h, in_w), PAD),
            anchors,
            conf,
            iou,
            max_det: 300,
        })
    }

    /// The model's input (width, height) (tests).
    #[cfg(any(test, feature = "internals"))]
    pub fn input_size(&self) -> (usize, usize) {
        (self.input.shape()[3], self.input.shape()[2])
    }

    /// Letterboxes the frame into the input buffer (benchmarks).
    #[cfg(any(test, feature = "internals"))]
    pub fn prepare(&mut self, rgb: &[u8], w: usize, h: usize) -> Letterbox {
        preprocess(rgb, w, h, &mut self.input)
    }

    /// The model call alone (benchmarks): the raw output.
    #[cfg(any(test, feature = "internals"))]
    pub fn infer(&mut self) -> Result<Vec<f32>, RuntimeError> {
        run_session(&mut self.session, &self.input, |out| out.to_vec())
    }

    /// An input buffer of the model's shape, for a pipeline that letterboxes
    /// the next frame on another thread while this one runs.
    pub fn new_input(&self) -> Array4<f32> {
        Array4::from_elem(self.input.raw_dim(), PAD)
    }

    /// Runs the model on `input` (filled by [`preprocess`] from a `w`x`h`
    /// frame, as `lb` says): people in frame pixels. The output is decoded
    /// where ONNX Runtime left it, not copied.
    pub fn detect_prepared(
        &mut self,
        input: &Array4<f32>,
        lb: &Letterbox,
        w: usize,
        h: usize,
    ) -> Result<Vec<Person>, RuntimeError> {
        if input.raw_dim() != self.input.raw_dim() {
            return Err(RuntimeError::Run(format!(
                "an input of shape {:?} for a model that takes {:?}",
                input.shape(),
                self.input.shape()
            )));
        }
        let (th, anchors) = (self.thresholds(), self.anchors);
        run_session(&mut self.session, input, |out| {
            decode(out, anchors, lb, w, h, th)
        })
    }

    fn thresholds(&self) -> Thresholds {
        Thresholds {
            conf: self.conf,
            iou: self.iou,
            max_det: self.max_det,
        }
    }

    /// Frame in, people out (frame pixels).
    pub fn detect(&mut self, rgb: &[u8], w: usize, h: usize) -> Result<Vec<Person>, RuntimeError> {
        self.detect_at(rgb, w, h, self.conf)
    }

    /// As [`YoloPose::detect`], with the lower score threshold of a closer
    /// look ([`super::closer`]).
    pub fn look_closer(
        &mut self,
        rgb: &[u8],
        w: usize,
        h: usize,
    ) -> Result<Vec<Person>, RuntimeError> {
        self.detect_at(rgb, w, h, self.conf * CLOSER_CONF_SHARE)
    }

    fn detect_at(
        &mut self,
        rgb: &[u8],
        w: usize,
        h: usize,
        conf: f32,
    ) -> Result<Vec<Person>, RuntimeError> {
        let lb = preprocess(rgb, w, h, &mut self.input);
        let th = Thresholds {
            conf,
            ..self.thresholds()
        };
        let anchors = self.anchors;
        run_session(&mut self.session, &self.input, |out| {
            decode(out, anchors, &lb, w, h, th)
        })
    }
}

/// One model call on `input`, `then` given the first output's data.
fn run_session<T>(
    session: &mut Session,
    input: &Array4<f32>,
    then: impl FnOnce(&[f32]) -> T,
) -> Result<T, RuntimeError> {
    let run = |e: ort::Error| RuntimeError::Run(e.to_string());
    let view = TensorRef::from_array_view(input).map_err(run)?;
    let outputs = session.run(ort::inputs![view]).map_err(run)?;
    let (_, data) = outputs[0].try_extract_tensor::<f32>().map_err(run)?;
    Ok(then(data))
}

impl super::pose::PoseModel for YoloPose {
    fn detect(&mut self, rgb: &[u8], w: usize, h: usize) -> Result<Vec<Person>, RuntimeError> {
        YoloPose::detect(self, rgb, w, h)
    }

    fn look_closer(&mut self, rgb: &[u8], w: usize, h: usize) -> Result<Vec<Person>, RuntimeError> {
        YoloPose::look_closer(self, rgb, w, h)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn letterbox_matches_ultralytics_geometry() {
        // The Tapo substream into the 384x640 model: no resize, 12 px bands.
        let lb = Letterbox::new(640, 360, 640, 384);
        assert_eq!(
            (lb.gain, lb.pad_x, lb.pad_y, lb.new_w, lb.new_h),
            (1.0, 0.0, 12.0, 640, 360)
        );
        // 768x576 (vtest) into 640x384: scaled by 2/3, centred.
        let lb = Letterbox::new(768, 576, 640, 384);
        assert_eq!(
            (lb.new_w, lb.new_h, lb.pad_x, lb.pad_y),
            (512, 384, 64.0, 0.0)
        );
        // Odd padding rounds like Ultralytics (round(dh - 0.1)).
        let lb = Letterbox::new(640, 361, 640, 384);
        assert_eq!((lb.new_h, lb.pad_y), (361, 11.0));
    }

    #[test]
    fn preprocess_pads_gray_and_keeps_pixels_in_rgb_planes() {
        let (w, h) = (4, 2);
        let rgb: Vec<u8> = (0..w * h).flat_map(|i| [i as u8 * 10, 100, 255]).collect();
        let mut input = Array4::zeros((1, 3, 4, 4));
        let lb = preprocess(&rgb, w, h, &mut input);
        assert_eq!((lb.pad_y, lb.gain), (1.0, 1.0));
        assert_eq!(input[[0, 0, 0, 0]], PAD);
        assert_eq!(input[[0, 0, 1, 1]], 10.0 / 255.0);
        assert_eq!(input[[0, 1, 2, 3]], 100.0 / 255.0);
        assert_eq!(input[[0, 2, 1, 0]], 1.0);
        assert_eq!(input[[0, 2, 3, 0]], PAD);
    }

    #[test]
    fn decode_thresholds_suppresses_and_maps_back() {
        let n = 3;
        let mut out = vec![0.0f32; ROWS * n];
        let mut set = |row: usize, i: usize, v: f32| out[row * n + i] = v;
        // Two overlapping boxes (the weaker is suppressed) and a weak one.
        for (i, (cx, score)) in [(100.0, 0.9), (102.0, 0.8), (400.0, 0.1)]
            .into_iter()
            .enumerate()
        {
            set(0, i, cx);
            set(1, i, 112.0);
            set(2, i, 40.0);
            set(3, i, 100.0);
            set(4, i, score);
            set(5, i, cx);
            set(6, i, 72.0);
            set(7, i, 0.95);
        }
        let lb = Letterbox::new(640, 360, 640, 384);
        let th = Thresholds {
            conf: 0.25,
            iou: 0.7,
            max_det: 300,
        };
        let people = decode(&out, n, &lb, 640, 360, th);
        assert_eq!(people.len(), 1);
        let p = &people[0];
        assert_eq!(p.score, 0.9);
        assert_eq!(p.bbox, [80.0, 50.0, 120.0, 150.0]);
        assert_eq!(p.keypoints[0], [100.0, 60.0, 0.95]);
        assert_eq!(p.keypoints.len(), 17);
    }
}
