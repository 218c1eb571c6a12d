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
//!    resolution). A joint that no selected primitive moves (the human data's waist) is locked at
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
//!    against the joint limits. A joint whose path leaves them is re-solved with one principal
//!    component fewer (down to none: mean + offset + Hermite correction), which keeps its boundary
//!    conditions and only removes shape; joints are independent in eq. 5, so the others keep their
//!    three. If even zero components leave the limits, the request is refused with
//!    [`GenerateError::LeavesJointLimits`] — never clamped, never silently wrong.
//! 8. **Output**: the spline is sampled at `rate_hz` (default 100) from 0 to T, the last point
//!    exactly at T; `effort` is the recursive Newton–Euler inverse dynamics of exactly the returned
//!    samples; the torque cost is ½∫‖τ‖²dt over those samples by the trapezoid rule.
//! 9. **Support**: the target is *out of support* when it lies outside the bounding box of all the
//!    database's conditions grown by [`SUPPORT_MARGIN`] (5 cm) on every side, **or** farther than
//!    [`SUPPORT_RADIUS`] (10 cm) from the nearest condition (a hole inside the box). Either way the
//!    motion is still generated; the flag and the nearest distance tell the caller how much to trust it.
//! 10. **`optimize: true`**: the evolution's local optimiser ([`crate::evolve::optimize_motion`]) runs
//!     on a four-component basis of the same selection with the eq.-5 motion as its reference and
//!     start; its result is returned when it is feasible and no costlier than the eq.-5 motion,
//!     otherwise the eq.-5 motion is returned with `provenance.optimized = false` and
//!     `provenance.optimization_note` saying which of those failed.
//!
//! Cost: one IK solve, seven small PCAs (k×k Gram eigenproblems), seven 4×4 solves and one RNEA per
//! output sample; see `benches/README.md` for measured times.

mod error;

pub use error::GenerateError;

use std::sync::Arc;

use nalgebra::{DMatrix, Vector3};
use serde::{Deserialize, Serialize};

use crate::database::{Database, Selection};
use crate::motion::{
    self, GRID_SAMPLES, JointBasis, JointBoundary, MotionBasis, Prepared, Resampled, Trajectory,
    fit_motion_basis, solve_boundary_prepared,
};
use crate::robot::{self, IkOptions, RobotData, RobotModel};
use crate::snapshot::Snapshot;

/// The stated bounds of a request (also what the OpenAPI document and the error messages say).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RequestLimits {
    /// Shortest allowed duration, seconds.
    pub min_duration: f64,
    /// Longest allowed duration, seconds.
    pub max_duration: f64,
    /// Lowest allowed output rate, hertz.
    pub min_rate_hz: f64,
    /// Highest allowed output rate, hertz.
    pub max_rate_hz: f64,
    /// Output rate when the request gives none, hertz.
    pub default_rate_hz: f64,
    /// Most trajectory points one answer may hold.
    pub max_points: usize,
    /// Largest accepted reach error ‖FK(q(T)) − target‖ after IK, metres.
    pub reach_tolerance: f64,
}

/// The bounds every request is checked against.
pub const LIMITS: RequestLimits = RequestLimits {
    min_duration: 0.2,
    max_duration: 10.0,
    min_rate_hz: 1.0,
    max_rate_hz: 1000.0,
    default_rate_hz: 100.0,
    max_points: 10_001,
    reach_tolerance: 1e-3,
};

/// ε of the selection weights `1 / (d + ε)`, metres.
pub const WEIGHT_EPSILON: f64 = 0.01;
/// Growth of the conditions' bounding box on every side before a target counts as out of support, m.
pub const SUPPORT_MARGIN: f64 = 0.05;
/// Largest distance to the nearest condition still in support, metres.
pub const SUPPORT_RADIUS: f64 = 0.10;
/// Principal components per joint in the online model (eq. 5).
pub const ONLINE_COMPONENTS: usize = 3;
/// Principal components per joint for the optional optimisation (eq. 1).
pub const OPTIMIZE_COMPONENTS: usize = 4;
/// Slack on joint-limit checks of generated samples, rad (round-off only).
pub const LIMIT_SLACK: f64 = 1e-9;
/// IK convergence tolerance used for the final posture, metres (well inside the 1 mm reach bound, so
/// the robot's IK does not spend restarts polishing a posture that is already good).
const IK_TOLERANCE: f64 = 1e-6;

