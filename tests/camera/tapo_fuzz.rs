//! Our Tapo client against a camera that answers nonsense: arbitrary
//! bytes, and JSON built from the keys the client reads with values of
//! every type in every place (the login phase of each generation, and,
//! through a legacy session, every command's answer). Whatever comes back,
//! the client answers with a `TapoError` (or a value), never a panic or a
//! hang.

use std::sync::Arc;
use std::time::Duration;

use nuni::camera::tapo::{LoginKind, Tapo, TapoConfig};
use proptest::prelude::*;
use serde_json::{Value, json};

use crate::tapo_emu::Scripted;

const KEYS: &[&str] = &[
    "error_code",
    "result",
    "data",
    "responses",
    "method",
    "stok",
    "nonce",
    "cnonce",
    "device_confirm",
    "sec_left",
    "start_seq",
    "encrypt_type",
    "error_info",
    "err_msg",
    "msg",
    "device_info",
    "basic_info",
    "device_model",
    "sw_version",
    "hw_version",
    "preset",
    "id",
    "name",
    "position_pan",
    "position_tilt",
    "lens_mask",
    "lens_mask_info",
    "enabled",
    "motor",
    "capability",
    "user_hash_type",
    "tpap",
    "pake",
    "dev_share",
    "dev_confirm",
    "sessionId",
    "seq",
    "mac",
    "salt",
    "iterations",
];

fn scalar() -> impl Strategy<Value = Value> {
    prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::from),
        any::<i64>().prop_map(Value::from),
        prop_oneof![
            Just(0i64),
            Just(-40401),
            Just(-40413),
            Just(-40210),
            Just(-64324),
            Just(-64302),
            Just(-40404),
            Just(1),
        ]
        .prop_map(Value::from),
        any::<f64>().prop_map(|f| json!(f)),
        "[ -~]{0,24}".prop_map(Value::from),
        Just(Value::from("on")),
        Just(Value::from("off")),
        Just(Value::from("3")),
    ]
}

fn value() -> impl Strategy<Value = Value> {
    scalar().prop_recursive(4, 48, 6, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..4).prop_map(Value::from),
            prop::collection::vec((prop::sample::select(KEYS), inner), 0..6).prop_map(|kv| {
                Value::Object(kv.into_iter().map(|(k, v)| (k.to_owned(), v)).collect())
            }),
        ]
    })
}

/// One answer: bytes that are not JSON, or JSON from the vocabulary.
fn answer() -> impl Strategy<Value = (u16, Vec<u8>)> {
    let status = prop::sample::select(vec![200u16, 200, 200, 401, 403, 500, 302]);
    let body = prop_oneof![
        1 => prop::collection::vec(any::<u8>(), 0..64),
        4 => value().prop_map(|v| v.to_string().into_bytes()),
    ];
    (status, body)
}

fn client(port: u16, login: Option<LoginKind>) -> Tapo {
    Tapo::new(TapoConfig {
        host: "127.0.0.1".into(),
        port,
        username: "admin".into(),
        password: "cloud-Pass-123".into(),
        login,
        timeout: Duration::from_millis(500),
    })
    .unwrap()
}

/// Every command, each bounded: a hang is a failure too.
async fn exercise(cam: &Tapo) -> Result<(), TestCaseError> {
    let bound = Duration::from_secs(5);
    macro_rules! step {
        ($e:expr) => {{
            let r = tokio::time::timeout(bound, $e).await;
            prop_assert!(r.is_ok(), "{} hung", stringify!($e));
            if let Ok(Err(e)) = r {
                prop_assert!(!e.to_string().is_empty());
            }
        }};
    }
    step!(cam.device_info());
    step!(cam.motor_capability());
    step!(cam.presets());
    step!(cam.lens_mask());
    step!(cam.move_by(10, -5));
    step!(cam.goto_preset("1"));
    step!(cam.save_preset("bed"));
    step!(cam.set_lens_mask(true));
    Ok(())
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// The login phase of every generation (and its discovery) reads
    /// arbitrary answers.
    #[test]
    fn no_login_answer_makes_the_client_panic(
        answers in prop::collection::vec(answer(), 1..8),
        login in prop::sample::select(vec![None, Some(LoginKind::Tpap), Some(LoginKind::Secure), Some(LoginKind::Legacy)]),
    ) {
        runtime().block_on(async {
            let script = answers.clone();
            let cam_side = Scripted::start(Arc::new(move |_, n| script[n % script.len()].clone())).await;
            exercise(&client(cam_side.port(), login)).await
        })?;
    }

    /// A legacy session (plain JSON after login) carries arbitrary answers
    /// to every command.
    #[test]
    fn no_command_answer_makes_the_client_panic(answers in prop::collection::vec(answer(), 1..8)) {
        runtime().block_on(async {
            let script = answers.clone();
            let cam_side = Scripted::start(Arc::new(move |path, n| {
                if path == "/" {
                    (200, br#"{"error_code":0,"result":{"stok":"0123456789abcdef","user_group":"root"}}"#.to_vec())
                } else {
                    script[n % script.len()].clone()
                }
            }))
            .await;
            exercise(&client(cam_side.port(), Some(LoginKind::Legacy))).await
        })?;
    }
}

/// The scripted legacy session does reach the command parsers: a
/// well-formed answer is read as one.
#[tokio::test]
async fn the_scripted_legacy_session_reaches_the_command_answers() {
    let cam_side = Scripted::start(Arc::new(|path, _| {
        if path == "/" {
            (200, br#"{"error_code":0,"result":{"stok":"0123456789abcdef","user_group":"root"}}"#.to_vec())
        } else {
            let v = json!({"error_code": 0, "result": {"responses": [{"method": "getDeviceInfo", "error_code": 0,
                "result": {"device_info": {"basic_info": {"device_model": "C220", "sw_version": "1.2.5"}}}}]}});
            (200, v.to_string().into_bytes())
        }
    }))
    .await;
    let info = client(cam_side.port(), Some(LoginKind::Legacy))
        .device_info()
        .await
        .unwrap();
    assert_eq!(
        (info.model.as_str(), info.firmware.as_str()),
        ("C220", "1.2.5")
    );
}
