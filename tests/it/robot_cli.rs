//! End-to-end tests of `evomotion robot fk|id|info`, running the built binary.

use evomotion::robot::{RobotModel, rnea, tip_position};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_evomotion");

fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

fn run(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().expect("binary runs")
}

fn write_states(dir: &Path, json: &str) -> PathBuf {
    let path = dir.join("states.json");
    std::fs::write(&path, json).unwrap();
    path
}

fn eval(sub: &str, urdf: &str, base: &str, tip: &str, states: &Path) -> Output {
    run(&[
        "robot",
        sub,
        "--urdf",
        repo(urdf).to_str().unwrap(),
        "--base",
        base,
        "--tip",
        tip,
        "--input",
        states.to_str().unwrap(),
    ])
}

/// serde_json's default number parsing may differ from a Rust literal in the last bit, so the CLI
/// (which parses the states file) and the library (fed literals) agree to rounding, not bitwise.
fn assert_close(got: &[f64], expected: &[f64]) {
    assert_eq!(got.len(), expected.len());
    for (g, e) in got.iter().zip(expected) {
        assert!(
            (g - e).abs() <= 1e-13 * (1.0 + e.abs()),
            "{got:?} vs {expected:?}"
        );
    }
}

#[test]
fn fk_and_id_print_the_documented_json_with_the_library_values() {
    let dir = tempfile::tempdir().unwrap();
    let states = write_states(
        dir.path(),
        r#"{"states":[{"q":[0.1,0.2,0.3,0.4,0.5],"qd":[1,0,-1,0.5,2],"qdd":[0.3,0.2,0.1,0,-1]},
                      {"q":[-1,0.5,0.1,-0.4,3],"qd":[0,0,0,0,0],"qdd":[0,0,0,0,0]}]}"#,
    );
    let model = RobotModel::from_urdf_file(
        &repo("tests/fixtures/robots/mixed_chain.urdf"),
        "base",
        "tool",
    )
    .unwrap();
    let mut data = model.make_data();
    let qs = [[0.1, 0.2, 0.3, 0.4, 0.5], [-1.0, 0.5, 0.1, -0.4, 3.0]];
    let qds = [[1.0, 0.0, -1.0, 0.5, 2.0], [0.0; 5]];
    let qdds = [[0.3, 0.2, 0.1, 0.0, -1.0], [0.0; 5]];

    let out = eval(
        "fk",
        "tests/fixtures/robots/mixed_chain.urdf",
        "base",
        "tool",
        &states,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.starts_with(
            r#"{"joint_names":["j_yaw","j_tilt","j_slide","j_wrist","j_roll"],"tip_positions":"#
        ),
        "{text}"
    );
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(json.as_object().unwrap().len(), 2);
    for (k, q) in qs.iter().enumerate() {
        let p = tip_position(&model, &mut data, q).unwrap();
        let got: Vec<f64> = serde_json::from_value(json["tip_positions"][k].clone()).unwrap();
        assert_close(&got, &[p.x, p.y, p.z]);
    }

    let out = eval(
        "id",
        "tests/fixtures/robots/mixed_chain.urdf",
        "base",
        "tool",
        &states,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.starts_with(
            r#"{"joint_names":["j_yaw","j_tilt","j_slide","j_wrist","j_roll"],"torques":"#
        ),
        "{text}"
    );
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    for k in 0..2 {
        let tau = rnea(&model, &mut data, &qs[k], &qds[k], &qdds[k])
            .unwrap()
            .to_vec();
        let got: Vec<f64> = serde_json::from_value(json["torques"][k].clone()).unwrap();
        assert_close(&got, &tau);
    }
}

#[test]
fn info_describes_the_default_robot() {
    let out = run(&["robot", "info"]);
    assert!(out.status.success());
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(json["robot"], "mahru_like_arm");
    assert_eq!(json["tip_link"], "r_fingertip");
    assert_eq!(json["nv"], 7);
    assert_eq!(json["joints"][4]["name"], "r_elbow_pitch");
    assert_eq!(json["joints"][4]["upper"], 2.531);
    assert_eq!(json["joints"][0]["body_mass"], 28.71);
    let total = json["total_moving_mass"].as_f64().unwrap();
    assert!((total - 31.951).abs() < 1e-9);
}

#[test]
fn errors_name_the_problem_and_exit_non_zero() {
    let dir = tempfile::tempdir().unwrap();
    let good = write_states(
        dir.path(),
        r#"{"states":[{"q":[0,0,0,0,0,0,0],"qd":[0,0,0,0,0,0,0],"qdd":[0,0,0,0,0,0,0]}]}"#,
    );
    let arm = "robots/mahru_like_arm.urdf";
    let cases: Vec<(Output, &str)> = vec![
        (
            eval("fk", arm, "base_link", "r_thumb", &good),
            "unknown link `r_thumb`",
        ),
        (eval("fk", arm, "r_hand", "torso", &good), "no path"),
        (
            eval("id", "tests/fixtures/robots/README.md", "a", "b", &good),
            "invalid urdf",
        ),
        (
            eval(
                "fk",
                arm,
                "base_link",
                "r_fingertip",
                &write_states(dir.path(), r#"{"states":[{"q":[0,0]}]}"#),
            ),
            "q has length 2, expected 7",
        ),
        (
            eval(
                "id",
                arm,
                "base_link",
                "r_fingertip",
                &write_states(dir.path(), r#"{"states":[{"q":[0,0,0,0,0,0,0]}]}"#),
            ),
            "needs q, qd and qdd",
        ),
        (
            eval(
                "id",
                arm,
                "base_link",
                "r_fingertip",
                &write_states(
                    dir.path(),
                    r#"{"states":[{"q":[0,0,0,0,0,0,1e999],"qd":[0,0,0,0,0,0,0],"qdd":[0,0,0,0,0,0,0]}]}"#,
                ),
            ),
            "states file",
        ),
    ];
    for (out, needle) in cases {
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "expected failure for {needle}");
        assert!(
            stderr.contains(needle),
            "stderr {stderr:?} lacks {needle:?}"
        );
        assert!(out.stdout.is_empty());
    }
}
