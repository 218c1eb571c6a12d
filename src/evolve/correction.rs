//! The torque-aware correction of one motion: the least torque near a given motion, with its
//! fingertip held within a band of a given hand path. Used by `generate` with `optimize: true`
//! (the anchor is the synthesised motion's hand path) and by the genetic operator's second step
//! ([`super::offspring`]: the anchor is the human ancestor's hand path).
//!
//! The PCA operator ([`super::optimize_motion`]) moves one coefficient per joint along the
//! boundary line of a four-component basis: seven numbers for a whole motion, and a start point
//! that is the basis's best reproduction of the motion, not the motion. Around a synthesised motion
//! that start is already some millimetres of hand path away, and the seven directions rarely lead
//! to less torque inside a band. Here the motion itself is the start, and each joint gets
//! [`CorrectionSettings::functions`] smooth corrections of its own ([`CORRECTION_FUNCTIONS`] in the
//! evolution, [`REQUEST_CORRECTION_FUNCTIONS`] for a request):
//!
//! `q_j(s) = a_j(s) + Σ_m z_{jm} φ_m(s)`, with `φ_m(s) = s³(1−s)³ P_m(2s − 1)` (Legendre
//! polynomials), each made exact on the spline's boundary functionals (`enforce_boundary` with
//! zero targets), so every `z` keeps the start's positions and velocities at both ends exactly;
//! the cube also leaves the accelerations at both ends as they were (with `s²(1−s)²` a corrected
//! reach started and stopped with up to 7.6 rad/s²: a step of the effort when the arm leaves or
//! comes to rest).
//! At `z = 0` the motion is the start and the hand deviation is zero.
//!
//! The objective, as least squares over the knots with the trapezoid weights `w_k`:
//! `½∫‖τ‖²dt + ½ω²∫‖x_tip − x_anchor‖²dt + S + ½λ²Σ_k w_k (excess of q, q̇ over their
//! limits less a margin)²`, with the smoothness term `S` and the search for `ω` from
//! [`CorrectionSettings`]: the evolution's ([`CorrectionSettings::EVOLUTION`]: `S = ½β∫‖q̈‖²dt`,
//! `β` = [`super::operator::ACCELERATION_PENALTY`] as in the anchored operator) or a request's
//! ([`CorrectionSettings::REQUEST`]: `S = ½γ∫‖q⃛‖²dt`, [`REQUEST_JERK_PENALTY`]). Limits are
//! penalties here (a polytope in `z`, not a box), and the result is checked against the hard
//! limits afterwards ([`super::within_limits`]). The hand weight `ω` is found in one of two ways
//! ([`BandSearch`]):
//! - **the ladder** (the evolution): `ω` runs through [`CORRECTION_WEIGHTS`], weak to strong, a
//!   solve each, until the optimum's chord-removed RMS hand distance to the anchor is inside the
//!   band: the weakest weight that keeps the hand inside leaves the torque the most freedom;
//! - **in each step** (a request, `edge.rs`): one solve whose every Gauss–Newton step takes the
//!   weight that puts its linearised hand distance on [`EDGE_TARGET`] of the band, so that the
//!   optimum lies on the band's edge. On the leave-one-subject-out reaches of `default.json` it
//!   needed 6 accepted steps where the ladder with warm starts and three bisections needed 15
//!   (over up to ten weights), at the same torque and hand distance (docs/RESULTS.md).
//!
//! Cost per iteration: per knot with rows ([`CorrectionSettings::knot_stride`]), the partials
//! ∂τ/∂q and ∂τ/∂q̇ ([`crate::robot::rnea_partials`]: closed form, one O(n²) pass) and one
//! CRBA (∂τ/∂q̈ = M), from which all `nv · functions` columns are combined; a 21- or 42-variable
//! Gauss–Newton solve. A trial point that the in-step search rejects costs its residuals only.

use std::sync::OnceLock;

use nalgebra::{DMatrix, Vector3};

use super::EvolveError;
use super::operator::{ACCELERATION_PENALTY, enforce_boundary, within_limits};
use super::optimizer::{LeastSquares, OptimizerOptions, OptimizerWorkspace, minimize_bounded};
use crate::motion::{GRID_SAMPLES, Interpolant, Trajectory};
use crate::robot::fingertip::{chord_removed_rms, fingertip_path};
use crate::robot::{
    RobotData, RobotModel, forward_kinematics, frame_jacobian, frame_position, mass_matrix, rnea,
    rnea_partials, tip_position,
};

mod edge;

