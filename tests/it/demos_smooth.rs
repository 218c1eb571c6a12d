//! The shipped human primitives are smooth (issue 14, item 1): acceleration roughness ≤ 0.20 at
//! 100 Hz of their interpolant as `Trajectory::resample` returns it.
//!
//! Not yet here: the evolved snapshots (`default.json`, `clustered_type*.json`) have not been
//! rebuilt from the smoothed `human.json` with main's evolution (built with the evolution before
//! the merge they measured 0.39, 0.58 and 0.26), and the agreement of velocities and accelerations
//! with central differences (1 % / 3 % of their peak) is not met yet (13.7 % / 35 % on
//! `ADL002_across_R_1` at 100 Hz), so neither is asserted.

use std::path::Path;

use evomotion::demos::ROUGHNESS_BOUND;
use evomotion::motion::acceleration_roughness;
use evomotion::snapshot::Snapshot;

const SNAPSHOTS: [&str; 1] = ["human.json"];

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

#[test]
fn every_shipped_human_primitive_is_smooth_at_100_hz() {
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
