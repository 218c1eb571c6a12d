//! `evomotion report` end to end on the shipped human snapshot: the table's numbers are recomputed
//! here from the snapshots (independently of the report's own arithmetic), and the SVGs are written
//! and well-formed, the trade-off and the answer plot with their series named.

use std::path::Path;

use evomotion::database::StructureSpec;
use evomotion::generate::generate;
use evomotion::quality::LosoReport;
use evomotion::report::pareto::pareto_markdown;
use evomotion::report::{ParetoKind, Report};
use evomotion::report::{
    REPORT_RATE_HZ, ReportInputs, VALIDATION_GRID, mean_duration, report_request,
    validation_targets, write_report,
};
use evomotion::snapshot::{EvolutionRecord, GenerationRow, Snapshot};

use crate::svg_common;
use svg_common::{assert_well_formed, escaped};

fn human() -> Snapshot {
    Snapshot::load(Path::new("db_snapshots/human.json")).expect("shipped human snapshot loads")
}

fn restructured(base: &Snapshot, spec: StructureSpec) -> Snapshot {
    let database = base.database().restructure(spec).expect("restructure");
    let cost = database.total_cost();
    let n = database.len();
    // a one-row history, so the cost plot has something of this structure to show
    let history = vec![GenerationRow {
        generation: 0,
        total_cost: cost,
        mean_cost: cost / n as f64,
        survivors: 0,
        human_drift: 0.0,
        mean_path_deviation_mm: None,
    }];
    base.derive(
        None,
        format!("{spec} of the human snapshot"),
        database,
        Some(EvolutionRecord {
            params: serde_json::Value::Null,
            history,
        }),
    )
    .expect("derive")
}

