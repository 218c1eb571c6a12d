//! Bound-constrained Gauss–Newton / Levenberg–Marquardt for small nonlinear least-squares problems.
//!
//! Minimises `f(z) = ½‖r(z)‖²` subject to `lower ≤ z ≤ upper` for a handful of variables (the genetic
//! operator has one per joint, n = 7) and any number of residuals.
//!
//! Each iteration (projected Newton on the box, Bertsekas 1982, with Levenberg–Marquardt damping):
//! 1. evaluate `r` and the Jacobian `J`, form `g = Jᵀr` and the Gauss–Newton matrix `H = JᵀJ`;
//! 2. the *active set* holds the variables on a bound whose gradient points out of the box (and the
//!    fixed ones, `lower == upper`); they stay put;
//! 3. solve `(H_FF + λ·D_FF) d_F = −g_F` on the free variables (`D = diag H`, Marquardt scaling) by an
//!    Cholesky factorisation (nalgebra's operations, in the workspace's storage: `cholesky_solve`), project `z + d` onto the box, and accept the step if the actual
//!    decrease is at least 10⁻⁴ of the decrease the quadratic model predicts for the *projected* step;
//! 4. on acceptance shrink λ (Nielsen's rule), on rejection grow it.
//!
//! Stopping rules: the undamped Gauss–Newton decrement `½ g_Fᵀ H_FF⁻¹ g_F` (what a full step could
//! still gain) is at most `tolerance·f`; an accepted step changes `f` by at most `tolerance·f` or `z`
//! by at most `tolerance·(‖z‖∞ + tolerance)`; the free set is empty (a vertex where the KKT conditions
//! hold); `f` is exactly zero; the iteration limit; or the damping exceeds 10¹⁶ with no acceptable step.
//!
//! Cost per iteration: one residual + Jacobian evaluation per trial point and an O(n³) solve. After
//! [`OptimizerWorkspace::new`] nothing allocates.

use nalgebra::DMatrix;
#[cfg(test)]
use nalgebra::{Cholesky, DVectorViewMut};

use super::CorrectError;

/// Settings of [`minimize_bounded`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OptimizerOptions {
    /// Most Gauss–Newton iterations (accepted or rejected trial steps both count once per outer
    /// iteration). Default 40.
    pub max_iterations: usize,
    /// Relative tolerance of the stopping rules (cost decrease, Gauss–Newton decrement, step).
    /// Default 1e-6 (a torque cost known to six digits; tighter costs iterations, not quality).
    pub tolerance: f64,
    /// Starting Levenberg–Marquardt damping λ (relative to `diag(JᵀJ)`). Default 1e-3.
    pub initial_damping: f64,
}

impl Default for OptimizerOptions {
    fn default() -> Self {
        Self {
            max_iterations: 40,
            tolerance: 1e-6,
            initial_damping: 1e-3,
        }
    }
}

/// A nonlinear least-squares problem `min ½‖r(z)‖²`.
pub trait LeastSquares {
    /// Number of residuals `m` (length of `r`).
    fn residual_count(&self) -> usize;
    /// Number of variables `n` (length of `z`).
    fn variable_count(&self) -> usize;
    /// Writes `r(z)` into `residuals` (length `m`) and `∂r/∂z` into `jacobian` (m × n).
    ///
    /// # Errors
    /// Whatever the problem's evaluation reports (e.g. a dynamics dimension error).
    fn evaluate(
        &mut self,
        z: &[f64],
        residuals: &mut [f64],
        jacobian: &mut DMatrix<f64>,
    ) -> Result<(), CorrectError>;
}

/// Why [`minimize_bounded`] stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum StopReason {
    /// The Gauss–Newton decrement fell below `tolerance·f` (or the free set was empty, or `f = 0`).
    Stationary,
    /// An accepted step changed the cost by at most `tolerance·f`.
    CostChange,
    /// An accepted step moved `z` by at most `tolerance·(‖z‖∞ + tolerance)`.
    Step,
    /// The iteration limit was reached.
    MaxIterations,
    /// No acceptable step even with damping above 10¹⁶ (numerically stationary).
    DampingExhausted,
}

/// What [`minimize_bounded`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct OptimizerReport {
    /// `½‖r‖²` at the start point (after projection onto the box).
    pub initial_cost: f64,
    /// `½‖r‖²` at the returned point.
    pub cost: f64,
    /// Outer iterations performed.
    pub iterations: usize,
    /// Residual + Jacobian evaluations, the start included.
    pub evaluations: usize,
    /// Why it stopped.
    pub stop: StopReason,
}

