//! The correction's tests: its functions, Jacobian, weights and both band searches.

use nalgebra::{DMatrix, Vector3};

use super::band::hand_rows_per_mm2;
use super::functions::{correction_functions, gauss_legendre, legendre};
use super::problem::{CorrectionProblem, StartPath, rows_per_knot};
use super::settings::LIMIT_WEIGHT;
use super::*;
use crate::motion::{GRID_SAMPLES, Interpolant, Trajectory};
use crate::robot::fingertip::{chord_removed_rms, fingertip_path};
use crate::robot::{RobotData, RobotModel};

/// A smooth rest-to-rest reach for `model`, varied by `p`: minimum-jerk between two postures
/// inside the limits plus two bumps that vanish with their slope at both ends.
pub(crate) fn synthetic_trajectory(model: &RobotModel, p: usize) -> Trajectory {
    let nv = model.nv();
    let (lo, hi) = (model.lower_limits(), model.upper_limits());
    let pf = p as f64;
    let samples = DMatrix::from_fn(GRID_SAMPLES, nv, |k, j| {
        let (mid, range) = if lo[j].is_finite() && hi[j].is_finite() {
            (0.5 * (lo[j] + hi[j]), hi[j] - lo[j])
        } else {
            (0.0, 2.0)
        };
        let jf = j as f64;
        let s = k as f64 / (GRID_SAMPLES - 1) as f64;
        let start = mid + 0.1 * range * (1.3 * pf + jf).sin();
        let end = mid + 0.12 * range * (0.7 * pf + 2.0 * jf).cos();
        let min_jerk = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
        let bump = (std::f64::consts::PI * s).sin().powi(2);
        start
            + (end - start) * min_jerk
            + 0.03
                * range
                * bump
                * ((0.9 * pf + jf).sin()
                    + (1.7 * pf + 0.5 * jf).cos() * (2.0 * std::f64::consts::PI * s).sin())
    });
    Trajectory::new(1.0 + 0.1 * (p % 3) as f64, samples).expect("valid synthetic trajectory")
}

fn model() -> RobotModel {
    RobotModel::default_robot()
}

/// `hand_path` moved by (1, −2, 0.5) cm: an anchor the start is off by a few centimetres.
pub(crate) fn shifted(hand_path: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
    hand_path
        .iter()
        .map(|x| x + Vector3::new(0.01, -0.02, 0.005))
        .collect()
}

#[test]
fn corrections_vanish_with_their_slope_at_both_ends_on_the_spline() {
    let grid = Interpolant::grid();
    for phi in correction_functions() {
        let l = grid.boundary_functionals(phi);
        for v in l {
            assert!(v.abs() < 1e-12, "{l:?}");
        }
        assert!((phi.iter().fold(0.0_f64, |p, v| p.max(v.abs())) - 1.0).abs() < 1e-12);
    }
    assert!((legendre(3, 0.5) - (-0.4375)).abs() < 1e-15);
}

