//! Camera stream ingest: FFmpeg (libavformat/libavcodec/swscale through
//! `ffmpeg-next`) pulls an RTSP stream, a file, or anything libavformat
//! opens, decodes it on a thread of its own, converts each frame to packed
//! RGB at the perception size, and offers only the newest frame through a
//! [`Slot`].
//!
//! A live stream is reconnected forever, with backoff, on any error, on
//! end of stream, or when no frame arrived for `watchdog_s` (FFmpeg's
//! interrupt callback abandons a blocked read). One log line per outage
//! and one per recovery; the cause is classified.

mod audio;
mod cause;
mod decode;
mod frame;
mod probe;
mod settings;
mod stats;
pub mod url;

pub use cause::{Cause, SourceError};
pub use frame::Frame;
pub use probe::probe;
pub use settings::Settings;
pub use stats::Stats;
// What only the tests and benches name from here.
#[cfg(any(test, feature = "internals"))]
pub use {frame::fit, settings::Transport, stats::SourceCounters};

use decode::{Worker, init_ffmpeg};

use crate::slot::Slot;
use crate::supervise::{self, Watched};

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// A running source. Dropping it stops the thread.
#[derive(Debug)]
pub struct Source {
    slot: Arc<Slot<Frame>>,
    stats: Arc<Stats>,
    stop: Arc<AtomicBool>,
    thread: Option<Watched<Result<(), SourceError>>>,
}

impl Source {
    pub fn spawn(settings: Settings) -> Result<Source, SourceError> {
        init_ffmpeg();
        // Fail early on a password that cannot go into this URL.
        url::with_password(&settings.url, settings.password.as_deref())
            .map_err(SourceError::Password)?;
        let slot = Slot::new();
        let stats = Arc::new(Stats::default());
        stats.epoch();
        let stop = Arc::new(AtomicBool::new(false));
        let worker = Worker {
            settings,
            slot: slot.clone(),
            stats: stats.clone(),
            stop: stop.clone(),
            seq: 0,
        };
        let thread =
            supervise::spawn("nuni-source", move || worker.run()).map_err(SourceError::Thread)?;
        Ok(Source {
            slot,
            stats,
            stop,
            thread: Some(thread),
        })
    }

    pub fn frames(&self) -> Arc<Slot<Frame>> {
        self.slot.clone()
    }

    pub fn stats(&self) -> Arc<Stats> {
        self.stats.clone()
    }

    /// Frames replaced in the slot before anyone took them (tests).
    #[cfg(any(test, feature = "internals"))]
    pub fn dropped(&self) -> u64 {
        self.slot.dropped()
    }

    #[cfg(any(test, feature = "internals"))]
    pub fn is_finished(&self) -> bool {
        self.thread.as_ref().is_none_or(|t| t.is_finished())
    }

    /// Resolves when the source thread has ended (a file's end, an error, a
    /// stop, or a panic), with how.
    pub fn ended(&self) -> impl std::future::Future<Output = supervise::Exit> + Send + 'static {
        let ended = self.thread.as_ref().map(|t| t.ended());
        async move {
            match ended {
                Some(e) => e.await,
                None => supervise::Exit::Returned,
            }
        }
    }

    /// Stops the thread (abandoning any blocked read) and returns how the
    /// source ended: `Ok` for a file read to its end or a stop, the error
    /// for a file that could not be read or a panic.
    pub fn stop(mut self) -> Result<(), SourceError> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.take().map_or(Ok(()), joined)
    }

    /// Waits for a file source to end by itself.
    pub fn join(mut self) -> Result<(), SourceError> {
        self.thread.take().map_or(Ok(()), joined)
    }
}

impl Drop for Source {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn joined(t: Watched<Result<(), SourceError>>) -> Result<(), SourceError> {
    t.join().unwrap_or_else(|m| Err(SourceError::Panicked(m)))
}

#[cfg(test)]
mod tests {
    use super::cause::Retries;
    use super::*;
    use ffmpeg_next as ff;
    use std::time::Duration;

    fn ms(v: &[u64]) -> Vec<Duration> {
        v.iter().map(|m| Duration::from_millis(*m)).collect()
    }

    /// A camera's retries before any failure.
    fn fresh() -> Retries {
        Retries::new(&Settings::for_url("rtsp://cam/stream2"))
    }

    /// The waits after `n` failures in a row of `cause` at once, the jitter
    /// `jitter`.
    fn waits(r: &mut Retries, cause: &Cause, n: usize, jitter: f64) -> Vec<Duration> {
        (0..n)
            .map(|_| r.failed(cause, false, Duration::ZERO, jitter))
            .collect()
    }

    #[test]
    fn a_refused_login_backs_off_doubling_to_thirty_seconds() {
        let (mut r, auth) = (fresh(), Cause::AuthenticationFailed);
        let least = waits(&mut r, &auth, 8, 0.0);
        assert_eq!(
            least,
            ms(&[250, 500, 1_000, 2_000, 4_000, 8_000, 15_000, 15_000])
        );
        assert_eq!(
            r.failed(&auth, false, Duration::ZERO, 1.0),
            Duration::from_secs(30)
        );
    }

    #[test]
    fn a_camera_that_blinks_is_retried_within_reconnect_max() {
        let most = waits(&mut fresh(), &Cause::ConnectionRefused, 5, 1.0);
        assert_eq!(most, ms(&[500, 1_000, 1_000, 1_000, 1_000]));
    }

    #[test]
    fn only_a_connection_that_held_starts_the_backoff_over() {
        let s = Settings::for_url("rtsp://cam/stream2");
        let held = s.healthy_after;
        let mut r = Retries::new(&s);
        let auth = Cause::AuthenticationFailed;
        for _ in 0..4 {
            r.failed(&auth, false, Duration::ZERO, 0.0);
        }
        // Frames, but dropped at once: the backoff goes on.
        assert_eq!(
            r.failed(&Cause::Timeout, true, held / 2, 1.0),
            Duration::from_secs(1)
        );
        assert_eq!(r.failures, 5);
        // Up long enough: the next wait is the first one again.
        assert_eq!(r.failed(&auth, true, held, 0.0), Duration::from_millis(250));
        assert_eq!(r.failures, 1);
    }

    #[test]
    fn fit_keeps_aspect_and_never_upscales() {
        assert_eq!(fit(640, 360, 0, 0), (640, 360));
        assert_eq!(fit(640, 360, 320, 0), (320, 180));
        assert_eq!(fit(640, 360, 1280, 720), (640, 360));
        assert_eq!(fit(1920, 1080, 640, 640), (640, 360));
        assert_eq!(fit(768, 576, 0, 288), (384, 288));
    }

    #[test]
    fn causes_read_like_advice() {
        assert_eq!(
            Cause::of(&ff::Error::HttpUnauthorized, false),
            Cause::AuthenticationFailed
        );
        assert_eq!(
            Cause::of(&ff::Error::HttpNotFound, false),
            Cause::StreamNotFound
        );
        assert_eq!(
            Cause::of(
                &ff::Error::Other {
                    errno: libc::ECONNREFUSED
                },
                false
            ),
            Cause::ConnectionRefused
        );
        assert_eq!(Cause::of(&ff::Error::Exit, true), Cause::Timeout);
        assert!(
            Cause::AuthenticationFailed
                .to_string()
                .contains("user name and password")
        );
    }
}
