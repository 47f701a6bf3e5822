//! `nuni setup` over HTTP, as its page calls it: the one-time code, the
//! camera found by WS-Discovery, logged into on the Tapo emulator and its
//! substream opened on the RTSP test server (video and sound), each bad
//! answer refused in words with the field to change, and the files
//! written so that `nuni check-config` passes with the secrets as systemd
//! hands them over; then a second run that changes the room alone.

use crate::common;
use crate::onvif_emu::OnvifEmulator;
use crate::tapo_emu::{Config, Emulator, Login};
use crate::wsd_emu::Responder;
use serde_json::{Value, json};
use std::io::BufRead as _;
use std::os::unix::fs::PermissionsExt as _;
use std::path::Path;
use std::process::{Child, Stdio};

const TAPO_PW: &str = "cloud-Pass-123";
const CAM_USER: &str = "camuser";
const CAM_PW: &str = "cam-Pass-9";
const TOM_KEY: &str = "gznej3rKEVAvPUxu9vvNnqpmZpokzF";
const TOM_APP: &str = "azGDORePK8gMaC0QOYAMyEEuzJnyUi";

/// `nuni setup` on a free port under `root`, its start command writing
/// the configuration's path to `root/started`.
struct Setup {
    child: Child,
    base: String,
    code: String,
    http: reqwest::Client,
}

impl Setup {
    fn start(root: &Path) -> Setup {
        Setup::start_on(root, "127.0.0.1:0")
    }

    fn start_on(root: &Path, listen: &str) -> Setup {
        let started = format!("echo \"$NUNI_CONFIG\" > {}/started", root.display());
        Setup::start_with(root, listen, &["sh", "-c", &started])
    }

    /// With `start` as its start command.
    fn start_with(root: &Path, listen: &str, start: &[&str]) -> Setup {
        Setup::start_more(root, listen, start, |_| {})
    }

    /// `start_with`, `more` adding to its command line and environment.
    fn start_more(
        root: &Path,
        listen: &str,
        start: &[&str],
        more: impl FnOnce(&mut std::process::Command),
    ) -> Setup {
        let mut cmd = common::nuni();
        cmd.args([
            "setup",
            "--listen",
            listen,
            "--discover-from",
            "127.0.0.1",
            "--root",
        ])
        .arg(root);
        // Before the start command, which takes the rest of the line.
        more(&mut cmd);
        let mut child = cmd
            .arg("--start-command")
            .args(start)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let mut lines = std::io::BufReader::new(child.stdout.take().unwrap()).lines();
        let first = lines.next().unwrap().unwrap();
        let addr = first
            .strip_prefix("nuni setup: listening on ")
            .expect(&first)
            .to_owned();
        let second = lines.next().unwrap().unwrap();
        let code = second.rsplit(' ').next().unwrap().to_owned();
        assert_eq!(code.len(), 6, "{second}");
        std::thread::spawn(move || lines.for_each(drop));
        let port = addr.rsplit(':').next().unwrap();
        Setup {
            child,
            base: format!("http://127.0.0.1:{port}"),
            code,
            http: reqwest::Client::new(),
        }
    }

    async fn call(
        &self,
        method: &str,
        path: &str,
        code: Option<&str>,
        body: Option<Value>,
    ) -> (u16, Value) {
        let url = format!("{}{path}", self.base);
        let mut req = match method {
            "GET" => self.http.get(url),
            _ => self.http.post(url),
        };
        if let Some(c) = code {
            req = req.header("X-Nuni-Setup-Code", c);
        }
        if let Some(b) = body {
            req = req
                .header("Content-Type", "application/json")
                .body(b.to_string());
        }
        let r = req.send().await.unwrap();
        let status = r.status().as_u16();
        (
            status,
            serde_json::from_str(&r.text().await.unwrap()).unwrap_or(Value::Null),
        )
    }

    async fn ask(&self, method: &str, path: &str, body: Option<Value>) -> (u16, Value) {
        let code = self.code.clone();
        self.call(method, path, Some(&code), body).await
    }
}

impl Drop for Setup {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn mode(p: &Path) -> u32 {
    std::fs::metadata(p).unwrap().permissions().mode() & 0o777
}

/// `nuni check-config` on what setup wrote, with the secrets as the unit's
/// `LoadCredential=nuni:/etc/nuni/credentials` hands them over.
fn check_config(root: &Path) -> std::process::Output {
    let view = tempfile::tempdir().unwrap();
    for e in std::fs::read_dir(root.join("etc/nuni/credentials")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(
            e.path(),
            view.path()
                .join(format!("nuni_{}", e.file_name().to_string_lossy())),
        )
        .unwrap();
    }
    common::nuni()
        .arg("check-config")
        .arg(root.join("etc/nuni/config.toml"))
        .env("CREDENTIALS_DIRECTORY", view.path())
        .output()
        .unwrap()
}

fn camera(port: u16, rtsp: u16, password: &str, tapo: &str, stream: &str) -> Value {
    json!({
        "host": "127.0.0.1", "user": CAM_USER, "password": password, "tapo_password": tapo,
        "rtsp_port": rtsp, "control_port": port, "stream": stream,
    })
}

/// A Tapo C220 on the network: the emulator (secure login), its substream
/// with sound as the camera account, announced by WS-Discovery.
async fn a_camera() -> (Emulator, common::RtspServer, Responder) {
    let video = common::test_video("setup-h264.mp4", "libx264", 30);
    a_camera_showing(&video).await
}

/// `a_camera`, its substream `video`.
async fn a_camera_showing(video: &Path) -> (Emulator, common::RtspServer, Responder) {
    let emu = Emulator::start(Config::new(Login::Secure, TAPO_PW)).await;
    let rtsp = common::RtspServer::start_with_sound(video, Some((CAM_USER, CAM_PW)));
    let found = Responder::start(
        &format!("http://127.0.0.1:{}/onvif/device_service", emu.port()),
        "Mum's camera",
        "C220",
    );
    (emu, rtsp, found)
}

#[tokio::test(flavor = "multi_thread")]
async fn setup_finds_and_checks_the_camera_and_writes_what_the_service_reads() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let (emu, rtsp, _found) = a_camera().await;
    let setup = Setup::start(root);

