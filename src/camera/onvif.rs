//! ONVIF PTZ fallback (Profile S over SOAP 1.2, plain HTTP on port 2020 for
//! Tapo): for cameras whose local API is closed to us, or other PTZ
//! cameras. No privacy mode exists in ONVIF; the executor says so rather
//! than pretending.
//!
//! Authentication is WS-Security UsernameToken digest, whose `Created`
//! must be close to the camera's clock, so the camera's clock offset is
//! taken from the unauthenticated `GetSystemDateAndTime` first: a camera
//! with bad NTP otherwise refuses every call.

use std::time::Duration;

use base64::Engine as _;
use base64::engine::general_purpose::STANDARD as B64;
use chrono::{DateTime, NaiveDate, Utc};
use tokio::sync::Mutex;

use super::crypto;

const SOAP: &str = "http://www.w3.org/2003/05/soap-envelope";
const TDS: &str = "http://www.onvif.org/ver10/device/wsdl";
const TRT: &str = "http://www.onvif.org/ver10/media/wsdl";
const TPTZ: &str = "http://www.onvif.org/ver20/ptz/wsdl";
const TT: &str = "http://www.onvif.org/ver10/schema";
const WSSE: &str =
    "http://docs.oasis-open.org/wss/2004/01/oasis-200401-wss-wssecurity-secext-1.0.xsd";
const WSU: &str =
    "http://docs.oasis-open.org/wss/2004/01/oasis-200401-wss-wssecurity-utility-1.0.xsd";
const DIGEST: &str = "http://docs.oasis-open.org/wss/2004/01/oasis-200401-wss-username-token-profile-1.0#PasswordDigest";
const B64BIN: &str = "http://docs.oasis-open.org/wss/2004/01/oasis-200401-wss-soap-message-security-1.0#Base64Binary";

#[derive(Debug, thiserror::Error)]
pub enum OnvifError {
    #[error("cannot reach the camera's ONVIF service at {url}: {detail}")]
    Transport { url: String, detail: String },
    #[error(
        "the camera refused the ONVIF login: camera.username and camera.password must be the camera account (Tapo app → camera → Advanced Settings → Camera Account), not the cloud login"
    )]
    NotAuthorized,
    #[error("the camera refused {op}: {reason}")]
    Fault { op: String, reason: String },
    #[error("unexpected ONVIF answer to {op}: {detail}")]
    Protocol { op: String, detail: String },
    #[error("no media profile with PTZ on this camera{}", .0.as_deref().map(|p| format!(" (configured profile {p:?})")).unwrap_or_default())]
    NoPtzProfile(Option<String>),
}

