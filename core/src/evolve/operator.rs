//! The PCA-based genetic operator (paper §II-C, eq. 1–4): one offspring for one parent.
//!
//! For parent `m_i`: take its selection `S(c_i)` from the database structure, fit a per-joint PCA
//! basis with four components, and impose the parent's own boundary conditions. Per joint the
//! solutions of the four boundary equations in the five coefficients form a line, so the trajectory is
//! `q_j(s) = a_j(s) + z_j·b_j(s)` with one free scalar `z_j` per joint (`motion::solve_boundary_line`).
//!
//! The local problem in `z ∈ Rⁿ` (n = nv):
//! - **bounds**: `lo_j ≤ a_j(s_k) + z_j b_j(s_k) ≤ hi_j` at every knot, and
//!   `|a_j′(s_k) + z_j b_j′(s_k)| / T ≤ q̇max_j`, each an interval for `z_j` (their intersection empty
//!   means the offspring is infeasible);
//! - **objective**: `J(z) = ½∫₀ᵀ‖τ‖² dt` by the trapezoid rule over the 101 knots, written as least
//!   squares with residuals `r_{k,i} = √w_k τ_i(t_k)` (`w_k = T/N`, halved at both ends), which is
//!   exactly `database::torque_cost` of the trajectory at `z`;
//! - **Jacobian**: column j at knot k is `√w_k δτ` along `δq = b_j(s_k) e_j`, `δq̇ = b_j′(s_k)/T e_j`,
//!   `δq̈ = b_j″(s_k)/T² e_j` (`b′ = D1 b`, `b″ = D2 b`), from `robot::rnea_derivative`: one directional
//!   derivative pass per joint per knot;
//! - **start**: the `z0` that best reproduces the parent, projected onto the bounds.
//!
//! Cost of one evaluation: `N+1` knots × `nv` directional RNEA passes (707 for the default arm).

use nalgebra::{DMatrix, Vector3};

use super::EvolveError;
use crate::correct::{
    ACCELERATION_PENALTY, CorrectError, KnotState, has_velocity_limit, trajectory_within_limits,
};
use crate::correct::{
    LeastSquares, OptimizerOptions, OptimizerWorkspace, StopReason, minimize_bounded,
};
use crate::motion::{
    Boundary, GRID_SAMPLES, Interpolant, LineSolution, MotionBasis, Trajectory, enforce_boundary,
    solve_boundary_line,
};
use crate::robot::{
    LIMIT_TOLERANCE, RobotData, RobotModel, forward_kinematics, frame_jacobian, frame_position,
    rnea_derivative,
};

/// Principal components per joint in the offline operator (paper eq. 1: m = 4).
pub const OPERATOR_COMPONENTS: usize = 4;

/// The result of [`correct_on_lines`].
#[derive(Debug, Clone, PartialEq)]
pub struct LocalOptimum {
    /// The optimised motion (meets the boundary conditions exactly, same duration).
    pub trajectory: Trajectory,
    /// Its torque cost `½∫‖τ‖²dt` (N²·m²·s).
    pub cost: f64,
    /// The cost at the start point (the parent's best reproduction, projected onto the bounds).
    pub initial_cost: f64,
    /// Gauss–Newton iterations.
    pub iterations: usize,
    /// False if some joint's limit interval for `z` is empty (then `trajectory` is the unprojected
    /// reproduction of the reference and must not be used as an offspring).
    pub feasible: bool,
    /// Principal components used per joint by the boundary solve.
    pub pcs_used: Vec<usize>,
    /// Why the optimiser stopped (`None` when infeasible: it did not run).
    pub stop: Option<StopReason>,
    /// Chord-removed RMS fingertip distance to the human ancestor, mm, when the offspring was held
    /// in a hand band ([`crate::evolve::offspring`]); `None` otherwise.
    pub path_deviation_mm: Option<f64>,
}

