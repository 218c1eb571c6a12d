//! A plain loop of one hot path, to profile with callgrind (instruction counts do not depend on
//! what else the machine is doing):
//!
//! ```sh
//! cargo build --release --example profile_loop
//! valgrind --tool=callgrind target/release/examples/profile_loop generate 1000
//! valgrind --tool=callgrind target/release/examples/profile_loop optimize 36
//! valgrind --tool=callgrind target/release/examples/profile_loop pca 20000
//! valgrind --tool=callgrind target/release/examples/profile_loop rnea 2000
//! valgrind --tool=callgrind target/release/examples/profile_loop rnea_many 2000
//! target/release/examples/profile_loop json 5000
//! valgrind --tool=callgrind target/release/examples/profile_loop cbor_zstd 1000
//! valgrind --tool=callgrind target/release/examples/profile_loop cbor_zstd_fresh 1000
//! callgrind_annotate --inclusive=yes callgrind.out.*
//! ```
//!
//! `generate`: `generate::generate` on `db_snapshots/default.json` (or `EVOMOTION_BENCH_SNAPSHOT`,
//! e.g. `db_snapshots/keep_hand.json`) for its 36 conditions shifted by
//! (+2, −2, +1) cm, 1 s at 100 Hz, cycled (the requests of `benches/generate.rs`); `optimize`: the
//! same requests with `optimize: true`. `pca`:
//! `fit_joint_basis` of six smooth 101-sample paths, three components. `rnea` / `rnea_many`: the
//! effort of one answer, 101 samples of the default robot (a smooth motion inside the limits), by
//! `robot::rnea` once per sample or one `robot::rnea_many`; divide the instructions by count × 101.
//! `json`: `GenerateResponse::to_json` of one answer (1 s at 100 Hz), what the service spends on a
//! `/generate` body besides the computation. `cbor_zstd`: the same answer's CBOR coded as the
//! service codes it (`http::negotiate::Coding::encode`: zstd −1 with the thread's coder kept);
//! `cbor_zstd_fresh`: coded at zstd 1 with a new coder per answer, as a streaming coder made per
//! response codes it; `cbor_zstd1`: zstd 1 with the coder kept (each divides by count; the
//! answer's serialisation is not in the loop).

use std::path::Path;
use std::time::Instant;

#[path = "../benches/common/requests.rs"]
mod requests;

use evomotion::generate::{GenerateRequest, generate};
use evomotion::motion::{GRID_SAMPLES, fit_joint_basis};
use evomotion::robot::{RobotModel, rnea, rnea_many};
use evomotion::snapshot::Snapshot;

fn main() {
    let mut args = std::env::args().skip(1);
    let what = args.next().unwrap_or_else(|| "generate".to_owned());
    let count: usize = args
        .next()
        .map(|a| a.parse().expect("the count is a whole number"))
        .unwrap_or(1000);
    let start = Instant::now();
    let checksum = match what.as_str() {
        "generate" => generate_loop(count, false),
        "optimize" => generate_loop(count, true),
        "pca" => pca_loop(count),
        "json" => json_loop(count),
        "cbor_zstd" | "cbor_zstd_fresh" | "cbor_zstd1" => coding_loop(count, &what),
        "rnea" => rnea_loop(count, false),
        "rnea_many" => rnea_loop(count, true),
        other => panic!(
            "unknown loop `{other}`: use `generate`, `optimize`, `pca`, `json`, `cbor_zstd`, \
             `cbor_zstd_fresh`, `cbor_zstd1`, `rnea` or `rnea_many`"
        ),
    };
    eprintln!(
        "{what}: {count} calls, {:.1} µs per call (checksum {checksum})",
        start.elapsed().as_secs_f64() * 1e6 / count as f64
    );
}

