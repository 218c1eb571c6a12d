//! The least-squares rows of one correction at one hand weight: torque and hand per dynamics node
//! (the knots with rows, or a request's Gauss–Legendre nodes), smoothness and the position and
//! velocity limits as penalties per knot with rows ([`RowLayout`]); and the measured result at a
//! solution.

use nalgebra::{DMatrix, Vector3};

use super::CorrectError;
use super::functions::{FunctionTable, GaussTable, MAX_GAUSS_NODES};
use super::limits::trajectory_within_limits;
use super::settings::{
    Correction, CorrectionSettings, Kernels, LIMIT_MARGIN, LIMIT_WEIGHT, MAX_CORRECTION_FUNCTIONS,
    Smoothing, VELOCITY_MARGIN,
};
use super::solver::LeastSquares;
use crate::motion::{GRID_SAMPLES, Interpolant, Trajectory, sqrt_trapezoid_weights};
use crate::robot::fingertip::{chord_removed_rms, fingertip_path};
use crate::robot::{
    RobotData, RobotModel, forward_kinematics, frame_jacobian, frame_position, mass_matrix,
    rnea_many, rnea_partials, tip_position,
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
    /// The in-step search's arithmetic ([`CorrectionSettings::kernels`]).
    pub(super) kernels: Kernels,
    /// The knots' time scalings, trapezoid weights (on every `stride`-th knot) and state.
    pub(super) knot: KnotState,
    /// Where the torque and hand rows are ([`CorrectionSettings::dynamics_nodes`]).
    nodes: Nodes,
    /// Where every row is.
    pub(super) layout: RowLayout,
    /// ∂τ/∂q and ∂τ/∂q̇ at the current knot (nv × nv).
    dtau_dq: DMatrix<f64>,
    dtau_dv: DMatrix<f64>,
    /// Every dynamics node's state and torque, node-major, for [`rnea_many`] (a trial point's
    /// torque rows).
    batch: NodeBatch,
    /// Residuals and Jacobian at `z = 0` from the first weight's evaluation (shared by the
    /// weights of one correction: only their hand rows differ).
    pub(super) at_start: &'a mut Option<(Vec<f64>, DMatrix<f64>)>,
}

/// Where a [`CorrectionProblem`]'s torque and hand rows are taken.
enum Nodes {
    /// On the knots with rows, with the smoothness and limit rows.
    Knots,
    /// On Gauss–Legendre nodes between the knots: the rule, and the start and the anchor there.
    Gauss {
        table: &'static GaussTable,
        /// `√(T·w_g)`.
        sqrt_weights: Vec<f64>,
        /// The start's value, first and second normalised-time derivative, node-major
        /// (`g·nv + j`).
        a: Vec<[f64; 3]>,
        /// The anchor, by the spline of each coordinate.
        anchor: Vec<Vector3<f64>>,
    },
}

/// Where a problem's rows are: per dynamics node its torque (nv) and hand (3) rows, per knot with
/// rows its one-joint rows (smoothness, position limits, velocity limits: nv each). On the knots
/// (`interleaved`: a knot's rows together, [`rows_per_knot`] of them, the nodes being the knots);
/// on Gauss–Legendre nodes every node's rows first, then every knot's.
#[derive(Debug, Clone, Copy)]
pub(super) struct RowLayout {
    pub(super) nv: usize,
    /// Nodes with torque and hand rows.
    pub(super) nodes: usize,
    /// Knots with one-joint rows.
    pub(super) knots: usize,
    pub(super) interleaved: bool,
}

impl RowLayout {
    /// All rows.
    pub(super) fn rows(&self) -> usize {
        self.nodes * (self.nv + 3) + self.knots * 3 * self.nv
    }

    /// The first torque row of `node`; its hand rows follow its `nv` torque rows.
    pub(super) fn torque_row(&self, node: usize) -> usize {
        if self.interleaved {
            node * rows_per_knot(self.nv)
        } else {
            node * (self.nv + 3)
        }
    }

    /// The first hand row of `node`.
    pub(super) fn hand_row(&self, node: usize) -> usize {
        self.torque_row(node) + self.nv
    }