    // The code: the display's own page shows it; nothing answers without it.
    let page = setup
        .http
        .get(&setup.base)
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(page.contains(&format!("const shown = \"{}\"", setup.code)));
    let (s, b) = setup.call("GET", "/api/setup/state", None, None).await;
    assert_eq!(s, 401, "{b}");
    assert_eq!(b["field"], "code");
    let wrong = if setup.code == "000000" {
        "111111"
    } else {
        "000000"
    };
    assert_eq!(
        setup
            .call("GET", "/api/setup/state", Some(wrong), None)
            .await
            .0,
        401
    );
    let (s, b) = setup.ask("GET", "/api/setup/state", None).await;
    assert_eq!(s, 200, "{b}");
    assert_eq!(
        b["current"]["camera_host"],
        Value::Null,
        "an empty /etc/nuni"
    );

    // Found by WS-Discovery.
    let (s, b) = setup.ask("GET", "/api/setup/cameras", None).await;
    assert_eq!(s, 200, "{b}");
    let cams = b["cameras"].as_array().unwrap();
    assert!(
        cams.iter().any(|c| c["host"] == "127.0.0.1"
            && c["name"] == "Mum's camera"
            && c["model"] == "C220"),
        "{cams:?}"
    );

    // Each wrong answer, in words, with the field to change.
    let refused = |b: &Value, field: &str, words: &str| {
        assert_eq!(b["field"], field, "{b}");
        assert!(b["error"].as_str().unwrap().contains(words), "{b}");
    };
    let (s, b) = setup
        .ask(
            "POST",
            "/api/setup/camera",
            Some(camera(emu.port(), rtsp.port, CAM_PW, "wrong", "")),
        )
        .await;
    assert_eq!(s, 422);
    refused(&b, "tapo_password", "refused the Tapo app password");
    let (s, b) = setup
        .ask(
            "POST",
            "/api/setup/camera",
            Some(camera(emu.port(), rtsp.port, "wrong", TAPO_PW, "")),
        )
        .await;
    assert_eq!(s, 422);
    refused(&b, "password", "camera account's user name or password");
    let (s, b) = setup
        .ask(
            "POST",
            "/api/setup/camera",
            Some(camera(emu.port(), rtsp.port, CAM_PW, TAPO_PW, "stream9")),
        )
        .await;
    assert_eq!(s, 422);
    refused(&b, "stream", "no stream at rtsp://127.0.0.1");
    let (s, b) = setup
        .ask(
            "POST",
            "/api/setup/camera",
            Some(camera(emu.port(), 1, CAM_PW, TAPO_PW, "")),
        )
        .await;
    assert_eq!(s, 422);
    refused(&b, "host", "does not answer RTSP");
    let (s, b) = setup
        .ask("POST", "/api/setup/room", Some(json!({"room": " "})))
        .await;
    assert_eq!(s, 422);
    refused(&b, "room", "room's name");
    // Nothing was written by any of them.
    assert!(!root.join("etc/nuni/config.toml").exists());
    assert!(!root.join("etc/nuni/credentials").exists());
    let (s, b) = setup.ask("POST", "/api/setup/finish", None).await;
    assert_eq!((s, &b["field"]), (409, &json!("camera")), "{b}");
    let (s, b) = setup.ask("POST", "/api/setup/look", None).await;
    assert_eq!(
        (s, &b["field"]),
        (409, &json!("camera")),
        "no picture before the camera: {b}"
    );

    // The right answers.
    let (s, seen) = setup
        .ask(
            "POST",
            "/api/setup/camera",
            Some(camera(emu.port(), rtsp.port, CAM_PW, TAPO_PW, "")),
        )
        .await;
    assert_eq!(s, 200, "{seen}");
    assert_eq!(seen["model"], "C220");
    assert_eq!(seen["control"], "tapo");
    assert_eq!(
        (
            seen["codec"].as_str(),
            seen["width"].as_u64(),
            seen["height"].as_u64()
        ),
        (Some("h264"), Some(640), Some(360))
    );
    assert_eq!(seen["audio"], "pcm_alaw 8000 Hz");
    assert_eq!(seen["warnings"], json!([]));
    // The live picture: the substream through the pose model, a JPEG of
    // the camera's size; nobody in the test pattern, so no floor.
    let (s, b) = setup.ask("POST", "/api/setup/look", None).await;
    assert_eq!(s, 200, "{b}");
    let status = crate::common::until("the first picture", async || {
        let (_, v) = setup.ask("GET", "/api/setup/look", None).await;
        (v["frames"].as_u64() > Some(2)).then_some(v)
    })
    .await;
    assert_eq!(
        (status["persons"].as_u64(), status["footprints"].as_u64()),
        (Some(0), Some(0)),
        "{status}"
    );
    assert_eq!(status["problem"], Value::Null);
    let picture = setup
        .http
        .get(format!("{}/api/setup/look.jpg", setup.base))
        .header("X-Nuni-Setup-Code", &setup.code)
        .send()
        .await
        .unwrap();
    assert_eq!(picture.headers()["content-type"], "image/jpeg");
    assert_eq!(picture.headers()["cache-control"], "no-store");
    let img = image::load_from_memory(&picture.bytes().await.unwrap()).unwrap();
    assert_eq!((img.width(), img.height()), (640, 360));
    assert_eq!(
        setup.call("GET", "/api/setup/look.jpg", None, None).await.0,
        401,
        "the picture needs the code too"
    );
    let (s, _) = setup
        .ask(
            "POST",
            "/api/setup/room",
            Some(json!({"room": "Mum's room"})),
        )
        .await;
    assert_eq!(s, 200);
    // Nobody to call: not started.
    let (s, b) = setup.ask("POST", "/api/setup/finish", None).await;
    assert_eq!((s, &b["field"]), (409, &json!("contacts")), "{b}");
    assert!(!root.join("etc/nuni/config.toml").exists());
    let mut pushover = json!({"person": "Tom", "channel": "pushover",
        "key": "gznej3rKEVAvPUxu9vvNnqpmZpokzF", "secret": "azGDORePK8gMaC0QOYAMyEEuzJnyUi", "wait_s": 300});
    let (s, b) = setup
        .ask(
            "POST",
            "/api/setup/contacts",
            Some(json!({"contacts": [
                {"person": "Maria", "channel": "ntfy", "address": "maria-nuni-7f3k"},
                pushover.take(),
            ]})),
        )
        .await;
    assert_eq!(s, 200, "{b}");
    let (s, done) = setup.ask("POST", "/api/setup/finish", None).await;
    assert_eq!(s, 200, "{done}");

