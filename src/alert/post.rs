//! One alert, one HTTP request: the request each kind of target takes
//! (Standard Webhooks, signed; ntfy), and what its answer means for the
//! delivery (delivered, retry later, refused for good).

use super::outbox::Due;
use super::target::Target;
use crate::config::WebhookKind;
use chrono::{DateTime, Utc};
use std::time::Duration;

/// What one attempt came to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Verdict {
    /// Delivered, with the receipt of a Pushover emergency message.
    Delivered(u16, Option<String>),
    Retry {
        status: Option<u16>,
        error: String,
        retry_after: Option<Duration>,
    },
    Refused {
        status: Option<u16>,
        error: String,
    },
}

/// One HTTP attempt, classified.
pub async fn send(
    client: &reqwest::Client,
    target: &Target,
    due: &Due,
    now: DateTime<Utc>,
) -> Verdict {
    let req = match target.kind {
        WebhookKind::Standard => {
            let ts = now.timestamp();
            let mut r = client
                .post(target.url.clone())
                .header("content-type", "application/json")
                .header("webhook-id", &due.alert_id)
                .header("webhook-timestamp", ts.to_string())
                .body(due.body.clone());
            if let Some(key) = &target.key {
                r = r.header(
                    "webhook-signature",
                    key.sign(&due.alert_id, ts, due.body.as_bytes()),
                );
            }
            r
        }
        WebhookKind::Ntfy => {
            // ntfy's JSON publishing: a room, a person or a contact named in
            // any language goes in the JSON as it is (headers would have to
            // be visible ASCII: "Küche" in a Title header fails to build).
            let (title, message, notice) = ntfy_text(&due.body);
            let (root, topic) = ntfy_root(&target.url);
            let mut publish = serde_json::json!({
                "topic": topic,
                "title": title,
                "message": message,
                "priority": if notice { 4 } else { 5 },
                "tags": [if notice { "information_source" } else { "rotating_light" }],
            });
            // Only a call for help has the button; a notice needs none.
            if let (Some(reply), false) = (&target.reply, notice) {
                publish["actions"] =
                    serde_json::json!([super::ntfy::action(reply, &due.alert_id, &target.name)]);
            }
            let mut r = client
                .post(root)
                .header("content-type", "application/json")
                .header("X-Nuni-Alert-Id", &due.alert_id)
                .body(publish.to_string());
            if let Some(token) = &target.token {
                r = r.bearer_auth(token.expose());
            }
            r
        }
        WebhookKind::Pushover => {
            let (title, message, notice) = ntfy_text(&due.body);
            let p = target.pushover.clone().unwrap_or(super::target::Pushover {
                user: String::new(),
                retry_s: 300,
                expire_s: 10_800,
            });
            let mut form = serde_json::json!({
                "token": target.token.as_ref().map(|t| t.expose()).unwrap_or_default(),
                "user": p.user,
                "title": title,
                "message": message,
                // Emergency for a call for help: the phone repeats it
                // until someone acknowledges; a notice is high priority.
                "priority": if notice { 1 } else { 2 },
                "timestamp": now.timestamp(),
            });
            if !notice {
                form["retry"] = p.retry_s.into();
                form["expire"] = p.expire_s.into();
                form["tags"] = due.alert_id.clone().into();
            }
            client
                .post(target.url.clone())
                .header("content-type", "application/json")
                .body(form.to_string())
        }
    };
    let resp = match req.send().await {
        Ok(resp) => resp,
        Err(e) => {
            return Verdict::Retry {
                status: None,
                error: describe(&e),
                retry_after: None,
            };
        }
    };
    let retry_after = resp
        .headers()
        .get("retry-after")
        .and_then(|v| v.to_str().ok());
    match classify(resp.status().as_u16(), retry_after, now) {
        // Pushover answers an emergency message with its receipt.
        Verdict::Delivered(status, _) if target.kind == WebhookKind::Pushover => {
            let text = resp.text().await.unwrap_or_default();
            let v: serde_json::Value = serde_json::from_str(&text).unwrap_or_default();
            Verdict::Delivered(status, v["receipt"].as_str().map(str::to_owned))
        }
        other => other,
    }
}

