//! The soak: the release daemon for MINUTES on a looping video of real
//! photographs of people served by the RTSP test server, with the real pose
//! model, a caregiver receiver that verifies signatures (the PyPI
//! `standardwebhooks` package), and the Tapo camera emulator.
//!
//! It knows what should happen, and judges the daemon by that, never by
//! the daemon's own log. The run is a schedule of 30 s phases: in each
//! (but the camera's faults, which come between episodes) a headache cue
//! is injected, and the daemon's answer must be the first
//! question of an episode of its own; the alert for that episode (and no
//! other) must reach the receiver, signed, exactly once, carrying that
//! episode and cue time; the caregiver acknowledges when it arrives, and
//! the episode must then be over, in the records, ended by the caregiver.
//! A fault phase breaks one thing while its cue's alert is decided (the
//! stream killed; the receiver answering 500s, hanging, refusing
//! connections; the state directory's disk full) or between episodes (the
//! camera refusing logins, off the network, while nuni must move it), and
//! the daemon must be whole again within 60 s of the fault's end before
//! the next phase starts. One SIGTERM and restart comes last. The schedule
//! holds every fault at least once (a run too short for it is refused),
//! and longer runs take the faults again in turn.
//!
//! /healthz and the process are sampled every second while a fault runs
//! (every 5 s otherwise); every check counts what it judged, and a check
//! that judged nothing fails the run. It prints its figures, each fault's
//! recovery and the checks' counts.
//!
//! Run through `scripts/soak [MINUTES]` (a release build, 6 minutes at
//! least); `cargo test` skips it (`#[ignore]`).

#[path = "../common/mod.rs"]
mod common;
#[path = "../camera/tapo_emu.rs"]
#[allow(dead_code)]
mod tapo_emu;

use common::*;
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

const TOKEN: &str = "soak-token";
const CAMERA_PW: &str = "cloud-Pass-123";

struct Nuni {
    child: Child,
    /// The daemon's JSON log lines (a line that is not JSON as a string).
    lines: mpsc::Receiver<Value>,
    api: String,
}

impl Nuni {
    fn start(cfg: &Path, log: &mut Vec<Value>) -> Nuni {
        let mut child = Command::new(env!("CARGO_BIN_EXE_nuni"))
            .args(["--log-format", "json", "run", "--config"])
            .arg(cfg)
            .env_remove("RUST_LOG")
            .env_remove("NOTIFY_SOCKET")
            .env("NUNI_SOAK_CAMERA_PW", CAMERA_PW)
            .stderr(Stdio::piped())
            .spawn()
            .expect("the daemon starts");
        let err = child.stderr.take().unwrap();
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for l in BufReader::new(err).lines().map_while(Result::ok) {
                let v = serde_json::from_str(&l).unwrap_or(Value::String(l));
                if tx.send(v).is_err() {
                    return;
                }
            }
        });
        let mut n = Nuni {
            child,
            lines,
            api: String::new(),
        };
        let l = n.wait_for(log, "local API listening", Duration::from_secs(60));
        n.api = format!("http://{}", l["address"].as_str().unwrap());
        n.wait_for(log, "nuni is watching", Duration::from_secs(60));
        n
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Collects what the daemon has logged so far.
    fn drain(&self, log: &mut Vec<Value>) {
        log.extend(self.lines.try_iter());
    }

    fn wait_for(&self, log: &mut Vec<Value>, message: &str, limit: Duration) -> Value {
        let end = Instant::now() + limit;
        loop {
            let left = end.saturating_duration_since(Instant::now());
            let l = self
                .lines
                .recv_timeout(left)
                .unwrap_or_else(|_| panic!("the daemon never logged {message:?}"));
            log.push(l.clone());
            if l["message"].as_str().is_some_and(|m| m.contains(message)) {
                return l;
            }
        }
    }

    /// SIGTERM, and the exit code.
    /// SIGTERM, and the exit code (`None` if it had not exited 15 s later
    /// and was killed).
    fn stop(mut self, log: &mut Vec<Value>) -> (Option<i32>, Duration) {
        let t = Instant::now();
        sigterm(&self.child);
        let code = loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                break s.code();
            }
            if t.elapsed() > Duration::from_secs(15) {
                let _ = self.child.kill();
                let _ = self.child.wait();
                break None;
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        let took = t.elapsed();
        // The reader thread ends with the pipe.
        std::thread::sleep(Duration::from_millis(100));
        self.drain(log);
        (code, took)
    }
}

/// `minutes` of three of the pose reference's photographs of people, 10 s each in
/// turn, at 640x360 and 15 fps: a video the RTSP server can serve for the
/// whole soak.
fn soak_video(dir: &Path, minutes: f64) -> PathBuf {
    // Not messi5.png: a raised open hand held still in a photograph is the
    // privacy gesture, and the soak needs the daemon to go on asking.
    let photos = ["vtest-510.png", "astronaut.png", "basketball1.png"];
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/pose");
    let cycle = dir.join("cycle.mp4");
    let mut cmd = Command::new("ffmpeg");
    cmd.args(["-v", "error", "-y"]);
    for p in photos {
        cmd.args(["-loop", "1", "-t", "10", "-r", "15", "-i"])
            .arg(fixtures.join(p));
    }
    let chains: String = (0..photos.len())
        .map(|i| {
            format!(
                "[{i}:v]scale=640:360:force_original_aspect_ratio=decrease,pad=640:360:(ow-iw)/2:(oh-ih)/2,setsar=1,fps=15[v{i}];"
            )
        })
        .collect();
    let inputs: String = (0..photos.len()).map(|i| format!("[v{i}]")).collect();
    cmd.arg("-filter_complex")
        .arg(format!(
            "{chains}{inputs}concat=n={}:v=1:a=0[out]",
            photos.len()
        ))
        .args([
            "-map", "[out]", "-c:v", "libx264", "-preset", "veryfast", "-g", "15",
        ])
        .args(["-pix_fmt", "yuv420p"])
        .arg(&cycle);
    assert!(
        cmd.status().unwrap().success(),
        "ffmpeg could not make the cycle"
    );
    let loops = ((minutes * 60.0 + 120.0) / 30.0).ceil() as u32;
    let out = dir.join("soak.mp4");
    let ok = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-stream_loop"])
        .arg(loops.to_string())
        .arg("-i")
        .arg(&cycle)
        .args(["-c", "copy"])
        .arg(&out)
        .status()
        .unwrap()
        .success();
    assert!(ok, "ffmpeg could not loop the cycle");
    out
}

/// The receiver with its fault switch (a file it reads per request).
struct Receiver {
    proc: PyReceiver,
    mode: PathBuf,
    port: u16,
}

impl Receiver {
    fn start(port: u16, mode: &Path) -> Receiver {
        let proc = PyReceiver::start_with_mode(port, SECRET, Some(mode));
        let port = proc.port;
        Receiver {
            proc,
            mode: mode.to_owned(),
            port,
        }
    }

