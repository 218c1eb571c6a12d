//! Stage 2, the plan: which primitives inform the motion, its duration, and its boundary states,
//! the final posture by IK pulled toward the neighbours' final postures.

use nalgebra::Vector3;

use super::GenerateError;
use super::request::{GenerateRequest, LIMITS, point_count};
use crate::database::{Database, Selection};
use crate::motion::{GRID_SAMPLES, JointBoundary};
use crate::robot::{self, IkOptions, RobotData, RobotModel};

/// ε of the selection weights `1 / (d + ε)`, metres.
pub const WEIGHT_EPSILON: f64 = 0.01;

/// The synthesis's weight of a neighbour at condition distance `distance` (m): `1 / (d + ε)`,
/// ε = [`WEIGHT_EPSILON`].
pub fn selection_weight(distance: f64) -> f64 {
    1.0 / (distance + WEIGHT_EPSILON)
}
/// IK convergence tolerance used for the final posture, metres (well inside the 1 mm reach bound, so
/// the robot's IK does not spend restarts polishing a posture that is already good).
const IK_TOLERANCE: f64 = 1e-6;

/// Largest difference (rad or m) between a joint's final and start value that still counts as
/// ending where it started; such a joint, in every selected primitive, is locked at its start value
/// in the final-posture IK.
const MOTIONLESS: f64 = 1e-9;

/// What a motion must do and from which primitives: the output of the plan stage.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The primitives that inform the motion.
    pub selection: Selection,
    /// The target, metres.
    pub target: [f64; 3],
    /// T, seconds.
    pub duration: f64,
    /// The output rate, hertz.
    pub rate_hz: f64,
    /// Start positions, rad.
    pub q0: Vec<f64>,
    /// Start velocities, rad/s.
    pub qd0: Vec<f64>,
    /// Final positions (IK to the target), rad.
    pub qf: Vec<f64>,
    /// Final velocities, rad/s.
    pub qdf: Vec<f64>,
    /// The posture the final-posture IK started from and was pulled toward (the neighbours'
    /// weighted mean final posture, held joints at their start), rad.
    pub preferred_final: Vec<f64>,
}

impl Plan {
    /// The four boundary conditions of each joint in normalised time (slopes are `T · q̇`).
    pub fn boundaries(&self) -> Vec<JointBoundary> {
        (0..self.q0.len())
            .map(|j| JointBoundary {
                q0: self.q0[j],
                qf: self.qf[j],
                slope0: self.duration * self.qd0[j],
                slope1: self.duration * self.qdf[j],
            })
            .collect()
    }
}

/// Plans one validated request on a robot and a database.
///
/// # Errors
/// An empty selection, a target too far for the weights, a duration or point count out of range,
/// or an unreachable target.
pub fn plan(
    model: &RobotModel,
    data: &mut RobotData,
    database: &Database,
    request: &GenerateRequest,
) -> Result<Plan, GenerateError> {
    let nv = model.nv();
    let rate_hz = request.rate_hz.unwrap_or(LIMITS.default_rate_hz);

    // selection and its weights
    let selection = database.select(&request.target);
    if selection.indices.is_empty() {
        return Err(GenerateError::EmptySelection);
    }
    // a target whose distances overflow would weigh every primitive 0 (0/0 below)
    if !selection.distances.iter().any(|d| d.is_finite()) {
        return Err(GenerateError::TargetTooFar {
            target: request.target,
        });
    }
    let primitives = database.primitives();
    let weights: Vec<f64> = selection
        .distances
        .iter()
        .map(|&d| selection_weight(d))
        .collect();
    let weight_sum: f64 = weights.iter().sum();

    // duration: asked for, or the weighted mean of the neighbours'
    let duration = match request.duration {
        Some(t) => t,
        None => {
            selection
                .indices
                .iter()
                .zip(&weights)
                .map(|(&i, w)| w * primitives[i].trajectory().duration())
                .sum::<f64>()
                / weight_sum
        }
    };
    if !(LIMITS.min_duration..=LIMITS.max_duration).contains(&duration) {
        return Err(GenerateError::DurationOutOfRange {
            value: duration,
            min: LIMITS.min_duration,
            max: LIMITS.max_duration,
        });
    }
    let points = point_count(duration, rate_hz);
    if points > LIMITS.max_points {
        return Err(GenerateError::TooManyPoints {
            points,
            max: LIMITS.max_points,
            duration,
            rate_hz,
        });
    }

    // boundary states
    let (q0, qd0) = match &request.start {
        Some(start) => (
            start.positions.clone(),
            start.velocities.clone().unwrap_or_else(|| vec![0.0; nv]),
        ),
        None => (database.rest_posture(), vec![0.0; nv]),
    };
    let qdf = request
        .end_velocities
        .clone()
        .unwrap_or_else(|| vec![0.0; nv]);

    // final posture: IK pulled toward the neighbours' weighted mean final posture
    let mut mean_final = vec![0.0; nv];
    for (&i, w) in selection.indices.iter().zip(&weights) {
        let samples = &primitives[i].trajectory().samples();
        for (j, m) in mean_final.iter_mut().enumerate() {
            *m += w / weight_sum * samples[(GRID_SAMPLES - 1, j)];
        }
    }
    // joints every selected primitive ends where it started (a human's waist, which the
    // recordings hold still; an evolved primitive may turn it on the way but keeps its human
    // ancestor's ends) stay where the motion starts: the neighbours resolved the final posture's
    // redundancy without them, so the IK does too
    let locked = held_still(database, &selection, nv);
    for (j, m) in mean_final.iter_mut().enumerate() {
        if locked[j] {
            *m = q0[j];
        }
    }
    model.clamp_to_limits(&mut mean_final);
    let qf = final_posture(
        model,
        data,
        &request.target,
        &mean_final,
        &locked,
        &selection,
        database,
    )?;
    Ok(Plan {
        selection,
        target: request.target,
        duration,
        rate_hz,
        q0,
        qd0,
        qf,
        qdf,
        preferred_final: mean_final,
    })
}

