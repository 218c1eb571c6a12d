//! Prior-weighted synthesis: the PCA of a selection as a Gaussian prior over joint paths, with the
//! boundary conditions met exactly by the coefficients of least prior-weighted norm.
//!
//! Per joint, a path is `q(s) = μ(s) + Σ_i x_i c_i(s)` over the columns
//! `c = [p_1 … p_r, 1, h(s), g_0(s), g_1(s)]`: every principal component the selection supports
//! (`r = rank ≤ k − 1`, not only three), an offset, the minimum-jerk ramp `h(s) = 10s³ − 15s⁴ + 6s⁵`
//! and the two quintic slope terms `g_0(s) = s − 6s³ + 8s⁴ − 3s⁵`, `g_1(s) = −4s³ + 7s⁴ − 3s⁵` (slope 1 at
//! one end, value, slope and curvature 0 elsewhere at the ends). The prior is `x ~ N(0, Λ)` with
//! `Λ_ii = σ_i² / k` for component `i` (its variance among the k selected paths) and
//! `τ² = breadth · v̄` for each of the four smooth terms, `v̄ = Σ_i σ_i² / (k · N+1)` being the selection's
//! mean pointwise variance (rad²). The four boundary conditions `A x = b` (values and slopes at both
//! ends, the interpolant's own functionals, so they hold for the spline to round-off) are met by the
//! mean of the prior conditioned on them:
//!
//! `x = Λ Aᵀ (A Λ Aᵀ)⁻¹ b`,
//!
//! the `x` of least `Σ_i x_i² / Λ_ii` with `A x = b`. This is what a ProMP does in its weight space:
//! each direction is used in proportion to how much the demonstrations vary along it, so a start or
//! end the neighbours did not share is met by the shapes that co-vary with it, and what they cannot
//! carry goes to the smooth terms. The four smooth terms' functionals span R⁴, so `A Λ Aᵀ` is positive
//! definite at any rank (one 4×4 Cholesky solve per joint).
//!
//! With every component kept, `Σ_i Λ_ii p_i p_iᵀ = YᵀY / k` for the centred stack `Y`, so none of
//! this needs the principal directions ([`JointPrior`]): per joint, the centred paths, their slope
//! functionals (two 101-long dot products each), one 4×4 solve and `O(101 · (k + 4))` to assemble
//! the path. Only the rank, which the answer reports, needs the k×k Gram's eigenvalues.

use std::sync::OnceLock;

use nalgebra::{Matrix4, Vector4};

use super::GRID_SAMPLES;
use super::basis::{centre, centred_rank, per_joint};
use super::boundary::{JointBoundary, quintic_hermite_grid};
use super::error::MotionError;
use super::trajectory::{Interpolant, Trajectory};

/// Default prior variance of each smooth term relative to the selection's mean pointwise variance:
/// as broad as the demonstrations' own variation, so the smooth terms and the components share what
/// the boundary conditions ask (leave-one-subject-out figures of this default: `docs/RESULTS.md`).
pub const DEFAULT_BREADTH: f64 = 1.0;

/// Floor of the smooth terms' prior variance, rad², so a selection whose paths coincide (rank 0)
/// still meets its boundary conditions through the smooth terms.
const VARIANCE_FLOOR: f64 = 1e-8;

/// The four smooth terms sampled on the grid with their boundary functionals.
struct SmoothTerms {
    columns: [[f64; GRID_SAMPLES]; 4],
    functionals: [[f64; 4]; 4],
}

fn smooth_terms() -> &'static SmoothTerms {
    static TERMS: OnceLock<SmoothTerms> = OnceLock::new();
    TERMS.get_or_init(|| {
        let [_, h2, _, h4] = quintic_hermite_grid();
        // h₃ in the factored form s³(10 − 15s + 6s²): the table's h₃ to round-off, and the form
        // the golden answers of the conditioned synthesis were made with
        let h3 = std::array::from_fn(|k| {
            let s = k as f64 / (GRID_SAMPLES - 1) as f64;
            s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
        });
        let columns = [[1.0; GRID_SAMPLES], h3, *h2, *h4];
        let interpolant = Interpolant::grid();
        let functionals = std::array::from_fn(|i| interpolant.boundary_functionals(&columns[i]));
        SmoothTerms {
            columns,
            functionals,
        }
    })
}