/// Smooth corrections per joint in the evolution (`φ_0 … φ_2`: polynomials of degree 6 to 8).
pub const CORRECTION_FUNCTIONS: usize = 3;
/// Smooth corrections per joint of a request's correction (`φ_0 … φ_5`, up to degree 11). On
/// LOSO `default.json` and the 4 unseen people at a 3.5 mm band (docs/RESULTS.md): 4, 5, 6
/// functions gave 0.779×, 0.779×, 0.775× the quintic's torque on LOSO and 0.817×, 0.810×, 0.807×
/// on the unseen people, every answer optimised with 6; with 7 and 8, 3 and 9 of the 36 LOSO
/// answers were rougher than the bound and kept the synthesis. In the evolution four made
/// rougher primitives.
pub const REQUEST_CORRECTION_FUNCTIONS: usize = 6;
/// The most functions a correction can use (the size of the table of `φ_m`).
pub const MAX_CORRECTION_FUNCTIONS: usize = 6;
/// Hand weights tried by [`BandSearch::Ladder`], weak to strong, N·m per metre of hand deviation,
/// on the default robot: the first whose optimum is inside the band is returned. Times
/// [`CorrectionSettings::weight_scale`] (relative to the torque: the weight that holds a hand at a
/// given distance balances the torque's gradient, which grows with the cost; on the Panda the
/// fixed ladder ended at 200–400 after four to six solves, × 8 it gave the same database with 3.4×
/// fewer iterations).
pub const CORRECTION_WEIGHTS: [f64; 7] = [25.0, 50.0, 100.0, 200.0, 400.0, 1600.0, 6400.0];
/// The weights `γ` a request's correction tries, in order ([`CorrectionSettings::REQUEST`]:
/// `½γ∫‖q⃛‖²dt` in place of the evolution's acceleration term), (N·m·s³/rad)². The stage
/// (`generate::optimize`) returns the first correction as smooth as the primitives (acceleration
/// roughness and derivative agreement), so `γ` need not be large for the few reaches whose
/// correction turns fast: before this retry, at 1e-5 one or two of the 36 LOSO answers missed the
/// 3 % derivative agreement by 0.04–0.11 % and kept the synthesis.
///
/// The first, 1e-5, is the LOSO `default.json` torque minimum of the retrying search at a 3.5 mm
/// band (6e-6, 8e-6, 1e-5, 1.2e-5, 1.5e-5, 2e-5, 3e-5: 0.770×, 0.770×, 0.764×, 0.765×, 0.768×,
/// 0.771×, 0.775× the quintic's torque, every answer optimised, roughness ≤ 0.19); its answers'
/// squared jerk is 7× the people's (3e-5: 4.6×). The rule is LOSO's alone; the 4 unseen
/// people's figures are in docs/RESULTS.md. Earlier, with the ladder's search, 3e-5 had been
/// chosen as the smallest with the jerk within 5× the people's; with the evolution's `½β∫‖q̈‖²dt`, β = 0.1 is not small at the
/// margin (the penalised optimum cost more than the synthesis on 17 of 36 reaches at a 5 mm band)
/// and smaller β bought torque with more jerk than the jerk term does. The evolution keeps its
/// β = 0.1: evolved with β = 0.003 the database's answers were farther from people (LOSO 33.8
/// against 27.6 mm) and no cheaper.
pub const REQUEST_JERK_PENALTIES: [f64; 3] = [1e-5, 3e-5, 1e-4];
/// The first of [`REQUEST_JERK_PENALTIES`]: the `γ` of [`CorrectionSettings::REQUEST`].
pub const REQUEST_JERK_PENALTY: f64 = REQUEST_JERK_PENALTIES[0];

/// How [`correct_in_band`] weighs smoothness and searches the hand weight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CorrectionSettings {
    /// Smooth corrections per joint, 1 to [`MAX_CORRECTION_FUNCTIONS`].
    pub functions: usize,
    /// What decides what the torque leaves undecided: `½β∫‖q̈‖²dt` or `½γ∫‖q⃛‖²dt`.
    pub smoothing: Smoothing,
    /// How the hand weight is found.
    pub search: BandSearch,
    /// The objective's integrals on every `knot_stride`-th knot of the grid (trapezoid rule of
    /// `100 / knot_stride` intervals; a divisor of 100, else 1). The result is measured on every
    /// knot. A request uses 2: half the dynamics per evaluation, and on the LOSO reaches the same
    /// torque (7.299 against 7.305 on every knot) and hand distance to 0.01 mm; 4 let the
    /// jerk grow 5 % and the roughness toward its bound (docs/RESULTS.md).
    pub knot_stride: usize,
    /// The hand weights of [`BandSearch::Ladder`] ([`CORRECTION_WEIGHTS`]) and the limit weight
    /// are times this: √ of the robot's torque scale ([`crate::evolve::torque_scale`]), since the
    /// torque residuals they are weighed against grow with √(cost); 1 on the default robot.
    pub weight_scale: f64,
}

/// How [`correct_in_band`] finds the hand weight that holds the optimum in the band.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BandSearch {
    /// A solve per weight of [`CORRECTION_WEIGHTS`], weak to strong, each from `z = 0` (the start
    /// motion), until the optimum is inside: the first inside is returned.
    Ladder,
    /// One solve whose every Gauss–Newton step takes the weight that puts its linearised hand
    /// distance on [`EDGE_TARGET`] of the band (`edge.rs`). Exact when the start's ends are the
    /// anchor's (a request: the anchor is the start's own hand path), as the band is then the
    /// plain RMS distance.
    InStep,
}

/// The fraction of the band a [`BandSearch::InStep`] solve aims at. The linear model's hand
/// distance is the real one only at convergence: a step aimed at the edge lands up to 5 % beyond
/// it, and a point outside the band may not stop the solve. At 0.995 the LOSO requests took 8.5
/// accepted steps, at 0.95 6.2 (docs/RESULTS.md); the request's band is a bound, and what the
/// answer used of it is returned (`provenance.path_deviation_mm`).
pub const EDGE_TARGET: f64 = 0.95;

