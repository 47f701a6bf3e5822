//! The voice path end to end: an RTSP server with a camera's two tracks
//! (H.264 video and G.711 A-law audio at 8 kHz, as the Tapo sends), a cue,
//! "Are you okay?", and a voice in the answer window: a spoken "help"
//! alerts within a second of its end, with the reason; words that are no
//! answer leave the alert on time, with the recording attached, and the
//! caregiver's receiver gets back the very samples that were said. Then
//! the labelled test set (tests/support/voice_set.py, small) through the
//! real model, recognisers and controller: no false "I'm okay".

#[path = "../common/mod.rs"]
mod common;

use base64::Engine as _;
use common::{Daemon, PyReceiver, SECRET, stderr_lines, wait_for};
use serde_json::Value;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// The tests that time an answer run one at a time: two daemons hearing
/// at once on two cores would time each other.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn alone() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// espeak-ng saying `text` at `speed` words a minute, as 8 kHz samples.
fn say(dir: &Path, text: &str, speed: u32) -> Vec<i16> {
    let wav = dir.join("say.wav");
    let ok = Command::new("espeak-ng")
        .args(["-v", "en-us", "-s", &speed.to_string(), "-w"])
        .arg(&wav)
        .arg(text)
        .status()
        .expect("espeak-ng (scripts/setup installs it)");
    assert!(ok.success());
    samples_8k(&wav)
}

/// Any recording FFmpeg reads, as 8 kHz mono samples.
fn samples_8k(path: &Path) -> Vec<i16> {
    let out = Command::new("ffmpeg")
        .args(["-loglevel", "error", "-i"])
        .arg(path)
        .args(["-ar", "8000", "-ac", "1", "-f", "s16le", "-"])
        .output()
        .unwrap();
    assert!(
        out.status.success() && !out.stdout.is_empty(),
        "{}: no audio",
        path.display()
    );
    out.stdout
        .chunks_exact(2)
        .map(|b| i16::from_le_bytes([b[0], b[1]]))
        .collect()
}

/// G.711 A-law, both ways (ITU-T G.711), to know what the camera's
/// encoding makes of a sample.
fn alaw(x: i16) -> i16 {
    let mut pcm = i32::from(x) >> 3;
    let mask = if pcm >= 0 { 0xD5 } else { 0x55 };
    if pcm < 0 {
        pcm = -pcm - 1;
    }
    let seg = [0x1F, 0x3F, 0x7F, 0xFF, 0x1FF, 0x3FF, 0x7FF, 0xFFF]
        .iter()
        .position(|&e| pcm <= e)
        .unwrap_or(8);
    let a = if seg >= 8 {
        0x7F
    } else {
        let shift = if seg < 2 { 1 } else { seg };
        ((seg as i32) << 4) | ((pcm >> shift) & 0x0F)
    };
    let a = (a ^ mask) as u8;
    // Decode.
    let a = a ^ 0x55;
    let mut t = i32::from(a & 0x0F) << 4;
    let seg = (a & 0x70) >> 4;
    t = match seg {
        0 => t + 8,
        1 => t + 0x108,
        s => (t + 0x108) << (s - 1),
    };
    (if a & 0x80 != 0 { t } else { -t }) as i16
}

fn write_wav(path: &Path, samples: &[i16]) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    let spec = hound::WavSpec {
        channels: 1,
        sample_rate: 8000,
        bits_per_sample: 16,
        sample_format: hound::SampleFormat::Int,
    };
    let mut w = hound::WavWriter::create(path, spec).unwrap();
    for s in samples {
        w.write_sample(*s).unwrap();
    }
    w.finalize().unwrap();
}

/// tests/support/rtsp_server.py --audio: video looped from a file, the audio
/// track silence until told to play samples.
struct AvServer {
    child: Child,
    stdin: ChildStdin,
    played: mpsc::Receiver<f64>,
    port: u16,
}