/// Settings of the prior.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prior {
    /// Prior variance of each smooth term over the selection's mean pointwise variance.
    pub breadth: f64,
    /// Factor on every component's variance (1 = the selection's own; smaller pulls the path
    /// toward the mean with smooth corrections, the fallback inside the joint limits).
    pub component_scale: f64,
}

impl Default for Prior {
    fn default() -> Self {
        Prior {
            breadth: DEFAULT_BREADTH,
            component_scale: 1.0,
        }
    }
}

/// The prior of one joint over a selection of k paths, kept as the centred paths themselves.
///
/// With every component kept, `Σ_i (σ_i² / k) p_i p_iᵀ = YᵀY / k` for the centred stack `Y`
/// (k × 101), so the conditioned path needs no principal directions: only each centred path `y_j`,
/// its four boundary functionals `L(y_j)` and `Yᵀ w` for a k-vector `w`. The rank (the principal
/// components the path draws on) is counted as [`super::fit_joint_basis`] counts it.
#[derive(Debug, Clone, PartialEq)]
pub struct JointPrior {
    mean: Vec<f64>,
    mean_functionals: [f64; 4],
    centred: Vec<f64>,
    functionals: Vec<[f64; 4]>,
    total_variance: f64,
    rank: usize,
}

impl JointPrior {
    /// The prior of k paths (each `GRID_SAMPLES` long).
    ///
    /// # Errors
    /// As [`super::fit_joint_basis`].
    pub fn fit(paths: &[&[f64]]) -> Result<JointPrior, MotionError> {
        let centred = centre(paths)?;
        let rank = centred_rank(&centred)?;
        let interpolant = Interpolant::grid();
        // a rank-0 selection (identical paths, or equal to round-off) carries no components
        let (rows, functionals, total_variance) = if rank == 0 {
            (Vec::new(), Vec::new(), 0.0)
        } else {
            let functionals = centred
                .rows
                .chunks_exact(GRID_SAMPLES)
                .map(|row| interpolant.boundary_functionals(row))
                .collect();
            let total = super::basis::dot(&centred.rows, &centred.rows);
            (centred.rows, functionals, total)
        };
        Ok(JointPrior {
            mean_functionals: interpolant.boundary_functionals(&centred.mean),
            mean: centred.mean,
            centred: rows,
            functionals,
            total_variance,
            rank,
        })
    }

    /// The selection's mean path, `GRID_SAMPLES` long.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// Principal components the selection supports (its rank, ≤ k − 1).
    pub fn rank(&self) -> usize {
        self.rank
    }

    /// `Σ_i σ_i² = ‖Y‖_F²`, rad² (0 for rank 0).
    pub fn total_variance(&self) -> f64 {
        self.total_variance
    }
}

/// One [`JointPrior`] per joint of a selection of trajectories.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionPrior {
    /// The per-joint priors, in joint order.
    pub joints: Vec<JointPrior>,
    /// Number of selected paths k.
    pub selected: usize,
}

/// The prior of every joint of k trajectories (their samples only).
///
/// # Errors
/// [`MotionError::NoPaths`] for no trajectories, [`MotionError::JointCount`] when joint counts
/// differ, and the errors of [`JointPrior::fit`].
pub fn fit_motion_prior(trajectories: &[&Trajectory]) -> Result<MotionPrior, MotionError> {
    let joints = per_joint(trajectories, JointPrior::fit)?;
    Ok(MotionPrior {
        joints,
        selected: trajectories.len(),
    })
}

