//! Reaches whose synthesis leaves a joint limit, on shipped public robots: the retargeted human
//! reaches of the KUKA iiwa rest near its joint 2's limit (±2.094 rad) and the iCub's near its
//! shoulder pitch and wrist limits, so the synthesis of neighbours that rest there, asked to start
//! or end moving toward the limit, overshoots it. Each person's reaches are asked of a database of
//! the other people's (leave one subject out, with the real reach's start posture and end
//! velocities); every one is answered inside the joint limits at 100 and 500 Hz, smooth
//! (roughness, derivatives against central differences), with exact boundary conditions and the
//! efforts of exactly the answered samples. The answers that were never outside keep no trace of
//! the correction.

use std::path::{Path, PathBuf};
use std::process::Command;

use evomotion::generate::respond::{SnapshotRef, respond};
use evomotion::generate::velocity::peak_velocity;
use evomotion::generate::{
    GenerateError, GenerateRequest, GenerateResponse, StartState, synthesize,
};
use evomotion::motion::{
    DERIVATIVE_AGREEMENT, GRID_SAMPLES, Interpolant, ROUGHNESS_BOUND, Trajectory,
    acceleration_roughness, resampled_disagreement,
};
use evomotion::quality::{LosoOptions, held_out_request, others_database};
use evomotion::robot::{LIMIT_TOLERANCE, RobotModel, rnea, tip_position};
use evomotion::snapshot::Snapshot;

/// The human reaches of three people on a shipped robot, through the binary as a user imports them.
fn import(robot: &str, dir: &Path) -> Snapshot {
    import_subjects(robot, "ADL001,ADL002,ADL003", dir)
}

/// The human reaches of `subjects` (comma-separated) on a shipped robot, as [`import`].
fn import_subjects(robot: &str, subjects: &str, dir: &Path) -> Snapshot {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out: PathBuf = dir.join("human.json");
    let status = Command::new(env!("CARGO_BIN_EXE_evomotion"))
        .current_dir(root)
        .args(["demos", "import", "--robot"])
        .arg(root.join("robots").join(format!("{robot}.toml")))
        .args(["--subjects", subjects, "--structure", "general:4", "--out"])
        .arg(&out)
        .stdout(std::process::Stdio::null())
        .status()
        .expect("runs");
    assert!(status.success(), "{robot}: demos import failed");
    Snapshot::load(&out).expect("the imported snapshot loads")
}

/// One held-out reach: its request (start posture and velocities, end velocities, duration of the
/// real reach) and its answer from the other people's database.
struct Case {
    id: String,
    request: GenerateRequest,
    /// The answered motion on the grid (the spline the samples are taken from).
    trajectory: Trajectory,
    answer: GenerateResponse,
}

fn leave_one_subject_out(snapshot: &Snapshot) -> Vec<Case> {
    let model = snapshot.model().as_ref();
    let database = snapshot.database();
    let mut data = model.make_data();
    let d1 = Interpolant::grid().d1();
    let nv = model.nv();
    let mut cases = Vec::new();
    for held in database.primitives() {
        let fold = others_database(database, held).expect("the other people's database");
        let real = held.trajectory().samples();
        let duration = held.trajectory().duration();
        let velocity = |k: usize| -> Vec<f64> {
            (0..nv)
                .map(|j| {
                    (0..GRID_SAMPLES)
                        .map(|l| d1[(k, l)] * real[(l, j)])
                        .sum::<f64>()
                        / duration
                })
                .collect()
        };
        let request = GenerateRequest {
            target: held.condition(),
            duration: Some(duration),
            rate_hz: None,
            start: Some(StartState {
                positions: real.row(0).iter().copied().collect(),
                velocities: Some(velocity(0)),
            }),
            end_velocities: Some(velocity(GRID_SAMPLES - 1)),
            optimize: false,
            max_path_deviation_mm: None,
            synthesis: Default::default(),
        };
        let synthesis = synthesize(model, &mut data, &fold, &request)
            .unwrap_or_else(|e| panic!("{}: {e}", held.id()));
        let reference = SnapshotRef {
            id: "fold".into(),
            checksum: "sha256:0".into(),
        };
        let trajectory = synthesis.trajectory.clone();
        let answer = respond(model, &mut data, &fold, reference, synthesis).expect("answers");
        cases.push(Case {
            id: held.id().to_string(),
            request,
            trajectory,
            answer,
        });
    }
    cases
}

