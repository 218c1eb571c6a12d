//! Seeded random smooth joint paths shared by the motion tests and `benches/synthesis.rs` (which
//! includes this file with `#[path]`, so `super` is its crate root there).

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use super::{GRID_INTERVALS, GRID_SAMPLES};

/// A seeded generator.
pub fn rng(seed: u64) -> StdRng {
    StdRng::seed_from_u64(seed)
}

/// `c0 + c1 s + Σ_{f=1..4} a_f sin(f π s + φ_f)` with random coefficients, on the grid.
pub fn smooth_path(rng: &mut StdRng) -> Vec<f64> {
    let c0: f64 = rng.random_range(-1.0..1.0);
    let c1: f64 = rng.random_range(-1.0..1.0);
    let terms: Vec<(f64, f64)> = (0..4)
        .map(|_| {
            (
                rng.random_range(-0.5..0.5),
                rng.random_range(0.0..std::f64::consts::TAU),
            )
        })
        .collect();
    (0..GRID_SAMPLES)
        .map(|k| {
            let s = k as f64 / GRID_INTERVALS as f64;
            c0 + c1 * s
                + terms
                    .iter()
                    .enumerate()
                    .map(|(f, (a, phase))| {
                        a * ((f + 1) as f64 * std::f64::consts::PI * s + phase).sin()
                    })
                    .sum::<f64>()
        })
        .collect()
}

/// `n` smooth paths.
pub fn smooth_paths(rng: &mut StdRng, n: usize) -> Vec<Vec<f64>> {
    (0..n).map(|_| smooth_path(rng)).collect()
}

/// Largest absolute entry-wise difference.
pub fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .fold(0.0_f64, |m, (x, y)| m.max((x - y).abs()))
}
