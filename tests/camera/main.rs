//! Camera actuation against emulators: our Tapo and ONVIF clients, the
//! same scenarios with the independent PyPI clients (pytapo,
//! onvif-zeep-async), and the behaviour executor driven by a controller
//! episode.

#[path = "../common/mod.rs"]
#[allow(dead_code)]
mod common;
mod executor;
mod onvif;
mod onvif_emu;
mod pytapo;
mod tapo;
mod tapo_emu;
