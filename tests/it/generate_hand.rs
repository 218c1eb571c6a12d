//! The hand from the human ancestors (`generate::hand`) on the shipped `keep_hand.json`
//! (`evolve --operator redundancy` of `human.json`): its answers put the fingertip on the path its
//! ancestors' synthesis gives, move the arm no more than that needs, keep the request's ends and
//! cost less than the human database's answers to the same requests.

use std::path::Path;
use std::sync::OnceLock;

use evomotion::generate::hand::{ancestors_basis, onto_path};
use evomotion::generate::plan::plan;
use evomotion::generate::{GenerateRequest, StartState, SynthesisMode, generate, synthesize};
use evomotion::motion::{GRID_SAMPLES, Interpolant};
use evomotion::robot::fingertip::fingertip_path;
use evomotion::robot::tip_jacobian;
use evomotion::snapshot::Snapshot;
use nalgebra::DVector;

use crate::generate_common::assert_on_the_hand_path_of;

fn shipped(name: &str) -> &'static Snapshot {
    const NAMES: [&str; 4] = [
        "keep_hand.json",
        "human.json",
        "default.json",
        "hand_blend.json",
    ];
    static SNAPSHOTS: OnceLock<[Snapshot; 4]> = OnceLock::new();
    let all = SNAPSHOTS.get_or_init(|| {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("db_snapshots");
        NAMES.map(|n| Snapshot::load(&dir.join(n)).expect("shipped snapshot loads"))
    });
    let index = NAMES
        .iter()
        .position(|n| *n == name)
        .expect("a snapshot of the list");
    &all[index]
}

/// A request to each primitive's condition moved by (+2, −2, +1) cm (no target is a
/// condition), from the robot's rest posture, in the neighbours' mean duration.
fn requests() -> Vec<GenerateRequest> {
    shipped("keep_hand.json")
        .database()
        .primitives()
        .iter()
        .map(|p| {
            let c = p.condition();
            GenerateRequest::to_target([c[0] + 0.02, c[1] - 0.02, c[2] + 0.01])
        })
        .collect()
}

/// The answers follow: the fingertip on the human database's hand path to the same request (its
/// plan is the same: the same neighbours, start and final posture), the arm the evolved one, and
/// the torque lower. Measured: 36 of 36 follow, 0.85× the human answers' torque in total.
#[test]
fn keep_hand_answers_put_the_fingertip_on_the_human_answers_path_for_less_torque() {
    let (keep, human) = (shipped("keep_hand.json"), shipped("human.json"));
    let model = keep.model();
    let mut data = model.make_data();
    let (mut followed, mut torque_keep, mut torque_human) = (0, 0.0, 0.0);
    for request in requests() {
        let answer = synthesize(model, &mut data, keep.database(), &request).expect("answers");
        let reference = synthesize(model, &mut data, human.database(), &request).expect("answers");
        if !answer.hand_from_ancestors {
            assert!(answer.hand_note.is_some(), "a fallback says why");
            continue;
        }
        assert!(answer.hand_note.is_none());
        followed += 1;
        // the human answer solved without its limit ladder is the hand path's source
        if reference.limit_corrected.is_empty() {
            assert_on_the_hand_path_of(keep, &answer, &reference);
        }
        // ... and the arm is not the human one
        let moved = (answer.trajectory.samples() - reference.trajectory.samples()).amax();
        assert!(
            moved > 1e-2,
            "{:?}: the arm moved {moved} rad",
            request.target
        );
        torque_keep +=
            evomotion::database::torque_cost(model, &mut data, &answer.trajectory).expect("costs");
        torque_human += evomotion::database::torque_cost(model, &mut data, &reference.trajectory)
            .expect("costs");
    }
    assert!(followed >= 33, "{followed} of 36 followed");
    assert!(
        torque_keep < 0.92 * torque_human,
        "{torque_keep} against the human answers' {torque_human}"
    );
}

