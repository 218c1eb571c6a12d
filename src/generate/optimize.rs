//! Stage 5 (only with `optimize: true`): least torque within the hand band around the synthesised
//! hand path, whose result replaces the synthesis only when it is inside the limits at the output
//! rate and cheaper over the returned samples.
//!
//! The optimiser is the evolution's human-anchored operator ([`crate::evolve::optimize_in_band`]):
//! every component of a four-component basis of the same selection plus smooth bumps free, exact
//! boundary conditions, joint, velocity and effort limits, the fingertip within
//! [`crate::evolve::DEFAULT_MAX_PATH_DEVIATION_MM`] (chord-removed RMS) of the synthesis's own
//! fingertip path, [`OPTIMIZE_ITERATIONS`] Gauss–Newton steps at most. `pcs_used` keeps reporting
//! the synthesis.

use super::GenerateError;
use super::basis;
use super::plan::Plan;
use super::solve::Synthesis;
use crate::database::Database;
use crate::motion::Resampled;
use crate::robot::{self, RobotData, RobotModel};

/// Principal components per joint given to the optimiser as directions.
pub const OPTIMIZE_COMPONENTS: usize = 4;

/// Gauss–Newton iterations of `optimize: true` (each one linearisation and one QP).
pub const OPTIMIZE_ITERATIONS: usize = 4;

/// The optimiser's motion when it is inside the limits at the output rate and cheaper than
/// `synthesis` over the returned samples; otherwise `synthesis` with `optimization_note` saying
/// why not. So the answer is never costlier than the synthesis it started from.
///
/// # Errors
/// `Internal` when a validated basis or robot still breaks a computation.
pub fn optimize(
    model: &RobotModel,
    data: &mut RobotData,
    database: &Database,
    plan: &Plan,
    mut synthesis: Synthesis,
) -> Result<Synthesis, GenerateError> {
    let basis = basis::fit(database, &plan.selection, OPTIMIZE_COMPONENTS)?;
    let options = crate::evolve::BandOptions {
        max_iterations: OPTIMIZE_ITERATIONS,
        components: OPTIMIZE_COMPONENTS,
        ..crate::evolve::BandOptions::default()
    };
    let directions =
        crate::evolve::correction_directions(&basis, options.components, options.bumps);
    let anchor = crate::evolve::hand_path(model, data, &synthesis.trajectory.samples)
        .map_err(|e| GenerateError::internal("computing the synthesised hand path", e))?;
    let optimum = crate::evolve::optimize_in_band(
        model,
        data,
        &directions,
        &synthesis.trajectory,
        &anchor,
        &options,
    )
    .map_err(|e| GenerateError::internal("optimising the motion", e))?;
    if !optimum.feasible {
        synthesis.optimization_note = Some(
            "the synthesised motion is outside the velocity limits, so the optimiser did not \
             start; the synthesised motion is returned"
                .to_owned(),
        );
        return Ok(synthesis);
    }
    if optimum.iterations == 0 {
        synthesis.optimization_note = Some(
            "the optimiser found no cheaper motion within the hand band and the limits; the \
             synthesised motion is returned"
                .to_owned(),
        );
        return Ok(synthesis);
    }
    let resampled = optimum
        .trajectory
        .resample(synthesis.rate_hz)
        .map_err(|e| GenerateError::internal("sampling the optimised trajectory", e))?;
    // the optimiser holds the limits at the knots; the output samples are checked here too
    for q in resampled.positions.chunks_exact(resampled.nv) {
        for (j, &value) in q.iter().enumerate() {
            if !model.within_joint_limits(j, value) {
                synthesis.optimization_note = Some(format!(
                    "the optimised motion leaves the limits of joint {} between knots at {} Hz; \
                     the synthesised motion is returned",
                    model.joint_names()[j],
                    synthesis.rate_hz
                ));
                return Ok(synthesis);
            }
        }
    }
    // compare what the caller is given: the cost over the returned samples
    let before = output_cost(model, data, &synthesis.samples)?;
    let after = output_cost(model, data, &resampled)?;
    if after >= before {
        synthesis.optimization_note = Some(format!(
            "the optimised motion costs no less over the {} Hz samples ({after:.4} vs {before:.4} \
             N²·m²·s); the synthesised motion is returned",
            synthesis.rate_hz
        ));
        return Ok(synthesis);
    }
    synthesis.trajectory = optimum.trajectory;
    synthesis.samples = resampled;
    synthesis.optimized = true;
    Ok(synthesis)
}

/// `½∫‖τ‖²dt` by the trapezoid rule over exactly the given samples (as the answer reports it).
fn output_cost(
    model: &RobotModel,
    data: &mut RobotData,
    samples: &Resampled,
) -> Result<f64, GenerateError> {
    let nv = model.nv();
    let mut effort = vec![0.0; samples.len() * nv];
    robot::rnea_many(
        model,
        data,
        &samples.positions,
        &samples.velocities,
        &samples.accelerations,
        &mut effort,
    )
    .map_err(|e| GenerateError::internal("computing inverse dynamics", e))?;
    let mut cost = 0.0;
    let mut previous: Option<(f64, f64)> = None;
    for (&time, tau) in samples.times.iter().zip(effort.chunks_exact(nv)) {
        let squared: f64 = tau.iter().map(|t| t * t).sum();
        if let Some((t_prev, s_prev)) = previous {
            cost += 0.25 * (time - t_prev) * (s_prev + squared);
        }
        previous = Some((time, squared));
    }
    Ok(cost)
}
