//! Leave-one-subject-out evaluation on the synthetic snapshot (six synthetic "subjects").

use crate::generate_common;

use evomotion::database::{Primitive, StructureSpec};
use evomotion::motion::{GRID_SAMPLES, Interpolant};
use evomotion::quality::{
    fingertip_path_distance, leave_one_subject_out, min_jerk_samples, subject_of, with_structure,
};

#[test]
fn loso_holds_out_every_subject_and_compares_against_both_references() {
    let snapshot = generate_common::synthetic_snapshot("general:6");
    let spec: StructureSpec = "general:6".parse().expect("spec");
    let mut folds = Vec::new();
    let report = leave_one_subject_out(
        snapshot.model(),
        snapshot.database(),
        "general:6",
        |subject, kept| {
            // no primitive of the held-out subject may be in its fold
            assert!(
                kept.iter()
                    .all(|p| subject_of(p).expect("subject") != subject)
            );
            folds.push((subject.to_owned(), kept.len()));
            with_structure(spec)(subject, kept)
        },
    )
    .expect("loso runs");
    assert_eq!(folds.len(), 6);
    assert!(folds.iter().all(|(_, n)| *n == 30), "{folds:?}");
    assert_eq!(report.cases.len() + report.failures.len(), 36);
    assert!(report.failures.is_empty(), "{:?}", report.failures);
    for case in &report.cases {
        assert!(case.reach_error <= 1e-3);
        assert!(case.rms_generated.is_finite() && case.rms_generated >= 0.0);
        assert!(case.torque_real > 0.0 && case.torque_generated > 0.0);
    }
    let all = report.summaries.last().expect("overall row");
    assert_eq!(all.subject, "all");
    assert_eq!(all.cases, 36);
    // the synthetic reaches are minimum-jerk plus PCA-learnable shape terms: the database
    // reproduces them better than a plain minimum-jerk interpolation does
    assert!(
        all.rms_generated < all.rms_min_jerk,
        "generated {} vs min-jerk {}",
        all.rms_generated,
        all.rms_min_jerk
    );
    assert!(report.markdown().contains("| all | 36 |"));
}

#[test]
fn min_jerk_samples_meet_their_boundary_conditions() {
    let q0 = [0.1, -0.2];
    let qf = [0.5, 0.3];
    let slope0 = [0.0, 0.4];
    let slope1 = [-0.2, 0.0];
    let samples = min_jerk_samples(&q0, &qf, &slope0, &slope1).expect("finite inputs");
    let last = GRID_SAMPLES - 1;
    for j in 0..2 {
        assert!((samples[(0, j)] - q0[j]).abs() < 1e-12);
        assert!((samples[(last, j)] - qf[j]).abs() < 1e-12);
        let d1 = Interpolant::grid().d1();
        let s0: f64 = (0..GRID_SAMPLES)
            .map(|k| d1[(0, k)] * samples[(k, j)])
            .sum();
        let s1: f64 = (0..GRID_SAMPLES)
            .map(|k| d1[(last, k)] * samples[(k, j)])
            .sum();
        assert!((s0 - slope0[j]).abs() < 1e-9, "slope0 {s0}");
        assert!((s1 - slope1[j]).abs() < 1e-9, "slope1 {s1}");
        // and it stays the quintic up to the spline's truncation error
        let s = 0.3_f64;
        let k = 30;
        let quintic = q0[j] * (1.0 - 10.0 * s.powi(3) + 15.0 * s.powi(4) - 6.0 * s.powi(5))
            + slope0[j] * (s - 6.0 * s.powi(3) + 8.0 * s.powi(4) - 3.0 * s.powi(5))
            + qf[j] * (10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5))
            + slope1[j] * (-4.0 * s.powi(3) + 7.0 * s.powi(4) - 3.0 * s.powi(5));
        assert!((samples[(k, j)] - quintic).abs() < 1e-5);
    }
}

