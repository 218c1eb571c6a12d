//! Golden answers: 37 requests on each of four shipped snapshots (148 answers, refusals included;
//! `keep_hand.json`, whose answers follow its ancestors' hand, is checked in `generate_hand`)
//! per synthesis mode, so a restructuring is proven answer for answer: the default (`conditioned`)
//! against `tests/fixtures/golden/answers.json`, the paper's eq. 5 (`"synthesis": "eq5"`) against
//! `tests/fixtures/golden/answers_eq5.json`.
//!
//! Each answer is kept as its JSON with `points` replaced by a digest: the point count, and per
//! quantity (`positions`, `velocities`, `accelerations`, `effort`) the sum, the sum of squares and
//! the full values of eight evenly spaced samples (first and last among them). A refusal is kept as
//! its message. Numbers must agree within a relative 1e-9 (round-off of a reordered sum; within a
//! sampled quantity, relative to at least a thousandth of its largest sample, since a velocity that
//! is zero at rest is round-off of 10⁻¹⁴), every string and every array length exactly.
//!
//! A change that alters answers on purpose (a rebuilt snapshot, a new method) regenerates the
//! fixture and says so in its commit:
//!
//! ```sh
//! EVOMOTION_BLESS=1 cargo test --test it golden::the_148
//! ```

use std::path::{Path, PathBuf};

use evomotion::generate::{GenerateRequest, StartState, SynthesisMode, generate};
use evomotion::snapshot::Snapshot;
use serde_json::{Map, Value, json};

/// The four shipped snapshots of the line operator and of generation 0, by file name.
const SNAPSHOTS: [&str; 4] = [
    "human.json",
    "default.json",
    "clustered_type1.json",
    "clustered_type2.json",
];

/// Relative agreement asked of every number.
const TOLERANCE: f64 = 1e-9;
/// Inside a sampled quantity, numbers smaller than this fraction of its largest sample are
/// compared as if they were that large (so to 10⁻¹² of the quantity's scale).
const FIELD_FLOOR: f64 = 1e-3;

fn fixture_path(mode: SynthesisMode) -> PathBuf {
    let name = match mode {
        SynthesisMode::Conditioned => "answers.json",
        SynthesisMode::Eq5 => "answers_eq5.json",
    };
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/golden")
        .join(name)
}