/// Largest excursion (rad or m) of a joint path that still counts as not moving; such a joint,
/// motionless in every selected primitive, is locked at its start value in the final-posture IK.
const MOTIONLESS: f64 = 1e-9;

/// A start state: positions and (optionally) velocities, one per joint in base-to-tip order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartState {
    /// Joint positions, rad.
    pub positions: Vec<f64>,
    /// Joint velocities, rad/s (zero when absent).
    pub velocities: Option<Vec<f64>>,
}

/// One generation request (the body of `POST /generate`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GenerateRequest {
    /// Reach target, metres, robot base frame.
    pub target: [f64; 3],
    /// Time horizon T, seconds; default: the distance-weighted mean of the selected primitives'.
    pub duration: Option<f64>,
    /// Output sampling rate, hertz; default [`LIMITS`]`.default_rate_hz`.
    pub rate_hz: Option<f64>,
    /// Start state; default: the database's rest posture at rest.
    pub start: Option<StartState>,
    /// Joint velocities at T, rad/s; default zero.
    pub end_velocities: Option<Vec<f64>>,
    /// Run the minimum-torque local optimiser on this one motion (a few milliseconds).
    #[serde(default)]
    pub optimize: bool,
}

impl GenerateRequest {
    /// A request with only a target; everything else takes its default.
    pub fn to_target(target: [f64; 3]) -> Self {
        GenerateRequest {
            target,
            duration: None,
            rate_hz: None,
            start: None,
            end_velocities: None,
            optimize: false,
        }
    }
}

/// Which snapshot answered.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SnapshotRef {
    /// Snapshot id.
    pub id: String,
    /// Snapshot checksum, `sha256:<hex>`.
    pub checksum: String,
}

/// One output sample (ROS `JointTrajectoryPoint`), borrowed from [`Points`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TrajectoryPoint<'a> {
    /// Time since the start of the motion, seconds.
    pub time_from_start: f64,
    /// Joint positions, rad.
    pub positions: &'a [f64],
    /// Joint velocities, rad/s.
    pub velocities: &'a [f64],
    /// Joint accelerations, rad/s².
    pub accelerations: &'a [f64],
    /// Joint torques by inverse dynamics of exactly this sample, N·m.
    pub effort: &'a [f64],
}

/// The samples of an answer, from t = 0 to t = T inclusive. Stored flat (one allocation per
/// quantity rather than four per sample, which measurably cost a tenth of a request); serialises
/// as the JSON array of [`TrajectoryPoint`] objects.
#[derive(Debug, Clone, PartialEq)]
pub struct Points {
    samples: Resampled,
    /// Sample-major like `samples`: sample `k`, joint `j` at `k · nv + j`.
    effort: Vec<f64>,
}

impl Points {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether there are no samples (never, for an answer).
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Sample `k`, if there is one.
    pub fn get(&self, k: usize) -> Option<TrajectoryPoint<'_>> {
        (k < self.len()).then(|| {
            let nv = self.samples.nv;
            TrajectoryPoint {
                time_from_start: self.samples.times[k],
                positions: self.samples.position(k),
                velocities: self.samples.velocity(k),
                accelerations: self.samples.acceleration(k),
                effort: &self.effort[k * nv..(k + 1) * nv],
            }
        })
    }

    /// The first sample (t = 0).
    pub fn first(&self) -> Option<TrajectoryPoint<'_>> {
        self.get(0)
    }

    /// The last sample (t = T).
    pub fn last(&self) -> Option<TrajectoryPoint<'_>> {
        self.len().checked_sub(1).and_then(|k| self.get(k))
    }

    /// The samples in time order.
    pub fn iter(&self) -> PointsIter<'_> {
        PointsIter {
            points: self,
            next: 0,
        }
    }

    /// Positions, velocities and accelerations of all samples, flat.
    pub fn samples(&self) -> &Resampled {
        &self.samples
    }

    /// Efforts of all samples, flat and sample-major (sample `k`, joint `j` at `k · nv + j`).
    pub fn effort(&self) -> &[f64] {
        &self.effort
    }
}

/// The samples of [`Points`] in time order.
#[derive(Debug, Clone)]
pub struct PointsIter<'a> {
    points: &'a Points,
    next: usize,
}

