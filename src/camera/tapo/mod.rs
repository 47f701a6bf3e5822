//! The Tapo local API client (C220 and the C2xx family): login detection
//! across the three generations (TPAP, encrypt_type 3, legacy MD5), one
//! reused session, serialized requests with a strictly increasing `seq`,
//! re-login at most once per command, and the login circuit breaker.
//!
//! One `tokio::sync::Mutex` owns the session: holding it across the whole
//! exchange is what keeps one request in flight and `seq` monotonic.

mod login;

use std::time::Duration;

use base64::Engine as _;
use base64::engine::general_purpose::STANDARD as B64;
use serde_json::{Value, json};
use tokio::sync::Mutex;
use tokio::time::Instant;
use tracing::{debug, info, warn};

use super::breaker::Breaker;
use super::crypto::{self, SecureKeys, TpapKeys};
use super::transport::{Https, Reply, TransportError};

/// Which login the camera speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LoginKind {
    /// SPAKE2+ then AES-128-CCM frames (newest firmware).
    Tpap,
    /// encrypt_type 3: digests then AES-128-CBC `securePassthrough`.
    Secure,
    /// `hashed: true` MD5 login, plain JSON (old firmware).
    Legacy,
}

impl std::fmt::Display for LoginKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            LoginKind::Tpap => "TPAP (SPAKE2+)",
            LoginKind::Secure => "secure (encrypt_type 3)",
            LoginKind::Legacy => "legacy (MD5)",
        })
    }
}

#[derive(Debug, thiserror::Error)]
pub enum TapoError {
    #[error("{0}")]
    Transport(#[from] TransportError),
    #[error("privacy mode is on, so the camera refuses to move (-64324); turn it off first")]
    PrivacyOn,
    #[error("the camera is at its pan/tilt limit (-64304)")]
    AtLimit,
    #[error(
        "the motor is busy with a patrol or auto-tracking (-64303); turn those off in the Tapo app"
    )]
    MotorBusy,
    #[error("no preset with id {0} (-64302); list them with `nuni camera presets`")]
    NoSuchPreset(String),
    #[error(
        "the camera refuses third-party logins (-40211): in the Tapo app turn on Me → Tapo Lab → Third-Party Compatibility"
    )]
    ThirdPartyOff,
    #[error(
        "the camera refused the password: camera.username must be \"admin\" and camera.password the TP-Link cloud account password (the Tapo app login), not the camera account; if it is right, toggle Third-Party Compatibility off and on in the app"
    )]
    BadPassword,
    #[error("the camera does not know user {0:?}: set camera.username = \"admin\"")]
    BadUsername(String),
    #[error(
        "the camera blocks logins for {0} s after too many attempts; nuni waits, do not restart it"
    )]
    LockedOut(u64),
    #[error("nuni holds back logins for {0} s to stay clear of the camera's lockout")]
    LoginPaused(u64),
    #[error(
        "logged in as a {0:?} account; local control needs the owner account (admin + cloud password)"
    )]
    NotOwner(String),
    #[error("this camera does not support {0} (-40210)")]
    Unsupported(String),
    #[error("{method} failed on the camera: error {code}{}", msg.as_deref().map(|m| format!(" ({m})")).unwrap_or_default())]
    Device {
        method: String,
        code: i64,
        msg: Option<String>,
    },
    #[error("the camera dropped the session again right after a new login ({0})")]
    SessionLost(String),
    #[error("unexpected answer from the camera: {0}")]
    Protocol(String),
    #[error("the system random generator failed: {0}")]
    Random(String),
}