fn generate_loop(count: usize, optimize: bool) -> f64 {
    // another shipped snapshot by name, as the bench takes it
    let name = std::env::var("EVOMOTION_BENCH_SNAPSHOT")
        .unwrap_or_else(|_| "db_snapshots/default.json".to_owned());
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(&name);
    let snapshot = Snapshot::load(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
    let requests = requests::requests(&snapshot, optimize);
    (0..count)
        .map(|i| {
            generate(&snapshot, &requests[i % requests.len()])
                .expect("a reachable request")
                .measures
                .torque_cost
        })
        .sum()
}

fn pca_loop(count: usize) -> f64 {
    let paths: Vec<Vec<f64>> = (0..6)
        .map(|i| {
            let f = i as f64;
            (0..GRID_SAMPLES)
                .map(|s| {
                    let s = s as f64 / (GRID_SAMPLES - 1) as f64;
                    (3.0 * s * (f + 1.0)).sin() + 0.1 * f * s * s
                })
                .collect()
        })
        .collect();
    let views: Vec<&[f64]> = paths.iter().map(Vec::as_slice).collect();
    (0..count)
        .map(|_| {
            fit_joint_basis(std::hint::black_box(&views), 3)
                .expect("finite paths")
                .components[0][3]
        })
        .sum()
}

fn rnea_loop(count: usize, batched: bool) -> f64 {
    let model = RobotModel::default_robot();
    let mut data = model.make_data();
    let nv = model.nv();
    let (lower, upper) = (model.lower_limits(), model.upper_limits());
    let samples = 101;
    let mut q = vec![0.0; samples * nv];
    let mut v = vec![0.0; samples * nv];
    let mut a = vec![0.0; samples * nv];
    for s in 0..samples {
        let t = s as f64 / (samples - 1) as f64;
        for j in 0..nv {
            let (mid, half) = (0.5 * (lower[j] + upper[j]), 0.4 * (upper[j] - lower[j]));
            let w = 2.0 + j as f64;
            q[s * nv + j] = mid + half * (w * t).sin();
            v[s * nv + j] = half * w * (w * t).cos();
            a[s * nv + j] = -half * w * w * (w * t).sin();
        }
    }
    let mut tau = vec![0.0; samples * nv];
    let mut total = 0.0;
    for _ in 0..count {
        if batched {
            rnea_many(&model, &mut data, &q, &v, &a, &mut tau).expect("finite samples");
        } else {
            for s in 0..samples {
                let range = s * nv..(s + 1) * nv;
                let out = rnea(
                    &model,
                    &mut data,
                    &q[range.clone()],
                    &v[range.clone()],
                    &a[range.clone()],
                )
                .expect("finite sample");
                tau[range].copy_from_slice(out);
            }
        }
        total += std::hint::black_box(&tau)[nv];
    }
    total
}

fn json_loop(count: usize) -> f64 {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("db_snapshots/default.json");
    let snapshot = Snapshot::load(&path).expect("the shipped default snapshot loads");
    let c = snapshot.database().primitives()[0].condition();
    let mut request = GenerateRequest::to_target([c[0] + 0.02, c[1] - 0.02, c[2] + 0.01]);
    request.duration = Some(1.0);
    let answer = generate(&snapshot, &request).expect("a reachable request");
    let start = Instant::now();
    let bytes: usize = (0..count)
        .map(|_| std::hint::black_box(&answer).to_json().expect("json").len())
        .sum();
    eprintln!(
        "json: {:.1} µs per answer of {} bytes",
        start.elapsed().as_secs_f64() * 1e6 / count.max(1) as f64,
        bytes / count.max(1)
    );
    bytes as f64
}

fn coding_loop(count: usize, variant: &str) -> f64 {
    use evomotion::http::negotiate::{AnswerFormat, Coding};
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("db_snapshots/default.json");
    let snapshot = Snapshot::load(&path).expect("the shipped default snapshot loads");
    let c = snapshot.database().primitives()[0].condition();
    let mut request = GenerateRequest::to_target([c[0] + 0.02, c[1] - 0.02, c[2] + 0.01]);
    request.duration = Some(1.0);
    let cbor = generate(&snapshot, &request)
        .expect("a reachable request")
        .to_cbor()
        .expect("cbor");
    let mut kept = zstd::bulk::Compressor::new(1).expect("a zstd coder");
    let start = Instant::now();
    let bytes: usize = (0..count)
        .map(|_| {
            let body = std::hint::black_box(&cbor);
            match variant {
                "cbor_zstd" => Coding::Zstd.encode(body.clone(), AnswerFormat::Cbor),
                "cbor_zstd1" => kept.compress(body),
                _ => zstd::encode_all(body.as_slice(), 1),
            }
            .expect("coded")
            .len()
        })
        .sum();
    eprintln!(
        "{variant}: {:.1} µs per answer, {} bytes of {}",
        start.elapsed().as_secs_f64() * 1e6 / count.max(1) as f64,
        bytes / count.max(1),
        cbor.len()
    );
    bytes as f64
}
