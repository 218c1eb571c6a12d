//! The smooth correction functions `φ_m(s) = s³(1−s)³ P_m(2s − 1)` on the grid, made exact on the
//! boundary functionals, and their normalised-time derivatives (one table: it depends on the grid
//! only).

use std::sync::OnceLock;

use nalgebra::DMatrix;

use super::MAX_CORRECTION_FUNCTIONS;
use crate::motion::{GRID_SAMPLES, Interpolant, enforce_boundary};

/// `φ_m` on the grid, exact on the boundary functionals, scaled to a largest value of 1.
pub(super) fn correction_functions() -> &'static [[f64; GRID_SAMPLES]; MAX_CORRECTION_FUNCTIONS] {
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
pub(super) fn legendre(m: usize, x: f64) -> f64 {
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
pub(super) struct FunctionTable {
    pub(super) phi: [[f64; GRID_SAMPLES]; MAX_CORRECTION_FUNCTIONS],
    pub(super) phi1: [[f64; GRID_SAMPLES]; MAX_CORRECTION_FUNCTIONS],
    pub(super) phi2: [[f64; GRID_SAMPLES]; MAX_CORRECTION_FUNCTIONS],
    pub(super) phi3: [[f64; GRID_SAMPLES]; MAX_CORRECTION_FUNCTIONS],
}

impl FunctionTable {
    pub(super) fn get() -> &'static Self {
        static TABLE: OnceLock<FunctionTable> = OnceLock::new();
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

/// The most Gauss–Legendre nodes a correction's integrals can use
/// ([`super::CorrectionSettings::dynamics_nodes`]).
pub(crate) const MAX_GAUSS_NODES: usize = 64;

/// The `n`-node Gauss–Legendre rule on `[0, 1]` (exact for polynomials of degree `2n − 1`) and the
/// correction functions there: value, first and second normalised-time derivative of the spline
/// through each `φ_m` (the same functions as the knots', between them). One table per `n`, for
/// every correction: it depends on the grid only.
pub(super) struct GaussTable {
    /// The nodes `s_g`, ascending.
    pub(super) s: Vec<f64>,
    /// Their weights on `[0, 1]` (summing to 1).
    pub(super) w: Vec<f64>,
    /// Per node, `(φ_m, φ_m′, φ_m″)` of each function.
    pub(super) phi: Vec<[[f64; 3]; MAX_CORRECTION_FUNCTIONS]>,
}

impl GaussTable {
    /// The table of `n` nodes, `1 ≤ n ≤ MAX_GAUSS_NODES` (clamped to that range).
    pub(super) fn get(n: usize) -> &'static Self {
        static TABLES: [OnceLock<GaussTable>; MAX_GAUSS_NODES + 1] =
            [const { OnceLock::new() }; MAX_GAUSS_NODES + 1];
        let n = n.clamp(1, MAX_GAUSS_NODES);
        TABLES[n].get_or_init(|| Self::build(n))
    }

    fn build(n: usize) -> Self {
        let (s, w) = gauss_legendre(n);
        let grid = Interpolant::grid();
        let table = FunctionTable::get();
        let phi = s
            .iter()
            .map(|&s| {
                std::array::from_fn(|m| {
                    let (v, d1, d2) = grid.eval(&table.phi[m], &table.phi2[m], s);
                    [v, d1, d2]
                })
            })
            .collect();
        Self { s, w, phi }
    }
}

/// The nodes (ascending) and weights of the `n`-point Gauss–Legendre rule on `[0, 1]`: the roots of
/// `P_n` by Newton's method from Tricomi's estimate, `w = 2 / ((1 − x²) P_n′(x)²)`, mapped from
/// `[−1, 1]`. Twenty lines do not warrant a dependency; the test checks the rule's exactness.
pub(super) fn gauss_legendre(n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut nodes = Vec::with_capacity(n);
    let mut weights = Vec::with_capacity(n);
    let nf = n as f64;
    for i in (0..n).rev() {
        // the (i+1)-th largest root's estimate, refined
        let mut x = (std::f64::consts::PI * (i as f64 + 0.75) / (nf + 0.5)).cos();
        let derivative_at = |x: f64| nf * (x * legendre(n, x) - legendre(n - 1, x)) / (x * x - 1.0);
        for _ in 0..100 {
            let dx = legendre(n, x) / derivative_at(x);
            x -= dx;
            if dx.abs() <= 1e-16 {
                break;
            }
        }
        let derivative = derivative_at(x);
        nodes.push(0.5 * (1.0 + x));
        weights.push(1.0 / ((1.0 - x * x) * derivative * derivative));
    }
    (nodes, weights)
}