#[test]
fn fingertip_path_distance_is_zero_for_identical_motions_and_the_tip_gap_for_fixed_postures() {
    let model = generate_common::default_model();
    let mut data = model.make_data();
    let rest = generate_common::rest_posture();
    let mut other = rest.clone();
    other[4] += 0.3;
    let a = nalgebra::DMatrix::from_fn(GRID_SAMPLES, 7, |_, j| rest[j]);
    let b = nalgebra::DMatrix::from_fn(GRID_SAMPLES, 7, |_, j| other[j]);
    assert_eq!(
        fingertip_path_distance(&model, &mut data, &a, &a).expect("fk"),
        0.0
    );
    let ta = evomotion::robot::tip_position(&model, &mut data, &rest).expect("fk");
    let tb = evomotion::robot::tip_position(&model, &mut data, &other).expect("fk");
    let gap = (ta - tb).norm();
    let d = fingertip_path_distance(&model, &mut data, &a, &b).expect("fk");
    assert!((d - gap).abs() < 1e-12 && gap > 0.01);
}

#[test]
fn evolved_primitives_keep_their_ancestors_subject_from_the_id() {
    use evomotion::database::Origin;
    use evomotion::quality::QualityError;
    let snapshot = generate_common::synthetic_snapshot("general:6");
    let first = &snapshot.database().primitives()[0];
    let evolved_as = |id: &str| {
        Primitive::new(
            id,
            first.condition(),
            first.trajectory().clone(),
            Origin::evolved(4),
            first.cost(),
        )
        .expect("primitive")
    };
    let with_human = |p: Primitive| {
        p.with_human(first.trajectory().samples().clone())
            .expect("human")
    };
    let evolved = with_human(evolved_as("ADL007_forward_R_3"));
    assert_eq!(subject_of(&evolved).expect("subject from id"), "ADL007");
    // without its real reach there is nothing to judge it against
    let evolved = evolved_as("ADL007_forward_R_3");
    assert!(matches!(
        subject_of(&evolved),
        Err(QualityError::NoSubject { primitive }) if primitive == "ADL007_forward_R_3"
    ));
    // an id without a subject prefix is no subject either
    let evolved = with_human(evolved_as("offspring"));
    assert!(subject_of(&evolved).is_err());
}

/// The first primitive's subject, that subject's primitives, and everyone else's.
fn split_first_subject(
    snapshot: &evomotion::snapshot::Snapshot,
) -> (
    String,
    Vec<evomotion::database::Primitive>,
    Vec<evomotion::database::Primitive>,
) {
    let primitives = snapshot.database().primitives();
    let subject = subject_of(&primitives[0]).expect("subject");
    let (new, seen) = primitives
        .iter()
        .cloned()
        .partition(|p| subject_of(p).expect("subject") == subject);
    (subject, new, seen)
}

#[test]
fn held_out_people_are_judged_exactly_as_their_loso_fold() {
    use evomotion::database::Database;
    use evomotion::quality::{QualityError, held_out_people};
    let snapshot = generate_common::synthetic_snapshot("general:6");
    let spec: StructureSpec = "general:6".parse().expect("spec");
    let (subject, new, seen) = split_first_subject(&snapshot);
    let database = Database::new(seen, spec).expect("database of the other people");
    let report = held_out_people(snapshot.model(), &database, "general:6", &new, false)
        .expect("held-out evaluation");
    // the database without that person is exactly LOSO's fold for them: same cases, same numbers
    let loso = leave_one_subject_out(
        snapshot.model(),
        snapshot.database(),
        "general:6",
        with_structure(spec),
    )
    .expect("loso runs");
    let fold: Vec<_> = loso.cases.iter().filter(|c| c.subject == subject).collect();
    assert_eq!(report.cases.len(), new.len());
    assert_eq!(report.cases.len(), fold.len());
    for (a, b) in report.cases.iter().zip(fold) {
        assert_eq!(a.primitive, b.primitive);
        assert_eq!(
            serde_json::to_value(a).expect("json"),
            serde_json::to_value(b).expect("json")
        );
    }
    let all = report.summaries.last().expect("overall row");
    assert_eq!((all.subject.as_str(), all.cases), ("all", new.len()));

    // people the database has seen are refused, by name, unless allowed
    let seen_error = held_out_people(
        snapshot.model(),
        snapshot.database(),
        "general:6",
        &new,
        false,
    )
    .expect_err("the whole database has seen them");
    assert!(
        matches!(&seen_error, QualityError::SubjectsSeen { subjects } if subjects == &vec![subject.clone()])
    );
    assert!(seen_error.to_string().contains("--allow-seen"));
    let allowed = held_out_people(
        snapshot.model(),
        snapshot.database(),
        "general:6",
        &new,
        true,
    )
    .expect("allowed");
    assert_eq!(allowed.cases.len() + allowed.failures.len(), new.len());
    assert!(matches!(
        held_out_people(snapshot.model(), &database, "general:6", &[], false),
        Err(QualityError::NoReaches)
    ));
}

