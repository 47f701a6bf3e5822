//! The daemon refuses to watch anyone when it could not keep an alert:
//! a damaged, unwritable or uncreatable database stops the start with a
//! message that says what is wrong, and exit code 74.

use crate::common::{fails_with, nuni};
use std::os::unix::fs::PermissionsExt as _;
use std::path::Path;

fn config(dir: &Path, state: &Path) -> std::path::PathBuf {
    let p = dir.join("nuni.toml");
    std::fs::write(
        &p,
        format!(
            "[api]\nlisten = \"127.0.0.1:0\"\n[daemon]\nstate_dir = \"{}\"\n",
            state.display()
        ),
    )
    .unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o644)).unwrap();
    p
}

#[test]
fn a_damaged_database_stops_the_start_and_is_left_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let state = dir.path().join("state");
    std::fs::create_dir(&state).unwrap();
    let db = state.join("nuni.db");
    let junk: Vec<u8> = (0..16_384u32).map(|i| (i * 7 % 251) as u8).collect();
    std::fs::write(&db, &junk).unwrap();
    let cfg = config(dir.path(), &state);
    let damaged = format!("{}: the database is damaged", db.display());
    let err = fails_with(
        nuni().args(["run", "--config", cfg.to_str().unwrap()]),
        74,
        &damaged,
    );
    assert!(err.contains("move it aside"), "{err}");
    assert_eq!(std::fs::read(&db).unwrap(), junk);
}

#[test]
fn an_uncreatable_state_directory_stops_the_start() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config(dir.path(), Path::new("/proc/nuni-no-such-dir"));
    let args = ["run", "--config", cfg.to_str().unwrap()];
    fails_with(
        nuni().args(args),
        74,
        "/proc/nuni-no-such-dir: cannot create the state directory",
    );
}

#[test]
fn a_read_only_database_stops_the_start() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::set_permissions(dir.path(), std::fs::Permissions::from_mode(0o755)).unwrap();
    let state = dir.path().join("state");
    nuni::store::Store::open_in(&state).unwrap();
    // Read-only for whoever runs the daemon: as root, that has to be
    // another user, since root writes through file modes.
    std::fs::set_permissions(&state, std::fs::Permissions::from_mode(0o555)).unwrap();
    for f in std::fs::read_dir(&state).unwrap() {
        std::fs::set_permissions(f.unwrap().path(), std::fs::Permissions::from_mode(0o444))
            .unwrap();
    }
    let bin = dir.path().join("nuni");
    std::fs::copy(env!("CARGO_BIN_EXE_nuni"), &bin).unwrap();
    std::fs::set_permissions(&bin, std::fs::Permissions::from_mode(0o755)).unwrap();
    let cfg = config(dir.path(), &state);
    let root = is_root();
    let mut cmd = if root {
        let mut c = std::process::Command::new("setpriv");
        c.args(["--reuid=65534", "--regid=65534", "--clear-groups"])
            .arg(&bin);
        c
    } else {
        std::process::Command::new(&bin)
    };
    let out = cmd
        .args(["run", "--config", cfg.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(74), "{err}");
    // Refused at the state directory's lock, before the database is opened.
    assert!(err.contains("is not writable"), "{err}");
    assert!(
        err.contains("will not run without a working outbox"),
        "{err}"
    );
}

fn is_root() -> bool {
    std::process::Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false)
}
