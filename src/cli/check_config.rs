//! Validate a configuration file and its secrets; exit 78 if invalid.

use super::credentials_dir;
use crate::config::Config;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    #[arg(value_name = "PATH")]
    pub(crate) path: PathBuf,
}

pub(crate) fn run(args: Args) -> anyhow::Result<ExitCode> {
    let Args { path } = args;
    let cfg = Config::load(&path)?;
    let secrets = cfg.resolve_secrets(&path, credentials_dir().as_deref())?;
    // The files `[mqtt]` names (CA, certificate, key) are read and parsed
    // as the daemon would.
    crate::mqtt::Settings::from_config(&cfg, &secrets, &cfg.daemon.state_dir(), Default::default())
        .map_err(|e| e.in_file(&path))?;
    println!("{}: valid", path.display());
    Ok(ExitCode::SUCCESS)
}
