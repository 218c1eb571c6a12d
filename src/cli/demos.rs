//! `evomotion demos import | show | plot`: human demonstrations, retargeted to the robot.
//!
//! Run from the repository root (the defaults are relative paths there):
//! - `evomotion demos import` retargets the shipped right-arm trials, keeps one per (subject, task)
//!   (the repetition with the most typical endpoint: 36 primitives) and writes the generation-0
//!   snapshot `db_snapshots/human.json` (general structure, k = 6). With `--joints FILE.json|FILE.csv`
//!   it imports a user's own joint trajectories instead (format in `evomotion::demos::joints`).
//! - `evomotion demos show [--trial NAME]` prints the demonstrations as JSON: conditions, targets,
//!   durations, residuals (per frame too for one trial) and a summary over all trials.
//! - `evomotion demos plot --trial NAME --out FILE.svg` draws human vs robot elbow, wrist and
//!   fingertip paths (side and top views).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use serde_json::json;

use super::ChainArgs;
use crate::database::StructureSpec;
use crate::demos::filter::DEFAULT_CUTOFF_HZ;
use crate::demos::trial_ik::{DEFAULT_ACCELERATION_WEIGHT, TrialIkConfig};
use crate::demos::{
    Arm, DEFAULT_DATA_DIR, Dataset, Demonstration, ROUGHNESS_BOUND, ResidualStats, RetargetConfig,
    Retargeter, build_database, demonstrations, demonstrations_where, glitches, imported_database,
    largest_second_difference, plot_retargeted, read_joint_file, retarget_trial, select_typical,
};
use crate::robot::RobotProfile;
use crate::snapshot::Snapshot;

/// How the human reaches are smoothed during retargeting (shared by `import`, `show` and `plot`).
#[derive(Debug, Args)]
pub struct SmoothingArgs {
    /// Cutoff of the zero-phase Butterworth low-pass on the marker paths, Hz (0: no filter).
    #[arg(long, default_value_t = DEFAULT_CUTOFF_HZ)]
    pub cutoff_hz: f64,
    /// Weight α of ∫‖q̈‖²dt in the whole-trial refinement of the IK, m²s⁴/rad² (0: frame-by-frame IK
    /// only).
    #[arg(long, default_value_t = DEFAULT_ACCELERATION_WEIGHT)]
    pub acceleration_weight: f64,
    /// Let the frame-by-frame IK change a joint faster than its velocity limit between frames.
    #[arg(long)]
    pub no_velocity_limit: bool,
}

impl SmoothingArgs {
    /// The retargeting configuration these flags give for the robot's profile.
    fn config(&self, profile: &RobotProfile) -> Result<RetargetConfig> {
        for (flag, value) in [
            ("--cutoff-hz", self.cutoff_hz),
            ("--acceleration-weight", self.acceleration_weight),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                anyhow::bail!("{flag} {value} must be 0 (off) or positive");
            }
        }
        Ok(RetargetConfig {
            lowpass_hz: (self.cutoff_hz > 0.0).then_some(self.cutoff_hz),
            trial_ik: (self.acceleration_weight > 0.0).then(|| TrialIkConfig {
                acceleration_weight: self.acceleration_weight,
                ..TrialIkConfig::default()
            }),
            velocity_limited: !self.no_velocity_limit,
            ..RetargetConfig::for_profile(profile)
        })
    }
}

/// Arguments of `evomotion demos`.
#[derive(Debug, Args)]
pub struct DemosArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: DemosCommand,
}

/// The `demos` subcommands.
#[derive(Debug, Subcommand)]
pub enum DemosCommand {
    /// Retarget the human reaches (or import joint trajectories) and write a generation-0 snapshot.
    Import(ImportArgs),
    /// Print demonstrations as JSON: conditions, durations, retargeting residuals.
    Show(ShowArgs),
    /// Write an SVG of one trial's human vs retargeted fingertip, wrist and elbow paths.
    Plot(PlotArgs),
}

