//! The in-step search's dense kernels in fused multiply-adds ([`Arithmetic::Fused`], a request's):
//! the normal equations `JᵀJ`, `Jᵀr` ([`fused_normal_equations`]) and the Cholesky solve of the
//! damped system ([`SpdSystem::solve`]).
//!
//! [`super::solver`]'s kernels keep nalgebra's operations in their order, so that the evolution's
//! databases rebuild byte for byte; these are free of that and are shaped for the vector unit:
//! every entry is one chain of fused multiply-adds over its sum's terms in order, and the vectors
//! run across independent entries (four rows of `JᵀJ` times two vectors of columns, four to six
//! vectors of a factor's column), never across one entry's terms. So each entry rounds the same
//! way whatever the vector width (pulp's runtime dispatch: AVX2 here, a scalar fallback with
//! [`f64::mul_add`] elsewhere; the test `the_fused_kernels_have_the_same_bits_at_every_width`).
//!
//! [`Arithmetic::Fused`]: super::Arithmetic::Fused

use nalgebra::DMatrix;
use pulp::Simd;

/// The padding of an [`SpdSystem`]'s columns and of [`fused_normal_equations`]' rows: a multiple
/// of every vector width pulp dispatches to (1, 2, 4 or 8 doubles).
const PAD: usize = 8;

/// `H = JᵀJ` (both triangles) and `g = Jᵀr` of the column-major `r.len() × h.ncols()` Jacobian
/// `values`, by fused multiply-adds: `H_ij` and `g_j` are each one chain over the rows in order.
/// `rows` is scratch (the Jacobian row-major, its rows padded with zeros to a multiple of 8), of
/// any contents.
pub(super) fn fused_normal_equations(
    values: &[f64],
    r: &[f64],
    h: &mut DMatrix<f64>,
    g: &mut [f64],
    rows: &mut Vec<f64>,
) {
    let (m, n) = (r.len(), h.ncols());
    debug_assert_eq!(values.len(), m * n);
    debug_assert_eq!(g.len(), n);
    let width = n.next_multiple_of(PAD);
    // the rows, then `width` sums of g; every entry below is written before it is read, so the
    // storage is not cleared (a memset of up to 54 KB a call, 36 calls a request)
    if rows.len() < (m + 1) * width {
        rows.resize((m + 1) * width, 0.0);
    }
    let rows = &mut rows[..(m + 1) * width];
    for (j, column) in values.chunks_exact(m).enumerate() {
        for (i, &v) in column.iter().enumerate() {
            rows[i * width + j] = v;
        }
    }
    for row in rows.chunks_exact_mut(width).take(m) {
        row[n..].fill(0.0);
    }
    let (rows, sums) = rows.split_at_mut(m * width);
    pulp::Arch::new().dispatch(Gram {
        rows,
        sums,
        width,
        r,
        h,
        g,
    });
}

/// [`fused_normal_equations`]' dispatched work.
struct Gram<'a> {
    rows: &'a [f64],
    sums: &'a mut [f64],
    width: usize,
    r: &'a [f64],
    h: &'a mut DMatrix<f64>,
    g: &'a mut [f64],
}

impl pulp::WithSimd for Gram<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, simd: S) {
        gram_body(
            simd, self.rows, self.sums, self.width, self.r, self.h, self.g,
        );
    }
}

/// Rows of `H` a tile holds.
const TILE_ROWS: usize = 4;
/// Vectors of columns a tile holds.
const TILE_VECTORS: usize = 2;