    fn set(&self, mode: &str) {
        std::fs::write(&self.mode, mode).unwrap();
    }
}

fn proc_status(pid: u32) -> Option<(u64, u64, u64)> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let field = |k: &str| {
        status
            .lines()
            .find(|l| l.starts_with(k))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse::<u64>().ok())
    };
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd")).ok()?.count() as u64;
    Some((field("VmRSS:")? / 1024, fds, field("Threads:")?))
}

/// One plain HTTP/1.0 exchange with the local API: the status and the
/// body, or `None` if it did not answer within 5 s.
fn request(api: &str, method: &str, path: &str, body: &str) -> Option<(u16, String)> {
    use std::io::{Read as _, Write as _};
    let addr = api.strip_prefix("http://")?;
    let mut c = std::net::TcpStream::connect(addr).ok()?;
    c.set_read_timeout(Some(Duration::from_secs(5))).ok()?;
    write!(
        c,
        "{method} {path} HTTP/1.0\r\nHost: {addr}\r\nAuthorization: Bearer {TOKEN}\r\n\
         Content-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    )
    .ok()?;
    let mut text = String::new();
    c.read_to_string(&mut text).ok()?;
    let status = text.split(' ').nth(1)?.parse().ok()?;
    Some((status, text.split_once("\r\n\r\n")?.1.to_owned()))
}

fn healthz(api: &str) -> Option<(u16, Value)> {
    let (status, body) = request(api, "GET", "/healthz", "")?;
    Some((status, serde_json::from_str(&body).ok()?))
}

fn post(api: &str, path: &str, body: &str) -> u16 {
    request(api, "POST", path, body).map_or(0, |(s, _)| s)
}

/// The one-time step in the daemon's RSS that is no leak (see where it
/// is used).
const RSS_STEP_MB: u64 = 64;

/// The controller's timings in the soak (short, so that a phase holds a
/// whole episode): a cue is asked twice, `ASK_S` + `WAIT_S` each, and its
/// alert decided `ALERT_AFTER_S` after the cue.
const ASK_S: f64 = 1.5;
const WAIT_S: f64 = 4.0;
const ALERT_AFTER_S: f64 = 2.0 * (ASK_S + WAIT_S);
/// One phase of the schedule: a cue, its alert and acknowledgement, and
/// (in a fault phase) a fault and its recovery.
const PHASE_S: f64 = 30.0;
/// The first phase's start: the model loaded, the stream flowing.
const FIRST_PHASE_S: f64 = 15.0;
/// How long each fault lasts. A cue's fault starts `FAULT_AFTER_CUE_S`
/// after the cue, so that the alert's decision falls inside it.
const FAULT_S: f64 = 12.0;
const FAULT_AFTER_CUE_S: f64 = 5.0;
/// How long after a fault ends the daemon has to be whole again.
const RECOVERY_S: f64 = 60.0;
/// How long after its cue an alert may take to reach the receiver
/// through any fault, before the soak calls it lost.
const ALERT_LOST_S: f64 = ALERT_AFTER_S + FAULT_S + RECOVERY_S;
/// The caregiver reads the alert and presses "on my way".
const READ_S: f64 = 2.0;

/// The faults, in the order a cycle of the schedule takes them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    StreamKilled,
    Receiver500,
    ReceiverHangs,
    ReceiverRefuses,
    CameraRefusesLogins,
    CameraOff,
    DiskFull,
}

const FAULTS: [Kind; 7] = [
    Kind::StreamKilled,
    Kind::Receiver500,
    Kind::ReceiverHangs,
    Kind::ReceiverRefuses,
    Kind::CameraRefusesLogins,
    Kind::CameraOff,
    Kind::DiskFull,
];

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::StreamKilled => "rtsp server killed",
            Kind::Receiver500 => "receiver answers 500",
            Kind::ReceiverHangs => "receiver hangs",
            Kind::ReceiverRefuses => "receiver refuses connections",
            Kind::CameraRefusesLogins => "camera refuses logins",
            Kind::CameraOff => "camera off the network",
            Kind::DiskFull => "disk full",
        }
    }

    /// The faults an alert must get through: a cue goes before them, and
    /// its alert is decided while they last. The camera's faults come
    /// between episodes: the move that needs a login is privacy, which
    /// would hold the next cue.
    fn has_cue(self) -> bool {
        !matches!(self, Kind::CameraRefusesLogins | Kind::CameraOff)
    }

    fn alert_in_it(self) -> bool {
        matches!(
            self,
            Kind::Receiver500 | Kind::ReceiverHangs | Kind::ReceiverRefuses | Kind::DiskFull
        )
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// A cue, alerted and acknowledged, nothing broken.
    Plain,
    Fault(Kind),
    /// SIGTERM and a restart between episodes, then a cue.
    Restart,
}

/// The schedule for a run of `total` seconds: a plain phase first (the
/// daemon warm), then the faults in turn (with plain phases between them
/// where the run is long enough for two cycles), the restart, and a plain
/// phase after it. `None` when the run cannot hold every fault once.
fn schedule(total: f64) -> Option<Vec<Phase>> {
    let n = ((total - FIRST_PHASE_S - 10.0) / PHASE_S).floor() as usize;
    let middle = n.checked_sub(3).filter(|m| *m >= FAULTS.len())?;
    let spaced = middle >= 2 * FAULTS.len();
    let mut phases = vec![Phase::Plain];
    let mut f = 0;
    let mut logins_refused_at = f64::NEG_INFINITY;
    for i in 0..middle {
        let slot = FIRST_PHASE_S + (i + 1) as f64 * PHASE_S;
        if spaced && i % 2 == 1 {
            phases.push(Phase::Plain);
            continue;
        }
        // The daemon's login breaker allows 8 login requests in 10
        // minutes (the camera locks its account out for 30 after ten
        // failures): refused logins again within that, it holds back on
        // purpose, longer than a recovery's 60 s. So at most one such
        // fault in any 11 minutes.
        if FAULTS[f % FAULTS.len()] == Kind::CameraRefusesLogins {
            if slot - logins_refused_at < 660.0 {
                f += 1;
            } else {
                logins_refused_at = slot;
            }
        }
        phases.push(Phase::Fault(FAULTS[f % FAULTS.len()]));
        f += 1;
    }
    phases.extend([Phase::Restart, Phase::Plain]);
    Some(phases)
}

/// A cue the soak injected, and what became of it as the soak saw it.
#[derive(Debug, Clone)]
struct Cue {
    t: f64,
    at: chrono::DateTime<chrono::Utc>,
    /// The episode the daemon's answer to the injection named.
    episode: Option<u64>,
    /// The injection's round trip: the API shows the question (ask1).
    question_s: f64,
    /// When the receiver first took the alert (2xx).
    alert_t: Option<f64>,
    ack_due: Option<f64>,
    acked: bool,
    /// The fault whose phase it opened.
    fault: Option<Kind>,
}

