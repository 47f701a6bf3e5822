//! Perception as the daemon runs it, on its own thread: the newest camera
//! frame through the pose model and the cue pipeline (`watch_camera`), or a
//! keypoints file at its own pace (`replay_keypoints`), and what they
//! confirm sent to the controller as events.
//!
//! A second model path (the RGB path) plugs in beside `watch_camera`: it
//! takes frames from its own newest-only [`crate::source::Slot`] and the
//! main person's box from [`super::pipeline::Pipeline::main_person`], and
//! sends its cues with `CuePath::Rgb` to the same controller.

use super::pipeline::{Observed, Pipeline};
use super::pose::PoseFrame;
use super::track::Presence;
use super::yolo::PoseModel;
use crate::controller::Event;
use crate::controller::driver::DriverHandle;
use crate::source::{RecvError, Slot};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use tracing::{error, info};

/// The controller's event for what perception observed.
pub fn to_event(o: &Observed) -> Option<Event> {
    match o {
        Observed::Cue { cue, path, .. } => Event::from_cue(*cue, *path),
        Observed::Presence { presence, .. } => Some(match presence {
            Presence::Present => Event::PersonPresent,
            Presence::Absent => Event::PersonAbsent,
        }),
        Observed::Company { present, .. } => Some(Event::Company { present: *present }),
    }
}

fn deliver(handle: &DriverHandle, observed: Vec<Observed>) -> bool {
    for o in &observed {
        if let Observed::Cue { cue, t, .. } = o {
            info!(cue = %cue, t, "cue confirmed");
        }
        if let Some(e) = to_event(o) {
            if handle.send_blocking(e).is_err() {
                return false;
            }
        }
    }
    true
}

/// Camera frames → pose → cues → controller, until the slot closes or
/// `stop` is set. Counts inference time for the metrics.
pub fn watch_camera(
    slot: Arc<Slot>,
    mut model: PoseModel,
    mut pl: Pipeline,
    handle: DriverHandle,
    stop: Arc<AtomicBool>,
    metrics: Arc<crate::metrics::Metrics>,
) {
    let start = Instant::now();
    let mut frames = 0u64;
    let mut last_seq = None;
    let mut busy = Duration::ZERO;
    let (mut inference, mut classifier) = (Outage::default(), Outage::default());
    loop {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        let frame = match slot.recv_blocking(Duration::from_millis(200)) {
            Ok(f) => f,
            Err(RecvError::Timeout) => continue,
            Err(RecvError::Closed) => break,
        };
        crate::fault::panic_at("perception-frame");
        let t0 = Instant::now();
        let persons = match model.detect(&frame.rgb, frame.width as usize, frame.height as usize) {
            Ok(p) => {
                inference.ok("pose inference");
                p
            }
            Err(e) => {
                inference.failed("pose inference failed", &e);
                continue;
            }
        };
        let t = frame
            .captured
            .saturating_duration_since(start)
            .as_secs_f64();
        let pf = PoseFrame {
            t,
            width: frame.width,
            height: frame.height,
            persons,
        };
        let observed = match pl.push(&pf) {
            Ok(o) => {
                classifier.ok("skeleton classifier");
                o
            }
            Err(e) => {
                classifier.failed("skeleton classifier failed", &e);
                continue;
            }
        };
        busy += t0.elapsed();
        frames += 1;
        metrics.pose_inference(t0.elapsed().as_secs_f64() * 1000.0);
        // A gap in the source's sequence is frames the slot replaced
        // while the model was busy with an earlier one.
        if let Some(last) = last_seq {
            metrics
                .frames_dropped
                .inc_by(frame.seq.saturating_sub(last + 1));
        }
        last_seq = Some(frame.seq);
        if frames == 1 {
            info!(
                ms = t0.elapsed().as_secs_f64() * 1000.0,
                "first frame through the pose path"
            );
        }
        if !deliver(&handle, observed) {
            break;
        }
    }
    if frames > 0 {
        info!(
            frames,
            mean_ms = busy.as_secs_f64() * 1000.0 / frames as f64,
            "perception stopped"
        );
    }
}

/// A keypoints JSONL file as the source: frames at their `t` (paced like a
/// camera), through the same pipeline.
pub fn replay_keypoints(
    frames: Vec<PoseFrame>,
    mut pl: Pipeline,
    handle: DriverHandle,
    stop: Arc<AtomicBool>,
) {
    let start = Instant::now();
    let mut classifier = Outage::default();
    for f in frames {
        // `t` is bounded by the parser; a frame past any representable
        // instant is due now rather than a panic.
        let due = Duration::try_from_secs_f64(f.t)
            .ok()
            .and_then(|d| start.checked_add(d))
            .unwrap_or(start);
        while Instant::now() < due {
            if stop.load(Ordering::Relaxed) {
                return;
            }
            std::thread::sleep((due - Instant::now()).min(Duration::from_millis(50)));
        }
        crate::fault::panic_at("perception-frame");
        match pl.push(&f) {
            Ok(o) => {
                classifier.ok("skeleton classifier");
                if !deliver(&handle, o) {
                    return;
                }
            }
            Err(e) => {
                classifier.failed("skeleton classifier failed", &e);
            }
        }
    }
    info!("keypoints source ended");
}

/// A model error that repeats on every frame is one problem, not fifteen
/// lines a second: logged when it starts (and when its message changes), at
/// debug level while it lasts, and once more when frames get through again.
#[derive(Debug, Default)]
struct Outage {
    since: Option<Instant>,
    last: String,
    frames: u64,
}

impl Outage {
    /// Records a failure; true when it was logged at error level.
    fn failed(&mut self, what: &str, e: &dyn std::fmt::Display) -> bool {
        let msg = e.to_string();
        self.frames += 1;
        let loud = self.since.is_none() || msg != self.last;
        if loud {
            error!(error = %msg, "{what}; logging again only when it changes or recovers");
        } else {
            tracing::debug!(error = %msg, frames = self.frames, "{what} again");
        }
        self.since.get_or_insert_with(Instant::now);
        self.last = msg;
        loud
    }

    /// Records a success; the outage's length if one just ended.
    fn ok(&mut self, what: &str) -> Option<Duration> {
        let since = self.since.take()?;
        let d = since.elapsed();
        info!(
            frames_failed = self.frames,
            outage_s = d.as_secs_f64(),
            "{what} works again"
        );
        self.frames = 0;
        self.last.clear();
        Some(d)
    }
}

#[cfg(test)]
mod tests {
    use super::Outage;

    #[test]
    fn a_repeating_error_is_loud_once_per_outage() {
        let mut o = Outage::default();
        let loud: Vec<bool> = (0..30)
            .map(|_| o.failed("inference failed", &"shape"))
            .collect();
        assert_eq!(loud.iter().filter(|l| **l).count(), 1);
        assert!(loud[0]);
        assert!(
            o.failed("inference failed", &"another error"),
            "a new cause is news"
        );
        assert!(o.ok("inference").is_some());
        assert!(o.ok("inference").is_none(), "one recovery line");
        assert!(
            o.failed("inference failed", &"shape"),
            "a new outage is news"
        );
    }
}