    // What the service reads: the file, its secrets (root's alone), checked
    // by check-config as systemd hands the secrets over; the service started.
    let config = root.join("etc/nuni/config.toml");
    assert_eq!(done["config"], config.to_str().unwrap());
    let text = std::fs::read_to_string(&config).unwrap();
    assert!(text.contains(&format!(
        "url = \"rtsp://{CAM_USER}@127.0.0.1:{}/stream2\"",
        rtsp.port
    )));
    assert!(text.contains("room = \"Mum's room\""));
    assert!(
        text.contains("# Caregiver webhooks"),
        "the shipped comments are kept"
    );
    assert!(
        !text.contains(CAM_PW) && !text.contains(TAPO_PW),
        "no secret in the file"
    );
    let creds = root.join("etc/nuni/credentials");
    assert_eq!(
        std::fs::read_to_string(creds.join("rtsp-password")).unwrap(),
        CAM_PW
    );
    assert_eq!(
        std::fs::read_to_string(creds.join("camera-password")).unwrap(),
        TAPO_PW
    );
    assert_eq!(
        (mode(&creds), mode(&creds.join("camera-password"))),
        (0o700, 0o600)
    );
    // The people who come, in order, each a step of the ladder; Tom's
    // Pushover token a secret beside the others.
    let cfg: toml::Value = toml::from_str(&text).unwrap();
    let hooks = cfg["alerts"]["webhook"].as_array().unwrap();
    assert_eq!(hooks[0]["name"].as_str(), Some("maria"));
    assert_eq!(
        hooks[0]["url"].as_str(),
        Some("https://ntfy.sh/maria-nuni-7f3k")
    );
    assert!(
        hooks[0]["reply_url"]
            .as_str()
            .unwrap()
            .starts_with("https://ntfy.sh/maria-nuni-7f3k-acks-")
    );
    assert_eq!(hooks[1]["kind"].as_str(), Some("pushover"));
    assert_eq!(
        hooks[1]["user"].as_str(),
        Some("gznej3rKEVAvPUxu9vvNnqpmZpokzF")
    );
    let ladder = cfg["alerts"]["ladder"].as_array().unwrap();
    assert_eq!(ladder.len(), 2);
    assert_eq!(
        ladder[1]["targets"].as_array().unwrap()[0].as_str(),
        Some("tom")
    );
    assert_eq!(ladder[1]["ack_within_s"].as_float(), Some(300.0));
    assert_eq!(
        std::fs::read_to_string(creds.join("webhook-tom")).unwrap(),
        "azGDORePK8gMaC0QOYAMyEEuzJnyUi"
    );
    assert!(
        !text.contains("azGDORePK8gMaC0QOYAMyEEuzJnyUi"),
        "no secret in the file"
    );
    let checked = check_config(root);
    assert!(
        checked.status.success(),
        "{}",
        String::from_utf8_lossy(&checked.stderr)
    );
    assert_eq!(
        std::fs::read_to_string(root.join("started"))
            .unwrap()
            .trim(),
        config.to_str().unwrap()
    );

    // The code is spent, and setup has ended: the page is gone (or, if
    // asked before the server stopped, says so).
    let after = setup
        .http
        .get(format!("{}/api/setup/state", setup.base))
        .header("X-Nuni-Setup-Code", &setup.code)
        .send()
        .await;
    assert!(
        after.as_ref().map_or(true, |r| r.status() == 410),
        "{after:?}"
    );
    let mut setup = setup;
    let status = setup.child.wait().unwrap();
    assert!(status.success());
}

#[tokio::test(flavor = "multi_thread")]
async fn a_second_run_changes_one_part_and_a_second_setup_at_once_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    // Set up before (over ONVIF, the camera account alone), then edited by hand.
    let onvif = OnvifEmulator::start(CAM_USER, CAM_PW, chrono::Duration::zero()).await;
    let video = common::test_video("setup-h264.mp4", "libx264", 30);
    let rtsp = common::RtspServer::start(&video, 0, Some((CAM_USER, CAM_PW)));
    let first = Setup::start(root);
    let (s, seen) = first
        .ask(
            "POST",
            "/api/setup/camera",
            Some(camera(onvif.addr.port(), rtsp.port, CAM_PW, "", "")),
        )
        .await;
    assert_eq!(s, 200, "{seen}");
    assert_eq!(seen["control"], "onvif");
    let warnings = seen["warnings"].to_string();
    assert!(
        warnings.contains("no privacy mode") && warnings.contains("no sound"),
        "{warnings}"
    );
    // A second setup while this one runs.
    let out = common::nuni()
        .args(["setup", "--listen", "127.0.0.1:0", "--root"])
        .arg(root)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("another nuni setup is running"));
    let maria =
        json!({"contacts": [{"person": "Maria", "channel": "ntfy", "address": "maria-nuni-7f3k"}]});
    assert_eq!(
        first
            .ask("POST", "/api/setup/contacts", Some(maria))
            .await
            .0,
        200
    );
    assert_eq!(first.ask("POST", "/api/setup/finish", None).await.0, 200);
    drop(first);
    let config = root.join("etc/nuni/config.toml");
    let edited = std::fs::read_to_string(&config)
        .unwrap()
        .replace("ask_s = 2.5", "# slower for Mum\nask_s = 3.5");
    std::fs::write(&config, &edited).unwrap();

    // Run again: it shows what is set, and a new room changes the room alone.
    let again = Setup::start(root);
    let (_, state) = again.ask("GET", "/api/setup/state", None).await;
    assert_eq!(state["current"]["camera_host"], "127.0.0.1");
    assert_eq!(state["current"]["camera_backend"], "onvif");
    assert_eq!(
        again
            .ask(
                "POST",
                "/api/setup/room",
                Some(json!({"room": "Dad's room"}))
            )
            .await
            .0,
        200
    );
    let (s, b) = again.ask("POST", "/api/setup/finish", None).await;
    assert_eq!(s, 200, "{b}");
    let after = std::fs::read_to_string(&config).unwrap();
    let changed: Vec<&str> = after
        .lines()
        .filter(|l| !edited.lines().any(|e| e == *l))
        .collect();
    assert_eq!(changed, ["room = \"Dad's room\""]);
    assert!(check_config(root).status.success());
}

