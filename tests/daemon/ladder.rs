//! The escalation ladder with real processes: three contacts, each a
//! receiver that verifies signatures with the `standardwebhooks` package;
//! an acknowledgement called back signed by that package; a daemon killed
//! with SIGKILL between steps; a contact whose receiver is down for a
//! whole step.

use crate::common::*;
use crate::ntfy::{Ntfy, PushoverServer};
use serde_json::Value;
use std::process::Command;
use std::time::{Duration, Instant};

const SECRETS: [&str; 3] = [
    "whsec_MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw",
    "whsec_AfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw",
    "whsec_BfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw",
];
const NAMES: [&str; 3] = ["anna", "ben", "carl"];

/// A daemon whose ladder is anna, then ben, then carl, `step_s` apart, on
/// receivers at `ports`; quick questions (the alert 2.6 s after a cue).
fn config(dir: &std::path::Path, ports: [u16; 3], step_s: f64) -> std::path::PathBuf {
    let mut rest = String::from(
        "[api]\nlisten = \"127.0.0.1:0\"\ntoken = { value = \"tok\" }\n[controller]\nask_s = 0.3\nwait_s = 1.0\n[alerts]\nretry_initial_s = 0.2\nretry_max_s = 0.5\nladder_repeat_s = 30.0\n",
    );
    for i in 0..3 {
        rest.push_str(&format!(
            "[[alerts.webhook]]\nname = \"{}\"\nurl = \"http://127.0.0.1:{}/hook\"\nsecret = {{ value = \"{}\" }}\n",
            NAMES[i], ports[i], SECRETS[i]
        ));
    }
    for name in NAMES {
        rest.push_str(&format!(
            "[[alerts.ladder]]\ntargets = [\"{name}\"]\nack_within_s = {step_s}\n"
        ));
    }
    let cfg = dir.join("nuni.toml");
    std::fs::write(
        &cfg,
        format!(
            "[daemon]\nstate_dir = \"{}\"\n{}",
            dir.join("state").display(),
            rest
        ),
    )
    .unwrap();
    cfg
}

/// A config of quick questions, the API with a token, and `contacts` (the
/// webhooks and the ladder), in `dir`.
fn contacts(dir: &std::path::Path, contacts: &str) -> std::path::PathBuf {
    let cfg = dir.join("nuni.toml");
    std::fs::write(
        &cfg,
        format!(
            "[daemon]\nstate_dir = \"{}\"\n[api]\nlisten = \"127.0.0.1:0\"\ntoken = {{ value = \"tok\" }}\n\
             [controller]\nask_s = 0.3\nwait_s = 1.0\n{contacts}",
            dir.join("state").display()
        ),
    )
    .unwrap();
    cfg
}

/// The daemon on `cfg` (checked first), with a fall injected.
fn fallen(cfg: &std::path::Path) -> (Daemon, String, std::sync::mpsc::Receiver<String>) {
    succeeds(nuni().arg("check-config").arg(cfg));
    let (daemon, base, log) = start(cfg);
    post(
        &base,
        "/api/v1/inject",
        r#"{"event":"cue","cue":"possible_collapse","path":"injected"}"#,
    );
    (daemon, base, log)
}

/// The daemon, its API's base URL, and its log (kept open so the daemon
/// can write it).
fn start(cfg: &std::path::Path) -> (Daemon, String, std::sync::mpsc::Receiver<String>) {
    let mut child = json_daemon(cfg).spawn().unwrap();
    let lines = stderr_lines(&mut child);
    let mut seen = Vec::new();
    let l = wait_for(&lines, "local API listening", &mut seen);
    let v: Value = serde_json::from_str(&l).unwrap();
    (
        Daemon(child),
        format!("http://{}", v["address"].as_str().unwrap()),
        lines,
    )
}

/// How long after the alert `id` its message `id{suffix}` was committed,
/// in milliseconds.
fn committed_after(state: &std::path::Path, id: &str, suffix: &str) -> i64 {
    let at = committed(state);
    let when = |suffix: &str| {
        at.iter()
            .find(|(i, _)| *i == format!("{id}{suffix}"))
            .unwrap()
            .1
    };
    (when(suffix) - when("")).num_milliseconds()
}

