//! Stage 5 (only with `optimize: true`): the torque-aware correction of the synthesised motion
//! ([`crate::correct::correct_in_band`]: smooth corrections per joint that keep the boundary
//! conditions, its fingertip held within a band of the synthesised motion's), whose result replaces
//! the synthesis only when it is feasible, inside the band, no costlier, no rougher than
//! [`motion::ROUGHNESS_BOUND`] and its derivatives within [`motion::DERIVATIVE_AGREEMENT`] of
//! central differences. A correction that fails only those two smoothness checks is solved again
//! with the next, larger jerk weight of [`REQUEST_JERK_PENALTIES`]; the weight returned is
//! `provenance.optimization_jerk_penalty`.
//!
//! **Relative to the robot** ([`torque_scale`]): the absolute weights of the correction's
//! objective, the jerk weights `γ` and the limit weight, were chosen on the default robot, whose
//! reach costs about 10 N²m²s in `½∫‖τ‖²dt` (the Panda's about 500). On another robot both are
//! times `√c` ([`CorrectionSettings::weight_scale`]), `c` the database's mean primitive cost over
//! the default robot's to the nearest power of two: exactly 1 on every database of the default
//! robot, so its answers are those of the absolute weights.
//!
//! Why the band: without it the optimiser buys torque by moving the hand elsewhere (the evolution's
//! sweep in docs/RESULTS.md: 197 mm from people without a band); with it, torque is saved through
//! the arm's redundancy and timing, and the hand keeps the path the human primitives gave it.

use super::GenerateError;
use super::solve::Synthesis;
use crate::correct::{Correction, CorrectionSettings, REQUEST_JERK_PENALTIES, Smoothing};
use crate::database::Database;
use crate::motion::{self, Resampled};
use crate::robot::{RobotData, RobotModel};

/// The mean `½∫‖τ‖²dt` of the default robot's shipped human database, N²m²s (the evolution's
/// `evolve::DEFAULT_ROBOT_REACH_COST`): the reference of [`torque_scale`].
pub const DEFAULT_ROBOT_REACH_COST: f64 = 10.595615020584919;

/// The torque scale `c` of a request's correction on `database`'s robot: the mean torque cost of
/// its primitives' real reaches ([`Database::reach_cost`]: the human ancestors' motions, not the
/// evolved ones) over [`DEFAULT_ROBOT_REACH_COST`], rounded to the nearest power of two (from
/// 2⁻²⁰ to 2²⁰), 1 for costs that are all zero. Computed once per database.
///
/// The weights need the order of the robot's torque, not its digits, and the rounding keeps
/// exactly 1 on the default robot's databases (the shipped human one, 1.00; a
/// leave-one-subject-out fold of it, or any database evolved from it: the same reaches), so the
/// default robot's answers are those of the absolute weights; a database of a few reaches does
/// not measure the robot (the 6-reach `clustered_type2.json` without one subject: 1.47 → 2). On the public robots' databases
/// (`demos import --structure general:9`, and their evolutions): Panda 50.9 → 64, UR5 114 → 128,
/// iiwa 59 → 64, Talos 7.4 → 8, iCub 0.54 → 0.5. (From the stored costs instead, an evolution
/// that lowers them changed the scale: the Panda's evolved database measured 32.)
pub fn torque_scale(model: &RobotModel, database: &Database) -> f64 {
    // a validated database's reaches always have dynamics; were one refused, the stored costs
    let cost = database.reach_cost(model).unwrap_or_else(|_| {
        database.primitives().iter().map(|p| p.cost()).sum::<f64>() / database.len() as f64
    });
    crate::database::nearest_power_of_two(cost / DEFAULT_ROBOT_REACH_COST)
}

/// Relative tolerance of a request's Gauss–Newton solves (the evolution's is 1e-6): a torque cost
/// known to three digits. With a small smoothing term the solves take more steps: at 1e-4 the 36
/// LOSO reaches of `default.json` took 1.7× the iterations (1 308 against 758, with β = 0.001 and
/// the ladder's search) for the same figures to 0.1 %; with the in-step search 3e-3 and 1e-2 saved
/// half a step and one step per request at 0.2 % and 0.9 % more torque (docs/RESULTS.md).
pub const REQUEST_TOLERANCE: f64 = 1e-3;

/// The optimiser's motion when it is feasible, its fingertip within `band_mm` (chord-removed RMS)
/// of the synthesis's, inside the limits at the output rate, no costlier than `synthesis` and no
/// rougher than the bound; otherwise `synthesis` with `optimization_note` saying why not.
///
/// # Errors
/// `Internal` when a validated basis or robot still breaks a computation.
pub fn correct(
    model: &RobotModel,
    data: &mut RobotData,
    synthesis: Synthesis,
    band_mm: f64,
) -> Result<Synthesis, GenerateError> {
    correct_on_scale(model, data, synthesis, band_mm, 1.0)
}

