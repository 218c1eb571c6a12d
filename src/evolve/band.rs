//! The human-anchored genetic operator: least torque with the fingertip held within a band of a
//! reference ("anchor") hand path, exact boundary conditions, joint, velocity and effort limits.
//!
//! Why not the paper's operator alone: with four components and four boundary equations per joint
//! it leaves one free scalar per joint, which buys about 5 % of torque and moves the hand wherever
//! that scalar takes it (DESIGN.md §6). Here the motion keeps far more freedom and a human anchor:
//!
//! - **Freedom.** Per joint j the motion is `q_j(s) = x_j(s) + Σ_l d_{j,l} β_{j,l}(s)`, with `x` the
//!   start motion (which meets the boundary conditions) and the directions `β` built by
//!   [`correction_directions`]: every principal component of the selection that the basis keeps
//!   (up to [`BandOptions::components`]) and [`BandOptions::bumps`] smooth bumps
//!   `s²(1−s)²·P_l(2s−1)` (Legendre `P_l`), each with its four spline boundary functionals (value and
//!   slope at both ends) removed exactly ([`super::enforce_boundary`] toward zero), then
//!   orthonormalised per joint. Any step therefore keeps the boundary conditions to round-off.
//! - **Anchor.** The chord-removed fingertip path (the tip position minus the straight line between
//!   its end points, [`path_deviation_mm`]) must stay within `max_path_deviation_mm` RMS of the
//!   anchor's, a second-order-cone constraint in the linearised step. Since every direction vanishes
//!   at both ends, the chord never moves, and the band is exactly the RMS fingertip distance.
//! - **Limits.** Joint limits and velocity limits are linear in the step (exact); effort limits
//!   `|τ_i(t_k)| ≤ max(τmax_i, |τ_i(t_k)| of the start)` are linearised. To keep the QP small only
//!   rows near their bound are given to it; every accepted step is checked against every row
//!   exactly and a violated row is added and the step solved again.
//!
//! **Method.** Sequential convex programming, i.e. Gauss–Newton with Levenberg–Marquardt damping:
//! at the current motion the torque residuals `r_{k,i} = √w_k τ_i(t_k)` (trapezoid weights, so
//! `½‖r‖²` is exactly `database::torque_cost`) and the fingertip path are linearised in `d`
//! (Jacobians from `robot::rnea_derivative`, three directional passes per joint per knot, and
//! `robot::tip_jacobian`), and the convex QP
//! `min ½‖r + J d‖² + ½λ Σ_i H_ii d_i²` subject to the band cone and the limit rows is solved by
//! clarabel (interior point; DEPENDENCIES.md: pure Rust, checked here, the field's QP/conic solver
//! in Rust). A step is taken only if the true cost falls and the true motion is inside the band and
//! every limit; otherwise the damping grows. The result is therefore never costlier than the start
//! and never outside the band or the limits when the start was inside them.
//!
//! Cost per iteration: `101 × 3·nv` dual RNEA passes and 101 tip Jacobians for the linearisation,
//! one QP of `Σ_j m_j` variables (49 for the default arm) with a few hundred rows at most.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SecondOrderConeT,
    SolverStatus, SupportedConeT,
};
use nalgebra::{DMatrix, Vector3};
use serde::Serialize;

use super::EvolveError;
use super::operator::enforce_boundary;
use crate::motion::{GRID_SAMPLES, Interpolant, MotionBasis, Trajectory};
use crate::robot::LIMIT_TOLERANCE;
use crate::robot::{RobotData, RobotModel, rnea_derivative, tip_jacobian};

/// Default band of the hand path around its human ancestor, mm (chord-removed RMS).
///
/// A first choice, not yet a measured one (README, "Not built yet"): two people doing the same reach
/// differ by about 24 mm and the ProMP on the human database is 23 mm from people, so a band of
/// 10 mm added in quadrature to a ~21 mm synthesis stays under the 1.05 × ProMP target.
pub const DEFAULT_MAX_PATH_DEVIATION_MM: f64 = 10.0;

/// Largest accepted `max_path_deviation_mm`, mm (beyond half a metre the anchor means nothing).
pub const MAX_PATH_DEVIATION_LIMIT_MM: f64 = 500.0;

/// Settings of [`optimize_in_band`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BandOptions {
    /// Band of the chord-removed fingertip path around the anchor, RMS, mm.
    pub max_path_deviation_mm: f64,
    /// Principal components of the selection per joint used as directions (at most).
    pub components: usize,
    /// Smooth bump directions per joint.
    pub bumps: usize,
    /// Gauss–Newton iterations (accepted steps) at most.
    pub max_iterations: usize,
    /// Stop when an accepted step lowers the cost by less than this fraction.
    pub tolerance: f64,
}

impl Default for BandOptions {
    fn default() -> Self {
        Self {
            max_path_deviation_mm: DEFAULT_MAX_PATH_DEVIATION_MM,
            components: 4,
            bumps: 3,
            max_iterations: 12,
            tolerance: 1e-4,
        }
    }
}

