//! Speed of the robot core on the default 7-DOF robot (`robots/mahru_like_arm.urdf`):
//! FK, RNEA, the dual-number directional derivative, the mass matrix, tip Jacobian and IK.
//! Inputs are drawn once, outside the timed loop; results go through `black_box`.

use criterion::{Criterion, criterion_group, criterion_main};
use evomotion::robot::{
    IkOptions, RobotModel, forward_kinematics, inverse_kinematics, mass_matrix, rnea,
    rnea_derivative, rnea_many, rnea_partials, tip_jacobian, tip_position,
};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::hint::black_box;

fn random_state(model: &RobotModel, rng: &mut StdRng) -> [Vec<f64>; 3] {
    let q = (0..model.nv())
        .map(|i| rng.random_range(model.lower_limits()[i]..model.upper_limits()[i]))
        .collect();
    let v = (0..model.nv())
        .map(|_| rng.random_range(-2.0..2.0))
        .collect();
    let a = (0..model.nv())
        .map(|_| rng.random_range(-5.0..5.0))
        .collect();
    [q, v, a]
}

fn dynamics(c: &mut Criterion) {
    let model = RobotModel::default_robot();
    let mut data = model.make_data();
    let mut rng = StdRng::seed_from_u64(42);
    let states: Vec<[Vec<f64>; 3]> = (0..64).map(|_| random_state(&model, &mut rng)).collect();
    let mut k = 0;
    let mut next = || {
        k = (k + 1) % states.len();
        &states[k]
    };

    c.bench_function("fk_7dof", |b| {
        b.iter(|| {
            let [q, _, _] = next();
            forward_kinematics(&model, &mut data, black_box(q)).unwrap();
            black_box(data.body_position(6));
        })
    });
    c.bench_function("rnea_7dof", |b| {
        b.iter(|| {
            let [q, v, a] = next();
            black_box(
                rnea(&model, &mut data, black_box(q), black_box(v), black_box(a)).unwrap()[0],
            );
        })
    });
    c.bench_function("rnea_derivative_7dof", |b| {
        b.iter(|| {
            let [q, v, a] = next();
            let (tau, dtau) = rnea_derivative(&model, &mut data, q, v, a, a, q, v).unwrap();
            black_box((tau[0], dtau[0]));
        })
    });
    let (mut dq, mut dv) = (
        nalgebra::DMatrix::zeros(model.nv(), model.nv()),
        nalgebra::DMatrix::zeros(model.nv(), model.nv()),
    );
    c.bench_function("rnea_partials_7dof", |b| {
        b.iter(|| {
            let [q, v, a] = next();
            let tau = rnea_partials(&model, &mut data, q, v, a, &mut dq, &mut dv).unwrap();
            black_box((tau[0], dq[(0, 0)], dv[(0, 0)]));
        })
    });
    c.bench_function("mass_matrix_7dof", |b| {
        b.iter(|| {
            let [q, _, _] = next();
            black_box(mass_matrix(&model, &mut data, black_box(q)).unwrap()[(0, 0)]);
        })
    });
    c.bench_function("tip_jacobian_7dof", |b| {
        b.iter(|| {
            let [q, _, _] = next();
            black_box(tip_jacobian(&model, &mut data, black_box(q)).unwrap()[(0, 0)]);
        })
    });
    // IK to reachable targets (FK of random postures) from the zero posture, pulled toward it
    let targets: Vec<_> = states
        .iter()
        .map(|[q, _, _]| tip_position(&model, &mut data, q).unwrap())
        .collect();
    let options = IkOptions::new(vec![0.0; 7]).with_preferred(vec![0.0; 7]);
    let mut t = 0;
    c.bench_function("ik_7dof", |b| {
        b.iter(|| {
            t = (t + 1) % targets.len();
            black_box(
                inverse_kinematics(&model, &mut data, &targets[t], &options)
                    .unwrap()
                    .residual,
            );
        })
    });
}

