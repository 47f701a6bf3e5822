//! Every frame of a video through the pose model, in order: the poses of
//! `nuni extract` and of `nuni eval`'s cache.

use super::pose::PoseFrame;
use super::runtime::RuntimeError;
use super::yolo::PoseModel;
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

/// The camera's substream (Tapo C220 stream2): what nuni watches live.
pub const CAMERA_SIZE: (u32, u32) = (640, 360);

/// Runs the pose model over every frame of a video, in order (the source
/// waits for each frame to be taken), handing each frame's poses to `sink`.
/// `fit`: each frame is first scaled down to fit inside this size, aspect
/// kept (`None`: the video's own size). Returns the number of frames. For
/// `nuni extract` and `nuni eval`.
pub fn extract(
    model: &mut PoseModel,
    video: &str,
    fit: Option<(u32, u32)>,
    mut sink: impl FnMut(PoseFrame) -> Result<(), String>,
) -> Result<u64, ExtractError> {
    let mut settings = crate::source::Settings::for_url(video);
    settings.pace = false;
    settings.lossless = true;
    if let Some((w, h)) = fit {
        (settings.max_width, settings.max_height) = (w, h);
    }
    let src = crate::source::Source::spawn(settings)?;
    let slot = src.frames();
    let mut n = 0u64;
    let mut last_t = 0.0f64;
    while let Ok(frame) = slot.recv_blocking(Duration::from_secs(30)) {
        let persons = model.detect(&frame.rgb, frame.width as usize, frame.height as usize)?;
        // A stream without timestamps: count frames at a camera's 15 fps.
        let t = frame.pts.map_or(n as f64 / 15.0, |p| p.as_secs_f64());
        if !(0.0..=super::pose::MAX_T_S).contains(&t) {
            return Err(ExtractError::Sink(format!(
                "{video}: frame {n} has a timestamp of {t} s, beyond any recording"
            )));
        }
        // Keypoints JSONL is in time order: a timestamp that steps back (a
        // live stream's first frames under FFmpeg 4) is held at the last.
        let t = t.max(last_t);
        last_t = t;
        sink(PoseFrame {
            t: (t * 10_000.0).round() / 10_000.0,
            width: frame.width,
            height: frame.height,
            persons,
            camera: None,
        })
        .map_err(ExtractError::Sink)?;
        n += 1;
    }
    src.join()?;
    Ok(n)
}
