//! Per-joint principal component analysis of a selection of joint paths.
//!
//! For one joint over k primitives, stack the k paths (each `GRID_SAMPLES` long) as rows of `Y₀`,
//! subtract the mean path `μ` to get `Y` (k × 101), and decompose `Y = U Σ Vᵀ`. The principal
//! components are the right singular vectors `p_i` (unit length in R¹⁰¹) for the singular values above
//! the rank tolerance; at most k − 1 of them exist because the rows of `Y` sum to zero.
//!
//! The route: the k×k Gram matrix `G = Y Yᵀ` has eigenpairs `(σ_i², u_i)`; then `p_i = Yᵀ u_i / σ_i`
//! with `σ_i = ‖Yᵀ u_i‖` (recomputed from the product, which resolves small singular values far
//! better than `√λ_i`), followed by one modified Gram–Schmidt pass to restore orthonormality to
//! round-off. Cost O(k² · 101 + k³). The k×k eigendecomposition is nalgebra's (on stack matrices for
//! k ≤ 8): for the handful of rows a request selects it measured faster than faer's eigensolver and
//! faer's thin SVD of `Y` at every k up to 30 (`benches/synthesis.rs`, `benches/README.md`); the
//! tests hold it to faer's thin SVD as an independent implementation.
//!
//! Signs: each component is flipped so that its entry of largest magnitude is positive, so repeated
//! fits, and any correct decomposition, return identical components.

use super::GRID_SAMPLES;
use super::error::MotionError;
use super::trajectory::Trajectory;

/// Singular values at or below `RANK_RELATIVE_TOLERANCE · σ_1` do not count towards the rank.
pub const RANK_RELATIVE_TOLERANCE: f64 = 1e-9;
/// Singular values at or below `RANK_ABSOLUTE_TOLERANCE · ‖Y₀‖_F` (the uncentred stack) do not count
/// either: paths equal to round-off have rank 0.
pub const RANK_ABSOLUTE_TOLERANCE: f64 = 1e-12;

/// The PCA of one joint over a selection of paths.
#[derive(Debug, Clone, PartialEq)]
pub struct JointBasis {
    /// Mean path `μ(s_k)` (rad), `GRID_SAMPLES` long.
    pub mean: Vec<f64>,
    /// Principal components `p_1, p_2, …` (unit 2-norm, mutually orthogonal, `GRID_SAMPLES` long),
    /// most significant first; `min(max_components, rank)` of them.
    pub components: Vec<Vec<f64>>,
    /// Explained-variance ratio `σ_i² / Σ_j σ_j²` of every one of the `rank` directions (not only the
    /// kept components), so they sum to 1 when `rank > 0`.
    pub explained: Vec<f64>,
    /// The `rank` nonzero singular values `σ_1 ≥ σ_2 ≥ …` of the centred stack (rad).
    pub singular_values: Vec<f64>,
    /// Number of singular values above the tolerance (≤ k − 1).
    pub rank: usize,
}

impl JointBasis {
    /// Number of principal components kept.
    pub fn component_count(&self) -> usize {
        self.components.len()
    }
}

/// One [`JointBasis`] per joint of a set of trajectories.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionBasis {
    /// The per-joint bases, in joint order.
    pub joints: Vec<JointBasis>,
}

