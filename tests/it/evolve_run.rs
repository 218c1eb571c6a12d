//! The evolution loop end to end on a small database of synthetic reaches for the default arm:
//! monotone database cost, boundary conditions and limits of every primitive, determinism across
//! thread counts, cancellation within one offspring, and the `evomotion evolve` command.

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use evomotion::correct::trajectory_within_limits;
use evomotion::database::{Database, Origin, Primitive, StructureSpec, torque_cost};
use evomotion::evolve::{EvolveOptions, EvolveProgress, evolve_snapshot};
use evomotion::robot::RobotModel;
use evomotion::snapshot::Snapshot;

use crate::evolve_common;
use evolve_common::synthetic;

const PRIMITIVES: usize = 8;

fn small_snapshot() -> Snapshot {
    let model = RobotModel::default_robot();
    let mut data = model.make_data();
    let primitives = (0..PRIMITIVES)
        .map(|p| {
            let trajectory = synthetic(&model, p);
            let cost = torque_cost(&model, &mut data, &trajectory).expect("cost");
            Primitive::new(
                format!("reach-{p}"),
                [
                    0.3 + 0.04 * p as f64,
                    -0.25 + 0.07 * (p % 4) as f64,
                    0.05 * (p % 2) as f64,
                ],
                trajectory,
                Origin::Human {
                    source: format!("synthetic {p}"),
                },
                cost,
            )
            .expect("valid primitive")
        })
        .collect();
    let database =
        Database::new(primitives, StructureSpec::General { k: 6 }).expect("small database");
    Snapshot::build(
        Some("small-human".into()),
        None,
        "synthetic reaches for the evolution tests".into(),
        model.urdf().to_string(),
        model.base_link(),
        model.tip_link(),
        database,
        None,
    )
    .expect("small snapshot")
}

fn options(threads: usize, generations: u32) -> EvolveOptions {
    EvolveOptions {
        generations,
        threads,
        tolerance: 0.0,
        id: Some("small-evolved".into()),
        ..EvolveOptions::default()
    }
}

fn quiet(_: &EvolveProgress) {}

#[test]
fn evolution_lowers_the_cost_monotonically_and_keeps_boundaries_and_limits() {
    let input = small_snapshot();
    let outcome = evolve_snapshot(&input, &options(1, 3), &quiet, &AtomicBool::new(false))
        .expect("evolution runs");
    assert!(!outcome.cancelled);
    let h = &outcome.history;
    assert_eq!(h.len(), 4, "generation 0 plus three");
    assert_eq!(h[0].human_drift, 0.0);
    for w in h.windows(2) {
        assert!(w[1].total_cost <= w[0].total_cost, "{h:?}");
    }
    assert!(
        h[1].survivors > 0 && h[3].total_cost < h[0].total_cost,
        "{h:?}"
    );
    assert!(h[3].human_drift > 0.0);
    let evolved = &outcome.snapshot;
    assert_eq!(evolved.parent_id(), Some("small-human"));
    assert_eq!(evolved.evolution().map(|e| e.history.len()), Some(4));
    let model = RobotModel::default_robot();
    for (new, old) in evolved
        .database()
        .primitives()
        .iter()
        .zip(input.database().primitives())
    {
        assert_eq!(new.id(), old.id());
        assert!(
            trajectory_within_limits(&model, new.trajectory()),
            "{}",
            new.id()
        );
        let mut data = model.make_data();
        let cost = torque_cost(&model, &mut data, new.trajectory()).expect("cost");
        assert_eq!(new.cost(), cost, "stored cost is the database torque cost");
        let (a, b) = (new.trajectory().boundary(), old.trajectory().boundary());
        for j in 0..model.nv() {
            assert!((a.q0[j] - b.q0[j]).abs() <= 1e-9 && (a.qf[j] - b.qf[j]).abs() <= 1e-9);
            assert!((a.qd0[j] - b.qd0[j]).abs() <= 1e-9 && (a.qdf[j] - b.qdf[j]).abs() <= 1e-9);
        }
        if let Origin::Evolved { generation, .. } = new.origin() {
            assert!((1..=3).contains(generation));
            assert_eq!(new.human(), Some(old.trajectory().samples()));
            assert!(new.cost() < old.cost(), "{} !< {}", new.cost(), old.cost());
        }
    }
}

