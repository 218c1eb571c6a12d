//! `evomotion quality loso | holdout`: quality of online generation against real human reaches —
//! leave one subject out of the shipped data, or people the snapshot has never seen.

use std::path::PathBuf;

use anyhow::Context;

use crate::database::{Database, StructureSpec};
use crate::quality::peers::PeerFile;
use crate::quality::{
    LosoOptions, LosoReport, held_out_people_with, leave_one_subject_out_with, with_structure,
};
use crate::robot::RobotModel;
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
    /// Held-out people: generate from a snapshot for the real reaches of people it has not seen
    /// (a snapshot of their reaches, e.g. from `evomotion demos import --data THEIR_FOLDER --out
    /// FILE`), and compare the same way as `loso`.
    Holdout(HoldoutArgs),
}

/// Arguments of `evomotion quality holdout`.
#[derive(Debug, clap::Args)]
pub struct HoldoutArgs {
    /// Snapshot to generate from.
    #[arg(long, default_value = "db_snapshots/default.json")]
    pub snapshot: PathBuf,
    /// Snapshot of the held-out people's reaches, retargeted to the same robot (every primitive is
    /// one real reach; its subject is the text before the first `_` of its trial or id).
    #[arg(long)]
    pub reaches: PathBuf,
    /// Structure to generate with (default: the snapshot's), e.g. `general:6`, `type1`.
    #[arg(long)]
    pub structure: Option<String>,
    /// Evaluate even when some of the reaches' people are also in the snapshot.
    #[arg(long)]
    pub allow_seen: bool,
    /// The output, the robot check, peers and how motions are asked for.
    #[command(flatten)]
    pub evaluation: EvaluationArgs,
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
    /// The output, the robot check, peers and how motions are asked for.
    #[command(flatten)]
    pub evaluation: EvaluationArgs,
}

/// What both evaluations take besides their inputs.
#[derive(Debug, clap::Args)]
pub struct EvaluationArgs {
    /// Print the summary as a Markdown table instead of the full JSON report.
    #[arg(long)]
    pub markdown: bool,
    /// The robot profile the snapshot must be for (refused when its robot is another).
    #[arg(long, value_name = "PROFILE")]
    pub robot: Option<PathBuf>,
    /// Case export and peers.
    #[command(flatten)]
    pub peers: PeerArgs,
    /// How the generated motions are asked for.
    #[command(flatten)]
    pub generation: GenerationArgs,
}

/// How the evaluated motions are asked for.
#[derive(Debug, clap::Args)]
pub struct GenerationArgs {
    /// Ask every reach with `optimize: true` (the torque-aware correction of the synthesis).
    #[arg(long)]
    pub optimize: bool,
    /// With `--optimize`: the hand band, mm (chord-removed RMS to the synthesised motion). Default:
    /// `POST /generate`'s on the whole database evaluated, 3.4 mm times its length scale (3.4 on
    /// the default robot, 6.8 on the Panda, UR5 and iiwa, 1.7 on iCub), also for the folds.
    #[arg(long)]
    pub max_path_deviation_mm: Option<f64>,
}

impl GenerationArgs {
    fn evaluation(&self) -> LosoOptions {
        LosoOptions {
            optimize: self.optimize,
            max_path_deviation_mm: self.max_path_deviation_mm,
        }
    }
}

/// What the evaluations give to outside methods and take back from them (`scripts/promp_peer.sh`).
#[derive(Debug, clap::Args)]
pub struct PeerArgs {
    /// Write every answered reach (fold, training primitive ids and samples, start posture, chosen
    /// final posture, duration) to this JSON file, for an outside method to answer the same reaches.
    #[arg(long, value_name = "FILE")]
    pub cases_out: Option<PathBuf>,
    /// An outside method's answers to the reaches of a `--cases-out` file of the same evaluation
    /// (101-knot joint paths, one per reach), measured as the generated motions are and added as a
    /// column named NAME. Repeat for several.
    #[arg(long, value_name = "NAME=FILE", value_parser = parse_peer)]
    pub peer: Vec<(String, PathBuf)>,
}

pub(crate) fn parse_peer(text: &str) -> Result<(String, PathBuf), String> {
    match text.split_once('=') {
        Some((name, file)) if !name.is_empty() && !file.is_empty() => {
            Ok((name.to_owned(), PathBuf::from(file)))
        }
        _ => Err(format!("expected NAME=FILE, got {text:?}")),
    }
}