/// PCA of one joint over k paths (each `GRID_SAMPLES` long), keeping at most `max_components`
/// components.
///
/// # Errors
/// [`MotionError::NoPaths`] for k = 0, [`MotionError::SampleCount`] for a path of the wrong length,
/// [`MotionError::NonFinite`] for a NaN or infinite sample, [`MotionError::Decomposition`] if the
/// eigensolver does not converge.
///
/// # Examples
/// ```
/// use evomotion_core::motion::{fit_joint_basis, GRID_SAMPLES};
/// let a: Vec<f64> = (0..GRID_SAMPLES).map(|k| k as f64 / 100.0).collect();
/// let b: Vec<f64> = a.iter().map(|v| v * v).collect();
/// let basis = fit_joint_basis(&[&a, &b], 4).unwrap();
/// assert_eq!(basis.rank, 1);
/// assert!((basis.explained[0] - 1.0).abs() < 1e-12);
/// ```
pub fn fit_joint_basis(paths: &[&[f64]], max_components: usize) -> Result<JointBasis, MotionError> {
    let Centred {
        mean,
        rows: centred,
        scale_squared,
        moved,
    } = centre(paths)?;
    // identical paths (a joint none of the selection moves): nothing to decompose, rank 0
    if !moved {
        return Ok(JointBasis {
            mean,
            components: Vec::new(),
            explained: Vec::new(),
            singular_values: Vec::new(),
            rank: 0,
        });
    }
    let Directions {
        flat,
        sigmas,
        order,
    } = gram_directions(&centred)?;
    let tolerance = rank_tolerance(sigmas.first().copied().unwrap_or(0.0), scale_squared);
    let rank = sigmas.iter().take_while(|&&s| s > tolerance).count();
    let kept = rank.min(max_components);
    // only the kept directions become vectors of their own
    let mut directions: Vec<Vec<f64>> = order[..kept]
        .iter()
        .map(|&i| flat[i * GRID_SAMPLES..(i + 1) * GRID_SAMPLES].to_vec())
        .collect();
    orthonormalise(&mut directions);
    directions.iter_mut().for_each(|p| fix_sign(p));
    let total: f64 = sigmas[..rank].iter().map(|s| s * s).sum();
    let explained = sigmas[..rank].iter().map(|s| s * s / total).collect();
    Ok(JointBasis {
        mean,
        components: directions,
        explained,
        singular_values: sigmas[..rank].to_vec(),
        rank,
    })
}

/// One joint's paths over a selection, centred on their mean.
pub(super) struct Centred {
    /// Mean path `μ`, `GRID_SAMPLES` long.
    pub mean: Vec<f64>,
    /// The centred stack `Y`, k rows of `GRID_SAMPLES`, row-major (each centred path contiguous).
    pub rows: Vec<f64>,
    /// `‖Y₀‖_F²` of the uncentred stack.
    pub scale_squared: f64,
    /// Whether any centred sample is nonzero (false: the paths are identical, rank 0).
    pub moved: bool,
}

/// The mean and centred stack of k paths, with their shapes and finiteness checked.
///
/// # Errors
/// As [`fit_joint_basis`], but for the decomposition.
pub(super) fn centre(paths: &[&[f64]]) -> Result<Centred, MotionError> {
    check_path_shapes(paths)?;
    let k = paths.len();
    let mut mean = vec![0.0; GRID_SAMPLES];
    let mut scale_squared = 0.0;
    for path in paths {
        mean.iter_mut().zip(path.iter()).for_each(|(m, v)| *m += v);
        scale_squared += dot(path, path);
    }
    // a NaN or infinity anywhere makes the sum of squares non-finite: only then look for it
    // (one pass fewer on the hot path; a finite sum that overflowed finds nothing and goes on)
    if !scale_squared.is_finite() {
        check_paths_finite(paths)?;
    }
    let inv_k = 1.0 / k as f64;
    mean.iter_mut().for_each(|m| *m *= inv_k);
    let mut rows = Vec::with_capacity(k * GRID_SAMPLES);
    for path in paths {
        rows.extend(path.iter().zip(&mean).map(|(y, m)| y - m));
    }
    // the first nonzero sample answers (a selection's paths part within a few samples)
    let moved = rows.iter().any(|&c| c != 0.0);
    Ok(Centred {
        mean,
        rows,
        scale_squared,
        moved,
    })
}

/// The singular value at or below which a direction does not count towards the rank.
fn rank_tolerance(sigma_max: f64, scale_squared: f64) -> f64 {
    (RANK_RELATIVE_TOLERANCE * sigma_max).max(RANK_ABSOLUTE_TOLERANCE * scale_squared.sqrt())
}