/// The smoothness term of a correction's objective.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Smoothing {
    /// `½β∫‖q̈‖²dt`, β in (N·m·s²/rad)².
    Acceleration(f64),
    /// `½γ∫‖q⃛‖²dt`, γ in (N·m·s³/rad)²; the jerk of the knots is `D1·D2` of the path.
    Jerk(f64),
}

impl CorrectionSettings {
    /// The genetic operator's second step: the anchored operator's `β`, the weight ladder alone
    /// (on another robot than the default, [`Self::with_torque_scale`] of it).
    pub const EVOLUTION: Self = Self {
        functions: CORRECTION_FUNCTIONS,
        smoothing: Smoothing::Acceleration(ACCELERATION_PENALTY),
        search: BandSearch::Ladder,
        knot_stride: 1,
        weight_scale: 1.0,
    };
    /// `optimize: true`: [`REQUEST_CORRECTION_FUNCTIONS`], [`REQUEST_JERK_PENALTY`], the weight
    /// chosen in every step ([`BandSearch::InStep`]) and the integrals on every second knot.
    pub const REQUEST: Self = Self {
        functions: REQUEST_CORRECTION_FUNCTIONS,
        smoothing: Smoothing::Jerk(REQUEST_JERK_PENALTY),
        search: BandSearch::InStep,
        knot_stride: 2,
        weight_scale: 1.0,
    };

    /// These settings on a robot whose reaches cost `torque_scale` times the default robot's
    /// ([`crate::evolve::torque_scale`]): the hand and limit weights times `√torque_scale`.
    #[must_use]
    pub fn with_torque_scale(self, torque_scale: f64) -> Self {
        Self {
            weight_scale: self.weight_scale * torque_scale.sqrt(),
            ..self
        }
    }
}

/// Weight of the limit penalty on the default robot, N·m per rad (and per rad/s): a violation
/// costs as much torque as 10³ N·m per radian, so the optimum stays inside, and the check after it
/// makes sure. Times [`CorrectionSettings::weight_scale`] (relative to the torque: the excess at
/// the optimum goes as the torque gradient over the weight², so a fixed weight let the Panda's
/// corrections end beyond a limit and 24 of its 36 first offspring be refused).
const LIMIT_WEIGHT: f64 = 1e3;
/// The penalty starts this far inside a joint's position limits, rad.
const LIMIT_MARGIN: f64 = 1e-3;
/// The penalty starts at this fraction of a joint's velocity limit.
const VELOCITY_MARGIN: f64 = 0.95;

/// The result of [`correct_in_band`].
#[derive(Debug, Clone, PartialEq)]
pub struct Correction {
    /// The corrected motion (the start's boundary conditions and duration).
    pub trajectory: Trajectory,
    /// Its torque cost `½∫‖τ‖²dt` on the knots (N²·m²·s).
    pub cost: f64,
    /// The start's torque cost on the knots.
    pub initial_cost: f64,
    /// Chord-removed RMS distance of its fingertip path to the anchor, mm.
    pub path_deviation_mm: f64,
    /// The hand weight of the returned optimum, N·m/m.
    pub weight: f64,
    /// Whether it is inside the band and within the joint and velocity limits.
    pub feasible: bool,
    /// Gauss–Newton iterations over every weight tried.
    pub iterations: usize,
}

/// `φ_m` on the grid, exact on the boundary functionals, scaled to a largest value of 1.
fn correction_functions() -> &'static [[f64; GRID_SAMPLES]; MAX_CORRECTION_FUNCTIONS] {
    static TABLE: OnceLock<[[f64; GRID_SAMPLES]; MAX_CORRECTION_FUNCTIONS]> = OnceLock::new();
    TABLE.get_or_init(|| {
        std::array::from_fn(|m| {
            let mut phi: [f64; GRID_SAMPLES] = std::array::from_fn(|k| {
                let s = k as f64 / (GRID_SAMPLES - 1) as f64;
                (s * (1.0 - s)).powi(3) * legendre(m, 2.0 * s - 1.0)
            });
            enforce_boundary(&mut phi, [0.0; 4]);
            let peak = phi.iter().fold(0.0_f64, |p, v| p.max(v.abs()));
            for v in &mut phi {
                *v /= peak;
            }
            phi
        })
    })
}

/// The Legendre polynomial `P_m(x)` (Bonnet's recursion).
fn legendre(m: usize, x: f64) -> f64 {
    let (mut p0, mut p1) = (1.0, x);
    if m == 0 {
        return p0;
    }
    for n in 1..m {
        let n = n as f64;
        let p2 = ((2.0 * n + 1.0) * x * p1 - n * p0) / (n + 1.0);
        p0 = p1;
        p1 = p2;
    }
    p1
}

/// The corrections with their normalised-time derivatives on the knots (one table for every
/// correction: it depends on the grid only).
struct Basis {
    phi: [[f64; GRID_SAMPLES]; MAX_CORRECTION_FUNCTIONS],
    phi1: [[f64; GRID_SAMPLES]; MAX_CORRECTION_FUNCTIONS],
    phi2: [[f64; GRID_SAMPLES]; MAX_CORRECTION_FUNCTIONS],
    phi3: [[f64; GRID_SAMPLES]; MAX_CORRECTION_FUNCTIONS],
}

