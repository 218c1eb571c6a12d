//! The baseline every method is compared with: the quintic (minimum-jerk) joint motion between two
//! postures.

use nalgebra::DMatrix;

use crate::motion::{
    GRID_SAMPLES, JointBoundary, MotionError, Trajectory, end_velocities, fit_joint_basis,
    quintic_hermite_grid, solve_boundary,
};

/// The evaluations' quintic for a real reach answered with final posture `qf`: from the reach's
/// start posture, with its start and end velocities, to `qf` over `duration` seconds.
///
/// # Errors
/// A motion error for non-finite inputs.
pub fn quintic_for_reach(
    real: &DMatrix<f64>,
    duration: f64,
    qf: &[f64],
) -> Result<Trajectory, MotionError> {
    let (v0, vf) = end_velocities(real, duration);
    let q0: Vec<f64> = real.row(0).iter().copied().collect();
    let slope = |v: &[f64]| -> Vec<f64> { v.iter().map(|x| x * duration).collect() };
    Trajectory::new(
        duration,
        min_jerk_samples(&q0, qf, &slope(&v0), &slope(&vf))?,
    )
}

/// Quintic interpolation with the given boundary positions and normalised-time slopes, zero curvature
/// at both ends, sampled on the grid: the minimum-jerk joint motion between two postures.
///
/// The quintic's samples are passed through the boundary solve with no components (the quintic as
/// the "mean", plus the offset and Hermite correction), so the boundary conditions hold exactly for
/// the shared spline interpolant too (its not-a-knot end slopes differ from the quintic's by ~1e-5).
///
/// # Errors
/// A motion error for non-finite inputs.
pub fn min_jerk_samples(
    q0: &[f64],
    qf: &[f64],
    slope0: &[f64],
    slope1: &[f64],
) -> Result<DMatrix<f64>, MotionError> {
    let nv = q0.len();
    let mut samples = DMatrix::<f64>::zeros(GRID_SAMPLES, nv);
    let mut path = vec![0.0; GRID_SAMPLES];
    let [h00, h10, h01, h11] = quintic_hermite_grid();
    for j in 0..nv {
        for (k, value) in path.iter_mut().enumerate() {
            *value = h00[k] * q0[j] + h10[k] * slope0[j] + h01[k] * qf[j] + h11[k] * slope1[j];
        }
        let basis = fit_joint_basis(&[&path], 0)?;
        let bc = JointBoundary {
            q0: q0[j],
            qf: qf[j],
            slope0: slope0[j],
            slope1: slope1[j],
        };
        let mut column = samples.column_mut(j);
        solve_boundary(&basis, 0, &bc, column.as_mut_slice())?;
    }
    Ok(samples)
}