impl AvServer {
    fn start(video: &Path) -> AvServer {
        let mut child = Command::new("/usr/bin/python3")
            .arg(Path::new(ROOT).join("tests/support/rtsp_server.py"))
            .arg("--audio")
            .arg(video)
            .arg("0")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let stdin = child.stdin.take().unwrap();
        let mut out = BufReader::new(child.stdout.take().unwrap()).lines();
        let port = common::listening(&mut out, "the camera emulator said nothing");
        let (tx, played) = mpsc::channel();
        std::thread::spawn(move || {
            for l in out.map_while(Result::ok) {
                if let Some(t) = l.rsplit(' ').next().and_then(|t| t.parse().ok()) {
                    let _ = tx.send(t);
                }
            }
        });
        AvServer {
            child,
            stdin,
            played,
            port,
        }
    }

    /// Plays `samples` now; the wall time (Unix s) its last one went out.
    fn play(&mut self, dir: &Path, samples: &[i16]) -> f64 {
        let raw = dir.join("play.raw");
        let bytes: Vec<u8> = samples.iter().flat_map(|s| s.to_le_bytes()).collect();
        std::fs::write(&raw, bytes).unwrap();
        writeln!(self.stdin, "play {}", raw.display()).unwrap();
        self.stdin.flush().unwrap();
        self.played
            .recv_timeout(Duration::from_secs(30))
            .expect("the server played it")
    }
}

impl Drop for AvServer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

struct Api(String);

impl Api {
    fn post(&self, path: &str, body: &str) -> Value {
        let out = Command::new("curl")
            .args([
                "-sf",
                "-X",
                "POST",
                "-H",
                "authorization: Bearer tok",
                "-H",
                "content-type: application/json",
                "-d",
                body,
            ])
            .arg(format!("{}{path}", self.0))
            .output()
            .unwrap();
        assert!(out.status.success(), "POST {path}");
        serde_json::from_slice(&out.stdout).unwrap_or(Value::Null)
    }

    fn state(&self) -> Value {
        let out = Command::new("curl")
            .args(["-sf"])
            .arg(format!("{}/api/v1/state", self.0))
            .output()
            .unwrap();
        serde_json::from_slice(&out.stdout).unwrap()
    }

    fn until_window(&self) {
        common::eventually("the answer window", || {
            (self.state()["accepts_response"] == true).then_some(())
        });
    }
}

fn alert(rx: &PyReceiver) -> Value {
    loop {
        let v = rx
            .lines
            .recv_timeout(Duration::from_secs(60))
            .expect("an alert");
        if v["ok"] == true {
            return serde_json::from_str(v["body"].as_str().unwrap()).unwrap();
        }
    }
}

/// Five minutes of the camera's picture (a test pattern, H.264), for the
/// RTSP server to loop under its audio track.
fn camera_video(d: &Path) -> PathBuf {
    let video = d.join("av.mp4");
    let ok = Command::new("ffmpeg")
        .args([
            "-loglevel",
            "error",
            "-f",
            "lavfi",
            "-i",
            "testsrc=size=320x240:rate=10",
            "-t",
            "300",
            "-c:v",
            "libx264",
            "-preset",
            "ultrafast",
            "-pix_fmt",
            "yuv420p",
            "-g",
            "20",
            "-movflags",
            "+faststart",
        ])
        .arg(&video)
        .status()
        .unwrap();
    assert!(ok.success());
    video
}

