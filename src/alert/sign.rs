//! Standard Webhooks signing (https://www.standardwebhooks.com): the
//! signature is `v1,` + base64(HMAC-SHA256(key, "{id}.{timestamp}.{body}")),
//! the key is the base64 part of a `whsec_...` secret.

use base64::Engine as _;
use base64::engine::general_purpose::STANDARD as B64;
use hmac::{Hmac, KeyInit, Mac};
use sha2::Sha256;

#[derive(Clone)]
pub struct WebhookKey(Vec<u8>);

impl std::fmt::Debug for WebhookKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("WebhookKey(***)")
    }
}

pub use crate::config::secret::KeyError;

impl WebhookKey {
    /// Accepts `whsec_<base64>` (the specification's form) or bare base64,
    /// as the reference libraries do.
    pub fn parse(secret: &str) -> Result<WebhookKey, KeyError> {
        crate::config::secret::webhook_key_bytes(secret).map(WebhookKey)
    }

    fn mac(&self, id: &str, timestamp: i64, body: &[u8]) -> Hmac<Sha256> {
        let mut mac = <Hmac<Sha256> as KeyInit>::new_from_slice(&self.0)
            .expect("HMAC takes keys of any length");
        mac.update(id.as_bytes());
        mac.update(b".");
        mac.update(timestamp.to_string().as_bytes());
        mac.update(b".");
        mac.update(body);
        mac
    }

    /// The `webhook-signature` header value.
    pub fn sign(&self, id: &str, timestamp: i64, body: &[u8]) -> String {
        format!(
            "v1,{}",
            B64.encode(self.mac(id, timestamp, body).finalize().into_bytes())
        )
    }

    /// Checks a `webhook-signature` header (space-separated `v1,...`
    /// entries) in constant time per entry.
    pub fn verify(&self, id: &str, timestamp: i64, body: &[u8], header: &str) -> bool {
        header
            .split(' ')
            .filter_map(|s| s.strip_prefix("v1,"))
            .any(|sig| {
                B64.decode(sig)
                    .map(|sig| self.mac(id, timestamp, body).verify_slice(&sig).is_ok())
                    .unwrap_or(false)
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_specification_example() {
        // The example from the Standard Webhooks specification / reference
        // test suite.
        let key = WebhookKey::parse("whsec_MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw").unwrap();
        let body = br#"{"test": 2432232314}"#;
        let sig = key.sign("msg_p5jXN8AQM9LWM0D4loKWxJek", 1614265330, body);
        assert_eq!(sig, "v1,g0hM9SsE+OTPJTGt/tmIKtSyZlE3uFJELVlNIOLJ1OE=");
        assert!(key.verify(
            "msg_p5jXN8AQM9LWM0D4loKWxJek",
            1614265330,
            body,
            &format!("v1,bogus {sig}")
        ));
        assert!(!key.verify("msg_p5jXN8AQM9LWM0D4loKWxJek", 1614265331, body, &sig));
        assert!(!key.verify("msg_other", 1614265330, body, &sig));
    }

    #[test]
    fn bad_secrets_are_refused_with_a_reason() {
        assert_eq!(
            WebhookKey::parse("whsec_not base64!").unwrap_err(),
            KeyError::NotBase64
        );
        assert_eq!(
            WebhookKey::parse("whsec_c2hvcnQ=").unwrap_err(),
            KeyError::TooShort(5)
        );
        assert!(
            !format!(
                "{:?}",
                WebhookKey::parse("whsec_MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw").unwrap()
            )
            .contains("MfKQ")
        );
    }
}
