//! `GET /snapshots/{id}/report` and its plots: the JSON fits the document and its numbers are the
//! ones `evomotion::report` computes for the same snapshot, assembled here from the library's parts;
//! the plots are well-formed SVGs with the titles the report lists; one computation per report.

use std::path::Path;
use std::sync::Arc;

use evomotion::database::StructureSpec;
use evomotion::generate::generate;
use evomotion::motion::rms_joint_distance;
use evomotion::report::{
    Labelled, PLOT_NAMES, condition_box, mean_duration, positions_matrix, report_request,
    structure_table, validation_targets,
};
use evomotion::snapshot::Snapshot;
use serde_json::{Value, json};

use crate::api::helpers::{TestApp, base_id, spawn_app};
use crate::svg_common::assert_well_formed;

const REPORT: &str = "/snapshots/{id}/report";
const PLOT: &str = "/snapshots/{id}/report/plots/{name}";
/// A small validation grid, so each report takes a fraction of a second.
const GRID: [usize; 3] = [2, 1, 1];
const QUERY: &str = "?nx=2&ny=1&nz=1";

fn stored(app: &TestApp, id: &str) -> Arc<Snapshot> {
    app.state.store.get(id).expect("stored snapshot").snapshot
}

/// The shipped clustered type 1 snapshot, stored beside the default.
fn store_type1(app: &TestApp) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("db_snapshots/clustered_type1.json");
    let snapshot = Snapshot::load(&path).expect("shipped type 1 snapshot loads");
    let id = snapshot.id().to_string();
    app.state.store.insert(snapshot).expect("stored");
    id
}

/// The mean RMS joint distance between `snapshot`'s and `reference`'s motions to the targets, by
/// direct generation (targets the reference cannot answer left out, as the report does).
fn mean_rms(snapshot: &Snapshot, reference: &Snapshot, targets: &[[f64; 3]]) -> f64 {
    let duration = mean_duration(snapshot);
    let start = reference.database().rest_posture();
    let (mut sum, mut n) = (0.0, 0usize);
    for t in targets {
        let Ok(r) = generate(reference, &report_request(*t, duration, &start)) else {
            continue;
        };
        let s = generate(snapshot, &report_request(*t, duration, &start)).expect("answers");
        sum += rms_joint_distance(&positions_matrix(&s), &positions_matrix(&r));
        n += 1;
    }
    assert!(n > 0, "the reference answers some target");
    sum / n as f64
}

