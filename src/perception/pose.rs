//! Poses as data: what the pose model produces per frame, in frame pixels,
//! and the keypoints JSONL of SPEC §6 (`nuni extract` writes it, `nuni
//! replay` and `run` read it).

use serde::{Deserialize, Serialize};

/// A pose model: a packed RGB24 frame in, the people in it out (frame
/// pixels). [`super::yolo::YoloPose`] on ONNX Runtime is the one the daemon
/// runs; the perception thread takes any, so its own logic is tested with
/// fakes.
pub trait PoseModel: Send + std::fmt::Debug {
    fn detect(
        &mut self,
        rgb: &[u8],
        w: usize,
        h: usize,
    ) -> Result<Vec<Person>, crate::onnx::RuntimeError>;

    /// The people in a crop of a frame where someone falling was lost
    /// ([`super::closer`]): the model's lower threshold for a closer look.
    fn look_closer(
        &mut self,
        rgb: &[u8],
        w: usize,
        h: usize,
    ) -> Result<Vec<Person>, crate::onnx::RuntimeError> {
        self.detect(rgb, w, h)
    }
}

/// COCO keypoint order (17 points).
pub mod kp {
    pub const NOSE: usize = 0;
    pub const LEFT_EYE: usize = 1;
    pub const RIGHT_EYE: usize = 2;
    pub const LEFT_EAR: usize = 3;
    pub const RIGHT_EAR: usize = 4;
    pub const LEFT_SHOULDER: usize = 5;
    pub const RIGHT_SHOULDER: usize = 6;
    pub const LEFT_ELBOW: usize = 7;
    pub const RIGHT_ELBOW: usize = 8;
    pub const LEFT_WRIST: usize = 9;
    pub const RIGHT_WRIST: usize = 10;
    pub const LEFT_HIP: usize = 11;
    pub const RIGHT_HIP: usize = 12;
    pub const LEFT_KNEE: usize = 13;
    pub const RIGHT_KNEE: usize = 14;
    pub const LEFT_ANKLE: usize = 15;
    pub const RIGHT_ANKLE: usize = 16;
    pub const COUNT: usize = 17;
}

/// `[x, y, confidence]` in frame pixels.
pub type Keypoint = [f32; 3];

/// Recorded timestamps are rounded to the millisecond or so: a frame this
/// much early is on time (windows, runs and pacing alike).
pub(crate) const TIMESTAMP_SLACK_S: f64 = 1e-3;

/// Box width over height at or below which a box is a person standing (a
/// walker or a stride widens it to about 0.65; the person-down rule's
/// `down_stand_ratio` is the same).
pub(crate) const UPRIGHT_BOX: f32 = 0.7;

/// Whether `b` is the box of a person standing (or of something shaped
/// like one: a coat on a rack).
pub(crate) fn upright_box(b: &[f32; 4]) -> bool {
    (b[2] - b[0]) <= UPRIGHT_BOX * (b[3] - b[1]).max(1.0)
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Person {
    /// `[x1, y1, x2, y2]` in frame pixels.
    pub bbox: [f32; 4],
    pub score: f32,
    pub keypoints: Vec<Keypoint>,
}

impl Person {
    pub fn width(&self) -> f32 {
        (self.bbox[2] - self.bbox[0]).max(0.0)
    }

    pub fn height(&self) -> f32 {
        (self.bbox[3] - self.bbox[1]).max(0.0)
    }

    pub fn area(&self) -> f32 {
        area(&self.bbox)
    }

    /// A keypoint if it is at least `min_conf` confident (SPEC §3: below
    /// 0.35 it counts as missing).
    pub fn point(&self, i: usize, min_conf: f32) -> Option<(f32, f32)> {
        let k = self.keypoints.get(i)?;
        (k[2] >= min_conf).then_some((k[0], k[1]))
    }
}

/// One frame's poses: a line of keypoints JSONL.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseFrame {
    /// Seconds from the start of the clip (or of the stream).
    pub t: f64,
    pub width: u32,
    pub height: u32,
    pub persons: Vec<Person>,
    /// Where the camera pointed: degrees from home, `[pan, tilt]` (+pan
    /// right, +tilt up). Absent: at home (a fixed camera, a recording).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<[f64; 2]>,
}