/// The rank of a centred stack as [`fit_joint_basis`] counts it, without its eigendecomposition.
///
/// First the full rank `k − 1` from the Gram matrix ([`full_rank_by_gram`], the common case);
/// then modified Gram–Schmidt with pivoting on the rows of `Y` (the one of largest residual first)
/// until the residual `E` is below the tolerance, then two certificates for the `r` rows taken,
/// `Y_r = R Q` with `R` triangular: `σ_{r+1}(Y) ≤ ‖E‖₂ ≤ ‖E‖_F` (Weyl: `Y` is a rank-`r` matrix plus
/// `E`), and `σ_r(Y) ≥ σ_min(R) ≥ 1 / ‖R⁻¹‖_F` (interlacing). When both hold against the tolerance
/// of either bound of `σ_1` (`max_j ‖y_j‖ ≤ σ_1 ≤ ‖Y‖_F`), `r` is the rank; otherwise (a singular value
/// within a small factor of the tolerance) the singular values are computed as the full
/// decomposition computes them. Cost about that of the Gram matrix alone.
///
/// # Errors
/// [`MotionError::Decomposition`] if the eigensolver of the fallback does not converge.
pub(super) fn centred_rank(centred: &Centred) -> Result<usize, MotionError> {
    let k = centred.rows.len() / GRID_SAMPLES;
    if !centred.moved || k < 2 {
        return Ok(0);
    }
    if full_rank_by_gram(centred, k) {
        return Ok(k - 1);
    }
    if let Some(rank) = certified_rank(centred, k) {
        return Ok(rank);
    }
    let directions = gram_directions(&centred.rows)?;
    let tolerance = rank_tolerance(
        directions.sigmas.first().copied().unwrap_or(0.0),
        centred.scale_squared,
    );
    Ok(directions
        .sigmas
        .iter()
        .take_while(|&&s| s > tolerance)
        .count())
}

/// Relative accuracy of a Gram eigenvalue, `λ` against `‖Y‖_F²`, that the full-rank test of
/// [`full_rank_by_gram`] leaves to round-off (the Gram's own error is about `k ε ‖Y‖_F²`, 10⁻¹⁵).
const GRAM_RESOLUTION: f64 = 1e-10;

/// Whether the centred stack has the full rank `k − 1`, certified from the Gram matrix: any
/// `k − 1` of its rows span its row space (the rows sum to zero), `σ_{k−1}(Y) ≥ σ_min(Y_{k−1})`
/// (interlacing), and `σ_min(Y_{k−1})² = λ_min(G_{k−1}) ≥ 1 / tr(G_{k−1}⁻¹) = 1 / ‖L⁻¹‖_F²` for the
/// Cholesky factor `L` of their Gram matrix. `false` means "not certified", not "rank-deficient".
fn full_rank_by_gram(centred: &Centred, k: usize) -> bool {
    let (_, gram) = gram_matrix(&centred.rows);
    let n = k - 1;
    let block = nalgebra::DMatrix::from_fn(n, n, |r, c| gram[c * k + r]);
    let Some(cholesky) = block.cholesky() else {
        return false;
    };
    // L⁻¹ in place of an identity, from the factor as the decomposition left it (the solve reads
    // only its lower triangle, so neither a zeroed copy of L nor of the identity is needed)
    let mut inverse = nalgebra::DMatrix::identity(n, n);
    if !cholesky.l_dirty().solve_lower_triangular_mut(&mut inverse) {
        return false;
    }
    let frobenius_squared: f64 = (0..k).map(|i| gram[i * k + i]).sum();
    let tolerance = rank_tolerance(frobenius_squared.sqrt(), centred.scale_squared);
    let bound = 1.0 / inverse.norm_squared();
    bound > (tolerance * tolerance).max(GRAM_RESOLUTION * frobenius_squared)
}

/// A downdated squared residual below this fraction of the row's own is recomputed.
const RECOMPUTE_BELOW: f64 = 1e-4;

