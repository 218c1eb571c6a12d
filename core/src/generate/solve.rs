//! Stage 4, the solve within limits: per joint, a path through the basis that meets the boundary
//! conditions exactly, re-solved more conservatively wherever it leaves its joint limits.
//!
//! Two modes ([`SynthesisMode`]):
//! - **conditioned** (the default): the PCA as a Gaussian prior, every component the selection
//!   supports, the boundary conditions met by the coefficients of least prior-weighted norm
//!   ([`crate::motion::condition_joint`]). A joint that leaves its limits is re-solved with its
//!   components' variances scaled by 1/4, then with none (the mean plus smooth corrections), then
//!   as the quintic Hermite blend of its boundary conditions (which stays between its end values
//!   for a rest-to-rest joint). A motion whose velocities or accelerations at 100 Hz differ from
//!   central differences by more than [`motion::DERIVATIVE_AGREEMENT`] of their peak has every
//!   joint re-solved at the next scale (not past "none");
//! - **eq5** (the paper's exact solve): three components plus the offset, 4×4 per joint, and one
//!   component fewer wherever a path leaves its limits.
//!
//! In both, a joint that leaves its limits at its last attempt is solved again from its first and
//! corrected inside them ([`limits::pull_inside`]); a motion with such a joint also keeps its other
//! joints inside between the output samples, and its joints that still disagree with central
//! differences after "none" take the quintic blend (corrected again where it must be). Nothing of
//! this runs for a motion whose attempts stay inside the limits.
//!
//! The same ladder holds every joint under its velocity limit on the whole spline
//! ([`velocity::whole_spline`]); past it, the joint is solved again from its first attempt and
//! slowed ([`velocity::slow_down`]), or the request is refused with
//! [`GenerateError::ExceedsVelocityLimits`]. Every motion's joints are kept inside their
//! position limits between the knots too, and past "none" every motion's joints that disagree
//! with central differences or are rougher than [`motion::ROUGHNESS_BOUND`] take the quintic
//! blend.

use std::borrow::Cow;

use nalgebra::DMatrix;

use super::basis::Basis;
use super::limits;
use super::plan::Plan;
use super::request::SynthesisMode;
use super::velocity;
use super::{GenerateError, ONLINE_COMPONENTS};
use crate::database::Selection;
use crate::motion::{
    self, GRID_SAMPLES, JointBasis, JointBoundary, Prepared, Prior, Resampled, Trajectory,
    condition_joint, hermite_path, larger, smaller, solve_boundary_prepared,
};
use crate::robot::{LIMIT_TOLERANCE, RobotModel};

/// The motion of one request before it is sampled for output.
#[derive(Debug, Clone)]
pub struct Synthesis {
    /// The motion on the 101-knot grid.
    pub trajectory: Trajectory,
    /// The primitives that informed it.
    pub selection: Selection,
    /// Principal components used per joint.
    pub pcs_used: Vec<usize>,
    /// The joints whose path was corrected inside their limits ([`super::limits::pull_inside`]),
    /// in joint order; empty when the solve stayed inside them.
    pub limit_corrected: Vec<usize>,
    /// The synthesis mode that drew the path.
    pub mode: SynthesisMode,
    /// Whether `trajectory` is the local optimiser's result.
    pub optimized: bool,
    /// Why the optimiser's result was not used, when it was asked for and not used.
    pub optimization_note: Option<String>,
    /// With `optimize`, when the optimiser's motion is returned: its fingertip's chord-removed RMS
    /// distance to the synthesised motion's, mm.
    pub optimized_path_deviation_mm: Option<f64>,
    /// With `optimize`, when the optimiser's motion is returned: the jerk weight `γ` of its
    /// correction (the first of [`crate::correct::REQUEST_JERK_PENALTIES`] smooth enough, times
    /// √c on another robot than the default: [`super::optimize::correct_on_scale`]).
    pub optimized_jerk_penalty: Option<f64>,
    /// The output rate resolved from the request, hertz.
    pub rate_hz: f64,
    /// The target, metres.
    pub target: [f64; 3],
    /// The output samples (positions, velocities, accelerations at `rate_hz`).
    pub samples: Resampled,
    /// Whether the fingertip follows the human ancestors' hand path ([`super::hand`]).
    pub hand_from_ancestors: bool,
    /// When the selection follows its ancestors' hand but the answer could not: why, and which
    /// motion is returned ([`super::hand::follow`]).
    pub hand_note: Option<String>,
}

