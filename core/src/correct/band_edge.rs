//! The band as a constraint inside each Gauss–Newton step ([`super::BandSearch::InStep`]): one
//! solve whose every step picks the hand weight on the linear model, instead of a solve per weight.
//!
//! With the hand rows at weight 1 the residuals split into the rest `r_T` (torque, smoothness,
//! limits) and the hand `r_H` (`√w_k (x_tip − x_anchor)`, so `‖r_H‖² ≈ ∫‖x_tip − x_anchor‖²dt`).
//! At `z`, with `A_T = J_TᵀJ_T`, `g_T = J_Tᵀr_T` and the same for the hand, the damped step for a
//! weight `μ = ω²` is `δ(μ) = −(A_T + μA_H + λD)⁻¹(g_T + μg_H)` and its linearised hand distance
//! `h(δ) = ‖r_H + J_Hδ‖²` falls as `μ` grows. Each step takes `μ = 0` if `h(δ(0))` is already
//! inside the target, else the `μ` with `h(δ(μ))` on it (a safeguarded secant in `ln μ`, each trial
//! a Cholesky solve of the `nv·functions` system: microseconds against the evaluation's
//! milliseconds). The trial point is accepted by the usual gain ratio on `½‖r_T‖² + ½μ‖r_H‖²` with
//! that step's `μ`; a trial point costs its residuals only, the Jacobian is evaluated at accepted
//! points that another step follows (the stopping rules need the hand distance alone, which the
//! trial's residuals gave), and a weight search whose first guess is outside skips the unweighted
//! solve: on `profile_loop optimize 36` 46.2 M instructions a request against 52.9 M with a
//! Jacobian at the last point too and that solve in every search, the same answers to the bit.
//! At a converged point the hand is on the target and the penalised problem at that weight has
//! nothing left to gain: a KKT point of least torque within the band (the test
//! `the_in_step_search_ends_on_the_band_edge_at_a_stationary_point_of_its_weight`). It is a local
//! optimum: the ladder's weak-to-strong continuation can end in another basin, on the synthetic
//! test reaches sometimes a cheaper one; on the LOSO reaches the two searches ended within 0.3 %
//! of torque at equal hand distance to people (docs/RESULTS.md).
//!
//! The normal equations and the weight search's Cholesky solves are [`Kernels`]'s: nalgebra's
//! operations in their order for the evolution (its databases rebuild byte for byte), fused
//! multiply-adds in vector tiles for a request (`fused.rs`, with the smoothness rows' constant
//! block of `A_T` summed once a solve).

use nalgebra::DMatrix;

use super::CorrectError;
use super::fused::{SpdSystem, fused_normal_equations};
use super::problem::{CorrectionProblem, RowLayout, SplitJacobian};
use super::settings::Kernels;
use super::solver::{LeastSquares, OptimizerOptions, cholesky_solve, normal_equations_of};

/// The largest hand weight `μ = ω²` a step may take, (N·m/m)²: 10⁵ N·m per metre, 15× the
/// ladder's strongest.
const MAX_WEIGHT_SQUARED: f64 = 1e10;
/// The weight of the first step's search, (N·m/m)².
pub(super) const FIRST_WEIGHT_SQUARED: f64 = 1e4;
/// A step's weight search stops within this relative distance of the target `‖r_H‖²`.
const WEIGHT_SEARCH_TOLERANCE: f64 = 1e-3;
/// Most trial weights of one step's search.
const WEIGHT_SEARCH_STEPS: usize = 40;

/// What [`solve_on_edge`] did.
pub(super) struct EdgeReport {
    /// The hand weight `ω = √μ` of the last accepted step, N·m/m (0 without one, or when the
    /// unweighted step was inside).
    pub weight: f64,
    /// Outer iterations.
    pub iterations: usize,
}

/// The normal equations of one point, split into the hand rows and the rest.
struct Blocks {
    a_t: DMatrix<f64>,
    g_t: Vec<f64>,
    a_h: DMatrix<f64>,
    g_h: Vec<f64>,
    /// `½‖r_T‖²`.
    cost_t: f64,
    /// `‖r_H‖²`.
    hand: f64,
}

