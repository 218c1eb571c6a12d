//! [`correct_shared`]: one correction shared by several motions, each taking it in its own
//! proportion: the least total torque of all of them, each hand held near its own anchor.
//!
//! Motion `p` gets `z_p = Σ_g c_{pg} θ_g` (its *spread* `c_p`, e.g. a few smooth functions of
//! its target), so the variables are `θ` (`spread` × `nv · functions` numbers) and the rows are
//! every motion's rows of [`CorrectionProblem`] at one hand weight, stacked: `∂r_p/∂θ_g =
//! c_{pg} ∂r_p/∂z`. The evolution's answer field (`crate::evolve::field`) uses it to choose the
//! change of every primitive at once by what the answers made of them do.
//!
//! The solve is Levenberg–Marquardt on the normal equations, assembled member by member (the
//! stacked Jacobian, 36 answers × 1581 rows × up to 420 columns, is never formed: with it the
//! generic solver took minutes a fit, this 0.2–1.3 s): damping relative to `diag(JᵀJ)`, ÷3 on an
//! accepted step and ×4 on a rejected one, stopping when an accepted step gains at most
//! `tolerance · f` or after `max_iterations`.

use nalgebra::{DMatrix, Vector3};

use super::CorrectError;
use super::problem::{CorrectionProblem, StartPath};
use super::settings::{CorrectionSettings, MAX_CORRECTION_FUNCTIONS};
use super::solver::{LeastSquares, OptimizerOptions};
use crate::motion::{GRID_SAMPLES, Trajectory};
use crate::robot::{RobotData, RobotModel};

/// One motion of a shared correction.
#[derive(Debug, Clone)]
pub struct SharedMember {
    /// The motion (on the grid).
    pub start: Trajectory,
    /// The hand path it is held near (`GRID_SAMPLES` points, m, base frame).
    pub anchor: Vec<Vector3<f64>>,
    /// Its proportions of the shared coefficients (one per spread function; every member the
    /// same length).
    pub spread: Vec<f64>,
}

/// The result of [`correct_shared`].
#[derive(Debug, Clone, PartialEq)]
pub struct SharedCorrection {
    /// `θ`, ordered (joint, function, spread function).
    pub coefficients: Vec<f64>,
    /// Correction functions per joint.
    pub functions: usize,
    /// Spread functions.
    pub spread: usize,
    /// `½‖r‖²` at `θ = 0` and at the result.
    pub initial_cost: f64,
    /// `½‖r‖²` at the result.
    pub cost: f64,
    /// Gauss–Newton iterations.
    pub iterations: usize,
}

impl SharedCorrection {
    /// The change on the grid (`GRID_SAMPLES` × `nv`, rad) of a motion with spread `spread`: zero
    /// with its first and second derivatives at both ends (the correction functions').
    #[must_use]
    pub fn change(&self, nv: usize, spread: &[f64]) -> DMatrix<f64> {
        let phi = super::functions::correction_functions();
        let mut out = DMatrix::zeros(GRID_SAMPLES, nv);
        for j in 0..nv {
            for (m, phi_m) in phi.iter().enumerate().take(self.functions) {
                let z: f64 = spread
                    .iter()
                    .enumerate()
                    .map(|(g, c)| c * self.coefficients[(j * self.functions + m) * self.spread + g])
                    .sum();
                for (k, value) in phi_m.iter().enumerate() {
                    out[(k, j)] += z * value;
                }
            }
        }
        out
    }
}

/// The stacked problem, its normal equations assembled member by member: with `J_p` the
/// member's rows' Jacobian in `z` and `c_p` its spread, `JᵀJ = Σ_p (J_pᵀJ_p) ⊗ (c_p c_pᵀ)` and
/// `Jᵀr = Σ_p (J_pᵀr_p) ⊗ c_p`, so the stacked Jacobian is never formed.
struct SharedProblem<'a> {
    members: Vec<CorrectionProblem<'a>>,
    spreads: Vec<&'a [f64]>,
    local: usize,
    spread: usize,
    z: Vec<f64>,
    r: Vec<f64>,
    jacobian: DMatrix<f64>,
}

impl SharedProblem<'_> {
    fn local_z(&mut self, p: usize, theta: &[f64]) {
        let (c, spread) = (self.spreads[p], self.spread);
        for (i, z) in self.z.iter_mut().enumerate() {
            *z = (0..spread).map(|g| c[g] * theta[i * spread + g]).sum();
        }
    }

    /// `½‖r‖²` at `θ`, with the normal matrix `h` and the gradient `g` there.
    fn evaluate(
        &mut self,
        theta: &[f64],
        h: &mut DMatrix<f64>,
        g: &mut [f64],
    ) -> Result<f64, CorrectError> {
        let (local, spread) = (self.local, self.spread);
        h.fill(0.0);
        g.fill(0.0);
        let mut cost = 0.0;
        for p in 0..self.members.len() {
            self.local_z(p, theta);
            self.members[p].evaluate(&self.z, &mut self.r, &mut self.jacobian)?;
            cost += 0.5 * self.r.iter().map(|v| v * v).sum::<f64>();
            let jtj = self.jacobian.tr_mul(&self.jacobian);
            let jtr = self
                .jacobian
                .tr_mul(&nalgebra::DVector::from_column_slice(&self.r));
            let c = self.spreads[p];
            for i in 0..local {
                for (a, &ca) in c.iter().enumerate() {
                    g[i * spread + a] += jtr[i] * ca;
                    for k in 0..local {
                        let v = jtj[(i, k)];
                        if v == 0.0 {
                            continue;
                        }
                        for (b, &cb) in c.iter().enumerate() {
                            h[(i * spread + a, k * spread + b)] += v * ca * cb;
                        }
                    }
                }
            }
        }
        Ok(cost)
    }
}

