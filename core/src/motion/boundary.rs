//! Boundary-condition solves of the trajectory model `q(s) = μ(s) + Σ_{i≤m} x_i p_i(s) + x_{m+1}`.
//!
//! The four boundary conditions of one joint, in normalised time, are linear in the weights:
//! `L(q) = (q(0), q(1), q′(0), q′(1)) = (q0, qf, T·q̇0, T·q̇f)`, where `L` is the interpolant's own
//! functional (`y_0`, `y_N`, `(D1·y)_0`, `(D1·y)_N`), so the conditions hold for the spline to round-off.
//!
//! Columns are considered in the fixed order `[p_1 … p_m, 1, h_1, h_2, h_3, h_4]`, where `h_*` are
//! the quintic Hermite functions sampled on the grid (`h_1`: value 1 at s = 0, `h_2`: slope 1 at
//! s = 0, `h_3`: value 1 at s = 1, `h_4`: slope 1 at s = 1; all others zero, zero curvature at both
//! ends). A column is *picked* when its functional vector is independent of those picked before it
//! (after projecting them out, the residual is above [`INDEPENDENCE_TOLERANCE`] times the column's RMS
//! over the grid, so a column that barely moves the boundary is not blown up to meet it); picking
//! stops at four. The Hermite columns span all of R⁴, so four are always found and the boundary conditions hold
//! exactly whatever the rank of the basis; with a healthy basis the picks are `p_1 … p_3, 1` and the
//! online solve is exactly the paper's eq. 5.
//!
//! - [`solve_boundary`] (online, eq. 5): the unique path through the picked columns.
//! - [`solve_boundary_line`] (offline, eq. 1 with m = 4): additionally the free direction `b`, from the
//!   first column in the order that was *not* picked: `b = c − Σ α_i c_i` with `L(b) = 0`, scaled to unit
//!   max-abs. All solutions are `a + z b`; `z0` is the least-squares fit to a reference path.
//!
//! Each solve is one 4×4 LU (nalgebra, on the stack) plus O(101 · m) work; no allocation in
//! [`solve_boundary`].

use std::sync::OnceLock;

use nalgebra::{Matrix4, Vector4};

use super::basis::JointBasis;
use super::error::MotionError;
use super::trajectory::Interpolant;
use super::{GRID_INTERVALS, GRID_SAMPLES};

/// A column is used only when the part of its boundary functionals that is independent of the columns
/// already picked has at least this size relative to the column's RMS over the grid (rad per rad):
/// a column that would need a hundred times its own size to move the boundary is treated as dependent,
/// since using it would swing the path wildly; the Hermite terms take its place. (The spline slope of a
/// sampled smooth bump with zero end slopes is itself about 2·10⁻³ of its RMS, so the tolerance must sit
/// above that discretisation noise.)
pub const INDEPENDENCE_TOLERANCE: f64 = 1e-2;

/// Boundary conditions of one joint in normalised time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointBoundary {
    /// `q(0)` (rad).
    pub q0: f64,
    /// `q(1)` (rad).
    pub qf: f64,
    /// `q′(0) = T·q̇0` (rad per unit normalised time).
    pub slope0: f64,
    /// `q′(1) = T·q̇f` (rad per unit normalised time).
    pub slope1: f64,
}

impl JointBoundary {
    /// From physical boundary values: postures (rad), velocities (rad/s) and the duration (s).
    pub fn from_physical(q0: f64, qf: f64, qd0: f64, qdf: f64, duration: f64) -> Self {
        JointBoundary {
            q0,
            qf,
            slope0: duration * qd0,
            slope1: duration * qdf,
        }
    }

    /// The boundary of a path as the spline sees it (`L(path)`).
    ///
    /// # Panics
    /// If `path` is not `GRID_SAMPLES` long (an internal invariant).
    pub fn of_path(path: &[f64]) -> Self {
        let [q0, qf, slope0, slope1] = Interpolant::grid().boundary_functionals(path);
        JointBoundary {
            q0,
            qf,
            slope0,
            slope1,
        }
    }

    fn values(&self) -> Result<Vector4<f64>, MotionError> {
        for (field, value) in [
            ("q0", self.q0),
            ("qf", self.qf),
            ("slope0", self.slope0),
            ("slope1", self.slope1),
        ] {
            if !value.is_finite() {
                return Err(MotionError::NonFiniteBoundary { field, value });
            }
        }
        Ok(Vector4::new(self.q0, self.qf, self.slope0, self.slope1))
    }
}

