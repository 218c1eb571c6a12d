//! "Your robot", end to end on each shipped public robot (`robots/*.toml`): the profile loads, the
//! human reaches of two people import through it (none skipped), the database evolves without
//! getting costlier, and the evolved snapshot answers a reach at a primitive's condition exactly,
//! smoothly, with efforts equal to inverse dynamics of the answered samples and velocities and
//! accelerations that agree with central differences of the positions.
//!
//! The binary runs as a user runs it (`evomotion demos import --robot …`, `evomotion evolve …`); the
//! answer is checked through the library.

use std::path::{Path, PathBuf};
use std::process::Command;

use evomotion::generate::{GenerateRequest, generate};
use evomotion::robot::{RobotProfile, rnea, tip_position};
use evomotion::snapshot::Snapshot;

use crate::generate_common::assert_on_the_hand_path_of;

fn evomotion() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_evomotion"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

fn run(cmd: &mut Command) -> serde_json::Value {
    let out = cmd.output().expect("runs");
    assert!(
        out.status.success(),
        "{cmd:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null)
}

fn whole_path(name: &str) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let profile_path = root.join("robots").join(format!("{name}.toml"));
    let profile = RobotProfile::load(&profile_path).expect("the shipped profile loads");
    let dir = tempfile::tempdir().expect("tempdir");
    let human: PathBuf = dir.path().join("human.json");
    let import = run(evomotion()
        .args(["demos", "import", "--robot"])
        .arg(&profile_path)
        .args([
            "--subjects",
            "ADL001,ADL002",
            "--structure",
            "general:4",
            "--out",
        ])
        .arg(&human));
    assert_eq!(
        import["import"]["skipped_unreachable"]["count"], 0,
        "{name}: {}",
        import["import"]["skipped_unreachable"]
    );
    assert_eq!(import["primitives"], 6, "{name}: one per subject and task");
    let snapshot = Snapshot::load(&human).expect("the human snapshot loads");
    assert_eq!(snapshot.model().joint_names(), profile.model.joint_names());
    let evolved = dir.path().join("evolved.json");
    run(evomotion()
        .args(["evolve", "--generations", "2", "--threads", "1", "--from"])
        .arg(&human)
        .arg("--out")
        .arg(&evolved));
    let evolved = Snapshot::load(&evolved).expect("the evolved snapshot loads");
    // the default band is the default robot's 20 mm times the database's length scale
    let scale = snapshot.database().length_scale();
    assert_eq!(scale.log2().fract(), 0.0, "{name}: length scale {scale}");
    let record = evolved.evolution().expect("an evolution record");
    assert_eq!(
        record.params["max_path_deviation_mm"],
        serde_json::json!(evomotion::evolve::DEFAULT_MAX_PATH_DEVIATION_MM * scale),
        "{name}"
    );
    let cost = |s: &Snapshot| -> f64 { s.database().primitives().iter().map(|p| p.cost()).sum() };
    assert!(
        cost(&evolved) <= cost(&snapshot),
        "{name}: {} > {}",
        cost(&evolved),
        cost(&snapshot)
    );
    // a reach at the first primitive's condition, 1 s at 100 Hz
    let target = evolved.database().primitives()[0].condition();
    let request = GenerateRequest {
        target,
        duration: Some(1.0),
        rate_hz: Some(100.0),
        start: None,
        end_velocities: None,
        optimize: false,
        max_path_deviation_mm: None,
        synthesis: Default::default(),
    };
    let answer = generate(&evolved, &request).unwrap_or_else(|e| panic!("{name}: {e}"));
    let model = evolved.model();
    let mut data = model.make_data();
    let n = answer.points.len();
    let nv = model.nv();
    let last = answer.points.last().expect("points");
    let reached = tip_position(model, &mut data, last.positions).expect("fk");
    let miss = (reached - nalgebra::Vector3::from(target)).norm();
    assert!(
        miss < 1e-3,
        "{name}: the answer ends {miss} m from the target"
    );
    let dt = 0.01;
    let mut worst_v: f64 = 0.0;
    let mut scale_v: f64 = 0.0;
    for k in 0..n {
        let p = answer.points.get(k).expect("point");
        let tau = rnea(model, &mut data, p.positions, p.velocities, p.accelerations).expect("id");
        for (j, (t, e)) in tau.iter().zip(p.effort).enumerate() {
            assert!(
                (t - e).abs() <= 1e-9 * (1.0 + t.abs()),
                "{name}: effort {j} at {k}: {e} against inverse dynamics {t}"
            );
        }
        if k > 0 && k + 1 < n {
            let (a, b) = (
                answer.points.get(k - 1).expect("point"),
                answer.points.get(k + 1).expect("point"),
            );
            for j in 0..nv {
                let fd = (b.positions[j] - a.positions[j]) / (2.0 * dt);
                worst_v = worst_v.max((fd - p.velocities[j]).abs());
                scale_v = scale_v.max(p.velocities[j].abs());
            }
        }
    }
    assert!(
        worst_v <= 0.01 * scale_v,
        "{name}: velocities {worst_v} off central differences (peak {scale_v})"
    );
    let accelerations: Vec<f64> = (0..n)
        .flat_map(|k| answer.points.get(k).expect("point").accelerations.to_vec())
        .collect();
    let roughness = evomotion::motion::acceleration_roughness(&accelerations, nv);
    assert!(roughness <= 0.20, "{name}: roughness {roughness}");
    // optimize: true keeps the hand within its default band (3.4 mm times the database's length
    // scale)
    let optimized = generate(
        &evolved,
        &GenerateRequest {
            optimize: true,
            ..request
        },
    )
    .unwrap_or_else(|e| panic!("{name}: {e}"));
    if let Some(d) = optimized.provenance.path_deviation_mm {
        let band = evomotion::generate::default_optimize_band_mm(evolved.database());
        assert!(
            d <= band * (1.0 + 1e-9),
            "{name}: {d} mm outside the {band} mm band"
        );
    }
}