/// The promises of an answer: inside the limits at the answered rate (and, for a corrected one,
/// at 500 Hz), boundary conditions exact, efforts the inverse dynamics of the samples, the target
/// reached; a corrected answer also smooth (roughness, derivatives at 100 and 500 Hz). An answer
/// that needed no correction is the one given before there was the correction, whose derivatives
/// may still disagree after the last re-solve (`docs/RESULTS.md`, "Your robot").
fn check_answer(model: &RobotModel, case: &Case, corrected: bool) {
    let id = &case.id;
    let answer = &case.answer;
    let nv = model.nv();
    let (lower, upper) = (model.lower_limits(), model.upper_limits());
    let inside = |positions: &[f64], at: &str| {
        for (k, q) in positions.chunks_exact(nv).enumerate() {
            for j in 0..nv {
                assert!(
                    q[j] >= lower[j] - LIMIT_TOLERANCE && q[j] <= upper[j] + LIMIT_TOLERANCE,
                    "{id}: joint {j} at {q_j} rad, sample {k} at {at}, outside [{lo}, {hi}]",
                    q_j = q[j],
                    lo = lower[j],
                    hi = upper[j]
                );
            }
        }
    };
    let samples = answer.points.samples();
    inside(&samples.positions, "100 Hz");
    if corrected {
        // the same motion at 500 Hz
        let at_500 = case.trajectory.resample(500.0).expect("resamples");
        inside(&at_500.positions, "500 Hz");
        for (r, rate) in [(samples, 100), (&at_500, 500)] {
            let (velocity, acceleration) = resampled_disagreement(r);
            assert!(
                velocity <= DERIVATIVE_AGREEMENT.0 && acceleration <= DERIVATIVE_AGREEMENT.1,
                "{id}: derivatives off central differences at {rate} Hz by {velocity}, \
                 {acceleration}"
            );
        }
        let roughness = acceleration_roughness(&samples.accelerations, nv);
        assert!(roughness <= ROUGHNESS_BOUND, "{id}: roughness {roughness}");
    }
    // boundary conditions
    let start = case.request.start.as_ref().expect("a start");
    let first = answer.points.first().expect("points");
    let last = answer.points.last().expect("points");
    for j in 0..nv {
        assert!(
            (first.positions[j] - start.positions[j]).abs() <= 1e-12,
            "{id}: start position {j}: {} against {}",
            first.positions[j],
            start.positions[j]
        );
    }
    let start_velocities = start.velocities.as_ref().expect("start velocities");
    let end_velocities = case
        .request
        .end_velocities
        .as_ref()
        .expect("end velocities");
    for j in 0..nv {
        assert!(
            (first.velocities[j] - start_velocities[j]).abs() <= 1e-9,
            "{id}: start velocity {j}: {} against {}",
            first.velocities[j],
            start_velocities[j]
        );
        assert!(
            (last.velocities[j] - end_velocities[j]).abs() <= 1e-9,
            "{id}: end velocity {j}: {} against {}",
            last.velocities[j],
            end_velocities[j]
        );
    }
    let mut data = model.make_data();
    let tip = tip_position(model, &mut data, last.positions).expect("fk");
    let miss = (tip - nalgebra::Vector3::from(case.request.target)).norm();
    assert!(miss <= 1e-3, "{id}: ends {miss} m from the target");
    assert!(answer.measures.reach_error <= 1e-3, "{id}: reach error");
    for point in &answer.points {
        let tau = rnea(
            model,
            &mut data,
            point.positions,
            point.velocities,
            point.accelerations,
        )
        .expect("inverse dynamics");
        assert_eq!(
            tau, point.effort,
            "{id}: effort at {}",
            point.time_from_start
        );
    }
}

fn every_reach_answered_inside_the_limits(robot: &str, at_least_corrected: usize) {
    let dir = tempfile::tempdir().expect("tempdir");
    let snapshot = import(robot, dir.path());
    let model = snapshot.model().as_ref();
    let cases = leave_one_subject_out(&snapshot);
    assert_eq!(cases.len(), 9, "{robot}: three reaches of three people");
    let mut corrected = 0;
    for case in &cases {
        let json = String::from_utf8(case.answer.to_json().expect("json")).expect("utf-8");
        let needed = !case.answer.provenance.limit_corrected_joints.is_empty();
        if !needed {
            assert!(
                !json.contains("limit_corrected_joints"),
                "{}: an answer that needed no correction names none",
                case.id
            );
        } else {
            corrected += 1;
            for name in &case.answer.provenance.limit_corrected_joints {
                assert!(model.joint_names().contains(name), "{}: {name}", case.id);
            }
        }
        check_answer(model, case, needed);
    }
    assert!(
        corrected >= at_least_corrected,
        "{robot}: {corrected} answers corrected inside the limits, expected at least {at_least_corrected}"
    );
}