#[test]
fn table_numbers_are_recomputed_and_svgs_are_well_formed() {
    let general = human();
    let type1 = restructured(&general, StructureSpec::TYPE1);
    let type2 = restructured(&general, StructureSpec::TYPE2);
    let dir = tempfile::tempdir().unwrap();
    let report = write_report(
        ReportInputs {
            general: &general,
            type1: &type1,
            type2: &type2,
            human: None,
        },
        dir.path(),
    )
    .expect("report");

    // the validation grid: cell centres of the conditions' box
    let (lo, hi) = general.database().condition_box();
    for p in general.database().primitives() {
        for a in 0..3 {
            assert!(lo[a] <= p.condition()[a] && p.condition()[a] <= hi[a]);
        }
    }
    let targets = validation_targets(lo, hi, VALIDATION_GRID);
    assert_eq!(targets.len(), 18);
    assert_eq!(report.targets, targets);
    let duration = mean_duration(&general);
    let start = general.database().rest_posture();
    assert!((report.duration - duration).abs() < 1e-12);

    // general motions, to compare against
    let reference: Vec<_> = targets
        .iter()
        .map(|t| generate(&general, &report_request(*t, duration, &start)).ok())
        .collect();
    assert_eq!(report.rows.len(), 3);
    for (row, snap) in report.rows.iter().zip([&general, &type1, &type2]) {
        assert_eq!(row.primitives, snap.database().len());
        assert_eq!(row.bytes, snap.to_json_bytes().len());
        assert_eq!(row.structure, snap.database().spec().to_string());
        let (mut n, mut torque, mut jerk, mut reach, mut rms) = (0usize, 0.0, 0.0, 0.0, 0.0);
        for (t, r0) in targets.iter().zip(&reference) {
            let Some(r0) = r0 else { continue };
            let Ok(r) = generate(snap, &report_request(*t, duration, &start)) else {
                continue;
            };
            n += 1;
            // torque cost ½∫‖τ‖² dt by the trapezoid rule over the output efforts, recomputed here
            let dt = 1.0 / REPORT_RATE_HZ;
            let e: Vec<f64> = r
                .points
                .iter()
                .map(|p| 0.5 * p.effort.iter().map(|x| x * x).sum::<f64>())
                .collect();
            let times: Vec<f64> = r.points.iter().map(|p| p.time_from_start).collect();
            let last_dt = times[times.len() - 1] - times[times.len() - 2];
            let mut j = 0.0;
            for k in 1..e.len() {
                let h = times[k] - times[k - 1];
                assert!(h <= dt + 1e-9 && (k < e.len() - 1 || (h - last_dt).abs() < 1e-12));
                j += 0.5 * h * (e[k] + e[k - 1]);
            }
            assert!(
                (j - r.measures.torque_cost).abs() <= 1e-6 * j.max(1.0),
                "torque cost {j} vs {}",
                r.measures.torque_cost
            );
            torque += j;
            jerk += r.measures.squared_jerk_cost;
            reach += r.measures.reach_error;
            let mut sq = 0.0;
            let mut count = 0usize;
            for (p, p0) in r.points.iter().zip(&r0.points) {
                for (a, b) in p.positions.iter().zip(p0.positions) {
                    sq += (a - b) * (a - b);
                    count += 1;
                }
            }
            assert_eq!(r.points.len(), r0.points.len());
            rms += (sq / count as f64).sqrt();
        }
        assert_eq!(row.answered, n);
        // every target is counted once: answered, failed, or not answered by the reference
        let unreferenced = reference.iter().filter(|r| r.is_none()).count();
        assert_eq!(row.reference_unanswered, unreferenced, "{}", row.label);
        assert_eq!(
            row.answered + row.failed + row.reference_unanswered,
            targets.len(),
            "{}",
            row.label
        );
        let n = n as f64;
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1e-12);
        assert!(close(row.torque_cost, torque / n), "{}", row.label);
        assert!(close(row.squared_jerk_cost, jerk / n), "{}", row.label);
        assert!((row.reach_error - reach / n).abs() < 1e-12, "{}", row.label);
        assert!(
            (row.similarity_rms - rms / n).abs() < 1e-12,
            "{}",
            row.label
        );
        assert!(
            row.max_reach_error < 1e-3,
            "{}: reaches its targets",
            row.label
        );
    }
    // human-likeness: the general row's LOSO figure is the evaluation's overall mean, recomputed
    // here as the mean over its per-reach cases
    let loso = evomotion::quality::leave_one_subject_out(
        general.model(),
        general.database(),
        "general",
        evomotion::quality::with_structure(*general.database().spec()),
    )
    .expect("loso on the human snapshot");
    let mean = loso.cases.iter().map(|c| c.rms_generated).sum::<f64>() / loso.cases.len() as f64;
    let got = report.rows[0]
        .loso_rms
        .expect("human primitives have subjects");
    assert!((got - mean).abs() < 1e-9, "loso {got} vs {mean}");
    assert!(got > 0.0);
    assert_eq!(report.rows[0].similarity_rms, 0.0);
    assert!(report.rows[0].answered > 0);
    assert!(report.rows[1].primitives < report.rows[0].primitives);
    assert!(report.rows[2].primitives < report.rows[1].primitives);
    assert!(report.rows[1].similarity_rms > 0.0);

    // the files: table.json is the report; table.md has one line per structure; SVGs well-formed
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("table.json")).unwrap()).unwrap();
    assert_eq!(json["rows"].as_array().unwrap().len(), 3);
    assert_eq!(
        json["rows"][1]["primitives"].as_u64().unwrap() as usize,
        type1.database().len()
    );
    let md = std::fs::read_to_string(dir.path().join("table.md")).unwrap();
    for label in ["| general |", "| type 1 |", "| type 2 |"] {
        assert!(md.contains(label), "table.md lacks {label}");
    }
    for name in [
        "costs.svg",
        "trajectories_A.svg",
        "trajectories_B.svg",
        "fingertip_paths.svg",
        "workspace.svg",
        "pareto.svg",
        "answer.svg",
    ] {
        let svg = std::fs::read_to_string(dir.path().join(name)).unwrap();
        assert_well_formed(&svg, name);
        assert!(
            svg.contains("<polyline") || svg.contains("<path"),
            "{name}: draws lines"
        );
    }
    // the workspace draws one rectangle per cell of each clustered structure
    let ws = std::fs::read_to_string(dir.path().join("workspace.svg")).unwrap();
    let cells = type1.database().cell_boxes().len() + type2.database().cell_boxes().len();
    assert!(ws.matches("<rect").count() >= cells);
    check_trade_off(&report, dir.path(), &general, &loso);
}

