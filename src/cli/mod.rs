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
mod robot_init;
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

impl Cli {
    /// The command line as the binary reads it: the derived commands, where every option or
    /// positional that takes a value also takes a negative number (`--duration -1`, not only
    /// `--duration=-1`), so that the command's own range check answers it instead of clap's
    /// "unexpected argument '-1'". No flag of this CLI is a digit, so none is shadowed. Where clap
    /// does not see a negative number as one, a float's exponent (`-1e-7`) or a comma-separated
    /// list (`--sweep-bands -5,10`), the value may be anything that starts with `-`; a flag given
    /// there by mistake is then refused by the value's parser.
    pub fn command_line() -> clap::Command {
        negative_numbers_as_values(<Self as clap::CommandFactory>::command())
    }

    /// Parses the process's arguments with [`Cli::command_line`]; a usage error or `--help`
    /// prints clap's message and exits, as [`Parser::parse`] does.
    pub fn parse_args() -> Self {
        Self::try_parse_args_from(std::env::args_os()).unwrap_or_else(|e| e.exit())
    }

    /// [`Cli::parse_args`] on the given arguments (the first is the program name), returning
    /// clap's error instead of exiting.
    ///
    /// # Errors
    /// A usage error, or `--help` / `--version` (clap's display "errors").
    pub fn try_parse_args_from<I, T>(args: I) -> Result<Self, clap::Error>
    where
        I: IntoIterator<Item = T>,
        T: Into<std::ffi::OsString> + Clone,
    {
        use clap::FromArgMatches as _;
        let mut command = Self::command_line();
        let mut matches = command.try_get_matches_from_mut(args)?;
        Self::from_arg_matches_mut(&mut matches).map_err(|e| e.format(&mut command))
    }
}