impl Basis {
    fn get() -> &'static Self {
        static TABLE: OnceLock<Basis> = OnceLock::new();
        TABLE.get_or_init(Self::build)
    }

    fn build() -> Self {
        let grid = Interpolant::grid();
        let phi = *correction_functions();
        let derivative = |d: &DMatrix<f64>, f: &[f64; GRID_SAMPLES]| {
            let column = d * nalgebra::DVector::from_column_slice(f);
            std::array::from_fn(|k| column[k])
        };
        Self {
            phi,
            phi1: std::array::from_fn(|m| derivative(grid.d1(), &phi[m])),
            phi2: std::array::from_fn(|m| derivative(grid.d2(), &phi[m])),
            phi3: std::array::from_fn(|m| {
                let p2: [f64; GRID_SAMPLES] = derivative(grid.d2(), &phi[m]);
                derivative(grid.d1(), &p2)
            }),
        }
    }
}

/// The least-squares problem of one correction at one hand weight.
struct CorrectionProblem<'a> {
    model: &'a RobotModel,
    data: &'a mut RobotData,
    basis: &'a Basis,
    /// The start on the knots and its normalised-time derivatives.
    a: &'a DMatrix<f64>,
    a1: &'a DMatrix<f64>,
    a2: &'a DMatrix<f64>,
    anchor: &'a [Vector3<f64>],
    weight: f64,
    /// Corrections per joint used (the first of the table).
    functions: usize,
    /// The smoothness rows: `√β` on the accelerations, or `√γ` on the jerks `a3` of the start
    /// (`D1·D2·a`) and `φ_m'''`.
    smoothing: SmoothingRows<'a>,
    /// The start's duration, s.
    duration: f64,
    /// Every `stride`-th knot carries rows ([`CorrectionSettings::knot_stride`]).
    stride: usize,
    /// [`LIMIT_WEIGHT`] × [`CorrectionSettings::weight_scale`].
    limit_weight: f64,
    inv_t: f64,
    inv_t2: f64,
    sqrt_weights: [f64; GRID_SAMPLES],
    q: Vec<f64>,
    v: Vec<f64>,
    acc: Vec<f64>,
    /// ∂τ/∂q and ∂τ/∂q̇ at the current knot (nv × nv).
    dtau_dq: DMatrix<f64>,
    dtau_dv: DMatrix<f64>,
    /// Residuals and Jacobian at `z = 0` from the first weight's evaluation (shared by the
    /// weights of one correction: only their hand rows differ).
    at_start: &'a mut Option<(Vec<f64>, DMatrix<f64>)>,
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
struct StartPath {
    duration: f64,
    a: DMatrix<f64>,
    a1: DMatrix<f64>,
    a2: DMatrix<f64>,
    a3: DMatrix<f64>,
}

