//! `evomotion snapshot inspect|verify|restructure`: look into, check and restructure snapshot files.
//!
//! Every command prints one JSON document on stdout. `verify` exits 0 with `{"ok":true,…}` or
//! exits 1 with `{"ok":false,…,"error":…}` naming the problem (also on stderr).

use std::path::PathBuf;

use anyhow::Context as _;
use clap::{Args, Subcommand};
use serde_json::json;

use crate::database::StructureSpec;
use crate::snapshot::Snapshot;

/// Arguments of `evomotion snapshot`.
#[derive(Debug, Args)]
pub struct SnapshotArgs {
    /// What to do with a snapshot file.
    #[command(subcommand)]
    pub command: SnapshotCommand,
}

/// The `snapshot` subcommands.
#[derive(Debug, Subcommand)]
pub enum SnapshotCommand {
    /// Print a JSON summary: robot, structure and cells, primitives, sizes, evolution history.
    Inspect {
        /// The snapshot file.
        file: PathBuf,
    },
    /// Verify a snapshot completely (format, robot, shapes, limits, structure, checksum).
    Verify {
        /// The snapshot file.
        file: PathBuf,
    },
    /// Write a copy of a snapshot with another database structure (its parent is the source).
    Restructure {
        /// The source snapshot file.
        #[arg(long)]
        from: PathBuf,
        /// The new structure: general:K, clustered:NXxNYxNZ:PER_CELL, type1 or type2.
        #[arg(long)]
        structure: String,
        /// Where to write the new snapshot (atomically).
        #[arg(long)]
        out: PathBuf,
        /// Id of the new snapshot (default: derived from its content).
        #[arg(long)]
        id: Option<String>,
        /// Description of the new snapshot (default: says what it was restructured from).
        #[arg(long)]
        description: Option<String>,
    },
}

/// Runs one `snapshot` subcommand.
///
/// # Errors
/// A file that cannot be read, written or verified, or a bad structure spec.
pub fn run(args: SnapshotArgs) -> anyhow::Result<()> {
    match args.command {
        SnapshotCommand::Inspect { file } => {
            let snapshot = Snapshot::load(&file)
                .with_context(|| format!("loading snapshot {}", file.display()))?;
            print_json(&snapshot.summary())
        }
        SnapshotCommand::Verify { file } => match Snapshot::load(&file) {
            Ok(snapshot) => print_json(&json!({
                "ok": true,
                "file": file,
                "id": snapshot.id,
                "checksum": snapshot.checksum,
                "structure": snapshot.database.spec().to_string(),
                "primitives": snapshot.database.len(),
                "robot": snapshot.robot.name,
            })),
            Err(e) => {
                print_json(&json!({ "ok": false, "file": file, "error": e.to_string() }))?;
                Err(anyhow::Error::new(e).context(format!("verifying snapshot {}", file.display())))
            }
        },
        SnapshotCommand::Restructure {
            from,
            structure,
            out,
            id,
            description,
        } => {
            let source = Snapshot::load(&from)
                .with_context(|| format!("loading snapshot {}", from.display()))?;
            let spec: StructureSpec = structure.parse().context("reading --structure")?;
            let database = source
                .database
                .restructure(spec)
                .context("restructuring the database")?;
            let description = description.unwrap_or_else(|| {
                format!(
                    "{} restructured from {} ({}, {} primitives) to {spec}",
                    source.description,
                    source.id,
                    source.database.spec(),
                    source.database.len()
                )
            });
            let snapshot = source
                .derive(id, description, database, source.evolution.clone())
                .context("building the restructured snapshot")?;
            snapshot
                .save_atomic(&out)
                .with_context(|| format!("writing {}", out.display()))?;
            print_json(&json!({
                "ok": true,
                "out": out,
                "id": snapshot.id,
                "parent_id": snapshot.parent_id,
                "structure": spec.to_string(),
                "primitives": snapshot.database.len(),
                "source_primitives": source.database.len(),
                "bytes": snapshot.size_bytes(),
                "checksum": snapshot.checksum,
            }))
        }
    }
}

fn print_json(value: &serde_json::Value) -> anyhow::Result<()> {
    super::emit(
        &serde_json::to_string_pretty(value)
            .context("printing JSON")?
            .to_string(),
        true,
    )?;
    Ok(())
}
