//! What the bench binaries share (each uses some of it).
#![allow(dead_code)]

use std::time::Duration;

/// Prints p50, p99 and max of `v` in milliseconds.
pub fn summary(name: &str, mut v: Vec<Duration>) {
    v.sort();
    let ms = |d: Duration| d.as_secs_f64() * 1000.0;
    let q = |f: f64| ms(v[((v.len() - 1) as f64 * f) as usize]);
    println!(
        "{name}: p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms ({} samples)",
        q(0.5),
        q(0.99),
        ms(*v.last().unwrap()),
        v.len()
    );
}

/// The runtime the benches measure on: two workers, as on the device.
pub fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("a tokio runtime")
}

/// The CPU time this process has used (user and system, all threads), at
/// the kernel's 10 ms tick.
pub fn cpu_time() -> Duration {
    let stat = std::fs::read_to_string("/proc/self/stat").expect("/proc/self/stat");
    // The command name may hold spaces; the fields after it may not.
    let after = &stat[stat.rfind(')').expect("a stat line") + 2..];
    let field = |i: usize| -> u64 {
        after
            .split(' ')
            .nth(i)
            .and_then(|v| v.parse().ok())
            .expect("a tick count")
    };
    // Fields 14 and 15 of the line; 3 is the first after the name.
    Duration::from_millis((field(11) + field(12)) * 10)
}

/// Every frame of `video`, decoded once by nuni's own source, in order.
pub fn decode(video: &std::path::Path) -> Vec<std::sync::Arc<nuni::source::Frame>> {
    let mut s = nuni::source::Settings::for_url(video.to_str().expect("a UTF-8 path"));
    s.pace = false;
    s.lossless = true;
    let src = nuni::source::Source::spawn(s).expect("the video opens");
    let slot = src.frames();
    let mut out = Vec::new();
    while let Ok(f) = slot.recv_blocking(Duration::from_secs(30)) {
        out.push(f);
    }
    out
}

/// This process's resident memory now, in MB.
pub fn rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .unwrap_or_default()
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(0.0, |kb| kb / 1024.0)
}
