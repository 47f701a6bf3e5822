//! The voice path prepared (its models loaded and its recogniser built,
//! before anything runs) and started (the listener's thread, and the
//! microphone's where there is one).

use super::{Phrases, RATE, alsa, clip, listen, recognise, segment, vad};
use crate::config::Voice as Config;
use crate::onnx::{Runtime, RuntimeError};
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

#[derive(Debug, thiserror::Error)]
pub enum VoiceError {
    #[error("voice.model: {0}")]
    Model(#[from] RuntimeError),
    #[error("voice.recogniser: {0}")]
    Recogniser(#[from] recognise::RecogniseError),
    #[error("cannot start the voice listener: {0}")]
    Thread(std::io::Error),
}

/// The voice path, loaded and checked before anything runs (a missing
/// model or dictionary stops the start with its name).
pub struct Prepared {
    pub tap: Arc<crate::tap::Tap>,
    rx: std::sync::mpsc::Receiver<crate::tap::Block>,
    vad: vad::Vad,
    recogniser: Option<Box<dyn recognise::Recognise>>,
    phrases: Phrases,
    cfg: Config,
}

impl std::fmt::Debug for Prepared {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("voice::Prepared")
            .field("input", &self.cfg.input)
            .field(
                "recogniser",
                &self.recogniser.as_ref().map(|r| r.name().to_owned()),
            )
            .finish_non_exhaustive()
    }
}

impl Prepared {
    /// `None` when `[voice]` is off. `delay`: how far the input runs behind
    /// the room (the camera stream's delay; none for a microphone).
    pub fn from_config(
        cfg: &Config,
        rt: &Runtime,
        state_dir: &Path,
        delay: Duration,
    ) -> Result<Option<Prepared>, VoiceError> {
        if !cfg.enabled {
            return Ok(None);
        }
        let vad = vad::Vad::load(rt, Path::new(&cfg.model))?;
        let phrases = Phrases::new(&cfg.help, &cfg.okay);
        let recogniser = recognise::from_config(cfg, rt, &phrases, state_dir)?;
        let (tap, rx) = crate::tap::Tap::new(Duration::from_secs_f64(cfg.preroll_s), delay);
        Ok(Some(Prepared {
            tap: Arc::new(tap),
            rx,
            vad,
            recogniser,
            phrases,
            cfg: cfg.clone(),
        }))
    }

    /// Starts the listener (and the microphone's reader, for an ALSA
    /// input); the edge is what the dispatcher uses.
    pub fn start(
        self,
        driver: crate::controller::driver::DriverHandle,
        stop: tokio_util::sync::CancellationToken,
    ) -> Result<Started, VoiceError> {
        let recordings = Arc::new(clip::Recordings::default());
        let counters = Arc::new(listen::VoiceCounters::default());
        let c = &self.cfg;
        let edge = Edge {
            tap: self.tap.clone(),
            recordings: recordings.clone(),
            clip_max_s: c.clip_max_s,
            keep_days: c.keep_days,
        };
        let microphone = match c.alsa_device() {
            Some(device) => {
                let (device, tap, stop) = (device.to_owned(), self.tap.clone(), stop.clone());
                Some(
                    crate::supervise::spawn("nuni-microphone", move || {
                        alsa::run(device, tap, stop)
                    })
                    .map_err(VoiceError::Thread)?,
                )
            }
            None => None,
        };
        let listener = listen::Listener {
            tap: self.tap,
            rx: self.rx,
            vad: self.vad,
            segment: segment::Settings::from_config(c, vad::CHUNK as f64 / f64::from(RATE)),
            recogniser: self.recogniser,
            phrases: self.phrases,
            view: driver.view(),
            driver,
            recordings,
            echo: Duration::from_secs_f64(c.echo_s),
            counters: counters.clone(),
            stop,
        };
        let listener = crate::supervise::spawn("nuni-voice", move || listener.run())
            .map_err(VoiceError::Thread)?;
        Ok(Started {
            edge,
            counters,
            listener,
            microphone,
        })
    }
}

/// The running voice path.
#[derive(Debug)]
pub struct Started {
    pub edge: Edge,
    pub counters: Arc<listen::VoiceCounters>,
    pub listener: crate::supervise::Watched<()>,
    pub microphone: Option<crate::supervise::Watched<()>>,
}

impl Started {
    /// The edge, and the threads (the listener's, the microphone's) for
    /// their owner to join.
    pub fn split(self) -> (Edge, Vec<crate::supervise::Watched<()>>) {
        let threads = [Some(self.listener), self.microphone];
        (self.edge, threads.into_iter().flatten().collect())
    }
}

/// What the dispatcher holds of the voice path.
#[derive(Debug, Clone)]
pub struct Edge {
    pub tap: Arc<crate::tap::Tap>,
    pub recordings: Arc<clip::Recordings>,
    pub clip_max_s: f64,
    pub keep_days: u32,
}
