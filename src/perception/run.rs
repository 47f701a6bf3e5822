//! Perception as the daemon runs it: a thread that takes the newest frame,
//! runs the pose model and the cue pipeline, and sends what it confirmed to
//! the controller. Also the building blocks of `nuni extract` and `replay`.

use super::classifier::{OnnxClassifier, RuleClassifier, SkeletonClassifier};
use super::pipeline::{Observed, Pipeline, Settings};
use super::pose::PoseFrame;
use super::runtime::{Runtime, RuntimeError};
use super::track::Presence;
use super::yolo::PoseModel;
use crate::config::Config;
use crate::controller::Event;
use crate::controller::driver::DriverHandle;
use crate::source::{RecvError, Slot};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use tracing::{error, info, warn};

/// The skeleton classifier the configuration asks for.
pub fn classifier(
    cfg: &Config,
    rt: Option<&Runtime>,
) -> Result<Box<dyn SkeletonClassifier>, RuntimeError> {
    let p = &cfg.perception;
    if p.skeleton_model.is_empty() {
        return Ok(Box::new(RuleClassifier::default()));
    }
    let rt = match rt {
        Some(rt) => rt.clone(),
        None => Runtime::from_config(&cfg.inference, &cfg.daemon.state_dir())?,
    };
    Ok(Box::new(OnnxClassifier::load(
        &rt,
        Path::new(&p.skeleton_model),
        p.skeleton_labels.clone(),
        p.skeleton_min_prob as f32,
    )?))
}

pub fn pipeline(cfg: &Config, rt: Option<&Runtime>) -> Result<Pipeline, RuntimeError> {
    Ok(Pipeline::new(
        Settings::from_config(&cfg.perception),
        classifier(cfg, rt)?,
    ))
}

pub fn pose_model(cfg: &Config, rt: &Runtime) -> Result<PoseModel, RuntimeError> {
    PoseModel::load(
        rt,
        Path::new(&cfg.inference.pose_model),
        cfg.inference.box_threshold as f32,
        cfg.inference.nms_iou as f32,
    )
}

/// The controller's event for what perception observed.
pub fn to_event(o: &Observed) -> Option<Event> {
    match o {
        Observed::Cue { cue, path, .. } => Event::from_cue(*cue, *path),
        Observed::Presence { presence, .. } => Some(match presence {
            Presence::Present => Event::PersonPresent,
            Presence::Absent => Event::PersonAbsent,
        }),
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
pub fn run_on_frames(
    slot: Arc<Slot>,
    mut model: PoseModel,
    mut pl: Pipeline,
    handle: DriverHandle,
    stop: Arc<AtomicBool>,
    metrics: Arc<crate::metrics::Metrics>,
) {
    let start = Instant::now();
    let mut frames = 0u64;
    let mut busy = Duration::ZERO;
    loop {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        let frame = match slot.recv_blocking(Duration::from_millis(200)) {
            Ok(f) => f,
            Err(RecvError::Timeout) => continue,
            Err(RecvError::Closed) => break,
        };
        let t0 = Instant::now();
        let persons = match model.detect(&frame.rgb, frame.width as usize, frame.height as usize) {
            Ok(p) => p,
            Err(e) => {
                error!(error = %e, "pose inference failed");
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
            Ok(o) => o,
            Err(e) => {
                error!(error = %e, "skeleton classifier failed");
                continue;
            }
        };
        busy += t0.elapsed();
        frames += 1;
        metrics
            .pose_inference
            .observe(t0.elapsed().as_secs_f64() * 1000.0);
        metrics
            .frames_dropped
            .store(slot.dropped(), Ordering::Relaxed);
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
pub fn run_on_jsonl(
    frames: Vec<PoseFrame>,
    mut pl: Pipeline,
    handle: DriverHandle,
    stop: Arc<AtomicBool>,
) {
    let start = Instant::now();
    for f in frames {
        let due = start + Duration::from_secs_f64(f.t);
        while Instant::now() < due {
            if stop.load(Ordering::Relaxed) {
                return;
            }
            std::thread::sleep((due - Instant::now()).min(Duration::from_millis(50)));
        }
        match pl.push(&f) {
            Ok(o) => {
                if !deliver(&handle, o) {
                    return;
                }
            }
            Err(e) => warn!(error = %e, "skeleton classifier failed"),
        }
    }
    info!("keypoints source ended");
}