#[inline(always)]
fn gram_body<S: Simd>(
    simd: S,
    rows: &[f64],
    sums: &mut [f64],
    width: usize,
    r: &[f64],
    h: &mut DMatrix<f64>,
    g: &mut [f64],
) {
    let n = h.ncols();
    let lanes = S::F64_LANES;
    let span = TILE_VECTORS * lanes;
    let zero = simd.splat_f64s(0.0);
    // the lower triangle by tiles of TILE_ROWS rows of H times `span` columns, each tile's
    // accumulators over every row of J
    // the rows as vectors (`width` is a multiple of the lanes)
    let (vectors, _) = S::as_simd_f64s(rows);
    let row_vectors = width / lanes;
    for i0 in (0..n).step_by(TILE_ROWS) {
        let mut j0 = 0;
        while j0 < (i0 + TILE_ROWS).min(n) && j0 < width {
            let mut acc = [[zero; TILE_VECTORS]; TILE_ROWS];
            if j0 + span <= width {
                let first = j0 / lanes;
                for (row, row_v) in rows
                    .chunks_exact(width)
                    .zip(vectors.chunks_exact(row_vectors))
                {
                    let columns: &[S::f64s; TILE_VECTORS] = row_v[first..first + TILE_VECTORS]
                        .try_into()
                        .expect("TILE_VECTORS vectors");
                    // columns of J past n are zero: a tile's rows of H past n add zeros
                    let xs: &[f64; TILE_ROWS] = row[i0..i0 + TILE_ROWS]
                        .try_into()
                        .expect("TILE_ROWS entries");
                    for (acc_a, &x) in acc.iter_mut().zip(xs) {
                        let x = simd.splat_f64s(x);
                        for (s, c) in acc_a.iter_mut().zip(columns) {
                            *s = simd.mul_add_f64s(x, *c, *s);
                        }
                    }
                }
                for (a, acc_a) in acc.iter().enumerate() {
                    let i = i0 + a;
                    if i >= n {
                        break;
                    }
                    let mut values = [0.0; 2 * PAD];
                    for (chunk, s) in values.chunks_exact_mut(lanes).zip(acc_a) {
                        simd.partial_store_f64s(chunk, *s);
                    }
                    for (c, &v) in values[..span].iter().enumerate() {
                        let j = j0 + c;
                        if j <= i {
                            h[(i, j)] = v;
                            h[(j, i)] = v;
                        }
                    }
                }
                j0 += span;
            } else {
                // a last span narrower than the tile's (only when the padding is not a multiple
                // of it): one column at a time, each entry the same chain
                for a in 0..TILE_ROWS {
                    let i = i0 + a;
                    if i >= n {
                        break;
                    }
                    for j in j0..=i {
                        let v = rows
                            .chunks_exact(width)
                            .fold(0.0_f64, |s, row| row[i].mul_add(row[j], s));
                        h[(i, j)] = v;
                        h[(j, i)] = v;
                    }
                }
                j0 = width;
            }
        }
    }
    // g by vectors of columns, each entry one chain over the rows
    sums.fill(0.0);
    {
        let (sums_v, _) = S::as_mut_simd_f64s(sums);
        for (row, &ri) in rows.chunks_exact(width).zip(r) {
            let x = simd.splat_f64s(ri);
            let (columns, _) = S::as_simd_f64s(row);
            for (s, c) in sums_v.iter_mut().zip(columns) {
                *s = simd.mul_add_f64s(x, *c, *s);
            }
        }
    }
    g.copy_from_slice(&sums[..n]);
}

/// A symmetric positive definite `n × n` system in column-major storage whose columns are padded
/// with zero rows to a multiple of 8, so that every column's vectors are whole and aligned with
/// its rows' ([`Self::solve`]).
pub(super) struct SpdSystem {
    n: usize,
    ld: usize,
    values: Vec<f64>,
}

impl SpdSystem {
    /// A zero system of `n` unknowns.
    pub(super) fn new(n: usize) -> Self {
        let ld = n.next_multiple_of(PAD).max(PAD);
        Self {
            n,
            ld,
            values: vec![0.0; ld * n],
        }
    }

    /// Column `j`'s `n` entries (only rows `j..` are read by [`Self::solve`]).
    pub(super) fn column_mut(&mut self, j: usize) -> &mut [f64] {
        &mut self.values[j * self.ld..j * self.ld + self.n]
    }

    /// Entry `(i, i)`, to change.
    pub(super) fn diagonal_mut(&mut self, i: usize) -> &mut f64 {
        &mut self.values[i * self.ld + i]
    }

