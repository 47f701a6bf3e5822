//! Camera command latency over loopback against the Tapo emulator, per
//! login generation: the first command (detection + login + command) and
//! a steady command (one TLS connection, one encrypted request). This is
//! our side's cost; a real camera adds its own (and Wi-Fi) on top.
//! `cargo bench --bench camera` (without --bench: a 5-sample smoke run).

mod support;
use support::summary;

#[path = "../tests/camera/tapo_emu.rs"]
#[allow(dead_code)]
mod tapo_emu;

use std::time::{Duration, Instant};

use nuni::camera::tapo::{Tapo, TapoConfig};
use tapo_emu::{Config, Emulator, Login};

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let (logins, commands) = if full { (20, 200) } else { (2, 5) };
    let rt = support::runtime();
    rt.block_on(async {
        for (login, name) in [
            (Login::Legacy, "legacy"),
            (Login::Secure, "secure"),
            (Login::Tpap, "tpap"),
        ] {
            let emu = Emulator::start(Config::new(login, "bench-pw")).await;
            let client = || {
                Tapo::new(TapoConfig {
                    host: "127.0.0.1".into(),
                    port: emu.port(),
                    username: "admin".into(),
                    password: "bench-pw".into(),
                    login: None,
                    timeout: Duration::from_secs(5),
                })
                .unwrap()
            };
            let mut first = Vec::new();
            for _ in 0..logins {
                let cam = client();
                let t = Instant::now();
                cam.move_by(1, 0).await.unwrap();
                first.push(t.elapsed());
                emu.dev().pan = 0.0;
            }
            summary(&format!("{name}: detect + login + first command"), first);
            let cam = client();
            cam.move_by(1, 0).await.unwrap();
            let mut steady = Vec::new();
            for i in 0..commands {
                let t = Instant::now();
                cam.move_by(if i % 2 == 0 { -1 } else { 1 }, 0)
                    .await
                    .unwrap();
                steady.push(t.elapsed());
            }
            summary(&format!("{name}: command on a live session"), steady);
        }
    });
}
