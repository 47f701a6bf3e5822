//! The tests' HTTP servers in `tests/support` (Python, as child
//! processes): the ntfy server with a contact's phone (python-ntfy), and
//! the Pushover server.

#![allow(dead_code)]

use crate::common::{Daemon, python};
use serde_json::Value;
use std::process::Command;

/// A server in tests/support on a free port (it prints "listening PORT"):
/// the child and its base URL.
pub fn py_server(script: &str, args: &[&str]) -> (Daemon, String) {
    py_server_on(script, 0, args)
}

/// A test server on `port` (0: any).
pub fn py_server_on(script: &str, port: u16, args: &[&str]) -> (Daemon, String) {
    use std::io::BufRead as _;
    let path = format!("{}/tests/support/{script}", env!("CARGO_MANIFEST_DIR"));
    let mut child = Command::new(python())
        .arg(path)
        .arg(port.to_string())
        .args(args)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    let port = first.trim().strip_prefix("listening ").unwrap().to_owned();
    (Daemon(child), format!("http://127.0.0.1:{port}"))
}

/// The ntfy server in tests/support, as a child process.
pub struct Ntfy {
    /// Killed when dropped.
    _child: Daemon,
    pub base: String,
}

impl Ntfy {
    pub fn start() -> Ntfy {
        let (_child, base) = py_server("ntfy_server.py", &[]);
        Ntfy { _child, base }
    }

    /// What a phone subscribed to `topic` has (python-ntfy), and with
    /// `tap`, the newest button pressed.
    pub fn phone(&self, topic: &str, tap: bool) -> Vec<Value> {
        let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/support/ntfy_phone.py");
        let mut c = Command::new(python());
        c.args([script, &self.base, topic]);
        if tap {
            c.arg("--tap");
        }
        let out = c.output().unwrap();
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .filter_map(|l| serde_json::from_str(l).ok())
            .collect()
    }

    pub fn messages(&self, topic: &str) -> Vec<Value> {
        self.phone(topic, false)
            .into_iter()
            .filter(|m| m["event"] == "message")
            .collect()
    }
}

/// The Pushover server in tests/support, as a child process.
pub struct PushoverServer {
    /// Killed when dropped.
    _child: Daemon,
    pub base: String,
}

impl PushoverServer {
    pub fn start(token: &str) -> PushoverServer {
        PushoverServer::start_on(0, token)
    }

    pub fn start_on(port: u16, token: &str) -> PushoverServer {
        let (_child, base) = py_server_on("pushover_server.py", port, &[token]);
        PushoverServer { _child, base }
    }

    pub fn messages(&self) -> Vec<Value> {
        let out = Command::new("curl")
            .arg("-s")
            .arg(format!("{}/test/messages", self.base))
            .output()
            .unwrap();
        serde_json::from_slice::<Value>(&out.stdout)
            .unwrap_or(Value::Null)
            .as_array()
            .cloned()
            .unwrap_or_default()
    }
}
