//! One daemon per state directory. Two daemons on one directory would each
//! mark the other's live episode as ended by a restart, and both would
//! deliver the outbox and drive the camera. `prepare` takes this lock
//! before it touches anything in the directory; the kernel lets it go when
//! the process ends, however it ends (SIGKILL and power loss included), so
//! there is no stale lock to clean up.
//!
//! `flock(2)` rather than a pid file alone: a pid file outlives its daemon
//! and its pid gets reused. The pid is written into the locked file only so
//! that the refusal can name who holds it.

use std::io::{Read as _, Seek as _, Write as _};
use std::path::{Path, PathBuf};

/// File name inside the state directory.
pub const LOCK_FILE: &str = "nuni.lock";

#[derive(Debug, thiserror::Error)]
pub enum LockError {
    #[error("{dir}: another nuni is running on this state directory ({holder}); stop it first, or give this one its own daemon.state_dir", dir = .dir.display(), holder = holder(*.pid))]
    Held { dir: PathBuf, pid: Option<u32> },
    #[error("{path}: cannot create the state directory: {source}", path = .path.display())]
    StateDir {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: the state directory is not writable ({source}); nuni will not run without a working outbox", path = .path.display())]
    ReadOnly {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: cannot lock the state directory: {source}", path = .path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

fn holder(pid: Option<u32>) -> String {
    pid.map_or_else(|| "pid unknown".to_owned(), |p| format!("pid {p}"))
}

/// Held for as long as the daemon runs; dropping it (or the process
/// ending) releases the directory.
#[derive(Debug)]
pub struct StateLock {
    _file: std::fs::File,
}

impl StateLock {
    /// Creates `dir` if needed and locks it, or says who holds it.
    pub fn acquire(dir: &Path) -> Result<StateLock, LockError> {
        let path = dir.join(LOCK_FILE);
        let io = |source| LockError::Io {
            path: path.clone(),
            source,
        };
        std::fs::create_dir_all(dir).map_err(|source| LockError::StateDir {
            path: dir.to_owned(),
            source,
        })?;
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|source| match source.kind() {
                std::io::ErrorKind::PermissionDenied | std::io::ErrorKind::ReadOnlyFilesystem => {
                    LockError::ReadOnly {
                        path: dir.to_owned(),
                        source,
                    }
                }
                _ => io(source),
            })?;
        use rustix::fs::{FlockOperation, flock};
        match flock(&file, FlockOperation::NonBlockingLockExclusive) {
            Ok(()) => {}
            Err(rustix::io::Errno::WOULDBLOCK) => {
                let mut text = String::new();
                let pid = file
                    .read_to_string(&mut text)
                    .ok()
                    .and_then(|_| text.trim().parse().ok());
                return Err(LockError::Held {
                    dir: dir.to_owned(),
                    pid,
                });
            }
            Err(e) => return Err(io(e.into())),
        }
        // Only the holder writes; a reader that finds it half-written just
        // names no pid.
        file.set_len(0).map_err(io)?;
        file.rewind().map_err(io)?;
        writeln!(file, "{}", std::process::id()).map_err(io)?;
        file.flush().map_err(io)?;
        Ok(StateLock { _file: file })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_lock_on_one_directory_is_refused_naming_the_holder() {
        let dir = tempfile::tempdir().unwrap();
        let state = dir.path().join("state");
        let first = StateLock::acquire(&state).unwrap();
        let err = StateLock::acquire(&state).unwrap_err();
        match &err {
            LockError::Held { dir, pid } => {
                assert_eq!(dir, &state);
                assert_eq!(*pid, Some(std::process::id()));
            }
            other => panic!("{other:?}"),
        }
        let msg = err.to_string();
        assert!(
            msg.contains(&format!("pid {}", std::process::id())),
            "{msg}"
        );
        drop(first);
        // Released with its holder: the next daemon gets it.
        StateLock::acquire(&state).unwrap();
    }

    #[test]
    fn another_directory_is_not_held() {
        let dir = tempfile::tempdir().unwrap();
        let _a = StateLock::acquire(&dir.path().join("a")).unwrap();
        StateLock::acquire(&dir.path().join("b")).unwrap();
    }
}
