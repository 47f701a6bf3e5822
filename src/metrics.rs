//! The counters the edges keep, and `/metrics`: one `prometheus-client`
//! registry that every edge's metrics are registered into, encoded as
//! OpenMetrics text. The metric names are an interface (SPEC §6): the
//! dashboards and alerts people build on them must keep working.
//!
//! Counters are `prometheus-client` atomics (a labelled one is found under
//! a read lock, held for the one increment), so updating one never waits on
//! a scrape; the controller itself counts nothing. The few values that are read rather than
//! counted (the controller's state, the outbox backlog) are set at scrape
//! time.

use crate::controller::{ResponseSource, State};
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::Histogram;
use prometheus_client::registry::{Registry, Unit};

/// Upper bounds of the inference-time histogram buckets, in seconds.
// Up to 5 s: a video classifier on a CPU takes a second or more a clip.
const BUCKETS_S: [f64; 11] = [0.005, 0.01, 0.02, 0.04, 0.06, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0];

type Labels = Vec<(String, String)>;

fn label(key: &str, value: &str) -> Labels {
    vec![(key.to_owned(), value.to_owned())]
}

fn time_histogram() -> Histogram {
    Histogram::new(BUCKETS_S)
}

/// What the daemon's own tasks count.
#[derive(Debug)]
pub struct Metrics {
    transitions: Family<Labels, Counter>,
    responses: Family<Labels, Counter>,
    pub prompts: Counter,
    pub alerts: Counter,
    pub duplicates_suppressed: Counter,
    pub frames_dropped: Counter,
    /// Frames the pose model failed on (counted apart from drops).
    pub inference_failures: Counter,
    /// Episode records not written because the disk stalled (the queue to
    /// the records writer was full).
    pub records_dropped: Counter,
    pub camera_commands: Counter,
    pub camera_failures: Counter,
    /// Moves made to keep the person in view, and sweep steps.
    pub camera_follow_moves: Counter,
    pub camera_sweep_steps: Counter,
    /// Workers restarted in place after a panic (the camera executor).
    pub worker_restarts: Counter,
    /// RGB clips classified, skipped (the model was still busy with an
    /// earlier one), and not made (nobody in the span).
    pub rgb_clips: Counter,
    pub rgb_clips_skipped: Counter,
    pub rgb_clips_without_person: Counter,
    inference: Family<Labels, Histogram, fn() -> Histogram>,
}

impl Default for Metrics {
    fn default() -> Self {
        Metrics {
            transitions: Family::default(),
            responses: Family::default(),
            prompts: Counter::default(),
            alerts: Counter::default(),
            duplicates_suppressed: Counter::default(),
            frames_dropped: Counter::default(),
            inference_failures: Counter::default(),
            records_dropped: Counter::default(),
            camera_commands: Counter::default(),
            camera_failures: Counter::default(),
            camera_follow_moves: Counter::default(),
            camera_sweep_steps: Counter::default(),
            worker_restarts: Counter::default(),
            rgb_clips: Counter::default(),
            rgb_clips_skipped: Counter::default(),
            rgb_clips_without_person: Counter::default(),
            inference: Family::new_with_constructor(time_histogram),
        }
    }
}

impl Metrics {
    pub fn transition(&self, to: State) {
        self.transitions
            .get_or_create(&label("to", to.as_str()))
            .inc();
    }

    pub fn response(&self, s: ResponseSource) {
        let source = match s {
            ResponseSource::Button => "button",
            ResponseSource::Waving => "waving",
            ResponseSource::Api => "api",
        };
        self.responses.get_or_create(&label("source", source)).inc();
    }

    /// One frame's pose path time, in milliseconds.
    pub fn pose_inference(&self, ms: f64) {
        self.inference
            .get_or_create(&label("model", "pose"))
            .observe(ms / 1000.0);
    }

    /// One RGB clip's model time, in milliseconds.
    pub fn rgb_inference(&self, ms: f64) {
        self.inference
            .get_or_create(&label("model", "rgb"))
            .observe(ms / 1000.0);
    }

