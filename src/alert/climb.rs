//! The task that climbs the escalation ladder (`alert::ladder`): it sends
//! each alert's next step when its wait for an acknowledgement is over,
//! takes acknowledgements (the local API, a signed callback, the
//! controller's own acknowledgement from Home Assistant), tells everyone
//! reached who is coming, tells the person ("Anna is on the way."), and
//! sends the resolution when the episode ends otherwise.
//!
//! Waits are on the monotonic clock. The outbox holds each ladder's
//! position and how long it had waited when last stored (at every step
//! and at shutdown); a new process resumes each wait from there plus the
//! wall time since, like a delivery's age, so a restart neither skips a
//! step nor sends one early.

use super::Outbox;
use super::ladder::{AckOutcome, Acked, Ladder};
use crate::clock::SharedClock;
use crate::controller::driver::DriverHandle;
use crate::store::offload;
use chrono::{DateTime, Utc};
use std::collections::HashMap;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::{Notify, mpsc, oneshot, watch};
use tokio_util::sync::CancellationToken;
use tracing::{error, info, warn};

/// How long the bedside page says who is coming.
pub const HELP_SHOWN: Duration = Duration::from_secs(30 * 60);

/// Who is coming, for the bedside page.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct Help {
    pub by: String,
    pub at: DateTime<Utc>,
    pub text: String,
}

/// Why an episode's ladder stops without an acknowledgement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Why {
    /// The person answered after the alert (the button, a wave).
    Answered,
    /// The episode ended (the stay timed out).
    Ended,
    /// The controller was acknowledged by someone nuni cannot name (Home
    /// Assistant's button, an ack with no name).
    AckedElsewhere,
}

pub type Reply = oneshot::Sender<Result<AckOutcome, String>>;

/// What the climber hears.
#[derive(Debug)]
pub enum Signal {
    /// An alert was committed on its ladder.
    Alerted,
    /// An acknowledgement: of this alert (any of its messages' ids), or of
    /// the one climbing; `callback_id` is taken once only.
    Ack {
        alert_id: Option<String>,
        by: String,
        via: String,
        callback_id: Option<String>,
        reply: Option<Reply>,
    },
    Resolved {
        episode: u64,
        why: Why,
    },
}

/// The climber's inputs, made by the daemon.
#[derive(Debug)]
pub struct Climber {
    pub outbox: Outbox,
    pub ladder: Ladder,
    pub clock: SharedClock,
    /// The sender's wake-up: a message is committed.
    pub wake: Arc<Notify>,
    pub rx: mpsc::Receiver<Signal>,
    pub help: watch::Sender<Option<Help>>,
    /// To end the controller's `stay` when someone acknowledges here.
    pub handle: DriverHandle,
    /// The speech program and its arguments, when speech is on.
    pub speech: Option<Vec<String>>,
    /// Pushover targets, whose receipts are polled, with each contact's
    /// name.
    pub pushover: Vec<(super::sender::Target, String)>,
    pub client: reqwest::Client,
}

/// How often Pushover receipts are asked about (Pushover asks for no
/// more than once every 5 seconds).
pub const RECEIPT_POLL: Duration = Duration::from_secs(5);

/// Each climbing alert's next message, on the monotonic clock.
#[derive(Debug)]
struct Due {
    at: Duration,
    sent: u32,
}

impl Climber {
    pub async fn run(mut self, stop: CancellationToken) {
        let mut climbing = HashMap::new();
        self.load(&mut climbing).await;
        let mut poll_at = self.clock.mono() + RECEIPT_POLL;
        loop {
            let next = climbing.values().map(|d: &Due| d.at).min();
            let polls = !self.pushover.is_empty() && !climbing.is_empty();
            tokio::select! {
                biased;
                () = stop.cancelled() => break,
                s = self.rx.recv() => match s {
                    Some(s) => self.signal(s, &mut climbing).await,
                    None => break,
                },
                () = self.clock.sleep_until(next.unwrap_or(Duration::MAX)), if next.is_some() => {
                    self.climb_due(&mut climbing).await;
                }
                () = self.clock.sleep_until(poll_at), if polls => {
                    poll_at = self.clock.mono() + RECEIPT_POLL;
                    self.poll_receipts(&mut climbing).await;
                }
            }
        }
        self.store_waits(&climbing).await;
    }

