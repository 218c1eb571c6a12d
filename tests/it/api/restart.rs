//! A restart keeps snapshots, the active one, and job records (unfinished ones as interrupted).

use std::time::Duration;

use serde_json::json;

use crate::api::helpers::{snapshot_dir, spawn_app_in};
use crate::api::hot_swap::variant;
use crate::api::jobs::{long_job, quick_job, submit};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restart_keeps_snapshots_the_active_one_and_job_records() {
    let app = spawn_app_in(snapshot_dir(), |_| {}).await;
    let base = app.state.serving.active().unwrap();
    let kept = variant(&base, "kept", "type1");
    let upload = |bytes: Vec<u8>| {
        app.checked(
            "POST",
            "/snapshots",
            app.client
                .post(app.url("/snapshots"))
                .header("content-type", "application/json")
                .body(bytes),
        )
    };
    assert_eq!(upload(kept.to_json_bytes()).await.status, 201);
    assert_eq!(
        upload(kept.to_json_bytes()).await.status,
        200,
        "same file again"
    );
    let clash = variant(&base, "kept", "type2");
    let conflict = upload(clash.to_json_bytes()).await;
    assert_eq!(conflict.status, 409, "{conflict:#?}");
    assert_eq!(
        conflict.body["type"],
        "urn:evomotion:problem:snapshot-conflict"
    );
    let activated = app
        .post(
            "/snapshots/{id}/activate",
            "/snapshots/kept/activate",
            &json!({}),
        )
        .await;
    assert_eq!(activated.status, 200);

    let finished = submit(&app, &quick_job(false)).await;
    let done = app.wait_for_job(&finished, Duration::from_secs(300)).await;
    assert_eq!(done["state"], "succeeded", "{done:#}");
    let running = submit(&app, &long_job()).await;
    app.poll_until(&format!("/jobs/{running}"), Duration::from_secs(60), |j| {
        j["state"] == "running"
    })
    .await;
    // a record left `running` by a process that died
    let mut crashed = done.clone();
    crashed["id"] = json!("crashed-job");
    crashed["state"] = json!("running");
    crashed["finished_at"] = json!(null);
    let dir = app.dir().to_path_buf();

    let dir_guard = app.stop().await;
    std::fs::write(
        dir.join("jobs/crashed-job.json"),
        serde_json::to_vec(&crashed).unwrap(),
    )
    .unwrap();

    let app = spawn_app_in(dir_guard, |_| {}).await;
    let ready = app.get("/readyz", "/readyz").await;
    assert_eq!(
        ready.body["snapshot"]["id"], "kept",
        "the active snapshot is remembered"
    );
    let snapshots = app.get("/snapshots", "/snapshots").await;
    let ids: Vec<&str> = snapshots.body["snapshots"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["id"].as_str().unwrap())
        .collect();
    let evolved = done["snapshot_id"].as_str().unwrap();
    let base = crate::api::helpers::base_id();
    for id in [base.as_str(), "kept", evolved] {
        assert!(ids.contains(&id), "{id} kept across the restart: {ids:?}");
    }
    let jobs = app.get("/jobs", "/jobs").await;
    let state_of = |id: &str| {
        jobs.body["jobs"]
            .as_array()
            .unwrap()
            .iter()
            .find(|j| j["id"] == id)
            .unwrap_or_else(|| panic!("job {id} listed after restart"))
            .clone()
    };
    let f = state_of(&finished);
    assert_eq!(f["state"], "succeeded");
    assert_eq!(f["history"], done["history"]);
    assert_eq!(f["snapshot_id"], evolved);
    assert_eq!(state_of(&running)["state"], "interrupted");
    assert_eq!(state_of("crashed-job")["state"], "interrupted");
}