#[test]
fn the_jacobian_matches_finite_differences_of_the_residuals() {
    let model = model();
    let mut data = model.make_data();
    let start = synthetic_trajectory(&model, 1);
    let anchor = shifted(&fingertip_path(&model, &mut data, start.samples()).unwrap());
    // both smoothness terms (the evolution's accelerations and a request's jerks), and a
    // request's every second knot
    for (smoothing, knot_stride, dynamics_nodes) in [
        (Smoothing::Acceleration(ACCELERATION_PENALTY), 1, 0),
        (Smoothing::Jerk(REQUEST_JERK_PENALTY), 1, 0),
        (Smoothing::Jerk(REQUEST_JERK_PENALTY), 2, 0),
        (
            Smoothing::Jerk(REQUEST_JERK_PENALTY),
            2,
            REQUEST_DYNAMICS_NODES,
        ),
    ] {
        let settings = CorrectionSettings {
            functions: MAX_CORRECTION_FUNCTIONS,
            smoothing,
            search: BandSearch::Ladder,
            knot_stride,
            dynamics_nodes,
            weight_scale: 1.0,
            edge_target: EDGE_TARGET,
            kernels: Kernels::Nalgebra,
            fine_damping_floor: 0.0,
        };
        let path = StartPath::new(&start, smoothing);
        let mut at_start = None;
        let mut problem =
            CorrectionProblem::new(&model, &mut data, &path, &anchor, &settings, &mut at_start);
        problem.weight = 100.0;
        problem.knot.sqrt_weights = [0.1; GRID_SAMPLES];
        let (m, n) = (problem.residual_count(), problem.variable_count());
        let z: Vec<f64> = (0..n).map(|i| 0.01 * ((i as f64) * 0.7).sin()).collect();
        let mut r = vec![0.0; m];
        let mut jac = DMatrix::zeros(m, n);
        problem.evaluate(&z, &mut r, &mut jac).unwrap();
        // a trial point's residuals without the partials: the same to round-off
        let mut only = vec![0.0; m];
        problem.residuals_only(&z, &mut only).unwrap();
        for (i, (x, y)) in r.iter().zip(&only).enumerate() {
            assert!(
                (x - y).abs() <= 1e-12 * (1.0 + x.abs()),
                "row {i}: {x} vs {y}"
            );
        }
        let (mut rp, mut rm) = (vec![0.0; m], vec![0.0; m]);
        let mut scratch = DMatrix::zeros(m, n);
        let eps = 1e-6;
        for c in 0..n {
            let mut zp = z.clone();
            zp[c] += eps;
            problem.evaluate(&zp, &mut rp, &mut scratch).unwrap();
            let mut zm = z.clone();
            zm[c] -= eps;
            problem.evaluate(&zm, &mut rm, &mut scratch).unwrap();
            for i in 0..m {
                let fd = (rp[i] - rm[i]) / (2.0 * eps);
                let scale = 1.0 + fd.abs().max(jac[(i, c)].abs());
                assert!(
                    (fd - jac[(i, c)]).abs() <= 1e-5 * scale,
                    "row {i} column {c}: analytic {} vs central difference {fd}",
                    jac[(i, c)]
                );
            }
        }
        // the start's rows are shared between weights: a second weight's evaluation at z = 0 from
        // them has the bits of a fresh one
        let zero = vec![0.0; n];
        problem.evaluate(&zero, &mut r, &mut jac).unwrap();
        assert!(
            problem.at_start.is_some(),
            "the first evaluation at z = 0 is kept"
        );
        problem.weight = 400.0;
        problem.evaluate(&zero, &mut rp, &mut scratch).unwrap();
        *problem.at_start = None;
        problem.evaluate(&zero, &mut rm, &mut jac).unwrap();
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&rp), bits(&rm));
        assert_eq!(bits(scratch.as_slice()), bits(jac.as_slice()));
        assert_ne!(bits(&rp), bits(&r), "the hand rows follow the weight");
    }
}

#[test]
fn the_gauss_legendre_rule_integrates_polynomials_of_degree_2n_minus_1_exactly() {
    for n in [1, 2, 5, 10, REQUEST_DYNAMICS_NODES, 33] {
        let (s, w) = gauss_legendre(n);
        assert!(s[0] > 0.0 && s[n - 1] < 1.0 && s.windows(2).all(|p| p[0] < p[1]));
        let rule = |d: usize| -> f64 { s.iter().zip(&w).map(|(s, w)| w * s.powi(d as i32)).sum() };
        for d in 0..2 * n {
            let exact = 1.0 / (d as f64 + 1.0);
            assert!(
                (rule(d) - exact).abs() <= 1e-14,
                "{n} nodes, s^{d}: {} against {exact}",
                rule(d)
            );
        }
        // and no more: degree 2n is not exact
        let d = 2 * n;
        assert!(
            (rule(d) - 1.0 / (d as f64 + 1.0)).abs() > 1e-15 * rule(d),
            "{n} nodes"
        );
    }
}

/// `(½‖torque rows‖², ‖hand rows‖²)` of `problem` at `z`, at hand weight 1.
fn torque_and_hand(problem: &mut CorrectionProblem<'_>, z: &[f64]) -> (f64, f64) {
    let mut r = vec![0.0; problem.residual_count()];
    problem.residuals_only(z, &mut r).unwrap();
    let layout = problem.layout;
    let (mut torque, mut hand) = (0.0, 0.0);
    for node in 0..layout.nodes {
        let (t, h) = (layout.torque_row(node), layout.hand_row(node));
        torque += r[t..t + layout.nv].iter().map(|v| v * v).sum::<f64>();
        hand += r[h..h + 3].iter().map(|v| v * v).sum::<f64>();
    }
    (0.5 * torque, hand)
}

