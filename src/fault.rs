//! Fault injection for the tests that prove a failure is never silent (a
//! dying thread, a wedged controller). Only debug builds, which is what
//! `cargo test` runs, read `NUNI_FAULT`; a release build compiles every
//! point to nothing, so no environment can break a deployed daemon.

/// Whether `NUNI_FAULT` names this point (one of a comma-separated list) (always false in release builds).
pub(crate) fn active(point: &str) -> bool {
    #[cfg(debug_assertions)]
    {
        static FAULT: std::sync::OnceLock<Option<String>> = std::sync::OnceLock::new();
        // A comma-separated list: a fault and what happens next (a dying
        // worker during a wedged shutdown).
        FAULT
            .get_or_init(|| std::env::var("NUNI_FAULT").ok())
            .as_deref()
            .is_some_and(|f| f.split(',').any(|p| p.trim() == point))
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

/// Panics here the first time only, when `NUNI_FAULT` names this point
/// (a worker that dies once and is restarted).
pub(crate) fn panic_once_at(point: &str) {
    if active(point) {
        static FIRED: std::sync::Mutex<Vec<String>> = std::sync::Mutex::new(Vec::new());
        let first = FIRED.lock().is_ok_and(|mut f| {
            let new = !f.iter().any(|p| p == point);
            if new {
                f.push(point.to_owned());
            }
            new
        });
        if first {
            panic!("injected fault: {point}");
        }
    }
}
