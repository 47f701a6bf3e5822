//! Helpers shared by the process-level tests.
// Each test crate (daemon, perception, camera) uses its own part of these.
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

pub const SECRET: &str = "whsec_MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw";

/// Kills a spawned daemon if the test fails half-way.
pub struct Daemon(pub Child);

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

pub fn nuni() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_nuni"));
    c.env_remove("RUST_LOG")
        .env_remove("NOTIFY_SOCKET")
        .env_remove("WATCHDOG_USEC")
        .env_remove("CREDENTIALS_DIRECTORY")
        .env_remove("STATE_DIRECTORY");
    c
}

/// `nuni --log-format json run --config CFG` with its log on a pipe: the
/// daemon as the process-level tests watch it (`stderr_lines`).
pub fn json_daemon(cfg: &Path) -> Command {
    let mut c = nuni();
    c.args(["--log-format", "json", "run", "--config"])
        .arg(cfg)
        .stderr(std::process::Stdio::piped());
    c
}

/// Runs `cmd` to its end: the exit code and what it said on stderr.
pub fn exit_and_stderr(cmd: &mut Command) -> (Option<i32>, String) {
    let out = cmd.output().expect("the command starts");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Runs `cmd`, which must succeed (its stderr shown if not); its output.
pub fn succeeds(cmd: &mut Command) -> std::process::Output {
    let out = cmd.output().expect("the command starts");
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Runs `cmd`, which must exit with `code` and say `needle` on stderr;
/// its stderr, for more checks.
pub fn fails_with(cmd: &mut Command, code: i32, needle: &str) -> String {
    let (got, err) = exit_and_stderr(cmd);
    assert_eq!(got, Some(code), "{err}");
    assert!(err.contains(needle), "{err}");
    err
}

/// The venv `scripts/setup` makes for third-party test clients.
pub fn python() -> PathBuf {
    let venv = std::env::var_os("NUNI_VENV")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(std::env::var_os("HOME").unwrap_or_default()).join(".cache/nuni/venv")
        });
    let py = venv.join("bin/python");
    assert!(
        py.exists(),
        "{} missing: run scripts/setup (it creates the test venv)",
        py.display()
    );
    py
}

/// A port nothing listens on (for a moment, which is all the tests need).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// How long the tests wait for something that must happen, and how often
/// they look (real time: the tests do real I/O with real processes).
const PATIENCE: Duration = Duration::from_secs(30);
const POLL: Duration = Duration::from_millis(10);

/// Polls `f` until it gives a value, for up to 30 s; panics naming `what`.
/// The one poller of async tests (`eventually` is the same for plain
/// threads).
pub async fn until<T>(what: &str, mut f: impl AsyncFnMut() -> Option<T>) -> T {
    let end = Instant::now() + PATIENCE;
    while Instant::now() < end {
        if let Some(v) = f().await {
            return v;
        }
        tokio::time::sleep(POLL).await;
    }
    panic!("timed out waiting for {what}");
}

/// `until` for a plain condition.
pub async fn until_true(what: &str, mut f: impl FnMut() -> bool) {
    until(what, async || f().then_some(())).await
}

/// `until` for tests on plain threads.
pub fn eventually<T>(what: &str, mut f: impl FnMut() -> Option<T>) -> T {
    let end = Instant::now() + PATIENCE;
    while Instant::now() < end {
        if let Some(v) = f() {
            return v;
        }
        std::thread::sleep(POLL);
    }
    panic!("timed out waiting for {what}");
}

/// The `standardwebhooks` receiver in tests/support, as a child process.
pub struct PyReceiver {
    child: Child,
    pub port: u16,
    pub lines: mpsc::Receiver<serde_json::Value>,
}

impl PyReceiver {
    pub fn start(port: u16, secret: &str) -> PyReceiver {
        Self::start_with_mode(port, secret, None)
    }