#[test]
fn on_gauss_legendre_nodes_the_torque_and_hand_integrals_are_those_of_every_knot() {
    let model = model();
    let mut data = model.make_data();
    for p in 0..3 {
        let start = synthetic_trajectory(&model, p);
        let hand_path = fingertip_path(&model, &mut data, start.samples()).unwrap();
        let shifted = shifted(&hand_path);
        let path = StartPath::new(&start, Smoothing::Jerk(REQUEST_JERK_PENALTY));
        let n = model.nv() * REQUEST_CORRECTION_FUNCTIONS;
        let z: Vec<f64> = (0..n).map(|i| 0.02 * ((i as f64) * 0.7).sin()).collect();
        let every_knot = CorrectionSettings {
            knot_stride: 1,
            dynamics_nodes: 0,
            ..CorrectionSettings::REQUEST
        };
        for anchor in [&hand_path, &shifted] {
            let (mut at_start, mut at_knots) = (None, None);
            let mut knots = CorrectionProblem::new(
                &model,
                &mut data,
                &path,
                anchor,
                &every_knot,
                &mut at_knots,
            );
            let reference = [
                torque_and_hand(&mut knots, &vec![0.0; n]),
                torque_and_hand(&mut knots, &z),
            ];
            let mut data = model.make_data();
            let mut nodes = CorrectionProblem::new(
                &model,
                &mut data,
                &path,
                anchor,
                &CorrectionSettings::REQUEST,
                &mut at_start,
            );
            assert_eq!(nodes.layout.nodes, REQUEST_DYNAMICS_NODES);
            let ours = [
                torque_and_hand(&mut nodes, &vec![0.0; n]),
                torque_and_hand(&mut nodes, &z),
            ];
            for (i, ((t, h), (t_ref, h_ref))) in ours.into_iter().zip(reference).enumerate() {
                assert!(
                    (t - t_ref).abs() <= 1e-3 * t_ref,
                    "reach {p}, point {i}: torque {t} against {t_ref}"
                );
                if h_ref == 0.0 {
                    // the start on its own hand path: zero on the knots, between them the
                    // anchor's spline against the start's (measured 1e-18 to 2e-17 m²·s)
                    assert!(h <= 1e-14, "reach {p}: hand {h} at the start");
                } else {
                    // measured within 8e-7 (the torque within 5e-4: the knots' trapezoid
                    // rule is the coarser of the two)
                    assert!(
                        (h - h_ref).abs() <= 1e-5 * h_ref,
                        "reach {p}, point {i}: hand {h} against {h_ref}"
                    );
                }
            }
        }
    }
}

#[test]
fn the_torque_scale_multiplies_the_ladder_and_the_limit_weight_by_its_root() {
    let model = model();
    let mut data = model.make_data();
    let start = synthetic_trajectory(&model, 0);
    let anchor = fingertip_path(&model, &mut data, start.samples()).unwrap();
    let settings = CorrectionSettings::EVOLUTION.with_torque_scale(16.0);
    assert_eq!(settings.weight_scale, 4.0);
    assert_eq!(
        CorrectionSettings::EVOLUTION.with_torque_scale(1.0),
        CorrectionSettings::EVOLUTION
    );
    let path = StartPath::new(&start, settings.smoothing);
    let mut at_start = None;
    let problem =
        CorrectionProblem::new(&model, &mut data, &path, &anchor, &settings, &mut at_start);
    assert_eq!(problem.limit_weight, 4.0 * LIMIT_WEIGHT);
    // the ladder's weights are the table's times 4: the returned one is among them
    let out = correct_in_band(
        &model,
        &mut data,
        &start,
        &anchor,
        5.0,
        &OptimizerOptions::default(),
        &settings,
    )
    .unwrap();
    assert!(
        CORRECTION_WEIGHTS.iter().any(|w| 4.0 * w == out.weight),
        "{} is not a scaled ladder weight",
        out.weight
    );
}

