//! A camera's WS-Discovery side for tests: answers every probe for ONVIF
//! video transmitters (or for any type) on 239.255.255.250:3702, joined on
//! loopback, with a `ProbeMatches` as a Tapo's firmware writes it, unicast
//! to the prober. Several may run at once (the port is shared), so a test
//! looks for its own responder's endpoint among the answers. Checked by an
//! independent client, Home Assistant's WSDiscovery (`discovery.rs`).

use std::net::{Ipv4Addr, SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Duration;

const SOAP: &str = "http://www.w3.org/2003/05/soap-envelope";
const WSA: &str = "http://schemas.xmlsoap.org/ws/2004/08/addressing";
const WSD: &str = "http://schemas.xmlsoap.org/ws/2005/04/discovery";
const GROUP: Ipv4Addr = Ipv4Addr::new(239, 255, 255, 250);

pub struct Responder {
    pub endpoint: String,
    /// Probes answered.
    pub answered: Arc<AtomicUsize>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Responder {
    /// Announces `xaddr` as the device service of a camera named `name`,
    /// model `hardware`.
    pub fn start(xaddr: &str, name: &str, hardware: &str) -> Responder {
        use socket2::{Domain, Protocol, Socket, Type};
        let s = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP)).unwrap();
        s.set_reuse_address(true).unwrap();
        s.bind(&SocketAddr::from((Ipv4Addr::UNSPECIFIED, 3702)).into())
            .unwrap();
        s.join_multicast_v4(&GROUP, &Ipv4Addr::LOCALHOST).unwrap();
        let socket: UdpSocket = s.into();
        socket
            .set_read_timeout(Some(Duration::from_millis(100)))
            .unwrap();
        let endpoint = format!(
            "urn:uuid:{:08x}-0000-4000-8000-{:012x}",
            fastrand::u32(..),
            fastrand::u64(..1 << 48)
        );
        let (stop, answered) = (
            Arc::new(AtomicBool::new(false)),
            Arc::new(AtomicUsize::new(0)),
        );
        let matches = {
            let (endpoint, xaddr, name) =
                (endpoint.clone(), xaddr.to_owned(), name.replace(' ', "%20"));
            let hardware = hardware.to_owned();
            move |relates_to: &str| {
                format!(
                    r#"<?xml version="1.0" encoding="UTF-8"?>
<SOAP-ENV:Envelope xmlns:SOAP-ENV="{SOAP}" xmlns:wsa="{WSA}" xmlns:wsdd="{WSD}" xmlns:tdn="http://www.onvif.org/ver10/network/wsdl"><SOAP-ENV:Header><wsa:MessageID>urn:uuid:{msg}</wsa:MessageID><wsa:RelatesTo>{relates_to}</wsa:RelatesTo><wsa:To SOAP-ENV:mustUnderstand="true">http://schemas.xmlsoap.org/ws/2004/08/addressing/role/anonymous</wsa:To><wsa:Action SOAP-ENV:mustUnderstand="true">http://schemas.xmlsoap.org/ws/2005/04/discovery/ProbeMatches</wsa:Action></SOAP-ENV:Header><SOAP-ENV:Body><wsdd:ProbeMatches><wsdd:ProbeMatch><wsa:EndpointReference><wsa:Address>{endpoint}</wsa:Address></wsa:EndpointReference><wsdd:Types>tdn:NetworkVideoTransmitter</wsdd:Types><wsdd:Scopes>onvif://www.onvif.org/type/video_encoder onvif://www.onvif.org/Profile/Streaming onvif://www.onvif.org/name/{name} onvif://www.onvif.org/hardware/{hardware}</wsdd:Scopes><wsdd:XAddrs>{xaddr}</wsdd:XAddrs><wsdd:MetadataVersion>1</wsdd:MetadataVersion></wsdd:ProbeMatch></wsdd:ProbeMatches></SOAP-ENV:Body></SOAP-ENV:Envelope>"#,
                    msg = fastrand::u64(..),
                )
            }
        };
        let thread = {
            let (stop, answered) = (stop.clone(), answered.clone());
            std::thread::spawn(move || {
                let mut buf = vec![0u8; 65_535];
                while !stop.load(Ordering::Relaxed) {
                    let Ok((n, from)) = socket.recv_from(&mut buf) else {
                        continue;
                    };
                    let Some(id) = probe_id(&String::from_utf8_lossy(&buf[..n])) else {
                        continue;
                    };
                    if socket.send_to(matches(&id).as_bytes(), from).is_ok() {
                        answered.fetch_add(1, Ordering::Relaxed);
                    }
                }
            })
        };
        Responder {
            endpoint,
            answered,
            stop,
            thread: Some(thread),
        }
    }
}

/// A probe's MessageID, when it asks for video transmitters or for any
/// device (no types): what a camera answers.
fn probe_id(xml: &str) -> Option<String> {
    let doc = roxmltree::Document::parse(xml).ok()?;
    let find = |ns: &str, name: &str| doc.descendants().find(|n| n.has_tag_name((ns, name)));
    find(WSD, "Probe")?;
    let wanted = match find(WSD, "Types").and_then(|t| t.text().map(|s| (t, s))) {
        None => true,
        Some((node, types)) => types.split_whitespace().any(|q| {
            let (prefix, local) = q.split_once(':').map_or((None, q), |(p, l)| (Some(p), l));
            local == "NetworkVideoTransmitter"
                && node.lookup_namespace_uri(prefix)
                    == Some("http://www.onvif.org/ver10/network/wsdl")
        }),
    };
    if !wanted {
        return None;
    }
    Some(find(WSA, "MessageID")?.text()?.trim().to_owned())
}

impl Drop for Responder {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
