//! Online generation (eq. 5) on a synthetic snapshot of real reaches of the default robot.

use crate::generate_common;

use std::sync::OnceLock;

use evomotion::generate::{
    GenerateError, GenerateRequest, GenerateResponse, LIMITS, StartState, generate, point_count,
    synthesize,
};
use evomotion::motion::{GRID_SAMPLES, Interpolant};
use evomotion::robot::{rnea, tip_position};
use evomotion::snapshot::Snapshot;
use generate_common::synthetic_snapshot;

fn general() -> &'static Snapshot {
    static SNAPSHOT: OnceLock<Snapshot> = OnceLock::new();
    SNAPSHOT.get_or_init(|| synthetic_snapshot("general:6"))
}

fn clustered() -> &'static Snapshot {
    static SNAPSHOT: OnceLock<Snapshot> = OnceLock::new();
    SNAPSHOT.get_or_init(|| synthetic_snapshot("type1"))
}

/// Targets between and around the synthetic conditions (none of them equal to a condition).
fn workspace_targets() -> Vec<[f64; 3]> {
    let mut targets = Vec::new();
    for &x in &[0.30, 0.34, 0.40, 0.43] {
        for &y in &[-0.30, -0.18, -0.04] {
            for &z in &[0.05, 0.17] {
                targets.push([x, y, z]);
            }
        }
    }
    targets
}

fn ok(snapshot: &Snapshot, request: &GenerateRequest) -> GenerateResponse {
    generate(snapshot, request).unwrap_or_else(|e| panic!("request {request:?} failed: {e}"))
}

fn non_rest_request() -> GenerateRequest {
    let nv = 7;
    let start: Vec<f64> = generate_common::rest_posture()
        .iter()
        .enumerate()
        .map(|(j, q)| q + 0.05 * (j as f64 - 3.0) / 3.0)
        .collect();
    GenerateRequest {
        target: [0.38, -0.2, 0.1],
        duration: Some(1.3),
        rate_hz: Some(250.0),
        start: Some(StartState {
            positions: start,
            velocities: Some((0..nv).map(|j| 0.1 * (j as f64 - 2.5)).collect()),
        }),
        end_velocities: Some((0..nv).map(|j| -0.05 * (j as f64 - 3.0)).collect()),
        optimize: false,
        max_path_deviation_mm: None,
        synthesis: Default::default(),
    }
}

fn assert_close(a: f64, b: f64, tol: f64, what: &str) {
    assert!((a - b).abs() <= tol, "{what}: {a} vs {b} (tolerance {tol})");
}

#[test]
fn boundary_conditions_hold_for_a_non_rest_start_and_non_zero_end_velocities() {
    for snapshot in [general(), clustered()] {
        let request = non_rest_request();
        let start = request.start.clone().expect("start given");
        let v0 = start.velocities.clone().expect("velocities given");
        let vf = request
            .end_velocities
            .clone()
            .expect("end velocities given");
        let model = snapshot.model().as_ref();
        let mut data = model.make_data();
        let synthesis =
            synthesize(model, &mut data, snapshot.database(), &request).expect("synthesis");
        let t = synthesis.trajectory.duration();
        let samples = &synthesis.trajectory.samples();
        let d1 = Interpolant::grid().d1();
        let last = GRID_SAMPLES - 1;
        for j in 0..model.nv() {
            let column: Vec<f64> = samples.column(j).iter().copied().collect();
            let slope0: f64 = (0..GRID_SAMPLES).map(|k| d1[(0, k)] * column[k]).sum();
            let slope1: f64 = (0..GRID_SAMPLES).map(|k| d1[(last, k)] * column[k]).sum();
            assert_close(column[0], start.positions[j], 1e-9, "q(0)");
            assert_close(slope0 / t, v0[j], 1e-9, "q̇(0)");
            assert_close(slope1 / t, vf[j], 1e-9, "q̇(T)");
        }
        // and the returned samples carry the same boundary state
        let response = ok(snapshot, &request);
        let first = response.points.first().expect("points");
        let end = response.points.last().expect("points");
        assert_eq!(first.time_from_start, 0.0);
        assert_close(end.time_from_start, 1.3, 1e-12, "last time");
        for j in 0..model.nv() {
            assert_close(
                first.positions[j],
                start.positions[j],
                1e-9,
                "first position",
            );
            assert_close(first.velocities[j], v0[j], 1e-9, "first velocity");
            assert_close(end.velocities[j], vf[j], 1e-9, "last velocity");
            assert_close(end.positions[j], samples[(last, j)], 1e-9, "last position");
        }
        assert!(response.measures.reach_error <= 1e-3);
    }
}