/// The pivoted Gram–Schmidt rank of [`centred_rank`], or `None` when its certificates do not hold.
fn certified_rank(centred: &Centred, k: usize) -> Option<usize> {
    let mut residual = centred.rows.clone();
    let original: Vec<f64> = residual
        .chunks_exact(GRID_SAMPLES)
        .map(|y| dot(y, y))
        .collect();
    let mut squared = original.clone();
    let frobenius = squared.iter().sum::<f64>().sqrt();
    let largest_row = squared.iter().copied().fold(0.0, f64::max).sqrt();
    let tolerance_low = rank_tolerance(largest_row, centred.scale_squared);
    let tolerance_high = rank_tolerance(frobenius, centred.scale_squared);
    let mut taken = vec![false; k];
    // coefficients[i·k + s]: row i's coefficient on the s-th direction; lengths[s]: the s-th
    // pivot's residual length; pivots[s]: its row
    let mut coefficients = vec![0.0; k * k];
    let mut lengths = Vec::with_capacity(k);
    let mut pivots = Vec::with_capacity(k);
    let mut q = vec![0.0; GRID_SAMPLES];
    loop {
        let remaining = (0..k)
            .filter(|&i| !taken[i])
            .map(|i| squared[i])
            .sum::<f64>()
            .sqrt();
        if remaining <= tolerance_low || pivots.len() == k {
            break;
        }
        let pivot = (0..k)
            .filter(|&i| !taken[i])
            .max_by(|&a, &b| squared[a].total_cmp(&squared[b]))?;
        let step = pivots.len();
        taken[pivot] = true;
        pivots.push(pivot);
        q.copy_from_slice(&residual[pivot * GRID_SAMPLES..(pivot + 1) * GRID_SAMPLES]);
        let length = squared[pivot].sqrt();
        q.iter_mut().for_each(|v| *v /= length);
        lengths.push(length);
        for (i, row) in residual.chunks_exact_mut(GRID_SAMPLES).enumerate() {
            if taken[i] {
                continue;
            }
            let projection = dot(&q, row);
            row.iter_mut()
                .zip(&q)
                .for_each(|(v, p)| *v -= projection * p);
            coefficients[i * k + step] = projection;
            // downdated while it is accurate, recomputed once it has lost digits (the small
            // residuals are the ones that decide), as column-pivoted QR does
            squared[i] -= projection * projection;
            if squared[i] <= RECOMPUTE_BELOW * original[i] {
                squared[i] = dot(row, row);
            }
        }
    }
    // the residual recomputed exactly: its norm certifies the rank from above
    let residual_norm = (0..k)
        .filter(|&i| !taken[i])
        .map(|i| {
            let row = &residual[i * GRID_SAMPLES..(i + 1) * GRID_SAMPLES];
            dot(row, row)
        })
        .sum::<f64>()
        .sqrt();
    if residual_norm > tolerance_low {
        return None;
    }
    let rank = pivots.len();
    if rank == 0 {
        return Some(0);
    }
    // Y_r = R Q with R lower triangular: row s holds pivot s's coefficients and its length
    let r = nalgebra::DMatrix::from_fn(rank, rank, |s, j| match j.cmp(&s) {
        std::cmp::Ordering::Less => coefficients[pivots[s] * k + j],
        std::cmp::Ordering::Equal => lengths[s],
        std::cmp::Ordering::Greater => 0.0,
    });
    let inverse = r.solve_lower_triangular(&nalgebra::DMatrix::identity(rank, rank))?;
    (1.0 / inverse.norm() > tolerance_high).then_some(rank)
}

/// Unit directions in R¹⁰¹ of a centred stack, with their singular values.
struct Directions {
    /// Direction `i` at `flat[i·GRID_SAMPLES ..]`, in the decomposition's own order.
    flat: Vec<f64>,
    /// The singular values, decreasing.
    sigmas: Vec<f64>,
    /// `order[r]`: the index in `flat` of the direction with the `r`-th largest singular value.
    order: Vec<usize>,
}

/// One [`JointBasis`] per joint from k trajectories (their samples only; durations are not used).
///
/// # Errors
/// [`MotionError::NoPaths`] for no trajectories, [`MotionError::JointCount`] when joint counts differ,
/// and the errors of [`fit_joint_basis`].
pub fn fit_motion_basis(
    trajectories: &[&Trajectory],
    max_components: usize,
) -> Result<MotionBasis, MotionError> {
    let joints = per_joint(trajectories, |paths| fit_joint_basis(paths, max_components))?;
    Ok(MotionBasis { joints })
}

/// `fit` of each joint's paths over a nonempty set of trajectories with one joint count, in joint
/// order.
///
/// # Errors
/// [`MotionError::NoPaths`], [`MotionError::JointCount`], and the errors of `fit`.
pub(super) fn per_joint<T>(
    trajectories: &[&Trajectory],
    mut fit: impl FnMut(&[&[f64]]) -> Result<T, MotionError>,
) -> Result<Vec<T>, MotionError> {
    let nv = check_joint_counts(trajectories)?;
    let mut paths: Vec<&[f64]> = Vec::with_capacity(trajectories.len());
    let mut joints = Vec::with_capacity(nv);
    for joint in 0..nv {
        paths.clear();
        paths.extend(trajectories.iter().map(|t| t.joint_path(joint)));
        joints.push(fit(&paths)?);
    }
    Ok(joints)
}