/// Sorts an HTTP status into delivered, retry later, or refused for good.
pub fn classify(status: u16, retry_after: Option<&str>, now: DateTime<Utc>) -> Verdict {
    match status {
        200..=299 => Verdict::Delivered(status, None),
        408 | 425 | 429 | 500..=599 => Verdict::Retry {
            status: Some(status),
            error: format!("HTTP {status}"),
            retry_after: retry_after.and_then(|v| parse_retry_after(v, now)),
        },
        300..=399 => Verdict::Refused {
            status: Some(status),
            error: format!("HTTP {status}: the URL redirects; configure the final URL"),
        },
        _ => Verdict::Refused {
            status: Some(status),
            error: format!("HTTP {status}"),
        },
    }
}

/// `Retry-After` is either seconds or an HTTP date.
pub fn parse_retry_after(v: &str, now: DateTime<Utc>) -> Option<Duration> {
    let v = v.trim();
    if let Ok(secs) = v.parse::<u64>() {
        return Some(Duration::from_secs(secs));
    }
    let at = DateTime::parse_from_rfc2822(v).ok()?;
    Some(
        (at.with_timezone(&Utc) - now)
            .to_std()
            .unwrap_or(Duration::ZERO),
    )
}

/// The root cause in plain words ("connection refused", "timed out").
fn describe(e: &reqwest::Error) -> String {
    let kind = if e.is_timeout() {
        "timed out"
    } else if e.is_connect() {
        "cannot connect"
    } else {
        "request failed"
    };
    let mut root: &dyn std::error::Error = e;
    while let Some(next) = root.source() {
        root = next;
    }
    format!("{kind}: {root}")
}

/// The server's root, which ntfy's JSON publishing posts to, and the topic,
/// from a topic's URL (`https://ntfy.sh/anna-alerts`, or a server under a
/// path: `https://example.org/ntfy/anna-alerts`).
fn ntfy_root(topic_url: &reqwest::Url) -> (reqwest::Url, String) {
    let mut root = topic_url.clone();
    let topic = topic_url
        .path_segments()
        .and_then(|mut s| s.rfind(|s| !s.is_empty()))
        .unwrap_or_default()
        .to_owned();
    if let Ok(mut p) = root.path_segments_mut() {
        p.pop_if_empty().pop().push("");
    }
    root.set_query(None);
    (root, topic)
}

/// An ntfy notification's title and text, from the stored JSON body, and
/// whether it is a notice (not a call for help).
fn ntfy_text(body: &str) -> (String, String, bool) {
    let v: serde_json::Value = serde_json::from_str(body).unwrap_or_default();
    let d = &v["data"];
    let s = |k: &str| d[k].as_str().unwrap_or("?").to_owned();
    // A test (`nuni setup`): said in the title as well as the text, and
    // with the button, as a real call would have it.
    if d["test"] == true {
        let title = format!("Nuni ({}): TEST, nobody needs help", s("room"));
        return (title, s("message"), false);
    }
    // The ladder's notices ("Anna is on the way.", a resolution).
    if let Some(m) = d["message"].as_str() {
        return (format!("Nuni ({}): update", s("room")), m.to_owned(), true);
    }
    let cue = format!("{} ({} path)", s("cue").replace('_', " "), s("path"));
    // What the voice path heard, in words: a phone's notification carries
    // no recording (the signed webhook does).
    let heard = match d["voice_answer"]["heard"].as_str() {
        Some("okay_unconfirmed") => " It heard what may have been \"I'm okay\", never confirmed.",
        Some("speech") => " It heard speech it could not make out: listen to the recording.",
        Some("silence") => " It heard nothing in the answer windows.",
        _ => "",
    };
    if d["reason"] == "voice_help" {
        let title = format!("Nuni ({}): they asked for help", s("room"));
        let message = format!(
            "{} asked after seeing {cue} and heard a call for help. Cue at {}, alert at {}. Alert {}.",
            s("device"),
            s("cue_at"),
            s("alert_at"),
            s("alert_id")
        );
        return (title, message, false);
    }
    // A later round: somebody had said they were coming, nobody came.
    if let Some(by) = d["nobody_came"]["promised_by"].as_str() {
        let title = format!("Nuni ({}): nobody has come yet", s("room"));
        let at = d["nobody_came"]["promised_at"].as_str().unwrap_or("?");
        let message = format!(
            "{by} said at {at} they were coming, and nobody has arrived. {} asked twice after seeing {cue} and got no answer. Alert {}.",
            s("device"),
            s("alert_id")
        );
        return (title, message, false);
    }
    let title = format!("Nuni ({}): no answer", s("room"));
    let message = format!(
        "{} asked twice after seeing {cue} and got no answer.{heard} Cue at {}, alert at {}. Alert {}.",
        s("device"),
        s("cue_at"),
        s("alert_at"),
        s("alert_id")
    );
    (title, message, false)
}

