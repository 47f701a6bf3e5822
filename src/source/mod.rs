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

pub(crate) mod slot;
pub mod url;

use crate::backoff::Backoff;
use crate::metrics::{Counted, Registry};
use prometheus_client::metrics::counter::Counter;
use crate::config;
use crate::supervise::{self, Watched};
use ffmpeg_next as ff;
pub use slot::{RecvError, Slot};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, Once};
use std::time::{Duration, Instant};
use tracing::{debug, info, warn};

/// One decoded frame, packed RGB24, row-major, no padding.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Counts every frame decoded by this source, across reconnects.
    pub seq: u64,
    /// When the frame came out of the decoder (monotonic).
    pub captured: Instant,
    /// The stream's presentation timestamp, when it has one.
    pub pts: Option<Duration>,
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

impl Frame {
    /// A `w`×`h` frame whose pixel (x, y) is (x, y, seq) in R, G, B (each
    /// mod 256): every value says where it came from (tests, benches).
    #[cfg(any(test, feature = "internals"))]
    pub fn ramp(seq: u64, w: u32, h: u32) -> Frame {
        let mut rgb = Vec::with_capacity((w * h * 3) as usize);
        for y in 0..h {
            for x in 0..w {
                rgb.extend_from_slice(&[x as u8, y as u8, seq as u8]);
            }
        }
        Frame {
            seq,
            captured: Instant::now(),
            pts: None,
            width: w,
            height: h,
            rgb,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transport {
    Tcp,
    Udp,
}

/// Everything the source needs, resolved (password included; its `Debug`
/// leaves the password out and redacts the URL).
#[derive(Clone)]
pub struct Settings {
    pub url: String,
    pub password: Option<String>,
    pub transport: Transport,
    pub io_timeout: Duration,
    pub watchdog: Duration,
    /// 0 = the stream's own size. The aspect ratio is always kept.
    pub max_width: u32,
    pub max_height: u32,
    /// Files only: deliver frames at their timestamps, as a camera would.
    pub pace: bool,
    /// Wait for the consumer instead of dropping frames (offline
    /// extraction and benchmarks; never for a live camera).
    pub lossless: bool,
    pub decode_threads: usize,
    pub reconnect: Backoff,
    /// A connection that stayed up this long resets the backoff.
    pub healthy_after: Duration,
}

impl std::fmt::Debug for Settings {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Settings")
            .field("url", &url::redact(&self.url))
            .field("password", &self.password.as_ref().map(|_| "(set)"))
            .field("transport", &self.transport)
            .field("pace", &self.pace)
            .field("lossless", &self.lossless)
            .finish_non_exhaustive()
    }
}

impl Settings {
    pub fn from_config(c: &config::Source, password: Option<String>) -> Settings {
        let s = Duration::from_secs_f64;
        Settings {
            url: c.url.clone(),
            password,
            transport: match c.transport {
                config::RtspTransport::Tcp => Transport::Tcp,
                config::RtspTransport::Udp => Transport::Udp,
            },
            io_timeout: s(c.io_timeout_s),
            watchdog: s(c.watchdog_s),
            max_width: c.max_width,
            max_height: c.max_height,
            pace: c.pace,
            lossless: false,
            decode_threads: c.decode_threads as usize,
            reconnect: Backoff {
                initial: s(c.reconnect_initial_s),
                max: s(c.reconnect_max_s),
            },
            healthy_after: s(c.healthy_after_s),
        }
    }

    /// A source with defaults for `url` (probing, tests).
    pub fn for_url(url: &str) -> Settings {
        Settings::from_config(
            &config::Source {
                url: url.to_owned(),
                ..config::Source::default()
            },
            None,
        )
    }
}

/// Why a stream is not delivering frames, in an installer's words.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Cause {
    ConnectionRefused,
    Timeout,
    AuthenticationFailed,
    StreamNotFound,
    DecodeError(String),
    NoVideoStream,
    EndOfStream,
    Other(String),
}

impl Cause {
    /// Whether the camera is likely back soon (it restarted, the network
    /// blinked): retried at most `reconnect_max_s` apart. A wrong password
    /// or path is not fixed by retrying, and a camera counts failed logins.
    fn passing(&self) -> bool {
        !matches!(
            self,
            Cause::AuthenticationFailed | Cause::StreamNotFound | Cause::NoVideoStream
        )
    }
}

/// How far apart refused connections (a wrong password or path) are
/// retried at most.
const REFUSED_MAX: Duration = Duration::from_secs(30);

impl std::fmt::Display for Cause {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Cause::ConnectionRefused => {
                f.write_str("connection refused (is the camera on and the address right?)")
            }
            Cause::Timeout => f.write_str("timed out (no data from the camera)"),
            Cause::AuthenticationFailed => f.write_str(
                "authentication failed (check the camera account's user name and password)",
            ),
            Cause::StreamNotFound => {
                f.write_str("stream not found (check the path, e.g. /stream2)")
            }
            Cause::DecodeError(e) => write!(f, "decode error: {e}"),
            Cause::NoVideoStream => f.write_str("no video stream in the input"),
            Cause::EndOfStream => f.write_str("the stream ended"),
            Cause::Other(e) => f.write_str(e),
        }
    }
}