    /// Solves the system for `b` (overwritten by the solution) by a Cholesky factorisation in
    /// the system's storage (overwritten by the factor; the lower triangle is read). False if the
    /// system is not numerically positive definite (a pivot zero, negative or NaN) or the
    /// solution is not finite. Nothing allocates.
    ///
    /// Left-looking: column `j` below the diagonal minus `Σ_{k<j} L_jk L_{·k}`, each entry one
    /// chain of fused multiply-adds over `k` in order, four vectors of the column at a time;
    /// the substitutions by columns (forward) and by four-way partial dot products (backward).
    pub(super) fn solve(&mut self, b: &mut [f64]) -> bool {
        debug_assert_eq!(b.len(), self.n);
        let (n, ld) = (self.n, self.ld);
        // the padding rows: zero, whatever an earlier factor left there
        for column in self.values.chunks_exact_mut(ld) {
            column[n..].fill(0.0);
        }
        pulp::Arch::new().dispatch(Factor {
            values: &mut self.values,
            n,
            ld,
            b,
        })
    }
}

/// [`SpdSystem::solve`]'s dispatched work.
struct Factor<'a> {
    values: &'a mut [f64],
    n: usize,
    ld: usize,
    b: &'a mut [f64],
}

impl pulp::WithSimd for Factor<'_> {
    type Output = bool;

    #[inline(always)]
    fn with_simd<S: Simd>(self, simd: S) -> bool {
        factor_body(simd, self.values, self.n, self.ld, self.b)
    }
}

/// Vectors of a column one pass of the left-looking update holds.
const GROUP: usize = 4;

/// Column `j`'s vectors `vectors` (of the rows from `first`) minus `Σ_{k<j} L_jk L_{·k}`.
#[inline(always)]
fn update_group<S: Simd, const G: usize>(
    simd: S,
    before: &[f64],
    column: &mut [S::f64s],
    j: usize,
    first: usize,
    ld: usize,
    vector: usize,
) {
    let lanes = S::F64_LANES;
    let mut acc: [S::f64s; G] = column[vector..vector + G].try_into().expect("G vectors");
    // the columns before j as vectors (`ld` is a multiple of the lanes)
    let (vectors, _) = S::as_simd_f64s(before);
    let (per_column, offset) = (ld / lanes, first / lanes + vector);
    for (col_v, col) in vectors
        .chunks_exact(per_column)
        .zip(before.chunks_exact(ld))
    {
        let f = simd.splat_f64s(-col[j]);
        let xs: &[S::f64s; G] = col_v[offset..offset + G].try_into().expect("G vectors");
        for (a, x) in acc.iter_mut().zip(xs) {
            *a = simd.mul_add_f64s(f, *x, *a);
        }
    }
    for (c, a) in column[vector..vector + G].iter_mut().zip(acc) {
        *c = a;
    }
}