/// A daemon on the RTSP server at `port` (both tracks), alerting
/// `receiver`, with `rest` (its controller and voice sections), once the
/// audio track is there: it, its log and the lines read, its API.
fn daemon(
    d: &Path,
    port: u16,
    receiver: &PyReceiver,
    rest: &str,
) -> (Daemon, mpsc::Receiver<String>, Vec<String>, Api) {
    let cfg = d.join("nuni.toml");
    std::fs::write(
        &cfg,
        format!(
            "[daemon]\nstate_dir = \"{state}\"\n[api]\nlisten = \"127.0.0.1:0\"\ntoken = {{ value = \"tok\" }}\n\
             [source]\nurl = \"rtsp://127.0.0.1:{port}/stream2\"\n\
             [inference]\npose_model = \"{ROOT}/models/yolo11n-pose.onnx\"\nproviders = [\"cpu\"]\n\
             [[alerts.webhook]]\nname = \"family\"\nurl = \"{url}\"\nsecret = {{ value = \"{SECRET}\" }}\n{rest}",
            state = d.join("state").display(),
            url = receiver.url(),
        ),
    )
    .unwrap();
    let mut child = common::json_daemon(&cfg).spawn().unwrap();
    let lines = stderr_lines(&mut child);
    let daemon = Daemon(child);
    let mut seen = Vec::new();
    let l = wait_for(&lines, "local API listening", &mut seen);
    let v: Value = serde_json::from_str(&l).unwrap();
    let api = Api(format!("http://{}", v["address"].as_str().unwrap()));
    wait_for(&lines, "audio track is there", &mut seen);
    (daemon, lines, seen, api)
}

fn rfc3339(v: &Value) -> f64 {
    let t = chrono::DateTime::parse_from_rfc3339(v.as_str().unwrap()).unwrap();
    t.timestamp_millis() as f64 / 1000.0
}

/// The cue every episode here starts with.
const CUE: &str = r#"{"event":"cue","cue":"possible_collapse","path":"injected"}"#;

/// The controller's quick timings and `[voice]` on, with `rest` of it.
fn voice_on(rest: &str) -> String {
    format!(
        "[controller]\nask_s = 1.5\nwait_s = 6.0\nalert_cooldown_s = 1.0\n\
         [voice]\nenabled = true\nmodel = \"{ROOT}/models/silero_vad.onnx\"\n{rest}"
    )
}

/// A call for help said in the first window: the alert at once, saying
/// why, within a second of the word's end; how long after it.
fn help_alerts_at_once(
    server: &mut AvServer,
    d: &Path,
    api: &Api,
    receiver: &PyReceiver,
    help: &[i16],
) -> f64 {
    api.post("/api/v1/inject", CUE);
    api.until_window();
    std::thread::sleep(Duration::from_millis(1200));
    let said_at = server.play(d, help);
    let a = alert(receiver);
    let data = &a["data"];
    let said = (
        &data["reason"],
        &data["voice_answer"]["heard"],
        &data["voice_answer"]["words"],
    );
    assert_eq!(data["reason"], "voice_help", "{said:?}");
    assert_eq!(data["voice_answer"]["heard"], "help", "{said:?}");
    let late = rfc3339(&data["alert_at"]) - said_at;
    assert!(late < 1.0, "the alert {late:.2} s after the word's end");
    assert!(late > 0.0, "before the word ended? {late}");
    late
}

