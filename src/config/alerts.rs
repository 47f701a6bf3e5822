//! `[alerts]`: delivery of alerts to the caregivers' webhooks.

use super::Validator;
use super::secret::SecretSource;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct Alerts {
    pub timeout_s: f64,
    pub retry_initial_s: f64,
    pub retry_max_s: f64,
    pub max_age_s: f64,
    pub webhook: Vec<Webhook>,
}

impl Default for Alerts {
    fn default() -> Self {
        Alerts {
            timeout_s: 10.0,
            retry_initial_s: 1.0,
            retry_max_s: 300.0,
            max_age_s: 86_400.0,
            webhook: Vec::new(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum WebhookKind {
    /// A JSON POST signed per the Standard Webhooks specification.
    #[default]
    Standard,
    /// An ntfy topic URL: a plain-text push notification, optional token.
    Ntfy,
}

#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Webhook {
    pub name: String,
    #[serde(default)]
    pub kind: WebhookKind,
    pub url: String,
    /// `whsec_...` signing secret (standard), or access token (ntfy).
    pub secret: Option<SecretSource>,
}

impl Alerts {
    /// Every range and rule of this section, as `KEY: PROBLEM`s.
    pub(super) fn check(&self, v: &mut Validator<'_>) {
        let a = self;
        v.seconds("alerts.timeout_s", a.timeout_s, 300.0);
        v.seconds("alerts.retry_initial_s", a.retry_initial_s, 3_600.0);
        v.seconds("alerts.retry_max_s", a.retry_max_s, 86_400.0);
        if a.retry_max_s < a.retry_initial_s {
            v.problem("alerts.retry_max_s", "must be >= alerts.retry_initial_s");
        }
        v.seconds("alerts.max_age_s", a.max_age_s, 30.0 * 86_400.0);
        for (i, w) in self.webhook.iter().enumerate() {
            if w.kind == WebhookKind::Standard && w.secret.is_none() {
                v.problem(
                    &format!("alerts.webhook[{i}].name"),
                    "needs a secret (the whsec_... signing secret the receiver verifies)",
                );
            }
            if w.name.trim().is_empty() {
                v.problem(&format!("alerts.webhook[{i}].name"), "must not be empty");
            }
            if !(w.url.starts_with("http://") || w.url.starts_with("https://")) {
                v.problem(
                    &format!("alerts.webhook[{i}].url"),
                    "must start with http:// or https://",
                );
            }
            if self.webhook[..i].iter().any(|o| o.name == w.name) {
                v.problem(
                    &format!("alerts.webhook[{i}].name"),
                    "is used by another webhook",
                );
            }
        }
    }
}
