//! Cameras on the local network, found as ONVIF clients find them: WS-Discovery
//! (the 2005/04 version ONVIF Profile S requires). A SOAP `Probe` for
//! `NetworkVideoTransmitter`s goes to 239.255.255.250:3702; each camera
//! answers with a `ProbeMatches`, unicast to the prober, naming its device
//! service (`XAddrs`, e.g. `http://192.168.1.20:2020/onvif/device_service`
//! on a Tapo) and its scopes (name, hardware, location).
//!
//! The messages and their parsing are pure; [`discover`] is the socket.

use std::net::{IpAddr, Ipv4Addr, SocketAddr, SocketAddrV4};
use std::time::Duration;

/// Where probes go (WS-Discovery 1.0, section 2.4).
pub const GROUP: SocketAddrV4 = SocketAddrV4::new(Ipv4Addr::new(239, 255, 255, 250), 3702);

const SOAP: &str = "http://www.w3.org/2003/05/soap-envelope";
const WSA: &str = "http://schemas.xmlsoap.org/ws/2004/08/addressing";
const WSD: &str = "http://schemas.xmlsoap.org/ws/2005/04/discovery";
const DN: &str = "http://www.onvif.org/ver10/network/wsdl";
const PROBE_ACTION: &str = "http://schemas.xmlsoap.org/ws/2005/04/discovery/Probe";
const MATCHES_ACTION: &str = "http://schemas.xmlsoap.org/ws/2005/04/discovery/ProbeMatches";

/// A UDP datagram is at most this long; a `ProbeMatches` is a few KB.
const MAX_DATAGRAM: usize = 65_535;
/// A multicast probe can be lost: it is sent this many times, this far
/// apart (WS-Discovery's `MULTICAST_UDP_REPEAT`, shortened), within the
/// wait.
const REPEATS: u32 = 3;
const REPEAT_GAP: Duration = Duration::from_millis(250);

#[derive(Debug, thiserror::Error)]
pub enum DiscoveryError {
    #[error("cannot open a socket for camera discovery on {bind}: {detail}")]
    Socket { bind: SocketAddr, detail: String },
    #[error("cannot send the discovery probe to {to}: {detail}")]
    Send { to: SocketAddr, detail: String },
    #[error("not a WS-Discovery ProbeMatches: {0}")]
    Parse(String),
}

/// One camera that answered.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct Found {
    /// Its WS-Addressing endpoint (`urn:uuid:...`): the same camera under
    /// another address is the same camera.
    pub endpoint: String,
    /// Its ONVIF device service URLs.
    pub xaddrs: Vec<String>,
    /// `onvif://www.onvif.org/name/...`, percent-decoded (`None`: not
    /// said).
    pub name: Option<String>,
    /// `onvif://www.onvif.org/hardware/...` (on a Tapo, the model: C220).
    pub hardware: Option<String>,
    pub scopes: Vec<String>,
    /// Where the answer came from.
    pub from: IpAddr,
}

impl Found {
    /// The camera's host as its first device service URL names it, else
    /// the address it answered from.
    pub fn host(&self) -> String {
        self.xaddrs
            .iter()
            .find_map(|x| {
                let rest = x.split_once("://")?.1;
                let authority = rest.split('/').next()?;
                let host = match authority.rsplit_once(':') {
                    Some((h, port)) if port.chars().all(|c| c.is_ascii_digit()) => h,
                    _ => authority,
                };
                (!host.is_empty()).then(|| host.trim_matches(['[', ']']).to_owned())
            })
            .unwrap_or_else(|| self.from.to_string())
    }
}

/// A probe for ONVIF cameras, `message_id` its `urn:uuid:`.
pub fn probe(message_id: &str) -> String {
    format!(
        concat!(
            r#"<?xml version="1.0" encoding="UTF-8"?>"#,
            r#"<s:Envelope xmlns:s="{soap}" xmlns:a="{wsa}" xmlns:d="{wsd}" xmlns:dn="{dn}">"#,
            r#"<s:Header><a:Action s:mustUnderstand="1">{action}</a:Action>"#,
            r#"<a:MessageID>{id}</a:MessageID>"#,
            r#"<a:To s:mustUnderstand="1">urn:schemas-xmlsoap-org:ws:2005:04:discovery</a:To>"#,
            r#"</s:Header><s:Body><d:Probe><d:Types>dn:NetworkVideoTransmitter</d:Types>"#,
            r#"</d:Probe></s:Body></s:Envelope>"#
        ),
        soap = SOAP,
        wsa = WSA,
        wsd = WSD,
        dn = DN,
        action = PROBE_ACTION,
        id = message_id
    )
}