#[tokio::test(flavor = "multi_thread")]
async fn a_camera_with_third_party_access_off_is_named_and_nothing_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let emu = Emulator::start(Config {
        third_party_off: true,
        ..Config::new(Login::Secure, TAPO_PW)
    })
    .await;
    let setup = Setup::start(dir.path());
    let (s, b) = setup
        .ask(
            "POST",
            "/api/setup/camera",
            Some(camera(emu.port(), 1, CAM_PW, TAPO_PW, "")),
        )
        .await;
    assert_eq!(s, 422, "{b}");
    assert_eq!(b["field"], "tapo_password", "{b}");
    assert!(
        b["error"]
            .as_str()
            .unwrap()
            .contains("Tapo Lab → Third-Party Compatibility"),
        "{b}"
    );
    // A camera nobody answers for: said so, not hung.
    let (s, b) = setup
        .ask("POST", "/api/setup/camera", Some(json!({"host": "127.0.0.1", "user": CAM_USER, "password": CAM_PW, "control_port": 1})))
        .await;
    assert_eq!((s, &b["field"]), (422, &json!("host")), "{b}");
    assert!(
        b["error"]
            .as_str()
            .unwrap()
            .contains("no camera answers ONVIF at 127.0.0.1"),
        "{b}"
    );
    // A stream path that carries sound and no picture: said so.
    let mute = common::RtspServer::start_sound_only(Some((CAM_USER, CAM_PW)));
    let ok = Emulator::start(Config::new(Login::Secure, TAPO_PW)).await;
    let (s, b) = setup
        .ask(
            "POST",
            "/api/setup/camera",
            Some(camera(ok.port(), mute.port, CAM_PW, TAPO_PW, "")),
        )
        .await;
    assert_eq!((s, &b["field"]), (422, &json!("stream")), "{b}");
    assert!(
        b["error"]
            .as_str()
            .unwrap()
            .ends_with("/stream2 sends no video"),
        "{b}"
    );
    assert!(!dir.path().join("etc/nuni/config.toml").exists());
}

/// This machine's address on its network (not loopback): where a phone
/// would open the page. The route's source address; nothing is sent.
fn lan_address() -> std::net::IpAddr {
    let s = std::net::UdpSocket::bind("0.0.0.0:0").unwrap();
    s.connect("192.0.2.1:9")
        .expect("no network route: the phone's view needs one");
    let ip = s.local_addr().unwrap().ip();
    assert!(!ip.is_loopback(), "{ip}");
    ip
}