/// Solves the plan's boundary conditions on the basis within the joint limits.
///
/// # Errors
/// [`GenerateError::LeavesJointLimits`] when even the mean path with no components leaves a
/// joint's limits; `Internal` when a validated basis still breaks a solve.
pub fn solve(model: &RobotModel, basis: &Basis, plan: &Plan) -> Result<Synthesis, GenerateError> {
    let mode = basis.mode();
    let (trajectory, samples, pcs_used, corrected) = solve_within_limits(
        model,
        basis,
        &plan.boundaries(),
        plan.duration,
        plan.rate_hz,
    )?;
    Ok(Synthesis {
        trajectory,
        selection: plan.selection.clone(),
        pcs_used,
        limit_corrected: corrected,
        mode,
        optimized: false,
        optimization_note: None,
        optimized_path_deviation_mm: None,
        optimized_jerk_penalty: None,
        rate_hz: plan.rate_hz,
        target: plan.target,
        samples,
        hand_from_ancestors: false,
        hand_note: None,
    })
}

/// The plan's motion on `basis` by each joint's first attempt alone: no limit ladder, no output
/// samples. The source of a hand path ([`super::hand`]), whose arm is not answered.
///
/// # Errors
/// `Internal` when a validated basis still breaks a solve.
pub(super) fn first_attempt(basis: &Basis, plan: &Plan) -> Result<Trajectory, GenerateError> {
    let first = match basis.mode() {
        SynthesisMode::Eq5 => ONLINE_COMPONENTS,
        SynthesisMode::Conditioned => 0,
    };
    let boundaries = plan.boundaries();
    let mut samples = DMatrix::<f64>::zeros(GRID_SAMPLES, boundaries.len());
    let mut candidate = vec![0.0; GRID_SAMPLES];
    for (j, boundary) in boundaries.iter().enumerate() {
        let mut column = samples.column_mut(j);
        solve_attempt(
            basis,
            j,
            first,
            boundary,
            column.as_mut_slice(),
            &mut candidate,
        )?;
    }
    Trajectory::new(plan.duration, samples)
        .map_err(|e| GenerateError::internal("building the trajectory", e))
}

/// Worst limit violation of one joint over knots and output samples: (excess, time, value).
fn worst_violation(
    lower: f64,
    upper: f64,
    values: impl Iterator<Item = (f64, f64)>,
) -> Option<(f64, f64, f64)> {
    let mut worst: Option<(f64, f64, f64)> = None;
    for (t, q) in values {
        let excess = (lower - q).max(q - upper);
        if excess > LIMIT_TOLERANCE && worst.is_none_or(|w| excess > w.0) {
            worst = Some((excess, t, q));
        }
    }
    worst
}

