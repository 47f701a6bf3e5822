//! The `nuni` command line: parse the arguments and hand them to
//! `nuni::cli::run`, which runs the subcommand and maps its error to an
//! exit code (0 ok, 1 failure, 2 bad usage, 74 unusable state directory or
//! database, 78 invalid configuration).

use clap::Parser as _;
use std::process::ExitCode;

fn main() -> ExitCode {
    nuni::cli::run(nuni::cli::Cli::parse())
}