/// The conditioned path of one joint into `out` (`GRID_SAMPLES` long); returns the number of
/// principal components it draws on (the selection's rank, or 0 when `component_scale` is 0).
///
/// # Errors
/// [`MotionError::Decomposition`] if the 4×4 system is not positive definite (non-finite input).
///
/// # Panics
/// If `out` is not `GRID_SAMPLES` long (an internal invariant).
pub fn condition_joint(
    prior_paths: &JointPrior,
    boundary: &JointBoundary,
    prior: &Prior,
    out: &mut [f64],
) -> Result<usize, MotionError> {
    assert_eq!(
        out.len(),
        GRID_SAMPLES,
        "out must have GRID_SAMPLES samples"
    );
    let terms = smooth_terms();
    let k = (prior_paths.centred.len() / GRID_SAMPLES).max(1) as f64;
    let use_components = prior.component_scale > 0.0 && prior_paths.rank > 0;
    let path_variance = prior.component_scale / k;
    let mean_variance = prior_paths.total_variance / (k * GRID_SAMPLES as f64);
    let smooth_variance = (prior.breadth * mean_variance).max(VARIANCE_FLOOR);

    // A Λ Aᵀ = (c / k) Σ_j L(y_j) L(y_j)ᵀ + τ² Σ_t L(h_t) L(h_t)ᵀ, and b = conditions − L(μ)
    let mut s = Matrix4::<f64>::zeros();
    let mut accumulate = |f: &[f64; 4], weight: f64| {
        for r in 0..4 {
            for c in 0..4 {
                s[(r, c)] += weight * f[r] * f[c];
            }
        }
    };
    if use_components {
        prior_paths
            .functionals
            .iter()
            .for_each(|f| accumulate(f, path_variance));
    }
    terms
        .functionals
        .iter()
        .for_each(|f| accumulate(f, smooth_variance));
    let mean = &prior_paths.mean_functionals;
    let b = Vector4::new(
        boundary.q0 - mean[0],
        boundary.qf - mean[1],
        boundary.slope0 - mean[2],
        boundary.slope1 - mean[3],
    );
    let y = s
        .cholesky()
        .ok_or(MotionError::Decomposition {
            route: "cholesky of the conditioned boundary system",
        })?
        .solve(&b);
    let along = |f: &[f64; 4]| f[0] * y[0] + f[1] * y[1] + f[2] * y[2] + f[3] * y[3];

    // μ + (c / k) Yᵀ (L(Y) y) + τ² Σ_t (L(h_t) · y) h_t
    out.copy_from_slice(&prior_paths.mean);
    if use_components {
        for (row, f) in prior_paths
            .centred
            .chunks_exact(GRID_SAMPLES)
            .zip(&prior_paths.functionals)
        {
            let w = path_variance * along(f);
            out.iter_mut().zip(row).for_each(|(o, c)| *o += w * c);
        }
    }
    for (column, f) in terms.columns.iter().zip(&terms.functionals) {
        let x = smooth_variance * along(f);
        out.iter_mut().zip(column).for_each(|(o, c)| *o += x * c);
    }
    Ok(if use_components { prior_paths.rank } else { 0 })
}

