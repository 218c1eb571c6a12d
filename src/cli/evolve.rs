//! `evomotion evolve`: evolve a snapshot's database offline and write the evolved snapshot.
//!
//! Prints the history table (generation, total and mean torque cost, survivors, human drift) on
//! stdout, or the same rows as JSON with `--json`; shows a progress bar on stderr when stderr is a
//! terminal.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use anyhow::Context;
use clap::Args;

use crate::correct::OptimizerOptions;
use crate::database::StructureSpec;
use crate::evolve::{
    EvolveOperator, EvolveOptions, EvolveProgress, MAX_GENERATIONS, OperatorName, PolishSettings,
    check_generations, evolve_snapshot,
};
use crate::snapshot::{GenerationRow, Snapshot};

/// Arguments of `evomotion evolve`.
#[derive(Debug, Args)]
pub struct EvolveArgs {
    /// Snapshot to evolve (e.g. db_snapshots/human.json).
    #[arg(long)]
    pub from: PathBuf,
    /// Where to write the evolved snapshot (written atomically).
    #[arg(long)]
    pub out: PathBuf,
    /// Generation limit, 1 to 1000.
    #[arg(long, default_value_t = EvolveOptions::default().generations, value_parser = parse_generations)]
    pub generations: u32,
    /// Restructure first: "general:K", "clustered:NXxNYxNZ:PER_CELL", "type1" or "type2"
    /// (default: keep the input's structure).
    #[arg(long)]
    pub structure: Option<StructureSpec>,
    /// Worker threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Seed recorded in the snapshot (the operator is deterministic and draws no random numbers).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Stop when the relative improvement of the total cost falls below this.
    #[arg(long, default_value_t = EvolveOptions::default().tolerance)]
    pub tolerance: f64,
    /// Gauss–Newton iteration limit per offspring.
    #[arg(long, default_value_t = OptimizerOptions::default().max_iterations)]
    pub max_iterations: usize,
    /// Id of the new snapshot (default: derived from the input's id, structure and generations).
    #[arg(long)]
    pub id: Option<String>,
    /// Creation time to stamp (RFC 3339 UTC, e.g. 2026-12-13T00:00:00Z) instead of now, for
    /// reproducible shipped files.
    #[arg(long)]
    pub created_at: Option<String>,
    /// The human anchor, mm: an offspring survives only if its fingertip path stays within this
    /// chord-removed RMS distance of its human ancestor's (`inf`: no band, the paper's operator).
    /// Default 20 (`--operator line`), 3 (`--operator polish`) or 1 (`--operator redundancy`) times
    /// the database's length scale
    /// (its people's reaching space over the default robot's, to a power of two: 1 on the default
    /// robot, 2 on the Panda, UR5 and iiwa, 0.5 on iCub); a value given is taken in mm as it is.
    #[arg(long)]
    pub max_path_deviation_mm: Option<f64>,
    /// The genetic operator: `line` (the selection's PCA line, then the evolution's correction),
    /// `polish` (the request's correction, anchored to the human ancestor's fingertip path
    /// within `--max-path-deviation-mm`) or `redundancy` (the request's correction of the arm's
    /// redundancy alone, within 1 mm of the ancestor's hand; its answers follow the ancestors'
    /// hand path). The `--polish-*` and `--answers-band-mm` flags are the polish operator's, and
    /// are refused with another.
    #[arg(long, default_value = "line", value_parser = ["line", "polish", "redundancy"])]
    pub operator: String,
    /// With `--operator redundancy`: before the first generation, move every primitive that
    /// evolved its hand by another operator to `(1 − S)·its human ancestor + S·itself` (joint
    /// samples, 0 ≤ S ≤ 1), so that the hand the offspring keep and their answers follow lies
    /// between the people's (0) and that evolution's (1, as without the flag).
    #[arg(long, value_name = "S")]
    pub hand_blend: Option<f64>,
    /// With `--operator polish`: smooth corrections per joint (default 3).
    #[arg(long)]
    pub polish_functions: Option<usize>,
    /// With `--operator polish`: the first jerk weight γ (3× and 10× are tried when too rough;
    /// default 1e-3).
    #[arg(long)]
    pub polish_jerk: Option<f64>,
    /// With `--operator polish`: start at the line operator's offspring instead of the parent.
    #[arg(long)]
    pub polish_after_line: bool,
    /// With `--operator polish`: how much rougher than its human ancestor an offspring may be
    /// (default 1.7).
    #[arg(long)]
    pub polish_roughness_growth: Option<f64>,
    /// With `--operator polish`: judge each offspring by the answers it takes part in; their mean
    /// fingertip distance to the human database's answers may be at most this, mm.
    #[arg(long)]
    pub answers_band_mm: Option<f64>,
    /// With `--operator polish`: polish every parent first at this jerk weight and start each
    /// offspring at its parent plus its selection's weighted mean of those polishes.
    #[arg(long)]
    pub polish_coherent_jerk: Option<f64>,
    /// With `--operator polish`: correct every primitive's leave-one-subject-out answer at this
    /// jerk weight within the band of the human database's answer, and start each offspring at
    /// its parent plus the synthesis-weighted mean of the corrections of the answers that select
    /// it (instead of `--polish-coherent-jerk`).
    #[arg(long)]
    pub polish_selection_jerk: Option<f64>,
    /// With `--polish-selection-jerk`: keep that start as the offspring (when inside its own band,
    /// cheaper and smooth enough) instead of polishing it further.
    #[arg(long)]
    pub polish_selection_only: bool,
    /// With `--polish-selection-jerk`: the band of the answers' correction around the human
    /// database's answers, mm (default: `--max-path-deviation-mm`).
    #[arg(long)]
    pub polish_selection_band_mm: Option<f64>,
    /// Print the history as JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// `--generations`: a whole number in the range `POST /evolve` allows ([`check_generations`],
/// without a service's lower `--max-generations`).
fn parse_generations(text: &str) -> Result<u32, String> {
    let n: i64 = text
        .parse()
        .map_err(|e| format!("{text:?} is not a whole number: {e}"))?;
    check_generations(n, MAX_GENERATIONS, None).map_err(|e| e.to_string())
}

/// The polish operator's flags given on the command line, by name.
fn polish_flags_given(args: &EvolveArgs) -> Vec<&'static str> {
    [
        ("--polish-functions", args.polish_functions.is_some()),
        ("--polish-jerk", args.polish_jerk.is_some()),
        ("--polish-after-line", args.polish_after_line),
        (
            "--polish-roughness-growth",
            args.polish_roughness_growth.is_some(),
        ),
        ("--answers-band-mm", args.answers_band_mm.is_some()),
        (
            "--polish-coherent-jerk",
            args.polish_coherent_jerk.is_some(),
        ),
        (
            "--polish-selection-jerk",
            args.polish_selection_jerk.is_some(),
        ),
        ("--polish-selection-only", args.polish_selection_only),
        (
            "--polish-selection-band-mm",
            args.polish_selection_band_mm.is_some(),
        ),
    ]
    .into_iter()
    .filter_map(|(flag, given)| given.then_some(flag))
    .collect()
}

