//! Our kinematics and inverse dynamics against golden values Pinocchio 4.1.0 produced for our own
//! test URDFs and for the public robots shipped under `robots/` (see
//! `tests/fixtures/robots/README.md`): relative agreement ≤ 1e-9.

use evomotion::robot::{RobotModel, rnea, tip_position};
use evomotion::snapshot::format::sha256_tag;
use serde::Deserialize;
use std::path::Path;

#[derive(Deserialize)]
struct State {
    q: Vec<f64>,
    qd: Vec<f64>,
    qdd: Vec<f64>,
}

#[derive(Deserialize)]
struct Golden {
    urdf: String,
    base: String,
    tip: String,
    joint_names: Vec<String>,
    states: Vec<State>,
    tip_positions: Vec<[f64; 3]>,
    torques: Vec<Vec<f64>>,
}

fn relative_error(ours: &[f64], reference: &[f64]) -> f64 {
    let scale = reference.iter().fold(1.0_f64, |m, x| m.max(x.abs()));
    let diff = ours
        .iter()
        .zip(reference)
        .fold(0.0_f64, |m, (a, b)| m.max((a - b).abs()));
    diff / scale
}

/// Holds the library to `golden_<name>.json`; returns the URDF's path.
fn check(name: &str) -> std::path::PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text =
        std::fs::read_to_string(root.join(format!("tests/fixtures/robots/golden_{name}.json")))
            .expect("golden file");
    let golden: Golden = serde_json::from_str(&text).expect("golden json");
    let model =
        RobotModel::from_urdf_file(&root.join(&golden.urdf), &golden.base, &golden.tip).unwrap();
    assert_eq!(model.joint_names(), golden.joint_names);
    assert_eq!(golden.states.len(), 20);
    let mut data = model.make_data();
    for (k, s) in golden.states.iter().enumerate() {
        let p = tip_position(&model, &mut data, &s.q).unwrap();
        let e = relative_error(p.as_slice(), &golden.tip_positions[k]);
        assert!(e <= 1e-9, "{name} state {k}: tip relative error {e:e}");
        let tau = rnea(&model, &mut data, &s.q, &s.qd, &s.qdd).unwrap();
        let e = relative_error(tau, &golden.torques[k]);
        assert!(e <= 1e-9, "{name} state {k}: torque relative error {e:e}");
    }
    root.join(&golden.urdf)
}

/// A public robot shipped under `robots/<dir>/`: Pinocchio's values on the chain the product uses, and
/// the copy is still the package's file byte for byte (the sha256 its `SOURCE.md` records).
fn check_shipped(name: &str) {
    let urdf = check(name);
    let bytes = std::fs::read(&urdf).unwrap();
    let sha = sha256_tag(&bytes);
    let sha = sha.trim_start_matches("sha256:");
    let source = std::fs::read_to_string(urdf.with_file_name("SOURCE.md")).expect("SOURCE.md");
    assert!(
        source.contains(&format!("`{sha}`")),
        "{}: sha256 {sha} is not the one SOURCE.md records",
        urdf.display()
    );
}

#[test]
fn default_robot_matches_pinocchio_goldens() {
    check("mahru_like_arm");
}

#[test]
fn mixed_chain_with_prismatic_continuous_and_tilted_joints_matches_pinocchio_goldens() {
    check("mixed_chain");
}

#[test]
fn humanoid_sub_chain_matches_pinocchio_goldens() {
    check("humanoid_upper");
}

#[test]
fn planar_two_link_matches_pinocchio_goldens() {
    check("planar_two_link");
}

#[test]
fn shipped_panda_matches_pinocchio_goldens() {
    check_shipped("panda");
}

#[test]
fn shipped_ur5_matches_pinocchio_goldens() {
    check_shipped("ur5");
}

#[test]
fn shipped_talos_right_arm_matches_pinocchio_goldens() {
    check_shipped("talos_right_arm");
}

#[test]
fn shipped_icub_right_arm_matches_pinocchio_goldens() {
    check_shipped("icub_right_arm");
}

#[test]
fn shipped_kuka_iiwa_matches_pinocchio_goldens() {
    check_shipped("kuka_iiwa");
}