/// `step` reached its receiver within `ms` of step 1 (the receivers' clock).
fn step_on_time((t1, t): (Instant, Instant), ms: std::ops::Range<u64>, step: &str) {
    let gap = t - t1;
    assert!(
        gap >= Duration::from_millis(ms.start) && gap < Duration::from_millis(ms.end),
        "{step} {gap:?} after step 1"
    );
}

/// Step 2 was committed `ms` after step 1, to the millisecond.
fn step_committed_on_time(after_ms: i64, ms: std::ops::Range<i64>) {
    assert!(
        ms.contains(&after_ms),
        "step 2 committed {after_ms} ms after step 1"
    );
}

/// Every outbox message, as `nuni alerts --json` shows it.
fn alerts_json(state: &std::path::Path) -> Vec<Value> {
    let out = succeeds(nuni().args(["alerts", "--json", "--state-dir"]).arg(state));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    v.as_array().unwrap().clone()
}

/// The alert that holds the ladder (its status, who acknowledged).
fn ladder_alert(state: &std::path::Path) -> Value {
    alerts_json(state)
        .into_iter()
        .find(|a| a["ladder"].is_object())
        .unwrap()
}

/// When each outbox message was committed, by id (`nuni alerts --json`).
fn committed(state: &std::path::Path) -> Vec<(String, chrono::DateTime<chrono::Utc>)> {
    alerts_json(state)
        .iter()
        .map(|a| {
            let at = chrono::DateTime::parse_from_rfc3339(a["created"].as_str().unwrap()).unwrap();
            (
                a["alert_id"].as_str().unwrap().to_owned(),
                at.with_timezone(&chrono::Utc),
            )
        })
        .collect()
}

