//! Camera actuation: the Tapo local API and ONVIF PTZ clients, and the
//! behaviour executor that turns the controller's Table IV behaviours into
//! pan/tilt motion and privacy.

pub(crate) mod breaker;
pub mod cli;
pub mod crypto;
pub mod discovery;
pub mod executor;
pub mod follow;
pub mod onvif;
pub mod ptz;
pub mod recipe;
pub mod tapo;
pub(crate) mod transport;
