//! A Tapo C220 emulator for tests: HTTPS on loopback with a freshly made
//! self-signed certificate (modern, or legacy RSA-1024/SHA-1 with only
//! TLS 1.2 AES128-SHA, as old firmware), the three logins, the
//! encrypt_type 3 passthrough and TPAP frames, the control methods with
//! state, and fault injection. Written from the protocol notes; its
//! faithfulness is checked by pytapo (an independent client) in
//! `pytapo.rs`, not by our own client.
//!
//! It uses nuni's crypto primitives (hashes, CBC/CCM framing, the SPAKE2+
//! transcript) but plays the verifier's side of SPAKE2+ itself.

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use base64::Engine as _;
use base64::engine::general_purpose::STANDARD as B64;
use bytes::Bytes;
use http_body_util::{BodyExt, Full};
use hyper::{Request, Response};
use hyper_util::rt::TokioIo;
use nuni::camera::crypto::{self, SecureKeys, TpapKeys};
use openssl::ssl::{SslAcceptor, SslMethod, SslVersion};
use p256::{ProjectivePoint, Scalar};
use serde_json::{Value, json};
use tokio::time::Instant;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Login {
    Tpap,
    Secure,
    Legacy,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tls {
    Modern,
    /// TLS 1.2 only, `AES128-SHA` only, RSA-1024 certificate signed with SHA-1.
    Legacy,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Expiry {
    /// `{"error_code":-40401}` in plain JSON.
    Code,
    /// HTTP 401, as C220 fw 1.4.4 does.
    Http401,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Extra {
    None,
    Sha1,
    Crypt5,
}

#[derive(Debug, Clone)]
pub struct Config {
    pub login: Login,
    pub password: String,
    /// Secure login: the camera stores the MD5 rather than the SHA-256 hash.
    pub md5_hash: bool,
    pub extra: Extra,
    pub tls: Tls,
    pub session_ttl: Option<Duration>,
    pub expiry: Expiry,
    /// Failed logins before the camera blocks logins.
    pub lockout_after: u32,
    pub lockout_secs: u64,
    /// TPAP: 1 = the username is SHA256HEX("admin") (announced in discover).
    pub user_hash_type: u8,
    /// TPAP: the camera stores SHA256HEX(password) as the passcode rather
    /// than md5hex_lower(password), so clients must try their second form.
    pub sha256_passcode: bool,
    /// TPAP: refuse the first pake_share after a session ended (C200 fw
    /// 1.4.6), accepting the next.
    pub refuse_first_share_after_expiry: bool,
    /// Third-Party Compatibility off in the Tapo app: every login is
    /// refused with -40211.
    pub third_party_off: bool,
}

impl Config {
    pub fn new(login: Login, password: &str) -> Config {
        Config {
            login,
            password: password.into(),
            md5_hash: false,
            extra: Extra::None,
            tls: Tls::Modern,
            session_ttl: None,
            expiry: Expiry::Code,
            lockout_after: 10,
            lockout_secs: 1800,
            user_hash_type: 0,
            sha256_passcode: false,
            refuse_first_share_after_expiry: false,
            third_party_off: false,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Call {
    pub method: String,
    pub params: Value,
    pub error_code: i64,
}

pub const PAN_LIMIT: f64 = 170.0;
pub const TILT_LIMIT: f64 = 35.0;

pub type Preset = (String, String, f64, f64);

#[derive(Debug, Default)]
pub struct Device {
    pub pan: f64,
    pub tilt: f64,
    pub lens_mask: bool,
    pub led: bool,
    /// (id, name, pan, tilt).
    pub presets: Vec<Preset>,
    next_preset: u32,
    /// Control calls in order, with the code each got.
    pub calls: Vec<Call>,
    /// Every login-phase POST to `/`.
    pub login_requests: u32,
    pub successful_logins: u32,
    failed_logins: u32,
    blocked_until: Option<Instant>,
    /// Per-method forced error codes (for faults the state cannot produce).
    pub faults: HashMap<String, i64>,
    pub delay: Duration,
    challenges: HashMap<String, String>,
    pake: Option<Pake>,
    sessions: HashMap<String, Session>,
    just_expired: bool,
}

#[derive(Debug)]
struct Pake {
    w0: Scalar,
    l: ProjectivePoint,
    y: Scalar,
    y_share: ProjectivePoint,
    user_random: Vec<u8>,
    dev_random: Vec<u8>,
}

#[derive(Debug)]
struct Session {
    kind: Login,
    created: Instant,
    next_seq: u32,
    secure: Option<SecureKeys>,
    tpap: Option<TpapKeys>,
}

pub struct Emulator {
    pub addr: SocketAddr,
    pub device: Arc<Mutex<Device>>,
    task: tokio::task::JoinHandle<()>,
}

impl Drop for Emulator {
    fn drop(&mut self) {
        self.task.abort();
    }
}

fn acceptor(tls: Tls) -> SslAcceptor {
    use openssl::{asn1::Asn1Time, hash::MessageDigest, pkey::PKey, rsa::Rsa, x509};
    let (bits, md) = match tls {
        Tls::Modern => (2048, MessageDigest::sha256()),
        Tls::Legacy => (1024, MessageDigest::sha1()),
    };
    let key = PKey::from_rsa(Rsa::generate(bits).unwrap()).unwrap();
    let mut name = x509::X509NameBuilder::new().unwrap();
    name.append_entry_by_text("CN", "C220").unwrap();
    let name = name.build();
    let mut cert = x509::X509Builder::new().unwrap();
    cert.set_version(2).unwrap();
    cert.set_subject_name(&name).unwrap();
    cert.set_issuer_name(&name).unwrap();
    cert.set_pubkey(&key).unwrap();
    cert.set_not_before(&Asn1Time::days_from_now(0).unwrap())
        .unwrap();
    cert.set_not_after(&Asn1Time::days_from_now(3650).unwrap())
        .unwrap();
    cert.sign(&key, md).unwrap();
    let cert = cert.build();
    let mut b = SslAcceptor::mozilla_intermediate_v5(SslMethod::tls_server()).unwrap();
    if tls == Tls::Legacy {
        b.set_cipher_list("AES128-SHA:@SECLEVEL=0").unwrap();
        b.set_max_proto_version(Some(SslVersion::TLS1_2)).unwrap();
        b.set_security_level(0);
    }
    b.set_private_key(&key).unwrap();
    b.set_certificate(&cert).unwrap();
    b.build()
}

impl Emulator {
    pub async fn start(cfg: Config) -> Emulator {
        Self::start_on(cfg, 0).await
    }

    /// On a given loopback port (0: any), e.g. to bring a camera "back".
    pub async fn start_on(cfg: Config, port: u16) -> Emulator {
        let device = Arc::new(Mutex::new(Device {
            led: true,
            next_preset: 1,
            ..Device::default()
        }));
        Self::start_with(cfg, port, device).await
    }

    /// The same camera back on the network (its sessions, presets and
    /// position kept, as after a network outage rather than a reboot).
    pub async fn start_with(cfg: Config, port: u16, device: Arc<Mutex<Device>>) -> Emulator {
        let listener = tokio::net::TcpListener::bind(("127.0.0.1", port))
            .await
            .unwrap();
        let addr = listener.local_addr().unwrap();
        let acceptor = Arc::new(acceptor(cfg.tls));
        let d = device.clone();
        let task = serve_tls(
            listener,
            acceptor,
            Arc::new(move |req| Box::pin(handle(d.clone(), cfg.clone(), req))),
        );
        Emulator { addr, device, task }
    }

    pub fn port(&self) -> u16 {
        self.addr.port()
    }

    pub fn dev(&self) -> std::sync::MutexGuard<'_, Device> {
        self.device.lock().unwrap()
    }

    /// Ends every session now (the next request gets the expiry answer).
    pub fn expire_sessions(&self) {
        let mut d = self.dev();
        d.sessions.clear();
        d.just_expired = true;
    }

    /// Blocks logins as after too many failed attempts elsewhere (another
    /// app, an earlier misconfigured client).
    pub fn block_logins(&self, secs: u64) {
        self.dev().blocked_until = Some(Instant::now() + Duration::from_secs(secs));
    }
}

type Resp = Response<Full<Bytes>>;

type Handler = Arc<
    dyn Fn(
            Request<hyper::body::Incoming>,
        ) -> std::pin::Pin<
            Box<dyn std::future::Future<Output = Result<Resp, std::convert::Infallible>> + Send>,
        > + Send
        + Sync,
>;

/// Accepts TLS connections on `listener` and serves HTTP/1.1 on each with
/// `handler`, until the task is aborted.
fn serve_tls(
    listener: tokio::net::TcpListener,
    acceptor: Arc<SslAcceptor>,
    handler: Handler,
) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        loop {
            let Ok((tcp, _)) = listener.accept().await else {
                return;
            };
            let (acceptor, handler) = (acceptor.clone(), handler.clone());
            tokio::spawn(async move {
                let Ok(ssl) = openssl::ssl::Ssl::new(acceptor.context()) else {
                    return;
                };
                let Ok(mut tls) = tokio_openssl::SslStream::new(ssl, tcp) else {
                    return;
                };
                if std::pin::Pin::new(&mut tls).accept().await.is_err() {
                    return;
                }
                let svc = hyper::service::service_fn(move |req| handler(req));
                let _ = hyper::server::conn::http1::Builder::new()
                    .serve_connection(TokioIo::new(tls), svc)
                    .await;
            });
        }
    })
}

fn reply(status: u16, content_type: &str, body: Vec<u8>) -> Resp {
    Response::builder()
        .status(status)
        .header("Content-Type", content_type)
        .body(Full::new(Bytes::from(body)))
        .unwrap()
}

fn json_reply(status: u16, v: &Value) -> Resp {
    reply(
        status,
        "application/json; charset=UTF-8",
        v.to_string().into_bytes(),
    )
}

async fn handle(
    device: Arc<Mutex<Device>>,
    cfg: Config,
    req: Request<hyper::body::Incoming>,
) -> Result<Resp, std::convert::Infallible> {
    let path = req.uri().path().to_string();
    let header = |k: &str| {
        req.headers()
            .get(k)
            .and_then(|v| v.to_str().ok())
            .map(str::to_string)
    };
    let (seq, tag) = (header("Seq"), header("Tapo_tag"));
    let body = match req.into_body().collect().await {
        Ok(b) => b.to_bytes(),
        Err(_) => return Ok(reply(400, "text/plain", b"bad body".to_vec())),
    };
    let delay = device.lock().unwrap().delay;
    if !delay.is_zero() {
        tokio::time::sleep(delay).await;
    }
    let mut dev = device.lock().unwrap();
    let resp = if path == "/" {
        match serde_json::from_slice::<Value>(&body) {
            Ok(v) => json_reply(200, &dev.login(&cfg, &v)),
            Err(_) => json_reply(200, &json!({"error_code": -40210})),
        }
    } else if let Some(stok) = path
        .strip_prefix("/stok=")
        .and_then(|p| p.strip_suffix("/ds"))
    {
        dev.ds(&cfg, stok, seq, tag, &body)
    } else {
        reply(404, "text/plain", b"not found".to_vec())
    };
    Ok(resp)
}

fn random_hex(n: usize) -> String {
    crypto::hex_upper(&crypto::random(n).unwrap())
}

impl Device {
    fn blocked(&mut self) -> Option<Value> {
        let until = self.blocked_until?;
        let now = Instant::now();
        if until <= now {
            self.blocked_until = None;
            self.failed_logins = 0;
            return None;
        }
        Some(
            json!({"error_code": -40401, "result": {"data": {"code": -40404,
            "sec_left": (until - now).as_secs().max(1), "time": 10, "max_time": 10}}}),
        )
    }

    fn login_failed(&mut self, cfg: &Config) {
        self.failed_logins += 1;
        if self.failed_logins >= cfg.lockout_after {
            self.blocked_until = Some(Instant::now() + Duration::from_secs(cfg.lockout_secs));
        }
    }

    fn new_session(
        &mut self,
        kind: Login,
        secure: Option<SecureKeys>,
        tpap: Option<TpapKeys>,
    ) -> (String, u32) {
        let stok = random_hex(16).to_ascii_lowercase();
        let start =
            1 + (u32::from_be_bytes(crypto::random(4).unwrap().try_into().unwrap()) % 65535);
        self.sessions.insert(
            stok.clone(),
            Session {
                kind,
                created: Instant::now(),
                next_seq: start,
                secure,
                tpap,
            },
        );
        self.failed_logins = 0;
        self.successful_logins += 1;
        (stok, start)
    }

    fn login(&mut self, cfg: &Config, v: &Value) -> Value {
        if v["method"] != "login" {
            return json!({"error_code": -40210});
        }
        self.login_requests += 1;
        if let Some(b) = self.blocked() {
            return b;
        }
        if cfg.third_party_off {
            return json!({"error_code": -40211});
        }
        let p = &v["params"];
        let hash = if cfg.md5_hash {
            crypto::md5_hex(&cfg.password)
        } else {
            crypto::sha256_hex(&cfg.password)
        };
        match (cfg.login, p["sub_method"].as_str()) {
            (Login::Tpap, Some("discover")) => {
                return json!({"error_code": 0, "result": {"tpap": {"pake": [2], "user_hash_type": cfg.user_hash_type, "port": 443, "tls": 1}}});
            }
            (Login::Secure, Some("discover")) => {
                return json!({"error_code": -40413, "result": {"data": {"code": -40413,
                    "encrypt_type": ["3"], "key": "MFwwDQYJKoZIhvcNAQEBBQADSwAwSAJBA", "nonce": random_hex(8)}}});
            }
            (Login::Legacy, Some("discover")) => return json!({"error_code": -40106}),
            (Login::Tpap, Some("pake_register")) => return self.pake_register(cfg, p),
            (Login::Tpap, Some("pake_share")) => return self.pake_share(cfg, p),
            (_, Some(_)) => return json!({"error_code": -40210}),
            _ => {}
        }
        let user_ok = p["username"] == "admin";
        if p["encrypt_type"] == "3" {
            let Some(cnonce) = p["cnonce"].as_str() else {
                return json!({"error_code": -40210});
            };
            match cfg.login {
                Login::Tpap => return json!({"error_code": -40211}),
                Login::Legacy => {
                    return json!({"error_code": -40401, "result": {"data": {"code": -40401,
                        "encrypt_type": ["1", "2"], "key": "MFww", "nonce": random_hex(8)}}});
                }
                Login::Secure => {}
            }
            if !user_ok {
                self.login_failed(cfg);
                return json!({"error_code": -40401, "result": {"data": {"code": -40411}}});
            }
            if let Some(digest) = p["digest_passwd"].as_str() {
                let Some(nonce) = self.challenges.remove(cnonce) else {
                    return json!({"error_code": -40413, "result": {"data": {"code": -40401}}});
                };
                if digest != crypto::digest_passwd(cnonce, &hash, &nonce) {
                    self.login_failed(cfg);
                    return json!({"error_code": -40413, "result": {"data": {"code": -40401,
                        "encrypt_type": ["3"], "nonce": random_hex(8), "device_confirm": "",
                        "time": self.failed_logins, "max_time": 10}}});
                }
                let keys = SecureKeys::derive(cnonce, &hash, &nonce);
                let (stok, start_seq) = self.new_session(Login::Secure, Some(keys), None);
                return json!({"error_code": 0, "result": {"stok": stok, "user_group": "root", "start_seq": start_seq}});
            }
            let nonce = random_hex(8);
            self.challenges.insert(cnonce.to_string(), nonce.clone());
            return json!({"error_code": -40413, "result": {"data": {"code": -40401,
                "encrypt_type": ["3"], "key": "MFwwDQYJKoZIhvcNAQEBBQADSwAwSAJBA", "nonce": nonce,
                "device_confirm": crypto::device_confirm(cnonce, &hash, &nonce),
                "time": self.failed_logins, "max_time": 10}}});
        }
        if p["hashed"] == true {
            if cfg.login != Login::Legacy {
                return json!({"error_code": -40211});
            }
            if !user_ok {
                self.login_failed(cfg);
                return json!({"error_code": -40401, "result": {"data": {"code": -40411}}});
            }
            if p["password"].as_str() != Some(&crypto::md5_hex(&cfg.password)) {
                self.login_failed(cfg);
                return json!({"error_code": -40401, "result": {"data": {"code": -40401}}});
            }
            let (stok, _) = self.new_session(Login::Legacy, None, None);
            return json!({"error_code": 0, "result": {"stok": stok, "user_group": "root"}});
        }
        json!({"error_code": -40210})
    }

    fn credential(cfg: &Config) -> (String, Option<Value>) {
        let passcode = if cfg.sha256_passcode {
            crypto::sha256_hex(&cfg.password)
        } else {
            crypto::hex_lower(&<md5::Md5 as sha2::Digest>::digest(cfg.password.as_bytes()))
        };
        match cfg.extra {
            Extra::None => (passcode, None),
            Extra::Sha1 => {
                let e = json!({"type": "password_shadow", "params": {"passwd_id": 2}});
                (
                    crypto::tpap_credential(&passcode, Some(&e)).unwrap(),
                    Some(e),
                )
            }
            Extra::Crypt5 => {
                let e = json!({"type": "password_shadow", "params": {"passwd_id": 5, "passwd_prefix": "$5$rounds=1000$n4Ks0wZd"}});
                (
                    crypto::tpap_credential(&passcode, Some(&e)).unwrap(),
                    Some(e),
                )
            }
        }
    }

    fn pake_register(&mut self, cfg: &Config, p: &Value) -> Value {
        let user = if cfg.user_hash_type == 1 {
            crypto::sha256_hex("admin")
        } else {
            crypto::hex_lower(&<md5::Md5 as sha2::Digest>::digest(b"admin"))
        };
        if p["username"] != user {
            self.login_failed(cfg);
            return json!({"error_code": -40401, "result": {"data": {"code": -40411}}});
        }
        let Some(user_random) = p["user_random"].as_str().and_then(|s| B64.decode(s).ok()) else {
            return json!({"error_code": -40210});
        };
        let (credential, extra) = Self::credential(cfg);
        let salt = crypto::random(16).unwrap();
        let iterations = 1000;
        let (w0, w1) = crypto::tpap_w(&credential, &salt, iterations);
        let y = crypto::random_scalar().unwrap();
        let y_share = ProjectivePoint::GENERATOR * y + crypto::spake_n() * w0;
        let dev_random = crypto::random(32).unwrap();
        let mut result = json!({"dev_salt": B64.encode(&salt), "iterations": iterations,
            "dev_share": B64.encode(crypto::encode(&y_share)), "dev_random": B64.encode(&dev_random),
            "cipher_suites": 1});
        if let Some(e) = extra {
            result["extra_crypt"] = e;
        }
        self.pake = Some(Pake {
            w0,
            l: ProjectivePoint::GENERATOR * w1,
            y,
            y_share,
            user_random,
            dev_random,
        });
        json!({"error_code": 0, "result": result})
    }

    fn pake_share(&mut self, cfg: &Config, p: &Value) -> Value {
        // One share per registration, as a verifier must.
        let Some(pk) = self.pake.take() else {
            return json!({"error_code": -40401});
        };
        let x = p["user_share"]
            .as_str()
            .and_then(|s| B64.decode(s).ok())
            .and_then(|b| crypto::point(&b).ok());
        let Some(x) = x else {
            return json!({"error_code": -40401});
        };
        let z = (x - crypto::spake_m() * pk.w0) * pk.y;
        let v = pk.l * pk.y;
        let keys = crypto::pake_keys(
            &pk.user_random,
            &pk.dev_random,
            &x,
            &pk.y_share,
            &z,
            &v,
            &pk.w0,
        );
        if cfg.refuse_first_share_after_expiry && std::mem::take(&mut self.just_expired) {
            return json!({"error_code": -40401});
        }
        let confirm = p["user_confirm"].as_str().and_then(|s| B64.decode(s).ok());
        if confirm.as_deref() != Some(keys.user_confirm.as_slice()) {
            self.login_failed(cfg);
            return json!({"error_code": -40401});
        }
        let (stok, start_seq) = self.new_session(Login::Tpap, None, Some(keys.session));
        json!({"error_code": 0, "result": {"dev_confirm": B64.encode(&keys.dev_confirm),
            "stok": stok, "start_seq": start_seq, "expired": 3600}})
    }

    fn expired(&self, cfg: &Config) -> Resp {
        match cfg.expiry {
            Expiry::Code => json_reply(200, &json!({"error_code": -40401})),
            Expiry::Http401 => reply(401, "text/html", b"<html>401</html>".to_vec()),
        }
    }

    fn ds(
        &mut self,
        cfg: &Config,
        stok: &str,
        seq: Option<String>,
        tag: Option<String>,
        body: &[u8],
    ) -> Resp {
        let live = self
            .sessions
            .get(stok)
            .is_some_and(|s| cfg.session_ttl.is_none_or(|ttl| s.created.elapsed() < ttl));
        if !live {
            self.sessions.remove(stok);
            return self.expired(cfg);
        }
        let kind = self.sessions[stok].kind;
        match kind {
            Login::Legacy => match serde_json::from_slice::<Value>(body) {
                Ok(v) => json_reply(200, &self.dispatch(&v)),
                Err(_) => json_reply(200, &json!({"error_code": -40210})),
            },
            Login::Secure => {
                let s = &self.sessions[stok];
                let keys = s.secure.clone().unwrap();
                let Some(seq) = seq.and_then(|s| s.parse::<u32>().ok()) else {
                    return json_reply(200, &json!({"error_code": -40210}));
                };
                if tag.as_deref() != Some(&keys.tag(body, seq)) {
                    return json_reply(
                        500,
                        &json!({"error_code": -1, "msg": "Check tapo tag failed"}),
                    );
                }
                if seq < s.next_seq {
                    let bad = json!({"result": {"responses": [{"msg": "Http seq illegaly", "error_code": -1}]}, "error_code": -1});
                    let sealed = keys.seal(bad.to_string().as_bytes());
                    return json_reply(
                        500,
                        &json!({"error_code": -1, "result": {"response": sealed}}),
                    );
                }
                self.sessions.get_mut(stok).unwrap().next_seq = seq + 1;
                let env: Value = serde_json::from_slice(body).unwrap_or(Value::Null);
                let inner = env["params"]["request"]
                    .as_str()
                    .and_then(|r| keys.open(r))
                    .and_then(|p| serde_json::from_slice::<Value>(&p).ok());
                let Some(inner) = inner else {
                    return json_reply(200, &json!({"error_code": -40210}));
                };
                let answer = self.dispatch(&inner);
                if inner["method"] == "multipleRequest" {
                    json_reply(
                        200,
                        &json!({"error_code": 0, "seq": seq,
                        "result": {"response": keys.seal(answer.to_string().as_bytes())}}),
                    )
                } else {
                    // Cameras answer single-method requests in plain JSON.
                    json_reply(200, &answer)
                }
            }
            Login::Tpap => {
                let s = &self.sessions[stok];
                let keys = s.tpap.clone().unwrap();
                let Some((seq, plain)) = keys.open(body) else {
                    return json_reply(200, &json!({"error_code": -40421}));
                };
                if seq < s.next_seq {
                    return json_reply(200, &json!({"error_code": -40421}));
                }
                self.sessions.get_mut(stok).unwrap().next_seq = seq + 1;
                let inner: Value = serde_json::from_slice(&plain).unwrap_or(Value::Null);
                let answer = if inner["method"] == "multipleRequest" {
                    self.dispatch(&inner)
                } else {
                    json!({"error_code": -40210})
                };
                reply(
                    200,
                    "application/octet-stream",
                    keys.seal(seq, answer.to_string().as_bytes()),
                )
            }
        }
    }

    fn dispatch(&mut self, v: &Value) -> Value {
        match v["method"].as_str() {
            Some("multipleRequest") => {
                let responses: Vec<Value> = v["params"]["requests"]
                    .as_array()
                    .map(|a| a.iter().map(|r| self.sub(r)).collect())
                    .unwrap_or_default();
                json!({"error_code": 0, "result": {"responses": responses}})
            }
            Some("get") if v["motor"]["name"][0] == "capability" => {
                json!({"error_code": 0, "motor": {"capability": {"x_coord_min": "-170", "x_coord_max": "170",
                    "y_coord_min": "-35", "y_coord_max": "35", "x_max_speed": "9", "y_max_speed": "9",
                    "simultaneous": "disabled", "preset": "enabled", "calibrate": "enabled", "lens_mask_no_moving": "1"}}})
            }
            Some("do") if v["motor"]["move"].is_object() => {
                let c = self.motor_move(&v["motor"]["move"]);
                self.record("motorMove", &v["motor"], c);
                json!({"error_code": c})
            }
            _ => json!({"error_code": -40210}),
        }
    }

    fn record(&mut self, method: &str, params: &Value, error_code: i64) {
        self.calls.push(Call {
            method: method.into(),
            params: params.clone(),
            error_code,
        });
    }

    fn sub(&mut self, r: &Value) -> Value {
        let method = r["method"].as_str().unwrap_or("").to_string();
        let p = &r["params"];
        let (code, result) = match self.faults.get(&method) {
            Some(c) => (*c, None),
            None => self.method(&method, p),
        };
        self.record(&method, p, code);
        let mut out = json!({"method": method, "error_code": code});
        if code == 0 {
            out["result"] = result.unwrap_or_else(|| json!({}));
        }
        out
    }

    fn motor_move(&mut self, m: &Value) -> i64 {
        if self.lens_mask {
            return -64324;
        }
        let num = |k: &str| m[k].as_str().and_then(|s| s.parse::<f64>().ok());
        let (Some(x), Some(y)) = (num("x_coord"), num("y_coord")) else {
            return -40106;
        };
        self.nudge(x, y)
    }

    fn nudge(&mut self, x: f64, y: f64) -> i64 {
        let (pan, tilt) = (self.pan + x, self.tilt + y);
        let at_limit = (x != 0.0 && self.pan.abs() >= PAN_LIMIT && pan.abs() > PAN_LIMIT)
            || (y != 0.0 && self.tilt.abs() >= TILT_LIMIT && tilt.abs() > TILT_LIMIT);
        self.pan = pan.clamp(-PAN_LIMIT, PAN_LIMIT);
        self.tilt = tilt.clamp(-TILT_LIMIT, TILT_LIMIT);
        if at_limit { -64304 } else { 0 }
    }

    fn method(&mut self, method: &str, p: &Value) -> (i64, Option<Value>) {
        let on = |v: &Value| v.as_str() == Some("on");
        match method {
            "getDeviceInfo" => (
                0,
                Some(json!({"device_info": {"basic_info": {
                "device_type": "SMART.IPCAMERA", "device_model": "C220", "device_name": "C220",
                "device_info": "C220 1.0 IPC", "hw_version": "1.0", "sw_version": "1.2.5 Build 241224 Rel.40956n",
                "device_alias": "Bedroom", "features": 3, "mac": "7C-F1-7E-00-00-01", "dev_id": "0".repeat(40),
                "oem_id": "0", "hw_id": "0", "is_cal": true, "region": "EU", "manufacturer_name": "TP-LINK",
                "no_rtsp_constrain": 1}}})),
            ),
            "motorMove" => (self.motor_move(&p["motor"]["move"]), None),
            "relativeMove" => {
                if self.lens_mask {
                    return (-64324, None);
                }
                let Some(d) = p["motor"]["movestep"]["direction"]
                    .as_str()
                    .and_then(|s| s.parse::<f64>().ok())
                else {
                    return (-40106, None);
                };
                let r = d.to_radians();
                (
                    self.nudge((15.0 * r.cos()).round(), (15.0 * r.sin()).round()),
                    None,
                )
            }
            "manualCalibrate" => {
                self.pan = 0.0;
                self.tilt = 0.0;
                (0, None)
            }
            "cruiseStop" => (0, None),
            "getPresetConfig" => {
                let col =
                    |f: &dyn Fn(&Preset) -> String| self.presets.iter().map(f).collect::<Vec<_>>();
                (
                    0,
                    Some(json!({"preset": {"preset": {
                    "id": col(&|p| p.0.clone()), "name": col(&|p| p.1.clone()),
                    "position_pan": col(&|p| format!("{:.6}", p.2 / 180.0)),
                    "position_tilt": col(&|p| format!("{:.6}", p.3 / 180.0)),
                    "position_zoom": [], "read_only": col(&|_| "0".to_string())}}})),
                )
            }
            "motorMoveToPreset" => {
                if self.lens_mask {
                    return (-64324, None);
                }
                let id = p["preset"]["goto_preset"]["id"].as_str().unwrap_or("");
                match self.presets.iter().find(|x| x.0 == id) {
                    Some(x) => {
                        (self.pan, self.tilt) = (x.2, x.3);
                        (0, None)
                    }
                    None => (-64302, None),
                }
            }
            "addMotorPostion" => {
                let name = p["preset"]["set_preset"]["name"]
                    .as_str()
                    .unwrap_or("")
                    .to_string();
                if self.presets.len() >= 8 {
                    return (-64306, None);
                }
                let id = self.next_preset.to_string();
                self.next_preset += 1;
                self.presets.push((id, name, self.pan, self.tilt));
                (0, None)
            }
            "deletePreset" => {
                let ids: Vec<String> = p["preset"]["remove_preset"]["id"]
                    .as_array()
                    .map(|a| {
                        a.iter()
                            .filter_map(|v| v.as_str().map(str::to_string))
                            .collect()
                    })
                    .unwrap_or_default();
                if ids
                    .iter()
                    .any(|id| !self.presets.iter().any(|x| &x.0 == id))
                {
                    return (-64302, None);
                }
                self.presets.retain(|x| !ids.contains(&x.0));
                (0, None)
            }
            "getLensMaskConfig" => (
                0,
                Some(json!({"lens_mask": {"lens_mask_info": {
                "enabled": if self.lens_mask { "on" } else { "off" }}}})),
            ),
            "setLensMaskConfig" => {
                self.lens_mask = on(&p["lens_mask"]["lens_mask_info"]["enabled"]);
                (0, None)
            }
            "getLedStatus" => (
                0,
                Some(json!({"led": {"config": {"enabled": if self.led { "on" } else { "off" }}}})),
            ),
            "setLedStatus" => {
                self.led = on(&p["led"]["config"]["enabled"]);
                (0, None)
            }
            _ => (-40210, None),
        }
    }
}

/// A camera that answers each request with whatever `reply(path, n)` says
/// (`n` counts requests from 0), over the same TLS as the emulator: what
/// a broken or hostile device on the LAN could send.
pub struct Scripted {
    addr: std::net::SocketAddr,
    task: tokio::task::JoinHandle<()>,
}

pub type Replies = Arc<dyn Fn(&str, usize) -> (u16, Vec<u8>) + Send + Sync>;

impl Scripted {
    pub async fn start(reply: Replies) -> Scripted {
        let listener = tokio::net::TcpListener::bind(("127.0.0.1", 0))
            .await
            .unwrap();
        let addr = listener.local_addr().unwrap();
        // One key for every case: RSA generation is the slow part.
        static ACCEPTOR: std::sync::OnceLock<Arc<SslAcceptor>> = std::sync::OnceLock::new();
        let acceptor = ACCEPTOR
            .get_or_init(|| Arc::new(acceptor(Tls::Modern)))
            .clone();
        let count = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let task = serve_tls(
            listener,
            acceptor,
            Arc::new(move |req: Request<hyper::body::Incoming>| {
                let (reply, count) = (reply.clone(), count.clone());
                Box::pin(async move {
                    let path = req.uri().path().to_string();
                    let _ = req.into_body().collect().await;
                    let n = count.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let (status, body) = reply(&path, n);
                    Ok(reply_raw(status, body))
                })
            }),
        );
        Scripted { addr, task }
    }

    pub fn port(&self) -> u16 {
        self.addr.port()
    }
}

impl Drop for Scripted {
    fn drop(&mut self) {
        self.task.abort();
    }
}

fn reply_raw(status: u16, body: Vec<u8>) -> Resp {
    Response::builder()
        .status(status)
        .header("Content-Type", "application/json; charset=UTF-8")
        .body(Full::new(Bytes::from(body)))
        .unwrap_or_else(|_| reply(500, "text/plain", Vec::new()))
}