impl<'a> Iterator for PointsIter<'a> {
    type Item = TrajectoryPoint<'a>;
    fn next(&mut self) -> Option<TrajectoryPoint<'a>> {
        let point = self.points.get(self.next)?;
        self.next += 1;
        Some(point)
    }
    fn size_hint(&self) -> (usize, Option<usize>) {
        let left = self.points.len().saturating_sub(self.next);
        (left, Some(left))
    }
}

impl ExactSizeIterator for PointsIter<'_> {}

impl<'a> IntoIterator for &'a Points {
    type Item = TrajectoryPoint<'a>;
    type IntoIter = PointsIter<'a>;
    fn into_iter(self) -> PointsIter<'a> {
        self.iter()
    }
}

impl Serialize for Points {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_seq(self.iter())
    }
}

/// Quality measures of the returned motion.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Measures {
    /// ‖FK(q(T)) − target‖, metres.
    pub reach_error: f64,
    /// ½∫‖τ‖²dt over the output samples (trapezoid rule), N²·m²·s.
    pub torque_cost: f64,
    /// Largest |τ| per joint over the output samples, N·m.
    pub peak_effort: Vec<f64>,
    /// Whether any joint's peak |τ| exceeds its URDF effort limit.
    pub effort_limit_exceeded: bool,
    /// Names of the joints whose peak |τ| exceeds their effort limit.
    pub exceeded_joints: Vec<String>,
    /// ∫‖q⃛‖²dt of the spline, rad²/s⁵.
    pub squared_jerk_cost: f64,
    /// T, seconds.
    pub duration: f64,
}

/// Where the motion came from.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Provenance {
    /// The database structure, e.g. `general:6` or `clustered:3x2x1:3`.
    pub structure: String,
    /// Ids of the primitives selected, in selection order.
    pub primitives: Vec<String>,
    /// The grid cell, for clustered structures.
    pub cell: Option<[usize; 3]>,
    /// Principal components used per joint.
    pub pcs_used: Vec<usize>,
    /// Whether the returned motion is the local optimiser's.
    pub optimized: bool,
    /// When `optimize` was asked for but the eq.-5 motion is returned: why (absent otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub optimization_note: Option<String>,
}

/// How well the database covers the target.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Support {
    /// True when the target is outside the conditions' box grown by [`SUPPORT_MARGIN`], or farther
    /// than [`SUPPORT_RADIUS`] from the nearest condition.
    pub out_of_support: bool,
    /// Distance from the target to the nearest condition in the database, metres.
    pub nearest_condition_distance: f64,
}

/// The answer to one request.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GenerateResponse {
    /// The snapshot that answered.
    pub snapshot: SnapshotRef,
    /// Joint names, base to tip.
    pub joint_names: Vec<String>,
    /// The samples, from t = 0 to t = T inclusive.
    pub points: Points,
    /// Quality measures.
    pub measures: Measures,
    /// Provenance.
    pub provenance: Provenance,
    /// Support.
    pub support: Support,
}

/// The motion of one request before it is sampled for output.
#[derive(Debug, Clone)]
pub struct Synthesis {
    /// The motion on the 101-knot grid.
    pub trajectory: Trajectory,
    /// The primitives that informed it.
    pub selection: Selection,
    /// Principal components used per joint.
    pub pcs_used: Vec<usize>,
    /// Whether `trajectory` is the local optimiser's result.
    pub optimized: bool,
    /// Why the optimiser's result was not used, when it was asked for and not used.
    pub optimization_note: Option<String>,
    /// The output rate resolved from the request, hertz.
    pub rate_hz: f64,
    /// The target, metres.
    pub target: [f64; 3],
    /// The output samples (positions, velocities, accelerations at `rate_hz`).
    pub samples: Resampled,
}

/// Answers one request from one snapshot (a pure function of both).
///
/// # Errors
/// A [`GenerateError`] naming what is wrong with the request and what is allowed, or `Internal`
/// when a snapshot that passed validation still breaks a computation.
pub fn generate(
    snapshot: &Snapshot,
    request: &GenerateRequest,
) -> Result<GenerateResponse, GenerateError> {
    let model: &Arc<RobotModel> = &snapshot.model;
    let mut data = model.make_data();
    generate_with(snapshot, request, &mut data)
}

