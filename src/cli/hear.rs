//! What the configured recogniser makes of recordings: each file heard as
//! one utterance, the way an answer window hears it (8 kHz, the configured
//! `[voice]` phrases and recogniser). For installers ("does it understand
//! my mother?") and for checking a model on another machine.

use super::common::config_or_default;
use anyhow::Context as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// WAV files (16-bit PCM, mono or the first channel, 8 or 16 kHz).
    #[arg(required = true)]
    pub(crate) wav: Vec<PathBuf>,
    /// The `[voice]` and `[inference]` settings from this file.
    #[arg(long, value_name = "PATH")]
    pub(crate) config: Option<PathBuf>,
    /// One JSON object per file.
    #[arg(long)]
    pub(crate) json: bool,
}

pub(crate) fn run(args: Args) -> anyhow::Result<ExitCode> {
    use crate::voice::{Phrases, recognise};
    let cfg = config_or_default(args.config.as_deref())?;
    let rt = crate::onnx::Runtime::from_config(&cfg.inference, &cfg.daemon.state_dir())?;
    let phrases = Phrases::new(&cfg.voice.help, &cfg.voice.okay);
    // Where a grammar or an utterance's file goes, for the recognisers
    // that need one.
    let work = std::env::temp_dir().join(format!("nuni-hear-{}", std::process::id()));
    let r = recognise::from_config(&cfg.voice, &rt, &phrases, &work);
    let heard = match r? {
        Some(r) => hear_all(r, &phrases, &args.wav, args.json),
        None => Err(anyhow::anyhow!(
            "voice.recogniser = \"none\": nothing to hear with"
        )),
    };
    let _ = std::fs::remove_dir_all(&work);
    heard
}

fn hear_all(
    mut r: Box<dyn crate::voice::recognise::Recognise>,
    phrases: &crate::voice::Phrases,
    files: &[PathBuf],
    json: bool,
) -> anyhow::Result<ExitCode> {
    use crate::voice::Heard;
    for path in files {
        let samples = read_8k(path)?;
        let t0 = Instant::now();
        let heard = r.hear(&samples, phrases)?;
        let took = t0.elapsed().as_secs_f64();
        let (kind, words) = match &heard {
            Heard::Help { words } => ("help", words),
            Heard::Okay { words } => ("okay", words),
            Heard::Speech { words } => ("speech", words),
        };
        if json {
            let line = serde_json::json!({
                "file": path.display().to_string(),
                "heard": kind,
                "words": words,
                "seconds": took,
            });
            println!("{line}");
        } else {
            println!("{}: {kind} ({words:?}, {took:.2} s)", path.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// A WAV file as 8 kHz samples (a 16 kHz one halved, as the camera's
/// audio would reach nuni).
fn read_8k(path: &std::path::Path) -> anyhow::Result<Vec<i16>> {
    let mut r =
        hound::WavReader::open(path).with_context(|| format!("cannot read {}", path.display()))?;
    let spec = r.spec();
    if spec.bits_per_sample != 16 || spec.sample_format != hound::SampleFormat::Int {
        anyhow::bail!("{}: 16-bit PCM expected", path.display());
    }
    let channels = usize::from(spec.channels.max(1));
    let all: Vec<i16> = r
        .samples::<i16>()
        .collect::<Result<_, _>>()
        .with_context(|| format!("cannot read {}", path.display()))?;
    let mono: Vec<i16> = all.iter().step_by(channels).copied().collect();
    match spec.sample_rate {
        8000 => Ok(mono),
        // Each pair averaged: a crude low-pass, enough for speech.
        16000 => Ok(mono
            .chunks(2)
            .map(|p| ((i32::from(p[0]) + i32::from(*p.last().unwrap_or(&p[0]))) / 2) as i16)
            .collect()),
        other => anyhow::bail!("{}: {other} Hz; 8 or 16 kHz expected", path.display()),
    }
}
