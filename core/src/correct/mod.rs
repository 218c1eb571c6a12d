//! The torque-aware correction of one motion, and the bounded least-squares solver under it: the
//! least torque near a given motion, with its fingertip held within a band of a given hand path.
//! A room of its own below both users: `generate` with `optimize: true` (the anchor is the
//! synthesised motion's hand path) and the genetic operator's second step
//! ([`crate::evolve::offspring`]: the anchor is the human ancestor's hand path). It imports only
//! `robot`, `motion` and `database`.
//!
//! - [`solver`]: a bound-constrained Gauss–Newton / Levenberg–Marquardt for small least-squares
//!   problems (also the PCA operator's, [`crate::evolve::correct_on_lines`]);
//! - `settings.rs`: what a correction weighs and how it searches the hand weight, and its result;
//! - `functions.rs`: the smooth correction functions `φ_m` on the grid and their derivatives;
//! - `problem.rs`: the least-squares rows of one correction at one hand weight;
//! - `band.rs`: [`correct_in_band`], the weight ladder; `band_edge.rs`: the in-step search;
//! - `fused.rs`: a request's dense kernels of the in-step search in fused multiply-adds
//!   ([`Kernels::Fused`]; the evolution keeps nalgebra's operations, [`Kernels::Nalgebra`]);
//! - `shared.rs`: [`correct_shared`], one correction shared by several motions (the answer field);
//! - `limits.rs`: [`trajectory_within_limits`], the hard-limit check of a corrected motion.
//!
//! The PCA operator ([`crate::evolve::correct_on_lines`]) moves one coefficient per joint along the
//! boundary line of a four-component basis: seven numbers for a whole motion, and a start point
//! that is the basis's best reproduction of the motion, not the motion. Around a synthesised motion
//! that start is already some millimetres of hand path away, and the seven directions rarely lead
//! to less torque inside a band. Here the motion itself is the start, and each joint gets
//! [`CorrectionSettings::functions`] smooth corrections of its own ([`CORRECTION_FUNCTIONS`] in the
//! evolution, [`REQUEST_CORRECTION_FUNCTIONS`] for a request):
//!
//! `q_j(s) = a_j(s) + Σ_m z_{jm} φ_m(s)`, with `φ_m(s) = s³(1−s)³ P_m(2s − 1)` (Legendre
//! polynomials), each made exact on the spline's boundary functionals (`enforce_boundary` with
//! zero targets), so every `z` keeps the start's positions and velocities at both ends exactly;
//! the cube also leaves the accelerations at both ends nearly as they were (on the spline, after
//! the boundary solve, each `φ_m` ends with a curvature of 1–5 % of its peak; with `s²(1−s)²` a
//! corrected reach started and stopped with up to 7.6 rad/s²: a step of the effort when the arm
//! leaves or comes to rest).
//! At `z = 0` the motion is the start and the hand deviation is zero.
//!
//! The objective, as least squares over the knots with the trapezoid weights `w_k`:
//! `½∫‖τ‖²dt + ½ω²∫‖x_tip − x_anchor‖²dt + S + ½λ²Σ_k w_k (excess of q, q̇ over their
//! limits less a margin)²`, with the smoothness term `S` and the search for `ω` from
//! [`CorrectionSettings`]: the evolution's ([`CorrectionSettings::EVOLUTION`]: `S = ½β∫‖q̈‖²dt`,
//! `β` = [`ACCELERATION_PENALTY`] as in the anchored operator) or a request's
//! ([`CorrectionSettings::REQUEST`]: `S = ½γ∫‖q⃛‖²dt`, [`REQUEST_JERK_PENALTY`]). Limits are
//! penalties here (a polytope in `z`, not a box), and the result is checked against the hard
//! limits afterwards ([`trajectory_within_limits`]). The hand weight `ω` is found in one of two ways
//! ([`BandSearch`]):
//! - **the ladder** (the evolution below [`crate::evolve::EDGE_SEARCH_TORQUE_SCALE`]): `ω` runs
//!   through [`CORRECTION_WEIGHTS`], weak to strong, a solve each, until the optimum's
//!   chord-removed RMS hand distance to the anchor is inside the band: the weakest weight that
//!   keeps the hand inside leaves the torque the most freedom (from that torque scale on, the
//!   evolution searches in each step);
//! - **in each step** (a request, `band_edge.rs`): one solve whose every Gauss–Newton step takes the
//!   weight that puts its linearised hand distance on [`EDGE_TARGET`] of the band, so that the
//!   optimum lies on the band's edge. On the leave-one-subject-out reaches of `default.json` it
//!   needed 6 accepted steps where the ladder with warm starts and three bisections needed 15
//!   (over up to ten weights), at the same torque and hand distance (docs/RESULTS.md).
//!   On every second knot (a request, the answers' polish; a stride above 1 whose double divides
//!   the grid) it first solves on a grid twice as coarse to a tolerance of 1e-2 (and on half the
//!   Gauss–Legendre nodes), then on its own grid from there (`band.rs`).
//!
//! **Where the integrals are taken.** The smoothness and limit rows are on the knots with rows
//! ([`CorrectionSettings::knot_stride`]). The torque and hand rows, the ones that need the
//! dynamics, are there too, or, for a request, on [`REQUEST_DYNAMICS_NODES`] Gauss–Legendre nodes
//! of the spline between the knots ([`CorrectionSettings::dynamics_nodes`]): the start, the
//! correction functions and the anchor are evaluated there by the grid's spline, and
//! `½∫‖τ‖²dt` becomes `½Σ_g T w_g ‖τ(s_g)‖²`. The integrand is smooth (the spline of a smooth
//! motion), so 20 nodes integrate it as well as the 51 knots' trapezoid rule did (the test
//! `on_gauss_legendre_nodes_…`: within 5e-4 of the torque integral on every knot, 8e-7 of the
//! hand's), and each evaluation needs 20 dynamics passes instead of 51.
//!
//! Cost per iteration: per dynamics node, the partials ∂τ/∂q and ∂τ/∂q̇
//! ([`crate::robot::rnea_partials`]: closed form, one O(n²) pass) and one CRBA (∂τ/∂q̈ = M), from
//! which all `nv · functions` columns are combined; a 21- or 42-variable Gauss–Newton solve. A
//! trial point that the in-step search rejects costs its residuals only.

