//! The login circuit breaker. Every login-phase request counts towards the
//! camera's own lockout (`max_time: 10`, then about 30 minutes blocked), so
//! a client that retries logins in a loop locks the installer out of the
//! Tapo app as well. Pure: time comes in as an argument.

use std::collections::VecDeque;
use std::time::Duration;

use tokio::time::Instant;

use crate::backoff::Backoff;

/// At most this many login-phase requests in any [`WINDOW`]: a first TPAP
/// login that needs its second passcode form (5, or 6 when discover does
/// not announce TPAP) plus one re-login (2), still under the camera's ten.
pub const BUDGET: usize = 8;
pub const WINDOW: Duration = Duration::from_secs(600);
/// After a refused login, wait this long (doubling) before another.
pub const AFTER_FAILURE: Backoff = Backoff {
    initial: Duration::from_secs(30),
    max: Duration::from_secs(1800),
};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// The camera said it is blocking logins; wait this long.
    LockedOut(Duration),
    /// We hold back to stay clear of the camera's lockout.
    Paused(Duration),
}

#[derive(Debug, Default)]
pub struct Breaker {
    sent: VecDeque<Instant>,
    failures: u32,
    not_before: Option<Instant>,
    locked_until: Option<Instant>,
}

impl Breaker {
    /// May one more login-phase request go out now? If so it is counted.
    pub fn permit(&mut self, now: Instant) -> Result<(), Refusal> {
        if let Some(t) = self.locked_until.filter(|t| *t > now) {
            return Err(Refusal::LockedOut(t - now));
        }
        if let Some(t) = self.not_before.filter(|t| *t > now) {
            return Err(Refusal::Paused(t - now));
        }
        while self
            .sent
            .front()
            .is_some_and(|t| now.duration_since(*t) >= WINDOW)
        {
            self.sent.pop_front();
        }
        if self.sent.len() >= BUDGET {
            let free_at = self.sent[0] + WINDOW;
            return Err(Refusal::Paused(free_at - now));
        }
        self.sent.push_back(now);
        Ok(())
    }

    /// The last permitted request never reached the camera (connection
    /// refused or unreachable): it does not count towards its lockout.
    pub fn refund(&mut self) {
        self.sent.pop_back();
    }

    /// A login that the camera refused (credentials, protocol).
    pub fn failed(&mut self, now: Instant) {
        self.failures += 1;
        // No jitter: one camera, one client; the delay should be predictable
        // for the person reading the log.
        self.not_before = Some(now + AFTER_FAILURE.delay(self.failures, 1.0));
    }

    pub fn locked_out(&mut self, now: Instant, secs: u64) {
        self.locked_until = Some(now + Duration::from_secs(secs));
    }

    pub fn succeeded(&mut self) {
        self.failures = 0;
        self.not_before = None;
        self.locked_until = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn budget_caps_requests_per_window_then_frees_up() {
        let t0 = Instant::now();
        let mut b = Breaker::default();
        for i in 0..BUDGET {
            assert_eq!(b.permit(t0 + Duration::from_secs(i as u64)), Ok(()));
        }
        let at = t0 + Duration::from_secs(100);
        assert_eq!(
            b.permit(at),
            Err(Refusal::Paused(WINDOW - Duration::from_secs(100)))
        );
        assert_eq!(b.permit(t0 + WINDOW), Ok(()));
    }

    #[test]
    fn failures_back_off_doubling_and_success_resets() {
        let t0 = Instant::now();
        let mut b = Breaker::default();
        b.failed(t0);
        assert_eq!(b.permit(t0), Err(Refusal::Paused(Duration::from_secs(30))));
        let t1 = t0 + Duration::from_secs(30);
        assert_eq!(b.permit(t1), Ok(()));
        b.failed(t1);
        assert_eq!(
            b.permit(t1 + Duration::from_secs(59)),
            Err(Refusal::Paused(Duration::from_secs(1)))
        );
        b.succeeded();
        assert_eq!(b.permit(t1 + Duration::from_secs(1)), Ok(()));
    }

    #[test]
    fn a_request_that_never_connected_is_refunded() {
        let t0 = Instant::now();
        let mut b = Breaker::default();
        for _ in 0..BUDGET * 3 {
            assert_eq!(b.permit(t0), Ok(()));
            b.refund();
        }
        assert_eq!(b.permit(t0), Ok(()));
    }

    #[test]
    fn a_lockout_is_honoured_to_the_second() {
        let t0 = Instant::now();
        let mut b = Breaker::default();
        b.locked_out(t0, 1685);
        assert_eq!(
            b.permit(t0 + Duration::from_secs(1000)),
            Err(Refusal::LockedOut(Duration::from_secs(685)))
        );
        assert_eq!(b.permit(t0 + Duration::from_secs(1685)), Ok(()));
    }
}