/// The 37 requests: a grid over the table, then durations, rates, start states, end velocities,
/// the optimiser, targets out of support or reach, and requests that must be refused.
fn requests() -> Vec<(String, GenerateRequest)> {
    let mut out = Vec::new();
    for &x in &[0.35, 0.45, 0.55] {
        for &y in &[-0.25, -0.10, 0.05] {
            for &z in &[0.0, 0.12] {
                out.push((
                    format!("grid {x} {y} {z}"),
                    GenerateRequest::to_target([x, y, z]),
                ));
            }
        }
    }
    let base = [0.45, -0.15, 0.08];
    let with = |name: &str, f: &dyn Fn(&mut GenerateRequest)| {
        let mut request = GenerateRequest::to_target(base);
        f(&mut request);
        (name.to_owned(), request)
    };
    out.push(with("duration 0.6", &|r| r.duration = Some(0.6)));
    out.push(with("duration 1.5", &|r| r.duration = Some(1.5)));
    out.push(with("duration 3.0", &|r| r.duration = Some(3.0)));
    out.push(with("rate 20", &|r| r.rate_hz = Some(20.0)));
    out.push(with("rate 250", &|r| r.rate_hz = Some(250.0)));
    out.push(with("rate 1000, 0.5 s", &|r| {
        r.rate_hz = Some(1000.0);
        r.duration = Some(0.5);
    }));
    out.push(with("rate 33, 1.234 s (last point off the grid)", &|r| {
        r.rate_hz = Some(33.0);
        r.duration = Some(1.234);
    }));
    out.push(with("start posture", &|r| {
        r.start = Some(StartState {
            positions: vec![0.0, 0.2, -0.1, 0.1, 0.9, 0.1, 0.0],
            velocities: None,
        });
    }));
    out.push(with("start posture and velocity", &|r| {
        r.start = Some(StartState {
            positions: vec![0.05, 0.3, 0.0, 0.2, 1.1, -0.1, 0.1],
            velocities: Some(vec![0.0, 0.2, -0.1, 0.0, 0.3, 0.0, 0.0]),
        });
    }));
    out.push(with("end velocities", &|r| {
        r.end_velocities = Some(vec![0.0, 0.1, 0.0, -0.1, 0.0, 0.05, 0.0]);
    }));
    out.push(with("optimize", &|r| r.optimize = true));
    out.push(with("optimize, 250 Hz", &|r| {
        r.optimize = true;
        r.rate_hz = Some(250.0);
    }));
    out.push(with("optimize, start posture, 1.4 s", &|r| {
        r.optimize = true;
        r.duration = Some(1.4);
        r.start = Some(StartState {
            positions: vec![0.0, 0.2, -0.1, 0.1, 0.9, 0.1, 0.0],
            velocities: None,
        });
    }));
    out.push((
        "out of support".to_owned(),
        GenerateRequest::to_target([0.30, -0.45, 0.30]),
    ));
    out.push((
        "unreachable".to_owned(),
        GenerateRequest::to_target([2.0, 0.0, 0.0]),
    ));
    out.push(with("refused: start velocity", &|r| {
        r.start = Some(StartState {
            positions: vec![0.0; 7],
            velocities: Some(vec![0.0, 0.0, 0.0, 0.0, 100.0, 0.0, 0.0]),
        });
    }));
    out.push(with("refused: start outside limits", &|r| {
        r.start = Some(StartState {
            positions: vec![0.0, 0.0, 0.0, 0.0, 9.0, 0.0, 0.0],
            velocities: None,
        });
    }));
    out.push(with("10 s at 1000 Hz, the most points", &|r| {
        r.duration = Some(10.0);
        r.rate_hz = Some(1000.0);
    }));
    out.push(with("refused: wrong joint count", &|r| {
        r.end_velocities = Some(vec![0.0; 3]);
    }));
    assert_eq!(out.len(), 37, "the golden set is 37 requests per snapshot");
    out
}

/// A quantity of an answer's points, reduced to sums and eight samples.
fn digest(points: &[Value], field: &str) -> Value {
    let rows: Vec<Vec<f64>> = points
        .iter()
        .map(|p| {
            p[field]
                .as_array()
                .expect("a vector per point")
                .iter()
                .map(|v| v.as_f64().expect("a number"))
                .collect()
        })
        .collect();
    let sum: f64 = rows.iter().flatten().sum();
    let squares: f64 = rows.iter().flatten().map(|v| v * v).sum();
    let n = rows.len();
    let picks: Vec<Value> = (0..8)
        .map(|i| {
            let k = i * (n - 1) / 7;
            json!({"index": k, "values": rows[k]})
        })
        .collect();
    json!({"sum": sum, "sum_of_squares": squares, "samples": picks})
}

/// One answer as it is kept in the fixture.
fn record(snapshot: &Snapshot, request: &GenerateRequest) -> Value {
    match generate(snapshot, request) {
        Ok(response) => {
            let mut value = serde_json::to_value(&response).expect("an answer serialises");
            let points = value["points"].as_array().expect("points").clone();
            let times: Vec<f64> = points
                .iter()
                .map(|p| p["time_from_start"].as_f64().expect("a time"))
                .collect();
            let mut reduced = Map::new();
            reduced.insert("count".into(), json!(points.len()));
            reduced.insert("times_sum".into(), json!(times.iter().sum::<f64>()));
            reduced.insert("last_time".into(), json!(times.last()));
            for field in ["positions", "velocities", "accelerations", "effort"] {
                reduced.insert(field.into(), digest(&points, field));
            }
            value["points"] = Value::Object(reduced);
            value
        }
        Err(e) => json!({"error": e.to_string()}),
    }
}

fn answers(mode: SynthesisMode) -> Value {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("db_snapshots");
    let mut all = Map::new();
    for file in SNAPSHOTS {
        let snapshot = Snapshot::load(&dir.join(file)).expect("a shipped snapshot loads");
        let mut answers = Map::new();
        for (name, mut request) in requests() {
            request.synthesis = mode;
            answers.insert(name, record(&snapshot, &request));
        }
        all.insert(file.to_owned(), Value::Object(answers));
    }
    Value::Object(all)
}

