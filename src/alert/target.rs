//! Where alerts go and how hard nuni tries: each `[[alerts.webhook]]` as a
//! target (its kind, URL, key or token, ntfy's reply button, Pushover's
//! recipient) and the delivery policy (timeouts, backoff, the age limit).

use super::sign::WebhookKey;
use crate::backoff::Backoff;
use crate::config::secret::Secret;
use crate::config::{self, WebhookKind};
use std::time::Duration;

/// A `Retry-After` longer than this is not believed: an alert must not be
/// parked for a day because a receiver said so.
pub(super) const MAX_RETRY_AFTER: Duration = Duration::from_secs(3600);

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Policy {
    pub timeout: Duration,
    pub initial: Duration,
    pub max: Duration,
    pub max_age: Duration,
}

impl Policy {
    pub fn from_config(a: &config::Alerts) -> Policy {
        Policy {
            timeout: Duration::from_secs_f64(a.timeout_s),
            initial: Duration::from_secs_f64(a.retry_initial_s),
            max: Duration::from_secs_f64(a.retry_max_s),
            max_age: Duration::from_secs_f64(a.max_age_s),
        }
    }

    /// The wait after the `attempts`-th failed attempt (see [`Backoff`]).
    pub fn backoff(&self, attempts: u32, jitter: f64) -> Duration {
        Backoff {
            initial: self.initial,
            max: self.max,
        }
        .delay(attempts, jitter)
    }

    /// The next attempt after a retryable failure: the backoff, or the
    /// receiver's `Retry-After` if that is longer (within reason).
    pub fn next_delay(
        &self,
        attempts: u32,
        jitter: f64,
        retry_after: Option<Duration>,
    ) -> Duration {
        let b = self.backoff(attempts, jitter);
        retry_after.map_or(b, |r| r.min(MAX_RETRY_AFTER).max(b))
    }
}

/// One place alerts go.
#[derive(Debug, Clone)]
pub struct Target {
    pub name: String,
    pub kind: WebhookKind,
    pub url: reqwest::Url,
    pub key: Option<WebhookKey>,
    pub token: Option<Secret>,
    /// ntfy with a reply topic: the "I'm on my way" button's.
    pub reply: Option<super::ntfy::Reply>,
    /// Pushover: who the messages go to and how the phone repeats them.
    pub pushover: Option<Pushover>,
}

/// A Pushover target's recipient and its emergency priority's repeats.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Pushover {
    /// The user or group key.
    pub user: String,
    /// Seconds between the phone's repeats (Pushover takes 30 or more).
    pub retry_s: u32,
    /// How long the phone repeats (Pushover takes at most 3 hours).
    pub expire_s: u32,
}

#[derive(Debug, thiserror::Error)]
pub enum TargetError {
    #[error("alerts.webhook[{index}].url: {reason}")]
    Url { index: usize, reason: String },
    #[error("alerts.webhook[{index}].secret: {reason}")]
    Secret { index: usize, reason: String },
}

impl Target {
    /// Builds targets from the validated config and its resolved secrets.
    pub fn from_config(
        cfg: &config::Alerts,
        secrets: &[Option<Secret>],
    ) -> Result<Vec<Target>, TargetError> {
        cfg.webhook
            .iter()
            .enumerate()
            .map(|(index, w)| {
                let url = reqwest::Url::parse(&w.url).map_err(|e| TargetError::Url {
                    index,
                    reason: e.to_string(),
                })?;
                let secret = secrets.get(index).cloned().flatten();
                let (key, token) = match w.kind {
                    WebhookKind::Standard => {
                        let s = secret.ok_or_else(|| TargetError::Secret {
                            index,
                            reason: "missing".into(),
                        })?;
                        let key =
                            WebhookKey::parse(s.expose()).map_err(|e| TargetError::Secret {
                                index,
                                reason: e.to_string(),
                            })?;
                        (Some(key), None)
                    }
                    WebhookKind::Ntfy | WebhookKind::Pushover => (None, secret),
                };
                // The phone rings again as often as the ladder repeats,
                // for as long as Pushover allows; nuni cancels it once
                // someone acknowledges or the episode ends.
                let pushover = (w.kind == WebhookKind::Pushover).then(|| Pushover {
                    user: w.user.clone(),
                    retry_s: cfg.ladder_repeat_s.clamp(30.0, 10_800.0) as u32,
                    // Rings no longer than nuni calls (at most Pushover's 3 h).
                    expire_s: cfg.give_up_s.clamp(30.0, 10_800.0) as u32,
                });
                Ok(Target {
                    name: w.name.clone(),
                    kind: w.kind,
                    url,
                    key,
                    token,
                    // Set by the daemon with its key (`with_replies`).
                    reply: None,
                    pushover,
                })
            })
            .collect()
    }
}