impl StartPath {
    fn new(start: &Trajectory, smoothing: Smoothing) -> Self {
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
    fn new(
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
        let mut sqrt_weights = super::operator::sqrt_trapezoid_weights(duration);
        if stride > 1 {
            // the trapezoid rule on every stride-th knot: the interior weights are stride·h
            let f = (stride as f64).sqrt();
            for w in &mut sqrt_weights {
                *w *= f;
            }
        }
        Self {
            model,
            data,
            basis: Basis::get(),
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
            inv_t: 1.0 / duration,
            inv_t2: 1.0 / (duration * duration),
            sqrt_weights,
            q: vec![0.0; nv],
            v: vec![0.0; nv],
            acc: vec![0.0; nv],
            dtau_dq: DMatrix::zeros(nv, nv),
            dtau_dv: DMatrix::zeros(nv, nv),
            at_start,
        }
    }
}

/// Residual rows per knot: torque (nv), hand (3), acceleration (nv), position limits (nv),
/// velocity limits (nv).
fn rows_per_knot(nv: usize) -> usize {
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
            self.q[j] = q;
            self.v[j] = v * self.inv_t;
            self.acc[j] = acc * self.inv_t2;
        }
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
    ) -> Result<(), EvolveError> {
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
    fn hand_rows(
        &mut self,
        k: usize,
        residuals: &mut [f64],
        jacobian: &mut DMatrix<f64>,
    ) -> Result<(), EvolveError> {
        let nv = self.model.nv();
        let hand = (k / self.stride) * rows_per_knot(nv) + nv;
        let c = self.sqrt_weights[k] * self.weight;
        forward_kinematics(self.model, self.data, &self.q)?;
        let tip = self.model.tip_frame();
        let d = frame_position(self.model, self.data, tip) - self.anchor[k];
        let jac = frame_jacobian(self.model, self.data, tip);
        for i in 0..3 {
            residuals[hand + i] = c * d[i];
            for j in 0..nv {
                for m in 0..self.functions {
                    jacobian[(hand + i, j * self.functions + m)] =
                        c * jac[(i, j)] * self.basis.phi[m][k];
                }
            }
        }
        Ok(())
    }

    /// Every row at `z`.
    fn evaluate_all(
        &mut self,
        z: &[f64],
        residuals: &mut [f64],
        jacobian: &mut DMatrix<f64>,
    ) -> Result<(), EvolveError> {
        jacobian.fill(0.0);
        for k in (0..GRID_SAMPLES).step_by(self.stride) {
            self.knot_rows(k, z, residuals, Some(&mut *jacobian))?;
        }
        Ok(())
    }

    /// Every residual at `z`, without the Jacobian (a trial point's: the dynamics without their
    /// partials). The residuals are those of [`Self::evaluate_all`] but for the torque rows,
    /// which come from [`rnea`] instead of [`rnea_partials`] (equal to round-off).
    fn residuals_only(&mut self, z: &[f64], residuals: &mut [f64]) -> Result<(), EvolveError> {
        for k in (0..GRID_SAMPLES).step_by(self.stride) {
            self.knot_rows(k, z, residuals, None)?;
        }
        Ok(())
    }

    /// The rows of knot `k` at `z`, and their Jacobian entries when `jacobian` is given (its other
    /// entries of those rows left as they are: zero after [`Self::evaluate_all`]'s fill).
    fn knot_rows(
        &mut self,
        k: usize,
        z: &[f64],
        residuals: &mut [f64],
        mut jacobian: Option<&mut DMatrix<f64>>,
    ) -> Result<(), EvolveError> {
        let nv = self.model.nv();
        let rows = rows_per_knot(nv);
        let (lower, upper, vmax) = (
            self.model.lower_limits(),
            self.model.upper_limits(),
            self.model.velocity_limits(),
        );
        self.state(k, z);
        let sw = self.sqrt_weights[k];
        let row = (k / self.stride) * rows;
        let hand = row + nv;
        if let Some(jacobian) = jacobian.as_deref_mut() {
            // torque: dτ is linear in (δq, δq̇, δq̈), so per knot the partials ∂τ/∂q and ∂τ/∂q̇
            // (2·nv directions, eight per pass) and M = ∂τ/∂q̈ (CRBA) give every column
            let tau = rnea_partials(
                self.model,
                self.data,
                &self.q,
                &self.v,
                &self.acc,
                &mut self.dtau_dq,
                &mut self.dtau_dv,
            )?;
            for i in 0..nv {
                residuals[row + i] = sw * tau[i];
            }
            let mass = mass_matrix(self.model, self.data, &self.q)?;
            for j in 0..nv {
                for m in 0..self.functions {
                    let (p0, p1, p2) = (
                        self.basis.phi[m][k],
                        self.basis.phi1[m][k] * self.inv_t,
                        self.basis.phi2[m][k] * self.inv_t2,
                    );
                    let column = j * self.functions + m;
                    for i in 0..nv {
                        jacobian[(row + i, column)] = sw
                            * (self.dtau_dq[(i, j)] * p0
                                + self.dtau_dv[(i, j)] * p1
                                + mass[(i, j)] * p2);
                    }
                }
            }
            self.hand_rows(k, residuals, jacobian)?;
        } else {
            let tau = rnea(self.model, self.data, &self.q, &self.v, &self.acc)?;
            for i in 0..nv {
                residuals[row + i] = sw * tau[i];
            }
            let c = sw * self.weight;
            let d = tip_position(self.model, self.data, &self.q)? - self.anchor[k];
            for i in 0..3 {
                residuals[hand + i] = c * d[i];
            }
        }
        // acceleration, position and velocity limits: one joint each
        let (accel, limit, speed) = (hand + 3, hand + 3 + nv, hand + 3 + 2 * nv);
        let cl = sw * self.limit_weight;
        for j in 0..nv {
            residuals[accel + j] = match self.smoothing {
                SmoothingRows::Acceleration { sqrt_beta } => sw * sqrt_beta * self.acc[j],
                SmoothingRows::Jerk { sqrt_gamma, a3 } => {
                    let mut jerk = a3[(k, j)];
                    for m in 0..self.functions {
                        jerk += z[j * self.functions + m] * self.basis.phi3[m][k];
                    }
                    sw * sqrt_gamma * jerk * self.inv_t2 * self.inv_t
                }
            };
            let (r, q_active) = excess(
                self.q[j],
                lower[j] + LIMIT_MARGIN,
                upper[j] - LIMIT_MARGIN,
                cl,
            );
            residuals[limit + j] = r;
            let bound = VELOCITY_MARGIN * vmax[j];
            let (r, v_active) = if bound.is_finite() && bound > 0.0 {
                excess(self.v[j], -bound, bound, cl)
            } else {
                (0.0, false)
            };
            residuals[speed + j] = r;
            let Some(jacobian) = jacobian.as_deref_mut() else {
                continue;
            };
            for m in 0..self.functions {
                let column = j * self.functions + m;
                jacobian[(accel + j, column)] = match self.smoothing {
                    SmoothingRows::Acceleration { sqrt_beta } => {
                        sw * sqrt_beta * self.basis.phi2[m][k] * self.inv_t2
                    }
                    SmoothingRows::Jerk { sqrt_gamma, .. } => {
                        sw * sqrt_gamma * self.basis.phi3[m][k] * self.inv_t2 * self.inv_t
                    }
                };
                if q_active {
                    jacobian[(limit + j, column)] = cl * self.basis.phi[m][k];
                }
                if v_active {
                    jacobian[(speed + j, column)] = cl * self.basis.phi1[m][k] * self.inv_t;
                }
            }
        }
        Ok(())
    }
}

