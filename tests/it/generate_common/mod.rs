//! A synthetic snapshot for the generation tests and benchmark: real reaches of the default robot.
//!
//! Each primitive starts near an arm-forward rest posture and ends at an IK solution to a target on a
//! grid in front of the robot; between the two postures it follows a minimum-jerk profile plus two
//! smooth shape terms (zero value and zero slope at both ends, amplitudes set by the target) so the
//! PCA has real variation to find. Every sample is checked against the joint limits, and each
//! condition is the FK of the final posture, so the conditions are reached exactly.

#![allow(
    dead_code,
    reason = "each test binary uses a different part of the fixture"
)]

use std::f64::consts::PI;
use std::sync::Arc;

use evomotion::database::{Database, Origin, Primitive, StructureSpec, torque_cost};
use evomotion::motion::{GRID_SAMPLES, Trajectory};
use evomotion::robot::{IkOptions, RobotModel, inverse_kinematics, tip_position};
use evomotion::snapshot::Snapshot;
use nalgebra::{DMatrix, Vector3};

/// Path of the default robot's URDF in this repository.
pub fn urdf_path() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("robots/mahru_like_arm.urdf")
}

/// The default robot model.
pub fn default_model() -> RobotModel {
    RobotModel::from_urdf_file(&urdf_path(), "base_link", "r_fingertip")
        .expect("default robot loads")
}

/// Arm forward, elbow bent, hand above the table: the synthetic rest posture.
pub fn rest_posture() -> Vec<f64> {
    vec![0.0, 0.35, 0.15, 0.1, 1.3, 0.0, 0.0]
}

/// Grid of reach targets (metres, base frame) the synthetic primitives end at.
pub fn grid_targets() -> Vec<[f64; 3]> {
    let mut targets = Vec::new();
    for &x in &[0.28, 0.36, 0.44] {
        for &y in &[-0.34, -0.22, -0.10, 0.02] {
            for &z in &[0.02, 0.12, 0.22] {
                targets.push([x, y, z]);
            }
        }
    }
    targets
}

fn min_jerk(s: f64) -> f64 {
    s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
}

/// Builds the primitives: one per grid target.
pub fn synthetic_primitives(model: &RobotModel) -> Vec<Primitive> {
    let nv = model.nv();
    let (lower, upper) = (model.lower_limits().to_vec(), model.upper_limits().to_vec());
    let mut data = model.make_data();
    let rest = rest_posture();
    let rest_tip = tip_position(model, &mut data, &rest).expect("fk of the rest posture");
    let mut primitives = Vec::new();
    for (index, target) in grid_targets().into_iter().enumerate() {
        let goal = Vector3::new(target[0], target[1], target[2]);
        let mut options = IkOptions::new(rest.clone());
        options.preferred = Some(rest.clone());
        options.tolerance = 1e-9;
        let ik = inverse_kinematics(model, &mut data, &goal, &options).expect("ik runs");
        assert!(
            ik.residual < 1e-6,
            "grid target {target:?} must be reachable, residual {}",
            ik.residual
        );
        let qf = ik.q;
        // a start that varies a little per primitive, like a person's hand on the start mark
        let phase = index as f64 * 0.7;
        let q0: Vec<f64> = (0..nv)
            .map(|j| (rest[j] + 0.03 * (phase + j as f64).sin()).clamp(lower[j], upper[j]))
            .collect();
        let amp1: Vec<f64> = (0..nv)
            .map(|j| {
                0.12 * (target[0] - 0.36 + 0.4 * (target[1] + 0.16)) * (1.0 + 0.3 * j as f64).cos()
            })
            .collect();
        let amp2: Vec<f64> = (0..nv)
            .map(|j| 0.25 * (target[2] - 0.12) * ((j as f64) * 1.3 + 0.5).sin())
            .collect();
        let mut scale = 1.0;
        let samples = loop {
            let mut samples = DMatrix::<f64>::zeros(GRID_SAMPLES, nv);
            let mut inside = true;
            for k in 0..GRID_SAMPLES {
                let s = k as f64 / (GRID_SAMPLES - 1) as f64;
                let bump = (PI * s).sin().powi(2);
                for j in 0..nv {
                    let q = q0[j]
                        + (qf[j] - q0[j]) * min_jerk(s)
                        + scale * (amp1[j] * bump + amp2[j] * bump * (s - 0.5));
                    inside &= q >= lower[j] && q <= upper[j];
                    samples[(k, j)] = q;
                }
            }
            if inside {
                break samples;
            }
            scale *= 0.5;
            assert!(
                scale > 1e-3,
                "primitive {index} cannot be kept within limits"
            );
        };
        let distance = (goal - rest_tip).norm();
        let duration = 0.8 + 0.8 * distance;
        let trajectory = Trajectory::new(duration, samples).expect("valid trajectory");
        let condition_tip = tip_position(model, &mut data, &qf).expect("fk of the final posture");
        let cost = torque_cost(model, &mut data, &trajectory).expect("torque cost");
        let primitive = Primitive::new(
            format!("syn-{index:02}"),
            [condition_tip[0], condition_tip[1], condition_tip[2]],
            trajectory,
            Origin::Human {
                source: format!("SYN{:02}_grid_R_{}.csv", index % 6, index),
            },
            cost,
        )
        .expect("valid primitive");
        primitives.push(primitive);
    }
    primitives
}

/// The synthetic database with the given structure.
pub fn synthetic_database(model: &RobotModel, structure: &str) -> Database {
    let spec: StructureSpec = structure.parse().expect("structure spec parses");
    Database::new(synthetic_primitives(model), spec).expect("database builds")
}

/// The synthetic snapshot (built and validated like any other).
pub fn synthetic_snapshot(structure: &str) -> Snapshot {
    let model = default_model();
    let database = synthetic_database(&model, structure);
    let urdf = std::fs::read_to_string(urdf_path()).expect("urdf readable");
    Snapshot::build(
        Some(format!("synthetic-{}", structure.replace(':', "-"))),
        None,
        "synthetic reaches of the default robot to a grid of targets (generation tests)".to_owned(),
        urdf,
        "base_link",
        "r_fingertip",
        database,
        None,
    )
    .expect("snapshot builds")
}

/// A shared model handle for tests that need one next to a snapshot.
pub fn shared_model(snapshot: &Snapshot) -> Arc<RobotModel> {
    Arc::clone(snapshot.model())
}

/// Largest fingertip distance between two motions of `snapshot`'s robot, knot by knot, m.
pub fn largest_tip_distance(
    snapshot: &Snapshot,
    a: &nalgebra::DMatrix<f64>,
    b: &nalgebra::DMatrix<f64>,
) -> f64 {
    let model = snapshot.model();
    let mut data = model.make_data();
    let (pa, pb) = (
        evomotion::robot::fingertip::fingertip_path(model, &mut data, a).expect("finite"),
        evomotion::robot::fingertip::fingertip_path(model, &mut data, b).expect("finite"),
    );
    pa.iter()
        .zip(&pb)
        .map(|(x, y)| (x - y).norm())
        .fold(0.0, f64::max)
}

/// Asserts that `answer`'s fingertip is on `reference`'s path: within 10 µm at every knot.
pub fn assert_on_the_hand_path_of(
    snapshot: &Snapshot,
    answer: &evomotion::generate::Synthesis,
    reference: &evomotion::generate::Synthesis,
) {
    let miss = largest_tip_distance(
        snapshot,
        answer.trajectory.samples(),
        reference.trajectory.samples(),
    );
    assert!(miss < 1e-5, "{:?}: {miss:e} m off", answer.target);
}
