//! The answer field (`evolve::field`) on the shipped human database: a change common to every
//! primitive passes the synthesis exactly, the field fitted on the leave-one-subject-out answers
//! costs less with the hands near the human database's, and the cross-validation measures every
//! answer once.

use evomotion::correct::{OptimizerOptions, REQUEST_JERK_PENALTY, SharedCorrection, Smoothing};
use evomotion::database::{Database, Primitive};
use evomotion::evolve::field::{
    FieldCase, FieldSettings, Spread, cross_validate_field, field_cases, fit_field, measure_field,
};
use evomotion::generate::{GenerateRequest, synthesize};
use evomotion::motion::Trajectory;
use evomotion::robot::RobotData;
use evomotion::snapshot::Snapshot;

fn human() -> Snapshot {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("db_snapshots");
    Snapshot::load(&dir.join("human.json")).expect("human.json")
}

fn settings(spread: Spread) -> FieldSettings {
    FieldSettings {
        hand_weight: 100.0,
        functions: 3,
        smoothing: Smoothing::Jerk(REQUEST_JERK_PENALTY),
        spread,
        knot_stride: 2,
        weight_scale: 1.0,
    }
}

#[test]
fn a_change_common_to_every_primitive_moves_every_answer_by_exactly_that_change() {
    let snapshot = human();
    let (model, database) = (snapshot.model(), snapshot.database());
    let mut data = RobotData::new(model);
    let field = SharedCorrection {
        coefficients: (0..model.nv() * 2)
            .map(|i| 0.004 * (i as f64 - 6.0))
            .collect(),
        functions: 2,
        spread: 1,
        initial_cost: 0.0,
        cost: 0.0,
        iterations: 0,
    };
    let change = field.change(model.nv(), &[1.0]);
    assert!(change.abs().max() > 1e-2, "a change that moves the arm");
    let moved: Vec<Primitive> = database
        .primitives()
        .iter()
        .map(|p| {
            let t = Trajectory::new(
                p.trajectory().duration(),
                p.trajectory().samples() + &change,
            )
            .unwrap();
            Primitive::new(p.id(), p.condition(), t, p.origin().clone(), p.cost()).unwrap()
        })
        .collect();
    let moved = Database::new(moved, *database.spec()).unwrap();
    for p in database.primitives().iter().step_by(5) {
        let request = GenerateRequest::replaying(p);
        let before = synthesize(model, &mut data, database, &request).unwrap();
        let after = synthesize(model, &mut data, &moved, &request).unwrap();
        let gap = (after.trajectory.samples() - (before.trajectory.samples() + &change))
            .abs()
            .max();
        assert!(
            gap < 1e-9,
            "{}: the answer is {gap} rad off its change",
            p.id()
        );
    }
}

#[test]
fn the_field_of_the_leave_one_subject_out_answers_costs_less_and_keeps_the_hands_near() {
    let snapshot = human();
    let (model, database) = (snapshot.model(), snapshot.database());
    let cases = field_cases(model, database, database, database, true, Spread::Linear).unwrap();
    assert_eq!(cases.len(), database.len(), "every reach answered");
    let all: Vec<&FieldCase> = cases.iter().collect();
    let before = measure_field(model, &all, None).unwrap();
    // the human database's answers are their own anchors
    assert!(before.anchor_mm < 1e-9, "{before:?}");
    let options = OptimizerOptions::default();
    let field = fit_field(model, &all, &settings(Spread::Linear), &options).unwrap();
    assert!(field.cost < 0.95 * field.initial_cost, "{field:?}");
    let after = measure_field(model, &all, Some(&field)).unwrap();
    assert!(
        after.torque < 0.9 * before.torque,
        "{after:?} against {before:?}"
    );
    assert!(after.anchor_mm > 1.0 && after.anchor_mm < 20.0, "{after:?}");
    // the quintics are the evaluations' (the same postures): the field does not move them
    assert_eq!(after.quintic_torque, before.quintic_torque);
    let cv = cross_validate_field(model, &cases, &settings(Spread::Constant), &options).unwrap();
    assert_eq!(cv.answers, cases.len());
    assert!(cv.torque < before.torque, "{cv:?}");
}