impl Cue {
    fn alert_id(&self) -> Option<String> {
        self.episode.map(|e| format!("nuni-ep{e}"))
    }
}

/// A fault as it ran.
#[derive(Debug, Clone)]
struct FaultRun {
    kind: Kind,
    from: f64,
    to: f64,
    /// The cue whose alert it was meant to hold up.
    cue: Option<usize>,
    /// Seconds after the end until the daemon was whole; `None`: not
    /// within `RECOVERY_S`.
    recovered: Option<f64>,
}

/// A request the receiver logged, with when the soak read it.
#[derive(Debug, Clone)]
struct Received {
    t: f64,
    line: Value,
    /// The alert's payload (`body`), parsed.
    body: Value,
}

impl Received {
    fn ok_2xx(&self) -> bool {
        self.line["ok"] == true
            && self.line["status"]
                .as_u64()
                .is_some_and(|s| (200..300).contains(&s))
    }

    fn id(&self) -> Option<&str> {
        self.line["id"].as_str()
    }
}

/// A /healthz sample, with what the schedule had broken then.
#[derive(Debug, Clone)]
struct Sample {
    t: f64,
    rss_mb: u64,
    fds: u64,
    threads: u64,
    status: u16,
    ok: bool,
    problems: Vec<String>,
    source_connected: Option<bool>,
    camera_ok: Option<bool>,
    /// The fault running then, and for how long it had.
    fault: Option<(Kind, f64)>,
    /// Seconds since the last fault ended or the restart (since the start
    /// if neither).
    up_for: f64,
    /// Whether the daemon running then is the one from before the restart.
    first_process: bool,
}

/// Everything the soak runs and knows.
struct Soak {
    start: Instant,
    rt: tokio::runtime::Runtime,
    cfg: PathBuf,
    video: PathBuf,
    fs: PathBuf,
    disk: bool,
    nuni: Option<Nuni>,
    log: Vec<Value>,
    rtsp: Option<RtspServer>,
    rtsp_port: u16,
    mode: PathBuf,
    receiver: Option<Receiver>,
    rx_port: u16,
    emu: Option<tapo_emu::Emulator>,
    emu_cfg: tapo_emu::Config,
    emu_port: u16,
    /// The camera's state while it is off the network.
    emu_device: Option<std::sync::Arc<std::sync::Mutex<tapo_emu::Device>>>,
    filler: Option<PathBuf>,
    received: Vec<Received>,
    cues: Vec<Cue>,
    runs: Vec<FaultRun>,
    /// The fault running now (an index into `runs`).
    active: Option<usize>,
    samples: Vec<Sample>,
    next_sample: f64,
    last_end: f64,
    restarted: Option<f64>,
    restart_note: String,
    failures: Vec<String>,
}