#[test]
fn a_spoken_help_alerts_at_once_and_a_mumble_goes_out_on_time_with_its_recording() {
    let _alone = alone();
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // The person's own answers, enrolled once (slower, through the
    // camera's A-law), and what they say tonight.
    let enrol = |phrase: &str| {
        let s: Vec<i16> = say(d, phrase, 130).into_iter().map(alaw).collect();
        write_wav(&d.join("templates").join(phrase).join("1.wav"), &s);
    };
    enrol("help me");
    enrol("i'm okay");
    // Without espeak's trailing silence: the file's end is the word's.
    let mut help = say(d, "help me", 165);
    let last = help.iter().rposition(|s| s.abs() > 200).unwrap();
    help.truncate(last + 1);
    let mumble = say(d, "the kettle is on the stove, dinner is nearly ready", 165);

    let video = camera_video(d);
    let mut server = AvServer::start(&video);
    // What the installer's first check says about the track.
    let url = format!("rtsp://127.0.0.1:{}/stream2", server.port);
    let probe = common::succeeds(common::nuni().args(["probe-source", "--json", &url]));
    let probe: Value = serde_json::from_slice(&probe.stdout).unwrap();
    assert_eq!(probe["audio"]["codec"], "pcm_alaw", "{probe}");
    assert_eq!(probe["audio"]["rate"], 8000, "{probe}");
    let receiver = PyReceiver::start(0, SECRET);
    let (_daemon, lines, mut seen, api) = daemon(
        d,
        server.port,
        &receiver,
        &voice_on(&format!(
            "recogniser = \"templates\"\ntemplates_dir = \"{}\"\n",
            d.join("templates").display()
        )),
    );

    // "Help me" in the first window: the alert at once, saying why.
    let late = help_alerts_at_once(&mut server, d, &api, &receiver, &help);
    println!("spoken help: alert decided {late:.3} s after the end of the word");
    api.post("/api/v1/ack", "{}");
    common::eventually("idle", || (api.state()["episode"].is_null()).then_some(()));

    // Words that are no answer: nuni goes on and the alert is on time.
    let cue_at = Instant::now();
    api.post("/api/v1/inject", CUE);
    api.until_window();
    std::thread::sleep(Duration::from_millis(1200));
    server.play(d, &mumble);
    let a = alert(&receiver);
    let took = cue_at.elapsed().as_secs_f64();
    let data = &a["data"];
    assert_eq!(data["reason"], "no_answer", "{a}");
    assert_eq!(data["voice_answer"]["heard"], "speech", "{a}");
    // ask 1.5 + wait 6 + ask 1.5 + wait 6 = 15 s from the cue.
    assert!((14.5..17.0).contains(&took), "{took}");
    let audio = &data["voice_answer"]["audio"];
    assert_eq!(audio["content_type"], "audio/wav");
    let wav = base64::engine::general_purpose::STANDARD
        .decode(audio["base64"].as_str().unwrap())
        .unwrap();
    let mut r = hound::WavReader::new(std::io::Cursor::new(wav)).unwrap();
    assert_eq!(r.spec().sample_rate, 8000);
    let got: Vec<i16> = r.samples::<i16>().map(Result::unwrap).collect();
    // The very samples that were said (as A-law carried them), in one
    // piece: a second from the middle of the sentence.
    let said: Vec<i16> = mumble.iter().map(|s| alaw(*s)).collect();
    let mid = &said[said.len() / 2 - 4000..said.len() / 2 + 4000];
    assert!(
        got.windows(mid.len()).any(|w| w == mid),
        "the recording does not hold the samples that were said ({} samples)",
        got.len()
    );

    // Kept with the episode once it ends.
    api.post("/api/v1/ack", "{}");
    common::eventually("idle", || (api.state()["episode"].is_null()).then_some(()));
    let db = rusqlite::Connection::open(d.join("state/nuni.db")).unwrap();
    let kept: i64 = common::eventually("the recordings stored", || {
        db.query_row("SELECT COUNT(*) FROM voice_answers", [], |r| {
            r.get::<_, i64>(0)
        })
        .ok()
        .filter(|n| *n == 2)
    });
    assert_eq!(kept, 2);
    // Each alert's recording is stored once, apart from the bodies of the
    // alert's rows, and the journal has the alert without it or the words.
    let (in_bodies, apart): (i64, i64) = db
        .query_row(
            "SELECT (SELECT COUNT(*) FROM alerts WHERE body LIKE '%UklGR%'),
                    (SELECT COUNT(*) FROM alert_audio WHERE base64 LIKE 'UklGR%')",
            [],
            |r| <_>::try_from(r),
        )
        .unwrap();
    assert_eq!((in_bodies, apart), (0, 2));
    seen.extend(lines.try_iter());
    let logged: Vec<&String> = seen
        .iter()
        .filter(|l| l.contains("ALERT: unresolved distress"))
        .collect();
    assert_eq!(logged.len(), 2, "{logged:?}");
    for l in logged {
        assert!(
            !l.contains("UklGR") && !l.contains("voice_answer") && l.contains("\"heard\""),
            "{l}"
        );
    }

    // A clean stop joins the listener thread with the others: it has
    // stopped before the shutdown is complete.
    common::sigterm(&_daemon.0);
    let mark = seen.len();
    wait_for(&lines, "shutdown complete", &mut seen);
    let stopped = &seen[mark..];
    assert!(
        stopped.iter().any(|l| l.contains("voice listener stopped")),
        "{stopped:?}"
    );
}

