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

/// Declares modules that are `pub(crate)` in the shipped build and
/// `#[doc(hidden)] pub` for tests and benches (feature `internals`).
macro_rules! internal {
    ($($name:ident),* $(,)?) => {$(
        #[cfg(feature = "internals")]
        #[doc(hidden)]
        pub mod $name;
        #[cfg(not(feature = "internals"))]
        pub(crate) mod $name;
    )*};
}

pub mod cli;

internal!(
    alert, annotate, api, backoff, camera, clip_run, clock, config, controller, cue, demo, metrics,
    mqtt, perception, records, script, source, store, trials, voice,
);

pub(crate) mod daemon;
pub(crate) mod eval;
pub(crate) mod fault;
pub(crate) mod lock;
pub(crate) mod logging;
pub(crate) mod speech;
pub(crate) mod supervise;
