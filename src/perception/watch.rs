//! Perception as the daemon runs it, on its own thread: the newest camera
//! frame through the pose model and the cue pipeline (`watch_camera`), or a
//! keypoints file at its own pace (`keypoints_file`), and what they
//! confirm sent to the controller as events.
//!
//! The main person's bearing goes to the camera's follow loop instead
//! ([`Bearings`]), dated on the daemon's clock: when the frame was decoded,
//! less the stream's delay (a keypoints file or pipe: when the line was
//! read).
//!
//! The RGB path runs beside `watch_camera` on its own thread
//! ([`super::rgb`]): each frame the pose path has seen goes into its ring
//! with the main person's box ([`super::pipeline::Pipeline::main_person`]),
//! which costs the pose path an `Arc` clone; clips are handed over
//! newest-only, so the video model never holds up a pose frame.

use super::pipeline::{Observed, Pipeline};
use super::pose::PoseFrame;
use super::track::Presence;
use super::yolo::PoseModel;
use crate::camera::follow::Bearing;
use crate::clock::SharedClock;
use crate::controller::Event;
use crate::controller::driver::DriverHandle;
use crate::source::{RecvError, Slot};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tracing::{error, info, warn};

/// Where the main person is, for the camera (newest only: a camera busy
/// with a move reads the latest when it is done).
#[derive(Debug, Clone)]
pub struct Bearings {
    tx: tokio::sync::watch::Sender<Option<Bearing>>,
    clock: SharedClock,
    delay: Duration,
}

impl Bearings {
    /// Bearings dated on `clock`, the one the camera executor runs on, for
    /// frames that reach perception `delay` after the camera took them.
    /// (Read from the perception thread: the system clock is the same
    /// monotonic clock in and out of the runtime.)
    pub fn new(
        tx: tokio::sync::watch::Sender<Option<Bearing>>,
        clock: SharedClock,
        delay: Duration,
    ) -> Bearings {
        Bearings { tx, clock, delay }
    }

    /// `o`'s bearing, if it is one, for a frame captured `ago`.
    fn send(&self, o: &Observed, ago: Duration) {
        if let Observed::Bearing { x, y, head, .. } = *o {
            self.tx.send_replace(Some(Bearing {
                x,
                y,
                head,
                captured: self.clock.mono().saturating_sub(ago + self.delay),
            }));
        }
    }
}

/// Where a perception loop sends what it sees, and how it is told to stop.
#[derive(Debug)]
pub struct Outputs {
    pub handle: DriverHandle,
    /// `None` without a camera to move.
    pub bearings: Option<Bearings>,
    /// The daemon's shutdown, which tasks obey too.
    pub stop: tokio_util::sync::CancellationToken,
    /// Where the camera points (`None`: a fixed camera, always at home).
    pub aim: Option<Arc<crate::camera::executor::CameraHealth>>,
    /// Where the learned floor is kept across restarts (`None`: nowhere).
    pub floor: Option<FloorFile>,
}

/// The floor perception learned (where people stood), kept in the state
/// directory so that a restart still knows where the floor is.
#[derive(Debug, Clone)]
pub struct FloorFile {
    pub path: std::path::PathBuf,
}

/// The floor is written at most this often: footprints change while
/// someone walks about, and a few lost seconds of them cost nothing.
const FLOOR_SAVE_EVERY: Duration = Duration::from_secs(30);

impl FloorFile {
    /// The floor kept by a previous run; none (or an unreadable file,
    /// which is said once) is an empty floor, learned again.
    pub fn load(&self) -> super::down::Floor {
        let read = std::fs::read_to_string(&self.path).map_err(|e| {
            (e.kind() != std::io::ErrorKind::NotFound).then(|| e.to_string())
        });
        let prints = read.and_then(|text| {
            serde_json::from_str::<Vec<super::down::Footprint>>(&text).map_err(|e| Some(e.to_string()))
        });
        match prints {
            Ok(prints) => {
                let floor = super::down::Floor::from_footprints(prints);
                let footprints = floor.footprints().count();
                info!(footprints, path = %self.path.display(), "floor loaded");
                floor
            }
            Err(problem) => {
                if let Some(error) = problem {
                    warn!(path = %self.path.display(), %error, "floor file unreadable: learning the floor again");
                }
                super::down::Floor::default()
            }
        }
    }

