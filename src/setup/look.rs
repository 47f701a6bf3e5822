//! The live picture while setting up: the camera's substream through the
//! pose model and the cue pipeline, as the daemon runs them, with what they
//! see drawn on it (each person's skeleton; the floor learned where someone
//! stood, as `nuni annotate` draws it), newest only, as a JPEG for the
//! page. The person stands where they usually stand beside the bed, and
//! the floor nuni learns there is kept for the daemon (`floor.json` in its
//! state directory), so the first night already knows where the floor is.
//!
//! One thread ("nuni-setup-look") owns the model and the pipeline; the
//! source thread under it is the daemon's own, and the stream's sound goes
//! to the ear ([`super::hear`]). Nothing of the picture is
//! stored or leaves the device: the page asks for the newest one.

use crate::annotate::draw::{Canvas, Rgb};
use crate::perception::down::Footprint;
use crate::perception::pose::PoseFrame;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The model runs at most this often: a picture for a person to look at
/// needs no more, and setup should not heat the board.
const EVERY: Duration = Duration::from_millis(200);
const SKELETON: Rgb = [255, 190, 0];
const FLOOR: Rgb = [0, 230, 120];

/// What the page shows beside the picture.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Status {
    /// Frames through the model so far.
    pub frames: u64,
    pub persons: usize,
    /// Places on the floor learned where someone stood.
    pub footprints: usize,
    /// Why there is no picture, in words.
    pub problem: Option<String>,
}

#[derive(Debug, Default)]
struct Seen {
    jpeg: Option<Arc<Vec<u8>>>,
    status: Status,
    floor: Vec<Footprint>,
}

/// The running picture, and the ear on the same stream's sound; stopped
/// when dropped.
#[derive(Debug)]
pub struct Look {
    seen: Arc<Mutex<Seen>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    pub ear: super::hear::Ear,
}

impl Look {
    /// Starts the picture of `cfg`'s source (its password given), through
    /// `cfg`'s pose model.
    pub fn start(cfg: crate::config::Config, password: Option<String>) -> Result<Look, String> {
        let seen = Arc::new(Mutex::new(Seen::default()));
        let stop = Arc::new(AtomicBool::new(false));
        // The camera's microphone comes in the same RTSP session.
        let (tap, rx) = crate::tap::Tap::new(
            Duration::from_secs_f64(cfg.voice.preroll_s),
            Duration::from_secs_f64(cfg.camera.stream_delay_s),
        );
        let tap = Arc::new(tap);
        let ear = super::hear::Ear::start(&cfg, tap.clone(), rx)?;
        let (s, st) = (seen.clone(), stop.clone());
        let thread = std::thread::Builder::new()
            .name("nuni-setup-look".into())
            .spawn(move || {
                if let Err(problem) = watch(&cfg, password, tap, &s, &st) {
                    lock(&s).status.problem = Some(problem);
                }
            })
            .map_err(|e| format!("cannot start the picture's thread: {e}"))?;
        Ok(Look {
            seen,
            stop,
            thread: Some(thread),
            ear,
        })
    }

    pub fn status(&self) -> Status {
        let mut s = lock(&self.seen).status.clone();
        // Its thread is its owner: one that ended by itself said why, or died.
        if self.thread.as_ref().is_some_and(|t| t.is_finished()) && s.problem.is_none() {
            s.problem = Some("the picture stopped; open it again".into());
        }
        s
    }

    pub fn jpeg(&self) -> Option<Arc<Vec<u8>>> {
        lock(&self.seen).jpeg.clone()
    }

    /// The floor learned so far.
    pub fn floor(&self) -> Vec<Footprint> {
        lock(&self.seen).floor.clone()
    }
}

impl Drop for Look {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn lock(s: &Mutex<Seen>) -> std::sync::MutexGuard<'_, Seen> {
    s.lock().unwrap_or_else(|p| p.into_inner())
}

fn watch(
    cfg: &crate::config::Config,
    password: Option<String>,
    tap: Arc<crate::tap::Tap>,
    seen: &Mutex<Seen>,
    stop: &AtomicBool,
) -> Result<(), String> {
    use crate::perception::build;
    let model_path = &cfg.inference.pose_model;
    if !std::path::Path::new(model_path).is_file() {
        return Err(format!(
            "the pose model is not at {model_path}: make it with nuni-prepare-models (docs/operations.md)"
        ));
    }
    let rt = crate::onnx::Runtime::from_config(&cfg.inference, &std::env::temp_dir())
        .map_err(|e| e.to_string())?;
    let mut model = build::pose_model(cfg, &rt).map_err(|e| e.to_string())?;
    let mut pl = build::pipeline(cfg, Some(&rt)).map_err(|e| e.to_string())?;
    let mut settings = crate::source::Settings::from_config(&cfg.source, password);
    settings.audio = Some(tap);
    let source = crate::source::Source::spawn(settings).map_err(|e| e.to_string())?;
    let frames = source.frames();
    let start = Instant::now();
    let mut last = None::<Instant>;
    while !stop.load(Ordering::Relaxed) {
        if let Some(at) = last {
            std::thread::sleep(EVERY.saturating_sub(at.elapsed()));
        }
        let frame = match frames.recv_blocking(Duration::from_millis(500)) {
            Ok(f) => f,
            Err(crate::slot::RecvError::Timeout) => continue,
            Err(crate::slot::RecvError::Closed) => break,
        };
        last = Some(Instant::now());
        let persons = model
            .detect(&frame.rgb, frame.width as usize, frame.height as usize)
            .map_err(|e| e.to_string())?;
        let pf = PoseFrame {
            t: frame
                .captured
                .saturating_duration_since(start)
                .as_secs_f64(),
            width: frame.width,
            height: frame.height,
            persons,
            camera: None,
        };
        pl.push(&pf).map_err(|e| e.to_string())?;
        let floor: Vec<Footprint> = pl.floor().footprints().copied().collect();
        let mut rgb = frame.rgb.clone();
        let mut c = Canvas {
            rgb: &mut rgb,
            width: frame.width,
            height: frame.height,
        };
        let unit = (frame.height as i64 / 240).max(1);
        for p in &pf.persons {
            c.person(p, 0.3, unit, SKELETON);
        }
        c.floor(pl.floor(), None, pl.fov(), unit * 2, FLOOR);
        let jpeg = encode(&rgb, frame.width, frame.height)?;
        let mut s = lock(seen);
        s.status = Status {
            frames: s.status.frames + 1,
            persons: pf.persons.len(),
            footprints: floor.len(),
            problem: None,
        };
        s.floor = floor;
        s.jpeg = Some(Arc::new(jpeg));
    }
    let _ = source.stop();
    Ok(())
}

fn encode(rgb: &[u8], w: u32, h: u32) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 80)
        .encode(rgb, w, h, image::ExtendedColorType::Rgb8)
        .map_err(|e| format!("cannot make the picture: {e}"))?;
    Ok(out)
}
