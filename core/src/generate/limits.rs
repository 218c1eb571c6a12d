//! The last step inside the joint limits: when even the most conservative solve of a joint leaves
//! its limits (a joint that the neighbours hold at a limit, asked to start or end moving toward
//! it), the smallest smooth change of its path that brings it inside.
//!
//! The change `δ` is a path on the same 101-knot grid (the same interpolant, so it is sampled,
//! differentiated and costed as every other path). It keeps the path's four boundary conditions:
//! `δ_0 = δ_N = 0` and both end slopes unchanged (the interpolant's own slope functionals). Among
//! those, it is the one of least
//!
//! `∫ δ‴(s)² ds + λ ∫ δ(s)² ds`   (normalised time, λ = [`CLOSENESS`])
//!
//! with every knot inside the limits less a margin: [`LIMIT_MARGIN`] (1 mrad) in the middle of the
//! motion, growing as `(s / σ)²` from 0 at the ends (`σ =` [`MARGIN_TAPER`]), so an end that rests
//! on a limit is still met. The jerk term makes the change as smooth as the primitives (it spreads
//! over about `λ^(−1/6)` of the motion around the violation); the second keeps it close to the
//! synthesis elsewhere. It is a small strictly convex quadratic programme, solved by an active set
//! (`least_jerk_change`: the violated constraints are added one at a time, most violated first,
//! from the unconstrained optimum `δ = 0`), with the inverse of the 99×99 objective on the interior
//! knots and its products with the constraint rows built once. The same solve serves the velocity
//! limits ([`super::velocity::slow_down`]), whose programme adds the knots' slopes as rows; here
//! only the knots' values are constrained (the unit rows).
//!
//! The result is checked between the knots too (the spline at ten points per interval); a path
//! that still touches the limits there is solved again with a twice larger margin, at most
//! [`MARGIN_DOUBLINGS`] times. No correction is made when an end state points out of the limits
//! (a start on a limit moving outward), when the limits leave no room for the margin, or when the
//! active set does not settle: then the request is refused as before.

use std::sync::OnceLock;

use nalgebra::{DMatrix, DVector};

use crate::motion::{GRID_INTERVALS, GRID_SAMPLES, Interpolant};
use crate::robot::LIMIT_TOLERANCE;

/// Margin kept inside each limit in the middle of the motion, rad (the evolution's correction
/// keeps the same).
pub const LIMIT_MARGIN: f64 = 1e-3;
/// Normalised time over which the margin grows from 0 at each end to [`LIMIT_MARGIN`].
pub const MARGIN_TAPER: f64 = 0.1;
/// Weight λ of the closeness term against the jerk term (normalised time): the change spreads
/// over about `λ^(−1/6)` ≈ 0.2 of the motion.
pub const CLOSENESS: f64 = 1e4;
/// Times the margin is doubled when the spline still touches a limit between knots.
pub const MARGIN_DOUBLINGS: usize = 3;
/// Most active-set steps before the correction gives up (a plateau at a limit can hold a few dozen
/// knots, each a step in and maybe one out).
const MAX_STEPS: usize = 800;
/// Interior knots, the unknowns (`δ_1 … δ_{N−1}`).
const INTERIOR: usize = GRID_INTERVALS - 1;
/// Constraint rows of the change: the interior knots' values, then their slopes.
const ROWS: usize = 2 * INTERIOR;
/// Points per interval at which the corrected spline is checked.
const CHECK_POINTS: usize = 10;

/// Brings one joint's path (`GRID_SAMPLES` knots) inside `[lower, upper]` by the correction of the
/// module docs; `true` when it did (then `path` is changed: same ends, same end slopes, every
/// point of the spline inside the limits), `false` when no correction is made (`path` unchanged).
///
/// # Panics
/// If `path` is not `GRID_SAMPLES` long (an internal invariant).
pub fn pull_inside(path: &mut [f64], lower: f64, upper: f64) -> bool {
    assert_eq!(
        path.len(),
        GRID_SAMPLES,
        "path must have GRID_SAMPLES samples"
    );
    let n = GRID_INTERVALS;
    let inside = |q: f64| q >= lower - LIMIT_TOLERANCE && q <= upper + LIMIT_TOLERANCE;
    if !inside(path[0]) || !inside(path[n]) || upper <= lower {
        return false;
    }
    // an end on a limit whose slope points out of it: no path from there stays inside
    let interpolant = Interpolant::grid();
    let [_, _, slope0, slope1] = interpolant.boundary_functionals(path);
    let on = |q: f64, limit: f64| (q - limit).abs() <= LIMIT_TOLERANCE;
    if (on(path[0], upper) && slope0 > LIMIT_TOLERANCE)
        || (on(path[0], lower) && slope0 < -LIMIT_TOLERANCE)
        || (on(path[n], upper) && slope1 < -LIMIT_TOLERANCE)
        || (on(path[n], lower) && slope1 > LIMIT_TOLERANCE)
    {
        return false;
    }
    let mut margin = LIMIT_MARGIN.min((upper - lower) / 4.0);
    for _ in 0..=MARGIN_DOUBLINGS {
        // the knots' values only: the unit rows of the programme
        let rooms: Vec<Room> = (1..n)
            .map(|k| Room::inside(path[k], lower, upper, margin * taper(k)))
            .collect();
        let Some(delta) = least_jerk_change(&rooms) else {
            return false;
        };
        let mut corrected = path.to_vec();
        for (q, d) in corrected[1..n].iter_mut().zip(&delta) {
            *q += d;
        }
        if spline_inside(&corrected, lower, upper) {
            path.copy_from_slice(&corrected);
            return true;
        }
        margin = (2.0 * margin).min((upper - lower) / 4.0);
    }
    false
}

