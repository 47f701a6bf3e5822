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
    Resolved { episode: u64, why: Why },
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
}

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
        loop {
            let next = climbing.values().map(|d: &Due| d.at).min();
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
            Err(e) => error!(error = %e, "cannot read the escalation ladders; retrying at the next signal"),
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
            let (ob, l, a, now) = (self.outbox.clone(), self.ladder.clone(), id.clone(), self.clock.now());
            match offload(move || ob.climb(&l, &a, now)).await {
                Ok(Some((n, message, targets))) => {
                    info!(alert_id = %id, message_id = %message, step = n, targets = ?targets, "escalation: no acknowledgement yet; the next step is sent");
                    self.wake.notify_one();
                    climbing.insert(id, Due { at: mono + self.ladder.wait_after(n), sent: n });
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
                    _ => "Update: the episode is over without an acknowledgement; nuni has stopped calling.",
                };
                let (ob, l, now) = (self.outbox.clone(), self.ladder.clone(), self.clock.now());
                let why_s = if why == Why::Answered { "answered" } else { "ended" };
                match offload(move || ob.resolve(&l, episode, why_s, text, now)).await {
                    Ok(Some((id, reached))) => {
                        info!(alert_id = %id, reached = ?reached, why = why_s, "escalation stopped: the contacts reached are told");
                        climbing.remove(&id);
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
        let acked = Acked { by: by.clone(), via: via.clone(), at };
        let (ob, l, t) = (self.outbox.clone(), self.ladder.clone(), text.clone());
        let a = alert_id.clone();
        let outcome = offload(move || {
            ob.acknowledge(&l, a.as_deref(), &acked, callback_id.as_deref(), &t)
        })
        .await
        .map_err(|e| e.to_string())?;
        match &outcome {
            AckOutcome::Taken { reached } => {
                info!(by = %by, via = %via, reached = ?reached, "alert acknowledged: the ladder stops and everyone reached is told");
                // The one climbing (or the one named): no more steps.
                match alert_id {
                    Some(id) => {
                        climbing.remove(&id);
                    }
                    None => climbing.clear(),
                }
                self.wake.notify_one();
                self.help.send_replace(Some(Help { by, at, text: text.clone() }));
                if let Some(cmd) = &self.speech {
                    crate::speech::say(cmd, &text);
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

    async fn store_waits(&self, climbing: &HashMap<String, Due>) {
        let mono = self.clock.mono();
        let waits: Vec<(String, Duration)> = climbing
            .iter()
            .map(|(id, d)| {
                let left = d.at.saturating_sub(mono);
                (id.clone(), self.ladder.wait_after(d.sent).saturating_sub(left))
            })
            .collect();
        let (ob, now) = (self.outbox.clone(), self.clock.now());
        if let Err(e) = offload(move || ob.store_waits(waits, now)).await {
            warn!(error = %e, "cannot store the escalation waits; the next start counts from the last step");
        }
    }
}
