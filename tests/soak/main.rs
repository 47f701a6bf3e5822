//! The soak: the release daemon for MINUTES on a looping video of real
//! photographs of people served by the RTSP test server, with the real pose
//! model, a caregiver receiver that verifies signatures (the PyPI
//! `standardwebhooks` package), the Tapo camera emulator, a cue injected
//! every 30 s, and a schedule of faults: the RTSP server killed and
//! restarted; the receiver answering 500s, hanging, and refusing
//! connections; the camera refusing logins and dropping off the network;
//! the state directory's disk filled and freed; one SIGTERM and restart.
//!
//! Every 10 s it samples RSS, open fds, threads and `/healthz`. At the end it
//! checks: every decided alert acknowledged by the receiver exactly once
//! with a valid signature; every episode in `nuni report`; no growth in fds
//! or threads; bounded RSS growth; `/healthz` honest throughout. It prints a
//! table of the figures and each fault's recovery time.
//!
//! Run through `scripts/soak [MINUTES]` (a release build); `cargo test`
//! skips it (`#[ignore]`).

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
    fn stop(mut self, log: &mut Vec<Value>) -> (Option<i32>, Duration) {
        let t = Instant::now();
        sigterm(&self.child);
        let code = self.child.wait().unwrap().code();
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

/// The one-time step in the daemon's RSS that is no leak (see where it
/// is used).
const RSS_STEP_MB: u64 = 64;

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
    /// What was down at the time, as the schedule made it.
    faults: Vec<&'static str>,
    /// How long the oldest of those has been down.
    down_for: f64,
    wall: chrono::DateTime<chrono::Utc>,
    up_for: f64,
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

/// A fault: what it is, when it starts and ends (seconds into the run).
#[derive(Debug, Clone, Copy)]
struct Fault {
    name: &'static str,
    from: f64,
    to: f64,
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    if v.is_empty() {
        return f64::NAN;
    }
    v[((v.len() as f64 - 1.0) * p).round() as usize]
}

fn ts(v: &Value) -> Option<chrono::DateTime<chrono::Utc>> {
    v["timestamp"].as_str()?.parse().ok()
}

#[test]
#[ignore = "the soak: run it with scripts/soak [MINUTES]"]
fn soak() {
    let minutes: f64 = std::env::var("NUNI_SOAK_MINUTES")
        .ok()
        .and_then(|m| m.parse().ok())
        .unwrap_or(3.0);
    let total = minutes * 60.0;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    eprintln!("soak: {minutes} min in {}", dir.path().display());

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

    let video = soak_video(dir.path(), minutes);
    let rtsp = RtspServer::start(&video, 0, None);
    let rtsp_port = rtsp.port;
    let mut rtsp = Some(rtsp);
    let mode = dir.path().join("receiver-mode");
    let mut receiver = Some(Receiver::start(0, &mode));
    let rx_port = receiver.as_ref().unwrap().port;
    let emu_cfg = tapo_emu::Config::new(tapo_emu::Login::Tpap, CAMERA_PW);
    let emu = rt.block_on(tapo_emu::Emulator::start(emu_cfg.clone()));
    emu.dev().presets = vec![
        ("1".into(), "home".into(), 0.0, 0.0),
        ("2".into(), "wall".into(), 170.0, 0.0),
    ];
    let emu_port = emu.port();
    let mut emu = Some(emu);

    let cfg = dir.path().join("nuni.toml");
    std::fs::write(
        &cfg,
        format!(
            "[daemon]\nstate_dir = \"{state}\"\n\
             [api]\nlisten = \"127.0.0.1:0\"\ntoken = {{ value = \"{TOKEN}\" }}\n\
             [source]\nurl = \"rtsp://127.0.0.1:{rtsp_port}/stream2\"\n\
             [inference]\npose_model = \"{root}/models/yolo11n-pose.onnx\"\nproviders = [\"cpu\"]\n\
             [camera]\nbackend = \"tapo\"\nhost = \"127.0.0.1\"\nport = {emu_port}\npassword = {{ env = \"NUNI_SOAK_CAMERA_PW\" }}\nstep_pause_s = 0.1\nretry_initial_s = 1.0\nretry_max_s = 4.0\n\
             [alerts]\ntimeout_s = 2.0\nretry_initial_s = 1.0\nretry_max_s = 4.0\n\
             [[alerts.webhook]]\nname = \"family\"\nurl = \"http://127.0.0.1:{rx_port}/hook\"\nsecret = {{ value = \"{SECRET}\" }}\n",
            state = state.display(),
            root = env!("CARGO_MANIFEST_DIR"),
        ),
    )
    .unwrap();

    let at = |f: f64| (total * f).round();
    // One after another, never two at once, so that each recovery is its
    // own.
    let window = (total * 0.07).clamp(10.0, 120.0);
    let fault = |name, f: f64, len: f64| Fault {
        name,
        from: at(f),
        to: at(f) + len,
    };
    let faults = [
        fault("rtsp server killed", 0.14, 10.0),
        fault("receiver answers 500", 0.22, window),
        fault("receiver hangs", 0.30, window),
        fault("receiver refuses connections", 0.38, window),
        fault("camera refuses logins", 0.46, window),
        fault("camera off the network", 0.54, window),
        fault("disk full", 0.62, window),
    ];
    let restart_at = at(0.80);
    // A cue every 25 s: asked, unanswered, alerted 21 s later, acknowledged
    // 23 s after the cue, and the next one.
    let cues: Vec<f64> = (0..)
        .map(|i| 15.0 + 25.0 * i as f64)
        .take_while(|t| *t < total - 30.0)
        .collect();

    let mut log: Vec<Value> = Vec::new();
    let mut rx_seen: Vec<Value> = Vec::new();
    let mut nuni = Some(Nuni::start(&cfg, &mut log));
    let start = Instant::now();
    let now = || start.elapsed().as_secs_f64();
    let mut samples: Vec<Sample> = Vec::new();
    let mut next_sample = 0.0;
    let mut injected: Vec<(chrono::DateTime<chrono::Utc>, f64)> = Vec::new();
    let mut cue_i = 0;
    let mut acks: Vec<f64> = Vec::new();
    let mut started = [false; 7];
    let mut ended = [false; 7];
    let mut recovery: BTreeMap<&str, String> = BTreeMap::new();
    // Recovery watches: (fault index, ended at, what to wait for).
    let mut watching: Vec<(usize, f64)> = Vec::new();
    let mut restarted = false;
    let mut filler: Option<PathBuf> = None;
    let mut restart_note = String::new();
    let mut disk_note = if disk {
        String::new()
    } else {
        "skipped (cannot mount a tmpfs: not root?)".to_owned()
    };

    while now() < total {
        let t = now();
        // SIGTERM and restart, once.
        if !restarted && t >= restart_at {
            restarted = true;
            eprintln!("soak: {t:6.1} s  SIGTERM and restart");
            let (code, took) = nuni.take().unwrap().stop(&mut log);
            assert_eq!(code, Some(0), "the daemon's exit on SIGTERM");
            let t0 = Instant::now();
            nuni = Some(Nuni::start(&cfg, &mut log));
            restart_note = format!(
                "stopped in {:.2} s (exit 0), watching again {:.2} s after the start",
                took.as_secs_f64(),
                t0.elapsed().as_secs_f64()
            );
        }
        let n = nuni.as_ref().unwrap();
        n.drain(&mut log);
        if let Some(r) = &receiver {
            rx_seen.extend(r.proc.lines.try_iter());
        }
        // Cues, and the caregiver's acknowledgement after each alert.
        if cue_i < cues.len() && t >= cues[cue_i] {
            let at = chrono::Utc::now();
            let s = post(
                &n.api,
                "/api/v1/inject",
                r#"{"event":"cue","cue":"headache","path":"injected"}"#,
            );
            assert!((200..300).contains(&s), "inject answered {s}");
            injected.push((at, t));
            acks.push(t + 23.0);
            cue_i += 1;
        }
        if acks.first().is_some_and(|a| t >= *a) {
            acks.remove(0);
            post(&n.api, "/api/v1/ack", "{}");
        }
        // Faults.
        for (i, f) in faults.iter().enumerate() {
            if !started[i] && t >= f.from {
                started[i] = true;
                eprintln!("soak: {:6.1} s  {} (for {:.0} s)", t, f.name, f.to - f.from);
                match i {
                    0 => rtsp.take().unwrap().kill(),
                    1 => receiver.as_ref().unwrap().set("500"),
                    2 => receiver.as_ref().unwrap().set("hang"),
                    3 => {
                        let r = receiver.take().unwrap();
                        rx_seen.extend(r.proc.lines.try_iter());
                        drop(r);
                    }
                    4 => {
                        let e = emu.as_ref().unwrap();
                        e.block_logins((f.to - f.from) as u64);
                        e.expire_sessions();
                        // A move the camera must log in for.
                        post(&n.api, "/api/v1/inject", r#"{"event":"privacy_gesture"}"#);
                    }
                    5 => drop(emu.take()),
                    6 if disk => {
                        let p = fs.join("filler");
                        let _ = Command::new("dd")
                            .args(["if=/dev/zero", "bs=1M", "count=64", "status=none"])
                            .arg(format!("of={}", p.display()))
                            .status();
                        filler = Some(p);
                    }
                    _ => {}
                }
            }
            if started[i] && !ended[i] && t >= f.to {
                ended[i] = true;
                eprintln!("soak: {t:6.1} s  {} over", f.name);
                match i {
                    0 => rtsp = Some(RtspServer::start(&video, rtsp_port, None)),
                    1 | 2 => receiver.as_ref().unwrap().set("ok"),
                    3 => {
                        std::fs::write(&mode, "ok").unwrap();
                        receiver = Some(Receiver::start(rx_port, &mode));
                    }
                    4 => {
                        // The privacy gesture's timeout is long: back to the room.
                        post(&n.api, "/api/v1/inject", r#"{"event":"privacy_gesture"}"#);
                    }
                    5 => {
                        let e =
                            rt.block_on(tapo_emu::Emulator::start_on(emu_cfg.clone(), emu_port));
                        e.dev().presets = vec![
                            ("1".into(), "home".into(), 0.0, 0.0),
                            ("2".into(), "wall".into(), 170.0, 0.0),
                        ];
                        emu = Some(e);
                    }
                    6 => {
                        if let Some(p) = filler.take() {
                            let _ = std::fs::remove_file(p);
                        }
                    }
                    _ => {}
                }
                watching.push((i, t));
            }
        }
        // Recovery: how long after each fault ended the daemon was whole.
        let health = (!watching.is_empty() || t >= next_sample)
            .then(|| healthz(&n.api))
            .flatten();
        let all_acked = {
            let acked = acknowledged(&rx_seen);
            decided_alerts(&log).iter().all(|a| acked.contains_key(a))
        };
        watching.retain(|(i, since)| {
            let h = health.as_ref().map(|(_, v)| v);
            let back = match i {
                0 => h.is_some_and(|h| h["source"]["connected"] == true),
                // Every alert decided so far acknowledged by the receiver.
                1..=3 => all_acked,
                4 | 5 => h.is_some_and(|h| h["camera"]["ok"] == true),
                6 => h.is_some_and(|h| h["ok"] == true),
                _ => true,
            };
            if back {
                recovery.insert(faults[*i].name, format!("{:.1} s", now() - since));
            } else if now() - since > 120.0 {
                recovery.insert(faults[*i].name, "not within 120 s".into());
                return false;
            }
            !back
        });
        if t >= next_sample {
            next_sample += 10.0;
            let (rss_mb, fds, threads) = proc_status(n.pid()).unwrap_or_default();
            let down: Vec<&Fault> = faults
                .iter()
                .enumerate()
                .filter(|(i, _)| started[*i] && !ended[*i])
                .map(|(_, f)| f)
                .collect();
            let last_end = faults
                .iter()
                .enumerate()
                .filter(|(i, _)| ended[*i])
                .map(|(_, f)| f.to)
                .fold(0.0, f64::max)
                .max(if restarted { restart_at } else { 0.0 });
            let (status, v) = health.clone().unwrap_or((0, Value::Null));
            samples.push(Sample {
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
                faults: down.iter().map(|f| f.name).collect(),
                down_for: down.iter().map(|f| t - f.from).fold(0.0, f64::max),
                wall: chrono::Utc::now(),
                up_for: t - last_end,
            });
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    if disk && disk_note.is_empty() {
        disk_note = recovery.get("disk full").cloned().unwrap_or_default();
    }
    // Let the last deliveries land, then stop.
    std::thread::sleep(Duration::from_secs(5));
    let (code, took) = nuni.take().unwrap().stop(&mut log);
    if let Some(r) = &receiver {
        rx_seen.extend(r.proc.lines.try_iter());
    }
    let rx_lines = rx_seen;
    drop(rtsp);

    // ---- Checks --------------------------------------------------------
    let mut failures: Vec<String> = Vec::new();
    if code != Some(0) {
        failures.push(format!("final SIGTERM: exit {code:?}"));
    }
    let decided = decided_alerts(&log);
    let acked = acknowledged(&rx_lines);
    let bad_signatures = rx_lines.iter().filter(|l| l["ok"] != true).count();
    for a in &decided {
        match acked.get(a) {
            Some(1) => {}
            Some(n) => failures.push(format!("alert {a} acknowledged {n} times")),
            None => failures.push(format!("alert {a} never acknowledged")),
        }
    }
    for a in acked.keys() {
        if !decided.contains(a) {
            failures.push(format!("the receiver got {a}, which nuni never decided"));
        }
    }
    if bad_signatures > 0 {
        failures.push(format!(
            "{bad_signatures} requests failed signature verification"
        ));
    }
    // Episodes: every one the daemon logged is in the report.
    let logged: BTreeSet<u64> = log
        .iter()
        .filter(|v| v["message"] == "state change")
        .filter_map(|v| v["episode"].as_u64())
        .collect();
    let report = Command::new(env!("CARGO_BIN_EXE_nuni"))
        .args(["report", "--json", "--state-dir"])
        .arg(&state)
        .output()
        .unwrap();
    let nights: Value = serde_json::from_slice(&report.stdout).unwrap_or(Value::Null);
    let reported: u64 = nights
        .as_array()
        .map(|a| a.iter().filter_map(|n| n["episodes"].as_u64()).sum())
        .unwrap_or(0);
    if reported < logged.len() as u64 {
        failures.push(format!(
            "nuni report has {reported} episodes, the daemon logged {}",
            logged.len()
        ));
    }
    // Resources: after the first minute (models loaded, pools warm), the
    // last third against the first, of the one process that ran until the
    // restart (a fresh process's RSS is not the old one's: seen 171 MB
    // before the restart and 231 MB after, 188 and 188 in another run).
    let warm: Vec<&Sample> = samples
        .iter()
        .filter(|s| s.t >= 60.0_f64.min(total / 3.0) && s.t < restart_at)
        .collect();
    let third = (warm.len() / 3).max(1);
    let (first, last) = (
        &warm[..third.min(warm.len())],
        &warm[warm.len().saturating_sub(third)..],
    );
    let max = |s: &[&Sample], f: fn(&Sample) -> u64| s.iter().map(|x| f(x)).max().unwrap_or(0);
    let (fd0, fd1) = (max(first, |s| s.fds), max(last, |s| s.fds));
    let (th0, th1) = (max(first, |s| s.threads), max(last, |s| s.threads));
    // The highest of each third, as for fds and threads: one early sample
    // (seen: 186 MB at 60 s in one run, 234 MB in the next, the same
    // binary) is the allocator's warm-up, not a leak; a leak raises the
    // whole last third.
    let (rss0, rss1) = (max(first, |s| s.rss_mb), max(last, |s| s.rss_mb));
    let rss_max = samples.iter().map(|s| s.rss_mb).max().unwrap_or(0);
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
    // Health: failing exactly while something it names is down.
    let write_failed: Vec<chrono::DateTime<chrono::Utc>> = log
        .iter()
        .filter(|v| {
            v["message"].as_str().is_some_and(|m| {
                m.starts_with("cannot commit the alert")
                    || m.starts_with("cannot store an episode record")
            })
        })
        .filter_map(ts)
        .collect();
    for s in &samples {
        let disk_full = s.faults.contains(&"disk full");
        let disk_since = faults[6].from;
        if disk_full
            && write_failed
                .iter()
                .any(|w| *w < s.wall && (s.wall - *w).num_seconds() < (s.t - disk_since) as i64 + 1)
            && !s.problems.iter().any(|p| p.contains("cannot be written"))
        {
            failures.push(format!(
                "{:.0} s: a write failed on the full disk, /healthz did not say so: {:?}",
                s.t, s.problems
            ));
        }
        let stream_down = s.faults.contains(&"rtsp server killed");
        if stream_down && s.down_for >= 6.0 && s.source_connected != Some(false) {
            failures.push(format!(
                "{:.0} s: the stream was down {:.0} s, /healthz said connected",
                s.t, s.down_for
            ));
        }
        if s.faults.is_empty() && s.up_for >= 8.0 {
            if s.status != 200 || !s.ok {
                failures.push(format!(
                    "{:.0} s: nothing down, /healthz {} {:?}",
                    s.t, s.status, s.problems
                ));
            }
            if s.source_connected != Some(true) {
                failures.push(format!(
                    "{:.0} s: nothing down, the stream not connected",
                    s.t
                ));
            }
        }
        if s.faults.is_empty() && s.up_for >= 20.0 && s.camera_ok != Some(true) {
            failures.push(format!(
                "{:.0} s: nothing down for 20 s, the camera not ok",
                s.t
            ));
        }
        if s.status == 503 && s.problems.is_empty() {
            failures.push(format!("{:.0} s: /healthz 503 naming nothing", s.t));
        }
        if s.status == 200 && !s.ok {
            failures.push(format!("{:.0} s: /healthz 200 but not ok", s.t));
        }
    }
    // Question latency: each injected cue to its first question.
    let mut latency: Vec<f64> = injected
        .iter()
        .filter_map(|(at, _)| {
            log.iter()
                .filter(|v| v["message"] == "state change" && v["to"] == "ask1")
                .filter_map(ts)
                .find(|t| t >= at)
                .map(|t| (t - *at).num_microseconds().unwrap_or(0) as f64 / 1e6)
        })
        .collect();
    if latency.len() < injected.len() {
        failures.push(format!(
            "{} of {} injected cues got no question",
            injected.len() - latency.len(),
            injected.len()
        ));
    }

    // ---- Figures -------------------------------------------------------
    let delivered_unpersisted = log
        .iter()
        .filter(|v| {
            v["message"]
                .as_str()
                .is_some_and(|m| m.contains("delivering it from memory"))
        })
        .count();
    println!(
        "\nsoak: {minutes} min, release build, {} on this machine",
        std::env::consts::ARCH
    );
    println!("| figure | value |\n|---|---|");
    println!("| cues injected | {} |", injected.len());
    println!(
        "| alerts decided / acknowledged once by the receiver | {} / {} |",
        decided.len(),
        decided.iter().filter(|a| acked.get(*a) == Some(&1)).count()
    );
    println!("| alerts delivered from memory (disk full) | {delivered_unpersisted} |");
    println!("| requests with a bad signature | {bad_signatures} |");
    println!(
        "| episodes logged / in `nuni report` | {} / {reported} |",
        logged.len()
    );
    println!(
        "| RSS first / last third before the restart (max), max overall (MB) | {rss0} / {rss1} / {rss_max} |"
    );
    println!("| open fds, first / last third before the restart (max) | {fd0} / {fd1} |");
    println!("| threads, first / last third before the restart (max) | {th0} / {th1} |");
    println!(
        "| question latency (injected cue -> first question, state ask1) p50 / p99 / max | {:.3} / {:.3} / {:.3} s |",
        percentile(&mut latency, 0.5),
        percentile(&mut latency, 0.99),
        percentile(&mut latency, 1.0)
    );
    println!(
        "| final SIGTERM | exit {code:?} in {:.2} s |",
        took.as_secs_f64()
    );
    println!(
        "\n| fault | at | for | alerts decided during it | back after it ended |\n|---|---|---|---|---|"
    );
    let decided_at: Vec<chrono::DateTime<chrono::Utc>> = log
        .iter()
        .filter(|v| {
            v["message"]
                .as_str()
                .is_some_and(|m| m.starts_with("ALERT"))
        })
        .filter_map(ts)
        .collect();
    let began = samples
        .first()
        .map(|s| s.wall - chrono::Duration::milliseconds((s.t * 1000.0) as i64));
    for f in &faults {
        let during = began.map_or(0, |b| {
            decided_at
                .iter()
                .filter(|d| {
                    let secs = (**d - b).num_milliseconds() as f64 / 1000.0;
                    secs >= f.from && secs < f.to
                })
                .count()
        });
        let back = if f.name == "disk full" && !disk {
            disk_note.clone()
        } else {
            recovery.get(f.name).cloned().unwrap_or_else(|| "-".into())
        };
        println!(
            "| {} | {:.0} s | {:.0} s | {during} | {back} |",
            f.name,
            f.from,
            f.to - f.from
        );
        if back.starts_with("not within") {
            failures.push(format!("{}: {back}", f.name));
        }
    }
    println!("| SIGTERM and restart | {restart_at:.0} s | - | - | {restart_note} |");
    if !failures.is_empty() {
        let tail: Vec<String> = log.iter().rev().take(40).map(|v| v.to_string()).collect();
        panic!(
            "soak failed:\n  {}\nlast log lines:\n{}",
            failures.join("\n  "),
            tail.into_iter().rev().collect::<Vec<_>>().join("\n")
        );
    }
}

/// Alert ids the daemon decided ("ALERT: unresolved distress").
fn decided_alerts(log: &[Value]) -> BTreeSet<String> {
    log.iter()
        .filter(|v| {
            v["message"]
                .as_str()
                .is_some_and(|m| m.starts_with("ALERT"))
        })
        .filter_map(|v| v["alert_id"].as_str().map(str::to_owned))
        .collect()
}

/// Per alert id, how many times the receiver took it with a 2xx.
fn acknowledged(lines: &[Value]) -> BTreeMap<String, u32> {
    let mut m = BTreeMap::new();
    for l in lines {
        if l["ok"] == true
            && l["status"]
                .as_u64()
                .is_some_and(|s| (200..300).contains(&s))
        {
            if let Some(id) = l["id"].as_str() {
                *m.entry(id.to_owned()).or_insert(0) += 1;
            }
        }
    }
    m
}