/// The least-torque correction of `start` whose fingertip stays within `band_mm` (chord-removed
/// RMS) of `anchor` (`GRID_SAMPLES` points, m, base frame), with `settings`: see the module docs.
/// When no weight brings the optimum inside the band, the strongest weight's optimum is returned
/// marked infeasible; the caller keeps `start` then.
///
/// # Errors
/// [`EvolveError::Dimension`] for an anchor of the wrong length or a start of the wrong joint
/// count; [`EvolveError::Robot`] from the dynamics; [`EvolveError::Motion`] if a corrected path is
/// not a valid trajectory.
pub fn correct_in_band(
    model: &RobotModel,
    data: &mut RobotData,
    start: &Trajectory,
    anchor: &[Vector3<f64>],
    band_mm: f64,
    options: &OptimizerOptions,
    settings: &CorrectionSettings,
) -> Result<Correction, EvolveError> {
    let nv = model.nv();
    for (name, expected, got) in [
        ("anchor path", GRID_SAMPLES, anchor.len()),
        ("start joints", nv, start.samples().ncols()),
    ] {
        if expected != got {
            return Err(EvolveError::Dimension {
                name,
                expected,
                got,
            });
        }
    }
    let path = StartPath::new(start, settings.smoothing);
    let duration = path.duration;
    let initial_cost = crate::database::torque_cost(model, data, start)?;
    let functions = settings.functions.clamp(1, MAX_CORRECTION_FUNCTIONS);
    let n = nv * functions;
    let mut at_start = None;
    let mut problem = CorrectionProblem::new(model, data, &path, anchor, settings, &mut at_start);
    if settings.search == BandSearch::InStep {
        let per_mm2 = hand_rows_per_mm2(duration);
        let (target, limit) = (
            per_mm2 * (EDGE_TARGET * band_mm).powi(2),
            per_mm2 * band_mm * band_mm,
        );
        let mut z = vec![0.0; n];
        let report = edge::solve_on_edge(&mut problem, &mut z, target, limit, options)?;
        let mut correction = problem.correction(&z, band_mm, initial_cost, report.weight)?;
        correction.iterations = report.iterations;
        return Ok(correction);
    }
    let (lower, upper) = (vec![f64::NEG_INFINITY; n], vec![f64::INFINITY; n]);
    let mut workspace = OptimizerWorkspace::new(problem.residual_count(), n);
    let mut iterations = 0;
    let mut closest = None::<Correction>;
    for weight in CORRECTION_WEIGHTS {
        let weight = weight * settings.weight_scale;
        let mut z = vec![0.0; n];
        problem.weight = weight;
        iterations += minimize_bounded(
            &mut problem,
            &mut z,
            &lower,
            &upper,
            options,
            &mut workspace,
        )?
        .iterations;
        let mut correction = problem.correction(&z, band_mm, initial_cost, weight)?;
        if correction.path_deviation_mm <= band_mm {
            correction.iterations = iterations;
            return Ok(correction);
        }
        closest = Some(correction);
    }
    let mut closest = closest.expect("CORRECTION_WEIGHTS is not empty");
    closest.iterations = iterations;
    Ok(closest)
}

/// `‖r_H‖²` of the hand rows at weight 1 per mm² of chord-removed RMS hand distance, for a motion
/// of `duration` seconds whose ends are the anchor's: `Σ_k w_k‖d_k‖² = h·Σ_k‖d_k‖²` (the ends' `d`
/// is 0) `= h·K·RMS²`.
fn hand_rows_per_mm2(duration: f64) -> f64 {
    1e-6 * duration / (GRID_SAMPLES - 1) as f64 * GRID_SAMPLES as f64
}