/// The eq.-5 solve of one joint with at most `cap` components: among the exact-boundary solutions
/// with `cap, cap − 1, …, 0` components, the one whose path departs least (sum of squares over the
/// knots) from the selection's mean path; ties keep more components. An ill-conditioned set of
/// components (small boundary values, so large weights) would otherwise amplify into a wild motion
/// to meet a start or end the neighbours did not share; this keeps the shape the data supports.
fn solve_joint(
    basis: &JointBasis,
    cap: usize,
    boundary: &JointBoundary,
    out: &mut [f64],
    candidate: &mut [f64],
) -> Result<usize, GenerateError> {
    let boundary_error = |e| GenerateError::internal("solving the boundary conditions", e);
    // the basis's functionals once, for all of the solves below
    let prepared = Prepared::new(basis, cap).map_err(boundary_error)?;
    let mut best: Option<(f64, usize)> = None;
    for m in (0..=cap).rev() {
        let used = solve_boundary_prepared(basis, &prepared, m, boundary, candidate)
            .map_err(boundary_error)?;
        // four-lane sum: a single chain of dependent additions would wait out the adder's latency
        let departure = motion::squared_distance(candidate, &basis.mean);
        if best.is_none_or(|(d, _)| departure < d) {
            best = Some((departure, used));
            out.copy_from_slice(candidate);
        }
    }
    Ok(best.map_or(0, |(_, used)| used))
}

/// Component-variance factors of the conditioned mode's attempts inside the joint limits; after
/// the last, the joint is the quintic Hermite blend of its boundary conditions.
const CONDITIONED_SCALES: [f64; 3] = [1.0, 0.25, 0.0];

/// One joint's path at one attempt (`asked`: eq. 5's component cap, or the conditioned mode's
/// attempt index); returns the components used.
fn solve_attempt(
    basis: &Basis,
    joint: usize,
    asked: usize,
    boundary: &JointBoundary,
    out: &mut [f64],
    candidate: &mut [f64],
) -> Result<usize, GenerateError> {
    match basis {
        Basis::Eq5(basis) => solve_joint(&basis.joints[joint], asked, boundary, out, candidate),
        Basis::Conditioned(priors) => match CONDITIONED_SCALES.get(asked) {
            Some(&component_scale) => {
                let prior = Prior {
                    component_scale,
                    ..Prior::default()
                };
                condition_joint(&priors.joints[joint], boundary, &prior, out)
                    .map_err(|e| GenerateError::internal("conditioning the boundary conditions", e))
            }
            None => {
                hermite_path(boundary, out);
                Ok(0)
            }
        },
    }
}

/// The next, more conservative attempt for a joint that left its limits, or `None` when none is
/// left (then the request is refused).
fn next_attempt(mode: SynthesisMode, asked: usize, used: usize) -> Option<usize> {
    match mode {
        SynthesisMode::Eq5 => used.checked_sub(1),
        SynthesisMode::Conditioned => (asked < CONDITIONED_SCALES.len()).then_some(asked + 1),
    }
}

