//! Retargeting on the real shipped trials (all 180 right-arm reaches) and on synthetic ones whose
//! answer is known.

use std::path::Path;
use std::sync::OnceLock;

use evomotion::demos::{
    ArmMapping, Dataset, Demonstration, GLITCH_FACTOR, RetargetConfig, Retargeted, Retargeter,
    TrialFrames, demonstrations, glitches, largest_second_difference, retarget_trial,
    select_typical,
};
use evomotion::motion::GRID_SAMPLES;
use evomotion::robot::{RobotModel, forward_kinematics, frame_position};
use nalgebra::Vector3;

const DATA: &str = "data/human-reaching/ue-adl-database";

fn model() -> &'static RobotModel {
    static MODEL: OnceLock<RobotModel> = OnceLock::new();
    MODEL.get_or_init(|| {
        RobotModel::from_urdf_file(
            Path::new("robots/mahru_like_arm.urdf"),
            "base_link",
            "r_fingertip",
        )
        .expect("the default robot loads")
    })
}

/// Every right-arm trial, retargeted once for all tests of this binary.
fn all() -> &'static Vec<(Retargeted, Demonstration)> {
    static ALL: OnceLock<Vec<(Retargeted, Demonstration)>> = OnceLock::new();
    ALL.get_or_init(|| {
        let data = Dataset::load(Path::new(DATA)).expect("shipped data load");
        let mut r = Retargeter::new(
            model(),
            RetargetConfig::for_profile(&evomotion::robot::RobotProfile::default_robot()),
        )
        .expect("retargeter");
        data.trials()
            .iter()
            .map(|t| retarget_trial(&data, t, &mut r).expect("trial retargets"))
            .collect()
    })
}

#[test]
fn all_180_right_arm_trials_are_shipped_and_parse() {
    let data = Dataset::load(Path::new(DATA)).expect("shipped data load");
    assert_eq!(data.trials().len(), 180);
    for t in data.trials() {
        let f = data.frames(t).expect("frames parse");
        assert_eq!(f.len(), t.n_frames);
        assert!((f.duration() - t.duration).abs() < 1e-9, "{}", t.name);
        // the index target is the last fingertip frame
        assert!(
            (f.fingertip[f.len() - 1] - t.target_body).norm() < 1e-4,
            "{}",
            t.name
        );
    }
    assert!(Path::new(DATA).join("LICENSE").is_file());
    assert!(Path::new(DATA).join("PROVENANCE.md").is_file());
}

/// The fingertip ends within 5 mm of the scaled human target on every reachable reach (reachable:
/// a fingertip-only IK of the robot gets within 1 mm, `REACH_TOLERANCE`).
#[test]
fn the_fingertip_ends_within_5_mm_of_the_scaled_target_on_every_reachable_reach() {
    let mut unreachable = Vec::new();
    let mut worst: f64 = 0.0;
    for (_, d) in all() {
        if !d.reachable {
            unreachable.push(d.trial.clone());
            continue;
        }
        worst = worst.max(d.residuals.final_fingertip_mm);
        assert!(
            d.residuals.final_fingertip_mm <= 5.0,
            "{}: final fingertip {} mm",
            d.trial,
            d.residuals.final_fingertip_mm
        );
    }
    println!(
        "final fingertip: worst {worst:.2} mm over reachable trials; {} unreachable: {unreachable:?}",
        unreachable.len()
    );
}

/// Bounds on the elbow and wrist residuals. The scaled human segments do not match the robot's (the
/// subjects' modelled upper arm is 1.2× their forearm, the robot's 1.07×), so the elbow cannot sit
/// where the scaled human elbow is: bounded, not small. Bounds: per-trial mean elbow ≤ 55 mm and
/// every frame ≤ 70 mm; per-trial mean wrist ≤ 50 mm and every frame ≤ 80 mm; over all trials the
/// mean elbow ≤ 35 mm and the mean wrist ≤ 25 mm; the fingertip per frame ≤ 20 mm (it lags where the
/// velocity limits bind) with a mean ≤ 2 mm.
#[test]
fn elbow_wrist_and_fingertip_residuals_are_bounded() {
    let (mut elbow, mut wrist, mut tip) = (0.0, 0.0, 0.0);
    for (_, d) in all() {
        let r = &d.residuals;
        assert!(
            r.elbow.mean_mm <= 55.0 && r.elbow.max_mm <= 70.0,
            "{}: elbow {:?}",
            d.trial,
            r.elbow
        );
        assert!(
            r.wrist.mean_mm <= 50.0 && r.wrist.max_mm <= 80.0,
            "{}: wrist {:?}",
            d.trial,
            r.wrist
        );
        assert!(
            r.fingertip.max_mm <= 20.0,
            "{}: fingertip {:?}",
            d.trial,
            r.fingertip
        );
        elbow += r.elbow.mean_mm;
        wrist += r.wrist.mean_mm;
        tip += r.fingertip.mean_mm;
    }
    let n = all().len() as f64;
    println!(
        "mean over trials: elbow {:.1} mm, wrist {:.1} mm, fingertip {:.2} mm",
        elbow / n,
        wrist / n,
        tip / n
    );
    assert!(elbow / n <= 35.0 && wrist / n <= 25.0 && tip / n <= 2.0);
}