/// The human anchor of the local problem: the fingertip is held near `path` (one point per knot, m,
/// base frame) by the penalty `½ weight² ∫‖x_tip(t) − path(t)‖² dt`, added to the torque cost with
/// the same trapezoid weights (so `weight` is in N·m per metre of hand deviation). The anchored
/// problem also carries `½ β ∫‖q̈‖² dt` ([`ACCELERATION_PENALTY`]).
///
/// Why the second term: the light wrist joints barely change the torque, so without it the
/// optimum swings them as fast as the bounds allow (RMS wrist accelerations of 30 rad/s², acceleration
/// roughness 0.26); `β` is the torque of a 0.1 kg·m² rotor on every joint, a fraction of a percent of
/// the arm's own torque cost, that decides what the torque leaves undecided.
#[derive(Debug, Clone, Copy)]
pub struct HandAnchor<'p> {
    /// The ancestor's fingertip path, `GRID_SAMPLES` points.
    pub path: &'p [Vector3<f64>],
    /// Penalty weight, N·m/m.
    pub weight: f64,
}

/// The least-torque correction of one motion on the boundary lines of a PCA basis (one
/// coefficient per joint; the operator's, [`crate::evolve::correct_on_lines_in_band`] with a hand
/// band): basis with [`OPERATOR_COMPONENTS`] PCs, the boundary conditions, limits as bounds on
/// `z`, start at the `z` reproducing `reference` (`GRID_SAMPLES × nv`, rad).
///
/// # Errors
/// [`EvolveError::Dimension`] if the basis, boundary or reference do not have `nv` joints (or the
/// reference not `GRID_SAMPLES` rows); [`EvolveError::Motion`] from the boundary solve or if the
/// result is not a valid trajectory; [`EvolveError::Robot`] from the dynamics;
/// [`CorrectError::NonFiniteCost`] (as [`EvolveError::Correct`]) if the start point's cost is not
/// finite.
#[expect(
    clippy::too_many_arguments,
    reason = "the local problem's inputs; the anchor is optional and the rest are one motion's data"
)]
pub fn correct_on_lines(
    model: &RobotModel,
    data: &mut RobotData,
    basis: &MotionBasis,
    boundary: &Boundary,
    duration: f64,
    reference: &DMatrix<f64>,
    options: &OptimizerOptions,
    anchor: Option<&HandAnchor<'_>>,
) -> Result<LocalOptimum, EvolveError> {
    let nv = model.nv();
    check_len("basis joints", nv, basis.joints.len())?;
    if !(duration.is_finite() && duration > 0.0) {
        return Err(EvolveError::Duration { duration });
    }

    let lines = boundary_lines(basis, boundary, duration, reference)?;
    let mut line = LineModel::zeros(nv);
    let mut pcs_used = Vec::with_capacity(nv);
    for (j, sol) in lines.iter().enumerate() {
        line.a.column_mut(j).copy_from_slice(&sol.a);
        line.b.column_mut(j).copy_from_slice(&sol.b);
        line.z0[j] = sol.z0;
        pcs_used.push(sol.pcs_used);
    }
    line.finish();

    if let Some(a) = anchor {
        check_len("anchor path", GRID_SAMPLES, a.path.len())?;
    }
    let bounds = line.bounds(model, duration);
    let mut problem = TorqueProblem::new(model, data, &line, duration);
    problem.anchor = anchor.map(|a| (a.path, a.weight));
    let mut z = line.z0.clone();
    let Some((lower, upper)) = bounds else {
        let cost = problem.cost_at(&z)?;
        return Ok(LocalOptimum {
            trajectory: line.trajectory(&z, duration)?,
            cost,
            initial_cost: cost,
            iterations: 0,
            feasible: false,
            pcs_used,
            stop: None,
            path_deviation_mm: None,
        });
    };
    let mut ws = OptimizerWorkspace::new(problem.residual_count(), nv);
    let report = minimize_bounded(&mut problem, &mut z, &lower, &upper, options, &mut ws)?;
    // with an anchor the optimiser's cost includes the hand term: report the torque alone
    let (cost, initial_cost) = if anchor.is_some() {
        (problem.cost_at(&z)?, problem.cost_at(&line.z0)?)
    } else {
        (report.cost, report.initial_cost)
    };
    let trajectory = line.trajectory(&z, duration)?;
    let feasible = trajectory_within_limits(model, &trajectory);
    Ok(LocalOptimum {
        trajectory,
        cost,
        initial_cost,
        iterations: report.iterations,
        feasible,
        pcs_used,
        stop: Some(report.stop),
        path_deviation_mm: None,
    })
}

