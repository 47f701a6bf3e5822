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
    /// The kernel's boot clock and the boot it counts from: what a stored
    /// age is measured on across a restart ([`Stamp::since`]).
    fn boot(&self) -> Boot;
    /// Both readings, as a moment is stored.
    fn stamp(&self) -> Stamp {
        Stamp {
            wall: self.now(),
            boot: self.boot(),
        }
    }
}

/// A reading of the boot clock (`CLOCK_BOOTTIME`: it never steps, and it
/// counts a suspend) with the id of the boot it belongs to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Boot {
    /// `/proc/sys/kernel/random/boot_id`; empty where it cannot be read.
    pub id: String,
    pub since: Duration,
}

/// A moment as the outbox stores it: the wall clock for people, the boot
/// clock for measuring the time since.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Stamp {
    pub wall: DateTime<Utc>,
    pub boot: Boot,
}

impl Stamp {
    /// The boot clock's reading in milliseconds, as stored.
    pub fn boot_ms(&self) -> i64 {
        i64::try_from(self.boot.since.as_millis()).unwrap_or(i64::MAX)
    }

    /// Time from a stored moment (`wall_ms`, and the boot id and boot
    /// clock then, where stored) to this one. Within one boot it is the
    /// boot clock's difference: exact, whatever the wall clock was stepped
    /// by meanwhile (NTP setting a board without an RTC battery by days
    /// or years). Across a reboot, only this boot's own time counts: the
    /// rest of the last boot and the time the power was off can only be
    /// read off the wall clock, which is the clock a board without a
    /// battery gets wrong, and an alert delivered late is better than one
    /// expired by a clock error. A row stored before boot stamps existed
    /// falls back to the wall clock, never negative.
    pub fn since(&self, wall_ms: i64, boot: Option<(&str, i64)>) -> Duration {
        let ms = match boot {
            Some((id, at)) if !id.is_empty() && id == self.boot.id => {
                self.boot_ms().saturating_sub(at)
            }
            Some((id, _)) if !id.is_empty() && !self.boot.id.is_empty() => self.boot_ms(),
            _ => self.wall.timestamp_millis().saturating_sub(wall_ms),
        };
        Duration::from_millis(ms.max(0) as u64)
    }
}

/// The running kernel's boot id, read once.
fn boot_id() -> &'static str {
    static ID: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    ID.get_or_init(|| {
        std::fs::read_to_string("/proc/sys/kernel/random/boot_id")
            .map(|s| s.trim().to_owned())
            .unwrap_or_default()
    })
}

/// `CLOCK_BOOTTIME` now.
fn boot_time() -> Duration {
    let ts = rustix::time::clock_gettime(rustix::time::ClockId::Boottime);
    Duration::new(
        ts.tv_sec.max(0) as u64,
        ts.tv_nsec.clamp(0, 999_999_999) as u32,
    )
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

    fn boot(&self) -> Boot {
        Boot {
            id: boot_id().to_owned(),
            since: boot_time(),
        }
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

    /// Tokio's time is this clock's boot: paused, it stands still too.
    fn boot(&self) -> Boot {
        Boot {
            id: "tokio".into(),
            since: self.mono(),
        }
    }
}

#[cfg(any(test, feature = "internals"))]
#[derive(Debug, Clone, Copy)]
struct Reading {
    wall: DateTime<Utc>,
    mono: Duration,
    /// The boot clock: `mono` plus where it stood when this clock began.
    boot: Duration,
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
        ManualClock::in_boot(start, Duration::ZERO)
    }

    /// A clock of a process started later in the same boot: the boot
    /// clock reads `boot` at its start (a restart `boot` after the last
    /// process began, say), the wall clock `start`.
    pub fn in_boot(start: DateTime<Utc>, boot: Duration) -> ManualClock {
        ManualClock {
            now: Arc::new(
                watch::channel(Reading {
                    wall: start,
                    mono: Duration::ZERO,
                    boot,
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
            r.boot = r.boot.saturating_add(by);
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

    /// One boot, as long as the clock: `advance` moves it, `step_wall`
    /// does not.
    fn boot(&self) -> Boot {
        Boot {
            id: "manual".into(),
            since: self.now.borrow().boot,
        }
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

    #[test]
    fn time_since_a_stored_moment_is_the_boot_clocks_whatever_the_wall_clock_did() {
        let wall = DateTime::from_timestamp(1_800_000_000, 0).unwrap();
        let at = |wall: DateTime<Utc>, id: &str, s: u64| Stamp {
            wall,
            boot: Boot {
                id: id.into(),
                since: Duration::from_secs(s),
            },
        };
        let stored = at(wall, "a", 100);
        let from = |now: &Stamp| {
            now.since(
                stored.wall.timestamp_millis(),
                Some((&stored.boot.id, stored.boot_ms())),
            )
        };
        let three_days = chrono::Duration::days(3);
        // The same boot: 30 s, stepped three days ahead or a day back.
        for w in [
            wall + chrono::Duration::seconds(30),
            wall + three_days,
            wall - chrono::Duration::days(1),
        ] {
            assert_eq!(from(&at(w, "a", 130)), Duration::from_secs(30), "{w}");
        }
        // Another boot: only its own 20 s, whatever the wall says.
        assert_eq!(
            from(&at(wall + three_days, "b", 20)),
            Duration::from_secs(20)
        );
        // Stored before boot stamps: the wall clock's, never negative.
        let old = |now: &Stamp| now.since(wall.timestamp_millis(), None);
        assert_eq!(
            old(&at(wall + chrono::Duration::seconds(9), "a", 1)),
            Duration::from_secs(9)
        );
        assert_eq!(old(&at(wall - three_days, "a", 1)), Duration::ZERO);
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
