//! What the dispatcher counts: the controller's transitions and answers,
//! the prompts shown, alerts published and suppressed, episode records
//! dropped, and workers restarted in place.

use crate::controller::{ResponseSource, State};
use crate::metrics::{Counted, Labels, Registry, label, register_counters};
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;

#[derive(Debug, Default)]
pub struct DaemonCounters {
    transitions: Family<Labels, Counter>,
    responses: Family<Labels, Counter>,
    pub prompts: Counter,
    pub alerts: Counter,
    pub duplicates_suppressed: Counter,
    /// Episode records not written because the disk stalled (the queue to
    /// the records writer was full).
    pub records_dropped: Counter,
    /// Workers restarted in place after a panic (the camera executor).
    pub worker_restarts: Counter,
}

impl DaemonCounters {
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
            ResponseSource::Mqtt => "mqtt",
            ResponseSource::Voice => "voice",
        };
        self.responses.get_or_create(&label("source", source)).inc();
    }
}

impl Counted for DaemonCounters {
    fn register(&self, r: &mut Registry) {
        // Every label value exists from the start, at 0: a rate over a
        // series that appears only when it first counts is wrong.
        for s in State::ALL {
            let _ = self.transitions.get_or_create(&label("to", s.as_str()));
        }
        for s in ["button", "waving", "api", "mqtt", "voice"] {
            let _ = self.responses.get_or_create(&label("source", s));
        }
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
        register_counters(
            r,
            &[
                ("nuni_prompts", "Questions and replies shown", &self.prompts),
                ("nuni_alerts", "Alerts published", &self.alerts),
                (
                    "nuni_duplicate_alerts_suppressed",
                    "Alerts suppressed inside the cooldown",
                    &self.duplicates_suppressed,
                ),
                (
                    "nuni_records_dropped",
                    "Episode records dropped because the disk could not keep up",
                    &self.records_dropped,
                ),
                (
                    "nuni_worker_restarts",
                    "Workers restarted in place after a panic (the camera executor)",
                    &self.worker_restarts,
                ),
            ],
        );
    }
}
