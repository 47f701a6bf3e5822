//! Measure perception on labelled clips: the paper's Table I (question
//! triggers, silent misses, unnecessary questions, per-cue counts).

use super::config_or_default;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// A labels file: `[[clip]]` entries with path, label, onset_s, end_s.
    pub(crate) labels: PathBuf,
    /// Thresholds and model from this file (default: the built-in defaults).
    #[arg(long, value_name = "PATH")]
    pub(crate) config: Option<PathBuf>,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub(crate) json: bool,
    #[command(flatten)]
    pub(crate) cache: super::CacheArgs,
    /// Limits the figures must meet (TOML; flags below win over it).
    #[arg(long, value_name = "FILE")]
    pub(crate) thresholds: Option<PathBuf>,
    #[command(flatten)]
    pub(crate) limits: crate::eval::Thresholds,
}

pub(crate) fn run(args: Args) -> anyhow::Result<ExitCode> {
    let Args {
        labels,
        config,
        json,
        cache,
        thresholds,
        limits,
    } = args;
    use crate::eval::{self, Thresholds};
    let cfg = config_or_default(config.as_deref())?;
    let from_file = match &thresholds {
        Some(p) => Thresholds::load(p)?,
        None => Thresholds::default(),
    };
    let cache = cache.dir();
    let report = eval::run(
        &eval::Options {
            labels,
            config: cfg,
            cache,
            thresholds: limits.or(from_file),
        },
        |line| eprintln!("{line}"),
    )?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", eval::render(&report.clips, &report.totals));
        print!("{}", eval::render_paths(&report.by_path, &report.totals));
    }
    for f in &report.failures {
        eprintln!("nuni eval: below threshold: {f}");
    }
    Ok(if report.failures.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}