#[inline(always)]
fn factor_body<S: Simd>(simd: S, l: &mut [f64], n: usize, ld: usize, b: &mut [f64]) -> bool {
    let lanes = S::F64_LANES;
    for j in 0..n {
        // from the vector that holds the diagonal: the rows above it in column j are the upper
        // triangle, updated for nothing and never read
        let first = j / lanes * lanes;
        let (before, from_j) = l.split_at_mut(j * ld);
        {
            let (column, _) = S::as_mut_simd_f64s(&mut from_j[first..ld]);
            let count = column.len();
            let mut vector = 0;
            while vector + GROUP <= count {
                update_group::<S, GROUP>(simd, before, column, j, first, ld, vector);
                vector += GROUP;
            }
            match count - vector {
                1 => update_group::<S, 1>(simd, before, column, j, first, ld, vector),
                2 => update_group::<S, 2>(simd, before, column, j, first, ld, vector),
                3 => update_group::<S, 3>(simd, before, column, j, first, ld, vector),
                _ => {}
            }
        }
        let diag = from_j[j];
        // a zero, negative or NaN pivot
        if diag.is_nan() || diag <= 0.0 {
            return false;
        }
        let denom = diag.sqrt();
        from_j[j] = denom;
        for v in &mut from_j[j + 1..n] {
            *v /= denom;
        }
    }
    let finite = (0..n).all(|j| l[j * ld + j].is_finite());
    // L y = b, forward, by columns
    for i in 0..n {
        let coeff = b[i] / l[i * ld + i];
        b[i] = coeff;
        for (y, x) in b[i + 1..].iter_mut().zip(&l[i * ld + i + 1..i * ld + n]) {
            *y = (-coeff).mul_add(*x, *y);
        }
    }
    // Lᵀ x = y, backward, by dot products in four partial chains
    for i in (0..n).rev() {
        let (col, rest) = (&l[i * ld + i + 1..i * ld + n], &b[i + 1..]);
        let mut sums = [0.0_f64; 4];
        let (blocks_c, blocks_b) = (col.chunks_exact(4), rest.chunks_exact(4));
        let (tail_c, tail_b) = (blocks_c.remainder(), blocks_b.remainder());
        for (c, y) in blocks_c.zip(blocks_b) {
            for q in 0..4 {
                sums[q] = c[q].mul_add(y[q], sums[q]);
            }
        }
        let mut dot = (sums[0] + sums[1]) + (sums[2] + sums[3]);
        for (c, y) in tail_c.iter().zip(tail_b) {
            dot = c.mul_add(*y, dot);
        }
        b[i] = (b[i] - dot) / l[i * ld + i];
    }
    finite && b.iter().all(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// `SpdSystem::solve` with the scalar instruction set, pulp's fallback.
    fn solve_scalar(system: &mut SpdSystem, b: &mut [f64]) -> bool {
        let (n, ld) = (system.n, system.ld);
        for column in system.values.chunks_exact_mut(ld) {
            column[n..].fill(0.0);
        }
        factor_body(pulp::Scalar::new(), &mut system.values, n, ld, b)
    }

    fn system_of(a: &DMatrix<f64>) -> SpdSystem {
        let n = a.nrows();
        let mut s = SpdSystem::new(n);
        for j in 0..n {
            for (i, v) in s.column_mut(j).iter_mut().enumerate() {
                *v = a[(i, j)];
            }
        }
        s
    }

    #[test]
    fn the_fused_cholesky_solves_spd_systems_and_refuses_indefinite_ones() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        for n in [1usize, 2, 3, 4, 5, 7, 8, 9, 16, 21, 42, 47, 48, 49] {
            for case in 0..4 {
                let m = if case < 3 { n + 3 } else { n.max(2) - 1 };
                let f = DMatrix::from_fn(m, n, |_, _| rng.random_range(-2.0..2.0));
                let mut a = f.transpose() * &f;
                if case == 3 {
                    a[(n - 1, n - 1)] = -1.0;
                }
                let x_true: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
                let mut b: Vec<f64> = (0..n)
                    .map(|i| (0..n).map(|j| a[(i, j)] * x_true[j]).sum())
                    .collect();
                let mut system = system_of(&a);
                let ok = system.solve(&mut b);
                if case == 3 {
                    assert!(!ok, "n {n}: an indefinite system is refused");
                    continue;
                }
                assert!(ok, "n {n} case {case}");
                // the residual of the solution, relative to ‖A‖‖x‖
                let norm_a = a.iter().fold(0.0_f64, |s, v| s.max(v.abs()));
                for i in 0..n {
                    let ax: f64 = (0..n).map(|j| a[(i, j)] * b[j]).sum();
                    let rhs: f64 = (0..n).map(|j| a[(i, j)] * x_true[j]).sum();
                    assert!(
                        (ax - rhs).abs() <= 1e-12 * norm_a * n as f64,
                        "n {n} case {case} row {i}: {ax} against {rhs}"
                    );
                }
            }
        }
        let mut zero = SpdSystem::new(3);
        assert!(!zero.solve(&mut [1.0, 1.0, 1.0]), "a zero pivot");
        let mut nan = system_of(&DMatrix::from_diagonal_element(2, 2, f64::NAN));
        assert!(!nan.solve(&mut [1.0, 1.0]), "a NaN pivot");
        let mut inf = system_of(&DMatrix::from_row_slice(
            2,
            2,
            &[f64::INFINITY, 0.0, 0.0, 1.0],
        ));
        assert!(!inf.solve(&mut [1.0, 1.0]), "an infinite pivot");
    }

    #[test]
    fn a_system_solves_again_after_a_refused_factor_left_its_storage() {
        // a NaN factor leaves NaN in the padding; the next system in the same storage is solved
        // as if new
        let a = DMatrix::from_fn(5, 5, |i, j| if i == j { 4.0 } else { 0.5 });
        let mut system = system_of(&DMatrix::from_element(5, 5, f64::NAN));
        assert!(!system.solve(&mut [1.0; 5]));
        for j in 0..5 {
            for (i, v) in system.column_mut(j).iter_mut().enumerate() {
                *v = a[(i, j)];
            }
        }
        let mut b = [1.0; 5];
        assert!(system.solve(&mut b));
        let mut fresh = [1.0; 5];
        assert!(system_of(&a).solve(&mut fresh));
        assert_eq!(b.map(f64::to_bits), fresh.map(f64::to_bits));
    }

    #[test]
    fn the_fused_normal_equations_are_the_gram_matrix_and_gradient() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(9);
        let mut rows = Vec::new();
        for (m, n) in [
            (1usize, 1usize),
            (3, 2),
            (140, 42),
            (60, 42),
            (30, 42),
            (51, 21),
            (9, 17),
        ] {
            let j = DMatrix::from_fn(m, n, |_, _| rng.random_range(-3.0..3.0));
            let r: Vec<f64> = (0..m).map(|_| rng.random_range(-1.0..1.0)).collect();
            let (mut h, mut g) = (DMatrix::from_element(n, n, f64::NAN), vec![f64::NAN; n]);
            // scratch left by the shapes before, and not zero: none of it may be read
            rows.fill(f64::NAN);
            fused_normal_equations(j.as_slice(), &r, &mut h, &mut g, &mut rows);
            for a in 0..n {
                // each entry: one fused chain over the rows in order
                let expected_g = (0..m).fold(0.0_f64, |s, k| j[(k, a)].mul_add(r[k], s));
                assert_eq!(g[a].to_bits(), expected_g.to_bits(), "({m}, {n}) g {a}");
                for b in 0..n {
                    let expected = (0..m).fold(0.0_f64, |s, k| j[(k, a)].mul_add(j[(k, b)], s));
                    assert_eq!(
                        h[(a, b)].to_bits(),
                        expected.to_bits(),
                        "({m}, {n}) {a} {b}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_fused_kernels_have_the_same_bits_at_every_width() {
        // the dispatched instruction set (AVX2 here) against pulp's scalar fallback
        let mut rng = rand::rngs::StdRng::seed_from_u64(13);
        for n in [3usize, 9, 42] {
            let f = DMatrix::from_fn(n + 5, n, |_, _| rng.random_range(-2.0..2.0));
            let a = f.transpose() * &f;
            let b: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
            let (mut x_dispatched, mut x_scalar) = (b.clone(), b.clone());
            assert!(system_of(&a).solve(&mut x_dispatched));
            assert!(solve_scalar(&mut system_of(&a), &mut x_scalar));
            for (d, s) in x_dispatched.iter().zip(&x_scalar) {
                assert_eq!(d.to_bits(), s.to_bits(), "n {n}");
            }
            let width = n.next_multiple_of(PAD);
            let mut rows = vec![0.0; f.nrows() * width];
            for i in 0..f.nrows() {
                for c in 0..n {
                    rows[i * width + c] = f[(i, c)];
                }
            }
            let r: Vec<f64> = (0..f.nrows())
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let (mut h1, mut g1) = (DMatrix::zeros(n, n), vec![0.0; n]);
            let (mut h2, mut g2) = (DMatrix::zeros(n, n), vec![0.0; n]);
            fused_normal_equations(f.as_slice(), &r, &mut h1, &mut g1, &mut Vec::new());
            gram_body(
                pulp::Scalar::new(),
                &rows,
                &mut vec![0.0; width],
                width,
                &r,
                &mut h2,
                &mut g2,
            );
            assert_eq!(h1, h2, "n {n}");
            assert_eq!(g1, g2, "n {n}");
        }
    }
}