    /// The alerts climbing in the outbox, with the waits they had left.
    async fn load(&self, climbing: &mut HashMap<String, Due>) {
        let (ob, now) = (self.outbox.clone(), self.clock.now());
        match offload(move || ob.climbing(now)).await {
            Ok(all) => {
                let mono = self.clock.mono();
                for c in all {
                    let left = self.ladder.wait_after(c.sent).saturating_sub(c.waited);
                    climbing.entry(c.alert_id).or_insert(Due {
                        at: mono + left,
                        sent: c.sent,
                    });
                }
            }
            Err(e) => {
                error!(error = %e, "cannot read the escalation ladders; retrying at the next signal")
            }
        }
    }

    async fn climb_due(&self, climbing: &mut HashMap<String, Due>) {
        let mono = self.clock.mono();
        let due: Vec<String> = climbing
            .iter()
            .filter(|(_, d)| d.at <= mono)
            .map(|(id, _)| id.clone())
            .collect();
        for id in due {
            let (ob, l, a, now) = (
                self.outbox.clone(),
                self.ladder.clone(),
                id.clone(),
                self.clock.now(),
            );
            match offload(move || ob.climb(&l, &a, now)).await {
                Ok(Some((n, message, targets))) => {
                    info!(alert_id = %id, message_id = %message, step = n, targets = ?targets, "escalation: no acknowledgement yet; the next step is sent");
                    self.wake.notify_one();
                    climbing.insert(
                        id,
                        Due {
                            at: mono + self.ladder.wait_after(n),
                            sent: n,
                        },
                    );
                }
                Ok(None) => {
                    climbing.remove(&id);
                }
                Err(e) => {
                    // The disk failed: try again in a second rather than
                    // skip the step.
                    error!(alert_id = %id, error = %e, "cannot send the next escalation step; retrying");
                    if let Some(d) = climbing.get_mut(&id) {
                        d.at = mono + Duration::from_secs(1);
                    }
                }
            }
        }
    }

    async fn signal(&self, s: Signal, climbing: &mut HashMap<String, Due>) {
        match s {
            Signal::Alerted => self.load(climbing).await,
            Signal::Ack {
                alert_id,
                by,
                via,
                callback_id,
                reply,
            } => {
                let r = self.ack(alert_id, by, via, callback_id, climbing).await;
                if let Some(reply) = reply {
                    let _ = reply.send(r);
                }
            }
            Signal::Resolved { episode, why } => {
                if why == Why::AckedElsewhere {
                    let by = "A caregiver".to_owned();
                    let _ = self.ack(None, by, "local".into(), None, climbing).await;
                    return;
                }
                let text = match why {
                    Why::Answered => "Update: they answered nuni after the alert.",
                    _ => {
                        "Update: the episode is over without an acknowledgement; nuni has stopped calling."
                    }
                };
                let (ob, l, now) = (self.outbox.clone(), self.ladder.clone(), self.clock.now());
                let why_s = if why == Why::Answered {
                    "answered"
                } else {
                    "ended"
                };
                match offload(move || ob.resolve(&l, episode, why_s, text, now)).await {
                    Ok(Some((id, reached))) => {
                        info!(alert_id = %id, reached = ?reached, why = why_s, "escalation stopped: the contacts reached are told");
                        climbing.remove(&id);
                        self.cancel_receipts(&id).await;
                        self.wake.notify_one();
                    }
                    Ok(None) => {}
                    Err(e) => error!(error = %e, "cannot store the end of an escalation"),
                }
            }
        }
    }

