//! Decode cost: 640x360 H.264 to packed RGB through the real source (file
//! input, unpaced, one decoder thread), frames per second and CPU time per
//! frame. `cargo bench --bench decode`. Goal (ingest issue): under 5 ms of
//! one core per frame.

mod support;
use support::cpu_time;

use nuni::source::{Settings, Source};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let secs = if full { 40 } else { 2 };
    let path =
        Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("bench-640x360-30fps-{secs}s.mp4"));
    if !path.exists() {
        let ok = Command::new("ffmpeg")
            .args(["-v", "error", "-y", "-f", "lavfi", "-i"])
            .arg(format!("testsrc2=size=640x360:rate=30:duration={secs}"))
            .args([
                "-c:v", "libx264", "-preset", "veryfast", "-g", "30", "-pix_fmt", "yuv420p",
            ])
            .arg(&path)
            .status()
            .expect("ffmpeg not found: run scripts/setup");
        assert!(ok.success());
    }
    let mut s = Settings::for_url(path.to_str().unwrap());
    s.pace = false;
    s.decode_threads = 1;
    let (wall0, cpu0) = (Instant::now(), cpu_time());
    let src = Source::spawn(s).unwrap();
    let slot = src.frames();
    let mut taken = 0u64;
    while slot.recv_blocking(Duration::from_secs(30)).is_ok() {
        taken += 1;
    }
    let decoded = src.stats().counters.frames_decoded.get();
    src.join().unwrap();
    let (wall, cpu) = (wall0.elapsed(), cpu_time() - cpu0);
    println!(
        "decode 640x360 H.264 -> RGB24: {decoded} frames in {:.2} s = {:.0} fps; CPU {:.2} ms/frame ({} taken by the consumer)",
        wall.as_secs_f64(),
        decoded as f64 / wall.as_secs_f64(),
        cpu.as_secs_f64() * 1000.0 / decoded as f64,
        taken
    );
}
