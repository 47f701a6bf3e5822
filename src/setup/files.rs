//! Where setup writes, under a root (`/` on the device, a temporary folder
//! in tests): the configuration the service reads and its secrets, each
//! file replaced whole or not at all, the secrets readable by root alone
//! (systemd's `LoadCredential=` reads them as root and hands the
//! throw-away service user its own copies).

use std::io::Write as _;
use std::os::unix::fs::{OpenOptionsExt as _, PermissionsExt as _};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
#[error("{path}: {what}: {source}", path = .path.display())]
pub struct FileError {
    pub path: PathBuf,
    pub what: &'static str,
    #[source]
    pub source: std::io::Error,
}

/// The files of one installation.
#[derive(Debug, Clone)]
pub struct Root {
    root: PathBuf,
}

impl Root {
    pub fn new(root: &Path) -> Root {
        Root {
            root: root.to_owned(),
        }
    }

    pub fn config(&self) -> PathBuf {
        self.root.join("etc/nuni/config.toml")
    }

    pub fn credentials(&self) -> PathBuf {
        self.root.join("etc/nuni/credentials")
    }

    /// Held while `nuni setup` runs on this root: a second one is refused
    /// (two pages writing one file would each lose the other's answers).
    /// The kernel lets it go when the process ends, however it ends.
    pub fn lock(&self) -> Result<SetupLock, FileError> {
        let dir = self.root.join("etc/nuni");
        mkdir_keeping(&dir)?;
        let path = dir.join(".setup.lock");
        let err = |what, source| FileError {
            path: path.clone(),
            what,
            source,
        };
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .mode(0o600)
            .open(&path)
            .map_err(|e| err("cannot open the setup lock", e))?;
        use rustix::fs::{FlockOperation, flock};
        match flock(&file, FlockOperation::NonBlockingLockExclusive) {
            Ok(()) => Ok(SetupLock { _file: file }),
            Err(rustix::io::Errno::WOULDBLOCK) => Err(err(
                "another nuni setup is running on this device; finish it there (or stop it) first",
                std::io::Error::from(std::io::ErrorKind::WouldBlock),
            )),
            Err(e) => Err(err("cannot lock", e.into())),
        }
    }

    /// The configuration as it is, or `None` when there is none yet.
    pub fn read_config(&self) -> Result<Option<String>, FileError> {
        let path = self.config();
        match std::fs::read_to_string(&path) {
            Ok(t) => Ok(Some(t)),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(source) => Err(FileError {
                path,
                what: "cannot read",
                source,
            }),
        }
    }

    /// Replaces the configuration (mode 0644: nothing secret is in it).
    pub fn write_config(&self, text: &str) -> Result<(), FileError> {
        let path = self.config();
        mkdir(path.parent().expect("a file in a folder"), 0o755)?;
        replace(&path, text.as_bytes(), 0o644)
    }

    /// Writes the secret `name` (a plain file name) into the credentials
    /// folder, mode 0600 in a folder of mode 0700.
    pub fn write_secret(&self, name: &str, secret: &str) -> Result<(), FileError> {
        let dir = self.credentials();
        let path = dir.join(name);
        if name.is_empty() || name.contains('/') || name.starts_with('.') {
            return Err(FileError {
                path,
                what: "not a plain file name",
                source: std::io::Error::from(std::io::ErrorKind::InvalidInput),
            });
        }
        mkdir(&dir, 0o700)?;
        replace(&path, secret.as_bytes(), 0o600)
    }
}

impl Root {
    /// The daemon's state directory under the root: `state_dir` when the
    /// configuration names one, else systemd's `StateDirectory=nuni`.
    pub fn state(&self, state_dir: &str) -> PathBuf {
        let dir = if state_dir.is_empty() {
            "/var/lib/nuni"
        } else {
            state_dir
        };
        self.root.join(dir.trim_start_matches('/'))
    }

    /// Writes `name` into the daemon's state directory `dir` (made 0700 if
    /// missing), owned as the folder is: the service runs as systemd's
    /// dynamic user, who owns its state directory once it has run, and
    /// must be able to replace the file.
    pub fn write_state(&self, dir: &Path, name: &str, bytes: &[u8]) -> Result<(), FileError> {
        if !dir.is_dir() {
            mkdir_owned(dir)?;
        }
        let path = dir.join(name);
        replace(&path, bytes, 0o600)?;
        let owner = std::fs::metadata(dir).map(|m| {
            use std::os::unix::fs::MetadataExt as _;
            (m.uid(), m.gid())
        });
        owner
            .and_then(|(uid, gid)| std::os::unix::fs::chown(&path, Some(uid), Some(gid)))
            .map_err(|source| FileError {
                path,
                what: "cannot give it to the state directory's owner",
                source,
            })
    }
}

/// Held by a running `nuni setup`.
#[derive(Debug)]
pub struct SetupLock {
    _file: std::fs::File,
}

/// The folder, made if missing (an existing one keeps its mode).
fn mkdir_keeping(dir: &Path) -> Result<(), FileError> {
    std::fs::create_dir_all(dir).map_err(|source| FileError {
        path: dir.to_owned(),
        what: "cannot create the folder",
        source,
    })
}

