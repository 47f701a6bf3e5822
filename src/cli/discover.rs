//! Find the cameras on the local network (ONVIF WS-Discovery): what to
//! put in `camera.host`, before there is any configuration.

use crate::camera::discovery::{self, Discover};
use std::net::{Ipv4Addr, SocketAddrV4};
use std::process::ExitCode;

#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// Seconds to listen for answers.
    #[arg(long, value_name = "SECS", default_value_t = 3.0)]
    pub(crate) wait: f64,
    /// The local address to probe from, which picks the network (default:
    /// the system's route for multicast).
    #[arg(long, value_name = "IP", default_value_t = Ipv4Addr::UNSPECIFIED)]
    pub(crate) interface: Ipv4Addr,
    /// Ask one host (its port 3702) instead of the whole network: a camera
    /// on another subnet, which multicast does not reach.
    #[arg(long, value_name = "IP")]
    pub(crate) host: Option<Ipv4Addr>,
    #[arg(long)]
    pub(crate) json: bool,
}

pub(crate) fn run(args: Args) -> anyhow::Result<ExitCode> {
    if !(args.wait.is_finite() && (0.1..=60.0).contains(&args.wait)) {
        anyhow::bail!(
            "--wait must be between 0.1 and 60 seconds, not {}",
            args.wait
        );
    }
    let d = Discover {
        wait: std::time::Duration::from_secs_f64(args.wait),
        interface: args.interface,
        to: args.host.map_or(discovery::GROUP, |h| {
            SocketAddrV4::new(h, discovery::GROUP.port())
        }),
    };
    let found = super::common::runtime()?.block_on(discovery::discover(d))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&found)?);
    } else if found.is_empty() {
        println!(
            "no camera answered in {} s (is it on this network, and ONVIF on? A Tapo: the app's Camera Account must be set)",
            args.wait
        );
    } else {
        for c in &found {
            let name = c.name.as_deref().unwrap_or("(no name)");
            let model = c.hardware.as_deref().unwrap_or("?");
            println!(
                "{}  {name}  model {model}  {}",
                c.host(),
                c.xaddrs.join(" ")
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