impl BandOptions {
    /// Checks the band: finite, > 0 and at most [`MAX_PATH_DEVIATION_LIMIT_MM`].
    ///
    /// # Errors
    /// [`EvolveError::PathDeviation`] otherwise.
    pub fn validate(&self) -> Result<(), EvolveError> {
        check_band(self.max_path_deviation_mm)
    }
}

/// Checks a `max_path_deviation_mm` value: finite, > 0 and at most [`MAX_PATH_DEVIATION_LIMIT_MM`].
///
/// # Errors
/// [`EvolveError::PathDeviation`] otherwise.
pub fn check_band(value: f64) -> Result<(), EvolveError> {
    if value.is_finite() && value > 0.0 && value <= MAX_PATH_DEVIATION_LIMIT_MM {
        Ok(())
    } else {
        Err(EvolveError::PathDeviation {
            value,
            max: MAX_PATH_DEVIATION_LIMIT_MM,
        })
    }
}

/// The result of [`optimize_in_band`].
#[derive(Debug, Clone, PartialEq)]
pub struct BandOptimum {
    /// The optimised motion (the start when no step was accepted or the start was infeasible).
    pub trajectory: Trajectory,
    /// Its torque cost `½∫‖τ‖²dt` over the knots (N²·m²·s).
    pub cost: f64,
    /// The start's cost.
    pub initial_cost: f64,
    /// Chord-removed RMS fingertip distance to the anchor, mm.
    pub path_deviation_mm: f64,
    /// Accepted steps.
    pub iterations: usize,
    /// True if the start was inside the limits and the band (then so is the result).
    pub feasible: bool,
    /// Free variables (directions over all joints).
    pub variables: usize,
}

/// Fingertip positions (m, base frame) at the 101 knots of `samples` (`GRID_SAMPLES × nv`).
///
/// # Errors
/// [`EvolveError::Robot`] for a sample the kinematics refuses.
pub fn hand_path(
    model: &RobotModel,
    data: &mut RobotData,
    samples: &DMatrix<f64>,
) -> Result<Vec<Vector3<f64>>, EvolveError> {
    let nv = model.nv();
    let mut q = vec![0.0; nv];
    (0..samples.nrows())
        .map(|k| {
            for (j, v) in q.iter_mut().enumerate() {
                *v = samples[(k, j)];
            }
            Ok(crate::robot::tip_position(model, data, &q)?)
        })
        .collect()
}

