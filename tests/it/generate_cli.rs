//! `evomotion generate` end to end through the built binary: the same JSON the library answers.

use crate::generate_common;

use std::process::Command;

use evomotion::generate::{GenerateRequest, generate};
use evomotion::snapshot::Snapshot;

fn binary() -> Command {
    Command::new(env!("CARGO_BIN_EXE_evomotion"))
}

/// Asserts the run succeeded and printed exactly the library's answer to `request` on the snapshot
/// file at `path`, one JSON line.
fn assert_prints_library_answer(
    output: std::process::Output,
    path: &std::path::Path,
    request: &GenerateRequest,
) {
    assert!(
        output.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let snapshot = Snapshot::load(path).expect("load snapshot");
    let expected = serde_json::to_string(&generate(&snapshot, request).expect("generate"))
        .expect("serialise")
        + "\n";
    assert_eq!(String::from_utf8(output.stdout).expect("utf-8"), expected);
}

#[test]
fn generate_prints_the_library_answer_as_json() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("synthetic.json");
    generate_common::synthetic_snapshot("general:6")
        .save_atomic(&path)
        .expect("save snapshot");
    let output = binary()
        .args(["generate", "--snapshot"])
        .arg(&path)
        .args([
            "--target",
            "0.36,-0.18,0.1",
            "--duration",
            "1.1",
            "--rate",
            "50",
        ])
        .output()
        .expect("run evomotion");
    let mut request = GenerateRequest::to_target([0.36, -0.18, 0.1]);
    request.duration = Some(1.1);
    request.rate_hz = Some(50.0);
    assert_prints_library_answer(output, &path, &request);

    // the same request as a file gives the same bytes
    let request_path = dir.path().join("request.json");
    std::fs::write(
        &request_path,
        serde_json::to_vec(&request).expect("request json"),
    )
    .expect("write request");
    let from_file = binary()
        .args(["generate", "--snapshot"])
        .arg(&path)
        .arg("--request")
        .arg(&request_path)
        .output()
        .expect("run evomotion");
    assert_prints_library_answer(from_file, &path, &request);
}

#[test]
fn generate_refusals_name_the_problem_and_exit_non_zero() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("synthetic.json");
    generate_common::synthetic_snapshot("general:6")
        .save_atomic(&path)
        .expect("save snapshot");
    let cases: [(&[&str], &str); 4] = [
        (&["--target", "2.0,-0.15,0.33"], "unreachable"),
        (
            &["--target", "0.36,-0.18,0.1", "--duration", "20"],
            "duration 20 s is out of range",
        ),
        (&["--target", "0.36,-0.18"], "three numbers"),
        (&["--duration", "1"], "--target"),
    ];
    for (args, needle) in cases {
        let output = binary()
            .args(["generate", "--snapshot"])
            .arg(&path)
            .args(args)
            .output()
            .expect("run evomotion");
        assert!(!output.status.success(), "{args:?} was accepted");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(
            stderr.contains(needle),
            "{args:?}: stderr {stderr:?} lacks {needle:?}"
        );
        assert!(output.stdout.is_empty(), "{args:?} printed on stdout");
    }
    let missing = binary()
        .args(["generate", "--snapshot"])
        .arg(dir.path().join("absent.json"))
        .args(["--target", "0.3,0,0.1"])
        .output()
        .expect("run evomotion");
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("absent.json"));
}

#[test]
fn start_and_end_state_flags_give_the_library_answer() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("synthetic.json");
    let snapshot = generate_common::synthetic_snapshot("general:6");
    snapshot.save_atomic(&path).expect("save snapshot");
    let start: Vec<f64> = generate_common::rest_posture()
        .iter()
        .map(|q| q + 0.02)
        .collect();
    let velocities = [0.1, -0.1, 0.05, 0.0, 0.0, -0.05, 0.1];
    let list = |values: &[f64]| {
        values
            .iter()
            .map(|v| v.to_string())
            .collect::<Vec<_>>()
            .join(",")
    };
    let output = binary()
        .args(["generate", "--snapshot"])
        .arg(&path)
        .args(["--target", "0.36,-0.18,0.1", "--duration", "1.1"])
        .args(["--start", &list(&start)])
        .args(["--start-velocities", &list(&velocities)])
        .args(["--end-velocities", &list(&velocities)])
        .output()
        .expect("run evomotion");
    let mut request = GenerateRequest::to_target([0.36, -0.18, 0.1]);
    request.duration = Some(1.1);
    request.start = Some(evomotion::generate::StartState {
        positions: start.clone(),
        velocities: Some(velocities.to_vec()),
    });
    request.end_velocities = Some(velocities.to_vec());
    assert_prints_library_answer(output, &path, &request);
    // a list that is not numbers is a usage error naming it, not a panic
    let bad = binary()
        .args(["generate", "--snapshot"])
        .arg(&path)
        .args(["--target", "0.36,-0.18,0.1", "--start", "0.1,x"])
        .output()
        .expect("run evomotion");
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("\"x\" is not a number"));
}

/// `--max-path-deviation-mm` sets the band of `--optimize` as the request field does (the same
/// answer as the library's), and a band out of range is refused naming the field.
#[test]
fn generate_takes_the_hand_band_of_optimize() {
    let path = std::path::Path::new("db_snapshots/default.json");
    let run = |band: &str| {
        binary()
            .args(["generate", "--snapshot"])
            .arg(path)
            .args(["--target", "0.45,-0.15,0.08", "--optimize"])
            .args(["--max-path-deviation-mm", band])
            .output()
            .expect("run evomotion")
    };
    let output = run("2");
    let mut request = GenerateRequest::to_target([0.45, -0.15, 0.08]);
    request.optimize = true;
    request.max_path_deviation_mm = Some(2.0);
    let stdout = output.stdout.clone();
    assert_prints_library_answer(output, path, &request);
    let answer: serde_json::Value = serde_json::from_slice(&stdout).expect("json");
    let provenance = &answer["provenance"];
    assert_eq!(provenance["optimized"], true, "{provenance}");
    let used = provenance["path_deviation_mm"]
        .as_f64()
        .expect("a deviation");
    assert!(used <= 2.0 && used > 1.5, "{used}");

    let refused = run("0");
    assert!(!refused.status.success());
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(stderr.contains("max_path_deviation_mm"), "{stderr}");
}
