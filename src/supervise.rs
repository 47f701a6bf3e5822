//! Threads that cannot die silently. A [`Watched`] thread catches its own
//! panic, and whoever owns it can both join it and await its end, so the
//! daemon notices a dead source or perception thread at once instead of at
//! shutdown (see ARCHITECTURE.md, "Tasks and ownership").

use std::panic::AssertUnwindSafe;
use std::thread::JoinHandle;
use tokio::sync::watch;

/// How a watched thread ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Exit {
    Returned,
    /// The panic's message.
    Panicked(String),
}

impl std::fmt::Display for Exit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Exit::Returned => f.write_str("returned"),
            Exit::Panicked(m) => write!(f, "panicked: {m}"),
        }
    }
}

#[derive(Debug)]
pub struct Watched<T> {
    thread: JoinHandle<Result<T, String>>,
    exit: watch::Receiver<Option<Exit>>,
}

/// Starts `f` on a named thread whose end, clean or not, is announced.
pub fn spawn<T: Send + 'static>(
    name: &str,
    f: impl FnOnce() -> T + Send + 'static,
) -> std::io::Result<Watched<T>> {
    let (tx, exit) = watch::channel(None);
    let thread = std::thread::Builder::new()
        .name(name.to_owned())
        .spawn(move || {
            let r = std::panic::catch_unwind(AssertUnwindSafe(f)).map_err(|p| message(&*p));
            let how = match &r {
                Ok(_) => Exit::Returned,
                Err(m) => Exit::Panicked(m.clone()),
            };
            tx.send_replace(Some(how));
            r
        })?;
    Ok(Watched { thread, exit })
}

fn message(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| (*s).to_owned())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "(no message)".into())
}

impl<T> Watched<T> {
    #[cfg(any(test, feature = "internals"))]
    pub fn is_finished(&self) -> bool {
        self.thread.is_finished()
    }

    /// Resolves when the thread has ended, with how.
    pub fn ended(&self) -> impl std::future::Future<Output = Exit> + Send + 'static {
        let mut rx = self.exit.clone();
        async move {
            match rx.wait_for(Option::is_some).await {
                Ok(v) => v.clone().unwrap_or(Exit::Returned),
                // The sender lives until the thread's last line.
                Err(_) => Exit::Returned,
            }
        }
    }

    /// Waits for the thread; `Err` carries the panic's message.
    pub fn join(self) -> Result<T, String> {
        self.thread.join().unwrap_or_else(|p| Err(message(&*p)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn a_panic_is_announced_and_joined_as_an_error() {
        let w = spawn("t-panic", || -> u8 { panic!("boom {}", 7) }).unwrap();
        assert_eq!(w.ended().await, Exit::Panicked("boom 7".into()));
        assert_eq!(w.join(), Err("boom 7".into()));
    }

    #[tokio::test]
    async fn a_clean_end_is_announced_with_its_value() {
        let w = spawn("t-ok", || 42u8).unwrap();
        assert_eq!(w.ended().await, Exit::Returned);
        assert_eq!(w.thread.thread().name(), Some("t-ok"));
        assert_eq!(w.join(), Ok(42));
    }
}
