//! The listener: a thread of its own that opens the tap while an answer
//! window is (and never under privacy), scores each 32 ms chunk for
//! speech, and for each utterance that began after nuni's own voice had
//! died away asks the recogniser what it was and tells the controller.

use super::clip::{PAD_S, Recordings};
use super::recognise::Recognise;
use super::segment::{Segmenter, Settings};
use super::vad::{CHUNK, Vad};
use super::{Heard, Phrases, RATE};
use crate::controller::driver::DriverHandle;
use crate::controller::{EpisodeId, Event, State, View};
use crate::metrics::{Counted, register_counters};
use crate::tap::{Block, Tap};
use prometheus_client::metrics::counter::Counter;
use prometheus_client::registry::Registry;
use std::sync::Arc;
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};
use tokio::sync::watch;
use tracing::{debug, info, warn};

/// The most window audio the listener holds to cut utterances from.
const HISTORY_S: usize = 60;

#[derive(Debug, Default)]
pub struct VoiceCounters {
    pub utterances: Counter,
    pub help: Counter,
    pub okay: Counter,
    pub speech: Counter,
    /// Speech that began while nuni was talking (or just after), or its
    /// prompt's words heard again: its own.
    pub echo: Counter,
    pub recogniser_errors: Counter,
    pub vad_errors: Counter,
    pub chunks_scored: Counter,
}

impl Counted for VoiceCounters {
    fn register(&self, r: &mut Registry) {
        register_counters(
            r,
            &[
                (
                    "nuni_voice_utterances",
                    "Utterances heard in answer windows",
                    &self.utterances,
                ),
                (
                    "nuni_voice_help",
                    "Utterances recognised as a call for help",
                    &self.help,
                ),
                (
                    "nuni_voice_okay",
                    "Utterances recognised as \"I'm okay\"",
                    &self.okay,
                ),
                (
                    "nuni_voice_unrecognised",
                    "Utterances that were no answer",
                    &self.speech,
                ),
                (
                    "nuni_voice_echo",
                    "Speech heard while nuni itself spoke, or its prompt heard again (ignored)",
                    &self.echo,
                ),
                (
                    "nuni_voice_recogniser_errors",
                    "Recogniser runs that failed or timed out",
                    &self.recogniser_errors,
                ),
                (
                    "nuni_voice_vad_errors",
                    "Audio chunks the voice activity model failed on (heard as silence)",
                    &self.vad_errors,
                ),
                (
                    "nuni_voice_chunks",
                    "32 ms audio chunks scored for speech",
                    &self.chunks_scored,
                ),
            ],
        );
    }
}

pub struct Listener {
    pub tap: Arc<Tap>,
    pub rx: Receiver<Block>,
    pub vad: Vad,
    pub segment: Settings,
    pub recogniser: Option<Box<dyn Recognise>>,
    pub phrases: Phrases,
    pub view: watch::Receiver<View>,
    pub driver: DriverHandle,
    pub recordings: Arc<Recordings>,
    pub echo: Duration,
    pub counters: Arc<VoiceCounters>,
    pub stop: tokio_util::sync::CancellationToken,
}

impl std::fmt::Debug for Listener {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Listener")
            .field("echo", &self.echo)
            .finish_non_exhaustive()
    }
}

/// The open window's audio, so far.
struct Window {
    episode: EpisodeId,
    samples: Vec<i16>,
    /// Samples dropped off the front (to keep `HISTORY_S`).
    base: usize,
    /// When the newest sample arrived.
    last_at: Instant,
    pending: Vec<i16>,
}

impl Window {
    fn at(&self, index: usize) -> Instant {
        // `last_at` is the newest block's last sample, some of which may
        // still wait in `pending` for a whole chunk.
        let total = self.base + self.samples.len() + self.pending.len();
        let behind = total.saturating_sub(index + 1);
        self.last_at
            .checked_sub(Duration::from_secs_f64(behind as f64 / f64::from(RATE)))
            .unwrap_or(self.last_at)
    }

    fn slice(&self, from: usize, to: usize) -> &[i16] {
        let a = from.saturating_sub(self.base).min(self.samples.len());
        let b = to.saturating_sub(self.base).min(self.samples.len());
        &self.samples[a..b]
    }
}

fn listening(v: &View) -> Option<EpisodeId> {
    (v.accepts_response && v.state != State::Privacy)
        .then_some(v.episode)
        .flatten()
}