#[derive(Debug, Clone)]
pub struct TapoConfig {
    pub host: String,
    pub port: u16,
    pub username: String,
    pub password: String,
    /// `None` detects.
    pub login: Option<LoginKind>,
    pub timeout: Duration,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DeviceInfo {
    pub model: String,
    pub firmware: String,
    pub hardware: String,
    pub name: String,
    pub mac: String,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MotorCapability {
    pub x_min: f64,
    pub x_max: f64,
    pub y_min: f64,
    pub y_max: f64,
    /// Motor commands are refused while the lens mask is on.
    pub lens_mask_no_moving: bool,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Preset {
    pub id: String,
    pub name: String,
}

struct Session {
    kind: LoginKind,
    stok: String,
    seq: u32,
    secure: Option<SecureKeys>,
    tpap: Option<TpapKeys>,
}

#[derive(Default)]
struct State {
    session: Option<Session>,
    /// What the last successful login used; detection runs only once.
    kind: Option<LoginKind>,
    /// Which TPAP passcode form this camera accepted.
    tpap_passcode: Option<usize>,
    /// TPAP `user_hash_type` from discover (1: SHA-256 username).
    tpap_user_hash: Option<i64>,
    breaker: Breaker,
}

pub struct Tapo {
    cfg: TapoConfig,
    https: Https,
    state: Mutex<State>,
}

/// Without its keys, passwords or handles: debug output may reach a log.
impl std::fmt::Debug for Tapo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Tapo").finish_non_exhaustive()
    }
}

/// Codes that mean "this session is gone: log in again" at the top level.
/// Beyond the protocol notes' core list (HTTP 401/500, -40401, -40421, -1)
/// this includes what pytapo and python-kasa also treat as a dead session
/// (-2203, -40409 nonce expired, 1002) and the AES/handshake failures
/// (-1501, 1111, -1005, 1100, 1003), after which the session is useless.
const STALE_CODES: [i64; 11] = [
    -40401, -40421, -1, -2203, -40409, 1002, -1501, 1111, -1005, 1100, 1003,
];

/// One request's outcome before session handling.
enum Sent {
    Answer(Value),
    Stale(String),
}

fn code(v: &Value) -> i64 {
    v["error_code"].as_i64().unwrap_or(0)
}

fn sec_left(v: &Value) -> Option<u64> {
    [
        &v["result"]["data"]["sec_left"],
        &v["data"]["sec_left"],
        &v["error_info"]["sec_left"],
    ]
    .into_iter()
    .find_map(|s| s.as_u64().filter(|n| *n > 0))
    // A day at most: the camera's own lockouts are about 30 minutes, and
    // an absurd value must not overflow a deadline.
    .map(|n| n.min(86_400))
}

/// The camera's first `seq`, kept well below wrap-around (a session never
/// lasts 2^31 requests).
fn start_seq(res: &Value) -> u32 {
    res["start_seq"].as_u64().unwrap_or(1).clamp(1, 1 << 31) as u32
}

fn parse(body: &[u8]) -> Result<Value, TapoError> {
    serde_json::from_slice(body).map_err(|e| TapoError::Protocol(format!("not JSON ({e})")))
}

fn sub_error(method: &str, code: i64, item: &Value, params: &Value) -> TapoError {
    match code {
        -64324 => TapoError::PrivacyOn,
        -64304 => TapoError::AtLimit,
        -64303 => TapoError::MotorBusy,
        -64302 => TapoError::NoSuchPreset(
            params["preset"]["goto_preset"]["id"]
                .as_str()
                .unwrap_or("?")
                .to_string(),
        ),
        -40210 => TapoError::Unsupported(method.to_string()),
        _ => TapoError::Device {
            method: method.to_string(),
            code,
            msg: item["err_msg"]
                .as_str()
                .or(item["msg"].as_str())
                .map(str::to_string),
        },
    }
}

impl Tapo {
    pub fn new(cfg: TapoConfig) -> Result<Tapo, TapoError> {
        let https = Https::new(&cfg.host, cfg.port, cfg.timeout)?;
        Ok(Tapo {
            cfg,
            https,
            state: Mutex::new(State::default()),
        })
    }

    pub fn addr(&self) -> String {
        self.https.addr()
    }

    /// The login the current (or last) session used.
    pub async fn login_kind(&self) -> Option<LoginKind> {
        self.state.lock().await.kind
    }

    /// Runs `requests` (method, params) as one `multipleRequest`; each
    /// sub-request's result or typed error, in order.
    pub async fn multi(
        &self,
        requests: &[(&str, Value)],
    ) -> Result<Vec<Result<Value, TapoError>>, TapoError> {
        let inner = json!({"method": "multipleRequest", "params": {"requests":
            requests.iter().map(|(m, p)| json!({"method": m, "params": p})).collect::<Vec<_>>()}});
        let answer = self.command(&inner).await?;
        let responses = answer["result"]["responses"]
            .as_array()
            .ok_or_else(|| TapoError::Protocol(format!("no responses in {answer}")))?;
        Ok(requests
            .iter()
            .enumerate()
            .map(|(i, (method, params))| {
                let item = responses
                    .iter()
                    .find(|r| r["method"] == *method)
                    .or_else(|| responses.get(i))
                    .ok_or_else(|| TapoError::Protocol(format!("no answer for {method}")))?;
                match code(item) {
                    0 => Ok(item.get("result").cloned().unwrap_or(Value::Null)),
                    c => Err(sub_error(method, c, item, params)),
                }
            })
            .collect())
    }