/// [`generate`] with caller-owned robot scratch (for callers that answer many requests per thread).
///
/// # Errors
/// As [`generate`].
pub fn generate_with(
    snapshot: &Snapshot,
    request: &GenerateRequest,
    data: &mut RobotData,
) -> Result<GenerateResponse, GenerateError> {
    let model = snapshot.model.as_ref();
    let database = &snapshot.database;
    let synthesis = synthesize(model, data, database, request)?;
    let mut response = respond(model, data, database, synthesis)?;
    response.snapshot = SnapshotRef {
        id: snapshot.id.clone(),
        checksum: snapshot.checksum.clone(),
    };
    Ok(response)
}

/// Synthesises the motion of one request on a robot and a database (no snapshot needed: the
/// leave-one-subject-out evaluation builds databases on the fly).
///
/// # Errors
/// As [`generate`].
pub fn synthesize(
    model: &RobotModel,
    data: &mut RobotData,
    database: &Database,
    request: &GenerateRequest,
) -> Result<Synthesis, GenerateError> {
    let nv = model.nv();
    validate_numbers(model, request)?;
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
        .map(|d| 1.0 / (d + WEIGHT_EPSILON))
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
                .map(|(&i, w)| w * primitives[i].trajectory.duration)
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
        let samples = &primitives[i].trajectory.samples;
        for (j, m) in mean_final.iter_mut().enumerate() {
            *m += w / weight_sum * samples[(GRID_SAMPLES - 1, j)];
        }
    }
    // joints no selected primitive moves (a human's waist, say) stay where the motion starts:
    // the neighbours resolved the redundancy without them, so the IK does too
    let locked: Vec<bool> = (0..nv)
        .map(|j| {
            selection.indices.iter().all(|&i| {
                let path = primitives[i].trajectory.joint_path(j);
                path.iter().all(|v| (v - path[0]).abs() <= MOTIONLESS)
            })
        })
        .collect();
    for (j, m) in mean_final.iter_mut().enumerate() {
        if locked[j] {
            *m = q0[j];
        }
    }
    clamp_to_limits(model, &mut mean_final);
    let qf = final_posture(
        model,
        data,
        &request.target,
        &mean_final,
        &locked,
        &selection,
        database,
    )?;

    // eq. 5 per joint, with the joint-limit fallback to fewer components
    let trajectories: Vec<&Trajectory> = selection
        .indices
        .iter()
        .map(|&i| &primitives[i].trajectory)
        .collect();
    let basis = fit_motion_basis(&trajectories, ONLINE_COMPONENTS)
        .map_err(|e| GenerateError::internal("fitting the principal components", e))?;
    let boundaries: Vec<JointBoundary> = (0..nv)
        .map(|j| JointBoundary {
            q0: q0[j],
            qf: qf[j],
            slope0: duration * qd0[j],
            slope1: duration * qdf[j],
        })
        .collect();
    let (trajectory, samples, pcs_used) =
        solve_within_limits(model, &basis, &boundaries, duration, rate_hz)?;

    let mut synthesis = Synthesis {
        trajectory,
        selection,
        pcs_used,
        optimized: false,
        optimization_note: None,
        rate_hz,
        target: request.target,
        samples,
    };
    if request.optimize {
        optimize_synthesis(model, data, database, &mut synthesis, &q0, &qf, &qd0, &qdf)?;
    }
    Ok(synthesis)
}

/// Number of output samples for T seconds at `rate_hz`: `t_k = k / rate` for `k = 0..=⌊T·rate⌋`,
/// then `T` itself, unless the last grid time is within a millionth of a period of `T` (then that
/// one becomes `T`) — the rule of [`Trajectory::output_times`].
pub fn point_count(duration: f64, rate_hz: f64) -> usize {
    let whole = (duration * rate_hz).floor();
    let gap = duration - whole / rate_hz;
    if gap <= 1e-6 / rate_hz && whole > 0.0 {
        whole as usize + 1
    } else {
        whole as usize + 2
    }
}

