//! The trade-off's library parts on shipped data: the human ancestors of the evolved default are the
//! shipped generation-0 reaches, and the band sweep (on a reduced database, one generation) keeps
//! each band's primitives inside it and its LOSO point is the evaluation of that evolution.

use std::path::Path;
use std::sync::atomic::AtomicBool;

use evomotion::database::{Database, StructureSpec};
use evomotion::evolve::{EvolveOptions, POLISH_BAND_MM, REDUNDANCY_BAND_MM, evolve_database};
use evomotion::quality::{LosoOptions, subject_of};
use evomotion::report::pareto::{
    self, ParetoKind, SweepOptions, human_ancestors, is_evolved, sweep_points,
};
use evomotion::snapshot::Snapshot;

/// The shipped human reaches of three people under `general:4`.
fn three_people(human: &Snapshot) -> Database {
    let kept: Vec<_> = human
        .database()
        .primitives()
        .iter()
        .filter(|p| ["ADL001", "ADL002", "ADL003"].contains(&subject_of(p).unwrap().as_str()))
        .cloned()
        .collect();
    assert_eq!(kept.len(), 9);
    Database::new(kept, StructureSpec::General { k: 4 }).expect("database")
}

fn shipped(name: &str) -> Snapshot {
    Snapshot::load(&Path::new("db_snapshots").join(name)).expect("shipped snapshot loads")
}

#[test]
fn the_human_ancestors_of_the_evolved_default_are_the_shipped_human_reaches() {
    let default = shipped("default.json");
    let human = shipped("human.json");
    assert!(is_evolved(default.database()) && !is_evolved(human.database()));
    let ancestors = human_ancestors(default.model(), default.database()).expect("ancestors");
    assert!(!is_evolved(&ancestors));
    assert_eq!(ancestors.spec(), default.database().spec());
    assert_eq!(ancestors.len(), human.database().len());
    for (a, h) in ancestors
        .primitives()
        .iter()
        .zip(human.database().primitives())
    {
        assert_eq!(a.id(), h.id());
        assert_eq!(a.condition(), h.condition());
        assert_eq!(
            a.trajectory().samples(),
            h.trajectory().samples(),
            "{}",
            a.id()
        );
        assert_eq!(a.trajectory().duration(), h.trajectory().duration());
        assert!((a.cost() - h.cost()).abs() <= 1e-9 * h.cost(), "{}", a.id());
        assert_eq!(subject_of(a).unwrap(), subject_of(h).unwrap());
    }
}

#[test]
fn the_sweep_keeps_each_band_and_its_point_is_the_loso_of_that_evolution() {
    // three people's reaches, one generation: a sweep small enough for the test profile
    let human = shipped("human.json");
    let model = human.model();
    let database = three_people(&human);
    let options = SweepOptions {
        bands_mm: vec![Some(5.0), None],
        evolve: EvolveOptions {
            generations: 1,
            threads: 1,
            ..EvolveOptions::default()
        },
        method_points_at_mm: None,
        hand_blends: Vec::new(),
        method_points_at_blend: None,
    };
    let points = sweep_points(model, &database, "three people", &options).expect("sweep");
    assert!(
        points.iter().all(|p| p.operator.as_deref() == Some("line")),
        "{points:#?}"
    );
    let of = |kind: ParetoKind, band: Option<f64>| {
        points
            .iter()
            .find(|p| p.kind == kind && p.band_mm == band)
            .unwrap_or_else(|| panic!("no {kind:?} point of band {band:?} in {points:#?}"))
    };
    // every survivor of the 5 mm band is within 5 mm of its ancestor, so their mean is too
    let banded = of(ParetoKind::History, Some(5.0));
    assert_eq!((banded.n, banded.generation), (9, Some(1)));
    assert!(banded.distance_mm <= 5.0 + 1e-9, "{banded:?}");
    // without a band the torque alone moves the hand further
    let free = of(ParetoKind::History, None);
    assert!(
        free.distance_mm > banded.distance_mm,
        "{free:?} vs {banded:?}"
    );
    assert_eq!(free.method, "no band");

    // the LOSO point of the band is the evaluation of the evolution run here
    let run = evolve_database(
        model,
        &database,
        &EvolveOptions {
            max_path_deviation_mm: Some(5.0),
            ..options.evolve.clone()
        },
        &|_| {},
        &AtomicBool::new(false),
    )
    .expect("evolution");
    let report = pareto::loso(model, &run.database, LosoOptions::default()).expect("loso");
    let all = pareto::overall(&report).expect("reaches");
    let sweep = of(ParetoKind::Sweep, Some(5.0));
    assert_eq!(sweep.method, "band 5 mm");
    assert_eq!(sweep.n, all.cases);
    assert_eq!(sweep.distance_mm, 1e3 * all.chord_generated);
    assert_eq!(sweep.torque_cost, all.torque_generated);
    assert_eq!(
        banded.torque_cost,
        run.history.last().unwrap().mean_cost,
        "the history point is the last row"
    );
}

