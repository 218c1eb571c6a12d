//! Joint trajectories on the normalised time grid: the interpolant, PCA bases, boundary solves, measures.
//!
//! Every primitive is `GRID_SAMPLES = GRID_INTERVALS + 1 = 101` samples per joint on `s_k = k / N`,
//! `s = t / T`. One interpolant, the not-a-knot cubic spline ([`Interpolant`]), turns samples into
//! velocities, accelerations, jerk and resampled output; because it is linear in the samples, PCA
//! ([`fit_joint_basis`]), the boundary conditions ([`solve_boundary`], [`solve_boundary_line`]) and
//! resampling all commute with it. Units: rad, s; derivatives in normalised time unless named
//! physical (`q̇ = f′/T`, `q̈ = f″/T²`). Pure math: no robot, no I/O.
//!
//! - `trajectory`: the interpolant, [`Trajectory`], [`Resampled`], [`Boundary`];
//! - `basis`: per-joint PCA ([`JointBasis`], [`MotionBasis`]);
//! - `boundary`: the paper's eq. 5 (online, 4×4) and eq. 1 (offline, a line of solutions), exact
//!   boundary conditions at any basis rank;
//! - `conditioning`: the PCA as a Gaussian prior, boundary conditions met by the coefficients of
//!   least prior-weighted norm ([`condition_joint`]);
//! - `measures`: torque cost, squared jerk, RMS joint distance, acceleration roughness.

mod basis;
mod boundary;
mod conditioning;
mod error;
mod measures;
mod trajectory;

/// Intervals `N` of the normalised time grid.
pub const GRID_INTERVALS: usize = 100;
/// Samples `N + 1` of the normalised time grid, `s_k = k / N`.
pub const GRID_SAMPLES: usize = GRID_INTERVALS + 1;

pub use basis::{
    JointBasis, MotionBasis, RANK_ABSOLUTE_TOLERANCE, RANK_RELATIVE_TOLERANCE, fit_joint_basis,
    fit_motion_basis, squared_distance,
};
pub use boundary::{
    INDEPENDENCE_TOLERANCE, JointBoundary, LineSolution, Prepared, enforce_boundary,
    quintic_hermite_grid, solve_boundary, solve_boundary_line, solve_boundary_prepared,
};
pub use conditioning::{
    DEFAULT_BREADTH, JointPrior, MotionPrior, Prior, condition_joint, fit_motion_prior,
    hermite_path,
};
pub use error::MotionError;
pub use measures::{
    DERIVATIVE_AGREEMENT, DERIVATIVE_CHECK_RATES_HZ, ROUGHNESS_BOUND, ROUGHNESS_RATE_HZ,
    acceleration_roughness, central_difference_error, derivative_disagreement, end_velocities,
    grid_times, resampled_disagreement, rms_joint_distance, roughness, sqrt_trapezoid_weights,
    three_point_difference, three_point_difference_error, torque_integral,
};
pub(crate) use measures::{larger, smaller};
pub use trajectory::{Boundary, Interpolant, MAX_RESAMPLED_SAMPLES, Resampled, Trajectory};

#[cfg(test)]
pub(crate) mod test_paths;
