//! Counters the edges keep for `/metrics` (Prometheus text format). Plain
//! atomics: updating one never blocks the controller or perception.

use crate::controller::{ResponseSource, State};
use std::fmt::Write as _;
use std::sync::atomic::{AtomicU64, Ordering};

/// Upper bounds of the latency histogram buckets, in milliseconds.
const BUCKETS_MS: [f64; 9] = [5.0, 10.0, 20.0, 40.0, 60.0, 100.0, 200.0, 500.0, 1000.0];

#[derive(Debug, Default)]
pub struct Histogram {
    buckets: [AtomicU64; 9],
    count: AtomicU64,
    sum_us: AtomicU64,
}

impl Histogram {
    pub fn observe(&self, ms: f64) {
        for (b, le) in self.buckets.iter().zip(BUCKETS_MS) {
            if ms <= le {
                b.fetch_add(1, Ordering::Relaxed);
            }
        }
        self.count.fetch_add(1, Ordering::Relaxed);
        self.sum_us
            .fetch_add((ms * 1000.0) as u64, Ordering::Relaxed);
    }

    fn render(&self, out: &mut String, name: &str, labels: &str, help: &str) {
        let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} histogram");
        for (b, le) in self.buckets.iter().zip(BUCKETS_MS) {
            let _ = writeln!(
                out,
                "{name}_bucket{{{labels},le=\"{}\"}} {}",
                le / 1000.0,
                b.load(Ordering::Relaxed)
            );
        }
        let n = self.count.load(Ordering::Relaxed);
        let _ = writeln!(out, "{name}_bucket{{{labels},le=\"+Inf\"}} {n}");
        let _ = writeln!(
            out,
            "{name}_sum{{{labels}}} {}",
            self.sum_us.load(Ordering::Relaxed) as f64 / 1e6
        );
        let _ = writeln!(out, "{name}_count{{{labels}}} {n}");
    }
}

#[derive(Debug, Default)]
pub struct Metrics {
    pub transitions: [AtomicU64; 9],
    pub prompts: AtomicU64,
    pub responses: [AtomicU64; 3],
    pub alerts: AtomicU64,
    pub duplicates_suppressed: AtomicU64,
    pub frames_dropped: AtomicU64,
    /// Episode records not written because the disk stalled (the queue to
    /// the records writer was full).
    pub records_dropped: AtomicU64,
    pub camera_commands: AtomicU64,
    pub camera_failures: AtomicU64,
    pub pose_inference: Histogram,
}

impl Metrics {
    pub fn transition(&self, to: State) {
        if let Some(i) = State::ALL.iter().position(|s| *s == to) {
            self.transitions[i].fetch_add(1, Ordering::Relaxed);
        }
    }

    pub fn response(&self, s: ResponseSource) {
        let i = match s {
            ResponseSource::Button => 0,
            ResponseSource::Waving => 1,
            ResponseSource::Api => 2,
        };
        self.responses[i].fetch_add(1, Ordering::Relaxed);
    }

    pub fn render(&self, out: &mut String) {
        let _ = writeln!(
            out,
            "# HELP nuni_transitions_total State changes, by the state entered.\n# TYPE nuni_transitions_total counter"
        );
        for (s, n) in State::ALL.iter().zip(&self.transitions) {
            let _ = writeln!(
                out,
                "nuni_transitions_total{{to=\"{s}\"}} {}",
                n.load(Ordering::Relaxed)
            );
        }
        let _ = writeln!(
            out,
            "# HELP nuni_responses_total Answers accepted, by source.\n# TYPE nuni_responses_total counter"
        );
        for (s, n) in ["button", "waving", "api"].iter().zip(&self.responses) {
            let _ = writeln!(
                out,
                "nuni_responses_total{{source=\"{s}\"}} {}",
                n.load(Ordering::Relaxed)
            );
        }
        let simple = [
            (
                "nuni_prompts_total",
                "Questions and replies shown.",
                &self.prompts,
            ),
            ("nuni_alerts_total", "Alerts published.", &self.alerts),
            (
                "nuni_duplicate_alerts_suppressed_total",
                "Alerts suppressed inside the cooldown.",
                &self.duplicates_suppressed,
            ),
            (
                "nuni_frames_dropped_total",
                "Camera frames replaced before perception took them.",
                &self.frames_dropped,
            ),
            (
                "nuni_records_dropped_total",
                "Episode records dropped because the disk could not keep up.",
                &self.records_dropped,
            ),
            (
                "nuni_camera_commands_total",
                "Pan/tilt, preset and privacy commands the camera accepted.",
                &self.camera_commands,
            ),
            (
                "nuni_camera_failures_total",
                "Camera commands that failed (each retried with backoff).",
                &self.camera_failures,
            ),
        ];
        for (name, help, v) in simple {
            let _ = writeln!(
                out,
                "# HELP {name} {help}\n# TYPE {name} counter\n{name} {}",
                v.load(Ordering::Relaxed)
            );
        }
        self.pose_inference.render(
            out,
            "nuni_inference_seconds",
            "model=\"pose\"",
            "Pose path time per frame (model call included).",
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_counters_and_cumulative_buckets() {
        let m = Metrics::default();
        m.transition(State::Ask1);
        m.response(ResponseSource::Waving);
        m.pose_inference.observe(42.0);
        m.pose_inference.observe(7.0);
        let mut s = String::new();
        m.render(&mut s);
        assert!(s.contains("nuni_transitions_total{to=\"ask1\"} 1"), "{s}");
        assert!(
            s.contains("nuni_responses_total{source=\"waving\"} 1"),
            "{s}"
        );
        assert!(
            s.contains("nuni_inference_seconds_bucket{model=\"pose\",le=\"0.01\"} 1"),
            "{s}"
        );
        assert!(
            s.contains("nuni_inference_seconds_bucket{model=\"pose\",le=\"0.06\"} 2"),
            "{s}"
        );
        assert!(
            s.contains("nuni_inference_seconds_count{model=\"pose\"} 2"),
            "{s}"
        );
    }
}