/// All solutions of the offline boundary problem for one joint: `q(s) = a(s) + z·b(s)`.
#[derive(Debug, Clone, PartialEq)]
pub struct LineSolution {
    /// A particular solution (rad), `GRID_SAMPLES` long; it meets the boundary conditions.
    pub a: Vec<f64>,
    /// The free direction, `GRID_SAMPLES` long, with `L(b) = 0` and unit max-abs; all zero when no
    /// freedom is left.
    pub b: Vec<f64>,
    /// The `z` whose path `a + z b` is closest (least squares over the grid) to the reference.
    pub z0: f64,
    /// Principal components involved: picked PCs, plus one if `b` comes from a PC.
    pub pcs_used: usize,
}

impl LineSolution {
    /// Whether the line has a free direction (`b ≠ 0`).
    pub fn has_freedom(&self) -> bool {
        self.b.iter().any(|&v| v != 0.0)
    }

    /// Writes the path `a + z b` into `out`.
    ///
    /// # Panics
    /// If `out` is not `GRID_SAMPLES` long (an internal invariant).
    pub fn path_into(&self, z: f64, out: &mut [f64]) {
        assert_eq!(
            out.len(),
            GRID_SAMPLES,
            "out must have GRID_SAMPLES samples"
        );
        for ((o, a), b) in out.iter_mut().zip(&self.a).zip(&self.b) {
            *o = a + z * b;
        }
    }
}

/// The quintic Hermite correction functions sampled on the grid, with their spline functionals.
struct HermiteTable {
    samples: [[f64; GRID_SAMPLES]; 4],
    functionals: [Vector4<f64>; 4],
    rms: [f64; 4],
}

/// The quintic Hermite functions sampled on the grid, `s_k = k / (K − 1)`: `h₁` (value 1 at
/// s = 0), `h₂` (slope 1 at s = 0), `h₃` (value 1 at s = 1), `h₄` (slope 1 at s = 1), each with
/// zero value, slope and curvature at the other conditions. The one table of them: the boundary
/// solve, the evolution's boundary correctors and the quintic baseline read it, and the
/// conditioned synthesis its `h₂` and `h₄`.
pub fn quintic_hermite_grid() -> &'static [[f64; GRID_SAMPLES]; 4] {
    static TABLE: OnceLock<[[f64; GRID_SAMPLES]; 4]> = OnceLock::new();
    TABLE.get_or_init(|| {
        let mut samples = [[0.0; GRID_SAMPLES]; 4];
        let [h1, h2, h3, h4] = &mut samples;
        for (k, (((v1, v2), v3), v4)) in h1.iter_mut().zip(h2).zip(h3).zip(h4).enumerate() {
            let s = k as f64 / GRID_INTERVALS as f64;
            let (s3, s4, s5) = (s.powi(3), s.powi(4), s.powi(5));
            *v1 = 1.0 - 10.0 * s3 + 15.0 * s4 - 6.0 * s5;
            *v2 = s - 6.0 * s3 + 8.0 * s4 - 3.0 * s5;
            *v3 = 10.0 * s3 - 15.0 * s4 + 6.0 * s5;
            *v4 = -4.0 * s3 + 7.0 * s4 - 3.0 * s5;
        }
        samples
    })
}

/// One step of iterative refinement of the four boundary equations: subtracts from `path` the
/// combination of quintic Hermite terms that removes its boundary-functional residual against
/// `target` (`[q(0), q(1), q′(0), q′(1)]`), exactly on the spline.
///
/// Why: with rest-to-rest motions every principal component has slope functionals some 10⁴ times
/// smaller than its value functionals, so the boundary system is ill-conditioned and the free
/// direction `b` of the boundary line comes back with residuals up to 10⁻⁵ (after its unit
/// scaling), which `z` then multiplies. The correction is of the size of that residual.
pub fn enforce_boundary(path: &mut [f64], target: [f64; 4]) {
    let correctors = boundary_correctors();
    let l = Interpolant::grid().boundary_functionals(path);
    for i in 0..4 {
        let r = l[i] - target[i];
        if r != 0.0 {
            for (p, h) in path.iter_mut().zip(&correctors[i]) {
                *p -= r * h;
            }
        }
    }
}

/// `ĥ_i`, combinations of the quintic Hermite functions (value 1 at s = 0, slope 1 at s = 0, value
/// 1 at s = 1, slope 1 at s = 1) whose spline boundary functionals are exactly the unit vectors.
fn boundary_correctors() -> &'static [[f64; GRID_SAMPLES]; 4] {
    static TABLE: OnceLock<[[f64; GRID_SAMPLES]; 4]> = OnceLock::new();
    TABLE.get_or_init(|| {
        let grid = Interpolant::grid();
        let hermite = quintic_hermite_grid();
        // F[:, c] = L(h_c); ĥ = H F⁻¹ gives L(ĥ_i) = e_i
        let f = Matrix4::from_fn(|r, c| grid.boundary_functionals(&hermite[c])[r]);
        let inv = f
            .try_inverse()
            .expect("the Hermite functionals are close to the identity, hence invertible");
        let mut out = [[0.0; GRID_SAMPLES]; 4];
        for (i, o) in out.iter_mut().enumerate() {
            for (k, v) in o.iter_mut().enumerate() {
                *v = (0..4).map(|c| hermite[c][k] * inv[(c, i)]).sum();
            }
        }
        out
    })
}