#[derive(Debug, Clone)]
pub struct OnvifConfig {
    pub host: String,
    pub port: u16,
    pub username: String,
    pub password: String,
    /// Media profile token; `None` takes the first with a PTZ configuration
    /// (or the first profile, for cameras that do not list one).
    pub profile: Option<String>,
    pub timeout: Duration,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Profile {
    pub token: String,
    pub name: String,
    pub ptz: bool,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct OnvifPreset {
    pub token: String,
    pub name: String,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PtzStatus {
    pub pan: f64,
    pub tilt: f64,
    pub moving: bool,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Information {
    pub manufacturer: String,
    pub model: String,
    pub firmware: String,
}

#[derive(Debug, Default)]
struct Ready {
    /// Camera clock minus ours, in seconds.
    offset: i64,
    media: String,
    ptz: String,
    profile: String,
}

pub struct Onvif {
    cfg: OnvifConfig,
    http: reqwest::Client,
    ready: Mutex<Option<Ready>>,
}

/// Without its keys, passwords or handles: debug output may reach a log.
impl std::fmt::Debug for Onvif {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Onvif").finish_non_exhaustive()
    }
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
        .replace('\'', "&apos;")
}

/// A SOAP 1.2 envelope; `auth` adds a UsernameToken digest for `now`.
pub fn envelope(body: &str, auth: Option<(&str, &str, DateTime<Utc>, &[u8])>) -> String {
    let header = match auth {
        None => String::new(),
        Some((user, password, now, nonce)) => {
            let created = now.format("%Y-%m-%dT%H:%M:%SZ").to_string();
            let digest = crypto::ws_digest(nonce, &created, password);
            format!(
                r#"<s:Header><wsse:Security xmlns:wsse="{WSSE}" xmlns:wsu="{WSU}"><wsse:UsernameToken><wsse:Username>{}</wsse:Username><wsse:Password Type="{DIGEST}">{digest}</wsse:Password><wsse:Nonce EncodingType="{B64BIN}">{}</wsse:Nonce><wsu:Created>{created}</wsu:Created></wsse:UsernameToken></wsse:Security></s:Header>"#,
                escape(user),
                B64.encode(nonce)
            )
        }
    };
    format!(
        r#"<?xml version="1.0" encoding="UTF-8"?><s:Envelope xmlns:s="{SOAP}" xmlns:tds="{TDS}" xmlns:trt="{TRT}" xmlns:tptz="{TPTZ}" xmlns:tt="{TT}">{header}<s:Body>{body}</s:Body></s:Envelope>"#
    )
}

fn find<'a, 'i>(
    n: roxmltree::Node<'a, 'i>,
    ns: &str,
    name: &str,
) -> Option<roxmltree::Node<'a, 'i>> {
    n.descendants().find(|d| {
        d.is_element() && d.tag_name().name() == name && d.tag_name().namespace() == Some(ns)
    })
}

fn text(n: Option<roxmltree::Node<'_, '_>>) -> String {
    n.and_then(|n| n.text()).unwrap_or("").trim().to_string()
}

impl Onvif {
    pub fn new(cfg: OnvifConfig) -> Result<Onvif, OnvifError> {
        let http = reqwest::Client::builder()
            .timeout(cfg.timeout)
            .connect_timeout(cfg.timeout)
            .build()
            .map_err(|e| OnvifError::Transport {
                url: format!("{}:{}", cfg.host, cfg.port),
                detail: e.to_string(),
            })?;
        Ok(Onvif {
            cfg,
            http,
            ready: Mutex::new(None),
        })
    }

    fn device_url(&self) -> String {
        format!(
            "http://{}:{}/onvif/device_service",
            self.cfg.host, self.cfg.port
        )
    }

    /// POSTs one operation and returns the whole reply document's text.
    async fn call(
        &self,
        url: &str,
        ns: &str,
        op: &str,
        body: &str,
        offset: Option<i64>,
    ) -> Result<String, OnvifError> {
        let auth_nonce = crypto::random(16).map_err(|e| OnvifError::Protocol {
            op: op.into(),
            detail: format!("random generator: {e}"),
        })?;
        let now = Utc::now() + chrono::Duration::seconds(offset.unwrap_or(0));
        let xml = envelope(
            body,
            offset.map(|_| {
                (
                    self.cfg.username.as_str(),
                    self.cfg.password.as_str(),
                    now,
                    auth_nonce.as_slice(),
                )
            }),
        );
        let transport = |e: reqwest::Error| OnvifError::Transport {
            url: url.to_string(),
            detail: e.to_string(),
        };
        let resp = self
            .http
            .post(url)
            .header(
                "Content-Type",
                format!("application/soap+xml; charset=utf-8; action=\"{ns}/{op}\""),
            )
            .body(xml)
            .send()
            .await
            .map_err(transport)?;
        let status = resp.status().as_u16();
        let reply = resp.text().await.map_err(transport)?;
        if status == 401 && !reply.contains("Fault") {
            return Err(OnvifError::NotAuthorized);
        }
        let doc = roxmltree::Document::parse(&reply).map_err(|e| OnvifError::Protocol {
            op: op.into(),
            detail: format!("HTTP {status}, not XML ({e})"),
        })?;
        if let Some(fault) = find(doc.root(), SOAP, "Fault") {
            let reason = text(find(fault, SOAP, "Text"));
            let sub = fault
                .descendants()
                .filter(|d| d.tag_name().name() == "Value")
                .map(|d| d.text().unwrap_or("").to_string())
                .collect::<Vec<_>>()
                .join(" ");
            if sub.contains("NotAuthorized") || reason.contains("not Authorized") || status == 401 {
                return Err(OnvifError::NotAuthorized);
            }
            return Err(OnvifError::Fault {
                op: op.into(),
                reason,
            });
        }
        if status != 200 {
            return Err(OnvifError::Protocol {
                op: op.into(),
                detail: format!("HTTP {status}"),
            });
        }
        Ok(reply)
    }

    /// Clock offset, service addresses and the PTZ profile, once.
    async fn ready(&self) -> Result<tokio::sync::MutexGuard<'_, Option<Ready>>, OnvifError> {
        let mut g = self.ready.lock().await;
        if g.is_none() {
            *g = Some(self.connect().await?);
        }
        Ok(g)
    }

    async fn connect(&self) -> Result<Ready, OnvifError> {
        let device = self.device_url();
        let t = self
            .call(
                &device,
                TDS,
                "GetSystemDateAndTime",
                "<tds:GetSystemDateAndTime/>",
                None,
            )
            .await?;
        let offset = camera_offset(&t, Utc::now()).unwrap_or(0);
        let mut ready = Ready {
            offset,
            ..Ready::default()
        };
        let services = self
            .call(
                &device,
                TDS,
                "GetServices",
                "<tds:GetServices><tds:IncludeCapability>false</tds:IncludeCapability></tds:GetServices>",
                Some(offset),
            )
            .await;
        match services {
            Ok(xml) => (ready.media, ready.ptz) = read_services(&xml)?,
            Err(OnvifError::NotAuthorized) => return Err(OnvifError::NotAuthorized),
            Err(_) => {}
        }
        if ready.media.is_empty() || ready.ptz.is_empty() {
            let xml = self
                .call(
                    &device,
                    TDS,
                    "GetCapabilities",
                    "<tds:GetCapabilities><tds:Category>All</tds:Category></tds:GetCapabilities>",
                    Some(offset),
                )
                .await?;
            (ready.media, ready.ptz) = read_capabilities(&xml)?;
        }
        if ready.ptz.is_empty() || ready.media.is_empty() {
            return Err(OnvifError::NoPtzProfile(None));
        }
        let profiles = self.profiles_at(&ready.media, offset).await?;
        ready.profile = match &self.cfg.profile {
            Some(p) => profiles
                .iter()
                .find(|x| &x.token == p)
                .map(|x| x.token.clone())
                .ok_or_else(|| OnvifError::NoPtzProfile(Some(p.clone())))?,
            None => profiles
                .iter()
                .find(|x| x.ptz)
                .or(profiles.first())
                .map(|x| x.token.clone())
                .ok_or(OnvifError::NoPtzProfile(None))?,
        };
        Ok(ready)
    }

    async fn profiles_at(&self, media: &str, offset: i64) -> Result<Vec<Profile>, OnvifError> {
        let xml = self
            .call(
                media,
                TRT,
                "GetProfiles",
                "<trt:GetProfiles/>",
                Some(offset),
            )
            .await?;
        read_profiles(&xml)
    }

    pub async fn profiles(&self) -> Result<Vec<Profile>, OnvifError> {
        let g = self.ready().await?;
        let r = g.as_ref().expect("ready");
        self.profiles_at(&r.media, r.offset).await
    }

    pub async fn information(&self) -> Result<Information, OnvifError> {
        let offset = self.ready().await?.as_ref().expect("ready").offset;
        let xml = self
            .call(
                &self.device_url(),
                TDS,
                "GetDeviceInformation",
                "<tds:GetDeviceInformation/>",
                Some(offset),
            )
            .await?;
        read_information(&xml)
    }

    async fn ptz(&self, op: &str, inner: &str) -> Result<String, OnvifError> {
        let mut g = self.ready().await?;
        let r = g.as_ref().expect("ready");
        let body = format!(
            "<tptz:{op}><tptz:ProfileToken>{}</tptz:ProfileToken>{inner}</tptz:{op}>",
            escape(&r.profile)
        );
        let result = self.call(&r.ptz, TPTZ, op, &body, Some(r.offset)).await;
        if matches!(
            result,
            Err(OnvifError::NotAuthorized | OnvifError::Transport { .. })
        ) {
            // A reboot or a clock correction: take the offset, addresses and
            // profile afresh next time.
            *g = None;
        }
        result
    }

    /// Relative move in ONVIF's normalized space (-1..1 per axis).
    pub async fn relative_move(&self, x: f64, y: f64) -> Result<(), OnvifError> {
        let inner = format!(
            r#"<tptz:Translation><tt:PanTilt x="{:.4}" y="{:.4}"/></tptz:Translation>"#,
            x.clamp(-1.0, 1.0),
            y.clamp(-1.0, 1.0)
        );
        self.ptz("RelativeMove", &inner).await.map(drop)
    }

    pub async fn presets(&self) -> Result<Vec<OnvifPreset>, OnvifError> {
        read_presets(&self.ptz("GetPresets", "").await?)
    }

    pub async fn goto_preset(&self, token: &str) -> Result<(), OnvifError> {
        let inner = format!("<tptz:PresetToken>{}</tptz:PresetToken>", escape(token));
        self.ptz("GotoPreset", &inner).await.map(drop)
    }

    pub async fn status(&self) -> Result<PtzStatus, OnvifError> {
        read_status(&self.ptz("GetStatus", "").await?)
    }

    /// The camera's clock offset in seconds, once connected.
    pub async fn clock_offset(&self) -> Result<i64, OnvifError> {
        Ok(self.ready().await?.as_ref().expect("ready").offset)
    }
}

fn parse<'a>(xml: &'a str, op: &str) -> Result<roxmltree::Document<'a>, OnvifError> {
    roxmltree::Document::parse(xml).map_err(|e| OnvifError::Protocol {
        op: op.into(),
        detail: e.to_string(),
    })
}

