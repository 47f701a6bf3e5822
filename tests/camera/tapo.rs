//! Our Tapo client against the emulator, in each login generation.

use std::time::Duration;

use nuni::camera::tapo::{LoginKind, Tapo, TapoConfig, TapoError};

use crate::tapo_emu::{Config, Emulator, Expiry, Extra, Login, Tls};

const PW: &str = "cloud-Pass-123";

fn client(emu: &Emulator, password: &str, login: Option<LoginKind>) -> Tapo {
    client_at(emu.port(), password, login, Duration::from_secs(5))
}

fn client_at(port: u16, password: &str, login: Option<LoginKind>, timeout: Duration) -> Tapo {
    Tapo::new(TapoConfig {
        host: "127.0.0.1".into(),
        port,
        username: "admin".into(),
        password: password.into(),
        login,
        timeout,
    })
    .unwrap()
}

/// The scenario every client must pass: log in, read, move, presets,
/// privacy, LED.
async fn scenario(emu: &Emulator, kind: LoginKind) {
    let cam = client(emu, PW, None);
    let info = cam.device_info().await.unwrap();
    assert_eq!(info.model, "C220");
    assert!(info.firmware.starts_with("1.2.5"), "{info:?}");
    assert_eq!(cam.login_kind().await, Some(kind), "detected login");

    cam.move_by(10, -5).await.unwrap();
    let (pan, tilt) = {
        let d = emu.dev();
        (d.pan, d.tilt)
    };
    assert_eq!((pan, tilt), (10.0, -5.0));

    let saved = cam.save_preset("bed").await.unwrap();
    assert_eq!(saved.name, "bed");
    cam.move_by(-30, 0).await.unwrap();
    let listed = cam.presets().await.unwrap();
    assert_eq!(listed, vec![saved.clone()]);
    let at = emu.dev().presets[0].2;
    cam.goto_preset(&saved.id).await.unwrap();
    assert_eq!(emu.dev().pan, at);
    assert!(matches!(cam.goto_preset("99").await, Err(TapoError::NoSuchPreset(id)) if id == "99"));
    cam.delete_preset(&saved.id).await.unwrap();
    assert!(cam.presets().await.unwrap().is_empty());

    assert!(!cam.lens_mask().await.unwrap());
    cam.set_lens_mask(true).await.unwrap();
    assert!(emu.dev().lens_mask);
    assert!(cam.lens_mask().await.unwrap());
    // The camera refuses motion under the mask, and says why.
    let err = cam.move_by(5, 0).await.unwrap_err();
    assert!(matches!(err, TapoError::PrivacyOn), "{err:?}");
    assert!(err.to_string().contains("privacy mode is on"));
    cam.set_lens_mask(false).await.unwrap();

    // One login for the whole scenario: the session is reused.
    assert_eq!(emu.dev().successful_logins, 1);
}

#[tokio::test]
async fn secure_login_scenario() {
    let emu = Emulator::start(Config::new(Login::Secure, PW)).await;
    scenario(&emu, LoginKind::Secure).await;
    // discover + challenge + digest, nothing more.
    assert_eq!(emu.dev().login_requests, 3);
}

#[tokio::test]
async fn secure_login_with_an_md5_password_hash() {
    let mut cfg = Config::new(Login::Secure, PW);
    cfg.md5_hash = true;
    let emu = Emulator::start(cfg).await;
    let cam = client(&emu, PW, None);
    cam.move_by(1, 1).await.unwrap();
    assert_eq!(emu.dev().pan, 1.0);
}

#[tokio::test]
async fn tpap_login_scenario() {
    let emu = Emulator::start(Config::new(Login::Tpap, PW)).await;
    scenario(&emu, LoginKind::Tpap).await;
    // discover + register + share.
    assert_eq!(emu.dev().login_requests, 3);
}

#[tokio::test]
async fn tpap_with_each_password_shadow() {
    for extra in [Extra::Sha1, Extra::Crypt5] {
        let mut cfg = Config::new(Login::Tpap, PW);
        cfg.extra = extra;
        let emu = Emulator::start(cfg).await;
        let cam = client(&emu, PW, Some(LoginKind::Tpap));
        cam.move_by(3, 0).await.unwrap();
        assert_eq!(emu.dev().pan, 3.0, "{extra:?}");
    }
}

#[tokio::test]
async fn legacy_login_scenario() {
    let emu = Emulator::start(Config::new(Login::Legacy, PW)).await;
    scenario(&emu, LoginKind::Legacy).await;
}

#[tokio::test]
async fn motor_capability_in_the_single_method_form() {
    for login in [Login::Secure, Login::Legacy] {
        let emu = Emulator::start(Config::new(login, PW)).await;
        let cap = client(&emu, PW, None).motor_capability().await.unwrap();
        assert_eq!(
            (cap.x_min, cap.x_max, cap.y_min, cap.y_max),
            (-170.0, 170.0, -35.0, 35.0)
        );
        assert!(cap.lens_mask_no_moving);
    }
}