/// Adds the peers to the report and writes the case export, as asked.
fn with_peers(model: &RobotModel, report: &mut LosoReport, args: &PeerArgs) -> anyhow::Result<()> {
    for (name, path) in &args.peer {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading the peer {name} from {}", path.display()))?;
        let file: PeerFile = serde_json::from_str(&text)
            .with_context(|| format!("parsing the peer {name} from {}", path.display()))?;
        report
            .add_peer(model, name, &file)
            .with_context(|| format!("adding the peer {name} from {}", path.display()))?;
    }
    if let Some(path) = &args.cases_out {
        let json =
            serde_json::to_vec(&report.case_export(model)).context("serialising the cases")?;
        crate::snapshot::write_atomic(path, &json)
            .with_context(|| format!("writing the cases to {}", path.display()))?;
    }
    Ok(())
}

/// Runs a quality evaluation and prints its report.
///
/// # Errors
/// An unreadable snapshot, a bad structure, or an evaluation that cannot run.
pub fn run(args: QualityArgs) -> anyhow::Result<()> {
    match args.command {
        QualityCommand::Loso(args) => loso(args),
        QualityCommand::Holdout(args) => holdout(args),
    }
}

fn holdout(args: HoldoutArgs) -> anyhow::Result<()> {
    let snapshot = Snapshot::load(&args.snapshot)
        .with_context(|| format!("loading the snapshot {}", args.snapshot.display()))?;
    check_robot(args.evaluation.robot.as_deref(), &snapshot, &args.snapshot)?;
    let reaches = Snapshot::load(&args.reaches)
        .with_context(|| format!("loading the reaches {}", args.reaches.display()))?;
    if reaches.model().joint_names() != snapshot.model().joint_names() {
        anyhow::bail!(
            "the reaches in {} are for the joints {:?}, the snapshot's robot has {:?}: retarget \
             them to the snapshot's robot",
            args.reaches.display(),
            reaches.model().joint_names(),
            snapshot.model().joint_names()
        );
    }
    let database = match &args.structure {
        Some(text) => {
            let spec: StructureSpec = text
                .parse()
                .with_context(|| format!("parsing the structure {text:?}"))?;
            Database::new(snapshot.database().primitives().to_vec(), spec)
                .with_context(|| format!("restructuring the snapshot as {spec}"))?
        }
        None => snapshot.database().clone(),
    };
    let structure = database.spec().to_string();
    let mut report = held_out_people_with(
        snapshot.model(),
        &database,
        &structure,
        reaches.database().primitives(),
        args.allow_seen,
        args.evaluation.generation.evaluation(),
    )
    .context("evaluating the held-out reaches")?;
    with_peers(snapshot.model(), &mut report, &args.evaluation.peers)?;
    print_report(&report, args.evaluation.markdown)
}

/// With `--robot`, refuses a snapshot whose robot is not the profile's.
pub(crate) fn check_robot(
    profile: Option<&std::path::Path>,
    snapshot: &Snapshot,
    path: &std::path::Path,
) -> anyhow::Result<()> {
    if let Some(profile) = profile {
        let profile = crate::robot::RobotProfile::load(profile)?;
        super::check_snapshot_robot(&profile, snapshot.model(), path)?;
    }
    Ok(())
}

fn print_report(report: &LosoReport, markdown: bool) -> anyhow::Result<()> {
    if markdown {
        super::emit(&report.markdown().to_string(), false)?;
    } else {
        super::emit(
            &serde_json::to_string_pretty(report)
                .context("serialising the report")?
                .to_string(),
            true,
        )?;
    }
    Ok(())
}

fn loso(args: LosoArgs) -> anyhow::Result<()> {
    let snapshot = Snapshot::load(&args.snapshot)
        .with_context(|| format!("loading the snapshot {}", args.snapshot.display()))?;
    check_robot(args.evaluation.robot.as_deref(), &snapshot, &args.snapshot)?;
    let spec: StructureSpec = match &args.structure {
        Some(text) => text
            .parse()
            .with_context(|| format!("parsing the structure {text:?}"))?,
        None => *snapshot.database().spec(),
    };
    let structure = spec.to_string();
    let mut report = leave_one_subject_out_with(
        snapshot.model(),
        snapshot.database(),
        &structure,
        with_structure(spec),
        args.evaluation.generation.evaluation(),
    )
    .context("running leave-one-subject-out")?;
    with_peers(snapshot.model(), &mut report, &args.evaluation.peers)?;
    print_report(&report, args.evaluation.markdown)
}
