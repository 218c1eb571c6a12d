//! Smooth motions: every shipped primitive and every answer generated on real
//! reaches of people the database has not seen has an acceleration roughness ≤ 0.20 at 100 Hz, and
//! the returned velocities and accelerations agree with central differences of the returned
//! positions and velocities (within 1 % and 3 % of their peak) at 100 Hz and at 500 Hz.

use std::path::Path;

use evomotion::database::StructureSpec;
use evomotion::demos::ROUGHNESS_BOUND;
use evomotion::motion::{DERIVATIVE_AGREEMENT, Trajectory};
use evomotion::quality::paths::{derivative_disagreement, roughness};
use evomotion::quality::{leave_one_subject_out, with_structure};
use evomotion::snapshot::Snapshot;

const SNAPSHOTS: [&str; 6] = [
    "human.json",
    "default.json",
    "clustered_type1.json",
    "clustered_type2.json",
    "keep_hand.json",
    "hand_blend.json",
];

fn shipped(name: &str) -> Snapshot {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("db_snapshots");
    Snapshot::load(&dir.join(name)).expect("shipped snapshot loads")
}

/// Roughness at 100 Hz and the two central-difference disagreements of `t` over 100 and 500 Hz.
fn smoothness(t: &Trajectory) -> (f64, f64, f64) {
    let (velocity, acceleration) = derivative_disagreement(t).expect("resample");
    (roughness(t).expect("resample"), velocity, acceleration)
}

#[test]
fn every_shipped_primitive_is_smooth_and_its_derivatives_agree_with_central_differences() {
    for name in SNAPSHOTS {
        let snapshot = shipped(name);
        for p in snapshot.database().primitives() {
            let (roughness, velocity, acceleration) = smoothness(p.trajectory());
            assert!(
                roughness <= ROUGHNESS_BOUND,
                "{name} {}: acceleration roughness {roughness:.3} > {ROUGHNESS_BOUND}",
                p.id()
            );
            let (velocity_bound, acceleration_bound) = DERIVATIVE_AGREEMENT;
            assert!(
                velocity <= velocity_bound && acceleration <= acceleration_bound,
                "{name} {}: velocity {:.2} %, acceleration {:.2} % of peak off the central \
                 differences at 100 or 500 Hz",
                p.id(),
                100.0 * velocity,
                100.0 * acceleration
            );
        }
    }
}

/// The answers to the 36 leave-one-subject-out reaches of `human.json`, `default.json` and
/// `keep_hand.json` and `hand_blend.json` (every one answered, none refused) are as smooth as the
/// primitives, and the report marks the last two's as following their ancestors' hand.
#[test]
fn every_answer_to_an_unseen_persons_reach_is_smooth() {
    for name in [
        "human.json",
        "default.json",
        "keep_hand.json",
        "hand_blend.json",
    ] {
        let follows = name == "keep_hand.json" || name == "hand_blend.json";
        let snapshot = shipped(name);
        let spec: StructureSpec = *snapshot.database().spec();
        let structure = spec.to_string();
        let report = leave_one_subject_out(
            snapshot.model(),
            snapshot.database(),
            &structure,
            with_structure(spec),
        )
        .expect("loso runs");
        assert!(report.failures.is_empty(), "{name}: {:?}", report.failures);
        assert_eq!(report.cases.len(), 36, "{name}");
        for case in &report.cases {
            assert!(
                case.roughness_generated <= ROUGHNESS_BOUND,
                "{name} {}: answer roughness {:.3}",
                case.primitive,
                case.roughness_generated
            );
            // the report says which answers follow their ancestors' hand: every one of
            // keep_hand.json's and hand_blend.json's, on their ancestors' first attempt's path
            // (no note), and none of the others'
            assert_eq!(
                case.hand_from_ancestors, follows,
                "{name} {}: {:?}",
                case.primitive, case.hand_note
            );
            assert_eq!(case.hand_note, None, "{name} {}", case.primitive);
        }
    }
}

