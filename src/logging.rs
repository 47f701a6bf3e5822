//! Log set-up: human lines for a terminal, JSON for journald or a
//! collector; a `RUST_LOG`-style filter either way.

use tracing_subscriber::EnvFilter;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    Human,
    Json,
}

#[derive(Debug, thiserror::Error)]
#[error("invalid log filter {filter:?}: {reason}")]
pub struct FilterError {
    filter: String,
    reason: String,
}

/// `filter` wins over `RUST_LOG`; without either, `info`.
pub fn init(format: LogFormat, filter: Option<&str>) -> Result<(), FilterError> {
    let spec = filter
        .map(str::to_owned)
        .or_else(|| std::env::var("RUST_LOG").ok())
        .unwrap_or_else(|| "info".to_owned());
    let filter = EnvFilter::builder().parse(&spec).map_err(|e| FilterError {
        filter: spec.clone(),
        reason: e.to_string(),
    })?;
    use std::io::IsTerminal as _;
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr)
        // A log line that cannot be written (journald restarting, a closed
        // pipe) is lost, nothing more: the fallback report of that failure
        // is an `eprintln!`, which panics the task that logged (the signal
        // handler, so SIGTERM went unheeded).
        .log_internal_errors(false);
    // A second init (tests calling main twice) is harmless; ignore it.
    let _ = match format {
        LogFormat::Human => builder.try_init(),
        LogFormat::Json => builder
            .json()
            .flatten_event(true)
            .with_current_span(false)
            .try_init(),
    };
    Ok(())
}
