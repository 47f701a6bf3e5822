//! The daemon from outside: the alert outbox and sender against real HTTP
//! receivers, the local API and the bedside page in a real browser, the CLI,
//! the demo, the database's failures, systemd, dying threads, and delivery
//! across restarts.

mod alerts;
mod api;
mod bedside_page;
mod cli;
#[path = "../common/mod.rs"]
mod common;
mod demo;
mod ladder;
mod lifecycle;
#[path = "../common/ntfy.rs"]
mod ntfy;
mod store_failures;
mod systemd;
mod thread_death;
#[path = "../common/webdriver.rs"]
mod webdriver;
mod webhook_delivery;