/// Numbers of two rows, equal to rounding of the JSON round trip.
fn assert_rows_equal(got: &Value, want: &Value) {
    let (got, want) = (got.as_object().unwrap(), want.as_object().unwrap());
    assert_eq!(got.len(), want.len(), "{got:?} vs {want:?}");
    for (key, w) in want {
        let g = &got[key];
        match (g.as_f64(), w.as_f64()) {
            (Some(g), Some(w)) => assert!(
                (g - w).abs() <= 1e-12 * w.abs().max(1.0),
                "{key}: served {g}, computed {w}"
            ),
            _ => assert_eq!(g, w, "{key}"),
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_report_of_a_general_snapshot_is_its_own_row_with_similarity_zero() {
    let app = spawn_app().await;
    let id = base_id();
    let answer = app
        .get(REPORT, &format!("/snapshots/{id}/report{QUERY}"))
        .await;
    assert_eq!(answer.status, 200, "{answer:#?}");
    assert_eq!(answer.content_type, "application/json");
    let body = &answer.body;

    let snapshot = stored(&app, &id);
    assert!(!snapshot.database().spec().is_clustered());
    let (lo, hi) = condition_box(&snapshot);
    let targets = validation_targets(lo, hi, GRID);
    let duration = mean_duration(&snapshot);
    let rows = structure_table(
        &[Labelled {
            label: id.clone(),
            snapshot: &snapshot,
        }],
        &targets,
        duration,
    )
    .expect("table");
    assert_rows_equal(&body["row"], &serde_json::to_value(&rows[0]).unwrap());
    assert_eq!(body["row"]["similarity_rms"], 0.0);
    assert_eq!(body["similarity_reference"]["kind"], "self");
    assert_eq!(
        body["validation"]["targets"],
        serde_json::to_value(&targets).unwrap()
    );
    assert_eq!(body["validation"]["grid"], json!(GRID));
    assert_eq!(body["checksum"], snapshot.checksum());
    let history = &snapshot.evolution().expect("evolved").history;
    assert!(!history.is_empty());
    assert_eq!(body["history"], serde_json::to_value(history).unwrap());
    // evolved primitives keep their human ancestor's subject, so the LOSO number exists
    assert!(body["row"]["loso_rms"].as_f64().is_some_and(|r| r > 0.0));
    assert!(body["row"]["answered"].as_u64().unwrap() > 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_clustered_snapshot_is_compared_with_its_primitives_as_the_general_structure() {
    let app = spawn_app().await;
    let id = store_type1(&app);
    let answer = app
        .get(REPORT, &format!("/snapshots/{id}/report{QUERY}"))
        .await;
    assert_eq!(answer.status, 200, "{answer:#?}");
    let body = &answer.body;

    let snapshot = stored(&app, &id);
    let general = StructureSpec::default();
    let reference = snapshot
        .derive(
            None,
            "reference".into(),
            snapshot.database().restructure(general).unwrap(),
            None,
        )
        .unwrap();
    let reference_row = &body["similarity_reference"];
    assert_eq!(reference_row["kind"], "restructured");
    assert_eq!(reference_row["structure"], general.to_string());
    assert_eq!(reference_row["primitives"], snapshot.database().len());

    let (lo, hi) = condition_box(&snapshot);
    let targets = validation_targets(lo, hi, GRID);
    let rows = structure_table(
        &[
            Labelled {
                label: "general".into(),
                snapshot: &reference,
            },
            Labelled {
                label: id.clone(),
                snapshot: &snapshot,
            },
        ],
        &targets,
        mean_duration(&snapshot),
    )
    .expect("table");
    assert_rows_equal(&body["row"], &serde_json::to_value(&rows[1]).unwrap());
    let rms = mean_rms(&snapshot, &reference, &targets);
    let served = body["row"]["similarity_rms"].as_f64().unwrap();
    assert!(rms > 0.0, "a clustered structure moves differently");
    assert!(
        (served - rms).abs() <= 1e-12,
        "served {served}, by hand {rms}"
    );
    assert_eq!(
        body["row"]["structure"],
        snapshot.database().spec().to_string()
    );
    assert_eq!(body["row"]["primitives"], snapshot.database().len());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_listed_plot_is_an_svg_with_its_title() {
    let app = spawn_app().await;
    let id = store_type1(&app);
    let report = app
        .get(REPORT, &format!("/snapshots/{id}/report{QUERY}"))
        .await;
    let plots = report.body["plots"].as_array().expect("plots");
    let names: Vec<&str> = plots.iter().filter_map(|p| p["name"].as_str()).collect();
    assert_eq!(names, PLOT_NAMES);
    let snapshot = stored(&app, &id);
    let text = |path: String| {
        let (client, url) = (app.client.clone(), app.url(&path));
        async move { client.get(url).send().await.unwrap().text().await.unwrap() }
    };
    for plot in plots {
        let name = plot["name"].as_str().unwrap();
        let url = plot["url"].as_str().unwrap();
        assert_eq!(url, format!("/snapshots/{id}/report/plots/{name}{QUERY}"));
        let answer = app.get(PLOT, url).await;
        assert_eq!(answer.status, 200, "{name}: {answer:#?}");
        assert_eq!(answer.content_type, "image/svg+xml");
        let svg = text(url.to_owned()).await;
        assert_well_formed(&svg, name);
        let title = plot["title"].as_str().unwrap();
        assert!(svg.contains(title), "{name} is titled {title:?}");
        assert!(
            svg.contains("<polyline") || svg.contains("<path"),
            "{name} draws lines"
        );
    }
    let fetch = |name: &str| text(format!("/snapshots/{id}/report/plots/{name}{QUERY}"));
    // the snapshot is drawn against its general reference
    let trajectories = fetch("trajectories_A").await;
    assert!(trajectories.contains("general:6 reference"));
    assert!(trajectories.contains(&id));
    // one rectangle per cell of the clustered snapshot
    let workspace = fetch("workspace").await;
    assert!(workspace.matches("<rect").count() >= snapshot.database().cell_boxes().len());
    // the cost plot shows the snapshot's history, and only its own (the reference has none)
    let costs = fetch("costs").await;
    assert!(costs.contains(&format!("{id} ({})", snapshot.database().spec())));
    assert!(!costs.contains("reference"));
    assert!(!workspace.contains("reference"), "one workspace panel");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_report_is_computed_once_for_concurrent_and_later_requests() {
    let app = spawn_app().await;
    let id = base_id();
    let path = format!("/snapshots/{id}/report{QUERY}");
    assert_eq!(app.state.reports.computations(), 0);
    let (a, b) = tokio::join!(app.get(REPORT, &path), app.get(REPORT, &path));
    assert_eq!((a.status, b.status), (200, 200));
    assert_eq!(a.body, b.body);
    assert_eq!(app.state.reports.computations(), 1);
    let plot = format!("/snapshots/{id}/report/plots/costs{QUERY}");
    assert_eq!(app.get(PLOT, &plot).await.status, 200);
    assert_eq!(app.get(REPORT, &path).await.body, a.body);
    assert_eq!(app.state.reports.computations(), 1, "served from the cache");
    let other = format!("/snapshots/{id}/report?nx=1&ny=1&nz=1");
    let c = app.get(REPORT, &other).await;
    assert_eq!(c.body["validation"]["targets"].as_array().unwrap().len(), 1);
    assert_eq!(
        app.state.reports.computations(),
        2,
        "another grid, another report"
    );
    assert_eq!(app.state.reports.len(), 2);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unknown_snapshots_and_plots_are_404_and_bad_grids_400_naming_the_parameter() {
    let app = spawn_app().await;
    let id = base_id();
    let missing = app.get(REPORT, "/snapshots/nope/report").await;
    assert_eq!(missing.status, 404);
    assert_eq!(missing.body["type"], "urn:evomotion:problem:not-found");
    assert!(missing.body["detail"].as_str().unwrap().contains("nope"));
    let missing = app.get(PLOT, "/snapshots/nope/report/plots/costs").await;
    assert_eq!(missing.status, 404);

    let plot = app
        .get(PLOT, &format!("/snapshots/{id}/report/plots/histogram"))
        .await;
    assert_eq!(plot.status, 404);
    assert_eq!(plot.body["plots"], json!(PLOT_NAMES));
    let detail = plot.body["detail"].as_str().unwrap();
    for name in PLOT_NAMES {
        assert!(detail.contains(name), "{detail}");
    }

    for (query, parameter) in [
        ("?nx=0", "nx"),
        ("?ny=9", "ny"),
        ("?nz=two", "nz"),
        ("?nx=2&nx=3", "nx"),
        ("?grid=3", "grid"),
    ] {
        for path in [
            format!("/snapshots/{id}/report{query}"),
            format!("/snapshots/{id}/report/plots/costs{query}"),
        ] {
            let template = if path.contains("/plots/") {
                PLOT
            } else {
                REPORT
            };
            let answer = app.get(template, &path).await;
            assert_eq!(answer.status, 400, "{path}: {answer:#?}");
            assert_eq!(answer.body["parameter"], parameter, "{path}");
            assert!(
                answer.body["detail"].as_str().unwrap().contains(parameter),
                "{path}"
            );
        }
    }
    assert_eq!(app.state.reports.computations(), 0, "nothing was computed");
}