/// Chord-removed RMS distance between two hand paths sampled at the same normalised times, mm:
/// each path minus the straight line between its own first and last point, then the RMS over the
/// samples of the distance between the two. Shape, not placement, is compared; for paths with the
/// same end points it is the plain RMS distance. 0 for empty or mismatched paths.
#[must_use]
pub fn path_deviation_mm(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> f64 {
    if a.len() != b.len() || a.is_empty() {
        return 0.0;
    }
    let n = a.len();
    let last = (n - 1).max(1) as f64;
    let mut sum = 0.0;
    for k in 0..n {
        let s = k as f64 / last;
        let ca = a[0] + (a[n - 1] - a[0]) * s;
        let cb = b[0] + (b[n - 1] - b[0]) * s;
        sum += ((a[k] - ca) - (b[k] - cb)).norm_squared();
    }
    1000.0 * (sum / n as f64).sqrt()
}

/// Per joint, the orthonormal correction directions (each `GRID_SAMPLES` long, zero value and
/// slope at both ends): the basis's components (at most `components`) and `bumps` Legendre bumps,
/// see the module docs. A direction that adds nothing new (norm below 1e-8 after the others are
/// removed) is dropped.
#[must_use]
pub fn correction_directions(
    basis: &MotionBasis,
    components: usize,
    bumps: usize,
) -> Vec<Vec<Vec<f64>>> {
    let bump_paths: Vec<Vec<f64>> = (0..bumps).map(bump).collect();
    basis
        .joints
        .iter()
        .map(|joint| {
            let mut out: Vec<Vec<f64>> = Vec::new();
            let candidates = joint
                .components
                .iter()
                .take(components)
                .chain(bump_paths.iter());
            for c in candidates {
                let mut v = c.clone();
                enforce_boundary(&mut v, [0.0; 4]);
                let before = norm(&v);
                if before == 0.0 {
                    continue;
                }
                // two passes of modified Gram–Schmidt against the accepted directions
                for _ in 0..2 {
                    for u in &out {
                        let p: f64 = u.iter().zip(&v).map(|(a, b)| a * b).sum();
                        for (x, y) in v.iter_mut().zip(u) {
                            *x -= p * y;
                        }
                    }
                }
                let after = norm(&v);
                if after > 1e-8 * before.max(1.0) {
                    v.iter_mut().for_each(|x| *x /= after);
                    out.push(v);
                }
            }
            out
        })
        .collect()
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// `s²(1−s)²·P_l(2s−1)` on the grid.
fn bump(l: usize) -> Vec<f64> {
    (0..GRID_SAMPLES)
        .map(|k| {
            let s = k as f64 / (GRID_SAMPLES - 1) as f64;
            let x = 2.0 * s - 1.0;
            // Legendre recurrence
            let (mut p0, mut p1) = (1.0, x);
            let p = match l {
                0 => 1.0,
                _ => {
                    for n in 1..l {
                        let nf = n as f64;
                        let p2 = ((2.0 * nf + 1.0) * x * p1 - nf * p0) / (nf + 1.0);
                        p0 = p1;
                        p1 = p2;
                    }
                    p1
                }
            };
            s * s * (1.0 - s) * (1.0 - s) * p
        })
        .collect()
}

/// One direction with its normalised-time derivatives.
struct Direction {
    joint: usize,
    value: Vec<f64>,
    d1: Vec<f64>,
    d2: Vec<f64>,
}

/// The linearisation at one motion.
struct Linearisation {
    cost: f64,
    /// `√w_k τ`, knot-major (`k·nv + i`).
    residuals: Vec<f64>,
    /// `∂r/∂d`, `(GRID_SAMPLES·nv) × n`.
    jacobian: DMatrix<f64>,
    /// Torques, knot-major.
    tau: Vec<f64>,
    /// `√w_k`.
    sqrt_weights: Vec<f64>,
    /// Fingertip path.
    hand: Vec<Vector3<f64>>,
    /// `∂p/∂d`, `(3·GRID_SAMPLES) × n`.
    hand_jacobian: DMatrix<f64>,
}

/// Least torque within the band around `anchor` (see the module docs), starting from `start`.
///
/// `directions` per joint as from [`correction_directions`]; `anchor` the reference hand path at
/// the 101 knots (from [`hand_path`]). A start outside the limits or the band is returned
/// unchanged with `feasible: false`.
///
/// # Errors
/// [`EvolveError::Dimension`] if the directions, anchor or start do not fit the model;
/// [`EvolveError::PathDeviation`] for a bad band; [`EvolveError::Robot`] from the dynamics;
/// [`EvolveError::NonFiniteCost`] if the start's cost is not finite; [`EvolveError::Motion`] if a
/// motion cannot be built.
pub fn optimize_in_band(
    model: &RobotModel,
    data: &mut RobotData,
    directions: &[Vec<Vec<f64>>],
    start: &Trajectory,
    anchor: &[Vector3<f64>],
    options: &BandOptions,
) -> Result<BandOptimum, EvolveError> {
    options.validate()?;
    let nv = model.nv();
    check_len("directions joints", nv, directions.len())?;
    check_len("anchor samples", GRID_SAMPLES, anchor.len())?;
    check_len("start samples", GRID_SAMPLES, start.samples.nrows())?;
    check_len("start joints", nv, start.samples.ncols())?;
    let grid = Interpolant::grid();
    let dirs: Vec<Direction> = directions
        .iter()
        .enumerate()
        .flat_map(|(j, list)| {
            list.iter().map(move |v| {
                let m = nalgebra::DVector::from_column_slice(v);
                Direction {
                    joint: j,
                    value: v.clone(),
                    d1: (grid.d1() * &m).as_slice().to_vec(),
                    d2: (grid.d2() * &m).as_slice().to_vec(),
                }
            })
        })
        .collect();
    for d in &dirs {
        check_len("direction samples", GRID_SAMPLES, d.value.len())?;
    }
    let n = dirs.len();
    let duration = start.duration;
    let band = options.max_path_deviation_mm;

    let mut x = start.samples.clone();
    let mut lin = linearise(model, data, &dirs, &x, duration)?;
    if !lin.cost.is_finite() {
        return Err(EvolveError::NonFiniteCost { cost: lin.cost });
    }
    let initial_cost = lin.cost;
    let start_tau = lin.tau.clone();
    let effort_cap: Vec<f64> = (0..GRID_SAMPLES * nv)
        .map(|r| model.effort_limits()[r % nv].max(start_tau[r].abs()))
        .collect();
    let mut deviation = path_deviation_mm(&lin.hand, anchor);
    let feasible = super::within_limits(model, start) && deviation <= band * (1.0 + 1e-9);
    if !feasible || n == 0 {
        return Ok(BandOptimum {
            trajectory: start.clone(),
            cost: lin.cost,
            initial_cost,
            path_deviation_mm: deviation,
            iterations: 0,
            feasible,
            variables: n,
        });
    }

    let limits = Limits::new(model, duration);
    let mut lambda = 1e-3;
    let mut iterations = 0;
    // rows (kind, knot, joint, side) the QP always carries once a step has run into them
    let mut forced: Vec<Row> = Vec::new();
    let mut x1 = grid.d1() * &x;
    while iterations < options.max_iterations {
        let h = lin.jacobian.tr_mul(&lin.jacobian);
        let g = lin
            .jacobian
            .tr_mul(&nalgebra::DVector::from_column_slice(&lin.residuals));
        let cone = band_cone(&lin, anchor, band * 0.98, deviation);
        let mut accepted = None;
        let mut attempts = 0;
        while attempts < 30 && lambda < 1e12 {
            attempts += 1;
            let rows = limit_rows(&limits, &dirs, &x, &x1, &lin, &effort_cap, &forced, nv);
            let Some(step) = solve_qp(&h, g.as_slice(), lambda, &rows, &cone, n) else {
                lambda *= 10.0;
                continue;
            };
            let trial = apply(&x, &dirs, &step);
            let trial1 = grid.d1() * &trial;
            let violated = limits.violations(&trial, &trial1, nv);
            if !violated.is_empty() {
                let before = forced.len();
                for r in violated {
                    if !forced.contains(&r) {
                        forced.push(r);
                    }
                }
                if forced.len() == before {
                    lambda *= 10.0;
                }
                continue;
            }
            let trial_lin = linearise(model, data, &dirs, &trial, duration)?;
            let mut effort_bad = Vec::new();
            for (r, (&t, &cap)) in trial_lin.tau.iter().zip(&effort_cap).enumerate() {
                if t.abs() > cap + 1e-9 * cap.max(1.0) {
                    effort_bad.push(Row::Effort {
                        knot: r / nv,
                        joint: r % nv,
                        upper: t > 0.0,
                    });
                }
            }
            if !effort_bad.is_empty() {
                let before = forced.len();
                for r in effort_bad {
                    if !forced.contains(&r) {
                        forced.push(r);
                    }
                }
                if forced.len() == before {
                    lambda *= 10.0;
                }
                continue;
            }
            let trial_deviation = path_deviation_mm(&trial_lin.hand, anchor);
            if trial_lin.cost.is_finite() && trial_lin.cost < lin.cost && trial_deviation <= band {
                accepted = Some((trial, trial1, trial_lin, trial_deviation));
                break;
            }
            lambda *= 10.0;
        }
        let Some((trial, trial1, trial_lin, trial_deviation)) = accepted else {
            break;
        };
        let change = (lin.cost - trial_lin.cost) / lin.cost;
        x = trial;
        x1 = trial1;
        lin = trial_lin;
        deviation = trial_deviation;
        iterations += 1;
        lambda = (lambda / 3.0).max(1e-9);
        if change < options.tolerance {
            break;
        }
    }
    let trajectory = Trajectory::new(duration, x)?;
    Ok(BandOptimum {
        trajectory,
        cost: lin.cost,
        initial_cost,
        path_deviation_mm: deviation,
        iterations,
        feasible,
        variables: n,
    })
}

/// `x + Σ d_i β_i`.
fn apply(x: &DMatrix<f64>, dirs: &[Direction], step: &[f64]) -> DMatrix<f64> {
    let mut out = x.clone();
    for (d, &s) in dirs.iter().zip(step) {
        let mut col = out.column_mut(d.joint);
        for (c, b) in col.iter_mut().zip(&d.value) {
            *c += s * b;
        }
    }
    out
}

/// Torque residuals, their Jacobian, the fingertip path and its Jacobian at `x`.
fn linearise(
    model: &RobotModel,
    data: &mut RobotData,
    dirs: &[Direction],
    x: &DMatrix<f64>,
    duration: f64,
) -> Result<Linearisation, EvolveError> {
    let nv = model.nv();
    let n = dirs.len();
    let grid = Interpolant::grid();
    let x1 = grid.d1() * x;
    let x2 = grid.d2() * x;
    let (inv_t, inv_t2) = (1.0 / duration, 1.0 / (duration * duration));
    let h = duration / (GRID_SAMPLES - 1) as f64;
    let mut residuals = vec![0.0; GRID_SAMPLES * nv];
    let mut tau_all = vec![0.0; GRID_SAMPLES * nv];
    let mut jacobian = DMatrix::zeros(GRID_SAMPLES * nv, n);
    let mut hand = Vec::with_capacity(GRID_SAMPLES);
    let mut hand_jacobian = DMatrix::zeros(3 * GRID_SAMPLES, n);
    let (mut q, mut v, mut a) = (vec![0.0; nv], vec![0.0; nv], vec![0.0; nv]);
    let zero = vec![0.0; nv];
    let mut unit = vec![0.0; nv];
    // ∂τ/∂q, ∂τ/∂q̇, ∂τ/∂q̈ at one knot, column j = joint j
    let mut partials = [
        DMatrix::zeros(nv, nv),
        DMatrix::zeros(nv, nv),
        DMatrix::zeros(nv, nv),
    ];
    let mut cost = 0.0;
    let mut sqrt_weights = Vec::with_capacity(GRID_SAMPLES);
    for k in 0..GRID_SAMPLES {
        let w = if k == 0 || k == GRID_SAMPLES - 1 {
            0.5 * h
        } else {
            h
        };
        let sw = w.sqrt();
        sqrt_weights.push(sw);
        for j in 0..nv {
            q[j] = x[(k, j)];
            v[j] = x1[(k, j)] * inv_t;
            a[j] = x2[(k, j)] * inv_t2;
        }
        for j in 0..nv {
            unit.fill(0.0);
            unit[j] = 1.0;
            for (which, p) in partials.iter_mut().enumerate() {
                let (dq, dv, da) = match which {
                    0 => (&unit, &zero, &zero),
                    1 => (&zero, &unit, &zero),
                    _ => (&zero, &zero, &unit),
                };
                let (tau, dtau) = rnea_derivative(model, data, &q, &v, &a, dq, dv, da)?;
                if j == 0 && which == 0 {
                    tau_all[k * nv..(k + 1) * nv].copy_from_slice(tau);
                }
                p.column_mut(j).copy_from_slice(dtau);
            }
        }
        let tau = &tau_all[k * nv..(k + 1) * nv];
        for i in 0..nv {
            residuals[k * nv + i] = sw * tau[i];
        }
        cost += 0.5 * w * tau.iter().map(|t| t * t).sum::<f64>();
        for (c, d) in dirs.iter().enumerate() {
            let j = d.joint;
            let (b0, b1, b2) = (d.value[k], d.d1[k] * inv_t, d.d2[k] * inv_t2);
            for i in 0..nv {
                jacobian[(k * nv + i, c)] = sw
                    * (b0 * partials[0][(i, j)]
                        + b1 * partials[1][(i, j)]
                        + b2 * partials[2][(i, j)]);
            }
        }
        let jt = tip_jacobian(model, data, &q)?;
        for (c, d) in dirs.iter().enumerate() {
            let b0 = d.value[k];
            for r in 0..3 {
                hand_jacobian[(3 * k + r, c)] = jt[(r, d.joint)] * b0;
            }
        }
        hand.push(crate::robot::frame_position(model, data, model.tip_frame()));
    }
    Ok(Linearisation {
        cost,
        residuals,
        jacobian,
        tau: tau_all,
        sqrt_weights,
        hand,
        hand_jacobian,
    })
}

/// The band as the cone `‖R d + c‖ ≤ ρ` (rows of `R` and `c`, and `ρ`): `‖e + J_p d‖² =
/// ‖R d + c‖² + (‖e‖² − ‖c‖²)` with `e` the chord-removed hand offset from the anchor, through the
/// eigendecomposition of `J_pᵀJ_p` (exact; its size is the number of variables, not of samples).
struct Cone {
    r: DMatrix<f64>,
    c: Vec<f64>,
    rho: f64,
}

fn band_cone(
    lin: &Linearisation,
    anchor: &[Vector3<f64>],
    band_mm: f64,
    deviation_mm: f64,
) -> Cone {
    let n = lin.hand_jacobian.ncols();
    let count = GRID_SAMPLES as f64;
    let last = (GRID_SAMPLES - 1) as f64;
    let (p0, pn) = (lin.hand[0], lin.hand[GRID_SAMPLES - 1]);
    let (a0, an) = (anchor[0], anchor[GRID_SAMPLES - 1]);
    let mut e = nalgebra::DVector::zeros(3 * GRID_SAMPLES);
    for k in 0..GRID_SAMPLES {
        let s = k as f64 / last;
        let off = (lin.hand[k] - (p0 + (pn - p0) * s)) - (anchor[k] - (a0 + (an - a0) * s));
        for r in 0..3 {
            e[3 * k + r] = off[r];
        }
    }
    let gp = lin.hand_jacobian.tr_mul(&lin.hand_jacobian);
    let hvec = lin.hand_jacobian.tr_mul(&e);
    let eig = nalgebra::SymmetricEigen::new(gp);
    let top = eig.eigenvalues.iter().fold(0.0_f64, |m, v| m.max(*v));
    let keep: Vec<usize> = (0..n)
        .filter(|&i| eig.eigenvalues[i] > 1e-12 * top.max(f64::MIN_POSITIVE))
        .collect();
    let mut r = DMatrix::zeros(keep.len(), n);
    let mut c = vec![0.0; keep.len()];
    for (row, &i) in keep.iter().enumerate() {
        let sigma = eig.eigenvalues[i].sqrt();
        let vi = eig.eigenvectors.column(i);
        for col in 0..n {
            r[(row, col)] = sigma * vi[col];
        }
        c[row] = vi.dot(&hvec) / sigma;
    }
    let e2 = e.norm_squared();
    let c2: f64 = c.iter().map(|v| v * v).sum();
    let allowed = count * (band_mm / 1000.0).powi(2) - (e2 - c2).max(0.0);
    // the current point (d = 0) must stay feasible even when it sits between 0.98·band and band
    let current = (count * (deviation_mm / 1000.0).powi(2) - (e2 - c2).max(0.0)).max(0.0);
    let rho = allowed.max(current).max(c2).sqrt();
    Cone { r, c, rho }
}

/// A limit row of the QP.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Row {
    Position {
        knot: usize,
        joint: usize,
        upper: bool,
    },
    Velocity {
        knot: usize,
        joint: usize,
        upper: bool,
    },
    Effort {
        knot: usize,
        joint: usize,
        upper: bool,
    },
}

/// The model's limits in normalised time.
struct Limits {
    lower: Vec<f64>,
    upper: Vec<f64>,
    /// `q̇max·T` (normalised-time slope bound), `inf` if none.
    slope: Vec<f64>,
    /// Position margin below which a row is given to the QP, rad.
    margin: Vec<f64>,
    /// The duration, s.
    duration: f64,
}

impl Limits {
    fn new(model: &RobotModel, duration: f64) -> Self {
        let slope: Vec<f64> = model
            .velocity_limits()
            .iter()
            .map(|&v| {
                if v.is_finite() && v > 0.0 {
                    v * duration
                } else {
                    f64::INFINITY
                }
            })
            .collect();
        let margin = model
            .lower_limits()
            .iter()
            .zip(model.upper_limits())
            .map(|(lo, hi)| {
                let range = hi - lo;
                if range.is_finite() { 0.1 * range } else { 0.3 }
            })
            .collect();
        Self {
            lower: model.lower_limits().to_vec(),
            upper: model.upper_limits().to_vec(),
            slope,
            margin,
            duration,
        }
    }

    /// Every position or velocity row that `x` violates (interior knots only: the ends are fixed).
    fn violations(&self, x: &DMatrix<f64>, x1: &DMatrix<f64>, nv: usize) -> Vec<Row> {
        let mut out = Vec::new();
        for k in 1..GRID_SAMPLES - 1 {
            for joint in 0..nv {
                let q = x[(k, joint)];
                if q > self.upper[joint] + LIMIT_TOLERANCE
                    || q < self.lower[joint] - LIMIT_TOLERANCE
                {
                    out.push(Row::Position {
                        knot: k,
                        joint,
                        upper: q > self.upper[joint],
                    });
                }
                let v = x1[(k, joint)];
                // within_limits allows LIMIT_TOLERANCE in rad/s; the slope is T times that
                if v.abs() > self.slope[joint] + LIMIT_TOLERANCE * self.duration {
                    out.push(Row::Velocity {
                        knot: k,
                        joint,
                        upper: v > 0.0,
                    });
                }
            }
        }
        out
    }
}

/// Linear rows `a·d ≤ b` (dense `a`) near their bounds, plus the forced ones.
#[expect(
    clippy::too_many_arguments,
    reason = "the rows read the motion, its slope, the torques and the caps"
)]
fn limit_rows(
    limits: &Limits,
    dirs: &[Direction],
    x: &DMatrix<f64>,
    x1: &DMatrix<f64>,
    lin: &Linearisation,
    effort_cap: &[f64],
    forced: &[Row],
    nv: usize,
) -> Vec<(Vec<f64>, f64)> {
    let n = dirs.len();
    let mut rows: Vec<Row> = Vec::new();
    for k in 1..GRID_SAMPLES - 1 {
        for joint in 0..nv {
            let q = x[(k, joint)];
            if self_near(q, limits.upper[joint], limits.margin[joint]) {
                rows.push(Row::Position {
                    knot: k,
                    joint,
                    upper: true,
                });
            }
            if self_near(-q, -limits.lower[joint], limits.margin[joint]) {
                rows.push(Row::Position {
                    knot: k,
                    joint,
                    upper: false,
                });
            }
            let v = x1[(k, joint)];
            let s = limits.slope[joint];
            if s.is_finite() && v.abs() > 0.7 * s {
                rows.push(Row::Velocity {
                    knot: k,
                    joint,
                    upper: v > 0.0,
                });
            }
        }
    }
    for (r, (&t, &cap)) in lin.tau.iter().zip(effort_cap).enumerate() {
        if cap.is_finite() && t.abs() > 0.8 * cap {
            rows.push(Row::Effort {
                knot: r / nv,
                joint: r % nv,
                upper: t > 0.0,
            });
        }
    }
    for r in forced {
        if !rows.contains(r) {
            rows.push(*r);
        }
    }
    rows.iter()
        .map(|row| match *row {
            Row::Position { knot, joint, upper } => {
                let mut a = vec![0.0; n];
                for (c, d) in dirs.iter().enumerate() {
                    if d.joint == joint {
                        a[c] = d.value[knot];
                    }
                }
                let q = x[(knot, joint)];
                if upper {
                    (a, (limits.upper[joint] - q).max(0.0))
                } else {
                    (
                        a.iter().map(|v| -v).collect(),
                        (q - limits.lower[joint]).max(0.0),
                    )
                }
            }
            Row::Velocity { knot, joint, upper } => {
                let mut a = vec![0.0; n];
                for (c, d) in dirs.iter().enumerate() {
                    if d.joint == joint {
                        a[c] = d.d1[knot];
                    }
                }
                let v = x1[(knot, joint)];
                // a little inside the bound, so the accepted motion passes within_limits
                let s = limits.slope[joint] * (1.0 - 1e-9);
                if upper {
                    (a, (s - v).max(0.0))
                } else {
                    (a.iter().map(|v| -v).collect(), (s + v).max(0.0))
                }
            }
            Row::Effort { knot, joint, upper } => {
                // τ ≈ τ0 + (J_row / √w) d
                let t = lin.tau[knot * nv + joint];
                let inv = 1.0 / lin.sqrt_weights[knot];
                let a: Vec<f64> = (0..n)
                    .map(|c| lin.jacobian[(knot * nv + joint, c)] * inv)
                    .collect();
                let cap = effort_cap[knot * nv + joint];
                if upper {
                    (a, (cap - t).max(0.0))
                } else {
                    (a.iter().map(|v| -v).collect(), (cap + t).max(0.0))
                }
            }
        })
        .filter(|(a, _)| a.iter().any(|v| *v != 0.0))
        .collect()
}

