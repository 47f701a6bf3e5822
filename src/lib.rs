//! Nuni: a question-first bedside monitor. See ARCHITECTURE.md for the map.
//!
//! The library's interface is [`cli`]: the binary parses its arguments and
//! hands them over. Everything else is crate-private in the shipped build,
//! so rustc reports any code nothing uses. The integration tests and
//! benches reach the modules they exercise through the `internals` feature,
//! which this crate's dev-dependency on itself turns on; those modules are
//! hidden from the docs and are no stable interface.

// Input from outside the process must never panic the daemon: no unwrap()
// outside tests (clippy.toml allows it in them).
#![warn(clippy::unwrap_used)]

pub mod cli;

// Each module twice, once for each build: `pub(crate)` in the shipped build
// (so rustc reports what nothing uses) and `#[doc(hidden)] pub` for the
// tests and benches (feature `internals`). Written out, not made by a
// macro, so that rustfmt and clippy follow every one of them.
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod alert;
#[cfg(not(feature = "internals"))]
pub(crate) mod alert;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod annotate;
#[cfg(not(feature = "internals"))]
pub(crate) mod annotate;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod api;
#[cfg(not(feature = "internals"))]
pub(crate) mod api;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod backoff;
#[cfg(not(feature = "internals"))]
pub(crate) mod backoff;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod camera;
#[cfg(not(feature = "internals"))]
pub(crate) mod camera;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod clip_run;
#[cfg(not(feature = "internals"))]
pub(crate) mod clip_run;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod clock;
#[cfg(not(feature = "internals"))]
pub(crate) mod clock;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod config;
#[cfg(not(feature = "internals"))]
pub(crate) mod config;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod controller;
#[cfg(not(feature = "internals"))]
pub(crate) mod controller;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod cue;
#[cfg(not(feature = "internals"))]
pub(crate) mod cue;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod demo;
#[cfg(not(feature = "internals"))]
pub(crate) mod demo;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod episode;
#[cfg(not(feature = "internals"))]
pub(crate) mod episode;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod metrics;
#[cfg(not(feature = "internals"))]
pub(crate) mod metrics;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod mqtt;
#[cfg(not(feature = "internals"))]
pub(crate) mod mqtt;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod onnx;
#[cfg(not(feature = "internals"))]
pub(crate) mod onnx;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod perception;
#[cfg(not(feature = "internals"))]
pub(crate) mod perception;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod records;
#[cfg(not(feature = "internals"))]
pub(crate) mod records;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod script;
#[cfg(not(feature = "internals"))]
pub(crate) mod script;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod setup;
#[cfg(not(feature = "internals"))]
pub(crate) mod setup;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod slot;
#[cfg(not(feature = "internals"))]
pub(crate) mod slot;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod source;
#[cfg(not(feature = "internals"))]
pub(crate) mod source;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod store;
#[cfg(not(feature = "internals"))]
pub(crate) mod store;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod tap;
#[cfg(not(feature = "internals"))]
pub(crate) mod tap;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod trials;
#[cfg(not(feature = "internals"))]
pub(crate) mod trials;
#[cfg(feature = "internals")]
#[doc(hidden)]
pub mod voice;
#[cfg(not(feature = "internals"))]
pub(crate) mod voice;

pub(crate) mod daemon;
pub(crate) mod eval;
pub(crate) mod fault;
pub(crate) mod lock;
pub(crate) mod logging;
pub(crate) mod phrase;
pub(crate) mod speech;
pub(crate) mod supervise;
