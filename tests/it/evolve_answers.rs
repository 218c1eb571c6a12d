//! The polishing operator (`evolve --operator polish`) on the shipped human database: the band
//! around each human ancestor held, the survivors as smooth as the default operator's, the same
//! result on one and two threads, the default operator's records unchanged, and the answers rule's
//! measure being the leave-one-subject-out answer it claims to be.

use std::sync::atomic::AtomicBool;

use evomotion::correct::{OptimizerOptions, trajectory_within_limits};
use evomotion::database::Origin;
use evomotion::evolve::evolution::{
    EVOLVED_DERIVATIVE_AGREEMENT, EVOLVED_ROUGHNESS_BOUND, ROUGHNESS_GROWTH,
};
use evomotion::evolve::{
    AnswerContext, EvolveOperator, EvolveOptions, POLISH_BAND_MM, PolishSettings,
    REDUNDANCY_BAND_MM, evolve_snapshot, human_database, polished_offspring,
};
use evomotion::motion::Trajectory;
use evomotion::quality::paths::{derivative_disagreement, fingertip_chord_distance, roughness};
use evomotion::quality::{leave_one_subject_out, with_structure};
use evomotion::snapshot::Snapshot;

fn human() -> Snapshot {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("db_snapshots");
    Snapshot::load(&dir.join("human.json")).expect("human.json")
}

fn polish_options(threads: usize, settings: PolishSettings, band_mm: f64) -> EvolveOptions {
    EvolveOptions {
        generations: 1,
        tolerance: 0.0,
        threads,
        // a derived id hashes the creation time, which the stamp replaces only afterwards
        id: Some("human-polished".into()),
        max_path_deviation_mm: Some(band_mm),
        operator: EvolveOperator::Polish(settings),
        ..EvolveOptions::default()
    }
}

#[test]
fn polishing_keeps_every_hand_in_its_band_smooth_and_the_same_on_one_and_two_threads() {
    // measured: 35 of 36 survive the first generation, 10.5 % cheaper in total
    polished_in_band_and_deterministic(PolishSettings::default(), POLISH_BAND_MM, 30);
}

/// The evolution of the redundancy alone (`evolve --operator redundancy`): every offspring within
/// 1 mm of its ancestor's hand, smooth, the same on one and two threads, and marked as keeping its
/// ancestor's hand path (in its origin, through the snapshot file, and in the parameters); the
/// primitives that no offspring replaced stay unmarked human demonstrations.
#[test]
fn the_redundancy_evolution_keeps_each_hand_within_1_mm_and_marks_its_offspring() {
    let one =
        polished_in_band_and_deterministic(PolishSettings::redundancy(1.0), REDUNDANCY_BAND_MM, 30);
    let params = &one.evolution().expect("an evolution record").params;
    assert_eq!(params["operator"]["hand_from_ancestor"], true);
    assert_eq!(params["operator"]["functions"], 6);
    let again = Snapshot::from_json_bytes(&one.to_json_bytes()).expect("reads back");
    for p in again.database().primitives() {
        match p.origin() {
            Origin::Evolved {
                hand_from_ancestor, ..
            } => {
                assert!(*hand_from_ancestor, "{}", p.id());
                assert!(p.follows_ancestor_hand(), "{}", p.id());
                assert_eq!(
                    Some(p.hand_source().samples()),
                    p.human(),
                    "{}: the hand motion is the ancestor's",
                    p.id()
                );
            }
            Origin::Human { .. } => {
                assert!(!p.follows_ancestor_hand(), "{}", p.id());
                assert_eq!(p.hand_source(), p.trajectory(), "{}", p.id());
            }
        }
    }
    // the polish without the mark writes no such field (its records stay as they were)
    let unmarked = PolishSettings::default();
    assert!(!unmarked.hand_from_ancestor);
    assert!(
        EvolveOperator::Polish(unmarked)
            .params_json()
            .expect("a record")["hand_from_ancestor"]
            .is_null()
    );
}

