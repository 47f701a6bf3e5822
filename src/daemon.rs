//! `nuni run`: wires the controller driver to its edges, tells systemd when
//! it is ready and still alive, and shuts down cleanly on SIGINT/SIGTERM.
//!
//! Task ownership (see ARCHITECTURE.md): the driver task owns the
//! controller; the dispatcher task owns every action after it leaves the
//! controller; the script task (if any) only sends events; this function
//! owns the shutdown token and the systemd conversation.

use crate::config::Config;
use crate::controller::driver::{self, DriverHandle, Output, SystemWall};
use crate::controller::{Action, Event, RecordKind};
use anyhow::Context as _;
use sd_notify::NotifyState;
use std::time::Duration;
use tokio::sync::mpsc;
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;
use tracing::{debug, info, warn};

pub struct RunOptions {
    pub config: Config,
    /// Events to replay from daemon start (the demo, or `--events`).
    pub script: Vec<(Duration, Event)>,
    /// Printed once at start so nobody mistakes a demo for monitoring.
    pub mode: String,
}

pub async fn run(opts: RunOptions) -> anyhow::Result<()> {
    let shutdown = CancellationToken::new();
    spawn_signal_listener(shutdown.clone())?;

    let driver::Spawned {
        handle,
        outputs,
        task,
    } = driver::spawn(
        opts.config.controller_config(),
        std::sync::Arc::new(SystemWall),
        first_episode_id(),
        shutdown.clone(),
    );
    let dispatcher = tokio::spawn(dispatch(outputs));
    let script = (!opts.script.is_empty())
        .then(|| tokio::spawn(replay(handle.clone(), opts.script, shutdown.clone())));

    // Make sure the controller answers before telling systemd we are up.
    handle
        .ping()
        .await
        .context("the controller did not start")?;
    info!(mode = %opts.mode, state = %handle.view().borrow().state, "nuni is watching");
    notify(&[NotifyState::Ready, NotifyState::Status("watching")]);
    let watchdog = watchdog_interval()
        .map(|every| tokio::spawn(feed_watchdog(handle.clone(), every, shutdown.clone())));

    shutdown.cancelled().await;
    info!("shutting down");
    notify(&[NotifyState::Stopping, NotifyState::Status("shutting down")]);
    if let Some(w) = watchdog {
        w.abort();
    }
    if let Some(s) = script {
        s.abort();
    }
    drop(handle);
    // The driver drains what was queued; then its output channel closes and
    // the dispatcher finishes the rest.
    let controller = task.await.context("controller task failed")?;
    dispatcher.await.context("dispatcher task failed")?;
    info!(final_state = %controller.state(), "shutdown complete");
    Ok(())
}

/// Episode ids must not repeat across restarts; milliseconds since the epoch
/// at start-up are larger than any id a previous run could have reached
/// unless it ran thousands of episodes per millisecond.
fn first_episode_id() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(1)
}

fn spawn_signal_listener(shutdown: CancellationToken) -> anyhow::Result<()> {
    use tokio::signal::unix::{SignalKind, signal};
    let mut term = signal(SignalKind::terminate()).context("cannot listen for SIGTERM")?;
    let mut int = signal(SignalKind::interrupt()).context("cannot listen for SIGINT")?;
    tokio::spawn(async move {
        tokio::select! {
            _ = term.recv() => info!("SIGTERM received"),
            _ = int.recv() => info!("SIGINT received"),
        }
        shutdown.cancel();
    });
    Ok(())
}

fn notify(states: &[NotifyState<'_>]) {
    // Not under systemd: NOTIFY_SOCKET is unset and this is a no-op.
    if let Err(e) = sd_notify::notify(states) {
        warn!(error = %e, "cannot notify systemd");
    }
}

/// Half of `WatchdogSec`, as systemd recommends, or `None` without one.
fn watchdog_interval() -> Option<Duration> {
    let usec: u64 = std::env::var("WATCHDOG_USEC").ok()?.parse().ok()?;
    if let Ok(pid) = std::env::var("WATCHDOG_PID") {
        if pid.parse::<u32>().ok() != Some(std::process::id()) {
            return None;
        }
    }
    (usec > 0).then(|| Duration::from_micros(usec) / 2)
}

/// Pets the watchdog only while the controller still turns, so a wedged
/// controller gets the daemon restarted instead of silently not asking.
async fn feed_watchdog(handle: DriverHandle, every: Duration, shutdown: CancellationToken) {
    let mut tick = tokio::time::interval(every);
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            () = shutdown.cancelled() => return,
        }
        match tokio::time::timeout(every, handle.ping()).await {
            Ok(Ok(())) => notify(&[NotifyState::Watchdog]),
            _ => warn!("controller did not answer the watchdog ping; not feeding the watchdog"),
        }
    }
}

async fn replay(handle: DriverHandle, script: Vec<(Duration, Event)>, shutdown: CancellationToken) {
    let start = Instant::now();
    for (at, event) in script {
        tokio::select! {
            () = tokio::time::sleep_until(start + at) => {}
            () = shutdown.cancelled() => return,
        }
        debug!(?event, "script event");
        if handle.send(event).await.is_err() {
            return;
        }
    }
}

/// The edge for actions. Today it logs them; the display, camera, outbox and
/// records subscribe here as they arrive.
async fn dispatch(mut outputs: mpsc::UnboundedReceiver<Output>) {
    while let Some(out) = outputs.recv().await {
        match &out.action {
            Action::Transition {
                from, to, episode, ..
            } => {
                info!(from = %from, to = %to, episode = episode.map(|e| e.0), "state change");
            }
            Action::ShowPrompt {
                text,
                accepts_response,
                ..
            } => {
                if *accepts_response {
                    info!(prompt = %text, "answer window open");
                } else {
                    info!(prompt = %text, "prompt");
                }
            }
            Action::ClearPrompt => debug!("prompt cleared"),
            Action::Speak { text } => debug!(text = %text, "speak"),
            Action::Behave { behaviour } => debug!(?behaviour, "behaviour"),
            Action::PublishAlert { alert } => {
                let payload = serde_json::to_string(alert).unwrap_or_default();
                warn!(alert_id = %alert.alert_id, cue = %alert.cue, path = %alert.path, %payload, "ALERT: unresolved distress");
            }
            Action::Record { record } => match &record.kind {
                RecordKind::DuplicateSuppressed { duplicate_of } => {
                    info!(duplicate_of = %duplicate_of, "duplicate alert suppressed");
                }
                RecordKind::ResponseAccepted {
                    source, latency_ms, ..
                } => info!(?source, latency_ms, "answer accepted"),
                kind => debug!(?kind, episode = record.episode.map(|e| e.0), "record"),
            },
        }
    }
}
