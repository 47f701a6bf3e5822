//! What the bench binaries share.

use std::time::Duration;

/// Prints p50, p99 and max of `v` in milliseconds.
pub fn summary(name: &str, mut v: Vec<Duration>) {
    v.sort();
    let ms = |d: Duration| d.as_secs_f64() * 1000.0;
    let q = |f: f64| ms(v[((v.len() - 1) as f64 * f) as usize]);
    println!(
        "{name}: p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms ({} samples)",
        q(0.5),
        q(0.99),
        ms(*v.last().unwrap()),
        v.len()
    );
}