    /// Writes the floor whole or not at all.
    pub fn save(&self, floor: &super::down::Floor) -> std::io::Result<()> {
        let prints: Vec<_> = floor.footprints().copied().collect();
        let text = serde_json::to_string(&prints).map_err(std::io::Error::other)?;
        let tmp = self.path.with_extension("json.tmp");
        std::fs::write(&tmp, text)?;
        std::fs::rename(&tmp, &self.path)
    }
}

/// Saves the pipeline's floor when it changed, at most every
/// `FLOOR_SAVE_EVERY` (and once more at the end, `force`).
#[derive(Debug, Default)]
struct FloorSaver {
    saved: Option<(Instant, u64)>,
}

impl FloorSaver {
    fn tick(&mut self, file: Option<&FloorFile>, pl: &Pipeline, force: bool) {
        let Some(file) = file else { return };
        let version = pl.floor().version();
        let due = match self.saved {
            None => version > 0,
            Some((at, v)) => v != version && (force || at.elapsed() >= FLOOR_SAVE_EVERY),
        };
        if !due {
            return;
        }
        if let Err(e) = file.save(pl.floor()) {
            warn!(path = %file.path.display(), error = %e, "cannot keep the floor");
        }
        self.saved = Some((Instant::now(), version));
    }
}

impl Outputs {
    /// One keypoints frame (a file's or a stream's, as of now) through the
    /// pipeline and out; false once the controller has gone.
    fn keypoints(&self, pl: &mut Pipeline, f: &PoseFrame, classifier: &mut Outage) -> bool {
        crate::fault::panic_at("perception-frame");
        match pl.push(f) {
            Ok(o) => {
                classifier.ok("skeleton classifier");
                deliver(&self.handle, self.bearings.as_ref(), o, Duration::ZERO)
            }
            Err(e) => {
                classifier.failed("skeleton classifier failed", &e);
                true
            }
        }
    }
}

/// The controller's event for what perception observed.
pub fn to_event(o: &Observed) -> Option<Event> {
    match o {
        Observed::Bearing { .. } => None,
        Observed::Cue { cue, path, .. } => Event::from_cue(*cue, *path),
        Observed::Presence { presence, .. } => Some(match presence {
            Presence::Present => Event::PersonPresent,
            Presence::Absent => Event::PersonAbsent,
        }),
        Observed::Company { present, .. } => Some(Event::Company { present: *present }),
    }
}

/// What perception observed in a frame captured `ago`: events to the
/// controller, the bearing to the camera.
fn deliver(
    handle: &DriverHandle,
    bearings: Option<&Bearings>,
    observed: Vec<Observed>,
    ago: Duration,
) -> bool {
    for o in &observed {
        if let Observed::Cue { cue, t, .. } = o {
            info!(cue = %cue, t, "cue confirmed");
        }
        if let Some(b) = bearings {
            b.send(o, ago);
        }
        if let Some(e) = to_event(o) {
            if handle.send_blocking(e).is_err() {
                return false;
            }
        }
    }
    true
}

/// Frames the slot replaced while the model was busy with an earlier one:
/// the gaps in the source's sequence numbers between the frames taken.
#[derive(Debug, Default)]
struct SeqGaps {
    last: Option<u64>,
}

impl SeqGaps {
    fn replaced(&mut self, seq: u64) -> u64 {
        let gap = self
            .last
            .map_or(0, |last| seq.saturating_sub(last.saturating_add(1)));
        self.last = Some(seq);
        gap
    }
}

