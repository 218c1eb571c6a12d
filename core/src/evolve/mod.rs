//! Offline evolution of the database: PCA genetic operator, bounded Gauss–Newton, survivor selection.
//!
//! - [`operator`]: the PCA genetic operator of the paper (eq. 1–4) for one motion;
//! - the operator's second step, the torque-aware correction of one motion inside a hand band, is
//!   [`crate::correct`] (a room of its own, which `generate` uses too for `optimize: true`), and
//!   so is the bounded Gauss–Newton both steps solve with;
//! - [`answers`]: the polishing operator (the request's correction in a tight band around the
//!   human ancestor), optionally judged by the answers each offspring takes part in;
//! - [`evolution`]: generations, survivor selection, history; parallel, deterministic, cancellable;
//!   [`evolve_snapshot`] is the entry point of the CLI and the service's job runner.

pub mod answers;
pub mod evolution;
pub mod field;
pub mod operator;

pub use answers::{
    AnswerContext, AnswerMeasure, EvolveOperator, OperatorName, POLISH_BAND_MM, POLISH_FUNCTIONS,
    POLISH_JERK_PENALTY, PolishSettings, REDUNDANCY_BAND_MM, REDUNDANCY_FUNCTIONS,
    REDUNDANCY_JERK_PENALTY, blend_toward_ancestors, human_database, measure_answer,
    polished_offspring,
};
pub use evolution::{
    ANCHOR_WEIGHTS, DEFAULT_MAX_PATH_DEVIATION_MM, DEFAULT_ROBOT_REACH_COST, DatabaseEvolution,
    EDGE_SEARCH_TORQUE_SCALE, EvolveOptions, EvolveOutcome, EvolveProgress, GenerationStats,
    MAX_GENERATIONS, check_generations, correct_on_lines_in_band, evolution_correction,
    evolve_database, evolve_snapshot, evolved_bounds, human_drift, mean_path_deviation_mm,
    offspring, torque_scale,
};
pub use operator::{
    HandAnchor, LocalOptimum, OPERATOR_COMPONENTS, boundary_lines, correct_on_lines,
};

/// What can go wrong in the evolution.
#[derive(Debug, thiserror::Error)]
pub enum EvolveError {
    /// An input had the wrong length.
    #[error("{name} has length {got}, expected {expected}")]
    Dimension {
        /// Which input.
        name: &'static str,
        /// The length the problem needs.
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// A motion duration is not a positive finite number of seconds.
    #[error("duration must be a positive finite number of seconds, got {duration}")]
    Duration {
        /// The duration given (s).
        duration: f64,
    },
    /// The stopping tolerance is negative or not finite.
    #[error("tolerance must be a finite number >= 0, got {tolerance}")]
    Tolerance {
        /// The tolerance given.
        tolerance: f64,
    },
    /// A parent index is out of range.
    #[error("parent index {index} is out of range for a database of {count} primitives")]
    ParentIndex {
        /// The index given.
        index: usize,
        /// Number of primitives.
        count: usize,
    },
    /// A run asks for no generations or for more than it may ([`check_generations`]).
    #[error(
        "generations must be 1 to {max}{}, got {got}",
        limit.map_or_else(String::new, |l| format!(" ({l})"))
    )]
    Generations {
        /// The number asked for.
        got: i64,
        /// The most allowed.
        max: u32,
        /// What sets a `max` below [`MAX_GENERATIONS`], e.g. a service's flag.
        limit: Option<&'static str>,
    },
    /// A hand blend that cannot be used ([`EvolveOperator::with_hand_blend`]).
    #[error("hand blend {problem}")]
    HandBlend {
        /// Why.
        problem: String,
    },
    /// The worker pool could not be started.
    #[error("could not start the evolution worker pool: {problem}")]
    ThreadPool {
        /// The pool builder's message.
        problem: String,
    },
    /// The genetic operator failed for one parent.
    #[error("generation {generation}, offspring of primitive {parent:?}")]
    Offspring {
        /// Generation being computed.
        generation: u32,
        /// Id of the parent primitive.
        parent: String,
        /// What went wrong.
        #[source]
        source: Box<EvolveError>,
    },
    /// A motion computation (basis, boundary solve, trajectory) refused its input.
    #[error(transparent)]
    Motion(#[from] crate::motion::MotionError),
    /// The dynamics refused its input.
    #[error(transparent)]
    Robot(#[from] crate::robot::RobotError),
    /// The database refused a generation or a structure.
    #[error(transparent)]
    Database(#[from] crate::database::DatabaseError),
    /// A correction or a solve refused its input ([`crate::correct`]).
    #[error(transparent)]
    Correct(#[from] crate::correct::CorrectError),
    /// The evolved snapshot could not be built.
    #[error(transparent)]
    Snapshot(#[from] crate::snapshot::SnapshotError),
}
