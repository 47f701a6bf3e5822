//! What the bench binaries share.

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
