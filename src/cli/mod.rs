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

/// A kinematic chain of a robot: `--urdf` (the bundled default robot when absent), `--base` and
/// `--tip`; the arguments of `robot info` and of the `demos` commands that retarget.
#[derive(Debug, clap::Args)]
pub struct ChainArgs {
    /// URDF of the robot [default: the bundled robots/mahru_like_arm.urdf].
    #[arg(long)]
    pub urdf: Option<std::path::PathBuf>,
    /// Base link of the chain.
    #[arg(long, default_value = crate::robot::DEFAULT_BASE_LINK)]
    pub base: String,
    /// Tip link of the chain (the fingertip).
    #[arg(long, default_value = crate::robot::DEFAULT_TIP_LINK)]
    pub tip: String,
}

impl ChainArgs {
    /// The chain's model.
    ///
    /// # Errors
    /// The URDF cannot be read or parsed, or has no such chain (the message names the file and
    /// both links).
    pub fn load(&self) -> anyhow::Result<crate::robot::RobotModel> {
        use anyhow::Context as _;
        let (base, tip) = (&self.base, &self.tip);
        match &self.urdf {
            Some(path) => crate::robot::RobotModel::from_urdf_file(path, base, tip)
                .with_context(|| format!("loading chain {base} -> {tip} from {}", path.display())),
            None => crate::robot::RobotModel::from_urdf_str(crate::robot::DEFAULT_URDF, base, tip)
                .with_context(|| format!("loading chain {base} -> {tip} of the default robot")),
        }
    }
}