/// Runs `evomotion evolve`.
///
/// # Errors
/// If the input cannot be loaded, the evolution fails, or the output cannot be written.
pub fn run(args: EvolveArgs) -> anyhow::Result<()> {
    let snapshot = Snapshot::load(&args.from)
        .with_context(|| format!("loading snapshot {}", args.from.display()))?;
    let name: OperatorName = args.operator.parse().map_err(anyhow::Error::msg)?;
    let polish_flags = polish_flags_given(&args);
    if name != OperatorName::Polish
        && let Some(flag) = polish_flags.first()
    {
        anyhow::bail!(
            "{flag} is a flag of --operator polish; --operator {name} does not use it (its \
             settings are its own)"
        );
    }
    name.check_hand_blend(args.hand_blend)
        .context("--hand-blend")?;
    let polish = PolishSettings::default();
    // an explicit band is in mm; the default follows the robot (`EvolveOptions::band_follows_robot`)
    let band_follows_robot = args.max_path_deviation_mm.is_none();
    let band = args.max_path_deviation_mm.unwrap_or(name.default_band_mm());
    if band.is_nan() || band <= 0.0 {
        anyhow::bail!("--max-path-deviation-mm {band} must be above 0 (mm), or inf for no band");
    }
    let band = band.is_finite().then_some(band);
    let options = EvolveOptions {
        generations: args.generations,
        tolerance: args.tolerance,
        threads: args.threads,
        seed: args.seed,
        structure: args.structure,
        optimizer: OptimizerOptions {
            max_iterations: args.max_iterations,
            ..OptimizerOptions::default()
        },
        low_priority: false,
        id: args.id.clone(),
        max_path_deviation_mm: band,
        band_follows_robot,
        // the polish operator takes the `--polish-*` flags; the others are their names' own
        operator: if name == OperatorName::Polish {
            EvolveOperator::Polish(PolishSettings {
                functions: args.polish_functions.unwrap_or(polish.functions),
                jerk_penalty: args.polish_jerk.unwrap_or(polish.jerk_penalty),
                after_line: args.polish_after_line,
                roughness_growth: args
                    .polish_roughness_growth
                    .unwrap_or(polish.roughness_growth),
                answers_band_mm: args.answers_band_mm,
                coherent_jerk: args.polish_coherent_jerk,
                selection_jerk: args.polish_selection_jerk,
                selection_only: args.polish_selection_only,
                selection_band_mm: args.polish_selection_band_mm,
                hand_from_ancestor: false,
                hand_blend: None,
            })
        } else {
            name.operator(snapshot.model(), snapshot.database())?
        }
        .with_hand_blend(args.hand_blend)
        .context("--hand-blend")?,
    };
    let per_generation = snapshot.database().len() as u64;
    let bar = if std::io::stderr().is_terminal() {
        let bar = indicatif::ProgressBar::new(per_generation * u64::from(args.generations));
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} offspring, {elapsed} elapsed, {msg}",
            )
            .context("progress bar template")?,
        );
        Some(bar)
    } else {
        None
    };
    let progress = |p: &EvolveProgress| {
        if let Some(bar) = &bar {
            match &p.row {
                None => bar.inc(1),
                Some(row) => bar.set_message(format!(
                    "generation {} total cost {:.4}",
                    row.generation, row.total_cost
                )),
            }
        }
    };
    let cancel = AtomicBool::new(false);
    let outcome = evolve_snapshot(&snapshot, &options, &progress, &cancel)
        .with_context(|| format!("evolving {}", args.from.display()))?;
    if let Some(bar) = &bar {
        bar.finish_and_clear();
    }
    let mut evolved = outcome.snapshot;
    if let Some(created_at) = &args.created_at {
        evolved = evolved
            .with_created_at(created_at)
            .context("stamping the creation time")?;
    }
    evolved
        .save_atomic(&args.out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    if args.json {
        let rows: Vec<_> = outcome.history.iter().map(row_json).collect();
        let doc = serde_json::json!({
            "id": evolved.id(),
            "out": args.out.display().to_string(),
            "history": rows,
        });
        super::emit(&serde_json::to_string_pretty(&doc)?, true)?;
    } else {
        super::emit(&history_table(&outcome.history).to_string(), true)?;
        let band = match options
            .for_database(snapshot.database())
            .max_path_deviation_mm
        {
            Some(band) => format!("hand band {band} mm"),
            None => "no hand band".to_owned(),
        };
        super::emit(
            &format!("wrote {} ({}; {band})", args.out.display(), evolved.id()),
            true,
        )?;
    }
    Ok(())
}

fn row_json(r: &GenerationRow) -> serde_json::Value {
    serde_json::json!({
        "generation": r.generation,
        "total_cost": r.total_cost,
        "mean_cost": r.mean_cost,
        "survivors": r.survivors,
        "human_drift": r.human_drift,
    })
}

/// The history as a fixed-width text table (also used for the README).
#[must_use]
pub fn history_table(history: &[GenerationRow]) -> String {
    let mut out = String::from(
        "generation  total_cost  mean_cost  drop_vs_gen0  survivors  human_drift_rad\n",
    );
    let first = history.first().map_or(0.0, |r| r.total_cost);
    for r in history {
        let drop = if first > 0.0 {
            100.0 * (first - r.total_cost) / first
        } else {
            0.0
        };
        out.push_str(&format!(
            "{:>10}  {:>10.4}  {:>9.4}  {:>11.2}%  {:>9}  {:>15.5}\n",
            r.generation, r.total_cost, r.mean_cost, drop, r.survivors, r.human_drift
        ));
    }
    out.pop();
    out
}
