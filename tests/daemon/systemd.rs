//! The shipped unit file: valid for systemd, and keeping the promises the
//! rest of the system relies on.

use std::process::Command;

const UNIT: &str = include_str!("../../systemd/nuni.service");

#[test]
fn unit_file_passes_systemd_analyze_verify() {
    // verify insists that ExecStart binaries exist: point them at the one
    // cargo just built.
    let dir = tempfile::tempdir().unwrap();
    let unit = dir.path().join("nuni.service");
    std::fs::write(
        &unit,
        UNIT.replace("/usr/bin/nuni", env!("CARGO_BIN_EXE_nuni")),
    )
    .unwrap();
    let out = Command::new("systemd-analyze")
        .args(["verify", unit.to_str().unwrap()])
        .output()
        .expect("systemd-analyze not found: run scripts/setup");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    // Warnings about our unit (unknown keys, bad values) print but exit 0.
    let ours: Vec<_> = stderr
        .lines()
        .filter(|l| l.contains("nuni.service"))
        .collect();
    assert!(ours.is_empty(), "{ours:#?}");
}

#[test]
fn unit_file_keeps_its_contract() {
    let directives: Vec<&str> = UNIT
        .lines()
        .map(str::trim)
        .filter(|l| !l.starts_with('#'))
        .collect();
    for want in [
        "Type=notify",
        "Restart=on-failure",
        // An invalid config must not restart-loop.
        "RestartPreventExitStatus=78",
        "StateDirectory=nuni",
        "ConfigurationDirectory=nuni",
        "LoadCredential=nuni:/etc/nuni/credentials",
        "NoNewPrivileges=yes",
        "ProtectSystem=strict",
        "DevicePolicy=closed",
    ] {
        assert!(
            directives.contains(&want),
            "{want} missing from systemd/nuni.service"
        );
    }
    assert!(directives.iter().any(|l| l.starts_with("WatchdogSec=")));
    let exec = directives
        .iter()
        .find(|l| l.starts_with("ExecStart="))
        .unwrap();
    assert!(
        exec.contains(" run --config /etc/nuni/config.toml"),
        "{exec}"
    );
}