/// The solve of every joint, re-solving any joint that leaves its limits more conservatively, and
/// correcting one that leaves them at its most conservative attempt ([`limits::pull_inside`]).
///
/// A joint without a next attempt is solved again from its first attempt (the path closest to the
/// selection) and corrected; a derivative disagreement moves a corrected joint's starting
/// attempt on as it moves the others'. Only when no correction is possible is the request
/// refused, naming the most conservative attempt's worst violation.
fn solve_within_limits(
    model: &RobotModel,
    basis: &Basis,
    boundaries: &[JointBoundary],
    duration: f64,
    rate_hz: f64,
) -> Result<(Trajectory, Resampled, Vec<usize>, Vec<usize>), GenerateError> {
    let nv = model.nv();
    let (lower, upper) = (model.lower_limits(), model.upper_limits());
    let mode = basis.mode();
    let first = match mode {
        SynthesisMode::Eq5 => ONLINE_COMPONENTS,
        SynthesisMode::Conditioned => 0,
    };
    let mut asked = vec![first; nv];
    let mut pcs_used = vec![0; nv];
    // per joint, once its attempts are spent: the worst violation of the last one (time, value)
    let mut spent: Vec<Option<(f64, f64)>> = vec![None; nv];
    // per joint, once its attempts are spent on its velocity limit: the last one's fastest
    // instant (time, speed); such a joint is slowed under it ([`velocity::slow_down`])
    let mut fast: Vec<Option<(f64, f64)>> = vec![None; nv];
    let velocity_limits = model.velocity_limits();
    let mut samples = DMatrix::<f64>::zeros(GRID_SAMPLES, nv);
    let mut dirty = vec![true; nv];
    let mut candidate = vec![0.0; GRID_SAMPLES];
    let refusal = |j: usize, (time, value): (f64, f64)| GenerateError::LeavesJointLimits {
        joint: model.joint_names()[j].clone(),
        time,
        value,
        lower: lower[j],
        upper: upper[j],
    };
    let too_fast = |j: usize, (time, peak): (f64, f64)| GenerateError::ExceedsVelocityLimits {
        joint: model.joint_names()[j].clone(),
        time,
        peak,
        limit: velocity_limits[j],
        duration,
        shortest_duration: None,
    };
    loop {
        for j in 0..nv {
            if dirty[j] {
                let mut column = samples.column_mut(j);
                let out = column.as_mut_slice();
                pcs_used[j] =
                    solve_attempt(basis, j, asked[j], &boundaries[j], out, &mut candidate)?;
                dirty[j] = false;
                if let Some(violation) = fast[j] {
                    // from this attempt, the smallest smooth change under the velocity limit and
                    // inside the position limits; else the next attempt's, past the last a refusal
                    while !velocity::slow_down(
                        out,
                        duration,
                        velocity_limits[j],
                        lower[j],
                        upper[j],
                    ) {
                        match next_attempt(mode, asked[j], pcs_used[j]) {
                            Some(next) => asked[j] = next,
                            None => return Err(too_fast(j, violation)),
                        }
                        pcs_used[j] =
                            solve_attempt(basis, j, asked[j], &boundaries[j], out, &mut candidate)?;
                    }
                } else if let Some(violation) = spent[j] {
                    // from this attempt, the smallest smooth change inside the limits; when none
                    // is possible from it, the next attempt's, and past the last a refusal
                    while !limits::pull_inside(out, lower[j], upper[j]) {
                        match next_attempt(mode, asked[j], pcs_used[j]) {
                            Some(next) => asked[j] = next,
                            None => return Err(refusal(j, violation)),
                        }
                        pcs_used[j] =
                            solve_attempt(basis, j, asked[j], &boundaries[j], out, &mut candidate)?;
                    }
                }
            }
        }
        // the samples move into the trajectory (no copy) and come back for another round
        let trajectory = Trajectory::new(duration, samples)
            .map_err(|e| GenerateError::internal("building the trajectory", e))?;
        let samples_of = trajectory.samples();
        // the curvatures the sampling computes are the ones the whole-spline check needs
        let (resampled, curvatures) = trajectory
            .resample_with_curvatures(rate_hz)
            .map_err(|e| GenerateError::internal("sampling the trajectory", e))?;
        let mut refused = None;
        for j in 0..nv {
            // the common case in one branch-free pass: the whole path inside the limits
            let column = samples_of.column(j);
            let (low, high) = column
                .iter()
                .chain(resampled.positions.iter().skip(j).step_by(nv))
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &q| {
                    (smaller(q, lo), larger(q, hi))
                });
            if low >= lower[j] - LIMIT_TOLERANCE && high <= upper[j] + LIMIT_TOLERANCE {
                // the whole spline, not only its knots and samples: inside the position limits
                // between them (a corrected joint is, by construction) and under the velocity
                // limit everywhere
                let path = samples_of.column(j);
                let whole = velocity::whole_spline(
                    path.as_slice(),
                    curvatures.column(j).as_slice(),
                    duration,
                    lower[j],
                    upper[j],
                );
                let between = match (whole.near_limits, spent[j].or(fast[j])) {
                    (true, None) => {
                        limits::worst_between_knots(path.as_slice(), lower[j], upper[j])
                    }
                    _ => None,
                };
                if let Some((s, value)) = between {
                    match next_attempt(mode, asked[j], pcs_used[j]) {
                        None => {
                            spent[j] = Some((s * duration, value));
                            asked[j] = first;
                        }
                        Some(next) => asked[j] = next,
                    }
                    dirty[j] = true;
                } else if whole.peak_velocity > velocity_limits[j] + LIMIT_TOLERANCE {
                    if let Some(violation) = fast[j] {
                        // a slowed path is under its limit on the whole spline: only round-off
                        refused.get_or_insert(too_fast(j, violation));
                        continue;
                    }
                    let violation = (whole.peak_time * duration, whole.peak_velocity);
                    match next_attempt(mode, asked[j], pcs_used[j]) {
                        // a joint corrected inside its position limits, too fast: slowed from
                        // its first attempt, which keeps it inside them too
                        Some(next) if spent[j].is_none() => asked[j] = next,
                        _ => {
                            fast[j] = Some(violation);
                            asked[j] = first;
                        }
                    }
                    dirty[j] = true;
                }
                continue;
            }
            let knots = (0..GRID_SAMPLES).map(|k| {
                (
                    duration * k as f64 / (GRID_SAMPLES - 1) as f64,
                    samples_of[(k, j)],
                )
            });
            let outputs = resampled
                .times
                .iter()
                .zip(resampled.positions.chunks_exact(nv))
                .map(|(&t, q)| (t, q[j]));
            if let Some((_, time, value)) =
                worst_violation(lower[j], upper[j], knots.chain(outputs))
            {
                if let Some(violation) = spent[j].or(fast[j].map(|_| (time, value))) {
                    // a corrected path is inside at every point of its spline: only round-off
                    // in the sampling reaches here
                    refused.get_or_insert(refusal(j, violation));
                    continue;
                }
                match next_attempt(mode, asked[j], pcs_used[j]) {
                    None => {
                        spent[j] = Some((time, value));
                        asked[j] = first;
                    }
                    Some(next) => asked[j] = next,
                }
                dirty[j] = true;
            }
        }
        if let Some(error) = refused {
            return Err(error);
        }
        if !dirty.iter().any(|&d| d) {
            // every answer's derivatives agree with central differences as the primitives' do:
            // a mixture of smooth neighbours can still turn its accelerations
            // faster than a 100 Hz difference follows; then every joint takes its next, more
            // conservative attempt, while there is one
            if mode == SynthesisMode::Conditioned
                && !keeps_smoothness_promises(&trajectory, &resampled, rate_hz)?
            {
                for j in 0..nv {
                    if asked[j] + 1 < CONDITIONED_SCALES.len() {
                        asked[j] += 1;
                        dirty[j] = true;
                    }
                }
                // past "none", each joint whose own derivatives disagree, or whose own
                // accelerations are rougher than the bound, takes the quintic blend of its
                // boundary conditions (corrected again if it must be)
                if !dirty.iter().any(|&d| d) {
                    let r = at_100_hz(&trajectory, &resampled, rate_hz)?;
                    let rough = rough_joints(&r);
                    for (j, disagrees) in disagreeing_joints(&r).into_iter().enumerate() {
                        if (disagrees || rough[j]) && asked[j] < CONDITIONED_SCALES.len() {
                            asked[j] = CONDITIONED_SCALES.len();
                            dirty[j] = true;
                        }
                    }
                }
            }
            if !dirty.iter().any(|&d| d) {
                let corrected = (0..nv).filter(|&j| spent[j].is_some()).collect();
                return Ok((trajectory, resampled, pcs_used, corrected));
            }
        }
        samples = trajectory.into_parts().1;
    }
}

