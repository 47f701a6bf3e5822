//! The voice path's figures (docs/voice.md, "Hearing the answer"): the labelled
//! test set that tests/support/voice_set.py builds (espeak-ng and Piper
//! voices, answers and a television's distractors, through the camera's
//! A-law 8 kHz round trip, room noise at 20, 10 and 5 dB SNR), heard by
//! the real Silero model and each recogniser, its answers given to the
//! real controller. Also the listening path's cost per second of audio.
//!
//!   cargo bench --bench voice_set [-- DIR] [--whisper-only]
//!                                  # DIR: an already built set
//!
//! DIR can be any set in that layout: scripts/voice-real-set builds one of
//! real recorded voices that say no answers (no templates to enrol, so
//! PocketSphinx only). `cargo bench` adds a table per speaker group. None
//! of these voices is a real elderly voice.

use nuni::config::Voice;
use nuni::onnx::Runtime;
use nuni::voice::recognise::{self, Recognise};
use nuni::voice::segment::Settings;
use nuni::voice::templates::Templates;
use nuni::voice::trial;
use nuni::voice::vad::{CHUNK, Vad};
use nuni::voice::{Phrases, RATE};
use std::path::{Path, PathBuf};
use std::time::Instant;

fn main() {
    // `cargo test` runs benches once, quickly (the small set, the
    // templates only); the figures are `cargo bench`'s.
    let full = std::env::args().any(|a| a == "--bench");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = match std::env::args().skip(1).find(|a| !a.starts_with('-')) {
        Some(d) => PathBuf::from(d),
        None => {
            let d = std::env::temp_dir().join(if full {
                "nuni-voice-set"
            } else {
                "nuni-voice-set-small"
            });
            if !d.join("set.json").exists() {
                let venv = std::env::var_os("NUNI_VENV")
                    .map(PathBuf::from)
                    .unwrap_or_else(|| {
                        PathBuf::from(std::env::var("HOME").unwrap()).join(".cache/nuni/venv")
                    });
                let ok = std::process::Command::new(venv.join("bin/python"))
                    .arg(root.join("tests/support/voice_set.py"))
                    .arg(&d)
                    .args((!full).then_some("--small"))
                    .status()
                    .unwrap()
                    .success();
                assert!(ok, "voice_set.py failed");
            }
            d
        }
    };
    let clips = trial::load(&dir).unwrap();
    let rt = Runtime::cpu(1).unwrap();
    let mut vad = Vad::load(&rt, &root.join("models/silero_vad.onnx")).unwrap();
    let cfg = Voice::default();
    let segment = Settings::from_config(&cfg, CHUNK as f64 / f64::from(RATE));
    let phrases = Phrases::new(&cfg.help, &cfg.okay);
    let voices: std::collections::BTreeSet<&str> = clips.iter().map(|c| c.voice.as_str()).collect();
    println!("{} clips, voices: {voices:?}\n", clips.len());

    let work = tempfile::tempdir().unwrap();
    println!("## Whisper tiny.en (the default recogniser, answers scored)\n");
    let whisper = recognise::from_config(&cfg, &rt, &phrases, work.path())
        .unwrap()
        .unwrap();
    let shared = Shared::new(whisper);
    let mut whisper = |_: &str| -> Box<dyn Recognise> { Box::new(shared.clone()) };
    let t0 = Instant::now();
    let rows = trial::run(&clips, &mut vad, segment, &phrases, &mut whisper, true);
    println!(
        "{}\n({:.1} s)\n\n{}\n",
        trial::table(&rows),
        t0.elapsed().as_secs_f64(),
        shared.times()
    );
    if full {
        by_group(&clips, &mut vad, segment, &phrases, &mut whisper);
    }
    if std::env::args().any(|a| a == "--whisper-only") {
        return;
    }

    println!("## PocketSphinx (Debian's en-us model, the configured grammar)\n");
    let sphinx_cfg = Voice {
        recogniser: nuni::config::Recogniser::Pocketsphinx,
        ..cfg.clone()
    };
    let mut sphinx = |_: &str| -> Box<dyn Recognise> {
        recognise::from_config(&sphinx_cfg, &rt, &phrases, work.path())
            .unwrap()
            .unwrap()
    };
    let t0 = Instant::now();
    let rows = trial::run(&clips, &mut vad, segment, &phrases, &mut sphinx, true);
    println!(
        "{}\n({:.1} s)\n",
        trial::table(&rows),
        t0.elapsed().as_secs_f64()
    );
    if full {
        by_group(&clips, &mut vad, segment, &phrases, &mut sphinx);
    }

    if !dir.join("templates").is_dir() {
        // A set of real voices that says no answers has nobody's answers
        // to enrol.
        println!("(no templates in this set: the templates recogniser is not measured on it)");
        return;
    }
    println!("## Templates (each voice's own answers, enrolled once, slower)\n");
    let mut templates = |voice: &str| -> Box<dyn Recognise> {
        // Noise clips have no voice: any enrolled voice hears them.
        let v = if voice == "none" { "espeak-us" } else { voice };
        Box::new(
            Templates::load(
                &dir.join("templates").join(v),
                &phrases,
                cfg.template_threshold,
            )
            .unwrap(),
        )
    };
    let rows = trial::run(&clips, &mut vad, segment, &phrases, &mut templates, true);
    println!("{}", trial::table(&rows));
    if full {
        by_group(&clips, &mut vad, segment, &phrases, &mut templates);
    }
    let rows = trial::run(&clips, &mut vad, segment, &phrases, &mut templates, false);
    println!(
        "confirm_by_voice = false (only the button, a wave or the API confirms):\n\n{}",
        trial::table(&rows)
    );

    // What listening costs: the model over a window's audio, per second.
    let audio: Vec<i16> = clips
        .iter()
        .take(40)
        .flat_map(|c| c.samples.iter().copied())
        .collect();
    let t0 = Instant::now();
    vad.reset();
    for c in audio.chunks_exact(CHUNK) {
        vad.score(c).unwrap();
    }
    let secs = audio.len() as f64 / f64::from(RATE);
    println!(
        "voice activity: {:.1} s of audio in {:.3} s: {:.3} of a core while a window is open",
        secs,
        t0.elapsed().as_secs_f64(),
        t0.elapsed().as_secs_f64() / secs
    );
}