fn post(base: &str, path: &str, body: &str) -> (u16, Value) {
    let out = Command::new("curl")
        .args([
            "-s",
            "-w",
            "\n%{http_code}",
            "-X",
            "POST",
            "-H",
            "Authorization: Bearer tok",
        ])
        .args(["-H", "content-type: application/json", "-d", body])
        .arg(format!("{base}{path}"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    let (body, code) = text.rsplit_once('\n').unwrap();
    (
        code.parse().unwrap(),
        serde_json::from_str(body).unwrap_or(Value::Null),
    )
}

fn get(base: &str, path: &str) -> Value {
    let out = Command::new("curl")
        .arg("-s")
        .arg(format!("{base}{path}"))
        .output()
        .unwrap();
    serde_json::from_slice(&out.stdout).unwrap_or(Value::Null)
}

/// The next verified message at `rx`, and when it came.
fn next(rx: &PyReceiver, what: &str) -> (Value, Instant) {
    let line = rx
        .lines
        .recv_timeout(Duration::from_secs(30))
        .unwrap_or_else(|_| panic!("{what}: nothing came"));
    assert_eq!(line["ok"], true, "{what}: {line}");
    let body: Value = serde_json::from_str(line["body"].as_str().unwrap()).unwrap();
    (
        serde_json::json!({ "id": line["id"], "body": body }),
        Instant::now(),
    )
}

/// The receiver's callback, signed by the `standardwebhooks` package.
fn callback(base: &str, secret: &str, id: &str, body: &str, age_s: f64) -> (u16, Value) {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/support/ack_callback.py");
    let out = Command::new(python())
        .arg(script)
        .arg(format!("{base}/api/v1/ack/callback"))
        .args([secret, id, body, &age_s.to_string()])
        .output()
        .unwrap();
    let v: Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|_| panic!("{}", String::from_utf8_lossy(&out.stderr)));
    (
        v["status"].as_u64().unwrap() as u16,
        serde_json::from_str(v["body"].as_str().unwrap()).unwrap_or(Value::Null),
    )
}

#[test]
fn a_signed_acknowledgement_at_step_2_stops_the_ladder_and_everyone_reached_is_told() {
    let dir = tempfile::tempdir().unwrap();
    let rx: Vec<PyReceiver> = SECRETS.iter().map(|s| PyReceiver::start(0, s)).collect();
    let cfg = config(dir.path(), [rx[0].port, rx[1].port, rx[2].port], 3.0);
    let (_daemon, base, _log) = fallen(&cfg);

    let (step1, t1) = next(&rx[0], "step 1 to anna");
    let id = step1["id"].as_str().unwrap().to_owned();
    assert_eq!(
        step1["body"]["data"]["step"],
        Value::Null,
        "step 1 is the alert as always"
    );
    let (step2, t2) = next(&rx[1], "step 2 to ben");
    assert_eq!(step2["id"], format!("{id}-s2"));
    assert_eq!(step2["body"]["data"]["step"], 2);
    // As the receivers saw it (a halving or a doubling of the 3 s fails),
    // and as nuni committed it, to the millisecond.
    step_on_time((t1, t2), 2_000..5_000, "step 2");
    let step2_after = committed_after(&dir.path().join("state"), &id, "-s2");
    step_committed_on_time(step2_after, 2_990..3_500);

    // Forged (signed with a key no target has), then stale: refused.
    let body = format!(r#"{{"alert_id":"{id}-s2","by":"Ben"}}"#);
    let forged = "whsec_CfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw";
    assert_eq!(callback(&base, forged, "cb-1", &body, 0.0).0, 401);
    assert_eq!(
        callback(&base, SECRETS[1], "cb-1", &body, 600.0).0,
        401,
        "ten minutes old"
    );
    assert_eq!(
        get(&base, "/api/v1/state")["state"],
        "stay",
        "still waiting for someone"
    );
    // Ben's own receiver calls back: taken.
    let (status, taken) = callback(&base, SECRETS[1], "cb-1", &body, 0.0);
    assert_eq!(status, 200, "{taken}");
    assert_eq!(taken["told"], serde_json::json!(["anna", "ben"]));
    // The same callback again: a replay.
    assert_eq!(callback(&base, SECRETS[1], "cb-1", &body, 0.0).0, 409);

    // Both contacts reached are told who is coming; the person sees it.
    for (i, who) in [(0, "anna"), (1, "ben")] {
        let (notice, _) = next(&rx[i], who);
        assert_eq!(notice["id"], format!("{id}-ack"), "{who}");
        assert_eq!(notice["body"]["type"], "nuni.alert.acknowledged");
        assert_eq!(notice["body"]["data"]["message"], "Ben is on the way.");
    }
    let state = get(&base, "/api/v1/state");
    assert_eq!(state["help"]["text"], "Ben is on the way.", "{state}");
    assert_eq!(
        state["state"], "stay",
        "acknowledged is not arrived: the stay waits for Ben"
    );

    // Step 3 is never sent: the ladder is acknowledged in the outbox, and
    // `nuni alerts` says by whom.
    let alerts = alerts_json(&dir.path().join("state"));
    let ids: Vec<&str> = alerts
        .iter()
        .map(|a| a["alert_id"].as_str().unwrap())
        .collect();
    assert!(!ids.iter().any(|i| i.ends_with("-s3")), "{ids:?}");
    let first = alerts
        .iter()
        .find(|a| a["alert_id"] == id.as_str())
        .unwrap();
    assert_eq!(first["ladder"]["acknowledged"]["by"], "Ben");
    assert_eq!(first["ladder"]["acknowledged"]["via"], "ben");
    let text = succeeds(
        nuni()
            .args(["alerts", "--state-dir"])
            .arg(dir.path().join("state")),
    );
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(text.contains("acknowledged by Ben (via ben)"), "{text}");
    assert!(rx[2].lines.try_recv().is_err(), "carl was never called");
}

#[test]
fn sigkill_between_steps_resumes_the_ladder_on_time_and_a_receiver_down_for_a_step_gets_it_later() {
    let dir = tempfile::tempdir().unwrap();
    let anna = PyReceiver::start(0, SECRETS[0]);
    // Ben's receiver is down until after his step is due.
    let ben_port = free_port();
    let carl = PyReceiver::start(0, SECRETS[2]);
    let cfg = config(dir.path(), [anna.port, ben_port, carl.port], 4.0);
    let (daemon, base, _log) = start(&cfg);
    post(
        &base,
        "/api/v1/inject",
        r#"{"event":"cue","cue":"possible_collapse","path":"injected"}"#,
    );
    let (step1, t1) = next(&anna, "step 1");
    let id = step1["id"].as_str().unwrap().to_owned();
    // Killed a second into the wait for step 2, started again at once.
    std::thread::sleep(Duration::from_secs(1));
    let mut daemon = daemon;
    daemon.0.kill().unwrap();
    let _ = daemon.0.wait();
    let (_daemon, _base, _log2) = start(&cfg);
    // Step 3 comes on time (4 s after step 2, 8 s after step 1), although
    // step 2's receiver never answered.
    let (step3, t3) = next(&carl, "step 3");
    assert_eq!(step3["id"], format!("{id}-s3"));
    step_on_time((t1, t3), 6_000..11_000, "step 3");
    // Step 2 was committed 4 s after step 1 as the ladder says, not 4 s
    // after the restart (the wait went on across the SIGKILL).
    let step2_after = committed_after(&dir.path().join("state"), &id, "-s2");
    step_committed_on_time(step2_after, 3_990..4_600);
    // Ben comes back: his step arrives, once, with its id.
    let ben = PyReceiver::start(ben_port, SECRETS[1]);
    let (step2, _) = next(&ben, "step 2, late");
    assert_eq!(step2["id"], format!("{id}-s2"));
    // Anna had step 1 once: the restart sent nothing again.
    assert!(anna.lines.try_recv().is_err(), "anna got step 1 twice");
}

#[test]
fn an_ntfy_contact_presses_on_my_way_and_a_forged_press_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let ntfy = Ntfy::start();
    let n = &ntfy.base;
    let cfg = contacts(
        dir.path(),
        &format!(
            "[[alerts.webhook]]\nname = \"anna\"\nkind = \"ntfy\"\nurl = \"{n}/anna-alerts\"\nreply_url = \"{n}/nuni-acks\"\nperson = \"Anna\"\n\
             [[alerts.webhook]]\nname = \"ben\"\nkind = \"ntfy\"\nurl = \"{n}/ben-alerts\"\nreply_url = \"{n}/nuni-acks\"\nperson = \"Ben\"\n\
             [[alerts.ladder]]\ntargets = [\"anna\"]\nack_within_s = 3\n\
             [[alerts.ladder]]\ntargets = [\"ben\"]\nack_within_s = 60\n"
        ),
    );
    let (_daemon, base, log) = fallen(&cfg);
    let mut seen = Vec::new();

    // Step 1 to Anna, with the button; step 2 to Ben, three seconds on.
    let alert = eventually("Anna's alert", || ntfy.messages("anna-alerts").pop());
    assert_eq!(alert["priority"], 5, "{alert}");
    let button = &alert["actions"][0];
    assert_eq!(button["action"], "http", "{alert}");
    assert_eq!(button["label"], "I'm on my way");
    assert_eq!(button["url"], format!("{n}/nuni-acks"));
    let ben = eventually("Ben's step", || ntfy.messages("ben-alerts").pop());
    let body = ben["actions"][0]["body"].as_str().unwrap().to_owned();
    let id = body.split(' ').nth(1).unwrap().to_owned();
    assert!(id.ends_with("-s2"), "{body}");

    // Anyone can publish to a topic: a press without this device's token
    // is refused and changes nothing.
    let forged = format!("ack {id} ben AAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAA");
    let out = Command::new("curl")
        .args(["-s", "-d", &forged, &format!("{n}/nuni-acks")])
        .output()
        .unwrap();
    assert!(out.status.success());
    wait_for(&log, "its token is not this device's", &mut seen);
    assert_eq!(get(&base, "/api/v1/state")["state"], "stay");

    // Ben presses the button on his phone.
    let pressed = ntfy.phone("ben-alerts", true);
    assert!(pressed.iter().any(|m| m["status"] == 200), "{pressed:?}");
    let state = eventually("the person told", || {
        let s = get(&base, "/api/v1/state");
        (s["help"]["text"] == "Ben is on the way.").then_some(s)
    });
    assert_eq!(state["state"], "stay", "acknowledged is not arrived");
    // Both are told, without a button this time.
    for topic in ["anna-alerts", "ben-alerts"] {
        let notice = eventually("the notice", || {
            ntfy.messages(topic)
                .into_iter()
                .find(|m| m["message"] == "Ben is on the way.")
        });
        assert!(notice.get("actions").is_none(), "{notice}");
    }
    let first = ladder_alert(&dir.path().join("state"));
    assert_eq!(first["ladder"]["acknowledged"]["by"], "Ben");
    assert_eq!(first["ladder"]["acknowledged"]["via"], "ben (ntfy)");
}

#[test]
fn the_test_servers_speak_the_services_protocols_as_their_clients_know_them() {
    let po = PushoverServer::start("apptok");
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/support/pushover_check.py"
    );
    let out = Command::new(python())
        .args([script, &po.base, "apptok", "uUser"])
        .output()
        .unwrap();
    let v: Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|_| panic!("{}", String::from_utf8_lossy(&out.stderr)));
    assert_eq!(v["sent"]["status"], 1, "{v}");
    assert_eq!(v["before"]["acknowledged"], 0, "{v}");
    assert_eq!(v["after"]["acknowledged"], 1, "{v}");
    assert_eq!(v["after"]["acknowledged_by"], "uUser", "{v}");
    assert_eq!(v["cancelled"]["status"], 1, "{v}");
    let ntfy = Ntfy::start();
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/support/ntfy_phone.py");
    let out = Command::new(python())
        .args([
            script,
            &ntfy.base,
            "t",
            "--send",
            "hello",
            "https://example.org/acks",
        ])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let m: Value = text
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .find(|v: &Value| v["event"] == "message")
        .unwrap();
    assert_eq!(m["message"], "hello");
    assert_eq!(m["actions"][0]["action"], "http", "{m}");
    assert_eq!(m["actions"][0]["url"], "https://example.org/acks");
    assert_eq!(m["actions"][0]["body"], "hello");
    // JSON publishing (what nuni uses), through Apprise's ntfy plugin: a
    // title and a body in any language arrive as they were sent.
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/support/ntfy_apprise.py");
    let host = ntfy.base.trim_start_matches("http://");
    let out = Command::new(python())
        .args([
            script,
            host,
            "kueche",
            "Nuni (Küche): no answer",
            "Zoë, bitte",
        ])
        .output()
        .unwrap();
    let v: Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|_| panic!("{}", String::from_utf8_lossy(&out.stderr)));
    assert_eq!(v["ok"], true, "{v}");
    let m = ntfy.messages("kueche").pop().expect("published as JSON");
    assert_eq!(m["title"], "Nuni (Küche): no answer", "{m}");
    assert_eq!(m["message"], "Zoë, bitte", "{m}");
}

