//! The baseline every method is compared with, and the real reach's boundary state: the quintic
//! (minimum-jerk) joint motion between two postures, a primitive's real samples and their end
//! velocities.

use nalgebra::DMatrix;

use crate::database::Primitive;
use crate::motion::{
    GRID_SAMPLES, Interpolant, JointBoundary, MotionError, fit_joint_basis, quintic_hermite_grid,
    solve_boundary,
};

/// Samples of the real reach of a primitive: its generation-0 samples when kept, else its own.
pub(super) fn real_samples(primitive: &Primitive) -> &DMatrix<f64> {
    primitive
        .human()
        .as_ref()
        .unwrap_or(&primitive.trajectory().samples())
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

/// Boundary velocities (rad/s) at both ends of a grid path of duration T, by the shared interpolant.
pub(super) fn end_velocities(samples: &DMatrix<f64>, duration: f64) -> (Vec<f64>, Vec<f64>) {
    let d1 = Interpolant::grid().d1();
    let last = GRID_SAMPLES - 1;
    let nv = samples.ncols();
    let mut v0 = vec![0.0; nv];
    let mut vf = vec![0.0; nv];
    for j in 0..nv {
        for k in 0..GRID_SAMPLES {
            v0[j] += d1[(0, k)] * samples[(k, j)];
            vf[j] += d1[(last, k)] * samples[(k, j)];
        }
        v0[j] /= duration;
        vf[j] /= duration;
    }
    (v0, vf)
}