/// The trade-off of the same report: the general structure's LOSO points are its evaluation's means
/// (`loso`), every structure has its generated point, the optimiser never costs more, and the files
/// name them; the answer plot names every joint.
fn check_trade_off(report: &Report, dir: &Path, general: &Snapshot, loso: &LosoReport) {
    let all = loso.summaries.last().expect("the mean over all");
    let at = |method: &str, structure: &str| {
        report
            .pareto
            .iter()
            .find(|p| {
                p.kind == ParetoKind::Loso
                    && p.method == method
                    && p.structure.starts_with(structure)
            })
            .unwrap_or_else(|| panic!("no {method} point of {structure}: {:#?}", report.pareto))
    };
    let q = at("quintic", "general (");
    assert_eq!(
        (q.distance_mm, q.torque_cost, q.n),
        (1e3 * all.chord_min_jerk, all.torque_min_jerk, all.cases)
    );
    let g = at("generated", "general (");
    assert_eq!(
        (g.distance_mm, g.torque_cost),
        (1e3 * all.chord_generated, all.torque_generated)
    );
    assert_eq!(at("real reaches", "general (").distance_mm, 0.0);
    for structure in ["type 1 (", "type 2 ("] {
        assert!(
            at("generated", structure).n < all.cases,
            "{structure}: fewer reaches held"
        );
    }
    assert!(at("optimize", "general (").torque_cost <= g.torque_cost + 1e-12);
    // no sweep asked for, no peer given: none made up, and the notes say so
    assert!(report.pareto.iter().all(|p| p.kind != ParetoKind::Sweep));
    assert!(
        report
            .pareto_notes
            .iter()
            .any(|n| n.contains("--peer promp=FILE"))
    );

    let svg = std::fs::read_to_string(dir.join("pareto.svg")).unwrap();
    for label in [
        "generated [general",
        "generated [type 1",
        "generated [type 2",
        "quintic [",
        "optimize [",
        "real reaches [",
        "another person, same task",
    ] {
        assert!(svg.contains(&escaped(label)), "pareto.svg lacks {label:?}");
    }
    let md = std::fs::read_to_string(dir.join("pareto.md")).unwrap();
    assert_eq!(md, pareto_markdown(&report.pareto));
    assert!(md.contains("| quintic | general (general:9) |"), "{md}");
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("table.json")).unwrap()).unwrap();
    assert_eq!(
        json["pareto"].as_array().unwrap().len(),
        report.pareto.len()
    );

    let answer = std::fs::read_to_string(dir.join("answer.svg")).unwrap();
    for joint in general.model().joint_names() {
        assert!(answer.contains(joint.as_str()), "answer.svg lacks {joint}");
    }
    assert_eq!(json["answer"]["points"], report.answer.points);
    assert!(
        report.answer.acceleration_roughness < 0.2,
        "{:?}",
        report.answer
    );
}

/// A target without a reference motion is counted, not hidden: answered, failed and
/// `reference_unanswered` add up to the grid.
#[test]
fn a_target_the_reference_did_not_answer_is_counted() {
    let general = human();
    let (lo, hi) = general.database().condition_box();
    let targets = validation_targets(lo, hi, VALIDATION_GRID);
    let duration = mean_duration(&general);
    let start = general.database().rest_posture();
    let mut reference: Vec<_> = targets
        .iter()
        .map(|t| {
            generate(&general, &report_request(*t, duration, &start))
                .ok()
                .map(|r| evomotion::report::positions_matrix(&r))
        })
        .collect();
    assert!(reference.iter().all(Option::is_some), "precondition");
    reference[3] = None;
    reference[7] = None;
    let row = evomotion::report::structure_row(
        &evomotion::report::Labelled {
            label: "general".to_owned(),
            snapshot: &general,
        },
        &targets,
        &reference,
        duration,
        &start,
    );
    assert_eq!(row.reference_unanswered, 2);
    assert_eq!(row.failed, 0);
    assert_eq!(row.answered, targets.len() - 2);
}