/// The joint count of a nonempty set of trajectories that all have the same one.
fn check_joint_counts(trajectories: &[&Trajectory]) -> Result<usize, MotionError> {
    let first = trajectories.first().ok_or(MotionError::NoPaths)?;
    let nv = first.nv();
    for (index, trajectory) in trajectories.iter().enumerate() {
        if trajectory.nv() != nv {
            return Err(MotionError::JointCount {
                index,
                expected: nv,
                got: trajectory.nv(),
            });
        }
    }
    Ok(nv)
}

fn check_path_shapes(paths: &[&[f64]]) -> Result<(), MotionError> {
    if paths.is_empty() {
        return Err(MotionError::NoPaths);
    }
    for (index, path) in paths.iter().enumerate() {
        if path.len() != GRID_SAMPLES {
            return Err(MotionError::SampleCount {
                what: format!("path {index}"),
                expected: GRID_SAMPLES,
                got: path.len(),
            });
        }
    }
    Ok(())
}

fn check_paths_finite(paths: &[&[f64]]) -> Result<(), MotionError> {
    for (index, path) in paths.iter().enumerate() {
        if let Some(sample) = path.iter().position(|v| !v.is_finite()) {
            return Err(MotionError::NonFinite {
                what: format!("path {index}"),
                sample,
                joint: 0,
            });
        }
    }
    Ok(())
}

/// The k×k Gram matrix `Y Yᵀ` of the centred stack, column-major (it is symmetric).
fn gram_matrix(centred: &[f64]) -> (usize, Vec<f64>) {
    let k = centred.len() / GRID_SAMPLES;
    let row = |a: usize| &centred[a * GRID_SAMPLES..(a + 1) * GRID_SAMPLES];
    let mut gram = vec![0.0; k * k];
    for a in 0..k {
        for b in 0..=a {
            let sum = dot(row(a), row(b));
            gram[a * k + b] = sum;
            gram[b * k + a] = sum;
        }
    }
    (k, gram)
}

/// Directions `Yᵀu_i / σ_i` and `σ_i = ‖Yᵀu_i‖` (all k of them, ordered by decreasing σ), for the
/// eigenvectors `u` (column-major k×k, any order) of the Gram matrix.
fn gram_directions(centred: &[f64]) -> Result<Directions, MotionError> {
    let row = |a: usize| &centred[a * GRID_SAMPLES..(a + 1) * GRID_SAMPLES];
    let (k, gram) = gram_matrix(centred);
    let u = gram_eigenvectors(k, &gram)?;
    let mut flat = vec![0.0; k * GRID_SAMPLES];
    let mut sigmas = Vec::with_capacity(k);
    for (i, p) in flat.chunks_exact_mut(GRID_SAMPLES).enumerate() {
        let weights = &u[i * k..(i + 1) * k];
        // four rows of Y per sweep over p: a quarter of the loads and stores of p
        let mut a = 0;
        while a + 4 <= k {
            let (w0, w1, w2, w3) = (weights[a], weights[a + 1], weights[a + 2], weights[a + 3]);
            let (y0, y1, y2, y3) = (row(a), row(a + 1), row(a + 2), row(a + 3));
            for (t, v) in p.iter_mut().enumerate() {
                *v += (w0 * y0[t] + w1 * y1[t]) + (w2 * y2[t] + w3 * y3[t]);
            }
            a += 4;
        }
        for (a, &weight) in weights.iter().enumerate().skip(a) {
            for (v, y) in p.iter_mut().zip(row(a)) {
                *v += weight * y;
            }
        }
        let sigma = norm(p);
        if sigma > 0.0 {
            let inverse = 1.0 / sigma;
            p.iter_mut().for_each(|v| *v *= inverse);
        }
        sigmas.push(sigma);
    }
    // decreasing σ (recomputed as ‖Yᵀu‖, so the eigensolver's order does not matter); stable
    let mut order: Vec<usize> = (0..k).collect();
    order.sort_by(|&x, &y| sigmas[y].total_cmp(&sigmas[x]));
    let sigmas = order.iter().map(|&i| sigmas[i]).collect();
    Ok(Directions {
        flat,
        sigmas,
        order,
    })
}