/// [`correct`] on a robot whose reaches cost `torque_scale` times the default robot's
/// ([`torque_scale`]): the jerk weights `γ` of [`REQUEST_JERK_PENALTIES`] and the limit weight
/// times `√torque_scale`; the `γ` returned in `optimized_jerk_penalty` is the one used. With
/// `torque_scale` 1, exactly [`correct`].
///
/// # Errors
/// As [`correct`].
pub fn correct_on_scale(
    model: &RobotModel,
    data: &mut RobotData,
    mut synthesis: Synthesis,
    band_mm: f64,
    torque_scale: f64,
) -> Result<Synthesis, GenerateError> {
    let request = CorrectionSettings::REQUEST.with_torque_scale(torque_scale);
    let penalties = REQUEST_JERK_PENALTIES.map(|gamma| gamma * request.weight_scale);
    let synthesis_cost = crate::database::torque_cost(model, data, &synthesis.trajectory)
        .map_err(|e| GenerateError::internal("costing the synthesised motion", e))?;
    let anchor =
        crate::robot::fingertip::fingertip_path(model, data, synthesis.trajectory.samples())
            .map_err(|e| GenerateError::internal("the synthesised hand path", e))?;
    let mut note = None;
    for &gamma in &penalties {
        let settings = CorrectionSettings {
            smoothing: Smoothing::Jerk(gamma),
            ..request
        };
        let optimum = crate::correct::correct_in_band_at_cost(
            model,
            data,
            &synthesis.trajectory,
            synthesis_cost,
            &anchor,
            band_mm,
            &crate::correct::OptimizerOptions {
                tolerance: REQUEST_TOLERANCE,
                ..Default::default()
            },
            &settings,
        )
        .map_err(|e| GenerateError::internal("optimising the motion", e))?;
        match judge(model, &optimum, synthesis_cost, band_mm, synthesis.rate_hz)? {
            Verdict::Keep(resampled) => {
                synthesis.optimized_path_deviation_mm = Some(optimum.path_deviation_mm);
                synthesis.optimized_jerk_penalty = Some(gamma);
                synthesis.trajectory = optimum.trajectory;
                synthesis.samples = resampled;
                synthesis.optimized = true;
                return Ok(synthesis);
            }
            // a smoother correction may pass where this one turned too fast
            Verdict::Rough(why) => {
                note = Some(format!("{why} (the jerk weights {penalties:?} were tried)"));
            }
            Verdict::Refused(why) => {
                note = Some(why);
                break;
            }
        }
    }
    synthesis.optimization_note = note;
    Ok(synthesis)
}

/// What [`judge`] says of one correction.
enum Verdict {
    /// Returned: its samples at the request's rate.
    Keep(Resampled),
    /// Feasible, inside the band and cheaper, but rougher than the primitives (a smoother
    /// correction may pass).
    Rough(String),
    /// Not returned, and a smoother correction would not change why.
    Refused(String),
}

/// Whether `optimum` may replace a synthesis of cost `synthesis_cost`: feasible, inside the band,
/// no costlier, as smooth as the primitives and inside the limits at `rate_hz`.
fn judge(
    model: &RobotModel,
    optimum: &Correction,
    synthesis_cost: f64,
    band_mm: f64,
    rate_hz: f64,
) -> Result<Verdict, GenerateError> {
    let deviation_mm = optimum.path_deviation_mm;
    if deviation_mm > band_mm {
        return Ok(Verdict::Refused(format!(
            "no optimised motion kept the fingertip within {band_mm} mm of the synthesised \
             motion's (the closest: {deviation_mm:.3} mm); the synthesised motion is returned"
        )));
    }
    if !optimum.feasible {
        return Ok(Verdict::Refused(
            "the optimiser found no motion that meets the boundary conditions within the joint \
             limits; the synthesised motion is returned"
                .to_owned(),
        ));
    }
    if optimum.cost > synthesis_cost {
        return Ok(Verdict::Refused(format!(
            "the optimised motion costs more ({:.4} N²·m²·s) than the synthesised motion ({synthesis_cost:.4}); \
             the synthesised motion is returned",
            optimum.cost
        )));
    }
    // every answer is as smooth as the primitives: the unanchored optimiser can
    // buy torque with a fast swing of a light joint
    let at_100_hz = optimum
        .trajectory
        .resample(100.0)
        .map_err(|e| GenerateError::internal("measuring the optimised motion", e))?;
    let roughness = motion::acceleration_roughness(&at_100_hz.accelerations, at_100_hz.nv);
    if roughness > motion::ROUGHNESS_BOUND {
        return Ok(Verdict::Rough(format!(
            "the optimised motion is rougher (acceleration roughness {roughness:.2} at 100 Hz) than \
             the bound every primitive meets ({}); the synthesised motion is returned",
            motion::ROUGHNESS_BOUND
        )));
    }
    // and its derivatives agree with central differences as the primitives' do (a corrected
    // short reach can turn its accelerations faster than a 100 Hz difference follows)
    let (velocity, acceleration) = crate::motion::derivative_disagreement(&optimum.trajectory)
        .map_err(|e| GenerateError::internal("measuring the optimised motion", e))?;
    let (velocity_bound, acceleration_bound) = motion::DERIVATIVE_AGREEMENT;
    if velocity > velocity_bound || acceleration > acceleration_bound {
        return Ok(Verdict::Rough(format!(
            "the optimised motion's velocities or accelerations differ from central differences \
             of its positions or velocities by more ({:.2} %, {:.2} % of their peak at 100 or \
             500 Hz) than the bounds every primitive meets ({} %, {} %); the synthesised motion \
             is returned",
            100.0 * velocity,
            100.0 * acceleration,
            100.0 * velocity_bound,
            100.0 * acceleration_bound
        )));
    }
    let resampled = optimum
        .trajectory
        .resample(rate_hz)
        .map_err(|e| GenerateError::internal("sampling the optimised trajectory", e))?;
    // the optimiser bounds z by the limits at the knots; the output samples are checked here too
    for q in resampled.positions.chunks_exact(resampled.nv) {
        for (j, &value) in q.iter().enumerate() {
            if !model.within_joint_limits(j, value) {
                return Ok(Verdict::Refused(format!(
                    "the optimised motion leaves the limits of joint {} between knots at \
                     {rate_hz} Hz; the synthesised motion is returned",
                    model.joint_names()[j],
                )));
            }
        }
    }
    Ok(Verdict::Keep(resampled))
}
