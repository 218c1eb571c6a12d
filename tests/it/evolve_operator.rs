//! The genetic operator's local problem on real dynamics: a 2-link planar arm checked against a
//! brute-force scan of its two free variables, and offspring on the default arm checked for their
//! boundary conditions and limits.

use evomotion::correct::{OptimizerOptions, trajectory_within_limits};
use evomotion::database::torque_cost;
use evomotion::evolve::{boundary_lines, correct_on_lines};
use evomotion::motion::{GRID_SAMPLES, Interpolant, Trajectory, fit_motion_basis};
use evomotion::robot::RobotModel;
use nalgebra::DMatrix;

use crate::evolve_common;
use evolve_common::synthetic;

/// A planar 2-link arm swinging in the x–z plane (joints about y, links along x), under gravity.
const TWO_LINK_URDF: &str = r#"<?xml version="1.0"?>
<robot name="two_link">
  <link name="base"/>
  <link name="upper">
    <inertial><origin xyz="0.2 0 0"/><mass value="2.0"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.03"/></inertial>
  </link>
  <link name="fore">
    <inertial><origin xyz="0.15 0 0"/><mass value="1.2"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.012" iyz="0" izz="0.012"/></inertial>
  </link>
  <link name="tip"/>
  <joint name="shoulder" type="revolute">
    <parent link="base"/><child link="upper"/><origin xyz="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="2.0" effort="50" velocity="8.0"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="upper"/><child link="fore"/><origin xyz="0.4 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" effort="50" velocity="8.0"/>
  </joint>
  <joint name="tip_fixed" type="fixed">
    <parent link="fore"/><child link="tip"/><origin xyz="0.3 0 0"/>
  </joint>
</robot>
"#;

#[test]
fn two_link_optimum_equals_a_brute_force_scan_of_the_free_variables() {
    let model = RobotModel::from_urdf_str(TWO_LINK_URDF, "base", "tip").expect("2-link urdf");
    assert_eq!(model.nv(), 2);
    let mut data = model.make_data();
    let family: Vec<Trajectory> = (0..6).map(|p| synthetic(&model, p)).collect();
    let refs: Vec<&Trajectory> = family.iter().collect();
    let basis = fit_motion_basis(&refs, 4).expect("basis");
    let parent = &family[1];
    let boundary = parent.boundary();
    let (t, nv) = (parent.duration(), model.nv());

    // the line q_j = a_j + z_j b_j, rebuilt here from the public boundary solve
    let lines = boundary_lines(&basis, &boundary, t, parent.samples()).expect("lines");
    let at = |z: &[f64]| {
        let samples = DMatrix::from_fn(GRID_SAMPLES, nv, |k, j| {
            lines[j].a[k] + z[j] * lines[j].b[k]
        });
        Trajectory::new(t, samples).expect("trajectory")
    };
    let mut cost = |z: &[f64]| -> Option<f64> {
        let traj = at(z);
        trajectory_within_limits(&model, &traj)
            .then(|| torque_cost(&model, &mut data, &traj).expect("cost"))
    };

    // brute force: a coarse grid over a wide box, then refinements (box shrunk 4× each) around the best
    let mut centre = [lines[0].z0, lines[1].z0];
    let mut half = [
        20.0 / lines[0].b.iter().fold(0.0_f64, |m, v| m.max(v.abs())),
        20.0 / lines[1].b.iter().fold(0.0_f64, |m, v| m.max(v.abs())),
    ];
    let mut best = (f64::INFINITY, centre);
    for _round in 0..14 {
        let n = 30;
        for a in 0..=n {
            for b in 0..=n {
                let z = [
                    centre[0] + half[0] * (2.0 * a as f64 / n as f64 - 1.0),
                    centre[1] + half[1] * (2.0 * b as f64 / n as f64 - 1.0),
                ];
                if let Some(c) = cost(&z)
                    && c < best.0
                {
                    best = (c, z);
                }
            }
        }
        centre = best.1;
        half = [half[0] / 4.0, half[1] / 4.0];
    }

    let mut data2 = model.make_data();
    let options = OptimizerOptions {
        tolerance: 1e-12,
        ..OptimizerOptions::default()
    };
    let opt = correct_on_lines(
        &model,
        &mut data2,
        &basis,
        &boundary,
        t,
        parent.samples(),
        &options,
        None,
    )
    .expect("optimize");
    assert!(opt.feasible);
    assert!(
        opt.cost < opt.initial_cost,
        "{} !< {}",
        opt.cost,
        opt.initial_cost
    );
    // the optimiser is never worse than the scan, and the scan (≈1e-5 resolution) not much worse
    assert!(
        opt.cost <= best.0 * (1.0 + 1e-9),
        "{} vs scan {}",
        opt.cost,
        best.0
    );
    assert!(
        best.0 - opt.cost <= 1e-6 * best.0,
        "{} vs scan {}",
        opt.cost,
        best.0
    );
    // and it is the same point: recover z from the samples
    for (j, line) in lines.iter().enumerate() {
        let (a, b) = (&line.a, &line.b);
        let path = opt.trajectory.joint_path(j);
        let bb: f64 = b.iter().map(|v| v * v).sum();
        let z: f64 = (0..GRID_SAMPLES)
            .map(|k| (path[k] - a[k]) * b[k])
            .sum::<f64>()
            / bb;
        assert!(
            (z - best.1[j]).abs() <= 1e-3 * (1.0 + z.abs()),
            "joint {j}: {z} vs {}",
            best.1[j]
        );
    }
    // its reported cost is the database cost of its trajectory
    let direct = torque_cost(&model, &mut data2, &opt.trajectory).expect("cost");
    assert!((direct - opt.cost).abs() <= 1e-10 * direct);
}

#[test]
fn default_arm_offspring_meet_their_boundary_conditions_and_limits() {
    let model = RobotModel::default_robot();
    let mut data = model.make_data();
    let family: Vec<Trajectory> = (0..6).map(|p| synthetic(&model, p)).collect();
    let refs: Vec<&Trajectory> = family.iter().collect();
    let basis = fit_motion_basis(&refs, 4).expect("basis");
    let grid = Interpolant::grid();
    for parent in family.iter().take(3) {
        let boundary = parent.boundary();
        let opt = correct_on_lines(
            &model,
            &mut data,
            &basis,
            &boundary,
            parent.duration(),
            parent.samples(),
            &OptimizerOptions::default(),
            None,
        )
        .expect("optimize");
        assert!(opt.feasible);
        assert!(opt.cost <= opt.initial_cost);
        assert!(trajectory_within_limits(&model, &opt.trajectory));
        let got = opt.trajectory.boundary();
        for j in 0..model.nv() {
            assert!((got.q0[j] - boundary.q0[j]).abs() <= 1e-9);
            assert!((got.qf[j] - boundary.qf[j]).abs() <= 1e-9);
            assert!((got.qd0[j] - boundary.qd0[j]).abs() <= 1e-9);
            assert!((got.qdf[j] - boundary.qdf[j]).abs() <= 1e-9);
            // the samples are the spline's values: boundary functionals agree with the knots
            let f = grid.boundary_functionals(opt.trajectory.joint_path(j));
            assert!((f[0] - boundary.q0[j]).abs() <= 1e-9);
        }
    }
}
