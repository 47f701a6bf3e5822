//! The thin tokio shell around the pure [`Controller`].
//!
//! It owns the controller, feeds it events from one channel, turns
//! [`Controller::next_deadline`] into a single `sleep_until`, and hands every
//! action out, stamped, on an unbounded channel. Unbounded on purpose: the
//! controller must never wait for a slow edge (camera, display, network),
//! and an episode produces a few dozen actions at most, so the queue is
//! bounded by behaviour rather than by capacity.
//!
//! All time comes from one [`crate::clock::Clock`]: its monotonic reading for every
//! deadline, its wall reading for every stamp. The system clock follows
//! `tokio::time`, so `tokio::time::pause()` makes every test exact; a
//! [`crate::clock::ManualClock`] moves only when told.

use super::{Action, Controller, ControllerConfig, Event, Mono, Now, View};
use crate::clock::SharedClock;
use chrono::{DateTime, Utc};
use tokio::sync::{mpsc, oneshot, watch};
use tokio::task::JoinHandle;
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;

/// One action as it left the controller.
#[derive(Debug, Clone)]
pub struct Output {
    /// The same moment as an instant, for measuring how long edges take.
    pub instant: Instant,
    pub wall: DateTime<Utc>,
    pub action: Action,
}

enum Input {
    Event(Event),
    Ping(oneshot::Sender<()>),
}

#[derive(Debug, thiserror::Error)]
pub enum DriverError {
    #[error("the controller has stopped")]
    Stopped,
}

/// The way in: cheap to clone, one per producer.
#[derive(Debug, Clone)]
pub struct DriverHandle {
    tx: mpsc::Sender<Input>,
    view: watch::Receiver<View>,
}

impl DriverHandle {
    /// Queues an event. Waits only if 1024 events are already queued, which
    /// means the controller task is wedged; producers treat that as fatal.
    pub async fn send(&self, event: Event) -> Result<(), DriverError> {
        self.tx
            .send(Input::Event(event))
            .await
            .map_err(|_| DriverError::Stopped)
    }

    /// Queues an event from a plain thread (perception runs on one).
    pub fn send_blocking(&self, event: Event) -> Result<(), DriverError> {
        self.tx
            .blocking_send(Input::Event(event))
            .map_err(|_| DriverError::Stopped)
    }

    /// Round trip through the controller task: proves it is still turning
    /// (the systemd watchdog is fed only when this answers).
    pub async fn ping(&self) -> Result<(), DriverError> {
        let (tx, rx) = oneshot::channel();
        self.tx
            .send(Input::Ping(tx))
            .await
            .map_err(|_| DriverError::Stopped)?;
        rx.await.map_err(|_| DriverError::Stopped)
    }

    /// The latest state, prompt and episode, for the display and the API.
    pub fn view(&self) -> watch::Receiver<View> {
        self.view.clone()
    }
}

/// A handle with no controller behind it: what is sent waits here, for a
/// test of an edge that sends events (perception) to read.
#[cfg(test)]
pub(crate) struct Detached {
    rx: mpsc::Receiver<Input>,
    view: watch::Sender<View>,
}

#[cfg(test)]
impl Detached {
    pub(crate) fn new() -> (DriverHandle, Detached) {
        let (tx, rx) = mpsc::channel(1024);
        let now = Now {
            mono: Mono::ZERO,
            wall: DateTime::<Utc>::UNIX_EPOCH,
        };
        let view = Controller::new(ControllerConfig::default(), now, 1).view();
        let (view_tx, view) = watch::channel(view);
        (DriverHandle { tx, view }, Detached { rx, view: view_tx })
    }

    /// The controller's state as the edges see it (`DriverHandle::view`).
    pub(crate) fn set_state(&self, state: super::State) {
        self.view.send_modify(|v| v.state = state);
    }

    /// The events sent so far.
    pub(crate) fn events(&mut self) -> Vec<Event> {
        std::iter::from_fn(|| self.rx.try_recv().ok())
            .filter_map(|i| match i {
                Input::Event(e) => Some(e),
                Input::Ping(_) => None,
            })
            .collect()
    }
}

#[derive(Debug)]
pub struct Spawned {
    pub handle: DriverHandle,
    pub outputs: mpsc::UnboundedReceiver<Output>,
    pub task: JoinHandle<Controller>,
}

