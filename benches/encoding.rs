//! Bytes and server CPU of one `POST /generate` answer (7 joints, 1 s at 100 Hz) per form and
//! content coding: JSON, JSON+gzip, JSON+zstd, CBOR, CBOR+gzip, CBOR+zstd.
//!
//! Two groups:
//! - `encode`: the answer's serialisation alone (`GenerateResponse::to_json`, `to_cbor`), and the
//!   two codings of each body with the codecs and level tower-http is set to (level 1, the fastest),
//!   zstd's first fast level (−1), and the libraries' default levels (zstd 3, gzip 6) for
//!   comparison; and `coded(FORM+CODING)`, the service's own coding of a motion answer
//!   (`http::negotiate::Coding::encode`, its per-thread coder, zstd −1 for CBOR), a copy of the
//!   body included;
//! - `service`: the whole request through the service's router (`evomotion::http::router`, every
//!   layer, compression included), in process, no sockets: generation, serialisation, coding and
//!   the body collected, per request headers. The difference to the plain JSON case is the cost of
//!   the form and coding.
//!
//! The bytes of each case are printed to stderr first.
//!
//! Run: `cargo bench --bench encoding -- --warm-up-time 1 --measurement-time 3`.

#[path = "common/requests.rs"]
mod requests;

use std::hint::black_box;
use std::io::Write as _;
use std::path::Path;
use std::sync::Arc;

use axum::body::Body;
use axum::http::Request;
use criterion::{Criterion, criterion_group, criterion_main};
use evomotion::config::Config;
use evomotion::generate::generate;
use evomotion::http::AppState;
use evomotion::http::negotiate::{AnswerFormat, Coding};
use evomotion::snapshot::Snapshot;
use tower::ServiceExt as _;

const SNAPSHOT: &str = "db_snapshots/default.json";

/// The cases of the `service` group: name, `Accept`, `Accept-Encoding`.
const CASES: [(&str, Option<&str>, Option<&str>); 6] = [
    ("json", None, None),
    ("json+gzip", None, Some("gzip")),
    ("json+zstd", None, Some("zstd")),
    ("cbor", Some("application/cbor"), None),
    ("cbor+gzip", Some("application/cbor"), Some("gzip")),
    ("cbor+zstd", Some("application/cbor"), Some("zstd")),
];

fn gzip(body: &[u8], level: u32) -> Vec<u8> {
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::new(level));
    e.write_all(body).expect("gzip into memory");
    e.finish().expect("gzip into memory")
}

fn zstd(body: &[u8], level: i32) -> Vec<u8> {
    zstd::encode_all(body, level).expect("zstd into memory")
}

fn request(body: &str, accept: Option<&str>, encoding: Option<&str>) -> Request<Body> {
    let mut r = Request::post("/generate").header("content-type", "application/json");
    if let Some(a) = accept {
        r = r.header("accept", a);
    }
    if let Some(e) = encoding {
        r = r.header("accept-encoding", e);
    }
    r.body(Body::from(body.to_owned())).expect("request")
}

fn bench(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let snapshot = Snapshot::load(&root.join(SNAPSHOT)).expect("shipped snapshot loads");
    let request_value = requests::requests(&snapshot, false)
        .into_iter()
        .next()
        .expect("a benchmark target is answered");
    let answer = generate(&snapshot, &request_value).expect("answered");
    let json = answer.to_json().expect("json");
    let cbor = answer.to_cbor().expect("cbor");

    let mut encode = c.benchmark_group("encode");
    encode.bench_function("to_json", |b| b.iter(|| black_box(&answer).to_json()));
    encode.bench_function("to_cbor", |b| b.iter(|| black_box(&answer).to_cbor()));
    for (name, body) in [("json", &json), ("cbor", &cbor)] {
        for level in [1, 6] {
            encode.bench_function(format!("gzip{level}({name})"), |b| {
                b.iter(|| gzip(black_box(body), level))
            });
        }
        for level in [-1, 1, 3] {
            encode.bench_function(format!("zstd{level}({name})"), |b| {
                b.iter(|| zstd(black_box(body), level))
            });
        }
    }
    for (name, body, format) in [
        ("json", &json, AnswerFormat::Json),
        ("cbor", &cbor, AnswerFormat::Cbor),
    ] {
        for coding in [Coding::Gzip, Coding::Zstd] {
            let label = if coding == Coding::Gzip {
                "gzip"
            } else {
                "zstd"
            };
            encode.bench_function(format!("coded({name}+{label})"), |b| {
                b.iter(|| {
                    coding
                        .encode(black_box(body).clone(), format)
                        .expect("coded")
                })
            });
        }
    }
    encode.finish();

    // the service over a temporary directory holding the shipped snapshot, active
    let dir = tempfile::tempdir().expect("temp dir");
    std::fs::copy(root.join(SNAPSHOT), dir.path().join("default.json")).expect("copy snapshot");
    std::fs::write(
        dir.path().join(evomotion::snapshot::store::ACTIVE_FILE),
        format!("{}\n", snapshot.id()),
    )
    .expect("remember the active snapshot");
    let state = Arc::new(AppState::new(Config::for_dir(dir.path())).expect("the service starts"));
    let app = evomotion::http::router(state);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .expect("runtime");
    let body = serde_json::to_string(&serde_json::json!({
        "target": request_value.target,
        "duration": 1.0,
        "rate_hz": 100.0,
    }))
    .expect("body");
    let call = |accept, encoding| {
        let app = app.clone();
        let req = request(&body, accept, encoding);
        runtime.block_on(async move {
            let response = app.oneshot(req).await.expect("infallible");
            assert_eq!(response.status(), 200);
            axum::body::to_bytes(response.into_body(), usize::MAX)
                .await
                .expect("body")
        })
    };
    eprintln!("bytes of the 1 s, 100 Hz answer ({SNAPSHOT}):");
    for (name, accept, encoding) in CASES {
        eprintln!("  {name:<10} {:>6}", call(accept, encoding).len());
    }
    for (name, body) in [("json", &json), ("cbor", &cbor)] {
        eprintln!(
            "  (codecs alone on {name}: gzip1 {}, gzip6 {}, zstd-1 {}, zstd1 {}, zstd3 {})",
            gzip(body, 1).len(),
            gzip(body, 6).len(),
            zstd(body, -1).len(),
            zstd(body, 1).len(),
            zstd(body, 3).len()
        );
    }
    let mut service = c.benchmark_group("service");
    for (name, accept, encoding) in CASES {
        service.bench_function(name, |b| b.iter(|| call(accept, encoding)));
    }
    service.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(50);
    targets = bench
}
criterion_main!(benches);