/// A real recorded answer (a person, not a synthesizer): `scripts/
/// real-answers` takes them from Debian packages into the cache (scripts/
/// setup runs it), as 8 kHz samples, the trailing quiet cut so the file's
/// end is the word's.
fn real_answer(name: &str) -> Vec<i16> {
    let path = common::real_answer_path(name);
    let mut x = samples_8k(&path);
    let peak = x.iter().map(|s| s.unsigned_abs()).max().unwrap_or(0);
    let last = x
        .iter()
        .rposition(|s| s.unsigned_abs() > peak / 20)
        .unwrap();
    x.truncate(last + 1);
    x
}

/// The default recogniser (Whisper) on real recorded voices over the
/// camera's two tracks: a person's "help" alerts within a second of the
/// word's end; a person's "yes", said again after the confirmation
/// question, stands nuni down with no alert.
#[test]
fn a_real_help_alerts_at_once_and_a_real_yes_said_twice_stands_down() {
    let _alone = alone();
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let help = real_answer("help");
    let yes = real_answer("yes");
    let video = camera_video(d);
    let mut server = AvServer::start(&video);
    let receiver = PyReceiver::start(0, SECRET);
    let (_daemon, lines, mut seen, api) = daemon(
        d,
        server.port,
        &receiver,
        &voice_on(&format!(
            "whisper_model = \"{ROOT}/models/whisper-tiny.en\"\n"
        )),
    );
    let late = help_alerts_at_once(&mut server, d, &api, &receiver, &help);
    println!("a real help: alert decided {late:.3} s after the end of the word");
    api.post("/api/v1/ack", "{}");
    common::eventually("idle", || (api.state()["episode"].is_null()).then_some(()));

    // "Yes": asked to confirm; "yes" again: stood down, nobody called.
    api.post("/api/v1/inject", CUE);
    api.until_window();
    std::thread::sleep(Duration::from_millis(1200));
    server.play(d, &yes);
    wait_for(&lines, "Did you say", &mut seen);
    // The confirmation is said (ask_s) before an answer to it counts.
    std::thread::sleep(Duration::from_millis(2500));
    server.play(d, &yes);
    common::eventually("stood down", || {
        (api.state()["episode"].is_null()).then_some(())
    });
    let db = rusqlite::Connection::open(d.join("state/nuni.db")).unwrap();
    let (source, prompt, alert_id): (Option<String>, Option<String>, Option<String>) =
        common::eventually("the episode stored", || {
            db.query_row(
                "SELECT response_source, response_prompt, alert_id FROM episodes ORDER BY id DESC LIMIT 1",
                [],
                |r| <_>::try_from(r),
            )
            .ok()
            .filter(|(s, _, _): &(Option<String>, Option<String>, Option<String>)| s.is_some())
        });
    // A spoken answer to the first question, confirmed.
    assert_eq!(source.as_deref(), Some("voice"));
    assert_eq!(prompt.as_deref(), Some("ask1"));
    assert_eq!(alert_id, None, "nobody was called");
    assert!(
        receiver.lines.recv_timeout(Duration::from_secs(2)).is_err(),
        "no alert after the stand-down"
    );
}