impl CorrectionProblem<'_> {
    /// The corrected motion at `z`, measured: its torque cost, hand distance and feasibility
    /// (`iterations` left 0).
    fn correction(
        &mut self,
        z: &[f64],
        band_mm: f64,
        initial_cost: f64,
        weight: f64,
    ) -> Result<Correction, EvolveError> {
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
            feasible: inside && within_limits(self.model, &trajectory),
            trajectory,
            cost,
            initial_cost,
            path_deviation_mm,
            weight,
            iterations: 0,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evolve::operator::tests::synthetic_trajectory;
    use crate::robot::RobotModel;

    fn model() -> RobotModel {
        RobotModel::default_robot()
    }

    #[test]
    fn corrections_vanish_with_their_slope_at_both_ends_on_the_spline() {
        let grid = Interpolant::grid();
        for phi in correction_functions() {
            let l = grid.boundary_functionals(phi);
            for v in l {
                assert!(v.abs() < 1e-12, "{l:?}");
            }
            assert!((phi.iter().fold(0.0_f64, |p, v| p.max(v.abs())) - 1.0).abs() < 1e-12);
        }
        assert!((legendre(3, 0.5) - (-0.4375)).abs() < 1e-15);
    }

    #[test]
    fn the_jacobian_matches_finite_differences_of_the_residuals() {
        let model = model();
        let mut data = model.make_data();
        let start = synthetic_trajectory(&model, 1);
        let anchor: Vec<Vector3<f64>> = fingertip_path(&model, &mut data, start.samples())
            .unwrap()
            .iter()
            .map(|x| x + Vector3::new(0.01, -0.02, 0.005))
            .collect();
        // both smoothness terms (the evolution's accelerations and a request's jerks), and a
        // request's every second knot
        for (smoothing, knot_stride) in [
            (Smoothing::Acceleration(ACCELERATION_PENALTY), 1),
            (Smoothing::Jerk(REQUEST_JERK_PENALTY), 1),
            (Smoothing::Jerk(REQUEST_JERK_PENALTY), 2),
        ] {
            let settings = CorrectionSettings {
                functions: MAX_CORRECTION_FUNCTIONS,
                smoothing,
                search: BandSearch::Ladder,
                knot_stride,
                weight_scale: 1.0,
            };
            let path = StartPath::new(&start, smoothing);
            let mut at_start = None;
            let mut problem =
                CorrectionProblem::new(&model, &mut data, &path, &anchor, &settings, &mut at_start);
            problem.weight = 100.0;
            problem.sqrt_weights = [0.1; GRID_SAMPLES];
            let (m, n) = (problem.residual_count(), problem.variable_count());
            let z: Vec<f64> = (0..n).map(|i| 0.01 * ((i as f64) * 0.7).sin()).collect();
            let mut r = vec![0.0; m];
            let mut jac = DMatrix::zeros(m, n);
            problem.evaluate(&z, &mut r, &mut jac).unwrap();
            // a trial point's residuals without the partials: the same to round-off
            let mut only = vec![0.0; m];
            problem.residuals_only(&z, &mut only).unwrap();
            for (i, (x, y)) in r.iter().zip(&only).enumerate() {
                assert!(
                    (x - y).abs() <= 1e-12 * (1.0 + x.abs()),
                    "row {i}: {x} vs {y}"
                );
            }
            let (mut rp, mut rm) = (vec![0.0; m], vec![0.0; m]);
            let mut scratch = DMatrix::zeros(m, n);
            let eps = 1e-6;
            for c in 0..n {
                let mut zp = z.clone();
                zp[c] += eps;
                problem.evaluate(&zp, &mut rp, &mut scratch).unwrap();
                let mut zm = z.clone();
                zm[c] -= eps;
                problem.evaluate(&zm, &mut rm, &mut scratch).unwrap();
                for i in 0..m {
                    let fd = (rp[i] - rm[i]) / (2.0 * eps);
                    let scale = 1.0 + fd.abs().max(jac[(i, c)].abs());
                    assert!(
                        (fd - jac[(i, c)]).abs() <= 1e-5 * scale,
                        "row {i} column {c}: analytic {} vs central difference {fd}",
                        jac[(i, c)]
                    );
                }
            }
            // the start's rows are shared between weights: a second weight's evaluation at z = 0 from
            // them has the bits of a fresh one
            let zero = vec![0.0; n];
            problem.evaluate(&zero, &mut r, &mut jac).unwrap();
            assert!(
                problem.at_start.is_some(),
                "the first evaluation at z = 0 is kept"
            );
            problem.weight = 400.0;
            problem.evaluate(&zero, &mut rp, &mut scratch).unwrap();
            *problem.at_start = None;
            problem.evaluate(&zero, &mut rm, &mut jac).unwrap();
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&rp), bits(&rm));
            assert_eq!(bits(scratch.as_slice()), bits(jac.as_slice()));
            assert_ne!(bits(&rp), bits(&r), "the hand rows follow the weight");
        }
    }

    #[test]
    fn the_torque_scale_multiplies_the_ladder_and_the_limit_weight_by_its_root() {
        let model = model();
        let mut data = model.make_data();
        let start = synthetic_trajectory(&model, 0);
        let anchor = fingertip_path(&model, &mut data, start.samples()).unwrap();
        let settings = CorrectionSettings::EVOLUTION.with_torque_scale(16.0);
        assert_eq!(settings.weight_scale, 4.0);
        assert_eq!(
            CorrectionSettings::EVOLUTION.with_torque_scale(1.0),
            CorrectionSettings::EVOLUTION
        );
        let path = StartPath::new(&start, settings.smoothing);
        let mut at_start = None;
        let problem =
            CorrectionProblem::new(&model, &mut data, &path, &anchor, &settings, &mut at_start);
        assert_eq!(problem.limit_weight, 4.0 * LIMIT_WEIGHT);
        // the ladder's weights are the table's times 4: the returned one is among them
        let out = correct_in_band(
            &model,
            &mut data,
            &start,
            &anchor,
            5.0,
            &OptimizerOptions::default(),
            &settings,
        )
        .unwrap();
        assert!(
            CORRECTION_WEIGHTS.iter().any(|w| 4.0 * w == out.weight),
            "{} is not a scaled ladder weight",
            out.weight
        );
    }

    #[test]
    fn a_correction_keeps_the_ends_the_band_and_never_leaves_the_start_costlier() {
        let model = model();
        let mut data = model.make_data();
        for p in 0..3 {
            let start = synthetic_trajectory(&model, p);
            let anchor = fingertip_path(&model, &mut data, start.samples()).unwrap();
            let out = correct_in_band(
                &model,
                &mut data,
                &start,
                &anchor,
                5.0,
                &OptimizerOptions::default(),
                &CorrectionSettings::REQUEST,
            )
            .unwrap();
            let (s, c) = (start.samples(), out.trajectory.samples());
            let grid = Interpolant::grid();
            for j in 0..model.nv() {
                let (ls, lc) = (
                    grid.boundary_functionals(s.column(j).as_slice()),
                    grid.boundary_functionals(c.column(j).as_slice()),
                );
                for i in 0..4 {
                    assert!((ls[i] - lc[i]).abs() < 1e-9, "joint {j}: {ls:?} vs {lc:?}");
                }
            }
            assert!(out.path_deviation_mm <= 5.0 || !out.feasible);
            let recomputed =
                1e3 * chord_removed_rms(&fingertip_path(&model, &mut data, c).unwrap(), &anchor);
            assert!((recomputed - out.path_deviation_mm).abs() < 1e-9);
            assert!(
                (out.initial_cost
                    - crate::database::torque_cost(&model, &mut data, &start).unwrap())
                .abs()
                    < 1e-12
            );
            if out.feasible {
                assert!(
                    out.cost < out.initial_cost,
                    "reach {p}: {} ≥ {}",
                    out.cost,
                    out.initial_cost
                );
            }
        }
    }

    #[test]
    fn the_in_step_search_ends_on_the_band_edge_at_a_stationary_point_of_its_weight() {
        let model = model();
        let mut data = model.make_data();
        let nv = model.nv();
        let n = nv * REQUEST_CORRECTION_FUNCTIONS;
        let options = OptimizerOptions {
            tolerance: 1e-3,
            ..OptimizerOptions::default()
        };
        let mut binding = 0;
        for p in 0..3 {
            let start = synthetic_trajectory(&model, p);
            let anchor = fingertip_path(&model, &mut data, start.samples()).unwrap();
            let path = StartPath::new(&start, Smoothing::Jerk(REQUEST_JERK_PENALTY));
            let duration = path.duration;
            for band in [1.0, 4.0] {
                // through the public entry: feasible, inside, cheaper than the start
                let out = correct_in_band(
                    &model,
                    &mut data,
                    &start,
                    &anchor,
                    band,
                    &options,
                    &CorrectionSettings::REQUEST,
                )
                .unwrap();
                assert!(out.feasible, "reach {p}, band {band}: {out:?}");
                assert!(out.path_deviation_mm <= band && out.cost < out.initial_cost);
                // the solver itself, on every knot: the edge, and no descent left at its weight
                let mut at_start = None;
                // every knot: the fixed point of the objective the result is measured on
                let every_knot = CorrectionSettings {
                    knot_stride: 1,
                    ..CorrectionSettings::REQUEST
                };
                let mut problem = CorrectionProblem::new(
                    &model,
                    &mut data,
                    &path,
                    &anchor,
                    &every_knot,
                    &mut at_start,
                );
                let per_mm2 = hand_rows_per_mm2(duration);
                let target = per_mm2 * (EDGE_TARGET * band).powi(2);
                let mut z = vec![0.0; n];
                // a tight tolerance: the fixed point itself, not where a request stops
                let report = edge::solve_on_edge(
                    &mut problem,
                    &mut z,
                    target,
                    per_mm2 * band * band,
                    &OptimizerOptions {
                        tolerance: 1e-7,
                        max_iterations: 400,
                        ..OptimizerOptions::default()
                    },
                )
                .unwrap();
                let m = problem.residual_count();
                let (mut r, mut jac) = (vec![0.0; m], DMatrix::zeros(m, n));
                problem.evaluate(&z, &mut r, &mut jac).unwrap();
                let hand: f64 = (0..m)
                    .filter(|row| (nv..nv + 3).contains(&(row % rows_per_knot(nv))))
                    .map(|row| r[row] * r[row])
                    .sum();
                assert!(
                    hand <= per_mm2 * band * band,
                    "reach {p}, band {band}: outside"
                );
                if report.weight == 0.0 {
                    continue;
                }
                binding += 1;
                assert!(
                    hand >= 0.9 * target,
                    "reach {p}, band {band}: {hand:e} is not on the edge {target:e}"
                );
                // a KKT point: the penalised problem at the returned weight, solved tightly from
                // the result, has nothing left to gain
                problem.weight = report.weight;
                let mut tight = z.clone();
                let (lower, upper) = (vec![f64::NEG_INFINITY; n], vec![f64::INFINITY; n]);
                let polished = minimize_bounded(
                    &mut problem,
                    &mut tight,
                    &lower,
                    &upper,
                    &OptimizerOptions {
                        tolerance: 1e-9,
                        max_iterations: 200,
                        ..OptimizerOptions::default()
                    },
                    &mut OptimizerWorkspace::new(m, n),
                )
                .unwrap();
                let gain = (polished.initial_cost - polished.cost) / polished.initial_cost;
                assert!(
                    gain < 1e-4,
                    "reach {p}, band {band}: {gain:e} of the penalised cost left at ω {}",
                    report.weight
                );
            }
        }
        assert!(binding > 0, "no case where the band binds");
    }
}
