//! Stage 4b, the hand from the ancestors: for a selection of primitives evolved with
//! [`Origin::Evolved::hand_from_ancestor`](crate::database::Origin::Evolved) (`evomotion evolve
//! --operator redundancy`), the answer's fingertip follows the path that the selection's
//! **ancestors** synthesise (their hand motions, [`crate::database::Primitive::hand_source`]: the
//! human demonstrations, or the primitives of another operator's evolution that the offspring
//! were evolved from, blended toward the people by `--hand-blend`), and its arm the redundancy of
//! the evolved primitives.
//!
//! Why: an offspring that changes its arm's redundancy within a narrow band of its ancestor's
//! hand saves torque (a request's correction at a 1 mm band: about a fifth of a primitive's), but
//! neighbours that each turn the redundancy their own way do not blend into a motion on any of
//! their hand paths, so the blend's hand leaves the people's. Here the blend keeps the arm's
//! choice and gives the hand back: the same plan (selection, start, final posture, duration) is
//! solved on the ancestors' basis, and each knot of the evolved synthesis is moved by the least
//! joint change that puts its fingertip on that path ([`onto_path`]). The ends are the plan's in
//! both and the change keeps their values and slopes, so the boundary conditions hold; the result
//! is checked for the joint and velocity limits on the whole spline and the smoothness promises.
//! The path is the ancestors' first attempt's (no limit ladder); when the motion that follows it
//! fails a check, the path of the ancestors' own motion (the human database's answer, which the
//! ladder kept inside the limits and smooth) is tried, and when that fails too the ancestors' own
//! motion is answered. A plain answer so made costs about
//! 3.4× one of the evolved database alone (benches/README.md).

use nalgebra::{Matrix3, Vector3};

use super::GenerateError;
use super::basis::{self, Basis};
use super::request::SynthesisMode;
use super::solve::{self, Synthesis};
use super::velocity;
use super::{limits, plan::Plan};
use crate::database::{Database, Selection};
use crate::motion::{GRID_SAMPLES, Trajectory, enforce_boundary};
use crate::robot::fingertip::fingertip_path;
use crate::robot::{LIMIT_TOLERANCE, RobotData, RobotModel, frame_position, tip_jacobian};

/// Gauss–Newton steps per knot at most; from the previous knot's change one or two reach
/// `KNOT_TOLERANCE_M`.
const MAX_STEPS: usize = 8;
/// A knot is on the path when its fingertip is this close, m: a change left short of it is
/// noise at the knots, which the smoothness checks see (at 1e-6 m most answers failed them).
const KNOT_TOLERANCE_M: f64 = 1e-9;
/// The largest fingertip miss a followed motion may keep at a knot, m (a knot that the steps
/// cannot bring closer is near a singular posture: the ancestors' motion is answered then).
const KNOT_MISS_M: f64 = 1e-7;
/// Damping of the least-squares steps, m²: it only keeps a singular posture's step finite (the
/// fingertip Jacobian's `J Jᵀ` of a reach is about 1e-3 to 1 m²; the damped fixed point misses
/// the path by `μ (J Jᵀ)⁻¹ J Δ`, far below [`KNOT_TOLERANCE_M`]).
const STEP_DAMPING: f64 = 1e-12;

/// The basis of the selection's hand motions ([`crate::database::Primitive::hand_source`]) when
/// at least one selected primitive follows its ancestor's hand; `None` otherwise (the synthesis
/// is answered as it is).
///
/// # Errors
/// `Internal` when a validated database still breaks the decomposition.
pub fn ancestors_basis(
    database: &Database,
    selection: &Selection,
    mode: SynthesisMode,
) -> Result<Option<Basis>, GenerateError> {
    let primitives = database.primitives();
    let selected = || selection.indices.iter().map(|&i| &primitives[i]);
    if !selected().any(|p| p.follows_ancestor_hand()) {
        return Ok(None);
    }
    let motions: Vec<&Trajectory> = selected().map(|p| p.hand_source()).collect();
    basis::fit_trajectories(&motions, mode).map(Some)
}

