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
    base64: String,
}

/// The event type in the body, for receivers that route on it.
const EVENT_TYPE: &str = "nuni.alert.unresolved_distress";

/// Serialises the payload. No image, video or keypoint ever goes in it.
#[cfg(any(test, feature = "internals"))]
pub fn body(alert: &Alert, device: &str, room: &str) -> String {
    body_with_voice(alert, device, room, None)
}

/// The payload, with the voice answer's recording when the voice path
/// has one. No image, video or keypoint ever goes in it.
pub fn body_with_voice(
    alert: &Alert,
    device: &str,
    room: &str,
    clip: Option<&crate::voice::clip::Clip>,
) -> String {
    use base64::Engine as _;
    let audio = clip.map(|c| Audio {
        content_type: "audio/wav",
        rate: crate::voice::RATE,
        seconds: (c.seconds() * 1000.0).round() / 1000.0,
        utterances: c.utterances,
        base64: base64::engine::general_purpose::STANDARD.encode(c.wav()),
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
    serde_json::to_string(&b).expect("the payload is plain data")
}