/// A box's area (0 for an inverted one).
pub fn area(b: &[f32; 4]) -> f32 {
    (b[2] - b[0]).max(0.0) * (b[3] - b[1]).max(0.0)
}

/// The share of box `a` that lies inside box `b`.
pub fn inside(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    iw * ih / area(a).max(1.0)
}

/// Intersection over union of two boxes.
pub fn iou(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = iw * ih;
    let union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter;
    if union <= 0.0 { 0.0 } else { inter / union }
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("{file}:{line}: {message}")]
pub struct JsonlError {
    pub file: String,
    pub line: usize,
    pub message: String,
}

/// The latest frame time a keypoints file may hold (115 days): beyond any
/// recording, and a bound that keeps every later time computation in range.
pub const MAX_T_S: f64 = 1e7;

/// Parses keypoints JSONL; every line must be a frame with 17 keypoints per
/// person and non-decreasing `t`.
pub fn parse_jsonl(file: &str, text: &str) -> Result<Vec<PoseFrame>, JsonlError> {
    let mut out: Vec<PoseFrame> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let err = |message: String| JsonlError {
            file: file.to_owned(),
            line: i + 1,
            message,
        };
        out.push(parse_line(line, out.last().map(|f| f.t)).map_err(err)?);
    }
    Ok(out)
}

/// One keypoints line, after one at `previous_t` (if any).
pub fn parse_line(line: &str, previous_t: Option<f64>) -> Result<PoseFrame, String> {
    let f: PoseFrame = serde_json::from_str(line).map_err(|e| e.to_string())?;
    if !(f.t.is_finite() && (0.0..=MAX_T_S).contains(&f.t)) {
        return Err(format!("t = {}: must be seconds from 0 to {MAX_T_S}", f.t));
    }
    if previous_t.is_some_and(|p| f.t < p) {
        return Err(format!("t = {}: earlier than the line before", f.t));
    }
    if let Some(p) = f.persons.iter().find(|p| p.keypoints.len() != kp::COUNT) {
        return Err(format!(
            "a person has {} keypoints; expected 17 (COCO order)",
            p.keypoints.len()
        ));
    }
    Ok(f)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iou_of_boxes() {
        let a = [0.0, 0.0, 10.0, 10.0];
        assert_eq!(iou(&a, &a), 1.0);
        assert_eq!(iou(&a, &[20.0, 20.0, 30.0, 30.0]), 0.0);
        assert!((iou(&a, &[5.0, 0.0, 15.0, 10.0]) - 1.0 / 3.0).abs() < 1e-6);
    }

    #[test]
    fn jsonl_round_trips_and_bad_lines_are_located() {
        let f = PoseFrame {
            t: 0.0667,
            width: 640,
            height: 360,
            persons: vec![Person {
                bbox: [1.0, 2.0, 3.0, 4.0],
                score: 0.91,
                keypoints: vec![[1.0, 2.0, 0.9]; 17],
            }],
            camera: None,
        };
        let line = serde_json::to_string(&f).unwrap();
        assert!(line.starts_with(r#"{"t":0.0667,"width":640,"height":360,"persons":[{"bbox":[1.0,2.0,3.0,4.0],"score":0.91"#));
        assert_eq!(
            parse_jsonl("k", &format!("{line}\n\n{line}\n")).unwrap(),
            vec![f.clone(), f]
        );
        let bad = r#"{"t":1,"width":640,"height":360,"persons":[{"bbox":[0,0,1,1],"score":1,"keypoints":[[0,0,1]]}]}"#;
        assert_eq!(
            parse_jsonl("k", bad).unwrap_err().to_string(),
            "k:1: a person has 1 keypoints; expected 17 (COCO order)"
        );
    }
}
