//! An ONVIF PTZ camera emulator for tests (Tapo-shaped: device service at
//! `/onvif/device_service`, everything else at `/onvif/service`), with
//! WS-Security digest checking against its own, possibly skewed, clock.
//! Checked with the independent client onvif-zeep-async in `onvif.rs`.

use std::net::SocketAddr;
use std::sync::{Arc, Mutex};

use axum::Router;
use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::post;
use base64::Engine as _;
use base64::engine::general_purpose::STANDARD as B64;
use chrono::{DateTime, Datelike, Timelike, Utc};

const SOAP: &str = "http://www.w3.org/2003/05/soap-envelope";
const WSSE: &str =
    "http://docs.oasis-open.org/wss/2004/01/oasis-200401-wss-wssecurity-secext-1.0.xsd";
const WSU: &str =
    "http://docs.oasis-open.org/wss/2004/01/oasis-200401-wss-wssecurity-utility-1.0.xsd";
const TT: &str = "http://www.onvif.org/ver10/schema";
const TPTZ: &str = "http://www.onvif.org/ver20/ptz/wsdl";

#[derive(Debug, Default)]
pub struct Ptz {
    pub pan: f64,
    pub tilt: f64,
    /// A ContinuousMove velocity until Stop (or its timeout, not modelled).
    pub velocity: Option<(f64, f64)>,
    pub presets: Vec<(String, String, f64, f64)>,
    /// Operations in order, authenticated or not.
    pub ops: Vec<String>,
    pub refused: u32,
}

#[derive(Clone)]
struct Ctx {
    user: String,
    password: String,
    skew: chrono::Duration,
    base: String,
    ptz: Arc<Mutex<Ptz>>,
}

pub struct OnvifEmulator {
    pub addr: SocketAddr,
    pub ptz: Arc<Mutex<Ptz>>,
    task: tokio::task::JoinHandle<()>,
}

impl Drop for OnvifEmulator {
    fn drop(&mut self) {
        self.task.abort();
    }
}

impl OnvifEmulator {
    /// `skew`: how far the camera's clock is ahead of the real one.
    pub async fn start(user: &str, password: &str, skew: chrono::Duration) -> OnvifEmulator {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let ptz = Arc::new(Mutex::new(Ptz {
            presets: vec![
                ("1".into(), "bed".into(), 0.0, -0.1),
                ("2".into(), "wall".into(), 0.9, 0.0),
            ],
            ..Ptz::default()
        }));
        let ctx = Ctx {
            user: user.into(),
            password: password.into(),
            skew,
            base: format!("http://{addr}"),
            ptz: ptz.clone(),
        };
        let app = Router::new()
            .route("/onvif/device_service", post(soap))
            .route("/onvif/service", post(soap))
            .with_state(ctx);
        let task = tokio::spawn(async move {
            let _ = axum::serve(listener, app).await;
        });
        OnvifEmulator { addr, ptz, task }
    }

    pub fn ptz(&self) -> std::sync::MutexGuard<'_, Ptz> {
        self.ptz.lock().unwrap()
    }
}

fn envelope(body: &str) -> String {
    format!(
        r#"<?xml version="1.0" encoding="UTF-8"?><s:Envelope xmlns:s="{SOAP}" xmlns:tds="http://www.onvif.org/ver10/device/wsdl" xmlns:trt="http://www.onvif.org/ver10/media/wsdl" xmlns:tptz="{TPTZ}" xmlns:tt="{TT}" xmlns:ter="http://www.onvif.org/ver10/error"><s:Body>{body}</s:Body></s:Envelope>"#
    )
}

fn xml(status: StatusCode, body: &str) -> Response {
    (
        status,
        [(header::CONTENT_TYPE, "application/soap+xml; charset=utf-8")],
        envelope(body),
    )
        .into_response()
}

fn fault(status: StatusCode, sub: &str, reason: &str) -> Response {
    xml(
        status,
        &format!(
            r#"<s:Fault><s:Code><s:Value>s:Sender</s:Value><s:Subcode><s:Value>{sub}</s:Value></s:Subcode></s:Code><s:Reason><s:Text xml:lang="en">{reason}</s:Text></s:Reason></s:Fault>"#
        ),
    )
}