#[test]
fn a_correction_keeps_the_ends_the_band_and_never_leaves_the_start_costlier() {
    let model = model();
    let mut data = model.make_data();
    for p in 0..3 {
        let start = synthetic_trajectory(&model, p);
        let anchor = fingertip_path(&model, &mut data, start.samples()).unwrap();
        let out = correct_in_band(
            &model,
            &mut data,
            &start,
            &anchor,
            5.0,
            &OptimizerOptions::default(),
            &CorrectionSettings::REQUEST,
        )
        .unwrap();
        let (s, c) = (start.samples(), out.trajectory.samples());
        let grid = Interpolant::grid();
        for j in 0..model.nv() {
            let (ls, lc) = (
                grid.boundary_functionals(s.column(j).as_slice()),
                grid.boundary_functionals(c.column(j).as_slice()),
            );
            for i in 0..4 {
                assert!((ls[i] - lc[i]).abs() < 1e-9, "joint {j}: {ls:?} vs {lc:?}");
            }
        }
        assert!(out.path_deviation_mm <= 5.0 || !out.feasible);
        let recomputed =
            1e3 * chord_removed_rms(&fingertip_path(&model, &mut data, c).unwrap(), &anchor);
        assert!((recomputed - out.path_deviation_mm).abs() < 1e-9);
        assert!(
            (out.initial_cost - crate::database::torque_cost(&model, &mut data, &start).unwrap())
                .abs()
                < 1e-12
        );
        if out.feasible {
            assert!(
                out.cost < out.initial_cost,
                "reach {p}: {} ≥ {}",
                out.cost,
                out.initial_cost
            );
        }
    }
}

#[test]
fn the_in_step_search_ends_on_the_band_edge_at_a_stationary_point_of_its_weight() {
    let model = model();
    let mut data = model.make_data();
    let nv = model.nv();
    let n = nv * REQUEST_CORRECTION_FUNCTIONS;
    let options = OptimizerOptions {
        tolerance: 1e-3,
        ..OptimizerOptions::default()
    };
    let mut binding = 0;
    for p in 0..3 {
        let start = synthetic_trajectory(&model, p);
        let anchor = fingertip_path(&model, &mut data, start.samples()).unwrap();
        let path = StartPath::new(&start, Smoothing::Jerk(REQUEST_JERK_PENALTY));
        let duration = path.duration;
        for band in [1.0, 4.0] {
            // through the public entry: feasible, inside, cheaper than the start
            let out = correct_in_band(
                &model,
                &mut data,
                &start,
                &anchor,
                band,
                &options,
                &CorrectionSettings::REQUEST,
            )
            .unwrap();
            assert!(out.feasible, "reach {p}, band {band}: {out:?}");
            assert!(out.path_deviation_mm <= band && out.cost < out.initial_cost);
            // the solver itself, on every knot: the edge, and no descent left at its weight
            let mut at_start = None;
            // every knot: the fixed point of the objective the result is measured on
            let every_knot = CorrectionSettings {
                knot_stride: 1,
                dynamics_nodes: 0,
                ..CorrectionSettings::REQUEST
            };
            let mut problem = CorrectionProblem::new(
                &model,
                &mut data,
                &path,
                &anchor,
                &every_knot,
                &mut at_start,
            );
            let per_mm2 = hand_rows_per_mm2(duration);
            let target = per_mm2 * (EDGE_TARGET * band).powi(2);
            let mut z = vec![0.0; n];
            // a tight tolerance: the fixed point itself, not where a request stops
            let report = band_edge::solve_on_edge(
                &mut problem,
                &mut z,
                target,
                per_mm2 * band * band,
                &OptimizerOptions {
                    tolerance: 1e-7,
                    max_iterations: 400,
                    ..OptimizerOptions::default()
                },
            )
            .unwrap();
            let m = problem.residual_count();
            let (mut r, mut jac) = (vec![0.0; m], DMatrix::zeros(m, n));
            problem.evaluate(&z, &mut r, &mut jac).unwrap();
            let hand: f64 = (0..m)
                .filter(|row| (nv..nv + 3).contains(&(row % rows_per_knot(nv))))
                .map(|row| r[row] * r[row])
                .sum();
            assert!(
                hand <= per_mm2 * band * band,
                "reach {p}, band {band}: outside"
            );
            if report.weight == 0.0 {
                continue;
            }
            binding += 1;
            assert!(
                hand >= 0.9 * target,
                "reach {p}, band {band}: {hand:e} is not on the edge {target:e}"
            );
            // a KKT point: the penalised problem at the returned weight, solved tightly from
            // the result, has nothing left to gain
            problem.weight = report.weight;
            let mut tight = z.clone();
            let (lower, upper) = (vec![f64::NEG_INFINITY; n], vec![f64::INFINITY; n]);
            let polished = minimize_bounded(
                &mut problem,
                &mut tight,
                &lower,
                &upper,
                &OptimizerOptions {
                    tolerance: 1e-9,
                    max_iterations: 200,
                    ..OptimizerOptions::default()
                },
                &mut OptimizerWorkspace::new(m, n),
            )
            .unwrap();
            let gain = (polished.initial_cost - polished.cost) / polished.initial_cost;
            assert!(
                gain < 1e-4,
                "reach {p}, band {band}: {gain:e} of the penalised cost left at ω {}",
                report.weight
            );
        }
    }
    assert!(binding > 0, "no case where the band binds");
}

