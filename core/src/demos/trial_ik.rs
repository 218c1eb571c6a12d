//! The whole-trial refinement of a retargeting: the temporal regularisation that leaves no
//! frame-scale oscillation in the joint paths.
//!
//! Frame-by-frame IK ([`super::retarget`]) solves each frame from the previous one. Where the tracked
//! points leave a direction nearly free (the elbow swivel; the 2-DoF wrist near the posture where
//! its axes line up, which a cup reach passes) it wanders between nearly equal solutions, and where
//! the human turns faster than a joint's velocity limit it lags and catches up: both are frame-scale
//! jumps of the joint paths, accelerations of 100 rad/s² and more that no person makes.
//!
//! This module solves all frames at once instead. The unknowns are the free joints of every frame
//! (`n · f` values), and the cost is the time integral of two terms:
//!
//! `E(Q) = Δt Σ_k Σ_p w_p² ‖x_p(q_k) − y_{p,k}‖² + α Δt Σ_{k=1}^{n−2} ‖(q_{k+1} − 2 q_k + q_{k−1}) / Δt²‖²`
//!
//! the same weighted tracking of elbow, wrist and fingertip as the frame IK (the last frame, the
//! reach's goal, [`GOAL_WEIGHT`] times stronger), plus `α ∫‖q̈‖² dt` with the acceleration by
//! central second differences. Velocity limits enter like the joint limits, as a penalty on
//! the frame-to-frame change beyond [`VELOCITY_MARGIN`] of the limit ([`VELOCITY_WEIGHT`]). It is a smoothing spline in joint space fitted
//! to task-space targets: non-causal, so it neither lags nor leads (a causal pull toward each frame's
//! constant-velocity prediction, tried first, lagged the reach and left 13.7 % / 35 % disagreement
//! with central differences). Joint limits enter as a stiff quadratic penalty on the amount a
//! posture lies outside them less [`LIMIT_MARGIN`] ([`LIMIT_WEIGHT`]); the result is clamped into
//! them, which then changes nothing (a clamp that did would make a kink).
//!
//! The Gauss–Newton normal matrix is block-tridiagonal in frames (tracking couples the joints of one
//! frame, the second differences three consecutive frames): banded with half-bandwidth `2f`. It is
//! solved by a banded Cholesky factorisation, `O(n f³)` per iteration instead of the `O(n³ f³)` of a
//! dense one (600 unknowns for a 1 s reach of a 6-joint arm): nalgebra has no banded solver and the
//! factorisation is ten lines. faer's sparse Cholesky measured 1.3–1.8× slower on the shipped trials'
//! systems even with its symbolic factorisation reused (`benches/trial_ik.rs`, benches/README.md), so
//! the banded one stays. Levenberg–Marquardt damping keeps every accepted step a descent.

use nalgebra::{DMatrix, Vector3};

use super::DemosError;
use crate::robot::{
    FrameId, RobotData, RobotModel, forward_kinematics, frame_jacobian, frame_position,
};

/// Weight of a joint-limit violation in the cost, per radian, in the units of a tracking residual
/// (m): 1 mrad outside a limit costs as much as 0.1 m of fingertip error.
pub const LIMIT_WEIGHT: f64 = 100.0;

/// The penalty applies this far inside each joint limit, rad, so that what it leaves outside (well
/// under 0.1 mrad on the shipped data) is still inside the limit: the final clamp then changes
/// nothing, and a path never rests on a limit (a final posture on a limit leaves the synthesis no room).
pub const LIMIT_MARGIN: f64 = 2e-3;

/// The velocity penalty applies from this fraction of each joint's velocity limit, so that what it
/// leaves over stays under the limit.
pub const VELOCITY_MARGIN: f64 = 0.9;

/// Weight of a velocity excess, per radian of frame-to-frame change (units as [`LIMIT_WEIGHT`]):
/// softer than the position penalty, so that a joint that meets its velocity limit slows into it
/// instead of turning a corner (a corner is a jump in the acceleration).
pub const VELOCITY_WEIGHT: f64 = 10.0;

/// The last frame's tracking terms weigh this many times more: the reach's end is its goal (the
/// primitive's condition), which the smoothing must not pull away from the human's target.
pub const GOAL_WEIGHT: f64 = 5.0;

/// Settings of the whole-trial refinement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrialIkConfig {
    /// `α`, the weight of `∫‖q̈‖² dt` against the tracking terms, m²·s⁴/rad²: `√α` is the fingertip
    /// error (m) that costs as much as 1 rad/s² of joint acceleration.
    pub acceleration_weight: f64,
    /// Gauss–Newton iteration limit.
    pub max_iterations: usize,
}

