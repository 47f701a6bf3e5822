//! A headless Chromium (Debian's, driven over WebDriver by chromedriver)
//! for the tests of nuni's pages: the bedside page, the setup page.
// Each test crate uses its own part of it.
#![allow(dead_code)]

use serde_json::{Value, json};
use std::process::{Command, Stdio};
use std::time::Duration;

pub struct Driver {
    http: reqwest::Client,
    base: String,
    child: std::process::Child,
}

impl Drop for Driver {
    fn drop(&mut self) {
        let group = format!("-{}", self.child.id());
        let _ = Command::new("kill").args(["-KILL", "--", &group]).status();
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Driver {
    pub async fn start() -> (Driver, String) {
        assert!(
            std::path::Path::new("/usr/bin/chromium").exists(),
            "/usr/bin/chromium not found: run scripts/setup"
        );
        let port = crate::common::free_port();
        use std::os::unix::process::CommandExt as _;
        // Its own process group, so the browser it starts dies with it.
        let child = Command::new("chromedriver")
            .arg(format!("--port={port}"))
            .process_group(0)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("chromedriver not found: run scripts/setup");
        let d = Driver {
            http: reqwest::Client::new(),
            base: format!("http://127.0.0.1:{port}"),
            child,
        };
        let profile = tempfile::tempdir().unwrap().keep();
        let caps = json!({"capabilities": {"alwaysMatch": {"browserName": "chrome", "goog:chromeOptions": {
            "binary": "/usr/bin/chromium",
            "args": ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                     "--disable-background-networking", "--disable-component-update", "--disable-sync",
                     "--window-size=1280,800", format!("--user-data-dir={}", profile.display())]}}}});
        let mut session = Value::Null;
        for _ in 0..100 {
            if let Ok(r) = d
                .http
                .post(format!("{}/session", d.base))
                .body(caps.to_string())
                .send()
                .await
            {
                session = serde_json::from_str(&r.text().await.unwrap()).unwrap();
                break;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        let id = session["value"]["sessionId"]
            .as_str()
            .expect("no WebDriver session")
            .to_owned();
        (d, id)
    }

    pub async fn cmd(&self, method: reqwest::Method, path: &str, body: Value) -> Value {
        let mut req = self
            .http
            .request(method.clone(), format!("{}{path}", self.base));
        if method != reqwest::Method::GET {
            req = req
                .header("content-type", "application/json")
                .body(body.to_string());
        }
        let text = req.send().await.unwrap().text().await.unwrap();
        serde_json::from_str::<Value>(&text).unwrap()["value"].clone()
    }

    pub async fn element(&self, s: &str, css: &str) -> String {
        self.find(s, css)
            .await
            .unwrap_or_else(|| panic!("no element {css}"))
    }

    pub async fn text(&self, s: &str, el: &str) -> String {
        self.cmd(
            reqwest::Method::GET,
            &format!("/session/{s}/element/{el}/text"),
            Value::Null,
        )
        .await
        .as_str()
        .unwrap_or_default()
        .to_owned()
    }

    pub async fn until_text(&self, s: &str, el: &str, want: &str) {
        crate::common::until(&format!("the page to show {want:?}"), async || {
            (self.text(s, el).await == want).then_some(())
        })
        .await
    }

    /// A screenshot of the session's page, saved under the target's
    /// temporary folder as `name` (looked at by people, not compared).
    pub async fn screenshot(&self, s: &str, name: &str) -> std::path::PathBuf {
        use base64::Engine as _;
        let png = self
            .cmd(
                reqwest::Method::GET,
                &format!("/session/{s}/screenshot"),
                Value::Null,
            )
            .await;
        let path = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
        std::fs::write(
            &path,
            base64::engine::general_purpose::STANDARD
                .decode(png.as_str().unwrap())
                .unwrap(),
        )
        .unwrap();
        path
    }

    /// Types `text` into the element found by `css`, after clearing it.
    pub async fn type_into(&self, s: &str, css: &str, text: &str) {
        let el = self.element(s, css).await;
        self.cmd(
            reqwest::Method::POST,
            &format!("/session/{s}/element/{el}/clear"),
            json!({}),
        )
        .await;
        self.cmd(
            reqwest::Method::POST,
            &format!("/session/{s}/element/{el}/value"),
            json!({"text": text}),
        )
        .await;
    }

    pub async fn click(&self, s: &str, css: &str) {
        let el = self.element(s, css).await;
        self.cmd(
            reqwest::Method::POST,
            &format!("/session/{s}/element/{el}/click"),
            json!({}),
        )
        .await;
    }

    /// Waits until the element found by `css` holds text containing `want`.
    pub async fn until_contains(&self, s: &str, css: &str, want: &str) -> String {
        crate::common::until(&format!("{css} to say {want:?}"), async || {
            let el = self.find(s, css).await?;
            let t = self.text(s, &el).await;
            t.contains(want).then_some(t)
        })
        .await
    }

    /// What the input found by `css` holds now.
    pub async fn value(&self, s: &str, css: &str) -> Value {
        let el = self.element(s, css).await;
        self.cmd(
            reqwest::Method::GET,
            &format!("/session/{s}/element/{el}/property/value"),
            Value::Null,
        )
        .await
    }

    /// The element found by `css`, if there is one now.
    pub async fn find(&self, s: &str, css: &str) -> Option<String> {
        let v = self
            .cmd(
                reqwest::Method::POST,
                &format!("/session/{s}/element"),
                json!({"using": "css selector", "value": css}),
            )
            .await;
        v.as_object()?
            .iter()
            .find(|(k, _)| k.starts_with("element-"))
            .and_then(|(_, v)| v.as_str())
            .map(str::to_owned)
    }
}