/// Both kernels solved tightly from the same start end on the band's edge at the same torque:
/// measured within 1e-11 to 1.5e-3 of each other (the in-step search's slow last iterations on
/// the edge, 76 to 142 of them at this tolerance, end where rounding lets them), the hand within
/// 0.00003 mm.
#[test]
fn a_request_s_fused_kernels_end_where_nalgebra_s_do() {
    let model = model();
    let mut data = model.make_data();
    let tight = OptimizerOptions {
        tolerance: 1e-8,
        max_iterations: 400,
        ..OptimizerOptions::default()
    };
    for p in 0..3 {
        let start = synthetic_trajectory(&model, p);
        let anchor = fingertip_path(&model, &mut data, start.samples()).unwrap();
        for band in [1.0, 3.4] {
            let [fused, nalgebra] = [Kernels::Fused, Kernels::Nalgebra].map(|kernels| {
                correct_in_band(
                    &model,
                    &mut data,
                    &start,
                    &anchor,
                    band,
                    &tight,
                    &CorrectionSettings {
                        kernels,
                        ..CorrectionSettings::REQUEST
                    },
                )
                .unwrap()
            });
            assert!(
                fused.feasible && nalgebra.feasible,
                "reach {p}, band {band}"
            );
            let cost = (fused.cost - nalgebra.cost).abs() / nalgebra.cost;
            assert!(
                cost < 5e-3,
                "reach {p}, band {band}: torque {} against {}",
                fused.cost,
                nalgebra.cost
            );
            assert!(
                (fused.path_deviation_mm - nalgebra.path_deviation_mm).abs() < 0.01,
                "reach {p}, band {band}: hand {} against {} mm",
                fused.path_deviation_mm,
                nalgebra.path_deviation_mm
            );
        }
    }
}

#[test]
fn a_correction_at_a_given_start_cost_is_the_one_that_costs_its_start() {
    let model = model();
    let mut data = model.make_data();
    let start = synthetic_trajectory(&model, 1);
    let anchor = fingertip_path(&model, &mut data, start.samples()).unwrap();
    let cost = crate::database::torque_cost(&model, &mut data, &start).unwrap();
    let options = OptimizerOptions::default();
    let settings = CorrectionSettings::REQUEST;
    let own = correct_in_band(&model, &mut data, &start, &anchor, 3.0, &options, &settings)
        .expect("corrects");
    let given = correct_in_band_at_cost(
        &model, &mut data, &start, cost, &anchor, 3.0, &options, &settings,
    )
    .expect("corrects");
    assert_eq!(own.initial_cost.to_bits(), cost.to_bits());
    assert_eq!(given.initial_cost.to_bits(), cost.to_bits());
    assert_eq!(given.trajectory.samples(), own.trajectory.samples());
    assert_eq!(given.cost.to_bits(), own.cost.to_bits());
    // the start's cost is the caller's: it is what the correction is judged against
    let claimed = correct_in_band_at_cost(
        &model,
        &mut data,
        &start,
        2.0 * cost,
        &anchor,
        3.0,
        &options,
        &settings,
    )
    .expect("corrects");
    assert_eq!(claimed.initial_cost, 2.0 * cost);
    // a wrong anchor is refused before anything is solved, by both
    let short = &anchor[..GRID_SAMPLES - 1];
    for result in [
        correct_in_band(&model, &mut data, &start, short, 3.0, &options, &settings),
        correct_in_band_at_cost(
            &model, &mut data, &start, cost, short, 3.0, &options, &settings,
        ),
    ] {
        assert!(
            matches!(
                result,
                Err(CorrectError::Dimension {
                    name: "anchor path",
                    ..
                })
            ),
            "{:?}",
            result.map(|c| c.cost)
        );
    }
}