#[test]
fn default_start_is_the_rest_posture_at_rest_and_ends_at_rest() {
    let snapshot = general();
    let response = ok(snapshot, &GenerateRequest::to_target([0.35, -0.15, 0.1]));
    let rest = snapshot.database().rest_posture();
    let first = response.points.first().expect("points");
    let end = response.points.last().expect("points");
    for (j, &q) in rest.iter().enumerate() {
        assert_close(first.positions[j], q, 1e-9, "rest position");
        assert_close(first.velocities[j], 0.0, 1e-9, "start velocity");
        assert_close(end.velocities[j], 0.0, 1e-9, "end velocity");
    }
}

#[test]
fn reach_error_is_within_one_millimetre_on_a_grid_of_reachable_targets() {
    for snapshot in [general(), clustered()] {
        let model = snapshot.model().as_ref();
        let mut data = model.make_data();
        for target in workspace_targets() {
            let response = ok(snapshot, &GenerateRequest::to_target(target));
            let end = response.points.last().expect("points");
            let tip = tip_position(model, &mut data, end.positions).expect("fk");
            let error = ((tip[0] - target[0]).powi(2)
                + (tip[1] - target[1]).powi(2)
                + (tip[2] - target[2]).powi(2))
            .sqrt();
            assert!(error <= 1e-3, "target {target:?}: reach error {error} m");
            assert_close(
                response.measures.reach_error,
                error,
                1e-12,
                "reported reach error",
            );
        }
    }
}

#[test]
fn every_sample_lies_within_the_joint_limits() {
    for snapshot in [general(), clustered()] {
        let model = snapshot.model().as_ref();
        let (lower, upper) = (model.lower_limits(), model.upper_limits());
        let mut requests: Vec<GenerateRequest> = workspace_targets()
            .into_iter()
            .map(GenerateRequest::to_target)
            .collect();
        requests.push(non_rest_request());
        for request in requests {
            let response = ok(snapshot, &request);
            for point in &response.points {
                for j in 0..model.nv() {
                    let q = point.positions[j];
                    assert!(
                        q >= lower[j] - 1e-9 && q <= upper[j] + 1e-9,
                        "joint {j} at t = {}: {q} outside [{}, {}]",
                        point.time_from_start,
                        lower[j],
                        upper[j]
                    );
                }
            }
        }
    }
}

#[test]
fn effort_is_inverse_dynamics_of_exactly_the_returned_samples() {
    let snapshot = general();
    let model = snapshot.model().as_ref();
    let mut data = model.make_data();
    let response = ok(snapshot, &non_rest_request());
    let mut peak = vec![0.0_f64; model.nv()];
    for point in &response.points {
        let tau = rnea(
            model,
            &mut data,
            point.positions,
            point.velocities,
            point.accelerations,
        )
        .expect("rnea");
        assert_eq!(tau, point.effort, "effort at t = {}", point.time_from_start);
        for (p, t) in peak.iter_mut().zip(tau) {
            *p = p.max(t.abs());
        }
    }
    assert_eq!(peak, response.measures.peak_effort);
    let times: Vec<f64> = response.points.iter().map(|p| p.time_from_start).collect();
    let efforts: Vec<Vec<f64>> = response.points.iter().map(|p| p.effort.to_vec()).collect();
    // the trapezoid rule written out here, independently of the library's quadrature
    let squared = |tau: &Vec<f64>| tau.iter().map(|t| t * t).sum::<f64>();
    let cost = 0.5
        * (1..times.len())
            .map(|k| {
                0.5 * (times[k] - times[k - 1]) * (squared(&efforts[k - 1]) + squared(&efforts[k]))
            })
            .sum::<f64>();
    assert_close(
        response.measures.torque_cost,
        cost,
        1e-9 * cost,
        "torque cost",
    );
    let exceeded: Vec<String> = model
        .joint_names()
        .iter()
        .zip(model.effort_limits())
        .zip(&peak)
        .filter(|((_, limit), p)| **p > **limit)
        .map(|((n, _), _)| n.clone())
        .collect();
    assert_eq!(response.measures.exceeded_joints, exceeded);
    assert_eq!(
        response.measures.effort_limit_exceeded,
        !exceeded.is_empty()
    );
}