/// True if `value` is within `margin` of `bound` (from below) and the bound is finite.
fn self_near(value: f64, bound: f64, margin: f64) -> bool {
    bound.is_finite() && bound - value < margin
}

/// The damped QP of one step; `None` if clarabel does not solve it.
fn solve_qp(
    h: &DMatrix<f64>,
    g: &[f64],
    lambda: f64,
    rows: &[(Vec<f64>, f64)],
    cone: &Cone,
    n: usize,
) -> Option<Vec<f64>> {
    let diag_max = (0..n).map(|i| h[(i, i)]).fold(0.0_f64, f64::max);
    let floor = (diag_max * 1e-10).max(1e-12);
    // P: upper triangle, column by column
    let (mut colptr, mut rowval, mut nzval) = (vec![0], Vec::new(), Vec::new());
    for j in 0..n {
        for i in 0..=j {
            let mut v = h[(i, j)];
            if i == j {
                v += lambda * h[(i, i)].max(floor) + floor;
            }
            rowval.push(i);
            nzval.push(v);
        }
        colptr.push(rowval.len());
    }
    let p = CscMatrix::new(n, n, colptr, rowval, nzval);
    // A: the linear rows, then the cone (first row of the cone has no coefficients)
    let m_lin = rows.len();
    let m_cone = 1 + cone.r.nrows();
    let m = m_lin + m_cone;
    let (mut ii, mut jj, mut vv) = (Vec::new(), Vec::new(), Vec::new());
    let mut b = Vec::with_capacity(m);
    for (r, (a, bound)) in rows.iter().enumerate() {
        for (c, &v) in a.iter().enumerate() {
            if v != 0.0 {
                ii.push(r);
                jj.push(c);
                vv.push(v);
            }
        }
        b.push(*bound);
    }
    b.push(cone.rho);
    for r in 0..cone.r.nrows() {
        for c in 0..n {
            let v = cone.r[(r, c)];
            if v != 0.0 {
                ii.push(m_lin + 1 + r);
                jj.push(c);
                vv.push(-v);
            }
        }
        b.push(cone.c[r]);
    }
    let a = CscMatrix::new_from_triplets(m, n, ii, jj, vv);
    let mut cones: Vec<SupportedConeT<f64>> = Vec::with_capacity(2);
    if m_lin > 0 {
        cones.push(NonnegativeConeT(m_lin));
    }
    cones.push(SecondOrderConeT(m_cone));
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(60)
        .build()
        .ok()?;
    let mut solver = DefaultSolver::new(&p, g, &a, &b, &cones, settings).ok()?;
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {
            let x = solver.solution.x.clone();
            x.iter().all(|v| v.is_finite()).then_some(x)
        }
        _ => None,
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::database::torque_cost;
    use crate::evolve::operator::tests::synthetic_trajectory;
    use crate::evolve::within_limits;
    use crate::motion::fit_motion_basis;

    /// Six synthetic reaches, the basis of all of them, and reach 2 as the start and anchor.
    fn setup(model: &RobotModel) -> (Vec<Vec<Vec<f64>>>, Trajectory) {
        let trajectories: Vec<Trajectory> =
            (0..6).map(|p| synthetic_trajectory(model, p)).collect();
        let refs: Vec<&Trajectory> = trajectories.iter().collect();
        let basis = fit_motion_basis(&refs, 4).expect("basis");
        (correction_directions(&basis, 4, 3), trajectories[2].clone())
    }

    #[test]
    fn path_deviation_ignores_the_chord_and_measures_the_shape_in_mm() {
        let a: Vec<Vector3<f64>> = (0..11)
            .map(|k| Vector3::new(0.1 * k as f64, 0.0, 0.0))
            .collect();
        // the same shape moved and tilted (a different chord): no deviation
        let b: Vec<Vector3<f64>> = a
            .iter()
            .enumerate()
            .map(|(k, p)| p + Vector3::new(0.3, 0.01 * k as f64, -0.2))
            .collect();
        assert!(path_deviation_mm(&a, &b) < 1e-9);
        // a sideways bump of 2 cm in the middle sample only: RMS over 11 samples
        let mut c = a.clone();
        c[5].y += 0.02;
        let expected = 1000.0 * (0.02_f64 * 0.02 / 11.0).sqrt();
        assert!((path_deviation_mm(&a, &c) - expected).abs() < 1e-9);
    }

    #[test]
    fn correction_directions_vanish_with_their_slope_at_both_ends_and_are_orthonormal() {
        let model = RobotModel::default_robot();
        let (dirs, _) = setup(&model);
        let grid = Interpolant::grid();
        for joint in &dirs {
            assert_eq!(joint.len(), 7, "four components and three bumps per joint");
            for (i, u) in joint.iter().enumerate() {
                for f in grid.boundary_functionals(u) {
                    assert!(f.abs() < 1e-12, "boundary functional {f}");
                }
                for (l, v) in joint.iter().enumerate() {
                    let dot: f64 = u.iter().zip(v).map(|(a, b)| a * b).sum();
                    let want = if i == l { 1.0 } else { 0.0 };
                    assert!((dot - want).abs() < 1e-10, "{i}·{l} = {dot}");
                }
            }
        }
    }

    #[test]
    fn torque_and_hand_jacobians_match_finite_differences() {
        let model = RobotModel::default_robot();
        let mut data = model.make_data();
        let (dirs, start) = setup(&model);
        let grid = Interpolant::grid();
        let dirs: Vec<Direction> = dirs
            .iter()
            .enumerate()
            .flat_map(|(j, list)| {
                list.iter().map(move |v| {
                    let m = nalgebra::DVector::from_column_slice(v);
                    Direction {
                        joint: j,
                        value: v.clone(),
                        d1: (grid.d1() * &m).as_slice().to_vec(),
                        d2: (grid.d2() * &m).as_slice().to_vec(),
                    }
                })
            })
            .collect();
        let lin = linearise(&model, &mut data, &dirs, &start.samples, start.duration).unwrap();
        let reference = torque_cost(&model, &mut data, &start).unwrap();
        assert!((lin.cost - reference).abs() <= 1e-10 * reference);
        let h = 1e-6;
        for c in [0, 5, 13, 30, dirs.len() - 1] {
            let mut step = vec![0.0; dirs.len()];
            step[c] = h;
            let plus = linearise(
                &model,
                &mut data,
                &dirs,
                &apply(&start.samples, &dirs, &step),
                start.duration,
            )
            .unwrap();
            step[c] = -h;
            let minus = linearise(
                &model,
                &mut data,
                &dirs,
                &apply(&start.samples, &dirs, &step),
                start.duration,
            )
            .unwrap();
            let scale = lin.jacobian.column(c).amax().max(1e-6);
            for r in 0..lin.residuals.len() {
                let fd = (plus.residuals[r] - minus.residuals[r]) / (2.0 * h);
                assert!(
                    (fd - lin.jacobian[(r, c)]).abs() <= 1e-5 * scale,
                    "torque row {r}, direction {c}: {fd} vs {}",
                    lin.jacobian[(r, c)]
                );
            }
            let hscale = lin.hand_jacobian.column(c).amax().max(1e-9);
            for k in 0..GRID_SAMPLES {
                for a in 0..3 {
                    let fd = (plus.hand[k][a] - minus.hand[k][a]) / (2.0 * h);
                    assert!(
                        (fd - lin.hand_jacobian[(3 * k + a, c)]).abs() <= 1e-5 * hscale,
                        "hand knot {k}, axis {a}, direction {c}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_band_optimum_is_cheaper_inside_the_band_and_limits_with_exact_ends() {
        let model = RobotModel::default_robot();
        let mut data = model.make_data();
        let (dirs, start) = setup(&model);
        let anchor = hand_path(&model, &mut data, &start.samples).unwrap();
        let grid = Interpolant::grid();
        let mut saved = Vec::new();
        for band in [2.0, 20.0] {
            let options = BandOptions {
                max_path_deviation_mm: band,
                ..BandOptions::default()
            };
            let out =
                optimize_in_band(&model, &mut data, &dirs, &start, &anchor, &options).unwrap();
            assert!(out.feasible && out.iterations > 0, "{out:?}");
            assert!(
                out.cost < out.initial_cost,
                "{} vs {}",
                out.cost,
                out.initial_cost
            );
            let direct = torque_cost(&model, &mut data, &out.trajectory).unwrap();
            assert!((direct - out.cost).abs() <= 1e-9 * direct);
            let hand = hand_path(&model, &mut data, &out.trajectory.samples).unwrap();
            let dev = path_deviation_mm(&hand, &anchor);
            assert!(dev <= band + 1e-9, "deviation {dev} mm, band {band}");
            assert!((dev - out.path_deviation_mm).abs() < 1e-9);
            assert!(within_limits(&model, &out.trajectory));
            for j in 0..model.nv() {
                let a = grid.boundary_functionals(start.joint_path(j));
                let b = grid.boundary_functionals(out.trajectory.joint_path(j));
                for i in 0..4 {
                    assert!((a[i] - b[i]).abs() < 1e-9, "joint {j} functional {i}");
                }
            }
            saved.push(1.0 - out.cost / out.initial_cost);
        }
        // a wider band cannot save less (the narrow band's optimum is inside the wide one)
        assert!(saved[1] >= saved[0] - 1e-3, "{saved:?}");
    }

    #[test]
    fn a_start_outside_the_band_is_returned_unchanged_and_bad_bands_are_refused() {
        let model = RobotModel::default_robot();
        let mut data = model.make_data();
        let (dirs, start) = setup(&model);
        let other = synthetic_trajectory(&model, 4);
        let anchor = hand_path(&model, &mut data, &other.samples).unwrap();
        let options = BandOptions {
            max_path_deviation_mm: 0.1,
            ..BandOptions::default()
        };
        let out = optimize_in_band(&model, &mut data, &dirs, &start, &anchor, &options).unwrap();
        assert!(!out.feasible);
        assert_eq!(out.trajectory, start);
        for bad in [0.0, -1.0, f64::NAN, 501.0] {
            let options = BandOptions {
                max_path_deviation_mm: bad,
                ..BandOptions::default()
            };
            let err =
                optimize_in_band(&model, &mut data, &dirs, &start, &anchor, &options).unwrap_err();
            assert!(matches!(err, EvolveError::PathDeviation { .. }), "{err}");
        }
    }
}
