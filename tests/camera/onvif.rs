//! The ONVIF fallback: our client and the PyPI client onvif-zeep-async
//! 4.3.0 against the same emulator, whose clock is two hours off (so both
//! must take the offset from GetSystemDateAndTime to authenticate).

use std::time::Duration;

use crate::common;
use crate::onvif_emu::OnvifEmulator;
use crate::pyclient::{self, Step, step};
use nuni::camera::onvif::{Onvif, OnvifConfig, OnvifError};

const USER: &str = "camuser";
const PW: &str = "cam-Pass-9";

fn skew() -> chrono::Duration {
    chrono::Duration::hours(2)
}

fn client(emu: &OnvifEmulator, password: &str) -> Onvif {
    Onvif::new(OnvifConfig {
        host: "127.0.0.1".into(),
        port: emu.addr.port(),
        username: USER.into(),
        password: password.into(),
        profile: None,
        timeout: Duration::from_secs(5),
    })
    .unwrap()
}

#[tokio::test]
async fn our_client_moves_stops_and_uses_presets() {
    let emu = OnvifEmulator::start(USER, PW, skew()).await;
    let cam = client(&emu, PW);
    let off = cam.clock_offset().await.unwrap();
    assert!((off - 7200).abs() <= 2, "offset {off}");
    let profiles = cam.profiles().await.unwrap();
    assert_eq!(profiles[0].token, "profile_1");
    assert!(profiles[0].ptz && !profiles[1].ptz);
    assert_eq!(cam.information().await.unwrap().model, "C220");

    cam.relative_move(0.1, -0.05).await.unwrap();
    let st = cam.status().await.unwrap();
    assert!(
        (st.pan - 0.1).abs() < 1e-9 && (st.tilt + 0.05).abs() < 1e-9,
        "{st:?}"
    );

    let presets = cam.presets().await.unwrap();
    assert_eq!(
        presets.iter().map(|p| p.name.as_str()).collect::<Vec<_>>(),
        ["bed", "wall"]
    );
    cam.goto_preset("2").await.unwrap();
    assert_eq!(emu.ptz().pan, 0.9);
    assert!(matches!(
        cam.goto_preset("9").await,
        Err(OnvifError::Fault { .. })
    ));
    // First the clock, then the services; nothing refused.
    let ops = emu.ptz().ops.clone();
    assert_eq!(
        &ops[..3],
        ["GetSystemDateAndTime", "GetServices", "GetProfiles"]
    );
    assert_eq!(emu.ptz().refused, 0);
}

#[tokio::test]
async fn a_wrong_camera_account_password_names_the_account() {
    let emu = OnvifEmulator::start(USER, PW, skew()).await;
    let err = client(&emu, "nope")
        .relative_move(0.1, 0.0)
        .await
        .unwrap_err();
    assert!(matches!(err, OnvifError::NotAuthorized), "{err:?}");
    assert!(err.to_string().contains("Camera Account"), "{err}");
}

#[tokio::test]
async fn an_unreachable_camera_is_a_transport_error() {
    let port = common::free_port();
    let cam = Onvif::new(OnvifConfig {
        host: "127.0.0.1".into(),
        port,
        username: USER.into(),
        password: PW.into(),
        profile: None,
        timeout: Duration::from_secs(2),
    })
    .unwrap();
    let err = cam.status().await.unwrap_err();
    assert!(matches!(err, OnvifError::Transport { .. }), "{err:?}");
}

async fn zeep(emu: &OnvifEmulator, password: &str, scenarios: &[&str]) -> Vec<Step> {
    let port = emu.addr.port().to_string();
    let mut args: Vec<String> = ["--host", "127.0.0.1", "--port", &port, "--user", USER]
        .iter()
        .chain(&["--password", password])
        .map(|s| s.to_string())
        .collect();
    args.extend(scenarios.iter().map(|s| s.to_string()));
    pyclient::run("onvif_client.py", &args).await
}

#[tokio::test]
async fn onvif_zeep_async_passes_the_same_scenario() {
    let emu = OnvifEmulator::start(USER, PW, skew()).await;
    let steps = zeep(
        &emu,
        PW,
        &[
            "info",
            "profiles",
            "relative:0.1,-0.05",
            "status",
            "continuous:0.5,0,1",
            "stop",
            "presets",
            "goto:2",
        ],
    )
    .await;
    for Step {
        name, ok, error, ..
    } in &steps
    {
        assert!(ok, "{name}: {error}");
    }
    let get = |n: &str| step(&steps, n).result.clone();
    assert_eq!(get("info")["Model"], "C220");
    assert_eq!(get("profiles")[0]["token"], "profile_1");
    assert_eq!(get("status")["pan"].as_f64(), Some(0.1));
    assert_eq!(get("status")["move_status"], "IDLE");
    assert_eq!(get("presets")[1]["name"], "wall");
    let p = emu.ptz();
    assert_eq!((p.pan, p.tilt), (0.9, 0.0), "GotoPreset wall");
    assert_eq!(p.velocity, None, "Stop after ContinuousMove");
    assert_eq!(
        p.refused, 0,
        "zeep authenticated every call despite the skewed clock"
    );
    assert!(p.ops.contains(&"ContinuousMove".to_string()));
}

#[tokio::test]
async fn onvif_zeep_async_is_refused_with_a_wrong_password() {
    let emu = OnvifEmulator::start(USER, PW, skew()).await;
    let steps = zeep(&emu, "nope", &["stop"]).await;
    let Step {
        name, ok, error, ..
    } = &steps[0];
    assert_eq!(name, "connect");
    assert!(!ok);
    assert!(error.contains("not Authorized"), "{error}");
}
