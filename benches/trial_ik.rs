//! The whole-trial retargeting solve (`demos::trial_ik`): its banded Cholesky against faer's sparse
//! Cholesky, on the Gauss–Newton normal matrices of real trials.
//!
//! Run: `cargo bench --bench trial_ik`.
//!
//! The systems are built as `demos import` builds them: the bundled robot's profile and
//! retargeting configuration, the shipped trials (`data/human-reaching/`), of which the shortest,
//! the median and the longest right-arm reach are retargeted (frame IK, then the whole-trial
//! refinement). At the retargeted postures the bench assembles the normal matrix the refinement
//! factorises: per frame the weighted tracking term `Jᵀ W J` of elbow, wrist and fingertip (the last
//! frame [`GOAL_WEIGHT`]² stronger), the `α ∫‖q̈‖² dt` second-difference term, and the smallest
//! Levenberg–Marquardt damping (1e-6). The limit and velocity penalties add to entries that are
//! already in the band (the diagonal and the `f`-th subdiagonal), so the pattern is the one every
//! iteration solves. Each timed solve is one damping trial of `TrialProblem::refine`: copy the
//! matrix, add the damping, factorise, solve for the step.
//!
//! - `banded`: the product's `banded_cholesky_solve` (half-bandwidth `2f`).
//! - `faer_sparse`: faer's sparse LLᵀ (`Llt::try_new_with_symbolic`, then `solve_in_place`) with
//!   the symbolic factorisation computed once outside the loop, as a refinement would reuse it
//!   (the pattern does not change between iterations).
//! - `faer_sparse_symbolic`: the same with the symbolic factorisation (ordering, elimination tree)
//!   inside the loop.
//!
//! Before timing, the bench prints each system's size and the largest difference between the
//! banded and faer's solutions relative to the solution's largest entry.

use std::hint::black_box;
use std::path::Path;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use evomotion::demos::trial_ik::{DEFAULT_ACCELERATION_WEIGHT, GOAL_WEIGHT, banded_cholesky_solve};
use evomotion::demos::{Arm, DEFAULT_DATA_DIR, Dataset, RetargetConfig, Retargeter};
use evomotion::robot::{RobotProfile, forward_kinematics, frame_jacobian, frame_position};
use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{MatMut, Side};

/// The smallest damping `refine` adds to the diagonal.
const DAMPING: f64 = 1e-6;

/// One trial's system: `H x = b` of order `m = n f`, `H` as its lower band (`band[i (bw+1) + d] =
/// H[i][i−d]`) and as the lower triangle in compressed columns.
struct System {
    name: String,
    frames: usize,
    free: usize,
    m: usize,
    bw: usize,
    band: Vec<f64>,
    rhs: Vec<f64>,
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    /// The lower triangle's values, column by column (each column's diagonal first).
    values: Vec<f64>,
}

impl System {
    fn csc(&self) -> SymbolicSparseColMatRef<'_, usize> {
        SymbolicSparseColMatRef::new_checked(self.m, self.m, &self.col_ptr, None, &self.row_idx)
    }
}

/// The normal matrix of a trial retargeted as `demos import` does, at its retargeted postures.
fn system(dataset: &Dataset, profile: &RobotProfile, trial: &str) -> System {
    let model = &profile.model;
    let config = RetargetConfig::for_profile(profile);
    let tracked = [
        model.frame(&config.links.elbow).expect("elbow link"),
        model.frame(&config.links.wrist).expect("wrist link"),
        model
            .frame(&config.links.fingertip)
            .expect("fingertip link"),
    ];
    let w = config.weights;
    let weights = [w.elbow, w.wrist, w.fingertip];
    let alpha = config
        .trial_ik
        .map_or(DEFAULT_ACCELERATION_WEIGHT, |t| t.acceleration_weight);
    let mut retargeter = Retargeter::new(model, config).expect("retargeter");
    let info = dataset.trial(trial).expect("trial");
    let frames = dataset.frames(info).expect("frames");
    let length = dataset.shoulder_wrist_of(info).expect("shoulder-wrist");
    let retargeted = retargeter
        .retarget(info, &frames, length)
        .expect("retarget");
    let free: Vec<usize> = (0..model.nv())
        .filter(|j| !retargeter.held().iter().any(|(h, _)| h == j))
        .collect();
    let (n, f) = (retargeted.len(), free.len());
    let dt = retargeted.times[1] - retargeted.times[0];
    let (m, bw) = (n * f, 2 * f);
    let mut band = vec![0.0; m * (bw + 1)];
    let mut rhs = vec![0.0; m];
    let mut data = model.make_data();
    let human = &retargeted.human;
    for k in 0..n {
        let q: Vec<f64> = retargeted.postures.row(k).iter().copied().collect();
        forward_kinematics(model, &mut data, &q).expect("fk");
        let goal = if k + 1 == n {
            GOAL_WEIGHT * GOAL_WEIGHT
        } else {
            1.0
        };
        let targets = [human.elbow[k], human.wrist[k], human.fingertip[k]];
        for (p, y) in targets.iter().enumerate() {
            let w2 = goal * dt * weights[p].powi(2);
            let r = frame_position(model, &data, tracked[p]) - y;
            let jac = frame_jacobian(model, &mut data, tracked[p]);
            for (a, &ja) in free.iter().enumerate() {
                let i = k * f + a;
                let col_a = jac.fixed_view::<3, 1>(0, ja);
                rhs[i] += w2 * col_a.dot(&r);
                for (b, &jb) in free.iter().enumerate().take(a + 1) {
                    band[i * (bw + 1) + (a - b)] += w2 * col_a.dot(&jac.fixed_view::<3, 1>(0, jb));
                }
            }
        }
    }
    let scale = alpha * dt / dt.powi(4);
    const STENCIL: [f64; 3] = [1.0, -2.0, 1.0];
    for k in 1..n - 1 {
        for a in 0..f {
            for (u, cu) in STENCIL.iter().enumerate() {
                let iu = (k + u - 1) * f + a;
                for (v, cv) in STENCIL.iter().enumerate().take(u + 1) {
                    let iv = (k + v - 1) * f + a;
                    band[iu * (bw + 1) + (iu - iv)] += scale * cu * cv;
                }
            }
        }
    }
    // every entry of the band is in the pattern (the stencil reaches 2f below the diagonal)
    let mut col_ptr = vec![0];
    let mut row_idx = Vec::new();
    let mut values = Vec::new();
    for j in 0..m {
        for i in j..(j + bw + 1).min(m) {
            row_idx.push(i);
            values.push(band[i * (bw + 1) + (i - j)]);
        }
        col_ptr.push(row_idx.len());
    }
    System {
        name: trial.to_owned(),
        frames: n,
        free: f,
        m,
        bw,
        band,
        rhs,
        col_ptr,
        row_idx,
        values,
    }
}

