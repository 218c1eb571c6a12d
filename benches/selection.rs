//! Selection + PCA (3 PCs per joint) + boundary solve for one 7-joint request on a 36-primitive
//! database (target ≤ 30 µs, release), for the general and the clustered type 1 structures, plus the
//! selection alone, and the full verified load of a 36-primitive snapshot file. The database is the synthetic fixture of the snapshot tests (minimum-jerk
//! reaches of the default robot), built once outside the timed loop.

#[path = "../tests/it/synthetic.rs"]
mod synthetic;

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use evomotion::database::{Database, Selection, StructureSpec};
use evomotion::motion::{
    GRID_SAMPLES, JointBoundary, Trajectory, fit_motion_basis, solve_boundary,
};
use evomotion::snapshot::Snapshot;

/// One request: select, fit the basis, solve every joint's boundary conditions.
fn synthesise(
    db: &Database,
    target: &[f64; 3],
    rest: &[f64],
    selection: &mut Selection,
    out: &mut [Vec<f64>],
) -> usize {
    db.select_into(target, selection);
    let trajectories: Vec<&Trajectory> = selection
        .indices
        .iter()
        .map(|&i| db.primitives()[i].trajectory())
        .collect();
    let basis = fit_motion_basis(&trajectories, 3).expect("valid selection");
    // start at the rest posture, end at the nearest neighbour's final posture, at rest
    let nearest = db.primitives()[selection.indices[0]].trajectory().samples();
    let mut used = 0;
    for (j, path) in out.iter_mut().enumerate() {
        let bc = JointBoundary {
            q0: rest[j],
            qf: nearest[(GRID_SAMPLES - 1, j)],
            slope0: 0.0,
            slope1: 0.0,
        };
        used += solve_boundary(&basis.joints[j], 3, &bc, path).expect("boundary solve");
    }
    used
}

fn bench_selection(c: &mut Criterion) {
    let general = synthetic::database(36, StructureSpec::General { k: 6 });
    let clustered = general.restructure(StructureSpec::TYPE1).expect("type 1");
    // k = 8, the more human-like but slower choice of DEFAULT_GENERAL_K's doc
    let general_default = general
        .restructure(StructureSpec::General { k: 8 })
        .expect("general k = 8");
    // a target between the stored conditions
    let a = general.primitives()[3].condition();
    let b = general.primitives()[17].condition();
    let target = [
        0.5 * (a[0] + b[0]),
        0.5 * (a[1] + b[1]),
        0.5 * (a[2] + b[2]),
    ];
    let mut selection = Selection::default();
    let mut out = vec![vec![0.0; GRID_SAMPLES]; general.nv()];

    c.bench_function("select_general_k6_36", |bch| {
        bch.iter(|| {
            general.select_into(black_box(&target), &mut selection);
            black_box(selection.indices.len())
        })
    });
    c.bench_function("select_clustered_type1", |bch| {
        bch.iter(|| {
            clustered.select_into(black_box(&target), &mut selection);
            black_box(selection.indices.len())
        })
    });
    let rest = general.rest_posture();
    for (name, db) in [
        ("select_pca3_boundary_general_k6_36x7", &general),
        ("select_pca3_boundary_general_k8_36x7", &general_default),
        ("select_pca3_boundary_clustered_type1_7", &clustered),
    ] {
        c.bench_function(name, |bch| {
            bch.iter(|| {
                let target = black_box(&target);
                black_box(synthesise(db, target, &rest, &mut selection, &mut out))
            })
        });
    }
    // the parts: PCA of six 7-joint trajectories, and seven boundary solves
    general.select_into(&target, &mut selection);
    let six: Vec<&Trajectory> = selection
        .indices
        .iter()
        .map(|&i| general.primitives()[i].trajectory())
        .collect();
    c.bench_function("pca3_fit_6x7", |bch| {
        bch.iter(|| black_box(fit_motion_basis(black_box(&six), 3).expect("valid")))
    });
    let basis = fit_motion_basis(&six, 3).expect("valid");
    c.bench_function("boundary_solve_7", |bch| {
        bch.iter(|| {
            for (j, path) in out.iter_mut().enumerate() {
                let bc = JointBoundary {
                    q0: rest[j],
                    qf: rest[j] + 0.3,
                    slope0: 0.0,
                    slope1: 0.0,
                };
                black_box(solve_boundary(&basis.joints[j], 3, &bc, path).expect("solve"));
            }
        })
    });
}

fn bench_snapshot_load(c: &mut Criterion) {
    let bytes = synthetic::snapshot(36, StructureSpec::General { k: 6 }).to_json_bytes();
    c.bench_function("snapshot_verify_load_36x7", |bch| {
        bch.iter(|| black_box(Snapshot::from_json_bytes(black_box(&bytes)).expect("valid")))
    });
}

criterion_group!(benches, bench_selection, bench_snapshot_load);
criterion_main!(benches);