/// Per joint, whether every selected primitive ends it where it started ([`MOTIONLESS`]).
fn held_still(database: &Database, selection: &Selection, nv: usize) -> Vec<bool> {
    let primitives = database.primitives();
    (0..nv)
        .map(|j| {
            selection.indices.iter().all(|&i| {
                let path = primitives[i].trajectory().joint_path(j);
                (path[GRID_SAMPLES - 1] - path[0]).abs() <= MOTIONLESS
            })
        })
        .collect()
}

/// The posture the request's own end states point to: per joint, `q0 + T · (q̇0 + q̇f) / 2`, the
/// travel of a joint whose velocity changes evenly from its start velocity to its end velocity
/// in the duration (the start posture itself for a reach from rest to rest), clamped into the
/// position limits.
pub fn posture_the_end_states_point_to(model: &RobotModel, plan: &Plan) -> Vec<f64> {
    let mut posture: Vec<f64> = (0..plan.q0.len())
        .map(|j| plan.q0[j] + plan.duration * 0.5 * (plan.qd0[j] + plan.qdf[j]))
        .collect();
    model.clamp_to_limits(&mut posture);
    posture
}

/// The plan with a final posture on the start's side of the arm's redundancy, when the solve
/// cannot keep a motion under the velocity limits from the plan's (nor from its replannings with
/// the travel shortened, [`super::velocity::final_posture_within_speed`]): the IK to the same
/// target started from the start posture and pulled toward the posture the request's end states
/// point to ([`posture_the_end_states_point_to`]) instead of the neighbours' final postures, with
/// the joints the neighbours hold still held at their start as in [`plan`] (then, if that misses,
/// free). `None` when the IK misses the reach tolerance.
///
/// The neighbours' final postures, which the plan's IK starts from and is pulled toward, are one
/// of several on a redundant arm, and a person whose reaches were retargeted to another of them
/// starts far from it: on the Panda, joints 1 and 3 turned by about π and joint 2 mirrored place
/// the hand alike, and a start on the other side is more than `v_max · T` of joint 2 away from
/// the neighbours' end. The same target from the start's side is a short way off.
///
/// # Errors
/// `Internal` when a validated robot still breaks the IK.
pub fn final_posture_from_start(
    model: &RobotModel,
    data: &mut RobotData,
    database: &Database,
    plan: &Plan,
) -> Result<Option<Plan>, GenerateError> {
    let preferred = posture_the_end_states_point_to(model, plan);
    let held = held_still(database, &plan.selection, model.nv());
    let target = Vector3::new(plan.target[0], plan.target[1], plan.target[2]);
    let solve = |data: &mut RobotData, locked: &[bool]| {
        let mut options = IkOptions::new(plan.q0.clone());
        options.preferred = Some(preferred.clone());
        options.tolerance = IK_TOLERANCE;
        options.locked = locked.to_vec();
        robot::inverse_kinematics(model, data, &target, &options)
            .map_err(|e| GenerateError::internal("solving inverse kinematics", e))
    };
    let mut solution = solve(data, &held)?;
    if solution.residual > LIMITS.reach_tolerance && held.contains(&true) {
        solution = solve(data, &[])?;
    }
    if solution.residual > LIMITS.reach_tolerance {
        return Ok(None);
    }
    Ok(Some(Plan {
        qf: solution.q,
        ..plan.clone()
    }))
}

