//! Command-line front end: `evomotion <command>`; every command prints JSON (or a table) on stdout.
//!
//! Each area has its own file with its clap arguments and a `run` function; this file only dispatches.

pub mod serve;

use clap::{Parser, Subcommand};

/// evomotion: human-like, torque-efficient reaching motions for robot arms.
#[derive(Debug, Parser)]
#[command(name = "evomotion", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the HTTP service on the snapshot directory.
    Serve(serve::ServeArgs),
}

/// Runs one parsed command line.
///
/// # Errors
/// Whatever the command reports; the binary prints it and exits non-zero.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Serve(args) => serve::run(args),
    }
}
