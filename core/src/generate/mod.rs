//! Online synthesis of one reach from the selected primitives (paper §III, eq. 5).
//!
//! One request names a target (metres, robot base frame) and optionally a duration, an output rate, a
//! start state and end velocities. [`generate`] answers with a joint trajectory in the layout of ROS
//! `trajectory_msgs/JointTrajectory` plus its quality measures, provenance and a support flag. It is a
//! pure function of the snapshot and the request: the same pair always gives the same bytes.
//!
//! # The method, step by step (decisions documented here are the contract)
//!
//! 1. **Validation.** Every number must be finite; vectors must have one value per joint; the duration,
//!    rate and point count must lie within [`LIMITS`]; start positions within the joint limits; start
//!    and end velocities within the joints' velocity limits (`±velocity_limit`, unbounded if the URDF
//!    gives none).
//! 2. **Selection** by the snapshot's structure ([`Database::select`]). Each selected primitive `i`
//!    gets the weight `w_i = 1 / (d_i + ε)` with `d_i` its condition's distance to the target and
//!    `ε =` [`WEIGHT_EPSILON`] (1 cm, so a target on a condition does not take all the weight).
//! 3. **Duration** when absent: the `w`-weighted mean of the selected primitives' durations.
//! 4. **Start** when absent: the database's rest posture ([`Database::rest_posture`]) at rest.
//!    End velocities default to zero.
//! 5. **Final posture** by damped-least-squares IK to the target, started from and pulled toward the
//!    `w`-weighted mean of the selected primitives' final postures (the humans' redundancy
//!    resolution). A joint that every selected primitive ends where it started (the human data's
//!    waist, which evolution may turn on the way but not at the ends) is locked at
//!    its start value, as the humans held it. If that does not converge, the same IK without
//!    locks, then each selected primitive's own final posture as a start (same pull, no locks), are
//!    tried, and the closest result is kept. A reach error above
//!    [`LIMITS`]`.reach_tolerance` (1 mm) is [`GenerateError::Unreachable`] with the closest distance.
//! 6. **Basis and boundary solve**: per joint, PCA of the selection with three components plus the
//!    offset, and the 4×4 boundary solve of eq. 5 (`motion::solve_boundary`, which fills a short basis
//!    with fixed quintic Hermite terms so the boundary conditions always hold exactly; the PCs used
//!    per joint are reported). Per joint, the solutions with 3, 2, 1 and 0 components are all
//!    exact; the one departing least from the selection's mean path is kept (ties keep more
//!    components), so a start or end the neighbours did not share is not met by amplifying
//!    ill-conditioned components into a wild motion.
//! 7. **Joint limits.** Every knot of the 101-sample motion and every output sample is checked
//!    against the joint limits. A joint whose path leaves them is re-solved more conservatively
//!    (eq. 5: one principal component fewer, down to none: mean + offset + Hermite correction; the
//!    conditioned mode: its components' variances scaled down, then none, then the quintic blend
//!    of its boundary conditions), which keeps its boundary conditions and only removes shape;
//!    joints are independent in eq. 5, so the others keep theirs. A joint that leaves its limits
//!    even then (the neighbours rest on a limit and the request starts or ends moving toward it)
//!    is solved again from its first attempt and **corrected** ([`limits`]): the smallest smooth
//!    change of its path (least jerk, then closest to the synthesis) with the same ends and end
//!    slopes that keeps every point of its spline a margin inside the limits
//!    ([`limits::LIMIT_MARGIN`], tapering to 0 at the ends); the motion's other joints are then
//!    held inside between the output samples too, and a joint whose derivatives still disagree
//!    with central differences takes the quintic blend of its boundary conditions.
//!    `provenance.limit_corrected_joints` names the corrected joints. When a final posture from
//!    step 5 rests on a limit (the IK's solution there, which a motion arriving with a velocity
//!    cannot reach from inside), the joints there are set [`limits::LIMIT_MARGIN`] inside and held
//!    while the IK places the others on the target again, and the solve is repeated. Only when
//!    none of this gives a motion inside the limits (a start on a limit moving out of it, or a
//!    target the arm reaches only on the limit) is the request refused with
//!    [`GenerateError::LeavesJointLimits`], naming the most conservative attempt's worst sample —
//!    never clamped, never silently wrong. A request answered inside the limits without these
//!    steps is answered exactly as without them.
//!
//!    **Velocity limits** are checked the same way on the whole spline ([`velocity`]: the exact
//!    peak of each joint's speed, so every output rate's samples are under it), and the position
//!    limits between the knots of every answer. A joint over its URDF velocity limit takes the
//!    same conservative attempts, then is corrected ([`velocity::slow_down`]: the least-jerk
//!    change with the same boundary conditions under [`velocity::VELOCITY_MARGIN`] of its limit
//!    and inside its position limits). When the final posture asks a joint to travel farther
//!    than it can in the duration, the final posture is replanned with that travel shortened
//!    ([`velocity::final_posture_within_speed`]); when that does not answer either (the
//!    neighbours end on another side of the arm's redundancy than the request starts, farther
//!    than the joints turn in the duration), the final posture is taken again by the IK from the
//!    start posture, pulled toward the posture the request's end states point to
//!    ([`plan::final_posture_from_start`]), and solved with the same steps. When nothing
//!    answers, the request is refused
//!    with [`GenerateError::ExceedsVelocityLimits`], naming the joint, its peak, its limit and
//!    the shortest duration that is answered ([`velocity::shortest_duration`]). Past the last
//!    conservative attempt, a joint whose derivatives disagree with central differences at
//!    100 Hz or whose accelerations are rougher than [`crate::motion::ROUGHNESS_BOUND`] takes
//!    the quintic blend of its boundary conditions.
//! 8. **Output**: the spline is sampled at `rate_hz` (default 100) from 0 to T, the last point
//!    exactly at T; `effort` is the recursive Newton–Euler inverse dynamics of exactly the returned
//!    samples; the torque cost is ½∫‖τ‖²dt over those samples by the trapezoid rule.
//! 9. **Support**: the target is *out of support* when it lies outside the bounding box of all the
//!    database's conditions grown by [`SUPPORT_MARGIN`] (5 cm) on every side, **or** farther than
//!    [`SUPPORT_RADIUS`] (10 cm) from the nearest condition (a hole inside the box). Either way the
//!    motion is still generated; the flag and the nearest distance tell the caller how much to trust it.
//! 10. **`optimize: true`**: the torque-aware correction ([`crate::correct::correct_in_band`]) starts
//!     at the synthesised motion and adds smooth corrections per joint that keep its boundary
//!     conditions, its fingertip held within `max_path_deviation_mm` (default
//!     [`default_optimize_band_mm`]: [`DEFAULT_OPTIMIZE_BAND_MM`] = 3.4 mm times the database's
//!     length scale, chord-removed RMS) of the synthesised motion's, its jerk and
//!     limit weights relative to the robot's torque ([`optimize::torque_scale`]); its result is
//!     returned when it is
//!     feasible, inside the band, no costlier and no rougher than the primitives
//!     ([`crate::motion::ROUGHNESS_BOUND`]), otherwise the synthesised motion is returned with
//!     `provenance.optimized = false` and `provenance.optimization_note` saying which of those
//!     failed.
//!
//! # The pipeline
//!
//! A request flows through one stage per file, each taking and returning values:
//! [`request`] (types, bounds, validation: step 1) → [`plan`] (selection, duration, boundary
//! states, final posture: steps 2–5) → [`basis`] (PCA of the selection: step 6) → [`solve`]
//! (boundary solve within the joint limits, with [`limits`]' correction: steps 6–7) → [`optimize`] (only with `optimize: true`:
//! step 10) → [`respond`] (output samples, effort, measures, provenance, support: steps 8–9).
//!
//! Cost: one IK solve, seven small PCAs (k×k Gram eigenproblems), seven 4×4 solves and one RNEA per
//! output sample; see `benches/README.md` for measured times.

