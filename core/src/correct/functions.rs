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
