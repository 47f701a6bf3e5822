//! What listening costs beside the pose path: the camera's stream (H.264
//! 640x360 and G.711 A-law, from tests/support/rtsp_server.py --audio) through
//! the real source, the pose model on every frame it can take, and, with
//! audio on, the tap open the whole time (a window that never closes),
//! the audio track decoded and the listener's Silero model scoring it,
//! with a voice talking throughout. Pose frames per second and CPU, audio
//! off and on; then the same with every utterance the listener cuts also
//! heard by the default recogniser (Whisper tiny.en, answers scored): its
//! time per utterance (median, p95) and the memory it adds.
//! `cargo bench --bench voice_cost`.

mod support;
use support::cpu_time;

use nuni::onnx::Runtime;
use nuni::perception::yolo::YoloPose;
use nuni::source::{Settings, Source};
use nuni::tap::Tap;
use nuni::voice::segment::{Segmenter, Settings as SegSettings};
use nuni::voice::vad::{CHUNK, Vad};
use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// CPU time of this process's threads whose name starts with `prefix`.
fn thread_cpu(prefix: &str) -> Duration {
    let tick = 100.0; // USER_HZ
    let mut total = 0.0;
    for t in std::fs::read_dir("/proc/self/task")
        .unwrap()
        .filter_map(Result::ok)
    {
        let comm = std::fs::read_to_string(t.path().join("comm")).unwrap_or_default();
        if !comm.starts_with(prefix) {
            continue;
        }
        let stat = std::fs::read_to_string(t.path().join("stat")).unwrap_or_default();
        let after = &stat[stat.rfind(')').unwrap() + 2..];
        let f: Vec<&str> = after.split(' ').collect();
        total += (f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap()) / tick;
    }
    Duration::from_secs_f64(total)
}