/// The table again for each speaker group (a real set's sources, or each
/// synthetic voice), when there is more than one.
fn by_group(
    clips: &[trial::Clip],
    vad: &mut Vad,
    segment: Settings,
    phrases: &Phrases,
    recogniser: &mut dyn FnMut(&str) -> Box<dyn Recognise>,
) {
    let group = |c: &trial::Clip| c.group.clone().unwrap_or_else(|| c.voice.clone());
    let groups: std::collections::BTreeSet<String> = clips.iter().map(group).collect();
    if groups.len() < 2 {
        return;
    }
    for g in groups {
        let mine: Vec<trial::Clip> = clips.iter().filter(|c| group(c) == g).cloned().collect();
        let rows = trial::run(&mine, vad, segment, phrases, recogniser, true);
        println!("### {g} ({} clips)\n\n{}", mine.len(), trial::table(&rows));
    }
}

/// One recogniser heard by every voice (Whisper loads once), timing each
/// utterance.
#[derive(Clone)]
struct Shared {
    inner: std::sync::Arc<std::sync::Mutex<Timed>>,
}

/// The recogniser and each utterance's time.
type Timed = (Box<dyn Recognise>, Vec<f64>);

impl Shared {
    fn new(r: Box<dyn Recognise>) -> Shared {
        Shared {
            inner: std::sync::Arc::new(std::sync::Mutex::new((r, Vec::new()))),
        }
    }

    /// The time per utterance: median, 95th percentile, worst.
    fn times(&self) -> String {
        let mut t = self.inner.lock().unwrap().1.clone();
        t.sort_by(f64::total_cmp);
        let at = |q: f64| t[((t.len() as f64 - 1.0) * q).round() as usize];
        if t.is_empty() {
            return "no utterance".into();
        }
        format!(
            "time per utterance ({} utterances): median {:.3} s, p95 {:.3} s, worst {:.3} s",
            t.len(),
            at(0.5),
            at(0.95),
            at(1.0)
        )
    }
}

impl Recognise for Shared {
    fn recognise(&mut self, samples: &[i16]) -> Result<String, recognise::RecogniseError> {
        self.inner.lock().unwrap().0.recognise(samples)
    }

    fn hear(
        &mut self,
        samples: &[i16],
        phrases: &Phrases,
    ) -> Result<nuni::voice::Heard, recognise::RecogniseError> {
        let mut g = self.inner.lock().unwrap();
        let t0 = Instant::now();
        let h = g.0.hear(samples, phrases);
        g.1.push(t0.elapsed().as_secs_f64());
        if std::env::var_os("NUNI_BENCH_VERBOSE").is_some() {
            eprintln!(
                "{:.2} s of audio: {h:?}",
                samples.len() as f64 / f64::from(RATE)
            );
        }
        h
    }

    fn name(&self) -> &str {
        "shared"
    }
}