/// `synthesis` with its fingertip on the hand path of `plan` solved on `hand` (the ancestors'
/// basis), as the module docs say. The path is first the ancestors' first attempt's; when the
/// motion that follows it fails a check, the path of the ancestors' own motion (solved within
/// the limits and the smoothness promises: the human database's answer) is tried. When that
/// fails too, the ancestors' own motion is answered, and when that is refused, `synthesis` as it
/// is; `hand_note` says which and why (for an answer on the second path too).
///
/// # Errors
/// `Internal` when a validated robot or basis still breaks a computation.
pub fn follow(
    model: &RobotModel,
    data: &mut RobotData,
    mut synthesis: Synthesis,
    hand: &Basis,
    plan: &Plan,
) -> Result<Synthesis, GenerateError> {
    let first = solve::first_attempt(hand, plan)?;
    let refused = match follow_path(model, data, &synthesis, &first)? {
        Ok(followed) => return Ok(followed.into_answer(synthesis)),
        Err(refused) => refused,
    };
    // the ancestors' own motion to the target, inside the limits and smooth as every answer is
    match solve::solve(model, hand, plan) {
        Ok(ancestors) => {
            // when its ladder made it another motion (a joint kept inside its limits, a fast
            // reach smoothed), its hand path may be followed where the first attempt's was not
            if ancestors.trajectory.samples() != first.samples()
                && let Ok(followed) = follow_path(model, data, &synthesis, &ancestors.trajectory)?
            {
                let mut answer = followed.into_answer(synthesis);
                answer.hand_note = Some(format!(
                    "on the ancestors' first attempt, {refused}; the answer follows the hand path \
                     of their own motion (their database's answer, kept inside the limits and \
                     smooth by its ladder)"
                ));
                return Ok(answer);
            }
            Ok(Synthesis {
                hand_note: Some(format!("{refused}; the ancestors' own motion is returned")),
                ..ancestors
            })
        }
        Err(
            e @ (GenerateError::LeavesJointLimits { .. }
            | GenerateError::ExceedsVelocityLimits { .. }),
        ) => {
            synthesis.hand_note = Some(format!(
                "{refused}, and the ancestors' own motion is refused ({e}); the evolved synthesis \
                 is returned with its own hand path"
            ));
            Ok(synthesis)
        }
        Err(e) => Err(e),
    }
}

/// A motion on a hand path, checked and sampled for output.
struct Followed {
    trajectory: Trajectory,
    samples: crate::motion::Resampled,
}

impl Followed {
    /// `synthesis` answered with this motion.
    fn into_answer(self, synthesis: Synthesis) -> Synthesis {
        Synthesis {
            trajectory: self.trajectory,
            samples: self.samples,
            hand_from_ancestors: true,
            ..synthesis
        }
    }
}

/// `synthesis` moved onto the fingertip path of `source` ([`onto_path`]) and checked for the
/// limits on the whole spline and the smoothness promises: `Ok` the followed motion, `Err` why it
/// is refused.
fn follow_path(
    model: &RobotModel,
    data: &mut RobotData,
    synthesis: &Synthesis,
    source: &Trajectory,
) -> Result<Result<Followed, &'static str>, GenerateError> {
    let path = fingertip_path(model, data, source.samples())
        .map_err(|e| GenerateError::internal("the ancestors' hand path", e))?;
    let Some(followed) = onto_path(model, data, &synthesis.trajectory, &path)? else {
        return Ok(Err(
            "a knot of the evolved motion could not be put on the ancestors' hand path",
        ));
    };
    let (resampled, curvatures) = followed
        .resample_with_curvatures(synthesis.rate_hz)
        .map_err(|e| GenerateError::internal("sampling the followed motion", e))?;
    if !inside_limits(model, &followed, &resampled, &curvatures) {
        return Ok(Err(
            "the evolved motion on the ancestors' hand path leaves a joint or velocity limit",
        ));
    }
    if !solve::keeps_smoothness_promises(&followed, &resampled, synthesis.rate_hz)? {
        return Ok(Err(
            "the evolved motion on the ancestors' hand path is rougher than the primitives",
        ));
    }
    Ok(Ok(Followed {
        trajectory: followed,
        samples: resampled,
    }))
}

