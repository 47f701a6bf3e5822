//! The voice path on the labelled test set that `tests/support/voice_set.py`
//! builds (tests and `benches/voice_set.rs`): each clip heard by the real
//! voice-activity model, segmenter and recogniser, and its answers given to
//! the real controller, whose outcome is what counts.

use super::recognise::Recognise;
use super::segment::{Segmenter, Settings, Utterance};
use super::vad::{CHUNK, Vad};
use super::{Heard, Phrases, RATE};
use crate::controller::{
    Action, Controller, ControllerConfig, Event, Now, RecordKind, State, VoiceTaken,
};
use crate::cue::{CuePath, DistressCue};
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

#[derive(Debug, Clone, serde::Deserialize)]
pub struct Clip {
    pub name: String,
    pub voice: String,
    pub kind: String,
    /// Which speakers it belongs with in the tables (a real set's source);
    /// the voice when the set does not say.
    #[serde(default)]
    pub group: Option<String>,
    pub text: String,
    pub snr: i32,
    /// Where the speech (or the noise event) is, in samples.
    pub speech: [usize; 2],
    #[serde(skip)]
    pub samples: Vec<i16>,
}

#[derive(serde::Deserialize)]
struct Set {
    clips: Vec<Clip>,
}

pub fn load(dir: &Path) -> std::io::Result<Vec<Clip>> {
    let set: Set = serde_json::from_str(&std::fs::read_to_string(dir.join("set.json"))?)?;
    let mut clips = set.clips;
    for c in &mut clips {
        let raw = std::fs::read(dir.join("clips").join(format!("{}.raw", c.name)))?;
        c.samples = raw
            .chunks_exact(2)
            .map(|b| i16::from_le_bytes([b[0], b[1]]))
            .collect();
    }
    Ok(clips)
}

/// Voice activity, utterances and words, as the listener has them.
#[allow(missing_debug_implementations)]
pub struct Ears<'a> {
    pub vad: &'a mut Vad,
    pub segment: Settings,
    pub recogniser: &'a mut dyn Recognise,
    pub phrases: &'a Phrases,
}

impl Ears<'_> {
    pub fn hear(&mut self, samples: &[i16]) -> Vec<(Utterance, Heard)> {
        self.vad.reset();
        let mut seg = Segmenter::new(self.segment);
        let mut out = Vec::new();
        let padded: Vec<i16> = samples
            .iter()
            .copied()
            .chain(std::iter::repeat_n(0, RATE as usize))
            .collect();
        for chunk in padded.chunks_exact(CHUNK) {
            let p = self.vad.score(chunk).unwrap_or(0.0);
            if let Some(u) = seg.push(p) {
                let pad = (super::clip::PAD_S * f64::from(RATE)) as usize;
                let (a, b) = (u.start as usize * CHUNK, u.end as usize * CHUNK);
                let s = &padded[a.saturating_sub(pad)..(b + pad).min(padded.len())];
                let heard = self
                    .recogniser
                    .hear(s, self.phrases)
                    .unwrap_or(Heard::Speech {
                        words: String::new(),
                    });
                out.push((u, heard));
            }
        }
        out
    }
}

/// What became of one clip.
#[derive(Debug, Clone, Default)]
pub struct Outcome {
    /// An utterance overlapped the clip's speech.
    pub detected: bool,
    pub heard_help: bool,
    pub heard_okay: bool,
    pub stood_down: bool,
    pub alerted_for_help: bool,
}

const ASK_MS: u64 = 2_500;
const ECHO_MS: u64 = 800;

fn at(ms: u64) -> Now {
    Now {
        mono: Duration::from_millis(ms),
        wall: chrono::DateTime::UNIX_EPOCH + chrono::Duration::milliseconds(ms as i64),
    }
}

/// Gives `heard` (utterances of audio that started playing at `start_ms`)
/// to the controller at the times they ended, the deadlines between.
fn play(c: &mut Controller, start_ms: u64, heard: &[(Utterance, Heard)], out: &mut Vec<Action>) {
    for (u, h) in heard {
        let end = start_ms + u.end * CHUNK as u64 * 1000 / u64::from(RATE);
        let began_ms_ago = ((u.end - u.start) * CHUNK as u64 * 1000 / u64::from(RATE)) as u32;
        advance(c, end, out);
        out.extend(c.handle(
            at(end),
            Event::Voice {
                heard: h.clone(),
                began_ms_ago,
            },
        ));
    }
}

fn advance(c: &mut Controller, t: u64, out: &mut Vec<Action>) {
    while let Some(d) = c.next_deadline() {
        if d >= Duration::from_millis(t) {
            break;
        }
        out.extend(c.handle(at(d.as_millis() as u64), Event::DeadlineReached));
    }
}

