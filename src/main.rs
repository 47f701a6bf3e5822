//! The `nuni` command line. Everything below this file returns typed
//! errors; here they become messages and exit codes (0 ok, 1 failure,
//! 2 bad usage, 78 invalid configuration).

use anyhow::Context as _;
use clap::{Parser, Subcommand};
use nuni::config::{self, Config, ConfigError};
use nuni::logging::{self, LogFormat};
use nuni::store::{Store, StoreError};
use nuni::{alert, daemon, records, script, trials};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

#[derive(Parser)]
#[command(
    name = "nuni",
    version,
    about = "Question-first bedside monitor: asks before it alerts"
)]
struct Cli {
    /// Log line format: human (default) or json (for journald or a collector).
    #[arg(long, global = true, value_enum, default_value = "human")]
    log_format: LogFormat,
    /// Log filter in RUST_LOG syntax, e.g. "info" or "nuni=debug". Overrides RUST_LOG.
    #[arg(long, global = true, value_name = "FILTER")]
    log: Option<String>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the daemon. Without --config it runs the embedded demo.
    Run {
        /// Configuration file (the documented default is config.toml).
        #[arg(long, value_name = "PATH")]
        config: Option<PathBuf>,
        /// Replay timed events from a JSON-lines file (see src/demo-events.jsonl).
        #[arg(long, value_name = "PATH")]
        events: Option<PathBuf>,
        /// Serve the API and bedside page here instead of api.listen.
        #[arg(long, value_name = "ADDR")]
        listen: Option<String>,
    },
    /// Validate a configuration file and its secrets; exit 78 if invalid.
    CheckConfig {
        #[arg(value_name = "PATH")]
        path: PathBuf,
    },
    /// Open a camera stream (or file) once and say what it is: codec, size,
    /// frame rate, time to the first frame.
    ProbeSource {
        /// rtsp://USER@HOST:554/stream2, a file, or any URL FFmpeg opens.
        url: String,
        /// Read the password for the URL's user from this environment variable.
        #[arg(long, value_name = "VAR")]
        password_env: Option<String>,
        /// Read the password for the URL's user from this file.
        #[arg(long, value_name = "PATH")]
        password_file: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Run the pose model over a video: keypoints JSONL (SPEC §6), one line per frame.
    Extract {
        /// A video file or stream URL.
        video: String,
        /// Where to write the JSONL.
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
        /// Model and inference settings from this file.
        #[arg(long, value_name = "PATH")]
        config: Option<PathBuf>,
    },
    /// Measure perception on labelled clips: the paper's Table I (question
    /// triggers, silent misses, unnecessary questions, per-cue counts).
    Eval {
        /// A labels file: `[[clip]]` entries with path, label, onset_s, end_s.
        labels: PathBuf,
        /// Thresholds and model from this file (default: the built-in defaults).
        #[arg(long, value_name = "PATH")]
        config: Option<PathBuf>,
        /// Print JSON instead of the table.
        #[arg(long)]
        json: bool,
        /// Where extracted keypoints are cached [default: ~/.cache/nuni/eval].
        #[arg(long, value_name = "DIR")]
        cache: Option<PathBuf>,
        /// Extract every video afresh and keep nothing.
        #[arg(long, conflicts_with = "cache")]
        no_cache: bool,
        /// Limits the figures must meet (TOML; flags below win over it).
        #[arg(long, value_name = "FILE")]
        thresholds: Option<PathBuf>,
        #[command(flatten)]
        limits: nuni::eval::Thresholds,
    },
    /// Draw what nuni saw onto a video: every person's box and skeleton (the
    /// main person highlighted), the confirmed cues and the controller's
    /// state as captions. H.264.
    Annotate {
        /// The video to annotate.
        video: PathBuf,
        /// The annotated video (.mp4, .mkv).
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
        /// Thresholds and model from this file (default: the built-in defaults).
        #[arg(long, value_name = "PATH")]
        config: Option<PathBuf>,
        /// Where poses are cached, shared with `nuni eval` [default: ~/.cache/nuni/eval].
        #[arg(long, value_name = "DIR")]
        cache: Option<PathBuf>,
        /// Run the pose model afresh and keep nothing.
        #[arg(long, conflicts_with = "cache")]
        no_cache: bool,
    },
    /// Run the cue pipeline over keypoints JSONL: confirmed cues as JSONL on stdout.
    Replay {
        /// Keypoints JSONL (from `nuni extract`).
        keypoints: PathBuf,
        /// Thresholds from this file.
        #[arg(long, value_name = "PATH")]
        config: Option<PathBuf>,
    },
    /// List recent alerts and their delivery state per target.
    Alerts {
        #[command(flatten)]
        db: DbArgs,
        /// How many alerts to show.
        #[arg(long, default_value_t = 20)]
        limit: usize,
        #[arg(long)]
        json: bool,
    },
    /// Summarise episodes per night: stand-downs, alerts, answer latency, cues.
    Report {
        #[command(flatten)]
        db: DbArgs,
        /// From when: a date (2026-12-01), an RFC 3339 time, or 7d / 12h ago.
        #[arg(long)]
        since: Option<String>,
        #[arg(long)]
        json: bool,
    },
    /// Talk to the configured pan-tilt camera: probe it, move it, privacy, presets.
    Camera {
        /// The daemon's configuration (its [camera] section and password source).
        #[arg(
            long,
            value_name = "PATH",
            default_value = "/etc/nuni/config.toml",
            global = true
        )]
        config: PathBuf,
        /// Print JSON instead of text.
        #[arg(long, global = true)]
        json: bool,
        #[command(subcommand)]
        action: CameraCommand,
    },
    /// Run the paper's 13 controller trials (Table III) on the real clock.
    Trials {
        /// Take the controller timings from this file instead of the defaults.
        #[arg(long, value_name = "PATH")]
        config: Option<PathBuf>,
        /// Print the full report as JSON.
        #[arg(long)]
        json: bool,
        /// How late (in seconds) a timing may be and still count as correct.
        #[arg(long, default_value_t = 0.05, value_name = "SECONDS")]
        tolerance: f64,
    },
}

