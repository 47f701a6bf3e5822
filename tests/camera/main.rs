//! Camera actuation against emulators: our Tapo and ONVIF clients, the
//! same scenarios with the independent PyPI clients (pytapo,
//! onvif-zeep-async), and the behaviour executor driven by a controller
//! episode.

mod cli;
#[path = "../common/mod.rs"]
mod common;
mod daemon;
mod executor;
mod onvif;
mod onvif_emu;
mod pyclient;
mod pytapo;
mod tapo;
mod tapo_emu;

use std::time::Duration;

/// Polls `f` every 10 ms for up to 20 s (real time: the emulators and
/// clients do real I/O); panics naming `what` if it never holds.
pub async fn until(what: &str, mut f: impl FnMut() -> bool) {
    let end = std::time::Instant::now() + Duration::from_secs(20);
    while std::time::Instant::now() < end {
        if f() {
            return;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    panic!("timed out waiting for {what}");
}
