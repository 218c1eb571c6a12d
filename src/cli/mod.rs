//! Command-line front end: `evomotion <command>`; every command prints JSON (or a table) on stdout.
//!
//! Each area has its own file with its clap arguments and a `run` function; this file only dispatches.

pub mod generate;
pub mod quality;

use clap::{Parser, Subcommand};

pub mod demos;
pub mod evolve;
pub mod report;
pub mod robot;
pub mod serve;
pub mod snapshot;
pub mod structure;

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
    /// Evolve a snapshot's database offline (the paper's evolutionary process) and write the result.
    Evolve(evolve::EvolveArgs),
    /// Robot model: forward kinematics, inverse dynamics, model facts.
    Robot(robot::RobotArgs),
    /// Generate one reach for a target from a snapshot (JSON on stdout, as `POST /generate`).
    Generate(generate::GenerateArgs),
    /// Quality evaluations of generation (leave one subject out).
    Quality(quality::QualityArgs),
    /// Snapshot files: inspect, verify, restructure.
    Snapshot(snapshot::SnapshotArgs),
    /// Human demonstrations: show them retargeted, plot one.
    Demos(demos::DemosArgs),
    /// Results: plots and a size/quality table of the general and clustered structures.
    Report(report::ReportArgs),
    /// Database structures: search the smallest one within quality bounds.
    Structure(structure::StructureArgs),
    /// Run the HTTP service on the snapshot directory.
    Serve(serve::ServeArgs),
}

/// Runs one parsed command line.
///
/// # Errors
/// Whatever the command reports; the binary prints it and exits non-zero.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Evolve(args) => evolve::run(args),
        Command::Robot(args) => robot::run(args),
        Command::Generate(args) => generate::run(args),
        Command::Quality(args) => quality::run(args),
        Command::Snapshot(args) => snapshot::run(args),
        Command::Demos(args) => demos::run(args),
        Command::Report(args) => report::run(args),
        Command::Structure(args) => structure::run(args),
        Command::Serve(args) => serve::run(args),
    }
}

/// Writes `text` (and a newline when `newline`) to stdout. A closed pipe (`evomotion … | head`) is
/// not an error: the reader has what it wanted, so the command ends quietly instead of panicking
/// the way `println!` does.
///
/// # Errors
/// Any other write error.
pub fn emit(text: &str, newline: bool) -> anyhow::Result<()> {
    use std::io::Write as _;
    let mut stdout = std::io::stdout().lock();
    let written = stdout
        .write_all(text.as_bytes())
        .and_then(|()| {
            if newline {
                stdout.write_all(b"\n")
            } else {
                Ok(())
            }
        })
        .and_then(|()| stdout.flush());
    match written {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        other => Ok(other?),
    }
}