#[test]
fn quality_holdout_cli_prints_the_library_report() {
    use evomotion::database::Database;
    use evomotion::quality::held_out_people;
    use evomotion::snapshot::Snapshot;
    let dir = tempfile::tempdir().expect("temp dir");
    let snapshot = generate_common::synthetic_snapshot("general:6");
    let spec: StructureSpec = "general:6".parse().expect("spec");
    let (subject, new, seen) = split_first_subject(&snapshot);
    let save = |name: &str, primitives: Vec<_>| {
        let database = Database::new(primitives, spec).expect("database");
        let built = Snapshot::build(
            Some(name.to_owned()),
            None,
            format!("{name} (quality holdout test)"),
            snapshot.model().urdf().to_string(),
            "base_link",
            "r_fingertip",
            database,
            None,
        )
        .expect("snapshot builds");
        let path = dir.path().join(format!("{name}.json"));
        built.save_atomic(&path).expect("save");
        (path, built)
    };
    let (db_path, db) = save("seen", seen);
    let (reaches_path, _) = save("new", new.clone());
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_evomotion"))
        .args(["quality", "holdout", "--snapshot"])
        .arg(&db_path)
        .arg("--reaches")
        .arg(&reaches_path)
        .arg("--markdown")
        .output()
        .expect("run evomotion");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let expected = held_out_people(db.model(), db.database(), "general:6", &new, false)
        .expect("library report")
        .markdown();
    assert_eq!(
        String::from_utf8(output.stdout).expect("utf-8").trim_end(),
        expected.trim_end()
    );

    // reaches of people the snapshot has seen: a clear refusal, non-zero exit
    let refused = std::process::Command::new(env!("CARGO_BIN_EXE_evomotion"))
        .args(["quality", "holdout", "--snapshot"])
        .arg(&reaches_path)
        .arg("--reaches")
        .arg(&reaches_path)
        .output()
        .expect("run evomotion");
    assert!(!refused.status.success());
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(
        stderr.contains("also in the database") && stderr.contains(&subject),
        "{stderr}"
    );
}

// ---- the hand-path measure, roughness, the other person, and the peer round trip ----

use evomotion::quality::paths::{
    chord_removed, chord_removed_rms, fingertip_chord_distance, fingertip_path, roughness,
};
use evomotion::quality::peers::{
    CASES_FORMAT, CaseExport, PEER_FORMAT, PeerError, PeerFile, PeerTrajectory,
};
use nalgebra::{DMatrix, Vector3};

/// A curved path on the 101 knots (no straight segment anywhere).
fn curved_path() -> Vec<Vector3<f64>> {
    (0..GRID_SAMPLES)
        .map(|k| {
            let s = k as f64 / (GRID_SAMPLES - 1) as f64;
            Vector3::new(0.3 + 0.2 * s, 0.1 * (3.0 * s).sin(), 0.05 * s * s)
        })
        .collect()
}

#[test]
fn chord_removed_distance_of_a_path_and_itself_plus_a_chord_is_zero() {
    let a = curved_path();
    // the same path moved and sheared by a straight line from start to end: only the chord differs
    let b: Vec<Vector3<f64>> = a
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let s = k as f64 / (GRID_SAMPLES - 1) as f64;
            p + Vector3::new(0.1, -0.2, 0.3) + s * Vector3::new(-0.05, 0.4, 0.02)
        })
        .collect();
    assert!(chord_removed_rms(&a, &a) == 0.0);
    assert!(
        chord_removed_rms(&a, &b) < 1e-15,
        "{}",
        chord_removed_rms(&a, &b)
    );
    // the chord-removed path starts and ends at zero
    let c = chord_removed(&a);
    assert!(c[0].norm() < 1e-15 && c[GRID_SAMPLES - 1].norm() < 1e-15);
}