fn hermite_table() -> &'static HermiteTable {
    static TABLE: OnceLock<HermiteTable> = OnceLock::new();
    TABLE.get_or_init(|| {
        let samples = *quintic_hermite_grid();
        let interpolant = Interpolant::grid();
        let functionals = samples.map(|h| Vector4::from(interpolant.boundary_functionals(&h)));
        let rms =
            samples.map(|h| (h.iter().map(|v| v * v).sum::<f64>() / GRID_SAMPLES as f64).sqrt());
        HermiteTable {
            samples,
            functionals,
            rms,
        }
    })
}

/// One column of the ordered list `[p_1 … p_m, 1, h_1 … h_4]`.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Column {
    Component(usize),
    Offset,
    Hermite(usize),
}

impl Column {
    fn functionals(self, prepared: &Prepared) -> Vector4<f64> {
        match self {
            Column::Component(i) => prepared.components[i].0,
            // a constant has zero spline slope exactly (all second differences vanish)
            Column::Offset => Vector4::new(1.0, 1.0, 0.0, 0.0),
            Column::Hermite(i) => hermite_table().functionals[i],
        }
    }

    /// `out += weight · column` over the grid.
    fn add_scaled(self, basis: &JointBasis, weight: f64, out: &mut [f64]) {
        let samples: &[f64] = match self {
            Column::Component(i) => &basis.components[i],
            Column::Offset => {
                out.iter_mut().for_each(|o| *o += weight);
                return;
            }
            Column::Hermite(i) => &hermite_table().samples[i],
        };
        out.iter_mut()
            .zip(samples)
            .for_each(|(o, v)| *o += weight * v);
    }

    /// Root mean square of the column over the grid.
    fn rms(self, prepared: &Prepared) -> f64 {
        match self {
            Column::Component(i) => prepared.components[i].1,
            Column::Offset => 1.0,
            Column::Hermite(i) => hermite_table().rms[i],
        }
    }

    fn is_component(self) -> bool {
        matches!(self, Column::Component(_))
    }
}

/// What the solves of one joint need from its basis, computed (and checked) once: the boundary
/// functionals and RMS of the first `m` components, and the functionals of the mean.
#[derive(Debug, Clone)]
pub struct Prepared {
    components: Vec<(Vector4<f64>, f64)>,
    mean_functionals: Vector4<f64>,
}

impl Prepared {
    /// Checks the mean and the first `max_components` components of `basis` (length, finiteness)
    /// and computes their functionals, for any number of [`solve_boundary_prepared`] calls with at
    /// most that many components.
    ///
    /// # Errors
    /// [`MotionError::MalformedBasis`] for a basis of the wrong shape or with non-finite values.
    pub fn new(basis: &JointBasis, max_components: usize) -> Result<Self, MotionError> {
        let m = max_components.min(basis.components.len());
        check_basis(basis, m)?;
        let interpolant = Interpolant::grid();
        let components = basis.components[..m]
            .iter()
            .map(|p| {
                let rms = (p.iter().map(|v| v * v).sum::<f64>() / GRID_SAMPLES as f64).sqrt();
                (Vector4::from(interpolant.boundary_functionals(p)), rms)
            })
            .collect();
        Ok(Prepared {
            components,
            mean_functionals: Vector4::from(interpolant.boundary_functionals(&basis.mean)),
        })
    }

    /// Components prepared (the most a solve with this table may use).
    pub fn component_count(&self) -> usize {
        self.components.len()
    }
}

/// The ordered columns for `m` components: yields `p_1 … p_m, 1, h_1 … h_4`.
fn ordered_columns(m: usize) -> impl Iterator<Item = Column> {
    (0..m)
        .map(Column::Component)
        .chain(std::iter::once(Column::Offset))
        .chain((0..4).map(Column::Hermite))
}

/// The picked columns, their functional matrix, and the first unpicked column (if any).
struct Picks {
    columns: [Column; 4],
    matrix: Matrix4<f64>,
    first_unpicked: [Option<Column>; 9],
}

