//! The least-squares rows of one correction at one hand weight: torque, hand, smoothness, and the
//! position and velocity limits as penalties, per knot with rows; and the measured result at a
//! solution.

use nalgebra::{DMatrix, Vector3};

use super::CorrectError;
use super::functions::FunctionTable;
use super::limits::trajectory_within_limits;
use super::settings::{
    Correction, CorrectionSettings, LIMIT_MARGIN, LIMIT_WEIGHT, MAX_CORRECTION_FUNCTIONS,
    Smoothing, VELOCITY_MARGIN,
};
use super::solver::LeastSquares;
use crate::motion::{GRID_SAMPLES, Interpolant, Trajectory, sqrt_trapezoid_weights};
use crate::robot::fingertip::{chord_removed_rms, fingertip_path};
use crate::robot::{
    RobotData, RobotModel, forward_kinematics, frame_jacobian, frame_position, mass_matrix, rnea,
    rnea_partials, tip_position,
};

/// The least-squares problem of one correction at one hand weight.
pub(super) struct CorrectionProblem<'a> {
    pub(super) model: &'a RobotModel,
    data: &'a mut RobotData,
    basis: &'a FunctionTable,
    /// The start on the knots and its normalised-time derivatives.
    a: &'a DMatrix<f64>,
    a1: &'a DMatrix<f64>,
    a2: &'a DMatrix<f64>,
    anchor: &'a [Vector3<f64>],
    pub(super) weight: f64,
    /// Corrections per joint used (the first of the table).
    pub(super) functions: usize,
    /// The smoothness rows: `√β` on the accelerations, or `√γ` on the jerks `a3` of the start
    /// (`D1·D2·a`) and `φ_m'''`.
    smoothing: SmoothingRows<'a>,
    /// The start's duration, s.
    duration: f64,
    /// Every `stride`-th knot carries rows ([`CorrectionSettings::knot_stride`]).
    stride: usize,
    /// [`LIMIT_WEIGHT`] × [`CorrectionSettings::weight_scale`].
    pub(super) limit_weight: f64,
    /// The knots' time scalings, trapezoid weights (on every `stride`-th knot) and state.
    pub(super) knot: KnotState,
    /// ∂τ/∂q and ∂τ/∂q̇ at the current knot (nv × nv).
    dtau_dq: DMatrix<f64>,
    dtau_dv: DMatrix<f64>,
    /// Residuals and Jacobian at `z = 0` from the first weight's evaluation (shared by the
    /// weights of one correction: only their hand rows differ).
    pub(super) at_start: &'a mut Option<(Vec<f64>, DMatrix<f64>)>,
}

/// The smoothness rows of a [`CorrectionProblem`].
#[derive(Clone, Copy)]
enum SmoothingRows<'a> {
    Acceleration {
        sqrt_beta: f64,
    },
    Jerk {
        sqrt_gamma: f64,
        a3: &'a DMatrix<f64>,
    },
}

/// The start motion on the knots and its normalised-time derivatives (the third only for a jerk
/// term).
pub(super) struct StartPath {
    pub(super) duration: f64,
    a: DMatrix<f64>,
    a1: DMatrix<f64>,
    a2: DMatrix<f64>,
    a3: DMatrix<f64>,
}

impl StartPath {
    pub(super) fn new(start: &Trajectory, smoothing: Smoothing) -> Self {
        let grid = Interpolant::grid();
        let a = start.samples().clone();
        let (a1, a2) = (grid.d1() * &a, grid.d2() * &a);
        let a3 = match smoothing {
            Smoothing::Jerk(_) => grid.d1() * &a2,
            Smoothing::Acceleration(_) => DMatrix::zeros(0, 0),
        };
        Self {
            duration: start.duration(),
            a,
            a1,
            a2,
            a3,
        }
    }
}

