//! `evomotion report`: plots and a structure table comparing the general and the clustered databases.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use crate::report::{ReportInputs, write_report};
use crate::snapshot::Snapshot;

/// Arguments of `evomotion report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// Folder to write the SVGs, table.md and table.json into (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// The evolved general structure.
    #[arg(long, default_value = "db_snapshots/default.json")]
    pub general: PathBuf,
    /// The evolved clustered type 1 structure.
    #[arg(long, default_value = "db_snapshots/clustered_type1.json")]
    pub type1: PathBuf,
    /// The evolved clustered type 2 structure.
    #[arg(long, default_value = "db_snapshots/clustered_type2.json")]
    pub type2: PathBuf,
    /// The generation-0 (human) snapshot; a table row of its own when the file exists.
    #[arg(long, default_value = "db_snapshots/human.json")]
    pub human: PathBuf,
}

/// Runs `evomotion report`: writes the files and prints the Markdown table on stdout.
///
/// # Errors
/// If a snapshot cannot be loaded or the report cannot be built or written.
pub fn run(args: ReportArgs) -> anyhow::Result<()> {
    let load = |p: &PathBuf| {
        Snapshot::load(p).with_context(|| format!("loading snapshot {}", p.display()))
    };
    let general = load(&args.general)?;
    let type1 = load(&args.type1)?;
    let type2 = load(&args.type2)?;
    let human = if args.human.exists() {
        Some(load(&args.human)?)
    } else {
        None
    };
    let report = write_report(
        ReportInputs {
            general: &general,
            type1: &type1,
            type2: &type2,
            human: human.as_ref(),
        },
        &args.out,
    )
    .context("building the report")?;
    print!("{}", crate::report::table_markdown(&report));
    println!(
        "\nwrote {} into {}",
        report.files.join(", "),
        args.out.display()
    );
    Ok(())
}