#[test]
fn a_pushover_emergency_rings_until_acknowledged_then_it_is_cancelled_and_the_family_told() {
    let dir = tempfile::tempdir().unwrap();
    let po = PushoverServer::start("app-token-1");
    let cfg = contacts(
        dir.path(),
        &format!(
            "[alerts]\nladder_repeat_s = 45\n\
             [[alerts.webhook]]\nname = \"family\"\nkind = \"pushover\"\nurl = \"{}/1/messages.json\"\n\
             secret = {{ value = \"app-token-1\" }}\nuser = \"uFamilyGroup\"\nperson = \"Dana\"\n\
             [[alerts.ladder]]\ntargets = [\"family\"]\nack_within_s = 600\n",
            po.base
        ),
    );
    let (_daemon, base, _log) = fallen(&cfg);
    let alert = eventually("the emergency message", || po.messages().pop());
    assert_eq!(alert["priority"], 2, "{alert}");
    assert_eq!(alert["retry"], 45, "the ladder's repeat");
    assert_eq!(alert["expire"], 10800);
    assert_eq!(alert["user"], "uFamilyGroup");
    let receipt = alert["receipt"].as_str().unwrap().to_owned();
    // Someone in the family group acknowledges on their phone.
    post(&po.base, &format!("/test/ack/{receipt}?user=uDana"), "");
    let state = eventually("the acknowledgement polled", || {
        let s = get(&base, "/api/v1/state");
        (s["help"]["text"] == "Dana is on the way.").then_some(s)
    });
    assert_eq!(state["state"], "stay", "acknowledged is not arrived");
    let all = eventually("the notice and the cancel", || {
        let m = po.messages();
        (m.len() == 2 && m[0]["cancelled"] == true).then_some(m)
    });
    assert_eq!(all[1]["message"], "Dana is on the way.");
    assert_eq!(
        all[1]["priority"], 1,
        "a notice does not ring until acknowledged"
    );
    let first = ladder_alert(&dir.path().join("state"));
    assert_eq!(first["ladder"]["acknowledged"]["via"], "family (pushover)");
}

