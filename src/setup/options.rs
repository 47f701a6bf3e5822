//! How `nuni setup` was started.

use crate::camera::discovery::Discover;
use std::path::PathBuf;

/// How setup was started.
#[derive(Debug, Clone)]
pub struct Options {
    pub root: PathBuf,
    /// The configuration to start from when there is none yet (the
    /// shipped `config.toml`).
    pub template: String,
    /// What starts the service once the files are written
    /// (`NUNI_CONFIG` in its environment names the configuration).
    pub start: Vec<String>,
    pub discover: Discover,
    /// How test alerts are sent (`[alerts]`' timeouts and backoff).
    pub policy: crate::alert::target::Policy,
    /// The script that installs a missing model (`nuni-prepare-models`).
    pub prepare: Vec<String>,
}
