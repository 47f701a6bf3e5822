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
        let mut child = common::nuni()
            .args([
                "setup",
                "--listen",
                listen,
                "--discover-from",
                "127.0.0.1",
                "--root",
            ])
            .arg(root)
            .args(["--start-command", "sh", "-c"])
            .arg(format!(
                "echo \"$NUNI_CONFIG\" > {}/started",
                root.display()
            ))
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
    let emu = Emulator::start(Config::new(Login::Secure, TAPO_PW)).await;
    let video = common::test_video("setup-h264.mp4", "libx264", 30);
    let rtsp = common::RtspServer::start_with_sound(&video, Some((CAM_USER, CAM_PW)));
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
    let (s, _) = setup
        .ask(
            "POST",
            "/api/setup/room",
            Some(json!({"room": "Mum's room"})),
        )
        .await;
    assert_eq!(s, 200);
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
    let (emu, rtsp, _found) = a_camera().await;
    let setup = Setup::start_on(root, "0.0.0.0:0");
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

    // The room, then write and start.
    wd.type_into(&phone, "#room", "Mum's room").await;
    wd.click(&phone, "#room-go").await;
    crate::common::until("the room saved", async || {
        let el = wd.find(&phone, "#step-room.done").await;
        el.map(|_| ())
    })
    .await;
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
    wd.screenshot(&phone, "setup-5-done.png").await;

    let checked = check_config(root);
    assert!(
        checked.status.success(),
        "{}",
        String::from_utf8_lossy(&checked.stderr)
    );
    let text = std::fs::read_to_string(root.join("etc/nuni/config.toml")).unwrap();
    assert!(text.contains("room = \"Mum's room\"") && text.contains("backend = \"tapo\""));
    assert!(root.join("started").exists());
    let mut setup = setup;
    assert!(setup.child.wait().unwrap().success());
}