/// Every frame and every grid sample lies within the joint limits, and the waist stays at zero.
#[test]
fn joint_paths_stay_within_limits_and_the_waist_is_still() {
    let m = model();
    let (lo, hi) = (m.lower_limits(), m.upper_limits());
    let waist = m
        .joint_names()
        .iter()
        .position(|n| n == "waist_yaw")
        .expect("waist joint");
    for (r, d) in all() {
        for k in 0..r.postures.nrows() {
            for j in 0..m.nv() {
                let q = r.postures[(k, j)];
                assert!(
                    q >= lo[j] && q <= hi[j],
                    "{} frame {k} joint {j}: {q}",
                    d.trial
                );
            }
            assert_eq!(r.postures[(k, waist)], 0.0);
        }
        assert_eq!(d.samples.nrows(), GRID_SAMPLES);
        for k in 0..GRID_SAMPLES {
            for j in 0..m.nv() {
                let q = d.samples[(k, j)];
                assert!(
                    q >= lo[j] && q <= hi[j],
                    "{} sample {k} joint {j}: {q}",
                    d.trial
                );
            }
        }
    }
}

/// No joint moves more between two 100 Hz frames than its velocity limit allows in 10 ms: at most
/// 0.05 rad per 10 ms (the fastest joints, the wrist, 5 rad/s; shoulder 0.03, elbow 0.04).
#[test]
fn no_frame_to_frame_jump_exceeds_the_velocity_limit() {
    let m = model();
    let mut worst: f64 = 0.0;
    for (r, d) in all() {
        for k in 1..r.len() {
            let dt = r.times[k] - r.times[k - 1];
            for j in 0..m.nv() {
                let step = (r.postures[(k, j)] - r.postures[(k - 1, j)]).abs();
                assert!(
                    step <= m.velocity_limits()[j] * dt + 1e-12,
                    "{} frame {k} joint {j}: {step} rad in {dt} s",
                    d.trial
                );
            }
        }
        worst = worst.max(d.max_joint_step);
    }
    println!("largest frame-to-frame joint step: {worst:.4} rad per 10 ms");
    assert!(worst <= 0.05 + 1e-9);
}

/// The condition is exactly where the primitive's grid samples end (forward kinematics of the last
/// sample), and the grid's first and last samples are the first and last frames.
#[test]
fn the_condition_is_the_fingertip_of_the_last_grid_sample() {
    let m = model();
    let mut data = m.make_data();
    for (r, d) in all() {
        let last: Vec<f64> = d.samples.row(GRID_SAMPLES - 1).iter().copied().collect();
        forward_kinematics(m, &mut data, &last).expect("fk");
        let tip = frame_position(m, &data, m.tip_frame());
        assert!(
            (tip - Vector3::from(d.condition)).norm() < 1e-9,
            "{}",
            d.trial
        );
        for j in 0..m.nv() {
            assert!((d.samples[(0, j)] - r.postures[(0, j)]).abs() < 1e-12);
        }
        assert!((d.duration - r.times[r.len() - 1]).abs() < 1e-12);
    }
}

#[test]
fn one_typical_repetition_per_subject_and_task_gives_36_primitives() {
    let demos: Vec<Demonstration> = all().iter().map(|(_, d)| d.clone()).collect();
    let chosen = select_typical(&demos);
    assert_eq!(chosen.len(), 36);
    let glitched: Vec<&str> = glitches(&demos).iter().map(|d| d.trial.as_str()).collect();
    // the frame-by-frame IK leaves a glitch in the shipped data (ADL009 across, repetition 4,
    // jumps by ~0.1 rad between knots); the whole-trial refinement removes it, so none is left
    assert!(glitched.is_empty(), "{glitched:?}");
    let mut roughness_all: Vec<f64> = demos
        .iter()
        .map(|d| largest_second_difference(&d.samples))
        .collect();
    roughness_all.sort_by(f64::total_cmp);
    let median = roughness_all[roughness_all.len() / 2];
    // each chosen one is no glitch and the medoid of its group's other non-glitch targets
    for c in &chosen {
        assert!(!glitched.contains(&c.trial.as_str()), "{}", c.trial);
        assert!(largest_second_difference(&c.samples) <= GLITCH_FACTOR * median);
        let group: Vec<&Demonstration> = demos
            .iter()
            .filter(|d| d.subject == c.subject && d.task == c.task)
            .filter(|d| !glitched.contains(&d.trial.as_str()))
            .collect();
        let spread = |a: &Demonstration| -> f64 {
            group
                .iter()
                .map(|o| (Vector3::from(o.target) - Vector3::from(a.target)).norm())
                .sum()
        };
        for o in &group {
            assert!(spread(c) <= spread(o) + 1e-12, "{} vs {}", c.trial, o.trial);
        }
    }
}

