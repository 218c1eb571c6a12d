//! Kinematics and dynamics of `evomotion::robot` checked against closed forms, physical identities
//! and finite differences, on every fixture chain.

use evomotion::robot::{
    IkOptions, RobotModel, forward_kinematics, frame_jacobian, frame_position, frame_rotation,
    gravity_torques, inverse_kinematics, mass_matrix, mechanical_energy, rnea, rnea_derivative,
    tip_jacobian, tip_position,
};
use nalgebra::{DMatrix, DVector, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/robots");

fn fixture(file: &str, base: &str, tip: &str) -> RobotModel {
    RobotModel::from_urdf_file(&std::path::Path::new(FIXTURES).join(file), base, tip)
        .expect("fixture loads")
}

/// Every chain the identities are swept over.
fn chains() -> Vec<RobotModel> {
    vec![
        RobotModel::default_robot(),
        fixture("planar_two_link.urdf", "base", "tip"),
        fixture("mixed_chain.urdf", "base", "tool"),
        fixture("humanoid_upper.urdf", "torso", "l_hand"),
    ]
}

fn random_q(model: &RobotModel, rng: &mut StdRng) -> Vec<f64> {
    (0..model.nv())
        .map(|i| {
            let lo = model.lower_limits()[i].max(-3.0);
            let hi = model.upper_limits()[i].min(3.0);
            rng.random_range(lo..=hi)
        })
        .collect()
}

fn random_vec(n: usize, scale: f64, rng: &mut StdRng) -> Vec<f64> {
    (0..n).map(|_| rng.random_range(-scale..=scale)).collect()
}

fn close(a: f64, b: f64, rel: f64, abs: f64) -> bool {
    (a - b).abs() <= abs + rel * a.abs().max(b.abs())
}

#[test]
fn two_link_planar_arm_matches_closed_form() {
    let model = fixture("planar_two_link.urdf", "base", "tip");
    let mut data = model.make_data();
    let (l1, lc1, m1, i1) = (0.7, 0.3, 2.0, 0.05);
    let (lc2, m2, i2) = (0.2, 1.5, 0.03); // l2 = 0.5 only places the tip
    let tip_len = 0.5;
    let g = 9.81;
    let mut rng = StdRng::seed_from_u64(1);
    for _ in 0..20 {
        let q = random_vec(2, 3.0, &mut rng);
        let qd = random_vec(2, 2.0, &mut rng);
        let qdd = random_vec(2, 5.0, &mut rng);
        let (c1, s1) = (q[0].cos(), q[0].sin());
        let (c12, s12) = ((q[0] + q[1]).cos(), (q[0] + q[1]).sin());
        let (c2, s2) = (q[1].cos(), q[1].sin());
        // tip in the x-z plane: angles measured from +x toward +z (axes along -y)
        let p = tip_position(&model, &mut data, &q).unwrap();
        let expected = Vector3::new(l1 * c1 + tip_len * c12, 0.0, l1 * s1 + tip_len * s12);
        assert!((p - expected).norm() < 1e-12, "{p} vs {expected}");
        // M(q) of the planar two-link arm
        let m11 = i1 + i2 + m1 * lc1 * lc1 + m2 * (l1 * l1 + lc2 * lc2 + 2.0 * l1 * lc2 * c2);
        let m12 = i2 + m2 * (lc2 * lc2 + l1 * lc2 * c2);
        let m22 = i2 + m2 * lc2 * lc2;
        let mm = mass_matrix(&model, &mut data, &q).unwrap().clone();
        assert!(close(mm[(0, 0)], m11, 1e-12, 1e-12));
        assert!(close(mm[(0, 1)], m12, 1e-12, 1e-12));
        assert!(close(mm[(1, 0)], m12, 1e-12, 1e-12));
        assert!(close(mm[(1, 1)], m22, 1e-12, 1e-12));
        // τ = M q̈ + Coriolis/centrifugal + gravity
        let h = m2 * l1 * lc2 * s2;
        let g1 = (m1 * lc1 + m2 * l1) * g * c1 + m2 * lc2 * g * c12;
        let g2 = m2 * lc2 * g * c12;
        let tau1 = m11 * qdd[0] + m12 * qdd[1] - h * (2.0 * qd[0] * qd[1] + qd[1] * qd[1]) + g1;
        let tau2 = m12 * qdd[0] + m22 * qdd[1] + h * qd[0] * qd[0] + g2;
        let tau = rnea(&model, &mut data, &q, &qd, &qdd).unwrap();
        assert!(close(tau[0], tau1, 1e-12, 1e-11), "{} vs {tau1}", tau[0]);
        assert!(close(tau[1], tau2, 1e-12, 1e-11), "{} vs {tau2}", tau[1]);
    }
}

#[test]
fn rnea_at_rest_equals_gravity_torques_and_potential_gradient() {
    let mut rng = StdRng::seed_from_u64(2);
    for model in chains() {
        let n = model.nv();
        let mut data = model.make_data();
        for _ in 0..10 {
            let q = random_q(&model, &mut rng);
            let tau = rnea(&model, &mut data, &q, &vec![0.0; n], &vec![0.0; n])
                .unwrap()
                .to_vec();
            let grav = gravity_torques(&model, &mut data, &q).unwrap().to_vec();
            assert_eq!(tau, grav);
            // g(q) = ∂V/∂q by central differences
            let eps = 1e-6;
            let scale = grav.iter().fold(1.0_f64, |m, x| m.max(x.abs()));
            for j in 0..n {
                let mut qp = q.clone();
                let mut qm = q.clone();
                qp[j] += eps;
                qm[j] -= eps;
                let vp = mechanical_energy(&model, &mut data, &qp, &vec![0.0; n])
                    .unwrap()
                    .1;
                let vm = mechanical_energy(&model, &mut data, &qm, &vec![0.0; n])
                    .unwrap()
                    .1;
                let dv = (vp - vm) / (2.0 * eps);
                assert!(
                    (dv - grav[j]).abs() < 1e-6 * scale,
                    "{}: joint {j}: dV/dq {dv} vs g {}",
                    model.robot_name(),
                    grav[j]
                );
            }
        }
    }
}

#[test]
fn rnea_difference_is_mass_matrix_times_acceleration() {
    let mut rng = StdRng::seed_from_u64(3);
    for model in chains() {
        let n = model.nv();
        let mut data = model.make_data();
        for _ in 0..10 {
            let q = random_q(&model, &mut rng);
            let v = random_vec(n, 2.0, &mut rng);
            let a = random_vec(n, 5.0, &mut rng);
            let full = DVector::from_column_slice(rnea(&model, &mut data, &q, &v, &a).unwrap());
            let bias =
                DVector::from_column_slice(rnea(&model, &mut data, &q, &v, &vec![0.0; n]).unwrap());
            let m = mass_matrix(&model, &mut data, &q).unwrap().clone();
            let ma = &m * DVector::from_column_slice(&a);
            let diff = full - bias;
            assert!(
                (&diff - &ma).norm() <= 1e-10 * (1.0 + ma.norm()),
                "{}: {diff} vs {ma}",
                model.robot_name()
            );
        }
    }
}

#[test]
fn mass_matrix_is_symmetric_positive_definite_and_equals_unit_acceleration_torques() {
    let mut rng = StdRng::seed_from_u64(4);
    for model in chains() {
        let n = model.nv();
        let free = model.clone().with_gravity(Vector3::zeros());
        let mut data = free.make_data();
        for _ in 0..5 {
            let q = random_q(&model, &mut rng);
            let m = mass_matrix(&free, &mut data, &q).unwrap().clone();
            assert!((&m - m.transpose()).norm() < 1e-14 * (1.0 + m.norm()));
            assert!(m.clone().cholesky().is_some(), "M(q) not positive definite");
            let mut cols = DMatrix::zeros(n, n);
            for i in 0..n {
                let mut e = vec![0.0; n];
                e[i] = 1.0;
                let tau = rnea(&free, &mut data, &q, &vec![0.0; n], &e).unwrap();
                cols.column_mut(i).copy_from_slice(tau);
            }
            assert!((&m - &cols).norm() < 1e-12 * (1.0 + m.norm()));
        }
    }
}

#[test]
fn power_balance_holds_along_a_smooth_trajectory() {
    // d/dt (T + V) = τ·q̇ for a trajectory q(t) = q0 + A sin(ωt + φ)
    let mut rng = StdRng::seed_from_u64(5);
    for model in chains() {
        let n = model.nv();
        let mut data = model.make_data();
        let q0 = random_q(&model, &mut rng);
        let amp = random_vec(n, 0.5, &mut rng);
        let omega = random_vec(n, 3.0, &mut rng);
        let phase = random_vec(n, 3.0, &mut rng);
        let state = |t: f64| {
            let q: Vec<f64> = (0..n)
                .map(|i| q0[i] + amp[i] * (omega[i] * t + phase[i]).sin())
                .collect();
            let v: Vec<f64> = (0..n)
                .map(|i| amp[i] * omega[i] * (omega[i] * t + phase[i]).cos())
                .collect();
            let a: Vec<f64> = (0..n)
                .map(|i| -amp[i] * omega[i] * omega[i] * (omega[i] * t + phase[i]).sin())
                .collect();
            (q, v, a)
        };
        for k in 0..10 {
            let t = 0.17 * k as f64;
            let (q, v, a) = state(t);
            let tau = rnea(&model, &mut data, &q, &v, &a).unwrap();
            let power: f64 = tau.iter().zip(&v).map(|(t, v)| t * v).sum();
            let h = 1e-5;
            let energy = |t: f64, data: &mut _| {
                let (q, v, _) = state(t);
                let (kin, pot) = mechanical_energy(&model, data, &q, &v).unwrap();
                kin + pot
            };
            let de = (energy(t + h, &mut data) - energy(t - h, &mut data)) / (2.0 * h);
            let scale = 1.0 + power.abs();
            assert!(
                (de - power).abs() < 1e-6 * scale,
                "{}: dE/dt {de} vs τ·q̇ {power}",
                model.robot_name()
            );
        }
    }
}

#[test]
fn jacobian_matches_finite_differences_of_forward_kinematics() {
    let mut rng = StdRng::seed_from_u64(6);
    for model in chains() {
        let n = model.nv();
        let mut data = model.make_data();
        let frames: Vec<String> = model.frame_names().map(str::to_string).collect();
        for _ in 0..5 {
            let q = random_q(&model, &mut rng);
            for name in &frames {
                let frame = model.frame(name).unwrap();
                forward_kinematics(&model, &mut data, &q).unwrap();
                let jac = frame_jacobian(&model, &mut data, frame).clone();
                let eps = 1e-6;
                for j in 0..n {
                    let mut qp = q.clone();
                    let mut qm = q.clone();
                    qp[j] += eps;
                    qm[j] -= eps;
                    forward_kinematics(&model, &mut data, &qp).unwrap();
                    let (pp, rp) = (
                        frame_position(&model, &data, frame),
                        frame_rotation(&model, &data, frame),
                    );
                    forward_kinematics(&model, &mut data, &qm).unwrap();
                    let (pm, rm) = (
                        frame_position(&model, &data, frame),
                        frame_rotation(&model, &data, frame),
                    );
                    let dp = (pp - pm) / (2.0 * eps);
                    // angular velocity from Ṙ Rᵀ = [ω]×
                    forward_kinematics(&model, &mut data, &q).unwrap();
                    let r = frame_rotation(&model, &data, frame);
                    let w = (rp - rm) / (2.0 * eps) * r.transpose();
                    let omega = Vector3::new(w[(2, 1)], w[(0, 2)], w[(1, 0)]);
                    let col = jac.column(j);
                    assert!(
                        (Vector3::new(col[0], col[1], col[2]) - dp).norm() < 1e-8,
                        "{name} joint {j}"
                    );
                    assert!(
                        (Vector3::new(col[3], col[4], col[5]) - omega).norm() < 1e-8,
                        "{name} joint {j}"
                    );
                }
            }
        }
        // tip_jacobian is the tip frame's Jacobian
        let q = random_q(&model, &mut rng);
        let tj = tip_jacobian(&model, &mut data, &q).unwrap().clone();
        let fj = frame_jacobian(&model, &mut data, model.tip_frame()).clone();
        assert_eq!(tj, fj);
    }
}

#[test]
fn rnea_derivative_matches_central_differences() {
    let mut rng = StdRng::seed_from_u64(7);
    for model in chains() {
        let n = model.nv();
        let mut data = model.make_data();
        for _ in 0..10 {
            let q = random_q(&model, &mut rng);
            let v = random_vec(n, 2.0, &mut rng);
            let a = random_vec(n, 5.0, &mut rng);
            let dq = random_vec(n, 1.0, &mut rng);
            let dv = random_vec(n, 1.0, &mut rng);
            let da = random_vec(n, 1.0, &mut rng);
            let (tau, dtau) =
                rnea_derivative(&model, &mut data, &q, &v, &a, &dq, &dv, &da).unwrap();
            let (tau, dtau) = (tau.to_vec(), dtau.to_vec());
            let plain = rnea(&model, &mut data, &q, &v, &a).unwrap().to_vec();
            for i in 0..n {
                assert!(close(tau[i], plain[i], 1e-14, 1e-12));
            }
            let h = 1e-6;
            let shifted = |s: f64, data: &mut _| {
                let at = |x: &[f64], d: &[f64]| -> Vec<f64> {
                    x.iter().zip(d).map(|(x, d)| x + s * d).collect()
                };
                rnea(&model, data, &at(&q, &dq), &at(&v, &dv), &at(&a, &da))
                    .unwrap()
                    .to_vec()
            };
            let tp = shifted(h, &mut data);
            let tm = shifted(-h, &mut data);
            let scale = dtau.iter().fold(1.0_f64, |m, x| m.max(x.abs()));
            for i in 0..n {
                let fd = (tp[i] - tm[i]) / (2.0 * h);
                assert!(
                    (fd - dtau[i]).abs() < 1e-6 * scale,
                    "{} joint {i}: fd {fd} vs dual {}",
                    model.robot_name(),
                    dtau[i]
                );
            }
        }
    }
}

#[test]
fn inverse_kinematics_reaches_sampled_reachable_points() {
    let mut rng = StdRng::seed_from_u64(8);
    for model in chains() {
        let mut data = model.make_data();
        let mut reached = 0;
        let trials = 40;
        for _ in 0..trials {
            let goal_q = random_q(&model, &mut rng);
            let target = tip_position(&model, &mut data, &goal_q).unwrap();
            let initial = random_q(&model, &mut rng);
            let preferred = random_q(&model, &mut rng);
            let options = IkOptions::new(initial).with_preferred(preferred);
            let sol = inverse_kinematics(&model, &mut data, &target, &options).unwrap();
            assert!(model.posture_within_limits(&sol.q));
            let p = tip_position(&model, &mut data, &sol.q).unwrap();
            assert!(((p - target).norm() - sol.residual).abs() < 1e-12);
            if sol.residual < 1e-6 {
                assert!(sol.converged);
                reached += 1;
            }
        }
        // a random start can end in a local minimum against a joint limit that the restarts do not
        // always leave (the seeded sweep misses at most one of 40 per chain)
        assert!(
            reached >= trials - 1,
            "{}: {reached}/{trials}",
            model.robot_name()
        );
    }
}

#[test]
fn inverse_kinematics_from_a_nearby_start_always_converges() {
    let mut rng = StdRng::seed_from_u64(9);
    for model in chains() {
        let mut data = model.make_data();
        for _ in 0..20 {
            let goal_q = random_q(&model, &mut rng);
            let target = tip_position(&model, &mut data, &goal_q).unwrap();
            let mut initial: Vec<f64> = goal_q
                .iter()
                .map(|x| x + rng.random_range(-0.2..0.2))
                .collect();
            model.clamp_to_limits(&mut initial);
            let sol =
                inverse_kinematics(&model, &mut data, &target, &IkOptions::new(initial)).unwrap();
            assert!(
                sol.converged && sol.residual < 1e-6,
                "{}: residual {}",
                model.robot_name(),
                sol.residual
            );
        }
    }
}

#[test]
fn inverse_kinematics_of_an_unreachable_target_returns_the_closest_posture() {
    let model = RobotModel::default_robot();
    let mut data = model.make_data();
    // 3 m ahead of the shoulder is far outside the ~0.6 m arm
    let target = Vector3::new(3.0, -0.15, 0.33);
    let sol =
        inverse_kinematics(&model, &mut data, &target, &IkOptions::new(vec![0.0; 7])).unwrap();
    assert!(!sol.converged);
    assert!(model.posture_within_limits(&sol.q));
    let p = tip_position(&model, &mut data, &sol.q).unwrap();
    assert!(((p - target).norm() - sol.residual).abs() < 1e-12);
    // the closest reachable point is the stretched arm pointing at the target from the shoulder,
    // which the waist yaw swings about z: the residual is at least min over the yaw range of
    // |target − shoulder(yaw)| − arm length, and not much more
    let arm = 0.24 + 0.225 + 0.1515;
    let lower_bound = (0..=1000)
        .map(|k| {
            let yaw = -0.785 + 1.57 * k as f64 / 1000.0;
            let shoulder = Vector3::new(0.15 * yaw.sin(), -0.15 * yaw.cos(), 0.33);
            (target - shoulder).norm() - arm
        })
        .fold(f64::INFINITY, f64::min);
    assert!(sol.residual >= lower_bound - 1e-9);
    assert!(
        sol.residual < lower_bound + 1e-3,
        "residual {} vs {lower_bound}",
        sol.residual
    );
}

#[test]
fn inverse_kinematics_keeps_locked_joints_at_their_initial_value() {
    let mut rng = StdRng::seed_from_u64(10);
    let model = RobotModel::default_robot();
    let mut data = model.make_data();
    let mut reached = 0;
    for _ in 0..20 {
        let goal_q = random_q(&model, &mut rng);
        let target = tip_position(&model, &mut data, &goal_q).unwrap();
        // the waist (joint 0) is locked where the goal has it, so the target stays reachable
        let mut initial = random_q(&model, &mut rng);
        initial[0] = goal_q[0];
        let mut options = IkOptions::new(initial).with_preferred(random_q(&model, &mut rng));
        options.locked = vec![false; model.nv()];
        options.locked[0] = true;
        let sol = inverse_kinematics(&model, &mut data, &target, &options).unwrap();
        // exactly, through every step and restart
        assert_eq!(sol.q[0], goal_q[0]);
        if sol.converged {
            reached += 1;
        }
    }
    assert!(reached >= 19, "{reached}/20");
    // a mask of the wrong length is an error naming it
    let mut options = IkOptions::new(vec![0.0; 7]);
    options.locked = vec![true; 3];
    let err =
        inverse_kinematics(&model, &mut data, &Vector3::new(0.3, -0.2, 0.2), &options).unwrap_err();
    assert!(err.to_string().contains("locked"), "{err}");
}