#[tokio::test]
async fn legacy_tls_with_rsa_1024_and_aes128_sha_only() {
    let mut cfg = Config::new(Login::Secure, PW);
    cfg.tls = Tls::Legacy;
    let emu = Emulator::start(cfg).await;
    let cam = client(&emu, PW, None);
    assert_eq!(cam.device_info().await.unwrap().model, "C220");
    cam.move_by(2, 0).await.unwrap();
    assert_eq!(emu.dev().pan, 2.0);
}

#[tokio::test]
async fn a_wrong_password_is_one_login_and_says_what_to_change() {
    for login in [Login::Secure, Login::Tpap, Login::Legacy] {
        let emu = Emulator::start(Config::new(login, PW)).await;
        let cam = client(&emu, "not-the-password", None);
        let err = cam.device_info().await.unwrap_err();
        assert!(matches!(err, TapoError::BadPassword), "{login:?}: {err:?}");
        assert!(err.to_string().contains("cloud account password"), "{err}");
        let sent = emu.dev().login_requests;
        // Secure: discover + challenge (the device_confirm check fails
        // locally, no digest is sent); TPAP: discover + register/share for
        // both passcode forms; legacy: discover + challenge + MD5 login.
        let expected = match login {
            Login::Secure => 2,
            Login::Tpap => 5,
            Login::Legacy => 3,
        };
        assert_eq!(sent, expected, "{login:?}");
        // The next command does not try again at once: the breaker holds.
        let again = cam.device_info().await.unwrap_err();
        assert!(
            matches!(again, TapoError::LoginPaused(s) if s >= 29),
            "{again:?}"
        );
        assert_eq!(
            emu.dev().login_requests,
            sent,
            "no login request while paused"
        );
    }
}

#[tokio::test]
async fn third_party_compatibility_off_is_named() {
    // TPAP firmware whose TPAP login also refuses: -40211 everywhere.
    let emu = Emulator::start(Config::new(Login::Tpap, PW)).await;
    emu.dev().faults.clear();
    let cam = client(&emu, PW, Some(LoginKind::Secure));
    let err = cam.device_info().await.unwrap_err();
    assert!(matches!(err, TapoError::ThirdPartyOff), "{err:?}");
    assert!(err.to_string().contains("Third-Party Compatibility"));
}

#[tokio::test]
async fn expired_sessions_relogin_once_for_each_expiry_style() {
    for (login, expiry) in [
        (Login::Secure, Expiry::Code),
        (Login::Secure, Expiry::Http401),
        (Login::Legacy, Expiry::Http401),
        (Login::Tpap, Expiry::Code),
    ] {
        let mut cfg = Config::new(login, PW);
        cfg.expiry = expiry;
        let emu = Emulator::start(cfg).await;
        let cam = client(&emu, PW, None);
        cam.move_by(1, 0).await.unwrap();
        emu.expire_sessions();
        cam.move_by(1, 0).await.unwrap();
        assert_eq!(emu.dev().pan, 2.0, "{login:?} {expiry:?}");
        assert_eq!(emu.dev().successful_logins, 2, "{login:?} {expiry:?}");
    }
}

#[tokio::test(start_paused = false)]
async fn a_time_limited_session_expires_and_is_renewed() {
    let mut cfg = Config::new(Login::Secure, PW);
    cfg.session_ttl = Some(Duration::from_millis(300));
    let emu = Emulator::start(cfg).await;
    let cam = client(&emu, PW, None);
    cam.move_by(1, 0).await.unwrap();
    tokio::time::sleep(Duration::from_millis(400)).await;
    cam.move_by(1, 0).await.unwrap();
    assert_eq!(emu.dev().successful_logins, 2);
}

#[tokio::test]
async fn seq_strictly_increases_across_concurrent_commands() {
    let emu = Emulator::start(Config::new(Login::Secure, PW)).await;
    let cam = std::sync::Arc::new(client(&emu, PW, None));
    let tasks: Vec<_> = (0..8)
        .map(|_| {
            let cam = cam.clone();
            tokio::spawn(async move { cam.move_by(1, 0).await })
        })
        .collect();
    for t in tasks {
        t.await.unwrap().unwrap();
    }
    // The emulator refuses any Seq at or below one it has seen; all eight
    // passed, on one session.
    assert_eq!(emu.dev().pan, 8.0);
    assert_eq!(emu.dev().successful_logins, 1);
}

#[tokio::test]
async fn a_lockout_is_reported_and_honoured() {
    let emu = Emulator::start(Config::new(Login::Secure, PW)).await;
    emu.block_logins(1200);
    let cam = client(&emu, PW, Some(LoginKind::Secure));
    let err = cam.device_info().await.unwrap_err();
    assert!(
        matches!(err, TapoError::LockedOut(s) if s > 1100),
        "{err:?}"
    );
    assert!(err.to_string().contains("do not restart"), "{err}");
    // The client learnt the lockout from the camera and stops asking.
    let sent = emu.dev().login_requests;
    let again = cam.device_info().await.unwrap_err();
    assert!(matches!(again, TapoError::LockedOut(_)), "{again:?}");
    assert_eq!(emu.dev().login_requests, sent);
}

