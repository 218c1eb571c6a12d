//! `evomotion quality loso`: leave-one-subject-out quality of online generation on human data.

use std::path::PathBuf;

use anyhow::Context;

use crate::database::StructureSpec;
use crate::generate::quality::{leave_one_subject_out, with_structure};
use crate::snapshot::Snapshot;

/// Arguments of `evomotion quality`.
#[derive(Debug, clap::Args)]
pub struct QualityArgs {
    /// Which evaluation.
    #[command(subcommand)]
    pub command: QualityCommand,
}

/// The quality evaluations.
#[derive(Debug, clap::Subcommand)]
pub enum QualityCommand {
    /// Leave one subject out: build the database without each subject in turn, generate for their
    /// reaches, compare with their real reaches and with minimum-jerk interpolation.
    Loso(LosoArgs),
}

/// Arguments of `evomotion quality loso`.
#[derive(Debug, clap::Args)]
pub struct LosoArgs {
    /// Snapshot of human demonstrations (primitives whose sources name their subject).
    #[arg(long, default_value = "db_snapshots/human.json")]
    pub snapshot: PathBuf,
    /// Structure of each fold's database (default: the snapshot's), e.g. `general:6`, `type1`.
    #[arg(long)]
    pub structure: Option<String>,
    /// Print the summary as a Markdown table instead of the full JSON report.
    #[arg(long)]
    pub markdown: bool,
}

/// Runs a quality evaluation and prints its report.
///
/// # Errors
/// An unreadable snapshot, a bad structure, or an evaluation that cannot run.
pub fn run(args: QualityArgs) -> anyhow::Result<()> {
    match args.command {
        QualityCommand::Loso(args) => loso(args),
    }
}

fn loso(args: LosoArgs) -> anyhow::Result<()> {
    let snapshot = Snapshot::load(&args.snapshot)
        .with_context(|| format!("loading the snapshot {}", args.snapshot.display()))?;
    let spec: StructureSpec = match &args.structure {
        Some(text) => text
            .parse()
            .with_context(|| format!("parsing the structure {text:?}"))?,
        None => *snapshot.database.spec(),
    };
    let structure = spec.to_string();
    let report = leave_one_subject_out(
        &snapshot.model,
        &snapshot.database,
        &structure,
        with_structure(spec),
    )
    .context("running leave-one-subject-out")?;
    if args.markdown {
        super::emit(&report.markdown().to_string(), false)?;
    } else {
        super::emit(
            &serde_json::to_string_pretty(&report)
                .context("serialising the report")?
                .to_string(),
            true,
        )?;
    }
    Ok(())
}