#[test]
fn one_and_two_threads_give_identical_bytes() {
    let input = small_snapshot();
    let stamp = "2026-12-13T00:00:00Z";
    let run = |threads| {
        evolve_snapshot(
            &input,
            &options(threads, 2),
            &quiet,
            &AtomicBool::new(false),
        )
        .expect("evolution runs")
        .snapshot
        .with_created_at(stamp)
        .expect("stamp")
        .to_json_bytes()
    };
    let (one, two) = (run(1), run(2));
    assert!(one == two, "1-thread and 2-thread snapshots differ");
}

#[test]
fn cancellation_from_the_progress_callback_stops_within_one_offspring() {
    let input = small_snapshot();
    for threads in [1usize, 2] {
        let cancel = AtomicBool::new(false);
        let computed = AtomicUsize::new(0);
        let progress = |p: &EvolveProgress| {
            if p.row.is_none() {
                computed.fetch_add(1, Ordering::SeqCst);
                cancel.store(true, Ordering::SeqCst);
            }
        };
        let outcome =
            evolve_snapshot(&input, &options(threads, 3), &progress, &cancel).expect("runs");
        assert!(outcome.cancelled);
        assert_eq!(outcome.history.len(), 1, "only generation 0 completed");
        let n = computed.load(Ordering::SeqCst);
        // the offspring that set the flag, plus at most one already running on each other worker
        assert!(
            n >= 1 && n <= threads,
            "{threads} threads computed {n} offspring"
        );
        assert_eq!(
            outcome.snapshot.database().primitives().len(),
            PRIMITIVES,
            "the last completed generation is kept whole"
        );
    }
}

#[test]
fn progress_reports_every_offspring_and_every_generation_row() {
    let input = small_snapshot();
    let seen = Mutex::new((0usize, Vec::new()));
    let progress = |p: &EvolveProgress| {
        let mut s = seen.lock().expect("lock");
        match &p.row {
            None => s.0 += 1,
            Some(r) => s.1.push(r.generation),
        }
    };
    let outcome =
        evolve_snapshot(&input, &options(2, 2), &progress, &AtomicBool::new(false)).expect("runs");
    let (offspring, rows) = seen.into_inner().expect("lock");
    assert_eq!(offspring, 2 * PRIMITIVES);
    assert_eq!(rows, vec![0, 1, 2]);
    assert_eq!(outcome.history.len(), 3);
}

#[test]
fn evolve_command_writes_an_evolved_snapshot_and_prints_the_history() {
    let dir = tempfile::tempdir().expect("temp dir");
    let from = dir.path().join("small.json");
    let out = dir.path().join("evolved.json");
    small_snapshot().save_atomic(&from).expect("save input");
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_evomotion"))
        .args(["evolve", "--from"])
        .arg(&from)
        .args([
            "--generations",
            "2",
            "--threads",
            "2",
            "--seed",
            "7",
            "--out",
        ])
        .arg(&out)
        .output()
        .expect("run the binary");
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(
        stdout.contains("generation") && stdout.contains("human_drift"),
        "{stdout}"
    );
    assert_eq!(
        stdout
            .lines()
            .filter(|l| l.trim_start().starts_with(char::is_numeric))
            .count(),
        3,
        "{stdout}"
    );
    let evolved = Snapshot::load(&out).expect("the written snapshot loads");
    assert_eq!(evolved.parent_id(), Some("small-human"));
    let record = evolved.evolution().expect("evolution record");
    assert_eq!(record.params["seed"], 7);
    assert!(record.history[2].total_cost <= record.history[0].total_cost);

    let missing = std::process::Command::new(env!("CARGO_BIN_EXE_evomotion"))
        .args(["evolve", "--from", "/nonexistent/none.json", "--out"])
        .arg(dir.path().join("x.json"))
        .output()
        .expect("run the binary");
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("none.json"));
}