fn pick_columns(prepared: &Prepared, m: usize) -> Result<Picks, MotionError> {
    let mut columns = [Column::Offset; 4];
    let mut matrix = Matrix4::zeros();
    let mut orthonormal = [Vector4::zeros(); 4];
    let mut picked = 0;
    let mut unpicked = [None; 9];
    let mut unpicked_count = 0;
    for column in ordered_columns(m) {
        let f = column.functionals(prepared);
        let independent = picked < 4 && {
            let mut residual = f;
            // two projection passes: classical Gram–Schmidt twice is orthogonal to round-off
            for _ in 0..2 {
                for q in &orthonormal[..picked] {
                    residual -= q * q.dot(&residual);
                }
            }
            let size = column.rms(prepared);
            if size > 0.0 && residual.norm() > INDEPENDENCE_TOLERANCE * size {
                orthonormal[picked] = residual / residual.norm();
                true
            } else {
                false
            }
        };
        if independent {
            columns[picked] = column;
            matrix.set_column(picked, &f);
            picked += 1;
        } else if unpicked_count < unpicked.len() {
            unpicked[unpicked_count] = Some(column);
            unpicked_count += 1;
        }
    }
    if picked < 4 {
        return Err(MotionError::SingularBoundarySystem);
    }
    Ok(Picks {
        columns,
        matrix,
        first_unpicked: unpicked,
    })
}

fn check_basis(basis: &JointBasis, m: usize) -> Result<(), MotionError> {
    check_vector(&basis.mean, || "mean".to_string())?;
    for (i, component) in basis.components.iter().take(m).enumerate() {
        check_vector(component, || format!("component {}", i + 1))?;
    }
    Ok(())
}

fn check_vector(values: &[f64], field: impl Fn() -> String) -> Result<(), MotionError> {
    if values.len() != GRID_SAMPLES {
        return Err(MotionError::MalformedBasis {
            field: field(),
            problem: "length is not GRID_SAMPLES",
        });
    }
    if values.iter().any(|v| !v.is_finite()) {
        return Err(MotionError::MalformedBasis {
            field: field(),
            problem: "contains a non-finite value",
        });
    }
    Ok(())
}

/// Solves `A w = bc − L(μ)` for the picked columns and writes `μ + Σ w_i c_i` into `out`.
fn particular_into(
    basis: &JointBasis,
    prepared: &Prepared,
    picks: &Picks,
    bc: Vector4<f64>,
    out: &mut [f64],
) -> Result<(), MotionError> {
    let rhs = bc - prepared.mean_functionals;
    let weights = picks
        .matrix
        .lu()
        .solve(&rhs)
        .ok_or(MotionError::SingularBoundarySystem)?;
    out.copy_from_slice(&basis.mean);
    for (column, weight) in picks.columns.iter().zip(weights.iter()) {
        column.add_scaled(basis, *weight, out);
    }
    Ok(())
}

/// Online solve (paper eq. 5): `q = μ + Σ_{i≤m} x_i p_i + x_{m+1}`, `m = min(max_components, PCs
/// in the basis)` (the paper asks 3), with the boundary conditions met exactly (Hermite columns fill
/// in when the basis lacks rank). Writes the `GRID_SAMPLES`-sample path into `out` and returns how many
/// principal components were used. Allocates nothing.
///
/// # Errors
/// [`MotionError::BufferLength`] if `out` is not `GRID_SAMPLES` long, [`MotionError::MalformedBasis`]
/// for a basis of the wrong shape or with non-finite values, [`MotionError::NonFiniteBoundary`] for a
/// NaN or infinite condition.
///
/// # Examples
/// ```
/// use evomotion_core::motion::{fit_joint_basis, solve_boundary, JointBoundary, GRID_SAMPLES};
/// let path: Vec<f64> = (0..GRID_SAMPLES).map(|k| (k as f64 / 100.0).powi(2)).collect();
/// let basis = fit_joint_basis(&[&path], 3).unwrap(); // one path: rank 0, Hermite terms only
/// let bc = JointBoundary { q0: 0.1, qf: 0.9, slope0: 0.0, slope1: 0.0 };
/// let mut out = vec![0.0; GRID_SAMPLES];
/// assert_eq!(solve_boundary(&basis, 3, &bc, &mut out).unwrap(), 0);
/// assert!((out[0] - 0.1).abs() < 1e-12 && (out[100] - 0.9).abs() < 1e-12);
/// ```
pub fn solve_boundary(
    basis: &JointBasis,
    max_components: usize,
    bc: &JointBoundary,
    out: &mut [f64],
) -> Result<usize, MotionError> {
    let prepared = Prepared::new(basis, max_components)?;
    solve_boundary_prepared(basis, &prepared, max_components, bc, out)
}

