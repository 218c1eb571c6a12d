//! [`correct_in_band`]: the correction's entry point, with the weight ladder
//! ([`BandSearch::Ladder`]) here and the in-step search in `band_edge.rs`.

use nalgebra::Vector3;

use super::CorrectError;
use super::band_edge;
use super::problem::{CorrectionProblem, StartPath};
use super::settings::{
    BandSearch, CORRECTION_WEIGHTS, Correction, CorrectionSettings, MAX_CORRECTION_FUNCTIONS,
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
    check_dimensions(model, start, anchor)?;
    let start_cost = crate::database::torque_cost(model, data, start)?;
    correct_checked(
        model, data, start, start_cost, anchor, band_mm, options, settings,
    )
}

/// The anchor's length and the start's joint count.
fn check_dimensions(
    model: &RobotModel,
    start: &Trajectory,
    anchor: &[Vector3<f64>],
) -> Result<(), CorrectError> {
    for (name, expected, got) in [
        ("anchor path", GRID_SAMPLES, anchor.len()),
        ("start joints", model.nv(), start.samples().ncols()),
    ] {
        if expected != got {
            return Err(CorrectError::Dimension {
                name,
                expected,
                got,
            });
        }
    }
    Ok(())
}

/// [`correct_in_band`] of a start whose torque cost the caller has: `start_cost`, the
/// [`crate::database::torque_cost`] of `start` (a request's jerk weights share one).
///
/// # Errors
/// As [`correct_in_band`].
#[allow(clippy::too_many_arguments)]
pub fn correct_in_band_at_cost(
    model: &RobotModel,
    data: &mut RobotData,
    start: &Trajectory,
    start_cost: f64,
    anchor: &[Vector3<f64>],
    band_mm: f64,
    options: &OptimizerOptions,
    settings: &CorrectionSettings,
) -> Result<Correction, CorrectError> {
    check_dimensions(model, start, anchor)?;
    correct_checked(
        model, data, start, start_cost, anchor, band_mm, options, settings,
    )
}