/// The product's solve: copy, damp, factorise, solve.
fn solve_banded(s: &System, factor: &mut Vec<f64>, x: &mut Vec<f64>) {
    factor.clone_from(&s.band);
    for i in 0..s.m {
        factor[i * (s.bw + 1)] += DAMPING;
    }
    x.clone_from(&s.rhs);
    assert!(banded_cholesky_solve(factor, s.m, s.bw, x), "SPD");
}

/// faer's: copy, damp, factorise (numeric only, or symbolic too), solve.
fn solve_faer(
    s: &System,
    symbolic: Option<&SymbolicLlt<usize>>,
    values: &mut Vec<f64>,
    x: &mut [f64],
) {
    values.clone_from(&s.values);
    for j in 0..s.m {
        values[s.col_ptr[j]] += DAMPING;
    }
    let matrix = SparseColMatRef::new(s.csc(), values);
    let symbolic = match symbolic {
        Some(symbolic) => symbolic.clone(),
        None => SymbolicLlt::try_new(s.csc(), Side::Lower).expect("symbolic"),
    };
    let llt = Llt::try_new_with_symbolic(symbolic, matrix, Side::Lower).expect("SPD");
    x.copy_from_slice(&s.rhs);
    llt.solve_in_place(MatMut::from_column_major_slice_mut(x, s.m, 1));
}

/// The shortest, the median and the longest right-arm trial, by frames.
fn trials(dataset: &Dataset) -> Vec<String> {
    let mut by_length: Vec<(usize, String)> = dataset
        .trials_of(Arm::Right)
        .map(|t| (dataset.frames(t).expect("frames").len(), t.name.clone()))
        .collect();
    by_length.sort();
    let last = by_length.len() - 1;
    [0, last / 2, last]
        .into_iter()
        .map(|i| by_length[i].1.clone())
        .collect()
}

fn trial_solve(c: &mut Criterion) {
    let profile = RobotProfile::default_robot();
    let dataset = Dataset::load(Path::new(DEFAULT_DATA_DIR)).expect("the shipped trials");
    let systems: Vec<System> = trials(&dataset)
        .iter()
        .map(|t| system(&dataset, &profile, t))
        .collect();
    let mut group = c.benchmark_group("trial_ik_solve");
    for s in &systems {
        let (mut factor, mut banded) = (Vec::new(), Vec::new());
        solve_banded(s, &mut factor, &mut banded);
        let symbolic = SymbolicLlt::try_new(s.csc(), Side::Lower).expect("symbolic");
        let (mut values, mut sparse) = (Vec::new(), vec![0.0; s.m]);
        solve_faer(s, Some(&symbolic), &mut values, &mut sparse);
        let size = banded.iter().fold(0.0f64, |a, x| a.max(x.abs()));
        let gap = banded
            .iter()
            .zip(&sparse)
            .fold(0.0f64, |a, (x, y)| a.max((x - y).abs()));
        eprintln!(
            "{}: {} frames × {} free joints = {} unknowns, half-bandwidth {}; \
             |banded − faer| / |x|max = {:.1e}",
            s.name,
            s.frames,
            s.free,
            s.m,
            s.bw,
            gap / size
        );
        let id = format!("{}x{}", s.frames, s.free);
        group.bench_with_input(BenchmarkId::new("banded", &id), s, |b, s| {
            b.iter(|| solve_banded(black_box(s), &mut factor, &mut banded))
        });
        group.bench_with_input(BenchmarkId::new("faer_sparse", &id), s, |b, s| {
            b.iter(|| solve_faer(black_box(s), Some(&symbolic), &mut values, &mut sparse))
        });
        group.bench_with_input(BenchmarkId::new("faer_sparse_symbolic", &id), s, |b, s| {
            b.iter(|| solve_faer(black_box(s), None, &mut values, &mut sparse))
        });
    }
    group.finish();
}

criterion_group!(benches, trial_solve);
criterion_main!(benches);