/// [`solve_boundary`] with the basis's functionals computed once ([`Prepared::new`]), for callers
/// that solve one joint several times (the online fallback to fewer components): `m =
/// min(max_components, prepared components)`. Same result as [`solve_boundary`], to the bit.
///
/// # Errors
/// As [`solve_boundary`]; `prepared` must come from this `basis` (its components are read here).
pub fn solve_boundary_prepared(
    basis: &JointBasis,
    prepared: &Prepared,
    max_components: usize,
    bc: &JointBoundary,
    out: &mut [f64],
) -> Result<usize, MotionError> {
    if out.len() != GRID_SAMPLES {
        return Err(MotionError::BufferLength {
            what: "out",
            expected: GRID_SAMPLES,
            got: out.len(),
        });
    }
    let m = max_components.min(prepared.component_count());
    let target = bc.values()?;
    let picks = pick_columns(prepared, m)?;
    particular_into(basis, prepared, &picks, target, out)?;
    Ok(picks.columns.iter().filter(|c| c.is_component()).count())
}

/// Offline solve (paper eq. 1, asked with m = 4): every path of the model that meets the boundary
/// conditions, as the line `a + z b`, and `z0`, the point on it closest to `reference` in the least-
/// squares sense over the grid (`z0 = 0` when `b = 0`).
///
/// # Errors
/// As [`solve_boundary`], plus [`MotionError::SampleCount`] / [`MotionError::NonFinite`] for a bad
/// reference path.
pub fn solve_boundary_line(
    basis: &JointBasis,
    max_components: usize,
    bc: &JointBoundary,
    reference: &[f64],
) -> Result<LineSolution, MotionError> {
    if reference.len() != GRID_SAMPLES {
        return Err(MotionError::SampleCount {
            what: "reference path".into(),
            expected: GRID_SAMPLES,
            got: reference.len(),
        });
    }
    if let Some(sample) = reference.iter().position(|v| !v.is_finite()) {
        return Err(MotionError::NonFinite {
            what: "reference path".into(),
            sample,
            joint: 0,
        });
    }
    let prepared = Prepared::new(basis, max_components)?;
    let m = prepared.component_count();
    let target = bc.values()?;
    let picks = pick_columns(&prepared, m)?;
    let mut a = vec![0.0; GRID_SAMPLES];
    particular_into(basis, &prepared, &picks, target, &mut a)?;
    let mut pcs_used = picks.columns.iter().filter(|c| c.is_component()).count();

    let lu = picks.matrix.lu();
    let mut b = vec![0.0; GRID_SAMPLES];
    for free in picks.first_unpicked.iter().flatten() {
        // b = c − Σ α_i c_i with A α = L(c), so L(b) = L(c) − A α = 0
        let alpha = lu
            .solve(&free.functionals(&prepared))
            .ok_or(MotionError::SingularBoundarySystem)?;
        b.iter_mut().for_each(|v| *v = 0.0);
        free.add_scaled(basis, 1.0, &mut b);
        for (column, weight) in picks.columns.iter().zip(alpha.iter()) {
            column.add_scaled(basis, -weight, &mut b);
        }
        let largest = b.iter().fold(0.0_f64, |acc, v| acc.max(v.abs()));
        // a direction that cancels to round-off is no freedom; try the next column
        if largest > 1e-9 {
            b.iter_mut().for_each(|v| *v /= largest);
            if free.is_component() {
                pcs_used += 1;
            }
            break;
        }
        b.iter_mut().for_each(|v| *v = 0.0);
    }
    let bb: f64 = b.iter().map(|v| v * v).sum();
    let z0 = if bb > 0.0 {
        b.iter()
            .zip(reference.iter().zip(&a))
            .map(|(bk, (r, ak))| bk * (r - ak))
            .sum::<f64>()
            / bb
    } else {
        0.0
    };
    Ok(LineSolution { a, b, z0, pcs_used })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::basis::fit_joint_basis;
    use crate::motion::test_paths::{max_diff, rng, smooth_path, smooth_paths};

    fn basis_of(paths: &[Vec<f64>], max_components: usize) -> JointBasis {
        let views: Vec<&[f64]> = paths.iter().map(|p| p.as_slice()).collect();
        fit_joint_basis(&views, max_components).unwrap()
    }

    fn assert_meets(path: &[f64], bc: &JointBoundary, tolerance: f64, context: &str) {
        let got = JointBoundary::of_path(path);
        let errors = [
            got.q0 - bc.q0,
            got.qf - bc.qf,
            got.slope0 - bc.slope0,
            got.slope1 - bc.slope1,
        ];
        assert!(
            errors.iter().all(|e| e.abs() < tolerance),
            "{context}: boundary errors {errors:?}"
        );
    }

    fn random_bc(r: &mut rand::rngs::StdRng) -> JointBoundary {
        use rand::Rng;
        JointBoundary {
            q0: r.random_range(-1.5..1.5),
            qf: r.random_range(-1.5..1.5),
            slope0: r.random_range(-2.0..2.0),
            slope1: r.random_range(-2.0..2.0),
        }
    }

    #[test]
    fn prepared_solves_equal_fresh_solves_to_the_bit() {
        let mut r = rng(41);
        for k in [1, 2, 4, 6, 9] {
            let basis = basis_of(&smooth_paths(&mut r, k), 3);
            let prepared = Prepared::new(&basis, 3).unwrap();
            let bc = random_bc(&mut r);
            for m in 0..=3 {
                let (mut fresh, mut reused) = (vec![0.0; GRID_SAMPLES], vec![0.0; GRID_SAMPLES]);
                let a = solve_boundary(&basis, m, &bc, &mut fresh).unwrap();
                let b = solve_boundary_prepared(&basis, &prepared, m, &bc, &mut reused).unwrap();
                assert_eq!(a, b, "k = {k}, m = {m}: components used");
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&fresh), bits(&reused), "k = {k}, m = {m}: path");
            }
        }
        // a table prepared for fewer components caps the solve there
        let basis = basis_of(&smooth_paths(&mut r, 6), 3);
        let one = Prepared::new(&basis, 1).unwrap();
        let mut out = vec![0.0; GRID_SAMPLES];
        let used = solve_boundary_prepared(&basis, &one, 3, &random_bc(&mut r), &mut out).unwrap();
        assert!(
            used <= 1,
            "used {used} components from a one-component table"
        );
    }

    #[test]
    fn hermite_functions_have_unit_boundary_functionals() {
        let table = hermite_table();
        // values are exact; spline slopes of a sampled quintic are within O(h⁴) of the analytic ones
        // h1: value at 0, h2: slope at 0, h3: value at 1, h4: slope at 1; functionals are
        // (q(0), q(1), q′(0), q′(1))
        let expected = Matrix4::new(
            1.0, 0.0, 0.0, 0.0, //
            0.0, 0.0, 1.0, 0.0, //
            0.0, 1.0, 0.0, 0.0, //
            0.0, 0.0, 0.0, 1.0,
        );
        for (i, f) in table.functionals.iter().enumerate() {
            assert_eq!(
                (f[0], f[1]),
                (expected[(0, i)], expected[(1, i)]),
                "h{}",
                i + 1
            );
            assert!(
                (f[2] - expected[(2, i)]).abs() < 1e-3,
                "h{} slope0 {}",
                i + 1,
                f[2]
            );
            assert!(
                (f[3] - expected[(3, i)]).abs() < 1e-3,
                "h{} slope1 {}",
                i + 1,
                f[3]
            );
        }
    }

    #[test]
    fn boundary_conditions_hold_at_every_rank_for_both_solves() {
        let mut r = rng(21);
        for k in 1..=6 {
            for trial in 0..5 {
                let paths = smooth_paths(&mut r, k);
                let basis = basis_of(&paths, 4);
                assert_eq!(basis.rank, k - 1);
                let bc = random_bc(&mut r);
                let context = format!("k = {k}, trial {trial}");
                let mut out = vec![0.0; GRID_SAMPLES];
                let used = solve_boundary(&basis, 3, &bc, &mut out).unwrap();
                assert_eq!(used, (k - 1).min(3), "{context}");
                assert_meets(&out, &bc, 1e-9, &context);

                let reference = &paths[0];
                let line = solve_boundary_line(&basis, 4, &bc, reference).unwrap();
                assert_meets(&line.a, &bc, 1e-9, &context);
                // one path: offset and Hermite terms exactly fill the four conditions (h3 = 1 − h1);
                // from two paths on, a component or a Hermite term is left over as the free direction
                assert_eq!(line.has_freedom(), k >= 2, "{context}");
                if !line.has_freedom() {
                    assert_eq!(line.z0, 0.0);
                    continue;
                }
                let zero = JointBoundary {
                    q0: 0.0,
                    qf: 0.0,
                    slope0: 0.0,
                    slope1: 0.0,
                };
                assert_meets(&line.b, &zero, 1e-9, &format!("{context} (b)"));
                assert!((line.b.iter().fold(0.0_f64, |m, v| m.max(v.abs())) - 1.0).abs() < 1e-12);
                let mut moved = vec![0.0; GRID_SAMPLES];
                line.path_into(2.7, &mut moved);
                assert_meets(&moved, &bc, 1e-9, &format!("{context} (a + 2.7 b)"));
            }
        }
    }

    #[test]
    fn online_solve_returns_a_path_that_lies_in_the_span() {
        let paths = smooth_paths(&mut rng(22), 6);
        let basis = basis_of(&paths, 4);
        let weights = [0.3, -0.2, 0.1];
        let target: Vec<f64> = (0..GRID_SAMPLES)
            .map(|k| {
                basis.mean[k]
                    + weights
                        .iter()
                        .zip(&basis.components)
                        .map(|(w, p)| w * p[k])
                        .sum::<f64>()
                    + 0.05
            })
            .collect();
        let bc = JointBoundary::of_path(&target);
        let mut out = vec![0.0; GRID_SAMPLES];
        assert_eq!(solve_boundary(&basis, 3, &bc, &mut out).unwrap(), 3);
        assert!(
            max_diff(&out, &target) < 1e-9,
            "{}",
            max_diff(&out, &target)
        );
    }

    #[test]
    fn line_contains_every_model_path_with_the_same_boundary() {
        // six paths: rank 5, so p1..p4 are picked and the offset is the free column
        let paths = smooth_paths(&mut rng(23), 6);
        let basis = basis_of(&paths, 4);
        let target: Vec<f64> = (0..GRID_SAMPLES)
            .map(|k| {
                basis.mean[k] + 0.4 * basis.components[0][k] - 0.3 * basis.components[3][k] - 0.2
            })
            .collect();
        let bc = JointBoundary::of_path(&target);
        let line = solve_boundary_line(&basis, 4, &bc, &target).unwrap();
        assert_eq!(line.pcs_used, 4);
        let mut best = vec![0.0; GRID_SAMPLES];
        line.path_into(line.z0, &mut best);
        assert!(
            max_diff(&best, &target) < 1e-9,
            "{}",
            max_diff(&best, &target)
        );
        // and z0 recovers a chosen point of the line exactly
        let mut chosen = vec![0.0; GRID_SAMPLES];
        line.path_into(-1.37, &mut chosen);
        let again = solve_boundary_line(&basis, 4, &bc, &chosen).unwrap();
        assert!((again.z0 + 1.37).abs() < 1e-12, "z0 = {}", again.z0);
    }

    #[test]
    fn a_parent_in_its_own_selection_is_approached_by_z0() {
        // the parent is in the selection, so its own boundary is met by a + z b for some
        // model path close to it: z0 must do at least as well as z = 0 and any other z tried
        let paths = smooth_paths(&mut rng(24), 8);
        let basis = basis_of(&paths, 4);
        let parent = &paths[2];
        let bc = JointBoundary::of_path(parent);
        let line = solve_boundary_line(&basis, 4, &bc, parent).unwrap();
        let distance = |z: f64| {
            let mut path = vec![0.0; GRID_SAMPLES];
            line.path_into(z, &mut path);
            path.iter()
                .zip(parent)
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>()
        };
        let at_best = distance(line.z0);
        for dz in [-0.1, -1e-3, 1e-3, 0.1] {
            assert!(at_best <= distance(line.z0 + dz), "dz = {dz}");
        }
    }

    #[test]
    fn short_basis_reports_the_components_it_used() {
        let mut r = rng(25);
        let paths = smooth_paths(&mut r, 3);
        let basis = basis_of(&paths, 4);
        assert_eq!(basis.components.len(), 2);
        let bc = random_bc(&mut r);
        let mut out = vec![0.0; GRID_SAMPLES];
        assert_eq!(solve_boundary(&basis, 3, &bc, &mut out).unwrap(), 2);
        assert_eq!(solve_boundary(&basis, 1, &bc, &mut out).unwrap(), 1);
        assert_eq!(solve_boundary(&basis, 0, &bc, &mut out).unwrap(), 0);
        assert_meets(&out, &bc, 1e-9, "m = 0");
        let line = solve_boundary_line(&basis, 4, &bc, &paths[0]).unwrap();
        assert_eq!(line.pcs_used, 2);
    }

    #[test]
    fn dependent_components_are_skipped_and_become_the_free_direction() {
        // paths that differ only by a bump vanishing (with its slope) at both ends: the first
        // component has zero boundary functionals, so it cannot help meet the conditions
        let base = smooth_path(&mut rng(26));
        let bump: Vec<f64> = (0..GRID_SAMPLES)
            .map(|k| {
                let s = k as f64 / GRID_INTERVALS as f64;
                (s * (1.0 - s)).powi(3) * 64.0
            })
            .collect();
        let paths: Vec<Vec<f64>> = [0.0, 0.5, 1.0]
            .iter()
            .map(|a| base.iter().zip(&bump).map(|(b, h)| b + a * h).collect())
            .collect();
        let basis = basis_of(&paths, 4);
        assert_eq!(basis.rank, 1);
        let bc = JointBoundary {
            q0: 0.2,
            qf: -0.4,
            slope0: 0.5,
            slope1: 0.0,
        };
        let mut out = vec![0.0; GRID_SAMPLES];
        assert_eq!(solve_boundary(&basis, 3, &bc, &mut out).unwrap(), 0);
        assert_meets(&out, &bc, 1e-9, "online");
        let line = solve_boundary_line(&basis, 4, &bc, &paths[1]).unwrap();
        assert_eq!(
            line.pcs_used, 1,
            "the skipped component is the free direction"
        );
        // b is ± the bump (normalised), up to the small Hermite terms that cancel the bump's spline
        // end slopes (about 10⁻⁴)
        let scale = bump.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        let sign = line.b[50].signum();
        let expected: Vec<f64> = bump.iter().map(|v| sign * v / scale).collect();
        assert!(
            max_diff(&line.b, &expected) < 1e-3,
            "{}",
            max_diff(&line.b, &expected)
        );
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        let paths = smooth_paths(&mut rng(27), 4);
        let basis = basis_of(&paths, 4);
        let bc = JointBoundary {
            q0: 0.0,
            qf: 1.0,
            slope0: 0.0,
            slope1: 0.0,
        };
        let mut short = vec![0.0; 10];
        assert_eq!(
            solve_boundary(&basis, 3, &bc, &mut short),
            Err(MotionError::BufferLength {
                what: "out",
                expected: GRID_SAMPLES,
                got: 10
            })
        );
        let mut out = vec![0.0; GRID_SAMPLES];
        let nan = JointBoundary {
            slope1: f64::NAN,
            ..bc
        };
        assert!(matches!(
            solve_boundary(&basis, 3, &nan, &mut out),
            Err(MotionError::NonFiniteBoundary {
                field: "slope1",
                ..
            })
        ));
        let mut broken = basis.clone();
        broken.components[1].pop();
        let error = solve_boundary(&broken, 3, &bc, &mut out).unwrap_err();
        assert!(error.to_string().contains("component 2"), "{error}");
        // a malformed component beyond the ones asked for is not looked at
        assert!(solve_boundary(&broken, 1, &bc, &mut out).is_ok());
        assert!(matches!(
            solve_boundary_line(&basis, 4, &bc, &out[..50]),
            Err(MotionError::SampleCount { .. })
        ));
    }
}

