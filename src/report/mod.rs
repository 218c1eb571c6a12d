//! Results and reports (`evomotion report`): the paper's comparison of the general and the clustered
//! database structures, as SVG plots (cost per generation, joint trajectories and fingertip paths for
//! two targets, a top view of the workspace) and a table (Markdown and JSON) of size and quality.
//!
//! Every number in the table is recomputed from the snapshots: each structure answers the same
//! validation grid of targets through [`crate::generate::generate`] with one fixed duration and rate,
//! so the motions of two structures are sampled at the same times and can be compared joint by joint.
//!
//! The same pieces make the report of one snapshot ([`single`], served as
//! `GET /snapshots/{id}/report`): [`structure_row`] for its row against [`reference_motions`] of a
//! general structure, and [`draw_plots`] for its plots.
//!
//! Both also draw the trade-off ([`pareto`]: torque cost against the hand's distance to people, a
//! point per method, and in the CLI report the sweep of the hand band) and a representative answer
//! ([`answer`]: q, q̇, q̈ and τ of one `/generate` answer).

pub mod answer;
pub mod pareto;
mod plots;
pub mod search;
pub mod single;

pub use answer::{AnswerSummary, representative_answer};
pub use pareto::{ParetoKind, ParetoPoint, SweepOptions};
pub use single::{SnapshotReport, snapshot_report};

use std::path::{Path, PathBuf};

use nalgebra::DMatrix;
use serde::Serialize;

use crate::generate::{GenerateError, GenerateRequest, GenerateResponse, StartState, generate};
use crate::motion::rms_joint_distance;
use crate::quality::peers::PeerFile;
use crate::quality::{LosoOptions, LosoReport, leave_one_subject_out, with_structure};
use crate::robot::tip_position;
use crate::snapshot::Snapshot;

/// Output sampling rate of every motion the report generates, Hz.
pub const REPORT_RATE_HZ: f64 = 50.0;
/// Validation grid: targets at the cell centres of this many cells over the conditions' box.
pub const VALIDATION_GRID: [usize; 3] = [3, 3, 2];

/// What can go wrong while building a report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The general structure could not answer a target the report needs.
    #[error("structure {structure} could not generate a motion to target {target:?}: {source}")]
    Generate {
        /// Label of the structure.
        structure: String,
        /// The target, m.
        target: [f64; 3],
        /// Why.
        #[source]
        source: GenerateError,
    },
    /// A snapshot holds no primitives.
    #[error("snapshot {structure} holds no primitives")]
    Empty {
        /// Label of the structure.
        structure: String,
    },
    /// Two snapshots are for different robots.
    #[error("snapshot {structure} has {got} joints, the general snapshot {expected}")]
    Robot {
        /// Label of the structure.
        structure: String,
        /// Joints of the general snapshot.
        expected: usize,
        /// Joints of this one.
        got: usize,
    },
    /// A validation grid dimension is out of range.
    #[error("validation grid {parameter} must be 1 to {max}, got {got}")]
    Grid {
        /// The dimension (`nx`, `ny`, `nz`).
        parameter: &'static str,
        /// The value asked for.
        got: usize,
        /// The largest allowed.
        max: usize,
    },
    /// The general structure to compare a clustered snapshot with could not be built.
    #[error("cannot build the general reference structure: {message}")]
    Reference {
        /// Why.
        message: String,
    },
    /// Drawing a plot failed.
    #[error("drawing {file} failed: {message}")]
    Plot {
        /// The file being drawn.
        file: String,
        /// The plotting library's message.
        message: String,
    },
    /// An evaluation of the trade-off (an evolution of the sweep, the human ancestors, a peer)
    /// failed.
    #[error("cannot evaluate {what}: {message}")]
    Evaluate {
        /// What was being evaluated.
        what: String,
        /// Why.
        message: String,
    },
    /// A file could not be written.
    #[error("cannot write {path}: {message}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The cause.
        message: String,
    },
}

/// One structure compared in the report.
#[derive(Debug, Clone)]
pub struct Labelled<'a> {
    /// Short label (`general`, `type 1`, `type 2`, `human (gen 0)`).
    pub label: String,
    /// The snapshot.
    pub snapshot: &'a Snapshot,
}

