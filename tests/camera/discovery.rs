//! Finding cameras (ONVIF WS-Discovery) on loopback: `nuni discover` finds
//! the tests' responder, Home Assistant's WSDiscovery client finds the
//! same responder (so it answers as cameras do), and `nuni discover` finds
//! a camera WSDiscovery itself announces (so nuni probes as clients do).

use crate::common;
use crate::pyclient;
use crate::wsd_emu::Responder;
use serde_json::Value;

/// `nuni discover` on loopback: the cameras it printed as JSON.
fn discover(wait: &str) -> Vec<Value> {
    let out = common::nuni()
        .args([
            "discover",
            "--interface",
            "127.0.0.1",
            "--wait",
            wait,
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice::<Vec<Value>>(&out.stdout).unwrap()
}

fn with_endpoint<'a>(found: &'a [Value], endpoint: &str) -> Option<&'a Value> {
    found.iter().find(|c| c["endpoint"] == endpoint)
}

#[test]
fn nuni_discover_finds_a_camera_on_the_network_with_its_name_model_and_service() {
    let xaddr = "http://127.0.0.1:2020/onvif/device_service";
    let cam = Responder::start(xaddr, "Bedroom camera", "C220");
    let found = discover("1.5");
    let c = with_endpoint(&found, &cam.endpoint)
        .unwrap_or_else(|| panic!("{} not among {found:?}", cam.endpoint));
    assert_eq!(c["name"], "Bedroom camera");
    assert_eq!(c["hardware"], "C220");
    assert_eq!(c["xaddrs"], serde_json::json!([xaddr]));
    assert_eq!(c["from"], "127.0.0.1");
    // Each camera once, though the probe went out three times.
    assert_eq!(
        found
            .iter()
            .filter(|f| f["endpoint"] == cam.endpoint)
            .count(),
        1
    );
    assert!(cam.answered.load(std::sync::atomic::Ordering::Relaxed) >= 1);
    // In words too.
    let out = common::nuni()
        .args(["discover", "--interface", "127.0.0.1", "--wait", "1"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.lines().any(|l| l.starts_with("127.0.0.1  Bedroom camera  model C220  http://127.0.0.1:2020/")),
        "{text}"
    );
}

#[test]
fn a_bad_wait_is_refused_in_words() {
    let out = common::nuni()
        .args(["discover", "--wait", "0"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("--wait must be between 0.1 and 60 seconds")
    );
}

#[tokio::test]
async fn home_assistants_wsdiscovery_finds_the_emulated_camera() {
    let xaddr = "http://127.0.0.1:2021/onvif/device_service";
    let cam = Responder::start(xaddr, "Nightstand", "C220");
    let steps = pyclient::run("wsd_client.py", &["probe".into(), "2".into()]).await;
    let found: Vec<&Value> = steps
        .iter()
        .filter(|s| s.name == "found")
        .map(|s| &s.result)
        .collect();
    let c = found
        .iter()
        .find(|c| c["endpoint"] == cam.endpoint)
        .unwrap_or_else(|| panic!("{} not among {found:?}", cam.endpoint));
    assert_eq!(c["xaddrs"], serde_json::json!([xaddr]));
    let scopes = c["scopes"].as_array().unwrap();
    assert!(
        scopes
            .iter()
            .any(|s| s == "onvif://www.onvif.org/hardware/C220"),
        "{scopes:?}"
    );
    assert!(steps.iter().any(|s| s.name == "done" && s.ok));
}

#[test]
fn nuni_discover_finds_a_camera_wsdiscovery_announces() {
    use std::io::BufRead as _;
    let xaddr = "http://127.0.0.1:2022/onvif/device_service";
    let script = format!("{}/tests/support/wsd_client.py", env!("CARGO_MANIFEST_DIR"));
    let mut publisher = std::process::Command::new(common::python())
        .args([script.as_str(), "publish", "8", xaddr, "Py camera", "C220"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Probed once it says it is announcing.
    let mut lines = std::io::BufReader::new(publisher.stdout.take().unwrap()).lines();
    let first: Value = serde_json::from_str(&lines.next().unwrap().unwrap()).unwrap();
    assert_eq!(first["step"], "published", "{first}");
    let found = discover("2.5");
    let _ = publisher.kill();
    let _ = publisher.wait();
    let c = found
        .iter()
        .find(|c| c["xaddrs"] == serde_json::json!([xaddr]))
        .unwrap_or_else(|| panic!("WSDiscovery's camera not among {found:?}"));
    assert_eq!(c["name"], "Py camera");
    assert_eq!(c["hardware"], "C220");
    assert_eq!(c["endpoint"], first["result"]["epr"]);
}
