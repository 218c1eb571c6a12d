//! One generation request, 7 joints, 1 s at 100 Hz, effort included (targets: p50 ≤ 100 µs,
//! p99 ≤ 300 µs; `optimize: true` ≤ 10 ms).
//!
//! Snapshot: `EVOMOTION_BENCH_SNAPSHOT` when set (a path from the repository's root, e.g.
//! `db_snapshots/keep_hand.json`), else `db_snapshots/default.json` if present, else
//! `db_snapshots/human.json`, else the synthetic grid snapshot of the tests. Targets: the database's conditions shifted by 2 cm (so none sits on a
//! condition), cycled. Besides criterion's mean/median, a plain timed loop over 2000 requests prints
//! p50/p99 (sorted per-request wall times) to stderr.
//!
//! Run: `cargo bench --bench generate -- --warm-up-time 1 --measurement-time 3`.

#[path = "../tests/it/generate_common/mod.rs"]
mod generate_common;
#[path = "common/requests.rs"]
mod requests;

use requests::requests;

use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

use criterion::{Criterion, criterion_group, criterion_main};
use evomotion::generate::{GenerateRequest, generate, synthesize};
use evomotion::snapshot::Snapshot;

fn snapshot() -> (Snapshot, String) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    if let Ok(name) = std::env::var("EVOMOTION_BENCH_SNAPSHOT") {
        let snapshot = Snapshot::load(&root.join(&name))
            .unwrap_or_else(|e| panic!("EVOMOTION_BENCH_SNAPSHOT={name}: {e}"));
        return (snapshot, name);
    }
    for name in ["db_snapshots/default.json", "db_snapshots/human.json"] {
        let path = root.join(name);
        if path.exists() {
            let snapshot = Snapshot::load(&path).expect("shipped snapshot loads");
            return (snapshot, name.to_owned());
        }
    }
    (
        generate_common::synthetic_snapshot("general:6"),
        "synthetic general:6".to_owned(),
    )
}

/// p50 and p99 of `count` single requests (µs), through `generate` (fresh robot scratch per call).
fn percentiles(snapshot: &Snapshot, requests: &[GenerateRequest], count: usize) -> (f64, f64) {
    let mut times = Vec::with_capacity(count);
    for i in 0..count {
        let request = &requests[i % requests.len()];
        let start = Instant::now();
        let response = generate(snapshot, request);
        times.push(start.elapsed().as_secs_f64() * 1e6);
        black_box(response.expect("benchmark request succeeds"));
    }
    times.sort_by(f64::total_cmp);
    (times[count / 2], times[count * 99 / 100])
}

fn bench(c: &mut Criterion) {
    let (snapshot, name) = snapshot();
    let plain = requests(&snapshot, false);
    assert!(!plain.is_empty(), "no benchmark target is reachable");
    let (p50, p99) = percentiles(&snapshot, &plain, 2000);
    eprintln!(
        "generate on {name}: {} targets, timed loop of 2000: p50 {p50:.1} µs, p99 {p99:.1} µs",
        plain.len()
    );
    let mut i = 0;
    c.bench_function("generate 1 s at 100 Hz", |b| {
        b.iter(|| {
            i = (i + 1) % plain.len();
            black_box(generate(&snapshot, &plain[i]).expect("generate"))
        })
    });
    let mut data = snapshot.model().make_data();
    let model = snapshot.model().as_ref();
    c.bench_function("synthesize only (no effort, no response)", |b| {
        b.iter(|| {
            i = (i + 1) % plain.len();
            black_box(
                synthesize(model, &mut data, snapshot.database(), &plain[i]).expect("synthesize"),
            )
        })
    });
    let optimized = requests(&snapshot, true);
    if !optimized.is_empty() {
        let (p50, p99) = percentiles(&snapshot, &optimized, 100);
        eprintln!(
            "generate optimize on {name}: timed loop of 100: p50 {p50:.0} µs, p99 {p99:.0} µs"
        );
        let mut i = 0;
        c.bench_function("generate optimize 1 s at 100 Hz", |b| {
            b.iter(|| {
                i = (i + 1) % optimized.len();
                black_box(generate(&snapshot, &optimized[i]).expect("generate"))
            })
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(50);
    targets = bench
}
criterion_main!(benches);