/// Arguments of `demos import`.
#[derive(Debug, Args)]
pub struct ImportArgs {
    /// Folder of the human data (`trials_index.csv` and `trials/`).
    #[arg(long, default_value = DEFAULT_DATA_DIR)]
    pub data: PathBuf,
    /// Import these joint trajectories (.json or .csv, see `evomotion::demos::joints`) instead of
    /// retargeting the human data.
    #[arg(long)]
    pub joints: Option<PathBuf>,
    /// Snapshot file to write (atomically).
    #[arg(long, default_value = "db_snapshots/human.json")]
    pub out: PathBuf,
    /// Database structure: general:K, clustered:NXxNYxNZ:PER_CELL, type1 or type2.
    #[arg(long, default_value = "general:6")]
    pub structure: String,
    /// Snapshot id (default: `human-gen0`, or derived from the content with --joints).
    #[arg(long)]
    pub id: Option<String>,
    /// Keep every right-arm trial instead of one per (subject, task).
    #[arg(long)]
    pub all_trials: bool,
    /// Import only these subjects' trials (comma-separated ids, e.g. `ADL011,ADL012`).
    #[arg(long, value_delimiter = ',', conflicts_with = "exclude_subjects")]
    pub subjects: Vec<String>,
    /// Import every subject's trials except these (comma-separated ids).
    #[arg(long, value_delimiter = ',')]
    pub exclude_subjects: Vec<String>,
    /// Smoothing of the reaches.
    #[command(flatten)]
    pub smoothing: SmoothingArgs,
    /// The robot.
    #[command(flatten)]
    pub robot: ChainArgs,
}

/// Arguments of `demos show`.
#[derive(Debug, Args)]
pub struct ShowArgs {
    /// Folder of the human data.
    #[arg(long, default_value = DEFAULT_DATA_DIR)]
    pub data: PathBuf,
    /// Show only this trial (e.g. `ADL001_forward_R_1`), with per-frame residuals.
    #[arg(long)]
    pub trial: Option<String>,
    /// Smoothing of the reaches.
    #[command(flatten)]
    pub smoothing: SmoothingArgs,
    /// The robot.
    #[command(flatten)]
    pub robot: ChainArgs,
}

/// Arguments of `demos plot`.
#[derive(Debug, Args)]
pub struct PlotArgs {
    /// Folder of the human data.
    #[arg(long, default_value = DEFAULT_DATA_DIR)]
    pub data: PathBuf,
    /// The trial to draw, e.g. `ADL001_forward_R_1`.
    #[arg(long)]
    pub trial: String,
    /// SVG file to write (atomically).
    #[arg(long)]
    pub out: PathBuf,
    /// Smoothing of the reaches.
    #[command(flatten)]
    pub smoothing: SmoothingArgs,
    /// The robot.
    #[command(flatten)]
    pub robot: ChainArgs,
}

/// Runs `evomotion demos ...`.
///
/// # Errors
/// Any failure to read the data, retarget, build the database or write the file, with context.
pub fn run(args: DemosArgs) -> Result<()> {
    match args.command {
        DemosCommand::Import(a) => import(&a),
        DemosCommand::Show(a) => show(&a),
        DemosCommand::Plot(a) => plot(&a),
    }
}

fn load_data(dir: &Path) -> Result<Dataset> {
    Dataset::load(dir).with_context(|| {
        format!(
            "reading the human data in {} (run from the repository root or pass --data)",
            dir.display()
        )
    })
}

