//! The one clock abstraction, for the controller's driver, the alert
//! sender, the trials and every edge that schedules by time. Two readings,
//! because they answer different questions: `now()` is what a person or a
//! receiver reads (timestamps, signatures, display) and may be stepped at
//! any time (a Jetson without an RTC battery boots in 1970 until NTP steps
//! it); `mono()` only ever moves forward at the rate time passes, so every
//! wait and every age is measured on it. [`SystemClock`] is the real one,
//! [`TokioClock`] gives fixed stamps on tokio's (pausable) time, and tests
//! drive a [`ManualClock`], which can also step the wall clock alone.

use chrono::{DateTime, Utc};
use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::time::Duration;
#[cfg(any(test, feature = "internals"))]
use tokio::sync::watch;

pub type Sleep = Pin<Box<dyn Future<Output = ()> + Send>>;

pub trait Clock: Send + Sync + std::fmt::Debug + 'static {
    /// Wall-clock time: for timestamps only, never for waits or ages.
    fn now(&self) -> DateTime<Utc>;
    /// Time since an arbitrary origin of this process; never jumps.
    fn mono(&self) -> Duration;
    /// Resolves once `mono() >= at`.
    fn sleep_until(&self, at: Duration) -> Sleep;
}

/// The system's clocks: `Utc::now()`, and tokio's monotonic `Instant` from
/// this clock's creation (so `tokio::time::pause()` controls it in tests,
/// and each runtime's clock is read only by the clocks made in it).
#[derive(Debug, Clone, Copy)]
pub struct SystemClock {
    origin: tokio::time::Instant,
}

impl SystemClock {
    pub fn new() -> SystemClock {
        SystemClock {
            origin: tokio::time::Instant::now(),
        }
    }
}

impl Default for SystemClock {
    fn default() -> Self {
        SystemClock::new()
    }
}

impl Clock for SystemClock {
    fn now(&self) -> DateTime<Utc> {
        Utc::now()
    }

    fn mono(&self) -> Duration {
        self.origin.elapsed()
    }

    fn sleep_until(&self, at: Duration) -> Sleep {
        let deadline = self.origin.checked_add(at);
        Box::pin(async move {
            match deadline {
                Some(d) => tokio::time::sleep_until(d).await,
                None => std::future::pending().await,
            }
        })
    }
}

/// Tokio's clock (paused or not) with the wall clock reading `start` at
/// creation and moving with it: deterministic stamps for trials and tests
/// on paused time.
#[derive(Debug, Clone, Copy)]
pub struct TokioClock {
    /// The monotonic side is the system clock's.
    mono: SystemClock,
    start: DateTime<Utc>,
}

impl TokioClock {
    pub fn new(start: DateTime<Utc>) -> TokioClock {
        TokioClock {
            mono: SystemClock::new(),
            start,
        }
    }
}

impl Clock for TokioClock {
    fn now(&self) -> DateTime<Utc> {
        let elapsed = chrono::Duration::from_std(self.mono()).unwrap_or(chrono::Duration::MAX);
        self.start.checked_add_signed(elapsed).unwrap_or(self.start)
    }

    fn mono(&self) -> Duration {
        self.mono.mono()
    }

    fn sleep_until(&self, at: Duration) -> Sleep {
        self.mono.sleep_until(at)
    }
}

#[cfg(any(test, feature = "internals"))]
#[derive(Debug, Clone, Copy)]
struct Reading {
    wall: DateTime<Utc>,
    mono: Duration,
}

/// A clock that moves only when told to (tests).
#[cfg(any(test, feature = "internals"))]
#[derive(Debug, Clone)]
pub struct ManualClock {
    now: Arc<watch::Sender<Reading>>,
}

#[cfg(any(test, feature = "internals"))]
impl ManualClock {
    pub fn new(start: DateTime<Utc>) -> ManualClock {
        ManualClock {
            now: Arc::new(
                watch::channel(Reading {
                    wall: start,
                    mono: Duration::ZERO,
                })
                .0,
            ),
        }
    }

    /// Time passes: both readings move by `by`.
    pub fn advance(&self, by: Duration) {
        let wall_by = chrono::Duration::from_std(by).unwrap_or(chrono::Duration::MAX);
        self.now.send_modify(|r| {
            r.wall = r.wall.checked_add_signed(wall_by).unwrap_or(r.wall);
            r.mono = r.mono.saturating_add(by);
        });
    }

    /// Time passes until the wall clock reads `to` (nothing if it already
    /// reads later).
    pub fn set(&self, to: DateTime<Utc>) {
        let by = (to - self.now()).to_std().unwrap_or(Duration::ZERO);
        self.advance(by);
    }

    /// The wall clock is stepped (NTP, an operator) while no time passes.
    pub fn step_wall(&self, to: DateTime<Utc>) {
        self.now.send_modify(|r| r.wall = to);
    }
}

#[cfg(any(test, feature = "internals"))]
impl Clock for ManualClock {
    fn now(&self) -> DateTime<Utc> {
        self.now.borrow().wall
    }

    fn mono(&self) -> Duration {
        self.now.borrow().mono
    }

    fn sleep_until(&self, at: Duration) -> Sleep {
        let mut rx = self.now.subscribe();
        Box::pin(async move {
            // Err only if the clock is dropped: then nothing will ever wake
            // this sleeper, which is what "never" means.
            if rx.wait_for(|r| r.mono >= at).await.is_err() {
                std::future::pending::<()>().await;
            }
        })
    }
}

/// Either clock behind one type.
pub type SharedClock = Arc<dyn Clock>;

#[cfg(test)]
mod tests {
    use super::*;
    use chrono::TimeZone;

    fn poll(s: &mut Sleep) -> bool {
        let waker = std::task::Waker::noop();
        let mut cx = std::task::Context::from_waker(waker);
        s.as_mut().poll(&mut cx).is_ready()
    }

    #[tokio::test]
    async fn manual_sleepers_wake_only_when_time_reaches_them() {
        let t0 = Utc.with_ymd_and_hms(2026, 12, 13, 0, 0, 0).unwrap();
        let clock = ManualClock::new(t0);
        let mut sleep = clock.sleep_until(Duration::from_secs(10));
        assert!(!poll(&mut sleep));
        clock.advance(Duration::from_secs(9));
        assert!(!poll(&mut sleep));
        clock.set(t0 + chrono::Duration::seconds(10));
        assert!(poll(&mut sleep));
        assert_eq!(clock.now(), t0 + chrono::Duration::seconds(10));
        assert_eq!(clock.mono(), Duration::from_secs(10));
    }

    #[tokio::test]
    async fn a_wall_step_moves_no_monotonic_time() {
        let t0 = Utc.with_ymd_and_hms(2026, 12, 13, 0, 0, 0).unwrap();
        let clock = ManualClock::new(t0);
        let mut sleep = clock.sleep_until(Duration::from_secs(1));
        clock.step_wall(t0 + chrono::Duration::days(3));
        assert!(!poll(&mut sleep), "a step forward is not time passing");
        clock.step_wall(t0 - chrono::Duration::days(3));
        clock.set(t0 - chrono::Duration::days(4));
        assert_eq!(clock.mono(), Duration::ZERO, "set never goes back");
        clock.advance(Duration::from_secs(1));
        assert!(poll(&mut sleep));
    }

    #[tokio::test(start_paused = true)]
    async fn the_system_clock_sleeps_on_monotonic_time() {
        let c = SystemClock::new();
        let start = c.mono();
        c.sleep_until(start + Duration::from_secs(5)).await;
        assert!(c.mono() >= start + Duration::from_secs(5));
    }
}