impl<'a> CorrectionProblem<'a> {
    /// The problem of correcting `path` toward `anchor` with `settings` (functions clamped to
    /// 1…[`MAX_CORRECTION_FUNCTIONS`], a stride that does not divide the grid taken as 1), at hand
    /// weight 1.
    pub(super) fn new(
        model: &'a RobotModel,
        data: &'a mut RobotData,
        path: &'a StartPath,
        anchor: &'a [Vector3<f64>],
        settings: &CorrectionSettings,
        at_start: &'a mut Option<(Vec<f64>, DMatrix<f64>)>,
    ) -> Self {
        let nv = model.nv();
        let duration = path.duration;
        let stride = settings.knot_stride;
        let stride = if stride >= 1 && (GRID_SAMPLES - 1).is_multiple_of(stride) {
            stride
        } else {
            1
        };
        let mut knot = KnotState::new(nv, duration);
        if stride > 1 {
            // the trapezoid rule on every stride-th knot: the interior weights are stride·h
            let f = (stride as f64).sqrt();
            for w in &mut knot.sqrt_weights {
                *w *= f;
            }
        }
        Self {
            model,
            data,
            basis: FunctionTable::get(),
            a: &path.a,
            a1: &path.a1,
            a2: &path.a2,
            anchor,
            weight: 1.0,
            functions: settings.functions.clamp(1, MAX_CORRECTION_FUNCTIONS),
            smoothing: match settings.smoothing {
                Smoothing::Acceleration(beta) => SmoothingRows::Acceleration {
                    sqrt_beta: beta.sqrt(),
                },
                Smoothing::Jerk(gamma) => SmoothingRows::Jerk {
                    sqrt_gamma: gamma.sqrt(),
                    a3: &path.a3,
                },
            },
            duration,
            stride,
            limit_weight: LIMIT_WEIGHT * settings.weight_scale,
            knot,
            dtau_dq: DMatrix::zeros(nv, nv),
            dtau_dv: DMatrix::zeros(nv, nv),
            at_start,
        }
    }
}

/// The scratch of a least-squares problem over the knots of a motion of one duration: its time
/// scalings, the square roots of the trapezoid weights of its torque integral, and one knot's
/// joint state, written from normalised-time derivatives. The correction's rows
/// ([`CorrectionProblem`]) and the evolution's torque line (`evolve::operator`) both evaluate the
/// dynamics on it.
pub(crate) struct KnotState {
    /// `1 / T`, s⁻¹.
    pub(crate) inv_t: f64,
    /// `1 / T²`, s⁻².
    pub(crate) inv_t2: f64,
    /// `√w_k` of the trapezoid rule on the knots ([`sqrt_trapezoid_weights`]).
    pub(crate) sqrt_weights: [f64; GRID_SAMPLES],
    /// Positions (rad), velocities (rad/s) and accelerations (rad/s²) at the current knot.
    pub(crate) q: Vec<f64>,
    pub(crate) v: Vec<f64>,
    pub(crate) acc: Vec<f64>,
}

impl KnotState {
    /// The scratch of `nv` joints over `duration` seconds, the state zero.
    pub(crate) fn new(nv: usize, duration: f64) -> Self {
        Self {
            inv_t: 1.0 / duration,
            inv_t2: 1.0 / (duration * duration),
            sqrt_weights: sqrt_trapezoid_weights(duration),
            q: vec![0.0; nv],
            v: vec![0.0; nv],
            acc: vec![0.0; nv],
        }
    }

    /// Joint `j`'s state from its normalised-time value and derivatives `y`, `y′`, `y″`:
    /// `q = y`, `q̇ = y′ / T`, `q̈ = y″ / T²`.
    pub(crate) fn set(&mut self, j: usize, y: f64, y1: f64, y2: f64) {
        self.q[j] = y;
        self.v[j] = y1 * self.inv_t;
        self.acc[j] = y2 * self.inv_t2;
    }
}