impl Soak {
    fn now(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    fn api(&self) -> String {
        self.nuni.as_ref().unwrap().api.clone()
    }

    /// The daemon's state as the API shows it now (for a failure's words).
    fn state_now(&self) -> String {
        request(&self.api(), "GET", "/api/v1/state", "")
            .and_then(|(_, b)| serde_json::from_str::<Value>(&b).ok())
            .map_or("no answer".into(), |v| {
                format!("{} (episode {})", v["state"], v["episode"])
            })
    }

    /// The cue whose alert and acknowledgement are still to come.
    fn open_cue(&self) -> Option<usize> {
        self.cues.iter().rposition(|c| !c.acked)
    }

    /// Between episodes, nothing broken.
    fn idle(&self) -> bool {
        self.open_cue().is_none() && self.active.is_none()
    }

    /// One round of what goes on underneath the schedule: the daemon's
    /// and the receiver's lines read, the caregiver acknowledging what
    /// reached them, a lost alert noticed, /healthz sampled.
    fn tick(&mut self) {
        let t = self.now();
        if let Some(n) = &self.nuni {
            self.log.extend(n.lines.try_iter());
        }
        self.read_receiver(t);
        if let Some(i) = self.open_cue() {
            let id = self.cues[i].alert_id();
            if self.cues[i].alert_t.is_none() {
                if let Some(r) = self
                    .received
                    .iter()
                    .find(|r| r.ok_2xx() && r.id().is_some() && r.id() == id.as_deref())
                {
                    let seen = r.t;
                    self.cues[i].alert_t = Some(seen);
                    self.cues[i].ack_due = Some(seen + READ_S);
                }
            }
            if self.cues[i].ack_due.is_some_and(|d| t >= d) {
                self.ack(i);
            } else if self.cues[i].alert_t.is_none() && t - self.cues[i].t > ALERT_LOST_S {
                let state = self.state_now();
                let c = &self.cues[i];
                self.failures.push(format!(
                    "the cue at {:.1} s (episode {:?}): no alert reached the receiver within {ALERT_LOST_S:.0} s; the daemon's state then: {state}",
                    c.t, c.episode
                ));
                // The caregiver heard nothing; nuni is let go of it so
                // that the schedule goes on.
                self.ack(i);
            }
        }
        let watching = self.active.is_some()
            || self
                .runs
                .last()
                .is_some_and(|r| r.recovered.is_none() && t - r.to < RECOVERY_S);
        if t >= self.next_sample {
            self.sample(t);
            self.next_sample = t + if watching { 1.0 } else { 5.0 };
        }
        std::thread::sleep(Duration::from_millis(200));
    }

    /// Ticks until `done` holds (true) or `limit` seconds have passed.
    fn wait_until(&mut self, limit: f64, done: impl Fn(&Soak) -> bool) -> bool {
        let end = self.now() + limit;
        loop {
            self.tick();
            if done(self) {
                return true;
            }
            if self.now() > end {
                return false;
            }
        }
    }

    fn sample(&mut self, t: f64) {
        let n = self.nuni.as_ref().unwrap();
        let (rss_mb, fds, threads) = proc_status(n.pid()).unwrap_or_default();
        let (status, v) = healthz(&n.api).unwrap_or((0, Value::Null));
        let fault = self
            .active
            .map(|i| (self.runs[i].kind, t - self.runs[i].from));
        self.samples.push(Sample {
            t,
            rss_mb,
            fds,
            threads,
            status,
            ok: v["ok"] == true,
            problems: v["problems"]
                .as_array()
                .map(|a| {
                    a.iter()
                        .filter_map(|p| p.as_str().map(str::to_owned))
                        .collect()
                })
                .unwrap_or_default(),
            source_connected: v["source"]["connected"].as_bool(),
            camera_ok: v["camera"]["ok"].as_bool(),
            fault,
            up_for: t - self.last_end,
            first_process: self.restarted.is_none(),
        });
    }

    /// Injects a headache cue; the daemon's answer must be its first
    /// question, in an episode of its own.
    fn cue(&mut self, fault: Option<Kind>) -> usize {
        let t = self.now();
        let at = chrono::Utc::now();
        let sent = Instant::now();
        let answer = request(
            &self.api(),
            "POST",
            "/api/v1/inject",
            r#"{"event":"cue","cue":"headache","path":"injected"}"#,
        );
        let question_s = sent.elapsed().as_secs_f64();
        let view: Value = answer
            .as_ref()
            .and_then(|(_, b)| serde_json::from_str(b).ok())
            .unwrap_or(Value::Null);
        let state = view["state"].as_str().unwrap_or("no answer").to_owned();
        let mut episode = view["episode"].as_u64();
        let earlier = self
            .cues
            .iter()
            .any(|c| c.episode.is_some() && c.episode == episode);
        if state != "ask1" || episode.is_none() || earlier {
            self.failures.push(format!(
                "the cue at {t:.1} s started no episode of its own: the daemon answered {:?}, state {state}, episode {episode:?}",
                answer.as_ref().map(|a| a.0)
            ));
            episode = None;
        }
        self.cues.push(Cue {
            t,
            at,
            episode,
            question_s,
            alert_t: None,
            ack_due: None,
            acked: episode.is_none(),
            fault,
        });
        self.cues.len() - 1
    }

    fn ack(&mut self, i: usize) {
        let t = self.now();
        let answer = request(&self.api(), "POST", "/api/v1/ack", "{}");
        let view = answer
            .as_ref()
            .and_then(|(_, b)| serde_json::from_str::<Value>(b).ok())
            .unwrap_or(Value::Null);
        let state = view["state"].as_str();
        // The episode is over: nuni watches the room again (attending to
        // the person in view, or idle).
        if answer.as_ref().map(|a| a.0) != Some(200)
            || !view["episode"].is_null()
            || !matches!(state, Some("idle" | "attend"))
        {
            self.failures.push(format!(
                "the acknowledgement at {t:.1} s of the cue at {:.1} s: answered {:?}, state {state:?} (the episode not over)",
                self.cues[i].t,
                answer.map(|a| a.0)
            ));
        }
        self.cues[i].acked = true;
        self.cues[i].ack_due = None;
    }

    fn begin(&mut self, kind: Kind, cue: Option<usize>) {
        let t = self.now();
        // Sampled every second from the fault's start.
        self.next_sample = t;
        eprintln!("soak: {t:6.1} s  {} (for {FAULT_S:.0} s)", kind.name());
        match kind {
            Kind::StreamKilled => self.rtsp.take().unwrap().kill(),
            Kind::Receiver500 => self.receiver.as_ref().unwrap().set("500"),
            Kind::ReceiverHangs => self.receiver.as_ref().unwrap().set("hang"),
            Kind::ReceiverRefuses => {
                self.tick();
                drop(self.receiver.take());
            }
            Kind::CameraRefusesLogins => {
                let e = self.emu.as_ref().unwrap();
                e.block_logins(FAULT_S as u64);
                e.expire_sessions();
                // A move the camera must log in for: privacy (the wall).
                post(
                    &self.api(),
                    "/api/v1/inject",
                    r#"{"event":"privacy","on":true}"#,
                );
            }
            Kind::CameraOff => {
                // Off the network, not rebooted: it comes back as it was.
                let e = self.emu.take().unwrap();
                self.emu_device = Some(e.device.clone());
                drop(e);
                post(
                    &self.api(),
                    "/api/v1/inject",
                    r#"{"event":"privacy","on":true}"#,
                );
            }
            Kind::DiskFull => {
                if self.disk {
                    // The write-ahead log emptied first: a log that has
                    // grown keeps room inside it, and a write that fits
                    // there succeeds on a full disk (seen from the third
                    // disk-full of an hour on). Then every write must grow
                    // a file, and fails.
                    if let Ok(db) = rusqlite::Connection::open(self.fs.join("state/nuni.db")) {
                        let _ = db.query_row("PRAGMA wal_checkpoint(TRUNCATE)", [], |_| Ok(()));
                    }
                    let p = self.fs.join("filler");
                    let _ = Command::new("dd")
                        .args(["if=/dev/zero", "bs=1M", "count=64", "status=none"])
                        .arg(format!("of={}", p.display()))
                        // It fails when the disk is full: that is the point.
                        .stderr(Stdio::null())
                        .status();
                    self.filler = Some(p);
                }
            }
        }
        self.runs.push(FaultRun {
            kind,
            from: t,
            to: f64::NAN,
            cue,
            recovered: None,
        });
        self.active = Some(self.runs.len() - 1);
    }

    fn end(&mut self) {
        let t = self.now();
        let i = self.active.take().unwrap();
        let kind = self.runs[i].kind;
        eprintln!("soak: {t:6.1} s  {} over", kind.name());
        match kind {
            Kind::StreamKilled => {
                self.rtsp = Some(RtspServer::start(&self.video, self.rtsp_port, None));
            }
            Kind::Receiver500 | Kind::ReceiverHangs => self.receiver.as_ref().unwrap().set("ok"),
            Kind::ReceiverRefuses => {
                std::fs::write(&self.mode, "ok").unwrap();
                self.receiver = Some(Receiver::start(self.rx_port, &self.mode));
            }
            Kind::CameraRefusesLogins => {
                post(
                    &self.api(),
                    "/api/v1/inject",
                    r#"{"event":"privacy","on":false}"#,
                );
            }
            Kind::CameraOff => {
                let device = self.emu_device.take().unwrap();
                let e = self.rt.block_on(tapo_emu::Emulator::start_with(
                    self.emu_cfg.clone(),
                    self.emu_port,
                    device,
                ));
                self.emu = Some(e);
                post(
                    &self.api(),
                    "/api/v1/inject",
                    r#"{"event":"privacy","on":false}"#,
                );
            }
            Kind::DiskFull => {
                if let Some(p) = self.filler.take() {
                    let _ = std::fs::remove_file(p);
                }
            }
        }
        self.runs[i].to = t;
        self.last_end = t;
    }

    /// Whether the daemon is whole again after the fault `i`.
    fn recovered(&self, i: usize) -> bool {
        let r = &self.runs[i];
        let h = self.samples.last().filter(|s| s.t >= r.to);
        let alert = || r.cue.is_some_and(|c| self.cues[c].alert_t.is_some());
        match r.kind {
            Kind::StreamKilled => h.is_some_and(|h| h.source_connected == Some(true)),
            Kind::Receiver500 | Kind::ReceiverHangs | Kind::ReceiverRefuses => alert(),
            Kind::CameraRefusesLogins | Kind::CameraOff => {
                h.is_some_and(|h| h.camera_ok == Some(true))
            }
            Kind::DiskFull => alert() && h.is_some_and(|h| h.ok),
        }
    }

    fn fault_phase(&mut self, kind: Kind) {
        let cue = kind.has_cue().then(|| self.cue(Some(kind)));
        if let Some(c) = cue {
            let at = self.cues[c].t + FAULT_AFTER_CUE_S;
            self.wait_until(FAULT_AFTER_CUE_S + 1.0, |s| s.now() >= at);
        }
        self.begin(kind, cue);
        let until = self.now() + FAULT_S;
        self.wait_until(FAULT_S + 1.0, |s| s.now() >= until);
        self.end();
        let i = self.runs.len() - 1;
        if self.wait_until(RECOVERY_S, |s| s.recovered(i)) {
            self.runs[i].recovered = Some(self.now() - self.runs[i].to);
        } else {
            self.failures.push(format!(
                "{}: the daemon was not whole within {RECOVERY_S:.0} s of its end",
                kind.name()
            ));
        }
    }

    fn restart(&mut self) {
        let t = self.now();
        eprintln!("soak: {t:6.1} s  SIGTERM and restart");
        self.tick();
        let (code, took) = self.nuni.take().unwrap().stop(&mut self.log);
        if code != Some(0) {
            self.failures
                .push(format!("SIGTERM before the restart: exit {code:?}"));
        }
        let t0 = Instant::now();
        self.nuni = Some(Nuni::start(&self.cfg, &mut self.log));
        self.restart_note = format!(
            "stopped in {:.2} s (exit {code:?}), watching again {:.2} s after the start",
            took.as_secs_f64(),
            t0.elapsed().as_secs_f64()
        );
        self.restarted = Some(t);
        self.last_end = self.now();
    }
}

fn presets() -> Vec<(String, String, f64, f64)> {
    vec![
        ("1".into(), "home".into(), 0.0, 0.0),
        ("2".into(), "wall".into(), 170.0, 0.0),
    ]
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    if v.is_empty() {
        return f64::NAN;
    }
    v[((v.len() as f64 - 1.0) * p).round() as usize]
}

#[test]
#[ignore = "the soak: run it with scripts/soak [MINUTES]"]
fn soak() {
    let minutes: f64 = std::env::var("NUNI_SOAK_MINUTES")
        .ok()
        .and_then(|m| m.parse().ok())
        .unwrap_or(6.0);
    let total = minutes * 60.0;
    let Some(phases) = schedule(total) else {
        panic!(
            "a {minutes}-minute soak cannot hold every fault once: it needs {:.0} minutes at least",
            ((FIRST_PHASE_S + 10.0 + (FAULTS.len() + 3) as f64 * PHASE_S) / 60.0).ceil()
        );
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    eprintln!(
        "soak: {minutes} min, {} phases, in {}",
        phases.len(),
        dir.path().display()
    );

    // The state directory on its own small filesystem, so that it can be
    // filled (root only; otherwise that fault is skipped and said so).
    let fs = dir.path().join("fs");
    std::fs::create_dir_all(&fs).unwrap();
    let disk = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=48m", "tmpfs"])
        .arg(&fs)
        .status()
        .is_ok_and(|s| s.success());
    struct Unmount(PathBuf, bool);
    impl Drop for Unmount {
        fn drop(&mut self) {
            if self.1 {
                let _ = Command::new("umount").arg("-l").arg(&self.0).status();
            }
        }
    }
    let _unmount = Unmount(fs.clone(), disk);
    let state = fs.join("state");

    // Longer than the run: a phase held up by a fault delays the rest.
    let video = soak_video(dir.path(), minutes + 10.0);
    let rtsp = RtspServer::start(&video, 0, None);
    let rtsp_port = rtsp.port;
    let mode = dir.path().join("receiver-mode");
    let receiver = Receiver::start(0, &mode);
    let rx_port = receiver.port;
    let emu_cfg = tapo_emu::Config::new(tapo_emu::Login::Tpap, CAMERA_PW);
    let emu = rt.block_on(tapo_emu::Emulator::start(emu_cfg.clone()));
    emu.dev().presets = presets();
    let emu_port = emu.port();

    let cfg = dir.path().join("nuni.toml");
    std::fs::write(
        &cfg,
        format!(
            "[daemon]\nstate_dir = \"{state}\"\n\
             [api]\nlisten = \"127.0.0.1:0\"\ntoken = {{ value = \"{TOKEN}\" }}\n\
             [source]\nurl = \"rtsp://127.0.0.1:{rtsp_port}/stream2\"\n\
             [inference]\npose_model = \"{root}/models/yolo11n-pose.onnx\"\nproviders = [\"cpu\"]\n\
             [controller]\nask_s = {ASK_S}\nwait_s = {WAIT_S}\n\
             [camera]\nbackend = \"tapo\"\nhost = \"127.0.0.1\"\nport = {emu_port}\npassword = {{ env = \"NUNI_SOAK_CAMERA_PW\" }}\nstep_pause_s = 0.1\nretry_initial_s = 1.0\nretry_max_s = 4.0\n\
             [alerts]\ntimeout_s = 2.0\nretry_initial_s = 1.0\nretry_max_s = 4.0\n\
             [[alerts.webhook]]\nname = \"family\"\nurl = \"http://127.0.0.1:{rx_port}/hook\"\nsecret = {{ value = \"{SECRET}\" }}\n",
            state = state.display(),
            root = env!("CARGO_MANIFEST_DIR"),
        ),
    )
    .unwrap();

    let mut log = Vec::new();
    let nuni = Nuni::start(&cfg, &mut log);
    let mut s = Soak {
        start: Instant::now(),
        rt,
        cfg,
        video,
        fs,
        disk,
        nuni: Some(nuni),
        log,
        rtsp: Some(rtsp),
        rtsp_port,
        mode,
        receiver: Some(receiver),
        rx_port,
        emu: Some(emu),
        emu_cfg,
        emu_port,
        emu_device: None,
        filler: None,
        received: Vec::new(),
        cues: Vec::new(),
        runs: Vec::new(),
        active: None,
        samples: Vec::new(),
        next_sample: 0.0,
        last_end: 0.0,
        restarted: None,
        restart_note: String::new(),
        failures: Vec::new(),
    };

    for (k, phase) in phases.iter().enumerate() {
        let slot = FIRST_PHASE_S + k as f64 * PHASE_S;
        if !s.wait_until(slot - s.now() + ALERT_LOST_S, |s| {
            s.now() >= slot && s.idle()
        }) {
            let state = s.state_now();
            s.failures.push(format!(
                "phase {k} ({phase:?}) could not start: the last episode never ended (the daemon's state: {state})"
            ));
            continue;
        }
        match *phase {
            Phase::Plain => {
                s.cue(None);
            }
            Phase::Fault(kind) if kind == Kind::DiskFull && !disk => {
                s.cue(None);
            }
            Phase::Fault(kind) => s.fault_phase(kind),
            Phase::Restart => {
                s.restart();
                // The new process must start episodes as the old one did.
                s.cue(None);
            }
        }
    }
    // The last episode to its end, then the last deliveries.
    s.wait_until(ALERT_LOST_S + READ_S + 1.0, Soak::idle);
    s.wait_until(2.0, |_| false);
    let ran_for = s.now();
    let (code, took) = s.nuni.take().unwrap().stop(&mut s.log);
    let t = s.now();
    s.read_receiver(t);
    drop(s.rtsp.take());
    judge(s, &state, ran_for, minutes, code, took);
}

impl Soak {
    /// What the receiver has logged since the last look, as read at `t`.
    fn read_receiver(&mut self, t: f64) {
        if let Some(r) = &self.receiver {
            for line in r.proc.lines.try_iter() {
                let body = line["body"]
                    .as_str()
                    .and_then(|b| serde_json::from_str(b).ok())
                    .unwrap_or(Value::Null);
                self.received.push(Received { t, line, body });
            }
        }
    }
}

/// How many samples a check looked at, so that a check nothing exercised
/// fails instead of passing.
#[derive(Default)]
struct Exercised(BTreeMap<&'static str, usize>);

impl Exercised {
    fn saw(&mut self, check: &'static str) {
        *self.0.entry(check).or_default() += 1;
    }

    fn declare(&mut self, check: &'static str) {
        self.0.entry(check).or_default();
    }
}

fn judge(s: Soak, state: &Path, ran_for: f64, minutes: f64, code: Option<i32>, took: Duration) {
    let mut failures = s.failures.clone();
    let mut checks = Exercised::default();
    if code != Some(0) {
        failures.push(format!("final SIGTERM: exit {code:?}"));
    }

    // ---- Alerts: one per cue, exactly once, this cue's --------------------
    let expected: BTreeMap<String, &Cue> = s
        .cues
        .iter()
        .filter_map(|c| c.alert_id().map(|a| (a, c)))
        .collect();
    let bad_signatures = s.received.iter().filter(|r| r.line["ok"] != true).count();
    if bad_signatures > 0 {
        failures.push(format!(
            "{bad_signatures} requests failed signature verification"
        ));
    }
    for (id, c) in &expected {
        let took: Vec<&Received> = s
            .received
            .iter()
            .filter(|r| r.ok_2xx() && r.id() == Some(id))
            .collect();
        match took.len() {
            1 => {
                let data = &took[0].body["data"];
                let cue_at: Option<chrono::DateTime<chrono::Utc>> =
                    data["cue_at"].as_str().and_then(|t| t.parse().ok());
                let off = cue_at.map(|a| (a - c.at).num_milliseconds());
                if data["episode_id"].as_u64() != c.episode
                    || !off.is_some_and(|o| (-1_000..=1_000).contains(&o))
                {
                    failures.push(format!(
                        "alert {id} is not the cue's at {:.1} s: episode {}, cue_at {} ({off:?} ms from the cue)",
                        c.t, data["episode_id"], data["cue_at"]
                    ));
                }
            }
            0 => failures.push(format!(
                "alert {id} (the cue at {:.1} s) never reached the receiver",
                c.t
            )),
            n => failures.push(format!(
                "alert {id} (the cue at {:.1} s) taken {n} times",
                c.t
            )),
        }
    }
    for r in s.received.iter().filter(|r| r.ok_2xx()) {
        let id = r.id().unwrap_or("?");
        if !expected.contains_key(id) {
            failures.push(format!(
                "the receiver got {id} ({} {}), which no injected cue started",
                r.body["data"]["cue"], r.body["data"]["path"]
            ));
        }
    }
    // An alert with nothing in its way is decided on time and delivered at
    // once: a doubled wait or a stalled sender fails here.
    let mut plain: Vec<f64> = s
        .cues
        .iter()
        .filter(|c| c.fault.is_none())
        .filter_map(|c| c.alert_t.map(|a| a - c.t))
        .collect();
    for c in s.cues.iter().filter(|c| c.fault.is_none()) {
        if let Some(a) = c.alert_t {
            checks.saw("an alert with nothing in its way arrives on time");
            let after = a - c.t;
            // The receiver is read every 0.2 s.
            if !(ALERT_AFTER_S - 0.5..=ALERT_AFTER_S + 2.0).contains(&after) {
                failures.push(format!(
                    "the cue at {:.1} s: its alert reached the receiver {after:.1} s later, not about {ALERT_AFTER_S} s",
                    c.t
                ));
            }
        }
    }

    // ---- Episodes: each cue's, in the records, ended by the caregiver -----
    let db = rusqlite::Connection::open_with_flags(
        state.join("nuni.db"),
        rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY,
    )
    .expect("the records database opens");
    type Row = (Option<String>, Option<String>, i64);
    let mut rows: BTreeMap<u64, Row> = BTreeMap::new();
    {
        let mut q = db
            .prepare("SELECT id, ended_by, alert_id, started_ms FROM episodes")
            .unwrap();
        let it = q
            .query_map([], |r| {
                Ok((
                    r.get::<_, i64>(0)? as u64,
                    (r.get(1)?, r.get(2)?, r.get(3)?),
                ))
            })
            .unwrap();
        for row in it {
            let (id, v) = row.unwrap();
            rows.insert(id, v);
        }
    }
    for c in s.cues.iter() {
        let Some(e) = c.episode else { continue };
        match rows.get(&e) {
            None => failures.push(format!(
                "episode {e} (the cue at {:.1} s) is not in the records",
                c.t
            )),
            Some((ended_by, alert_id, started_ms)) => {
                let want = format!("nuni-ep{e}");
                // This cue's: it started when the cue came.
                let off = started_ms - c.at.timestamp_millis();
                if ended_by.as_deref() != Some("caregiver_ack")
                    || alert_id.as_deref() != Some(want.as_str())
                    || !(-1_000..=1_000).contains(&off)
                {
                    failures.push(format!(
                        "episode {e} (the cue at {:.1} s) recorded ended by {ended_by:?} with alert {alert_id:?}, started {off} ms from the cue",
                        c.t
                    ));
                }
            }
        }
    }
    let ours: BTreeSet<u64> = s.cues.iter().filter_map(|c| c.episode).collect();
    for e in rows.keys().filter(|e| !ours.contains(e)) {
        failures.push(format!(
            "episode {e} in the records, which no injected cue started"
        ));
    }
    let report = Command::new(env!("CARGO_BIN_EXE_nuni"))
        .args(["report", "--json", "--state-dir"])
        .arg(state)
        .output()
        .unwrap();
    let nights: Value = serde_json::from_slice(&report.stdout).unwrap_or(Value::Null);
    let reported: u64 = nights
        .as_array()
        .map(|a| a.iter().filter_map(|n| n["episodes"].as_u64()).sum())
        .unwrap_or(0);
    if reported != ours.len() as u64 {
        failures.push(format!(
            "nuni report has {reported} episodes, the soak's cues started {}",
            ours.len()
        ));
    }

    // ---- Each fault did what it was meant to --------------------------------
    for r in &s.runs {
        let name = r.kind.name();
        let cue = r.cue.map(|c| &s.cues[c]);
        let id = cue.and_then(Cue::alert_id);
        let during: Vec<&Sample> = s
            .samples
            .iter()
            .filter(|x| x.fault.is_some_and(|(k, _)| k == r.kind) && x.t >= r.from && x.t < r.to)
            .collect();
        if r.kind.alert_in_it() {
            // The alert was decided while the fault lasted (the payload's
            // own time, against the soak's).
            let decided = id.as_deref().and_then(|id| {
                s.received
                    .iter()
                    .find(|x| x.id() == Some(id))
                    .and_then(|x| x.body["data"]["alert_at"].as_str())
                    .and_then(|a| a.parse::<chrono::DateTime<chrono::Utc>>().ok())
            });
            let c = cue.unwrap();
            let at = decided.map(|d| (d - c.at).num_milliseconds() as f64 / 1000.0 + c.t);
            checks.declare("a fault's alert was decided while it lasted");
            match at {
                Some(at) if at >= r.from && at < r.to => {
                    checks.saw("a fault's alert was decided while it lasted")
                }
                _ => failures.push(format!(
                    "{name} ({:.1}-{:.1} s): its cue's alert was decided at {at:?}, not while it lasted",
                    r.from, r.to
                )),
            }
        }
        let took_it = |status: u64| {
            s.received
                .iter()
                .filter(|x| x.id() == id.as_deref() && x.line["status"] == status)
                .count()
        };
        match r.kind {
            Kind::StreamKilled => {
                checks.declare("the stream down 6 s: /healthz says it");
                for x in during.iter().filter(|x| x.t - r.from >= 6.0) {
                    checks.saw("the stream down 6 s: /healthz says it");
                    if x.source_connected != Some(false) {
                        failures.push(format!(
                            "{:.0} s: the stream was down {:.0} s, /healthz said connected",
                            x.t,
                            x.t - r.from
                        ));
                    }
                }
            }
            Kind::Receiver500 => {
                checks.declare("the receiver's 500 was answered by a retry");
                if took_it(500) > 0 {
                    checks.saw("the receiver's 500 was answered by a retry");
                } else {
                    failures.push(format!(
                        "{name}: nuni never tried the alert while it lasted"
                    ));
                }
            }
            Kind::ReceiverHangs => {
                checks.declare("a hanging receiver was given up on and retried");
                if took_it(503) > 0 {
                    checks.saw("a hanging receiver was given up on and retried");
                } else {
                    failures.push(format!("{name}: nuni never tried the alert while it hung"));
                }
            }
            Kind::ReceiverRefuses => {
                // Decided while it was down (checked above), so refused at
                // least once: once it is back, the next retry (at most
                // retry_max_s = 4 s away) delivers it.
                checks.declare("an alert refused is delivered within 6 s of the receiver's return");
                if let Some(a) = cue.and_then(|c| c.alert_t) {
                    checks.saw("an alert refused is delivered within 6 s of the receiver's return");
                    if a - r.to > 6.0 {
                        failures.push(format!(
                            "{name}: its alert reached the receiver {:.1} s after it was back",
                            a - r.to
                        ));
                    }
                }
            }
            Kind::DiskFull => {
                // The alert's commit failed on the full disk: /healthz
                // says so until a write succeeds. (A later write may find
                // room in pages SQLite already holds; then it is right to
                // stop saying it, so one sample saying it is the check.)
                checks.declare("a write failed on the full disk: /healthz says it");
                let decided = cue.map_or(f64::INFINITY, |c| c.t + ALERT_AFTER_S);
                let after: Vec<&&Sample> = during.iter().filter(|x| x.t >= decided + 1.0).collect();
                if !after.is_empty() {
                    checks.saw("a write failed on the full disk: /healthz says it");
                    if !after
                        .iter()
                        .any(|x| x.problems.iter().any(|p| p.contains("cannot be written")))
                    {
                        failures.push(format!(
                            "{name}: the alert could not be written, and /healthz never said so in {} samples: {:?}",
                            after.len(),
                            after.iter().map(|x| &x.problems).collect::<Vec<_>>()
                        ));
                    }
                }
            }
            Kind::CameraRefusesLogins | Kind::CameraOff => {
                // The move to privacy needs the camera: 3 s on, /healthz
                // knows it failed (retries come every 1-4 s).
                // (Not in its last second: the emulator lets logins in
                // again on its own timer, at about the fault's end.)
                checks.declare("the camera unreachable 3 s: /healthz says it");
                for x in during
                    .iter()
                    .filter(|x| x.t - r.from >= 3.0 && x.t - r.from < FAULT_S - 1.0)
                {
                    checks.saw("the camera unreachable 3 s: /healthz says it");
                    if x.camera_ok != Some(false) {
                        failures.push(format!(
                            "{:.0} s: {name} for {:.0} s, /healthz said the camera was ok",
                            x.t,
                            x.t - r.from
                        ));
                    }
                }
            }
        }
    }

    // ---- /healthz honest throughout ----------------------------------------
    for c in [
        "nothing down: /healthz ok and the stream connected",
        "nothing down 20 s: the camera ok",
    ] {
        checks.declare(c);
    }
    for x in &s.samples {
        if x.fault.is_none() && x.up_for >= 8.0 {
            checks.saw("nothing down: /healthz ok and the stream connected");
            if x.status != 200 || !x.ok {
                failures.push(format!(
                    "{:.0} s: nothing down, /healthz {} {:?}",
                    x.t, x.status, x.problems
                ));
            }
            if x.source_connected != Some(true) {
                failures.push(format!(
                    "{:.0} s: nothing down, the stream not connected",
                    x.t
                ));
            }
        }
        if x.fault.is_none() && x.up_for >= 20.0 {
            checks.saw("nothing down 20 s: the camera ok");
            if x.camera_ok != Some(true) {
                failures.push(format!(
                    "{:.0} s: nothing down for 20 s, the camera not ok",
                    x.t
                ));
            }
        }
        if x.status == 503 && x.problems.is_empty() {
            failures.push(format!("{:.0} s: /healthz 503 naming nothing", x.t));
        }
        if x.status == 200 && !x.ok {
            failures.push(format!("{:.0} s: /healthz 200 but not ok", x.t));
        }
    }

    // ---- Resources ----------------------------------------------------------
    // After the first minute (models loaded, pools warm), the last third
    // against the first, of the one process that ran until the restart
    // (a fresh process's RSS is not the old one's).
    let warm: Vec<&Sample> = s
        .samples
        .iter()
        .filter(|x| x.first_process && x.t >= 60.0)
        .collect();
    let third = (warm.len() / 3).max(1);
    let (first, last) = (
        &warm[..third.min(warm.len())],
        &warm[warm.len().saturating_sub(third)..],
    );
    let max = |v: &[&Sample], f: fn(&Sample) -> u64| v.iter().map(|x| f(x)).max().unwrap_or(0);
    let (fd0, fd1) = (max(first, |x| x.fds), max(last, |x| x.fds));
    let (th0, th1) = (max(first, |x| x.threads), max(last, |x| x.threads));
    // The highest of each third: one early sample is the allocator's
    // warm-up, not a leak; a leak raises the whole last third.
    let (rss0, rss1) = (max(first, |x| x.rss_mb), max(last, |x| x.rss_mb));
    let rss_max = s.samples.iter().map(|x| x.rss_mb).max().unwrap_or(0);
    checks.declare("resources: first and last third before the restart");
    if warm.len() >= 6 {
        checks.saw("resources: first and last third before the restart");
    }
    if fd1 > fd0 + 4 {
        failures.push(format!("open fds grew: {fd0} -> {fd1}"));
    }
    if th1 > th0 + 4 {
        failures.push(format!("threads grew: {th0} -> {th1}"));
    }
    // The daemon's RSS takes one step of about 55 MB at some point of a
    // run, or none (one process: 175 MB, then 234 MB 80 s later; another
    // flat at 187-188 MB; a 20-minute soak's highest 231 MB, the same as
    // the 3-minute runs'): an allocation of the model's, made once. Growth
    // beyond that one step is a leak.
    if rss1 > rss0 + RSS_STEP_MB + 40 {
        failures.push(format!("RSS grew by {} MB: {rss0} -> {rss1}", rss1 - rss0));
    }
    for (check, n) in &checks.0 {
        if *n == 0 {
            failures.push(format!("the check \"{check}\" never ran"));
        }
    }

    // ---- Figures ------------------------------------------------------------
    let mut question: Vec<f64> = s
        .cues
        .iter()
        .filter(|c| c.episode.is_some())
        .map(|c| c.question_s)
        .collect();
    let delivered_unpersisted = s
        .log
        .iter()
        .filter(|v| {
            v["message"]
                .as_str()
                .is_some_and(|m| m.contains("delivering it from memory"))
        })
        .count();
    let taken_once = expected
        .keys()
        .filter(|id| {
            s.received
                .iter()
                .filter(|r| r.ok_2xx() && r.id() == Some(id.as_str()))
                .count()
                == 1
        })
        .count();
    println!(
        "\nsoak: {minutes} min ({ran_for:.0} s as run), release build, {} on this machine",
        std::env::consts::ARCH
    );
    println!("| figure | value |\n|---|---|");
    println!(
        "| cues injected / starting an episode of their own / in the records, ended by the caregiver | {} / {} / {} |",
        s.cues.len(),
        ours.len(),
        s.cues
            .iter()
            .filter_map(|c| c.episode)
            .filter(|e| rows
                .get(e)
                .is_some_and(|r| r.0.as_deref() == Some("caregiver_ack")))
            .count()
    );
    println!(
        "| alerts expected (one per episode) / taken exactly once by the receiver | {} / {taken_once} |",
        expected.len()
    );
    println!("| alerts delivered from memory (disk full) | {delivered_unpersisted} |");
    println!("| requests with a bad signature | {bad_signatures} |");
    println!("| episodes in `nuni report` | {reported} |");
    println!(
        "| RSS first / last third before the restart (max), max overall (MB) | {rss0} / {rss1} / {rss_max} |"
    );
    println!("| open fds, first / last third before the restart (max) | {fd0} / {fd1} |");
    println!("| threads, first / last third before the restart (max) | {th0} / {th1} |");
    println!(
        "| question (injection answered with ask1) p50 / p99 / max | {:.3} / {:.3} / {:.3} s |",
        percentile(&mut question, 0.5),
        percentile(&mut question, 0.99),
        percentile(&mut question, 1.0)
    );
    println!(
        "| alert with nothing in its way, cue to receiver (decided at {ALERT_AFTER_S} s) p50 / max | {:.2} / {:.2} s |",
        percentile(&mut plain, 0.5),
        percentile(&mut plain, 1.0)
    );
    println!(
        "| final SIGTERM | exit {code:?} in {:.2} s |",
        took.as_secs_f64()
    );
    println!(
        "\n| fault | at | for | /healthz named it (samples) | its alert reached the receiver | whole again after it ended |\n|---|---|---|---|---|---|"
    );
    for r in &s.runs {
        let during: Vec<&Sample> = s
            .samples
            .iter()
            .filter(|x| x.fault.is_some_and(|(k, _)| k == r.kind) && x.t >= r.from && x.t < r.to)
            .collect();
        let named = |x: &&&Sample| match r.kind {
            Kind::StreamKilled => x.source_connected == Some(false),
            Kind::CameraRefusesLogins | Kind::CameraOff => x.camera_ok == Some(false),
            Kind::DiskFull => x.problems.iter().any(|p| p.contains("cannot be written")),
            _ => !x.ok,
        };
        // A receiver that fails for seconds is no problem of the
        // daemon's: the alert waits in the outbox.
        let named = if matches!(
            r.kind,
            Kind::Receiver500 | Kind::ReceiverHangs | Kind::ReceiverRefuses
        ) {
            "-".to_owned()
        } else {
            format!(
                "{} of {}",
                during.iter().filter(named).count(),
                during.len()
            )
        };
        let alert = r
            .cue
            .and_then(|c| {
                s.cues[c].alert_t.map(|a| match a - r.to {
                    d if d >= 0.0 => format!("{d:.1} s after it ended"),
                    d => format!("while it lasted ({:.1} s before its end)", -d),
                })
            })
            .unwrap_or_else(|| "-".into());
        let back = if r.kind == Kind::DiskFull && !s.disk {
            "skipped (cannot mount a tmpfs: not root?)".to_owned()
        } else {
            r.recovered
                .map_or(format!("not within {RECOVERY_S:.0} s"), |b| {
                    format!("{b:.1} s")
                })
        };
        println!(
            "| {} | {:.0} s | {:.0} s | {named} | {alert} | {back} |",
            r.kind.name(),
            r.from,
            r.to - r.from
        );
    }
    if let Some(at) = s.restarted {
        println!(
            "| SIGTERM and restart | {at:.0} s | - | - | {} |",
            s.restart_note
        );
    }
    println!("\n| check | samples or faults it judged |\n|---|---|");
    for (check, n) in &checks.0 {
        println!("| {check} | {n} |");
    }
    if !failures.is_empty() {
        // The whole run's log, kept where the temporary directory is not:
        // a failure far from the end needs more than the last lines.
        let kept = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!(
            "soak-{}.log",
            chrono::Utc::now().format("%Y%m%dT%H%M%SZ")
        ));
        let all: String = s.log.iter().map(|v| format!("{v}\n")).collect();
        let kept_note = match std::fs::write(&kept, all) {
            Ok(()) => format!("the daemon's whole log: {}", kept.display()),
            Err(e) => format!("the daemon's log could not be kept: {e}"),
        };
        let tail: Vec<String> = s.log.iter().rev().take(40).map(|v| v.to_string()).collect();
        panic!(
            "soak failed:\n  {}\n{kept_note}\nlast log lines:\n{}",
            failures.join("\n  "),
            tail.into_iter().rev().collect::<Vec<_>>().join("\n")
        );
    }
}