/// `evomotion evolve` without `--seed` runs, records seed 0, and evolves the same primitives as
/// with `--seed 7`: the seed is only recorded (the evolution draws no random numbers).
#[test]
fn evolve_command_needs_no_seed_and_the_seed_changes_nothing() {
    let dir = tempfile::tempdir().expect("temp dir");
    let from = dir.path().join("small.json");
    small_snapshot().save_atomic(&from).expect("save input");
    let evolve = |seed: Option<&str>| {
        let out = dir
            .path()
            .join(format!("evolved-{}.json", seed.unwrap_or("none")));
        let mut command = std::process::Command::new(env!("CARGO_BIN_EXE_evomotion"));
        command
            .args(["evolve", "--from"])
            .arg(&from)
            .args(["--generations", "1", "--threads", "2", "--out"])
            .arg(&out);
        if let Some(seed) = seed {
            command.args(["--seed", seed]);
        }
        let run = command.output().expect("run the binary");
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
        let bytes = std::fs::read(&out).expect("the written snapshot");
        serde_json::from_slice::<serde_json::Value>(&bytes).expect("JSON")
    };
    let (seeded, unseeded) = (evolve(Some("7")), evolve(None));
    assert_eq!(seeded["evolution"]["params"]["seed"], 7);
    assert_eq!(unseeded["evolution"]["params"]["seed"], 0);
    assert_eq!(
        seeded["primitives"], unseeded["primitives"],
        "the seed changes no primitive"
    );
    assert_eq!(
        seeded["evolution"]["history"],
        unseeded["evolution"]["history"]
    );
}

/// The niceness of the calling thread (field 19 of `/proc/thread-self/stat`).
#[cfg(target_os = "linux")]
fn thread_niceness() -> i64 {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").expect("proc stat");
    // the command name (field 2) may hold spaces; fields after its closing parenthesis are plain
    let rest = &stat[stat.rfind(')').expect("stat format") + 2..];
    rest.split_whitespace()
        .nth(16)
        .and_then(|v| v.parse().ok())
        .expect("nice field")
}

#[cfg(target_os = "linux")]
#[test]
fn low_priority_workers_run_at_a_higher_niceness_than_the_caller() {
    let input = small_snapshot();
    let caller = thread_niceness();
    let seen = Mutex::new(Vec::new());
    let progress = |p: &EvolveProgress| {
        if p.row.is_none() {
            seen.lock().expect("lock").push(thread_niceness());
        }
    };
    let options = EvolveOptions {
        low_priority: true,
        ..options(2, 1)
    };
    evolve_snapshot(&input, &options, &progress, &AtomicBool::new(false)).expect("runs");
    let seen = seen.into_inner().expect("lock");
    assert_eq!(seen.len(), PRIMITIVES);
    assert!(
        seen.iter().all(|&n| n > caller),
        "caller {caller}, workers {seen:?}"
    );
}

/// The human anchor: evolving the shipped human database with a hand band keeps every evolved
/// primitive's fingertip path within the band of its human ancestor's, records the mean deviation
/// per generation, writes format version 2, and lowers the torque.
#[test]
fn a_hand_band_keeps_every_evolved_hand_near_its_human_ancestor() {
    use evomotion::quality::paths::fingertip_chord_distance;
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("db_snapshots");
    let human = Snapshot::load(&dir.join("human.json")).expect("human.json");
    assert_eq!(
        human.format_version(),
        1,
        "an unevolved snapshot stays version 1"
    );
    let band_mm = 6.0;
    let options = EvolveOptions {
        generations: 1,
        tolerance: 0.0,
        threads: 2,
        max_path_deviation_mm: Some(band_mm),
        ..EvolveOptions::default()
    };
    let outcome =
        evolve_snapshot(&human, &options, &|_| {}, &AtomicBool::new(false)).expect("evolves");
    let evolved = &outcome.snapshot;
    let model = evolved.model();
    let mut data = model.make_data();
    let mut survivors = 0;
    for p in evolved.database().primitives() {
        let Some(h) = p.human() else { continue };
        survivors += 1;
        let mm = 1e3
            * fingertip_chord_distance(model, &mut data, p.trajectory().samples(), h)
                .expect("fingertip paths");
        assert!(
            mm <= band_mm + 1e-9,
            "{}: {mm:.2} mm outside the band",
            p.id()
        );
        assert!(
            trajectory_within_limits(model, p.trajectory()),
            "{}",
            p.id()
        );
    }
    assert!(survivors > 0, "some offspring survive inside the band");
    let history = &outcome.history;
    assert_eq!(history[0].mean_path_deviation_mm, Some(0.0));
    let deviation = history[1].mean_path_deviation_mm.expect("recorded");
    assert!(deviation > 0.0 && deviation <= band_mm, "{deviation}");
    assert!(history[1].total_cost < history[0].total_cost);
    assert_eq!(evolved.format_version(), 2);
    let reloaded =
        Snapshot::from_json_bytes(&evolved.to_json_bytes()).expect("version 2 reads back");
    assert_eq!(reloaded.checksum(), evolved.checksum());
}

