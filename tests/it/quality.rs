//! Leave-one-subject-out evaluation on the synthetic snapshot (six synthetic "subjects").

use crate::generate_common;

use evomotion::database::StructureSpec;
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
        &snapshot.model,
        &snapshot.database,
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
    let mut evolved = snapshot.database.primitives()[0].clone();
    evolved.id = "ADL007_forward_R_3".to_owned();
    evolved.origin = Origin::Evolved { generation: 4 };
    evolved.human = Some(evolved.trajectory.samples.clone());
    assert_eq!(subject_of(&evolved).expect("subject from id"), "ADL007");
    // without its real reach there is nothing to judge it against
    evolved.human = None;
    assert!(matches!(
        subject_of(&evolved),
        Err(QualityError::NoSubject { primitive }) if primitive == "ADL007_forward_R_3"
    ));
    // an id without a subject prefix is no subject either
    evolved.human = Some(evolved.trajectory.samples.clone());
    evolved.id = "offspring".to_owned();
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
    let primitives = snapshot.database.primitives();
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
    let report = held_out_people(&snapshot.model, &database, "general:6", &new, false)
        .expect("held-out evaluation");
    // the database without that person is exactly LOSO's fold for them: same cases, same numbers
    let loso = leave_one_subject_out(
        &snapshot.model,
        &snapshot.database,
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
        &snapshot.model,
        &snapshot.database,
        "general:6",
        &new,
        false,
    )
    .expect_err("the whole database has seen them");
    assert!(
        matches!(&seen_error, QualityError::SubjectsSeen { subjects } if subjects == &vec![subject.clone()])
    );
    assert!(seen_error.to_string().contains("--allow-seen"));
    let allowed = held_out_people(&snapshot.model, &snapshot.database, "general:6", &new, true)
        .expect("allowed");
    assert_eq!(allowed.cases.len() + allowed.failures.len(), new.len());
    assert!(matches!(
        held_out_people(&snapshot.model, &database, "general:6", &[], false),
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
            snapshot.model.urdf().to_string(),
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
    let expected = held_out_people(&db.model, &db.database, "general:6", &new, false)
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