    fn register(&self, r: &mut Registry) {
        // Every label value exists from the start, at 0: a rate over a
        // series that appears only when it first counts is wrong.
        for s in State::ALL {
            let _ = self.transitions.get_or_create(&label("to", s.as_str()));
        }
        for s in ["button", "waving", "api"] {
            let _ = self.responses.get_or_create(&label("source", s));
        }
        let _ = self.inference.get_or_create(&label("model", "pose"));
        let _ = self.inference.get_or_create(&label("model", "rgb"));
        r.register(
            "nuni_transitions",
            "State changes, by the state entered",
            self.transitions.clone(),
        );
        r.register(
            "nuni_responses",
            "Answers accepted, by source",
            self.responses.clone(),
        );
        let simple = [
            ("nuni_prompts", "Questions and replies shown", &self.prompts),
            ("nuni_alerts", "Alerts published", &self.alerts),
            (
                "nuni_duplicate_alerts_suppressed",
                "Alerts suppressed inside the cooldown",
                &self.duplicates_suppressed,
            ),
            (
                "nuni_frames_dropped",
                "Camera frames replaced before perception took them",
                &self.frames_dropped,
            ),
            (
                "nuni_inference_failures",
                "Camera frames the pose model failed on",
                &self.inference_failures,
            ),
            (
                "nuni_records_dropped",
                "Episode records dropped because the disk could not keep up",
                &self.records_dropped,
            ),
            (
                "nuni_camera_commands",
                "Pan/tilt, preset and privacy commands the camera accepted",
                &self.camera_commands,
            ),
            (
                "nuni_camera_failures",
                "Camera commands that failed (each retried with backoff)",
                &self.camera_failures,
            ),
            (
                "nuni_camera_follow_moves",
                "Pan/tilt moves made to keep the person in view",
                &self.camera_follow_moves,
            ),
            (
                "nuni_camera_sweep_steps",
                "Steps of the sweep across an empty room",
                &self.camera_sweep_steps,
            ),
            (
                "nuni_worker_restarts",
                "Workers restarted in place after a panic (the camera executor)",
                &self.worker_restarts,
            ),
            (
                "nuni_rgb_clips",
                "RGB clips classified by the video model",
                &self.rgb_clips,
            ),
            (
                "nuni_rgb_clips_skipped",
                "RGB clips skipped because the video model was still busy with an earlier one",
                &self.rgb_clips_skipped,
            ),
            (
                "nuni_rgb_clips_without_person",
                "RGB clips not made because nobody was tracked in their span",
                &self.rgb_clips_without_person,
            ),
        ];
        for (name, help, c) in simple {
            r.register(name, help, c.clone());
        }
        r.register_with_unit(
            "nuni_inference",
            "Model time: the pose path per frame (pose model and cue pipeline), the RGB path per clip (the video model)",
            Unit::Seconds,
            self.inference.clone(),
        );
    }
}

/// The alert sender's counters.
#[derive(Debug, Default)]
pub struct WebhookCounters {
    pub attempts: Counter,
    pub delivered: Counter,
    pub retries: Counter,
    pub failed: Counter,
    pub expired: Counter,
}

impl WebhookCounters {
    fn register(&self, r: &mut Registry) {
        let all = [
            (
                "nuni_webhook_attempts",
                "Webhook delivery attempts",
                &self.attempts,
            ),
            (
                "nuni_webhook_delivered",
                "Webhook deliveries that succeeded",
                &self.delivered,
            ),
            (
                "nuni_webhook_retries",
                "Webhook attempts that will be retried",
                &self.retries,
            ),
            (
                "nuni_webhook_failed",
                "Webhook deliveries refused for good",
                &self.failed,
            ),
            (
                "nuni_webhook_expired",
                "Alerts not delivered in time",
                &self.expired,
            ),
        ];
        for (name, help, c) in all {
            r.register(name, help, c.clone());
        }
    }
}

/// The camera stream's counters.
#[derive(Debug, Default)]
pub struct SourceCounters {
    pub frames_decoded: Counter,
    pub reconnects: Counter,
    pub connect_attempts: Counter,
    pub decode_errors: Counter,
}

impl SourceCounters {
    fn register(&self, r: &mut Registry) {
        let all = [
            (
                "nuni_frames_decoded",
                "Frames decoded from the camera",
                &self.frames_decoded,
            ),
            (
                "nuni_source_reconnects",
                "Camera stream reconnects",
                &self.reconnects,
            ),
            (
                "nuni_source_connect_attempts",
                "Camera stream connection attempts (the first one included)",
                &self.connect_attempts,
            ),
            (
                "nuni_decode_errors",
                "Camera stream decode errors",
                &self.decode_errors,
            ),
        ];
        for (name, help, c) in all {
            r.register(name, help, c.clone());
        }
    }
}

/// The one registry behind `/metrics`, with the edges that exist in this
/// run registered into it.
#[derive(Debug)]
pub struct Exposition {
    registry: Registry,
    state: Family<Labels, Gauge>,
    /// One unlabelled series while the backlog can be read; none when it
    /// cannot (an unreadable outbox must not look like an empty one).
    backlog: Option<Family<Labels, Gauge>>,
}

/// The edges a run has; `None` for the ones it does not (no camera stream,
/// no alert targets).
#[derive(Debug, Default, Clone, Copy)]
pub struct Edges<'a> {
    pub daemon: Option<&'a Metrics>,
    pub webhooks: Option<&'a WebhookCounters>,
    pub source: Option<&'a SourceCounters>,
    /// Whether there is an outbox whose backlog to report.
    pub outbox: bool,
}