/// Per joint, the line `q_j = a_j + z_j b_j` of paths of the four-component model that meet the
/// boundary conditions (`motion::solve_boundary_line`, then [`enforce_boundary`] on `a` and `b`), with
/// `z0` the best reproduction of `reference` (`GRID_SAMPLES × nv`, rad).
///
/// # Errors
/// [`EvolveError::Dimension`] if the sizes disagree; [`EvolveError::Motion`] from the boundary solve.
pub fn boundary_lines(
    basis: &MotionBasis,
    boundary: &Boundary,
    duration: f64,
    reference: &DMatrix<f64>,
) -> Result<Vec<LineSolution>, EvolveError> {
    let nv = basis.joints.len();
    check_len("boundary q0", nv, boundary.q0.len())?;
    check_len("boundary qf", nv, boundary.qf.len())?;
    check_len("boundary qd0", nv, boundary.qd0.len())?;
    check_len("boundary qdf", nv, boundary.qdf.len())?;
    check_len("reference rows", GRID_SAMPLES, reference.nrows())?;
    check_len("reference joints", nv, reference.ncols())?;
    let mut lines = Vec::with_capacity(nv);
    for j in 0..nv {
        let jb = boundary.joint(j, duration);
        let column = &reference.as_slice()[j * GRID_SAMPLES..(j + 1) * GRID_SAMPLES];
        let mut sol = solve_boundary_line(&basis.joints[j], OPERATOR_COMPONENTS, &jb, column)?;
        enforce_boundary(&mut sol.a, [jb.q0, jb.qf, jb.slope0, jb.slope1]);
        enforce_boundary(&mut sol.b, [0.0; 4]);
        // keep z0 the least-squares reproduction of the reference on the refined line
        let bb: f64 = sol.b.iter().map(|v| v * v).sum();
        sol.z0 = if bb > 0.0 {
            sol.b
                .iter()
                .zip(column.iter().zip(&sol.a))
                .map(|(bk, (r, ak))| bk * (r - ak))
                .sum::<f64>()
                / bb
        } else {
            0.0
        };
        lines.push(sol);
    }
    Ok(lines)
}

fn check_len(name: &'static str, expected: usize, got: usize) -> Result<(), EvolveError> {
    if expected == got {
        Ok(())
    } else {
        Err(EvolveError::Dimension {
            name,
            expected,
            got,
        })
    }
}

/// The per-joint lines `q_j = a_j + z_j b_j` on the grid, with their normalised-time derivatives.
#[derive(Debug, Clone)]
pub(crate) struct LineModel {
    /// `a` (rad), `GRID_SAMPLES × nv`.
    pub(crate) a: DMatrix<f64>,
    /// `b` (rad per unit z), `GRID_SAMPLES × nv`.
    pub(crate) b: DMatrix<f64>,
    /// `D1·a`, `D2·a`, `D1·b`, `D2·b`.
    a1: DMatrix<f64>,
    a2: DMatrix<f64>,
    b1: DMatrix<f64>,
    b2: DMatrix<f64>,
    /// Start point.
    pub(crate) z0: Vec<f64>,
}

impl LineModel {
    fn zeros(nv: usize) -> Self {
        let z = || DMatrix::zeros(GRID_SAMPLES, nv);
        Self {
            a: z(),
            b: z(),
            a1: z(),
            a2: z(),
            b1: z(),
            b2: z(),
            z0: vec![0.0; nv],
        }
    }

    /// Fills the derivative matrices from `a` and `b`.
    fn finish(&mut self) {
        let grid = Interpolant::grid();
        self.a1 = grid.d1() * &self.a;
        self.a2 = grid.d2() * &self.a;
        self.b1 = grid.d1() * &self.b;
        self.b2 = grid.d2() * &self.b;
    }