/// The coherent start (each parent plus its selection's mean of the first polishes) keeps the
/// boundary conditions, so its offspring obey the same band, smoothness and determinism.
#[test]
fn coherent_polishing_keeps_every_hand_in_its_band_and_the_same_on_one_and_two_threads() {
    let settings = PolishSettings {
        coherent_jerk: Some(1e-5),
        ..PolishSettings::default()
    };
    polished_in_band_and_deterministic(settings, POLISH_BAND_MM, 1);
}

/// The start from the answers' corrections (`--polish-selection-jerk`), polished within the
/// band: its offspring obey the same band, smoothness, ends and determinism.
#[test]
fn selection_polishing_keeps_every_hand_in_its_band_and_the_same_on_one_and_two_threads() {
    let settings = PolishSettings {
        selection_jerk: Some(1e-5),
        ..PolishSettings::default()
    };
    // measured: 8 of 36 survive the first generation
    let one = polished_in_band_and_deterministic(settings, POLISH_BAND_MM, 5);
    let params = &one.evolution().expect("an evolution record").params;
    assert_eq!(params["operator"]["selection_jerk"], 1e-5);
}

/// The answers' corrections kept as they are (`--polish-selection-only`), with no band of their
/// own to speak of (1 m): every survivor is its parent plus a change that vanishes at both ends,
/// cheaper, smooth and within the limits, the same on one and two threads.
#[test]
fn the_answers_corrections_alone_keep_the_ends_smooth_and_the_same_on_one_and_two_threads() {
    let settings = PolishSettings {
        selection_jerk: Some(1e-3),
        selection_only: true,
        selection_band_mm: Some(3.0),
        ..PolishSettings::default()
    };
    // measured: 35 of 36 survive the first generation
    let one = polished_in_band_and_deterministic(settings, 1000.0, 30);
    let params = &one.evolution().expect("an evolution record").params;
    assert_eq!(params["operator"]["selection_only"], true);
    assert_eq!(params["operator"]["selection_band_mm"], 3.0);
}

fn polished_in_band_and_deterministic(
    settings: PolishSettings,
    band_mm: f64,
    least_survivors: usize,
) -> Snapshot {
    let input = human();
    let stamp = "2026-12-13T00:00:00Z";
    let run = |threads| {
        evolve_snapshot(
            &input,
            &polish_options(threads, settings, band_mm),
            &|_| {},
            &AtomicBool::new(false),
        )
        .expect("evolves")
        .snapshot
        .with_created_at(stamp)
        .expect("stamp")
    };
    let (one, two) = (run(1), run(2));
    assert!(
        one.to_json_bytes() == two.to_json_bytes(),
        "1-thread and 2-thread snapshots differ"
    );
    let model = one.model();
    let mut data = model.make_data();
    let mut survivors = 0;
    for (p, parent) in one
        .database()
        .primitives()
        .iter()
        .zip(input.database().primitives())
    {
        let Some(h) = p.human() else { continue };
        survivors += 1;
        let mm = 1e3
            * fingertip_chord_distance(model, &mut data, p.trajectory().samples(), h)
                .expect("fingertip paths");
        assert!(mm <= band_mm + 1e-9, "{}: {mm:.3} mm", p.id());
        assert!(
            trajectory_within_limits(model, p.trajectory()),
            "{}",
            p.id()
        );
        assert!(p.cost() < parent.cost(), "{}: not cheaper", p.id());
        let own = roughness(p.trajectory()).expect("roughness");
        let ancestor =
            roughness(&Trajectory::new(p.trajectory().duration(), h.clone()).expect("ancestor"))
                .expect("roughness");
        assert!(
            own <= EVOLVED_ROUGHNESS_BOUND && own <= ROUGHNESS_GROWTH * ancestor,
            "{}: roughness {own} (ancestor {ancestor})",
            p.id()
        );
        let (v, a) = derivative_disagreement(p.trajectory()).expect("derivatives");
        assert!(
            v <= EVOLVED_DERIVATIVE_AGREEMENT.0 && a <= EVOLVED_DERIVATIVE_AGREEMENT.1,
            "{}: {v} {a}",
            p.id()
        );
        let (x, y) = (parent.trajectory().samples(), p.trajectory().samples());
        for j in 0..model.nv() {
            for k in [0, x.nrows() - 1] {
                assert!(
                    (x[(k, j)] - y[(k, j)]).abs() < 1e-12,
                    "{}: joint {j}",
                    p.id()
                );
            }
        }
    }
    assert!(survivors >= least_survivors, "{survivors} survivors");
    let params = &one.evolution().expect("an evolution record").params;
    assert_eq!(params["operator"]["kind"], "polish");
    assert!(
        EvolveOptions::default()
            .params_json()
            .get("operator")
            .is_none(),
        "the default operator's records stay as they were"
    );
    one
}

