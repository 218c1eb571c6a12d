//! `GET /snapshots/{id}/report` and its plots: the JSON fits the document and its numbers are the
//! ones `evomotion::report` computes for the same snapshot, assembled here from the library's parts;
//! the plots are well-formed SVGs with the titles the report lists; one computation per report. The
//! trade-off's numbers are recomputed here reach by reach, and the answer plot is checked pixel by
//! pixel against the `/generate` answer it claims to draw.

use std::path::Path;
use std::sync::Arc;

use evomotion::database::{Database, StructureSpec, torque_cost};
use evomotion::generate::{GenerateRequest, StartState, generate, synthesize};
use evomotion::motion::{GRID_SAMPLES, Interpolant, Trajectory, rms_joint_distance};
use evomotion::quality::paths::{chord_removed_rms, fingertip_path};
use evomotion::quality::{min_jerk_samples, subject_of};
use evomotion::report::{
    Labelled, PLOT_NAMES, mean_duration, positions_matrix, report_request, structure_table,
    validation_targets,
};
use evomotion::snapshot::Snapshot;
use nalgebra::DMatrix;
use serde_json::{Value, json};

use crate::api::helpers::{TestApp, base_id, spawn_app};
use crate::svg_common::{assert_well_formed, escaped, polylines};

const REPORT: &str = "/snapshots/{id}/report";
const PLOT: &str = "/snapshots/{id}/report/plots/{name}";
/// A small validation grid, so each report takes a fraction of a second.
const GRID: [usize; 3] = [2, 1, 1];
const QUERY: &str = "?nx=2&ny=1&nz=1";

fn stored(app: &TestApp, id: &str) -> Arc<Snapshot> {
    app.state.serving.get(id).expect("stored snapshot").snapshot
}