    async fn ack(
        &self,
        alert_id: Option<String>,
        by: String,
        via: String,
        callback_id: Option<String>,
        climbing: &mut HashMap<String, Due>,
    ) -> Result<AckOutcome, String> {
        let at = self.clock.now();
        let text = format!("{by} is on the way.");
        let acked = Acked {
            by: by.clone(),
            via: via.clone(),
            at,
        };
        let (ob, l, t) = (self.outbox.clone(), self.ladder.clone(), text.clone());
        let a = alert_id.clone();
        let outcome =
            offload(move || ob.acknowledge(&l, a.as_deref(), &acked, callback_id.as_deref(), &t))
                .await
                .map_err(|e| e.to_string())?;
        match &outcome {
            AckOutcome::Taken { reached } => {
                info!(by = %by, via = %via, reached = ?reached, "alert acknowledged: the ladder stops and everyone reached is told");
                // The one climbing (or the one named): no more steps.
                match &alert_id {
                    Some(id) => {
                        climbing.remove(id);
                        self.cancel_receipts(id).await;
                    }
                    None => {
                        for id in climbing.keys() {
                            self.cancel_receipts(id).await;
                        }
                        climbing.clear();
                    }
                }
                self.wake.notify_one();
                self.help.send_replace(Some(Help {
                    by,
                    at,
                    text: text.clone(),
                }));
                if let Some(cmd) = &self.speech {
                    crate::speech::say(cmd, &text, None);
                }
                let sent = tokio::time::timeout(
                    Duration::from_millis(800),
                    self.handle.send(crate::controller::Event::CaregiverAck),
                )
                .await;
                if !matches!(sent, Ok(Ok(()))) {
                    warn!("the controller did not take the acknowledgement");
                }
            }
            AckOutcome::Already(a) => info!(by = %a.by, "acknowledged already"),
            AckOutcome::NotClimbing | AckOutcome::Replayed => {}
        }
        Ok(outcome)
    }

    /// Asks Pushover whether anyone acknowledged an emergency message.
    async fn poll_receipts(&self, climbing: &mut HashMap<String, Due>) {
        let ob = self.outbox.clone();
        let receipts = match offload(move || ob.receipts()).await {
            Ok(r) => r,
            Err(e) => {
                warn!(error = %e, "cannot read the Pushover receipts");
                return;
            }
        };
        for (alert, target, receipt) in receipts {
            let Some((t, person)) = self.pushover.iter().find(|(t, _)| t.name == target) else {
                continue;
            };
            let Ok(mut url) = t.url.join(&format!("receipts/{receipt}.json")) else {
                continue;
            };
            let token = t
                .token
                .as_ref()
                .map(|s| s.expose().to_owned())
                .unwrap_or_default();
            url.query_pairs_mut().append_pair("token", &token);
            let asked = self.client.get(url).send().await;
            let v: serde_json::Value = match asked {
                Ok(r) if r.status().is_success() => {
                    serde_json::from_str(&r.text().await.unwrap_or_default()).unwrap_or_default()
                }
                Ok(r) => {
                    warn!(target = %target, status = r.status().as_u16(), "Pushover refused a receipt query");
                    continue;
                }
                Err(e) => {
                    warn!(target = %target, error = %e.without_url(), "cannot ask Pushover about a receipt");
                    continue;
                }
            };
            if v["acknowledged"].as_i64() == Some(1) {
                let by = person.clone();
                let via = format!("{target} (pushover)");
                let id = Some(format!("pushover:{receipt}"));
                let _ = self.ack(Some(alert), by, via, id, climbing).await;
            }
        }
    }

    /// Stops the phones ringing: every Pushover receipt of the alert's
    /// episode is cancelled.
    async fn cancel_receipts(&self, alert_id: &str) {
        if self.pushover.is_empty() {
            return;
        }
        let (ob, id) = (self.outbox.clone(), alert_id.to_owned());
        let Ok(receipts) = offload(move || ob.receipts_of(&id)).await else {
            return;
        };
        for (target, receipt) in receipts {
            let Some((t, _)) = self.pushover.iter().find(|(t, _)| t.name == target) else {
                continue;
            };
            let Ok(url) = t.url.join(&format!("receipts/{receipt}/cancel.json")) else {
                continue;
            };
            let token = t
                .token
                .as_ref()
                .map(|s| s.expose().to_owned())
                .unwrap_or_default();
            let body = serde_json::json!({ "token": token }).to_string();
            let sent = self
                .client
                .post(url)
                .header("content-type", "application/json")
                .body(body)
                .send()
                .await;
            if let Err(e) = sent {
                warn!(target = %target, error = %e, "cannot cancel a Pushover emergency message; it stops at its expiry");
            }
        }
    }

    async fn store_waits(&self, climbing: &HashMap<String, Due>) {
        let mono = self.clock.mono();
        let waits: Vec<(String, Duration)> = climbing
            .iter()
            .map(|(id, d)| {
                let left = d.at.saturating_sub(mono);
                (
                    id.clone(),
                    self.ladder.wait_after(d.sent).saturating_sub(left),
                )
            })
            .collect();
        let (ob, now) = (self.outbox.clone(), self.clock.now());
        if let Err(e) = offload(move || ob.store_waits(waits, now)).await {
            warn!(error = %e, "cannot store the escalation waits; the next start counts from the last step");
        }
    }
}