/// The genetic operator's second step: on the shipped human database, each offspring in a band is
/// the torque-aware correction of the PCA operator's motion, never costlier than that motion,
/// inside the band, within the limits, with its parent's start and final postures (a parent whose
/// offspring is infeasible survives as it is: at most two of the first twelve); over those twelve
/// parents the correction saves several times what the line alone saves.
#[test]
fn the_correction_step_saves_more_than_the_pca_line_alone_inside_the_band() {
    use evomotion::correct::OptimizerOptions;
    use evomotion::evolve::{OPERATOR_COMPONENTS, correct_on_lines_in_band, offspring};
    use evomotion::motion::fit_motion_basis;
    use evomotion::quality::paths::fingertip_path;
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("db_snapshots");
    let human = Snapshot::load(&dir.join("human.json")).expect("human.json");
    let (model, database) = (human.model(), human.database());
    let mut data = model.make_data();
    let options = OptimizerOptions::default();
    let band_mm = 20.0;
    let (mut parents, mut lines, mut children) = (0.0, 0.0, 0.0);
    let mut infeasible = 0;
    for i in 0..12 {
        let p = &database.primitives()[i];
        let members: Vec<_> = database
            .select_for(i)
            .indices
            .iter()
            .map(|&k| database.primitives()[k].trajectory())
            .collect();
        let basis = fit_motion_basis(&members, OPERATOR_COMPONENTS).expect("basis");
        let ancestor = fingertip_path(model, &mut data, p.trajectory().samples()).expect("path");
        let line = correct_on_lines_in_band(
            model,
            &mut data,
            &basis,
            &p.trajectory().boundary(),
            p.trajectory().duration(),
            p.trajectory().samples(),
            &options,
            &ancestor,
            band_mm,
            1.0,
        )
        .expect("line");
        let child = offspring(model, &mut data, database, i, &options, Some(band_mm), 1.0)
            .expect("offspring");
        let line_cost = if line.feasible { line.cost } else { p.cost() };
        if !child.feasible {
            // the parent survives: it counts at its own cost
            eprintln!(
                "{}: no feasible offspring ({:?} mm)",
                p.id(),
                child.path_deviation_mm
            );
            infeasible += 1;
            parents += p.cost();
            lines += p.cost();
            children += p.cost();
            continue;
        }
        assert!(
            trajectory_within_limits(model, &child.trajectory),
            "{}",
            p.id()
        );
        let deviation = child
            .path_deviation_mm
            .expect("a band records the deviation");
        assert!(deviation <= band_mm, "{}: {deviation} mm", p.id());
        assert!(
            child.cost <= line_cost * (1.0 + 1e-9),
            "{}: {} > {line_cost}",
            p.id(),
            child.cost
        );
        let (a, b) = (p.trajectory().samples(), child.trajectory.samples());
        for j in 0..model.nv() {
            for k in [0, a.nrows() - 1] {
                assert!(
                    (a[(k, j)] - b[(k, j)]).abs() < 1e-12,
                    "{}: joint {j}",
                    p.id()
                );
            }
        }
        parents += p.cost();
        lines += line_cost;
        children += child.cost;
    }
    assert!(
        infeasible <= 2,
        "{infeasible} of 12 parents had no feasible offspring"
    );
    let (line_saving, child_saving) = (1.0 - lines / parents, 1.0 - children / parents);
    assert!(
        child_saving > 3.0 * line_saving && child_saving > 0.08,
        "the line saves {line_saving:.3}, the operator {child_saving:.3}"
    );
}