#[test]
fn velocities_and_accelerations_agree_with_finite_differences_of_positions() {
    let snapshot = general();
    let mut request = non_rest_request();
    request.rate_hz = Some(1000.0);
    let response = ok(snapshot, &request);
    let h = 1e-3;
    let points: Vec<_> = response.points.iter().collect();
    let mut worst_v = 0.0_f64;
    let mut worst_a = 0.0_f64;
    let mut scale_v = 0.0_f64;
    let mut scale_a = 0.0_f64;
    for k in 1..points.len() - 2 {
        assert_close(
            points[k + 1].time_from_start - points[k].time_from_start,
            h,
            1e-12,
            "step",
        );
        for j in 0..7 {
            let (qm, q, qp) = (
                points[k - 1].positions[j],
                points[k].positions[j],
                points[k + 1].positions[j],
            );
            let v = (qp - qm) / (2.0 * h);
            let a = (qp - 2.0 * q + qm) / (h * h);
            worst_v = worst_v.max((v - points[k].velocities[j]).abs());
            worst_a = worst_a.max((a - points[k].accelerations[j]).abs());
            scale_v = scale_v.max(points[k].velocities[j].abs());
            scale_a = scale_a.max(points[k].accelerations[j].abs());
        }
    }
    // central differences of a cubic spline: O(h²) error in q̇, O(h) at knots in q̈ (jerk jumps)
    assert!(
        worst_v <= 1e-4 * scale_v.max(1.0),
        "velocity mismatch {worst_v} (scale {scale_v})"
    );
    assert!(
        worst_a <= 1e-2 * scale_a.max(1.0),
        "acceleration mismatch {worst_a} (scale {scale_a})"
    );
}

#[test]
fn the_same_request_gives_the_same_bytes_even_from_a_reloaded_snapshot() {
    let snapshot = general();
    let request = non_rest_request();
    let a = serde_json::to_vec(&ok(snapshot, &request)).expect("serialise");
    let b = serde_json::to_vec(&ok(snapshot, &request)).expect("serialise");
    assert_eq!(a, b);
    let reloaded = Snapshot::from_json_bytes(&snapshot.to_json_bytes()).expect("reload");
    let c = serde_json::to_vec(&ok(&reloaded, &request)).expect("serialise");
    assert_eq!(a, c);
}

#[test]
fn to_json_is_serde_json_written_into_one_buffer_that_never_grows() {
    let mut requests = vec![
        non_rest_request(),
        GenerateRequest::to_target([0.40, -0.18, 0.05]),
    ];
    requests[1].optimize = true;
    let mut longest = GenerateRequest::to_target([0.34, -0.04, 0.17]);
    longest.duration = Some(LIMITS.max_duration);
    longest.rate_hz = Some(LIMITS.max_rate_hz);
    requests.push(longest);
    for request in &requests {
        let answer = ok(general(), request);
        let json = answer.to_json().expect("serialise");
        assert_eq!(json, serde_json::to_vec(&answer).expect("serialise"));
        // a vector that grew would have a capacity of its own choosing
        assert_eq!(json.capacity(), answer.json_capacity(), "{request:?}");
        assert!(
            json.len() * 10 >= json.capacity() * 7,
            "{} of {}",
            json.len(),
            json.capacity()
        );
    }
}