    /// With a mode file the receiver reads per request ("ok", "500",
    /// "hang"): the soak's faults.
    pub fn start_with_mode(port: u16, secret: &str, mode: Option<&Path>) -> PyReceiver {
        let script =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/support/webhook_receiver.py");
        let mut child = Command::new(python())
            .arg(script)
            .arg(port.to_string())
            .arg(secret)
            .args(mode)
            .stdout(Stdio::piped())
            .spawn()
            .unwrap();
        let mut out = BufReader::new(child.stdout.take().unwrap()).lines();
        let port = listening(&mut out, "receiver said nothing");
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in out.map_while(Result::ok) {
                // A line that is not JSON is kept as text, so a test sees it
                // (and this reader never dies, which would close the
                // receiver's output under it).
                let v = serde_json::from_str(&line).unwrap_or(serde_json::Value::String(line));
                let _ = tx.send(v);
            }
        });
        PyReceiver { child, port, lines }
    }

    pub fn url(&self) -> String {
        format!("http://127.0.0.1:{}/hook", self.port)
    }
}

impl Drop for PyReceiver {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

pub fn sigterm(child: &Child) {
    signal(child, "-TERM");
}

pub fn signal(child: &Child, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(ok.success());
}

/// Makes (once per test binary) a test video with FFmpeg's CLI:
/// `testsrc` at 640x360, 15 fps, one keyframe a second.
pub fn test_video(name: &str, codec: &str, seconds: u32) -> PathBuf {
    // Tests run in parallel threads: one maker at a time.
    static MAKING: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _one = MAKING.lock().unwrap_or_else(|p| p.into_inner());
    let path = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    if path.exists() {
        return path;
    }
    let tmp = path.with_extension(format!("{}.part.mp4", std::process::id()));
    let status = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-f", "lavfi", "-i"])
        .arg(format!("testsrc=size=640x360:rate=15:duration={seconds}"))
        .args([
            "-c:v",
            codec,
            "-preset",
            "ultrafast",
            "-g",
            "15",
            "-pix_fmt",
            "yuv420p",
        ])
        .arg(&tmp)
        .status()
        .expect("ffmpeg not found: run scripts/setup");
    assert!(status.success(), "ffmpeg could not make {name}");
    std::fs::rename(&tmp, &path).unwrap();
    path
}

/// `seconds` at 15 fps of a still photograph of a person (the pose
/// reference's astronaut, 512x512), in `dir`.
pub fn person_video(dir: &Path, seconds: u32) -> PathBuf {
    still_video(dir, "astronaut.png", seconds)
}

/// A real recorded answer (a person, not a synthesizer): `scripts/
/// real-answers` takes them from Debian packages into the cache (scripts/
/// setup runs it), or `NUNI_REAL_ANSWERS` names the folder.
pub fn real_answer_path(name: &str) -> PathBuf {
    let dir = std::env::var_os("NUNI_REAL_ANSWERS")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(std::env::var("HOME").unwrap()).join(".cache/nuni/real-answers")
        });
    let path = dir.join(format!("{name}.wav"));
    assert!(
        path.exists(),
        "{}: run scripts/real-answers",
        path.display()
    );
    path
}

/// [`real_answer_path`]'s recording as 8 kHz samples.
pub fn real_answer_8k(name: &str) -> Vec<i16> {
    let out = Command::new("ffmpeg")
        .args(["-v", "error", "-i"])
        .arg(real_answer_path(name))
        .args(["-ac", "1", "-ar", "8000", "-f", "s16le", "-"])
        .output()
        .expect("ffmpeg not found: run scripts/setup");
    assert!(out.status.success());
    out.stdout
        .chunks_exact(2)
        .map(|b| i16::from_le_bytes([b[0], b[1]]))
        .collect()
}

/// `seconds` at 15 fps of a pose reference photograph as the camera's
/// substream frames it: 640x360, the photograph whole in the middle.
pub fn camera_video(dir: &Path, photo: &str, seconds: u32) -> PathBuf {
    let out = dir.join(Path::new(photo).with_extension("640x360.mp4"));
    photo_video(
        photo,
        seconds,
        &[
            "-vf",
            "scale=640:360:force_original_aspect_ratio=decrease,pad=640:360:(ow-iw)/2:(oh-ih)/2",
            "-g",
            "15",
        ],
        &out,
    );
    out
}

/// `seconds` at 15 fps of one of the pose reference's photographs
/// (tests/fixtures/pose), in `dir`.
pub fn still_video(dir: &Path, photo: &str, seconds: u32) -> PathBuf {
    let out = dir.join(Path::new(photo).with_extension("mp4"));
    photo_video(photo, seconds, &["-crf", "12"], &out);
    out
}