/// Eigenvectors of the Gram matrix by nalgebra's symmetric eigendecomposition (tridiagonalisation
/// and implicit QR), column-major k×k.
fn gram_eigenvectors(k: usize, gram: &[f64]) -> Result<Vec<f64>, MotionError> {
    // the sizes an online selection has run on stack matrices (no heap traffic inside the solver)
    macro_rules! fixed {
        ($($n:literal),*) => {
            match k {
                $($n => return eigenvectors_of(nalgebra::SMatrix::<f64, $n, $n>::from_column_slice(gram)),)*
                _ => {}
            }
        };
    }
    fixed!(2, 3, 4, 5, 6, 7, 8);
    eigenvectors_of(nalgebra::DMatrix::<f64>::from_column_slice(k, k, gram))
}

/// Column-major eigenvectors of a symmetric matrix by nalgebra's solver.
fn eigenvectors_of<D>(matrix: nalgebra::OMatrix<f64, D, D>) -> Result<Vec<f64>, MotionError>
where
    D: nalgebra::Dim + nalgebra::DimSub<nalgebra::U1>,
    nalgebra::DefaultAllocator: nalgebra::allocator::Allocator<D, D>
        + nalgebra::allocator::Allocator<nalgebra::DimDiff<D, nalgebra::U1>>
        + nalgebra::allocator::Allocator<D>,
{
    let eigen = nalgebra::SymmetricEigen::try_new(matrix, f64::EPSILON, 0).ok_or(
        MotionError::Decomposition {
            route: "gram eigendecomposition",
        },
    )?;
    Ok(eigen.eigenvectors.as_slice().to_vec())
}

/// Modified Gram–Schmidt, in order, in place (the inputs are already orthonormal up to round-off).
fn orthonormalise(vectors: &mut [Vec<f64>]) {
    for i in 0..vectors.len() {
        let (done, rest) = vectors.split_at_mut(i);
        let current = &mut rest[0];
        for previous in done.iter() {
            let projection = dot(previous, current);
            current
                .iter_mut()
                .zip(previous)
                .for_each(|(c, p)| *c -= projection * p);
        }
        let inverse = 1.0 / norm(current);
        current.iter_mut().for_each(|c| *c *= inverse);
    }
}

/// Flips `p` so that its entry of largest magnitude is positive (the last of equal magnitudes).
fn fix_sign(p: &mut [f64]) {
    let mut largest = 0.0f64;
    for &v in p.iter() {
        if v.abs() >= largest.abs() {
            largest = v;
        }
    }
    if largest < 0.0 {
        p.iter_mut().for_each(|v| *v = -*v);
    }
}

fn norm(v: &[f64]) -> f64 {
    dot(v, v).sqrt()
}

/// `a · b` with four independent partial sums. A plain `zip().sum()` is one chain of dependent
/// additions (the compiler may not reorder floating-point sums), so it waits out the adder's
/// latency on every element; four chains keep the adder busy and let the loop vectorise. This is
/// the inner kernel of the Gram matrix, and measurably the largest part of a small PCA
/// (`benches/synthesis.rs`, `pca_one_joint`).
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    four_lane_sum(a, b, |x, y| x * y)
}

/// `(a · b, a · c)` in one sweep over `a`, each bitwise what [`dot`] gives (its own four partial
/// sums, combined the same way): the boundary functionals take two products of one path, and
/// reading the path once saves a quarter of the loads.
pub(crate) fn dot2(a: &[f64], b: &[f64], c: &[f64]) -> (f64, f64) {
    if b.len() != c.len() {
        return (dot(a, b), dot(a, c));
    }
    let n = a.len().min(b.len());
    let (a, b, c) = (&a[..n], &b[..n], &c[..n]);
    let (a4, b4, c4) = (a.chunks_exact(4), b.chunks_exact(4), c.chunks_exact(4));
    let tail =
        |other: &[f64]| -> f64 { a4.remainder().iter().zip(other).map(|(&x, &y)| x * y).sum() };
    let (tail_b, tail_c) = (tail(b4.remainder()), tail(c4.remainder()));
    let mut lanes_b = [0.0f64; 4];
    let mut lanes_c = [0.0f64; 4];
    for ((x, y), z) in a4.zip(b4).zip(c4) {
        for lane in 0..4 {
            lanes_b[lane] += x[lane] * y[lane];
            lanes_c[lane] += x[lane] * z[lane];
        }
    }
    (
        (lanes_b[0] + lanes_b[1]) + (lanes_b[2] + lanes_b[3]) + tail_b,
        (lanes_c[0] + lanes_c[1]) + (lanes_c[2] + lanes_c[3]) + tail_c,
    )
}

