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
        let mut child = common::nuni()
            .args([
                "setup",
                "--listen",
                "127.0.0.1:0",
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
        Setup {
            child,
            base: format!("http://{addr}"),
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

#[tokio::test(flavor = "multi_thread")]
async fn setup_finds_and_checks_the_camera_and_writes_what_the_service_reads() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let emu = Emulator::start(Config::new(Login::Secure, TAPO_PW)).await;
    let video = common::test_video("setup-h264.mp4", "libx264", 30);
    let rtsp = common::RtspServer::start_with_sound(&video, Some((CAM_USER, CAM_PW)));
    let _found = Responder::start(
        &format!("http://127.0.0.1:{}/onvif/device_service", emu.port()),
        "Mum's camera",
        "C220",
    );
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