/// One row of the structure table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StructureRow {
    /// Label of the structure.
    pub label: String,
    /// The structure spec (e.g. `clustered:3x2x1:3`).
    pub structure: String,
    /// Snapshot id.
    pub snapshot_id: String,
    /// Primitives held.
    pub primitives: usize,
    /// Size of the snapshot file, bytes.
    pub bytes: usize,
    /// Generations evolved (last row of the history; 0 without history).
    pub generations: u32,
    /// Total torque cost of the database's primitives (the evolution's objective), N²·m²·s.
    pub database_cost: f64,
    /// Validation targets answered.
    pub answered: usize,
    /// Validation targets that failed.
    pub failed: usize,
    /// Mean torque cost of the generated motions, N²·m²·s.
    pub torque_cost: f64,
    /// Mean RMS joint distance to the general structure's motion to the same target, rad.
    pub similarity_rms: f64,
    /// Mean squared-jerk cost of the generated motions, rad²/s⁵.
    pub squared_jerk_cost: f64,
    /// Mean reach error, m.
    pub reach_error: f64,
    /// Largest reach error, m.
    pub max_reach_error: f64,
    /// Human-likeness: leave-one-subject-out mean RMS joint distance (rad) between the motion generated
    /// for each held-out reach (from the other subjects' primitives, same structure) and the real reach;
    /// `None` when the database's primitives have fewer than two known subjects.
    pub loso_rms: Option<f64>,
    /// The same for a minimum-jerk motion between the real reach's end postures, rad (the baseline).
    pub loso_rms_min_jerk: Option<f64>,
}

/// Everything the report computed (written as `table.json`).
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Duration of every generated motion, s (mean duration of the general structure's primitives).
    pub duration: f64,
    /// Output rate, Hz.
    pub rate_hz: f64,
    /// Validation targets, m.
    pub targets: Vec<[f64; 3]>,
    /// Target A of the trajectory plots, m.
    pub target_a: [f64; 3],
    /// Target B of the trajectory plots, m.
    pub target_b: [f64; 3],
    /// One row per structure, the general first.
    pub rows: Vec<StructureRow>,
    /// Files written (relative to the output folder).
    pub files: Vec<String>,
    /// The trade-off's points (plot `pareto`, `pareto.md`).
    pub pareto: Vec<ParetoPoint>,
    /// What the trade-off plot says about how its points were made.
    pub pareto_notes: Vec<String>,
    /// The representative answer of the general structure (plot `answer`).
    pub answer: AnswerSummary,
}

/// Axis-aligned box `(min, max)` of a snapshot's conditions, m.
pub fn condition_box(snapshot: &Snapshot) -> ([f64; 3], [f64; 3]) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in snapshot.database().primitives() {
        for a in 0..3 {
            lo[a] = lo[a].min(p.condition()[a]);
            hi[a] = hi[a].max(p.condition()[a]);
        }
    }
    (lo, hi)
}

/// Validation targets: the centres of the `n[0]×n[1]×n[2]` equal cells of the box `(lo, hi)`, x
/// fastest.
pub fn validation_targets(lo: [f64; 3], hi: [f64; 3], n: [usize; 3]) -> Vec<[f64; 3]> {
    let mut out = Vec::with_capacity(n[0] * n[1] * n[2]);
    let at = |a: usize, i: usize| lo[a] + (hi[a] - lo[a]) * (i as f64 + 0.5) / n[a] as f64;
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                out.push([at(0, i), at(1, j), at(2, k)]);
            }
        }
    }
    out
}

/// Targets A and B of the trajectory plots: the middle of the box in x and z, at a quarter and at three
/// quarters of its y extent (a reach to the right and one to the left).
pub fn targets_a_b(lo: [f64; 3], hi: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    let mid = |a: usize| 0.5 * (lo[a] + hi[a]);
    let y = |f: f64| lo[1] + f * (hi[1] - lo[1]);
    ([mid(0), y(0.25), mid(2)], [mid(0), y(0.75), mid(2)])
}

