//! `nuni camera …` as an installer runs it, against the emulators.

use crate::onvif_emu::OnvifEmulator;
use crate::tapo_emu::{Config, Emulator, Login};

const PW: &str = "cloud-Pass-123";

struct Run {
    code: i32,
    stdout: String,
    stderr: String,
}

async fn nuni_camera(camera_toml: &str, args: &[&str]) -> Run {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("config.toml");
    std::fs::write(
        &path,
        format!(
            "[daemon]\nstate_dir = \"{}\"\n\n[camera]\n{camera_toml}",
            dir.path().display()
        ),
    )
    .unwrap();
    let cmd = tokio::process::Command::from(crate::common::nuni())
        .arg("camera")
        .arg("--config")
        .arg(&path)
        .args(args)
        .output()
        .await
        .unwrap();
    Run {
        code: cmd.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&cmd.stdout).into(),
        stderr: String::from_utf8_lossy(&cmd.stderr).into(),
    }
}

fn tapo_toml(emu: &Emulator, password: &str) -> String {
    format!(
        "backend = \"tapo\"\nhost = \"127.0.0.1\"\nport = {}\npassword = {{ value = \"{password}\" }}\n",
        emu.port()
    )
}

#[tokio::test]
async fn probe_says_which_login_works_and_which_presets_are_missing() {
    let emu = Emulator::start(Config::new(Login::Secure, PW)).await;
    emu.dev().presets = vec![("1".into(), "home".into(), 0.0, 0.0)];
    let r = nuni_camera(&tapo_toml(&emu, PW), &["probe"]).await;
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stdout.contains("C220 at 127.0.0.1"), "{}", r.stdout);
    assert!(
        r.stdout.contains("login       secure (encrypt_type 3)"),
        "{}",
        r.stdout
    );
    assert!(
        r.stdout.contains("pan -170..170, tilt -35..35"),
        "{}",
        r.stdout
    );
    assert!(r.stdout.contains("presets     home"), "{}", r.stdout);
    assert!(
        r.stdout.contains("missing: preset \"wall\""),
        "{}",
        r.stdout
    );
    assert!(
        !r.stdout.contains("missing: preset \"home\""),
        "{}",
        r.stdout
    );

    let emu = Emulator::start(Config::new(Login::Tpap, PW)).await;
    let r = nuni_camera(&tapo_toml(&emu, PW), &["--json", "probe"]).await;
    assert_eq!(r.code, 0, "{}", r.stderr);
    let v: serde_json::Value = serde_json::from_str(&r.stdout).unwrap();
    assert_eq!(v["login"], "tpap");
    assert_eq!(v["device"]["model"], "C220");
    assert_eq!(v["privacy"], false);
}

#[tokio::test]
async fn a_wrong_password_tells_the_installer_which_password() {
    let emu = Emulator::start(Config::new(Login::Secure, PW)).await;
    let r = nuni_camera(&tapo_toml(&emu, "camera-account-pw"), &["probe"]).await;
    assert_eq!(r.code, 1);
    assert!(
        r.stderr.contains("TP-Link cloud account password"),
        "{}",
        r.stderr
    );
}

#[tokio::test]
async fn move_privacy_and_presets() {
    let emu = Emulator::start(Config::new(Login::Secure, PW)).await;
    let toml = tapo_toml(&emu, PW);
    let r = nuni_camera(&toml, &["move", "12", "-4"]).await;
    assert_eq!(r.code, 0, "{}", r.stderr);
    let (pan, tilt) = {
        let d = emu.dev();
        (d.pan, d.tilt)
    };
    assert_eq!((pan, tilt), (12.0, -4.0));

    let r = nuni_camera(&toml, &["presets", "save", "home"]).await;
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(
        r.stdout.contains("home  (home: facing the bed)"),
        "{}",
        r.stdout
    );
    assert_eq!(nuni_camera(&toml, &["move", "-40", "0"]).await.code, 0);
    assert_eq!(emu.dev().pan, -28.0);
    let r = nuni_camera(&toml, &["presets", "goto", "home"]).await;
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert_eq!(emu.dev().pan, 12.0);

    let r = nuni_camera(&toml, &["privacy", "on"]).await;
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stdout.contains("is on"));
    assert!(emu.dev().lens_mask);
    let r = nuni_camera(&toml, &["move", "5", "0"]).await;
    assert_eq!(r.code, 1);
    assert!(r.stderr.contains("privacy mode is on"), "{}", r.stderr);
    assert_eq!(emu.dev().pan, 12.0, "no motion under the mask");
    assert_eq!(nuni_camera(&toml, &["privacy", "off"]).await.code, 0);
    assert!(!emu.dev().lens_mask);

    let r = nuni_camera(&toml, &["presets", "delete", "home"]).await;
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stdout.contains("no presets saved"), "{}", r.stdout);
    let r = nuni_camera(&toml, &["presets", "goto", "home"]).await;
    assert_eq!(r.code, 1);
    assert!(
        r.stderr.contains("nuni camera presets save home"),
        "{}",
        r.stderr
    );
}

#[tokio::test]
async fn a_fixed_camera_or_a_bad_key_is_a_config_error() {
    let r = nuni_camera("backend = \"none\"\n", &["probe"]).await;
    assert_eq!(r.code, 78);
    assert!(
        r.stderr.contains("camera.backend is \"none\""),
        "{}",
        r.stderr
    );
    let r = nuni_camera(
        "backend = \"tapo\"\nhost = \"x\"\npassword = { value = \"p\" }\nnod_deg = 90\n",
        &["probe"],
    )
    .await;
    assert_eq!(r.code, 78);
    assert!(r.stderr.contains("camera.nod_deg"), "{}", r.stderr);
}

#[tokio::test]
async fn onvif_probe() {
    let emu = OnvifEmulator::start("camuser", "cam-pw", chrono::Duration::seconds(-90)).await;
    let toml = format!(
        "backend = \"onvif\"\nhost = \"127.0.0.1\"\nport = {}\nusername = \"camuser\"\npassword = {{ value = \"cam-pw\" }}\n",
        emu.addr.port()
    );
    let r = nuni_camera(&toml, &["probe"]).await;
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stdout.contains("tp-link C220 (ONVIF)"), "{}", r.stdout);
    assert!(
        r.stdout.contains("profile     profile_1 mainStream (PTZ)"),
        "{}",
        r.stdout
    );
    assert!(
        r.stdout.contains("not available over ONVIF"),
        "{}",
        r.stdout
    );
    assert!(r.stdout.contains("presets     bed, wall"), "{}", r.stdout);
    let r = nuni_camera(&toml, &["move", "18", "0"]).await;
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(
        (emu.ptz().pan - 0.1).abs() < 1e-9,
        "18 deg is 0.1 of ONVIF's half turn"
    );
}