#[test]
fn the_output_is_sampled_at_the_rate_with_the_last_point_exactly_at_t() {
    let snapshot = general();
    for (duration, rate, expected) in [(1.0, 100.0, 101), (1.234, 100.0, 125), (0.5, 7.0, 5)] {
        let mut request = GenerateRequest::to_target([0.35, -0.15, 0.1]);
        request.duration = Some(duration);
        request.rate_hz = Some(rate);
        let response = ok(snapshot, &request);
        assert_eq!(response.points.len(), expected, "{duration} s at {rate} Hz");
        assert_eq!(point_count(duration, rate), expected);
        let last = response.points.last().expect("points");
        assert_eq!(last.time_from_start, duration);
        for (k, p) in response.points.iter().take(expected - 1).enumerate() {
            assert_close(p.time_from_start, k as f64 / rate, 1e-12, "sample time");
        }
        assert_eq!(response.measures.duration, duration);
    }
    // the largest request the bounds allow is exactly the point limit
    let mut request = GenerateRequest::to_target([0.35, -0.15, 0.1]);
    request.duration = Some(LIMITS.max_duration);
    request.rate_hz = Some(LIMITS.max_rate_hz);
    assert_eq!(ok(snapshot, &request).points.len(), LIMITS.max_points);
}

#[test]
fn default_duration_is_the_distance_weighted_mean_of_the_selection() {
    let snapshot = general();
    let target = [0.33, -0.25, 0.08];
    let response = ok(snapshot, &GenerateRequest::to_target(target));
    let selection = snapshot.database().select(&target);
    let primitives = snapshot.database().primitives();
    let (mut num, mut den) = (0.0, 0.0);
    for (&i, &d) in selection.indices.iter().zip(&selection.distances) {
        let w = 1.0 / (d + evomotion::generate::WEIGHT_EPSILON);
        num += w * primitives[i].trajectory().duration();
        den += w;
    }
    assert_close(response.measures.duration, num / den, 1e-12, "duration");
    let ids: Vec<String> = selection
        .indices
        .iter()
        .map(|&i| primitives[i].id().to_string())
        .collect();
    assert_eq!(response.provenance.primitives, ids);
    assert_eq!(response.provenance.structure, "general:6");
    assert_eq!(response.provenance.cell, None);
    assert_eq!(response.provenance.pcs_used.len(), 7);
    // conditioned synthesis draws on every component the six primitives support (rank ≤ k − 1)
    assert!(
        response
            .provenance
            .pcs_used
            .iter()
            .all(|&m| m < selection.indices.len())
    );
    assert!(!response.provenance.optimized);
    assert_eq!(response.snapshot.id, snapshot.id());
    assert_eq!(response.snapshot.checksum, snapshot.checksum());
}

#[test]
fn clustered_answers_name_their_cell_and_use_at_most_two_components() {
    let snapshot = clustered();
    let target = [0.35, -0.15, 0.1];
    let response = ok(snapshot, &GenerateRequest::to_target(target));
    let selection = snapshot.database().select(&target);
    assert!(selection.cell.is_some());
    assert_eq!(response.provenance.cell, selection.cell);
    // three primitives per cell: rank ≤ 2 after centring
    assert!(
        response.provenance.pcs_used.iter().all(|&m| m <= 2),
        "{:?}",
        response.provenance.pcs_used
    );
}

#[test]
fn support_flags_targets_far_from_every_condition() {
    let snapshot = general();
    let inside = ok(snapshot, &GenerateRequest::to_target([0.36, -0.16, 0.12]));
    assert!(!inside.support.out_of_support);
    // reachable, but well above every condition (z of the conditions ≤ 0.22 m)
    let target = [0.2, -0.15, 0.5];
    let outside = ok(snapshot, &GenerateRequest::to_target(target));
    assert!(outside.support.out_of_support);
    let nearest = snapshot
        .database()
        .primitives()
        .iter()
        .map(|p| {
            ((p.condition()[0] - target[0]).powi(2)
                + (p.condition()[1] - target[1]).powi(2)
                + (p.condition()[2] - target[2]).powi(2))
            .sqrt()
        })
        .fold(f64::INFINITY, f64::min);
    assert_close(
        outside.support.nearest_condition_distance,
        nearest,
        1e-12,
        "nearest distance",
    );
    assert!(outside.measures.reach_error <= 1e-3);
}

