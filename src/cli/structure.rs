//! `evomotion structure search`: the smallest clustered structure within bounds of the general one.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand};

use crate::report::search::{SearchBounds, search};
use crate::snapshot::Snapshot;

/// Arguments of `evomotion structure`.
#[derive(Debug, Args)]
pub struct StructureArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: StructureCommand,
}

/// `evomotion structure` subcommands.
#[derive(Debug, Subcommand)]
pub enum StructureCommand {
    /// Find the smallest clustered structure whose motions stay within the bounds of the general one.
    Search(SearchArgs),
}

/// Arguments of `evomotion structure search`.
#[derive(Debug, Args)]
pub struct SearchArgs {
    /// The general snapshot to restructure and compare against.
    #[arg(long)]
    pub from: PathBuf,
    /// Largest mean RMS joint distance to the general structure's motions, rad.
    #[arg(long, default_value_t = 0.2)]
    pub max_rms: f64,
    /// Largest mean torque cost as a multiple of the general's.
    #[arg(long, default_value_t = 1.1)]
    pub max_torque_ratio: f64,
    /// Largest mean squared-jerk cost as a multiple of the general's.
    #[arg(long, default_value_t = 1.5)]
    pub max_jerk_ratio: f64,
    /// Where to write the chosen snapshot.
    #[arg(long)]
    pub out: PathBuf,
    /// Where to write the table of every candidate tried (JSON).
    #[arg(long)]
    pub table: PathBuf,
}

/// Runs `evomotion structure`.
///
/// # Errors
/// If the input cannot be loaded, the search fails or a file cannot be written.
pub fn run(args: StructureArgs) -> anyhow::Result<()> {
    let StructureCommand::Search(a) = args.command;
    let from = Snapshot::load(&a.from).with_context(|| format!("loading {}", a.from.display()))?;
    let bounds = SearchBounds {
        max_rms: a.max_rms,
        max_torque_ratio: a.max_torque_ratio,
        max_jerk_ratio: a.max_jerk_ratio,
    };
    let (outcome, answer) = search(&from, bounds).context("searching structures")?;
    let json = serde_json::to_vec_pretty(&outcome)?;
    crate::snapshot::write_atomic(&a.table, &json)
        .with_context(|| format!("writing {}", a.table.display()))?;
    match answer {
        Some(snap) => {
            snap.save_atomic(&a.out)
                .with_context(|| format!("writing {}", a.out.display()))?;
            let row = &outcome.candidates[outcome.chosen.unwrap_or(0)].row;
            println!(
                "{}",
                serde_json::json!({"chosen": row.structure, "primitives": row.primitives,
                    "bytes": row.bytes, "similarity_rms": row.similarity_rms,
                    "torque_cost": row.torque_cost, "squared_jerk_cost": row.squared_jerk_cost,
                    "general": {"torque_cost": outcome.general.torque_cost,
                        "squared_jerk_cost": outcome.general.squared_jerk_cost},
                    "tried": outcome.candidates.len(), "out": a.out.display().to_string()})
            );
            Ok(())
        }
        None => anyhow::bail!(
            "no candidate of the {} tried is within the bounds (table in {})",
            outcome.candidates.len(),
            a.table.display()
        ),
    }
}