/// Whether `trajectory` keeps an answer's smoothness promises at 100 Hz: its velocities and
/// accelerations agree with central differences ([`agrees_with_central_differences`]) and its
/// acceleration roughness is at most [`motion::ROUGHNESS_BOUND`] (as the primitives' is).
pub(super) fn keeps_smoothness_promises(
    trajectory: &Trajectory,
    resampled: &Resampled,
    rate_hz: f64,
) -> Result<bool, GenerateError> {
    if !agrees_with_central_differences(trajectory, resampled, rate_hz)? {
        return Ok(false);
    }
    let r = at_100_hz(trajectory, resampled, rate_hz)?;
    Ok(motion::acceleration_roughness(&r.accelerations, r.nv) <= motion::ROUGHNESS_BOUND)
}

/// Per joint, whether its own acceleration roughness at 100 Hz exceeds
/// [`motion::ROUGHNESS_BOUND`] (the pooled roughness of a motion is at most its roughest joint's,
/// so a motion rougher than the bound has at least one such joint).
fn rough_joints(r: &Resampled) -> Vec<bool> {
    let nv = r.nv;
    let samples = r.len();
    (0..nv)
        .map(|j| {
            if samples < 2 {
                return false;
            }
            let a = |k: usize| r.accelerations[k * nv + j];
            let level = (0..samples).map(|k| a(k) * a(k)).sum::<f64>() / samples as f64;
            let change =
                (1..samples).map(|k| (a(k) - a(k - 1)).powi(2)).sum::<f64>() / (samples - 1) as f64;
            level > 0.0 && (change / level).sqrt() > motion::ROUGHNESS_BOUND
        })
        .collect()
}