/// Scratch buffers for [`minimize_bounded`], sized for `m` residuals and `n` variables; reuse it.
#[derive(Debug, Clone)]
pub struct OptimizerWorkspace {
    residuals: Vec<f64>,
    trial_residuals: Vec<f64>,
    jacobian: DMatrix<f64>,
    trial_jacobian: DMatrix<f64>,
    /// JᵀJ, n × n.
    normal: DMatrix<f64>,
    gradient: Vec<f64>,
    free: Vec<usize>,
    /// Reduced system: the free × free block of the damped normal matrix, bordered by the identity
    /// for the variables on a bound (n × n, so its size never changes; the factor overwrites it).
    reduced: DMatrix<f64>,
    reduced_rhs: Vec<f64>,
    step: Vec<f64>,
    trial: Vec<f64>,
}

impl OptimizerWorkspace {
    /// Buffers for `residuals` residuals and `variables` variables.
    #[must_use]
    pub fn new(residuals: usize, variables: usize) -> Self {
        Self {
            residuals: vec![0.0; residuals],
            trial_residuals: vec![0.0; residuals],
            jacobian: DMatrix::zeros(residuals, variables),
            trial_jacobian: DMatrix::zeros(residuals, variables),
            normal: DMatrix::zeros(variables, variables),
            gradient: vec![0.0; variables],
            free: Vec::with_capacity(variables),
            reduced: DMatrix::zeros(variables, variables),
            reduced_rhs: vec![0.0; variables],
            step: vec![0.0; variables],
            trial: vec![0.0; variables],
        }
    }

    fn fits(&self, residuals: usize, variables: usize) -> bool {
        self.residuals.len() == residuals && self.gradient.len() == variables
    }
}

/// Minimises `½‖r(z)‖²` over the box `lower ≤ z ≤ upper`, starting from `z` (projected onto the box
/// first) and leaving the minimiser in `z`.
///
/// # Errors
/// [`CorrectError::Dimension`] if `z`, `lower`, `upper` or the workspace do not match the problem's
/// sizes; [`CorrectError::InvertedBounds`] if some `lower_i > upper_i` or a bound is NaN;
/// [`CorrectError::NonFiniteCost`] if the cost at the start point is not finite; any error of
/// [`LeastSquares::evaluate`].
pub fn minimize_bounded<P: LeastSquares + ?Sized>(
    problem: &mut P,
    z: &mut [f64],
    lower: &[f64],
    upper: &[f64],
    options: &OptimizerOptions,
    workspace: &mut OptimizerWorkspace,
) -> Result<OptimizerReport, CorrectError> {
    let m = problem.residual_count();
    let n = problem.variable_count();
    for (name, got) in [
        ("z", z.len()),
        ("lower", lower.len()),
        ("upper", upper.len()),
    ] {
        if got != n {
            return Err(CorrectError::Dimension {
                name,
                expected: n,
                got,
            });
        }
    }
    if !workspace.fits(m, n) {
        *workspace = OptimizerWorkspace::new(m, n);
    }
    for i in 0..n {
        // NaN bounds compare as unordered and are refused too
        if lower[i].is_nan() || upper[i].is_nan() || lower[i] > upper[i] {
            return Err(CorrectError::InvertedBounds {
                index: i,
                lower: lower[i],
                upper: upper[i],
            });
        }
        z[i] = z[i].clamp(lower[i], upper[i]);
    }
    let tol = options.tolerance.max(0.0);
    let ws = workspace;

    problem.evaluate(z, &mut ws.residuals, &mut ws.jacobian)?;
    let mut evaluations = 1;
    let mut cost = half_square_norm(&ws.residuals);
    if !cost.is_finite() {
        return Err(CorrectError::NonFiniteCost { cost });
    }
    let initial_cost = cost;
    let mut lambda = options.initial_damping.max(0.0);
    let mut nu = 2.0;
    let mut iterations = 0;

    let stop = loop {
        if cost == 0.0 {
            break StopReason::Stationary;
        }
        if iterations >= options.max_iterations {
            break StopReason::MaxIterations;
        }
        normal_equations(
            &ws.jacobian,
            &ws.residuals,
            &mut ws.normal,
            &mut ws.gradient,
        );
        // active set: on a bound with the gradient pointing out of the box, or fixed
        ws.free.clear();
        for i in 0..n {
            let g = ws.gradient[i];
            let blocked = lower[i] == upper[i]
                || (z[i] <= lower[i] && g > 0.0)
                || (z[i] >= upper[i] && g < 0.0);
            if !blocked {
                ws.free.push(i);
            }
        }
        if ws.free.is_empty() {
            break StopReason::Stationary;
        }
        let diag_max = ws
            .free
            .iter()
            .map(|&i| ws.normal[(i, i)])
            .fold(0.0_f64, f64::max);
        let diag_floor = (diag_max * 1e-12).max(f64::MIN_POSITIVE);
        // undamped Gauss–Newton decrement: what a full step on the free set could still gain
        if reduced_solve(ws, 0.0, diag_floor) {
            let decrement: f64 = 0.5
                * ws.free
                    .iter()
                    .enumerate()
                    .map(|(a, &i)| -ws.gradient[i] * ws.reduced_rhs[a])
                    .sum::<f64>();
            if decrement <= tol * cost {
                break StopReason::Stationary;
            }
        }
        iterations += 1;

        // inner loop: grow the damping until a projected step is accepted
        let outcome = loop {
            if lambda > 1e16 {
                break None;
            }
            if !reduced_solve(ws, lambda, diag_floor) {
                lambda = (lambda * 10.0).max(1e-12);
                continue;
            }
            ws.step.fill(0.0);
            for (a, &i) in ws.free.iter().enumerate() {
                ws.step[i] = ws.reduced_rhs[a];
            }
            for i in 0..n {
                ws.trial[i] = (z[i] + ws.step[i]).clamp(lower[i], upper[i]);
                ws.step[i] = ws.trial[i] - z[i];
            }
            let predicted = predicted_decrease(&ws.normal, &ws.gradient, &ws.step);
            if predicted.is_nan() || predicted <= 0.0 {
                lambda = (lambda * nu).max(1e-12);
                nu *= 2.0;
                continue;
            }
            problem.evaluate(&ws.trial, &mut ws.trial_residuals, &mut ws.trial_jacobian)?;
            evaluations += 1;
            let trial_cost = half_square_norm(&ws.trial_residuals);
            let rho = (cost - trial_cost) / predicted;
            if trial_cost.is_finite() && rho > 1e-4 {
                lambda *= (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0);
                nu = 2.0;
                break Some(trial_cost);
            }
            lambda = (lambda * nu).max(1e-12);
            nu *= 2.0;
        };
        let Some(trial_cost) = outcome else {
            break StopReason::DampingExhausted;
        };
        let z_norm = z.iter().fold(0.0_f64, |acc, v| acc.max(v.abs()));
        let step_norm = ws.step.iter().fold(0.0_f64, |acc, v| acc.max(v.abs()));
        z.copy_from_slice(&ws.trial);
        std::mem::swap(&mut ws.residuals, &mut ws.trial_residuals);
        std::mem::swap(&mut ws.jacobian, &mut ws.trial_jacobian);
        let change = cost - trial_cost;
        cost = trial_cost;
        if change <= tol * cost {
            break StopReason::CostChange;
        }
        if step_norm <= tol * (z_norm + tol) {
            break StopReason::Step;
        }
    };

    Ok(OptimizerReport {
        initial_cost,
        cost,
        iterations,
        evaluations,
        stop,
    })
}