/// The damped system of the weight search, in its kernels' storage.
enum System {
    /// [`Kernels::Nalgebra`]: [`cholesky_solve`].
    Nalgebra(DMatrix<f64>),
    /// [`Kernels::Fused`]: [`SpdSystem::solve`].
    Fused(SpdSystem),
}

/// Scratch of one solve.
struct Scratch {
    blocks: Blocks,
    r_h: Vec<f64>,
    r_t: Vec<f64>,
    system: System,
    rhs: Vec<f64>,
    /// [`fused_normal_equations`]' scratch.
    rows: Vec<f64>,
    /// With [`Kernels::Fused`], each joint's `functions × functions` block of `A_T` from the
    /// smoothness rows (the first `nv` one-joint rows of every knot), row-major, joint after
    /// joint: those rows are linear in `z` (`√β` times the accelerations or `√γ` times the jerks
    /// of `a + Σ z φ`), so their Jacobian and this block are the same at every point of a solve.
    /// Summed at its first point.
    smoothness: Option<Vec<f64>>,
}

/// Minimises `½‖r_T(z)‖²` subject to `‖r_H(z)‖² ≤ hand_limit`, each step aiming at
/// `hand_target ≤ hand_limit`, starting from `z` (left at the result). `problem.weight` must be 1.
///
/// # Errors
/// Whatever the problem's evaluation reports; [`CorrectError::NonFiniteCost`] at a start whose cost
/// is not finite.
pub(super) fn solve_on_edge(
    problem: &mut CorrectionProblem<'_>,
    z: &mut [f64],
    hand_target: f64,
    hand_limit: f64,
    options: &OptimizerOptions,
) -> Result<EdgeReport, CorrectError> {
    solve_on_edge_from(
        problem,
        z,
        hand_target,
        hand_limit,
        options,
        FIRST_WEIGHT_SQUARED,
        0.0,
    )
}

