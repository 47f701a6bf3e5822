//! Nuni: a question-first bedside monitor. See ARCHITECTURE.md for the map.

pub mod config;
pub mod controller;
pub mod cue;
pub mod daemon;
pub mod logging;
pub mod script;
pub mod trials;