fn main() {
    // `cargo test` runs benches once, quickly: the measuring is for
    // `cargo bench`.
    let full = std::env::args().any(|a| a == "--bench");
    let secs = if full { 30 } else { 3 };
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"));
    let video = dir.join("voice-cost-640x360.mp4");
    if !video.exists() {
        let ok = Command::new("ffmpeg")
            .args([
                "-v",
                "error",
                "-y",
                "-f",
                "lavfi",
                "-i",
                "testsrc2=size=640x360:rate=15:duration=200",
            ])
            .args([
                "-c:v",
                "libx264",
                "-preset",
                "veryfast",
                "-g",
                "15",
                "-pix_fmt",
                "yuv420p",
                "-movflags",
                "+faststart",
            ])
            .arg(&video)
            .status()
            .unwrap();
        assert!(ok.success());
    }
    // A voice talking the whole time.
    let speech = dir.join("voice-cost-speech.raw");
    let ok = Command::new("sh")
        .arg("-c")
        .arg(format!(
            "espeak-ng -v en-us --stdout 'I fell and I cannot get up, please call my daughter, I am on the floor by the bed and my hip hurts' | ffmpeg -v error -y -i - -ar 8000 -ac 1 -f s16le {}",
            speech.display()
        ))
        .status()
        .unwrap();
    assert!(ok.success());
    let mut server = Command::new("/usr/bin/python3")
        .arg(root.join("tests/support/rtsp_server.py"))
        .arg("--audio")
        .arg(&video)
        .arg("0")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = server.stdin.take().unwrap();
    let mut out = BufReader::new(server.stdout.take().unwrap()).lines();
    let port: u16 = out
        .next()
        .unwrap()
        .unwrap()
        .strip_prefix("listening ")
        .unwrap()
        .parse()
        .unwrap();
    for _ in 0..200 {
        writeln!(stdin, "play {}", speech.display()).unwrap();
    }
    stdin.flush().unwrap();
    std::thread::spawn(move || for _ in out {});

    let rt = Runtime::cpu(2).unwrap();
    let mut pose = YoloPose::load(&rt, &root.join("models/yolo11n-pose.onnx"), 0.25, 0.45).unwrap();
    let vad_rt = Runtime::cpu(1).unwrap();
    let vad_rt2 = Runtime::cpu(2).unwrap();
    println!("pose path on every frame it can take, {secs} s each, 640x360 at 15 fps from RTSP\n");
    println!(
        "| audio | pose fps | process CPU (cores) | source thread | voice listener |\n|---|---|---|---|---|"
    );
    let times = Arc::new(std::sync::Mutex::new(Vec::<f64>::new()));
    let mut added_mb = 0.0;
    for (audio, hear) in [(false, false), (true, false), (true, true)] {
        let recogniser = hear.then(|| {
            let before = support::rss_mb();
            let cfg = nuni::config::Voice {
                whisper_model: root.join("models/whisper-tiny.en").display().to_string(),
                ..nuni::config::Voice::default()
            };
            let phrases = nuni::voice::Phrases::new(&cfg.help, &cfg.okay);
            let r = nuni::voice::recognise::from_config(&cfg, &vad_rt2, &phrases, dir)
                .unwrap()
                .unwrap();
            added_mb = support::rss_mb() - before;
            (r, phrases)
        });
        let times = times.clone();
        let url = format!("rtsp://127.0.0.1:{port}/stream2");
        let mut s = Settings::for_url(&url);
        let stop = Arc::new(AtomicBool::new(false));
        let chunks = Arc::new(AtomicU64::new(0));
        let listener = audio.then(|| {
            let (tap, rx) = Tap::new(Duration::from_secs(2), Duration::ZERO);
            let tap = Arc::new(tap);
            tap.set_open(true);
            s.audio = Some(tap);
            let mut vad = Vad::load(&vad_rt, &root.join("models/silero_vad.onnx")).unwrap();
            let (stop, chunks) = (stop.clone(), chunks.clone());
            std::thread::Builder::new()
                .name("nuni-voice".into())
                .spawn(move || {
                    let mut recogniser = recogniser;
                    let cfg = nuni::config::Voice::default();
                    let mut seg = Segmenter::new(SegSettings::from_config(&cfg, 0.032));
                    let mut pending = Vec::new();
                    let mut heard = Vec::new();
                    while !stop.load(Ordering::Relaxed) {
                        let Ok(b) = rx.recv_timeout(Duration::from_millis(50)) else {
                            continue;
                        };
                        pending.extend(b.samples);
                        while pending.len() >= CHUNK {
                            let c: Vec<i16> = pending.drain(..CHUNK).collect();
                            heard.extend_from_slice(&c);
                            let p = vad.score(&c).unwrap();
                            let u = seg.push(p);
                            chunks.fetch_add(1, Ordering::Relaxed);
                            if let (Some(u), Some((r, phrases))) = (u, recogniser.as_mut()) {
                                let (a, b) = (u.start as usize * CHUNK, u.end as usize * CHUNK);
                                let t0 = Instant::now();
                                let _ = r.hear(&heard[a..b.min(heard.len())], phrases);
                                times.lock().unwrap().push(t0.elapsed().as_secs_f64());
                            }
                        }
                    }
                })
                .unwrap()
        });
        let src = Source::spawn(s).unwrap();
        let slot = src.frames();
        // Settle: connected and the first frames through.
        let _ = slot.recv_blocking(Duration::from_secs(10)).unwrap();
        let (t0, cpu0, s0, v0) = (
            Instant::now(),
            cpu_time(),
            thread_cpu("nuni-source"),
            thread_cpu("nuni-voice"),
        );
        let c0 = chunks.load(Ordering::Relaxed);
        let mut frames = 0u64;
        while t0.elapsed() < Duration::from_secs(secs) {
            let f = slot.recv_blocking(Duration::from_secs(5)).unwrap();
            pose.detect(&f.rgb, f.width as usize, f.height as usize)
                .unwrap();
            frames += 1;
        }
        let wall = t0.elapsed().as_secs_f64();
        let cores = |d: Duration| d.as_secs_f64() / wall;
        let (cpu, src_cpu, voice_cpu) = (
            cores(cpu_time() - cpu0),
            cores(thread_cpu("nuni-source") - s0),
            cores(thread_cpu("nuni-voice") - v0),
        );
        let scored = chunks.load(Ordering::Relaxed) - c0;
        println!(
            "| {} | {:.1} | {cpu:.2} | {src_cpu:.3} | {} |",
            match (audio, hear) {
                (false, _) => "off",
                (true, false) => "on (tap open throughout)",
                (true, true) => "on, every utterance heard by Whisper",
            },
            frames as f64 / wall,
            if audio {
                format!(
                    "{voice_cpu:.3} ({:.1} s of audio scored)",
                    scored as f64 * 0.032
                )
            } else {
                "-".into()
            },
        );
        stop.store(true, Ordering::Relaxed);
        src.stop().unwrap();
        if let Some(l) = listener {
            l.join().unwrap();
        }
    }
    let _ = server.kill();
    let _ = server.wait();
    let mut t = times.lock().unwrap().clone();
    t.sort_by(f64::total_cmp);
    if let (Some(_), Some(worst)) = (t.first(), t.last()) {
        let at = |q: f64| t[((t.len() as f64 - 1.0) * q).round() as usize];
        println!(
            "\nWhisper beside the pose path: {} utterances, {:.3} s median, {:.3} s p95, {worst:.3} s worst per utterance; {added_mb:.0} MB resident added by loading it",
            t.len(),
            at(0.5),
            at(0.95)
        );
    }
}
