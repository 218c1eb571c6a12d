//! The shipped primitives are smooth (issue 14, item 1): acceleration roughness ≤ 0.20 at 100 Hz, and
//! the velocities and accelerations of their interpolant, as `Trajectory::resample` returns them,
//! agree with central differences of the positions (within 1 % of the peak velocity) and of the
//! velocities (within 3 % of the peak acceleration), at 100 Hz and at 500 Hz.

use std::path::Path;

use evomotion::demos::ROUGHNESS_BOUND;
use evomotion::motion::{Resampled, acceleration_roughness};
use evomotion::snapshot::Snapshot;

const SNAPSHOTS: [&str; 4] = [
    "human.json",
    "default.json",
    "clustered_type1.json",
    "clustered_type2.json",
];

fn shipped() -> Vec<(String, Snapshot)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("db_snapshots");
    SNAPSHOTS
        .iter()
        .map(|name| {
            let snapshot = Snapshot::load(&dir.join(name)).expect("shipped snapshot loads");
            (name.to_string(), snapshot)
        })
        .collect()
}

/// Worst disagreement, per joint relative to that joint's peak of `derivative`, between
/// `derivative` and the central difference of `value`, over samples whose two neighbours are one
/// period away (the last sample, exactly at `T`, may be closer).
fn worst_central_difference(
    r: &Resampled,
    value: impl Fn(usize) -> Vec<f64>,
    derivative: impl Fn(usize) -> Vec<f64>,
) -> (f64, usize, usize) {
    let mut worst = (0.0f64, 0, 0);
    for j in 0..r.nv {
        let peak = (0..r.len()).fold(0.0f64, |m, k| m.max(derivative(k)[j].abs()));
        if peak == 0.0 {
            continue;
        }
        for k in 1..r.len() - 1 {
            let (h1, h2) = (r.times[k] - r.times[k - 1], r.times[k + 1] - r.times[k]);
            if (h1 - h2).abs() > 1e-9 * h1 {
                continue;
            }
            let central = (value(k + 1)[j] - value(k - 1)[j]) / (h1 + h2);
            let error = (central - derivative(k)[j]).abs() / peak;
            if error > worst.0 {
                worst = (error, k, j);
            }
        }
    }
    worst
}

#[test]
fn every_shipped_primitive_is_smooth_at_100_hz() {
    for (name, snapshot) in shipped() {
        for p in snapshot.database.primitives() {
            let r = p.trajectory.resample(100.0).expect("resample");
            let roughness = acceleration_roughness(&r.accelerations, r.nv);
            assert!(
                roughness <= ROUGHNESS_BOUND,
                "{name} {}: acceleration roughness {roughness:.3} > {ROUGHNESS_BOUND}",
                p.id
            );
        }
    }
}

#[test]
fn shipped_velocities_and_accelerations_agree_with_central_differences() {
    for (name, snapshot) in shipped() {
        for p in snapshot.database.primitives() {
            for rate in [100.0, 500.0] {
                let r = p.trajectory.resample(rate).expect("resample");
                let (v, k, j) = worst_central_difference(
                    &r,
                    |k| r.position(k).to_vec(),
                    |k| r.velocity(k).to_vec(),
                );
                assert!(
                    v <= 0.01,
                    "{name} {} at {rate} Hz: velocity off the central difference by {:.2} % of its \
                     peak (sample {k}, joint {j})",
                    p.id,
                    100.0 * v
                );
                let (a, k, j) = worst_central_difference(
                    &r,
                    |k| r.velocity(k).to_vec(),
                    |k| r.acceleration(k).to_vec(),
                );
                assert!(
                    a <= 0.03,
                    "{name} {} at {rate} Hz: acceleration off the central difference by {:.2} % of \
                     its peak (sample {k}, joint {j})",
                    p.id,
                    100.0 * a
                );
            }
        }
    }
}