/// The quintic Hermite blend of one joint's boundary conditions into `out` (`GRID_SAMPLES` long):
/// `a + b h + c g_0 + d g_1` with the four coefficients solved against the interpolant's own
/// boundary functionals (the sampled quintic's spline slopes differ from the analytic ones by the
/// discretisation), so the conditions hold for the spline to round-off. For a joint at rest at both
/// ends it is the minimum-jerk path, up to that discretisation.
///
/// # Panics
/// If `out` is not `GRID_SAMPLES` long (an internal invariant).
pub fn hermite_path(boundary: &JointBoundary, out: &mut [f64]) {
    assert_eq!(
        out.len(),
        GRID_SAMPLES,
        "out must have GRID_SAMPLES samples"
    );
    let terms = smooth_terms();
    let m = Matrix4::from_fn(|r, c| terms.functionals[c][r]);
    let b = Vector4::new(boundary.q0, boundary.qf, boundary.slope0, boundary.slope1);
    // the four functionals are those of value/slope Hermite terms: m is near the identity pattern
    let x = m
        .lu()
        .solve(&b)
        .expect("the smooth terms' functionals span R^4");
    out.fill(0.0);
    for (column, &coefficient) in terms.columns.iter().zip(x.iter()) {
        out.iter_mut()
            .zip(column)
            .for_each(|(o, c)| *o += coefficient * c);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::fit_joint_basis;
    use crate::motion::test_paths::{rng, smooth_paths};

    fn meets(out: &[f64], bc: &JointBoundary) -> f64 {
        let f = Interpolant::grid().boundary_functionals(out);
        (f[0] - bc.q0)
            .abs()
            .max((f[1] - bc.qf).abs())
            .max((f[2] - bc.slope0).abs())
            .max((f[3] - bc.slope1).abs())
    }

    #[test]
    fn conditioned_paths_meet_their_boundary_conditions_exactly_at_every_rank() {
        for k in [1, 2, 3, 6, 12] {
            let paths = smooth_paths(&mut rng(7), k);
            let views: Vec<&[f64]> = paths.iter().map(Vec::as_slice).collect();
            let basis = fit_joint_basis(&views, GRID_SAMPLES).expect("pca");
            for bc in [
                JointBoundary {
                    q0: 0.1,
                    qf: 0.9,
                    slope0: 0.0,
                    slope1: 0.0,
                },
                JointBoundary {
                    q0: -0.4,
                    qf: 1.3,
                    slope0: 0.7,
                    slope1: -0.2,
                },
            ] {
                let mut out = vec![0.0; GRID_SAMPLES];
                let prior = JointPrior::fit(&views).expect("prior");
                let used =
                    condition_joint(&prior, &bc, &Prior::default(), &mut out).expect("conditioned");
                assert_eq!(used, basis.components.len());
                assert!(
                    meets(&out, &bc) < 1e-9,
                    "k = {k}: off by {}",
                    meets(&out, &bc)
                );
            }
        }
    }

    #[test]
    fn a_boundary_the_selection_shares_returns_one_of_its_paths_when_the_others_are_its_mirror() {
        // two paths symmetric about their mean: the first component is their difference, so asking
        // for the first path's own boundary conditions returns the first path (the smooth terms are
        // not needed: the component alone meets all four, at the least prior-weighted norm)
        let paths = smooth_paths(&mut rng(3), 2);
        let views: Vec<&[f64]> = paths.iter().map(Vec::as_slice).collect();
        let bc = JointBoundary::of_path(&paths[0]);
        let prior = Prior {
            breadth: 1e-9,
            component_scale: 1.0,
        };
        let mut out = vec![0.0; GRID_SAMPLES];
        let paths_prior = JointPrior::fit(&views).expect("prior");
        condition_joint(&paths_prior, &bc, &prior, &mut out).expect("conditioned");
        let worst = out
            .iter()
            .zip(&paths[0])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-6, "{worst}");
    }

    #[test]
    fn the_solution_has_the_least_prior_weighted_norm_among_exact_ones() {
        // perturb the conditioned coefficients along the null space of A: the norm only grows
        let paths = smooth_paths(&mut rng(11), 6);
        let views: Vec<&[f64]> = paths.iter().map(Vec::as_slice).collect();
        let basis = fit_joint_basis(&views, GRID_SAMPLES).expect("pca");
        let bc = JointBoundary {
            q0: 0.2,
            qf: 1.1,
            slope0: 0.1,
            slope1: 0.0,
        };
        let prior = Prior::default();
        let mut out = vec![0.0; GRID_SAMPLES];
        let paths_prior = JointPrior::fit(&views).expect("prior");
        condition_joint(&paths_prior, &bc, &prior, &mut out).expect("conditioned");
        // Mahalanobis norm of a path's departure from the mean, computed in the column space by
        // least squares (the columns are independent on the grid)
        let terms = smooth_terms();
        let mut columns: Vec<Vec<f64>> = basis.components.clone();
        columns.extend(terms.columns.iter().map(|c| c.to_vec()));
        let n = columns.len();
        let design = nalgebra::DMatrix::from_fn(GRID_SAMPLES, n, |r, c| columns[c][r]);
        let coefficients = |path: &[f64]| {
            let d = nalgebra::DVector::from_iterator(
                GRID_SAMPLES,
                path.iter().zip(&basis.mean).map(|(p, m)| p - m),
            );
            design
                .clone()
                .svd(true, true)
                .solve(&d, 1e-12)
                .expect("lsq")
        };
        let variances: Vec<f64> = basis
            .singular_values
            .iter()
            .map(|s| s * s / 6.0)
            .chain(std::iter::repeat_n(
                prior.breadth * basis.singular_values.iter().map(|s| s * s).sum::<f64>()
                    / (6.0 * GRID_SAMPLES as f64),
                4,
            ))
            .collect();
        let norm = |x: &nalgebra::DVector<f64>| {
            x.iter()
                .zip(&variances)
                .map(|(x, v)| x * x / v)
                .sum::<f64>()
        };
        let x = coefficients(&out);
        let best = norm(&x);
        // the null space of the boundary functionals over the columns
        let interpolant = Interpolant::grid();
        let a = nalgebra::DMatrix::from_fn(4, n, |r, c| {
            interpolant.boundary_functionals(&columns[c])[r]
        });
        let svd = a.svd(false, true);
        let vt = svd.v_t.expect("v");
        for row in 4..vt.nrows().min(n) {
            let direction = vt.row(row).transpose();
            for step in [-0.3, -0.01, 0.01, 0.3] {
                let moved = &x + &direction * step;
                assert!(norm(&moved) >= best * (1.0 - 1e-9), "step {step} row {row}");
            }
        }
    }

    #[test]
    fn the_hermite_path_meets_its_boundary_conditions_and_stays_between_rest_ends() {
        let bc = JointBoundary {
            q0: 0.3,
            qf: -0.5,
            slope0: 0.0,
            slope1: 0.0,
        };
        let mut out = vec![0.0; GRID_SAMPLES];
        hermite_path(&bc, &mut out);
        assert!(meets(&out, &bc) < 1e-9);
        assert!(
            out.iter()
                .all(|&q| (-0.5 - 1e-12..=0.3 + 1e-12).contains(&q))
        );
        let moving = JointBoundary {
            q0: 0.3,
            qf: -0.5,
            slope0: 0.4,
            slope1: -0.9,
        };
        hermite_path(&moving, &mut out);
        assert!(meets(&out, &moving) < 1e-9);
    }

    #[test]
    fn a_zero_component_scale_gives_the_mean_with_smooth_corrections_only() {
        let paths = smooth_paths(&mut rng(5), 4);
        let views: Vec<&[f64]> = paths.iter().map(Vec::as_slice).collect();
        let paths_prior = JointPrior::fit(&views).expect("prior");
        let bc = JointBoundary {
            q0: 0.0,
            qf: 1.0,
            slope0: 0.0,
            slope1: 0.0,
        };
        let prior = Prior {
            breadth: 1.0,
            component_scale: 0.0,
        };
        let mut out = vec![0.0; GRID_SAMPLES];
        let used = condition_joint(&paths_prior, &bc, &prior, &mut out).expect("conditioned");
        assert_eq!(used, 0);
        assert!(meets(&out, &bc) < 1e-9);
    }
}