/// Residual rows per knot: torque (nv), hand (3), acceleration (nv), position limits (nv),
/// velocity limits (nv).
pub(super) fn rows_per_knot(nv: usize) -> usize {
    4 * nv + 3
}

impl CorrectionProblem<'_> {
    /// Knots with rows.
    fn knots(&self) -> usize {
        (GRID_SAMPLES - 1) / self.stride + 1
    }

    fn state(&mut self, k: usize, z: &[f64]) {
        let nv = self.model.nv();
        for j in 0..nv {
            let (mut q, mut v, mut acc) = (self.a[(k, j)], self.a1[(k, j)], self.a2[(k, j)]);
            for m in 0..self.functions {
                let zm = z[j * self.functions + m];
                q += zm * self.basis.phi[m][k];
                v += zm * self.basis.phi1[m][k];
                acc += zm * self.basis.phi2[m][k];
            }
            self.knot.set(j, q, v, acc);
        }
    }
}

/// Where [`CorrectionProblem::evaluate_all`] writes a knot's Jacobian entries (`knot` counts the
/// knots with rows, `column` is `joint · functions + function`).
pub(super) trait JacobianRows {
    /// The torque rows' entries of `column`, `nv` of them.
    fn torque(&mut self, knot: usize, nv: usize, column: usize) -> &mut [f64];
    /// Hand row `i` (0…2), `column`.
    fn hand(&mut self, knot: usize, nv: usize, i: usize, column: usize) -> &mut f64;
    /// One-joint row `i` (0…3·nv: smoothness, position limit, velocity limit; joint `i mod nv`),
    /// its joint's function `m`, which is `column`.
    fn one_joint(&mut self, knot: usize, nv: usize, i: usize, m: usize, column: usize) -> &mut f64;
}

/// The whole `rows × variables` matrix, [`rows_per_knot`] rows a knot.
impl JacobianRows for DMatrix<f64> {
    fn torque(&mut self, knot: usize, nv: usize, column: usize) -> &mut [f64] {
        let start = column * self.nrows() + knot * rows_per_knot(nv);
        &mut self.as_mut_slice()[start..start + nv]
    }

    fn hand(&mut self, knot: usize, nv: usize, i: usize, column: usize) -> &mut f64 {
        &mut self[(knot * rows_per_knot(nv) + nv + i, column)]
    }

    fn one_joint(
        &mut self,
        knot: usize,
        nv: usize,
        i: usize,
        _m: usize,
        column: usize,
    ) -> &mut f64 {
        &mut self[(knot * rows_per_knot(nv) + nv + 3 + i, column)]
    }
}

/// The Jacobian in the blocks the in-step band search multiplies out (`band_edge`), written there
/// directly: the torque rows and the hand rows gathered (column-major, `nv·knots` and `3·knots`
/// rows), and a one-joint row's `functions` entries of its own joint (the other joints' are 0).
/// Instead of a 1581 × 42 matrix gathered after each evaluation: 42.0 → 40.6 M instructions a
/// request (callgrind, `profile_loop optimize 36`), the same bits.
pub(super) struct SplitJacobian {
    /// The torque rows, `nv·knots × variables`.
    pub(super) torque: Vec<f64>,
    /// The hand rows, `3·knots × variables`.
    pub(super) hand: Vec<f64>,
    /// Per knot and one-joint row (`3·nv` a knot), its joint's `functions` entries.
    pub(super) one_joint: Vec<f64>,
    knots: usize,
    functions: usize,
}

impl SplitJacobian {
    /// Zero blocks of `knots` knots of `nv` joints with `functions` each.
    pub(super) fn new(knots: usize, nv: usize, functions: usize) -> Self {
        let n = nv * functions;
        Self {
            torque: vec![0.0; nv * knots * n],
            hand: vec![0.0; 3 * knots * n],
            one_joint: vec![0.0; knots * 3 * nv * functions],
            knots,
            functions,
        }
    }
}

