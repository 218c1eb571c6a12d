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
mod draw;
pub mod pareto;
mod plots;
mod requests;
pub mod search;
pub mod single;
mod structure;
mod write;

pub use answer::{AnswerSummary, representative_answer};
pub use draw::{PLOT_NAMES, Plot, draw_answer, draw_pareto, draw_plots};
pub use pareto::{ParetoKind, ParetoPoint, SweepOptions};
pub use requests::{
    fingertip_path, mean_duration, positions_matrix, reference_motions, report_request,
    targets_a_b, validation_targets,
};
pub use single::{SnapshotReport, snapshot_report};
pub use structure::{
    structure_row, structure_row_with_loso, structure_table, structure_table_with_loso,
};
pub use write::{ReportInputs, ReportOptions, table_markdown, write_report, write_report_with};

use std::path::PathBuf;

use serde::Serialize;

use crate::generate::GenerateError;
use crate::snapshot::Snapshot;

/// Output sampling rate of every motion the report generates, Hz.
pub const REPORT_RATE_HZ: f64 = 50.0;
/// Validation grid: targets at the cell centres of this many cells over the conditions' box.
pub const VALIDATION_GRID: [usize; 3] = [3, 3, 2];

/// What can go wrong while building a report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The general structure could not answer a target the report needs.
    #[error("structure {structure} could not generate a motion to target {target:?}")]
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
    /// Validation targets the reference structure did not answer: neither answered nor failed
    /// here, and in none of the means (a general snapshot is its own reference, so these are the
    /// targets it cannot answer).
    pub reference_unanswered: usize,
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