/// `command` and its subcommands, each argument that takes a value allowing negative numbers, and
/// each float or list any value that starts with `-`.
fn negative_numbers_as_values(command: clap::Command) -> clap::Command {
    command
        .mut_args(|arg| {
            if !arg.get_action().takes_values() {
                return arg;
            }
            let float = arg.get_value_parser().type_id() == std::any::TypeId::of::<f64>();
            let list = arg.get_value_delimiter().is_some();
            let arg = arg.allow_negative_numbers(true);
            if float || list {
                arg.allow_hyphen_values(true)
            } else {
                arg
            }
        })
        .mut_subcommands(negative_numbers_as_values)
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

/// A robot: `--robot PROFILE` (a `robots/NAME.toml`), or a chain named by `--urdf`, `--base` and
/// `--tip` (the bundled default robot when none is given); the arguments of every command that
/// takes a robot.
#[derive(Debug, clap::Args)]
pub struct ChainArgs {
    /// Robot profile, e.g. robots/panda.toml (`evomotion robot init` writes one) [default: the
    /// bundled robots/mahru_like_arm.toml].
    #[arg(long, value_name = "PROFILE", conflicts_with_all = ["urdf", "base", "tip"])]
    pub robot: Option<std::path::PathBuf>,
    /// URDF of the robot, without a profile [default: the bundled robots/mahru_like_arm.urdf].
    #[arg(long)]
    pub urdf: Option<std::path::PathBuf>,
    /// Base link of the chain, without a profile [default: the default profile's].
    #[arg(long)]
    pub base: Option<String>,
    /// Tip link of the chain (the fingertip), without a profile [default: the default profile's].
    #[arg(long)]
    pub tip: Option<String>,
}

impl ChainArgs {
    /// The robot's profile: `--robot`'s, the default robot's, or for `--urdf/--base/--tip` the
    /// default profile's arm links, held joints and weights on that chain (which must then have
    /// those links; otherwise the message says to write a profile with `evomotion robot init`).
    ///
    /// # Errors
    /// An unreadable or refused profile or chain (the message names the file and the field).
    pub fn profile(&self) -> anyhow::Result<crate::robot::RobotProfile> {
        use crate::robot::RobotProfile;
        use anyhow::Context as _;
        if let Some(path) = &self.robot {
            return Ok(RobotProfile::load(path)?);
        }
        let default = RobotProfile::default_robot();
        if self.urdf.is_none() && self.base.is_none() && self.tip.is_none() {
            return Ok(default);
        }
        let model = self.load()?;
        let urdf_path = self
            .urdf
            .clone()
            .unwrap_or_else(|| default.urdf_path.clone());
        let on_chain = |link: &str| model.chain_links().contains(&link);
        let arm = &default.arm;
        if ![&arm.shoulder, &arm.elbow, &arm.wrist]
            .iter()
            .all(|l| on_chain(l))
        {
            anyhow::bail!(
                "the chain {} -> {} of {} has no links named as the default robot's arm \
                 (shoulder {:?}, elbow {:?}, wrist {:?}): describe the robot with a profile, \
                 `evomotion robot init --urdf {} --base {} --tip {} --out robots/NAME.toml`, then \
                 pass --robot robots/NAME.toml",
                model.base_link(),
                model.tip_link(),
                urdf_path.display(),
                arm.shoulder,
                arm.elbow,
                arm.wrist,
                urdf_path.display(),
                model.base_link(),
                model.tip_link(),
            );
        }
        let names = model.joint_names().to_vec();
        let keep = |list: &[(String, f64)]| -> Vec<(String, f64)> {
            list.iter()
                .filter(|(j, _)| names.contains(j))
                .cloned()
                .collect()
        };
        let rest: Vec<(String, f64)> = default
            .model
            .joint_names()
            .iter()
            .cloned()
            .zip(default.rest.iter().copied())
            .collect();
        crate::robot::profile::profile_from_parts(
            urdf_path.clone(),
            urdf_path,
            model,
            &arm.shoulder,
            &arm.elbow,
            &arm.wrist,
            &keep(&default.hold),
            &keep(&rest),
            default.tracking,
            default.placement,
        )
        .context("using the default robot's arm links on this chain")
    }

    /// The chain's model (`--robot`'s chain, or `--urdf/--base/--tip`).
    ///
    /// # Errors
    /// The URDF cannot be read or parsed, or has no such chain (the message names the file and
    /// both links).
    pub fn load(&self) -> anyhow::Result<crate::robot::RobotModel> {
        use anyhow::Context as _;
        if self.robot.is_some() {
            return Ok(self.profile()?.model);
        }
        let default = crate::robot::RobotProfile::default_robot();
        let base = self.base.as_deref().unwrap_or(default.base());
        let tip = self.tip.as_deref().unwrap_or(default.tip());
        match &self.urdf {
            Some(path) => crate::robot::RobotModel::from_urdf_file(path, base, tip)
                .with_context(|| format!("loading chain {base} -> {tip} from {}", path.display())),
            None => crate::robot::RobotModel::from_urdf_str(crate::robot::DEFAULT_URDF, base, tip)
                .with_context(|| format!("loading chain {base} -> {tip} of the default robot")),
        }
    }
}

/// Refuses a snapshot whose robot is not the profile's chain (the same URDF text, base and tip):
/// `--robot` on a command that reads its robot from a snapshot checks that they agree.
///
/// # Errors
/// The two robots differ; the message names both.
pub fn check_snapshot_robot(
    profile: &crate::robot::RobotProfile,
    model: &crate::robot::RobotModel,
    snapshot: &std::path::Path,
) -> anyhow::Result<()> {
    let same = profile.model.urdf() == model.urdf()
        && profile.base() == model.base_link()
        && profile.tip() == model.tip_link();
    if !same {
        anyhow::bail!(
            "the snapshot {} is for the robot {:?} ({} -> {}), not for the profile {} ({:?}, {} -> \
             {}{}): build its database with `evomotion demos import --robot {}`",
            snapshot.display(),
            model.robot_name(),
            model.base_link(),
            model.tip_link(),
            profile.path.display(),
            profile.model.robot_name(),
            profile.base(),
            profile.tip(),
            if profile.model.urdf() == model.urdf() {
                ""
            } else {
                ", another URDF"
            },
            profile.path.display(),
        );
    }
    Ok(())
}