/// The question's own words heard later than `echo_s` (a speech command
/// that returns before the loudspeaker is done): nuni's own voice, dropped
/// (not an answer, not the person's speech in the alert); what the person
/// says after it is heard.
#[test]
fn the_questions_own_words_heard_late_are_dropped_and_the_person_after_them_heard() {
    let _alone = alone();
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut server = AvServer::start(&camera_video(d));
    let receiver = PyReceiver::start(0, SECRET);
    // A recogniser that hears the first utterance as "Are you okay?" (the
    // question just asked) and the next as the person's words.
    let recognise = d.join("recognise.sh");
    std::fs::write(
        &recognise,
        "n=$(cat \"$0.n\" 2>/dev/null || echo 0)\necho $((n + 1)) > \"$0.n\"\n\
         if [ \"$n\" = 0 ]; then echo 'are you okay'; else echo 'my leg hurts'; fi\n",
    )
    .unwrap();
    let (_daemon, lines, mut seen, api) = daemon(
        d,
        server.port,
        &receiver,
        &format!(
            "[controller]\nask_s = 1.5\nwait_s = 6.0\n\
             [display]\nspeech = true\nspeech_command = [\"true\"]\n\
             [voice]\nenabled = true\nmodel = \"{ROOT}/models/silero_vad.onnx\"\nrecogniser = \"command\"\ncommand = [\"/bin/sh\", \"{}\"]\n",
            recognise.display(),
        ),
    );

    api.post("/api/v1/inject", CUE);
    api.until_window();
    std::thread::sleep(Duration::from_millis(1200));
    server.play(d, &say(d, "one two three", 165));
    wait_for(&lines, "the prompt's own words heard again", &mut seen);
    std::thread::sleep(Duration::from_millis(800));
    server.play(d, &say(d, "my leg hurts", 165));
    let a = alert(&receiver);
    let heard = &a["data"]["voice_answer"];
    assert_eq!(heard["heard"], "speech", "{a}");
    assert_eq!(heard["utterances"], 1, "{a}");
    assert_eq!(heard["words"], serde_json::json!(["my leg hurts"]), "{a}");
    let metrics = Command::new("curl")
        .arg("-sf")
        .arg(format!("{}/metrics", api.0))
        .output()
        .unwrap();
    let metrics = String::from_utf8_lossy(&metrics.stdout);
    for (name, n) in [
        ("nuni_voice_echo_total", 1),
        ("nuni_voice_utterances_total", 1),
    ] {
        assert!(
            metrics.lines().any(|l| l == format!("{name} {n}")),
            "{name} {n}: {metrics}"
        );
    }
}

/// The small labelled set: no false "I'm okay" with either recogniser, and
/// the voice activity and "help" figures docs/voice.md reports hold here.
#[test]
fn the_labelled_set_has_no_false_okay_and_hears_help_with_templates() {
    let _alone = alone();
    use nuni::voice::trial;
    let dir = tempfile::tempdir().unwrap();
    let ok = Command::new(common::python())
        .arg(Path::new(ROOT).join("tests/support/voice_set.py"))
        .arg(dir.path())
        .arg("--small")
        .status()
        .unwrap();
    assert!(ok.success());
    let clips = trial::load(dir.path()).unwrap();
    let rt = nuni::onnx::Runtime::cpu(1).unwrap();
    let mut vad =
        nuni::voice::vad::Vad::load(&rt, &PathBuf::from(ROOT).join("models/silero_vad.onnx"))
            .unwrap();
    let cfg = nuni::config::Voice::default();
    let seg = nuni::voice::segment::Settings::from_config(&cfg, 0.032);
    let phrases = nuni::voice::Phrases::new(&cfg.help, &cfg.okay);
    let templates = dir.path().join("templates");
    let mut own = |voice: &str| -> Box<dyn nuni::voice::recognise::Recognise> {
        let v = if voice == "none" { "espeak-us" } else { voice };
        Box::new(
            nuni::voice::templates::Templates::load(
                &templates.join(v),
                &phrases,
                cfg.template_threshold,
            )
            .unwrap(),
        )
    };
    let rows = trial::run(&clips, &mut vad, seg, &phrases, &mut own, true);
    println!("templates:\n{}", trial::table(&rows));
    for (snr, r) in &rows {
        assert_eq!(r.false_stand_down, 0, "{snr} dB");
    }
    let quiet = &rows[&20];
    assert!(
        quiet.detected * 10 >= quiet.speech * 9,
        "voice activity {}/{}",
        quiet.detected,
        quiet.speech
    );
    assert!(
        quiet.help_heard * 2 >= quiet.help,
        "help {}/{}",
        quiet.help_heard,
        quiet.help
    );
    let work = tempfile::tempdir().unwrap();
    let sphinx_cfg = nuni::config::Voice {
        recogniser: nuni::config::Recogniser::Pocketsphinx,
        ..cfg.clone()
    };
    let mut sphinx = |_: &str| {
        nuni::voice::recognise::from_config(&sphinx_cfg, &rt, &phrases, work.path())
            .unwrap()
            .unwrap()
    };
    let rows = trial::run(&clips, &mut vad, seg, &phrases, &mut sphinx, true);
    println!("pocketsphinx:\n{}", trial::table(&rows));
    for (snr, r) in &rows {
        assert_eq!(r.false_stand_down, 0, "{snr} dB");
    }
}

