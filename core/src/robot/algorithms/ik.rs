//! Inverse kinematics of the tip position: damped least squares (Levenberg–Marquardt step control)
//! within joint limits, with a null-space pull toward a preferred posture.
//!
//! Each iteration solves `Δq = Jᵀ(JJᵀ + λ²I)⁻¹ e + (I − J⁺J)·k(q_pref − q)` with the 3×n position
//! Jacobian `J`, error `e = target − p(q)`, gain `k`; joints at a limit that the step would push
//! further are frozen (their columns dropped) and the step recomputed; the result is clamped into
//! the limits. A step is kept only if it lowers the residual (otherwise λ grows and, if needed, the
//! posture term is dropped); λ shrinks after success. The best posture seen is returned, so an
//! unreachable target gives the closest posture found and its residual.

use crate::robot::data::RobotData;
use crate::robot::error::{RobotError, check_vec};
use crate::robot::model::RobotModel;
use nalgebra::{Matrix3, Matrix3xX, Vector3};

use super::kinematics::{fk_unchecked, frame_jacobian, frame_position};

/// Options of [`inverse_kinematics`].
#[derive(Clone, Debug, PartialEq)]
pub struct IkOptions {
    /// Starting posture (length `nv`; clamped into the limits).
    pub initial: Vec<f64>,
    /// Posture the null-space term pulls toward (length `nv`), if any.
    pub preferred: Option<Vec<f64>>,
    /// Gain `k ≥ 0` of the null-space pull (1/iteration).
    pub posture_gain: f64,
    /// Initial damping `λ ≥ 0` (m); adapted during the iteration.
    pub damping: f64,
    /// Iteration limit.
    pub max_iterations: usize,
    /// Residual at which to stop (m, > 0).
    pub tolerance: f64,
    /// Joints held at their `initial` value (clamped into the limits) through every step and
    /// restart; empty (the default) or length `nv`.
    pub locked: Vec<bool>,
}

impl IkOptions {
    /// Defaults: no preferred posture, gain 0.2, damping 1e-3, 200 iterations, tolerance 1e-9 m.
    pub fn new(initial: Vec<f64>) -> IkOptions {
        IkOptions {
            initial,
            preferred: None,
            posture_gain: 0.2,
            damping: 1e-3,
            max_iterations: 200,
            tolerance: 1e-9,
            locked: Vec::new(),
        }
    }
    /// The same options with a preferred posture.
    pub fn with_preferred(mut self, preferred: Vec<f64>) -> IkOptions {
        self.preferred = Some(preferred);
        self
    }
}

/// Result of [`inverse_kinematics`].
#[derive(Clone, Debug, PartialEq)]
pub struct IkSolution {
    /// The posture (within the joint limits).
    pub q: Vec<f64>,
    /// `‖p_tip(q) − target‖` (m).
    pub residual: f64,
    /// Iterations used.
    pub iterations: usize,
    /// Whether `residual ≤ tolerance`.
    pub converged: bool,
}

const LAMBDA_MIN: f64 = 1e-9;
const LAMBDA_MAX: f64 = 1e3;

/// Damped-least-squares IK to a 3-D tip position in the base frame, within joint limits, with a
/// null-space pull toward `options.preferred`.
///
/// # Errors
/// [`RobotError`] for a non-finite target, bad `initial`/`preferred` vectors or out-of-range options;
/// an unreachable target is not an error (see [`IkSolution::converged`]).
pub fn inverse_kinematics(
    model: &RobotModel,
    data: &mut RobotData,
    target: &Vector3<f64>,
    options: &IkOptions,
) -> Result<IkSolution, RobotError> {
    let n = model.nv();
    check_vec("target", target.as_slice(), 3)?;
    check_vec("initial", &options.initial, n)?;
    if let Some(p) = &options.preferred {
        check_vec("preferred", p, n)?;
    }
    if !options.locked.is_empty() && options.locked.len() != n {
        return Err(RobotError::Dimension {
            name: "locked",
            expected: n,
            got: options.locked.len(),
        });
    }
    for (name, value) in [
        ("posture_gain", options.posture_gain),
        ("damping", options.damping),
    ] {
        if !(value.is_finite() && value >= 0.0) {
            return Err(RobotError::InvalidOption {
                name,
                value,
                reason: "must be finite and non-negative",
            });
        }
    }
    if !(options.tolerance.is_finite() && options.tolerance > 0.0) {
        return Err(RobotError::InvalidOption {
            name: "tolerance",
            value: options.tolerance,
            reason: "must be finite and positive",
        });
    }

    let mut w = std::mem::take(&mut data.ik);
    w.q.copy_from_slice(&options.initial);
    model.clamp_to_limits(&mut w.q);
    let mut iterations = 0;
    let mut best_residual = f64::INFINITY;
    let mut previous = f64::NAN;
    let mut repeats = 0;
    for attempt in 0..=RESTARTS {
        if attempt > 0 {
            restart_posture(model, options, attempt, &mut w.q);
            // locked joints keep their (clamped) initial value in every start
            for (j, &locked) in options.locked.iter().enumerate() {
                if locked {
                    w.q[j] = options.initial[j].clamp(model.lower[j], model.upper[j]);
                }
            }
        }
        let (residual, used) = descend(model, data, target, options, &mut w);
        iterations += used;
        if residual < best_residual {
            best_residual = residual;
            w.best.copy_from_slice(&w.q);
        }
        // converged, or three starts in a row ending at the same residual: out of reach
        if (residual - previous).abs() <= 1e-9 * (1.0 + residual) {
            repeats += 1;
        } else {
            repeats = 0;
        }
        if best_residual <= options.tolerance || repeats >= 3 {
            break;
        }
        previous = residual;
    }
    let solution = IkSolution {
        q: w.best.clone(),
        residual: best_residual,
        iterations,
        converged: best_residual <= options.tolerance,
    };
    data.ik = w;
    Ok(solution)
}

