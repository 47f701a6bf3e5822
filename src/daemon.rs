//! `nuni run`: wires the controller driver to its edges, tells systemd when
//! it is ready and still alive, and shuts down cleanly on SIGINT/SIGTERM.
//!
//! Task ownership (see ARCHITECTURE.md): the driver task owns the
//! controller; the dispatcher task owns every action after it leaves the
//! controller; the script task (if any) only sends events; this function
//! owns the shutdown token and the systemd conversation.

use crate::alert::sender::{self, Counters, Policy, Sender, Target};
use crate::alert::{self, Outbox};
use crate::clock::SystemClock;
use crate::config::{Config, Secrets};
use crate::controller::driver::{self, DriverHandle, Output, SystemWall};
use crate::controller::{Action, Event, RecordKind};
use crate::records;
use crate::store::{Store, offload};
use anyhow::Context as _;
use sd_notify::NotifyState;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::{Notify, mpsc};
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;
use tracing::{debug, error, info, warn};

pub struct RunOptions {
    pub config: Config,
    /// What perception watches, when a source is configured.
    pub input: Option<Input>,
    pub secrets: Secrets,
    pub state_dir: PathBuf,
    /// Events to replay from daemon start (the demo, or `--events`).
    pub script: Vec<(Duration, Event)>,
    /// Printed once at start so nobody mistakes a demo for monitoring.
    pub mode: String,
}

/// Where perception's poses come from.
pub enum Input {
    /// A camera stream or video: decoded, then the pose model.
    Camera {
        source: crate::source::Settings,
        model: Box<crate::perception::yolo::PoseModel>,
        pipeline: crate::perception::pipeline::Pipeline,
    },
    /// A keypoints JSONL file (demos, tests): poses at their recorded times.
    Keypoints {
        frames: Vec<crate::perception::pose::PoseFrame>,
        pipeline: crate::perception::pipeline::Pipeline,
    },
}