// The readers of the camera's replies: pure, so that every one of them is
// fed arbitrary input by the property test below (never a panic).

/// The media and PTZ service addresses from a GetServices reply.
fn read_services(xml: &str) -> Result<(String, String), OnvifError> {
    let doc = parse(xml, "GetServices")?;
    let (mut media, mut ptz) = (String::new(), String::new());
    for s in doc
        .descendants()
        .filter(|n| n.tag_name().name() == "Service")
    {
        let ns = text(find(s, TDS, "Namespace"));
        let addr = text(find(s, TDS, "XAddr"));
        if ns == TRT {
            media = addr;
        } else if ns == TPTZ {
            ptz = addr;
        }
    }
    Ok((media, ptz))
}

/// The media and PTZ addresses from a GetCapabilities reply.
fn read_capabilities(xml: &str) -> Result<(String, String), OnvifError> {
    let doc = parse(xml, "GetCapabilities")?;
    let xaddr = |section: &str| {
        find(doc.root(), TT, section)
            .and_then(|n| find(n, TT, "XAddr"))
            .map(|n| text(Some(n)))
            .unwrap_or_default()
    };
    Ok((xaddr("Media"), xaddr("PTZ")))
}

fn read_profiles(xml: &str) -> Result<Vec<Profile>, OnvifError> {
    let doc = parse(xml, "GetProfiles")?;
    Ok(doc
        .descendants()
        .filter(|n| n.tag_name().name() == "Profiles" && n.tag_name().namespace() == Some(TRT))
        .map(|p| Profile {
            token: p.attribute("token").unwrap_or("").to_string(),
            name: text(find(p, TT, "Name")),
            ptz: find(p, TT, "PTZConfiguration").is_some(),
        })
        .collect())
}