/// `½‖r‖²`.
fn half_square_norm(r: &[f64]) -> f64 {
    0.5 * r.iter().map(|v| v * v).sum::<f64>()
}

/// `H = JᵀJ`, `g = Jᵀr`.
fn normal_equations(jac: &DMatrix<f64>, r: &[f64], h: &mut DMatrix<f64>, g: &mut [f64]) {
    normal_equations_of(jac.as_slice(), r, h, g);
}

/// `H = JᵀJ`, `g = Jᵀr` of a column-major `J` with `r.len()` rows (and `h.ncols()` columns).
///
/// Compiled with the CPU's vector extensions (AVX2 here) by pulp's runtime dispatch: every entry
/// the same multiplies and adds in the same order (no fused multiply-add: none in the disassembly),
/// so the same bits. The dot products are [`column_dot_simd`]'s: with AVX enabled LLVM still kept
/// [`column_dot`]'s partial sums two to a vector (`profile_loop optimize 36`, callgrind, this
/// function inclusive: baseline 558 M instructions, dispatched [`column_dot`] 474 M,
/// [`column_dot_simd`] 334 M; with [`cholesky_solve`]'s 386 → 296 M, 40.4 → 36.0 M a request).
pub(super) fn normal_equations_of(values: &[f64], r: &[f64], h: &mut DMatrix<f64>, g: &mut [f64]) {
    pulp::Arch::new().dispatch(NormalEquations { values, r, h, g });
}

/// [`normal_equations_of`]'s arguments, as pulp's dispatched operation (a closure's body is not
/// inlined into the dispatched function: it ran at the baseline's width).
struct NormalEquations<'a> {
    /// The Jacobian's values, column-major.
    values: &'a [f64],
    /// The residuals.
    r: &'a [f64],
    /// `JᵀJ`, written.
    h: &'a mut DMatrix<f64>,
    /// `Jᵀr`, written.
    g: &'a mut [f64],
}

impl pulp::WithSimd for NormalEquations<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) {
        normal_equations_body(simd, self.values, self.r, self.h, self.g);
    }
}