/// A room, a person and a contact's name in any language reach ntfy as
/// they are (JSON publishing), and the contact's button (a name with a
/// space in its token) is taken.
#[test]
fn kueche_and_zoe_reach_ntfy_intact_and_her_button_is_taken() {
    let dir = tempfile::tempdir().unwrap();
    let ntfy = Ntfy::start();
    let n = &ntfy.base;
    let cfg = dir.path().join("nuni.toml");
    std::fs::write(
        &cfg,
        format!(
            "[daemon]\nstate_dir = \"{}\"\nroom = \"Küche\"\n[api]\nlisten = \"127.0.0.1:0\"\ntoken = {{ value = \"tok\" }}\n\
             [controller]\nask_s = 0.3\nwait_s = 1.0\n\
             [[alerts.webhook]]\nname = \"zoë büro\"\nkind = \"ntfy\"\nurl = \"{n}/zoe-alerts\"\nreply_url = \"{n}/nuni-acks\"\nperson = \"Zoë\"\n\
             [[alerts.ladder]]\ntargets = [\"zoë büro\"]\nack_within_s = 60\n",
            dir.path().join("state").display()
        ),
    )
    .unwrap();
    let (_daemon, base, _log) = fallen(&cfg);
    let alert = eventually("Zoë's alert", || ntfy.messages("zoe-alerts").pop());
    assert_eq!(alert["title"], "Nuni (Küche): no answer", "{alert}");
    assert_eq!(alert["priority"], 5, "{alert}");
    assert_eq!(alert["actions"][0]["label"], "I'm on my way", "{alert}");
    let pressed = ntfy.phone("zoe-alerts", true);
    assert!(pressed.iter().any(|m| m["status"] == 200), "{pressed:?}");
    let state = eventually("the person told", || {
        let s = get(&base, "/api/v1/state");
        (s["help"]["text"] == "Zoë is on the way.").then_some(s)
    });
    assert_eq!(state["help"]["by"], "Zoë", "{state}");
    let notice = eventually("the notice", || {
        ntfy.messages("zoe-alerts")
            .into_iter()
            .find(|m| m["message"] == "Zoë is on the way.")
    });
    assert_eq!(notice["title"], "Nuni (Küche): update", "{notice}");
}