/// Per-call time of `f` estimated from the fastest of many short chunks of 256 calls. On a shared,
/// overloaded machine the mean includes the time other processes hold the core; a 256-call chunk
/// (well under a scheduler time slice) that ran uninterrupted shows the kernel's own cost.
fn fastest_chunk(iters: u64, mut f: impl FnMut()) -> std::time::Duration {
    const CHUNK: u32 = 256;
    let chunks = iters.div_ceil(u64::from(CHUNK)).max(64);
    let mut best = std::time::Duration::MAX;
    for _ in 0..chunks {
        let start = std::time::Instant::now();
        for _ in 0..CHUNK {
            f();
        }
        best = best.min(start.elapsed());
    }
    best / CHUNK * u32::try_from(iters).unwrap_or(u32::MAX)
}

fn dynamics_fastest_chunk(c: &mut Criterion) {
    let model = RobotModel::default_robot();
    let mut data = model.make_data();
    let mut rng = StdRng::seed_from_u64(42);
    let states: Vec<[Vec<f64>; 3]> = (0..64).map(|_| random_state(&model, &mut rng)).collect();
    let mut k = 0;
    c.bench_function("fk_7dof_fastest_chunk", |b| {
        b.iter_custom(|iters| {
            fastest_chunk(iters, || {
                k = (k + 1) % 64;
                forward_kinematics(&model, &mut data, black_box(&states[k][0])).unwrap();
                black_box(data.body_position(6));
            })
        })
    });
    c.bench_function("rnea_7dof_fastest_chunk", |b| {
        b.iter_custom(|iters| {
            fastest_chunk(iters, || {
                k = (k + 1) % 64;
                let [q, v, a] = &states[k];
                black_box(rnea(&model, &mut data, black_box(q), v, a).unwrap()[0]);
            })
        })
    });
    c.bench_function("rnea_derivative_7dof_fastest_chunk", |b| {
        b.iter_custom(|iters| {
            fastest_chunk(iters, || {
                k = (k + 1) % 64;
                let [q, v, a] = &states[k];
                let (tau, dtau) = rnea_derivative(&model, &mut data, q, v, a, a, q, v).unwrap();
                black_box((tau[0], dtau[0]));
            })
        })
    });
    c.bench_function("mass_matrix_7dof_fastest_chunk", |b| {
        b.iter_custom(|iters| {
            fastest_chunk(iters, || {
                k = (k + 1) % 64;
                black_box(
                    mass_matrix(&model, &mut data, black_box(&states[k][0])).unwrap()[(0, 0)],
                );
            })
        })
    });
}

/// One generated motion's effort: 101 samples (1 s at 100 Hz) through `rnea` one by one and through
/// `rnea_many` (four samples per pass, the last one scalar); both produce the same bits.
fn dynamics_batch(c: &mut Criterion) {
    let model = RobotModel::default_robot();
    let n = model.nv();
    let mut data = model.make_data();
    let mut rng = StdRng::seed_from_u64(42);
    let count = 101;
    let (mut q, mut v, mut a) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..count {
        let [qs, vs, as_] = random_state(&model, &mut rng);
        q.extend(qs);
        v.extend(vs);
        a.extend(as_);
    }
    let mut tau = vec![0.0; count * n];
    c.bench_function("rnea_loop_101x7dof", |b| {
        b.iter(|| {
            for s in 0..count {
                let r = s * n..(s + 1) * n;
                let t = rnea(
                    &model,
                    &mut data,
                    black_box(&q[r.clone()]),
                    &v[r.clone()],
                    &a[r.clone()],
                )
                .unwrap();
                tau[r].copy_from_slice(t);
            }
            black_box(tau[0]);
        })
    });
    c.bench_function("rnea_many_101x7dof", |b| {
        b.iter(|| {
            rnea_many(&model, &mut data, black_box(&q), &v, &a, &mut tau).unwrap();
            black_box(tau[0]);
        })
    });
}

criterion_group!(benches, dynamics, dynamics_fastest_chunk, dynamics_batch);
criterion_main!(benches);