/// The taper of the margins at knot `k`: 0 at the ends, 1 from [`MARGIN_TAPER`] on, `(s/σ)²`
/// between.
pub(super) fn taper(k: usize) -> f64 {
    let s = k as f64 / GRID_INTERVALS as f64;
    let t = (s.min(1.0 - s) / MARGIN_TAPER).min(1.0);
    t * t
}

/// The fixed parts of the programme: the inverse `G` of the objective on the interior knots, the
/// constraint rows `A` and the two end-slope functionals through it.
struct Programme {
    /// The constraint rows on the interior knots: rows `0..INTERIOR` pick a knot's value, rows
    /// `INTERIOR..ROWS` its slope (rows 1..N−1 of `D1`).
    rows: DMatrix<f64>,
    /// `G Aᵀ`, INTERIOR × ROWS.
    inverse_rows: DMatrix<f64>,
    /// `A G Aᵀ`, ROWS × ROWS.
    row_gram: DMatrix<f64>,
    /// The two end-slope functionals on the interior knots.
    slopes: [DVector<f64>; 2],
    /// `G aᵢ` of both.
    inverse_slopes: [DVector<f64>; 2],
    /// `aᵢᵀ G Aᵀ`, 2 × ROWS.
    slope_rows: DMatrix<f64>,
    /// `aᵢᵀ G aⱼ`.
    slope_gram: [[f64; 2]; 2],
}

fn programme() -> &'static Programme {
    static PROGRAMME: OnceLock<Programme> = OnceLock::new();
    PROGRAMME.get_or_init(|| {
        let interpolant = Interpolant::grid();
        let (d1, d2) = (interpolant.d1(), interpolant.d2());
        let h = 1.0 / GRID_INTERVALS as f64;
        // jerk on interval k: (M_{k+1} − M_k) / h, with M = D2 y; interior columns only
        let jerk = DMatrix::from_fn(GRID_INTERVALS, INTERIOR, |k, i| {
            (d2[(k + 1, i + 1)] - d2[(k, i + 1)]) / h
        });
        let mut q = jerk.transpose() * &jerk * h;
        for i in 0..INTERIOR {
            q[(i, i)] += CLOSENESS * h;
        }
        let inverse = q
            .cholesky()
            .expect("the correction's objective is positive definite")
            .inverse();
        let rows = DMatrix::from_fn(ROWS, INTERIOR, |r, i| {
            if r < INTERIOR {
                f64::from(u8::from(r == i))
            } else {
                d1[(r - INTERIOR + 1, i + 1)]
            }
        });
        let inverse_rows = &inverse * rows.transpose();
        let row_gram = &rows * &inverse_rows;
        let slopes = [
            DVector::from_column_slice(&interpolant.slope_first()[1..GRID_INTERVALS]),
            DVector::from_column_slice(&interpolant.slope_last()[1..GRID_INTERVALS]),
        ];
        let inverse_slopes = [&inverse * &slopes[0], &inverse * &slopes[1]];
        let slope_rows = DMatrix::from_fn(2, ROWS, |a, r| inverse_rows.column(r).dot(&slopes[a]));
        let slope_gram = [
            [
                slopes[0].dot(&inverse_slopes[0]),
                slopes[0].dot(&inverse_slopes[1]),
            ],
            [
                slopes[1].dot(&inverse_slopes[0]),
                slopes[1].dot(&inverse_slopes[1]),
            ],
        ];
        Programme {
            rows,
            inverse_rows,
            row_gram,
            slopes,
            inverse_slopes,
            slope_rows,
            slope_gram,
        }
    })
}