pub mod basis;
mod error;
pub mod hand;
pub mod limits;
pub mod optimize;
pub mod plan;
pub mod request;
pub mod respond;
pub mod solve;
pub mod velocity;

pub use basis::ONLINE_COMPONENTS;
pub use error::GenerateError;
pub use plan::{Plan, WEIGHT_EPSILON, selection_weight};
pub use request::{
    DEFAULT_OPTIMIZE_BAND_MM, GenerateRequest, LIMITS, MAX_BAND_MM, RequestLimits, StartState,
    SynthesisMode, default_optimize_band_mm, point_count,
};
pub use respond::{
    CBOR_TAG_F64_LE, GenerateResponse, Measures, Points, PointsIter, Provenance, SUPPORT_MARGIN,
    SUPPORT_RADIUS, SnapshotRef, Support, TrajectoryPoint, support,
};
pub use solve::Synthesis;

use crate::database::Database;
use crate::robot::{RobotData, RobotModel};
use crate::snapshot::Snapshot;

/// Answers one request from one snapshot (a pure function of both).
///
/// # Errors
/// A [`GenerateError`] naming what is wrong with the request and what is allowed, or `Internal`
/// when a snapshot that passed validation still breaks a computation.
pub fn generate(
    snapshot: &Snapshot,
    request: &GenerateRequest,
) -> Result<GenerateResponse, GenerateError> {
    let model = snapshot.model().as_ref();
    let mut data = model.make_data();
    let synthesis = synthesize(model, &mut data, snapshot.database(), request)?;
    let reference = SnapshotRef {
        id: snapshot.id().to_string(),
        checksum: snapshot.checksum().to_string(),
    };
    respond::respond(model, &mut data, snapshot.database(), reference, synthesis)
}