/// A fresh `urn:uuid:` (version 4) for a probe.
pub fn message_id() -> String {
    let mut b = [0u8; 16];
    if getrandom::fill(&mut b).is_err() {
        b = fastrand::u128(..).to_le_bytes();
    }
    b[6] = (b[6] & 0x0f) | 0x40;
    b[8] = (b[8] & 0x3f) | 0x80;
    let h: String = b.iter().map(|x| format!("{x:02x}")).collect();
    format!(
        "urn:uuid:{}-{}-{}-{}-{}",
        &h[0..8],
        &h[8..12],
        &h[12..16],
        &h[16..20],
        &h[20..32]
    )
}

/// The cameras a `ProbeMatches` answering `message_id` names, `from`
/// where it came. An answer to another probe (`RelatesTo`) names none: a
/// network can carry other clients' traffic.
pub fn parse_matches(
    xml: &str,
    message_id: &str,
    from: IpAddr,
) -> Result<Vec<Found>, DiscoveryError> {
    let doc = roxmltree::Document::parse(xml).map_err(|e| DiscoveryError::Parse(e.to_string()))?;
    let root = doc.root_element();
    if !root.has_tag_name((SOAP, "Envelope")) {
        return Err(DiscoveryError::Parse("no SOAP 1.2 Envelope".into()));
    }
    let header = child(root, SOAP, "Header");
    let action = text(header.and_then(|h| child(h, WSA, "Action")));
    if action != MATCHES_ACTION {
        return Err(DiscoveryError::Parse(format!(
            "action {action:?}, not ProbeMatches"
        )));
    }
    if text(header.and_then(|h| child(h, WSA, "RelatesTo"))) != message_id {
        return Ok(Vec::new());
    }
    let matches = child(root, SOAP, "Body")
        .and_then(|b| child(b, WSD, "ProbeMatches"))
        .ok_or_else(|| DiscoveryError::Parse("no ProbeMatches in the Body".into()))?;
    let mut found = Vec::new();
    for m in matches
        .children()
        .filter(|c| c.has_tag_name((WSD, "ProbeMatch")))
    {
        let endpoint =
            text(child(m, WSA, "EndpointReference").and_then(|e| child(e, WSA, "Address")));
        let words = |name: &str| -> Vec<String> {
            text(child(m, WSD, name))
                .split_whitespace()
                .map(str::to_owned)
                .collect()
        };
        let (xaddrs, scopes) = (words("XAddrs"), words("Scopes"));
        if endpoint.is_empty() || xaddrs.is_empty() {
            continue;
        }
        let scope = |kind: &str| {
            let prefix = format!("onvif://www.onvif.org/{kind}/");
            scopes.iter().find_map(|s| {
                let v = s.strip_prefix(&prefix)?;
                Some(
                    percent_encoding::percent_decode_str(v)
                        .decode_utf8_lossy()
                        .into_owned(),
                )
            })
        };
        found.push(Found {
            name: scope("name"),
            hardware: scope("hardware"),
            endpoint,
            xaddrs,
            scopes,
            from,
        });
    }
    Ok(found)
}

fn child<'a, 'i>(
    n: roxmltree::Node<'a, 'i>,
    ns: &str,
    name: &str,
) -> Option<roxmltree::Node<'a, 'i>> {
    n.children().find(|c| c.has_tag_name((ns, name)))
}

fn text(n: Option<roxmltree::Node<'_, '_>>) -> String {
    n.and_then(|n| n.text()).unwrap_or("").trim().to_owned()
}

/// Where to look.
#[derive(Debug, Clone, Copy)]
pub struct Discover {
    /// How long to listen for answers.
    pub wait: Duration,
    /// The local address to send from, which picks the network interface
    /// (`0.0.0.0`: the system's route for multicast).
    pub interface: Ipv4Addr,
    /// Where probes go: [`GROUP`], or one host's port 3702 (a camera on
    /// another subnet, which multicast does not reach).
    pub to: SocketAddrV4,
}