/// Largest magnitude among the numbers of a JSON value.
fn peak(value: &Value) -> f64 {
    match value {
        Value::Number(n) => n.as_f64().map_or(0.0, f64::abs),
        Value::Array(items) => items.iter().map(peak).fold(0.0, f64::max),
        Value::Object(fields) => fields.values().map(peak).fold(0.0, f64::max),
        _ => 0.0,
    }
}

/// Every difference between `expected` and `got` beyond the tolerance, as `path: what` lines.
///
/// `floor`: the magnitude below which a number is compared as if it were this large. Inside one
/// sampled quantity (`points.velocities`, …) it is [`FIELD_FLOOR`] of the quantity's largest sample:
/// a velocity that is zero at rest comes out as ±10⁻¹⁴ of round-off, and a reordered sum changes
/// its digits entirely while it stays 10⁻¹⁴ of the quantity's scale.
fn differences(path: &str, expected: &Value, got: &Value, floor: f64, out: &mut Vec<String>) {
    match (expected, got) {
        (Value::Number(a), Value::Number(b)) => {
            let (a, b) = (
                a.as_f64().unwrap_or(f64::NAN),
                b.as_f64().unwrap_or(f64::NAN),
            );
            let scale = a.abs().max(b.abs()).max(floor);
            if (a - b).abs() > TOLERANCE * scale {
                out.push(format!("{path}: expected {a:e}, got {b:e}"));
            }
        }
        (Value::Array(a), Value::Array(b)) => {
            if a.len() != b.len() {
                out.push(format!(
                    "{path}: {} items expected, {} got",
                    a.len(),
                    b.len()
                ));
            } else {
                for (i, (x, y)) in a.iter().zip(b).enumerate() {
                    differences(&format!("{path}[{i}]"), x, y, floor, out);
                }
            }
        }
        (Value::Object(a), Value::Object(b)) => {
            for (key, x) in a {
                let floor = if path.ends_with(".points") {
                    floor.max(FIELD_FLOOR * x.get("samples").map_or(0.0, peak))
                } else {
                    floor
                };
                match b.get(key) {
                    Some(y) => differences(&format!("{path}.{key}"), x, y, floor, out),
                    None => out.push(format!("{path}.{key}: missing")),
                }
            }
            for key in b.keys().filter(|k| !a.contains_key(*k)) {
                out.push(format!("{path}.{key}: not in the fixture"));
            }
        }
        (a, b) if a == b => {}
        (a, b) => out.push(format!("{path}: expected {a}, got {b}")),
    }
}

fn check(mode: SynthesisMode) {
    let got = answers(mode);
    let path = fixture_path(mode);
    if std::env::var_os("EVOMOTION_BLESS").is_some() {
        std::fs::create_dir_all(path.parent().expect("a folder")).expect("fixture folder");
        let text = serde_json::to_string_pretty(&got).expect("serialises") + "\n";
        std::fs::write(&path, text).expect("fixture written");
        eprintln!("golden answers written to {}", path.display());
        return;
    }
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "{} ({e}; EVOMOTION_BLESS=1 cargo test --test it golden::the_148 makes it)",
            path.display()
        )
    });
    let expected: Value = serde_json::from_str(&text).expect("the fixture is JSON");
    let mut out = Vec::new();
    differences("", &expected, &got, 1e-12, &mut out);
    let successes = got
        .as_object()
        .expect("by snapshot")
        .values()
        .flat_map(|a| a.as_object().expect("by request").values())
        .filter(|a| a.get("error").is_none())
        .count();
    assert!(
        successes >= 100,
        "most golden requests are answered ({successes})"
    );
    assert!(
        out.is_empty(),
        "{} differences from the golden answers, first ones:\n{}",
        out.len(),
        out.iter().take(20).cloned().collect::<Vec<_>>().join("\n")
    );
}

#[test]
fn the_148_golden_answers_are_unchanged() {
    check(SynthesisMode::Conditioned);
}

#[test]
fn the_148_golden_answers_of_the_papers_eq5_are_unchanged() {
    check(SynthesisMode::Eq5);
}
