//! `GET /snapshots/active/history` on the directory store: every activation, newest first, kept
//! in the snapshot directory across restarts; `limit` validated; a snapshot whose id is `active`
//! keeps its own routes.

use evomotion::snapshot::Snapshot;
use evomotion::snapshot::format::check_rfc3339_utc;
use serde_json::{Value, json};

use crate::api::helpers::{TestApp, base_id, spawn_app, spawn_app_in};
use crate::api::hot_swap::variant;

const HISTORY: &str = "/snapshots/active/history";

async fn upload(app: &TestApp, snapshot: &Snapshot) {
    let answer = app.upload_snapshot(snapshot.to_json_bytes()).await;
    assert_eq!(answer.status, 201, "{answer:#?}");
}

async fn activate(app: &TestApp, id: &str) {
    let answer = app
        .post(
            "/snapshots/{id}/activate",
            &format!("/snapshots/{id}/activate"),
            &json!({}),
        )
        .await;
    assert_eq!(answer.status, 200, "{answer:#?}");
}

fn ids(history: &Value) -> Vec<&str> {
    history["activations"]
        .as_array()
        .expect("activations")
        .iter()
        .map(|a| a["snapshot_id"].as_str().expect("snapshot_id"))
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_history_lists_activations_newest_first_and_survives_a_restart() {
    let app = spawn_app().await;
    // the directory remembers the shipped snapshot already: starting on it records nothing
    let empty = app.get(HISTORY, HISTORY).await;
    assert_eq!(empty.status, 200, "{empty:#?}");
    assert_eq!(empty.body["store"], "directory");
    assert_eq!(empty.body["active_id"], base_id().as_str());
    assert_eq!(ids(&empty.body), Vec::<&str>::new());

    let base = app.state.serving.active().expect("active");
    let b = variant(&base, "history-b", "type1");
    upload(&app, &b).await;
    for id in ["history-b", base.id(), "history-b"] {
        activate(&app, id).await;
    }
    let history = app.get(HISTORY, HISTORY).await;
    assert_eq!(history.status, 200, "{history:#?}");
    assert_eq!(ids(&history.body), ["history-b", base.id(), "history-b"]);
    let activations = history.body["activations"].as_array().unwrap();
    let seqs: Vec<i64> = activations
        .iter()
        .map(|a| a["seq"].as_i64().unwrap())
        .collect();
    assert!(
        seqs.windows(2).all(|w| w[0] > w[1]),
        "newest first: {seqs:?}"
    );
    for a in activations {
        let expected = if a["snapshot_id"] == "history-b" {
            b.checksum()
        } else {
            base.checksum()
        };
        assert_eq!(a["checksum"], expected, "{a}");
        assert_eq!(a["activated_by"], "http", "{a}");
        let at = a["activated_at"].as_str().expect("activated_at");
        check_rfc3339_utc(at).unwrap_or_else(|e| panic!("{e}"));
    }
    let two = app.get(HISTORY, &format!("{HISTORY}?limit=2")).await;
    assert_eq!(ids(&two.body), ["history-b", base.id()]);

    // the history is a file of the snapshot directory: a restart keeps it and adds nothing
    let dir = app.stop().await;
    assert!(
        dir.path()
            .join(evomotion::snapshot::store::HISTORY_FILE)
            .is_file()
    );
    let again = spawn_app_in(dir, |_| {}).await;
    let kept = again.get(HISTORY, HISTORY).await;
    assert_eq!(kept.body["active_id"], "history-b");
    assert_eq!(kept.body["activations"], history.body["activations"]);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_bad_limit_is_a_400_problem_naming_the_parameter() {
    let app = spawn_app().await;
    for (query, parameter) in [
        ("limit=0", "limit"),
        ("limit=1001", "limit"),
        ("limit=-1", "limit"),
        ("limit=ten", "limit"),
        ("limit=", "limit"),
        ("limit=99999999999999999999999", "limit"),
        ("limit=1&limit=2", "limit"),
        ("since=3", "since"),
    ] {
        let answer = app.get(HISTORY, &format!("{HISTORY}?{query}")).await;
        assert_eq!(answer.status, 400, "{query}: {answer:#?}");
        assert_eq!(answer.body["type"], "urn:evomotion:problem:invalid-request");
        assert_eq!(answer.body["parameter"], parameter, "{query}");
    }
    let max = app.get(HISTORY, &format!("{HISTORY}?limit=1000")).await;
    assert_eq!(max.status, 200, "{max:#?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_snapshot_named_active_keeps_its_routes_beside_the_history() {
    let app = spawn_app().await;
    let base = app.state.serving.active().expect("active");
    upload(&app, &variant(&base, "active", "type1")).await;
    let shown = app.get("/snapshots/{id}", "/snapshots/active").await;
    assert_eq!(shown.status, 200, "{shown:#?}");
    assert_eq!(shown.body["id"], "active");
    // the report route of `active` is reached too (its own validation answers, not a 404)
    let report = app
        .get("/snapshots/{id}/report", "/snapshots/active/report?nx=0")
        .await;
    assert_eq!(report.status, 400, "{report:#?}");
    assert_eq!(report.body["parameter"], "nx");
    activate(&app, "active").await;
    let history = app.get(HISTORY, HISTORY).await;
    assert_eq!(history.status, 200, "{history:#?}");
    assert_eq!(ids(&history.body), ["active"]);
    let wrong = app.send(app.client.post(app.url(HISTORY))).await;
    assert_eq!(wrong.status, 405, "{wrong:#?}");
}