/// A request's correction (its settings and tolerance) of `start` within `band` mm of its own hand
/// path, with the fine solve's damping floor `fine_damping_floor`.
fn request_correction_with_floor(
    model: &RobotModel,
    data: &mut RobotData,
    start: &Trajectory,
    band: f64,
    fine_damping_floor: f64,
) -> Correction {
    let anchor = fingertip_path(model, data, start.samples()).unwrap();
    correct_in_band(
        model,
        data,
        start,
        &anchor,
        band,
        &OptimizerOptions {
            tolerance: crate::generate::optimize::REQUEST_TOLERANCE,
            ..OptimizerOptions::default()
        },
        &CorrectionSettings {
            fine_damping_floor,
            ..CorrectionSettings::REQUEST
        },
    )
    .unwrap()
}

/// A request's damping floor ([`CorrectionSettings::fine_damping_floor`]) changes where its solve
/// stops, not what it finds: at the request's tolerance, with and without it, the same reaches end
/// inside the band at the same torque to 0.5 % (measured: the same bits on four of these six,
/// within 0.06 % on the others).
#[test]
fn a_request_s_damping_floor_ends_where_the_solve_without_it_does() {
    let model = model();
    let mut data = model.make_data();
    const { assert!(CorrectionSettings::REQUEST.fine_damping_floor > 0.0) };
    const { assert!(CorrectionSettings::EVOLUTION.fine_damping_floor == 0.0) };
    for p in 0..3 {
        let start = synthetic_trajectory(&model, p);
        for band in [1.0, 3.4] {
            let [floored, free] = [CorrectionSettings::REQUEST.fine_damping_floor, 0.0]
                .map(|floor| request_correction_with_floor(&model, &mut data, &start, band, floor));
            assert!(floored.feasible && free.feasible, "reach {p}, band {band}");
            assert!(floored.path_deviation_mm <= band, "reach {p}, band {band}");
            assert!(
                floored.cost < floored.initial_cost,
                "reach {p}, band {band}"
            );
            let cost = (floored.cost - free.cost).abs() / free.cost;
            assert!(
                cost < 5e-3,
                "reach {p}, band {band}: torque {} against {}",
                floored.cost,
                free.cost
            );
        }
    }
}

/// A solve the floor stops outside the band goes on without it: with a floor no step can pass
/// (10⁶, the steps vanish) the narrow band's solve runs out of iterations outside it, and the
/// correction returned is the unfloored solve's from there, inside the band at the free solve's
/// torque to 0.5 % (measured: 10.4941 against 10.4974).
#[test]
fn a_solve_its_damping_floor_leaves_outside_the_band_goes_on_without_it() {
    let model = model();
    let mut data = model.make_data();
    let start = synthetic_trajectory(&model, 0);
    let band = 0.3;
    let [stiff, free] = [1e6, 0.0]
        .map(|floor| request_correction_with_floor(&model, &mut data, &start, band, floor));
    assert!(
        stiff.feasible && stiff.path_deviation_mm <= band,
        "{}",
        stiff.path_deviation_mm
    );
    // the floored solve used all its iterations before the rest went on
    assert!(
        stiff.iterations > OptimizerOptions::default().max_iterations,
        "{}",
        stiff.iterations
    );
    let cost = (stiff.cost - free.cost).abs() / free.cost;
    assert!(cost < 5e-3, "torque {} against {}", stiff.cost, free.cost);
}
