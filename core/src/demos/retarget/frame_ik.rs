//! The frame IK of [`Retargeter`]: one frame's weighted tracking of fingertip, wrist and elbow by
//! Levenberg–Marquardt inside the joint limits (an active set inside each step), and the
//! fingertip-only reach test built on it.

use nalgebra::{Cholesky, DMatrix, Vector3};

use super::{FrameTargets, REACH_TOLERANCE, Retargeter, start_posture};
use crate::demos::DemosError;
use crate::robot::{TrackWeights, forward_kinematics, frame_jacobian, frame_position};

impl Retargeter<'_> {
    /// The closest posture to the fingertip target alone (no elbow or wrist terms, no smoothing),
    /// from `start`; returns the posture and its fingertip distance to `target`, m. Used to decide
    /// whether a target is within the robot's reach at all.
    ///
    /// # Errors
    /// A robot error.
    pub fn reach_fingertip(
        &mut self,
        target: &Vector3<f64>,
        start: &[f64],
    ) -> Result<(Vec<f64>, f64), DemosError> {
        let weights = TrackWeights {
            fingertip: 1.0,
            wrist: 0.0,
            elbow: 0.0,
        };
        let targets = [*target, *target, *target];
        let (q, _) = self.solve(
            &targets,
            weights,
            start,
            0.0,
            self.config.first_frame_iterations,
            None,
        )?;
        let at = self.tracked_positions(&q)?;
        Ok((q, (at[2] - target).norm()))
    }

    /// Whether `target` is within the robot's reach: the fingertip-only IK ([`Self::reach_fingertip`]),
    /// started from `posture` (e.g. the retargeted last frame) and, failing that, from the
    /// arm-hanging start posture, gets within [`REACH_TOLERANCE`]. Returns the verdict and the
    /// closest fingertip distance found, m.
    ///
    /// # Errors
    /// A robot error.
    pub fn reachable(
        &mut self,
        target: &Vector3<f64>,
        posture: &[f64],
    ) -> Result<(bool, f64), DemosError> {
        let (_, d1) = self.reach_fingertip(target, posture)?;
        if d1 <= REACH_TOLERANCE {
            return Ok((true, d1));
        }
        let start = start_posture(self.model, &self.config.rest, &self.held);
        let (_, d2) = self.reach_fingertip(target, &start)?;
        let d = d1.min(d2);
        Ok((d <= REACH_TOLERANCE, d))
    }

    /// Cost of posture `q` (in `self.q_trial` convention): weighted squared tracking error plus the
    /// smoothing term. Runs forward kinematics.
    pub(super) fn cost(
        &mut self,
        q: &[f64],
        targets: &FrameTargets,
        weights: [f64; 3],
        previous: &[f64],
        smoothing: f64,
    ) -> Result<f64, DemosError> {
        forward_kinematics(self.model, &mut self.data, q)?;
        let mut c = 0.0;
        for p in 0..3 {
            let x = frame_position(self.model, &self.data, self.tracked[p]);
            c += weights[p] * weights[p] * (x - targets[p]).norm_squared();
        }
        let mu2 = smoothing * smoothing;
        for j in 0..q.len() {
            c += mu2 * (q[j] - previous[j]).powi(2);
        }
        Ok(c)
    }

    /// Levenberg–Marquardt with box constraints (active set) from `previous`; returns the solution
    /// and the iterations used. The box is the joint limits, narrowed to `previous ± v_max·dt` when a
    /// frame interval `rate_dt` is given.
    pub(super) fn solve(
        &mut self,
        targets: &FrameTargets,
        weights: TrackWeights,
        previous: &[f64],
        smoothing: f64,
        max_iterations: usize,
        rate_dt: Option<f64>,
    ) -> Result<(Vec<f64>, usize), DemosError> {
        let w = [weights.elbow, weights.wrist, weights.fingertip];
        self.lo.copy_from_slice(self.model.lower_limits());
        self.hi.copy_from_slice(self.model.upper_limits());
        if let Some(dt) = rate_dt {
            for (j, v) in self.model.velocity_limits().iter().enumerate() {
                if v.is_finite() {
                    self.lo[j] = self.lo[j].max(previous[j] - v * dt);
                    self.hi[j] = self.hi[j].min(previous[j] + v * dt);
                }
            }
        }
        self.solve_within(targets, w, previous, smoothing, max_iterations)
    }

    /// The LM loop inside the box `[self.lo, self.hi]`.
    pub(super) fn solve_within(
        &mut self,
        targets: &FrameTargets,
        w: [f64; 3],
        previous: &[f64],
        smoothing: f64,
        max_iterations: usize,
    ) -> Result<(Vec<f64>, usize), DemosError> {
        let nv = self.model.nv();
        self.q.copy_from_slice(previous);
        for &(j, v) in &self.held {
            self.q[j] = v;
        }
        for j in 0..nv {
            self.q[j] = self.q[j].clamp(self.lo[j], self.hi[j]);
        }
        let mu2 = smoothing * smoothing;
        let mut damping = 1e-4;
        let q = std::mem::take(&mut self.q);
        let cost = self.cost(&q, targets, w, previous, smoothing);
        self.q = q;
        let mut cost = cost?;
        let mut used = 0;
        for it in 0..max_iterations {
            used = it + 1;
            // normal equations at self.q (the last cost() call ran FK at self.q)
            self.normal.fill(0.0);
            self.rhs.fill(0.0);
            for p in 0..3 {
                if w[p] == 0.0 {
                    continue;
                }
                let w2 = w[p] * w[p];
                let x = frame_position(self.model, &self.data, self.tracked[p]);
                let r = targets[p] - x;
                let jac = frame_jacobian(self.model, &mut self.data, self.tracked[p]);
                for a in 0..nv {
                    let ja = Vector3::new(jac[(0, a)], jac[(1, a)], jac[(2, a)]);
                    self.rhs[a] += w2 * ja.dot(&r);
                    for b in a..nv {
                        let jb = Vector3::new(jac[(0, b)], jac[(1, b)], jac[(2, b)]);
                        self.normal[(a, b)] += w2 * ja.dot(&jb);
                    }
                }
            }
            for (a, prev) in previous.iter().enumerate() {
                for b in 0..a {
                    self.normal[(a, b)] = self.normal[(b, a)];
                }
                self.normal[(a, a)] += mu2;
                self.rhs[a] -= mu2 * (self.q[a] - prev);
            }
            // LM: retry with more damping until the cost falls (or damping explodes)
            let mut accepted = false;
            let mut max_step = 0.0f64;
            while damping < 1e6 {
                self.bounded_step(damping);
                max_step = self.step.iter().fold(0.0f64, |m, s| m.max(s.abs()));
                for j in 0..nv {
                    self.q_trial[j] = self.q[j] + self.step[j];
                }
                let q_trial = std::mem::take(&mut self.q_trial);
                let trial_cost = self.cost(&q_trial, targets, w, previous, smoothing);
                self.q_trial = q_trial;
                let trial_cost = trial_cost?;
                if trial_cost <= cost {
                    cost = trial_cost;
                    std::mem::swap(&mut self.q, &mut self.q_trial);
                    damping = (damping / 3.0).max(1e-9);
                    accepted = true;
                    break;
                }
                damping *= 10.0;
                if max_step < self.config.step_tolerance {
                    break;
                }
            }
            if !accepted {
                // no descent step left: restore FK at the current point and stop
                forward_kinematics(self.model, &mut self.data, &self.q)?;
                break;
            }
            if max_step < self.config.step_tolerance {
                break;
            }
        }
        Ok((self.q.clone(), used))
    }

    /// Solves `(N + λ I) δ = r` for the step, with held joints fixed at 0 step and joints whose step
    /// would leave `[lo, hi]` put on the limit (active set, re-solved until no new joint hits one).
    pub(super) fn bounded_step(&mut self, damping: f64) {
        let (lo, hi) = (&self.lo, &self.hi);
        let nv = self.q.len();
        self.fixed.fill(false);
        self.fixed_step.fill(0.0);
        for &(j, _) in &self.held {
            self.fixed[j] = true;
        }
        let fixed_step = &mut self.fixed_step;
        loop {
            // build the reduced system on the work copy of the normal matrix
            let a = &mut self.work;
            let b = &mut self.work_rhs;
            a.copy_from(&self.normal);
            b.copy_from(&self.rhs);
            for j in 0..nv {
                a[(j, j)] += damping * (1.0 + self.normal[(j, j)]);
            }
            for j in 0..nv {
                if self.fixed[j] {
                    for i in 0..nv {
                        if !self.fixed[i] {
                            b[i] -= a[(i, j)] * fixed_step[j];
                        }
                    }
                }
            }
            for j in 0..nv {
                if self.fixed[j] {
                    for i in 0..nv {
                        a[(i, j)] = 0.0;
                        a[(j, i)] = 0.0;
                    }
                    a[(j, j)] = 1.0;
                    b[j] = fixed_step[j];
                }
            }
            // nalgebra's Cholesky in the work matrix's own storage (no allocation); a pivot that is
            // not positive is replaced by 1e-300, so the factorisation always succeeds
            let factor =
                Cholesky::new_with_substitute(std::mem::replace(a, DMatrix::zeros(0, 0)), 1e-300)
                    .expect("with a positive substitute pivot the factorisation succeeds");
            factor.solve_mut(b);
            *a = factor.unpack_dirty();
            let mut hit = false;
            for j in 0..nv {
                if self.fixed[j] {
                    continue;
                }
                let x = self.q[j] + b[j];
                if x < lo[j] {
                    self.fixed[j] = true;
                    fixed_step[j] = lo[j] - self.q[j];
                    hit = true;
                } else if x > hi[j] {
                    self.fixed[j] = true;
                    fixed_step[j] = hi[j] - self.q[j];
                    hit = true;
                }
            }
            if !hit {
                self.step.copy_from(b);
                return;
            }
        }
    }
}