/// The torque scale of the evolution's weights is exactly 1 on the default robot: on the shipped
/// human database and on the database evolved from it (its human ancestors' costs), so the shipped
/// snapshots are those of the absolute weights.
#[test]
fn the_torque_scale_is_exactly_one_on_every_shipped_database() {
    use evomotion::evolve::{DEFAULT_ROBOT_REACH_COST, torque_scale};
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("db_snapshots");
    for name in ["human", "default"] {
        let s = Snapshot::load(&dir.join(format!("{name}.json"))).expect("shipped snapshot");
        let scale = torque_scale(s.model(), s.database()).expect("scale");
        assert_eq!(scale, 1.0, "{name}");
    }
    // the constant is the human database's mean cost
    let human = Snapshot::load(&dir.join("human.json")).expect("human.json");
    let mean = human.database().total_cost() / human.database().len() as f64;
    assert_eq!(mean, DEFAULT_ROBOT_REACH_COST);
}

/// On an arm whose reaches cost much more than the default robot's, the evolution's correction
/// finds its hand weight in each step (`evolve::evolution_correction`): one solve that ends on the
/// band's edge, cheaper than the weight ladder's optimum, which the ladder's factor-2 steps leave
/// inside it. The default arm's human reaches at the Panda's torque scale (50.88), against their
/// own hand paths.
#[test]
fn on_a_heavy_arm_the_evolution_correction_ends_on_the_band_edge_cheaper_than_the_ladder() {
    use evomotion::correct::{
        BandSearch, CorrectionSettings, EDGE_TARGET, OptimizerOptions, correct_in_band,
    };
    use evomotion::evolve::{DEFAULT_MAX_PATH_DEVIATION_MM, evolution_correction};
    use evomotion::robot::fingertip::fingertip_path;
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("db_snapshots");
    let human = Snapshot::load(&dir.join("human.json")).expect("human.json");
    let model = human.model();
    let mut data = model.make_data();
    let (band, scale) = (DEFAULT_MAX_PATH_DEVIATION_MM, 50.88);
    let options = OptimizerOptions::default();
    let edge_settings = evolution_correction(scale, 1.0);
    assert_eq!(edge_settings.search, BandSearch::InStep);
    let ladder_settings = CorrectionSettings::EVOLUTION.with_torque_scale(scale);
    for parent in [0, 9, 18, 27] {
        let start = human.database().primitives()[parent].trajectory();
        let anchor = fingertip_path(model, &mut data, start.samples()).expect("fk");
        let edge = correct_in_band(
            model,
            &mut data,
            start,
            &anchor,
            band,
            &options,
            &edge_settings,
        )
        .expect("in-step correction");
        let ladder = correct_in_band(
            model,
            &mut data,
            start,
            &anchor,
            band,
            &options,
            &ladder_settings,
        )
        .expect("ladder correction");
        assert!(edge.feasible, "{parent}: in-step correction not feasible");
        assert!(
            edge.path_deviation_mm >= 0.98 * EDGE_TARGET * band && edge.path_deviation_mm <= band,
            "{parent}: in-step correction ends {} mm from the anchor, band {band}",
            edge.path_deviation_mm
        );
        assert!(
            ladder.path_deviation_mm < edge.path_deviation_mm,
            "{parent}: ladder {} mm, in-step {} mm",
            ladder.path_deviation_mm,
            edge.path_deviation_mm
        );
        assert!(
            edge.cost < ladder.cost && edge.cost < edge.initial_cost,
            "{parent}: in-step {} against the ladder's {} (start {})",
            edge.cost,
            ladder.cost,
            edge.initial_cost
        );
    }
}