impl JacobianRows for SplitJacobian {
    fn torque(&mut self, knot: usize, nv: usize, column: usize) -> &mut [f64] {
        let start = column * nv * self.knots + knot * nv;
        &mut self.torque[start..start + nv]
    }

    fn hand(&mut self, knot: usize, _nv: usize, i: usize, column: usize) -> &mut f64 {
        &mut self.hand[column * 3 * self.knots + 3 * knot + i]
    }

    fn one_joint(
        &mut self,
        knot: usize,
        nv: usize,
        i: usize,
        m: usize,
        _column: usize,
    ) -> &mut f64 {
        &mut self.one_joint[(knot * 3 * nv + i) * self.functions + m]
    }
}

/// `c·(x − hi)` above `hi`, `c·(x − lo)` below `lo`, else 0; and whether it is active.
fn excess(x: f64, lo: f64, hi: f64, c: f64) -> (f64, bool) {
    if x > hi {
        (c * (x - hi), true)
    } else if x < lo {
        (c * (x - lo), true)
    } else {
        (0.0, false)
    }
}

impl LeastSquares for CorrectionProblem<'_> {
    fn residual_count(&self) -> usize {
        self.knots() * rows_per_knot(self.model.nv())
    }

    fn variable_count(&self) -> usize {
        self.model.nv() * self.functions
    }

    fn evaluate(
        &mut self,
        z: &[f64],
        residuals: &mut [f64],
        jacobian: &mut DMatrix<f64>,
    ) -> Result<(), CorrectError> {
        // every weight starts at z = 0, where all but the hand rows are the same: those come from
        // the first weight's evaluation, the same numbers without the dynamics passes
        let at_start = z.iter().all(|&x| x == 0.0);
        if at_start && let Some((start_residuals, start_jacobian)) = self.at_start.as_ref() {
            residuals.copy_from_slice(start_residuals);
            jacobian.copy_from(start_jacobian);
            for k in (0..GRID_SAMPLES).step_by(self.stride) {
                self.state(k, z);
                self.hand_rows(k, residuals, jacobian)?;
            }
            return Ok(());
        }
        // a caller's matrix may hold another problem's entries (the solver swaps its two)
        jacobian.as_mut_slice().fill(0.0);
        self.evaluate_all(z, residuals, jacobian)?;
        if at_start {
            *self.at_start = Some((residuals.to_vec(), jacobian.clone()));
        }
        Ok(())
    }
}