#[cfg(test)]
mod against_the_principal_components {
    //! The conditioned path over the centred paths against the same prior written over explicit
    //! principal components (`Λ_ii = σ_i² / k`), as the module's opening comment states it.
    use super::*;
    use crate::motion::fit_joint_basis;
    use crate::motion::test_paths::{max_diff, rng, smooth_paths};

    /// `x = Λ Aᵀ (A Λ Aᵀ)⁻¹ b` over the components of an eigendecomposition, then `μ + Σ x_i c_i`.
    fn over_components(paths: &[Vec<f64>], bc: &JointBoundary, prior: &Prior) -> Vec<f64> {
        let views: Vec<&[f64]> = paths.iter().map(Vec::as_slice).collect();
        let basis = fit_joint_basis(&views, GRID_SAMPLES).expect("pca");
        let k = paths.len() as f64;
        let interpolant = Interpolant::grid();
        let terms = smooth_terms();
        let total: f64 = basis.singular_values.iter().map(|s| s * s).sum();
        let smooth = (prior.breadth * total / (k * GRID_SAMPLES as f64)).max(VARIANCE_FLOOR);
        let mut columns: Vec<(Vec<f64>, f64)> = basis
            .components
            .iter()
            .zip(&basis.singular_values)
            .map(|(c, s)| (c.clone(), prior.component_scale * s * s / k))
            .collect();
        columns.extend(terms.columns.iter().map(|c| (c.to_vec(), smooth)));
        let a = nalgebra::DMatrix::from_fn(4, columns.len(), |r, c| {
            interpolant.boundary_functionals(&columns[c].0)[r]
        });
        let lambda = nalgebra::DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
            columns.len(),
            columns.iter().map(|c| c.1),
        ));
        let mean = interpolant.boundary_functionals(&basis.mean);
        let b = nalgebra::DVector::from_vec(vec![
            bc.q0 - mean[0],
            bc.qf - mean[1],
            bc.slope0 - mean[2],
            bc.slope1 - mean[3],
        ]);
        let s = &a * &lambda * a.transpose();
        let x = &lambda * a.transpose() * s.lu().solve(&b).expect("solve");
        let mut out = basis.mean.clone();
        for ((column, _), &xi) in columns.iter().zip(x.iter()) {
            out.iter_mut().zip(column).for_each(|(o, c)| *o += xi * c);
        }
        out
    }

    #[test]
    fn the_centred_paths_give_the_path_of_the_explicit_components_at_every_rank_and_scale() {
        let bc = JointBoundary {
            q0: -0.3,
            qf: 1.2,
            slope0: 0.4,
            slope1: -0.1,
        };
        for k in [2, 3, 5, 9, 14] {
            let paths = smooth_paths(&mut rng(21 + k as u64), k);
            let views: Vec<&[f64]> = paths.iter().map(Vec::as_slice).collect();
            let fitted = JointPrior::fit(&views).expect("prior");
            for component_scale in [1.0, 0.25, 0.0] {
                let prior = Prior {
                    breadth: DEFAULT_BREADTH,
                    component_scale,
                };
                let mut out = vec![0.0; GRID_SAMPLES];
                condition_joint(&fitted, &bc, &prior, &mut out).expect("conditioned");
                let reference = over_components(&paths, &bc, &prior);
                let scale = reference.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                assert!(
                    max_diff(&out, &reference) < 1e-10 * scale,
                    "k = {k}, scale {component_scale}: {}",
                    max_diff(&out, &reference)
                );
            }
        }
    }

    #[test]
    fn the_rank_is_the_decompositions_including_repeated_and_identical_paths() {
        let mut paths = smooth_paths(&mut rng(5), 6);
        let check = |paths: &[Vec<f64>]| {
            let views: Vec<&[f64]> = paths.iter().map(Vec::as_slice).collect();
            let prior = JointPrior::fit(&views).expect("prior");
            let basis = fit_joint_basis(&views, GRID_SAMPLES).expect("pca");
            assert_eq!(prior.rank(), basis.rank);
            prior.rank()
        };
        assert_eq!(check(&paths), 5);
        // a repeated path: one direction fewer, found by the full decomposition's fallback
        paths[4] = paths[1].clone();
        assert_eq!(check(&paths), 4);
        // a path that is a mixture of two others: the span loses one more
        paths[5] = paths[0]
            .iter()
            .zip(&paths[2])
            .map(|(a, b)| 0.5 * a + 0.5 * b)
            .collect();
        assert_eq!(check(&paths), 3);
        // all equal: rank 0, and the conditioned path is the mean plus smooth terms
        let same = vec![paths[0].clone(); 4];
        assert_eq!(check(&same), 0);
    }
}