/// Whether the velocities and accelerations of `trajectory` at 100 Hz (the coarser of the
/// checked rates, where a central difference is furthest off) are within
/// [`motion::DERIVATIVE_AGREEMENT`] of central differences; `resampled` is reused when it is
/// at 100 Hz.
fn agrees_with_central_differences(
    trajectory: &Trajectory,
    resampled: &Resampled,
    rate_hz: f64,
) -> Result<bool, GenerateError> {
    let r = at_100_hz(trajectory, resampled, rate_hz)?;
    let (velocity, acceleration) = motion::resampled_disagreement(&r);
    let (velocity_bound, acceleration_bound) = motion::DERIVATIVE_AGREEMENT;
    Ok(velocity <= velocity_bound && acceleration <= acceleration_bound)
}

/// The motion at 100 Hz: `resampled` itself when it is at 100 Hz.
fn at_100_hz<'a>(
    trajectory: &Trajectory,
    resampled: &'a Resampled,
    rate_hz: f64,
) -> Result<Cow<'a, Resampled>, GenerateError> {
    if rate_hz == 100.0 {
        Ok(Cow::Borrowed(resampled))
    } else {
        trajectory
            .resample(100.0)
            .map(Cow::Owned)
            .map_err(|e| GenerateError::internal("sampling the trajectory", e))
    }
}

/// Per joint, whether its velocities or accelerations differ from the three-point differences of
/// its positions or velocities by more than [`motion::DERIVATIVE_AGREEMENT`] of the motion's peak
/// velocity or acceleration (every joint's, as [`motion::resampled_disagreement`] measures).
fn disagreeing_joints(r: &Resampled) -> Vec<bool> {
    let nv = r.nv;
    let peak = |values: &[f64]| values.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let (velocity_peak, acceleration_peak) = (peak(&r.velocities), peak(&r.accelerations));
    let (velocity_bound, acceleration_bound) = motion::DERIVATIVE_AGREEMENT;
    let samples = r.len();
    (0..nv)
        .map(|j| {
            // on the true steps, as the measure: the last is shorter when T is not a whole
            // number of periods
            let worst = |values: &[f64], derivative: &[f64]| {
                (1..samples.saturating_sub(1))
                    .map(|k| {
                        let difference = motion::three_point_difference(&r.times, values, nv, k, j);
                        (difference - derivative[k * nv + j]).abs()
                    })
                    .fold(0.0f64, f64::max)
            };
            worst(&r.positions, &r.velocities) > velocity_bound * velocity_peak
                || worst(&r.velocities, &r.accelerations) > acceleration_bound * acceleration_peak
        })
        .collect()
}