#[test]
fn a_bad_voice_section_names_its_key_and_exits_78() {
    // (It starts daemons too: not beside one being timed.)
    let _alone = alone();
    let dir = tempfile::tempdir().unwrap();
    for (rest, key) in [
        ("input = \"mic\"", "voice.input"),
        ("recogniser = \"command\"", "voice.command"),
        ("okay = [\"help\"]", "voice.okay"),
        ("threshold = 2.0", "voice.threshold"),
        ("rate = 44100", "voice.rate"),
        ("answer_margin = -1.0", "voice.answer_margin"),
        ("okay_margin = 99.0", "voice.okay_margin"),
        ("whisper_model = \" \"", "voice.whisper_model"),
    ] {
        let cfg = common::daemon_config(dir.path(), &format!("[voice]\nenabled = true\n{rest}\n"));
        let err = common::fails_with(common::nuni().args(["check-config"]).arg(&cfg), 78, key);
        assert!(err.contains("nuni.toml:"), "{err}");
    }
    // A model that is not there stops the start, named.
    let cfg = common::daemon_config(
        dir.path(),
        "[source]\nurl = \"rtsp://127.0.0.1:9/stream2\"\n[inference]\nproviders = [\"cpu\"]\n[voice]\nenabled = true\nmodel = \"/nonexistent/vad.onnx\"\nrecogniser = \"none\"\n",
    );
    let mut run = common::nuni();
    run.args(["run", "--config"]).arg(&cfg);
    let (code, err) = common::exit_and_stderr(&mut run);
    assert_ne!(code, Some(0));
    assert!(
        err.contains("voice.model") && err.contains("/nonexistent/vad.onnx"),
        "{err}"
    );
    // So does a speech model that is not there, or not Whisper's graphs.
    let bad = dir.path().join("not-whisper");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::write(bad.join("whisper.json"), "{\"eot\": 1}").unwrap();
    for (folder, says) in [
        (
            "/nonexistent/whisper".to_owned(),
            "make it with `scripts/prepare-models --whisper`",
        ),
        (bad.display().to_string(), "missing field"),
    ] {
        let cfg = common::daemon_config(
            dir.path(),
            &format!(
                "[source]\nurl = \"rtsp://127.0.0.1:9/stream2\"\n[inference]\nproviders = [\"cpu\"]\n[voice]\nenabled = true\nmodel = \"{ROOT}/models/silero_vad.onnx\"\nwhisper_model = \"{folder}\"\n"
            ),
        );
        let mut run = common::nuni();
        run.args(["run", "--config"]).arg(&cfg);
        let (code, err) = common::exit_and_stderr(&mut run);
        assert_ne!(code, Some(0));
        assert!(
            err.contains("voice.whisper_model") && err.contains(says),
            "{err}"
        );
    }
}