/// Checks finiteness, dimensions, ranges and limits of the request's own numbers.
fn validate_numbers(model: &RobotModel, request: &GenerateRequest) -> Result<(), GenerateError> {
    let nv = model.nv();
    for (i, &v) in request.target.iter().enumerate() {
        finite(&format!("target[{i}]"), v)?;
    }
    if let Some(t) = request.duration {
        finite("duration", t)?;
        if !(LIMITS.min_duration..=LIMITS.max_duration).contains(&t) {
            return Err(GenerateError::DurationOutOfRange {
                value: t,
                min: LIMITS.min_duration,
                max: LIMITS.max_duration,
            });
        }
    }
    if let Some(r) = request.rate_hz {
        finite("rate_hz", r)?;
        if !(LIMITS.min_rate_hz..=LIMITS.max_rate_hz).contains(&r) {
            return Err(GenerateError::RateOutOfRange {
                value: r,
                min: LIMITS.min_rate_hz,
                max: LIMITS.max_rate_hz,
            });
        }
    }
    let names = model.joint_names();
    let velocity_limits = model.velocity_limits();
    if let Some(start) = &request.start {
        vector("start.positions", &start.positions, nv)?;
        let (lower, upper) = (model.lower_limits(), model.upper_limits());
        for (j, &q) in start.positions.iter().enumerate() {
            if q < lower[j] || q > upper[j] {
                return Err(GenerateError::StartOutsideLimits {
                    joint: names[j].clone(),
                    value: q,
                    lower: lower[j],
                    upper: upper[j],
                });
            }
        }
        if let Some(v) = &start.velocities {
            vector("start.velocities", v, nv)?;
            for (j, &qd) in v.iter().enumerate() {
                if qd.abs() > velocity_limits[j] {
                    return Err(GenerateError::StartVelocityOutOfRange {
                        joint: names[j].clone(),
                        value: qd,
                        limit: velocity_limits[j],
                    });
                }
            }
        }
    }
    if let Some(v) = &request.end_velocities {
        vector("end_velocities", v, nv)?;
        for (j, &qd) in v.iter().enumerate() {
            if qd.abs() > velocity_limits[j] {
                return Err(GenerateError::EndVelocityOutOfRange {
                    joint: names[j].clone(),
                    value: qd,
                    limit: velocity_limits[j],
                });
            }
        }
    }
    Ok(())
}

fn finite(field: &str, value: f64) -> Result<(), GenerateError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(GenerateError::NonFinite {
            field: field.to_owned(),
            value,
        })
    }
}

fn vector(field: &str, values: &[f64], nv: usize) -> Result<(), GenerateError> {
    if values.len() != nv {
        return Err(GenerateError::Dimension {
            field: field.to_owned(),
            expected: nv,
            got: values.len(),
        });
    }
    for (i, &v) in values.iter().enumerate() {
        finite(&format!("{field}[{i}]"), v)?;
    }
    Ok(())
}