/// The request every structure answers for `target`: one duration, the report's rate, and one common
/// start posture (at rest), so two structures' motions differ only in their shape.
pub fn report_request(target: [f64; 3], duration: f64, start: &[f64]) -> GenerateRequest {
    GenerateRequest {
        target,
        duration: Some(duration),
        rate_hz: Some(REPORT_RATE_HZ),
        start: Some(StartState {
            positions: start.to_vec(),
            velocities: None,
        }),
        end_velocities: None,
        optimize: false,
        max_path_deviation_mm: None,
        synthesis: Default::default(),
    }
}

/// Mean duration of a snapshot's primitives, s.
pub fn mean_duration(snapshot: &Snapshot) -> f64 {
    let p = snapshot.database().primitives();
    p.iter().map(|p| p.trajectory().duration()).sum::<f64>() / p.len().max(1) as f64
}

/// Output positions of a response as a matrix (one row per output sample, one column per joint).
pub fn positions_matrix(response: &GenerateResponse) -> DMatrix<f64> {
    let samples = response.points.samples();
    DMatrix::from_fn(samples.len(), samples.nv, |r, c| samples.position(r)[c])
}

/// Fingertip positions (m) along a response's output samples.
///
/// # Errors
/// [`ReportError::Generate`] never; a forward-kinematics failure on a generated posture is reported as
/// [`ReportError::Plot`] naming `fingertip`.
pub fn fingertip_path(
    snapshot: &Snapshot,
    response: &GenerateResponse,
) -> Result<Vec<[f64; 3]>, ReportError> {
    let mut data = snapshot.model().make_data();
    response
        .points
        .iter()
        .map(|p| {
            tip_position(snapshot.model(), &mut data, p.positions)
                .map(|v| [v.x, v.y, v.z])
                .map_err(|e| ReportError::Plot {
                    file: "fingertip".into(),
                    message: e.to_string(),
                })
        })
        .collect()
}

/// The general structure's motions to `targets` (output positions, one matrix per target), from
/// `start` with `duration`: what every structure's similarity is measured against. `None` where the
/// general structure cannot answer (that target is then left out of every comparison).
pub fn reference_motions(
    general: &Snapshot,
    targets: &[[f64; 3]],
    duration: f64,
    start: &[f64],
) -> Vec<Option<DMatrix<f64>>> {
    targets
        .iter()
        .map(|t| {
            generate(general, &report_request(*t, duration, start))
                .ok()
                .map(|r| positions_matrix(&r))
        })
        .collect()
}

/// Checks that a structure can be compared with a general structure of `nv` joints.
fn check_comparable(s: &Labelled<'_>, nv: usize) -> Result<(), ReportError> {
    if s.snapshot.database().is_empty() {
        return Err(ReportError::Empty {
            structure: s.label.clone(),
        });
    }
    if s.snapshot.model().nv() != nv {
        return Err(ReportError::Robot {
            structure: s.label.clone(),
            expected: nv,
            got: s.snapshot.model().nv(),
        });
    }
    Ok(())
}

/// One row of the structure table: `s` answers every target whose `reference` motion exists (from
/// `start`, with `duration`), and its means are taken over the targets it answered; one it cannot
/// answer counts as `failed`. Human-likeness is the leave-one-subject-out evaluation of its own
/// primitives under its own structure.
pub fn structure_row(
    s: &Labelled<'_>,
    targets: &[[f64; 3]],
    reference: &[Option<DMatrix<f64>>],
    duration: f64,
    start: &[f64],
) -> StructureRow {
    structure_row_with_loso(s, targets, reference, duration, start).0
}