/// One episode: the cue, the question, `clip` in the first window, and,
/// if the controller asks to confirm, `then` (the person's "yes", or the
/// television going on) after the confirmation is said.
pub fn episode(
    ears: &mut Ears<'_>,
    clip: &Clip,
    then: Option<&Clip>,
    confirm_by_voice: bool,
) -> Outcome {
    let cfg = ControllerConfig {
        voice: true,
        confirm_by_voice,
        ..ControllerConfig::default()
    };
    let mut c = Controller::new(cfg, at(0), 1);
    let mut out = c.handle(
        at(0),
        Event::Cue {
            cue: DistressCue::PossibleCollapse,
            path: CuePath::Injected,
        },
    );
    let heard = ears.hear(&clip.samples);
    let window = ASK_MS + ECHO_MS;
    advance(&mut c, window, &mut out);
    let mut o = Outcome {
        detected: heard.iter().any(|(u, _)| {
            let (a, b) = (u.start as usize * CHUNK, u.end as usize * CHUNK);
            a < clip.speech[1] && b > clip.speech[0]
        }),
        heard_help: heard.iter().any(|(_, h)| matches!(h, Heard::Help { .. })),
        heard_okay: heard.iter().any(|(_, h)| matches!(h, Heard::Okay { .. })),
        ..Outcome::default()
    };
    let mark = out.len();
    play(&mut c, window, &heard, &mut out);
    let asked = out[mark..].iter().find_map(|a| match a {
        Action::Record { record } => match &record.kind {
            RecordKind::VoiceAnswer {
                taken: VoiceTaken::AskedToConfirm,
                ..
            } => Some(record.at),
            _ => None,
        },
        _ => None,
    });
    if let (Some(asked), Some(then)) = (asked, then)
        && matches!(c.state(), State::Wait1 | State::Wait2)
    {
        let asked_ms = (asked - chrono::DateTime::UNIX_EPOCH).num_milliseconds() as u64;
        let heard = ears.hear(&then.samples);
        play(&mut c, asked_ms + ASK_MS + ECHO_MS, &heard, &mut out);
    }
    advance(&mut c, 120_000, &mut out);
    for a in &out {
        match a {
            Action::Transition {
                to: State::Standdown,
                ..
            } => o.stood_down = true,
            Action::PublishAlert { alert } => {
                o.alerted_for_help = alert.reason == crate::controller::AlertReason::VoiceHelp;
            }
            _ => {}
        }
    }
    o
}

/// The figures per SNR.
#[derive(Debug, Clone, Default)]
pub struct Row {
    pub speech: u32,
    pub detected: u32,
    pub help: u32,
    pub help_heard: u32,
    pub okay: u32,
    pub okay_stood_down: u32,
    pub not_okay: u32,
    pub false_stand_down: u32,
    pub distractors: u32,
    pub distractor_answers: u32,
}

/// Runs every clip; `recogniser(voice)` is the recogniser for a voice
/// (the templates recogniser has one per voice; others one for all).
pub fn run(
    clips: &[Clip],
    vad: &mut Vad,
    segment: Settings,
    phrases: &Phrases,
    recogniser: &mut dyn FnMut(&str) -> Box<dyn Recognise>,
    confirm_by_voice: bool,
) -> BTreeMap<i32, Row> {
    let mut rows: BTreeMap<i32, Row> = BTreeMap::new();
    let mut by_voice: BTreeMap<String, Box<dyn Recognise>> = BTreeMap::new();
    for clip in clips {
        let r = by_voice
            .entry(clip.voice.clone())
            .or_insert_with(|| recogniser(&clip.voice));
        let mut ears = Ears {
            vad,
            segment,
            recogniser: r.as_mut(),
            phrases,
        };
        // What follows a request to confirm: the person's own "yes"; the
        // television's next line; or the room.
        let then = match clip.kind.as_str() {
            // (A real voice with no "yes" of its own says its answer again,
            // as the confirmation asks.)
            "okay" => clips
                .iter()
                .find(|c| c.voice == clip.voice && c.snr == clip.snr && c.text == "yes")
                .or(Some(clip)),
            "distractor" => {
                let same: Vec<&Clip> = clips
                    .iter()
                    .filter(|c| {
                        c.voice == clip.voice && c.snr == clip.snr && c.kind == "distractor"
                    })
                    .collect();
                let i = same.iter().position(|c| c.name == clip.name).unwrap_or(0);
                same.get((i + 1) % same.len().max(1)).copied()
            }
            _ => None,
        };
        let o = episode(&mut ears, clip, then, confirm_by_voice);
        let row = rows.entry(clip.snr).or_default();
        if clip.kind != "noise" {
            row.speech += 1;
            row.detected += u32::from(o.detected);
        }
        match clip.kind.as_str() {
            "help" => {
                row.help += 1;
                row.help_heard += u32::from(o.heard_help);
            }
            "okay" => {
                row.okay += 1;
                row.okay_stood_down += u32::from(o.stood_down);
            }
            _ => {
                row.distractors += 1;
                row.distractor_answers += u32::from(o.heard_help || o.heard_okay);
            }
        }
        if clip.kind != "okay" {
            row.not_okay += 1;
            row.false_stand_down += u32::from(o.stood_down);
        }
    }
    rows
}

/// The table in docs/voice.md ("Measured").
pub fn table(rows: &BTreeMap<i32, Row>) -> String {
    use std::fmt::Write as _;
    let mut s = String::from(
        "| SNR | voice activity in the window | \"help\" recognised | \"I'm okay\" stood down (confirmed) | false \"I'm okay\" stand-downs | distractors taken for answers |\n|---|---|---|---|---|---|\n",
    );
    let pct = |a: u32, b: u32| {
        format!(
            "{a}/{b} ({:.0}%)",
            100.0 * f64::from(a) / f64::from(b.max(1))
        )
    };
    for (snr, r) in rows.iter().rev() {
        let _ = writeln!(
            s,
            "| {snr} dB | {} | {} | {} | {} of {} | {} |",
            pct(r.detected, r.speech),
            pct(r.help_heard, r.help),
            pct(r.okay_stood_down, r.okay),
            r.false_stand_down,
            r.not_okay,
            pct(r.distractor_answers, r.distractors)
        );
    }
    s
}