#[test]
fn chord_removed_distance_of_a_known_bump_is_its_rms() {
    // b = a + h sin(πs) e plus any chord: the distance is h √(mean_k sin²(π k/100)) = h √(50/101)
    let a = curved_path();
    let h = 0.02;
    let direction = Vector3::new(1.0, 2.0, -2.0) / 3.0;
    let b: Vec<Vector3<f64>> = a
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let s = k as f64 / (GRID_SAMPLES - 1) as f64;
            p + h * (std::f64::consts::PI * s).sin() * direction + s * Vector3::new(0.0, 0.1, 0.0)
        })
        .collect();
    let expected = h * (50.0_f64 / 101.0).sqrt();
    let d = chord_removed_rms(&a, &b);
    assert!((d - expected).abs() < 1e-12, "{d} vs {expected}");
    // a constant offset is a chord too (p(0) and p(1) move with it): no distance
    let shifted: Vec<Vector3<f64>> = a.iter().map(|p| p + Vector3::new(0.0, 0.0, 0.5)).collect();
    assert!(chord_removed_rms(&a, &shifted) < 1e-15);
}

#[test]
fn fingertip_chord_distance_follows_the_robot_and_is_zero_for_one_motion() {
    let model = generate_common::default_model();
    let mut data = model.make_data();
    let rest = generate_common::rest_posture();
    let mut bent = rest.clone();
    bent[3] += 0.4;
    // a: rest to bent by minimum jerk; b: the same with the elbow bowing out in the middle
    let qa = min_jerk_samples(&rest, &bent, &[0.0; 7], &[0.0; 7]).expect("quintic");
    let mut qb = qa.clone();
    for k in 0..GRID_SAMPLES {
        let s = k as f64 / (GRID_SAMPLES - 1) as f64;
        qb[(k, 2)] += 0.2 * (std::f64::consts::PI * s).sin();
    }
    assert_eq!(
        fingertip_chord_distance(&model, &mut data, &qa, &qa).expect("fk"),
        0.0
    );
    let d = fingertip_chord_distance(&model, &mut data, &qa, &qb).expect("fk");
    // by hand: same ends, so the chords agree and it is the RMS of the tip gaps
    let pa = fingertip_path(&model, &mut data, &qa).expect("fk");
    let pb = fingertip_path(&model, &mut data, &qb).expect("fk");
    let by_hand = (pa
        .iter()
        .zip(&pb)
        .map(|(x, y)| (x - y).norm_squared())
        .sum::<f64>()
        / GRID_SAMPLES as f64)
        .sqrt();
    assert!((d - by_hand).abs() < 1e-12 && d > 0.005, "{d} vs {by_hand}");
}

#[test]
fn roughness_is_zero_for_constant_acceleration_and_two_sin_pi_f_over_fs_for_a_sine() {
    use evomotion::motion::acceleration_roughness;
    let constant: Vec<f64> = (0..101).flat_map(|_| [2.0, -0.5]).collect();
    assert_eq!(acceleration_roughness(&constant, 2), 0.0);
    let w = 2.0 * std::f64::consts::PI;
    let sine: Vec<f64> = (0..=200)
        .map(|k| -w * w * (w * k as f64 / 100.0).sin())
        .collect();
    let r = acceleration_roughness(&sine, 1);
    let exact = 2.0 * (std::f64::consts::PI / 100.0).sin();
    assert!((r - exact).abs() < 1e-3, "{r} vs {exact}");
    // white-noise-like alternation is rough: a_k = (-1)^k gives 2
    let alternating: Vec<f64> = (0..100)
        .map(|k| if k % 2 == 0 { 1.0 } else { -1.0 })
        .collect();
    assert!((acceleration_roughness(&alternating, 1) - 2.0).abs() < 0.02);
    // a 1 s quintic through the shared spline, at 100 Hz: smooth
    let q = min_jerk_samples(&[0.0], &[1.0], &[0.0], &[0.0]).expect("quintic");
    let t = evomotion::motion::Trajectory::new(1.0, q).expect("trajectory");
    let smooth = roughness(&t).expect("resample");
    assert!(smooth > 0.0 && smooth < 0.1, "{smooth}");
}

