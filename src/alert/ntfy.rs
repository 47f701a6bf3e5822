//! Acknowledgements through ntfy, outbound only: each step of an alert to
//! an ntfy contact carries an "I'm on my way" button (an ntfy `http`
//! action) that publishes to the contact's reply topic, and nuni follows
//! that topic's JSON stream. Nothing has to reach the device.
//!
//! The button's body names the message and the contact and carries a
//! token (HMAC-SHA256 under a key only this device holds, kept in its
//! database): anyone can publish to a topic, so an acknowledgement without
//! a valid token is refused. A tap seen again (the stream is read back an
//! hour at every reconnect) is known by its ntfy message id and taken
//! once.

use super::ack::{Signal, Which};
use super::ladder::alert_of;
use crate::backoff::STABLE;
use crate::config::secret::Secret;
use base64::Engine as _;
use base64::engine::general_purpose::URL_SAFE_NO_PAD as B64;
use hmac::{Hmac, KeyInit, Mac};
use sha2::Sha256;
use std::collections::HashMap;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::mpsc;
use tokio_util::sync::CancellationToken;
use tracing::{info, warn};

/// This device's key for acknowledgement tokens.
#[derive(Clone)]
pub struct AckKey(Vec<u8>);

impl std::fmt::Debug for AckKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("AckKey(***)")
    }
}

impl AckKey {
    pub fn new(bytes: Vec<u8>) -> AckKey {
        AckKey(bytes)
    }

    fn mac(&self, message_id: &str, target: &str) -> Hmac<Sha256> {
        let mut m = <Hmac<Sha256> as KeyInit>::new_from_slice(&self.0)
            .unwrap_or_else(|_| unreachable!("HMAC takes a key of any length"));
        m.update(format!("nuni-ack\n{message_id}\n{target}").as_bytes());
        m
    }

    pub fn token(&self, message_id: &str, target: &str) -> String {
        B64.encode(self.mac(message_id, target).finalize().into_bytes())
    }

    pub fn verify(&self, message_id: &str, target: &str, token: &str) -> bool {
        B64.decode(token)
            .is_ok_and(|t| self.mac(message_id, target).verify_slice(&t).is_ok())
    }
}

/// Where an ntfy contact's button publishes.
#[derive(Debug, Clone)]
pub struct Reply {
    pub url: reqwest::Url,
    pub key: Arc<AckKey>,
}

/// What is percent-encoded in a button's target name: everything but
/// letters, digits and `-._~`, so a name with spaces, commas or letters of
/// any language is one word of the button's body.
const NAME: &percent_encoding::AsciiSet = &percent_encoding::NON_ALPHANUMERIC
    .remove(b'-')
    .remove(b'.')
    .remove(b'_')
    .remove(b'~');

/// The button of a message to `target`, as ntfy's JSON publishing takes
/// it: an `http` action publishing `ack MESSAGE_ID TARGET TOKEN` (the
/// target percent-encoded) to the reply topic.
pub fn action(reply: &Reply, message_id: &str, target: &str) -> serde_json::Value {
    let token = reply.key.token(message_id, target);
    let name = percent_encoding::utf8_percent_encode(target, NAME);
    serde_json::json!({
        "action": "http",
        "label": "I'm on my way",
        "url": reply.url.as_str(),
        "method": "POST",
        "body": format!("ack {message_id} {name} {token}"),
        "clear": true,
    })
}

/// `ack MESSAGE_ID TARGET TOKEN`, as the button publishes it: the message
/// id, the target (decoded) and the token.
pub fn parse(message: &str) -> Option<(&str, String, &str)> {
    let mut w = message.split_whitespace();
    match (w.next(), w.next(), w.next(), w.next(), w.next()) {
        (Some("ack"), Some(id), Some(target), Some(token), None) => {
            let target = percent_encoding::percent_decode_str(target)
                .decode_utf8()
                .ok()?;
            Some((id, target.into_owned(), token))
        }
        _ => None,
    }
}

/// No byte for this long (ntfy sends a keepalive every 45 s): the
/// connection is dead, whatever TCP says.
const SILENCE: Duration = Duration::from_secs(120);

/// The longest line of the JSON stream taken (an ntfy message is at most
/// 4 kB of text, its JSON a little more).
const MAX_LINE: usize = 64 * 1024;

/// Follows one reply topic.
#[derive(Debug)]
pub struct Subscriber {
    /// The reply topic's URL.
    pub url: reqwest::Url,
    /// An access token, for a topic that needs one to read.
    pub token: Option<Secret>,
    pub key: Arc<AckKey>,
    /// Each contact who replies here, by target name: the name said.
    pub persons: HashMap<String, String>,
    pub signals: mpsc::Sender<Signal>,
    pub clock: crate::clock::SharedClock,
}