fn import(a: &ImportArgs) -> Result<()> {
    let structure: StructureSpec = a
        .structure
        .parse()
        .with_context(|| format!("--structure {}", a.structure))?;
    let profile = a.robot.profile()?;
    let model = profile.model.clone();
    let (database, id, description, report) = match &a.joints {
        Some(file) => {
            let trajectories = read_joint_file(file, &model)
                .with_context(|| format!("importing joint trajectories from {}", file.display()))?;
            let label = file.file_name().map_or_else(
                || file.display().to_string(),
                |n| n.to_string_lossy().into_owned(),
            );
            let database = imported_database(&model, &label, &trajectories, structure)
                .context("building the database")?;
            let report = json!({
                "source": file.display().to_string(),
                "primitives": trajectories.iter().map(|t| json!({
                    "id": t.id, "target": t.target, "condition": t.condition, "duration": t.duration,
                    "reach_error_mm": 1e3 * (nalgebra::Vector3::from(t.target) - nalgebra::Vector3::from(t.condition)).norm(),
                })).collect::<Vec<_>>(),
            });
            (
                database,
                a.id.clone(),
                format!("generation 0: joint trajectories imported from {label}"),
                report,
            )
        }
        None => {
            let data = load_data(&a.data)?;
            let mut retargeter = Retargeter::new(&model, a.smoothing.config(&profile)?)
                .context("setting up retargeting for this robot")?;
            let known: std::collections::BTreeSet<String> = data
                .trials_of(Arm::Right)
                .map(|t| t.subject.clone())
                .collect();
            if let Some(unknown) = a
                .subjects
                .iter()
                .chain(&a.exclude_subjects)
                .find(|s| !known.contains(*s))
            {
                anyhow::bail!(
                    "subject {unknown:?} has no right-arm trials in {} (subjects there: {})",
                    a.data.display(),
                    known.iter().cloned().collect::<Vec<_>>().join(", ")
                );
            }
            let mut demos = demonstrations_where(&data, &mut retargeter, |t| {
                (a.subjects.is_empty() || a.subjects.contains(&t.subject))
                    && !a.exclude_subjects.contains(&t.subject)
            })
            .context("retargeting")?;
            // a reach whose target the robot cannot reach is no primitive: skipped, counted, named
            let (reached, unreachable): (Vec<Demonstration>, Vec<Demonstration>) =
                demos.into_iter().partition(|d| d.reachable);
            demos = reached;
            if demos.is_empty() {
                anyhow::bail!(
                    "no trials to import: {} of the chosen subjects' trials are beyond the \
                     robot's reach ({}) and --subjects/--exclude-subjects leave none of the rest; \
                     move or scale the people's reaches with the profile's [placement] \
                     (`evomotion robot init` proposes one)",
                    unreachable.len(),
                    unreachable
                        .iter()
                        .take(5)
                        .map(|d| d.trial.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                );
            }
            let chosen: Vec<&Demonstration> = if a.all_trials {
                demos.iter().collect()
            } else {
                select_typical(&demos)
            };
            let database =
                build_database(&model, &chosen, structure).context("building the database")?;
            let report = json!({
                "source": a.data.display().to_string(),
                "robot": profile.path.display().to_string(),
                "retargeted_trials": demos.len() + unreachable.len(),
                "skipped_unreachable": {
                    "count": unreachable.len(),
                    "trials": unreachable.iter().map(|d| json!({
                        "trial": d.trial,
                        "final_fingertip_mm": d.residuals.final_fingertip_mm,
                    })).collect::<Vec<_>>(),
                },
                "selected": chosen.iter().map(|d| d.trial.as_str()).collect::<Vec<_>>(),
                "glitches_passed_over": glitches(&demos)
                    .iter()
                    .map(|d| json!({"trial": d.trial, "roughness": largest_second_difference(&d.samples),
                        "acceleration_roughness": d.smoothness.acceleration_roughness}))
                    .collect::<Vec<_>>(),
                "summary_all_trials": summary(&demos),
                "summary_selected": summary_refs(&chosen),
            });
            (
                database,
                Some(a.id.clone().unwrap_or_else(|| "human-gen0".into())),
                format!(
                    "generation 0: {} right-arm human reaches (UE_ADLdatabase, MIT licence, see \
                     data/human-reaching/ue-adl-database/LICENSE) retargeted to the robot, one per \
                     subject and task{}",
                    chosen.len(),
                    if a.subjects.is_empty() && a.exclude_subjects.is_empty() {
                        String::new()
                    } else {
                        let mut subjects: Vec<&str> =
                            chosen.iter().map(|d| d.subject.as_str()).collect();
                        subjects.dedup();
                        format!("; subjects {}", subjects.join(", "))
                    }
                ),
                report,
            )
        }
    };
    let primitives = database.len();
    let snapshot = Snapshot::build(
        id,
        None,
        description,
        model.urdf().to_string(),
        model.base_link(),
        model.tip_link(),
        database,
        None,
    )
    .context("building the snapshot")?;
    if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    snapshot
        .save_atomic(&a.out)
        .with_context(|| format!("writing {}", a.out.display()))?;
    let out = json!({
        "out": a.out.display().to_string(),
        "id": snapshot.id(),
        "structure": a.structure,
        "primitives": primitives,
        "import": report,
    });
    super::emit(&serde_json::to_string_pretty(&out)?, true)?;
    Ok(())
}

fn show(a: &ShowArgs) -> Result<()> {
    let profile = a.robot.profile()?;
    let model = profile.model.clone();
    let data = load_data(&a.data)?;
    let mut retargeter = Retargeter::new(&model, a.smoothing.config(&profile)?)
        .context("setting up retargeting for this robot")?;
    let out = match &a.trial {
        Some(name) => {
            let trial = data.trial(name)?.clone();
            let (r, d) = retarget_trial(&data, &trial, &mut retargeter)
                .with_context(|| format!("retargeting {}", trial.name))?;
            let per_frame: Vec<_> = r
                .residuals()
                .iter()
                .zip(&r.times)
                .map(|(d, t)| {
                    json!({"time": t, "elbow_mm": 1e3 * d[0], "wrist_mm": 1e3 * d[1], "fingertip_mm": 1e3 * d[2]})
                })
                .collect();
            json!({
                "joint_names": model.joint_names(),
                "trial": d,
                "scale": r.mapping.scale,
                "per_frame": per_frame,
                "grid_samples": (0..d.samples.nrows()).map(|k| d.samples.row(k).iter().copied().collect::<Vec<f64>>()).collect::<Vec<_>>(),
            })
        }
        None => {
            let demos = demonstrations(&data, &mut retargeter).context("retargeting")?;
            let selected: Vec<&str> = select_typical(&demos)
                .iter()
                .map(|d| d.trial.as_str())
                .collect();
            json!({
                "joint_names": model.joint_names(),
                "trials": demos,
                "selected": selected,
                "summary": summary(&demos),
            })
        }
    };
    super::emit(&serde_json::to_string_pretty(&out)?, true)?;
    Ok(())
}

fn plot(a: &PlotArgs) -> Result<()> {
    let profile = a.robot.profile()?;
    let model = profile.model.clone();
    let data = load_data(&a.data)?;
    let trial = data.trial(&a.trial)?.clone();
    if trial.arm != Arm::Right {
        anyhow::bail!(
            "trial {} is a left-arm reach; only right-arm trials are retargeted",
            trial.name
        );
    }
    let mut retargeter = Retargeter::new(&model, a.smoothing.config(&profile)?)
        .context("setting up retargeting for this robot")?;
    let (r, d) = retarget_trial(&data, &trial, &mut retargeter)
        .with_context(|| format!("retargeting {}", trial.name))?;
    plot_retargeted(&r, &a.out).with_context(|| format!("writing {}", a.out.display()))?;
    super::emit(
        &serde_json::to_string_pretty(&json!({"out": a.out.display().to_string(), "trial": d}))?
            .to_string(),
        true,
    )?;
    Ok(())
}

fn summary(demos: &[Demonstration]) -> serde_json::Value {
    summary_refs(&demos.iter().collect::<Vec<_>>())
}

/// Residual statistics over trials: per point, the mean over trials of the per-trial mean and the
/// largest per-trial maximum; the final fingertip error; unreachable targets; largest joint step.
fn summary_refs(demos: &[&Demonstration]) -> serde_json::Value {
    let n = demos.len().max(1) as f64;
    let pool = |f: fn(&Demonstration) -> ResidualStats| {
        let mean = demos.iter().map(|d| f(d).mean_mm).sum::<f64>() / n;
        let rms = (demos.iter().map(|d| f(d).rms_mm.powi(2)).sum::<f64>() / n).sqrt();
        let max = demos.iter().map(|d| f(d).max_mm).fold(0.0, f64::max);
        json!({"mean_mm": mean, "rms_mm": rms, "max_mm": max})
    };
    let finals: Vec<f64> = demos
        .iter()
        .map(|d| d.residuals.final_fingertip_mm)
        .collect();
    json!({
        "trials": demos.len(),
        "unreachable": demos.iter().filter(|d| !d.reachable).count(),
        "elbow": pool(|d| d.residuals.elbow),
        "wrist": pool(|d| d.residuals.wrist),
        "fingertip": pool(|d| d.residuals.fingertip),
        "final_fingertip_mm": {
            "mean": finals.iter().sum::<f64>() / n,
            "max": finals.iter().copied().fold(0.0, f64::max),
        },
        "max_joint_step_rad": demos.iter().map(|d| d.max_joint_step).fold(0.0, f64::max),
        "acceleration_roughness": {
            "mean": demos.iter().map(|d| d.smoothness.acceleration_roughness).sum::<f64>() / n,
            "max": demos.iter().map(|d| d.smoothness.acceleration_roughness).fold(0.0, f64::max),
            "above_bound": demos.iter().filter(|d| crate::demos::too_rough(d)).count(),
            "bound": ROUGHNESS_BOUND,
        },
        "peak_velocity_rad_s": demos.iter().map(|d| d.smoothness.peak_velocity).fold(0.0, f64::max),
        "peak_acceleration_rad_s2": demos.iter().map(|d| d.smoothness.peak_acceleration).fold(0.0, f64::max),
    })
}