    async fn one(&self, method: &str, params: Value) -> Result<Value, TapoError> {
        self.multi(&[(method, params)])
            .await?
            .pop()
            .unwrap_or_else(|| Err(TapoError::Protocol("empty answer".into())))
    }

    pub async fn device_info(&self) -> Result<DeviceInfo, TapoError> {
        let r = self
            .one(
                "getDeviceInfo",
                json!({"device_info": {"name": ["basic_info"]}}),
            )
            .await?;
        let b = &r["device_info"]["basic_info"];
        let s = |k: &str| b[k].as_str().unwrap_or("").to_string();
        if b.is_null() {
            return Err(TapoError::Protocol(
                "getDeviceInfo without basic_info".into(),
            ));
        }
        Ok(DeviceInfo {
            model: s("device_model"),
            firmware: s("sw_version"),
            hardware: s("hw_version"),
            name: s("device_alias"),
            mac: s("mac"),
        })
    }

    /// Only the single-method form carries this (TPAP refuses that form).
    pub async fn motor_capability(&self) -> Result<MotorCapability, TapoError> {
        let r = self
            .command(&json!({"method": "get", "motor": {"name": ["capability"]}}))
            .await?;
        if code(&r) != 0 {
            return Err(sub_error("getMotorCapability", code(&r), &r, &Value::Null));
        }
        let c = &r["motor"]["capability"];
        let f = |k: &str| -> Result<f64, TapoError> {
            c[k].as_str()
                .and_then(|s| s.trim().parse().ok())
                .or_else(|| c[k].as_f64())
                .ok_or_else(|| TapoError::Protocol(format!("motor capability without {k}")))
        };
        Ok(MotorCapability {
            x_min: f("x_coord_min")?,
            x_max: f("x_coord_max")?,
            y_min: f("y_coord_min")?,
            y_max: f("y_coord_max")?,
            lens_mask_no_moving: c["lens_mask_no_moving"].as_str() != Some("0"),
        })
    }

    /// Relative move, roughly degrees: +x pans right, +y tilts up.
    pub async fn move_by(&self, x: i32, y: i32) -> Result<(), TapoError> {
        self.one(
            "motorMove",
            json!({"motor": {"move": {"x_coord": x.to_string(), "y_coord": y.to_string()}}}),
        )
        .await
        .map(drop)
    }

    pub async fn presets(&self) -> Result<Vec<Preset>, TapoError> {
        let r = self
            .one("getPresetConfig", json!({"preset": {"name": ["preset"]}}))
            .await?;
        let p = &r["preset"]["preset"];
        let strings = |k: &str| -> Vec<String> {
            p[k].as_array()
                .map(|a| {
                    a.iter()
                        .map(|v| v.as_str().unwrap_or("").to_string())
                        .collect()
                })
                .unwrap_or_default()
        };
        Ok(strings("id")
            .into_iter()
            .zip(strings("name"))
            .map(|(id, name)| Preset { id, name })
            .collect())
    }

    pub async fn goto_preset(&self, id: &str) -> Result<(), TapoError> {
        self.one(
            "motorMoveToPreset",
            json!({"preset": {"goto_preset": {"id": id}}}),
        )
        .await
        .map(drop)
    }

    /// Saves the current position; the camera picks the id, so this
    /// re-reads the list to return it.
    pub async fn save_preset(&self, name: &str) -> Result<Preset, TapoError> {
        self.one(
            "addMotorPostion",
            json!({"preset": {"set_preset": {"name": name, "save_ptz": "1"}}}),
        )
        .await?;
        self.presets()
            .await?
            .into_iter()
            .rev()
            .find(|p| p.name == name)
            .ok_or_else(|| TapoError::Protocol(format!("preset {name:?} not listed after saving")))
    }

    pub async fn delete_preset(&self, id: &str) -> Result<(), TapoError> {
        self.one(
            "deletePreset",
            json!({"preset": {"remove_preset": {"id": [id]}}}),
        )
        .await
        .map(drop)
    }

    pub async fn lens_mask(&self) -> Result<bool, TapoError> {
        let r = self
            .one(
                "getLensMaskConfig",
                json!({"lens_mask": {"name": ["lens_mask_info"]}}),
            )
            .await?;
        match r["lens_mask"]["lens_mask_info"]["enabled"].as_str() {
            Some("on") => Ok(true),
            Some("off") => Ok(false),
            _ => Err(TapoError::Protocol(format!(
                "lens mask state missing in {r}"
            ))),
        }
    }