/// `motion` with every inner knot moved by the least joint change that puts its fingertip on
/// `path` (`GRID_SAMPLES` points, m); the first and last knots and the slopes there as they are.
/// `None` when a knot stays more than 0.1 µm off the path (near a singular posture).
///
/// Each knot's change `Δ` solves `min ‖Δ‖` with `x(q + Δ) = p`: Gauss–Newton steps on the whole
/// change, `Δ ← Jᵀ(J Jᵀ + μ)⁻¹ (p − x(q + Δ) + J Δ)` with `J` at `q + Δ`, whose fixed point has
/// the fingertip on the path and `Δ` in the row space of `J` (no motion in the arm's null space
/// beyond what the hand needs). They start from the previous knot's change, one or two steps
/// from the fixed point.
///
/// # Errors
/// `Internal` for a posture the kinematics refuses (not finite).
pub fn onto_path(
    model: &RobotModel,
    data: &mut RobotData,
    motion: &Trajectory,
    path: &[Vector3<f64>],
) -> Result<Option<Trajectory>, GenerateError> {
    let nv = motion.nv();
    let mut samples = motion.samples().clone();
    let mut change = vec![0.0; nv];
    let mut q = vec![0.0; nv];
    let mut columns = vec![Vector3::zeros(); nv];
    let tip = model.tip_frame();
    let kinematics = |e| GenerateError::internal("the fingertip's Jacobian", e);
    for (k, target) in path.iter().enumerate().take(GRID_SAMPLES - 1).skip(1) {
        let mut miss = f64::INFINITY;
        for step in 0..=MAX_STEPS {
            for j in 0..nv {
                q[j] = samples[(k, j)] + change[j];
            }
            let jacobian = tip_jacobian(model, data, &q).map_err(kinematics)?;
            for (c, column) in columns.iter_mut().enumerate() {
                *column = Vector3::new(jacobian[(0, c)], jacobian[(1, c)], jacobian[(2, c)]);
            }
            let error = target - frame_position(model, data, tip);
            miss = error.norm();
            // at least one step from the previous knot's change (its part in this knot's null
            // space goes), then until the fingertip is on the path
            if (step > 0 && miss <= KNOT_TOLERANCE_M) || step == MAX_STEPS {
                break;
            }
            let normal = columns
                .iter()
                .fold(Matrix3::identity() * STEP_DAMPING, |n, c| {
                    n + c * c.transpose()
                });
            let Some(inverse) = normal.try_inverse() else {
                return Ok(None);
            };
            let moved = columns
                .iter()
                .zip(&change)
                .fold(error, |r, (c, d)| r + c * *d);
            let y = inverse * moved;
            for (d, c) in change.iter_mut().zip(&columns) {
                *d = c.dot(&y);
            }
        }
        // a NaN miss is a miss too
        if miss.is_nan() || miss > KNOT_MISS_M {
            return Ok(None);
        }
        for j in 0..nv {
            samples[(k, j)] = q[j];
        }
    }
    // the change's four boundary functionals (the ends' values and slopes on the spline) to zero,
    // so that the followed motion starts and ends with the motion's velocities exactly (a
    // quintic Hermite term per functional: the fingertip moves off the path by micrometres)
    let mut delta = vec![0.0; GRID_SAMPLES];
    for j in 0..nv {
        let original = motion.samples().column(j);
        for (k, d) in delta.iter_mut().enumerate() {
            *d = samples[(k, j)] - original[k];
        }
        enforce_boundary(&mut delta, [0.0; 4]);
        for (k, d) in delta.iter().enumerate() {
            samples[(k, j)] = original[k] + d;
        }
    }
    Trajectory::new(motion.duration(), samples)
        .map(Some)
        .map_err(|e| GenerateError::internal("building the followed motion", e))
}

/// Whether every joint of `trajectory` is inside its position limits at the knots, at the output
/// samples and on the whole spline between them, and under its velocity limit on the whole
/// spline (`curvatures` as [`Trajectory::resample_with_curvatures`] gives them).
fn inside_limits(
    model: &RobotModel,
    trajectory: &Trajectory,
    resampled: &crate::motion::Resampled,
    curvatures: &nalgebra::DMatrix<f64>,
) -> bool {
    let (lower, upper) = (model.lower_limits(), model.upper_limits());
    let velocity_limits = model.velocity_limits();
    let nv = trajectory.nv();
    (0..nv).all(|j| {
        let path = trajectory.joint_path(j);
        let inside = |q: &f64| *q >= lower[j] - LIMIT_TOLERANCE && *q <= upper[j] + LIMIT_TOLERANCE;
        if !path.iter().all(inside) || !resampled.positions.iter().skip(j).step_by(nv).all(inside) {
            return false;
        }
        let whole = velocity::whole_spline(
            path,
            curvatures.column(j).as_slice(),
            trajectory.duration(),
            lower[j],
            upper[j],
        );
        if whole.near_limits && limits::worst_between_knots(path, lower[j], upper[j]).is_some() {
            return false;
        }
        whole.peak_velocity <= velocity_limits[j] + LIMIT_TOLERANCE
    })
}