/// The motion of one request on a robot and a database, before it is answered (no snapshot needed:
/// the leave-one-subject-out evaluation builds databases on the fly): request → plan → basis →
/// solve → optimize.
///
/// # Errors
/// As [`generate`].
pub fn synthesize(
    model: &RobotModel,
    data: &mut RobotData,
    database: &Database,
    request: &GenerateRequest,
) -> Result<Synthesis, GenerateError> {
    request::validate(model, request)?;
    let synthesis = match synthesize_within_limits(model, data, database, request) {
        Err(GenerateError::ExceedsVelocityLimits {
            joint,
            time,
            peak,
            limit,
            duration,
            shortest_duration: _,
        }) => {
            let shortest_duration = velocity::shortest_duration(duration, |longer| {
                let slower = GenerateRequest {
                    duration: Some(longer),
                    ..request.clone()
                };
                synthesize_within_limits(model, data, database, &slower).is_ok()
            });
            return Err(GenerateError::ExceedsVelocityLimits {
                joint,
                time,
                peak,
                limit,
                duration,
                shortest_duration,
            });
        }
        other => other?,
    };
    if request.optimize {
        let band_mm = request
            .max_path_deviation_mm
            .unwrap_or_else(|| default_optimize_band_mm(database));
        let scale = optimize::torque_scale(model, database);
        optimize::correct_on_scale(model, data, synthesis, band_mm, scale)
    } else {
        Ok(synthesis)
    }
}

/// The synthesis of a validated request inside the joint limits and under the velocity limits
/// (plan → basis → solve, with the final posture moved off a limit, shortened in its travel or
/// taken from the start's side of the arm when it must be), before `optimize`.
fn synthesize_within_limits(
    model: &RobotModel,
    data: &mut RobotData,
    database: &Database,
    request: &GenerateRequest,
) -> Result<Synthesis, GenerateError> {
    let plan = plan::plan(model, data, database, request)?;
    let basis = basis::fit(database, &plan.selection, request.synthesis)?;
    let hand = hand::ancestors_basis(database, &plan.selection, request.synthesis)?;
    let bases = Bases {
        motion: &basis,
        hand: hand.as_ref(),
    };
    match solve_plan(model, data, bases, &plan) {
        // no motion under the velocity limits to the neighbours' side of the arm's redundancy,
        // nor with its travel shortened: the same target from the start's side, when the arm
        // reaches it so (the refusal stays the plan's when that is refused too)
        Err(refusal @ GenerateError::ExceedsVelocityLimits { .. }) => {
            let Some(replanned) = plan::final_posture_from_start(model, data, database, &plan)?
            else {
                return Err(refusal);
            };
            solve_plan(model, data, bases, &replanned).map_err(|e| match e {
                GenerateError::ExceedsVelocityLimits { .. }
                | GenerateError::LeavesJointLimits { .. } => refusal,
                other => other,
            })
        }
        other => other,
    }
}

/// The selection's basis and, when it follows its ancestors' hand, theirs ([`hand`]).
#[derive(Clone, Copy)]
struct Bases<'b> {
    motion: &'b basis::Basis,
    hand: Option<&'b basis::Basis>,
}

/// The solve of one plan on the selection's basis, its fingertip then on the ancestors' hand
/// path when the selection follows it ([`hand::follow`]).
fn solve_one(
    model: &RobotModel,
    data: &mut RobotData,
    bases: Bases<'_>,
    plan: &Plan,
) -> Result<Synthesis, GenerateError> {
    let synthesis = solve::solve(model, bases.motion, plan)?;
    match bases.hand {
        Some(hand) => hand::follow(model, data, synthesis, hand, plan),
        None => Ok(synthesis),
    }
}

/// The solve of one plan, with its final posture moved off a limit or shortened in its travel
/// when the solve cannot answer from it.
fn solve_plan(
    model: &RobotModel,
    data: &mut RobotData,
    bases: Bases<'_>,
    plan: &Plan,
) -> Result<Synthesis, GenerateError> {
    let synthesis = match solve_one(model, data, bases, plan) {
        // a final posture on a limit can leave no motion inside it: the same target with the
        // joints that end there held a margin inside, when the arm reaches it so
        Err(refusal @ GenerateError::LeavesJointLimits { .. }) => {
            match plan::final_posture_off_limits(model, data, plan, limits::LIMIT_MARGIN)? {
                Some(replanned) => {
                    solve_one(model, data, bases, &replanned).map_err(|e| match e {
                        GenerateError::LeavesJointLimits { .. } => refusal,
                        other => other,
                    })?
                }
                None => return Err(refusal),
            }
        }
        // a final posture that a joint cannot reach in the duration under its velocity limit: the
        // same target with those joints' travel shortened and held, when the arm reaches it so
        Err(refusal @ GenerateError::ExceedsVelocityLimits { .. }) => {
            let mut answer = None;
            for share in velocity::TRAVEL_SHARES {
                let Some(replanned) =
                    velocity::final_posture_within_speed(model, data, plan, share)?
                else {
                    continue;
                };
                match solve_one(model, data, bases, &replanned) {
                    Ok(synthesis) => {
                        answer = Some(synthesis);
                        break;
                    }
                    Err(
                        GenerateError::ExceedsVelocityLimits { .. }
                        | GenerateError::LeavesJointLimits { .. },
                    ) => {}
                    Err(other) => return Err(other),
                }
            }
            answer.ok_or(refusal)?
        }
        other => other?,
    };
    Ok(synthesis)
}
