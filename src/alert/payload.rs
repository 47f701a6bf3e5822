//! The alert's JSON body, as caregivers' receivers get it: built once,
//! stored, and sent byte for byte on every retry (the signature covers
//! it). No image, video or keypoint ever goes in it.

use crate::controller::{Alert, PromptShown};
use chrono::{DateTime, Utc};
use serde::Serialize;

/// The JSON body caregivers' receivers get. Built once, stored, and sent
/// byte-for-byte identical on every retry (the signature covers it).
#[derive(Debug, Serialize)]
struct Body<'a> {
    #[serde(rename = "type")]
    kind: &'static str,
    timestamp: DateTime<Utc>,
    data: Data<'a>,
}

#[derive(Debug, Serialize)]
struct Data<'a> {
    alert_id: &'a str,
    episode_id: u64,
    label: &'a str,
    cue: &'a str,
    path: String,
    cue_at: DateTime<Utc>,
    alert_at: DateTime<Utc>,
    prompts: &'a [PromptShown],
    device: &'a str,
    room: &'a str,
    /// `no_answer`, or `voice_help` (a spoken call for help).
    reason: crate::controller::AlertReason,
    #[serde(skip_serializing_if = "Option::is_none")]
    voice_answer: Option<VoiceAnswer<'a>>,
}

/// What the voice path heard, and the recording itself: so the caregiver
/// hears what was said (or the room's silence) for themselves.
#[derive(Debug, Serialize)]
struct VoiceAnswer<'a> {
    #[serde(flatten)]
    summary: &'a crate::controller::VoiceSummary,
    #[serde(skip_serializing_if = "Option::is_none")]
    audio: Option<Audio>,
}

#[derive(Debug, Serialize)]
struct Audio {
    /// `audio/wav`: 16-bit mono PCM.
    content_type: &'static str,
    rate: u32,
    seconds: f64,
    /// The utterances in it (0: the windows' sound, nothing was said).
    utterances: usize,
    /// [`KEPT_APART`] as stored; the WAV, base64, as sent.
    base64: &'static str,
}

/// What stands for the recording in a stored body. The recording itself is
/// kept once per episode (`alert_audio`), not in the alert's row nor in
/// each ladder step's, and goes when `voice.keep_days` has passed and
/// nothing still has to carry it ([`crate::voice::store::sweep`]).
pub const KEPT_APART: &str = "kept apart";

/// An alert's body as stored, and its recording (the WAV, base64) when it
/// has one.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Payload {
    pub body: String,
    pub audio: Option<String>,
}

impl Payload {
    /// A body with no recording.
    #[cfg(any(test, feature = "internals"))]
    pub fn plain(body: String) -> Payload {
        Payload { body, audio: None }
    }
}

/// A stored body (the alert's, or a ladder step's made from it) as it goes
/// out: the same bytes on every retry, the recording in place of
/// [`KEPT_APART`]; `null` where the recording is gone (past
/// `voice.keep_days` with nothing left to carry it: not a case a pending
/// alert reaches).
pub fn as_sent(stored: &str, audio: Option<&str>) -> String {
    let kept = format!("\"base64\":\"{KEPT_APART}\"");
    if !stored.contains(&kept) {
        return stored.to_owned();
    }
    // Base64 needs no escaping in JSON.
    let with = match audio {
        Some(b) => format!("\"base64\":\"{b}\""),
        None => "\"base64\":null".to_owned(),
    };
    stored.replacen(&kept, &with, 1)
}

/// A test of the alerts (`nuni setup`'s "Send a test alert"), as every
/// kind of receiver gets it: its own event type, `test: true`, and words
/// that say nobody needs help.
pub fn test_body(alert_id: &str, device: &str, room: &str, at: DateTime<Utc>) -> String {
    serde_json::json!({
        "type": "nuni.alert.test",
        "timestamp": at,
        "data": {
            "alert_id": alert_id,
            "test": true,
            "device": device,
            "room": room,
            "message": format!(
                "This is a TEST of nuni's alerts, sent while {device} in the {room} is being set up: nobody needs help. \
                 Press \"I'm on my way\" so whoever is setting it up sees that it reached you and that you would come."
            ),
        }
    })
    .to_string()
}

/// The event type in the body, for receivers that route on it.
const EVENT_TYPE: &str = "nuni.alert.unresolved_distress";

/// Serialises the payload. No image, video or keypoint ever goes in it.
#[cfg(any(test, feature = "internals"))]
pub fn body(alert: &Alert, device: &str, room: &str) -> String {
    body_with_voice(alert, device, room, None).body
}