/// [`structure_row`] with the leave-one-subject-out evaluation its human-likeness comes from (`None`
/// when it cannot run: fewer than two subjects, or primitives without one).
pub fn structure_row_with_loso(
    s: &Labelled<'_>,
    targets: &[[f64; 3]],
    reference: &[Option<DMatrix<f64>>],
    duration: f64,
    start: &[f64],
) -> (StructureRow, Option<LosoReport>) {
    let (mut answered, mut failed) = (0usize, 0usize);
    let (mut torque, mut jerk, mut reach, mut max_reach, mut sim) = (0.0, 0.0, 0.0, 0.0f64, 0.0);
    for (t, reference) in targets.iter().zip(reference) {
        let Some(reference) = reference else { continue };
        match generate(s.snapshot, &report_request(*t, duration, start)) {
            Ok(r) => {
                answered += 1;
                torque += r.measures.torque_cost;
                jerk += r.measures.squared_jerk_cost;
                reach += r.measures.reach_error;
                max_reach = max_reach.max(r.measures.reach_error);
                sim += rms_joint_distance(&positions_matrix(&r), reference);
            }
            Err(_) => failed += 1,
        }
    }
    let n = answered.max(1) as f64;
    let snap = s.snapshot;
    let spec = *snap.database().spec();
    let report = leave_one_subject_out(
        snap.model(),
        snap.database(),
        &spec.to_string(),
        with_structure(spec),
    )
    .ok();
    let loso = report.as_ref().and_then(pareto::overall);
    let row = StructureRow {
        label: s.label.clone(),
        structure: spec.to_string(),
        snapshot_id: snap.id().to_string(),
        primitives: snap.database().len(),
        bytes: snap.size_bytes(),
        generations: snap
            .evolution()
            .as_ref()
            .and_then(|e| e.history.last())
            .map_or(0, |r| r.generation),
        database_cost: snap.database().total_cost(),
        answered,
        failed,
        torque_cost: torque / n,
        similarity_rms: sim / n,
        squared_jerk_cost: jerk / n,
        reach_error: reach / n,
        max_reach_error: max_reach,
        loso_rms: loso.map(|l| l.rms_generated),
        loso_rms_min_jerk: loso.map(|l| l.rms_min_jerk),
    };
    (row, report)
}