    pub async fn set_lens_mask(&self, on: bool) -> Result<(), TapoError> {
        let v = if on { "on" } else { "off" };
        self.one(
            "setLensMaskConfig",
            json!({"lens_mask": {"lens_mask_info": {"enabled": v}}}),
        )
        .await
        .map(drop)
    }

    /// Logs in if needed, sends, and on a stale session logs in again and
    /// resends — once.
    async fn command(&self, inner: &Value) -> Result<Value, TapoError> {
        let mut st = self.state.lock().await;
        let mut relogged = None;
        loop {
            if st.session.is_none() {
                let s = self.login(&mut st).await?;
                st.kind = Some(s.kind);
                st.session = Some(s);
            }
            let session = st.session.as_mut().expect("just ensured");
            match self.send(session, inner).await? {
                Sent::Answer(v) => return Ok(v),
                Sent::Stale(why) => {
                    st.session = None;
                    if let Some(first) = relogged {
                        return Err(TapoError::SessionLost(format!("{first}, then {why}")));
                    }
                    debug!(reason = %why, "camera session expired; logging in again");
                    relogged = Some(why);
                }
            }
        }
    }

    async fn send(&self, s: &mut Session, inner: &Value) -> Result<Sent, TapoError> {
        let path = format!("/stok={}/ds", s.stok);
        let plain = serde_json::to_vec(inner).expect("JSON values serialize");
        let seq = s.seq;
        // Used up even if the send fails, as the camera may have seen it.
        s.seq = s.seq.wrapping_add(1);
        match s.kind {
            LoginKind::Legacy => {
                let r = self
                    .https
                    .post(&path, "application/json; charset=UTF-8", &[], plain)
                    .await?;
                Self::plain_answer(&r)
            }
            LoginKind::Secure => {
                let keys = s.secure.as_ref().expect("secure session has keys");
                let body = serde_json::to_vec(&json!({"method": "securePassthrough",
                    "params": {"request": keys.seal(&plain)}}))
                .expect("JSON values serialize");
                let headers = [("Seq", seq.to_string()), ("Tapo_tag", keys.tag(&body, seq))];
                let r = self
                    .https
                    .post(&path, "application/json; charset=UTF-8", &headers, body)
                    .await?;
                if matches!(r.status, 401 | 500) {
                    return Ok(Sent::Stale(format!("HTTP {}", r.status)));
                }
                let v = match Self::plain_answer(&r)? {
                    Sent::Answer(v) => v,
                    stale => return Ok(stale),
                };
                match v["result"]["response"].as_str() {
                    Some(sealed) => match keys.open(sealed) {
                        Some(p) => Self::classify(parse(&p)?),
                        None => Ok(Sent::Stale("undecryptable answer".into())),
                    },
                    // Single-method requests are answered in plain JSON.
                    None => Ok(Sent::Answer(v)),
                }
            }
            LoginKind::Tpap => {
                let keys = s.tpap.as_ref().expect("TPAP session has keys");
                let r = self
                    .https
                    .post(
                        &path,
                        "application/octet-stream",
                        &[],
                        keys.seal(seq, &plain),
                    )
                    .await?;
                if matches!(r.status, 401 | 500) {
                    return Ok(Sent::Stale(format!("HTTP {}", r.status)));
                }
                if r.body.first() == Some(&b'{') {
                    // A plain-JSON refusal rather than a frame.
                    let v = parse(&r.body)?;
                    return Ok(Sent::Stale(format!("error {}", code(&v))));
                }
                match keys.open(&r.body) {
                    // The camera echoes the request's seq; anything else is
                    // not the answer to this request.
                    Some((echo, p)) if echo == seq => Self::classify(parse(&p)?),
                    Some((echo, _)) => {
                        Ok(Sent::Stale(format!("answer for seq {echo}, sent {seq}")))
                    }
                    None => Ok(Sent::Stale(format!("unreadable frame (HTTP {})", r.status))),
                }
            }
        }
    }

    fn plain_answer(r: &Reply) -> Result<Sent, TapoError> {
        if r.status == 401 {
            return Ok(Sent::Stale("HTTP 401".into()));
        }
        Self::classify(parse(&r.body)?)
    }

    fn classify(v: Value) -> Result<Sent, TapoError> {
        let c = code(&v);
        if STALE_CODES.contains(&c) {
            Ok(Sent::Stale(format!("error {c}")))
        } else {
            Ok(Sent::Answer(v))
        }
    }
}
