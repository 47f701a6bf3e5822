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
mod pytapo;
mod tapo;
mod tapo_emu;