impl Listener {
    pub fn run(mut self) {
        let mut seg = Segmenter::new(self.segment);
        let mut window: Option<Window> = None;
        let mut errors_told = false;
        while !self.stop.is_cancelled() {
            let now_listening = listening(&self.view.borrow());
            if now_listening != window.as_ref().map(|w| w.episode) {
                errors_told = false;
                window = now_listening.map(|episode| {
                    self.vad.reset();
                    Window {
                        episode,
                        samples: Vec::new(),
                        base: 0,
                        last_at: Instant::now(),
                        pending: Vec::new(),
                    }
                });
                seg = Segmenter::new(self.segment);
                self.tap.set_open(window.is_some());
                debug!(open = window.is_some(), "voice: answer window");
            }
            let block = match self.rx.recv_timeout(Duration::from_millis(20)) {
                Ok(b) => b,
                Err(RecvTimeoutError::Timeout) => continue,
                Err(RecvTimeoutError::Disconnected) => break,
            };
            let Some(w) = window.as_mut() else { continue };
            w.last_at = block.at;
            w.pending.extend_from_slice(&block.samples);
            while w.pending.len() >= CHUNK {
                let chunk: Vec<i16> = w.pending.drain(..CHUNK).collect();
                let p = match self.vad.score(&chunk) {
                    Ok(p) => p,
                    Err(e) => {
                        self.counters.vad_errors.inc();
                        // Once a window: a model that keeps failing is
                        // said again at every question.
                        if !errors_told {
                            warn!(error = %e, "voice activity model failed; this window is silent to nuni");
                            errors_told = true;
                        }
                        0.0
                    }
                };
                self.counters.chunks_scored.inc();
                self.recordings.listened(w.episode, &chunk);
                w.samples.extend_from_slice(&chunk);
                let max = HISTORY_S * RATE as usize;
                if w.samples.len() > max {
                    let extra = w.samples.len() - max;
                    w.samples.drain(..extra);
                    w.base += extra;
                }
                if let Some(u) = seg.push(p) {
                    self.utterance(w, u.start as usize * CHUNK, u.end as usize * CHUNK);
                }
            }
        }
        self.tap.set_open(false);
        info!("voice listener stopped");
    }

    fn utterance(&mut self, w: &Window, start: usize, end: usize) {
        let began = w.at(start);
        if !self.tap.heard_after_speech(began, self.echo) {
            self.counters.echo.inc();
            debug!("voice: speech while nuni was talking; its own");
            return;
        }
        let pad = (PAD_S * f64::from(RATE)) as usize;
        let samples = w.slice(start.saturating_sub(pad), end + pad).to_vec();
        let said = self.tap.last_prompt();
        let heard = self.hear(&samples);
        // The prompt come back later than `echo_s`: nuni's own voice, no
        // answer, and not the person's speech in the recording. A call for
        // help is never taken for an echo (the prompts hold none: config).
        // The prompt is the one said before recognition began.
        if !matches!(heard, Heard::Help { .. })
            && said.is_some_and(|p| p.echoed_by(&super::words(heard.words()), began))
        {
            self.counters.echo.inc();
            info!("voice: the prompt's own words heard again; not an answer");
            return;
        }
        self.counters.utterances.inc();
        let (kind, counter) = match &heard {
            Heard::Help { .. } => ("help", &self.counters.help),
            Heard::Okay { .. } => ("okay", &self.counters.okay),
            Heard::Speech { .. } => ("speech", &self.counters.speech),
        };
        counter.inc();
        // The kind at INFO; the person's words only at DEBUG, off in the
        // journal by default.
        debug!(words = heard.words(), "voice answer's words");
        info!(
            heard = kind,
            seconds = (end - start) as f64 / f64::from(RATE),
            "voice answer"
        );
        self.recordings.utterance(w.episode, samples);
        let began_ms_ago = began.elapsed().as_millis().min(u128::from(u32::MAX)) as u32;
        if self
            .driver
            .send_blocking(Event::Voice {
                heard,
                began_ms_ago,
            })
            .is_err()
        {
            self.stop.cancel();
        }
    }

    /// What the recogniser made of it (no recogniser, or a failed one: no
    /// words, which is never an answer that stands down).
    fn hear(&mut self, samples: &[i16]) -> Heard {
        let Some(r) = self.recogniser.as_mut() else {
            return Heard::Speech {
                words: String::new(),
            };
        };
        match r.hear(samples, &self.phrases) {
            Ok(heard) => heard,
            Err(e) => {
                self.counters.recogniser_errors.inc();
                warn!(recogniser = r.name(), error = %e, "voice: the recogniser failed; heard as unrecognised speech");
                Heard::Speech {
                    words: String::new(),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sample_is_dated_from_the_newest_block_counting_what_waits_for_a_chunk() {
        let t = Instant::now() + Duration::from_secs(10);
        let w = Window {
            episode: EpisodeId(1),
            // 8000 samples scored (one dropped off the front), 800 waiting.
            samples: vec![0; 7999],
            base: 1,
            last_at: t,
            pending: vec![0; 800],
        };
        assert_eq!(w.at(8799), t, "the newest sample is the block's last");
        assert_eq!(w.at(7999), t - Duration::from_millis(100));
        assert_eq!(w.at(0), t - Duration::from_secs_f64(8799.0 / 8000.0));
    }
}