#[test]
fn task_is_the_id_without_subject_and_trial() {
    use evomotion::quality::task_of;
    assert_eq!(task_of("ADL001_drink_reach_R_3"), Some("drink_reach_R"));
    assert_eq!(task_of("ADL009_across_R_4"), Some("across_R"));
    assert_eq!(task_of("syn-00"), None);
    assert_eq!(task_of("ADL001_forward"), None);
    assert_eq!(task_of("ADL001_forward_R_x"), None);
}

/// The synthetic snapshot with trial-style ids (`SYN03_grid_R_9`), so every reach has a task.
fn synthetic_with_tasks() -> evomotion::snapshot::Snapshot {
    use evomotion::database::{Database, Origin};
    let snapshot = generate_common::synthetic_snapshot("general:6");
    let primitives: Vec<_> = snapshot
        .database()
        .primitives()
        .iter()
        .map(|p| match p.origin() {
            Origin::Human { source } => Primitive::new(
                source.trim_end_matches(".csv"),
                p.condition(),
                p.trajectory().clone(),
                p.origin().clone(),
                p.cost(),
            )
            .expect("primitive"),
            Origin::Evolved { .. } => p.clone(),
        })
        .collect();
    let database = Database::new(primitives, *snapshot.database().spec()).expect("database");
    snapshot
        .derive(
            Some("synthetic-tasks".to_owned()),
            "the synthetic reaches with trial-style ids".to_owned(),
            database,
            None,
        )
        .expect("snapshot")
}

#[test]
fn another_person_is_the_nearest_target_of_the_same_task_in_the_fold() {
    let snapshot = synthetic_with_tasks();
    let spec: StructureSpec = "general:6".parse().expect("spec");
    let report = leave_one_subject_out(
        snapshot.model(),
        snapshot.database(),
        "general:6",
        with_structure(spec),
    )
    .expect("loso runs");
    let mut data = snapshot.model().make_data();
    let primitives = snapshot.database().primitives();
    let by_id = |id: &str| primitives.iter().find(|p| p.id() == id).expect("primitive");
    for case in &report.cases {
        let other = by_id(
            case.other_person
                .as_deref()
                .expect("every reach has a task"),
        );
        let other_subject = subject_of(other).expect("subject");
        assert_ne!(other_subject, case.subject);
        // nearest by brute force over the other subjects' primitives
        let d = |p: &evomotion::database::Primitive| {
            (0..3)
                .map(|i| (p.condition()[i] - case.target[i]).powi(2))
                .sum::<f64>()
        };
        let nearest = primitives
            .iter()
            .filter(|p| subject_of(p).expect("subject") != case.subject)
            .map(d)
            .fold(f64::INFINITY, f64::min);
        assert_eq!(d(other), nearest);
        let expected = fingertip_chord_distance(
            snapshot.model(),
            &mut data,
            other.trajectory().samples(),
            by_id(&case.primitive).trajectory().samples(),
        )
        .expect("fk");
        assert!((case.chord_other_person.expect("distance") - expected).abs() < 1e-12);
    }
    let all = report.summaries.last().expect("overall row");
    assert_eq!(all.other_person_cases, report.cases.len());
    assert!(report.markdown().contains("another person, same task"));
}

/// A peer that answers every exported case by a quintic between its q0 and qf at rest.
fn quintic_peer(export: &CaseExport) -> PeerFile {
    let trajectories = export
        .cases
        .iter()
        .map(|c| {
            let nv = c.q0.len();
            let q =
                min_jerk_samples(&c.q0, &c.qf, &vec![0.0; nv], &vec![0.0; nv]).expect("quintic");
            PeerTrajectory {
                subject: c.subject.clone(),
                primitive: c.primitive.clone(),
                samples: (0..GRID_SAMPLES)
                    .map(|k| (0..nv).map(|j| q[(k, j)]).collect())
                    .collect(),
            }
        })
        .collect();
    PeerFile {
        format: PEER_FORMAT.to_owned(),
        method: "quintic at rest (test)".to_owned(),
        trajectories,
    }
}