/// [`solve_on_edge`] whose first step's weight search starts at `first_weight_squared` (`μ`,
/// (N·m/m)²): the weight a solve of the same band on a coarser grid ended with; after each
/// accepted step the damping is at least `damping_floor` (0: no floor).
///
/// # Errors
/// As [`solve_on_edge`].
pub(super) fn solve_on_edge_from(
    problem: &mut CorrectionProblem<'_>,
    z: &mut [f64],
    hand_target: f64,
    hand_limit: f64,
    options: &OptimizerOptions,
    first_weight_squared: f64,
    damping_floor: f64,
) -> Result<EdgeReport, CorrectError> {
    debug_assert!((problem.weight - 1.0).abs() < f64::EPSILON);
    let (m, n) = (problem.residual_count(), problem.variable_count());
    let layout = problem.layout;
    let functions = problem.functions;
    let mut residuals = vec![0.0; m];
    let mut jacobian = SplitJacobian::new(&layout, functions);
    let mut trial_residuals = vec![0.0; m];
    let mut scratch = Scratch::new(problem.kernels, n, &layout);
    problem.evaluate_all(z, &mut residuals, &mut jacobian)?;
    scratch.split(&residuals, &jacobian, &layout, functions);
    if !(scratch.blocks.cost_t + scratch.blocks.hand).is_finite() {
        return Err(CorrectError::NonFiniteCost {
            cost: scratch.blocks.cost_t,
        });
    }
    let tol = options.tolerance.max(0.0);
    let mut lambda = options.initial_damping.max(0.0);
    let mut nu = 2.0;
    let mut mu = first_weight_squared;
    // the weight of the last accepted step (0: none, or the unweighted optimum inside)
    let mut weight_squared = 0.0;
    let mut iterations = 0;
    let mut step = vec![0.0; n];
    let mut trial = vec![0.0; n];
    while iterations < options.max_iterations {
        // what a full (undamped) step at the weight that holds the hand on the target could still
        // gain: below the tolerance with the hand inside, the point is stationary (outside, the
        // search is not needed: the damped step below overwrites `step`)
        if scratch.blocks.hand <= hand_limit {
            let undamped_mu = scratch.weight_for(0.0, hand_target, mu, &mut step);
            let merit = scratch.blocks.cost_t + 0.5 * undamped_mu * scratch.blocks.hand;
            let decrement = 0.5 * -scratch.gradient_dot(undamped_mu, &step);
            if decrement.is_finite() && decrement <= tol * merit {
                break;
            }
        }
        iterations += 1;
        // inner loop: grow the damping until a step is accepted
        let accepted = loop {
            if lambda > 1e16 {
                break None;
            }
            let step_mu = scratch.weight_for(lambda, hand_target, mu, &mut step);
            if !step.iter().all(|v| v.is_finite()) {
                lambda = (lambda * 10.0).max(1e-12);
                continue;
            }
            let predicted = scratch.predicted_decrease(step_mu, &step);
            if predicted.is_nan() || predicted <= 0.0 {
                lambda = (lambda * nu).max(1e-12);
                nu *= 2.0;
                continue;
            }
            for i in 0..n {
                trial[i] = z[i] + step[i];
            }
            problem.residuals_only(&trial, &mut trial_residuals)?;
            let (trial_t, trial_h) = split_costs(&trial_residuals, &layout);
            let merit = scratch.blocks.cost_t + 0.5 * step_mu * scratch.blocks.hand;
            let trial_merit = trial_t + 0.5 * step_mu * trial_h;
            let rho = (merit - trial_merit) / predicted;
            if trial_merit.is_finite() && rho > 1e-4 {
                lambda =
                    (lambda * (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0)).max(damping_floor);
                nu = 2.0;
                break Some((step_mu, merit - trial_merit, merit, trial_h));
            }
            lambda = (lambda * nu).max(1e-12);
            nu *= 2.0;
        };
        let Some((step_mu, change, merit, trial_hand)) = accepted else {
            break;
        };
        weight_squared = step_mu;
        mu = step_mu.max(1.0);
        let z_norm = z.iter().fold(0.0_f64, |acc, v| acc.max(v.abs()));
        let step_norm = step.iter().fold(0.0_f64, |acc, v| acc.max(v.abs()));
        z.copy_from_slice(&trial);
        // the stopping rules need the new point's hand distance only, which its residuals gave:
        // the Jacobian (the partials and the normal equations) only for a step that follows
        if (trial_hand <= hand_limit
            && (change <= tol * merit || step_norm <= tol * (z_norm + tol)))
            || iterations >= options.max_iterations
        {
            break;
        }
        problem.evaluate_all(z, &mut residuals, &mut jacobian)?;
        scratch.split(&residuals, &jacobian, &layout, functions);
    }
    Ok(EdgeReport {
        weight: weight_squared.sqrt(),
        iterations,
    })
}

/// `(½‖r_T‖², ‖r_H‖²)`.
fn split_costs(residuals: &[f64], layout: &RowLayout) -> (f64, f64) {
    let nv = layout.nv;
    let squares = |rows: &[f64]| rows.iter().map(|r| r * r).sum::<f64>();
    let (mut t, mut h) = (0.0, 0.0);
    if layout.interleaved {
        // a knot's torque and one-joint rows summed together, in the order of its rows
        for knot in residuals.chunks_exact(super::problem::rows_per_knot(nv)) {
            h += squares(&knot[nv..nv + 3]);
            t += knot[..nv]
                .iter()
                .chain(&knot[nv + 3..])
                .map(|r| r * r)
                .sum::<f64>();
        }
    } else {
        let (nodes, one_joint) = residuals.split_at(layout.one_joint_row(0));
        for node in nodes.chunks_exact(nv + 3) {
            h += squares(&node[nv..]);
            t += squares(&node[..nv]);
        }
        t += squares(one_joint);
    }
    (0.5 * t, h)
}

impl Scratch {
    /// Zero scratch of a solve of `n` variables with `kernels`, rows as `layout` places them.
    fn new(kernels: Kernels, n: usize, layout: &RowLayout) -> Self {
        Self {
            blocks: Blocks {
                a_t: DMatrix::zeros(n, n),
                g_t: vec![0.0; n],
                a_h: DMatrix::zeros(n, n),
                g_h: vec![0.0; n],
                cost_t: 0.0,
                hand: 0.0,
            },
            r_h: vec![0.0; 3 * layout.nodes],
            r_t: vec![0.0; layout.nv * layout.nodes],
            system: match kernels {
                Kernels::Nalgebra => System::Nalgebra(DMatrix::zeros(n, n)),
                Kernels::Fused => System::Fused(SpdSystem::new(n)),
            },
            rhs: vec![0.0; n],
            rows: Vec::new(),
            smoothness: None,
        }
    }