/// Camera frames → pose → cues → controller, until the slot closes or
/// `stop` is set. Counts inference time for the metrics. With `rgb`, each
/// frame and the main person's box also go to the RGB path's ring.
pub fn watch_camera(
    slot: Arc<Slot>,
    mut model: PoseModel,
    mut pl: Pipeline,
    out: Outputs,
    metrics: Arc<crate::perception::counters::PerceptionCounters>,
    mut rgb: Option<super::rgb::Feed>,
) {
    let Outputs {
        handle,
        bearings,
        stop,
        aim,
        floor,
    } = out;
    let mut floor_saver = FloorSaver::default();
    let start = Instant::now();
    let mut frames = 0u64;
    let mut gaps = SeqGaps::default();
    let mut busy = Duration::ZERO;
    let (mut inference, mut classifier) = (Outage::default(), Outage::default());
    loop {
        if stop.is_cancelled() {
            break;
        }
        let frame = match slot.recv_blocking(Duration::from_millis(200)) {
            Ok(f) => f,
            Err(RecvError::Timeout) => continue,
            Err(RecvError::Closed) => break,
        };
        crate::fault::panic_at("perception-frame");
        // Counted as it is taken, so a frame whose inference fails is a
        // failure, not a drop.
        metrics.frames_dropped.inc_by(gaps.replaced(frame.seq));
        let t0 = Instant::now();
        let persons = match model.detect(&frame.rgb, frame.width as usize, frame.height as usize) {
            Ok(p) => {
                inference.ok("pose inference");
                p
            }
            Err(e) => {
                metrics.inference_failures.inc();
                inference.failed("pose inference failed", &e);
                continue;
            }
        };
        let t = frame
            .captured
            .saturating_duration_since(start)
            .as_secs_f64();
        let pf = PoseFrame {
            t,
            width: frame.width,
            height: frame.height,
            persons,
            camera: aim.as_ref().and_then(|a| a.aim()).map(|(p, t)| [p, t]),
        };
        let observed = match pl.push(&pf) {
            Ok(o) => {
                classifier.ok("skeleton classifier");
                o
            }
            Err(e) => {
                classifier.failed("skeleton classifier failed", &e);
                continue;
            }
        };
        busy += t0.elapsed();
        frames += 1;
        if let Some(feed) = rgb.as_mut() {
            feed.push(frame.clone(), pl.main_person().map(|p| p.bbox), pl.identity(), t);
        }
        metrics.pose_inference(t0.elapsed().as_secs_f64() * 1000.0);
        if frames == 1 {
            info!(
                ms = t0.elapsed().as_secs_f64() * 1000.0,
                "first frame through the pose path"
            );
        }
        floor_saver.tick(floor.as_ref(), &pl, false);
        if !deliver(&handle, bearings.as_ref(), observed, frame.captured.elapsed()) {
            break;
        }
    }
    floor_saver.tick(floor.as_ref(), &pl, true);
    if frames > 0 {
        info!(
            frames,
            mean_ms = busy.as_secs_f64() * 1000.0 / frames as f64,
            "perception stopped"
        );
    }
}

/// A keypoints JSONL file as the source: frames at their `t` (paced like a
/// camera), through the same pipeline.
pub fn keypoints_file(frames: Vec<PoseFrame>, mut pl: Pipeline, out: Outputs) {
    let start = Instant::now();
    let mut classifier = Outage::default();
    for f in frames {
        // `t` is bounded by the parser; a frame past any representable
        // instant is due now rather than a panic.
        let due = Duration::try_from_secs_f64(f.t)
            .ok()
            .and_then(|d| start.checked_add(d))
            .unwrap_or(start);
        while Instant::now() < due {
            if out.stop.is_cancelled() {
                return;
            }
            std::thread::sleep((due - Instant::now()).min(Duration::from_millis(50)));
        }
        if !out.keypoints(&mut pl, &f, &mut classifier) {
            return;
        }
    }
    info!("keypoints source ended");
}