/// The folder and those above it that are missing, made 0700 and given to
/// the owner of the nearest one that was there (the state directory's
/// owner, for a folder inside it).
fn mkdir_owned(dir: &Path) -> Result<(), FileError> {
    use std::os::unix::fs::MetadataExt as _;
    let mut missing = Vec::new();
    let mut at = dir;
    while !at.exists() {
        missing.push(at.to_owned());
        match at.parent() {
            Some(p) => at = p,
            None => break,
        }
    }
    let owner = std::fs::metadata(at).map(|m| (m.uid(), m.gid())).ok();
    for d in missing.iter().rev() {
        mkdir(d, 0o700)?;
        if let Some((uid, gid)) = owner {
            std::os::unix::fs::chown(d, Some(uid), Some(gid)).map_err(|source| FileError {
                path: d.clone(),
                what: "cannot give the folder to its parent's owner",
                source,
            })?;
        }
    }
    Ok(())
}

fn mkdir(dir: &Path, mode: u32) -> Result<(), FileError> {
    let err = |what, source| FileError {
        path: dir.to_owned(),
        what,
        source,
    };
    std::fs::create_dir_all(dir).map_err(|e| err("cannot create the folder", e))?;
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(mode))
        .map_err(|e| err("cannot set the folder's mode", e))
}

/// Writes `bytes` beside `path` with `mode` from the start (a secret is
/// never readable by others, not even for a moment), syncs, and renames
/// it over `path`: a crash leaves the old file or the new one.
fn replace(path: &Path, bytes: &[u8], mode: u32) -> Result<(), FileError> {
    let name = path.file_name().expect("a file name").to_string_lossy();
    let tmp = path.with_file_name(format!(".{name}.setup-{}", std::process::id()));
    let err = |what, source| FileError {
        path: path.to_owned(),
        what,
        source,
    };
    let written = (|| {
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .mode(mode)
            .open(&tmp)?;
        // An older file of this name kept its mode: set it.
        f.set_permissions(std::fs::Permissions::from_mode(mode))?;
        f.write_all(bytes)?;
        f.sync_all()
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(err("cannot write", e));
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        err("cannot replace", e)
    })?;
    if let Some(dir) = path.parent() {
        // The rename itself survives a power cut only once the folder is.
        let _ = std::fs::File::open(dir).and_then(|d| d.sync_all());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mode(p: &Path) -> u32 {
        std::fs::metadata(p).unwrap().permissions().mode() & 0o777
    }

    #[test]
    fn secrets_are_root_only_and_the_config_is_replaced_whole() {
        let dir = tempfile::tempdir().unwrap();
        let root = Root::new(dir.path());
        assert_eq!(root.read_config().unwrap(), None);
        root.write_config("a = 1\n").unwrap();
        root.write_config("a = 2\n").unwrap();
        assert_eq!(root.read_config().unwrap().as_deref(), Some("a = 2\n"));
        assert_eq!(mode(&root.config()), 0o644);
        root.write_secret("camera-password", "s3cret").unwrap();
        let secret = root.credentials().join("camera-password");
        assert_eq!(std::fs::read_to_string(&secret).unwrap(), "s3cret");
        assert_eq!(mode(&secret), 0o600);
        assert_eq!(mode(&root.credentials()), 0o700);
        // An old secret left readable is made private when replaced.
        std::fs::set_permissions(&secret, std::fs::Permissions::from_mode(0o644)).unwrap();
        root.write_secret("camera-password", "n3w").unwrap();
        assert_eq!(mode(&secret), 0o600);
        // Nothing left beside them.
        let names: Vec<_> = std::fs::read_dir(root.credentials())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["camera-password"]);
        for bad in ["", "../x", ".hidden", "a/b"] {
            assert!(root.write_secret(bad, "x").is_err(), "{bad:?}");
        }
    }

    #[test]
    fn one_setup_at_a_time() {
        let dir = tempfile::tempdir().unwrap();
        let root = Root::new(dir.path());
        let held = root.lock().unwrap();
        let second = root.lock().unwrap_err();
        assert!(
            second.to_string().contains("another nuni setup is running"),
            "{second}"
        );
        drop(held);
        assert!(root.lock().is_ok());
    }

    #[test]
    fn the_daemons_state_is_written_for_its_owner() {
        use std::os::unix::fs::MetadataExt as _;
        let dir = tempfile::tempdir().unwrap();
        let root = Root::new(dir.path());
        assert_eq!(root.state(""), dir.path().join("var/lib/nuni"));
        assert_eq!(root.state("/srv/nuni"), dir.path().join("srv/nuni"));
        // A fresh install: the folder made, root's alone.
        let state = root.state("");
        root.write_state(&state, "floor.json", b"[]").unwrap();
        assert_eq!(
            (mode(&state), mode(&state.join("floor.json"))),
            (0o700, 0o600)
        );
        // After the service ran, its dynamic user owns the folder: the file
        // setup writes is given to it (only root can give a file away).
        if rustix::process::geteuid().is_root() {
            std::os::unix::fs::chown(&state, Some(61_234), Some(61_234)).unwrap();
            root.write_state(&state, "floor.json", b"[1]").unwrap();
            let m = std::fs::metadata(state.join("floor.json")).unwrap();
            assert_eq!((m.uid(), m.gid()), (61_234, 61_234));
            assert_eq!(std::fs::read(state.join("floor.json")).unwrap(), b"[1]");
            // A folder made inside it is the owner's too, and its file.
            let deep = state.join("voice-templates/help");
            root.write_state(&deep, "setup.wav", b"RIFF").unwrap();
            for p in [
                state.join("voice-templates"),
                deep.clone(),
                deep.join("setup.wav"),
            ] {
                let m = std::fs::metadata(&p).unwrap();
                assert_eq!((m.uid(), m.gid()), (61_234, 61_234), "{}", p.display());
            }
            assert_eq!(mode(&deep), 0o700);
        }
    }
}