/// `‖a − b‖²` over the common length, with four independent partial sums (as the PCA's dot products).
pub fn squared_distance(a: &[f64], b: &[f64]) -> f64 {
    four_lane_sum(a, b, |x, y| (x - y) * (x - y))
}

/// `Σ term(a_i, b_i)` over the common length in four independent partial sums, combined as
/// `(s0 + s1) + (s2 + s3) + tail`.
#[inline(always)]
fn four_lane_sum(a: &[f64], b: &[f64], term: impl Fn(f64, f64) -> f64) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut lanes = [0.0f64; 4];
    let (a4, b4) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail: f64 = a4
        .remainder()
        .iter()
        .zip(b4.remainder())
        .map(|(&x, &y)| term(x, y))
        .sum();
    for (x, y) in a4.zip(b4) {
        for lane in 0..4 {
            lanes[lane] += term(x[lane], y[lane]);
        }
    }
    (lanes[0] + lanes[1]) + (lanes[2] + lanes[3]) + tail
}

#[cfg(test)]
mod tests {
    use nalgebra::DMatrix;

    use super::*;
    use crate::motion::test_paths::{max_diff, rng, smooth_paths};

    fn refs(paths: &[Vec<f64>]) -> Vec<&[f64]> {
        paths.iter().map(|p| p.as_slice()).collect()
    }

    fn dot(a: &[f64], b: &[f64]) -> f64 {
        a.iter().zip(b).map(|(x, y)| x * y).sum()
    }

    /// faer's thin SVD of the centred stack, an independent implementation: singular values and
    /// right singular vectors (signs fixed as the product does), decreasing σ.
    fn faer_svd(paths: &[Vec<f64>]) -> (Vec<f64>, Vec<Vec<f64>>) {
        let k = paths.len();
        let mean: Vec<f64> = (0..GRID_SAMPLES)
            .map(|t| paths.iter().map(|p| p[t]).sum::<f64>() / k as f64)
            .collect();
        let matrix = faer::Mat::<f64>::from_fn(k, GRID_SAMPLES, |r, c| paths[r][c] - mean[c]);
        let svd = matrix.thin_svd().expect("faer svd");
        let (v, s) = (svd.V(), svd.S().column_vector());
        let sigmas = (0..v.ncols()).map(|i| s[i]).collect();
        let vectors = (0..v.ncols())
            .map(|i| {
                let mut p: Vec<f64> = (0..GRID_SAMPLES).map(|r| v[(r, i)]).collect();
                fix_sign(&mut p);
                p
            })
            .collect();
        (sigmas, vectors)
    }

    #[test]
    fn full_rank_basis_reproduces_every_input_path() {
        let paths = smooth_paths(&mut rng(11), 6);
        let basis = fit_joint_basis(&refs(&paths), 10).unwrap();
        assert_eq!(basis.rank, 5);
        assert_eq!(basis.components.len(), 5);
        for path in &paths {
            // project the centred path on the components and add the mean back
            let centred: Vec<f64> = path.iter().zip(&basis.mean).map(|(y, m)| y - m).collect();
            let mut rebuilt = basis.mean.clone();
            for p in &basis.components {
                let weight = dot(&centred, p);
                rebuilt
                    .iter_mut()
                    .zip(p)
                    .for_each(|(r, v)| *r += weight * v);
            }
            assert!(
                max_diff(&rebuilt, path) < 1e-12,
                "{}",
                max_diff(&rebuilt, path)
            );
        }
    }

