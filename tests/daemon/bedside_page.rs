//! The bedside page in a real browser (Debian's headless Chromium, driven
//! over WebDriver by chromedriver) against a real controller and API.

use crate::webdriver::Driver;
use nuni::api;
use nuni::clock::SystemClock;
use nuni::controller::ControllerConfig;
use nuni::controller::driver;
use serde_json::{Value, json};
use std::sync::Arc;
use std::time::Duration;
use tokio_util::sync::CancellationToken;

struct Page {
    wd: Driver,
    s: String,
    handle: nuni::controller::driver::DriverHandle,
    alerts: Arc<std::sync::atomic::AtomicUsize>,
    stop: CancellationToken,
}

impl Drop for Page {
    fn drop(&mut self) {
        self.stop.cancel();
    }
}

async fn open_page(wait: Duration) -> Page {
    let mut cfg = ControllerConfig::default();
    cfg.timings.ask = Duration::from_millis(300);
    cfg.timings.wait = wait;
    let stop = CancellationToken::new();
    let d = driver::spawn(cfg, Arc::new(SystemClock::new()), 1, stop.clone());
    let alerts = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let (mut outputs, count) = (d.outputs, alerts.clone());
    tokio::spawn(async move {
        while let Some(o) = outputs.recv().await {
            if let nuni::controller::Action::PublishAlert { .. } = o.action {
                count.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
            }
        }
    });
    let handle = d.handle.clone();
    let ctx = crate::api::context_with(d.handle, Some("tok"));
    let (addr, _t) = api::serve("127.0.0.1:0".parse().unwrap(), ctx, stop.clone())
        .await
        .unwrap();
    let (wd, s) = Driver::start().await;
    wd.cmd(
        reqwest::Method::POST,
        &format!("/session/{s}/url"),
        json!({"url": format!("http://{addr}/")}),
    )
    .await;
    Page {
        wd,
        s,
        handle,
        alerts,
        stop,
    }
}

impl Page {
    /// Ends the browser session.
    async fn close(&self) {
        let session = format!("/session/{}", self.s);
        self.wd
            .cmd(reqwest::Method::DELETE, &session, Value::Null)
            .await;
    }

    async fn screenshot(&self, name: &str) {
        self.wd.screenshot(&self.s, name).await;
    }

    async fn cue(&self) {
        self.handle
            .send(nuni::controller::Event::Cue {
                cue: nuni::cue::DistressCue::Headache,
                path: nuni::cue::CuePath::Injected,
            })
            .await
            .unwrap();
    }
}

#[tokio::test]
async fn the_page_shows_the_question_and_the_button_answers_it() {
    let p = open_page(Duration::from_secs(20)).await;
    let (wd, s) = (&p.wd, p.s.as_str());
    let status = wd.element(s, "#status").await;
    wd.until_text(s, &status, "Watching").await;
    let prompt = wd.element(s, "#prompt").await;
    let live = wd
        .cmd(
            reqwest::Method::GET,
            &format!("/session/{s}/element/{prompt}/attribute/aria-live"),
            Value::Null,
        )
        .await;
    assert_eq!(live, "assertive");
    let button = wd.element(s, "#okay").await;
    let displayed = |v: Value| v.as_bool().unwrap_or(false);
    let path = format!("/session/{s}/element/{button}/displayed");
    assert!(!displayed(
        wd.cmd(reqwest::Method::GET, &path, Value::Null).await
    ));

    // A cue: the question appears at once, the button when Wait1 opens.
    p.cue().await;
    wd.until_text(s, &prompt, "Are you okay?").await;
    wd.until_text(s, &button, "I'm okay").await;
    assert!(displayed(
        wd.cmd(reqwest::Method::GET, &path, Value::Null).await
    ));
    wd.until_text(s, &status, "Waiting for your answer").await;
    p.screenshot("bedside-asking.png").await;

    wd.cmd(
        reqwest::Method::POST,
        &format!("/session/{s}/element/{button}/click"),
        json!({}),
    )
    .await;
    wd.until_text(s, &prompt, "Okay. Rest well.").await;
    assert_eq!(
        p.handle.view().borrow().state,
        nuni::controller::State::Standdown
    );
    p.screenshot("bedside-standdown.png").await;
    wd.until_text(s, &status, "Watching").await;
    assert_eq!(
        p.alerts.load(std::sync::atomic::Ordering::SeqCst),
        0,
        "an answered episode sends no alert"
    );
    p.close().await;
}

#[tokio::test]
async fn silence_ends_in_the_alert_state_on_the_page() {
    let p = open_page(Duration::from_millis(800)).await;
    let (wd, s) = (&p.wd, p.s.as_str());
    let status = wd.element(s, "#status").await;
    wd.until_text(s, &status, "Watching").await;
    let prompt = wd.element(s, "#prompt").await;
    p.cue().await;
    wd.until_text(s, &prompt, "Can you hear me?").await;
    wd.until_text(s, &prompt, "I've told them. I'll stay with you.")
        .await;
    wd.until_text(s, &status, "Alert sent: help has been told")
        .await;
    p.screenshot("bedside-alert-sent.png").await;
    assert_eq!(p.alerts.load(std::sync::atomic::Ordering::SeqCst), 1);
    p.close().await;
}

#[tokio::test]
async fn company_in_the_room_shows_on_the_page_and_holds_the_question() {
    let p = open_page(Duration::from_secs(20)).await;
    let (wd, s) = (&p.wd, p.s.as_str());
    let status = wd.element(s, "#status").await;
    wd.until_text(s, &status, "Watching").await;
    let prompt = wd.element(s, "#prompt").await;
    let company = |present| nuni::controller::Event::Company { present };
    p.handle.send(company(true)).await.unwrap();
    wd.until_text(
        s,
        &status,
        "Watching · someone is with you: questions paused",
    )
    .await;
    // A cue while someone is with them: recorded, no question.
    p.cue().await;
    p.handle.ping().await.unwrap();
    assert_eq!(wd.text(s, &prompt).await, "");
    assert_eq!(
        p.handle.view().borrow().state,
        nuni::controller::State::Idle
    );
    p.screenshot("bedside-company.png").await;
    // They leave: the next cue is asked about.
    p.handle.send(company(false)).await.unwrap();
    wd.until_text(s, &status, "Watching").await;
    p.cue().await;
    wd.until_text(s, &prompt, "Are you okay?").await;
    p.close().await;
}
