//! The `nuni` command line: parse the arguments, set up logging, run the
//! subcommand (`cli`), and turn its error into a message and an exit code
//! (0 ok, 1 failure, 2 bad usage, 74 unusable state directory or database,
//! 78 invalid configuration).

#![warn(clippy::unwrap_used)]

mod cli;

use clap::Parser as _;
use std::process::ExitCode;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    if let Err(e) = nuni::logging::init(args.log_format, args.log.as_deref()) {
        eprintln!("nuni: {e}");
        return ExitCode::from(2);
    }
    match cli::dispatch(args.command) {
        Ok(code) => code,
        Err(e) => cli::failed(&e),
    }
}
