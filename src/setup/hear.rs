//! The speaker and the microphone, checked: nuni asks "Can you hear me?"
//! through its speech command, opens the camera's audio track (the tap of
//! the live picture's source) for a while, and hears each utterance as an
//! answer window does (Silero VAD, the segmenter, the configured
//! recogniser and phrases); the page shows what was heard. The prompt holds
//! no answer word, so the camera hearing the loudspeaker is never taken for
//! the person (and speech begun while nuni talked is dropped as its echo).
//!
//! One thread ("nuni-setup-ear") owns the models, loaded at the first
//! check; the audio is kept only as long as one utterance is heard.

use crate::tap::{Block, Tap};
use crate::voice::{Heard, Phrases, RATE};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// What nuni says: a question that is no answer phrase.
pub const PROMPT: &str = "Can you hear me? Please answer now.";

/// One utterance heard.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Said {
    /// "help", "okay" or "speech".
    pub heard: &'static str,
    pub words: String,
}

/// Where the check is.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Status {
    pub listening: bool,
    /// nuni is still asking (or its voice may still be in the room): what
    /// is heard now is taken for its own.
    pub asking: bool,
    /// Seconds left to listen.
    pub left_s: f64,
    pub said: Vec<Said>,
    pub help: bool,
    pub okay: bool,
    /// Why nothing can be heard, in words.
    pub problem: Option<String>,
}

/// The ear: the tap's receiver, listened to while a check is open.
pub struct Ear {
    status: Arc<Mutex<Status>>,
    until: Arc<Mutex<Option<Instant>>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    tap: Arc<Tap>,
    speech: Vec<String>,
    echo: Duration,
}

impl std::fmt::Debug for Ear {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ear").finish_non_exhaustive()
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl Ear {
    /// The ear of `tap` (whose blocks come on `rx`), with `cfg`'s voice
    /// settings and speech command.
    pub fn start(
        cfg: &crate::config::Config,
        tap: Arc<Tap>,
        rx: Receiver<Block>,
    ) -> Result<Ear, String> {
        let status = Arc::new(Mutex::new(Status::default()));
        let until = Arc::new(Mutex::new(None));
        let stop = Arc::new(AtomicBool::new(false));
        let listen = Listen {
            cfg: cfg.clone(),
            tap: tap.clone(),
            rx,
            status: status.clone(),
            until: until.clone(),
            stop: stop.clone(),
        };
        let thread = std::thread::Builder::new()
            .name("nuni-setup-ear".into())
            .spawn(move || listen.run())
            .map_err(|e| format!("cannot start the microphone's thread: {e}"))?;
        Ok(Ear {
            status,
            until,
            stop,
            thread: Some(thread),
            tap,
            speech: cfg.display.speech_command.clone(),
            echo: Duration::from_secs_f64(cfg.voice.echo_s),
        })
    }

    /// Asks "Can you hear me?" and listens for `seconds`.
    pub fn check(&self, seconds: f64) {
        *lock(&self.status) = Status {
            listening: true,
            left_s: seconds,
            ..Status::default()
        };
        *lock(&self.until) = Some(Instant::now() + Duration::from_secs_f64(seconds));
        crate::speech::say(&self.speech, PROMPT, Some(self.tap.clone()));
    }

    pub fn status(&self) -> Status {
        let mut s = lock(&self.status).clone();
        if let Some(u) = *lock(&self.until) {
            s.left_s = u.saturating_duration_since(Instant::now()).as_secs_f64();
        }
        s.asking = s.listening && !self.tap.heard_after_speech(Instant::now(), self.echo);
        if self.thread.as_ref().is_some_and(|t| t.is_finished()) && s.problem.is_none() {
            s.problem = Some("the microphone's check stopped; check again".into());
            s.listening = false;
        }
        s
    }
}

impl Drop for Ear {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

struct Listen {
    cfg: crate::config::Config,
    tap: Arc<Tap>,
    rx: Receiver<Block>,
    status: Arc<Mutex<Status>>,
    until: Arc<Mutex<Option<Instant>>>,
    stop: Arc<AtomicBool>,
}

/// The models, loaded at the first check.
struct Models {
    vad: crate::voice::vad::Vad,
    recogniser: Box<dyn crate::voice::recognise::Recognise>,
    phrases: Phrases,
    segment: crate::voice::segment::Settings,
}

impl Listen {
    fn load(&self) -> Result<Models, String> {
        let v = &self.cfg.voice;
        let rt = crate::onnx::Runtime::from_config(&self.cfg.inference, &std::env::temp_dir())
            .map_err(|e| e.to_string())?;
        let vad = crate::voice::vad::Vad::load(&rt, std::path::Path::new(&v.model))
            .map_err(|e| format!("the voice activity model ({}): {e}", v.model))?;
        let phrases = Phrases::new(&v.help, &v.okay);
        let work = std::env::temp_dir().join(format!("nuni-setup-ear-{}", std::process::id()));
        let recogniser = crate::voice::recognise::from_config(v, &rt, &phrases, &work)
            .map_err(|e| format!("the recogniser: {e}"))?
            .ok_or("voice.recogniser = \"none\": nothing to hear with")?;
        let chunk = crate::voice::vad::CHUNK as f64 / f64::from(RATE);
        Ok(Models {
            vad,
            recogniser,
            phrases,
            segment: crate::voice::segment::Settings::from_config(v, chunk),
        })
    }

