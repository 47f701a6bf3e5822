//! The camera step: the camera the person picked, logged into and its
//! substream opened, with every problem said in words and tied to the
//! field that can fix it.

use super::edit::{CameraAnswer, Control};
use crate::camera::onvif::{Onvif, OnvifConfig, OnvifError};
use crate::camera::tapo::{Tapo, TapoConfig, TapoError};
use crate::source::{Cause, SourceError};
use std::time::Duration;

/// What the person typed.
#[derive(Debug, Clone, serde::Deserialize)]
pub struct CameraForm {
    pub host: String,
    /// The camera account (made in the Tapo app).
    pub user: String,
    pub password: String,
    /// The Tapo app's own password (the TP-Link account): pan, tilt and
    /// the privacy mode through the Tapo local API. Empty: ONVIF, with the
    /// camera account (pan and tilt, no privacy mode).
    #[serde(default)]
    pub tapo_password: String,
    /// The camera's ports, when not its own (0: RTSP 554, Tapo 443, ONVIF
    /// 2020), and the substream's path.
    #[serde(default)]
    pub rtsp_port: u16,
    #[serde(default)]
    pub control_port: u16,
    #[serde(default)]
    pub stream: String,
}

/// What was found, for the page.
#[derive(Debug, Clone, serde::Serialize)]
pub struct CameraSeen {
    pub model: String,
    pub control: &'static str,
    pub codec: String,
    pub width: u32,
    pub height: u32,
    pub fps: Option<f64>,
    /// The microphone's track, if the stream has one.
    pub audio: Option<String>,
    /// Said, not refused: what works less well.
    pub warnings: Vec<String>,
}

/// A problem, in words, and the field to change.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, thiserror::Error)]
#[error("{field}: {words}")]
pub struct Refusal {
    pub field: String,
    pub words: String,
}

fn refuse(field: &'static str, words: impl Into<String>) -> Refusal {
    Refusal {
        field: field.into(),
        words: words.into(),
    }
}

/// Seconds one camera request may take during setup.
const TIMEOUT: Duration = Duration::from_secs(8);

/// Logs in and opens the substream; the answer to write, the secrets
/// (RTSP, control) and what was seen.
pub async fn check(f: &CameraForm) -> Result<(CameraAnswer, [String; 2], CameraSeen), Refusal> {
    let host = f.host.trim().to_owned();
    if host.is_empty() || host.contains(['/', ' ', '@']) {
        return Err(refuse(
            "host",
            "pick a camera, or type its address (e.g. 192.168.1.20)",
        ));
    }
    if f.user.trim().is_empty() {
        return Err(refuse(
            "user",
            "the camera account's user name: Tapo app → the camera → Advanced Settings → Camera Account",
        ));
    }
    if f.password.is_empty() {
        return Err(refuse("password", "the camera account's password"));
    }
    let answer = CameraAnswer {
        host: host.clone(),
        user: f.user.trim().to_owned(),
        control: if f.tapo_password.is_empty() {
            Control::Onvif
        } else {
            Control::Tapo
        },
        rtsp_port: if f.rtsp_port == 0 { 554 } else { f.rtsp_port },
        control_port: f.control_port,
        stream: match f.stream.trim().trim_start_matches('/') {
            "" => "stream2".to_owned(),
            s => s.to_owned(),
        },
    };
    let (model, control_secret) = match answer.control {
        Control::Tapo => (tapo_model(&host, f).await?, f.tapo_password.clone()),
        Control::Onvif => (onvif_model(&host, f).await?, f.password.clone()),
    };
    let mut seen = stream(&answer, &f.password).await?;
    seen.model = model;
    if answer.control == Control::Onvif {
        seen.warnings.push(
            "no Tapo app password: nuni turns the camera over ONVIF, which has no privacy mode (the lens mask)".into(),
        );
    }
    Ok((answer, [f.password.clone(), control_secret], seen))
}