/// Targets made by forward kinematics of a smooth robot motion are consistent, so retargeting them
/// (through the body-frame mapping at scale 1) must reproduce them: exactly without the smoothing
/// term, and within 1 mm with it (its pull toward the previous frame makes the posture lag by about
/// μ²/(w²ℓ²) of a frame's motion in the directions only the elbow and wrist decide).
#[test]
fn consistent_targets_are_tracked_exactly() {
    for (smoothing, bound) in [
        (0.0, 1e-6),
        (
            RetargetConfig::for_profile(&evomotion::robot::RobotProfile::default_robot()).smoothing,
            1e-3,
        ),
    ] {
        // the IK alone: no marker or joint filter (they smooth the targets on purpose)
        let config = RetargetConfig {
            smoothing,
            lowpass_hz: None,
            trial_ik: None,
            ..RetargetConfig::for_profile(&evomotion::robot::RobotProfile::default_robot())
        };
        let worst = track_consistent_targets(config);
        assert!(
            worst < bound,
            "smoothing {smoothing}: worst residual {worst} m on consistent targets"
        );
    }
}

fn track_consistent_targets(config: RetargetConfig) -> f64 {
    let m = model();
    let mut r = Retargeter::new(m, config).expect("retargeter");
    let shoulder_body = Vector3::new(0.19, 0.0, -0.01);
    let mapping = ArmMapping::new(r.shoulder_wrist(), r.shoulder_wrist(), r.shoulder_base())
        .expect("mapping");
    let mut data = m.make_data();
    let n = 120;
    let mut frames = TrialFrames {
        times: Vec::new(),
        fingertip: Vec::new(),
        wrist: Vec::new(),
        elbow: Vec::new(),
        shoulder: Vec::new(),
    };
    let elbow = m.frame("r_elbow_link").expect("elbow frame");
    let wrist = m.frame("r_hand").expect("wrist frame");
    for k in 0..n {
        let s = k as f64 / (n - 1) as f64;
        let blend = s * s * (3.0 - 2.0 * s);
        // from a hand-on-table posture to a forward reach, all joints within limits
        let q = [
            0.0,
            0.1 + 0.9 * blend,
            0.15 - 0.05 * blend,
            -0.2 + 0.3 * blend,
            1.6 - 1.2 * blend,
            0.4 - 0.2 * blend,
            0.3 + 0.1 * blend,
        ];
        forward_kinematics(m, &mut data, &q).expect("fk");
        frames.times.push(k as f64 * 0.01);
        frames.shoulder.push(shoulder_body);
        for (frame, out) in [
            (elbow, &mut frames.elbow),
            (wrist, &mut frames.wrist),
            (m.tip_frame(), &mut frames.fingertip),
        ] {
            out.push(mapping.unmap(&frame_position(m, &data, frame), &shoulder_body));
        }
    }
    let data_dir = Dataset::load(Path::new(DATA)).expect("data");
    let mut trial = data_dir.trials()[0].clone();
    trial.n_frames = n;
    let out = r
        .retarget(&trial, &frames, r.shoulder_wrist())
        .expect("retargets");
    out.residuals()
        .iter()
        .flat_map(|d| d.iter().copied())
        .fold(0.0, f64::max)
}

/// A target beyond reach gets the closest posture: for a point straight ahead at shoulder height,
/// 2 m away, the best the arm can do is to point at it, leaving (distance − arm reach).
#[test]
fn a_target_beyond_reach_gets_the_closest_posture() {
    let m = model();
    let mut r = Retargeter::new(
        m,
        RetargetConfig::for_profile(&evomotion::robot::RobotProfile::default_robot()),
    )
    .expect("retargeter");
    let shoulder = r.shoulder_base();
    let target = shoulder + Vector3::new(2.0, 0.0, 0.0);
    let start = evomotion::demos::start_posture(m, &r.config().rest, r.held());
    let (q, miss) = r.reach_fingertip(&target, &start).expect("solve");
    // arm reach: shoulder to fingertip with every joint straight (the zero posture)
    let mut data = m.make_data();
    forward_kinematics(m, &mut data, &vec![0.0; m.nv()]).expect("fk");
    let reach = (frame_position(m, &data, m.tip_frame()) - shoulder).norm();
    assert!(
        (miss - (2.0 - reach)).abs() < 1e-3,
        "miss {miss}, expected {}",
        2.0 - reach
    );
    assert!(m.posture_within_limits(&q));
    let (reachable, _) = r.reachable(&target, &q).expect("reachable check");
    assert!(!reachable);
}

#[test]
fn demonstrations_cover_every_right_arm_trial() {
    let data = Dataset::load(Path::new(DATA)).expect("data");
    let mut r = Retargeter::new(
        model(),
        RetargetConfig::for_profile(&evomotion::robot::RobotProfile::default_robot()),
    )
    .expect("retargeter");
    let d = demonstrations(&data, &mut r).expect("all retarget");
    assert_eq!(d.len(), 180);
    assert!(d.iter().all(|x| x.scale > 0.7 && x.scale < 1.0));
}