    /// The blocks of `(residuals, jacobian)`: the torque and hand rows (dense) multiplied out,
    /// the one-joint rows (smoothness, limits) added as their joint's `functions × functions`
    /// block.
    fn split(
        &mut self,
        residuals: &[f64],
        jacobian: &SplitJacobian,
        layout: &RowLayout,
        functions: usize,
    ) {
        let nv = layout.nv;
        let n = self.blocks.g_t.len();
        for k in 0..layout.nodes {
            let (row, hand) = (layout.torque_row(k), layout.hand_row(k));
            self.r_t[k * nv..(k + 1) * nv].copy_from_slice(&residuals[row..row + nv]);
            self.r_h[3 * k..3 * k + 3].copy_from_slice(&residuals[hand..hand + 3]);
        }
        let b = &mut self.blocks;
        let fused = matches!(self.system, System::Fused(_));
        if fused {
            fused_normal_equations(
                &jacobian.torque,
                &self.r_t,
                &mut b.a_t,
                &mut b.g_t,
                &mut self.rows,
            );
            fused_normal_equations(
                &jacobian.hand,
                &self.r_h,
                &mut b.a_h,
                &mut b.g_h,
                &mut self.rows,
            );
        } else {
            normal_equations_of(&jacobian.torque, &self.r_t, &mut b.a_t, &mut b.g_t);
            normal_equations_of(&jacobian.hand, &self.r_h, &mut b.a_h, &mut b.g_h);
        }
        let mut cost_t = self.r_t.iter().map(|v| v * v).sum::<f64>();
        // the one-joint rows: row `i` of a knot's last 3·nv touches joint `i mod nv` only, its
        // entries contiguous
        let a_t = b.a_t.as_mut_slice();
        if fused {
            let blocks = self
                .smoothness
                .get_or_insert_with(|| smoothness_blocks(&jacobian.one_joint, layout, functions));
            for (j, block) in blocks.chunks_exact(functions * functions).enumerate() {
                let first = j * functions;
                for (a, row) in block.chunks_exact(functions).enumerate() {
                    for (c, &v) in row.iter().enumerate() {
                        a_t[(first + c) * n + first + a] += v;
                    }
                }
            }
        }
        let mut one_joint = jacobian.one_joint.chunks_exact(functions);
        for k in 0..layout.knots {
            for i in 0..3 * nv {
                let row = layout.one_joint_row(k) + i;
                let r = residuals[row];
                let first = (i % nv) * functions;
                let entries = one_joint.next().expect("3·nv rows a knot");
                if r == 0.0 && entries.iter().all(|&e| e == 0.0) {
                    continue;
                }
                cost_t += r * r;
                if fused && i < nv {
                    // a smoothness row: its block is in `A_T` already
                    for (g, &ja) in b.g_t[first..first + functions].iter_mut().zip(entries) {
                        *g += ja * r;
                    }
                    continue;
                }
                for (a, &ja) in entries.iter().enumerate() {
                    b.g_t[first + a] += ja * r;
                    // column first + c of the column-major n × n matrix, rows first..first + f
                    for (c, &jc) in entries.iter().enumerate() {
                        a_t[(first + c) * n + first + a] += ja * jc;
                    }
                }
            }
        }
        b.cost_t = 0.5 * cost_t;
        b.hand = self.r_h.iter().map(|v| v * v).sum::<f64>();
    }