#[tokio::test(flavor = "multi_thread")]
async fn the_setup_page_in_a_browser_takes_a_phone_from_the_code_to_a_started_service() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    // People standing in the picture (OpenCV's pedestrians), as the camera frames them.
    let media = tempfile::tempdir().unwrap();
    let street = common::camera_video(media.path(), "vtest-510.png", 90);
    let (emu, rtsp, _found) = a_camera_showing(&street).await;
    let ntfy = crate::ntfy::Ntfy::start();
    let n = ntfy.base.clone();
    // Started as systemd starts the service: the daemon runs in the
    // background once setup is done.
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/support/start_like_systemd.sh"
    );
    let root_s = root.to_str().unwrap();
    let setup = Setup::start_with(
        root,
        "0.0.0.0:0",
        &["sh", script, root_s, env!("CARGO_BIN_EXE_nuni")],
    );
    let _daemon = Started(root.join("daemon.pid"));
    let port = setup.base.rsplit(':').next().unwrap().to_owned();
    let (wd, display) = crate::webdriver::Driver::start().await;
    let open = |s: String, url: String| {
        let wd = &wd;
        async move {
            wd.cmd(
                reqwest::Method::POST,
                &format!("/session/{s}/url"),
                json!({ "url": url }),
            )
            .await;
        }
    };

    // The bedside display (the device itself) shows the code.
    open(display.clone(), format!("http://127.0.0.1:{port}/")).await;
    wd.until_contains(&display, "#code-value", &setup.code)
        .await;
    wd.until_contains(&display, "#current", "No camera is set yet")
        .await;
    wd.screenshot(&display, "setup-0-display.png").await;

    // A phone on the network does not see it, and must type it.
    let phone = wd
        .cmd(reqwest::Method::POST, "/session", json!({"capabilities": {"alwaysMatch": {"browserName": "chrome", "goog:chromeOptions": {
            "binary": "/usr/bin/chromium",
            "args": ["--headless", "--no-sandbox", "--disable-gpu", "--window-size=420,900",
                     format!("--user-data-dir={}", tempfile::tempdir().unwrap().keep().display())]}}}}))
        .await["sessionId"]
        .as_str()
        .unwrap()
        .to_owned();
    open(phone.clone(), format!("http://{}:{port}/", lan_address())).await;
    let shown = wd.element(&phone, "#code-value").await;
    assert_eq!(
        wd.text(&phone, &shown).await,
        "",
        "the code is not shown off the device"
    );
    wd.screenshot(&phone, "setup-1-code.png").await;
    wd.type_into(&phone, "#code", "000 000").await;
    wd.click(&phone, "#code-go").await;
    if setup.code != "000000" {
        wd.until_contains(&phone, "#code-error", "one-time code")
            .await;
    }
    wd.type_into(&phone, "#code", &setup.code).await;
    wd.click(&phone, "#code-go").await;
    wd.until_contains(&phone, "#current", "No camera is set yet")
        .await;
    // What the daemon needs: all here on this machine.
    let needs = wd
        .until_contains(&phone, "#need-pose", "loads, the shape nuni expects")
        .await;
    assert!(needs.starts_with('\u{2713}'), "{needs}");
    wd.until_contains(&phone, "#need-runtime", "loads").await;
    wd.screenshot(&phone, "setup-1-needs.png").await;

    // The camera, found and picked.
    wd.click(&phone, "#find").await;
    let pick = crate::common::until("the camera in the list", async || {
        let el = wd.find(&phone, "button.pick").await?;
        wd.text(&phone, &el)
            .await
            .contains("Mum's camera — C220 at 127.0.0.1")
            .then_some(el)
    })
    .await;
    wd.cmd(
        reqwest::Method::POST,
        &format!("/session/{phone}/element/{pick}/click"),
        json!({}),
    )
    .await;
    assert_eq!(wd.value(&phone, "#host").await, "127.0.0.1");
    wd.type_into(&phone, "#user", CAM_USER).await;
    wd.type_into(&phone, "#password", CAM_PW).await;
    wd.type_into(&phone, "#tapo_password", "not-it").await;
    wd.click(&phone, "details summary").await;
    wd.type_into(&phone, "#rtsp_port", &rtsp.port.to_string())
        .await;
    wd.type_into(&phone, "#control_port", &emu.port().to_string())
        .await;
    wd.screenshot(&phone, "setup-2-camera.png").await;
    wd.click(&phone, "#connect").await;
    wd.until_contains(&phone, "#camera-error", "refused the Tapo app password")
        .await;
    wd.screenshot(&phone, "setup-3-wrong-password.png").await;
    // What was typed is still there; only the wrong one is changed.
    assert_eq!(wd.value(&phone, "#user").await, CAM_USER);
    wd.type_into(&phone, "#tapo_password", TAPO_PW).await;
    wd.click(&phone, "#connect").await;
    let ok = wd
        .until_contains(&phone, "#camera-ok", "Connected: C220")
        .await;
    assert!(
        ok.contains("h264 640×360") && ok.contains("sound pcm_alaw 8000 Hz"),
        "{ok}"
    );
    wd.screenshot(&phone, "setup-4-connected.png").await;

    // The live picture, and the floor learned where the people stand.
    wd.click(&phone, "#look-go").await;
    let words = wd
        .until_contains(&phone, "#look-words", "The floor is learned at")
        .await;
    assert!(words.contains("people in view"), "{words}");
    let scroll =
        json!({"script": "document.getElementById('look-words').scrollIntoView()", "args": []});
    wd.cmd(
        reqwest::Method::POST,
        &format!("/session/{phone}/execute/sync"),
        scroll,
    )
    .await;
    wd.screenshot(&phone, "setup-4-floor.png").await;

    // The speaker and the microphone: a real person's "help" and "yes"
    // come through the camera's audio track while nuni listens.
    wd.click(&phone, "#hear-go").await;
    wd.until_contains(&phone, "#hear-words", "Listening").await;
    let mut rtsp = rtsp;
    rtsp.play(media.path(), "help", &common::real_answer_8k("help"));
    tokio::time::sleep(std::time::Duration::from_secs(3)).await;
    rtsp.play(media.path(), "yes", &common::real_answer_8k("yes"));
    wd.until_contains(&phone, "#hear-words", "Both heard").await;
    let heard = wd.until_contains(&phone, "#heard", "I'm okay").await;
    assert!(heard.contains(": help"), "{heard}");
    wd.screenshot(&phone, "setup-4-heard.png").await;

    // The room, then write and start.
    wd.type_into(&phone, "#room", "Mum's room").await;
    wd.click(&phone, "#room-go").await;
    crate::common::until("the room saved", async || {
        let el = wd.find(&phone, "#step-room.done").await;
        el.map(|_| ())
    })
    .await;

    // The people who come: Anna, then Ben; a mistyped topic refused in
    // words, with what was typed kept.
    wd.type_into(&phone, "#c0-person", "Anna").await;
    wd.type_into(&phone, "#c0-address", &format!("{n}/anna-alerts"))
        .await;
    wd.click(&phone, "#contact-add").await;
    wd.type_into(&phone, "#c1-person", "Ben").await;
    wd.type_into(&phone, "#c1-address", "ben alerts!").await;
    wd.type_into(&phone, "#c1-wait_s", "10").await;
    wd.click(&phone, "#contacts-go").await;
    wd.until_contains(
        &phone,
        "#contacts-error",
        "the ntfy topic their phone follows",
    )
    .await;
    assert_eq!(
        wd.value(&phone, "#c0-address").await,
        format!("{n}/anna-alerts")
    );
    wd.screenshot(&phone, "setup-5-contact-refused.png").await;
    wd.type_into(&phone, "#c1-address", &format!("{n}/ben-alerts"))
        .await;
    wd.click(&phone, "#contacts-go").await;
    wd.until_contains(&phone, "#contacts-ok", "Saved: Anna, then Ben")
        .await;

    // The test alert: Anna presses on her phone (python-ntfy), Ben never does.
    wd.click(&phone, "#drill-go").await;
    wd.until_contains(&phone, "#drill-words", "Testing").await;
    crate::common::until("Anna's test", async || ntfy.messages("anna-alerts").pop()).await;
    let scroll =
        json!({"script": "document.getElementById('drill-go').scrollIntoView()", "args": []});
    wd.cmd(
        reqwest::Method::POST,
        &format!("/session/{phone}/execute/sync"),
        scroll,
    )
    .await;
    wd.until_contains(&phone, "#drill-0", "waiting").await;
    wd.screenshot(&phone, "setup-6-testing.png").await;
    let pressed = ntfy.phone("anna-alerts", true);
    assert_eq!(pressed.last().unwrap()["status"], 200, "{pressed:?}");
    wd.until_contains(&phone, "#drill-0", "pressed \"I'm on my way\"")
        .await;
    wd.until_contains(&phone, "#drill-words", "not everyone was reached")
        .await;
    let ben = wd.until_contains(&phone, "#drill-1", "unanswered").await;
    assert!(
        ben.contains("nobody pressed") && ben.contains("ben-alerts"),
        "{ben}"
    );
    let scroll = json!({"script": "document.getElementById('drill').scrollIntoView()", "args": []});
    wd.cmd(
        reqwest::Method::POST,
        &format!("/session/{phone}/execute/sync"),
        scroll,
    )
    .await;
    wd.screenshot(&phone, "setup-7-tested.png").await;

    wd.click(&phone, "#finish").await;
    wd.until_contains(&phone, "#finished", "Done. nuni is starting")
        .await;
    let scroll =
        json!({"script": "document.getElementById('finished').scrollIntoView()", "args": []});
    wd.cmd(
        reqwest::Method::POST,
        &format!("/session/{phone}/execute/sync"),
        scroll,
    )
    .await;
    wd.screenshot(&phone, "setup-8-done.png").await;

    let checked = check_config(root);
    assert!(
        checked.status.success(),
        "{}",
        String::from_utf8_lossy(&checked.stderr)
    );
    let text = std::fs::read_to_string(root.join("etc/nuni/config.toml")).unwrap();
    assert!(text.contains("room = \"Mum's room\"") && text.contains("backend = \"tapo\""));
    let cfg: toml::Value = toml::from_str(&text).unwrap();
    assert_eq!(
        cfg["voice"]["enabled"].as_bool(),
        Some(true),
        "both answers were heard"
    );
    let mut setup = setup;
    assert!(setup.child.wait().unwrap().success());

    // The daemon runs on what setup wrote: its API answers, healthy, the
    // camera's substream coming in, and the camera itself answering.
    let log = root.join("daemon.log");
    let address = crate::common::until("the daemon's API", async || {
        let text = std::fs::read_to_string(&log).ok()?;
        let line = text.lines().find(|l| l.contains("local API listening"))?;
        let v: Value = serde_json::from_str(line).ok()?;
        v["address"].as_str().map(str::to_owned)
    })
    .await;
    let health = crate::common::until("a healthy daemon", async || {
        let r = reqwest::get(format!("http://{address}/healthz"))
            .await
            .ok()?;
        let v: Value = serde_json::from_str(&r.text().await.ok()?).ok()?;
        (v["ok"] == true
            && v["source"]["connected"] == true
            && v["source"]["last_frame_age_s"]
                .as_f64()
                .is_some_and(|a| a < 2.0))
        .then_some(v)
    })
    .await;
    assert_eq!(health["problems"], json!([]), "{health}");
    // It starts with the floor setup learned.
    let floor: Vec<Value> = serde_json::from_str(
        &std::fs::read_to_string(root.join("var/lib/nuni/floor.json")).unwrap(),
    )
    .unwrap();
    assert!(!floor.is_empty());
    let loaded = crate::common::until("the floor loaded", async || {
        let text = std::fs::read_to_string(&log).ok()?;
        let line = text.lines().find(|l| l.contains("floor loaded"))?;
        serde_json::from_str::<Value>(line).ok()
    })
    .await;
    assert_eq!(
        loaded["footprints"].as_u64(),
        Some(floor.len() as u64),
        "{loaded}"
    );
    let daemon_log = std::fs::read_to_string(&log).unwrap();
    assert!(!daemon_log.contains("\"level\":\"ERROR\""), "{daemon_log}");
}