#[test]
fn bad_requests_are_refused_with_the_right_typed_error() {
    let snapshot = general();
    let base = || GenerateRequest::to_target([0.35, -0.15, 0.1]);
    let rest = snapshot.database().rest_posture();
    type Case = (&'static str, GenerateRequest, fn(&GenerateError) -> bool);
    let mut cases: Vec<Case> = Vec::new();
    let mut r = base();
    r.target[1] = f64::NAN;
    cases.push((
        "nan target",
        r,
        |e| matches!(e, GenerateError::NonFinite { field, .. } if field == "target[1]"),
    ));
    let mut r = base();
    r.duration = Some(0.1);
    cases.push(("short duration", r, |e| matches!(e, GenerateError::DurationOutOfRange { min, max, .. } if *min == 0.2 && *max == 10.0)));
    let mut r = base();
    r.duration = Some(f64::INFINITY);
    cases.push((
        "infinite duration",
        r,
        |e| matches!(e, GenerateError::NonFinite { field, .. } if field == "duration"),
    ));
    let mut r = base();
    r.duration = Some(10.5);
    cases.push(("long duration", r, |e| {
        matches!(e, GenerateError::DurationOutOfRange { .. })
    }));
    let mut r = base();
    r.rate_hz = Some(0.5);
    cases.push(("low rate", r, |e| {
        matches!(e, GenerateError::RateOutOfRange { .. })
    }));
    let mut r = base();
    r.rate_hz = Some(5000.0);
    cases.push((
        "high rate",
        r,
        |e| matches!(e, GenerateError::RateOutOfRange { max, .. } if *max == 1000.0),
    ));
    let mut r = base();
    r.start = Some(StartState {
        positions: vec![0.0; 6],
        velocities: None,
    });
    cases.push(("short start", r, |e| matches!(e, GenerateError::Dimension { field, expected: 7, got: 6 } if field == "start.positions")));
    let mut r = base();
    let mut q = rest.clone();
    q[4] = -0.5; // elbow limits are [0, 2.531]
    r.start = Some(StartState {
        positions: q,
        velocities: None,
    });
    cases.push(("start outside limits", r, |e| matches!(e, GenerateError::StartOutsideLimits { joint, .. } if joint == "r_elbow_pitch")));
    let mut r = base();
    let mut q = rest.clone();
    q[2] = f64::NAN;
    r.start = Some(StartState {
        positions: q,
        velocities: None,
    });
    cases.push((
        "nan start",
        r,
        |e| matches!(e, GenerateError::NonFinite { field, .. } if field == "start.positions[2]"),
    ));
    let mut r = base();
    r.start = Some(StartState {
        positions: rest.clone(),
        velocities: Some(vec![0.0, 0.0, 0.0, 0.0, 9.0, 0.0, 0.0]),
    });
    cases.push(("fast start", r, |e| matches!(e, GenerateError::StartVelocityOutOfRange { joint, limit, .. } if joint == "r_elbow_pitch" && *limit == 4.0)));
    let mut r = base();
    r.end_velocities = Some(vec![0.0; 8]);
    cases.push(("long end velocities", r, |e| matches!(e, GenerateError::Dimension { field, expected: 7, got: 8 } if field == "end_velocities")));
    let mut r = base();
    r.end_velocities = Some(vec![-2.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    cases.push((
        "fast end",
        r,
        |e| matches!(e, GenerateError::EndVelocityOutOfRange { joint, .. } if joint == "waist_yaw"),
    ));
    cases.push(("unreachable", GenerateRequest::to_target([2.0, -0.15, 0.33]), |e| {
        matches!(e, GenerateError::Unreachable { closest_distance, .. } if *closest_distance > 1.0 && *closest_distance < 2.0)
    }));
    let mut r = base();
    let mut q = rest.clone();
    q[4] = 0.0; // elbow at its lower limit, moving further down: no motion can stay inside
    r.start = Some(StartState {
        positions: q,
        velocities: Some(vec![0.0, 0.0, 0.0, 0.0, -3.0, 0.0, 0.0]),
    });
    cases.push((
        "leaves limits",
        r,
        |e| matches!(e, GenerateError::LeavesJointLimits { joint, .. } if joint == "r_elbow_pitch"),
    ));
    for (name, request, expected) in cases {
        match generate(snapshot, &request) {
            Ok(_) => panic!("{name}: accepted"),
            Err(e) => {
                assert!(expected(&e), "{name}: wrong error {e:?}");
                assert!(
                    e.is_client_error(),
                    "{name}: {e} should be the caller's to fix"
                );
                let message = e.to_string();
                assert!(
                    message.chars().next().is_some_and(|c| c.is_lowercase()),
                    "{name}: {message}"
                );
            }
        }
    }
}

#[test]
fn unknown_fields_and_missing_targets_are_refused_by_the_parser() {
    let unknown = serde_json::from_str::<GenerateRequest>(r#"{"target":[0.3,0,0.1],"speed":2}"#);
    assert!(
        unknown
            .expect_err("unknown field")
            .to_string()
            .contains("speed")
    );
    let missing = serde_json::from_str::<GenerateRequest>(r#"{"duration":1.0}"#);
    assert!(
        missing
            .expect_err("missing target")
            .to_string()
            .contains("target")
    );
    let full: GenerateRequest = serde_json::from_str(
        r#"{"target":[0.3,0,0.1],"duration":1,"rate_hz":50,"start":{"positions":[0,0,0,0,1,0,0]},"optimize":true}"#,
    )
    .expect("a full request parses");
    assert!(full.optimize);
    assert_eq!(full.start.expect("start").velocities, None);
}

#[test]
fn optimize_keeps_the_boundary_conditions_and_lowers_the_torque_cost() {
    let snapshot = general();
    let mut request = GenerateRequest::to_target([0.38, -0.2, 0.1]);
    request.duration = Some(1.2);
    let plain = ok(snapshot, &request);
    request.optimize = true;
    let optimized = ok(snapshot, &request);
    assert!(
        optimized.provenance.optimized,
        "the optimiser's motion was not used: {:?}",
        optimized.provenance.optimization_note
    );
    assert_eq!(optimized.provenance.optimization_note, None);
    assert_eq!(plain.provenance.optimization_note, None);
    assert_eq!(optimized.points.len(), plain.points.len());
    let (a0, b0) = (
        plain.points.first().expect("points"),
        optimized.points.first().expect("points"),
    );
    let (a1, b1) = (
        plain.points.last().expect("points"),
        optimized.points.last().expect("points"),
    );
    for j in 0..7 {
        assert_close(b0.positions[j], a0.positions[j], 1e-9, "optimised q(0)");
        assert_close(b0.velocities[j], a0.velocities[j], 1e-9, "optimised q̇(0)");
        assert_close(b1.positions[j], a1.positions[j], 1e-9, "optimised q(T)");
        assert_close(b1.velocities[j], a1.velocities[j], 1e-9, "optimised q̇(T)");
    }
    assert!(
        optimized.measures.torque_cost < plain.measures.torque_cost,
        "optimised {} vs eq. 5 {}",
        optimized.measures.torque_cost,
        plain.measures.torque_cost
    );
    assert!(optimized.measures.reach_error <= 1e-3);
}

/// A shipped snapshot, loaded once per test binary through `cell`.
fn shipped(cell: &'static OnceLock<Snapshot>, name: &str) -> &'static Snapshot {
    cell.get_or_init(|| {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("db_snapshots")
            .join(name);
        Snapshot::load(&path).unwrap_or_else(|e| panic!("shipped {name} loads: {e}"))
    })
}

/// The shipped default snapshot: evolved retargeted human reaches, whose waist ends where it
/// started.
fn shipped_default() -> &'static Snapshot {
    static SNAPSHOT: OnceLock<Snapshot> = OnceLock::new();
    shipped(&SNAPSHOT, "default.json")
}

/// The shipped human database, whose waist never moves.
fn shipped_human() -> &'static Snapshot {
    static SNAPSHOT: OnceLock<Snapshot> = OnceLock::new();
    shipped(&SNAPSHOT, "human.json")
}

/// Answers to 18 targets from a start with the waist (joint 0) at 0 or 0.15 rad: the waist of
/// every point with `whole_path`, else of the last point, must stay at its start value.
fn the_waist_stays_at_its_start(snapshot: &Snapshot, whole_path: bool) {
    let rest = snapshot.database().rest_posture();
    let mut answered = 0;
    for &x in &[0.25, 0.32, 0.40] {
        for &y in &[-0.35, -0.2, -0.05] {
            for &(waist, z) in &[(0.0, 0.05), (0.15, 0.2)] {
                let mut start = rest.clone();
                start[0] = waist;
                let request = GenerateRequest {
                    target: [x, y, z],
                    duration: Some(1.2),
                    rate_hz: Some(100.0),
                    start: Some(StartState {
                        positions: start,
                        velocities: None,
                    }),
                    end_velocities: None,
                    optimize: false,
                    max_path_deviation_mm: None,
                    synthesis: Default::default(),
                };
                let Ok(response) = generate(snapshot, &request) else {
                    continue;
                };
                answered += 1;
                assert!(response.measures.reach_error <= LIMITS.reach_tolerance);
                let skip = if whole_path {
                    0
                } else {
                    response.points.len() - 1
                };
                for point in response.points.iter().skip(skip) {
                    assert!(
                        (point.positions[0] - waist).abs() < 1e-12,
                        "target {:?}: waist moved to {} at t = {}",
                        request.target,
                        point.positions[0],
                        point.time_from_start
                    );
                }
            }
        }
    }
    assert!(answered >= 12, "only {answered} of 18 targets answered");
}

/// The humans never turned the waist: on their database it stays where the motion starts.
#[test]
fn a_joint_no_selected_primitive_moves_stays_where_the_motion_starts() {
    let snapshot = shipped_human();
    // precondition of the test
    assert!(snapshot.database().primitives().iter().all(|p| {
        let path = p.trajectory().joint_path(0);
        path.iter().all(|&v| v == path[0])
    }));
    the_waist_stays_at_its_start(snapshot, true);
}

/// Evolution may turn the waist on the way, never at the ends: on the evolved default database
/// the final posture keeps the start's waist (the final-posture IK locks it).
#[test]
fn a_joint_every_selected_primitive_ends_where_it_started_ends_where_the_motion_starts() {
    let snapshot = shipped_default();
    // precondition of the test: some evolved primitive turns the waist on the way
    let primitives = snapshot.database().primitives();
    assert!(primitives.iter().all(|p| {
        let path = p.trajectory().joint_path(0);
        path[path.len() - 1] == path[0]
    }));
    assert!(primitives.iter().any(|p| {
        let path = p.trajectory().joint_path(0);
        path.iter().any(|&v| v != path[0])
    }));
    the_waist_stays_at_its_start(snapshot, false);
}

#[test]
fn an_optimisation_that_is_not_used_says_why() {
    let mut request = non_rest_request();
    request.optimize = true;
    // a band finer than the solve resolves (its closest: 0.002 mm): the synthesised motion comes
    // back, exactly, with the reason
    request.max_path_deviation_mm = Some(1e-6);
    let response = ok(general(), &request);
    assert!(!response.provenance.optimized);
    assert_eq!(response.provenance.path_deviation_mm, None);
    let note = response
        .provenance
        .optimization_note
        .as_deref()
        .expect("a note saying why");
    assert!(
        note.contains("within 0.000001 mm of the synthesised motion"),
        "{note}"
    );
    request.optimize = false;
    let plain = ok(general(), &request);
    assert_eq!(response.points, plain.points);
    assert_eq!(response.measures, plain.measures);
}

/// At a 0.001 mm band a request's answer is optimised, inside the band and cheaper: its solve's
/// steps after the first keep the request's damping floor (nearly undamped ones overshoot the
/// band, and without the floor the solve stops at 0.002 mm and the synthesis comes back).
#[test]
fn an_optimisation_in_a_very_narrow_band_ends_inside_it() {
    let mut request = non_rest_request();
    request.optimize = true;
    request.max_path_deviation_mm = Some(1e-3);
    let response = ok(general(), &request);
    assert!(
        response.provenance.optimized,
        "{:?}",
        response.provenance.optimization_note
    );
    let deviation = response.provenance.path_deviation_mm.expect("optimised");
    assert!(deviation <= 1e-3, "{deviation} mm");
    request.optimize = false;
    let plain = ok(general(), &request);
    assert!(response.measures.torque_cost < plain.measures.torque_cost);
}

/// `optimize: true` never returns a motion rougher than the bound every primitive meets, on the
/// shipped default's own reach targets (the unanchored line optimiser of before swung a light joint
/// here: roughness 0.22; the guard in the stage still refuses such a motion).
#[test]
fn optimize_never_returns_a_motion_rougher_than_the_primitives() {
    let snapshot = shipped_default();
    let mut optimized = 0;
    let targets = std::iter::once([0.45, -0.09, 0.08]).chain(
        snapshot
            .database()
            .primitives()
            .iter()
            .step_by(4)
            .map(|p| p.condition()),
    );
    for target in targets {
        let mut request = GenerateRequest::to_target(target);
        request.rate_hz = Some(100.0);
        request.optimize = true;
        let Ok(answer) = generate(snapshot, &request) else {
            continue;
        };
        let accelerations: Vec<f64> = answer
            .points
            .iter()
            .flat_map(|p| p.accelerations.iter().copied())
            .collect();
        let roughness = evomotion::motion::acceleration_roughness(&accelerations, 7);
        assert!(
            roughness <= evomotion::motion::ROUGHNESS_BOUND,
            "{target:?}: {roughness}"
        );
        optimized += usize::from(answer.provenance.optimized);
    }
    assert!(optimized > 0, "no answer was optimised");
}

/// Fingertip path of an answer's points (m, base frame).
fn answer_hand(snapshot: &Snapshot, answer: &GenerateResponse) -> Vec<nalgebra::Vector3<f64>> {
    let model = snapshot.model();
    let mut data = model.make_data();
    answer
        .points
        .iter()
        .map(|p| tip_position(model, &mut data, p.positions).expect("fingertip"))
        .collect()
}

/// `optimize: true` holds the fingertip within `max_path_deviation_mm` of the synthesised motion's
/// (measured here on the returned samples, not the optimiser's knots), never returns a costlier
/// motion, and on the shipped default's own reach targets it does save torque on some of them.
#[test]
fn optimize_keeps_the_hand_within_its_band_of_the_synthesis_and_never_costs_more() {
    let snapshot = shipped_default();
    let targets: Vec<[f64; 3]> = snapshot
        .database()
        .primitives()
        .iter()
        .step_by(3)
        .map(|p| {
            let c = p.condition();
            [c[0] + 0.01, c[1] - 0.01, c[2]]
        })
        .collect();
    let mut saved = 0;
    for band in [10.0, 3.0] {
        for &target in &targets {
            let mut request = GenerateRequest::to_target(target);
            request.rate_hz = Some(100.0);
            let Ok(plain) = generate(snapshot, &request) else {
                continue;
            };
            request.optimize = true;
            request.max_path_deviation_mm = Some(band);
            let answer = ok(snapshot, &request);
            assert!(
                answer.measures.torque_cost <= plain.measures.torque_cost,
                "{target:?}: {} > {}",
                answer.measures.torque_cost,
                plain.measures.torque_cost
            );
            if !answer.provenance.optimized {
                assert!(answer.provenance.optimization_note.is_some());
                assert_eq!(answer.points, plain.points);
                continue;
            }
            saved += 1;
            let stated = answer
                .provenance
                .path_deviation_mm
                .expect("an optimised answer states its hand deviation");
            assert!(stated <= band, "{target:?}: stated {stated} mm > {band}");
            let measured = 1e3
                * evomotion::quality::paths::chord_removed_rms(
                    &answer_hand(snapshot, &answer),
                    &answer_hand(snapshot, &plain),
                );
            // the band is measured on the 101 knots; the output samples lie between them
            assert!(
                measured <= band * 1.05 + 0.2,
                "{target:?}: {measured} mm from the synthesis at 100 Hz, band {band}"
            );
            assert!(answer.measures.reach_error <= 1e-3);
        }
    }
    assert!(
        saved > 0,
        "the optimiser saved torque on none of the reaches"
    );
}

#[test]
fn a_hand_band_that_is_not_a_positive_length_is_refused_naming_it() {
    for band in [0.0, -1.0, 1000.5, f64::NAN, f64::INFINITY] {
        let mut request = GenerateRequest::to_target([0.35, -0.15, 0.1]);
        request.optimize = true;
        request.max_path_deviation_mm = Some(band);
        let e = generate(general(), &request).expect_err("a bad band is refused");
        assert!(
            matches!(e, GenerateError::BandOutOfRange { max, .. } if max == 1000.0),
            "{band}: {e}"
        );
        assert!(e.to_string().contains("max_path_deviation_mm"), "{e}");
    }
    let parsed: GenerateRequest =
        serde_json::from_str(r#"{"target":[0.3,0,0.1],"optimize":true,"max_path_deviation_mm":5}"#)
            .expect("a band parses");
    assert_eq!(parsed.max_path_deviation_mm, Some(5.0));
}
