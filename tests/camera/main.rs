//! Camera actuation against emulators: our Tapo and ONVIF clients, the
//! same scenarios with the independent PyPI clients (pytapo,
//! onvif-zeep-async), and the behaviour executor driven by a controller
//! episode, following the person and sweeping an empty room.

mod cli;
#[path = "../common/mod.rs"]
mod common;
mod daemon;
mod discovery;
mod executor;
mod follow;
#[path = "../common/ntfy.rs"]
mod ntfy;
mod onvif;
mod onvif_emu;
mod pyclient;
mod pytapo;
mod setup;
mod tapo;
mod tapo_emu;
mod tapo_fuzz;
#[path = "../common/webdriver.rs"]
mod webdriver;
mod wsd_emu;

pub use common::until_true as until;