/// The shared correction of `members` at hand weight `hand_weight` (N·m per metre, as
/// [`super::CORRECTION_WEIGHTS`]) with `settings`' functions, smoothing, stride and weight
/// scale (its band search unused): `min_θ Σ_p ½‖r_p(Σ_g c_{pg} θ_g)‖²`.
///
/// # Errors
/// [`CorrectError::Dimension`] for an anchor of the wrong length, a start of the wrong joint count
/// or spreads of different lengths; the errors of the dynamics and of the solver.
pub fn correct_shared(
    model: &RobotModel,
    members: &[SharedMember],
    hand_weight: f64,
    settings: &CorrectionSettings,
    options: &OptimizerOptions,
) -> Result<SharedCorrection, CorrectError> {
    let nv = model.nv();
    let functions = settings.functions.clamp(1, MAX_CORRECTION_FUNCTIONS);
    let spread = members.first().map_or(1, |m| m.spread.len());
    for m in members {
        for (name, expected, got) in [
            ("anchor path", GRID_SAMPLES, m.anchor.len()),
            ("start joints", nv, m.start.samples().ncols()),
            ("spread", spread, m.spread.len()),
        ] {
            if expected != got {
                return Err(CorrectError::Dimension {
                    name,
                    expected,
                    got,
                });
            }
        }
    }
    let paths: Vec<StartPath> = members
        .iter()
        .map(|m| StartPath::new(&m.start, settings.smoothing))
        .collect();
    let mut datas: Vec<RobotData> = members.iter().map(|_| RobotData::new(model)).collect();
    let mut at_starts: Vec<Option<(Vec<f64>, DMatrix<f64>)>> = vec![None; members.len()];
    let problems: Vec<CorrectionProblem> = members
        .iter()
        .zip(&paths)
        .zip(datas.iter_mut())
        .zip(at_starts.iter_mut())
        .map(|(((m, path), data), at_start)| {
            let mut problem =
                CorrectionProblem::new(model, data, path, &m.anchor, settings, at_start);
            problem.weight = hand_weight * settings.weight_scale;
            problem
        })
        .collect();
    let rows = problems.first().map_or(0, LeastSquares::residual_count);
    let local = nv * functions;
    let mut problem = SharedProblem {
        members: problems,
        spreads: members.iter().map(|m| m.spread.as_slice()).collect(),
        local,
        spread,
        z: vec![0.0; local],
        r: vec![0.0; rows],
        jacobian: DMatrix::zeros(rows, local),
    };
    let n = local * spread;
    let mut theta = vec![0.0; n];
    let (mut h, mut g) = (DMatrix::zeros(n, n), vec![0.0; n]);
    // a trial's normal equations, taken over when it is accepted (each member's evaluation
    // gives its Jacobian anyway)
    let (mut trial_h, mut trial_g) = (DMatrix::zeros(n, n), vec![0.0; n]);
    let mut cost = problem.evaluate(&theta, &mut h, &mut g)?;
    let initial_cost = cost;
    let mut damping = options.initial_damping;
    let mut iterations = 0;
    while iterations < options.max_iterations {
        iterations += 1;
        let mut a = h.clone();
        for i in 0..n {
            a[(i, i)] += damping * h[(i, i)].max(1e-12);
        }
        let Some(cholesky) = a.cholesky() else {
            damping *= 10.0;
            continue;
        };
        let step = cholesky.solve(&-nalgebra::DVector::from_column_slice(&g));
        let trial: Vec<f64> = theta.iter().zip(step.iter()).map(|(t, d)| t + d).collect();
        let trial_cost = problem.evaluate(&trial, &mut trial_h, &mut trial_g)?;
        if trial_cost.is_finite() && trial_cost < cost {
            let decrease = cost - trial_cost;
            theta = trial;
            cost = trial_cost;
            std::mem::swap(&mut h, &mut trial_h);
            std::mem::swap(&mut g, &mut trial_g);
            damping = (damping / 3.0).max(1e-9);
            if decrease <= options.tolerance * cost {
                break;
            }
        } else {
            damping *= 4.0;
            if damping > 1e12 {
                break;
            }
        }
    }
    Ok(SharedCorrection {
        coefficients: theta,
        functions,
        spread,
        initial_cost,
        cost,
        iterations,
    })
}