/// A keypoints stream (a named pipe: another pose source, or a test that
/// closes the loop through the camera) as the source: each line through
/// the pipeline as it arrives, at its own `t`. A bad line (not JSON, out of
/// order, too long) is skipped and counted in the log; when the writer
/// closes, the pipe is opened again for the next one, whose `t` may start
/// over.
pub fn stream_keypoints(path: &std::path::Path, mut pl: Pipeline, out: Outputs) {
    let mut classifier = Outage::default();
    let mut skipped = 0u64;
    let mut buf = Vec::new();
    loop {
        // Blocks until a writer opens the pipe.
        let mut reader = match std::fs::File::open(path) {
            Ok(f) => std::io::BufReader::new(f),
            Err(e) => {
                error!(path = %path.display(), error = %e, "cannot open the keypoints stream");
                return;
            }
        };
        let mut last_t = None;
        let mut line_no = 0usize;
        loop {
            if out.stop.is_cancelled() {
                return;
            }
            let whole = match read_line(&mut reader, &mut buf) {
                Ok(None) => break,
                Ok(Some(whole)) => whole,
                Err(e) => {
                    error!(error = %e, "keypoints stream unreadable");
                    return;
                }
            };
            line_no += 1;
            let text = String::from_utf8_lossy(&buf);
            if text.trim().is_empty() {
                continue;
            }
            let parsed = if whole {
                super::pose::parse_line(&text, last_t)
            } else {
                Err(format!("longer than {MAX_STREAM_LINE} bytes"))
            };
            let f = match parsed {
                Ok(f) => f,
                Err(e) => {
                    skipped += 1;
                    // The first few, then one in a thousand: a writer gone
                    // wrong must not flood the journal.
                    if skipped <= 5 || skipped % 1000 == 0 {
                        tracing::warn!(line = line_no, skipped, error = %e, "keypoints line skipped");
                    }
                    continue;
                }
            };
            last_t = Some(f.t);
            if !out.keypoints(&mut pl, &f, &mut classifier) {
                return;
            }
        }
        info!("keypoints stream writer closed; waiting for the next one");
    }
}

/// The longest keypoints line a stream may send (a frame of many people is
/// a few kilobytes).
const MAX_STREAM_LINE: usize = 1 << 20;

/// One line into `buf`, without reading more than [`MAX_STREAM_LINE`] of
/// it: `None` at the end, else whether the line was whole (a longer one is
/// read to its end and dropped).
fn read_line(r: &mut impl std::io::BufRead, buf: &mut Vec<u8>) -> std::io::Result<Option<bool>> {
    use std::io::{BufRead as _, Read as _};
    buf.clear();
    let n = r.by_ref().take(MAX_STREAM_LINE as u64).read_until(b'\n', buf)?;
    if n == 0 {
        return Ok(None);
    }
    if buf.ends_with(b"\n") || n < MAX_STREAM_LINE {
        return Ok(Some(true));
    }
    // Too long: skip to its end.
    let mut rest = Vec::new();
    loop {
        rest.clear();
        let m = r.by_ref().take(MAX_STREAM_LINE as u64).read_until(b'\n', &mut rest)?;
        if m == 0 || rest.ends_with(b"\n") {
            return Ok(Some(false));
        }
    }
}

/// A model error that repeats on every frame is one problem, not fifteen
/// lines a second: logged when it starts (and when its message changes), at
/// debug level while it lasts, and once more when frames get through again.
#[derive(Debug, Default)]
pub(crate) struct Outage {
    since: Option<Instant>,
    last: String,
    frames: u64,
}

impl Outage {
    /// Records a failure; true when it was logged at error level.
    pub(crate) fn failed(&mut self, what: &str, e: &dyn std::fmt::Display) -> bool {
        let msg = e.to_string();
        self.frames += 1;
        let loud = self.since.is_none() || msg != self.last;
        if loud {
            error!(error = %msg, "{what}; logging again only when it changes or recovers");
        } else {
            tracing::debug!(error = %msg, frames = self.frames, "{what} again");
        }
        self.since.get_or_insert_with(Instant::now);
        self.last = msg;
        loud
    }