fn read_information(xml: &str) -> Result<Information, OnvifError> {
    let doc = parse(xml, "GetDeviceInformation")?;
    Ok(Information {
        manufacturer: text(find(doc.root(), TDS, "Manufacturer")),
        model: text(find(doc.root(), TDS, "Model")),
        firmware: text(find(doc.root(), TDS, "FirmwareVersion")),
    })
}

fn read_presets(xml: &str) -> Result<Vec<OnvifPreset>, OnvifError> {
    let doc = parse(xml, "GetPresets")?;
    Ok(doc
        .descendants()
        .filter(|n| n.tag_name().name() == "Preset" && n.tag_name().namespace() == Some(TPTZ))
        .map(|p| OnvifPreset {
            token: p.attribute("token").unwrap_or("").to_string(),
            name: text(find(p, TT, "Name")),
        })
        .collect())
}

fn read_status(xml: &str) -> Result<PtzStatus, OnvifError> {
    let doc = parse(xml, "GetStatus")?;
    let pt = find(doc.root(), TT, "Position").and_then(|p| find(p, TT, "PanTilt"));
    let num = |k: &str| {
        pt.and_then(|n| n.attribute(k))
            .and_then(|v| v.parse::<f64>().ok())
            .filter(|v| v.is_finite())
    };
    let (Some(pan), Some(tilt)) = (num("x"), num("y")) else {
        return Err(OnvifError::Protocol {
            op: "GetStatus".into(),
            detail: "no pan/tilt position".into(),
        });
    };
    let moving = find(doc.root(), TT, "MoveStatus")
        .and_then(|m| find(m, TT, "PanTilt"))
        .and_then(|n| n.text())
        .is_some_and(|t| t.trim() == "MOVING");
    Ok(PtzStatus { pan, tilt, moving })
}