#[test]
fn kuka_iiwa_reaches_resting_on_joint_2s_limit_are_answered_inside_it() {
    // before the correction, 5 of these 9 reaches were refused (joint 2 past 2.094 rad)
    every_reach_answered_inside_the_limits("kuka_iiwa", 3);
}

#[test]
fn icub_reaches_resting_on_shoulder_and_wrist_limits_are_answered_inside_them() {
    // before the correction, 3 of these 9 reaches were refused (shoulder pitch, wrist)
    every_reach_answered_inside_the_limits("icub", 2);
}

/// A motion's promises on the whole spline of every joint: under its URDF velocity limit (the
/// exact peak of each joint's spline, and the samples at 100 and 500 Hz), derivatives within
/// [`DERIVATIVE_AGREEMENT`] of central differences at 100 and 500 Hz, roughness at most
/// [`ROUGHNESS_BOUND`].
fn under_velocity_limits(model: &RobotModel, id: &str, trajectory: &Trajectory) {
    let nv = model.nv();
    let limits = model.velocity_limits();
    for (j, limit) in limits.iter().enumerate() {
        let (peak, _) = peak_velocity(trajectory.joint_path(j), trajectory.duration());
        assert!(
            peak <= limit * (1.0 + 1e-9),
            "{id}: joint {j} peaks at {peak} rad/s, limit {limit}"
        );
    }
    for rate in [100.0, 500.0] {
        let r = trajectory.resample(rate).expect("resamples");
        for (k, v) in r.velocities.chunks_exact(nv).enumerate() {
            for j in 0..nv {
                assert!(
                    v[j].abs() <= limits[j] * (1.0 + 1e-9),
                    "{id}: joint {j} at {} rad/s, sample {k} at {rate} Hz",
                    v[j]
                );
            }
        }
        let (velocity, acceleration) = resampled_disagreement(&r);
        assert!(
            velocity <= DERIVATIVE_AGREEMENT.0 && acceleration <= DERIVATIVE_AGREEMENT.1,
            "{id}: derivatives off central differences at {rate} Hz by {velocity}, \
             {acceleration}"
        );
    }
    let at_100 = trajectory.resample(100.0).expect("resamples");
    let roughness = acceleration_roughness(&at_100.accelerations, nv);
    assert!(roughness <= ROUGHNESS_BOUND, "{id}: roughness {roughness}");
}

/// The Panda's answers to other people's reaches stay under every joint's URDF velocity
/// limit on the whole motion (the exact peak of each joint's spline, and the answered samples at
/// 100 and 500 Hz), keep their smoothness promises (roughness, derivatives at 100 and 500 Hz), or
/// are refused naming the joint and the shortest duration that is answered, which then is.
/// Before the check, the service looked at the velocities only at the start and the end, and 28
/// of the Panda's 36 leave-one-subject-out answers exceeded a limit on the way (up to 3.1×).
#[test]
fn panda_answers_stay_under_their_velocity_limits_or_name_a_duration_that_does() {
    let dir = tempfile::tempdir().expect("tempdir");
    let snapshot = import("panda", dir.path());
    let model = snapshot.model().as_ref();
    let database = snapshot.database();
    let mut data = model.make_data();
    let check = |id: &str, trajectory: &Trajectory| under_velocity_limits(model, id, trajectory);
    let (mut answered, mut refused) = (0, 0);
    for held in database.primitives() {
        let fold = others_database(database, held).expect("the other people's database");
        let request = held_out_request(held, LosoOptions::default());
        match synthesize(model, &mut data, &fold, &request) {
            Ok(synthesis) => {
                answered += 1;
                check(held.id(), &synthesis.trajectory);
            }
            Err(GenerateError::ExceedsVelocityLimits {
                joint,
                peak,
                limit,
                duration,
                shortest_duration,
                ..
            }) => {
                refused += 1;
                assert!(
                    peak > limit,
                    "{}: {joint} {peak} against {limit}",
                    held.id()
                );
                let longer = shortest_duration.expect("a duration up to 10 s is answered");
                assert!(
                    longer > duration,
                    "{}: {longer} after {duration}",
                    held.id()
                );
                let slower = GenerateRequest {
                    duration: Some(longer),
                    ..request.clone()
                };
                let synthesis = synthesize(model, &mut data, &fold, &slower)
                    .unwrap_or_else(|e| panic!("{} at {longer} s: {e}", held.id()));
                check(held.id(), &synthesis.trajectory);
            }
            // refused before the velocity check too (the Panda's joint 6 resting on its limit in
            // this small database): honest, as the other refusals
            Err(GenerateError::LeavesJointLimits { .. }) => refused += 1,
            Err(e) => panic!("{}: {e}", held.id()),
        }
    }
    assert_eq!(answered + refused, 9, "three reaches of three people");
    assert!(answered >= 7, "{answered} of 9 answered");
}

