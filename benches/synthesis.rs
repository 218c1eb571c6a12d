//! Synthesis kernels: per-joint PCA (ours, beside faer's thin SVD of the same stack for reference) and
//! the boundary solves of a 7-joint request.
//!
//! Run: `cargo bench --bench synthesis -- --warm-up-time 1 --measurement-time 3`.
//! Inputs (random smooth joint paths on the 101-sample grid) are drawn once, outside the timed loops.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use evomotion::motion::{
    GRID_INTERVALS, GRID_SAMPLES, JointBasis, JointBoundary, fit_joint_basis, solve_boundary,
    solve_boundary_line,
};
use rand::SeedableRng;
use rand::rngs::StdRng;

// the motion tests' path generator (its `super::{GRID_INTERVALS, GRID_SAMPLES}` are imported above)
#[path = "../core/src/motion/test_paths.rs"]
#[allow(dead_code, reason = "the bench uses smooth_path only")]
mod test_paths;
use test_paths::smooth_path;

const JOINTS: usize = 7;

fn pca(c: &mut Criterion) {
    let mut group = c.benchmark_group("pca_one_joint");
    let mut rng = StdRng::seed_from_u64(1);
    for k in [3, 6, 12, 30] {
        let paths: Vec<Vec<f64>> = (0..k).map(|_| smooth_path(&mut rng)).collect();
        let views: Vec<&[f64]> = paths.iter().map(|p| p.as_slice()).collect();
        group.bench_with_input(BenchmarkId::new("gram_small", k), &views, |b, views| {
            b.iter(|| fit_joint_basis(black_box(views), 4).expect("pca"))
        });
        // the reference the product's route was chosen against: faer's thin SVD of the centred
        // stack (decomposition only, no mean, signs or explained variance)
        group.bench_with_input(BenchmarkId::new("faer_thin_svd", k), &paths, |b, paths| {
            b.iter(|| {
                let mean: Vec<f64> = (0..GRID_SAMPLES)
                    .map(|t| paths.iter().map(|p| p[t]).sum::<f64>() / k as f64)
                    .collect();
                let matrix =
                    faer::Mat::<f64>::from_fn(k, GRID_SAMPLES, |r, c| paths[r][c] - mean[c]);
                black_box(matrix.thin_svd().expect("faer svd"))
            })
        });
    }
    group.finish();
}

/// Seven joint bases from k paths each, and random boundary conditions.
fn request(k: usize, seed: u64) -> (Vec<JointBasis>, Vec<JointBoundary>, Vec<Vec<f64>>) {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut bases = Vec::new();
    let mut conditions = Vec::new();
    let mut parents = Vec::new();
    for _ in 0..JOINTS {
        let paths: Vec<Vec<f64>> = (0..k).map(|_| smooth_path(&mut rng)).collect();
        let views: Vec<&[f64]> = paths.iter().map(|p| p.as_slice()).collect();
        bases.push(fit_joint_basis(&views, 4).expect("pca"));
        conditions.push(JointBoundary::of_path(&paths[0]));
        parents.push(paths[0].clone());
    }
    (bases, conditions, parents)
}

fn boundary(c: &mut Criterion) {
    let mut group = c.benchmark_group("boundary_7_joints");
    for k in [3, 6] {
        let (bases, conditions, parents) = request(k, 2 + k as u64);
        let mut out = vec![vec![0.0; GRID_SAMPLES]; JOINTS];
        group.bench_function(BenchmarkId::new("online_m3", k), |b| {
            b.iter(|| {
                for ((basis, bc), path) in bases.iter().zip(&conditions).zip(out.iter_mut()) {
                    solve_boundary(black_box(basis), 3, bc, path).expect("solve");
                }
            })
        });
        group.bench_function(BenchmarkId::new("offline_line_m4", k), |b| {
            b.iter(|| {
                for ((basis, bc), parent) in bases.iter().zip(&conditions).zip(&parents) {
                    black_box(solve_boundary_line(black_box(basis), 4, bc, parent).expect("line"));
                }
            })
        });
    }
    group.finish();
}

fn pca_and_solve(c: &mut Criterion) {
    // the selection-free part of one online request: 7 PCAs + 7 boundary solves
    let mut group = c.benchmark_group("pca_and_solve_7_joints");
    for k in [3, 6, 12] {
        let mut rng = StdRng::seed_from_u64(40 + k as u64);
        let joints: Vec<Vec<Vec<f64>>> = (0..JOINTS)
            .map(|_| (0..k).map(|_| smooth_path(&mut rng)).collect())
            .collect();
        let conditions: Vec<JointBoundary> = joints
            .iter()
            .map(|paths| JointBoundary::of_path(&paths[0]))
            .collect();
        let mut out = vec![0.0; GRID_SAMPLES];
        group.bench_function(BenchmarkId::from_parameter(k), |b| {
            b.iter(|| {
                for (paths, bc) in joints.iter().zip(&conditions) {
                    let views: Vec<&[f64]> = paths.iter().map(|p| p.as_slice()).collect();
                    let basis = fit_joint_basis(black_box(&views), 3).expect("pca");
                    solve_boundary(&basis, 3, bc, &mut out).expect("solve");
                }
            })
        });
    }
    group.finish();
}

criterion_group!(benches, pca, boundary, pca_and_solve);
criterion_main!(benches);