/// A daemon whose ladder calls Anna (a signed webhook at `anna_port`,
/// `step_s`), then the family on Pushover at `pushover`.
fn anna_then_pushover(
    dir: &std::path::Path,
    anna_port: u16,
    pushover: &str,
    step_s: f64,
) -> std::path::PathBuf {
    contacts(
        dir,
        &format!(
            "[alerts]\nretry_initial_s = 0.2\nretry_max_s = 0.5\nladder_repeat_s = 45\n\
             [[alerts.webhook]]\nname = \"anna\"\nurl = \"http://127.0.0.1:{anna_port}/hook\"\nsecret = {{ value = \"{}\" }}\n\
             [[alerts.webhook]]\nname = \"family\"\nkind = \"pushover\"\nurl = \"{pushover}/1/messages.json\"\n\
             secret = {{ value = \"app-token-1\" }}\nuser = \"uFamilyGroup\"\nperson = \"Dana\"\n\
             [[alerts.ladder]]\ntargets = [\"anna\"]\nack_within_s = {step_s}\n\
             [[alerts.ladder]]\ntargets = [\"family\"]\nack_within_s = 600\n",
            SECRETS[0],
        ),
    )
}

/// The seconds curl took for an acknowledgement through the API, and what
/// it answered.
fn timed_ack(base: &str, by: &str) -> (f64, u16) {
    let out = Command::new("curl")
        .args([
            "-s",
            "-o",
            "/dev/null",
            "-w",
            "%{http_code} %{time_total}",
            "-X",
            "POST",
        ])
        .args([
            "-H",
            "Authorization: Bearer tok",
            "-H",
            "content-type: application/json",
        ])
        .args(["-d", &format!(r#"{{"by":"{by}"}}"#)])
        .arg(format!("{base}/api/v1/ack"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    let (code, secs) = text.split_once(' ').unwrap();
    (secs.parse().unwrap(), code.parse().unwrap())
}

#[test]
fn an_acknowledgement_while_the_pushover_step_is_pending_means_it_never_rings() {
    let dir = tempfile::tempdir().unwrap();
    let anna = PyReceiver::start(0, SECRETS[0]);
    // Pushover unreachable when its step falls due: the step is pending.
    let port = free_port();
    let cfg = anna_then_pushover(
        dir.path(),
        anna.port,
        &format!("http://127.0.0.1:{port}"),
        2.0,
    );
    let (_daemon, base, log) = fallen(&cfg);
    let mut seen = Vec::new();
    let (step1, _) = next(&anna, "step 1 to anna");
    wait_for_each(
        &log,
        &[
            "the next step is sent",
            "alert delivery failed; retrying until delivered",
        ],
        &mut seen,
    );
    let (secs, code) = timed_ack(&base, "Anna");
    assert_eq!(code, 200);
    // Pushover is back: the emergency step is withdrawn, never sent.
    let po = PushoverServer::start_on(port, "app-token-1");
    let (notice, _) = next(&anna, "Anna's notice");
    assert_eq!(
        notice["id"],
        format!("{}-ack", step1["id"].as_str().unwrap())
    );
    std::thread::sleep(Duration::from_secs(2));
    let rang: Vec<Value> = po
        .messages()
        .into_iter()
        .filter(|m| m["priority"] == 2)
        .collect();
    assert!(rang.is_empty(), "the withdrawn step rang: {rang:?}");
    let alerts = alerts_json(&dir.path().join("state"));
    let s2 = alerts
        .iter()
        .find(|a| a["alert_id"].as_str().unwrap().ends_with("-s2"))
        .unwrap();
    assert_eq!(s2["deliveries"][0]["state"], "withdrawn", "{s2}");
    assert!(secs < 1.0, "{secs}");
}

#[test]
fn an_acknowledgement_is_answered_at_once_with_pushover_stalled_and_no_receipt_is_orphaned() {
    let dir = tempfile::tempdir().unwrap();
    let anna = PyReceiver::start(0, SECRETS[0]);
    let po = PushoverServer::start("app-token-1");
    let cfg = anna_then_pushover(dir.path(), anna.port, &po.base, 1.0);
    let (_daemon, base, _log) = start(&cfg);
    // The first emergency message's answer is lost: nuni sends it again,
    // and knows only the second's receipt.
    post(&po.base, "/test/lose", "");
    post(
        &base,
        "/api/v1/inject",
        r#"{"event":"cue","cue":"possible_collapse","path":"injected"}"#,
    );
    next(&anna, "step 1 to anna");
    let rang = eventually("both emergency messages", || {
        let m: Vec<Value> = po
            .messages()
            .into_iter()
            .filter(|m| m["priority"] == 2)
            .collect();
        (m.len() == 2).then_some(m)
    });
    assert_eq!(
        rang[0]["tags"], rang[1]["tags"],
        "each tagged with its message id"
    );
    // Pushover stalls: every receipt query and cancel waits 5 s.
    post(&po.base, "/test/stall?s=5", "");
    std::thread::sleep(Duration::from_millis(500));
    let (secs, code) = timed_ack(&base, "Anna");
    assert_eq!(code, 200);
    eprintln!(
        "acknowledged in {:.1} ms with Pushover stalled",
        secs * 1000.0
    );
    assert!(
        secs < 0.1,
        "the acknowledgement took {secs} s with Pushover stalled"
    );
    let cancelled = eventually("both cancelled once Pushover answers again", || {
        let m: Vec<Value> = po
            .messages()
            .into_iter()
            .filter(|m| m["priority"] == 2)
            .collect();
        m.iter().all(|m| m["cancelled"] == true).then_some(m)
    });
    assert_eq!(cancelled.len(), 2);
}