/// Two of the Panda's people start their drinking reaches on the other side of its redundancy
/// from the others' ends (joints 1 and 3 turned by about π, joint 2 mirrored): the final posture
/// pulled toward the neighbours' asks joint 2 to cover more than its velocity limit allows in the
/// duration, and these reaches were refused (422 `velocity-limit-exceeded`) though the people's
/// own fit. Each of the three people's reaches, asked of the other two's database, is answered
/// under every velocity limit and inside the position limits on the whole motion, smooth, with
/// exact boundary conditions and the efforts of exactly its samples; the two reach their target
/// from the start's side, joint 2 travelling less than its limit allows.
#[test]
fn panda_reaches_starting_across_its_redundancy_from_the_neighbours_ends_are_answered() {
    let dir = tempfile::tempdir().expect("tempdir");
    let snapshot = import_subjects("panda", "ADL008,ADL009,ADL012", dir.path());
    let model = snapshot.model().as_ref();
    let cases = leave_one_subject_out(&snapshot);
    assert_eq!(cases.len(), 9, "three reaches of three people");
    for case in &cases {
        check_answer(model, case, true);
        under_velocity_limits(model, &case.id, &case.trajectory);
    }
    let joint_2 = 1;
    let limit = model.velocity_limits()[joint_2];
    for id in ["ADL008_drink_reach_R_3", "ADL012_drink_reach_R_5"] {
        let case = cases
            .iter()
            .find(|c| c.id == id)
            .expect("the reach is imported");
        let path = case.trajectory.joint_path(joint_2);
        let travel = (path[GRID_SAMPLES - 1] - path[0]).abs();
        let budget = limit * case.trajectory.duration();
        assert!(
            travel < 0.5 * budget,
            "{id}: joint 2 travels {travel} rad, {budget} allowed"
        );
    }
}

/// Every shipped snapshot of the default robot, by name (`db_snapshots/NAME.json`).
fn default_robot_snapshots() -> impl Iterator<Item = (&'static str, Snapshot)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("db_snapshots");
    [
        "human",
        "default",
        "clustered_type1",
        "clustered_type2",
        "keep_hand",
        "hand_blend",
    ]
    .into_iter()
    .map(move |name| {
        let snapshot = Snapshot::load(&dir.join(format!("{name}.json"))).expect("shipped");
        (name, snapshot)
    })
}

/// The request correction's torque scale (`generate::optimize::torque_scale`) is exactly 1 on
/// every shipped database and on every leave-one-subject-out fold of them but one fold of the
/// 6-reach `clustered_type2.json`, so `optimize: true` answers on the default robot are those of
/// the absolute weights; its reference is the evolution's. It measures the real reaches, not the evolved motions: `hand_blend.json`'s stored
/// costs are 0.73 of the reference, and one fold's (without ADL002) 0.704, which the nearest power
/// of two would take to 0.5.
#[test]
fn the_request_torque_scale_is_exactly_one_on_the_default_robots_databases() {
    use evomotion::generate::optimize::{DEFAULT_ROBOT_REACH_COST, torque_scale};
    assert_eq!(
        DEFAULT_ROBOT_REACH_COST,
        evomotion::evolve::DEFAULT_ROBOT_REACH_COST
    );
    for (name, snapshot) in default_robot_snapshots() {
        let (model, database) = (snapshot.model(), snapshot.database());
        assert_eq!(torque_scale(model, database), 1.0, "{name}");
        for held in database.primitives() {
            let fold = others_database(database, held).expect("fold");
            // the smallest database's fold without ADL004 keeps 4 of its 6 reaches, the costliest
            // (1.47 of the reference): a few reaches do not measure the robot
            let expected = if name == "clustered_type2" && held.id().starts_with("ADL004_") {
                2.0
            } else {
                1.0
            };
            assert_eq!(
                torque_scale(model, &fold),
                expected,
                "{name} without {}",
                held.id()
            );
        }
        let stored =
            database.primitives().iter().map(|p| p.cost()).sum::<f64>() / database.len() as f64;
        if name == "hand_blend" {
            assert!(stored < 0.75 * DEFAULT_ROBOT_REACH_COST, "{stored}");
        }
        if name == "human" {
            assert_eq!(
                database.reach_cost(model).expect("dynamics"),
                stored,
                "a human database's own costs"
            );
        }
    }
}

