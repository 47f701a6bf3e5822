//! Open a camera stream (or file) once and say what it is: codec, size,
//! frame rate, the audio track, time to the first frame.

use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// rtsp://USER@HOST:554/stream2, a file, or any URL FFmpeg opens.
    pub(crate) url: String,
    /// Read the password for the URL's user from this environment variable.
    #[arg(long, value_name = "VAR")]
    pub(crate) password_env: Option<String>,
    /// Read the password for the URL's user from this file.
    #[arg(long, value_name = "PATH")]
    pub(crate) password_file: Option<PathBuf>,
    #[arg(long)]
    pub(crate) json: bool,
}

pub(crate) fn run(args: Args) -> anyhow::Result<ExitCode> {
    let Args {
        url,
        password_env,
        password_file,
        json,
    } = args;
    use crate::config::secret::SecretSource;
    let pw = match (password_env, password_file) {
        (Some(v), _) => Some(SecretSource::Env(v)),
        (None, Some(f)) => Some(SecretSource::File(f)),
        (None, None) => None,
    }
    .map(|s| s.resolve(None))
    .transpose()?;
    let mut settings = crate::source::Settings::for_url(&url);
    settings.password = pw.map(|p| p.expose().to_owned());
    let p = crate::source::probe(&settings)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&p)?);
    } else {
        println!("{}", p.url);
        println!("  format       {}", p.format);
        println!("  video        {} {}x{}", p.codec, p.width, p.height);
        match p.fps {
            Some(f) => println!("  frame rate   {f:.2} fps"),
            None => println!("  frame rate   unknown"),
        }
        match &p.audio {
            Some(a) => println!(
                "  audio        {} {} Hz, {} channel(s)",
                a.codec, a.rate, a.channels
            ),
            None => {
                println!("  audio        none (voice answers cannot be heard from this stream)")
            }
        }
        println!("  opened in    {:.0} ms", p.open_ms);
        println!("  first frame  {:.0} ms after connecting", p.first_frame_ms);
    }
    Ok(ExitCode::SUCCESS)
}