/// Computes the structure table: every structure answers every validation target from the general
/// structure's rest posture; `structures[0]` is the general structure the similarity is measured
/// against. A target the general structure cannot answer is dropped from the comparison; one another
/// structure cannot answer counts as `failed` (see [`structure_row`]).
///
/// # Errors
/// [`ReportError::Empty`] for an empty snapshot, [`ReportError::Robot`] for a different robot.
pub fn structure_table(
    structures: &[Labelled<'_>],
    targets: &[[f64; 3]],
    duration: f64,
) -> Result<Vec<StructureRow>, ReportError> {
    Ok(structure_table_with_loso(structures, targets, duration)?
        .into_iter()
        .map(|(row, _)| row)
        .collect())
}

/// [`structure_table`] with each row's leave-one-subject-out evaluation
/// ([`structure_row_with_loso`]).
///
/// # Errors
/// As [`structure_table`].
pub fn structure_table_with_loso(
    structures: &[Labelled<'_>],
    targets: &[[f64; 3]],
    duration: f64,
) -> Result<Vec<(StructureRow, Option<LosoReport>)>, ReportError> {
    let Some(general) = structures.first() else {
        return Ok(Vec::new());
    };
    let nv = general.snapshot.model().nv();
    for s in structures {
        check_comparable(s, nv)?;
    }
    let start = general.snapshot.database().rest_posture();
    let reference = reference_motions(general.snapshot, targets, duration, &start);
    Ok(structures
        .iter()
        .map(|s| structure_row_with_loso(s, targets, &reference, duration, &start))
        .collect())
}

/// Names of the plots of a report, in order (the CLI writes each as `<name>.svg`): the first five
/// by [`draw_plots`], then `pareto` ([`draw_pareto`]) and `answer` ([`draw_answer`]).
pub const PLOT_NAMES: [&str; 7] = [
    "costs",
    "trajectories_A",
    "trajectories_B",
    "fingertip_paths",
    "workspace",
    "pareto",
    "answer",
];

/// One rendered plot.
#[derive(Debug, Clone, PartialEq)]
pub struct Plot {
    /// One of [`PLOT_NAMES`].
    pub name: &'static str,
    /// The title drawn at its top.
    pub title: String,
    /// The SVG document.
    pub svg: String,
}

/// Each structure's motions to `target` (from `start`, with `duration`) with their fingertip paths.
///
/// # Errors
/// [`ReportError::Generate`] naming the structure that cannot answer.
fn motions_to(
    structures: &[Labelled<'_>],
    target: [f64; 3],
    duration: f64,
    start: &[f64],
) -> Result<plots::Motions, ReportError> {
    let mut per = Vec::with_capacity(structures.len());
    for s in structures {
        let r =
            generate(s.snapshot, &report_request(target, duration, start)).map_err(|source| {
                ReportError::Generate {
                    structure: s.label.clone(),
                    target,
                    source,
                }
            })?;
        let tip = fingertip_path(s.snapshot, &r)?;
        per.push((s.label.clone(), r, tip));
    }
    Ok(per)
}

/// Draws the trade-off plot (`pareto`) of `points`, its title naming the databases `what`, with
/// another person's distance (mm) as a vertical line and `notes` under the panels.
///
/// # Errors
/// [`ReportError::Plot`] if drawing fails.
pub fn draw_pareto(
    what: &str,
    points: &[ParetoPoint],
    other_person_mm: Option<f64>,
    notes: &[String],
) -> Result<Plot, ReportError> {
    let title = plots::pareto_title(what);
    let svg = plots::pareto_svg(&title, points, other_person_mm, notes)?;
    Ok(Plot {
        name: PLOT_NAMES[5],
        title,
        svg,
    })
}

/// Draws the answer plot (`answer`): q, q̇, q̈ and τ of `response` (the representative answer of
/// `label`, summarised by `summary`) against time, every joint.
///
/// # Errors
/// [`ReportError::Plot`] if drawing fails.
pub fn draw_answer(
    label: &str,
    snapshot: &Snapshot,
    summary: &AnswerSummary,
    response: &GenerateResponse,
) -> Result<Plot, ReportError> {
    let title = answer::answer_title(label, summary, crate::generate::LIMITS.default_rate_hz);
    let svg = plots::answer_svg(&title, response, &snapshot.robot().joint_names)?;
    Ok(Plot {
        name: PLOT_NAMES[6],
        title,
        svg,
    })
}

/// Draws the report's first five plots ([`PLOT_NAMES`]): joint trajectories to targets A and B
/// (`ab`) and fingertip paths to both under each of `structures` (up to three, drawn in that
/// order), and, for each of `overview` (up to three), the cost per generation with the human drift
/// and a workspace panel with its conditions, its cells and the validation `targets`. Every motion
/// starts at `start` and lasts `duration`.
///
/// # Errors
/// [`ReportError::Generate`] if a structure cannot reach A or B; [`ReportError::Plot`] if drawing
/// fails.
pub fn draw_plots(
    structures: &[Labelled<'_>],
    overview: &[Labelled<'_>],
    targets: &[[f64; 3]],
    ab: [[f64; 3]; 2],
    duration: f64,
    start: &[f64],
) -> Result<Vec<Plot>, ReportError> {
    let Some(first) = structures.first() else {
        return Ok(Vec::new());
    };
    let labels: Vec<&str> = structures.iter().map(|s| s.label.as_str()).collect();
    let joints = &first.snapshot.robot().joint_names;
    let mut out = Vec::with_capacity(PLOT_NAMES.len());
    out.push(Plot {
        name: PLOT_NAMES[0],
        title: plots::COSTS_TITLE.to_string(),
        svg: plots::costs_svg(plots::COSTS_TITLE, overview)?,
    });
    let mut motions = Vec::with_capacity(2);
    for target in ab {
        motions.push((target, motions_to(structures, target, duration, start)?));
    }
    for ((name, letter), (target, per)) in PLOT_NAMES[1..3].iter().zip(["A", "B"]).zip(&motions) {
        let title = plots::trajectories_title(letter, *target, &labels);
        let svg = plots::joints_svg(&title, name, per, joints)?;
        out.push(Plot { name, title, svg });
    }
    let title = plots::fingertip_title(&labels);
    let svg = plots::fingertip_svg(&title, &motions)?;
    out.push(Plot {
        name: PLOT_NAMES[3],
        title,
        svg,
    });
    out.push(Plot {
        name: PLOT_NAMES[4],
        title: plots::WORKSPACE_TITLE.to_string(),
        svg: plots::workspace_svg(plots::WORKSPACE_TITLE, overview, targets, ab[0], ab[1])?,
    });
    Ok(out)
}

/// The table as Markdown.
pub fn table_markdown(report: &Report) -> String {
    let mut out = String::new();
    out.push_str(&format!(
        "Validation: {} targets (cell centres of a {}×{}×{} grid over the general structure's \
         conditions), duration {:.3} s, {} Hz, all from the general structure's rest posture; means over \
         the targets answered.\n\n",
        report.targets.len(),
        VALIDATION_GRID[0],
        VALIDATION_GRID[1],
        VALIDATION_GRID[2],
        report.duration,
        report.rate_hz
    ));
    out.push_str(
        "| structure | spec | primitives | bytes | generations | database cost | answered / failed | \
         torque cost (N²m²s) | RMS to general (rad) | squared jerk (rad²/s⁵) | reach error mean / max (mm) | LOSO RMS to real, generated / min-jerk (rad) |\n",
    );
    out.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in &report.rows {
        out.push_str(&format!(
            "| {} | `{}` | {} | {} | {} | {:.2} | {} / {} | {:.3} | {:.4} | {:.1} | {:.3} / {:.3} | {} |\n",
            r.label,
            r.structure,
            r.primitives,
            r.bytes,
            r.generations,
            r.database_cost,
            r.answered,
            r.failed,
            r.torque_cost,
            r.similarity_rms,
            r.squared_jerk_cost,
            1e3 * r.reach_error,
            1e3 * r.max_reach_error,
            match (r.loso_rms, r.loso_rms_min_jerk) {
                (Some(g), Some(m)) => format!("{g:.4} / {m:.4}"),
                _ => "n/a".to_string(),
            }
        ));
    }
    out
}

/// The snapshots a report compares.
#[derive(Debug, Clone, Copy)]
pub struct ReportInputs<'a> {
    /// The evolved general structure.
    pub general: &'a Snapshot,
    /// The evolved clustered type 1 structure.
    pub type1: &'a Snapshot,
    /// The evolved clustered type 2 structure.
    pub type2: &'a Snapshot,
    /// The generation-0 (human) snapshot, if any.
    pub human: Option<&'a Snapshot>,
}

/// What a report computes beyond its inputs' table and plots.
#[derive(Debug, Clone)]
pub struct ReportOptions {
    /// Outside methods' answers to the general structure's leave-one-subject-out reaches (the
    /// `--cases-out` file of `evomotion quality loso --snapshot <general>`, answered by e.g.
    /// `scripts/promp_peer.sh`), by name: one trade-off point each.
    pub peers: Vec<(String, PeerFile)>,
    /// The sweep of the hand band on the human database ([`pareto::sweep_points`]); `None` leaves
    /// it out.
    pub sweep: Option<SweepOptions>,
    /// Whether the trade-off has the `optimize: true` point of the general structure (one
    /// Gauss–Newton solve per held-out reach).
    pub optimize: bool,
}

impl Default for ReportOptions {
    /// No peers, no sweep, the `optimize` point.
    fn default() -> Self {
        Self {
            peers: Vec::new(),
            sweep: None,
            optimize: true,
        }
    }
}

/// `label (spec)` of a structure, as the trade-off names its databases.
fn database_label(s: &Labelled<'_>) -> String {
    format!("{} ({})", s.label, s.snapshot.database().spec())
}

/// A trade-off: its points, the notes its plot prints, and another person's distance (mm) drawn as
/// a vertical line.
struct TradeOff {
    points: Vec<ParetoPoint>,
    notes: Vec<String>,
    other_person_mm: Option<f64>,
}

/// The comparison's trade-off: the general structure's generated, quintic, real and peers' points
/// (from its LOSO evaluation `loso[0]`), each other structure's generated point (the `human`
/// structure's named [`pareto::HUMAN_DATABASE`]; without one, the general structure's human
/// ancestors'), `optimize`, the sweep of `options`, and every structure's history.
fn comparison_pareto(
    structures: &[Labelled<'_>],
    loso: &[Option<LosoReport>],
    human: Option<&Snapshot>,
    options: &ReportOptions,
) -> Result<TradeOff, ReportError> {
    let Some(general) = structures.first() else {
        return Ok(TradeOff {
            points: Vec::new(),
            notes: Vec::new(),
            other_person_mm: None,
        });
    };
    let model = general.snapshot.model();
    let database = general.snapshot.database();
    let mut points = Vec::new();
    let mut notes = vec![
        "Top: means over the held-out reaches (leave one subject out on the shipped people) of the \
         chord-removed RMS fingertip distance to the held-out person's real reach and of the \
         torque cost."
            .to_owned(),
        "Lower left: the evolution's own record per generation, each primitive against its own \
         human ancestor."
            .to_owned(),
    ];
    let mut other_person_mm = None;
    if let Some(Some(report)) = loso.first() {
        let mut report = report.clone();
        for (name, file) in &options.peers {
            report
                .add_peer(model, name, file)
                .map_err(|e| ReportError::Evaluate {
                    what: format!("the peer {name} on the LOSO reaches of {}", general.label),
                    message: e.to_string(),
                })?;
        }
        points.extend(pareto::loso_points(&database_label(general), &report, true));
        other_person_mm = pareto::overall(&report)
            .and_then(|s| s.chord_other_person)
            .map(|m| 1e3 * m);
    }
    if options.peers.is_empty() {
        notes.push(
            "No outside peer: ProMP appears with `evomotion report --peer promp=FILE`, FILE the \
             scripts/promp_peer.sh answers to `quality loso --snapshot <general> --cases-out`."
                .to_owned(),
        );
    } else {
        let names: Vec<&str> = options.peers.iter().map(|(n, _)| n.as_str()).collect();
        notes.push(format!(
            "{} answer the general structure's LOSO reaches (scripts/promp_peer.sh: DFKI \
             movement_primitives, one ProMP per fold, conditioned on the same two postures).",
            names.join(", ")
        ));
    }
    for (s, report) in structures.iter().zip(loso).skip(1) {
        let Some(report) = report else { continue };
        let mut own = pareto::loso_points(&database_label(s), report, false);
        if human.is_some_and(|h| std::ptr::eq(h, s.snapshot)) {
            for p in own.iter_mut().filter(|p| p.method == pareto::GENERATED) {
                p.method = pareto::HUMAN_DATABASE.to_owned();
            }
        }
        points.extend(own);
    }
    let ancestors = if human.is_none() && pareto::is_evolved(database) {
        Some(pareto::human_ancestors(model, database)?)
    } else {
        None
    };
    if let Some(ancestors) = &ancestors
        && let Some(report) = pareto::loso(model, ancestors, LosoOptions::default())
    {
        let label = format!("generation-0 ancestors of {}", database_label(general));
        for mut p in pareto::loso_points(&label, &report, false) {
            p.method = pareto::HUMAN_DATABASE.to_owned();
            points.push(p);
        }
    }
    if options.optimize
        && let Some(report) = pareto::loso(
            model,
            database,
            LosoOptions {
                optimize: true,
                ..LosoOptions::default()
            },
        )
    {
        points.extend(pareto::optimize_point(&database_label(general), &report));
    }
    match &options.sweep {
        Some(sweep) => {
            let (from, label) = match (human, &ancestors) {
                (Some(h), _) => (
                    h.database(),
                    format!("{} ({})", h.id(), h.database().spec()),
                ),
                (None, Some(a)) => (a, format!("generation-0 ancestors of {}", general.label)),
                (None, None) => (database, database_label(general)),
            };
            let structure = format!(
                "{label} evolved {} generations per band",
                sweep.evolve.generations
            );
            points.extend(pareto::sweep_points(model, from, &structure, sweep)?);
            notes.push(format!(
                "Sweep: {label} evolved at each band ({}; generation limit {}, tolerance {}), then left \
                 one subject out.",
                sweep
                    .bands_mm
                    .iter()
                    .map(|b| pareto::band_label(*b))
                    .collect::<Vec<_>>()
                    .join(", "),
                sweep.evolve.generations,
                sweep.evolve.tolerance
            ));
        }
        None => notes.push("No sweep of max_path_deviation_mm in this report.".to_owned()),
    }
    for s in structures {
        if let Some(e) = s.snapshot.evolution() {
            points.extend(pareto::history_points(
                &database_label(s),
                &e.history,
                s.snapshot.database().len(),
            ));
        }
    }
    Ok(TradeOff {
        points,
        notes,
        other_person_mm,
    })
}

/// Builds the report and writes it into `out`: `costs.svg`, `trajectories_A.svg`,
/// `trajectories_B.svg`, `fingertip_paths.svg`, `workspace.svg`, `pareto.svg`, `answer.svg`,
/// `table.md`, `pareto.md`, `table.json`; [`ReportOptions::default`] (no peers, no sweep).
///
/// # Errors
/// A [`ReportError`] naming the structure, target or file that failed.
pub fn write_report(inputs: ReportInputs<'_>, out: &Path) -> Result<Report, ReportError> {
    write_report_with(inputs, &ReportOptions::default(), out)
}

/// [`write_report`] with the trade-off's peers, sweep and `optimize` point as `options` says.
///
/// # Errors
/// A [`ReportError`] naming the structure, target, evaluation or file that failed.
pub fn write_report_with(
    inputs: ReportInputs<'_>,
    options: &ReportOptions,
    out: &Path,
) -> Result<Report, ReportError> {
    std::fs::create_dir_all(out).map_err(|e| ReportError::Io {
        path: out.to_path_buf(),
        message: e.to_string(),
    })?;
    let mut structures = vec![
        Labelled {
            label: "general".into(),
            snapshot: inputs.general,
        },
        Labelled {
            label: "type 1".into(),
            snapshot: inputs.type1,
        },
        Labelled {
            label: "type 2".into(),
            snapshot: inputs.type2,
        },
    ];
    if let Some(h) = inputs.human {
        structures.push(Labelled {
            label: "human (gen 0)".into(),
            snapshot: h,
        });
    }
    if inputs.general.database().is_empty() {
        return Err(ReportError::Empty {
            structure: "general".into(),
        });
    }
    let (lo, hi) = condition_box(inputs.general);
    let targets = validation_targets(lo, hi, VALIDATION_GRID);
    let duration = mean_duration(inputs.general);
    let (target_a, target_b) = targets_a_b(lo, hi);
    let start = inputs.general.database().rest_posture();
    let with_loso = structure_table_with_loso(&structures, &targets, duration)?;
    let (rows, loso): (Vec<StructureRow>, Vec<Option<LosoReport>>) = with_loso.into_iter().unzip();
    let TradeOff {
        points: pareto,
        notes: pareto_notes,
        other_person_mm,
    } = comparison_pareto(&structures, &loso, inputs.human, options)?;
    let mut files = Vec::new();
    let mut write = |name: &str, text: String| -> Result<(), ReportError> {
        let path = out.join(name);
        crate::snapshot::write_atomic(&path, text.as_bytes()).map_err(|e| ReportError::Io {
            path: path.clone(),
            message: e.to_string(),
        })?;
        files.push(name.to_string());
        Ok(())
    };
    let evolved = &structures[..3];
    for plot in draw_plots(
        evolved,
        evolved,
        &targets,
        [target_a, target_b],
        duration,
        &start,
    )? {
        write(&format!("{}.svg", plot.name), plot.svg)?;
    }
    let plot = draw_pareto(
        "the structures of docs/RESULTS.md on the shipped reaches of people",
        &pareto,
        other_person_mm,
        &pareto_notes,
    )?;
    write(&format!("{}.svg", plot.name), plot.svg)?;
    let (answer, response) = representative_answer(inputs.general, "general")?;
    let plot = draw_answer("general", inputs.general, &answer, &response)?;
    write(&format!("{}.svg", plot.name), plot.svg)?;
    let mut report = Report {
        duration,
        rate_hz: REPORT_RATE_HZ,
        targets,
        target_a,
        target_b,
        rows,
        files: Vec::new(),
        pareto,
        pareto_notes,
        answer,
    };
    write("table.md", table_markdown(&report))?;
    write("pareto.md", pareto::pareto_markdown(&report.pareto))?;
    files.push("table.json".into());
    report.files = files;
    let json = serde_json::to_string_pretty(&report).map_err(|e| ReportError::Io {
        path: out.join("table.json"),
        message: e.to_string(),
    })?;
    let path = out.join("table.json");
    crate::snapshot::write_atomic(&path, json.as_bytes()).map_err(|e| ReportError::Io {
        path: path.clone(),
        message: e.to_string(),
    })?;
    Ok(report)
}
