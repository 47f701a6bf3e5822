//! Nuni: a question-first bedside monitor. See ARCHITECTURE.md for the map.

// Input from outside the process must never panic the daemon: no unwrap()
// outside tests (clippy.toml allows it in them).
#![warn(clippy::unwrap_used)]

pub mod alert;
pub mod annotate;
pub mod api;
pub mod backoff;
pub mod camera;
pub mod clock;
pub mod config;
pub mod controller;
pub mod cue;
pub mod daemon;
pub mod demo;
pub mod eval;
pub(crate) mod fault;
pub mod logging;
pub mod metrics;
pub mod perception;
pub mod records;
pub mod script;
pub mod source;
pub mod store;
pub(crate) mod supervise;
pub mod trials;