    /// Records a success; the outage's length if one just ended.
    pub(crate) fn ok(&mut self, what: &str) -> Option<Duration> {
        let since = self.since.take()?;
        let d = since.elapsed();
        info!(
            frames_failed = self.frames,
            outage_s = d.as_secs_f64(),
            "{what} works again"
        );
        self.frames = 0;
        self.last.clear();
        Some(d)
    }
}

#[cfg(test)]
mod tests {
    use super::{FloorFile, MAX_STREAM_LINE, Outage, SeqGaps, read_line};
    use crate::perception::down::{Floor, Footprint};

    #[test]
    fn only_frames_never_taken_are_dropped() {
        let mut g = SeqGaps::default();
        // 3 was taken (its inference may have failed): no drop; 5 and 6
        // were replaced in the slot before they were taken.
        let dropped: Vec<u64> = [1, 2, 3, 4, 7, 8].iter().map(|&s| g.replaced(s)).collect();
        assert_eq!(dropped, [0, 0, 0, 0, 2, 0]);
    }

    #[test]
    fn the_floor_is_kept_whole_across_a_restart_and_a_bad_file_is_a_new_floor() {
        let dir = tempfile::tempdir().unwrap();
        let file = FloorFile {
            path: dir.path().join("floor.json"),
        };
        // Nothing kept yet: an empty floor.
        assert_eq!(file.load().footprints().count(), 0);
        let prints = [
            Footprint { x: 300.0, y: 900.0, height: 700.0 },
            Footprint { x: 1400.0, y: 850.0, height: 640.0 },
        ];
        file.save(&Floor::from_footprints(prints)).unwrap();
        let back: Vec<Footprint> = file.load().footprints().copied().collect();
        assert_eq!(back, prints);
        // Loaded is not changed: nothing to write again.
        assert_eq!(file.load().version(), 0);
        assert!(!dir.path().join("floor.json.tmp").exists());
        // A damaged file (a torn write by another tool, a disk error) is
        // learned again, not a failure to start.
        std::fs::write(&file.path, "[{\"x\": 1").unwrap();
        assert_eq!(file.load().footprints().count(), 0);
        // Footprints that make no sense are not kept.
        std::fs::write(&file.path, r#"[{"x": 1, "y": 2, "height": -5}]"#).unwrap();
        assert_eq!(file.load().footprints().count(), 0);
    }

    #[test]
    fn stream_lines_are_read_whole_and_an_overlong_one_is_dropped() {
        let long = "x".repeat(MAX_STREAM_LINE + 10);
        let text = format!("{{\"t\":0}}\n{long}\n{{\"t\":1}}\nlast");
        let mut r = std::io::BufReader::new(text.as_bytes());
        let mut buf = Vec::new();
        let mut got = Vec::new();
        while let Some(whole) = read_line(&mut r, &mut buf).unwrap() {
            got.push((whole, String::from_utf8_lossy(&buf).len().min(20)));
        }
        // The long line is reported not whole (and not kept beyond the
        // limit); the last line counts without its newline.
        assert_eq!(got, [(true, 8), (false, 20), (true, 8), (true, 4)]);
    }

    #[test]
    fn a_repeating_error_is_loud_once_per_outage() {
        let mut o = Outage::default();
        let loud: Vec<bool> = (0..30)
            .map(|_| o.failed("inference failed", &"shape"))
            .collect();
        assert_eq!(loud.iter().filter(|l| **l).count(), 1);
        assert!(loud[0]);
        assert!(
            o.failed("inference failed", &"another error"),
            "a new cause is news"
        );
        assert!(o.ok("inference").is_some());
        assert!(o.ok("inference").is_none(), "one recovery line");
        assert!(
            o.failed("inference failed", &"shape"),
            "a new outage is news"
        );
    }
}