impl Default for TrialIkConfig {
    fn default() -> Self {
        TrialIkConfig {
            acceleration_weight: DEFAULT_ACCELERATION_WEIGHT,
            max_iterations: 30,
        }
    }
}

/// Default `α`: `√α` = 0.5 mm of fingertip per rad/s² (see docs/RESULTS.md "Smooth demonstrations"
/// for the sweep that chose it).
pub const DEFAULT_ACCELERATION_WEIGHT: f64 = 0.5e-3 * 0.5e-3;

/// What the refinement works on: the robot, its tracked frames, the joints it may move.
pub(super) struct TrialProblem<'a> {
    pub model: &'a RobotModel,
    pub data: &'a mut RobotData,
    /// Elbow, wrist, fingertip frames.
    pub tracked: [FrameId; 3],
    /// Tracking weights of elbow, wrist, fingertip.
    pub weights: [f64; 3],
    /// Joints that are not held (the unknowns of each frame), increasing.
    pub free: &'a [usize],
    /// Frame interval, s.
    pub dt: f64,
}

/// Per-frame targets: elbow, wrist, fingertip.
pub(super) type Targets = [Vector3<f64>; 3];

impl TrialProblem<'_> {
    /// Refines `postures` (`n × nv`, every row within the joint limits or near them) in place toward
    /// the least [`E`](self) for `targets` (one per row); returns the iterations used.
    ///
    /// # Errors
    /// A robot error from the kinematics.
    pub fn refine(
        &mut self,
        targets: &[Targets],
        postures: &mut DMatrix<f64>,
        config: &TrialIkConfig,
    ) -> Result<usize, DemosError> {
        let n = postures.nrows();
        let f = self.free.len();
        if n < 3 || f == 0 || config.acceleration_weight <= 0.0 {
            return Ok(0);
        }
        let m = n * f;
        let bw = 2 * f;
        let mut band = vec![0.0; m * (bw + 1)];
        let mut gradient = vec![0.0; m];
        let mut step = vec![0.0; m];
        let mut trial = postures.clone();
        let mut cost = self.cost(targets, postures, config)?;
        let mut damping = 1e-6;
        let mut used = 0;
        for it in 0..config.max_iterations {
            used = it + 1;
            self.normal_equations(targets, postures, config, &mut band, &mut gradient)?;
            let mut accepted = false;
            while damping < 1e8 {
                let mut factor = band.clone();
                for i in 0..m {
                    factor[i * (bw + 1)] += damping;
                }
                step.copy_from_slice(&gradient);
                if banded_cholesky_solve(&mut factor, m, bw, &mut step) {
                    trial.copy_from(postures);
                    for k in 0..n {
                        for (jj, &j) in self.free.iter().enumerate() {
                            trial[(k, j)] -= step[k * f + jj];
                        }
                    }
                    let trial_cost = self.cost(targets, &trial, config)?;
                    if trial_cost <= cost {
                        let relative = (cost - trial_cost) / cost.max(f64::MIN_POSITIVE);
                        cost = trial_cost;
                        std::mem::swap(postures, &mut trial);
                        damping = (damping / 3.0).max(1e-12);
                        accepted = true;
                        if relative < 1e-10 {
                            return Ok(used);
                        }
                        break;
                    }
                }
                damping *= 10.0;
            }
            if !accepted {
                break;
            }
        }
        Ok(used)
    }

    /// `E(Q)` (module docs), with the limit penalty.
    fn cost(
        &mut self,
        targets: &[Targets],
        postures: &DMatrix<f64>,
        config: &TrialIkConfig,
    ) -> Result<f64, DemosError> {
        let (n, dt) = (postures.nrows(), self.dt);
        let (lo, hi) = (self.model.lower_limits(), self.model.upper_limits());
        let mut q = vec![0.0; postures.ncols()];
        let mut total = 0.0;
        for (k, target) in targets.iter().enumerate().take(n) {
            for (j, x) in q.iter_mut().enumerate() {
                *x = postures[(k, j)];
            }
            forward_kinematics(self.model, self.data, &q)?;
            let goal = goal_factor(k, n);
            for (p, y) in target.iter().enumerate() {
                let x = frame_position(self.model, self.data, self.tracked[p]);
                total += goal * dt * self.weights[p].powi(2) * (x - y).norm_squared();
            }
            for &j in self.free {
                let outside = (lo[j] + LIMIT_MARGIN - q[j])
                    .max(q[j] - hi[j] + LIMIT_MARGIN)
                    .max(0.0);
                total += dt * (LIMIT_WEIGHT * outside).powi(2);
            }
        }
        let scale = config.acceleration_weight * dt / dt.powi(4);
        for k in 1..n - 1 {
            for &j in self.free {
                let a = postures[(k + 1, j)] - 2.0 * postures[(k, j)] + postures[(k - 1, j)];
                total += scale * a * a;
            }
        }
        for k in 1..n {
            for &j in self.free {
                let excess = self.velocity_excess(postures[(k, j)] - postures[(k - 1, j)], j);
                total += dt * (VELOCITY_WEIGHT * excess).powi(2);
            }
        }
        Ok(total)
    }

    /// The Gauss–Newton normal matrix (lower band, row-major: `band[i (bw+1) + d] = H[i][i−d]`) and
    /// half the gradient of `E` at `postures`, so that the step is `−H⁻¹ g`.
    fn normal_equations(
        &mut self,
        targets: &[Targets],
        postures: &DMatrix<f64>,
        config: &TrialIkConfig,
        band: &mut [f64],
        gradient: &mut [f64],
    ) -> Result<(), DemosError> {
        let (n, dt, f) = (postures.nrows(), self.dt, self.free.len());
        let bw = 2 * f;
        let (lo, hi) = (self.model.lower_limits(), self.model.upper_limits());
        band.fill(0.0);
        gradient.fill(0.0);
        let mut q = vec![0.0; postures.ncols()];
        for (k, target) in targets.iter().enumerate().take(n) {
            for (j, x) in q.iter_mut().enumerate() {
                *x = postures[(k, j)];
            }
            forward_kinematics(self.model, self.data, &q)?;
            let goal = goal_factor(k, n);
            for (p, y) in target.iter().enumerate() {
                let w2 = goal * dt * self.weights[p].powi(2);
                if w2 == 0.0 {
                    continue;
                }
                let r = frame_position(self.model, self.data, self.tracked[p]) - y;
                let jac = frame_jacobian(self.model, self.data, self.tracked[p]);
                for (a, &ja) in self.free.iter().enumerate() {
                    let col_a = Vector3::new(jac[(0, ja)], jac[(1, ja)], jac[(2, ja)]);
                    let i = k * f + a;
                    gradient[i] += w2 * col_a.dot(&r);
                    for (b, &jb) in self.free.iter().enumerate().take(a + 1) {
                        let col_b = Vector3::new(jac[(0, jb)], jac[(1, jb)], jac[(2, jb)]);
                        band[i * (bw + 1) + (a - b)] += w2 * col_a.dot(&col_b);
                    }
                }
            }
            for (a, &j) in self.free.iter().enumerate() {
                let outside = if q[j] < lo[j] + LIMIT_MARGIN {
                    q[j] - lo[j] - LIMIT_MARGIN
                } else if q[j] > hi[j] - LIMIT_MARGIN {
                    q[j] - hi[j] + LIMIT_MARGIN
                } else {
                    continue;
                };
                let i = k * f + a;
                let w2 = dt * LIMIT_WEIGHT * LIMIT_WEIGHT;
                gradient[i] += w2 * outside;
                band[i * (bw + 1)] += w2;
            }
        }
        // second differences: row k of D2 touches frames k−1, k, k+1 with (1, −2, 1)
        let scale = config.acceleration_weight * dt / dt.powi(4);
        const STENCIL: [f64; 3] = [1.0, -2.0, 1.0];
        for k in 1..n - 1 {
            for (a, &j) in self.free.iter().enumerate() {
                let d = postures[(k + 1, j)] - 2.0 * postures[(k, j)] + postures[(k - 1, j)];
                for (u, cu) in STENCIL.iter().enumerate() {
                    let iu = (k + u - 1) * f + a;
                    gradient[iu] += scale * cu * d;
                    for (v, cv) in STENCIL.iter().enumerate().take(u + 1) {
                        let iv = (k + v - 1) * f + a;
                        band[iu * (bw + 1) + (iu - iv)] += scale * cu * cv;
                    }
                }
            }
        }
        // velocity penalty: the signed excess of q_k − q_{k−1} over the margin, per joint
        let w2 = dt * VELOCITY_WEIGHT * VELOCITY_WEIGHT;
        for k in 1..n {
            for (a, &j) in self.free.iter().enumerate() {
                let step = postures[(k, j)] - postures[(k - 1, j)];
                let excess = self.velocity_excess(step, j);
                if excess == 0.0 {
                    continue;
                }
                let signed = excess * step.signum();
                let (i1, i0) = (k * f + a, (k - 1) * f + a);
                gradient[i1] += w2 * signed;
                gradient[i0] -= w2 * signed;
                band[i1 * (bw + 1)] += w2;
                band[i0 * (bw + 1)] += w2;
                band[i1 * (bw + 1) + f] -= w2;
            }
        }
        Ok(())
    }
}