/// The shipped clustered type 1 snapshot, stored beside the default.
fn store_type1(app: &TestApp) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("db_snapshots/clustered_type1.json");
    let snapshot = Snapshot::load(&path).expect("shipped type 1 snapshot loads");
    let id = snapshot.id().to_string();
    app.state.serving.insert(snapshot).expect("stored");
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
    let (lo, hi) = snapshot.database().condition_box();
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

    let (lo, hi) = snapshot.database().condition_box();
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
    assert!(names.ends_with(&["pareto", "answer"]), "{names:?}");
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
    for name in ["pareto", "answer"] {
        assert!(detail.contains(name), "{detail}");
        assert!(
            plot.body["plots"]
                .as_array()
                .unwrap()
                .contains(&json!(name))
        );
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

/// Means over the held-out reaches of leave one subject out on `snapshot`, recomputed here reach by
/// reach from the library's parts (fold databases, synthesis, quintic, fingertip paths, torque):
/// `(generated mm, generated torque, quintic mm, quintic torque, real torque, reaches)`.
fn loso_by_hand(snapshot: &Snapshot) -> (f64, f64, f64, f64, f64, usize) {
    let model = snapshot.model().as_ref();
    let mut data = model.make_data();
    let primitives = snapshot.database().primitives();
    let subjects: Vec<String> = primitives
        .iter()
        .map(|p| subject_of(p).expect("subject"))
        .collect();
    let mut distinct = subjects.clone();
    distinct.sort();
    distinct.dedup();
    let d1 = Interpolant::grid().d1();
    let nv = model.nv();
    let mut sums = [0.0; 5];
    let mut n = 0usize;
    for subject in &distinct {
        let kept: Vec<_> = primitives
            .iter()
            .zip(&subjects)
            .filter(|(_, s)| *s != subject)
            .map(|(p, _)| p.clone())
            .collect();
        let fold = Database::new(kept, *snapshot.database().spec()).expect("fold");
        for (held, _) in primitives
            .iter()
            .zip(&subjects)
            .filter(|(_, s)| *s == subject)
        {
            let real = held.human().unwrap_or(held.trajectory().samples()).clone();
            let duration = held.trajectory().duration();
            // boundary velocities of the real reach by the shared interpolant
            let velocity = |row: usize| -> Vec<f64> {
                (0..nv)
                    .map(|j| {
                        (0..GRID_SAMPLES)
                            .map(|k| d1[(row, k)] * real[(k, j)])
                            .sum::<f64>()
                            / duration
                    })
                    .collect()
            };
            let (v0, vf) = (velocity(0), velocity(GRID_SAMPLES - 1));
            let q0: Vec<f64> = real.row(0).iter().copied().collect();
            let request = GenerateRequest {
                target: held.condition(),
                duration: Some(duration),
                rate_hz: None,
                start: Some(StartState {
                    positions: q0.clone(),
                    velocities: Some(v0.clone()),
                }),
                end_velocities: Some(vf.clone()),
                optimize: false,
                max_path_deviation_mm: None,
                synthesis: Default::default(),
            };
            let generated = synthesize(model, &mut data, &fold, &request)
                .expect("every shipped reach is answered")
                .trajectory;
            let qf: Vec<f64> = generated
                .samples()
                .row(GRID_SAMPLES - 1)
                .iter()
                .copied()
                .collect();
            let slopes = |v: &[f64]| v.iter().map(|x| x * duration).collect::<Vec<_>>();
            let quintic = Trajectory::new(
                duration,
                min_jerk_samples(&q0, &qf, &slopes(&v0), &slopes(&vf)).unwrap(),
            )
            .unwrap();
            let real_path = fingertip_path(model, &mut data, &real).unwrap();
            let mut chord = |samples: &DMatrix<f64>| {
                chord_removed_rms(
                    &fingertip_path(model, &mut data, samples).unwrap(),
                    &real_path,
                )
            };
            sums[0] += 1e3 * chord(generated.samples());
            sums[2] += 1e3 * chord(quintic.samples());
            sums[1] += torque_cost(model, &mut data, &generated).unwrap();
            sums[3] += torque_cost(model, &mut data, &quintic).unwrap();
            let real_motion = Trajectory::new(duration, real).unwrap();
            sums[4] += torque_cost(model, &mut data, &real_motion).unwrap();
            n += 1;
        }
    }
    let m = n as f64;
    (
        sums[0] / m,
        sums[1] / m,
        sums[2] / m,
        sums[3] / m,
        sums[4] / m,
        n,
    )
}

/// The served point of `method` and `kind`.
fn point<'a>(pareto: &'a [Value], method: &str, kind: &str) -> &'a Value {
    pareto
        .iter()
        .find(|p| p["method"] == method && p["kind"] == kind)
        .unwrap_or_else(|| panic!("no {kind} point {method} in {pareto:#?}"))
}