async fn tapo_model(host: &str, f: &CameraForm) -> Result<String, Refusal> {
    let tapo = Tapo::new(TapoConfig {
        host: host.to_owned(),
        port: if f.control_port == 0 {
            443
        } else {
            f.control_port
        },
        username: "admin".into(),
        password: f.tapo_password.clone(),
        login: None,
        timeout: TIMEOUT,
    })
    .map_err(|e| refuse("host", e.to_string()))?;
    match tapo.device_info().await {
        Ok(info) => Ok(info.model),
        Err(e @ (TapoError::BadPassword | TapoError::BadUsername(_))) => {
            Err(refuse("tapo_password", tapo_words(&e)))
        }
        Err(e @ TapoError::ThirdPartyOff) => Err(refuse("tapo_password", tapo_words(&e))),
        Err(TapoError::Transport(e)) => Err(refuse(
            "host",
            format!("no Tapo camera answers at {host}: {e}"),
        )),
        Err(e) => Err(refuse("tapo_password", e.to_string())),
    }
}

/// The Tapo client's words are for a configuration file; the page names
/// its own fields.
fn tapo_words(e: &TapoError) -> String {
    match e {
        TapoError::BadPassword | TapoError::BadUsername(_) => {
            "the camera refused the Tapo app password: it is the password you log into the Tapo app with (your TP-Link account), not the camera account's".into()
        }
        TapoError::ThirdPartyOff => {
            "the camera refuses other apps: in the Tapo app turn on Me → Tapo Lab → Third-Party Compatibility, then try again".into()
        }
        other => other.to_string(),
    }
}

async fn onvif_model(host: &str, f: &CameraForm) -> Result<String, Refusal> {
    let onvif = Onvif::new(OnvifConfig {
        host: host.to_owned(),
        port: if f.control_port == 0 {
            2020
        } else {
            f.control_port
        },
        username: f.user.trim().to_owned(),
        password: f.password.clone(),
        profile: None,
        timeout: TIMEOUT,
    })
    .map_err(|e| refuse("host", e.to_string()))?;
    match onvif.information().await {
        Ok(i) => Ok(i.model),
        Err(OnvifError::NotAuthorized) => Err(refuse(
            "password",
            "the camera refused the camera account's user name or password",
        )),
        Err(OnvifError::Transport { detail, .. }) => Err(refuse(
            "host",
            format!("no camera answers ONVIF at {host} ({detail}); is it on, and on this network?"),
        )),
        Err(e) => Err(refuse("host", e.to_string())),
    }
}

/// Opens the substream once (on a blocking thread: FFmpeg's calls block).
async fn stream(a: &CameraAnswer, password: &str) -> Result<CameraSeen, Refusal> {
    let url = super::edit::rtsp_url(a);
    let mut settings = crate::source::Settings::for_url(&url);
    settings.password = Some(password.to_owned());
    let probed = tokio::task::spawn_blocking(move || crate::source::probe(&settings))
        .await
        .map_err(|e| refuse("host", format!("the stream check stopped: {e}")))?;
    let p = match probed {
        Ok(p) => p,
        Err(SourceError::Failed { cause, .. }) => return Err(stream_words(&cause, a)),
        Err(e) => return Err(refuse("host", e.to_string())),
    };
    let mut warnings = Vec::new();
    if p.audio.is_none() {
        warnings.push(
            "the stream has no sound: nuni cannot hear answers (turn on the camera's microphone in the Tapo app)".into(),
        );
    }
    Ok(CameraSeen {
        model: String::new(),
        control: match a.control {
            Control::Tapo => "tapo",
            Control::Onvif => "onvif",
        },
        codec: p.codec,
        width: p.width,
        height: p.height,
        fps: p.fps,
        audio: p.audio.map(|t| format!("{} {} Hz", t.codec, t.rate)),
        warnings,
    })
}

fn stream_words(cause: &Cause, a: &CameraAnswer) -> Refusal {
    let at = format!("rtsp://{}:{}/{}", a.host, a.rtsp_port, a.stream);
    match cause {
        Cause::AuthenticationFailed => refuse(
            "password",
            "the camera refused the camera account's user name or password for its video stream",
        ),
        Cause::StreamNotFound => refuse(
            "stream",
            format!("the camera has no stream at {at}: a Tapo's substream is stream2"),
        ),
        Cause::NoVideoStream => refuse("stream", format!("{at} sends no video")),
        Cause::ConnectionRefused | Cause::Timeout => refuse(
            "host",
            format!("the camera does not answer RTSP at {at}: is it on, and on this network?"),
        ),
        other => refuse("host", format!("{at}: {other}")),
    }
}
