//! Quality measures of motions: torque cost, squared jerk, RMS joint distance.
//!
//! Quadrature is the trapezoid rule over whatever samples the torques were evaluated on (the 101
//! grid samples inside the evolution, the output samples of a generated answer), as
//! `docs/ARCHITECTURE.md` fixes it.

use nalgebra::DMatrix;

use super::trajectory::Trajectory;
use super::{GRID_INTERVALS, GRID_SAMPLES};

/// Torque cost `J = ½∫‖τ‖² dt` (N²·m²·s) by the trapezoid rule over samples: `efforts` holds `nv`
/// joint torques (N·m) per sample, sample-major (sample `k`, joint `j` at `k · nv + j`), at `times`
/// (s, nondecreasing). The one quadrature of the torque cost: primitives (at their 101 knots),
/// the evolution's objective and generated answers (at their output samples) all use it.
///
/// # Panics
/// If `efforts` does not hold `nv` values per time (an internal invariant: both come from one
/// resampling or one grid).
pub fn torque_cost(times: &[f64], efforts: &[f64], nv: usize) -> f64 {
    assert_eq!(efforts.len(), times.len() * nv, "nv efforts per time");
    if nv == 0 {
        return 0.0;
    }
    let mut integral = 0.0;
    let mut previous: Option<(f64, f64)> = None;
    for (&time, tau) in times.iter().zip(efforts.chunks_exact(nv)) {
        let squared: f64 = tau.iter().map(|t| t * t).sum();
        if let Some((t_prev, s_prev)) = previous {
            integral += (time - t_prev) * (s_prev + squared);
        }
        previous = Some((time, squared));
    }
    0.25 * integral
}

/// The 101 knot times (s) of a motion of `duration` seconds, `t_k = k · T / N`.
pub fn grid_times(duration: f64) -> [f64; GRID_SAMPLES] {
    std::array::from_fn(|k| duration * k as f64 / GRID_INTERVALS as f64)
}

/// Squared-jerk cost `∫₀ᵀ ‖q⃛‖² dt` (rad²/s⁵) of a trajectory's spline (see
/// [`Trajectory::squared_jerk_cost`]).
pub fn squared_jerk_cost(trajectory: &Trajectory) -> f64 {
    trajectory.squared_jerk_cost()
}

/// RMS joint distance (rad) between two sample matrices of the same shape:
/// `√(mean over all entries of (a − b)²)`; 0 for empty matrices.
///
/// # Panics
/// If the shapes differ (an internal invariant: compare motions of one robot on one grid).
pub fn rms_joint_distance(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    assert_eq!(
        a.shape(),
        b.shape(),
        "rms_joint_distance needs equal shapes"
    );
    if a.is_empty() {
        return 0.0;
    }
    let sum: f64 = a.iter().zip(b.iter()).map(|(x, y)| (x - y).powi(2)).sum();
    (sum / a.len() as f64).sqrt()
}
