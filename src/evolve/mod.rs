//! Offline evolution of the database: PCA genetic operator, bounded Gauss–Newton, survivor selection.
//!
//! - [`optimizer`]: a bound-constrained Gauss–Newton / Levenberg–Marquardt for small least-squares
//!   problems (the local minimum-torque problem has one variable per joint);
//! - `operator`: the PCA genetic operator of the paper (eq. 1–4) for one parent;
//! - `evolution`: generations, survivor selection, history; parallel, deterministic, cancellable.

pub mod optimizer;

pub use optimizer::{
    LeastSquares, OptimizerOptions, OptimizerReport, OptimizerWorkspace, StopReason,
    minimize_bounded,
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
    /// A lower bound exceeds its upper bound (or one of them is NaN).
    #[error(
        "bounds of variable {index} are inverted or not numbers: lower {lower} > upper {upper}"
    )]
    InvertedBounds {
        /// Variable index.
        index: usize,
        /// Its lower bound.
        lower: f64,
        /// Its upper bound.
        upper: f64,
    },
    /// The cost at the start point is not finite.
    #[error("the cost at the start point is not finite ({cost})")]
    NonFiniteCost {
        /// The cost found.
        cost: f64,
    },
}