    /// The first one-joint row of `knot` (knots with rows counted).
    pub(super) fn one_joint_row(&self, knot: usize) -> usize {
        if self.interleaved {
            knot * rows_per_knot(self.nv) + self.nv + 3
        } else {
            self.nodes * (self.nv + 3) + knot * 3 * self.nv
        }
    }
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
        let knots = (GRID_SAMPLES - 1) / stride + 1;
        let nodes = match settings.dynamics_nodes.min(MAX_GAUSS_NODES) {
            0 => Nodes::Knots,
            n => Nodes::gauss(GaussTable::get(n), path, anchor, duration),
        };
        let layout = RowLayout {
            nv,
            nodes: match &nodes {
                Nodes::Knots => knots,
                Nodes::Gauss { table, .. } => table.s.len(),
            },
            knots,
            interleaved: matches!(nodes, Nodes::Knots),
        };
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
            kernels: settings.kernels,
            knot,
            nodes,
            layout,
            dtau_dq: DMatrix::zeros(nv, nv),
            dtau_dv: DMatrix::zeros(nv, nv),
            batch: NodeBatch::default(),
            at_start,
        }
    }
}

/// States and torques of many dynamics nodes, node-major (`node · nv + joint`).
#[derive(Default)]
struct NodeBatch {
    q: Vec<f64>,
    v: Vec<f64>,
    acc: Vec<f64>,
    tau: Vec<f64>,
}