/// The answers rule measures each answer as leave one subject out does: the generation's own
/// answer to a primitive's held-out request costs what the LOSO answer to it costs, and on the
/// human database it is the human database's answer (0 mm from it). With the child equal to its
/// parent, every answer it takes part in is unchanged.
#[test]
fn the_answers_measure_is_the_leave_one_subject_out_answer() {
    let input = human();
    let (model, database) = (input.model(), input.database());
    let mut data = model.make_data();
    let human = human_database(database).expect("human database");
    let context = AnswerContext::new(model, &mut data, database, &human).expect("context");
    let report = leave_one_subject_out(
        model,
        database,
        "general:9",
        with_structure(*database.spec()),
    )
    .expect("loso");
    assert!(report.failures.is_empty());
    let current = context.current();
    assert_eq!(current.len(), database.len());
    for case in &report.cases {
        let j = database.index_of(&case.primitive).expect("a primitive");
        let measure = current[j].unwrap_or_else(|| panic!("{}: no answer", case.primitive));
        assert!(
            measure.hand_mm.abs() < 1e-9,
            "{}: {}",
            case.primitive,
            measure.hand_mm
        );
        assert!(
            (measure.torque - case.torque_generated).abs() <= 1e-12 * case.torque_generated,
            "{}: {} against {}",
            case.primitive,
            measure.torque,
            case.torque_generated
        );
    }
    let parent = &database.primitives()[0];
    let pairs = context
        .with_child(model, &mut data, database, 0, parent)
        .expect("answers");
    assert!(
        !pairs.is_empty(),
        "the first primitive takes part in some answers"
    );
    for (before, after) in pairs {
        assert_eq!(before, after);
    }
}

/// An offspring the answers rule keeps has answers no farther from the human database's (in the
/// mean) than the rule's band, or than with its parent, and no costlier in the mean.
#[test]
fn an_offspring_kept_by_the_answers_rule_passes_it() {
    let input = human();
    let (model, database) = (input.model(), input.database());
    let mut data = model.make_data();
    let human = human_database(database).expect("human database");
    let context = AnswerContext::new(model, &mut data, database, &human).expect("context");
    let band = 1.0;
    let settings = PolishSettings {
        answers_band_mm: Some(band),
        ..PolishSettings::default()
    };
    let mut kept = 0;
    for i in 0..8 {
        let child = polished_offspring(
            model,
            &mut data,
            database,
            i,
            &OptimizerOptions::default(),
            POLISH_BAND_MM,
            &settings,
            Some(&context),
            None,
            // the shipped human database's torque scale: exactly 1
            1.0,
        )
        .expect("offspring");
        if !child.feasible {
            continue;
        }
        kept += 1;
        let p = &database.primitives()[i];
        let primitive = evomotion::database::Primitive::new(
            p.id(),
            p.condition(),
            child.trajectory.clone(),
            p.origin().clone(),
            child.cost,
        )
        .expect("primitive");
        let pairs = context
            .with_child(model, &mut data, database, i, &primitive)
            .expect("answers");
        let both: Vec<_> = pairs
            .iter()
            .map(|(b, a)| (b.expect("answered"), a.expect("answered")))
            .collect();
        let n = both.len().max(1) as f64;
        let hand = both.iter().map(|(_, a)| a.hand_mm).sum::<f64>() / n;
        let hand_before = both.iter().map(|(b, _)| b.hand_mm).sum::<f64>() / n;
        let torque = both.iter().map(|(_, a)| a.torque).sum::<f64>();
        let torque_before = both.iter().map(|(b, _)| b.torque).sum::<f64>();
        assert!(
            hand <= band.max(hand_before) + 1e-12,
            "{}: {hand} mm",
            p.id()
        );
        assert!(
            torque <= torque_before,
            "{}: {torque} > {torque_before}",
            p.id()
        );
    }
    eprintln!("{kept} of 8 offspring kept by the answers rule");
}