impl Cause {
    fn of(e: &ff::Error, watchdog_fired: bool) -> Cause {
        use ff::Error as E;
        match e {
            _ if watchdog_fired => Cause::Timeout,
            E::Other { errno } if *errno == libc::ECONNREFUSED => Cause::ConnectionRefused,
            E::Other { errno } if *errno == libc::ETIMEDOUT || *errno == libc::EAGAIN => {
                Cause::Timeout
            }
            E::Other { errno } if *errno == libc::ENOENT => Cause::StreamNotFound,
            E::HttpUnauthorized | E::HttpForbidden => Cause::AuthenticationFailed,
            E::HttpNotFound | E::StreamNotFound | E::ProtocolNotFound => Cause::StreamNotFound,
            E::InvalidData => Cause::DecodeError("invalid data (not a video, or corrupt)".into()),
            E::DecoderNotFound => Cause::DecodeError("no decoder for this codec".into()),
            E::Eof => Cause::EndOfStream,
            other => Cause::Other(other.to_string()),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    #[error("{url}: {cause}")]
    Failed { url: String, cause: Cause },
    #[error("source.password: {0}")]
    Password(String),
    #[error("cannot start the source thread: {0}")]
    Thread(std::io::Error),
    #[error("the source thread panicked: {0}")]
    Panicked(String),
}

/// The camera stream's counters.
#[derive(Debug, Default)]
pub struct SourceCounters {
    pub frames_decoded: Counter,
    pub reconnects: Counter,
    pub connect_attempts: Counter,
    pub decode_errors: Counter,
}

impl Counted for SourceCounters {
    fn register(&self, r: &mut Registry) {
        let all = [
            (
                "nuni_frames_decoded",
                "Frames decoded from the camera",
                &self.frames_decoded,
            ),
            (
                "nuni_source_reconnects",
                "Camera stream reconnects",
                &self.reconnects,
            ),
            (
                "nuni_source_connect_attempts",
                "Camera stream connection attempts (the first one included)",
                &self.connect_attempts,
            ),
            (
                "nuni_decode_errors",
                "Camera stream decode errors",
                &self.decode_errors,
            ),
        ];
        for (name, help, c) in all {
            r.register(name, help, c.clone());
        }
    }
}

/// Counters for the metrics endpoint and health checks.
#[derive(Debug, Default)]
pub struct Stats {
    /// Frames, reconnects, connection attempts, decode errors.
    pub counters: SourceCounters,
    /// Nanoseconds since `Stats::epoch` of the last frame; 0 = none yet.
    last_frame_ns: AtomicU64,
    pub connected: AtomicBool,
    last_cause: Mutex<Option<Cause>>,
    epoch: std::sync::OnceLock<Instant>,
}

impl Stats {
    fn epoch(&self) -> Instant {
        *self.epoch.get_or_init(Instant::now)
    }

    fn frame_now(&self) {
        let ns = self.epoch().elapsed().as_nanos() as u64;
        self.last_frame_ns.store(ns.max(1), Ordering::Relaxed);
    }

    /// How long ago the last frame was decoded; `None` before the first.
    pub fn last_frame_age(&self) -> Option<Duration> {
        match self.last_frame_ns.load(Ordering::Relaxed) {
            0 => None,
            ns => Some(
                self.epoch()
                    .elapsed()
                    .saturating_sub(Duration::from_nanos(ns)),
            ),
        }
    }

    /// Why the stream last failed, if it did.
    pub fn last_cause(&self) -> Option<Cause> {
        self.last_cause
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    fn set_cause(&self, c: Option<Cause>) {
        *self.last_cause.lock().unwrap_or_else(|p| p.into_inner()) = c;
    }
}

/// A running source. Dropping it stops the thread.
#[derive(Debug)]
pub struct Source {
    slot: Arc<Slot>,
    stats: Arc<Stats>,
    stop: Arc<AtomicBool>,
    thread: Option<Watched<Result<(), SourceError>>>,
}

fn init_ffmpeg() {
    static INIT: Once = Once::new();
    INIT.call_once(|| {
        let _ = ff::init();
        // FFmpeg's own log lines can carry the stream URL with its password;
        // nuni reports failures itself, classified and redacted.
        ff::util::log::set_level(ff::util::log::Level::Quiet);
    });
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

    pub fn frames(&self) -> Arc<Slot> {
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

/// Closes the slot however the worker ends, a panic included, so that
/// perception sees the end instead of waiting on frames forever.
struct CloseOnDrop(Arc<Slot>);

impl Drop for CloseOnDrop {
    fn drop(&mut self) {
        self.0.close();
    }
}

/// What one connection came to.
enum Ended {
    /// Stopped from outside: leave.
    Stopped,
    /// A file read to its end: leave cleanly.
    FileDone,
    /// Reconnect (live) or give up (file), for this cause.
    Failed {
        cause: Cause,
        delivered: bool,
        up_for: Duration,
    },
}

struct Worker {
    settings: Settings,
    slot: Arc<Slot>,
    stats: Arc<Stats>,
    stop: Arc<AtomicBool>,
    seq: u64,
}

impl Worker {
    fn run(mut self) -> Result<(), SourceError> {
        let _close = CloseOnDrop(self.slot.clone());
        let shown = url::redact(&self.settings.url);
        let file = url::is_file(&self.settings.url);
        let mut failures = 0u32;
        let mut outage: Option<(Instant, Cause)> = None;
        let result = loop {
            if self.stop.load(Ordering::Relaxed) {
                break Ok(());
            }
            self.stats.counters.connect_attempts.inc();
            match self.connect_and_decode(&mut outage, &shown) {
                Ended::Stopped => break Ok(()),
                Ended::FileDone => break Ok(()),
                Ended::Failed { cause, .. } if file => {
                    break Err(SourceError::Failed {
                        url: shown.clone(),
                        cause,
                    });
                }
                Ended::Failed {
                    cause,
                    delivered,
                    up_for,
                } => {
                    self.stats.connected.store(false, Ordering::Relaxed);
                    self.stats.set_cause(Some(cause.clone()));
                    if delivered && up_for >= self.settings.healthy_after {
                        failures = 0;
                    }
                    failures += 1;
                    match &outage {
                        None => {
                            warn!(url = %shown, cause = %cause, "camera stream lost; reconnecting");
                            outage = Some((Instant::now(), cause));
                        }
                        Some((_, old)) if *old != cause => {
                            warn!(url = %shown, cause = %cause, "camera stream still down, now: {cause}");
                            outage = outage.map(|(t, _)| (t, cause));
                        }
                        Some(_) => {
                            debug!(url = %shown, cause = %cause, failures, "reconnect failed")
                        }
                    }
                    self.stats.counters.reconnects.inc();
                    let schedule = match outage.as_ref() {
                        Some((_, c)) if !c.passing() => Backoff {
                            max: self.settings.reconnect.max.max(REFUSED_MAX),
                            ..self.settings.reconnect
                        },
                        _ => self.settings.reconnect,
                    };
                    let wait = schedule.delay(failures, fastrand::f64());
                    if self.sleep(wait) {
                        break Ok(());
                    }
                }
            }
        };
        self.stats.connected.store(false, Ordering::Relaxed);
        self.slot.close();
        result
    }

    /// Sleeps in short naps so a stop is noticed; true if stopped.
    fn sleep(&self, d: Duration) -> bool {
        let end = Instant::now() + d;
        while Instant::now() < end {
            if self.stop.load(Ordering::Relaxed) {
                return true;
            }
            std::thread::sleep((end - Instant::now()).min(Duration::from_millis(50)));
        }
        self.stop.load(Ordering::Relaxed)
    }

    fn options(&self) -> ff::Dictionary<'static> {
        let mut o = ff::Dictionary::new();
        if self.settings.url.starts_with("rtsp") {
            let t = match self.settings.transport {
                Transport::Tcp => "tcp",
                Transport::Udp => "udp",
            };
            o.set("rtsp_transport", t);
            o.set(
                rtsp_timeout_option(ff::format::version()),
                &self.settings.io_timeout.as_micros().to_string(),
            );
        } else if !url::is_file(&self.settings.url) {
            o.set(
                "rw_timeout",
                &self.settings.io_timeout.as_micros().to_string(),
            );
        }
        o.set("fflags", "discardcorrupt");
        if !url::is_file(&self.settings.url) {
            // Probing a live stream for FFmpeg's default 5 s budget costs
            // about 2 s per (re)connect; the SDP already names the codec,
            // so 0.3 s is plenty. (`nobuffer` is not used: it throws away
            // the probed packets, keyframe included, which costs a whole
            // GOP on every reconnect.)
            o.set("analyzeduration", "300000");
        }
        o
    }

    fn connect_and_decode(&mut self, outage: &mut Option<(Instant, Cause)>, shown: &str) -> Ended {
        let started = Instant::now();
        let full_url =
            match url::with_password(&self.settings.url, self.settings.password.as_deref()) {
                Ok(u) => u,
                Err(e) => {
                    return Ended::Failed {
                        cause: Cause::Other(e),
                        delivered: false,
                        up_for: Duration::ZERO,
                    };
                }
            };
        // The interrupt callback: shutdown, or the watchdog (no progress
        // for watchdog_s; before the first frame, the I/O timeout plus the
        // watchdog, so a slow DESCRIBE is not cut short).
        let progress = Arc::new(AtomicU64::new(0));
        let fired = Arc::new(AtomicBool::new(false));
        let base = Instant::now();
        let limit = self.settings.watchdog;
        let first_limit = self.settings.io_timeout + self.settings.watchdog;
        let (stop, p2, f2) = (self.stop.clone(), progress.clone(), fired.clone());
        let interrupt = move || {
            if stop.load(Ordering::Relaxed) {
                return true;
            }
            let last = p2.load(Ordering::Relaxed);
            let allowed = if last == 0 { first_limit } else { limit };
            let idle = base.elapsed().saturating_sub(Duration::from_nanos(last));
            if idle > allowed {
                f2.store(true, Ordering::Relaxed);
                return true;
            }
            false
        };
        let fail = |e: &ff::Error, fired: &AtomicBool, delivered: bool| Ended::Failed {
            cause: Cause::of(e, fired.load(Ordering::Relaxed)),
            delivered,
            up_for: started.elapsed(),
        };
        let mut input = match ff::format::input_with_interrupt_and_dictionary(
            &full_url,
            interrupt,
            self.options(),
        ) {
            Ok(i) => i,
            Err(_) if self.stop.load(Ordering::Relaxed) => return Ended::Stopped,
            Err(e) => return fail(&e, &fired, false),
        };
        let Some(stream) = input.streams().best(ff::media::Type::Video) else {
            return Ended::Failed {
                cause: Cause::NoVideoStream,
                delivered: false,
                up_for: started.elapsed(),
            };
        };
        let index = stream.index();
        let time_base = stream.time_base();
        let mut decoder = match open_decoder(&stream, self.settings.decode_threads) {
            Ok(d) => d,
            Err(e) => return fail(&e, &fired, false),
        };
        let mut scaler: Option<(
            ff::software::scaling::Context,
            (u32, u32, ff::format::Pixel),
        )> = None;
        let mut decoded = ff::frame::Video::empty();
        let mut rgb = ff::frame::Video::empty();
        let mut delivered = false;
        let pace = self.settings.pace && url::is_file(&self.settings.url);
        let mut pace_origin: Option<(Instant, Duration)> = None;
        let mark =
            |p: &AtomicU64| p.store((base.elapsed().as_nanos() as u64).max(1), Ordering::Relaxed);

        loop {
            let mut packet = ff::Packet::empty();
            let flush = match packet.read(&mut input) {
                Ok(()) => false,
                Err(ff::Error::Eof) => true,
                Err(_) if self.stop.load(Ordering::Relaxed) => return Ended::Stopped,
                Err(e) => return fail(&e, &fired, delivered),
            };
            if !flush && packet.stream() != index {
                continue;
            }
            let sent = if flush {
                decoder.send_eof()
            } else {
                decoder.send_packet(&packet)
            };
            if let Err(e) = sent {
                // A damaged packet: count it and go on; the watchdog catches
                // a stream that only ever sends garbage.
                self.stats.counters.decode_errors.inc();
                debug!(error = %e, "packet rejected by the decoder");
            }
            loop {
                match decoder.receive_frame(&mut decoded) {
                    Ok(()) => {}
                    Err(ff::Error::Other { errno }) if errno == libc::EAGAIN => break,
                    Err(ff::Error::Eof) => break,
                    Err(e) => {
                        self.stats.counters.decode_errors.inc();
                        debug!(error = %e, "decode error");
                        break;
                    }
                }
                let (w, h, fmt) = (decoded.width(), decoded.height(), decoded.format());
                if scaler.as_ref().is_none_or(|(_, key)| *key != (w, h, fmt)) {
                    let (ow, oh) = fit(w, h, self.settings.max_width, self.settings.max_height);
                    match ff::software::scaling::Context::get(
                        fmt,
                        w,
                        h,
                        ff::format::Pixel::RGB24,
                        ow,
                        oh,
                        ff::software::scaling::Flags::BILINEAR,
                    ) {
                        Ok(s) => scaler = Some((s, (w, h, fmt))),
                        Err(e) => {
                            return Ended::Failed {
                                cause: Cause::DecodeError(format!(
                                    "cannot convert {fmt:?} {w}x{h} to RGB: {e}"
                                )),
                                delivered,
                                up_for: started.elapsed(),
                            };
                        }
                    }
                }
                let Some((sws, _)) = scaler.as_mut() else {
                    continue;
                };
                if sws.run(&decoded, &mut rgb).is_err() {
                    self.stats.counters.decode_errors.inc();
                    continue;
                }
                // A stream's timestamps are outside data: one that no
                // duration can hold is no timestamp, not a panic.
                let pts = decoded.timestamp().and_then(|t| {
                    let secs = t as f64 * f64::from(time_base.numerator())
                        / f64::from(time_base.denominator().max(1));
                    Duration::try_from_secs_f64(secs.max(0.0)).ok()
                });
                if pace {
                    if let Some(p) = pts {
                        let (t0, p0) = *pace_origin.get_or_insert((Instant::now(), p));
                        let due = t0 + p.saturating_sub(p0);
                        if self.sleep(due.saturating_duration_since(Instant::now())) {
                            return Ended::Stopped;
                        }
                    }
                }
                mark(&progress);
                self.seq += 1;
                let frame = Frame {
                    seq: self.seq,
                    captured: Instant::now(),
                    pts,
                    width: rgb.width(),
                    height: rgb.height(),
                    rgb: packed(&rgb),
                };
                self.stats.counters.frames_decoded.inc();
                self.stats.frame_now();
                crate::fault::panic_at("source-frame");
                if !delivered {
                    delivered = true;
                    self.stats.connected.store(true, Ordering::Relaxed);
                    self.stats.set_cause(None);
                    if let Some((since, _)) = outage.take() {
                        info!(url = %shown, down_s = since.elapsed().as_secs_f64(), "camera stream back");
                    }
                }
                // An unpaced file is an evaluation run: every frame counts.
                if self.settings.lossless || (pace_file_fast(&self.settings)) {
                    self.slot.publish_lossless(frame, &self.stop);
                } else {
                    self.slot.publish(frame);
                }
            }
            if flush {
                return if url::is_file(&self.settings.url) {
                    if delivered {
                        Ended::FileDone
                    } else {
                        Ended::Failed {
                            cause: Cause::DecodeError("no frame could be decoded".into()),
                            delivered,
                            up_for: started.elapsed(),
                        }
                    }
                } else {
                    Ended::Failed {
                        // FFmpeg 4 reports a read the watchdog interrupted
                        // as the end of the stream.
                        cause: if fired.load(Ordering::Relaxed) {
                            Cause::Timeout
                        } else {
                            Cause::EndOfStream
                        },
                        delivered,
                        up_for: started.elapsed(),
                    }
                };
            }
        }
    }
}

fn pace_file_fast(s: &Settings) -> bool {
    !s.pace && url::is_file(&s.url)
}

fn open_decoder(
    stream: &ff::format::stream::Stream<'_>,
    threads: usize,
) -> Result<ff::decoder::Video, ff::Error> {
    let mut ctx = ff::codec::context::Context::from_parameters(stream.parameters())?;
    let mut threading = ff::threading::Config::kind(ff::threading::Type::Frame);
    threading.count = threads;
    ctx.set_threading(threading);
    ctx.set_flags(ff::codec::Flags::LOW_DELAY);
    ctx.decoder().video()
}

/// Fits `w`x`h` inside the maximum (0 = no limit), keeping the aspect
/// ratio, in even sizes (what swscale and most models like).
pub fn fit(w: u32, h: u32, max_w: u32, max_h: u32) -> (u32, u32) {
    let sx = if max_w == 0 {
        1.0
    } else {
        f64::from(max_w) / f64::from(w)
    };
    let sy = if max_h == 0 {
        1.0
    } else {
        f64::from(max_h) / f64::from(h)
    };
    let s = sx.min(sy).min(1.0);
    if s >= 1.0 {
        return (w, h);
    }
    let even = |x: f64| ((x.round() as u32) & !1).max(2);
    (even(f64::from(w) * s), even(f64::from(h) * s))
}

/// Copies an RGB24 frame without its row padding.
fn packed(f: &ff::frame::Video) -> Vec<u8> {
    let (w, h, stride) = (f.width() as usize * 3, f.height() as usize, f.stride(0));
    let data = f.data(0);
    let mut out = Vec::with_capacity(w * h);
    for row in 0..h {
        out.extend_from_slice(&data[row * stride..row * stride + w]);
    }
    out
}

/// What `nuni probe-source` prints.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Probe {
    pub url: String,
    pub format: String,
    pub codec: String,
    pub width: u32,
    pub height: u32,
    pub fps: Option<f64>,
    pub open_ms: f64,
    pub first_frame_ms: f64,
}

/// Opens the stream once, decodes one frame, and says what it is.
pub fn probe(settings: &Settings) -> Result<Probe, SourceError> {
    init_ffmpeg();
    let shown = url::redact(&settings.url);
    let full = url::with_password(&settings.url, settings.password.as_deref())
        .map_err(SourceError::Password)?;
    let failed = |cause| SourceError::Failed {
        url: shown.clone(),
        cause,
    };
    let t0 = Instant::now();
    let limit = settings.io_timeout + settings.watchdog;
    let fired = Arc::new(AtomicBool::new(false));
    let f2 = fired.clone();
    let interrupt = move || {
        let over = t0.elapsed() > limit;
        if over {
            f2.store(true, Ordering::Relaxed);
        }
        over
    };
    let w = Worker {
        settings: settings.clone(),
        slot: Slot::new(),
        stats: Arc::new(Stats::default()),
        stop: Arc::new(AtomicBool::new(false)),
        seq: 0,
    };
    let mut input = ff::format::input_with_interrupt_and_dictionary(&full, interrupt, w.options())
        .map_err(|e| failed(Cause::of(&e, fired.load(Ordering::Relaxed))))?;
    let open_ms = t0.elapsed().as_secs_f64() * 1000.0;
    let format = input.format().name().to_owned();
    let stream = input
        .streams()
        .best(ff::media::Type::Video)
        .ok_or_else(|| failed(Cause::NoVideoStream))?;
    let index = stream.index();
    let rate = stream.avg_frame_rate();
    let fps = (rate.denominator() != 0 && rate.numerator() != 0).then(|| f64::from(rate));
    let mut decoder = open_decoder(&stream, 1).map_err(|e| failed(Cause::of(&e, false)))?;
    let codec = decoder
        .codec()
        .map(|c| c.name().to_owned())
        .unwrap_or_else(|| "?".into());
    let mut frame = ff::frame::Video::empty();
    loop {
        let mut packet = ff::Packet::empty();
        match packet.read(&mut input) {
            Ok(()) if packet.stream() == index => {}
            Ok(()) => continue,
            Err(e) => return Err(failed(Cause::of(&e, fired.load(Ordering::Relaxed)))),
        }
        let _ = decoder.send_packet(&packet);
        if decoder.receive_frame(&mut frame).is_ok() {
            return Ok(Probe {
                url: shown,
                format,
                codec,
                width: frame.width(),
                height: frame.height(),
                fps,
                open_ms,
                first_frame_ms: t0.elapsed().as_secs_f64() * 1000.0,
            });
        }
    }
}

/// The RTSP socket I/O timeout's option (µs) for the libavformat that is
/// loaded: `timeout` from FFmpeg 5 (libavformat 59). FFmpeg 4 (JetPack 6's
/// 4.4) calls it `stimeout`, and there `timeout` makes the demuxer *listen*
/// for the camera to connect instead of connecting to it.
fn rtsp_timeout_option(libavformat_version: u32) -> &'static str {
    if libavformat_version >> 16 >= 59 {
        "timeout"
    } else {
        "stimeout"
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_rtsp_timeout_is_named_for_the_ffmpeg_loaded() {
        // libavformat 58.45 (FFmpeg 4.3/4.4), 59.27 (5.1), 61.7 (7.1).
        assert_eq!(super::rtsp_timeout_option((58 << 16) | (45 << 8)), "stimeout");
        assert_eq!(super::rtsp_timeout_option((59 << 16) | (27 << 8)), "timeout");
        assert_eq!(super::rtsp_timeout_option((61 << 16) | (7 << 8)), "timeout");
    }

    use super::*;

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