    /// Per-joint interval of `z` allowed by the position and velocity limits; `None` if one is empty.
    fn bounds(&self, model: &RobotModel, duration: f64) -> Option<(Vec<f64>, Vec<f64>)> {
        let nv = self.a.ncols();
        let (lo, hi, vmax) = (
            model.lower_limits(),
            model.upper_limits(),
            model.velocity_limits(),
        );
        let mut lower = vec![f64::NEG_INFINITY; nv];
        let mut upper = vec![f64::INFINITY; nv];
        for j in 0..nv {
            let b = self.b.column(j);
            let scale = b.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
            let mut interval = (f64::NEG_INFINITY, f64::INFINITY);
            let ok = intersect(
                &mut interval,
                self.a.column(j).as_slice(),
                b.as_slice(),
                scale,
                lo[j],
                hi[j],
            );
            if !ok {
                return None;
            }
            if has_velocity_limit(vmax[j]) {
                // |a′ + z b′| / T ≤ vmax  ⇔  −vmax·T ≤ a′ + z b′ ≤ vmax·T
                let b1 = self.b1.column(j);
                let scale1 = b1.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
                let w = vmax[j] * duration;
                let ok = intersect(
                    &mut interval,
                    self.a1.column(j).as_slice(),
                    b1.as_slice(),
                    scale1,
                    -w,
                    w,
                );
                if !ok {
                    return None;
                }
            }
            if scale == 0.0 {
                // no freedom: the joint is fixed at its only solution
                interval = (self.z0[j], self.z0[j]);
            }
            lower[j] = interval.0;
            upper[j] = interval.1;
        }
        Some((lower, upper))
    }

    /// The trajectory at `z`.
    fn trajectory(&self, z: &[f64], duration: f64) -> Result<Trajectory, EvolveError> {
        let mut samples = self.a.clone();
        for (j, zj) in z.iter().enumerate() {
            samples.column_mut(j).axpy(*zj, &self.b.column(j), 1.0);
        }
        Ok(Trajectory::new(duration, samples)?)
    }
}

/// Shrinks `interval` to the `z` with `lo ≤ a_k + z b_k ≤ hi` at every k; false if it empties.
/// Knots where `|b_k| ≤ 1e-12·scale` cannot be moved by `z`: they must already be inside (to
/// [`LIMIT_TOLERANCE`] (rad, rad/s)).
fn intersect(
    interval: &mut (f64, f64),
    a: &[f64],
    b: &[f64],
    scale: f64,
    lo: f64,
    hi: f64,
) -> bool {
    let tiny = 1e-12 * scale;
    for (&ak, &bk) in a.iter().zip(b) {
        if bk.abs() <= tiny {
            if ak < lo - LIMIT_TOLERANCE || ak > hi + LIMIT_TOLERANCE {
                return false;
            }
            continue;
        }
        let (t1, t2) = ((lo - ak) / bk, (hi - ak) / bk);
        let (tmin, tmax) = if t1 <= t2 { (t1, t2) } else { (t2, t1) };
        interval.0 = interval.0.max(tmin);
        interval.1 = interval.1.min(tmax);
    }
    interval.0 <= interval.1
}

/// `J(z) = ½∫‖τ‖²dt` of the line model as least squares (see the module docs).
pub(crate) struct TorqueProblem<'a> {
    model: &'a RobotModel,
    data: &'a mut RobotData,
    line: &'a LineModel,
    duration: f64,
    /// The knots' time scalings, trapezoid weights and state.
    knot: KnotState,
    dq: Vec<f64>,
    dv: Vec<f64>,
    da: Vec<f64>,
    /// The hand anchor: path and weight ([`HandAnchor`]).
    anchor: Option<(&'a [Vector3<f64>], f64)>,
}

impl<'a> TorqueProblem<'a> {
    pub(crate) fn new(
        model: &'a RobotModel,
        data: &'a mut RobotData,
        line: &'a LineModel,
        duration: f64,
    ) -> Self {
        let nv = model.nv();
        Self {
            model,
            data,
            line,
            duration,
            knot: KnotState::new(nv, duration),
            dq: vec![0.0; nv],
            dv: vec![0.0; nv],
            da: vec![0.0; nv],
            anchor: None,
        }
    }

    /// State at knot k for `z`, into `q`, `v`, `acc`.
    fn state(&mut self, k: usize, z: &[f64]) {
        let l = self.line;
        for (j, &zj) in z.iter().enumerate() {
            self.knot.set(
                j,
                l.a[(k, j)] + zj * l.b[(k, j)],
                l.a1[(k, j)] + zj * l.b1[(k, j)],
                l.a2[(k, j)] + zj * l.b2[(k, j)],
            );
        }
    }