/// A photograph of tests/fixtures/pose looped into `out` (H.264, 15 fps),
/// with `more` of FFmpeg's output options.
fn photo_video(photo: &str, seconds: u32, more: &[&str], out: &Path) {
    let png = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/pose")
        .join(photo);
    let status = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-loop", "1", "-i"])
        .arg(&png)
        .arg("-t")
        .arg(seconds.to_string())
        .args(["-r", "15", "-c:v", "libx264", "-pix_fmt", "yuv420p"])
        .args(more)
        .arg(out)
        .status()
        .expect("ffmpeg not found: run scripts/setup");
    assert!(status.success());
}

/// The port a test server says it listens on: its first line,
/// `listening PORT` (`silent`: the panic's words when it says nothing).
pub fn listening<R: BufRead>(out: &mut std::io::Lines<R>, silent: &str) -> u16 {
    let first = out.next().expect(silent).unwrap();
    first
        .strip_prefix("listening ")
        .expect(&first)
        .parse()
        .unwrap()
}

/// GStreamer's RTSP server (tests/support/rtsp_server.py) as a child.
pub struct RtspServer {
    child: Child,
    pub port: u16,
    /// Where "play FILE.raw" goes, with sound.
    stdin: Option<std::process::ChildStdin>,
}

impl RtspServer {
    pub fn start(video: &Path, port: u16, auth: Option<(&str, &str)>) -> RtspServer {
        RtspServer::start_as(Some(video), port, auth, false)
    }

    /// With the camera's microphone track too (G.711 A-law, silent).
    pub fn start_with_sound(video: &Path, auth: Option<(&str, &str)>) -> RtspServer {
        RtspServer::start_as(Some(video), 0, auth, true)
    }

    /// The microphone's track alone: a stream with no picture.
    pub fn start_sound_only(auth: Option<(&str, &str)>) -> RtspServer {
        RtspServer::start_as(None, 0, auth, true)
    }

    /// `video` none: no picture (with `sound`, the microphone alone).
    fn start_as(
        video: Option<&Path>,
        port: u16,
        auth: Option<(&str, &str)>,
        sound: bool,
    ) -> RtspServer {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/support/rtsp_server.py");
        // Debian's interpreter: it has the `gi` bindings.
        let mut cmd = Command::new("/usr/bin/python3");
        cmd.arg(script);
        if sound {
            cmd.arg("--audio");
        }
        match video {
            Some(v) => cmd.arg(v),
            // No file is read; the script still takes one.
            None => cmd.arg("--no-video").arg("/dev/null"),
        };
        cmd.arg(port.to_string()).arg("/stream2");
        if let Some((u, p)) = auth {
            cmd.args([u, p]);
        }
        let mut child = cmd
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let mut out = BufReader::new(child.stdout.take().unwrap()).lines();
        let port = listening(&mut out, "RTSP server said nothing");
        // What it says after (each sound played) is read, so it never
        // writes into a closed pipe.
        std::thread::spawn(move || out.for_each(drop));
        let stdin = child.stdin.take();
        RtspServer { child, port, stdin }
    }

    /// With sound: `samples` (8 kHz) go out on the audio track now, as the
    /// camera's microphone would hear them.
    pub fn play(&mut self, dir: &Path, name: &str, samples: &[i16]) {
        use std::io::Write as _;
        let raw = dir.join(format!("{name}.raw"));
        let bytes: Vec<u8> = samples.iter().flat_map(|s| s.to_le_bytes()).collect();
        std::fs::write(&raw, bytes).unwrap();
        let stdin = self.stdin.as_mut().expect("started with sound");
        writeln!(stdin, "play {}", raw.display()).unwrap();
        stdin.flush().unwrap();
    }

    pub fn url(&self, user: Option<&str>) -> String {
        match user {
            Some(u) => format!("rtsp://{u}@127.0.0.1:{}/stream2", self.port),
            None => format!("rtsp://127.0.0.1:{}/stream2", self.port),
        }
    }

    /// SIGSTOP: the connection stays open but nothing more arrives, like
    /// a camera that froze.
    pub fn freeze(&self) {
        signal(&self.child, "-STOP");
    }

    pub fn thaw(&self) {
        signal(&self.child, "-CONT");
    }