/// The answers of `hand_blend.json` (`evolve --from default.json --operator redundancy
/// --hand-blend 0.6`) follow the hand path of the database their offspring keep the hands of (each
/// primitive's hand motion as a primitive: the default's evolution blended toward the people),
/// with the evolved arm, for less torque than that database's own answers. Measured: 36 of 36
/// follow, 0.87× its answers' torque in total.
#[test]
fn hand_blend_answers_put_the_fingertip_on_the_blended_database_s_hand_path_for_less_torque() {
    let blend = shipped("hand_blend.json");
    let hands = blend
        .database()
        .with_primitives(
            blend
                .database()
                .primitives()
                .iter()
                .map(|p| {
                    let origin = evomotion::database::Origin::Human {
                        source: p.id().to_string(),
                    };
                    evomotion::database::Primitive::new(
                        p.id(),
                        p.condition(),
                        p.hand_source().clone(),
                        origin,
                        p.cost(),
                    )
                    .expect("a primitive")
                })
                .collect(),
        )
        .expect("the hands' database");
    assert!(
        blend
            .database()
            .primitives()
            .iter()
            .filter(|p| p.hand().is_some())
            .count()
            >= 30,
        "most offspring keep a blended hand beside their human ancestor"
    );
    let model = blend.model();
    let mut data = model.make_data();
    let (mut followed, mut on_path, mut torque_blend, mut torque_hands) = (0, 0, 0.0, 0.0);
    for request in requests() {
        let answer = synthesize(model, &mut data, blend.database(), &request).expect("answers");
        let reference = synthesize(model, &mut data, &hands, &request).expect("answers");
        if !answer.hand_from_ancestors {
            continue;
        }
        followed += 1;
        if answer.hand_note.is_none() && reference.limit_corrected.is_empty() {
            assert_on_the_hand_path_of(blend, &answer, &reference);
            on_path += 1;
        }
        torque_blend +=
            evomotion::database::torque_cost(model, &mut data, &answer.trajectory).expect("costs");
        torque_hands += evomotion::database::torque_cost(model, &mut data, &reference.trajectory)
            .expect("costs");
    }
    assert!(followed >= 33, "{followed} of 36 followed");
    assert!(on_path >= 30, "{on_path} checked on the path");
    assert!(
        torque_blend < 0.92 * torque_hands,
        "{torque_blend} against the blended database's answers' {torque_hands}"
    );
}

/// Fast reaches (the same targets in 1 s, as the benchmark asks them): most still follow, on the
/// human database's answer's hand path; one whose followed motion is rougher than the promises
/// is answered with the ancestors' own motion, which is the human database's answer bit for bit
/// (the same plan on the same human primitives), and says why. Measured: 33 of 36 follow.
#[test]
fn a_fast_reach_that_cannot_follow_is_the_human_database_s_answer_and_says_why() {
    let (keep, human) = (shipped("keep_hand.json"), shipped("human.json"));
    let model = keep.model();
    let mut data = model.make_data();
    let (mut followed, mut fell_back) = (0, 0);
    for mut request in requests() {
        request.duration = Some(1.0);
        let answer = synthesize(model, &mut data, keep.database(), &request).expect("answers");
        let reference = synthesize(model, &mut data, human.database(), &request).expect("answers");
        if answer.hand_from_ancestors {
            followed += 1;
            if reference.limit_corrected.is_empty() {
                assert_on_the_hand_path_of(keep, &answer, &reference);
            }
            continue;
        }
        fell_back += 1;
        let note = answer.hand_note.as_deref().expect("a fallback says why");
        assert!(note.contains("rougher") || note.contains("limit"), "{note}");
        assert_eq!(
            answer.trajectory.samples(),
            reference.trajectory.samples(),
            "{:?}: the ancestors' own motion is the human database's answer",
            request.target
        );
    }
    assert!(followed >= 30, "{followed} of 36 fast reaches followed");
    assert!(
        fell_back > 0,
        "the fast reaches exercise the fallback (none fell back)"
    );
}

/// A request with a start velocity and end velocities: the followed answer starts at the
/// request's posture with its velocities and ends with its end velocities, as every answer does
/// (the change vanishes at the ends with its slopes), and the response says it follows.
#[test]
fn a_followed_answer_keeps_the_request_s_start_and_end_states() {
    let keep = shipped("keep_hand.json");
    let nv = keep.model().nv();
    let rest: Vec<f64> = keep.database().rest_posture().to_vec();
    let request = GenerateRequest {
        target: [0.38, -0.2, 0.1],
        duration: Some(1.3),
        start: Some(StartState {
            positions: rest.clone(),
            velocities: Some((0..nv).map(|j| 0.1 * (j as f64 - 2.5)).collect()),
        }),
        end_velocities: Some((0..nv).map(|j| -0.05 * (j as f64 - 3.0)).collect()),
        ..GenerateRequest::to_target([0.38, -0.2, 0.1])
    };
    let response = generate(keep, &request).expect("answers");
    assert!(
        response.provenance.hand_from_ancestors,
        "{:?}",
        response.provenance.hand_note
    );
    let json: serde_json::Value =
        serde_json::from_slice(&response.to_json().expect("serialises")).expect("JSON");
    assert_eq!(json["provenance"]["hand_from_ancestors"], true);
    let first = response.points.first().expect("points");
    let last = response.points.last().expect("points");
    for (j, q) in rest.iter().enumerate() {
        assert!((first.positions[j] - q).abs() < 1e-12, "joint {j} start");
        let v0 = first.velocities[j];
        assert!(
            (v0 - 0.1 * (j as f64 - 2.5)).abs() < 1e-9,
            "joint {j}: {v0}"
        );
        let vf = last.velocities[j];
        assert!(
            (vf + 0.05 * (j as f64 - 3.0)).abs() < 1e-9,
            "joint {j}: {vf}"
        );
    }
    // the human database's answer to it says nothing of the hand
    let human = generate(shipped("human.json"), &request).expect("answers");
    let json: serde_json::Value =
        serde_json::from_slice(&human.to_json().expect("serialises")).expect("JSON");
    assert!(json["provenance"].get("hand_from_ancestors").is_none());
    assert!(json["provenance"].get("hand_note").is_none());
}