/// Starts the controller task. It runs until `shutdown` is cancelled (then
/// it drains what was already queued, so an answer sent just before a
/// SIGTERM is not lost) or every handle is dropped. The task returns the
/// controller so callers can inspect its final state.
pub fn spawn(
    cfg: ControllerConfig,
    clock: SharedClock,
    first_episode: u64,
    shutdown: CancellationToken,
) -> Spawned {
    let origin = clock.mono();
    let now = Now {
        mono: Mono::ZERO,
        wall: clock.now(),
    };
    let controller = Controller::new(cfg, now, first_episode);
    let (tx, rx) = mpsc::channel(1024);
    let (out_tx, outputs) = mpsc::unbounded_channel();
    let (view_tx, view) = watch::channel(controller.view());
    let driver = Driver {
        controller,
        origin,
        clock,
        rx,
        out: out_tx,
        view: view_tx,
    };
    let task = tokio::spawn(driver.run(shutdown));
    Spawned {
        handle: DriverHandle { tx, view },
        outputs,
        task,
    }
}

struct Driver {
    controller: Controller,
    /// The clock's monotonic reading when the controller started: its zero.
    origin: Mono,
    clock: SharedClock,
    rx: mpsc::Receiver<Input>,
    out: mpsc::UnboundedSender<Output>,
    view: watch::Sender<View>,
}

impl Driver {
    async fn run(mut self, shutdown: CancellationToken) -> Controller {
        loop {
            let deadline = self
                .controller
                .next_deadline()
                .map(|d| self.clock.sleep_until(self.origin.saturating_add(d)));
            tokio::select! {
                // Deadlines first: a flood of events must never postpone an
                // escalation. The price is that an answer arriving in the
                // same millisecond as a window's end is too late, which is
                // what the window means anyway.
                biased;
                () = sleep_until_opt(deadline) => self.step(Event::DeadlineReached),
                input = self.rx.recv() => match input {
                    Some(input) => self.input(input),
                    None => break,
                },
                () = shutdown.cancelled() => {
                    while let Ok(input) = self.rx.try_recv() {
                        self.input(input);
                    }
                    break;
                }
            }
        }
        self.controller
    }

    fn input(&mut self, input: Input) {
        match input {
            Input::Event(event) => self.step(event),
            Input::Ping(reply) => {
                let _ = reply.send(());
            }
        }
    }

    fn step(&mut self, event: Event) {
        let instant = Instant::now();
        let mono = self.clock.mono().saturating_sub(self.origin);
        let wall = self.clock.now();
        let actions = self.controller.handle(Now { mono, wall }, event);
        if actions.is_empty() {
            return;
        }
        for action in actions {
            // Nobody listening is not the controller's problem.
            let _ = self.out.send(Output {
                instant,
                wall,
                action,
            });
        }
        self.view.send_replace(self.controller.view());
    }
}

async fn sleep_until_opt(deadline: Option<crate::clock::Sleep>) {
    match deadline {
        Some(d) => d.await,
        None => std::future::pending().await,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::ManualClock;
    use crate::controller::State;
    use crate::cue::{CuePath, DistressCue};
    use chrono::TimeZone;
    use std::sync::Arc;
    use std::time::Duration;

    #[tokio::test]
    async fn deadlines_follow_the_clocks_monotonic_time_not_its_wall() {
        let t0 = Utc.with_ymd_and_hms(2026, 12, 16, 3, 0, 0).unwrap();
        let clock = ManualClock::new(t0);
        let stop = CancellationToken::new();
        let d = spawn(
            ControllerConfig::default(),
            Arc::new(clock.clone()),
            1,
            stop.clone(),
        );
        let state = |h: &DriverHandle| h.view().borrow().state;
        d.handle
            .send(Event::Cue {
                cue: DistressCue::Headache,
                path: CuePath::Injected,
            })
            .await
            .unwrap();
        d.handle.ping().await.unwrap();
        assert_eq!(state(&d.handle), State::Ask1);
        // NTP steps the wall clock a day ahead: no deadline is due.
        clock.step_wall(t0 + chrono::Duration::days(1));
        d.handle.ping().await.unwrap();
        assert_eq!(state(&d.handle), State::Ask1);
        // 2.5 s of time passing is: the answer window opens.
        clock.advance(Duration::from_millis(2_499));
        d.handle.ping().await.unwrap();
        assert_eq!(state(&d.handle), State::Ask1);
        clock.advance(Duration::from_millis(1));
        d.handle.ping().await.unwrap();
        assert_eq!(state(&d.handle), State::Wait1);
        // Stamps are the clock's wall time.
        stop.cancel();
        let mut outputs = d.outputs;
        let first = outputs.recv().await.unwrap();
        assert_eq!(first.wall, t0);
    }
}