/// The daemon a start command left running (its pid in the file), stopped
/// at the end of the test however it ends.
struct Started(std::path::PathBuf);

impl Drop for Started {
    fn drop(&mut self) {
        if let Ok(pid) = std::fs::read_to_string(&self.0) {
            let _ = std::process::Command::new("kill").arg(pid.trim()).status();
        }
    }
}

/// The drill's view once `done` holds for it.
async fn drill_until(setup: &Setup, what: &str, done: impl Fn(&Value) -> bool) -> Value {
    crate::common::until(what, async || {
        let (s, v) = setup.ask("GET", "/api/setup/drill", None).await;
        assert_eq!(s, 200, "{v}");
        done(&v).then_some(v)
    })
    .await
}

#[tokio::test(flavor = "multi_thread")]
async fn the_people_who_come_are_tested_in_ladder_order_and_each_is_waited_for() {
    let dir = tempfile::tempdir().unwrap();
    let ntfy = crate::ntfy::Ntfy::start();
    let n = ntfy.base.clone();
    let setup = Setup::start(dir.path());
    let contact = |person: &str, channel: &str, address: String, wait: f64| json!({"person": person, "channel": channel, "address": address, "wait_s": wait});
    // Bad answers, each named in words; nothing saved, nothing tested.
    let (s, b) = setup
        .ask("POST", "/api/setup/contacts", Some(json!({"contacts": []})))
        .await;
    assert_eq!((s, &b["field"]), (422, &json!("contacts")), "{b}");
    let mut pushover = contact("Tom", "pushover", String::new(), 60.0);
    pushover["key"] = json!("too-short");
    let (s, b) = setup
        .ask(
            "POST",
            "/api/setup/contacts",
            Some(json!({"contacts": [contact("Anna", "ntfy", format!("{n}/anna-alerts"), 60.0), pushover]})),
        )
        .await;
    assert_eq!((s, &b["field"]), (422, &json!("contacts.1.key")), "{b}");
    assert!(
        b["error"]
            .as_str()
            .unwrap()
            .contains("Pushover user or group key")
    );
    let (s, b) = setup.ask("POST", "/api/setup/drill", None).await;
    assert_eq!((s, &b["field"]), (409, &json!("contacts")), "{b}");

    // Anna, then Ben (who never presses), then a care service's receiver
    // nobody can reach.
    let closed = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let nowhere = format!("http://{}/hooks/nuni", closed.local_addr().unwrap());
    drop(closed);
    let mut hook = contact("Care desk", "webhook", nowhere, 10.0);
    hook["secret"] = json!("whsec_MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw");
    let po = crate::ntfy::PushoverServer::start(TOM_APP);
    let mut tom = contact(
        "Tom",
        "pushover",
        format!("{}/1/messages.json", po.base),
        60.0,
    );
    tom["key"] = json!(TOM_KEY);
    tom["secret"] = json!(TOM_APP);
    let (s, b) = setup
        .ask(
            "POST",
            "/api/setup/contacts",
            Some(json!({"contacts": [
                contact("Anna", "ntfy", format!("{n}/anna-alerts"), 60.0),
                tom,
                contact("Ben", "ntfy", format!("{n}/ben-alerts"), 10.0),
                hook,
            ]})),
        )
        .await;
    assert_eq!(s, 200, "{b}");
    let reply = b["contacts"][0]["reply_url"].as_str().unwrap().to_owned();
    assert!(
        reply.starts_with(&format!("{n}/anna-alerts-acks-")),
        "{reply}"
    );
    let (s, v) = setup.ask("POST", "/api/setup/drill", None).await;
    assert_eq!(s, 200, "{v}");

    // Anna's phone gets a test, says so, with the button; Ben's step waits for her.
    let anna =
        crate::common::until("Anna's test", async || ntfy.messages("anna-alerts").pop()).await;
    assert_eq!(
        anna["title"], "Nuni (bedroom): TEST, nobody needs help",
        "{anna}"
    );
    assert!(
        anna["message"]
            .as_str()
            .unwrap()
            .contains("nobody needs help")
    );
    assert_eq!(anna["actions"][0]["label"], "I'm on my way");
    let (s, again) = setup.ask("POST", "/api/setup/drill", None).await;
    assert_eq!(
        (s, &again["field"]),
        (409, &json!("drill")),
        "one test at a time: {again}"
    );
    let v = drill_until(&setup, "Anna's test delivered", |v| {
        v["contacts"][0]["state"] == "delivered"
    })
    .await;
    assert_eq!(v["contacts"][1]["state"], "queued", "{v}");
    assert!(
        ntfy.messages("ben-alerts").is_empty(),
        "Ben is called only after Anna"
    );
    let pressed = ntfy.phone("anna-alerts", true);
    assert_eq!(pressed.last().unwrap()["status"], 200, "{pressed:?}");
    let v = drill_until(&setup, "Anna's press", |v| {
        v["contacts"][0]["state"] == "acknowledged"
    })
    .await;
    assert!(
        v["contacts"][0]["words"]
            .as_str()
            .unwrap()
            .starts_with("pressed \"I'm on my way\""),
        "{v}"
    );

    // Tom's Pushover rings as an emergency, marked as a test, for no longer
    // than he is waited for; he acknowledges in the app.
    let rung = crate::common::until("Tom's test", async || po.messages().into_iter().next()).await;
    assert_eq!(
        rung["title"], "Nuni (bedroom): TEST, nobody needs help",
        "{rung}"
    );
    assert_eq!(
        (rung["priority"].as_i64(), rung["expire"].as_i64()),
        (Some(2), Some(60)),
        "{rung}"
    );
    assert!(
        ntfy.messages("ben-alerts").is_empty(),
        "Ben is called only after Tom"
    );
    let receipt = rung["receipt"].as_str().unwrap();
    let acked = reqwest::Client::new()
        .post(format!("{}/test/ack/{receipt}?user={TOM_KEY}", po.base))
        .send()
        .await
        .unwrap();
    assert!(acked.status().is_success());
    let v = drill_until(&setup, "Tom's acknowledgement", |v| {
        v["contacts"][1]["state"] == "acknowledged"
    })
    .await;
    assert!(
        v["contacts"][1]["words"]
            .as_str()
            .unwrap()
            .contains("in the Pushover app"),
        "{v}"
    );

    // Ben gets his test and never presses: after his 10 s, said in words,
    // with the topic to check; the receiver nobody reaches, likewise.
    let ben = crate::common::until("Ben's test", async || ntfy.messages("ben-alerts").pop()).await;
    assert!(ben["title"].as_str().unwrap().contains("TEST"), "{ben}");
    let v = drill_until(&setup, "the test over", |v| v["over"] == true).await;
    let c = &v["contacts"];
    assert_eq!(c[0]["state"], "acknowledged", "{v}");
    assert_eq!(c[1]["state"], "acknowledged", "{v}");
    assert_eq!(c[2]["state"], "unanswered", "{v}");
    let words = c[2]["words"].as_str().unwrap();
    assert!(
        words.contains("nobody pressed \"I'm on my way\" within 10 s")
            && words.contains(&format!("{n}/ben-alerts"))
            && words.contains("not silenced"),
        "{words}"
    );
    assert_eq!(c[3]["state"], "unreachable", "{v}");
    assert!(
        c[3]["words"]
            .as_str()
            .unwrap()
            .contains("never delivered in 10 s"),
        "{v}"
    );
    // Everyone reached is told the test is over, and how it went.
    let over = crate::common::until("the end of the test", async || {
        ntfy.messages("ben-alerts").into_iter().find(|m| {
            m["message"]
                .as_str()
                .is_some_and(|t| t.starts_with("TEST over"))
        })
    })
    .await;
    let text = over["message"].as_str().unwrap();
    assert!(
        text.contains("Anna pressed") && text.contains("Ben did not answer"),
        "{text}"
    );
    assert!(over["actions"].is_null(), "the end needs no button: {over}");
    // Nothing is written before the camera is set.
    let (s, b) = setup.ask("POST", "/api/setup/finish", None).await;
    assert_eq!((s, &b["field"]), (409, &json!("camera")), "{b}");
    assert!(!dir.path().join("etc/nuni/config.toml").exists());
}