impl Default for Discover {
    fn default() -> Self {
        Discover {
            wait: Duration::from_secs(3),
            interface: Ipv4Addr::UNSPECIFIED,
            to: GROUP,
        }
    }
}

/// Probes and listens for `d.wait`: every camera that answered, each once
/// (by endpoint), in the order they answered. Datagrams that are not
/// answers to this probe are passed over.
pub async fn discover(d: Discover) -> Result<Vec<Found>, DiscoveryError> {
    let bind = SocketAddr::V4(SocketAddrV4::new(d.interface, 0));
    let socket = tokio::net::UdpSocket::bind(bind)
        .await
        .map_err(|e| DiscoveryError::Socket {
            bind,
            detail: e.to_string(),
        })?;
    // One hop: cameras are on this network (WS-Discovery's TTL of 1).
    socket
        .set_multicast_ttl_v4(1)
        .map_err(|e| DiscoveryError::Socket {
            bind,
            detail: e.to_string(),
        })?;
    let id = message_id();
    let msg = probe(&id);
    let to = SocketAddr::V4(d.to);
    let end = tokio::time::Instant::now() + d.wait;
    let mut found: Vec<Found> = Vec::new();
    let mut buf = vec![0u8; MAX_DATAGRAM];
    let mut sent = 0;
    let mut next_send = tokio::time::Instant::now();
    loop {
        let now = tokio::time::Instant::now();
        if now >= end {
            return Ok(found);
        }
        if sent < REPEATS && now >= next_send {
            socket
                .send_to(msg.as_bytes(), to)
                .await
                .map_err(|e| DiscoveryError::Send {
                    to,
                    detail: e.to_string(),
                })?;
            sent += 1;
            next_send = now + REPEAT_GAP;
        }
        let until = if sent < REPEATS {
            next_send.min(end)
        } else {
            end
        };
        let Ok(got) = tokio::time::timeout_at(until, socket.recv_from(&mut buf)).await else {
            continue;
        };
        // A failed receive (an ICMP error for a unicast probe) is no answer.
        let Ok((n, from)) = got else { continue };
        let Ok(xml) = std::str::from_utf8(&buf[..n]) else {
            continue;
        };
        let Ok(cams) = parse_matches(xml, &id, from.ip()) else {
            continue;
        };
        for c in cams {
            if !found.iter().any(|f| f.endpoint == c.endpoint) {
                found.push(c);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A Tapo C220's answer, as its firmware writes it (its namespace
    /// prefixes and scopes).
    fn tapo_matches(relates_to: &str) -> String {
        format!(
            r#"<?xml version="1.0" encoding="UTF-8"?>
<SOAP-ENV:Envelope xmlns:SOAP-ENV="http://www.w3.org/2003/05/soap-envelope" xmlns:wsa="http://schemas.xmlsoap.org/ws/2004/08/addressing" xmlns:wsdd="http://schemas.xmlsoap.org/ws/2005/04/discovery" xmlns:tdn="http://www.onvif.org/ver10/network/wsdl">
<SOAP-ENV:Header><wsa:MessageID>uuid:3fa1c0de-0000-4000-8000-5c628b000001</wsa:MessageID><wsa:RelatesTo>{relates_to}</wsa:RelatesTo>
<wsa:To SOAP-ENV:mustUnderstand="true">http://schemas.xmlsoap.org/ws/2004/08/addressing/role/anonymous</wsa:To>
<wsa:Action SOAP-ENV:mustUnderstand="true">http://schemas.xmlsoap.org/ws/2005/04/discovery/ProbeMatches</wsa:Action></SOAP-ENV:Header>
<SOAP-ENV:Body><wsdd:ProbeMatches><wsdd:ProbeMatch>
<wsa:EndpointReference><wsa:Address>urn:uuid:3fa1c0de-0000-4000-8000-5c628b000001</wsa:Address></wsa:EndpointReference>
<wsdd:Types>tdn:NetworkVideoTransmitter</wsdd:Types>
<wsdd:Scopes>onvif://www.onvif.org/type/video_encoder onvif://www.onvif.org/Profile/Streaming onvif://www.onvif.org/name/TP-IPC%20Bedroom onvif://www.onvif.org/hardware/C220</wsdd:Scopes>
<wsdd:XAddrs>http://192.168.1.20:2020/onvif/device_service</wsdd:XAddrs>
<wsdd:MetadataVersion>1</wsdd:MetadataVersion></wsdd:ProbeMatch></wsdd:ProbeMatches></SOAP-ENV:Body></SOAP-ENV:Envelope>"#
        )
    }

    #[test]
    fn a_probe_asks_for_video_transmitters_under_its_own_id() {
        let id = message_id();
        assert!(id.starts_with("urn:uuid:") && id.len() == 45, "{id}");
        assert_ne!(id, message_id());
        let xml = probe(&id);
        let doc = roxmltree::Document::parse(&xml).unwrap();
        let find = |ns: &str, name: &str| {
            doc.descendants()
                .find(|n| n.has_tag_name((ns, name)))
                .and_then(|n| n.text())
                .unwrap()
        };
        assert_eq!(find(WSA, "MessageID"), id);
        assert_eq!(find(WSA, "Action"), PROBE_ACTION);
        // The type's prefix resolves to ONVIF's network namespace.
        let types = doc
            .descendants()
            .find(|n| n.has_tag_name((WSD, "Types")))
            .unwrap();
        assert_eq!(types.text(), Some("dn:NetworkVideoTransmitter"));
        assert_eq!(types.lookup_namespace_uri(Some("dn")), Some(DN));
    }

    #[test]
    fn a_cameras_answer_names_it_its_host_and_model() {
        let from: IpAddr = "192.168.1.20".parse().unwrap();
        let found = parse_matches(&tapo_matches("urn:uuid:abc"), "urn:uuid:abc", from).unwrap();
        assert_eq!(found.len(), 1);
        let c = &found[0];
        assert_eq!(c.endpoint, "urn:uuid:3fa1c0de-0000-4000-8000-5c628b000001");
        assert_eq!(c.name.as_deref(), Some("TP-IPC Bedroom"));
        assert_eq!(c.hardware.as_deref(), Some("C220"));
        assert_eq!(c.xaddrs, ["http://192.168.1.20:2020/onvif/device_service"]);
        assert_eq!(c.scopes.len(), 4);
        assert_eq!(c.host(), "192.168.1.20");
    }

    #[test]
    fn answers_to_another_probe_and_other_messages_are_not_cameras() {
        let from: IpAddr = "10.0.0.2".parse().unwrap();
        assert!(
            parse_matches(&tapo_matches("urn:uuid:other"), "urn:uuid:abc", from)
                .unwrap()
                .is_empty()
        );
        // A probe (another client's) is no answer.
        assert!(parse_matches(&probe("urn:uuid:abc"), "urn:uuid:abc", from).is_err());
        for junk in [
            "",
            "<a/>",
            "not xml",
            "<s:Envelope xmlns:s=\"http://www.w3.org/2003/05/soap-envelope\"/>",
        ] {
            assert!(parse_matches(junk, "urn:uuid:abc", from).is_err(), "{junk}");
        }
        // A match without a device service is passed over.
        let no_xaddrs = tapo_matches("urn:uuid:abc").replace(
            "<wsdd:XAddrs>http://192.168.1.20:2020/onvif/device_service</wsdd:XAddrs>",
            "",
        );
        assert!(
            parse_matches(&no_xaddrs, "urn:uuid:abc", from)
                .unwrap()
                .is_empty()
        );
    }

    #[test]
    fn a_host_comes_from_the_device_service_url_or_the_sender() {
        let mut c = parse_matches(&tapo_matches("x"), "x", "10.0.0.9".parse().unwrap())
            .unwrap()
            .remove(0);
        c.xaddrs = vec!["http://[fe80::1]:80/onvif".into()];
        assert_eq!(c.host(), "fe80::1");
        c.xaddrs = vec!["http://cam.local/onvif".into()];
        assert_eq!(c.host(), "cam.local");
        c.xaddrs = vec!["garbage".into()];
        assert_eq!(c.host(), "10.0.0.9");
    }
}
