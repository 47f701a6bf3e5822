//! The speaker and the microphone, checked: nuni asks "Can you hear me?"
//! through its speech command, opens the camera's audio track (the tap of
//! the live picture's source) for a while, and hears each utterance as an
//! answer window does (Silero VAD, the segmenter, the configured
//! recogniser and phrases); the page shows what was heard. The prompt holds
//! no answer word, so the camera hearing the loudspeaker is never taken for
//! the person (and speech begun while nuni talked is dropped as its echo).
//!
//! With the templates recogniser (`voice.recogniser = "templates"`) there
//! is nothing to hear with yet: the person is asked for one answer at a
//! time, and what they say is kept as their own recording of it, written
//! into `voice.templates_dir` when setup is done.
//!
//! One thread ("nuni-setup-ear") owns the models, loaded at the first
//! check; the audio is kept only as long as one utterance is heard (or, a
//! recording, until setup writes it).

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
    /// The templates recogniser: answers are recorded, not recognised.
    pub templates: bool,
    /// Recording this answer ("help" or "okay") now.
    pub recording: Option<&'static str>,
    /// Why nothing can be heard, in words.
    pub problem: Option<String>,
}

/// What a check listens for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Window {
    until: Instant,
    /// Each utterance is this answer, recorded as the person's own.
    record: Option<&'static str>,
}

/// Recordings of the person's answers: (the answer, its samples at 8 kHz).
pub type Recorded = Vec<(&'static str, Vec<i16>)>;

/// The ear: the tap's receiver, listened to while a check is open.
pub struct Ear {
    status: Arc<Mutex<Status>>,
    until: Arc<Mutex<Option<Window>>>,
    recorded: Arc<Mutex<Recorded>>,
    templates: bool,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    tap: Arc<Tap>,
    speech: Vec<String>,
    echo: Duration,
    /// How far the camera's stream runs behind the room.
    delay: Duration,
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
        let templates = cfg.voice.recogniser == crate::config::Recogniser::Templates;
        let status = Arc::new(Mutex::new(Status {
            templates,
            ..Status::default()
        }));
        let until = Arc::new(Mutex::new(None));
        let recorded = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let listen = Listen {
            cfg: cfg.clone(),
            tap: tap.clone(),
            rx,
            status: status.clone(),
            until: until.clone(),
            recorded: recorded.clone(),
            stop: stop.clone(),
        };
        let thread = std::thread::Builder::new()
            .name("nuni-setup-ear".into())
            .spawn(move || listen.run())
            .map_err(|e| format!("cannot start the microphone's thread: {e}"))?;
        Ok(Ear {
            status,
            until,
            recorded,
            templates,
            stop,
            thread: Some(thread),
            tap,
            speech: cfg.display.speech_command.clone(),
            echo: Duration::from_secs_f64(cfg.voice.echo_s),
            delay: Duration::from_secs_f64(cfg.camera.stream_delay_s),
        })
    }

    /// Asks "Can you hear me?" and listens for `seconds`; with the
    /// templates recogniser, records what is said as `answer` ("help" or
    /// "okay"), the answers recorded before it kept.
    pub fn check(&self, seconds: f64, answer: &str) {
        let record = self
            .templates
            .then(|| if answer == "okay" { "okay" } else { "help" });
        let mut s = lock(&self.status);
        if record.is_none() {
            lock(&self.recorded).clear();
            *s = Status::default();
        } else {
            lock(&self.recorded).retain(|(a, _)| Some(*a) != record);
            s.said.retain(|w| Some(w.heard) != record);
            s.problem = None;
            match record {
                Some("okay") => s.okay = false,
                _ => s.help = false,
            }
        }
        (s.listening, s.left_s, s.templates, s.recording) = (true, seconds, self.templates, record);
        drop(s);
        *lock(&self.until) = Some(Window {
            until: Instant::now() + Duration::from_secs_f64(seconds),
            record,
        });
        crate::speech::say(&self.speech, PROMPT, Some(self.tap.clone()));
    }

    /// The person's own recordings of the answers (the templates recogniser).
    pub fn recorded(&self) -> Recorded {
        lock(&self.recorded).clone()
    }

    pub fn status(&self) -> Status {
        let mut s = lock(&self.status).clone();
        if let Some(w) = *lock(&self.until) {
            s.left_s = w
                .until
                .saturating_duration_since(Instant::now())
                .as_secs_f64();
        }
        // What the stream brings now was said in the room `delay` ago.
        let said_now = Instant::now()
            .checked_sub(self.delay)
            .unwrap_or_else(Instant::now);
        s.asking = s.listening && !self.tap.heard_after_speech(said_now, self.echo);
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
    until: Arc<Mutex<Option<Window>>>,
    recorded: Arc<Mutex<Recorded>>,
    stop: Arc<AtomicBool>,
}

/// The models, loaded at the first check.
struct Models {
    vad: crate::voice::vad::Vad,
    /// None with the templates recogniser: it has no recordings yet.
    recogniser: Option<Box<dyn crate::voice::recognise::Recognise>>,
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
        let recogniser = if v.recogniser == crate::config::Recogniser::Templates {
            None
        } else {
            Some(
                crate::voice::recognise::from_config(v, &rt, &phrases, &work)
                    .map_err(|e| format!("the recogniser: {e}"))?
                    .ok_or("voice.recogniser = \"none\": nothing to hear with")?,
            )
        };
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
            let window = *lock(&self.until);
            let open = window.is_some_and(|w| Instant::now() < w.until);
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
                if let Some(answer) = window.and_then(|w| w.record) {
                    // The words as said are the recording (the templates
                    // recogniser trims the room at either end); the last
                    // one counts.
                    let mut r = lock(&self.recorded);
                    r.retain(|(x, _)| *x != answer);
                    r.push((answer, piece.to_vec()));
                    drop(r);
                    let mut s = lock(&self.status);
                    s.said.retain(|w| w.heard != answer);
                    s.said.push(Said {
                        heard: answer,
                        words: format!("recorded, {:.1} s", (b - a) as f64 / f64::from(RATE)),
                    });
                    match answer {
                        "okay" => s.okay = true,
                        _ => s.help = true,
                    }
                    continue;
                }
                let heard = match m.recogniser.as_mut() {
                    Some(r) => r.hear(piece, &m.phrases).unwrap_or(Heard::Speech {
                        words: String::new(),
                    }),
                    None => continue,
                };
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