    pub fn kill(mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for RtspServer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A child's stderr, line by line, on a channel (so a test can wait for a
/// line with a timeout while the child keeps writing).
pub fn stderr_lines(child: &mut Child) -> mpsc::Receiver<String> {
    let (tx, rx) = mpsc::channel();
    let err = child.stderr.take().expect("stderr must be piped");
    std::thread::spawn(move || {
        for l in BufReader::new(err).lines().map_while(Result::ok) {
            let _ = tx.send(l);
        }
    });
    rx
}

/// Waits (up to 60 s) for a line containing `needle`, keeping every line
/// seen for the failure message.
pub fn wait_for(lines: &mpsc::Receiver<String>, needle: &str, seen: &mut Vec<String>) -> String {
    loop {
        let l = lines
            .recv_timeout(Duration::from_secs(60))
            .unwrap_or_else(|_| panic!("never saw {needle:?} in\n{}", seen.join("\n")));
        seen.push(l.clone());
        if l.contains(needle) {
            return l;
        }
    }
}

/// Waits (up to 60 s for each) until every needle has been seen, in any
/// order: lines written by different tasks race each other in the log.
pub fn wait_for_each(lines: &mpsc::Receiver<String>, needles: &[&str], seen: &mut Vec<String>) {
    let mut left: Vec<&str> = needles.to_vec();
    while !left.is_empty() {
        let l = lines
            .recv_timeout(Duration::from_secs(60))
            .unwrap_or_else(|_| panic!("never saw {left:?} in\n{}", seen.join("\n")));
        left.retain(|n| !l.contains(n));
        seen.push(l);
    }
}

/// Keypoints JSONL at 15 fps of a standing person who, from `fall_at`,
/// tilts to the floor about the feet in 0.8 s (never, for `None`): the
/// demo's pose generator.
pub fn person_jsonl(secs: f64, fall_at: Option<f64>) -> String {
    scene_jsonl(secs, fall_at, |_| None)
}

/// The same person at x = 320, and a second person standing where
/// `other(t)` says (their x; `None`: not in view).
pub fn scene_jsonl(secs: f64, fall_at: Option<f64>, other: impl Fn(f64) -> Option<f64>) -> String {
    (0..(secs * 15.0) as usize)
        .map(|i| {
            let t = i as f64 / 15.0;
            let deg = fall_at.map_or(0.0, |f| 90.0 * ((t - f) / 0.8).clamp(0.0, 1.0));
            let mut persons = vec![nuni::demo::pose(320.0, deg, 0.0)];
            persons.extend(other(t).map(|x| nuni::demo::pose(x, 0.0, 0.0)));
            let frame = nuni::perception::pose::PoseFrame {
                t,
                width: 640,
                height: 360,
                persons,
                camera: None,
            };
            serde_json::to_string(&frame).unwrap() + "\n"
        })
        .collect()
}

/// A daemon config in `dir` that watches `video` through the shipped pose
/// model on the CPU, its API on a free loopback port.
pub fn video_config(dir: &Path, video: &Path) -> PathBuf {
    daemon_config(
        dir,
        &format!(
            "[source]\nurl = \"{}\"\n[inference]\npose_model = \"{}/models/yolo11n-pose.onnx\"\nproviders = [\"cpu\"]\n",
            video.display(),
            env!("CARGO_MANIFEST_DIR")
        ),
    )
}

/// `dir/nuni.toml`: the API on a free loopback port, state in `dir/state`,
/// then `rest` (more sections).
pub fn daemon_config(dir: &Path, rest: &str) -> PathBuf {
    let cfg = dir.join("nuni.toml");
    std::fs::write(
        &cfg,
        format!(
            "[api]\nlisten = \"127.0.0.1:0\"\n[daemon]\nstate_dir = \"{}\"\n{rest}",
            dir.join("state").display()
        ),
    )
    .unwrap();
    cfg
}

/// A config with an alert target and a keypoints source of a person who
/// stands still for a long while (nothing happens, the daemon just runs).
pub fn quiet_config(dir: &Path) -> PathBuf {
    let kp = dir.join("still.jsonl");
    std::fs::write(&kp, person_jsonl(600.0, None)).unwrap();
    daemon_config(dir, &format!("[source]\nurl = \"{}\"\n", kp.display()))
}

/// The daemon on `cfg` (JSON log) with `fault` injected (`NUNI_FAULT`),
/// and its log's lines.
pub fn faulted(cfg: &Path, fault: &str) -> (Daemon, mpsc::Receiver<String>) {
    let mut child = json_daemon(cfg).env("NUNI_FAULT", fault).spawn().unwrap();
    let lines = stderr_lines(&mut child);
    (Daemon(child), lines)
}