/// The room of one constraint row `r` of the change: `−low ≤ (A δ)_r ≤ high`, where an excess up
/// to `tolerance` is the solve's round-off on a row held active.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Room {
    pub high: f64,
    pub low: f64,
    pub tolerance: f64,
}

impl Room {
    /// The room of a knot's value `q` inside `[lower, upper]` less `margin` on both sides.
    pub(super) fn inside(q: f64, lower: f64, upper: f64, margin: f64) -> Room {
        Room {
            high: upper - margin - q,
            low: q - (lower + margin),
            tolerance: LIMIT_TOLERANCE,
        }
    }
}

/// One constraint in the active set: `side · (A δ)_row ≤ rhs`.
#[derive(Debug, Clone, Copy)]
struct Active {
    row: usize,
    side: f64,
    rhs: f64,
}

/// The least-jerk change of one path: `δ` on the interior knots of least `∫ δ‴² ds + λ ∫ δ² ds`
/// with `δ_0 = δ_N = 0`, both end slopes unchanged, and the first `rooms.len()` constraint rows
/// inside their rooms (rows `0..INTERIOR` the interior knots' values, then their slopes: the
/// position limits alone are the first [`INTERIOR`], the velocity limits add the rest). A strictly
/// convex quadratic programme, solved by an active set (the most violated row joins first, from
/// `δ = 0`; a row pushing the wrong way leaves). `None` when it does not settle in [`MAX_STEPS`]
/// or its system is singular.
///
/// # Panics
/// If `rooms` holds more than the programme's rows (an internal invariant).
pub(super) fn least_jerk_change(rooms: &[Room]) -> Option<Vec<f64>> {
    assert!(rooms.len() <= ROWS, "at most {ROWS} constraint rows");
    let p = programme();
    let mut active: Vec<Active> = Vec::new();
    let mut delta = DVector::<f64>::zeros(INTERIOR);
    for _ in 0..MAX_STEPS {
        let multipliers = solve_active(p, &active, &mut delta)?;
        // a constraint pushing the wrong way leaves the set first
        if let Some((i, _)) = multipliers
            .iter()
            .enumerate()
            .filter(|(_, m)| **m < 0.0)
            .min_by(|a, b| a.1.total_cmp(b.1))
        {
            active.remove(i);
            continue;
        }
        // then the most violated joins it
        let values = &p.rows * &delta;
        let mut worst: Option<(f64, Active)> = None;
        for (r, room) in rooms.iter().enumerate() {
            for (side, rhs) in [(1.0, room.high), (-1.0, room.low)] {
                let excess = side * values[r] - rhs;
                if excess > room.tolerance && worst.is_none_or(|(w, _)| excess > w) {
                    worst = Some((excess, Active { row: r, side, rhs }));
                }
            }
        }
        match worst {
            None => return Some(delta.as_slice().to_vec()),
            Some((_, next)) if active.iter().any(|a| a.row == next.row) => return None,
            Some((_, next)) => active.push(next),
        }
    }
    None
}

/// The equality-constrained optimum with the two end slopes and the `active` constraints held:
/// `δ = −G (S μ_s + Aᵀ μ_a)`. Writes `δ` and returns the active constraints' multipliers (≥ 0 at
/// the optimum of the inequality programme), or `None` when the system is singular.
fn solve_active(p: &Programme, active: &[Active], delta: &mut DVector<f64>) -> Option<Vec<f64>> {
    let size = 2 + active.len();
    let mut system = DMatrix::<f64>::zeros(size, size);
    let mut rhs = DVector::<f64>::zeros(size);
    for a in 0..2 {
        for b in 0..2 {
            system[(a, b)] = p.slope_gram[a][b];
        }
    }
    for (w, c) in active.iter().enumerate() {
        for a in 0..2 {
            let v = c.side * p.slope_rows[(a, c.row)];
            system[(a, 2 + w)] = v;
            system[(2 + w, a)] = v;
        }
        for (v, other) in active.iter().enumerate() {
            system[(2 + w, 2 + v)] = c.side * other.side * p.row_gram[(c.row, other.row)];
        }
        rhs[2 + w] = -c.rhs;
    }
    let mu = system.lu().solve(&rhs)?;
    if mu.iter().any(|m| !m.is_finite()) {
        return None;
    }
    delta.fill(0.0);
    for a in 0..2 {
        delta.axpy(-mu[a], &p.inverse_slopes[a], 1.0);
    }
    for (w, c) in active.iter().enumerate() {
        delta.axpy(-mu[2 + w] * c.side, &p.inverse_rows.column(c.row), 1.0);
    }
    // what the solve's round-off left of the end slopes, taken back out: the least-norm change
    // in the objective's metric (`G aᵢ`, smooth and zero at the ends) that takes them back to zero
    let g = &p.slope_gram;
    let determinant = g[0][0] * g[1][1] - g[0][1] * g[1][0];
    let r = [p.slopes[0].dot(delta), p.slopes[1].dot(delta)];
    let w = [
        (g[1][1] * r[0] - g[0][1] * r[1]) / determinant,
        (g[0][0] * r[1] - g[1][0] * r[0]) / determinant,
    ];
    delta.axpy(-w[0], &p.inverse_slopes[0], 1.0);
    delta.axpy(-w[1], &p.inverse_slopes[1], 1.0);
    Some(mu.iter().skip(2).copied().collect())
}