impl CorrectionProblem<'_> {
    /// The hand rows of knot `k` (its state already set): the fingertip's distance to the anchor,
    /// weighted.
    fn hand_rows<J: JacobianRows>(
        &mut self,
        k: usize,
        residuals: &mut [f64],
        jacobian: &mut J,
    ) -> Result<(), CorrectError> {
        let nv = self.model.nv();
        let knot = k / self.stride;
        let hand = knot * rows_per_knot(nv) + nv;
        let c = self.knot.sqrt_weights[k] * self.weight;
        forward_kinematics(self.model, self.data, &self.knot.q)?;
        let tip = self.model.tip_frame();
        let d = frame_position(self.model, self.data, tip) - self.anchor[k];
        let jac = frame_jacobian(self.model, self.data, tip);
        for i in 0..3 {
            residuals[hand + i] = c * d[i];
            for j in 0..nv {
                for m in 0..self.functions {
                    *jacobian.hand(knot, nv, i, j * self.functions + m) =
                        c * jac[(i, j)] * self.basis.phi[m][k];
                }
            }
        }
        Ok(())
    }

    /// Every row at `z`. Writes the same entries of `jacobian` at every `z` (the torque and hand
    /// rows whole, a one-joint row's own joint's columns, an inactive limit's as 0) and leaves the
    /// others, the one-joint rows' other joints' columns, as they are: zero in a matrix made
    /// zero for this problem and only written by this. Not filling the 1581 × 42 matrix again
    /// saved 3.0 M instructions a request of the 58.0 M (callgrind, `profile_loop optimize 36`;
    /// valgrind counts its memset per byte, the machine per 32). A [`SplitJacobian`] holds only
    /// the entries written.
    pub(super) fn evaluate_all<J: JacobianRows>(
        &mut self,
        z: &[f64],
        residuals: &mut [f64],
        jacobian: &mut J,
    ) -> Result<(), CorrectError> {
        for k in (0..GRID_SAMPLES).step_by(self.stride) {
            self.knot_rows(k, z, residuals, Some(&mut *jacobian))?;
        }
        Ok(())
    }

    /// Every residual at `z`, without the Jacobian (a trial point's: the dynamics without their
    /// partials). The residuals are those of [`Self::evaluate_all`] but for the torque rows,
    /// which come from [`rnea`] instead of [`rnea_partials`] (equal to round-off).
    pub(super) fn residuals_only(
        &mut self,
        z: &[f64],
        residuals: &mut [f64],
    ) -> Result<(), CorrectError> {
        for k in (0..GRID_SAMPLES).step_by(self.stride) {
            self.knot_rows(k, z, residuals, None::<&mut DMatrix<f64>>)?;
        }
        Ok(())
    }

    /// The rows of knot `k` at `z`, and their Jacobian entries when `jacobian` is given (the same
    /// entries at every `z`, see [`Self::evaluate_all`]; the others of those rows left as they
    /// are).
    fn knot_rows<J: JacobianRows>(
        &mut self,
        k: usize,
        z: &[f64],
        residuals: &mut [f64],
        mut jacobian: Option<&mut J>,
    ) -> Result<(), CorrectError> {
        let nv = self.model.nv();
        let rows = rows_per_knot(nv);
        let (lower, upper, vmax) = (
            self.model.lower_limits(),
            self.model.upper_limits(),
            self.model.velocity_limits(),
        );
        self.state(k, z);
        let sw = self.knot.sqrt_weights[k];
        let knot = k / self.stride;
        let row = knot * rows;
        let hand = row + nv;
        if let Some(jacobian) = jacobian.as_deref_mut() {
            // torque: dτ is linear in (δq, δq̇, δq̈), so per knot the partials ∂τ/∂q and ∂τ/∂q̇
            // (2·nv directions, eight per pass) and M = ∂τ/∂q̈ (CRBA) give every column
            let tau = rnea_partials(
                self.model,
                self.data,
                &self.knot.q,
                &self.knot.v,
                &self.knot.acc,
                &mut self.dtau_dq,
                &mut self.dtau_dv,
            )?;
            for i in 0..nv {
                residuals[row + i] = sw * tau[i];
            }
            let mass = mass_matrix(self.model, self.data, &self.knot.q)?;
            for j in 0..nv {
                let (dq, dv, mj) = (
                    &self.dtau_dq.as_slice()[j * nv..(j + 1) * nv],
                    &self.dtau_dv.as_slice()[j * nv..(j + 1) * nv],
                    &mass.as_slice()[j * nv..(j + 1) * nv],
                );
                for m in 0..self.functions {
                    let (p0, p1, p2) = (
                        self.basis.phi[m][k],
                        self.basis.phi1[m][k] * self.knot.inv_t,
                        self.basis.phi2[m][k] * self.knot.inv_t2,
                    );
                    let out = jacobian.torque(knot, nv, j * self.functions + m);
                    for i in 0..nv {
                        out[i] = sw * (dq[i] * p0 + dv[i] * p1 + mj[i] * p2);
                    }
                }
            }
            self.hand_rows(k, residuals, jacobian)?;
        } else {
            let tau = rnea(
                self.model,
                self.data,
                &self.knot.q,
                &self.knot.v,
                &self.knot.acc,
            )?;
            for i in 0..nv {
                residuals[row + i] = sw * tau[i];
            }
            let c = sw * self.weight;
            let d = tip_position(self.model, self.data, &self.knot.q)? - self.anchor[k];
            for i in 0..3 {
                residuals[hand + i] = c * d[i];
            }
        }
        // acceleration, position and velocity limits: one joint each
        let (accel, limit, speed) = (hand + 3, hand + 3 + nv, hand + 3 + 2 * nv);
        let cl = sw * self.limit_weight;
        for j in 0..nv {
            residuals[accel + j] = match self.smoothing {
                SmoothingRows::Acceleration { sqrt_beta } => sw * sqrt_beta * self.knot.acc[j],
                SmoothingRows::Jerk { sqrt_gamma, a3 } => {
                    let mut jerk = a3[(k, j)];
                    for m in 0..self.functions {
                        jerk += z[j * self.functions + m] * self.basis.phi3[m][k];
                    }
                    sw * sqrt_gamma * jerk * self.knot.inv_t2 * self.knot.inv_t
                }
            };
            let (r, q_active) = excess(
                self.knot.q[j],
                lower[j] + LIMIT_MARGIN,
                upper[j] - LIMIT_MARGIN,
                cl,
            );
            residuals[limit + j] = r;
            let bound = VELOCITY_MARGIN * vmax[j];
            let (r, v_active) = if bound.is_finite() && bound > 0.0 {
                excess(self.knot.v[j], -bound, bound, cl)
            } else {
                (0.0, false)
            };
            residuals[speed + j] = r;
            let Some(jacobian) = jacobian.as_deref_mut() else {
                continue;
            };
            for m in 0..self.functions {
                let column = j * self.functions + m;
                *jacobian.one_joint(knot, nv, j, m, column) = match self.smoothing {
                    SmoothingRows::Acceleration { sqrt_beta } => {
                        sw * sqrt_beta * self.basis.phi2[m][k] * self.knot.inv_t2
                    }
                    SmoothingRows::Jerk { sqrt_gamma, .. } => {
                        sw * sqrt_gamma * self.basis.phi3[m][k] * self.knot.inv_t2 * self.knot.inv_t
                    }
                };
                // written inactive too: the entry may hold an earlier point's
                *jacobian.one_joint(knot, nv, nv + j, m, column) = if q_active {
                    cl * self.basis.phi[m][k]
                } else {
                    0.0
                };
                *jacobian.one_joint(knot, nv, 2 * nv + j, m, column) = if v_active {
                    cl * self.basis.phi1[m][k] * self.knot.inv_t
                } else {
                    0.0
                };
            }
        }
        Ok(())
    }
}