#[derive(Subcommand)]
enum CameraCommand {
    /// Which login works, model, firmware, motor range, privacy state, presets.
    Probe,
    /// Relative move in degrees: positive PAN turns right, positive TILT up.
    #[command(allow_negative_numbers = true)]
    Move { pan: f64, tilt: f64 },
    /// Privacy mode (the lens mask) on or off.
    Privacy {
        #[arg(value_parser = ["on", "off"])]
        state: String,
    },
    /// List presets, or save / delete / go to one (by id or name).
    Presets {
        #[command(subcommand)]
        op: Option<PresetCommand>,
    },
}

#[derive(Subcommand)]
enum PresetCommand {
    /// Save the current position under NAME (e.g. home, wall).
    Save { name: String },
    /// Delete a preset by id or name.
    Delete { preset: String },
    /// Move to a preset by id or name.
    Goto { preset: String },
}

/// Where `alerts` and `report` find the database.
#[derive(clap::Args)]
struct DbArgs {
    /// The daemon's configuration (for its state directory).
    #[arg(long, value_name = "PATH", default_value = "/etc/nuni/config.toml")]
    config: PathBuf,
    /// The state directory, overriding the configuration.
    #[arg(long, value_name = "DIR")]
    state_dir: Option<PathBuf>,
}

