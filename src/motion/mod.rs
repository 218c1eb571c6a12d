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
//! - `measures`: torque cost, peak torque, squared jerk, RMS joint distance.

mod basis;
mod boundary;
mod error;
mod measures;
mod trajectory;

/// Intervals `N` of the normalised time grid.
pub const GRID_INTERVALS: usize = 100;
/// Samples `N + 1` of the normalised time grid, `s_k = k / N`.
pub const GRID_SAMPLES: usize = GRID_INTERVALS + 1;

pub use basis::{
    DEFAULT_PCA_ROUTE, JointBasis, MotionBasis, PcaRoute, RANK_ABSOLUTE_TOLERANCE,
    RANK_RELATIVE_TOLERANCE, fit_joint_basis, fit_joint_basis_with, fit_motion_basis,
};
pub use boundary::{
    INDEPENDENCE_TOLERANCE, JointBoundary, LineSolution, solve_boundary, solve_boundary_line,
};
pub use error::MotionError;
pub use measures::{
    grid_trapezoid_weights, peak_abs_torque, rms_joint_distance, squared_jerk_cost,
    trapezoid_torque_cost, trapezoid_weights,
};
pub use trajectory::{Boundary, Interpolant, MAX_RESAMPLED_SAMPLES, Resampled, Trajectory};

#[cfg(test)]
pub(crate) mod test_paths {
    //! Seeded random smooth joint paths shared by the motion tests.

    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    use super::{GRID_INTERVALS, GRID_SAMPLES};

    /// A seeded generator.
    pub fn rng(seed: u64) -> StdRng {
        StdRng::seed_from_u64(seed)
    }

    /// `c0 + c1 s + Σ_{f=1..4} a_f sin(f π s + φ_f)` with random coefficients, on the grid.
    pub fn smooth_path(rng: &mut StdRng) -> Vec<f64> {
        let c0: f64 = rng.random_range(-1.0..1.0);
        let c1: f64 = rng.random_range(-1.0..1.0);
        let terms: Vec<(f64, f64)> = (0..4)
            .map(|_| {
                (
                    rng.random_range(-0.5..0.5),
                    rng.random_range(0.0..std::f64::consts::TAU),
                )
            })
            .collect();
        (0..GRID_SAMPLES)
            .map(|k| {
                let s = k as f64 / GRID_INTERVALS as f64;
                c0 + c1 * s
                    + terms
                        .iter()
                        .enumerate()
                        .map(|(f, (a, phase))| {
                            a * ((f + 1) as f64 * std::f64::consts::PI * s + phase).sin()
                        })
                        .sum::<f64>()
            })
            .collect()
    }

    /// `n` smooth paths.
    pub fn smooth_paths(rng: &mut StdRng, n: usize) -> Vec<Vec<f64>> {
        (0..n).map(|_| smooth_path(rng)).collect()
    }

    /// Largest absolute entry-wise difference.
    pub fn max_diff(a: &[f64], b: &[f64]) -> f64 {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .fold(0.0_f64, |m, (x, y)| m.max((x - y).abs()))
    }
}