/// `options` narrowed to one band and one generation on one thread, and its sweep of
/// `database` (named `three people`).
fn one_band_sweep(
    human: &Snapshot,
    database: &Database,
    options: &mut SweepOptions,
    band_mm: f64,
) -> Vec<pareto::ParetoPoint> {
    options.bands_mm = vec![Some(band_mm)];
    options.evolve.generations = 1;
    options.evolve.threads = 1;
    sweep_points(human.model(), database, "three people", options).expect("sweep")
}

#[test]
fn the_polish_sweep_keeps_its_band_and_its_default_band_s_points_are_that_database_s_answers() {
    let human = shipped("human.json");
    let model = human.model();
    let database = three_people(&human);
    let mut options = SweepOptions::polish(&human);
    assert_eq!(options.operator_name(), "polish");
    assert!(options.bands_mm.contains(&Some(POLISH_BAND_MM)));
    let points = one_band_sweep(&human, &database, &mut options, POLISH_BAND_MM);
    assert!(
        points
            .iter()
            .all(|p| p.operator.as_deref() == Some("polish") && p.band_mm == Some(POLISH_BAND_MM)),
        "{points:#?}"
    );
    let one = |kind: ParetoKind, method: &str| {
        let found: Vec<_> = points
            .iter()
            .filter(|p| p.kind == kind && p.method == method)
            .collect();
        assert_eq!(found.len(), 1, "{kind:?} {method} in {points:#?}");
        found[0]
    };
    let band = pareto::band_label(Some(POLISH_BAND_MM));
    let history = one(ParetoKind::History, &band);
    assert!(history.distance_mm <= POLISH_BAND_MM + 1e-9, "{history:?}");
    let sweep = one(ParetoKind::Sweep, &band);
    assert_eq!(sweep.structure, "three people");

    // the default band's evolution is a database of its own: its plain and `optimize` answers
    let run = evolve_database(
        model,
        &database,
        &EvolveOptions {
            max_path_deviation_mm: Some(POLISH_BAND_MM),
            band_follows_robot: false,
            ..options.evolve.clone()
        },
        &|_| {},
        &AtomicBool::new(false),
    )
    .expect("evolution");
    let plain = pareto::loso(model, &run.database, LosoOptions::default()).expect("loso");
    let plain = pareto::overall(&plain).expect("reaches");
    let generated = one(ParetoKind::Loso, pareto::GENERATED);
    assert_eq!(generated.structure, format!("three people, {band}"));
    assert_eq!(
        (generated.distance_mm, generated.torque_cost),
        (1e3 * plain.chord_generated, plain.torque_generated)
    );
    assert_eq!(
        (sweep.distance_mm, sweep.torque_cost),
        (generated.distance_mm, generated.torque_cost)
    );
    let optimized = pareto::loso(
        model,
        &run.database,
        LosoOptions {
            optimize: true,
            ..LosoOptions::default()
        },
    )
    .expect("loso --optimize");
    let optimized = pareto::overall(&optimized).expect("reaches");
    let point = one(ParetoKind::Loso, pareto::OPTIMIZE);
    assert_eq!(point.torque_cost, optimized.torque_generated);
    assert!(point.torque_cost < generated.torque_cost, "{point:?}");
}