/// The payload, with the voice answer's recording (kept apart) when the
/// voice path has one. No image, video or keypoint ever goes in it.
pub fn body_with_voice(
    alert: &Alert,
    device: &str,
    room: &str,
    clip: Option<&crate::voice::clip::Clip>,
) -> Payload {
    use base64::Engine as _;
    // Only an alert that says what was heard carries what was heard.
    let clip = clip.filter(|_| alert.voice.is_some());
    let audio = clip.map(|c| Audio {
        content_type: "audio/wav",
        rate: crate::voice::RATE,
        seconds: (c.seconds() * 1000.0).round() / 1000.0,
        utterances: c.utterances,
        base64: KEPT_APART,
    });
    let voice_answer = alert
        .voice
        .as_ref()
        .map(|summary| VoiceAnswer { summary, audio });
    let b = Body {
        kind: EVENT_TYPE,
        timestamp: alert.alert_at,
        data: Data {
            alert_id: &alert.alert_id,
            episode_id: alert.episode_id.0,
            label: &alert.label,
            cue: alert.cue.as_str(),
            path: alert.path.to_string(),
            cue_at: alert.cue_at,
            alert_at: alert.alert_at,
            prompts: &alert.prompts,
            device,
            room,
            reason: alert.reason,
            voice_answer,
        },
    };
    Payload {
        body: serde_json::to_string(&b).expect("the payload is plain data"),
        audio: clip.map(|c| base64::engine::general_purpose::STANDARD.encode(c.wav())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::{Alert, EpisodeId, VoiceSummary};
    use crate::cue::{CuePath, DistressCue};
    use base64::Engine as _;
    use serde_json::Value;

    fn alert(voice: Option<VoiceSummary>) -> Alert {
        let at = DateTime::parse_from_rfc3339("2026-12-24T03:00:00Z")
            .unwrap()
            .to_utc();
        Alert {
            alert_id: "nuni-ep5".into(),
            episode_id: EpisodeId(5),
            label: Alert::LABEL.into(),
            cue: DistressCue::PossibleCollapse,
            path: CuePath::Pose,
            cue_at: at,
            alert_at: at,
            prompts: Vec::new(),
            reason: Default::default(),
            voice,
        }
    }

    #[test]
    fn the_recording_is_stored_apart_and_put_back_in_every_message_that_carries_it() {
        let clip = crate::voice::clip::Clip {
            samples: vec![100, -100, 200, -200],
            utterances: 1,
        };
        let heard = VoiceSummary {
            heard: "speech".into(),
            utterances: 1,
            words: vec!["the words".into()],
        };
        let p = body_with_voice(&alert(Some(heard)), "nuni", "bedroom", Some(&clip));
        let b64 = base64::engine::general_purpose::STANDARD.encode(clip.wav());
        assert_eq!(p.audio.as_deref(), Some(b64.as_str()));
        assert!(!p.body.contains(&b64), "the stored body holds no recording");
        let stored: Value = serde_json::from_str(&p.body).unwrap();
        assert_eq!(
            stored["data"]["voice_answer"]["audio"]["base64"],
            KEPT_APART
        );

        // As sent: the same body, the recording in its place.
        let sent = as_sent(&p.body, p.audio.as_deref());
        let mut v: Value = serde_json::from_str(&sent).unwrap();
        let audio = &mut v["data"]["voice_answer"]["audio"];
        let wav = base64::engine::general_purpose::STANDARD
            .decode(audio["base64"].as_str().unwrap())
            .unwrap();
        assert_eq!(wav, clip.wav());
        audio["base64"] = KEPT_APART.into();
        assert_eq!(v, stored);

        // Gone (past keep_days, nothing left to carry it): null, not the
        // stand-in.
        let gone: Value = serde_json::from_str(&as_sent(&p.body, None)).unwrap();
        assert!(gone["data"]["voice_answer"]["audio"]["base64"].is_null());
    }

    #[test]
    fn a_body_without_a_recording_goes_as_stored() {
        let clip = crate::voice::clip::Clip {
            samples: vec![1, 2, 3],
            utterances: 0,
        };
        // No voice summary: no recording either, kept or sent.
        let p = body_with_voice(&alert(None), "nuni", "bedroom", Some(&clip));
        assert_eq!(p.audio, None);
        assert!(!p.body.contains(KEPT_APART));
        assert_eq!(as_sent(&p.body, Some("UklGR")), p.body);
    }
}