mod band;
mod band_edge;
mod functions;
mod fused;
mod limits;
mod problem;
mod settings;
mod shared;
pub mod solver;
#[cfg(test)]
pub(crate) mod tests;

pub use band::{correct_in_band, correct_in_band_at_cost};
pub(crate) use limits::has_velocity_limit;
pub use limits::trajectory_within_limits;
pub(crate) use problem::KnotState;
pub use settings::{
    ACCELERATION_PENALTY, BandSearch, CORRECTION_FUNCTIONS, CORRECTION_WEIGHTS, Correction,
    CorrectionSettings, EDGE_TARGET, EVOLUTION_EDGE_TARGET, Kernels, MAX_CORRECTION_FUNCTIONS,
    REQUEST_CORRECTION_FUNCTIONS, REQUEST_DYNAMICS_NODES, REQUEST_FINE_DAMPING_FLOOR,
    REQUEST_JERK_PENALTIES, REQUEST_JERK_PENALTY, Smoothing,
};
pub use shared::{SharedCorrection, SharedMember, correct_shared};
pub use solver::{
    LeastSquares, OptimizerOptions, OptimizerReport, OptimizerWorkspace, StopReason,
    minimize_bounded,
};

/// What can go wrong in a correction or a solve.
#[derive(Debug, thiserror::Error)]
pub enum CorrectError {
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
    /// A motion computation (boundary solve, trajectory) refused its input.
    #[error(transparent)]
    Motion(#[from] crate::motion::MotionError),
    /// The dynamics refused its input.
    #[error(transparent)]
    Robot(#[from] crate::robot::RobotError),
}