    /// The cost `½‖r(z)‖²` alone (one RNEA per knot).
    pub(crate) fn cost_at(&mut self, z: &[f64]) -> Result<f64, EvolveError> {
        let nv = self.model.nv();
        let mut efforts = vec![0.0; GRID_SAMPLES * nv];
        for (k, tau_k) in efforts.chunks_exact_mut(nv).enumerate() {
            self.state(k, z);
            let tau = crate::robot::rnea(
                self.model,
                self.data,
                &self.knot.q,
                &self.knot.v,
                &self.knot.acc,
            )?;
            tau_k.copy_from_slice(tau);
        }
        Ok(crate::motion::torque_integral(
            &crate::motion::grid_times(self.duration),
            &efforts,
            nv,
        ))
    }
}

impl LeastSquares for TorqueProblem<'_> {
    fn residual_count(&self) -> usize {
        let nv = self.model.nv();
        GRID_SAMPLES * (nv + if self.anchor.is_some() { 3 + nv } else { 0 })
    }

    fn variable_count(&self) -> usize {
        self.model.nv()
    }

    fn evaluate(
        &mut self,
        z: &[f64],
        residuals: &mut [f64],
        jacobian: &mut DMatrix<f64>,
    ) -> Result<(), CorrectError> {
        let nv = self.model.nv();
        for k in 0..GRID_SAMPLES {
            self.state(k, z);
            let sw = self.knot.sqrt_weights[k];
            let row = k * nv;
            for j in 0..nv {
                self.dq.fill(0.0);
                self.dv.fill(0.0);
                self.da.fill(0.0);
                self.dq[j] = self.line.b[(k, j)];
                self.dv[j] = self.line.b1[(k, j)] * self.knot.inv_t;
                self.da[j] = self.line.b2[(k, j)] * self.knot.inv_t2;
                let (tau, dtau) = rnea_derivative(
                    self.model,
                    self.data,
                    &self.knot.q,
                    &self.knot.v,
                    &self.knot.acc,
                    &self.dq,
                    &self.dv,
                    &self.da,
                )?;
                if j == 0 {
                    for i in 0..nv {
                        residuals[row + i] = sw * tau[i];
                    }
                }
                for i in 0..nv {
                    jacobian[(row + i, j)] = sw * dtau[i];
                }
            }
            if let Some((path, weight)) = self.anchor {
                let row = GRID_SAMPLES * (nv + 3) + nv * k;
                let c = sw * ACCELERATION_PENALTY.sqrt();
                for j in 0..nv {
                    residuals[row + j] = c * self.knot.acc[j];
                    for i in 0..nv {
                        jacobian[(row + j, i)] = 0.0;
                    }
                    jacobian[(row + j, j)] = c * self.line.b2[(k, j)] * self.knot.inv_t2;
                }
                let row = GRID_SAMPLES * nv + 3 * k;
                let c = sw * weight;
                forward_kinematics(self.model, self.data, &self.knot.q)?;
                let tip = self.model.tip_frame();
                let d = frame_position(self.model, self.data, tip) - path[k];
                let jac = frame_jacobian(self.model, self.data, tip);
                for i in 0..3 {
                    residuals[row + i] = c * d[i];
                    for j in 0..nv {
                        jacobian[(row + i, j)] = c * jac[(i, j)] * self.line.b[(k, j)];
                    }
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::correct::tests::synthetic_trajectory;
    use crate::database::torque_cost;
    use crate::motion::fit_motion_basis;

    fn setup(model: &RobotModel) -> (LineModel, f64) {
        let trajectories: Vec<Trajectory> =
            (0..6).map(|p| synthetic_trajectory(model, p)).collect();
        let refs: Vec<&Trajectory> = trajectories.iter().collect();
        let basis = fit_motion_basis(&refs, OPERATOR_COMPONENTS).expect("basis");
        let parent = &trajectories[2];
        let boundary = parent.boundary();
        let lines =
            boundary_lines(&basis, &boundary, parent.duration(), parent.samples()).expect("lines");
        let mut line = LineModel::zeros(model.nv());
        for (j, sol) in lines.iter().enumerate() {
            line.a.column_mut(j).copy_from_slice(&sol.a);
            line.b.column_mut(j).copy_from_slice(&sol.b);
            line.z0[j] = sol.z0;
        }
        line.finish();
        (line, parent.duration())
    }

    #[test]
    fn objective_equals_the_database_torque_cost_at_every_z() {
        let model = RobotModel::default_robot();
        let mut data = model.make_data();
        let mut data2 = model.make_data();
        let (line, duration) = setup(&model);
        let nv = model.nv();
        let mut problem = TorqueProblem::new(&model, &mut data, &line, duration);
        let mut r = vec![0.0; problem.residual_count()];
        let mut jac = DMatrix::zeros(problem.residual_count(), nv);
        for trial in 0..3 {
            let z: Vec<f64> = (0..nv)
                .map(|j| line.z0[j] + 0.3 * (trial as f64 - 1.0) * (1.0 + j as f64).cos())
                .collect();
            problem.evaluate(&z, &mut r, &mut jac).expect("evaluate");
            let ls = 0.5 * r.iter().map(|v| v * v).sum::<f64>();
            let direct = problem.cost_at(&z).expect("cost");
            let reference = torque_cost(
                &model,
                &mut data2,
                &line.trajectory(&z, duration).expect("traj"),
            )
            .expect("torque cost");
            assert!(
                (ls - reference).abs() <= 1e-10 * reference,
                "{ls} vs {reference}"
            );
            assert!((direct - reference).abs() <= 1e-10 * reference);
        }
    }

    #[test]
    fn gauss_newton_gradient_matches_finite_differences_of_the_cost() {
        let model = RobotModel::default_robot();
        let mut data = model.make_data();
        let (line, duration) = setup(&model);
        let nv = model.nv();
        let mut problem = TorqueProblem::new(&model, &mut data, &line, duration);
        let m = problem.residual_count();
        let (mut r, mut jac) = (vec![0.0; m], DMatrix::zeros(m, nv));
        let z: Vec<f64> = (0..nv)
            .map(|j| line.z0[j] + 0.1 * (j as f64).sin())
            .collect();
        problem.evaluate(&z, &mut r, &mut jac).expect("evaluate");
        for j in 0..nv {
            let g: f64 = (0..m).map(|i| jac[(i, j)] * r[i]).sum();
            let h = 1e-5 * (1.0 + z[j].abs());
            let (mut zp, mut zm) = (z.clone(), z.clone());
            zp[j] += h;
            zm[j] -= h;
            let fd = (problem.cost_at(&zp).unwrap() - problem.cost_at(&zm).unwrap()) / (2.0 * h);
            let scale = g.abs().max(1e-6 * problem.cost_at(&z).unwrap());
            assert!(
                (g - fd).abs() <= 1e-5 * scale,
                "joint {j}: Jᵀr {g} vs fd {fd}"
            );
        }
    }

    #[test]
    fn boundary_refinement_removes_the_residual_and_barely_moves_the_path() {
        let grid = Interpolant::grid();
        let mut path: Vec<f64> = (0..GRID_SAMPLES)
            .map(|k| (k as f64 * 0.05).sin() + 0.3)
            .collect();
        let before = path.clone();
        let target = grid.boundary_functionals(&path);
        let nudged = [
            target[0] + 1e-6,
            target[1] - 2e-6,
            target[2] + 3e-5,
            target[3] - 1e-5,
        ];
        enforce_boundary(&mut path, nudged);
        let after = grid.boundary_functionals(&path);
        for i in 0..4 {
            assert!(
                (after[i] - nudged[i]).abs() < 1e-13,
                "{after:?} vs {nudged:?}"
            );
        }
        let moved = path
            .iter()
            .zip(&before)
            .fold(0.0_f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(moved < 1e-4 && moved > 1e-7, "{moved}");
    }

    #[test]
    fn interval_of_a_line_inside_limits_is_exact() {
        // a = 0.5, b = s(1−s)·4 peaks at 1 in the middle: z ∈ [−1.5, 0.5] keeps 0.5 + z·b in [−1, 1]
        let a = [0.5; 5];
        let b = [0.0, 0.75, 1.0, 0.75, 0.0];
        let mut iv = (f64::NEG_INFINITY, f64::INFINITY);
        assert!(intersect(&mut iv, &a, &b, 1.0, -1.0, 1.0));
        assert!(
            (iv.0 + 1.5).abs() < 1e-15 && (iv.1 - 0.5).abs() < 1e-15,
            "{iv:?}"
        );
        // a knot z cannot move, outside the limits: empty
        let mut iv = (f64::NEG_INFINITY, f64::INFINITY);
        assert!(!intersect(
            &mut iv,
            &[1.5, 0.0],
            &[0.0, 1.0],
            1.0,
            -1.0,
            1.0
        ));
    }
}