/// [`normal_equations_of`]'s work, inlined into each dispatched instruction set.
#[inline(always)]
fn normal_equations_body<S: pulp::Simd>(
    simd: S,
    values: &[f64],
    r: &[f64],
    h: &mut DMatrix<f64>,
    g: &mut [f64],
) {
    let (m, n) = (r.len(), h.ncols());
    let column = |i: usize| &values[i * m..(i + 1) * m];
    for i in 0..n {
        g[i] = column(i).iter().zip(r).map(|(a, b)| a * b).sum();
        for j in 0..=i {
            let v = column_dot_simd(simd, column(i), column(j));
            h[(i, j)] = v;
            h[(j, i)] = v;
        }
    }
}

/// `a · b` summed exactly as nalgebra's `dot` sums a column (eight partial sums over blocks of
/// eight, combined as `(s0 + s4) + (s1 + s5) + …`, then the remaining entries in order), so it has
/// the same bits; the partial sums as one array, which vectorises (nalgebra's eight scalars ran
/// one multiply-add at a time here).
#[inline(always)]
fn column_dot(a: &[f64], b: &[f64]) -> f64 {
    let mut sums = [0.0f64; 8];
    let (blocks_a, blocks_b) = (a.chunks_exact(8), b.chunks_exact(8));
    let (tail_a, tail_b) = (blocks_a.remainder(), blocks_b.remainder());
    for (x, y) in blocks_a.zip(blocks_b) {
        for l in 0..8 {
            sums[l] += x[l] * y[l];
        }
    }
    combine_partial_sums(&sums, tail_a, tail_b)
}

/// The dot product from its eight partial sums and the entries past the last block of eight, in
/// [`column_dot`]'s order: `(s0 + s4) + (s1 + s5) + …`, then the tail one at a time.
#[inline(always)]
fn combine_partial_sums(sums: &[f64; 8], tail_a: &[f64], tail_b: &[f64]) -> f64 {
    let mut v = 0.0;
    v += sums[0] + sums[4];
    v += sums[1] + sums[5];
    v += sums[2] + sums[6];
    v += sums[3] + sums[7];
    for (x, y) in tail_a.iter().zip(tail_b) {
        v += x * y;
    }
    v
}

/// [`column_dot`] in pulp's vectors of `S` (the eight partial sums `8 / lanes` vectors, each lane
/// still one partial sum, multiplied then added): the same bits.
#[inline(always)]
fn column_dot_simd<S: pulp::Simd>(simd: S, a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [simd.splat_f64s(0.0); 8];
    let (blocks_a, blocks_b) = (a.chunks_exact(8), b.chunks_exact(8));
    let (tail_a, tail_b) = (blocks_a.remainder(), blocks_b.remainder());
    for (x, y) in blocks_a.zip(blocks_b) {
        let (xv, yv) = (S::as_simd_f64s(x).0, S::as_simd_f64s(y).0);
        for ((s, x), y) in acc.iter_mut().zip(xv).zip(yv) {
            *s = simd.add_f64s(*s, simd.mul_f64s(*x, *y));
        }
    }
    let mut sums = [0.0f64; 8];
    for (c, s) in sums.chunks_exact_mut(S::F64_LANES).zip(acc) {
        simd.partial_store_f64s(c, s);
    }
    combine_partial_sums(&sums, tail_a, tail_b)
}

/// Decrease of the quadratic model for step `s`: `−(gᵀs + ½ sᵀHs)`.
fn predicted_decrease(h: &DMatrix<f64>, g: &[f64], s: &[f64]) -> f64 {
    let n = s.len();
    let mut quad = 0.0;
    for i in 0..n {
        for j in 0..n {
            quad += s[i] * h[(i, j)] * s[j];
        }
    }
    let lin: f64 = g.iter().zip(s).map(|(a, b)| a * b).sum();
    -(lin + 0.5 * quad)
}

/// Solves `(H_FF + λ·max(diag H, floor)) d = −g_F` into `reduced_rhs[..free]`; false if not
/// positive definite.
fn reduced_solve(ws: &mut OptimizerWorkspace, lambda: f64, diag_floor: f64) -> bool {
    let nf = ws.free.len();
    ws.reduced.fill(0.0);
    for (a, &i) in ws.free.iter().enumerate() {
        for (b, &j) in ws.free.iter().enumerate() {
            ws.reduced[(a, b)] = ws.normal[(i, j)];
        }
        // a tiny ridge keeps an exactly singular H (a variable the residuals ignore) solvable
        let d = ws.normal[(i, i)].max(diag_floor);
        ws.reduced[(a, a)] += lambda * d + diag_floor;
        ws.reduced_rhs[a] = -ws.gradient[i];
    }
    // the bound variables: identity rows with a zero right-hand side, after the free block, so
    // the free block factors exactly as it would alone
    for a in nf..ws.reduced.nrows() {
        ws.reduced[(a, a)] = 1.0;
        ws.reduced_rhs[a] = 0.0;
    }
    cholesky_solve(&mut ws.reduced, &mut ws.reduced_rhs)
}