/// Every shipped primitive starts and ends at rest as the people did: its accelerations at both
/// ends are a small part of its peak (the evolution's corrections leave them as they were; with
/// corrections of nonzero end curvature an evolved reach started and stopped with 7.6 rad/s², an
/// effort step when the arm leaves or comes to rest).
#[test]
fn every_shipped_primitive_starts_and_ends_with_little_acceleration() {
    for name in SNAPSHOTS {
        let snapshot = shipped(name);
        let mut worst = (0.0f64, String::new());
        for p in snapshot.database().primitives() {
            let r = p.trajectory().resample(100.0).expect("resample");
            let peak = r.accelerations.iter().fold(0.0f64, |m, a| m.max(a.abs()));
            let n = r.accelerations.len();
            let ends = r.accelerations[..r.nv]
                .iter()
                .chain(&r.accelerations[n - r.nv..])
                .fold(0.0f64, |m, a| m.max(a.abs()));
            if ends / peak > worst.0 {
                worst = (ends / peak, p.id().to_string());
            }
        }
        assert!(
            worst.0 <= END_ACCELERATION_FRACTION,
            "{name} {}: acceleration at an end {:.3} of its peak",
            worst.1,
            worst.0
        );
    }
}

/// The largest acceleration at an end of a shipped primitive, as a fraction of its peak: measured
/// 0.05 on the human database, 0.18 on the evolved default (1.0, the end was the peak, before the
/// corrections had zero end curvature).
const END_ACCELERATION_FRACTION: f64 = 0.25;

/// Every answer, plain and with `optimize: true`, to targets near each primitive of the shipped
/// databases (their conditions moved by 1–2 cm), at 100 and 500 Hz: acceleration roughness within
/// the bound at 100 Hz, and the returned velocities and accelerations within 1 % and 3 % of their
/// peak of the differences of the returned positions and velocities on their true steps (the last
/// is shorter when T is not a whole number of periods).
#[test]
fn every_answer_near_the_shipped_primitives_agrees_with_central_differences() {
    use evomotion::generate::{GenerateRequest, generate};
    use evomotion::motion::{acceleration_roughness, three_point_difference_error};
    let (velocity_bound, acceleration_bound) = DERIVATIVE_AGREEMENT;
    let mut failures = Vec::new();
    for name in ["human.json", "default.json"] {
        let snapshot = shipped(name);
        let nv = snapshot.model().nv();
        let mut answered = 0;
        for p in snapshot.database().primitives().iter().step_by(2) {
            let c = p.condition();
            for optimize in [false, true] {
                for rate in [100.0, 500.0] {
                    let mut request = GenerateRequest::to_target([c[0] + 0.01, c[1] - 0.02, c[2]]);
                    request.rate_hz = Some(rate);
                    request.optimize = optimize;
                    let Ok(answer) = generate(&snapshot, &request) else {
                        continue;
                    };
                    answered += 1;
                    let (mut t, mut q, mut v, mut a) = (vec![], vec![], vec![], vec![]);
                    for point in answer.points.iter() {
                        t.push(point.time_from_start);
                        q.extend_from_slice(point.positions);
                        v.extend_from_slice(point.velocities);
                        a.extend_from_slice(point.accelerations);
                    }
                    let velocity = three_point_difference_error(&t, &q, &v, nv);
                    let acceleration = three_point_difference_error(&t, &v, &a, nv);
                    if !(velocity <= velocity_bound && acceleration <= acceleration_bound) {
                        failures.push(format!(
                            "{name} {:?} optimize {optimize} at {rate} Hz, {:.3} s: velocity \
                             {:.2} %, acceleration {:.2} % of peak off the central differences",
                            request.target,
                            answer
                                .points
                                .get(answer.points.len() - 1)
                                .expect("points")
                                .time_from_start,
                            100.0 * velocity,
                            100.0 * acceleration
                        ));
                    }
                    if rate == 100.0 {
                        let r = acceleration_roughness(&a, nv);
                        assert!(
                            r <= ROUGHNESS_BOUND,
                            "{name} {:?}: roughness {r:.3}",
                            request.target
                        );
                    }
                }
            }
        }
        assert!(answered >= 60, "{name}: only {answered} answers");
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