/// [`correct_in_band_at_cost`] of a start and an anchor whose dimensions are checked.
#[allow(clippy::too_many_arguments)]
fn correct_checked(
    model: &RobotModel,
    data: &mut RobotData,
    start: &Trajectory,
    start_cost: f64,
    anchor: &[Vector3<f64>],
    band_mm: f64,
    options: &OptimizerOptions,
    settings: &CorrectionSettings,
) -> Result<Correction, CorrectError> {
    let nv = model.nv();
    let path = StartPath::new(start, settings.smoothing);
    let duration = path.duration;
    let initial_cost = start_cost;
    let functions = settings.functions.clamp(1, MAX_CORRECTION_FUNCTIONS);
    let n = nv * functions;
    if settings.search == BandSearch::InStep {
        let per_mm2 = hand_rows_per_mm2(duration);
        let (target, limit) = (
            per_mm2 * (settings.edge_target * band_mm).powi(2),
            per_mm2 * band_mm * band_mm,
        );
        let mut z = vec![0.0; n];
        // first on every other knot of the settings' grid, to a looser tolerance: half the
        // dynamics per step, and its optimum the start of the solve on the settings' grid
        let mut iterations = 0;
        let mut first_weight_squared = band_edge::FIRST_WEIGHT_SQUARED;
        let mut fine_options = options.clone();
        let coarse_stride = settings.knot_stride * COARSE_FACTOR;
        if settings.knot_stride > 1 && (GRID_SAMPLES - 1).is_multiple_of(coarse_stride) {
            let coarse = CorrectionSettings {
                knot_stride: coarse_stride,
                dynamics_nodes: settings.dynamics_nodes.div_ceil(COARSE_FACTOR),
                ..*settings
            };
            let coarse_options = OptimizerOptions {
                tolerance: options.tolerance.max(COARSE_TOLERANCE),
                initial_damping: options.initial_damping.max(COARSE_START_DAMPING),
                ..options.clone()
            };
            let mut at_coarse_start = None;
            let mut problem =
                CorrectionProblem::new(model, data, &path, anchor, &coarse, &mut at_coarse_start);
            let report =
                band_edge::solve_on_edge(&mut problem, &mut z, target, limit, &coarse_options)?;
            iterations += report.iterations;
            if report.weight > 0.0 {
                first_weight_squared = report.weight * report.weight;
            }
            if report.iterations > 0 {
                fine_options.initial_damping = options.initial_damping.min(FINE_START_DAMPING);
            }
        }
        let mut at_start = None;
        let mut problem =
            CorrectionProblem::new(model, data, &path, anchor, settings, &mut at_start);
        let floor = if iterations > 0 {
            settings.fine_damping_floor
        } else {
            0.0
        };
        let report = band_edge::solve_on_edge_from(
            &mut problem,
            &mut z,
            target,
            limit,
            &fine_options,
            first_weight_squared,
            floor,
        )?;
        iterations += report.iterations;
        let mut correction = problem.correction(&z, band_mm, initial_cost, report.weight)?;
        if floor > 0.0 && !correction.feasible {
            // the damped steps stopped outside the band or a limit: on from there without the
            // floor, as the solve would have gone
            let weight_squared = if report.weight > 0.0 {
                report.weight * report.weight
            } else {
                first_weight_squared
            };
            let more = band_edge::solve_on_edge_from(
                &mut problem,
                &mut z,
                target,
                limit,
                &fine_options,
                weight_squared,
                0.0,
            )?;
            iterations += more.iterations;
            let weight = if more.iterations > 0 {
                more.weight
            } else {
                report.weight
            };
            correction = problem.correction(&z, band_mm, initial_cost, weight)?;
        }
        correction.iterations = iterations;
        return Ok(correction);
    }
    let mut at_start = None;
    let mut problem = CorrectionProblem::new(model, data, &path, anchor, settings, &mut at_start);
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

/// The in-step search ([`BandSearch::InStep`]) on a grid of `knot_stride > 1` solves first on a
/// grid this many times coarser (and on as many times fewer Gauss–Legendre nodes), then on its
/// own from that optimum. On the LOSO reaches of the
/// default robot (`default.json`, `human.json`), the Panda and the iiwa at a 3.5 mm band: 4.7 to
/// 6.8 steps on every fourth knot and 2.4 to 4.5 on every second, against 3.2 to 10.2 on every
/// second alone, the same hand distance to 0.07 mm, 0.3 to 1.4 % less torque, and every
/// correction returned that was before (the Panda one more).
const COARSE_FACTOR: usize = 2;
/// The tolerance of the coarse solve (at least the caller's): its optimum is only a start.
const COARSE_TOLERANCE: f64 = 1e-2;
/// The starting damping of the coarse solve (at least the caller's). From `z = 0`, where the hand
/// is on the anchor, the first step's linearised hand lands far from its real one; at the
/// solver's default 1e-3 the first step on the LOSO and benchmark requests was rejected at 1e-3,
/// 2e-3 and 8e-3 and accepted at 6.4e-2 (the damping ×2, ×4, ×8), three trial points and weight
/// searches for nothing. Started at 6.4e-2, `profile_loop optimize 36` took 42.0 M instructions a
/// request against 46.2 M; on LOSO every answer optimised as before, the hand 0.012 mm closer
/// (`default.json`) and 0.013 mm farther (`human.json`), the torque 0.17 % and 0.02 % more.
/// Started at 1e-2 or 3e-2 the solve took more steps (49.1 M and 49.3 M) and one `default.json`
/// reach kept its synthesis (the torque 1.5 % and 1.7 % more).
const COARSE_START_DAMPING: f64 = 6.4e-2;
/// The starting damping of the solve that follows a coarse one (at most the caller's): its start
/// is near its optimum, where Gauss–Newton steps need little damping.
const FINE_START_DAMPING: f64 = 1e-4;

/// `‖r_H‖²` of the hand rows at weight 1 per mm² of chord-removed RMS hand distance, for a motion
/// of `duration` seconds whose ends are the anchor's: `Σ_k w_k‖d_k‖² = h·Σ_k‖d_k‖²` (the ends' `d`
/// is 0) `= h·K·RMS²` (on a request's Gauss–Legendre nodes the same integral, to the rule's
/// accuracy).
pub(super) fn hand_rows_per_mm2(duration: f64) -> f64 {
    1e-6 * duration / (GRID_SAMPLES - 1) as f64 * GRID_SAMPLES as f64
}
