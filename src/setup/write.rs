//! The last step: the configuration and its secrets written, checked as
//! the service reads them, and the service started.

use super::contacts::Checked;
use super::edit::{self, CAMERA_PASSWORD, CameraAnswer, RTSP_PASSWORD};
use super::files;
use super::options::Options;
use std::os::unix::fs::PermissionsExt as _;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    #[error("connect the camera first")]
    NoCamera,
    #[error("add at least one person who would come: nuni calls them when nobody answers")]
    NoContacts,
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
    /// The floor learned from the live picture, where the daemon reads it.
    pub floor: Option<PathBuf>,
    /// The person's own recordings of the answers (templates recogniser).
    pub recordings: Vec<PathBuf>,
    pub started: String,
}

/// What this run of setup was told, part by part (a part left out is kept
/// as the file has it).
#[derive(Debug, Clone, Copy, Default)]
pub struct Answers<'a> {
    pub camera: Option<(&'a CameraAnswer, &'a [String; 2])>,
    pub room: Option<&'a str>,
    pub contacts: Option<&'a [Checked]>,
    /// The floor learned from the live picture, for the daemon to start with.
    pub floor: Option<&'a [crate::perception::down::Footprint]>,
    /// `[voice] enabled`, once "help" and "I'm okay" were heard.
    pub voice: Option<bool>,
    /// The person's own recordings of the answers, for the templates
    /// recogniser.
    pub templates: Option<&'a [(&'static str, Vec<i16>)]>,
}

/// The configuration with `answers` in it, checked as `check-config`
/// checks it (its secrets not yet).
pub fn candidate(
    opts: &Options,
    answers: Answers<'_>,
) -> Result<(String, crate::config::Config), SetupError> {
    let root = files::Root::new(&opts.root);
    let text = root.read_config()?.unwrap_or_else(|| opts.template.clone());
    let mut doc = edit::parse(&text)?;
    if let Some((camera, _)) = answers.camera {
        edit::set_camera(&mut doc, camera)?;
    }
    if let Some(r) = answers.room {
        edit::set_room(&mut doc, r)?;
    }
    if let Some(on) = answers.voice {
        edit::set_voice(&mut doc, on)?;
    }
    if let Some(c) = answers.contacts {
        let contacts: Vec<_> = c.iter().map(|c| c.contact.clone()).collect();
        edit::set_contacts(&mut doc, &contacts)?;
    }
    let new = doc.to_string();
    let cfg = crate::config::Config::parse(&root.config(), &new)?;
    Ok((new, cfg))
}

/// Writes this run's answers into the root's configuration, the secrets
/// beside it, and starts the service; the file is written only once it
/// and its secrets check as the daemon reads them. A part not answered
/// this run is kept as it is (and its secrets with it), but the camera and
/// at least one contact must be set, here or before.
pub fn write(opts: &Options, answers: Answers<'_>) -> Result<Written, SetupError> {
    let root = files::Root::new(&opts.root);
    let (new, cfg) = candidate(opts, answers)?;
    if cfg.camera.host.is_none() {
        return Err(SetupError::NoCamera);
    }
    if cfg.alerts.webhook.is_empty() {
        return Err(SetupError::NoContacts);
    }
    let path = root.config();
    let mut secrets = Vec::new();
    if let Some((_, [rtsp, control])) = answers.camera {
        root.write_secret(RTSP_PASSWORD, rtsp)?;
        root.write_secret(CAMERA_PASSWORD, control)?;
        secrets.extend([RTSP_PASSWORD, CAMERA_PASSWORD].map(|n| root.credentials().join(n)));
    }
    for c in answers.contacts.unwrap_or_default() {
        if let (Some(file), Some(secret)) = (&c.contact.secret, &c.secret) {
            root.write_secret(file, secret)?;
            secrets.push(root.credentials().join(file));
        }
    }
    check_secrets(&cfg, &path, &root.credentials())?;
    root.write_config(&new)?;
    let mut recordings = Vec::new();
    for (answer, samples) in answers.templates.unwrap_or_default() {
        // One folder per phrase (the first of each list), as the
        // recogniser reads them.
        let phrase = match *answer {
            "okay" => cfg.voice.okay.first(),
            _ => cfg.voice.help.first(),
        };
        let Some(phrase) = phrase else { continue };
        let dir = root.state(&cfg.voice.templates_dir).join(phrase);
        let wav = crate::voice::clip::wav(samples, crate::voice::RATE);
        root.write_state(&dir, "setup.wav", &wav)?;
        recordings.push(dir.join("setup.wav"));
    }
    let mut floor_file = None;
    if let Some(floor) = answers.floor {
        // The daemon's own file (`floor.json`), in its own format.
        let text = serde_json::to_vec(floor).unwrap_or_default();
        let dir = root.state(&cfg.daemon.state_dir);
        root.write_state(&dir, "floor.json", &text)?;
        floor_file = Some(dir.join("floor.json"));
    }
    let started = start(&opts.start, &path)?;
    Ok(Written {
        secrets,
        config: path,
        floor: floor_file,
        recordings,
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