    fn run(self) {
        use crate::voice::vad::CHUNK;
        let mut models: Option<Models> = None;
        let mut seg = None;
        let (mut samples, mut pending): (Vec<i16>, Vec<i16>) = (Vec::new(), Vec::new());
        let echo = Duration::from_secs_f64(self.cfg.voice.echo_s);
        while !self.stop.load(Ordering::Relaxed) {
            let open = lock(&self.until).is_some_and(|u| Instant::now() < u);
            if open && !self.tap.is_open() {
                if models.is_none() {
                    match self.load() {
                        Ok(m) => models = Some(m),
                        Err(e) => {
                            let mut s = lock(&self.status);
                            (s.problem, s.listening) = (Some(e), false);
                            *lock(&self.until) = None;
                            continue;
                        }
                    }
                }
                let m = models
                    .as_mut()
                    .unwrap_or_else(|| unreachable!("loaded above"));
                m.vad.reset();
                seg = Some(crate::voice::segment::Segmenter::new(m.segment));
                samples.clear();
                pending.clear();
                self.tap.set_open(true);
            } else if !open && self.tap.is_open() {
                self.tap.set_open(false);
                lock(&self.status).listening = false;
            }
            let block = match self.rx.recv_timeout(Duration::from_millis(20)) {
                Ok(b) => b,
                Err(RecvTimeoutError::Timeout) => continue,
                Err(RecvTimeoutError::Disconnected) => break,
            };
            let (Some(m), Some(sg), true) = (models.as_mut(), seg.as_mut(), open) else {
                continue;
            };
            pending.extend_from_slice(&block.samples);
            while pending.len() >= CHUNK {
                let chunk: Vec<i16> = pending.drain(..CHUNK).collect();
                let p = m.vad.score(&chunk).unwrap_or(0.0);
                samples.extend_from_slice(&chunk);
                let Some(u) = sg.push(p) else { continue };
                let (a, b) = (u.start as usize * CHUNK, u.end as usize * CHUNK);
                let behind = samples.len().saturating_sub(a) + pending.len();
                let began = block
                    .at
                    .checked_sub(Duration::from_secs_f64(behind as f64 / f64::from(RATE)))
                    .unwrap_or(block.at);
                // Begun while nuni was talking: its own voice.
                if !self.tap.heard_after_speech(began, echo) {
                    continue;
                }
                let pad = (crate::voice::clip::PAD_S * f64::from(RATE)) as usize;
                let piece = &samples[a.saturating_sub(pad)..(b + pad).min(samples.len())];
                let heard = m
                    .recogniser
                    .hear(piece, &m.phrases)
                    .unwrap_or(Heard::Speech {
                        words: String::new(),
                    });
                let mut s = lock(&self.status);
                let kind = match &heard {
                    Heard::Help { .. } => {
                        s.help = true;
                        "help"
                    }
                    Heard::Okay { .. } => {
                        s.okay = true;
                        "okay"
                    }
                    Heard::Speech { .. } => "speech",
                };
                s.said.push(Said {
                    heard: kind,
                    words: heard.words().to_owned(),
                });
            }
        }
        self.tap.set_open(false);
    }
}