/// The redundancy evolution of the line-evolved default with a hand blend
/// (`evolve --from db_snapshots/default.json --operator redundancy --hand-blend S`): generation 0
/// is each evolved primitive moved to `(1 − S)·its human ancestor + S·itself`; each offspring keeps
/// that blend as its hand motion (in the file too) and stays within 1 mm of it, smooth and
/// cheaper; a primitive no offspring replaced is the blend itself; the record says the share. At
/// S = 0 the blend is the human database, and the motions are the redundancy evolution of
/// `human.json` (the shipped `keep_hand.json`) sample for sample.
#[test]
fn the_redundancy_evolution_of_the_default_keeps_the_hands_blended_toward_the_people() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("db_snapshots");
    let default = Snapshot::load(&dir.join("default.json")).expect("default.json");
    let evolve = |share: f64, generations: u32| {
        let options = EvolveOptions {
            generations,
            ..polish_options(
                2,
                PolishSettings {
                    hand_blend: Some(share),
                    ..PolishSettings::redundancy(1.0)
                },
                REDUNDANCY_BAND_MM,
            )
        };
        evolve_snapshot(&default, &options, &|_| {}, &AtomicBool::new(false))
            .expect("evolves")
            .snapshot
    };
    let share = 0.6;
    let one = Snapshot::from_json_bytes(&evolve(share, 1).to_json_bytes()).expect("reads back");
    assert_eq!(
        one.evolution().expect("a record").params["operator"]["hand_blend"],
        share
    );
    let model = one.model();
    let mut data = model.make_data();
    let mut kept = 0;
    for (p, parent) in one
        .database()
        .primitives()
        .iter()
        .zip(default.database().primitives())
    {
        // a primitive the default did not evolve is its own human reach
        let own = parent.trajectory().samples();
        let human = parent.human().unwrap_or(own);
        let blend = human * (1.0 - share) + own * share;
        assert_eq!(p.real_samples(), human, "{}: the real reach kept", p.id());
        let close = |a: &nalgebra::DMatrix<f64>| (a - &blend).abs().max() < 1e-12;
        if p.follows_ancestor_hand() {
            kept += 1;
            assert!(
                close(p.hand_source().samples()),
                "{}: keeps the blend",
                p.id()
            );
            // the file carries the blend beside the real reach, unless they are one
            assert_eq!(p.hand().is_some(), parent.human().is_some(), "{}", p.id());
            let mm = 1e3
                * fingertip_chord_distance(model, &mut data, p.trajectory().samples(), &blend)
                    .expect("fingertip paths");
            assert!(mm <= REDUNDANCY_BAND_MM + 1e-9, "{}: {mm:.3} mm", p.id());
            assert!(
                trajectory_within_limits(model, p.trajectory()),
                "{}",
                p.id()
            );
            assert!(
                roughness(p.trajectory()).expect("roughness") <= EVOLVED_ROUGHNESS_BOUND,
                "{}",
                p.id()
            );
        } else {
            assert!(close(p.trajectory().samples()), "{}: the blend", p.id());
            assert!(close(p.hand_source().samples()), "{}", p.id());
        }
    }
    // measured: 36 of 36 offspring in the first generation
    assert!(kept >= 30, "{kept} offspring keep their blended hands");

    let keep_hand = Snapshot::load(&dir.join("keep_hand.json")).expect("keep_hand.json");
    let zero = evolve(0.0, 6);
    for (p, q) in zero
        .database()
        .primitives()
        .iter()
        .zip(keep_hand.database().primitives())
    {
        assert_eq!(p.id(), q.id());
        assert_eq!(
            p.trajectory().samples(),
            q.trajectory().samples(),
            "{}",
            p.id()
        );
        assert!(
            p.hand().is_none(),
            "{}: its hand is its human ancestor's",
            p.id()
        );
    }
}