impl Subscriber {
    pub async fn run(self, stop: CancellationToken) {
        let client = match reqwest::Client::builder()
            .connect_timeout(Duration::from_secs(10))
            .build()
        {
            Ok(c) => c,
            Err(e) => {
                warn!(error = %e, "cannot make the ntfy subscriber's HTTP client");
                return;
            }
        };
        let backoff = crate::backoff::Backoff {
            initial: Duration::from_millis(500),
            max: Duration::from_secs(60),
        };
        let mut failures = 0u32;
        loop {
            let why = tokio::select! {
                () = stop.cancelled() => return,
                w = self.follow(&client, &mut failures) => w,
            };
            failures = failures.saturating_add(1);
            if failures == 1 {
                warn!(topic = %self.url, problem = %why, "ntfy reply topic unreachable; retrying with backoff");
            }
            let at = self.clock.mono() + backoff.delay(failures, fastrand::f64());
            tokio::select! {
                () = stop.cancelled() => return,
                () = self.clock.sleep_until(at) => {}
            }
        }
    }

    /// One connection to the stream, until it ends: why it ended.
    async fn follow(&self, client: &reqwest::Client, failures: &mut u32) -> String {
        let mut url = self.url.clone();
        url.path_segments_mut()
            .map(|mut p| {
                p.push("json");
            })
            .ok();
        // Taps while nuni was away (or reconnecting) are read again.
        url.query_pairs_mut().append_pair("since", "1h");
        let mut req = client.get(url);
        if let Some(t) = &self.token {
            req = req.bearer_auth(t.expose());
        }
        let mut resp = match req.send().await {
            Ok(r) if r.status().is_success() => r,
            Ok(r) => return format!("HTTP {}", r.status().as_u16()),
            Err(e) => return e.to_string(),
        };
        if *failures > 0 {
            info!(topic = %self.url, "following the ntfy reply topic again");
        }
        // The backoff starts over only once the stream has held: a server
        // that accepts and closes at once would otherwise be asked for an
        // hour of history twice a second.
        let connected = self.clock.mono();
        let mut buf = Vec::new();
        loop {
            let chunk = match tokio::time::timeout(SILENCE, resp.chunk()).await {
                Ok(Ok(Some(c))) => c,
                Ok(Ok(None)) => return "the stream ended".into(),
                Ok(Err(e)) => return e.to_string(),
                Err(_) => return "no keepalive for two minutes".into(),
            };
            if self.clock.mono().saturating_sub(connected) >= STABLE {
                *failures = 0;
            }
            buf.extend_from_slice(&chunk);
            while let Some(i) = buf.iter().position(|b| *b == b'\n') {
                let line: Vec<u8> = buf.drain(..=i).collect();
                self.line(&line).await;
            }
            // An ntfy message is at most 4 kB of text: a line that never
            // ends is no ntfy server's.
            if buf.len() > MAX_LINE {
                return format!("a line of over {MAX_LINE} bytes with no end");
            }
        }
    }

    async fn line(&self, line: &[u8]) {
        let Ok(v) = serde_json::from_slice::<serde_json::Value>(line) else {
            return;
        };
        if v["event"] != "message" {
            return;
        }
        let (Some(ntfy_id), Some(text)) = (v["id"].as_str(), v["message"].as_str()) else {
            return;
        };
        let Some((message_id, target, token)) = parse(text) else {
            return;
        };
        let person = self.persons.get(&target);
        let Some(person) = person.filter(|_| self.key.verify(message_id, &target, token)) else {
            warn!(topic = %self.url, target = %target, "an acknowledgement on the ntfy reply topic is refused: its token is not this device's");
            return;
        };
        let signal = Signal::Ack {
            which: Which::Alert(alert_of(message_id).to_owned()),
            by: person.clone(),
            via: format!("{target} (ntfy)"),
            callback_id: Some(format!("ntfy:{ntfy_id}")),
            reply: None,
        };
        if self.signals.send(signal).await.is_err() {
            warn!("the escalation ladder has stopped; acknowledgement lost");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_button_carries_a_token_only_this_key_makes_for_this_message_and_contact() {
        let key = Arc::new(AckKey::new(vec![7; 32]));
        let reply = Reply {
            url: "https://ntfy.example/nuni-acks".parse().unwrap(),
            key: key.clone(),
        };
        let a = action(&reply, "nuni-ep5-s2", "anna");
        assert_eq!(a["action"], "http");
        assert_eq!(a["label"], "I'm on my way");
        assert_eq!(a["url"], "https://ntfy.example/nuni-acks");
        let body = a["body"].as_str().unwrap();
        assert!(body.starts_with("ack nuni-ep5-s2 anna "), "{body}");
        let (id, target, token) = parse(body).unwrap();
        assert!(key.verify(id, &target, token));
        assert!(!key.verify("nuni-ep6", &target, token), "another alert");
        assert!(!key.verify(id, "ben", token), "another contact");
        assert!(
            !AckKey::new(vec![8; 32]).verify(id, &target, token),
            "another device"
        );
        assert_eq!(parse("ack a b"), None);
        assert!(!token.contains(',') && !token.contains(' '), "one word");
        // A name with a space, a comma and letters of any language is one
        // word of the body, and comes back as it was.
        for name in ["Zoë Müller", "anna, ben", "Küche-1", "王芳"] {
            let a = action(&reply, "nuni-ep5", name);
            let (_, target, token) = parse(a["body"].as_str().unwrap()).unwrap();
            assert_eq!(target, name);
            assert!(key.verify("nuni-ep5", &target, token), "{name}");
        }
    }
}