fn assert_point(p: &Value, distance_mm: f64, torque: f64, n: usize) {
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0);
    let (d, t) = (
        p["distance_mm"].as_f64().unwrap(),
        p["torque_cost"].as_f64().unwrap(),
    );
    assert!(
        close(d, distance_mm),
        "{}: {d} mm served, {distance_mm} here",
        p["method"]
    );
    assert!(
        close(t, torque),
        "{}: torque {t} served, {torque} here",
        p["method"]
    );
    assert_eq!(p["n"], n, "{}", p["method"]);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_pareto_points_are_the_leave_one_subject_out_means_recomputed_here() {
    let app = spawn_app().await;
    let id = base_id();
    let report = app
        .get(REPORT, &format!("/snapshots/{id}/report{QUERY}"))
        .await;
    assert_eq!(report.status, 200, "{report:#?}");
    let pareto = report.body["pareto"].as_array().expect("pareto").clone();
    let snapshot = stored(&app, &id);

    let (gen_mm, gen_torque, quintic_mm, quintic_torque, real_torque, n) = loso_by_hand(&snapshot);
    assert_eq!(n, snapshot.database().len(), "every reach is held out once");
    assert_point(point(&pareto, "generated", "loso"), gen_mm, gen_torque, n);
    assert_point(
        point(&pareto, "quintic", "loso"),
        quintic_mm,
        quintic_torque,
        n,
    );
    assert_point(point(&pareto, "real reaches", "loso"), 0.0, real_torque, n);

    // the evolved default's human ancestors are the shipped generation-0 database
    let human =
        Snapshot::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("db_snapshots/human.json"))
            .expect("shipped human snapshot");
    let (h_mm, h_torque, _, _, h_real, h_n) = loso_by_hand(&human);
    assert_point(
        point(&pareto, "human database", "loso"),
        h_mm,
        h_torque,
        h_n,
    );
    assert!((h_real - real_torque).abs() < 1e-9, "the same real reaches");

    // optimize: the optimiser's motion is kept only when it is no costlier, so never above generated
    let optimize = point(&pareto, "optimize", "loso");
    assert_eq!(optimize["n"], n);
    assert!(optimize["torque_cost"].as_f64().unwrap() <= gen_torque + 1e-12);
    assert!(
        optimize["note"]
            .as_str()
            .unwrap()
            .contains(&format!("of {n} answers"))
    );

    // the history points are the snapshot's own rows
    let history = &snapshot.evolution().expect("evolved").history;
    let rows: Vec<&Value> = pareto.iter().filter(|p| p["kind"] == "history").collect();
    assert_eq!(rows.len(), history.len());
    for (p, row) in rows.iter().zip(history) {
        assert_eq!(p["generation"], row.generation);
        assert_point(
            p,
            row.mean_path_deviation_mm.expect("format 2"),
            row.mean_cost,
            snapshot.database().len(),
        );
    }
    // what the service cannot compute is not made up
    assert!(
        pareto
            .iter()
            .all(|p| p["kind"] != "sweep" && p["method"] != "promp")
    );

    // the plot shows every method by name, the notes say where ProMP and the sweep are
    let plot = app
        .client
        .get(app.url(&format!("/snapshots/{id}/report/plots/pareto{QUERY}")))
        .send()
        .await
        .unwrap();
    assert_eq!(plot.headers()["content-type"], "image/svg+xml");
    let svg = plot.text().await.unwrap();
    assert_well_formed(&svg, "pareto");
    for label in [
        "generated [",
        "quintic [",
        "real reaches [",
        "optimize [",
        "human database [",
        "another person, same task",
        &format!(
            "{id} ({}): generations 0 to {}",
            snapshot.database().spec(),
            history.len() - 1
        ),
        "CLI report only (evomotion report --peer promp=FILE)",
        "sweep of max_path_deviation_mm",
    ] {
        assert!(svg.contains(&escaped(label)), "pareto.svg lacks {label:?}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_answer_plot_draws_the_generate_answer_to_the_listed_request() {
    let app = spawn_app().await;
    let id = base_id();
    let report = app
        .get(REPORT, &format!("/snapshots/{id}/report{QUERY}"))
        .await;
    let summary = &report.body["answer"];
    let snapshot = stored(&app, &id);
    let (lo, hi) = snapshot.database().condition_box();
    let centre: Vec<f64> = (0..3).map(|a| 0.5 * (lo[a] + hi[a])).collect();
    assert_eq!(summary["request"], json!({ "target": centre }));

    let answer = app
        .post("/generate", "/generate", &summary["request"])
        .await;
    assert_eq!(answer.status, 200, "{answer:#?}");
    let points = answer.body["points"].as_array().unwrap();
    let nv = snapshot.model().nv();
    assert_eq!(summary["points"], points.len());
    assert_eq!(
        summary["torque_cost"],
        answer.body["measures"]["torque_cost"]
    );
    assert_eq!(summary["duration"], answer.body["measures"]["duration"]);
    let series = |field: &str, j: usize| -> Vec<f64> {
        points
            .iter()
            .map(|p| p[field][j].as_f64().unwrap())
            .collect()
    };
    let peak = |field: &str| {
        (0..nv)
            .flat_map(|j| series(field, j))
            .fold(0.0f64, |m, v| m.max(v.abs()))
    };
    assert_eq!(
        summary["peak_acceleration"].as_f64().unwrap(),
        peak("accelerations")
    );
    assert_eq!(summary["peak_effort"].as_f64().unwrap(), peak("effort"));
    // roughness: RMS of the sample-to-sample change of q̈ over the RMS of q̈, joints pooled
    let (mut change, mut level) = (0.0, 0.0);
    for j in 0..nv {
        let a = series("accelerations", j);
        change += a.windows(2).map(|w| (w[1] - w[0]).powi(2)).sum::<f64>();
        level += a.iter().map(|x| x * x).sum::<f64>();
    }
    let k = points.len() as f64;
    let roughness = (change / (k - 1.0)).sqrt() / (level / k).sqrt();
    let served = summary["acceleration_roughness"].as_f64().unwrap();
    assert!((served - roughness).abs() < 1e-9, "{served} vs {roughness}");
    assert!(served < 0.2, "a smooth answer: {served}");

    // the SVG: per panel one polyline per joint with one vertex per sample, an affine image of
    // (time, value) — so the pixels are these samples and no others
    let svg = app
        .client
        .get(app.url(&format!("/snapshots/{id}/report/plots/answer{QUERY}")))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert_well_formed(&svg, "answer");
    let lines: Vec<Vec<(i32, i32)>> = polylines(&svg)
        .into_iter()
        .filter(|l| l.len() == points.len())
        .collect();
    assert_eq!(lines.len(), 4 * nv, "four panels of {nv} joints");
    let times: Vec<f64> = points
        .iter()
        .map(|p| p["time_from_start"].as_f64().unwrap())
        .collect();
    for (panel, field) in ["positions", "velocities", "accelerations", "effort"]
        .iter()
        .enumerate()
    {
        let drawn = &lines[panel * nv..(panel + 1) * nv];
        let values: Vec<Vec<f64>> = (0..nv).map(|j| series(field, j)).collect();
        // the panel's map from the extremes of its values and of time
        let flat = || {
            values
                .iter()
                .enumerate()
                .flat_map(|(j, v)| v.iter().enumerate().map(move |(k, x)| (j, k, *x)))
        };
        let lowest = flat().min_by(|a, b| a.2.total_cmp(&b.2)).unwrap();
        let highest = flat().max_by(|a, b| a.2.total_cmp(&b.2)).unwrap();
        let pixel_y = |(j, k, _): (usize, usize, f64)| f64::from(drawn[j][k].1);
        let slope = (pixel_y(highest) - pixel_y(lowest)) / (highest.2 - lowest.2);
        let x_slope =
            f64::from(drawn[0][points.len() - 1].0 - drawn[0][0].0) / times[times.len() - 1];
        for (j, line) in drawn.iter().enumerate() {
            for (k, &(x, y)) in line.iter().enumerate() {
                let want_y = pixel_y(lowest) + slope * (values[j][k] - lowest.2);
                let want_x = f64::from(drawn[0][0].0) + x_slope * times[k];
                assert!(
                    (f64::from(y) - want_y).abs() <= 1.5 && (f64::from(x) - want_x).abs() <= 1.5,
                    "{field}, joint {j}, sample {k}: drawn at ({x}, {y}), the answer is at ({want_x:.1}, {want_y:.1})"
                );
            }
        }
    }
    for label in ["positions q", "velocities q̇", "accelerations q̈", "effort τ"] {
        assert!(svg.contains(label), "answer.svg lacks {label:?}");
    }
    for joint in snapshot.model().joint_names() {
        assert!(
            svg.contains(joint.as_str()),
            "answer.svg lacks joint {joint}"
        );
    }
}
