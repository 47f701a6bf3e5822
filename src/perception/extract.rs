//! Every frame of a video through the pose model, in order: the poses of
//! `nuni extract` and of `nuni eval`'s cache.

use super::closer::Closer;
use super::pose::{PoseFrame, TIMESTAMP_SLACK_S};
use super::yolo::{Letterbox, YoloPose, preprocess};
use crate::onnx::RuntimeError;
use crate::source::Frame;
use ndarray::Array4;
use std::sync::{Arc, mpsc};
use std::time::Duration;

#[derive(Debug, thiserror::Error)]
pub enum ExtractError {
    #[error(transparent)]
    Source(#[from] crate::source::SourceError),
    #[error(transparent)]
    Model(#[from] RuntimeError),
    #[error("{0}")]
    Sink(String),
}

/// What the camera would have sent of a recording: each frame fitted into
/// `size` (aspect kept), and no more than `fps` frames a second.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AsCamera {
    pub size: (u32, u32),
    pub fps: f64,
}

/// The camera's substream (Tapo C220 stream2): what nuni watches live.
pub const CAMERA: AsCamera = AsCamera {
    size: (640, 360),
    fps: 15.0,
};

/// Which frames of a recording at its own rate a camera sending at most
/// `fps` frames a second would have sent: a frame is kept when it is due,
/// the next one due a frame interval later (or from this one, if the
/// recording had a gap), so 30 fps keeps every other frame and 18 fps
/// fifteen of each eighteen.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Pace {
    interval: f64,
    due: f64,
}

impl Pace {
    pub(crate) fn new(fps: f64) -> Pace {
        Pace {
            // Infinite: every frame.
            interval: 1.0 / fps.max(1.0),
            due: f64::NEG_INFINITY,
        }
    }

    pub(crate) fn keep(&mut self, t: f64) -> bool {
        if t + TIMESTAMP_SLACK_S < self.due {
            return false;
        }
        self.due = if t - self.due > self.interval {
            t + self.interval
        } else {
            self.due + self.interval
        };
        true
    }
}

/// The frames of `frames` a consumer taking at most `fps` a second would
/// take: what a daemon that keeps up with only `fps` of the camera's frames
/// sees (`nuni eval --fps`).
pub fn paced(frames: Vec<PoseFrame>, fps: f64) -> Vec<PoseFrame> {
    let mut pace = Pace::new(fps);
    frames.into_iter().filter(|f| pace.keep(f.t)).collect()
}

/// A frame letterboxed into one of the model's input buffers, on its way
/// from the preparing thread to the model.
struct Prepared {
    input: Array4<f32>,
    lb: Letterbox,
    t: f64,
    /// The frame itself, for a closer look where someone was lost.
    frame: Arc<Frame>,
}

/// Input buffers in flight: the model runs on one while the next frame is
/// letterboxed into the other (and the source decodes the one after), so
/// decoding and preprocessing overlap inference and at most three frames
/// are held at once.
const BUFFERS: usize = 2;

/// How much lower the decoding and letterboxing threads run than the
/// model's: on a machine whose cores the model's threads fill, they take
/// its idle moments instead of stalling an operator whose other threads
/// wait for the one they displaced.
const HELPERS_NICE: i32 = 10;

/// Runs the pose model over every frame of a video, in order (the source
/// waits for each frame to be taken), handing each frame's poses to `sink`.
/// `camera`: only the frames such a camera would have sent, each scaled
/// down to its size first (`None`: every frame at the video's own size).
/// Returns the number of frames. For `nuni extract` and `nuni eval`.
///
/// Three stages, each on its own thread: the source decodes (and scales),
/// a scoped thread paces and letterboxes, the caller's thread runs the
/// model and the sink. Offline nothing is dropped: each stage waits for
/// the next (live, the daemon's slot keeps only the newest frame instead).
pub fn extract(
    model: &mut YoloPose,
    video: &str,
    camera: Option<AsCamera>,
    mut sink: impl FnMut(PoseFrame) -> Result<(), String>,
) -> Result<u64, ExtractError> {
    let pace = camera.map(|c| Pace::new(c.fps));
    let src = crate::source::Source::spawn(settings_for(video, camera))?;
    let slot = src.frames();
    let (free_tx, free_rx) = mpsc::channel();
    for _ in 0..BUFFERS {
        free_tx
            .send(model.new_input())
            .expect("the receiver is in scope");
    }
    let (ready_tx, ready_rx) = mpsc::sync_channel(1);
    std::thread::scope(|scope| {
        let preparing = std::thread::Builder::new()
            .name("nuni-extract-prep".into())
            .spawn_scoped(scope, move || {
                prepare(&slot, video, pace, &free_rx, &ready_tx)
            })
            .map_err(|e| ExtractError::Sink(format!("cannot start a thread: {e}")))?;
        let n = infer(model, ready_rx, free_tx, &mut sink);
        // A failed frame wants nothing more of the source: stopping it
        // closes the slot, so the preparing thread ends at once.
        let source = if n.is_ok() { src.join() } else { src.stop() };
        if let Err(panic) = preparing.join() {
            std::panic::resume_unwind(panic);
        }
        let n = n?;
        source?;
        Ok(n)
    })
}

/// The source's settings for reading `video` whole, in order, as `camera`
/// would send it (its size; `None`: as it is), decoding at a lower
/// priority than the model's.
fn settings_for(video: &str, camera: Option<AsCamera>) -> crate::source::Settings {
    let mut settings = crate::source::Settings::for_url(video);
    settings.pace = false;
    settings.lossless = true;
    settings.nice = HELPERS_NICE;
    if let Some(c) = camera {
        (settings.max_width, settings.max_height) = c.size;
    }
    settings
}

