//! The evolution of the shipped human database (`db_snapshots/human.json`, or the file named by
//! `EVOMOTION_BENCH_SNAPSHOT`): 6 generations on 1 and 2 worker threads, and one offspring alone.
//!
//! Before timing it runs the evolution once and prints per-offspring iteration counts to stderr.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use criterion::{Criterion, criterion_group, criterion_main};
use evomotion::correct::OptimizerOptions;
use evomotion::evolve::{EvolveOptions, evolve_snapshot, offspring};
use evomotion::snapshot::Snapshot;

fn snapshot_path() -> PathBuf {
    std::env::var_os("EVOMOTION_BENCH_SNAPSHOT").map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("db_snapshots/human.json"),
        PathBuf::from,
    )
}

fn options(threads: usize) -> EvolveOptions {
    EvolveOptions {
        generations: 6,
        threads,
        tolerance: 0.0,
        ..EvolveOptions::default()
    }
}

fn evolution(c: &mut Criterion) {
    let path = snapshot_path();
    let snapshot =
        Snapshot::load(&path).unwrap_or_else(|e| panic!("bench input {}: {e}", path.display()));
    let n = snapshot.database().len();

    // one untimed run for the per-offspring figures
    let start = Instant::now();
    let outcome = evolve_snapshot(&snapshot, &options(1), &|_| {}, &AtomicBool::new(false))
        .expect("evolution runs");
    let wall = start.elapsed().as_secs_f64();
    let offspring_total: usize = outcome.stats.iter().map(|s| s.offspring).sum();
    let iterations: usize = outcome.stats.iter().map(|s| s.iterations).sum();
    let max_iterations = outcome
        .stats
        .iter()
        .map(|s| s.max_iterations)
        .max()
        .unwrap_or(0);
    eprintln!(
        "{n} primitives, {} generations, 1 thread: {wall:.3} s, {:.2} ms per offspring, \
         {:.2} Gauss-Newton iterations per offspring (max {max_iterations}), total cost {:.4} -> {:.4}",
        outcome.stats.len(),
        1e3 * wall / offspring_total.max(1) as f64,
        iterations as f64 / offspring_total.max(1) as f64,
        outcome.history.first().map_or(0.0, |r| r.total_cost),
        outcome.history.last().map_or(0.0, |r| r.total_cost),
    );

    let mut group = c.benchmark_group("evolution");
    group.sample_size(10);
    for threads in [1usize, 2] {
        group.bench_function(format!("human_6_generations_{threads}_threads"), |b| {
            b.iter(|| {
                evolve_snapshot(
                    &snapshot,
                    &options(threads),
                    &|_| {},
                    &AtomicBool::new(false),
                )
                .expect("evolution runs")
            });
        });
    }
    group.finish();

    let model = &snapshot.model();
    let mut data = model.make_data();
    let mut group = c.benchmark_group("operator");
    group.bench_function("one_offspring_of_primitive_0", |b| {
        b.iter(|| {
            offspring(
                model,
                &mut data,
                snapshot.database(),
                0,
                &OptimizerOptions::default(),
                EvolveOptions::default().max_path_deviation_mm,
                1.0,
            )
            .expect("offspring")
        });
    });
    group.finish();
}

criterion_group!(benches, evolution);
criterion_main!(benches);