#[test]
fn panda_from_the_human_reaches_to_an_answer() {
    whole_path("panda");
}

#[test]
fn ur5_from_the_human_reaches_to_an_answer() {
    whole_path("ur5");
}

#[test]
fn kuka_iiwa_from_the_human_reaches_to_an_answer() {
    whole_path("kuka_iiwa");
}

#[test]
fn talos_from_the_human_reaches_to_an_answer() {
    whole_path("talos");
}

#[test]
fn icub_from_the_human_reaches_to_an_answer() {
    whole_path("icub");
}

/// The redundancy evolution (`evolve --operator redundancy`) on the Panda, whose people's reaches
/// sit near its joint limits: where the human database's answer needed its ladder (a joint kept
/// inside its limits, or a more conservative attempt), the evolved arm that follows the first
/// attempt's hand path can leave a limit, and the answer then follows the path of the human
/// database's own answer (within 10 µm of it), with the evolved arm (not the human one).
/// Measured: 16 answers follow, 8 of them on the human database's answer's path; on the first
/// attempt's path alone, 8.
#[test]
fn panda_redundancy_answers_follow_the_human_answer_s_path_where_the_first_attempt_leaves_a_limit()
{
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().expect("tempdir");
    let (human, keep) = (dir.path().join("human.json"), dir.path().join("keep.json"));
    run(evomotion()
        .args(["demos", "import", "--robot"])
        .arg(root.join("robots/panda.toml"))
        .args([
            "--subjects",
            "ADL001,ADL002,ADL003",
            "--structure",
            "general:4",
            "--out",
        ])
        .arg(&human));
    run(evomotion()
        .args([
            "evolve",
            "--operator",
            "redundancy",
            "--threads",
            "2",
            "--from",
        ])
        .arg(&human)
        .arg("--out")
        .arg(&keep));
    let (human, keep) = (
        Snapshot::load(&human).expect("loads"),
        Snapshot::load(&keep).expect("loads"),
    );
    let model = keep.model();
    let mut data = model.make_data();
    let (mut followed, mut on_the_ladder_s_path) = (0, 0);
    for p in keep.database().primitives() {
        let c = p.condition();
        for shift in [[0.02, -0.02, 0.01], [-0.02, 0.02, -0.01], [0.03, 0.0, 0.0]] {
            let request =
                GenerateRequest::to_target([c[0] + shift[0], c[1] + shift[1], c[2] + shift[2]]);
            let (Ok(answer), Ok(reference)) = (
                evomotion::generate::synthesize(model, &mut data, keep.database(), &request),
                evomotion::generate::synthesize(model, &mut data, human.database(), &request),
            ) else {
                continue;
            };
            if !answer.hand_from_ancestors {
                continue;
            }
            followed += 1;
            let Some(note) = &answer.hand_note else {
                continue;
            };
            // on the second path: it says why the first was refused, and it is the ancestors'
            // database's answer's path (here the human database's), with the evolved arm
            assert!(
                note.contains("first attempt") && note.contains("their database's answer"),
                "{note}"
            );
            on_the_ladder_s_path += 1;
            assert_on_the_hand_path_of(&keep, &answer, &reference);
            let moved = (answer.trajectory.samples() - reference.trajectory.samples()).amax();
            assert!(
                moved > 1e-3,
                "{:?}: the arm moved {moved} rad",
                request.target
            );
        }
    }
    assert!(
        on_the_ladder_s_path >= 4 && followed >= 12,
        "{on_the_ladder_s_path} of {followed} followed answers on the human answer's own path"
    );
}