#[tokio::test(flavor = "multi_thread")]
async fn what_the_daemon_needs_is_checked_and_a_missing_model_installed_by_the_packaged_script() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    // The packaged paths, nothing there yet; the shipped script, with a
    // cache holding the exported model (as CI's and an installer's have).
    let dest = root.join("usr/local/share/nuni/yolo11n-pose.onnx");
    let shipped =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config.toml")).unwrap();
    let text = shipped.replace(
        "pose_model = \"models/yolo11n-pose.onnx\"",
        &format!("pose_model = \"{}\"", dest.display()),
    );
    assert_ne!(text, shipped);
    std::fs::create_dir_all(root.join("etc/nuni")).unwrap();
    std::fs::write(root.join("etc/nuni/config.toml"), &text).unwrap();
    let cache = tempfile::tempdir().unwrap();
    std::fs::copy(
        concat!(env!("CARGO_MANIFEST_DIR"), "/models/yolo11n-pose.onnx"),
        cache.path().join("yolo11n-pose-384x640.onnx"),
    )
    .unwrap();
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/prepare-models");
    let setup = Setup::start_more(root, "127.0.0.1:0", &["true"], |c| {
        c.args(["--prepare-command", script])
            .env("NUNI_MODEL_CACHE", cache.path());
    });
    let need = |v: &Value, id: &str| {
        v["needs"]
            .as_array()
            .unwrap()
            .iter()
            .find(|n| n["id"] == id)
            .cloned()
            .unwrap_or_else(|| panic!("no {id} in {v}"))
    };
    let (s, v) = setup.ask("GET", "/api/setup/needs", None).await;
    assert_eq!(s, 200, "{v}");
    assert_eq!(need(&v, "runtime")["ok"], true, "{v}");
    let pose = need(&v, "pose");
    assert_eq!(
        (pose["ok"].as_bool(), pose["words"].as_str()),
        (Some(false), Some("missing")),
        "{v}"
    );
    assert_eq!(pose["path"], dest.to_str().unwrap());
    assert!(
        pose["takes"].as_str().unwrap().contains("minutes"),
        "{pose}"
    );
    // ONNX Runtime is JetPack's, copied by hand: not installed from here.
    let (s, b) = setup
        .ask("POST", "/api/setup/install", Some(json!({"id": "runtime"})))
        .await;
    assert_eq!((s, &b["field"]), (422, &json!("id")), "{b}");

    // A model file that is no model: said in words, with the shape expected.
    std::fs::create_dir_all(dest.parent().unwrap()).unwrap();
    std::fs::write(&dest, b"not an ONNX model").unwrap();
    let (_, v) = setup.ask("GET", "/api/setup/needs", None).await;
    let bad = need(&v, "pose");
    assert_eq!(bad["ok"], false, "{v}");
    assert_ne!(bad["words"], "missing", "{v}");
    std::fs::remove_file(&dest).unwrap();

    // Installed by the script, its lines and time on the way.
    let (s, p) = setup
        .ask("POST", "/api/setup/install", Some(json!({"id": "pose"})))
        .await;
    assert_eq!(s, 200, "{p}");
    let done = crate::common::until("the install", async || {
        let (_, p) = setup.ask("GET", "/api/setup/install", None).await;
        (p["running"] == false).then_some(p)
    })
    .await;
    assert_eq!(done["ok"], true, "{done}");
    let lines = done["lines"].to_string();
    assert!(
        lines.contains("prepare-models:") && lines.contains("yolo11n-pose"),
        "{lines}"
    );
    assert!(done["elapsed_s"].as_f64().unwrap() > 0.0);
    let (_, v) = setup.ask("GET", "/api/setup/needs", None).await;
    let pose = need(&v, "pose");
    assert_eq!(pose["ok"], true, "{v}");
    assert_eq!(pose["words"], "loads, the shape nuni expects");
    assert!(dest.is_file());
}