/// The redundancy sweep (`evolve --operator redundancy` per band): named so, its default band's
/// database answered with the ancestors' hand (the sweep point's hand distance is the human
/// database's, to 0.01 mm, and its torque lower).
#[test]
fn the_redundancy_sweep_is_named_so_and_its_default_band_s_answers_keep_the_human_hand() {
    let human = shipped("human.json");
    let model = human.model();
    let database = three_people(&human);
    let mut options = SweepOptions::redundancy(&human).expect("the torque scale");
    assert_eq!(options.operator_name(), "redundancy");
    assert!(options.bands_mm.contains(&Some(REDUNDANCY_BAND_MM)));
    let points = one_band_sweep(&human, &database, &mut options, REDUNDANCY_BAND_MM);
    assert!(
        points
            .iter()
            .all(|p| p.operator.as_deref() == Some("redundancy")),
        "{points:#?}"
    );
    let band = pareto::band_label(Some(REDUNDANCY_BAND_MM));
    let sweep = points
        .iter()
        .find(|p| p.kind == ParetoKind::Sweep && p.method == band)
        .expect("the sweep point");
    let people = pareto::loso(model, &database, LosoOptions::default()).expect("loso");
    let people = pareto::overall(&people).expect("reaches");
    assert!(
        (sweep.distance_mm - 1e3 * people.chord_generated).abs() < 0.01,
        "{} against the human database's {}",
        sweep.distance_mm,
        1e3 * people.chord_generated
    );
    assert!(sweep.torque_cost < people.torque_generated, "{sweep:?}");
    assert!(
        points.iter().any(|p| p.method == pareto::OPTIMIZE),
        "{points:#?}"
    );
}

/// The hand-blend sweep (`evolve --operator redundancy --hand-blend S` of a line-evolved
/// database, per share): each point named by its share, and its answers' hands are those of the
/// database whose hand it keeps: at share 0 the human database's, at share 1 the line-evolved
/// database's (to 0.01 mm), each for less torque than that database.
#[test]
fn the_hand_blend_sweep_keeps_the_people_s_hand_at_0_and_the_line_evolution_s_at_1() {
    let (human, default) = (shipped("human.json"), shipped("default.json"));
    let model = human.model();
    let people = three_people(&human);
    let evolved = Database::new(
        default
            .database()
            .primitives()
            .iter()
            .filter(|p| people.primitives().iter().any(|q| q.id() == p.id()))
            .cloned()
            .collect(),
        StructureSpec::General { k: 4 },
    )
    .expect("database");
    let mut options = SweepOptions::hand_blend(&default).expect("the torque scale");
    assert_eq!(options.hand_blends, pareto::HAND_BLEND_SWEEP);
    options.hand_blends = vec![0.0, 1.0];
    options.method_points_at_blend = None;
    options.evolve.generations = 1;
    options.evolve.threads = 1;
    let points = sweep_points(model, &evolved, "three people", &options).expect("sweep");
    for (share, source) in [(0.0, &people), (1.0, &evolved)] {
        let sweep = points
            .iter()
            .find(|p| p.kind == ParetoKind::Sweep && p.hand_blend == Some(share))
            .expect("the sweep point");
        assert_eq!(sweep.method, format!("share {share}"));
        assert_eq!(sweep.operator.as_deref(), Some("redundancy"));
        let own = pareto::loso(model, source, LosoOptions::default()).expect("loso");
        let own = pareto::overall(&own).expect("reaches");
        assert!(
            (sweep.distance_mm - 1e3 * own.chord_generated).abs() < 0.01,
            "share {share}: {} against its hand's database's {}",
            sweep.distance_mm,
            1e3 * own.chord_generated
        );
        assert!(sweep.torque_cost < own.torque_generated, "{sweep:?}");
    }
}