/// Solves `a x = b` for symmetric `a` by a Cholesky factorisation in `a`'s own storage (x
/// overwrites b; only the lower triangle is read). Returns false if `a` is not numerically positive
/// definite. Nothing allocates.
///
/// The operations are nalgebra's `Cholesky::new` and its `solve_mut`, in their order (so the same
/// bits: the test `the_cholesky_solve_has_the_bits_of_nalgebras`), over the column-major slice,
/// four earlier columns per pass over the column being factored: on the requests of
/// `benches/generate.rs` a third fewer instructions than nalgebra's views (callgrind), and no
/// matrix moved out and back.
///
/// Compiled with the CPU's vector extensions (AVX2 here) by pulp's runtime dispatch, as
/// [`normal_equations_of`]: the same operations, the column updates and divisions four entries a
/// vector instruction (`profile_loop optimize 36`, callgrind, inclusive: 386 → 296 M instructions).
pub(super) fn cholesky_solve(a: &mut DMatrix<f64>, b: &mut [f64]) -> bool {
    pulp::Arch::new().dispatch(CholeskySolve { a, b })
}

/// [`cholesky_solve`]'s arguments, as pulp's dispatched operation (see [`NormalEquations`]).
struct CholeskySolve<'a> {
    /// The matrix, overwritten by its factor.
    a: &'a mut DMatrix<f64>,
    /// The right-hand side, overwritten by the solution.
    b: &'a mut [f64],
}

impl pulp::WithSimd for CholeskySolve<'_> {
    type Output = bool;

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> bool {
        cholesky_solve_body(self.a, self.b)
    }
}

/// [`cholesky_solve`]'s work, inlined into each dispatched instruction set.
#[inline(always)]
fn cholesky_solve_body(a: &mut DMatrix<f64>, b: &mut [f64]) -> bool {
    let n = a.nrows();
    debug_assert_eq!(a.ncols(), n);
    debug_assert_eq!(b.len(), n);
    let l = a.as_mut_slice();
    for j in 0..n {
        // column j below the diagonal minus its products with the columns before (left-looking),
        // four columns per pass over it: each entry still takes them one at a time, in order
        let (before, from_j) = l.split_at_mut(j * n);
        let col_j = &mut from_j[j..n];
        let mut k = 0;
        while k + 4 <= j {
            let f = [
                -before[k * n + j],
                -before[(k + 1) * n + j],
                -before[(k + 2) * n + j],
                -before[(k + 3) * n + j],
            ];
            let x0 = &before[k * n + j..k * n + n];
            let x1 = &before[(k + 1) * n + j..(k + 1) * n + n];
            let x2 = &before[(k + 2) * n + j..(k + 2) * n + n];
            let x3 = &before[(k + 3) * n + j..(k + 3) * n + n];
            // zipped, not indexed: no bounds checks, and the entries (independent) go two to a
            // vector instruction, each still summed in its order (`profile_loop optimize 36`:
            // 40.6 → 40.3 M instructions a request, callgrind; the same bits)
            for ((((y, a0), a1), a2), a3) in col_j.iter_mut().zip(x0).zip(x1).zip(x2).zip(x3) {
                let mut v = *y;
                v += f[0] * a0;
                v += f[1] * a1;
                v += f[2] * a2;
                v += f[3] * a3;
                *y = v;
            }
            k += 4;
        }
        for k in k..j {
            let factor = -before[k * n + j];
            for (y, x) in col_j.iter_mut().zip(&before[k * n + j..k * n + n]) {
                *y += factor * x;
            }
        }
        let diag = l[j * n + j];
        // nalgebra's refusal: a zero, negative or NaN pivot
        if diag == 0.0 || diag.is_nan() || diag < 0.0 {
            return false;
        }
        let denom = diag.sqrt();
        l[j * n + j] = denom;
        for v in &mut l[j * n + j + 1..(j + 1) * n] {
            *v /= denom;
        }
    }
    let finite = (0..n).all(|j| l[j * n + j].is_finite());
    // L y = b, forward, by columns
    for i in 0..n {
        let coeff = b[i] / l[i * n + i];
        b[i] = coeff;
        for (y, x) in b[i + 1..].iter_mut().zip(&l[i * n + i + 1..(i + 1) * n]) {
            *y += -coeff * x;
        }
    }
    // Lᵀ x = y, backward, by dot products
    for i in (0..n).rev() {
        let dot = column_dot(&l[i * n + i + 1..(i + 1) * n], &b[i + 1..]);
        b[i] = (b[i] - dot) / l[i * n + i];
    }
    finite && b.iter().all(|v| v.is_finite())
}

