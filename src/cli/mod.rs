//! The command line: the subcommands, one module each (its arguments,
//! `Args`, and what it does, `run`). `main.rs` parses and hands the result
//! to [`run`]; here logging starts, the subcommand runs and typed errors
//! become messages and exit codes.

mod alerts;
mod annotate;
mod camera;
mod check_config;
mod common;
mod discover;
mod eval;
mod extract;
mod hear;
mod probe_source;
mod replay;
mod report;
mod run;
mod setup;
mod trials;

use crate::config::{self, ConfigError};
use crate::logging::LogFormat;
use crate::store::StoreError;
use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Debug, Parser)]
#[command(
    name = "nuni",
    version,
    about = "Question-first bedside monitor: asks before it alerts"
)]
pub struct Cli {
    /// Log line format: human (default) or json (for journald or a collector).
    #[arg(long, global = true, value_enum, default_value = "human")]
    pub(crate) log_format: LogFormat,
    /// Log filter in RUST_LOG syntax, e.g. "info" or "nuni=debug". Overrides RUST_LOG.
    #[arg(long, global = true, value_name = "FILTER")]
    pub(crate) log: Option<String>,
    #[command(subcommand)]
    pub(crate) command: Command,
}

#[derive(Debug, Subcommand)]
pub(crate) enum Command {
    /// Run the daemon. Without --config it runs the embedded demo.
    Run(run::Args),
    /// Validate a configuration file and its secrets; exit 78 if invalid.
    CheckConfig(check_config::Args),
    /// Open a camera stream (or file) once and say what it is: codec, size,
    /// frame rate, time to the first frame.
    ProbeSource(probe_source::Args),
    /// Run the pose model over a video: keypoints JSONL (SPEC §6), one line per frame.
    Extract(extract::Args),
    /// What the configured voice recogniser makes of recordings, each heard
    /// as one answer: help, okay or speech, and the words.
    Hear(hear::Args),
    /// Measure perception on labelled clips: the paper's Table I (question
    /// triggers, silent misses, unnecessary questions, per-cue counts).
    Eval(eval::Args),
    /// Draw what nuni saw onto a video: every person's box and skeleton (the
    /// main person highlighted), the confirmed cues and the controller's
    /// state as captions. H.264.
    Annotate(annotate::Args),
    /// Run the cue pipeline over keypoints JSONL: confirmed cues as JSONL on stdout.
    Replay(replay::Args),
    /// List recent alerts and their delivery state per target.
    Alerts(alerts::Args),
    /// Summarise episodes per night: stand-downs, alerts, answer latency, cues.
    Report(report::Args),
    /// Talk to the configured pan-tilt camera: probe it, move it, privacy, presets.
    Camera(camera::Args),
    /// Find the cameras on the local network (ONVIF WS-Discovery).
    Discover(discover::Args),
    /// The guided first run, in a browser: the camera, the room; writes
    /// /etc/nuni and starts the service.
    Setup(setup::Args),
    /// Run the paper's 13 controller trials (Table III) on the real clock.
    Trials(trials::Args),
}

/// Start logging, run the subcommand, and turn its error into a message and
/// an exit code (2 when logging cannot start: a bad `--log` filter is bad
/// usage).
pub fn run(cli: Cli) -> ExitCode {
    if let Err(e) = crate::logging::init(cli.log_format, cli.log.as_deref()) {
        eprintln!("nuni: {e}");
        return ExitCode::from(2);
    }
    match dispatch(cli.command) {
        Ok(code) => code,
        Err(e) => failed(&e),
    }
}

fn dispatch(command: Command) -> anyhow::Result<ExitCode> {
    match command {
        Command::Run(a) => run::run(a),
        Command::CheckConfig(a) => check_config::run(a),
        Command::ProbeSource(a) => probe_source::run(a),
        Command::Extract(a) => extract::run(a),
        Command::Hear(a) => hear::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Annotate(a) => annotate::run(a),
        Command::Replay(a) => replay::run(a),
        Command::Alerts(a) => alerts::run(a),
        Command::Report(a) => report::run(a),
        Command::Camera(a) => camera::run(a),
        Command::Discover(a) => discover::run(a),
        Command::Setup(a) => setup::run(a),
        Command::Trials(a) => trials::run(a),
    }
}

/// `sysexits.h` EX_IOERR: the state directory or database is unusable.
const EXIT_IOERR: u8 = 74;

/// Writes to stderr, and loses the line if stderr is gone (`eprintln!`
/// panics then, and the exit code would be a panic's).
fn say(line: std::fmt::Arguments<'_>) {
    use std::io::Write as _;
    let _ = writeln!(std::io::stderr(), "{line}");
}

/// What a failed command prints, and its exit code: 78 for an invalid
/// configuration (each problem on its own line, as `check-config` prints
/// them), 74 for an unusable or already used state directory or database, 1 for the rest.
fn failed(e: &anyhow::Error) -> ExitCode {
    if let Some(ce) = e.downcast_ref::<ConfigError>() {
        say(format_args!("{ce}"));
        return ExitCode::from(config::EXIT_CONFIG as u8);
    }
    if let Some(se) = e.downcast_ref::<StoreError>() {
        say(format_args!("nuni: {se}"));
        return ExitCode::from(EXIT_IOERR);
    }
    if let Some(le) = e.downcast_ref::<crate::lock::LockError>() {
        say(format_args!("nuni: {le}"));
        return ExitCode::from(EXIT_IOERR);
    }
    say(format_args!("nuni: {e:#}"));
    ExitCode::FAILURE
}