pub async fn run(opts: RunOptions) -> anyhow::Result<()> {
    // No outbox, no monitoring: an alert that cannot be kept must not be
    // promised (see ARCHITECTURE.md, "When the outbox is broken").
    let store = Store::open_in(&opts.state_dir)?;
    info!(database = %store.path().display(), "outbox ready");
    let closed = store
        .call(|c| records::close_dangling(c, chrono::Utc::now()))
        .await?;
    if closed > 0 {
        warn!(
            episodes = closed,
            "closed episodes left open by the previous run"
        );
    }
    let targets = Target::from_config(&opts.config.alerts, &opts.secrets.webhooks)?;
    if targets.is_empty() {
        warn!(
            "no alert targets configured ([[alerts.webhook]]): alerts are recorded but reach nobody"
        );
    }
    let policy = Policy::from_config(&opts.config.alerts);
    let outbox = Outbox::new(store.clone());
    let wake = Arc::new(Notify::new());
    let counters = Arc::new(Counters::default());
    let sender_stop = CancellationToken::new();
    let sender_task = tokio::spawn(
        Sender {
            outbox: outbox.clone(),
            targets: targets.clone(),
            policy,
            clock: Arc::new(SystemClock),
            wake: wake.clone(),
            counters: counters.clone(),
        }
        .run(sender_stop.clone()),
    );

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

    let metrics = Arc::new(crate::metrics::Metrics::default());
    let stop_perception = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let (source, perception) = match opts.input {
        Some(Input::Camera {
            source,
            model,
            pipeline,
        }) => {
            let shown = crate::source::url::redact(&source.url);
            let src = crate::source::Source::spawn(source)?;
            info!(url = %shown, "camera source started");
            let (slot, h, stop, m) = (
                src.frames(),
                handle.clone(),
                stop_perception.clone(),
                metrics.clone(),
            );
            let t = std::thread::Builder::new()
                .name("nuni-perception".into())
                .spawn(move || {
                    crate::perception::run::run_on_frames(slot, *model, pipeline, h, stop, m)
                })
                .context("cannot start the perception thread")?;
            (Some(src), Some(t))
        }
        Some(Input::Keypoints { frames, pipeline }) => {
            info!(frames = frames.len(), "keypoints source started");
            let (h, stop) = (handle.clone(), stop_perception.clone());
            let t = std::thread::Builder::new()
                .name("nuni-perception".into())
                .spawn(move || crate::perception::run::run_on_jsonl(frames, pipeline, h, stop))
                .context("cannot start the perception thread")?;
            (None, Some(t))
        }
        None => {
            info!("no camera source configured (source.url is empty)");
            (None, None)
        }
    };

    let (camera, camera_health) = match crate::camera::ptz::Ptz::from_config(
        &opts.config.camera,
        opts.secrets.camera_password.as_ref().map(|s| s.expose()),
    )? {
        Some(ptz) => {
            let health = Arc::new(crate::camera::executor::CameraHealth::default());
            let (tx, _task) = crate::camera::executor::spawn(
                ptz,
                crate::camera::executor::Recipes::from_config(&opts.config.camera),
                health.clone(),
                metrics.clone(),
            );
            // Start toward the room; this also lifts a lens mask left on by
            // a previous run, which would otherwise blind the monitor until
            // someone was seen (never, behind a mask).
            tx.send(crate::controller::Behaviour::Ambient);
            info!(backend = ?opts.config.camera.backend, "camera actuation on");
            (Some(tx), Some(health))
        }
        None => (None, None),
    };

    let api_addr: std::net::SocketAddr = opts.config.api.listen.parse().context("api.listen")?;
    let api_ctx = crate::api::Context {
        handle: handle.clone(),
        token: opts.secrets.api_token.clone(),
        outbox: Some(outbox.clone()),
        sender: Some(counters.clone()),
        source: source.as_ref().map(|s| s.stats()),
        metrics: Some(metrics.clone()),
        camera: camera_health,
    };
    let (bound, api_task) = crate::api::serve(api_addr, api_ctx, shutdown.clone()).await?;
    info!(address = %bound, "local API listening");

    let edges = Edges {
        speech: opts
            .config
            .display
            .speech
            .then(|| opts.config.display.speech_command.clone()),
        metrics: metrics.clone(),
        outbox,
        wake,
        targets,
        policy,
        device: opts.config.daemon.device_name.clone(),
        room: opts.config.daemon.room.clone(),
        camera,
    };
    let dispatcher = tokio::spawn(dispatch(outputs, edges));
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
    // Perception first: no new cue after the decision to stop.
    stop_perception.store(true, std::sync::atomic::Ordering::Relaxed);
    let stopped = tokio::task::spawn_blocking(move || {
        let src = source.map(|s| s.stop());
        if let Some(t) = perception {
            let _ = t.join();
        }
        src
    })
    .await;
    if let Ok(Some(Err(e))) = stopped {
        warn!(error = %e, "camera source had failed");
    }
    drop(handle);
    // The driver drains what was queued; then its output channel closes and
    // the dispatcher finishes the rest.
    let controller = task.await.context("controller task failed")?;
    dispatcher.await.context("dispatcher task failed")?;
    sender_stop.cancel();
    let _ = sender_task.await;
    // Event streams end when the controller does; do not wait forever on
    // a client that never reads.
    let _ = tokio::time::timeout(Duration::from_secs(3), api_task).await;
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

/// What the dispatcher hands actions to.
struct Edges {
    /// The speech program and its arguments, when speech is on.
    speech: Option<Vec<String>>,
    metrics: Arc<crate::metrics::Metrics>,
    outbox: Outbox,
    wake: Arc<Notify>,
    targets: Vec<Target>,
    policy: Policy,
    device: String,
    room: String,
    /// The behaviour executor's slot; `None` for a fixed camera.
    camera: Option<crate::camera::executor::BehaviourTx>,
}

impl Edges {
    fn count(&self, action: &Action) {
        use std::sync::atomic::Ordering::Relaxed;
        let m = &self.metrics;
        match action {
            Action::Transition { to, .. } => m.transition(*to),
            Action::ShowPrompt {
                accepts_response: false,
                ..
            } => {
                m.prompts.fetch_add(1, Relaxed);
            }
            Action::PublishAlert { .. } => {
                m.alerts.fetch_add(1, Relaxed);
            }
            Action::Record { record } => match &record.kind {
                RecordKind::ResponseAccepted { source, .. } => m.response(*source),
                RecordKind::DuplicateSuppressed { .. } => {
                    m.duplicates_suppressed.fetch_add(1, Relaxed);
                }
                _ => {}
            },
            _ => {}
        }
    }

    /// Commits the alert before the dispatcher looks at the next action.
    async fn alert(&self, out: &Output, alert: &crate::controller::Alert) {
        let payload = alert::body(alert, &self.device, &self.room);
        warn!(alert_id = %alert.alert_id, cue = %alert.cue, path = %alert.path, %payload, "ALERT: unresolved distress");
        let names: Vec<String> = self.targets.iter().map(|t| t.name.clone()).collect();
        let (ob, a, body) = (self.outbox.clone(), alert.clone(), payload.clone());
        let committed = offload(move || ob.commit(&a, &body, &names, chrono::Utc::now())).await;
        let elapsed_ms = out.instant.elapsed().as_secs_f64() * 1000.0;
        match committed {
            Ok(_) => {
                info!(alert_id = %alert.alert_id, decision_to_commit_ms = elapsed_ms, "alert committed to the outbox");
                self.wake.notify_one();
            }
            Err(e) => {
                // The disk failed under us. Do not drop the alert: send it
                // from memory, retrying, while the log shouts.
                error!(alert_id = %alert.alert_id, error = %e, "cannot commit the alert; delivering it from memory without persistence");
                for t in self.targets.clone() {
                    let (id, body, policy) = (alert.alert_id.clone(), payload.clone(), self.policy);
                    tokio::spawn(sender::deliver_unpersisted(t, id, body, policy));
                }
            }
        }
    }

    /// Speaks in a child process that nobody waits for: a slow or missing
    /// speech engine never holds up the next action.
    fn speak(&self, text: &str) {
        let Some(cmd) = &self.speech else { return };
        let Some((prog, args)) = cmd.split_first() else {
            return;
        };
        match tokio::process::Command::new(prog)
            .args(args)
            .arg(text)
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .kill_on_drop(false)
            .spawn()
        {
            Ok(mut child) => {
                tokio::spawn(async move {
                    let _ = child.wait().await;
                });
            }
            Err(e) => warn!(program = %prog, error = %e, "cannot speak the prompt"),
        }
    }

    async fn record(&self, record: &crate::controller::Record) {
        let r = record.clone();
        if let Err(e) = self
            .outbox
            .store()
            .call(move |c| records::apply(c, &r))
            .await
        {
            // Records are the nightly log, not the safety path: log and go on.
            error!(error = %e, "cannot store an episode record");
        }
    }
}

/// The edge for actions, taken strictly in order: an alert is committed to
/// the outbox before the next action is even looked at. The display and
/// camera subscribe here as they arrive.
async fn dispatch(mut outputs: mpsc::UnboundedReceiver<Output>, edges: Edges) {
    while let Some(out) = outputs.recv().await {
        edges.count(&out.action);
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
            Action::Speak { text } => edges.speak(text),
            Action::Behave { behaviour } => {
                debug!(?behaviour, "behaviour");
                if let Some(c) = &edges.camera {
                    c.send(*behaviour);
                }
            }
            Action::PublishAlert { alert } => edges.alert(&out, alert).await,
            Action::Record { record } => {
                edges.record(record).await;
                log_record(record);
            }
        }
    }
}

fn log_record(record: &crate::controller::Record) {
    match &record.kind {
        RecordKind::DuplicateSuppressed { duplicate_of } => {
            info!(duplicate_of = %duplicate_of, "duplicate alert suppressed");
        }
        RecordKind::ResponseAccepted {
            source, latency_ms, ..
        } => info!(?source, latency_ms, "answer accepted"),
        kind => debug!(?kind, episode = record.episode.map(|e| e.0), "record"),
    }
}
