//! `nuni setup`: the guided first run, in a browser (see `crate::setup`).

use crate::camera::discovery::Discover;
use crate::setup::{code::Code, options::Options, server};
use std::net::{Ipv4Addr, SocketAddr};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

/// The configuration setup starts from when there is none yet.
const SHIPPED: &str = include_str!("../../config.toml");

#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// Where the page is served: every address, so a phone on the same
    /// network can open it (it needs the one-time code).
    #[arg(long, value_name = "ADDR", default_value = "0.0.0.0:8080")]
    pub(crate) listen: SocketAddr,
    /// The file system root setup writes under (etc/nuni/config.toml,
    /// etc/nuni/credentials/).
    #[arg(long, value_name = "DIR", default_value = "/")]
    pub(crate) root: PathBuf,
    /// The local address camera discovery probes from (default: the
    /// system's route for multicast).
    #[arg(long, value_name = "IP", default_value_t = Ipv4Addr::UNSPECIFIED)]
    pub(crate) discover_from: Ipv4Addr,
    /// What starts the service once the configuration is written; the
    /// rest of the line is its arguments. The default restarts a service
    /// already running, so a second run's changes take effect.
    #[arg(
        long,
        value_name = "COMMAND",
        num_args = 1..,
        allow_hyphen_values = true,
        default_values = ["sh", "-c", "systemctl enable nuni.service && systemctl restart --no-block nuni.service"]
    )]
    pub(crate) start_command: Vec<String>,
    /// The script that installs a missing model (the package's; it is
    /// told where with NUNI_MODEL_DEST).
    #[arg(long, value_name = "PROGRAM", default_value = "nuni-prepare-models")]
    pub(crate) prepare_command: String,
}

pub(crate) fn run(args: Args) -> anyhow::Result<ExitCode> {
    let _lock = crate::setup::files::Root::new(&args.root).lock()?;
    let rt = super::common::runtime()?;
    rt.block_on(async {
        let listener = tokio::net::TcpListener::bind(args.listen)
            .await
            .map_err(|e| anyhow::anyhow!("cannot serve the setup page on {}: {e}", args.listen))?;
        let addr = listener.local_addr()?;
        let code = Code::new().map_err(|e| anyhow::anyhow!("no random source: {e}"))?;
        // The first line names the port (tests read it); then the code.
        println!("nuni setup: listening on {addr}");
        println!(
            "open http://<this device>:{}/ on the bedside display, or on a phone on this network with the code {}",
            addr.port(),
            code.shown()
        );
        let opts = Options {
            root: args.root.clone(),
            template: SHIPPED.to_owned(),
            start: args.start_command.clone(),
            discover: Discover {
                interface: args.discover_from,
                ..Discover::default()
            },
            policy: crate::alert::target::Policy::from_config(&crate::config::Alerts::default()),
            prepare: vec![args.prepare_command.clone()],
        };
        let announce: Arc<dyn Fn(&str) + Send + Sync> = Arc::new(|c: &str| {
            println!("too many wrong codes: the new code is {c}");
        });
        let stop = tokio_util::sync::CancellationToken::new();
        let (finished, task) = server::serve(listener, opts, code, announce, stop.clone());
        tokio::select! {
            _ = tokio::signal::ctrl_c() => stop.cancel(),
            () = finished.cancelled() => {}
        }
        task.await?;
        if finished.is_cancelled() {
            println!("nuni setup: done");
            Ok(ExitCode::SUCCESS)
        } else {
            println!("nuni setup: stopped before it was done; nothing more was written");
            Ok(ExitCode::FAILURE)
        }
    })
}