/// Whether the spline through `path` stays inside `[lower, upper]` at the knots and at
/// [`CHECK_POINTS`] points of every interval.
fn spline_inside(path: &[f64], lower: f64, upper: f64) -> bool {
    worst_between_knots(path, lower, upper).is_none()
}

/// The worst point outside `[lower, upper]` of the spline through `path` among the knots and
/// ten points of every interval: (normalised time, value), or `None` when every
/// one is inside (up to [`LIMIT_TOLERANCE`]).
pub fn worst_between_knots(path: &[f64], lower: f64, upper: f64) -> Option<(f64, f64)> {
    let interpolant = Interpolant::grid();
    let mut curvatures = vec![0.0; GRID_SAMPLES];
    interpolant.curvatures_into(path, &mut curvatures);
    let points = GRID_INTERVALS * CHECK_POINTS;
    let mut worst: Option<(f64, f64, f64)> = None;
    for i in 0..=points {
        let s = i as f64 / points as f64;
        let (q, _, _) = interpolant.eval(path, &curvatures, s);
        let excess = (lower - q).max(q - upper);
        if excess > LIMIT_TOLERANCE && worst.is_none_or(|(w, _, _)| excess > w) {
            worst = Some((excess, s, q));
        }
    }
    worst.map(|(_, s, q)| (s, q))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A path resting near a limit that a smooth bump pushes past it.
    fn overshooting(upper: f64, peak: f64) -> Vec<f64> {
        (0..GRID_SAMPLES)
            .map(|k| {
                let s = k as f64 / GRID_INTERVALS as f64;
                upper - 0.002 + (peak + 0.002) * (16.0 * s * s * (1.0 - s) * (1.0 - s))
            })
            .collect()
    }

    #[test]
    fn an_overshoot_is_pulled_inside_with_ends_and_slopes_kept() {
        let upper = 2.094;
        let mut path = overshooting(upper, 0.03);
        let before = path.clone();
        let interpolant = Interpolant::grid();
        assert!(pull_inside(&mut path, -upper, upper));
        let (b, a) = (
            interpolant.boundary_functionals(&before),
            interpolant.boundary_functionals(&path),
        );
        assert_eq!((a[0], a[1]), (b[0], b[1]), "end values bit for bit");
        assert!((a[2] - b[2]).abs() < 1e-12 && (a[3] - b[3]).abs() < 1e-12);
        assert!(spline_inside(&path, -upper, upper));
        let peak = path.iter().fold(f64::NEG_INFINITY, |m, &q| m.max(q));
        assert!(peak <= upper - LIMIT_MARGIN + 1e-9, "{peak}");
        // the change is only as large as the overshoot
        let largest = path
            .iter()
            .zip(&before)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(largest < 0.05, "{largest}");
    }

    #[test]
    fn an_end_on_a_limit_moving_out_is_not_corrected() {
        let upper = 1.0;
        // starts on the upper limit with a positive slope
        let mut path: Vec<f64> = (0..GRID_SAMPLES)
            .map(|k| {
                let s = k as f64 / GRID_INTERVALS as f64;
                upper + 0.2 * s * (1.0 - s)
            })
            .collect();
        let before = path.clone();
        assert!(!pull_inside(&mut path, -upper, upper));
        assert_eq!(path, before);
    }

    #[test]
    fn an_end_resting_on_a_limit_is_met() {
        let upper = 0.5;
        // rests on the limit at the start (slope 0), bulges past it, ends well inside
        let mut path: Vec<f64> = (0..GRID_SAMPLES)
            .map(|k| {
                let s = k as f64 / GRID_INTERVALS as f64;
                upper + 0.05 * s * s * (1.0 - s) * 4.0 - 0.3 * s * s * s
            })
            .collect();
        assert!(pull_inside(&mut path, -upper, upper));
        assert_eq!(path[0], upper);
        assert!(spline_inside(&path, -upper, upper));
    }
}