impl DbArgs {
    fn open(&self) -> anyhow::Result<Store> {
        let dir = match &self.state_dir {
            Some(d) => d.clone(),
            None if self.config.exists() => Config::load(&self.config)?.daemon.state_dir(),
            None => Config::default().daemon.state_dir(),
        };
        let path = dir.join(nuni::store::DB_FILE);
        if !path.exists() {
            anyhow::bail!(
                "no database at {} (has the daemon run? see --state-dir)",
                path.display()
            );
        }
        Ok(Store::open_read_only(&path)?)
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Err(e) = logging::init(cli.log_format, cli.log.as_deref()) {
        eprintln!("nuni: {e}");
        return ExitCode::from(2);
    }
    match real_main(cli.command) {
        Ok(code) => code,
        Err(e) => {
            if let Some(ce) = e.downcast_ref::<ConfigError>() {
                eprintln!("{ce}");
                return ExitCode::from(config::EXIT_CONFIG as u8);
            }
            if let Some(se) = e.downcast_ref::<StoreError>() {
                eprintln!("nuni: {se}");
                return ExitCode::from(EXIT_IOERR);
            }
            eprintln!("nuni: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// `sysexits.h` EX_IOERR: the state directory or database is unusable.
const EXIT_IOERR: u8 = 74;

fn real_main(command: Command) -> anyhow::Result<ExitCode> {
    match command {
        Command::CheckConfig { path } => {
            let cfg = Config::load(&path)?;
            cfg.resolve_secrets(&path, credentials_dir().as_deref())?;
            println!("{}: valid", path.display());
            Ok(ExitCode::SUCCESS)
        }
        Command::Run {
            config,
            events,
            listen,
        } => {
            let (cfg, mut secrets, mode, state_dir, mut events_script) = match &config {
                Some(path) => {
                    let cfg = Config::load(path)?;
                    // Secrets are checked at start, not at first use, so a
                    // typo fails the service start instead of the first alert.
                    let secrets = cfg.resolve_secrets(path, credentials_dir().as_deref())?;
                    let dir = cfg.daemon.state_dir();
                    (
                        cfg,
                        secrets,
                        format!("config {}", path.display()),
                        dir,
                        Vec::new(),
                    )
                }
                None => {
                    // The demo keeps its outbox apart from any real one.
                    let dir =
                        std::env::temp_dir().join(format!("nuni-demo-{}", std::process::id()));
                    (
                        Config::default(),
                        Default::default(),
                        "DEMO (no --config): a recorded person staggers and collapses; this is not monitoring anyone"
                            .to_owned(),
                        dir,
                        Vec::new(),
                    )
                }
            };
            let mut cfg = cfg;
            if let Some(l) = listen {
                let named = config.clone().unwrap_or_else(|| "command line".into());
                cfg.override_listen(&named, &l)?;
            }
            if let Some(path) = events {
                events_script = script::load(&path)?;
            }
            let demo_dir = config.is_none().then(|| state_dir.clone());
            let input = match config {
                Some(_) => perception_input(&cfg, secrets.source_password.take())?,
                None => Some(daemon::Input::Keypoints {
                    frames: nuni::demo::frames(),
                    pipeline: nuni::perception::run::pipeline(&cfg, None)?,
                }),
            };
            let demo = config.is_none();
            let result = runtime()?.block_on(async move {
                if demo {
                    // A local caregiver that verifies and prints the alert.
                    use base64::Engine as _;
                    let raw: Vec<u8> = (0..32).map(|_| fastrand::u8(..)).collect();
                    let secret = format!(
                        "whsec_{}",
                        base64::engine::general_purpose::STANDARD.encode(raw)
                    );
                    let key = nuni::alert::sign::WebhookKey::parse(&secret)?;
                    let url = nuni::demo::caregiver(key).await?;
                    cfg.alerts.webhook.push(nuni::config::Webhook {
                        name: "demo-caregiver".into(),
                        kind: nuni::config::WebhookKind::Standard,
                        url,
                        secret: None,
                    });
                    secrets.webhooks.push(Some(
                        nuni::config::secret::SecretSource::Value(secret).resolve(None)?,
                    ));
                }
                daemon::run(daemon::RunOptions {
                    config: cfg,
                    input,
                    secrets,
                    state_dir,
                    script: events_script,
                    mode,
                })
                .await
            });
            if let Some(dir) = demo_dir {
                let _ = std::fs::remove_dir_all(dir);
            }
            result?;
            Ok(ExitCode::SUCCESS)
        }
        Command::ProbeSource {
            url,
            password_env,
            password_file,
            json,
        } => {
            use nuni::config::secret::SecretSource;
            let pw = match (password_env, password_file) {
                (Some(v), _) => Some(SecretSource::Env(v)),
                (None, Some(f)) => Some(SecretSource::File(f)),
                (None, None) => None,
            }
            .map(|s| s.resolve(None))
            .transpose()?;
            let mut settings = nuni::source::Settings::for_url(&url);
            settings.password = pw.map(|p| p.expose().to_owned());
            let p = nuni::source::probe(&settings)?;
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
                println!("  opened in    {:.0} ms", p.open_ms);
                println!("  first frame  {:.0} ms after connecting", p.first_frame_ms);
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Extract { video, out, config } => {
            use nuni::perception::{run, runtime::Runtime};
            use std::io::Write as _;
            let cfg = config_or_default(config.as_deref())?;
            let rt = Runtime::from_config(&cfg.inference, &cfg.daemon.state_dir())?;
            let mut model = run::pose_model(&cfg, &rt)?;
            let mut w = std::io::BufWriter::new(
                std::fs::File::create(&out)
                    .with_context(|| format!("cannot create {}", out.display()))?,
            );
            let n = run::extract(&mut model, &video, |f| {
                let line = serde_json::to_string(&f).map_err(|e| e.to_string())?;
                writeln!(w, "{line}").map_err(|e| format!("{}: {e}", out.display()))
            })?;
            w.flush()?;
            eprintln!("{n} frames -> {}", out.display());
            Ok(ExitCode::SUCCESS)
        }
        Command::Eval {
            labels,
            config,
            json,
            cache,
            no_cache,
            thresholds,
            limits,
        } => {
            use nuni::eval::{self, Thresholds};
            let cfg = config_or_default(config.as_deref())?;
            let from_file = match &thresholds {
                Some(p) => Thresholds::load(p)?,
                None => Thresholds::default(),
            };
            let cache = (!no_cache).then(|| cache.unwrap_or_else(eval::keypoints::default_cache));
            let report = eval::run(
                &eval::Options {
                    labels,
                    config: cfg,
                    cache,
                    thresholds: limits.or(from_file),
                },
                |line| eprintln!("{line}"),
            )?;
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{}", eval::render(&report.clips, &report.totals));
            }
            for f in &report.failures {
                eprintln!("nuni eval: below threshold: {f}");
            }
            Ok(if report.failures.is_empty() {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            })
        }
        Command::Annotate {
            video,
            out,
            config,
            cache,
            no_cache,
        } => {
            let cache =
                (!no_cache).then(|| cache.unwrap_or_else(nuni::eval::keypoints::default_cache));
            let s = nuni::annotate::run(&nuni::annotate::Options {
                video,
                out: out.clone(),
                config: config_or_default(config.as_deref())?,
                cache,
            })?;
            let cues: Vec<String> = s.cues.iter().map(|(t, c)| format!("{c}@{t:.1}")).collect();
            eprintln!(
                "{} frames ({}x{}) -> {}; cues: {}; asked: {}",
                s.frames,
                s.width,
                s.height,
                out.display(),
                if cues.is_empty() {
                    "-".into()
                } else {
                    cues.join(" ")
                },
                s.asked_at.map_or("no".into(), |t| format!("at {t:.1} s")),
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Replay { keypoints, config } => {
            use nuni::perception::{pipeline::Observed, pose, run};
            let cfg = config_or_default(config.as_deref())?;
            let name = keypoints.display().to_string();
            let text = std::fs::read_to_string(&keypoints)
                .with_context(|| format!("cannot read {name}"))?;
            let frames = pose::parse_jsonl(&name, &text)?;
            let mut pl = run::pipeline(&cfg, None)?;
            for f in &frames {
                for o in pl.push(f)? {
                    if let Observed::Cue { .. } = o {
                        println!("{}", serde_json::to_string(&o)?);
                    }
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Alerts { db, limit, json } => {
            let list = alert::Outbox::new(db.open()?).recent(limit)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&list)?);
            } else {
                print!("{}", alert::render(&list));
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Report { db, since, json } => {
            let store = db.open()?;
            let now = chrono::Utc::now();
            let since = since
                .map(|s| records::parse_since(&s, now, &chrono::Local))
                .transpose()
                .map_err(anyhow::Error::msg)?;
            let nights = records::report(&store, since, &chrono::Local)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&nights)?);
            } else {
                print!("{}", records::render(&nights));
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Camera {
            config,
            json,
            action,
        } => camera_command(&config, json, action),
        Command::Trials {
            config,
            json,
            tolerance,
        } => {
            let cfg = match &config {
                Some(path) => Config::load(path)?,
                None => Config::default(),
            };
            let Some(tolerance) = (tolerance >= 0.0)
                .then(|| Duration::try_from_secs_f64(tolerance).ok())
                .flatten()
            else {
                anyhow::bail!("--tolerance must be a number of seconds >= 0");
            };
            let report = runtime()?.block_on(trials::run_all(cfg.controller_config(), tolerance));
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{}", report.table());
            }
            Ok(if report.all_correct() {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            })
        }
    }
}

/// What `run` watches: nothing, a keypoints JSONL file, or a camera stream
/// or video through the pose model. Models load here, before READY, so a
/// bad model stops the start with its shapes named.
fn perception_input(
    cfg: &Config,
    password: Option<nuni::config::secret::Secret>,
) -> anyhow::Result<Option<daemon::Input>> {
    use nuni::perception::{pose, run, runtime::Runtime};
    let url = &cfg.source.url;
    if url.is_empty() {
        return Ok(None);
    }
    if url.ends_with(".jsonl") {
        let text = std::fs::read_to_string(url)
            .with_context(|| format!("source.url: cannot read {url}"))?;
        let frames = pose::parse_jsonl(url, &text)?;
        return Ok(Some(daemon::Input::Keypoints {
            frames,
            pipeline: run::pipeline(cfg, None)?,
        }));
    }
    let rt = Runtime::from_config(&cfg.inference, &cfg.daemon.state_dir())?;
    let model = Box::new(run::pose_model(cfg, &rt)?);
    Ok(Some(daemon::Input::Camera {
        source: nuni::source::Settings::from_config(
            &cfg.source,
            password.map(|s| s.expose().to_owned()),
        ),
        model,
        pipeline: run::pipeline(cfg, Some(&rt))?,
    }))
}

fn camera_command(path: &Path, json: bool, action: CameraCommand) -> anyhow::Result<ExitCode> {
    use nuni::camera::cli::{self, Action, PresetOp};
    use nuni::camera::ptz::Ptz;
    let cfg = Config::load(path)?;
    let secrets = cfg.resolve_secrets(path, credentials_dir().as_deref())?;
    let Some(ptz) = Ptz::from_config(
        &cfg.camera,
        secrets.camera_password.as_ref().map(|s| s.expose()),
    )?
    else {
        eprintln!(
            "{}: camera.backend is \"none\": set it to \"tapo\" (Tapo C220 local API) or \"onvif\", with camera.host and camera.password",
            path.display()
        );
        return Ok(ExitCode::from(config::EXIT_CONFIG as u8));
    };
    let action = match action {
        CameraCommand::Probe => Action::Probe,
        CameraCommand::Move { pan, tilt } => Action::Move { pan, tilt },
        CameraCommand::Privacy { state } => Action::Privacy(state == "on"),
        CameraCommand::Presets { op } => Action::Presets(match op {
            None => PresetOp::List,
            Some(PresetCommand::Save { name }) => PresetOp::Save(name),
            Some(PresetCommand::Delete { preset }) => PresetOp::Delete(preset),
            Some(PresetCommand::Goto { preset }) => PresetOp::Goto(preset),
        }),
    };
    match runtime()?.block_on(cli::run(&ptz, &cfg.camera, action)) {
        Ok(out) => {
            if json {
                println!("{}", serde_json::to_string_pretty(&out.json)?);
            } else {
                print!("{}", out.text);
            }
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => {
            eprintln!("nuni camera: {e}");
            Ok(ExitCode::FAILURE)
        }
    }
}

/// The configuration named with `--config`, or the built-in defaults.
fn config_or_default(path: Option<&Path>) -> Result<Config, ConfigError> {
    path.map_or_else(|| Ok(Config::default()), Config::load)
}

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")
}

fn credentials_dir() -> Option<PathBuf> {
    std::env::var_os("CREDENTIALS_DIRECTORY")
        .map(PathBuf::from)
        .filter(|p| Path::new(p).is_dir())
}