fn clamp_to_limits(model: &RobotModel, q: &mut [f64]) {
    let (lower, upper) = (model.lower_limits(), model.upper_limits());
    for (j, v) in q.iter_mut().enumerate() {
        *v = v.clamp(lower[j], upper[j]);
    }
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
            let samples = &primitives[i].trajectory.samples;
            let mut initial: Vec<f64> = samples.row(GRID_SAMPLES - 1).iter().copied().collect();
            clamp_to_limits(model, &mut initial);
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

/// Worst limit violation of one joint over knots and output samples: (excess, time, value).
fn worst_violation(
    lower: f64,
    upper: f64,
    values: impl Iterator<Item = (f64, f64)>,
) -> Option<(f64, f64, f64)> {
    let mut worst: Option<(f64, f64, f64)> = None;
    for (t, q) in values {
        let excess = (lower - q).max(q - upper);
        if excess > LIMIT_SLACK && worst.is_none_or(|w| excess > w.0) {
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

/// The eq.-5 solve of every joint, re-solving any joint that leaves its limits with fewer components.
fn solve_within_limits(
    model: &RobotModel,
    basis: &MotionBasis,
    boundaries: &[JointBoundary],
    duration: f64,
    rate_hz: f64,
) -> Result<(Trajectory, Resampled, Vec<usize>), GenerateError> {
    let nv = model.nv();
    let (lower, upper) = (model.lower_limits(), model.upper_limits());
    let mut asked = vec![ONLINE_COMPONENTS; nv];
    let mut pcs_used = vec![0; nv];
    let mut samples = DMatrix::<f64>::zeros(GRID_SAMPLES, nv);
    let mut dirty = vec![true; nv];
    let mut candidate = vec![0.0; GRID_SAMPLES];
    loop {
        for j in 0..nv {
            if dirty[j] {
                let mut column = samples.column_mut(j);
                let out = column.as_mut_slice();
                pcs_used[j] = solve_joint(
                    &basis.joints[j],
                    asked[j],
                    &boundaries[j],
                    out,
                    &mut candidate,
                )?;
                dirty[j] = false;
            }
        }
        let trajectory = Trajectory::new(duration, samples.clone())
            .map_err(|e| GenerateError::internal("building the trajectory", e))?;
        let resampled = trajectory
            .resample(rate_hz)
            .map_err(|e| GenerateError::internal("sampling the trajectory", e))?;
        let mut refused = None;
        for j in 0..nv {
            // the common case in one branch-free pass: the whole path inside the limits
            let column = samples.column(j);
            let (low, high) = column
                .iter()
                .chain(resampled.positions.iter().skip(j).step_by(nv))
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &q| {
                    (lo.min(q), hi.max(q))
                });
            if low >= lower[j] - LIMIT_SLACK && high <= upper[j] + LIMIT_SLACK {
                continue;
            }
            let knots = (0..GRID_SAMPLES).map(|k| {
                (
                    duration * k as f64 / (GRID_SAMPLES - 1) as f64,
                    samples[(k, j)],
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
                if pcs_used[j] == 0 {
                    refused.get_or_insert(GenerateError::LeavesJointLimits {
                        joint: model.joint_names()[j].clone(),
                        time,
                        value,
                        lower: lower[j],
                        upper: upper[j],
                    });
                } else {
                    asked[j] = pcs_used[j] - 1;
                    dirty[j] = true;
                }
            }
        }
        if let Some(error) = refused {
            return Err(error);
        }
        if !dirty.iter().any(|&d| d) {
            return Ok((trajectory, resampled, pcs_used));
        }
    }
}

/// Replaces the eq.-5 motion by the local optimiser's when that is feasible and no costlier.
#[expect(
    clippy::too_many_arguments,
    reason = "the boundary state is four vectors"
)]
fn optimize_synthesis(
    model: &RobotModel,
    data: &mut RobotData,
    database: &Database,
    synthesis: &mut Synthesis,
    q0: &[f64],
    qf: &[f64],
    qd0: &[f64],
    qdf: &[f64],
) -> Result<(), GenerateError> {
    let primitives = database.primitives();
    let trajectories: Vec<&Trajectory> = synthesis
        .selection
        .indices
        .iter()
        .map(|&i| &primitives[i].trajectory)
        .collect();
    let basis = fit_motion_basis(&trajectories, OPTIMIZE_COMPONENTS)
        .map_err(|e| GenerateError::internal("fitting the optimisation basis", e))?;
    let boundary = motion::Boundary {
        q0: q0.to_vec(),
        qf: qf.to_vec(),
        qd0: qd0.to_vec(),
        qdf: qdf.to_vec(),
    };
    let reference = &synthesis.trajectory.samples;
    let eq5_cost = crate::database::torque_cost(model, data, &synthesis.trajectory)
        .map_err(|e| GenerateError::internal("costing the eq.-5 motion", e))?;
    let optimum = crate::evolve::optimize_motion(
        model,
        data,
        &basis,
        &boundary,
        synthesis.trajectory.duration,
        reference,
        &crate::evolve::OptimizerOptions::default(),
    )
    .map_err(|e| GenerateError::internal("optimising the motion", e))?;
    if !optimum.feasible {
        synthesis.optimization_note = Some(
            "the optimiser found no motion that meets the boundary conditions within the joint \
             limits; the eq.-5 motion is returned"
                .to_owned(),
        );
        return Ok(());
    }
    if optimum.cost > eq5_cost {
        synthesis.optimization_note = Some(format!(
            "the optimised motion costs more ({:.4} N²·m²·s) than the eq.-5 motion ({eq5_cost:.4}); \
             the eq.-5 motion is returned",
            optimum.cost
        ));
        return Ok(());
    }
    let resampled = optimum
        .trajectory
        .resample(synthesis.rate_hz)
        .map_err(|e| GenerateError::internal("sampling the optimised trajectory", e))?;
    // the optimiser bounds z by the limits at the knots; the output samples are checked here too
    let (lower, upper) = (model.lower_limits(), model.upper_limits());
    for q in resampled.positions.chunks_exact(resampled.nv) {
        for j in 0..q.len() {
            if q[j] < lower[j] - LIMIT_SLACK || q[j] > upper[j] + LIMIT_SLACK {
                synthesis.optimization_note = Some(format!(
                    "the optimised motion leaves the limits of joint {} between knots at {} Hz; \
                     the eq.-5 motion is returned",
                    model.joint_names()[j],
                    synthesis.rate_hz
                ));
                return Ok(());
            }
        }
    }
    synthesis.trajectory = optimum.trajectory;
    synthesis.samples = resampled;
    synthesis.pcs_used = optimum.pcs_used;
    synthesis.optimized = true;
    Ok(())
}

/// Builds the answer (without the snapshot reference) from a synthesis: effort, measures, support.
fn respond(
    model: &RobotModel,
    data: &mut RobotData,
    database: &Database,
    synthesis: Synthesis,
) -> Result<GenerateResponse, GenerateError> {
    let nv = model.nv();
    let support = support(database, &synthesis.target);
    let squared_jerk_cost = synthesis.trajectory.squared_jerk_cost();
    let duration = synthesis.trajectory.duration;
    let samples = synthesis.samples;
    let count = samples.len();
    // inverse dynamics of exactly the returned samples, four per pass (bitwise `rnea` per sample)
    let mut effort = vec![0.0; count * nv];
    robot::rnea_many(
        model,
        data,
        &samples.positions,
        &samples.velocities,
        &samples.accelerations,
        &mut effort,
    )
    .map_err(|e| GenerateError::internal("computing inverse dynamics", e))?;
    let mut peak_effort = vec![0.0_f64; nv];
    // ½∫‖τ‖²dt by the trapezoid rule over exactly the returned samples
    let mut torque_cost = 0.0;
    let mut previous: Option<(f64, f64)> = None;
    for (&time, tau) in samples.times.iter().zip(effort.chunks_exact(nv)) {
        let squared: f64 = tau.iter().map(|t| t * t).sum();
        if let Some((t_prev, s_prev)) = previous {
            torque_cost += 0.25 * (time - t_prev) * (s_prev + squared);
        }
        previous = Some((time, squared));
        for (p, t) in peak_effort.iter_mut().zip(tau) {
            *p = p.max(t.abs());
        }
    }
    let last = count
        .checked_sub(1)
        .expect("a motion has at least two samples");
    let tip = robot::tip_position(model, data, samples.position(last))
        .map_err(|e| GenerateError::internal("computing the reach error", e))?;
    let points = Points { samples, effort };
    let target = Vector3::new(
        synthesis.target[0],
        synthesis.target[1],
        synthesis.target[2],
    );
    let reach_error = (tip - target).norm();
    let exceeded_joints: Vec<String> = model
        .joint_names()
        .iter()
        .zip(model.effort_limits())
        .zip(&peak_effort)
        .filter(|((_, limit), peak)| *peak > *limit)
        .map(|((name, _), _)| name.clone())
        .collect();
    let primitives = database.primitives();
    Ok(GenerateResponse {
        snapshot: SnapshotRef {
            id: String::new(),
            checksum: String::new(),
        },
        joint_names: model.joint_names().to_vec(),
        points,
        measures: Measures {
            reach_error,
            torque_cost,
            peak_effort,
            effort_limit_exceeded: !exceeded_joints.is_empty(),
            exceeded_joints,
            squared_jerk_cost,
            duration,
        },
        provenance: Provenance {
            structure: database.spec().to_string(),
            primitives: synthesis
                .selection
                .indices
                .iter()
                .map(|&i| primitives[i].id.clone())
                .collect(),
            cell: synthesis.selection.cell,
            pcs_used: synthesis.pcs_used,
            optimized: synthesis.optimized,
            optimization_note: synthesis.optimization_note,
        },
        support,
    })
}

/// The support flag of a target against all of the database's conditions.
pub fn support(database: &Database, target: &[f64; 3]) -> Support {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    let mut nearest = f64::INFINITY;
    for p in database.primitives() {
        let c = &p.condition;
        let mut d2 = 0.0;
        for a in 0..3 {
            lo[a] = lo[a].min(c[a]);
            hi[a] = hi[a].max(c[a]);
            d2 += (c[a] - target[a]).powi(2);
        }
        nearest = nearest.min(d2.sqrt());
    }
    let outside_box =
        (0..3).any(|a| target[a] < lo[a] - SUPPORT_MARGIN || target[a] > hi[a] + SUPPORT_MARGIN);
    Support {
        out_of_support: outside_box || nearest > SUPPORT_RADIUS,
        nearest_condition_distance: nearest,
    }
}
