//! Fault injection for the tests that prove a failure is never silent (a
//! dying thread, a wedged controller). Only debug builds, which is what
//! `cargo test` runs, read `NUNI_FAULT`; a release build compiles every
//! point to nothing, so no environment can break a deployed daemon.

/// Whether `NUNI_FAULT` names this point (always false in release builds).
pub(crate) fn active(point: &str) -> bool {
    #[cfg(debug_assertions)]
    {
        static FAULT: std::sync::OnceLock<Option<String>> = std::sync::OnceLock::new();
        FAULT
            .get_or_init(|| std::env::var("NUNI_FAULT").ok())
            .as_deref()
            == Some(point)
    }
    #[cfg(not(debug_assertions))]
    {
        let _ = point;
        false
    }
}

/// Panics here when `NUNI_FAULT` names this point.
pub(crate) fn panic_at(point: &str) {
    if active(point) {
        panic!("injected fault: {point}");
    }
}