#[tokio::test(flavor = "multi_thread")]
async fn with_the_templates_recogniser_the_answers_are_recorded_as_the_persons_own() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let shipped =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config.toml")).unwrap();
    let text = shipped.replace("recogniser = \"whisper\"", "recogniser = \"templates\"");
    assert_ne!(text, shipped);
    std::fs::create_dir_all(root.join("etc/nuni")).unwrap();
    std::fs::write(root.join("etc/nuni/config.toml"), &text).unwrap();
    let media = tempfile::tempdir().unwrap();
    let video = common::test_video("setup-h264.mp4", "libx264", 30);
    let (emu, mut rtsp, _found) = a_camera_showing(&video).await;
    let setup = Setup::start_with(root, "127.0.0.1:0", &["true"]);
    let (s, b) = setup
        .ask(
            "POST",
            "/api/setup/camera",
            Some(camera(emu.port(), rtsp.port, CAM_PW, TAPO_PW, "")),
        )
        .await;
    assert_eq!(s, 200, "{b}");
    assert_eq!(setup.ask("POST", "/api/setup/look", None).await.0, 200);
    // The stream is open (its sound comes with its pictures).
    crate::common::until("the picture", async || {
        let (_, v) = setup.ask("GET", "/api/setup/look", None).await;
        (v["frames"].as_u64() > Some(2)).then_some(())
    })
    .await;
    let hear = async |answer: &str| {
        let (s, v) = setup
            .ask("POST", "/api/setup/hear", Some(json!({ "answer": answer })))
            .await;
        assert_eq!(s, 200, "{v}");
        assert_eq!(
            (v["templates"].as_bool(), v["recording"].as_str()),
            (Some(true), Some(answer)),
            "{v}"
        );
        crate::common::until("nuni done asking", async || {
            let (_, v) = setup.ask("GET", "/api/setup/hear", None).await;
            assert_eq!(v["problem"], Value::Null, "{v}");
            (v["listening"] == true && v["asking"] == false).then_some(())
        })
        .await;
    };
    let status = async |want: &str| {
        crate::common::until(want, async || {
            let (_, v) = setup.ask("GET", "/api/setup/hear", None).await;
            (v[want] == true).then_some(v)
        })
        .await
    };
    // One answer at a time, each recorded as said.
    hear("help").await;
    rtsp.play(media.path(), "help", &common::real_answer_8k("help"));
    let v = status("help").await;
    assert_eq!(v["okay"], false, "{v}");
    assert_eq!(v["said"][0]["heard"], "help", "{v}");
    hear("okay").await;
    rtsp.play(media.path(), "yes", &common::real_answer_8k("yes"));
    let v = status("okay").await;
    assert_eq!(v["help"], true, "the recording of help is kept: {v}");

    let maria =
        json!({"contacts": [{"person": "Maria", "channel": "ntfy", "address": "maria-nuni-7f3k"}]});
    assert_eq!(
        setup
            .ask("POST", "/api/setup/contacts", Some(maria))
            .await
            .0,
        200
    );
    let (s, done) = setup.ask("POST", "/api/setup/finish", None).await;
    assert_eq!(s, 200, "{done}");
    let templates = root.join("var/lib/nuni/voice-templates");
    let help = templates.join("help/setup.wav");
    let okay = templates.join("i'm okay/setup.wav");
    assert_eq!(
        done["recordings"],
        json!([help.to_str().unwrap(), okay.to_str().unwrap()]),
        "{done}"
    );
    let written = std::fs::read_to_string(root.join("etc/nuni/config.toml")).unwrap();
    let cfg: toml::Value = toml::from_str(&written).unwrap();
    assert_eq!(cfg["voice"]["enabled"].as_bool(), Some(true));

    // The templates recogniser, on what setup kept, hears the person's
    // own recordings as their answers.
    let hear_cfg = root.join("hear.toml");
    std::fs::write(
        &hear_cfg,
        text.replace(
            "templates_dir = \"/var/lib/nuni/voice-templates\"",
            &format!("templates_dir = \"{}\"", templates.display()),
        ),
    )
    .unwrap();
    // The same person's answers again, as the camera's microphone brings
    // them (G.711 A-law at 8 kHz, and back).
    let real = |n: &str| {
        let src = common::real_answer_path(n);
        let alaw = media.path().join(format!("{n}-alaw.wav"));
        let back = media.path().join(format!("{n}-8k.wav"));
        for (from, to, codec) in [(&src, &alaw, "pcm_alaw"), (&alaw, &back, "pcm_s16le")] {
            let ok = std::process::Command::new("ffmpeg")
                .args(["-v", "error", "-y", "-i"])
                .arg(from)
                .args(["-ac", "1", "-ar", "8000", "-c:a", codec])
                .arg(to)
                .status()
                .unwrap();
            assert!(ok.success());
        }
        back
    };
    let out = common::nuni()
        .args(["hear", "--json", "--config"])
        .arg(&hear_cfg)
        .arg(real("help"))
        .arg(real("yes"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let heard: Vec<Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(heard[0]["heard"], "help", "{heard:?}");
    assert_eq!(heard[1]["heard"], "okay", "{heard:?}");
}