/// The projection itself, on a motion and the hand path of another with the same ends: every knot
/// on the path, the ends unchanged, and each knot's change in the row space of the fingertip's
/// Jacobian there (the least change: nothing in the arm's null space). A motion onto its own path
/// is left as it is.
#[test]
fn onto_path_puts_every_knot_on_the_path_by_the_least_joint_change() {
    let (keep, human) = (shipped("keep_hand.json"), shipped("human.json"));
    let model = keep.model();
    let mut data = model.make_data();
    let request = &requests()[7];
    let evolved = synthesize(model, &mut data, keep.database(), request).expect("answers");
    // the evolved synthesis before the hand stage: the same plan on the evolved primitives alone
    let plain = {
        let plan = plan(model, &mut data, keep.database(), request).expect("plans");
        let basis = evomotion::generate::basis::fit(
            keep.database(),
            &plan.selection,
            SynthesisMode::Conditioned,
        )
        .expect("fits");
        evomotion::generate::solve::solve(model, &basis, &plan).expect("solves")
    };
    let reference = synthesize(model, &mut data, human.database(), request).expect("answers");
    let path = fingertip_path(model, &mut data, reference.trajectory.samples()).expect("path");
    let on = onto_path(model, &mut data, &plain.trajectory, &path)
        .expect("kinematics")
        .expect("every knot reaches the path");
    assert_eq!(
        on.samples(),
        evolved.trajectory.samples(),
        "what the answer is"
    );
    let tips = fingertip_path(model, &mut data, on.samples()).expect("path");
    let (before, after) = (plain.trajectory.samples(), on.samples());
    let interpolant = Interpolant::grid();
    for j in 0..model.nv() {
        let (a, b) = (before.column(j), after.column(j));
        let (fa, fb) = (
            interpolant.boundary_functionals(a.as_slice()),
            interpolant.boundary_functionals(b.as_slice()),
        );
        for i in 0..4 {
            assert!((fa[i] - fb[i]).abs() < 1e-12, "joint {j} functional {i}");
        }
    }
    for k in 1..GRID_SAMPLES - 1 {
        // the end slopes held exactly cost the knots a few micrometres
        assert!((tips[k] - path[k]).norm() < 1e-5, "knot {k}");
        if !(10..=90).contains(&k) {
            continue;
        }
        let change = DVector::from_iterator(
            model.nv(),
            (0..model.nv()).map(|j| after[(k, j)] - before[(k, j)]),
        );
        let q: Vec<f64> = after.row(k).iter().copied().collect();
        let linear = tip_jacobian(model, &mut data, &q)
            .expect("kinematics")
            .rows(0, 3)
            .into_owned();
        // the part of the change in the Jacobian's null space: Δ − Jᵀ(JJᵀ)⁻¹JΔ
        let normal = (&linear * linear.transpose())
            .try_inverse()
            .expect("not singular");
        let row_part = linear.transpose() * (normal * (&linear * &change));
        let null_part = (&change - row_part).norm();
        assert!(
            null_part <= 1e-4 * change.norm().max(1e-9),
            "knot {k}: {null_part:e} of {:e} rad in the null space",
            change.norm()
        );
    }
    let own = fingertip_path(model, &mut data, before).expect("path");
    let same = onto_path(model, &mut data, &plain.trajectory, &own)
        .expect("kinematics")
        .expect("on its own path");
    assert!((same.samples() - before).amax() < 1e-12);
}

/// Which selections follow: on `keep_hand.json` every selection has an offspring that keeps its
/// ancestor's hand; on the human database and on the default operator's `default.json` (whose
/// offspring evolved their hand paths too) none does, and their answers are as before.
#[test]
fn only_a_selection_of_redundancy_offspring_follows_its_ancestors() {
    for (name, follows) in [
        ("keep_hand.json", true),
        ("human.json", false),
        ("default.json", false),
    ] {
        let snapshot = shipped(name);
        let model = snapshot.model();
        let mut data = model.make_data();
        for request in requests().iter().step_by(5) {
            let p = plan(model, &mut data, snapshot.database(), request).expect("plans");
            let basis = ancestors_basis(
                snapshot.database(),
                &p.selection,
                SynthesisMode::Conditioned,
            )
            .expect("fits");
            assert_eq!(basis.is_some(), follows, "{name}");
        }
    }
}