/// nalgebra's [`Cholesky`] solve, the reference of [`cholesky_solve`]'s bits.
#[cfg(test)]
fn nalgebra_cholesky_solve(a: &DMatrix<f64>, b: &mut [f64]) -> bool {
    let n = a.nrows();
    match Cholesky::new(a.clone()) {
        Some(factor) => {
            factor.solve_mut(&mut DVectorViewMut::from_slice(b, n));
            let finite = factor.l_dirty().diagonal().iter().all(|d| d.is_finite());
            finite && b.iter().all(|v| v.is_finite())
        }
        None => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Rosenbrock as residuals: r = (10 (z₂ − z₁²), 1 − z₁); minimum 0 at (1, 1).
    struct Rosenbrock;

    impl LeastSquares for Rosenbrock {
        fn residual_count(&self) -> usize {
            2
        }
        fn variable_count(&self) -> usize {
            2
        }
        fn evaluate(
            &mut self,
            z: &[f64],
            r: &mut [f64],
            j: &mut DMatrix<f64>,
        ) -> Result<(), CorrectError> {
            r[0] = 10.0 * (z[1] - z[0] * z[0]);
            r[1] = 1.0 - z[0];
            j[(0, 0)] = -20.0 * z[0];
            j[(0, 1)] = 10.0;
            j[(1, 0)] = -1.0;
            j[(1, 1)] = 0.0;
            Ok(())
        }
    }

    /// r = A z − b.
    struct Linear {
        a: DMatrix<f64>,
        b: Vec<f64>,
    }

    impl LeastSquares for Linear {
        fn residual_count(&self) -> usize {
            self.a.nrows()
        }
        fn variable_count(&self) -> usize {
            self.a.ncols()
        }
        fn evaluate(
            &mut self,
            z: &[f64],
            r: &mut [f64],
            j: &mut DMatrix<f64>,
        ) -> Result<(), CorrectError> {
            for (k, rk) in r.iter_mut().enumerate() {
                *rk = (0..z.len()).map(|i| self.a[(k, i)] * z[i]).sum::<f64>() - self.b[k];
            }
            j.copy_from(&self.a);
            Ok(())
        }
    }

    fn linear_problem() -> Linear {
        // 5 × 3, full column rank, deterministic entries
        let a = DMatrix::from_fn(5, 3, |k, i| {
            ((k * 3 + i) as f64 * 0.7).sin() + if k == i { 2.0 } else { 0.0 }
        });
        let b = vec![1.0, -2.0, 0.5, 3.0, -1.0];
        Linear { a, b }
    }

    /// Exact box-constrained linear least squares by enumerating every active set
    /// ({free, at lower, at upper} per variable): the feasible candidate of least cost.
    fn brute_force_box_ls(p: &Linear, lo: &[f64], hi: &[f64]) -> (Vec<f64>, f64) {
        let n = p.a.ncols();
        let mut best = (vec![0.0; n], f64::INFINITY);
        for code in 0..3usize.pow(n as u32) {
            let mut state = vec![0; n];
            let mut c = code;
            for s in state.iter_mut() {
                *s = c % 3;
                c /= 3;
            }
            let mut z = vec![0.0; n];
            let free: Vec<usize> = (0..n).filter(|&i| state[i] == 0).collect();
            for i in 0..n {
                z[i] = match state[i] {
                    1 => lo[i],
                    2 => hi[i],
                    _ => 0.0,
                };
            }
            if !free.is_empty() {
                // min ‖A_F z_F − (b − A_B z_B)‖
                let af = DMatrix::from_fn(p.a.nrows(), free.len(), |k, a| p.a[(k, free[a])]);
                let rhs = nalgebra::DVector::from_fn(p.a.nrows(), |k, _| {
                    p.b[k]
                        - (0..n)
                            .filter(|i| state[*i] != 0)
                            .map(|i| p.a[(k, i)] * z[i])
                            .sum::<f64>()
                });
                let sol = (af.transpose() * &af)
                    .lu()
                    .solve(&(af.transpose() * rhs))
                    .expect("full column rank");
                for (a, &i) in free.iter().enumerate() {
                    z[i] = sol[a];
                }
            }
            if (0..n).any(|i| z[i] < lo[i] - 1e-12 || z[i] > hi[i] + 1e-12) {
                continue;
            }
            let cost = 0.5
                * (0..p.a.nrows())
                    .map(|k| {
                        let r = (0..n).map(|i| p.a[(k, i)] * z[i]).sum::<f64>() - p.b[k];
                        r * r
                    })
                    .sum::<f64>();
            if cost < best.1 {
                best = (z, cost);
            }
        }
        best
    }

    fn run(p: &mut dyn LeastSquares, z: &mut [f64], lo: &[f64], hi: &[f64]) -> OptimizerReport {
        let mut ws = OptimizerWorkspace::new(p.residual_count(), p.variable_count());
        let options = OptimizerOptions {
            max_iterations: 200,
            tolerance: 1e-22,
            ..OptimizerOptions::default()
        };
        minimize_bounded(p, z, lo, hi, &options, &mut ws).expect("optimizer runs")
    }

    #[test]
    fn rosenbrock_residuals_reach_the_minimum_from_the_classic_start() {
        let mut z = [-1.2, 1.0];
        let inf = f64::INFINITY;
        let report = run(&mut Rosenbrock, &mut z, &[-inf, -inf], &[inf, inf]);
        assert!(
            (z[0] - 1.0).abs() < 1e-8 && (z[1] - 1.0).abs() < 1e-8,
            "{z:?}"
        );
        assert!(report.cost < 1e-16, "{report:?}");
        assert!(report.initial_cost > 1.0);
    }

    #[test]
    fn rosenbrock_with_an_active_bound_stops_on_the_bound_at_the_kkt_point() {
        // z₁ ≤ 0.5: on the bound the best z₂ is z₁² = 0.25 (first residual zero)
        let mut z = [-1.2, 1.0];
        let report = run(&mut Rosenbrock, &mut z, &[-2.0, -2.0], &[0.5, 2.0]);
        assert_eq!(z[0], 0.5);
        assert!((z[1] - 0.25).abs() < 1e-9, "{z:?}");
        assert!((report.cost - 0.125).abs() < 1e-12, "{report:?}");
    }

    #[test]
    fn the_normal_equations_have_the_bits_of_nalgebras_dot_products() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(17);
        for (m, n) in [(3, 2), (8, 3), (17, 5), (3131, 21), (40, 1)] {
            let jac = DMatrix::from_fn(m, n, |r, c| match (r * 7 + c) % 5 {
                0 => 0.0,
                1 => -0.0,
                _ => rng.random_range(-3.0..3.0),
            });
            let r: Vec<f64> = (0..m).map(|_| rng.random_range(-1.0..1.0)).collect();
            let (mut h, mut g) = (DMatrix::zeros(n, n), vec![0.0; n]);
            normal_equations(&jac, &r, &mut h, &mut g);
            for i in 0..n {
                let expected: f64 = jac.column(i).iter().zip(&r).map(|(a, b)| a * b).sum();
                assert_eq!(g[i].to_bits(), expected.to_bits());
                for j in 0..n {
                    let expected = jac.column(i).dot(&jac.column(j));
                    assert_eq!(h[(i, j)].to_bits(), expected.to_bits(), "m {m} ({i}, {j})");
                }
            }
        }
    }

    /// [`column_dot_simd`] against [`column_dot`] at one vector width.
    struct DotsAtWidth<'a>(&'a [(Vec<f64>, Vec<f64>)]);

    impl pulp::WithSimd for DotsAtWidth<'_> {
        type Output = ();

        #[inline(always)]
        fn with_simd<S: pulp::Simd>(self, simd: S) {
            for (a, b) in self.0 {
                let (got, expected) = (column_dot_simd(simd, a, b), column_dot(a, b));
                assert_eq!(
                    got.to_bits(),
                    expected.to_bits(),
                    "{} lanes, length {}",
                    S::F64_LANES,
                    a.len()
                );
            }
        }
    }

    #[test]
    fn the_vectors_dot_products_have_the_bits_of_column_dot_at_every_width() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(23);
        let pairs: Vec<(Vec<f64>, Vec<f64>)> = (0..50)
            .map(|m| {
                let mut v = || {
                    (0..m)
                        .map(|_| rng.random_range(-3.0..3.0))
                        .collect::<Vec<f64>>()
                };
                (v(), v())
            })
            .collect();
        pulp::Arch::new().dispatch(DotsAtWidth(&pairs));
        pulp::WithSimd::with_simd(DotsAtWidth(&pairs), pulp::Scalar::new());
        pulp::WithSimd::with_simd(DotsAtWidth(&pairs), pulp::Scalar128b);
        pulp::WithSimd::with_simd(DotsAtWidth(&pairs), pulp::Scalar256b);
        pulp::WithSimd::with_simd(DotsAtWidth(&pairs), pulp::Scalar512b);
    }

    #[test]
    fn linear_least_squares_without_active_bounds_matches_the_normal_equations() {
        let mut p = linear_problem();
        let at = p.a.transpose();
        let exact = (&at * &p.a)
            .lu()
            .solve(&(&at * nalgebra::DVector::from_vec(p.b.clone())))
            .expect("full rank");
        let mut z = [0.0; 3];
        run(&mut p, &mut z, &[-100.0; 3], &[100.0; 3]);
        for i in 0..3 {
            assert!((z[i] - exact[i]).abs() < 1e-10, "{z:?} vs {exact}");
        }
    }

    #[test]
    fn linear_least_squares_with_the_optimum_on_bounds_matches_active_set_enumeration() {
        let mut p = linear_problem();
        let at = p.a.transpose();
        let free_opt = (&at * &p.a)
            .lu()
            .solve(&(&at * nalgebra::DVector::from_vec(p.b.clone())))
            .expect("full rank");
        // cut the box through the unconstrained optimum so that bounds must be active
        let lo = [free_opt[0] + 0.3, -10.0, free_opt[2] - 10.0];
        let hi = [10.0, free_opt[1] - 0.2, free_opt[2] - 0.1];
        let (exact, exact_cost) = brute_force_box_ls(&p, &lo, &hi);
        let mut z = [5.0, -5.0, free_opt[2] - 5.0];
        let report = run(&mut p, &mut z, &lo, &hi);
        for i in 0..3 {
            assert!((z[i] - exact[i]).abs() < 1e-9, "{z:?} vs {exact:?}");
        }
        assert!((report.cost - exact_cost).abs() < 1e-10 * exact_cost.max(1.0));
        assert!(lo.iter().zip(&z).any(|(l, v)| l == v) || hi.iter().zip(&z).any(|(h, v)| h == v));
    }

    #[test]
    fn start_outside_the_box_is_projected_and_fixed_variables_do_not_move() {
        let mut p = linear_problem();
        let mut z = [50.0, -50.0, 0.0];
        let lo = [0.25, -1.0, -1.0];
        let hi = [0.25, 1.0, 1.0];
        run(&mut p, &mut z, &lo, &hi);
        assert_eq!(z[0], 0.25);
        let (exact, _) = brute_force_box_ls(&p, &lo, &hi);
        assert!((z[1] - exact[1]).abs() < 1e-9 && (z[2] - exact[2]).abs() < 1e-9);
    }

    #[test]
    fn inverted_bounds_and_wrong_lengths_are_typed_errors() {
        let mut p = linear_problem();
        let mut ws = OptimizerWorkspace::new(5, 3);
        let o = OptimizerOptions::default();
        let mut z = [0.0; 3];
        let err = minimize_bounded(
            &mut p,
            &mut z,
            &[0.0, 1.0, 0.0],
            &[1.0, 0.0, 1.0],
            &o,
            &mut ws,
        )
        .unwrap_err();
        assert!(
            matches!(err, CorrectError::InvertedBounds { index: 1, .. }),
            "{err}"
        );
        let mut short = [0.0; 2];
        let err =
            minimize_bounded(&mut p, &mut short, &[0.0; 3], &[1.0; 3], &o, &mut ws).unwrap_err();
        assert!(matches!(
            err,
            CorrectError::Dimension {
                name: "z",
                expected: 3,
                got: 2
            }
        ));
    }

    #[test]
    fn the_cholesky_solve_has_the_bits_of_nalgebras() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(23);
        for n in [1usize, 2, 3, 7, 8, 9, 21, 42] {
            for case in 0..6 {
                // Gram matrices (positive definite, some nearly singular), then indefinite ones
                let m = if case < 3 {
                    n + 3
                } else {
                    n.saturating_sub(1).max(1)
                };
                let f = DMatrix::from_fn(m, n, |_, _| rng.random_range(-2.0..2.0));
                let mut a = f.transpose() * &f;
                if case == 2 {
                    a[(0, 0)] *= 1e-14;
                }
                if case == 5 {
                    a[(n - 1, n - 1)] = -1.0;
                }
                let rhs: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
                let (mut x, mut expected) = (rhs.clone(), rhs.clone());
                let ok = nalgebra_cholesky_solve(&a, &mut expected);
                let mut storage = a.clone();
                assert_eq!(
                    cholesky_solve(&mut storage, &mut x),
                    ok,
                    "n {n} case {case}"
                );
                if ok {
                    for (x, e) in x.iter().zip(&expected) {
                        assert_eq!(x.to_bits(), e.to_bits(), "n {n} case {case}");
                    }
                }
            }
        }
    }

    #[test]
    fn cholesky_solve_solves_a_spd_system_and_rejects_an_indefinite_one() {
        let mut a = DMatrix::from_row_slice(2, 2, &[4.0, 2.0, 2.0, 3.0]);
        let mut b = [2.0, 1.0];
        assert!(cholesky_solve(&mut a, &mut b));
        // [[4,2],[2,3]] x = [2,1] → x = [0.5, 0]
        assert!((b[0] - 0.5).abs() < 1e-15 && b[1].abs() < 1e-15);
        assert_eq!(a.shape(), (2, 2), "the factor stays in the storage");
        let mut c = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        let mut d = [1.0, 1.0];
        assert!(!cholesky_solve(&mut c, &mut d));
        let mut e = DMatrix::from_row_slice(2, 2, &[f64::INFINITY, 0.0, 0.0, 1.0]);
        assert!(!cholesky_solve(&mut e, &mut [1.0, 1.0]));
    }
}