    #[test]
    fn components_are_orthonormal_and_explained_ratios_sum_to_one() {
        let paths = smooth_paths(&mut rng(12), 9);
        let basis = fit_joint_basis(&refs(&paths), 4).unwrap();
        assert_eq!(basis.rank, 8);
        assert_eq!(basis.components.len(), 4);
        assert_eq!(basis.explained.len(), 8);
        assert!((basis.explained.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!(basis.explained.windows(2).all(|w| w[0] >= w[1]));
        assert!(basis.singular_values.windows(2).all(|w| w[0] >= w[1]));
        for (i, a) in basis.components.iter().enumerate() {
            for (j, b) in basis.components.iter().enumerate() {
                let expected = if i == j { 1.0 } else { 0.0 };
                assert!((dot(a, b) - expected).abs() < 1e-12, "p{i}·p{j}");
            }
        }
        // Σσ² is the total centred energy
        let energy: f64 = paths
            .iter()
            .flat_map(|p| p.iter().zip(&basis.mean).map(|(y, m)| (y - m).powi(2)))
            .sum();
        let sigma_energy: f64 = basis.singular_values.iter().map(|s| s * s).sum();
        assert!((energy - sigma_energy).abs() < 1e-10 * energy);
    }

    #[test]
    fn the_gram_route_agrees_with_faers_thin_svd() {
        for k in [2, 3, 4, 5, 6, 7, 8, 9, 12, 30] {
            let paths = smooth_paths(&mut rng(13 + k as u64), k);
            let (sigmas, vectors) = faer_svd(&paths);
            let gram = fit_joint_basis(&refs(&paths), 4).unwrap();
            let rank = sigmas.iter().take_while(|&&s| s > 1e-9 * sigmas[0]).count();
            assert_eq!(gram.rank, rank, "k = {k}");
            assert!(
                max_diff(&gram.singular_values, &sigmas[..rank]) < 1e-9 * sigmas[0],
                "k = {k}"
            );
            for (a, b) in gram.components.iter().zip(&vectors) {
                assert!(max_diff(a, b) < 1e-8, "k = {k}: {}", max_diff(a, b));
            }
        }
    }

    #[test]
    fn rank_counts_distinct_paths_only() {
        let mut paths = smooth_paths(&mut rng(14), 4);
        paths.push(paths[1].clone());
        paths.push(paths[3].clone());
        let basis = fit_joint_basis(&refs(&paths), 10).unwrap();
        assert_eq!(basis.rank, 3);
        assert_eq!(basis.components.len(), 3);
        // three copies of one path, and a single path, have no variation at all
        let same = vec![paths[0].clone(); 3];
        assert_eq!(fit_joint_basis(&refs(&same), 4).unwrap().rank, 0);
        let single = fit_joint_basis(&refs(&paths[..1]), 4).unwrap();
        assert_eq!(single.rank, 0);
        assert!(single.components.is_empty() && single.explained.is_empty());
        assert_eq!(single.mean, paths[0]);
    }

    #[test]
    fn motion_basis_fits_each_joint_column() {
        let paths = smooth_paths(&mut rng(15), 8);
        let trajectories: Vec<Trajectory> = (0..4)
            .map(|i| {
                let samples = DMatrix::from_fn(GRID_SAMPLES, 2, |k, j| paths[2 * i + j][k]);
                Trajectory::new(1.0 + i as f64, samples).unwrap()
            })
            .collect();
        let views: Vec<&Trajectory> = trajectories.iter().collect();
        let basis = fit_motion_basis(&views, 3).unwrap();
        assert_eq!(basis.joints.len(), 2);
        let joint1: Vec<&[f64]> = (0..4).map(|i| paths[2 * i + 1].as_slice()).collect();
        assert_eq!(basis.joints[1], fit_joint_basis(&joint1, 3).unwrap());
        let odd = Trajectory::new(1.0, DMatrix::zeros(GRID_SAMPLES, 3)).unwrap();
        let mixed = [&trajectories[0], &odd];
        assert_eq!(
            fit_motion_basis(&mixed, 3),
            Err(MotionError::JointCount {
                index: 1,
                expected: 2,
                got: 3
            })
        );
        assert_eq!(fit_motion_basis(&[], 3), Err(MotionError::NoPaths));
    }

    #[test]
    fn bad_paths_are_typed_errors() {
        assert_eq!(fit_joint_basis(&[], 3), Err(MotionError::NoPaths));
        let good = vec![0.0; GRID_SAMPLES];
        let short = vec![0.0; 50];
        assert!(matches!(
            fit_joint_basis(&[&good, &short], 3),
            Err(MotionError::SampleCount {
                expected: 101,
                got: 50,
                ..
            })
        ));
        let mut nan = good.clone();
        nan[40] = f64::NAN;
        let error = fit_joint_basis(&[&good, &nan], 3).unwrap_err();
        assert!(matches!(error, MotionError::NonFinite { sample: 40, .. }));
        assert!(error.to_string().contains("path 1"), "{error}");
    }
}