/// Scratch of [`inverse_kinematics`], kept in [`RobotData`].
#[derive(Clone, Debug, Default)]
pub(crate) struct IkScratch {
    q: Vec<f64>,
    trial: Vec<f64>,
    step: Vec<f64>,
    null: Vec<f64>,
    best: Vec<f64>,
    jac: Matrix3xX<f64>,
}

impl IkScratch {
    pub(crate) fn new(n: usize) -> Self {
        IkScratch {
            q: vec![0.0; n],
            trial: vec![0.0; n],
            step: vec![0.0; n],
            null: vec![0.0; n],
            best: vec![0.0; n],
            jac: Matrix3xX::zeros(n),
        }
    }
}

/// Restarts tried when a start ends in a local minimum (e.g. against a joint limit).
const RESTARTS: usize = 8;

/// Start `attempt`: the preferred posture, then the middle of the limits, then deterministic
/// pseudo-random postures within the limits (continuous joints in [−π, π]).
fn restart_posture(model: &RobotModel, options: &IkOptions, attempt: usize, q: &mut [f64]) {
    if let (1, Some(p)) = (attempt, &options.preferred) {
        q.copy_from_slice(p);
        model.clamp_to_limits(q);
        return;
    }
    let mut state =
        0x9e37_79b9_7f4a_7c15_u64 ^ (attempt as u64).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    for (j, x) in q.iter_mut().enumerate() {
        let lo = model.lower[j].max(-std::f64::consts::PI);
        let hi = model.upper[j].min(std::f64::consts::PI);
        let u = if attempt == 2 {
            0.5
        } else {
            // splitmix64
            state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 53) as f64
        };
        *x = lo + u * (hi - lo);
    }
}

/// Damped-least-squares descent from `w.q`; leaves the end posture in `w.q`, returns its residual
/// and the iterations used.
fn descend(
    model: &RobotModel,
    data: &mut RobotData,
    target: &Vector3<f64>,
    options: &IkOptions,
    w: &mut IkScratch,
) -> (f64, usize) {
    let n = model.nv();
    let tip = model.tip_frame();
    let IkScratch {
        q,
        trial,
        step,
        null,
        jac,
        ..
    } = w;
    let locked_mask = options
        .locked
        .iter()
        .take(64)
        .enumerate()
        .filter(|(_, locked)| **locked)
        .fold(0u64, |mask, (j, _)| mask | (1 << j));
    fk_unchecked(model, data, q);
    let mut residual = (target - frame_position(model, data, tip)).norm();
    let mut lambda = options.damping.max(LAMBDA_MIN);
    let mut iterations = 0;
    while iterations < options.max_iterations && residual > options.tolerance {
        iterations += 1;
        fk_unchecked(model, data, q);
        let error = target - frame_position(model, data, tip);
        let full = frame_jacobian(model, data, tip);
        jac.copy_from(&full.fixed_rows::<3>(0));
        let mut accepted = false;
        for with_posture in [true, false] {
            if !with_posture && options.preferred.is_none() {
                break;
            }
            // frozen joints: locked, or at a limit and pushed outward by the unconstrained step
            let mut frozen = locked_mask;
            for _pass in 0..2 {
                let active = |j: usize| j >= 64 || frozen & (1 << j) == 0;
                let mut a = Matrix3::<f64>::identity() * (lambda * lambda);
                for j in (0..n).filter(|&j| active(j)) {
                    let c = jac.fixed_view::<3, 1>(0, j);
                    a += c * c.transpose();
                }
                let Some(a_inv) = a.try_inverse() else {
                    break;
                };
                let y = a_inv * error;
                for (j, step_j) in step.iter_mut().enumerate() {
                    *step_j = if active(j) {
                        jac.fixed_view::<3, 1>(0, j).dot(&y)
                    } else {
                        0.0
                    };
                }
                if let (true, Some(pref)) = (with_posture, &options.preferred) {
                    let mut jz = Vector3::zeros();
                    for j in (0..n).filter(|&j| active(j)) {
                        null[j] = options.posture_gain * (pref[j] - q[j]);
                        jz += jac.fixed_view::<3, 1>(0, j) * null[j];
                    }
                    let w = a_inv * jz;
                    for j in (0..n).filter(|&j| active(j)) {
                        step[j] += null[j] - jac.fixed_view::<3, 1>(0, j).dot(&w);
                    }
                }
                let mut newly = 0u64;
                for j in 0..n.min(64) {
                    let pushes_low = q[j] <= model.lower[j] && step[j] < 0.0;
                    let pushes_high = q[j] >= model.upper[j] && step[j] > 0.0;
                    if active(j) && (pushes_low || pushes_high) {
                        newly |= 1 << j;
                    }
                }
                if newly == 0 {
                    break;
                }
                frozen |= newly;
            }
            for j in 0..n {
                trial[j] = q[j] + step[j];
            }
            model.clamp_to_limits(trial);
            fk_unchecked(model, data, trial);
            let r = (target - frame_position(model, data, tip)).norm();
            if r < residual {
                q.copy_from_slice(trial);
                residual = r;
                accepted = true;
                break;
            }
        }
        if accepted {
            lambda = (lambda * 0.3).max(LAMBDA_MIN);
        } else {
            lambda *= 4.0;
            if lambda > LAMBDA_MAX {
                break;
            }
        }
    }
    (residual, iterations)
}