fn child<'a, 'i>(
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

/// Digest valid and `Created` within five minutes of the camera's clock.
fn authorized(ctx: &Ctx, doc: &roxmltree::Document<'_>, now: DateTime<Utc>) -> bool {
    let Some(token) = child(doc.root(), WSSE, "UsernameToken") else {
        return false;
    };
    let created = text(child(token, WSU, "Created"));
    let Ok(nonce) = B64.decode(text(child(token, WSSE, "Nonce"))) else {
        return false;
    };
    let fresh = DateTime::parse_from_rfc3339(&created)
        .map(|t| (t.to_utc() - now).num_seconds().abs() <= 300)
        .unwrap_or(false);
    text(child(token, WSSE, "Username")) == ctx.user
        && fresh
        && text(child(token, WSSE, "Password"))
            == nuni::camera::crypto::ws_digest(&nonce, &created, &ctx.password)
}

async fn soap(State(ctx): State<Ctx>, body: String) -> Response {
    let Ok(doc) = roxmltree::Document::parse(&body) else {
        return fault(StatusCode::BAD_REQUEST, "ter:WellFormed", "not XML");
    };
    let Some(op) = child(doc.root(), SOAP, "Body").and_then(|b| b.first_element_child()) else {
        return fault(StatusCode::BAD_REQUEST, "ter:WellFormed", "no body");
    };
    let name = op.tag_name().name().to_string();
    let now = Utc::now() + ctx.skew;
    ctx.ptz.lock().unwrap().ops.push(name.clone());
    if name == "GetSystemDateAndTime" {
        return xml(
            StatusCode::OK,
            &format!(
                "<tds:GetSystemDateAndTimeResponse><tds:SystemDateAndTime><tt:DateTimeType>NTP</tt:DateTimeType><tt:DaylightSavings>false</tt:DaylightSavings><tt:UTCDateTime><tt:Time><tt:Hour>{}</tt:Hour><tt:Minute>{}</tt:Minute><tt:Second>{}</tt:Second></tt:Time><tt:Date><tt:Year>{}</tt:Year><tt:Month>{}</tt:Month><tt:Day>{}</tt:Day></tt:Date></tt:UTCDateTime></tds:SystemDateAndTime></tds:GetSystemDateAndTimeResponse>",
                now.hour(),
                now.minute(),
                now.second(),
                now.year(),
                now.month(),
                now.day()
            ),
        );
    }
    if !authorized(&ctx, &doc, now) {
        ctx.ptz.lock().unwrap().refused += 1;
        return fault(
            StatusCode::BAD_REQUEST,
            "ter:NotAuthorized",
            "Sender not Authorized",
        );
    }
    let service = format!("{}/onvif/service", ctx.base);
    let pan_tilt = |parent: &str| -> Option<(f64, f64)> {
        let p = child(op, TPTZ, parent).and_then(|n| child(n, TT, "PanTilt"))?;
        Some((
            p.attribute("x")?.parse().ok()?,
            p.attribute("y")?.parse().ok()?,
        ))
    };
    let mut ptz = ctx.ptz.lock().unwrap();
    let body = match name.as_str() {
        "GetServices" => format!(
            "<tds:GetServicesResponse>{}</tds:GetServicesResponse>",
            [
                ("http://www.onvif.org/ver10/device/wsdl", format!("{}/onvif/device_service", ctx.base)),
                ("http://www.onvif.org/ver10/media/wsdl", service.clone()),
                (TPTZ, service.clone()),
            ]
            .iter()
            .map(|(ns, addr)| format!(
                "<tds:Service><tds:Namespace>{ns}</tds:Namespace><tds:XAddr>{addr}</tds:XAddr><tds:Version><tt:Major>2</tt:Major><tt:Minor>0</tt:Minor></tds:Version></tds:Service>"
            ))
            .collect::<String>()
        ),
        "GetCapabilities" => format!(
            "<tds:GetCapabilitiesResponse><tds:Capabilities><tt:Device><tt:XAddr>{}/onvif/device_service</tt:XAddr></tt:Device><tt:Media><tt:XAddr>{service}</tt:XAddr></tt:Media><tt:PTZ><tt:XAddr>{service}</tt:XAddr></tt:PTZ></tds:Capabilities></tds:GetCapabilitiesResponse>",
            ctx.base
        ),
        "GetDeviceInformation" => "<tds:GetDeviceInformationResponse><tds:Manufacturer>tp-link</tds:Manufacturer><tds:Model>C220</tds:Model><tds:FirmwareVersion>1.2.5 Build 241224 Rel.40956n</tds:FirmwareVersion><tds:SerialNumber>00000001</tds:SerialNumber><tds:HardwareId>1.0</tds:HardwareId></tds:GetDeviceInformationResponse>".into(),
        "GetProfiles" => "<trt:GetProfilesResponse><trt:Profiles token=\"profile_1\" fixed=\"true\"><tt:Name>mainStream</tt:Name><tt:PTZConfiguration token=\"PTZConfig\"><tt:Name>PTZ</tt:Name><tt:NodeToken>PTZNode</tt:NodeToken></tt:PTZConfiguration></trt:Profiles><trt:Profiles token=\"profile_2\" fixed=\"true\"><tt:Name>minorStream</tt:Name></trt:Profiles></trt:GetProfilesResponse>".into(),
        "RelativeMove" => match pan_tilt("Translation") {
            Some((x, y)) => {
                ptz.pan = (ptz.pan + x).clamp(-1.0, 1.0);
                ptz.tilt = (ptz.tilt + y).clamp(-1.0, 1.0);
                "<tptz:RelativeMoveResponse/>".into()
            }
            None => return fault(StatusCode::BAD_REQUEST, "ter:InvalidArgVal", "no translation"),
        },
        "ContinuousMove" => match pan_tilt("Velocity") {
            Some(v) => {
                ptz.velocity = Some(v);
                "<tptz:ContinuousMoveResponse/>".into()
            }
            None => return fault(StatusCode::BAD_REQUEST, "ter:InvalidArgVal", "no velocity"),
        },
        "Stop" => {
            ptz.velocity = None;
            "<tptz:StopResponse/>".into()
        }
        "GetPresets" => format!(
            "<tptz:GetPresetsResponse>{}</tptz:GetPresetsResponse>",
            ptz.presets
                .iter()
                .map(|(t, n, x, y)| format!(
                    "<tptz:Preset token=\"{t}\"><tt:Name>{n}</tt:Name><tt:PTZPosition><tt:PanTilt x=\"{x}\" y=\"{y}\"/></tt:PTZPosition></tptz:Preset>"
                ))
                .collect::<String>()
        ),
        "GotoPreset" => {
            let token = text(child(op, TPTZ, "PresetToken"));
            match ptz.presets.iter().find(|p| p.0 == token).map(|p| (p.2, p.3)) {
                Some((x, y)) => {
                    (ptz.pan, ptz.tilt) = (x, y);
                    "<tptz:GotoPresetResponse/>".into()
                }
                None => return fault(StatusCode::BAD_REQUEST, "ter:NoToken", "no such preset"),
            }
        }
        "GetStatus" => format!(
            "<tptz:GetStatusResponse><tptz:PTZStatus><tt:Position><tt:PanTilt x=\"{}\" y=\"{}\" space=\"http://www.onvif.org/ver10/tptz/PanTiltSpaces/PositionGenericSpace\"/></tt:Position><tt:MoveStatus><tt:PanTilt>{}</tt:PanTilt></tt:MoveStatus><tt:UtcTime>{}</tt:UtcTime></tptz:PTZStatus></tptz:GetStatusResponse>",
            ptz.pan,
            ptz.tilt,
            if ptz.velocity.is_some() { "MOVING" } else { "IDLE" },
            now.format("%Y-%m-%dT%H:%M:%SZ")
        ),
        other => {
            return fault(StatusCode::BAD_REQUEST, "ter:ActionNotSupported", &format!("{other} not supported"));
        }
    };
    xml(StatusCode::OK, &body)
}