/// Camera time minus `now`, from a GetSystemDateAndTime reply.
pub fn camera_offset(xml: &str, now: DateTime<Utc>) -> Option<i64> {
    let doc = roxmltree::Document::parse(xml).ok()?;
    let utc = find(doc.root(), TT, "UTCDateTime")?;
    let n = |name: &str| -> Option<u32> { text(find(utc, TT, name)).parse().ok() };
    let date = NaiveDate::from_ymd_opt(n("Year")? as i32, n("Month")?, n("Day")?)?;
    let t = date
        .and_hms_opt(n("Hour")?, n("Minute")?, n("Second")?)?
        .and_utc();
    // Ten years either way is a broken clock, not an offset to apply.
    Some((t - now).num_seconds().clamp(-315_360_000, 315_360_000))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn envelope_carries_a_verifiable_digest() {
        let nonce = B64.decode("AAECAwQFBgcICQoLDA0ODw==").unwrap();
        let now = DateTime::parse_from_rfc3339("2026-01-02T03:04:05Z")
            .unwrap()
            .to_utc();
        let xml = envelope("<tptz:Stop/>", Some(("cam<user>", "campass", now, &nonce)));
        let doc = roxmltree::Document::parse(&xml).unwrap();
        assert_eq!(
            text(find(doc.root(), WSSE, "Password")),
            "az+eDSscS0UGzAjPRY7gIhtF0xg="
        );
        assert_eq!(text(find(doc.root(), WSSE, "Username")), "cam<user>");
        assert_eq!(
            text(find(doc.root(), WSU, "Created")),
            "2026-01-02T03:04:05Z"
        );
        assert!(find(doc.root(), TPTZ, "Stop").is_some());
        assert!(find(doc.root(), WSSE, "Security").is_some());
        let plain = envelope("<tds:GetSystemDateAndTime/>", None);
        assert!(!plain.contains("Security"));
    }

    #[test]
    fn clock_offset_from_the_camera_reply() {
        let xml = format!(
            r#"<s:Envelope xmlns:s="{SOAP}" xmlns:tds="{TDS}" xmlns:tt="{TT}"><s:Body><tds:GetSystemDateAndTimeResponse><tds:SystemDateAndTime><tt:UTCDateTime><tt:Time><tt:Hour>13</tt:Hour><tt:Minute>5</tt:Minute><tt:Second>9</tt:Second></tt:Time><tt:Date><tt:Year>2026</tt:Year><tt:Month>12</tt:Month><tt:Day>13</tt:Day></tt:Date></tt:UTCDateTime></tds:SystemDateAndTime></tds:GetSystemDateAndTimeResponse></s:Body></s:Envelope>"#
        );
        let now = DateTime::parse_from_rfc3339("2026-12-13T12:05:00Z")
            .unwrap()
            .to_utc();
        assert_eq!(camera_offset(&xml, now), Some(3609));
        assert_eq!(camera_offset("<broken", now), None);
    }

    #[test]
    fn a_position_that_is_not_a_number_is_an_error() {
        let xml = format!(
            r#"<s:Envelope xmlns:s="{SOAP}" xmlns:tt="{TT}"><s:Body><tt:Position><tt:PanTilt x="NaN" y="0.1"/></tt:Position></s:Body></s:Envelope>"#
        );
        assert!(read_status(&xml).is_err());
    }

    /// Arbitrary text, and arbitrary trees of the elements the readers look
    /// for with arbitrary text and attributes in them.
    fn reply() -> impl proptest::strategy::Strategy<Value = String> {
        use proptest::prelude::*;
        let names = prop::sample::select(vec![
            "tt:UTCDateTime",
            "tt:Year",
            "tt:Month",
            "tt:Day",
            "tt:Hour",
            "tt:Minute",
            "tt:Second",
            "tt:Time",
            "tt:Date",
            "tds:Service",
            "tds:Namespace",
            "tds:XAddr",
            "tt:Media",
            "tt:PTZ",
            "tt:XAddr",
            "trt:Profiles",
            "tt:Name",
            "tt:PTZConfiguration",
            "tds:Manufacturer",
            "tds:Model",
            "tptz:Preset",
            "tt:Position",
            "tt:PanTilt",
            "tt:MoveStatus",
        ]);
        let leaf =
            (names.clone(), "[ -~]{0,12}", "[-0-9.eE+naNinf]{0,10}").prop_map(|(n, t, a)| {
                let t = t.replace(['<', '&'], "");
                let a = a.replace(['"', '<', '&'], "");
                format!(r#"<{n} token="{a}" x="{a}" y="{a}">{t}</{n}>"#)
            });
        let tree = leaf.prop_recursive(4, 32, 4, move |inner| {
            (names.clone(), prop::collection::vec(inner, 0..4))
                .prop_map(|(n, kids)| format!("<{n}>{}</{n}>", kids.concat()))
        });
        prop_oneof![
            ".{0,200}",
            tree.prop_map(|body| format!(
                r#"<s:Envelope xmlns:s="{SOAP}" xmlns:tds="{TDS}" xmlns:trt="{TRT}" xmlns:tptz="{TPTZ}" xmlns:tt="{TT}"><s:Body>{body}</s:Body></s:Envelope>"#
            )),
        ]
    }

    proptest::proptest! {
        #[test]
        fn no_reply_makes_a_reader_panic(xml in reply(), secs in proptest::num::i64::ANY) {
            let now = DateTime::from_timestamp(secs % 100_000_000_000, 0).unwrap_or_default();
            let _ = camera_offset(&xml, now);
            let _ = read_services(&xml);
            let _ = read_capabilities(&xml);
            let _ = read_profiles(&xml);
            let _ = read_information(&xml);
            let _ = read_presets(&xml);
            if let Ok(s) = read_status(&xml) {
                proptest::prop_assert!(s.pan.is_finite() && s.tilt.is_finite());
            }
        }
    }
}