impl CorrectionProblem<'_> {
    /// The corrected motion at `z`, measured: its torque cost, hand distance and feasibility
    /// (`iterations` left 0).
    pub(super) fn correction(
        &mut self,
        z: &[f64],
        band_mm: f64,
        initial_cost: f64,
        weight: f64,
    ) -> Result<Correction, CorrectError> {
        let (nv, functions) = (self.model.nv(), self.functions);
        let mut samples = self.a.clone();
        for j in 0..nv {
            for m in 0..functions {
                let zm = z[j * functions + m];
                for (k, value) in samples.column_mut(j).iter_mut().enumerate() {
                    *value += zm * self.basis.phi[m][k];
                }
            }
        }
        let trajectory = Trajectory::new(self.duration, samples)?;
        let path = fingertip_path(self.model, self.data, trajectory.samples())?;
        let path_deviation_mm = 1e3 * chord_removed_rms(&path, self.anchor);
        let cost = crate::database::torque_cost(self.model, self.data, &trajectory)?;
        let inside = path_deviation_mm <= band_mm;
        Ok(Correction {
            feasible: inside && trajectory_within_limits(self.model, &trajectory),
            trajectory,
            cost,
            initial_cost,
            path_deviation_mm,
            weight,
            iterations: 0,
        })
    }
}
