//! Smooth motions (issue 14, item 1): every shipped primitive and every answer generated on real
//! reaches of people the database has not seen has an acceleration roughness ≤ 0.20 at 100 Hz, and
//! the returned velocities and accelerations agree with central differences of the returned
//! positions and velocities (within 1 % and 3 % of their peak) at 100 Hz and at 500 Hz.

use std::path::Path;

use evomotion::database::StructureSpec;
use evomotion::demos::ROUGHNESS_BOUND;
use evomotion::motion::{Trajectory, acceleration_roughness};
use evomotion::quality::{leave_one_subject_out, with_structure};
use evomotion::snapshot::Snapshot;

const SNAPSHOTS: [&str; 4] = [
    "human.json",
    "default.json",
    "clustered_type1.json",
    "clustered_type2.json",
];

fn shipped(name: &str) -> Snapshot {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("db_snapshots");
    Snapshot::load(&dir.join(name)).expect("shipped snapshot loads")
}

/// Largest disagreement of `derivative` with the central differences of `values` (interior
/// samples, step `h`), as a fraction of the derivative's peak.
fn central_difference_error(values: &[f64], derivative: &[f64], nv: usize, h: f64) -> f64 {
    let samples = values.len() / nv;
    let peak = derivative.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let mut worst = 0.0f64;
    for k in 1..samples - 1 {
        for j in 0..nv {
            let cd = (values[(k + 1) * nv + j] - values[(k - 1) * nv + j]) / (2.0 * h);
            worst = worst.max((cd - derivative[k * nv + j]).abs());
        }
    }
    worst / peak
}

/// Roughness and the two central-difference errors of `t` at `rate_hz`.
fn smoothness(t: &Trajectory, rate_hz: f64) -> (f64, f64, f64) {
    let r = t.resample(rate_hz).expect("resample");
    let h = r.times[1] - r.times[0];
    (
        acceleration_roughness(&r.accelerations, r.nv),
        central_difference_error(&r.positions, &r.velocities, r.nv, h),
        central_difference_error(&r.velocities, &r.accelerations, r.nv, h),
    )
}

#[test]
fn every_shipped_primitive_is_smooth_and_its_derivatives_agree_with_central_differences() {
    for name in SNAPSHOTS {
        let snapshot = shipped(name);
        for p in snapshot.database().primitives() {
            let (roughness, _, _) = smoothness(p.trajectory(), 100.0);
            assert!(
                roughness <= ROUGHNESS_BOUND,
                "{name} {}: acceleration roughness {roughness:.3} > {ROUGHNESS_BOUND}",
                p.id()
            );
            for rate in [100.0, 500.0] {
                let (_, velocity, acceleration) = smoothness(p.trajectory(), rate);
                assert!(
                    velocity <= 0.01 && acceleration <= 0.03,
                    "{name} {} at {rate} Hz: velocity {:.2} %, acceleration {:.2} % of peak off \
                     the central differences",
                    p.id(),
                    100.0 * velocity,
                    100.0 * acceleration
                );
            }
        }
    }
}

/// The answers to the 36 leave-one-subject-out reaches of `human.json` and `default.json` (every
/// one answered, none refused) are as smooth as the primitives.
#[test]
fn every_answer_to_an_unseen_persons_reach_is_smooth() {
    for name in ["human.json", "default.json"] {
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
        }
    }
}