/// The content type of [`Exposition::render`]'s output.
pub const CONTENT_TYPE: &str = "application/openmetrics-text; version=1.0.0; charset=utf-8";

impl Exposition {
    pub fn new(edges: Edges<'_>) -> Exposition {
        let mut registry = Registry::default();
        let state = Family::<Labels, Gauge>::default();
        for s in State::ALL {
            let _ = state.get_or_create(&label("state", s.as_str()));
        }
        registry.register(
            "nuni_controller_state",
            "1 for the state the controller is in",
            state.clone(),
        );
        if let Some(m) = edges.webhooks {
            m.register(&mut registry);
        }
        if let Some(m) = edges.source {
            m.register(&mut registry);
        }
        if let Some(m) = edges.daemon {
            m.register(&mut registry);
        }
        let backlog = edges.outbox.then(|| {
            let g = Family::<Labels, Gauge>::default();
            registry.register("nuni_outbox_backlog", "Deliveries still pending", g.clone());
            g
        });
        Exposition {
            registry,
            state,
            backlog,
        }
    }

    /// The OpenMetrics text for this moment: `state` is the controller's,
    /// `backlog` the outbox's pending deliveries if they could be read.
    pub fn render(&self, state: State, backlog: Option<u64>) -> String {
        for s in State::ALL {
            self.state
                .get_or_create(&label("state", s.as_str()))
                .set(i64::from(s == state));
        }
        if let Some(g) = &self.backlog {
            match backlog {
                Some(n) => {
                    g.get_or_create(&Vec::new())
                        .set(i64::try_from(n).unwrap_or(i64::MAX));
                }
                None => g.clear(),
            }
        }
        let mut out = String::new();
        // Writing to a String cannot fail.
        let _ = prometheus_client::encoding::text::encode(&mut out, &self.registry);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_counters_the_state_and_cumulative_buckets() {
        let m = Metrics::default();
        let w = WebhookCounters::default();
        let e = Exposition::new(Edges {
            daemon: Some(&m),
            webhooks: Some(&w),
            source: None,
            outbox: true,
        });
        m.transition(State::Ask1);
        m.response(ResponseSource::Waving);
        m.pose_inference(42.0);
        m.pose_inference(7.0);
        w.delivered.inc();
        let s = e.render(State::Wait1, Some(3));
        for line in [
            "nuni_transitions_total{to=\"ask1\"} 1",
            "nuni_transitions_total{to=\"stay\"} 0",
            "nuni_responses_total{source=\"waving\"} 1",
            "nuni_webhook_delivered_total 1",
            "nuni_controller_state{state=\"wait1\"} 1",
            "nuni_controller_state{state=\"idle\"} 0",
            "nuni_outbox_backlog 3",
            "# UNIT nuni_inference_seconds seconds",
            "nuni_inference_seconds_count{model=\"pose\"} 2",
            // The RGB path's series exist from the start, at 0.
            "nuni_inference_seconds_count{model=\"rgb\"} 0",
            "nuni_rgb_clips_skipped_total 0",
        ] {
            assert!(s.lines().any(|l| l == line), "{line} missing from\n{s}");
        }
        let bucket = |le: &str| {
            s.lines()
                .find(|l| {
                    l.starts_with("nuni_inference_seconds_bucket")
                        && l.contains("model=\"pose\"")
                        && l.contains(&format!("le=\"{le}\""))
                })
                .map(|l| l.rsplit(' ').next().unwrap_or_default().to_owned())
        };
        assert_eq!(bucket("0.01").as_deref(), Some("1"), "{s}");
        assert_eq!(bucket("0.06").as_deref(), Some("2"), "{s}");
        assert!(s.ends_with("# EOF\n"), "{s}");
        assert!(!s.contains("nuni_frames_decoded"), "no source in this run");
        assert!(s.contains("# HELP nuni_alerts Alerts published.\n"), "{s}");
        // The source's counters, every one of them, when there is a source.
        let src = SourceCounters::default();
        src.connect_attempts.inc_by(3);
        src.reconnects.inc_by(2);
        let with_source = Exposition::new(Edges {
            daemon: Some(&m),
            webhooks: None,
            source: Some(&src),
            outbox: false,
        })
        .render(State::Idle, None);
        for line in [
            "nuni_source_connect_attempts_total 3",
            "nuni_source_reconnects_total 2",
            "nuni_frames_decoded_total 0",
            "nuni_decode_errors_total 0",
            "nuni_inference_failures_total 0",
            "nuni_worker_restarts_total 0",
        ] {
            assert!(
                with_source.lines().any(|l| l == line),
                "{line} missing from\n{with_source}"
            );
        }
        // An outbox that cannot be read shows no backlog, not a stale one.
        let s = e.render(State::Idle, None);
        assert!(
            !s.lines().any(|l| l.starts_with("nuni_outbox_backlog")),
            "{s}"
        );
    }
}
