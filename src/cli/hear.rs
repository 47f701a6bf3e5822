//! What the configured recogniser makes of recordings: each file heard as
//! one utterance, the way an answer window hears it (8 kHz, the configured
//! `[voice]` phrases and recogniser). For installers ("does it understand
//! my mother?") and for checking a model on another machine.

use super::common::config_or_default;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// WAV files (16-bit mono PCM, 8 or 16 kHz), read as the templates
    /// recogniser reads its recordings.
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
        let samples = crate::voice::templates::read_8k(path)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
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
