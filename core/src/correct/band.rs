//! [`correct_in_band`]: the correction's entry point, with the weight ladder
//! ([`BandSearch::Ladder`]) here and the in-step search in `band_edge.rs`.

use nalgebra::Vector3;

use super::CorrectError;
use super::band_edge;
use super::problem::{CorrectionProblem, StartPath};
use super::settings::{
    BandSearch, CORRECTION_WEIGHTS, Correction, CorrectionSettings, EDGE_TARGET,
    MAX_CORRECTION_FUNCTIONS,
};
use super::solver::{LeastSquares, OptimizerOptions, OptimizerWorkspace, minimize_bounded};
use crate::motion::{GRID_SAMPLES, Trajectory};
use crate::robot::{RobotData, RobotModel};

/// The least-torque correction of `start` whose fingertip stays within `band_mm` (chord-removed
/// RMS) of `anchor` (`GRID_SAMPLES` points, m, base frame), with `settings`: see the module docs.
/// When no weight brings the optimum inside the band, the strongest weight's optimum is returned
/// marked infeasible; the caller keeps `start` then.
///
/// # Errors
/// [`CorrectError::Dimension`] for an anchor of the wrong length or a start of the wrong joint
/// count; [`CorrectError::Robot`] from the dynamics; [`CorrectError::Motion`] if a corrected path is
/// not a valid trajectory.
pub fn correct_in_band(
    model: &RobotModel,
    data: &mut RobotData,
    start: &Trajectory,
    anchor: &[Vector3<f64>],
    band_mm: f64,
    options: &OptimizerOptions,
    settings: &CorrectionSettings,
) -> Result<Correction, CorrectError> {
    let nv = model.nv();
    for (name, expected, got) in [
        ("anchor path", GRID_SAMPLES, anchor.len()),
        ("start joints", nv, start.samples().ncols()),
    ] {
        if expected != got {
            return Err(CorrectError::Dimension {
                name,
                expected,
                got,
            });
        }
    }
    let path = StartPath::new(start, settings.smoothing);
    let duration = path.duration;
    let initial_cost = crate::database::torque_cost(model, data, start)?;
    let functions = settings.functions.clamp(1, MAX_CORRECTION_FUNCTIONS);
    let n = nv * functions;
    let mut at_start = None;
    let mut problem = CorrectionProblem::new(model, data, &path, anchor, settings, &mut at_start);
    if settings.search == BandSearch::InStep {
        let per_mm2 = hand_rows_per_mm2(duration);
        let (target, limit) = (
            per_mm2 * (EDGE_TARGET * band_mm).powi(2),
            per_mm2 * band_mm * band_mm,
        );
        let mut z = vec![0.0; n];
        let report = band_edge::solve_on_edge(&mut problem, &mut z, target, limit, options)?;
        let mut correction = problem.correction(&z, band_mm, initial_cost, report.weight)?;
        correction.iterations = report.iterations;
        return Ok(correction);
    }
    let (lower, upper) = (vec![f64::NEG_INFINITY; n], vec![f64::INFINITY; n]);
    let mut workspace = OptimizerWorkspace::new(problem.residual_count(), n);
    let mut iterations = 0;
    let mut closest = None::<Correction>;
    for weight in CORRECTION_WEIGHTS {
        let weight = weight * settings.weight_scale;
        let mut z = vec![0.0; n];
        problem.weight = weight;
        iterations += minimize_bounded(
            &mut problem,
            &mut z,
            &lower,
            &upper,
            options,
            &mut workspace,
        )?
        .iterations;
        let mut correction = problem.correction(&z, band_mm, initial_cost, weight)?;
        if correction.path_deviation_mm <= band_mm {
            correction.iterations = iterations;
            return Ok(correction);
        }
        closest = Some(correction);
    }
    let mut closest = closest.expect("CORRECTION_WEIGHTS is not empty");
    closest.iterations = iterations;
    Ok(closest)
}

/// `‖r_H‖²` of the hand rows at weight 1 per mm² of chord-removed RMS hand distance, for a motion
/// of `duration` seconds whose ends are the anchor's: `Σ_k w_k‖d_k‖² = h·Σ_k‖d_k‖²` (the ends' `d`
/// is 0) `= h·K·RMS²`.
pub(super) fn hand_rows_per_mm2(duration: f64) -> f64 {
    1e-6 * duration / (GRID_SAMPLES - 1) as f64 * GRID_SAMPLES as f64
}