#[test]
fn case_export_and_peer_answers_round_trip_and_are_measured_like_the_generated_motion() {
    use evomotion::database::torque_cost;
    use evomotion::quality::QualityError;
    let snapshot = synthetic_with_tasks();
    let spec: StructureSpec = "general:6".parse().expect("spec");
    let mut report = leave_one_subject_out(
        snapshot.model(),
        snapshot.database(),
        "general:6",
        with_structure(spec),
    )
    .expect("loso runs");
    let export = report.case_export(snapshot.model());
    // the export survives JSON, and says what each fold trained on
    let text = serde_json::to_string(&export).expect("json");
    let back: CaseExport = serde_json::from_str(&text).expect("parse");
    assert_eq!(back, export);
    assert_eq!(export.format, CASES_FORMAT);
    assert_eq!(export.cases.len(), report.cases.len());
    assert_eq!(export.primitives.len(), 36);
    let primitives = snapshot.database().primitives();
    let mut data = snapshot.model().make_data();
    for (case, input) in report.cases.iter().zip(&export.cases) {
        assert_eq!(
            (&case.subject, &case.primitive),
            (&input.subject, &input.primitive)
        );
        assert_eq!(input.training.len(), 30);
        assert!(
            input
                .training
                .iter()
                .all(|id| !id.starts_with(&input.subject))
        );
        let held = primitives
            .iter()
            .find(|p| p.id() == input.primitive)
            .expect("held");
        assert_eq!(
            input.q0,
            held.trajectory()
                .samples()
                .row(0)
                .iter()
                .copied()
                .collect::<Vec<_>>()
        );
        let tip =
            evomotion::robot::tip_position(snapshot.model(), &mut data, &input.qf).expect("fk");
        let target = Vector3::from(input.target);
        assert!((tip - target).norm() < 1e-3);
    }
    let some = &export.primitives[0];
    let original = primitives
        .iter()
        .find(|p| p.id() == some.id)
        .expect("primitive");
    assert_eq!(
        some.samples[17][2],
        original.trajectory().samples()[(17, 2)]
    );

    // a peer's answers come back measured with the generated motion's measures
    let peer = quintic_peer(&export);
    let peer: PeerFile =
        serde_json::from_str(&serde_json::to_string(&peer).expect("json")).expect("parse");
    report
        .add_peer(snapshot.model(), "rest-quintic", &peer)
        .expect("peer fits");
    for (case, answer) in report.cases.iter().zip(&peer.trajectories) {
        let m = &case.peers["rest-quintic"];
        let q = DMatrix::from_fn(GRID_SAMPLES, 7, |k, j| answer.samples[k][j]);
        let real = &primitives
            .iter()
            .find(|p| p.id() == case.primitive)
            .expect("real")
            .trajectory();
        assert!((m.rms - evomotion::motion::rms_joint_distance(&q, real.samples())).abs() < 1e-15);
        let chord =
            fingertip_chord_distance(snapshot.model(), &mut data, &q, real.samples()).expect("fk");
        assert!((m.chord - chord).abs() < 1e-15);
        let t = evomotion::motion::Trajectory::new(case.duration, q).expect("trajectory");
        assert!(
            (m.torque - torque_cost(snapshot.model(), &mut data, &t).expect("rnea")).abs() < 1e-12
        );
        assert!((m.roughness - roughness(&t).expect("resample")).abs() < 1e-15);
    }
    let all = report.summaries.last().expect("overall row");
    let mean_chord = report
        .cases
        .iter()
        .map(|c| c.peers["rest-quintic"].chord)
        .sum::<f64>()
        / report.cases.len() as f64;
    assert!((all.peers["rest-quintic"].chord - mean_chord).abs() < 1e-15);
    let table = report.markdown();
    assert!(table.contains("| rest-quintic |"), "{table}");
    assert!(
        serde_json::to_value(&report).expect("json")["peers"]["rest-quintic"]
            == "quintic at rest (test)"
    );

    // answers that do not fit are refused by name, and the report stays as it was
    let mut missing = quintic_peer(&export);
    let dropped = missing.trajectories.pop().expect("one");
    let err = report
        .add_peer(snapshot.model(), "short", &missing)
        .expect_err("one missing");
    assert!(
        matches!(err, QualityError::Peer(PeerError::Missing { ref primitive, .. }) if *primitive == dropped.primitive)
    );
    let mut moved = quintic_peer(&export);
    moved.trajectories[3].samples[100][4] += 0.01;
    let err = report
        .add_peer(snapshot.model(), "moved", &moved)
        .expect_err("wrong end");
    assert!(
        matches!(
            err,
            QualityError::Peer(PeerError::Ends { which: "ends", .. })
        ),
        "{err}"
    );
    let mut short = quintic_peer(&export);
    short.trajectories[0].samples.pop();
    assert!(matches!(
        report.add_peer(snapshot.model(), "rows", &short),
        Err(QualityError::Peer(PeerError::Shape { rows: 100, .. }))
    ));
    let mut other_format = quintic_peer(&export);
    other_format.format = "something/2".to_owned();
    assert!(matches!(
        report.add_peer(snapshot.model(), "format", &other_format),
        Err(QualityError::Peer(PeerError::Format { .. }))
    ));
    assert!(matches!(
        report.add_peer(snapshot.model(), "rest-quintic", &peer),
        Err(QualityError::Peer(PeerError::Name { .. }))
    ));
    assert_eq!(report.peers.len(), 1);
    assert!(report.cases.iter().all(|c| c.peers.len() == 1));
}