#[cfg(test)]
mod properties {
    use proptest::prelude::*;

    use super::*;
    use crate::motion::basis::fit_joint_basis;

    fn meets(path: &[f64], bc: &JointBoundary, tolerance: f64) -> bool {
        let got = JointBoundary::of_path(path);
        [
            got.q0 - bc.q0,
            got.qf - bc.qf,
            got.slope0 - bc.slope0,
            got.slope1 - bc.slope1,
        ]
        .iter()
        .all(|e| e.abs() <= tolerance)
    }

    /// Round-off of a boundary functional of `path`: it grows with the path's magnitude, and a
    /// rough selection's weak component can amplify a solve to 10⁵ rad (the saved regression case:
    /// 1.03e-9 off at a peak of 1.1e5, a relative 10⁻¹⁴).
    fn round_off(path: &[f64]) -> f64 {
        1e-9 + 1e-12 * path.iter().fold(0.0f64, |m, v| m.max(v.abs()))
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// Rough (even noisy) paths, any selection size, any boundary: both solves meet it exactly.
        #[test]
        fn boundary_conditions_hold_for_arbitrary_selections(
            paths in prop::collection::vec(prop::collection::vec(-3.0..3.0f64, GRID_SAMPLES), 1..7),
            values in prop::array::uniform4(-3.0..3.0f64),
            asked in 0usize..5,
        ) {
            let views: Vec<&[f64]> = paths.iter().map(|p| p.as_slice()).collect();
            let basis = fit_joint_basis(&views, 4).unwrap();
            let bc = JointBoundary { q0: values[0], qf: values[1], slope0: values[2], slope1: values[3] };
            let mut out = vec![0.0; GRID_SAMPLES];
            let used = solve_boundary(&basis, asked, &bc, &mut out).unwrap();
            prop_assert!(used <= asked.min(basis.rank));
            prop_assert!(meets(&out, &bc, round_off(&out)));
            let line = solve_boundary_line(&basis, asked, &bc, &paths[0]).unwrap();
            prop_assert!(meets(&line.a, &bc, round_off(&line.a)));
            let zero = JointBoundary { q0: 0.0, qf: 0.0, slope0: 0.0, slope1: 0.0 };
            prop_assert!(meets(&line.b, &zero, round_off(&line.b)));
            prop_assert!(line.z0.is_finite());
        }
    }
}