#[cfg(test)]
mod tests {
    use super::*;
    use chrono::TimeZone;

    #[test]
    fn statuses_are_sorted_as_the_issue_says() {
        let now = Utc.with_ymd_and_hms(2026, 12, 13, 3, 0, 0).unwrap();
        assert_eq!(classify(204, None, now), Verdict::Delivered(204, None));
        for s in [429, 500, 502, 503, 408] {
            assert!(
                matches!(classify(s, None, now), Verdict::Retry { .. }),
                "{s}"
            );
        }
        for s in [400, 401, 403, 404, 410, 301] {
            assert!(
                matches!(classify(s, None, now), Verdict::Refused { .. }),
                "{s}"
            );
        }
        assert_eq!(
            classify(429, Some("7"), now),
            Verdict::Retry {
                status: Some(429),
                error: "HTTP 429".into(),
                retry_after: Some(Duration::from_secs(7))
            }
        );
        assert_eq!(
            parse_retry_after("Sun, 13 Dec 2026 03:01:00 GMT", now),
            Some(Duration::from_secs(60))
        );
        assert_eq!(parse_retry_after("soon", now), None);
    }

    #[test]
    fn ntfy_text_names_room_cue_and_path() {
        let body = r#"{"data":{"room":"bedroom","device":"nuni","cue":"possible_collapse","path":"pose","cue_at":"a","alert_at":"b","alert_id":"nuni-ep1"}}"#;
        let (title, msg, notice) = ntfy_text(body);
        assert!(!notice);
        assert_eq!(title, "Nuni (bedroom): no answer");
        assert!(msg.contains("possible collapse (pose path)"), "{msg}");
        let help =
            r#"{"data":{"room":"bedroom","reason":"voice_help","voice_answer":{"heard":"help"}}}"#;
        let (title, _, _) = ntfy_text(help);
        assert_eq!(title, "Nuni (bedroom): they asked for help");
        let mumble =
            r#"{"data":{"room":"bedroom","reason":"no_answer","voice_answer":{"heard":"speech"}}}"#;
        assert!(ntfy_text(mumble).1.contains("could not make out"));
        let test = crate::alert::payload::test_body("nuni-test-1", "nuni", "Küche", Utc::now());
        let (title, msg, notice) = ntfy_text(&test);
        assert!(!notice, "a test has the button a real call has");
        assert_eq!(title, "Nuni (Küche): TEST, nobody needs help");
        assert!(
            msg.starts_with("This is a TEST") && msg.contains("nobody needs help"),
            "{msg}"
        );
        let again = r#"{"data":{"room":"Küche","nobody_came":{"promised_by":"Zoë","promised_at":"2026-12-23T03:00:00Z"}}}"#;
        let (title, msg, notice) = ntfy_text(again);
        assert!(!notice);
        assert_eq!(title, "Nuni (Küche): nobody has come yet");
        assert!(
            msg.starts_with("Zoë said at 2026-12-23T03:00:00Z they were coming"),
            "{msg}"
        );
    }

    #[test]
    fn json_publishing_posts_to_the_servers_root_naming_the_topic() {
        let at = |u: &str| {
            let (root, topic) = ntfy_root(&u.parse().unwrap());
            (root.to_string(), topic)
        };
        assert_eq!(
            at("https://ntfy.sh/anna-alerts"),
            ("https://ntfy.sh/".into(), "anna-alerts".into())
        );
        assert_eq!(
            at("https://example.org/ntfy/anna-alerts?x=1"),
            ("https://example.org/ntfy/".into(), "anna-alerts".into())
        );
        assert_eq!(
            at("http://127.0.0.1:8080/t/"),
            ("http://127.0.0.1:8080/".into(), "t".into())
        );
    }
}