/// Each frame from `slot` that the camera would have sent (`pace`), with
/// its time in seconds, to `each`, in order, until the source ends or
/// `each` says stop (false). A frame whose timestamp is beyond any
/// recording is an error.
fn sent_frames(
    slot: &crate::slot::Slot<Frame>,
    video: &str,
    mut pace: Option<Pace>,
    mut each: impl FnMut(f64, &Arc<Frame>) -> bool,
) -> Result<(), ExtractError> {
    let mut decoded = 0u64;
    let mut last_t = 0.0f64;
    while let Ok(frame) = slot.recv_blocking(Duration::from_secs(30)) {
        // A stream without timestamps: count frames at a camera's 15 fps.
        let t = frame.pts.map_or(decoded as f64 / 15.0, |p| p.as_secs_f64());
        decoded += 1;
        if !(0.0..=super::pose::MAX_T_S).contains(&t) {
            return Err(ExtractError::Sink(format!(
                "{video}: frame {} has a timestamp of {t} s, beyond any recording",
                decoded - 1
            )));
        }
        // Keypoints JSONL is in time order: a timestamp that steps back (a
        // live stream's first frames under FFmpeg 4) is held at the last.
        let t = t.max(last_t);
        last_t = t;
        if pace.as_mut().is_some_and(|p| !p.keep(t)) {
            continue;
        }
        if !each(t, &frame) {
            break;
        }
    }
    Ok(())
}

/// The frames `extract` hands the model, each with its time, one by one
/// on this thread: what the pipeline must give (benches and tests).
#[cfg(any(test, feature = "internals"))]
pub fn camera_frames(
    video: &str,
    camera: Option<AsCamera>,
    mut each: impl FnMut(f64, &Frame),
) -> Result<(), ExtractError> {
    let src = crate::source::Source::spawn(settings_for(video, camera))?;
    let slot = src.frames();
    sent_frames(&slot, video, camera.map(|c| Pace::new(c.fps)), |t, f| {
        each(t, f);
        true
    })?;
    src.join()?;
    Ok(())
}

/// The preparing stage: letterboxes each frame the camera would have sent
/// into a free buffer. Ends when the source does, on the first bad frame
/// (sent on as the error), or when the model's side has gone.
fn prepare(
    slot: &crate::slot::Slot<Frame>,
    video: &str,
    pace: Option<Pace>,
    free: &mpsc::Receiver<Array4<f32>>,
    ready: &mpsc::SyncSender<Result<Prepared, ExtractError>>,
) {
    crate::supervise::lower_priority(HELPERS_NICE, "letterboxing");
    let sent = sent_frames(slot, video, pace, |t, frame| {
        let Ok(mut input) = free.recv() else {
            return false;
        };
        let (w, h) = (frame.width as usize, frame.height as usize);
        let lb = preprocess(&frame.rgb, w, h, &mut input);
        let prepared = Prepared {
            input,
            lb,
            t,
            frame: frame.clone(),
        };
        ready.send(Ok(prepared)).is_ok()
    });
    if let Err(e) = sent {
        let _ = ready.send(Err(e));
    }
}

/// The model's stage: each prepared frame through the model to `sink`, its
/// buffer handed back. Returns the number of frames.
fn infer(
    model: &mut YoloPose,
    ready: mpsc::Receiver<Result<Prepared, ExtractError>>,
    free: mpsc::Sender<Array4<f32>>,
    sink: &mut impl FnMut(PoseFrame) -> Result<(), String>,
) -> Result<u64, ExtractError> {
    let mut n = 0u64;
    let mut closer = Closer::default();
    for prepared in ready {
        let p = prepared?;
        let (width, height) = (p.frame.width, p.frame.height);
        let size = (width as usize, height as usize);
        let mut persons = model.detect_prepared(&p.input, &p.lb, size.0, size.1)?;
        closer.see(
            p.t,
            (&p.frame.rgb, size.0, size.1),
            &mut persons,
            |c, w, h| model.look_closer(c, w, h),
        )?;
        sink(PoseFrame {
            t: (p.t * 10_000.0).round() / 10_000.0,
            width,
            height,
            persons,
            camera: None,
        })
        .map_err(ExtractError::Sink)?;
        n += 1;
        // The preparing thread may have ended (the source did): then the
        // buffer is not needed.
        let _ = free.send(p.input);
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::Pace;

    fn kept(fps_in: f64, secs: f64) -> Vec<f64> {
        let mut p = Pace::new(15.0);
        (0..(fps_in * secs) as usize)
            .map(|i| i as f64 / fps_in)
            .filter(|&t| p.keep(t))
            .collect()
    }

    #[test]
    fn a_recording_is_paced_as_the_camera_would_send_it() {
        // 30 fps: every other frame.
        let k = kept(30.0, 2.0);
        assert_eq!(k.len(), 30);
        assert!(
            k.windows(2)
                .all(|w| (w[1] - w[0] - 1.0 / 15.0).abs() < 1e-9)
        );
        // 18 fps: fifteen a second, never two closer than a frame of 18.
        let k = kept(18.0, 4.0);
        assert_eq!(k.len(), 60);
        assert!(k.windows(2).all(|w| w[1] - w[0] < 2.5 / 18.0));
        // Slower than the camera: every frame.
        assert_eq!(kept(10.0, 3.0).len(), 30);
        // A gap in the recording starts the pace again from the next frame.
        let mut p = Pace::new(15.0);
        assert!(p.keep(0.0) && p.keep(5.0) && !p.keep(5.03) && p.keep(5.07));
    }
}