    /// The damped step at weight `mu` into `step` (non-finite when the system is not positive
    /// definite).
    fn step_at(&mut self, mu: f64, lambda: f64, step: &mut [f64]) {
        let n = step.len();
        let b = &self.blocks;
        for i in 0..n {
            self.rhs[i] = -(b.g_t[i] + mu * b.g_h[i]);
        }
        let (t, h) = (b.a_t.as_slice(), b.a_h.as_slice());
        let solved = match &mut self.system {
            System::Nalgebra(system) => {
                // every entry as the indexed loop computed it, over the column-major slices
                for ((out, t), h) in system.as_mut_slice().iter_mut().zip(t).zip(h) {
                    *out = t + mu * h;
                }
                damp(system, n, lambda);
                cholesky_solve(system, &mut self.rhs)
            }
            System::Fused(system) => {
                for (j, (t, h)) in t.chunks_exact(n).zip(h.chunks_exact(n)).enumerate() {
                    for ((out, t), h) in system.column_mut(j).iter_mut().zip(t).zip(h) {
                        *out = t + mu * h;
                    }
                }
                damp(system, n, lambda);
                system.solve(&mut self.rhs)
            }
        };
        if solved {
            step.copy_from_slice(&self.rhs);
        } else {
            step.fill(f64::NAN);
        }
    }

    /// The linearised `‖r_H + J_H δ‖²`.
    fn linear_hand(&self, step: &[f64]) -> f64 {
        let b = &self.blocks;
        let lin: f64 = b.g_h.iter().zip(step).map(|(g, s)| g * s).sum();
        (b.hand + 2.0 * lin + quadratic_form(&b.a_h, None, step)).max(0.0)
    }

    /// `(g_T + μ g_H)·δ`.
    fn gradient_dot(&self, mu: f64, step: &[f64]) -> f64 {
        let b = &self.blocks;
        step.iter()
            .enumerate()
            .map(|(i, s)| (b.g_t[i] + mu * b.g_h[i]) * s)
            .sum()
    }

    /// Decrease of the model of `½‖r_T‖² + ½μ‖r_H‖²` for `step`.
    fn predicted_decrease(&self, mu: f64, step: &[f64]) -> f64 {
        let b = &self.blocks;
        let quad = quadratic_form(&b.a_t, Some((mu, &b.a_h)), step);
        -(self.gradient_dot(mu, step) + 0.5 * quad)
    }

    /// The weight `μ` of the step at damping `lambda` whose linearised hand distance is on
    /// `target` (0 if the unweighted step is already inside), searched from `guess`; the step is
    /// left in `step`.
    fn weight_for(&mut self, lambda: f64, target: f64, guess: f64, step: &mut [f64]) -> f64 {
        let excess = |s: &Self, step: &[f64]| (s.linear_hand(step) / target).ln();
        // the linearised hand distance falls as μ grows (the penalty's minimisers), so a guess
        // whose step is outside tells that the unweighted step is too, without its solve
        let mut hi = guess.clamp(1.0, MAX_WEIGHT_SQUARED);
        self.step_at(hi, lambda, step);
        let mut f_hi = excess(self, step);
        if !(f_hi.is_finite() && f_hi > 0.0) {
            self.step_at(0.0, lambda, step);
            if step.iter().all(|v| v.is_finite()) && excess(self, step) <= 0.0 {
                return 0.0;
            }
        }
        // bracket [lo, hi] in ln μ: the excess is positive at lo, not positive at hi
        let (mut lo, mut f_lo) = (hi, f_hi);
        if f_hi.is_nan() || f_hi > 0.0 {
            while f_hi.is_nan() || f_hi > 0.0 {
                if hi >= MAX_WEIGHT_SQUARED {
                    // the strongest weight leaves the hand outside: its step (solved again, as
                    // the unweighted step may have taken its place above)
                    self.step_at(hi, lambda, step);
                    return hi;
                }
                lo = hi;
                f_lo = f_hi;
                hi = (hi * 16.0).min(MAX_WEIGHT_SQUARED);
                self.step_at(hi, lambda, step);
                f_hi = excess(self, step);
            }
        } else {
            loop {
                lo /= 16.0;
                self.step_at(lo, lambda, step);
                f_lo = excess(self, step);
                if f_lo.is_nan() || f_lo > 0.0 || lo < 1e-6 {
                    break;
                }
                hi = lo;
                f_hi = f_lo;
            }
            if f_lo.is_nan() || f_lo <= 0.0 {
                // inside even at a vanishing weight: the smallest tried
                return lo;
            }
        }
        // Illinois regula falsi in ln μ, keeping the bracket
        let (mut x_lo, mut x_hi) = (lo.ln(), hi.ln());
        let mut side = 0;
        for _ in 0..WEIGHT_SEARCH_STEPS {
            let x = if f_lo.is_finite() && f_hi.is_finite() && f_lo != f_hi {
                x_hi - f_hi * (x_hi - x_lo) / (f_hi - f_lo)
            } else {
                0.5 * (x_lo + x_hi)
            };
            let x = x.clamp(x_lo.min(x_hi), x_lo.max(x_hi));
            self.step_at(x.exp(), lambda, step);
            let f = excess(self, step);
            if f.is_finite() && f.abs() <= WEIGHT_SEARCH_TOLERANCE && f <= 0.0 {
                return x.exp();
            }
            if f.is_nan() || f > 0.0 {
                x_lo = x;
                f_lo = f;
                if side == -1 {
                    f_hi *= 0.5;
                }
                side = -1;
            } else {
                x_hi = x;
                f_hi = f;
                if side == 1 {
                    f_lo *= 0.5;
                }
                side = 1;
            }
        }
        // the bracket's inside end
        let mu = x_hi.exp();
        self.step_at(mu, lambda, step);
        mu
    }
}