/// The plan with its final posture moved off the joint limits, when the solve cannot keep a
/// motion inside them from it: every joint that ends within `margin` of a limit is set `margin`
/// inside it and held there, and the IK places the other joints on the target again (started
/// from the plan's final posture, pulled toward the same posture as before). `None` when no joint
/// ends that close to a limit, or when the IK with those joints held misses the reach tolerance.
///
/// A final posture the IK left on a limit is where a reach that must arrive moving cannot end (its
/// last instant would come from outside the limit); a redundant arm reaches the same target with
/// that joint a little inside.
///
/// # Errors
/// `Internal` when a validated robot still breaks the IK.
pub fn final_posture_off_limits(
    model: &RobotModel,
    data: &mut RobotData,
    plan: &Plan,
    margin: f64,
) -> Result<Option<Plan>, GenerateError> {
    let (lower, upper) = (model.lower_limits(), model.upper_limits());
    let mut initial = plan.qf.clone();
    let mut held = vec![false; initial.len()];
    for (j, q) in initial.iter_mut().enumerate() {
        // a joint whose range is narrower than two margins is left where the IK put it
        if upper[j] - lower[j] <= 2.0 * margin {
            continue;
        }
        if *q > upper[j] - margin {
            *q = upper[j] - margin;
            held[j] = true;
        } else if *q < lower[j] + margin {
            *q = lower[j] + margin;
            held[j] = true;
        }
    }
    if !held.contains(&true) {
        return Ok(None);
    }
    let target = Vector3::new(plan.target[0], plan.target[1], plan.target[2]);
    let mut options = IkOptions::new(initial);
    options.preferred = Some(plan.preferred_final.clone());
    options.tolerance = IK_TOLERANCE;
    options.locked = held;
    let solution = robot::inverse_kinematics(model, data, &target, &options)
        .map_err(|e| GenerateError::internal("solving inverse kinematics", e))?;
    if solution.residual > LIMITS.reach_tolerance {
        return Ok(None);
    }
    Ok(Some(Plan {
        qf: solution.q,
        ..plan.clone()
    }))
}

/// IK to the target from and toward `preferred`, with the `locked` joints held at their
/// `preferred` value; when that misses, the same without locks, then from each neighbour's final
/// posture. Errors with the closest distance when nothing comes within the reach tolerance.
fn final_posture(
    model: &RobotModel,
    data: &mut RobotData,
    target: &[f64; 3],
    preferred: &[f64],
    locked: &[bool],
    selection: &Selection,
    database: &Database,
) -> Result<Vec<f64>, GenerateError> {
    let goal = Vector3::new(target[0], target[1], target[2]);
    let solve = |data: &mut RobotData, initial: &[f64], locked: &[bool]| {
        let mut options = IkOptions::new(initial.to_vec());
        options.preferred = Some(preferred.to_vec());
        options.tolerance = IK_TOLERANCE;
        options.locked = locked.to_vec();
        robot::inverse_kinematics(model, data, &goal, &options)
            .map_err(|e| GenerateError::internal("solving inverse kinematics", e))
    };
    let mut best = solve(data, preferred, locked)?;
    if best.residual > LIMITS.reach_tolerance && locked.contains(&true) {
        let free = solve(data, preferred, &[])?;
        if free.residual < best.residual {
            best = free;
        }
    }
    if best.residual > LIMITS.reach_tolerance {
        let primitives = database.primitives();
        for &i in &selection.indices {
            let samples = &primitives[i].trajectory().samples();
            let mut initial: Vec<f64> = samples.row(GRID_SAMPLES - 1).iter().copied().collect();
            model.clamp_to_limits(&mut initial);
            let candidate = solve(data, &initial, &[])?;
            if candidate.residual < best.residual {
                best = candidate;
            }
            if best.residual <= LIMITS.reach_tolerance {
                break;
            }
        }
    }
    if best.residual > LIMITS.reach_tolerance {
        return Err(GenerateError::Unreachable {
            target: *target,
            closest_distance: best.residual,
            tolerance: LIMITS.reach_tolerance,
        });
    }
    Ok(best.q)
}