#[test]
fn quality_cli_writes_cases_and_reads_a_peer_back() {
    use evomotion::database::Database;
    use evomotion::snapshot::Snapshot;
    let dir = tempfile::tempdir().expect("temp dir");
    let snapshot = synthetic_with_tasks();
    let spec: StructureSpec = "general:6".parse().expect("spec");
    let (_, new, seen) = split_first_subject(&snapshot);
    let save = |name: &str, primitives: Vec<_>| {
        let built = Snapshot::build(
            Some(name.to_owned()),
            None,
            format!("{name} (quality peer test)"),
            snapshot.model().urdf().to_string(),
            "base_link",
            "r_fingertip",
            Database::new(primitives, spec).expect("database"),
            None,
        )
        .expect("snapshot builds");
        let path = dir.path().join(format!("{name}.json"));
        built.save_atomic(&path).expect("save");
        path
    };
    let db = save("seen", seen);
    let reaches = save("new", new.clone());
    let cases = dir.path().join("cases.json");
    let run = |extra: &[&std::ffi::OsStr]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_evomotion"))
            .args(["quality", "holdout", "--snapshot"])
            .arg(&db)
            .arg("--reaches")
            .arg(&reaches)
            .args(extra)
            .output()
            .expect("run evomotion")
    };
    let out = run(&["--cases-out".as_ref(), cases.as_os_str()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let export: CaseExport =
        serde_json::from_slice(&std::fs::read(&cases).expect("cases written")).expect("parse");
    assert_eq!(export.cases.len(), new.len());
    assert!(export.cases.iter().all(|c| c.training.len() == 30));
    let peer_path = dir.path().join("peer.json");
    std::fs::write(
        &peer_path,
        serde_json::to_vec(&quintic_peer(&export)).expect("json"),
    )
    .expect("write");
    let arg = format!("quintic0={}", peer_path.display());
    let out = run(&["--peer".as_ref(), arg.as_ref(), "--markdown".as_ref()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let table = String::from_utf8(out.stdout).expect("utf-8");
    assert!(
        table.contains("| quintic0 |") && table.contains("chord-removed RMS"),
        "{table}"
    );
    // a peer file for other reaches: a clear refusal, non-zero exit
    let mut wrong = quintic_peer(&export);
    wrong.trajectories[0].primitive = "nobody".to_owned();
    std::fs::write(&peer_path, serde_json::to_vec(&wrong).expect("json")).expect("write");
    let out = run(&["--peer".as_ref(), arg.as_ref()]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("has no trajectory for reach"), "{stderr}");
    let out = run(&["--peer".as_ref(), "no-equals-sign".as_ref()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("NAME=FILE"));
}

/// The leave-one-subject-out report of the shipped `db_snapshots/{name}.json` in its own
/// structure, with or without `optimize`.
fn shipped_loso(name: &str, optimize: bool) -> evomotion::quality::LosoReport {
    use evomotion::quality::{LosoOptions, leave_one_subject_out_with};

    let path = format!("db_snapshots/{name}.json");
    let snapshot = evomotion::snapshot::Snapshot::load(std::path::Path::new(&path))
        .unwrap_or_else(|e| panic!("shipped snapshot {path}: {e}"));
    let spec = *snapshot.database().spec();
    leave_one_subject_out_with(
        snapshot.model(),
        snapshot.database(),
        name,
        with_structure(spec),
        LosoOptions {
            optimize,
            ..LosoOptions::default()
        },
    )
    .expect("loso runs")
}

/// `LosoOptions::optimize` answers every held-out reach as `/generate` with `optimize: true` does:
/// each case says whether the optimiser's motion was kept, a kept one never costs more than the
/// synthesis of the same reach, and a refused one is the synthesis itself.
#[test]
fn loso_with_optimize_records_each_optimised_answer_and_never_costs_more() {
    let (plain, optimized) = (shipped_loso("human", false), shipped_loso("human", true));
    assert_eq!(plain.cases.len(), optimized.cases.len());
    assert!(plain.cases.iter().all(|c| c.optimized.is_none()));
    let mut kept = 0;
    for (p, o) in plain.cases.iter().zip(&optimized.cases) {
        assert_eq!((&p.subject, &p.primitive), (&o.subject, &o.primitive));
        match o.optimized {
            Some(true) => {
                kept += 1;
                assert!(
                    o.torque_generated <= p.torque_generated,
                    "{}: {} > {}",
                    o.primitive,
                    o.torque_generated,
                    p.torque_generated
                );
            }
            Some(false) => {
                assert_eq!(o.torque_generated, p.torque_generated, "{}", o.primitive);
                assert_eq!(o.chord_generated, p.chord_generated, "{}", o.primitive);
            }
            None => panic!(
                "{}: an optimised evaluation records the choice",
                o.primitive
            ),
        }
        // the quintic between the same two postures does not depend on the optimiser (its final
        // posture is read from the answer's last knot, which the optimiser meets to rounding)
        assert!(
            (o.torque_min_jerk - p.torque_min_jerk).abs() <= 1e-12 * p.torque_min_jerk,
            "{}",
            o.primitive
        );
    }
    assert!(kept > 0, "the optimiser's motion is kept for some reaches");
}

/// On the shipped default's leave-one-subject-out reaches every answer with `optimize: true` is the
/// optimiser's: a correction that turns faster than the primitives at the first jerk weight is
/// tried again with a larger one instead of falling back to the synthesis. With the first weight
/// alone, one or two of these 36 answers missed the 3 % derivative agreement and kept the
/// synthesis (docs/RESULTS.md); this test fails if the retry goes, or if no answer needs it.
#[test]
fn loso_optimize_on_the_shipped_default_answers_every_reach_retrying_with_more_smoothing() {
    use evomotion::correct::REQUEST_JERK_PENALTIES;

    let report = shipped_loso("default", true);
    assert_eq!(report.cases.len(), 36);
    let mut retried = 0;
    for case in &report.cases {
        assert_eq!(case.optimized, Some(true), "{}", case.primitive);
        let gamma = case
            .jerk_penalty
            .expect("an optimised case records its weight");
        assert!(
            REQUEST_JERK_PENALTIES.contains(&gamma),
            "{}: {gamma}",
            case.primitive
        );
        retried += usize::from(gamma > REQUEST_JERK_PENALTIES[0]);
    }
    assert!(
        (1..=4).contains(&retried),
        "{retried} of 36 answers needed a smoother correction"
    );
}