/// A system whose diagonal [`damp`] changes.
trait Diagonal {
    /// Entry `(i, i)`.
    fn diagonal_mut(&mut self, i: usize) -> &mut f64;
}

impl Diagonal for DMatrix<f64> {
    fn diagonal_mut(&mut self, i: usize) -> &mut f64 {
        &mut self[(i, i)]
    }
}

impl Diagonal for SpdSystem {
    fn diagonal_mut(&mut self, i: usize) -> &mut f64 {
        SpdSystem::diagonal_mut(self, i)
    }
}

/// Marquardt's damping of `system`'s `n` diagonal entries: `d += λ·max(d, floor) + floor`, the
/// floor `10⁻¹²` of the largest (a ridge that keeps an exactly singular system solvable).
fn damp(system: &mut impl Diagonal, n: usize, lambda: f64) {
    let mut diag_max = 0.0_f64;
    for i in 0..n {
        diag_max = diag_max.max(*system.diagonal_mut(i));
    }
    let floor = (diag_max * 1e-12).max(f64::MIN_POSITIVE);
    for i in 0..n {
        let d = system.diagonal_mut(i);
        *d += lambda * d.max(floor) + floor;
    }
}

/// [`Scratch::smoothness`] from the one-joint entries of a point (`functions` a row, `3·nv` rows
/// a knot): for each joint `j`, `Σ_k e_k e_kᵀ` over its smoothness row `j` of every knot, in
/// the knots' order (plain multiplies and adds: this code is not compiled for the vector unit,
/// where [`f64::mul_add`] is a library call).
fn smoothness_blocks(one_joint: &[f64], layout: &RowLayout, functions: usize) -> Vec<f64> {
    let nv = layout.nv;
    let mut blocks = vec![0.0; nv * functions * functions];
    for knot in one_joint.chunks_exact(3 * nv * functions) {
        for (entries, block) in knot
            .chunks_exact(functions)
            .zip(blocks.chunks_exact_mut(functions * functions))
        {
            for (row, &ja) in block.chunks_exact_mut(functions).zip(entries) {
                for (v, &jc) in row.iter_mut().zip(entries) {
                    *v += ja * jc;
                }
            }
        }
    }
    blocks
}

