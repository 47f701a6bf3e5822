//! What perception counts: frames it never took (replaced in the slot
//! while the model was busy), frames the pose model failed on, RGB clips
//! classified, skipped and not made, and the models' time.

use crate::metrics::{Counted, Labels, Registry, Unit, label, register_counters, time_histogram};
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::Histogram;
use std::sync::atomic::AtomicU64;

#[derive(Debug)]
pub struct PerceptionCounters {
    pub frames_dropped: Counter,
    /// Frames the pose model failed on (counted apart from drops).
    pub inference_failures: Counter,
    /// Camera frames the budget let through without the pose model (the
    /// last poses reused).
    pub inference_skipped: Counter,
    /// Pose model runs a second, over the last five seconds.
    pub inference_rate: Gauge<f64, AtomicU64>,
    /// RGB clips classified, skipped (the model was still busy with an
    /// earlier one), and not made (nobody in the span).
    pub rgb_clips: Counter,
    pub rgb_clips_skipped: Counter,
    pub rgb_clips_without_person: Counter,
    inference: Family<Labels, Histogram, fn() -> Histogram>,
}

impl Default for PerceptionCounters {
    fn default() -> Self {
        PerceptionCounters {
            frames_dropped: Counter::default(),
            inference_failures: Counter::default(),
            inference_skipped: Counter::default(),
            inference_rate: Gauge::default(),
            rgb_clips: Counter::default(),
            rgb_clips_skipped: Counter::default(),
            rgb_clips_without_person: Counter::default(),
            inference: Family::new_with_constructor(time_histogram),
        }
    }
}

impl PerceptionCounters {
    /// One frame's pose path time, in milliseconds.
    pub fn pose_inference(&self, ms: f64) {
        self.inference
            .get_or_create(&label("model", "pose"))
            .observe(ms / 1000.0);
    }

    /// One RGB clip's model time, in milliseconds.
    pub fn rgb_inference(&self, ms: f64) {
        self.inference
            .get_or_create(&label("model", "rgb"))
            .observe(ms / 1000.0);
    }
}

impl Counted for PerceptionCounters {
    fn register(&self, r: &mut Registry) {
        let _ = self.inference.get_or_create(&label("model", "pose"));
        let _ = self.inference.get_or_create(&label("model", "rgb"));
        register_counters(
            r,
            &[
                (
                    "nuni_frames_dropped",
                    "Camera frames replaced before perception took them",
                    &self.frames_dropped,
                ),
                (
                    "nuni_inference_failures",
                    "Camera frames the pose model failed on",
                    &self.inference_failures,
                ),
                (
                    "nuni_inference_skipped",
                    "Camera frames the inference budget passed on with the last poses, without the pose model",
                    &self.inference_skipped,
                ),
                (
                    "nuni_rgb_clips",
                    "RGB clips classified by the video model",
                    &self.rgb_clips,
                ),
                (
                    "nuni_rgb_clips_skipped",
                    "RGB clips skipped because the video model was still busy with an earlier one",
                    &self.rgb_clips_skipped,
                ),
                (
                    "nuni_rgb_clips_without_person",
                    "RGB clips not made because nobody was tracked in their span",
                    &self.rgb_clips_without_person,
                ),
            ],
        );
        r.register(
            "nuni_inference_rate",
            "Pose model runs a second over the last five seconds (the camera's rate while anything moves, inference.floor_fps in a still scene)",
            self.inference_rate.clone(),
        );
        r.register_with_unit(
            "nuni_inference",
            "Model time: the pose path per frame (pose model and cue pipeline), the RGB path per clip (the video model)",
            Unit::Seconds,
            self.inference.clone(),
        );
    }
}
