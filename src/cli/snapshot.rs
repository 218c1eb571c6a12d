//! `evomotion snapshot inspect|verify|restructure|push|pull`: look into, check and restructure
//! snapshot files, and move them in and out of a PostgreSQL store.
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
    /// Store a snapshot file in a PostgreSQL store (verified first; the same snapshot again is a
    /// no-op, another snapshot under a stored id is refused).
    Push {
        /// The snapshot file.
        file: PathBuf,
        /// The store: `postgres://user@host:port/db`.
        #[arg(long, env = "EVOMOTION_STORE")]
        store: String,
    },
    /// Write a snapshot of a PostgreSQL store to a file (verified, written atomically).
    Pull {
        /// The snapshot id.
        id: String,
        /// The store: `postgres://user@host:port/db`.
        #[arg(long, env = "EVOMOTION_STORE")]
        store: String,
        /// Where to write it.
        #[arg(long)]
        out: PathBuf,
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
                "id": snapshot.id(),
                "checksum": snapshot.checksum(),
                "structure": snapshot.database().spec().to_string(),
                "primitives": snapshot.database().len(),
                "robot": snapshot.robot().name,
            })),
            Err(e) => {
                print_json(
                    &json!({ "ok": false, "file": file, "error": crate::telemetry::error_chain(&e) }),
                )?;
                Err(anyhow::Error::new(e).context(format!("verifying snapshot {}", file.display())))
            }
        },
        SnapshotCommand::Push { file, store } => {
            let bytes =
                std::fs::read(&file).with_context(|| format!("reading {}", file.display()))?;
            let snapshot = Snapshot::from_json_bytes(&bytes)
                .with_context(|| format!("verifying snapshot {}", file.display()))?;
            let url = postgres_url(&store)?;
            let inserted = block_on(async {
                let pool = crate::fleet::connect(&url, 1).await?;
                let client = pool.get().await?;
                let by = format!(
                    "evomotion snapshot push ({})",
                    crate::fleet::replica::replica_name()
                );
                crate::fleet::snapshot_rows::insert(&client, &snapshot, &bytes, &by).await
            })?
            .context("storing the snapshot")?;
            print_json(&json!({
                "ok": true,
                "id": snapshot.id(),
                "checksum": snapshot.checksum(),
                "stored": match inserted {
                    crate::snapshot::store::Inserted::Created => "created",
                    crate::snapshot::store::Inserted::Unchanged => "unchanged",
                },
                "bytes": bytes.len(),
            }))
        }
        SnapshotCommand::Pull { id, store, out } => {
            let url = postgres_url(&store)?;
            let bytes = block_on(async {
                let pool = crate::fleet::connect(&url, 1).await?;
                let client = pool.get().await?;
                crate::fleet::snapshot_rows::content(&client, &id).await
            })?
            .with_context(|| format!("reading snapshot `{id}` from the store"))?;
            let snapshot = Snapshot::from_json_bytes(&bytes)
                .with_context(|| format!("verifying stored snapshot `{id}`"))?;
            crate::snapshot::write_atomic(&out, &bytes)
                .with_context(|| format!("writing {}", out.display()))?;
            print_json(&json!({
                "ok": true,
                "id": snapshot.id(),
                "checksum": snapshot.checksum(),
                "out": out,
                "bytes": bytes.len(),
            }))
        }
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
                .database()
                .restructure(spec)
                .context("restructuring the database")?;
            let description = description.unwrap_or_else(|| {
                format!(
                    "{} restructured from {} ({}, {} primitives) to {spec}",
                    source.description(),
                    source.id(),
                    source.database().spec(),
                    source.database().len()
                )
            });
            let snapshot = source
                .derive(id, description, database, source.evolution().cloned())
                .context("building the restructured snapshot")?;
            snapshot
                .save_atomic(&out)
                .with_context(|| format!("writing {}", out.display()))?;
            print_json(&json!({
                "ok": true,
                "out": out,
                "id": snapshot.id(),
                "parent_id": snapshot.parent_id(),
                "structure": spec.to_string(),
                "primitives": snapshot.database().len(),
                "source_primitives": source.database().len(),
                "bytes": snapshot.size_bytes(),
                "checksum": snapshot.checksum(),
            }))
        }
    }
}

/// `--store` for push and pull: only a PostgreSQL URL (a directory store is a plain copy).
fn postgres_url(store: &str) -> anyhow::Result<String> {
    match crate::fleet::StoreUrl::parse(Some(store), std::path::Path::new("")) {
        crate::fleet::StoreUrl::Postgres(url) => Ok(url),
        crate::fleet::StoreUrl::Directory(_) => anyhow::bail!(
            "--store must be a postgres:// URL (a directory store needs no push or pull: copy the \
             file), got `{}`",
            crate::fleet::StoreUrl::describe(Some(store))
        ),
    }
}

/// Runs `future` on a small runtime of its own.
fn block_on<T>(future: impl std::future::Future<Output = T>) -> anyhow::Result<T> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    Ok(runtime.block_on(future))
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
