//! The last step: the configuration and its secrets written, checked as
//! the service reads them, and the service started.

use super::edit::{self, CAMERA_PASSWORD, CameraAnswer, RTSP_PASSWORD};
use super::files;
use super::options::Options;
use std::os::unix::fs::PermissionsExt as _;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    #[error("connect the camera first")]
    NoCamera,
    #[error(transparent)]
    Edit(#[from] edit::EditError),
    #[error(transparent)]
    File(#[from] files::FileError),
    #[error("the configuration would not be valid, so nothing was written:\n{0}")]
    Config(#[from] crate::config::ConfigError),
    #[error("cannot check the secrets: {0}")]
    Check(std::io::Error),
    #[error("the configuration is written, but the service did not start: `{command}` {outcome}")]
    Start { command: String, outcome: String },
}

/// What the last step wrote and started.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Written {
    pub config: PathBuf,
    pub secrets: Vec<PathBuf>,
    pub started: String,
}

/// Writes the camera's (and the room's) part into the root's
/// configuration, the secrets beside it, and starts the service; the file
/// is written only once it and its secrets check as the daemon reads them.
/// A run that changes only the room keeps the camera (and its secrets) as
/// they are.
pub fn write(
    opts: &Options,
    camera: Option<(&CameraAnswer, &[String; 2])>,
    room: Option<&str>,
) -> Result<Written, SetupError> {
    let root = files::Root::new(&opts.root);
    let text = root.read_config()?.unwrap_or_else(|| opts.template.clone());
    let mut doc = edit::parse(&text)?;
    match camera {
        Some((camera, _)) => edit::set_camera(&mut doc, camera)?,
        // Only a file that has a camera already can go without one.
        None if edit::current(&doc).camera_host.is_none() => return Err(SetupError::NoCamera),
        None => {}
    }
    if let Some(r) = room {
        edit::set_room(&mut doc, r)?;
    }
    let new = doc.to_string();
    let path = root.config();
    let cfg = crate::config::Config::parse(&path, &new)?;
    if let Some((_, [rtsp, control])) = camera {
        root.write_secret(RTSP_PASSWORD, rtsp)?;
        root.write_secret(CAMERA_PASSWORD, control)?;
    }
    check_secrets(&cfg, &path, &root.credentials())?;
    root.write_config(&new)?;
    let started = start(&opts.start, &path)?;
    Ok(Written {
        secrets: [RTSP_PASSWORD, CAMERA_PASSWORD]
            .iter()
            .map(|n| root.credentials().join(n))
            .collect(),
        config: path,
        started,
    })
}

/// Every secret the configuration names, read as the service will read
/// them: systemd hands each file of the credentials folder over as
/// `nuni_FILE`, so they are checked through such a folder.
fn check_secrets(cfg: &crate::config::Config, path: &Path, dir: &Path) -> Result<(), SetupError> {
    let view = std::env::temp_dir().join(format!("nuni-setup-check-{}", std::process::id()));
    let made = (|| {
        std::fs::create_dir_all(&view)?;
        std::fs::set_permissions(&view, std::fs::Permissions::from_mode(0o700))?;
        if !dir.is_dir() {
            return Ok(());
        }
        for entry in std::fs::read_dir(dir)? {
            let entry = entry?;
            let name = entry.file_name().to_string_lossy().into_owned();
            if !name.starts_with('.') {
                std::fs::copy(entry.path(), view.join(edit::credential(&name)))?;
            }
        }
        Ok(())
    })();
    let checked = made.map_err(SetupError::Check).and_then(|()| {
        cfg.resolve_secrets(path, Some(&view))
            .map(drop)
            .map_err(Into::into)
    });
    let _ = std::fs::remove_dir_all(&view);
    checked
}

/// Runs the start command with `NUNI_CONFIG` set; what it said.
fn start(argv: &[String], config: &Path) -> Result<String, SetupError> {
    let command = argv.join(" ");
    let Some((program, args)) = argv.split_first() else {
        return Ok("not started (no start command)".into());
    };
    let out = std::process::Command::new(program)
        .args(args)
        .env("NUNI_CONFIG", config)
        .stdin(std::process::Stdio::null())
        .output()
        .map_err(|e| SetupError::Start {
            command: command.clone(),
            outcome: format!("could not run: {e}"),
        })?;
    if !out.status.success() {
        return Err(SetupError::Start {
            command,
            outcome: format!(
                "failed ({}): {}",
                out.status,
                String::from_utf8_lossy(&out.stderr).trim()
            ),
        });
    }
    Ok(command)
}