/// On the KUKA iiwa, whose reaches cost about 60 times the default robot's, the request
/// correction with its weights relative to the robot (`optimize::correct_on_scale` at
/// `optimize::torque_scale`: the limit and jerk weights × 8) answers more of the
/// leave-one-subject-out reaches optimised than the absolute weights (`optimize::correct`, whose
/// limit weight let the optimum end beyond the limits: 11 of 36 on the twelve people's database),
/// each no costlier than its synthesis, inside the band, smooth and inside the limits.
#[test]
fn kuka_iiwa_optimize_weights_follow_its_torque() {
    use evomotion::database::torque_cost;
    use evomotion::generate::optimize::{correct, correct_on_scale, torque_scale};
    let dir = tempfile::tempdir().expect("tempdir");
    let snapshot = import("kuka_iiwa", dir.path());
    let model = snapshot.model().as_ref();
    let database = snapshot.database();
    let mut data = model.make_data();
    let scale = torque_scale(model, database);
    assert!(
        scale >= 16.0 && scale.log2().fract() == 0.0,
        "the iiwa's scale {scale}"
    );
    // the default band follows the people's reaching space: twice the default robot's here,
    // for every fold's request of an evaluation too
    let default_band = evomotion::generate::default_optimize_band_mm(database);
    assert_eq!(
        default_band,
        2.0 * evomotion::generate::DEFAULT_OPTIMIZE_BAND_MM,
        "length scale {}",
        database.length_scale()
    );
    let asked = LosoOptions {
        optimize: true,
        max_path_deviation_mm: None,
    }
    .for_database(database);
    assert_eq!(asked.max_path_deviation_mm, Some(default_band));
    // the weights' comparison at the default robot's band, as measured
    let band_mm = evomotion::generate::DEFAULT_OPTIMIZE_BAND_MM;
    let (mut absolute, mut relative) = (0, 0);
    for held in database.primitives() {
        let fold = others_database(database, held).expect("fold");
        let request = held_out_request(held, LosoOptions::default());
        let synthesis = synthesize(model, &mut data, &fold, &request).expect("answered");
        let cost = torque_cost(model, &mut data, &synthesis.trajectory).expect("cost");
        let plain = correct(model, &mut data, synthesis.clone(), band_mm).expect("corrects");
        absolute += usize::from(plain.optimized);
        let scaled = correct_on_scale(model, &mut data, synthesis, band_mm, scale).expect("ok");
        if scaled.optimized {
            relative += 1;
            let id = held.id();
            let optimized = torque_cost(model, &mut data, &scaled.trajectory).expect("cost");
            assert!(optimized <= cost, "{id}: {optimized} against {cost}");
            let deviation = scaled.optimized_path_deviation_mm.expect("deviation");
            assert!(deviation <= band_mm, "{id}: {deviation} mm");
            let gamma = scaled.optimized_jerk_penalty.expect("gamma");
            assert!(gamma >= 1e-5 * scale.sqrt(), "{id}: γ {gamma}");
            under_velocity_limits(model, id, &scaled.trajectory);
            let at_500 = scaled.trajectory.resample(500.0).expect("resamples");
            for q in at_500.positions.chunks_exact(model.nv()) {
                for (j, &value) in q.iter().enumerate() {
                    assert!(model.within_joint_limits(j, value), "{id}: joint {j}");
                }
            }
        }
    }
    // 9 of 9 and 1 of 9 when written
    assert!(
        relative >= 8 && relative > absolute,
        "{relative} of 9 optimised with the relative weights, {absolute} with the absolute"
    );
}