#[tokio::test]
async fn repeated_bad_digests_trip_the_cameras_lockout() {
    // The emulator's own lockout, seen by a client that skips our local
    // device_confirm check: a raw legacy login with a wrong hash.
    let mut cfg = Config::new(Login::Legacy, PW);
    cfg.lockout_after = 2;
    let emu = Emulator::start(cfg).await;
    let bad = client(&emu, "wrong", Some(LoginKind::Legacy));
    assert!(matches!(
        bad.device_info().await,
        Err(TapoError::BadPassword)
    ));
    let other = client(&emu, "wrong-too", Some(LoginKind::Legacy));
    assert!(other.device_info().await.is_err());
    let good = client(&emu, PW, Some(LoginKind::Legacy));
    assert!(matches!(
        good.device_info().await,
        Err(TapoError::LockedOut(_))
    ));
}

#[tokio::test]
async fn pan_limit_and_motor_busy_map_to_typed_errors() {
    let emu = Emulator::start(Config::new(Login::Secure, PW)).await;
    let cam = client(&emu, PW, None);
    cam.move_by(170, 0).await.unwrap();
    let err = cam.move_by(10, 0).await.unwrap_err();
    assert!(matches!(err, TapoError::AtLimit), "{err:?}");
    emu.dev().faults.insert("motorMove".into(), -64303);
    let err = cam.move_by(-10, 0).await.unwrap_err();
    assert!(matches!(err, TapoError::MotorBusy), "{err:?}");
}

#[tokio::test]
async fn a_slow_camera_times_out_instead_of_hanging() {
    let emu = Emulator::start(Config::new(Login::Secure, PW)).await;
    let cam = client_at(emu.port(), PW, None, Duration::from_millis(300));
    cam.move_by(1, 0).await.unwrap();
    emu.dev().delay = Duration::from_secs(2);
    let err = cam.move_by(1, 0).await.unwrap_err();
    assert!(matches!(err, TapoError::Transport(_)), "{err:?}");
    assert!(err.to_string().contains("no answer"), "{err}");
    emu.dev().delay = Duration::ZERO;
    cam.move_by(1, 0).await.unwrap();
}

#[tokio::test]
async fn tpap_with_a_hashed_username_and_the_second_passcode_form() {
    let mut cfg = Config::new(Login::Tpap, PW);
    cfg.user_hash_type = 1;
    cfg.sha256_passcode = true;
    let emu = Emulator::start(cfg).await;
    let cam = client(&emu, PW, None);
    cam.move_by(2, 0).await.unwrap();
    assert_eq!(emu.dev().pan, 2.0);
    // discover, then register + share for each passcode form.
    assert_eq!(emu.dev().login_requests, 5);
    // A re-login uses only the form that worked.
    emu.expire_sessions();
    cam.move_by(2, 0).await.unwrap();
    assert_eq!(emu.dev().login_requests, 7);
}

#[tokio::test]
async fn a_camera_that_was_off_is_logged_in_to_as_soon_as_it_is_back() {
    let port = crate::common::free_port();
    let cam = client_at(port, PW, None, Duration::from_secs(2));
    // Refused connections never reached a camera: they do not use up the
    // login budget, so no pause follows the outage.
    for _ in 0..12 {
        let err = cam.move_by(1, 0).await.unwrap_err();
        assert!(matches!(err, TapoError::Transport(_)), "{err:?}");
    }
    let emu = Emulator::start_on(Config::new(Login::Secure, PW), port).await;
    cam.move_by(1, 0).await.unwrap();
    assert_eq!(emu.dev().pan, 1.0);
}

#[tokio::test]
async fn tpap_relogin_rides_over_a_first_refused_share() {
    let mut cfg = Config::new(Login::Tpap, PW);
    cfg.refuse_first_share_after_expiry = true;
    let emu = Emulator::start(cfg).await;
    let cam = client(&emu, PW, None);
    cam.move_by(1, 0).await.unwrap();
    emu.expire_sessions();
    // Refused once, retried with the same passcode 2 s later: no
    // "wrong password", no breaker pause.
    cam.move_by(1, 0).await.unwrap();
    assert_eq!(emu.dev().pan, 2.0);
    assert_eq!(emu.dev().successful_logins, 2);
}

#[tokio::test]
async fn a_session_that_dies_again_after_a_relogin_is_one_relogin_then_an_error() {
    for login in [Login::Secure, Login::Tpap, Login::Legacy] {
        let mut cfg = Config::new(login, PW);
        // Every session is already expired when it is used.
        cfg.session_ttl = Some(Duration::ZERO);
        let emu = Emulator::start(cfg).await;
        let cam = client(&emu, PW, None);
        let err = cam.move_by(1, 0).await.unwrap_err();
        assert!(
            matches!(err, TapoError::SessionLost(_)),
            "{login:?}: {err:?}"
        );
        assert_eq!(
            emu.dev().successful_logins,
            2,
            "{login:?}: one re-login, not a loop"
        );
        assert_eq!(emu.dev().pan, 0.0);
    }
}