impl Nodes {
    /// `table`'s nodes for the start `path` and `anchor` (on the grid) of `duration` seconds.
    fn gauss(
        table: &'static GaussTable,
        path: &StartPath,
        anchor: &[Vector3<f64>],
        duration: f64,
    ) -> Self {
        let grid = Interpolant::grid();
        let nv = path.a.ncols();
        let mut a = vec![[0.0; 3]; table.s.len() * nv];
        for j in 0..nv {
            let column = j * GRID_SAMPLES..(j + 1) * GRID_SAMPLES;
            let (y, curvature) = (
                &path.a.as_slice()[column.clone()],
                &path.a2.as_slice()[column],
            );
            for (g, &s) in table.s.iter().enumerate() {
                let (v, d1, d2) = grid.eval(y, curvature, s);
                a[g * nv + j] = [v, d1, d2];
            }
        }
        let mut at_nodes = vec![Vector3::zeros(); table.s.len()];
        let (mut y, mut curvature) = ([0.0; GRID_SAMPLES], [0.0; GRID_SAMPLES]);
        for i in 0..3 {
            for (value, x) in y.iter_mut().zip(anchor) {
                *value = x[i];
            }
            grid.curvatures_into(&y, &mut curvature);
            for (x, &s) in at_nodes.iter_mut().zip(&table.s) {
                x[i] = grid.eval(&y, &curvature, s).0;
            }
        }
        Nodes::Gauss {
            table,
            sqrt_weights: table.w.iter().map(|w| (w * duration).sqrt()).collect(),
            a,
            anchor: at_nodes,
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
    /// Joint state at knot `k` of the grid.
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

    /// Joint state at dynamics node `node` (on the knots: knot `node · stride`).
    fn node_state(&mut self, node: usize, z: &[f64]) {
        let Nodes::Gauss { table, a, .. } = &self.nodes else {
            return self.state(node * self.stride, z);
        };
        let nv = self.model.nv();
        for j in 0..nv {
            let [mut q, mut v, mut acc] = a[node * nv + j];
            for m in 0..self.functions {
                let zm = z[j * self.functions + m];
                let [p0, p1, p2] = table.phi[node][m];
                q += zm * p0;
                v += zm * p1;
                acc += zm * p2;
            }
            self.knot.set(j, q, v, acc);
        }
    }

    /// At dynamics node `node`: `√w`, the anchor, and each function's value and physical-time
    /// derivatives.
    fn node_terms(&self, node: usize) -> (f64, Vector3<f64>, [[f64; 3]; MAX_CORRECTION_FUNCTIONS]) {
        let (inv_t, inv_t2) = (self.knot.inv_t, self.knot.inv_t2);
        match &self.nodes {
            Nodes::Knots => {
                let k = node * self.stride;
                let b = self.basis;
                (
                    self.knot.sqrt_weights[k],
                    self.anchor[k],
                    std::array::from_fn(|m| {
                        [b.phi[m][k], b.phi1[m][k] * inv_t, b.phi2[m][k] * inv_t2]
                    }),
                )
            }
            Nodes::Gauss {
                table,
                sqrt_weights,
                anchor,
                ..
            } => {
                let phi = &table.phi[node];
                (
                    sqrt_weights[node],
                    anchor[node],
                    std::array::from_fn(|m| [phi[m][0], phi[m][1] * inv_t, phi[m][2] * inv_t2]),
                )
            }
        }
    }
}

/// Where [`CorrectionProblem::evaluate_all`] writes a row's Jacobian entries (`node` counts the
/// dynamics nodes, `knot` the knots with rows, `column` is `joint · functions + function`).
pub(super) trait JacobianRows {
    /// The torque rows' entries of `column`, `nv` of them.
    fn torque(&mut self, layout: &RowLayout, node: usize, column: usize) -> &mut [f64];
    /// Hand row `i` (0…2), `column`.
    fn hand(&mut self, layout: &RowLayout, node: usize, i: usize, column: usize) -> &mut f64;
    /// One-joint row `i` (0…3·nv: smoothness, position limit, velocity limit; joint `i mod nv`),
    /// its joint's function `m`, which is `column`.
    fn one_joint(
        &mut self,
        layout: &RowLayout,
        knot: usize,
        i: usize,
        m: usize,
        column: usize,
    ) -> &mut f64;
}

/// The whole `rows × variables` matrix, rows as the [`RowLayout`] places them.
impl JacobianRows for DMatrix<f64> {
    fn torque(&mut self, layout: &RowLayout, node: usize, column: usize) -> &mut [f64] {
        let start = column * self.nrows() + layout.torque_row(node);
        &mut self.as_mut_slice()[start..start + layout.nv]
    }

    fn hand(&mut self, layout: &RowLayout, node: usize, i: usize, column: usize) -> &mut f64 {
        &mut self[(layout.hand_row(node) + i, column)]
    }

    fn one_joint(
        &mut self,
        layout: &RowLayout,
        knot: usize,
        i: usize,
        _m: usize,
        column: usize,
    ) -> &mut f64 {
        &mut self[(layout.one_joint_row(knot) + i, column)]
    }
}

/// The Jacobian in the blocks the in-step band search multiplies out (`band_edge`), written there
/// directly: the torque rows and the hand rows gathered (column-major, `nv·nodes` and `3·nodes`
/// rows), and a one-joint row's `functions` entries of its own joint (the other joints' are 0).
/// Instead of a 1581 × 42 matrix gathered after each evaluation: 42.0 → 40.6 M instructions a
/// request (callgrind, `profile_loop optimize 36`), the same bits.
pub(super) struct SplitJacobian {
    /// The torque rows, `nv·nodes × variables`.
    pub(super) torque: Vec<f64>,
    /// The hand rows, `3·nodes × variables`.
    pub(super) hand: Vec<f64>,
    /// Per knot and one-joint row (`3·nv` a knot), its joint's `functions` entries.
    pub(super) one_joint: Vec<f64>,
    nodes: usize,
    functions: usize,
}

impl SplitJacobian {
    /// Zero blocks for `layout` with `functions` a joint.
    pub(super) fn new(layout: &RowLayout, functions: usize) -> Self {
        let (nv, nodes, knots) = (layout.nv, layout.nodes, layout.knots);
        let n = nv * functions;
        Self {
            torque: vec![0.0; nv * nodes * n],
            hand: vec![0.0; 3 * nodes * n],
            one_joint: vec![0.0; knots * 3 * nv * functions],
            nodes,
            functions,
        }
    }
}

impl JacobianRows for SplitJacobian {
    fn torque(&mut self, layout: &RowLayout, node: usize, column: usize) -> &mut [f64] {
        let nv = layout.nv;
        let start = column * nv * self.nodes + node * nv;
        &mut self.torque[start..start + nv]
    }

    fn hand(&mut self, _layout: &RowLayout, node: usize, i: usize, column: usize) -> &mut f64 {
        &mut self.hand[column * 3 * self.nodes + 3 * node + i]
    }

    fn one_joint(
        &mut self,
        layout: &RowLayout,
        knot: usize,
        i: usize,
        m: usize,
        _column: usize,
    ) -> &mut f64 {
        &mut self.one_joint[(knot * 3 * layout.nv + i) * self.functions + m]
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
        self.layout.rows()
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
            for node in 0..self.layout.nodes {
                self.node_state(node, z);
                self.hand_rows(node, residuals, jacobian)?;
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
    /// The hand rows of dynamics node `node` (its state already set): the fingertip's distance to
    /// the anchor, weighted.
    fn hand_rows<J: JacobianRows>(
        &mut self,
        node: usize,
        residuals: &mut [f64],
        jacobian: &mut J,
    ) -> Result<(), CorrectError> {
        let nv = self.model.nv();
        let layout = self.layout;
        let hand = layout.hand_row(node);
        let (sw, anchor, phi) = self.node_terms(node);
        let c = sw * self.weight;
        forward_kinematics(self.model, self.data, &self.knot.q)?;
        let tip = self.model.tip_frame();
        let d = frame_position(self.model, self.data, tip) - anchor;
        let jac = frame_jacobian(self.model, self.data, tip);
        for i in 0..3 {
            residuals[hand + i] = c * d[i];
            for j in 0..nv {
                for (m, p) in phi.iter().enumerate().take(self.functions) {
                    *jacobian.hand(&layout, node, i, j * self.functions + m) =
                        c * jac[(i, j)] * p[0];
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
        self.rows(z, residuals, Some(jacobian))
    }

    /// Every residual at `z`, without the Jacobian (a trial point's: the dynamics without their
    /// partials). The residuals are those of [`Self::evaluate_all`] but for the torque rows,
    /// which come from [`rnea_many`] instead of [`rnea_partials`] (equal to round-off).
    pub(super) fn residuals_only(
        &mut self,
        z: &[f64],
        residuals: &mut [f64],
    ) -> Result<(), CorrectError> {
        self.rows(z, residuals, None::<&mut DMatrix<f64>>)
    }

    /// Every row at `z`, with the Jacobian entries when `jacobian` is given: on the knots a knot's
    /// rows together, with Gauss–Legendre nodes every node's and then every knot's. Without the
    /// Jacobian (a trial point) the dynamics rows of every node come first, in one batch.
    fn rows<J: JacobianRows>(
        &mut self,
        z: &[f64],
        residuals: &mut [f64],
        jacobian: Option<&mut J>,
    ) -> Result<(), CorrectError> {
        match jacobian {
            None => {
                self.batched_dynamics_rows(z, residuals)?;
                for knot in 0..self.layout.knots {
                    self.state(knot * self.stride, z);
                    self.one_joint_rows(knot, z, residuals, None::<&mut J>);
                }
            }
            Some(jacobian) if self.layout.interleaved => {
                for knot in 0..self.layout.knots {
                    self.state(knot * self.stride, z);
                    self.dynamics_rows(knot, residuals, jacobian)?;
                    self.one_joint_rows(knot, z, residuals, Some(&mut *jacobian));
                }
            }
            Some(jacobian) => {
                for node in 0..self.layout.nodes {
                    self.node_state(node, z);
                    self.dynamics_rows(node, residuals, jacobian)?;
                }
                for knot in 0..self.layout.knots {
                    self.state(knot * self.stride, z);
                    self.one_joint_rows(knot, z, residuals, Some(&mut *jacobian));
                }
            }
        }
        Ok(())
    }

    /// The torque and hand rows of every dynamics node at `z`, without their Jacobian: the
    /// torques of all nodes in one [`rnea_many`] (the bits of [`rnea`] node by node, four nodes
    /// a pass), then the hand.
    fn batched_dynamics_rows(
        &mut self,
        z: &[f64],
        residuals: &mut [f64],
    ) -> Result<(), CorrectError> {
        let nv = self.model.nv();
        let layout = self.layout;
        let len = layout.nodes * nv;
        let mut batch = std::mem::take(&mut self.batch);
        for v in [&mut batch.q, &mut batch.v, &mut batch.acc, &mut batch.tau] {
            v.resize(len, 0.0);
        }
        for node in 0..layout.nodes {
            self.node_state(node, z);
            let at = node * nv..(node + 1) * nv;
            batch.q[at.clone()].copy_from_slice(&self.knot.q);
            batch.v[at.clone()].copy_from_slice(&self.knot.v);
            batch.acc[at].copy_from_slice(&self.knot.acc);
        }
        let torques = rnea_many(
            self.model,
            self.data,
            &batch.q,
            &batch.v,
            &batch.acc,
            &mut batch.tau,
        );
        let hands = torques.map_err(CorrectError::from).and_then(|()| {
            for node in 0..layout.nodes {
                let (row, hand) = (layout.torque_row(node), layout.hand_row(node));
                let (sw, anchor, _) = self.node_terms(node);
                let tau = &batch.tau[node * nv..(node + 1) * nv];
                for i in 0..nv {
                    residuals[row + i] = sw * tau[i];
                }
                let c = sw * self.weight;
                let d = tip_position(self.model, self.data, &batch.q[node * nv..(node + 1) * nv])?
                    - anchor;
                for i in 0..3 {
                    residuals[hand + i] = c * d[i];
                }
            }
            Ok(())
        });
        self.batch = batch;
        hands
    }

    /// The torque and hand rows of dynamics node `node` (its state already set) and their
    /// Jacobian entries (the same entries at every `z`, see [`Self::evaluate_all`]); a trial
    /// point's rows without them are [`Self::batched_dynamics_rows`]'.
    fn dynamics_rows<J: JacobianRows>(
        &mut self,
        node: usize,
        residuals: &mut [f64],
        jacobian: &mut J,
    ) -> Result<(), CorrectError> {
        let nv = self.model.nv();
        let layout = self.layout;
        let row = layout.torque_row(node);
        let (sw, _, phi) = self.node_terms(node);
        // torque: dτ is linear in (δq, δq̇, δq̈), so per node the partials ∂τ/∂q and ∂τ/∂q̇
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
            for (m, &[p0, p1, p2]) in phi.iter().enumerate().take(self.functions) {
                let out = jacobian.torque(&layout, node, j * self.functions + m);
                for i in 0..nv {
                    out[i] = sw * (dq[i] * p0 + dv[i] * p1 + mj[i] * p2);
                }
            }
        }
        self.hand_rows(node, residuals, jacobian)?;
        Ok(())
    }

    /// The one-joint rows of knot `knot` (knots with rows counted; its state already set):
    /// smoothness, position and velocity limits, and their Jacobian entries when `jacobian` is
    /// given.
    fn one_joint_rows<J: JacobianRows>(
        &mut self,
        knot: usize,
        z: &[f64],
        residuals: &mut [f64],
        mut jacobian: Option<&mut J>,
    ) {
        let nv = self.model.nv();
        let layout = self.layout;
        let k = knot * self.stride;
        let (lower, upper, vmax) = (
            self.model.lower_limits(),
            self.model.upper_limits(),
            self.model.velocity_limits(),
        );
        let sw = self.knot.sqrt_weights[k];
        let accel = layout.one_joint_row(knot);
        let (limit, speed) = (accel + nv, accel + 2 * nv);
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
                *jacobian.one_joint(&layout, knot, j, m, column) = match self.smoothing {
                    SmoothingRows::Acceleration { sqrt_beta } => {
                        sw * sqrt_beta * self.basis.phi2[m][k] * self.knot.inv_t2
                    }
                    SmoothingRows::Jerk { sqrt_gamma, .. } => {
                        sw * sqrt_gamma * self.basis.phi3[m][k] * self.knot.inv_t2 * self.knot.inv_t
                    }
                };
                // written inactive too: the entry may hold an earlier point's
                *jacobian.one_joint(&layout, knot, nv + j, m, column) = if q_active {
                    cl * self.basis.phi[m][k]
                } else {
                    0.0
                };
                *jacobian.one_joint(&layout, knot, 2 * nv + j, m, column) = if v_active {
                    cl * self.basis.phi1[m][k] * self.knot.inv_t
                } else {
                    0.0
                };
            }
        }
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