/// `δᵀ(A + μB)δ`, `B` optional, both symmetric to the bit ([`normal_equations_of`] writes both
/// triangles with one number, and the one-joint blocks `ja·jc` are symmetric products added in
/// one order): row `i` is read as column `i`, contiguous, and summed over `j` in order as the
/// indexed row was (0.3 M instructions a request of 53.7 M fewer, callgrind; the same bits).
fn quadratic_form(a: &DMatrix<f64>, b: Option<(f64, &DMatrix<f64>)>, step: &[f64]) -> f64 {
    let n = step.len();
    let mut quad = 0.0;
    for (i, si) in step.iter().enumerate() {
        let a_row = &a.as_slice()[i * n..(i + 1) * n];
        let row: f64 = match b {
            Some((mu, b)) => {
                let b_row = &b.as_slice()[i * n..(i + 1) * n];
                a_row
                    .iter()
                    .zip(b_row)
                    .zip(step)
                    .map(|((a, b), sj)| (a + mu * b) * sj)
                    .sum()
            }
            None => a_row.iter().zip(step).map(|(a, sj)| (a + 0.0) * sj).sum(),
        };
        quad += si * row;
    }
    quad
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::correct::problem::StartPath;
    use crate::correct::settings::{CorrectionSettings, REQUEST_JERK_PENALTY, Smoothing};
    use crate::correct::tests::{shifted, synthetic_trajectory};
    use crate::robot::RobotModel;
    use crate::robot::fingertip::fingertip_path;

    /// The largest entry of `a − b` over the largest of `b`.
    fn relative(a: &[f64], b: &[f64]) -> f64 {
        let scale = b
            .iter()
            .fold(0.0_f64, |m, v| m.max(v.abs()))
            .max(f64::MIN_POSITIVE);
        a.iter()
            .zip(b)
            .fold(0.0_f64, |m, (x, y)| m.max((x - y).abs()))
            / scale
    }

    #[test]
    fn the_fused_kernels_split_and_step_as_nalgebras_to_rounding() {
        let model = RobotModel::default_robot();
        let mut data = model.make_data();
        let start = synthetic_trajectory(&model, 2);
        let anchor = shifted(&fingertip_path(&model, &mut data, start.samples()).unwrap());
        let settings = CorrectionSettings::REQUEST;
        let path = StartPath::new(&start, Smoothing::Jerk(REQUEST_JERK_PENALTY));
        let mut at_start = None;
        let mut problem =
            CorrectionProblem::new(&model, &mut data, &path, &anchor, &settings, &mut at_start);
        let (m, n) = (problem.residual_count(), problem.variable_count());
        let (layout, functions) = (problem.layout, problem.functions);
        let (mut nalgebra, mut fused) = (
            Scratch::new(Kernels::Nalgebra, n, &layout),
            Scratch::new(Kernels::Fused, n, &layout),
        );
        let mut limits_seen = false;
        // two points of one solve (the fused smoothness block is kept from the first), the
        // second far enough out that limit rows are active
        for scale in [0.01, 2.0] {
            let z: Vec<f64> = (0..n).map(|i| scale * ((i as f64) * 0.7).sin()).collect();
            let mut residuals = vec![0.0; m];
            let mut jacobian = SplitJacobian::new(&layout, functions);
            problem
                .evaluate_all(&z, &mut residuals, &mut jacobian)
                .unwrap();
            let nv = layout.nv;
            limits_seen |= (0..layout.knots).any(|k| {
                let row = layout.one_joint_row(k);
                residuals[row + nv..row + 3 * nv].iter().any(|&r| r != 0.0)
            });
            nalgebra.split(&residuals, &jacobian, &layout, functions);
            fused.split(&residuals, &jacobian, &layout, functions);
            let (a, b) = (&nalgebra.blocks, &fused.blocks);
            for (name, x, y) in [
                ("A_T", b.a_t.as_slice(), a.a_t.as_slice()),
                ("A_H", b.a_h.as_slice(), a.a_h.as_slice()),
                ("g_T", &b.g_t[..], &a.g_t[..]),
                ("g_H", &b.g_h[..], &a.g_h[..]),
            ] {
                let e = relative(x, y);
                assert!(e < 1e-13, "scale {scale}: {name} differs by {e:e}");
            }
            assert!((b.cost_t - a.cost_t).abs() <= 1e-13 * a.cost_t);
            assert!((b.hand - a.hand).abs() <= 1e-13 * a.hand);
            // the damped step at a weight and damping of the search
            let (mut s_nalgebra, mut s_fused) = (vec![0.0; n], vec![0.0; n]);
            nalgebra.step_at(2e4, 1e-3, &mut s_nalgebra);
            fused.step_at(2e4, 1e-3, &mut s_fused);
            let e = relative(&s_fused, &s_nalgebra);
            assert!(e < 1e-9, "scale {scale}: the steps differ by {e:e}");
        }
        assert!(limits_seen, "no limit row was active: the test misses them");
    }
}
