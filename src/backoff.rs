//! Exponential backoff with "equal jitter", shared by every retry loop
//! (alert deliveries, camera stream reconnects): `initial` doubling up to
//! `max`, then a uniformly random half of it, so that many devices behind
//! one flaky server do not retry in lockstep.

use std::time::Duration;

/// How long a connection must hold before its backoff starts over: one
/// that a server accepts and drops at once must not reset it, or the retry
/// loop asks twice a second for ever (the ntfy stream, the MQTT link).
pub const STABLE: Duration = Duration::from_secs(60);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Backoff {
    pub initial: Duration,
    pub max: Duration,
}

impl Backoff {
    /// The wait after the `failures`-th consecutive failure (1-based).
    /// `jitter` is in `[0, 1)`; the result lies in `[base / 2, base]`.
    pub fn delay(&self, failures: u32, jitter: f64) -> Duration {
        let exp = failures.saturating_sub(1).min(30);
        let base = self.initial.saturating_mul(1 << exp).min(self.max);
        base / 2 + base.mul_f64(jitter.clamp(0.0, 1.0) / 2.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn doubles_to_the_cap_and_stays_within_half_and_full() {
        let b = Backoff {
            initial: Duration::from_millis(500),
            max: Duration::from_secs(10),
        };
        assert_eq!(b.delay(1, 0.0), Duration::from_millis(250));
        assert_eq!(b.delay(2, 0.0), Duration::from_millis(500));
        assert_eq!(b.delay(3, 0.5), Duration::from_millis(1500));
        assert_eq!(b.delay(6, 1.0), Duration::from_secs(10));
        assert_eq!(b.delay(60, 0.0), Duration::from_secs(5));
        assert_eq!(b.delay(0, 0.0), Duration::from_millis(250));
    }
}