/// The tracking factor of frame `k` of `n`: [`GOAL_WEIGHT`]² on the last frame, else 1.
fn goal_factor(k: usize, n: usize) -> f64 {
    if k + 1 == n {
        GOAL_WEIGHT * GOAL_WEIGHT
    } else {
        1.0
    }
}

impl TrialProblem<'_> {
    /// How far a frame-to-frame change `step` of joint `j` exceeds [`VELOCITY_MARGIN`] of its
    /// velocity limit times the frame interval, rad (0 within it or without a limit).
    fn velocity_excess(&self, step: f64, j: usize) -> f64 {
        let v = self.model.velocity_limits()[j];
        if !(v.is_finite() && v > 0.0) {
            return 0.0;
        }
        (step.abs() - VELOCITY_MARGIN * v * self.dt).max(0.0)
    }
}

/// Solves `H x = b` in place (`b` becomes `x`) for a symmetric positive definite `H` of order `m`
/// given by its lower band of half-bandwidth `bw` (`band[i (bw+1) + d] = H[i][i−d]`), which is
/// overwritten by its Cholesky factor. `false` if `H` is not numerically positive definite.
pub fn banded_cholesky_solve(band: &mut [f64], m: usize, bw: usize, b: &mut [f64]) -> bool {
    let w = bw + 1;
    for i in 0..m {
        let start = i.saturating_sub(bw);
        for jcol in start..=i {
            // L[i][jcol] = (H[i][jcol] − Σ_{k<jcol} L[i][k] L[jcol][k]) / L[jcol][jcol]
            let mut s = band[i * w + (i - jcol)];
            let kstart = start.max(jcol.saturating_sub(bw));
            for kk in kstart..jcol {
                s -= band[i * w + (i - kk)] * band[jcol * w + (jcol - kk)];
            }
            if jcol == i {
                if !(s > 0.0 && s.is_finite()) {
                    return false;
                }
                band[i * w] = s.sqrt();
            } else {
                band[i * w + (i - jcol)] = s / band[jcol * w];
            }
        }
    }
    // L y = b
    for i in 0..m {
        let mut s = b[i];
        for kk in i.saturating_sub(bw)..i {
            s -= band[i * w + (i - kk)] * b[kk];
        }
        b[i] = s / band[i * w];
    }
    // Lᵀ x = y
    for i in (0..m).rev() {
        let mut s = b[i];
        for kk in i + 1..(i + bw + 1).min(m) {
            s -= band[kk * w + (kk - i)] * b[kk];
        }
        b[i] = s / band[i * w];
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The banded solve agrees with nalgebra's dense Cholesky on a random SPD banded matrix.
    #[test]
    fn banded_cholesky_matches_the_dense_one() {
        let (m, bw) = (23, 4);
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut rand = || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let mut dense = DMatrix::<f64>::zeros(m, m);
        for i in 0..m {
            for j in i.saturating_sub(bw)..i {
                let v = rand();
                dense[(i, j)] = v;
                dense[(j, i)] = v;
            }
            dense[(i, i)] = 2.0 * bw as f64 + rand().abs();
        }
        let b: Vec<f64> = (0..m).map(|_| rand()).collect();
        let mut band = vec![0.0; m * (bw + 1)];
        for i in 0..m {
            for d in 0..=bw.min(i) {
                band[i * (bw + 1) + d] = dense[(i, i - d)];
            }
        }
        let mut x = b.clone();
        assert!(banded_cholesky_solve(&mut band, m, bw, &mut x));
        let expected = dense
            .cholesky()
            .expect("SPD")
            .solve(&nalgebra::DVector::from_vec(b));
        for i in 0..m {
            assert!(
                (x[i] - expected[i]).abs() < 1e-12,
                "{i}: {} vs {}",
                x[i],
                expected[i]
            );
        }
    }

    #[test]
    fn banded_cholesky_refuses_an_indefinite_matrix() {
        // [[1, 2], [2, 1]] has eigenvalues 3 and −1
        let mut band = vec![1.0, 0.0, 1.0, 2.0];
        let mut b = vec![1.0, 1.0];
        assert!(!banded_cholesky_solve(&mut band, 2, 1, &mut b));
    }
}
