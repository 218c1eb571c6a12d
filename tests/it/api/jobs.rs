//! Evolve jobs: evolve → history → activate → generate from the new snapshot; queue full → 429;
//! cancellation.

use std::time::Duration;

use serde_json::json;

use crate::api::generate::covered_target;
use crate::api::helpers::{TestApp, snapshot_dir, spawn_app, spawn_app_in};

/// A quick job: restructure the default to `type2` (six primitives) and evolve one generation.
pub fn quick_job(activate: bool) -> serde_json::Value {
    json!({ "structure": "type2", "generations": 1, "tolerance": 0.0, "seed": 3, "activate": activate })
}

/// A job that runs until it is cancelled or the process stops.
pub fn long_job() -> serde_json::Value {
    json!({ "generations": 1000, "tolerance": 0.0 })
}

/// `POST /snapshots/{id}/activate` of `id`.
async fn activate(app: &TestApp, id: &str) -> crate::api::helpers::Answer {
    app.post(
        "/snapshots/{id}/activate",
        &format!("/snapshots/{id}/activate"),
        &json!({}),
    )
    .await
}

/// The `detail` of `POST /evolve`'s 422 to `body`.
async fn refused_detail(app: &TestApp, body: &serde_json::Value) -> String {
    let refused = app.post("/evolve", "/evolve", body).await;
    assert_eq!(refused.status, 422, "{refused:#?}");
    refused.body["detail"].as_str().unwrap().to_owned()
}

pub async fn submit(app: &TestApp, body: &serde_json::Value) -> String {
    let answer = app.post("/evolve", "/evolve", body).await;
    assert_eq!(answer.status, 202, "{answer:#?}");
    let id = answer.body["id"].as_str().unwrap().to_owned();
    assert_eq!(answer.headers["location"], format!("/jobs/{id}").as_str());
    id
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn evolve_then_activate_then_generate_answers_from_the_evolved_snapshot() {
    let app = spawn_app().await;
    let id = submit(&app, &quick_job(false)).await;

    let done = app.wait_for_job(&id, Duration::from_secs(300)).await;
    assert_eq!(done["state"], "succeeded", "{done:#}");
    let job = app.get("/jobs/{id}", &format!("/jobs/{id}")).await;
    assert_eq!(job.body, done, "the final event carries the record");
    let history = job.body["history"].as_array().unwrap();
    assert_eq!(history.len(), 2, "generation 0 and 1: {history:#?}");
    assert_eq!(history[0]["generation"], 0);
    assert_eq!(history[1]["generation"], 1);
    assert!(
        history[1]["total_cost"].as_f64().unwrap() <= history[0]["total_cost"].as_f64().unwrap(),
        "survivor selection never raises the total cost"
    );
    assert_eq!(job.body["progress"]["fraction"], 1.0);
    let evolved = job.body["snapshot_id"].as_str().unwrap().to_owned();
    assert_eq!(job.body["activated"], false);

    let listed = app.get("/jobs", "/jobs").await;
    assert_eq!(listed.body["jobs"][0]["id"], id.as_str());

    // stored atomically as <id>.json, verifies, derives from the default
    let file = app.dir().join(format!("{evolved}.json"));
    let stored = evomotion::snapshot::Snapshot::load(&file).expect("evolved file verifies");
    assert_eq!(
        stored.parent_id(),
        Some(crate::api::helpers::base_id().as_str())
    );
    let shown = app
        .get("/snapshots/{id}", &format!("/snapshots/{evolved}"))
        .await;
    assert_eq!(shown.body["structure"], "clustered:2x1x1:3");
    assert_eq!(shown.body["active"], false);
    let kept = shown.body["primitives"].as_u64().unwrap();
    assert!(
        (1..=6).contains(&kept),
        "type2 keeps at most 2 cells x 3: {kept}"
    );

    let activated = activate(&app, &evolved).await;
    assert_eq!(activated.status, 200, "{activated:#?}");
    assert_eq!(activated.body["active"], true);

    let target = covered_target(&app, 0);
    let answer = app
        .post("/generate", "/generate", &json!({ "target": target }))
        .await;
    assert_eq!(answer.status, 200, "{answer:#?}");
    assert_eq!(answer.body["snapshot"]["id"], evolved.as_str());
    assert_eq!(answer.body["snapshot"]["checksum"], stored.checksum());
    assert_eq!(answer.body["provenance"]["structure"], "clustered:2x1x1:3");
    let listed = app.get("/snapshots", "/snapshots").await;
    let actives: Vec<_> = listed.body["snapshots"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s["active"] == true)
        .map(|s| s["id"].clone())
        .collect();
    assert_eq!(actives, vec![json!(evolved)]);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_queue_answers_429_and_jobs_can_be_cancelled() {
    let app = spawn_app_in(snapshot_dir(), |c| {
        c.job_workers = 1;
        c.job_queue = 1;
    })
    .await;
    let running = submit(&app, &long_job()).await;
    let queued = submit(&app, &long_job()).await;
    let refused = app.post("/evolve", "/evolve", &long_job()).await;
    assert_eq!(refused.status, 429, "{refused:#?}");
    assert_eq!(refused.body["type"], "urn:evomotion:problem:queue-full");
    assert_eq!(refused.body["capacity"], 2);
    assert_eq!(refused.headers["retry-after"], "30");

    // the queued job is cancelled at once, the running one when the evolution sees the flag
    let cancel = app
        .checked(
            "DELETE",
            "/jobs/{id}",
            app.client.delete(app.url(&format!("/jobs/{queued}"))),
        )
        .await;
    assert_eq!(cancel.status, 202, "{cancel:#?}");
    assert_eq!(cancel.body["state"], "cancelled");
    let cancel = app
        .checked(
            "DELETE",
            "/jobs/{id}",
            app.client.delete(app.url(&format!("/jobs/{running}"))),
        )
        .await;
    assert_eq!(cancel.status, 202);
    assert_eq!(cancel.body["cancel_requested"], true);
    let done = app.wait_for_job(&running, Duration::from_secs(120)).await;
    assert_eq!(done["state"], "cancelled", "{done:#}");
    assert!(done["snapshot_id"].is_null());

    let again = app
        .checked(
            "DELETE",
            "/jobs/{id}",
            app.client.delete(app.url(&format!("/jobs/{running}"))),
        )
        .await;
    assert_eq!(again.status, 409);
    assert_eq!(again.body["type"], "urn:evomotion:problem:job-finished");

    // capacity is free again
    let id = submit(&app, &long_job()).await;
    app.client
        .delete(app.url(&format!("/jobs/{id}")))
        .send()
        .await
        .unwrap();
    let done = app.wait_for_job(&id, Duration::from_secs(120)).await;
    assert_eq!(done["state"], "cancelled");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_service_bounded_to_fewer_generations_refuses_more_and_defaults_within_the_bound() {
    let app = spawn_app_in(snapshot_dir(), |c| c.max_generations = 2).await;
    let refused = app
        .post("/evolve", "/evolve", &json!({ "generations": 3 }))
        .await;
    assert_eq!(refused.status, 422, "{refused:#?}");
    assert_eq!(
        refused.body["type"],
        "urn:evomotion:problem:invalid-request"
    );
    assert_eq!(refused.body["max_generations"], 2);
    assert!(
        refused.body["detail"]
            .as_str()
            .unwrap()
            .contains("1 to 2 (this service's --max-generations), got 3"),
        "{refused:#?}"
    );

    // without `generations` the default (6) is brought within the bound
    let id = submit(&app, &json!({ "structure": "type2", "tolerance": 0.0 })).await;
    let job = app.get("/jobs/{id}", &format!("/jobs/{id}")).await;
    assert_eq!(job.body["request"]["generations"], 2, "{job:#?}");
    let done = app.wait_for_job(&id, Duration::from_secs(300)).await;
    assert_eq!(done["state"], "succeeded", "{done:#}");
    assert_eq!(
        done["history"].as_array().unwrap().len(),
        3,
        "generations 0, 1, 2"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_hand_band_that_is_not_a_positive_length_is_refused_and_a_good_one_is_recorded() {
    let app = spawn_app_in(snapshot_dir(), |_| {}).await;
    for bad in [json!(0), json!(-5.0), json!(1e6)] {
        let refused = app
            .post(
                "/evolve",
                "/evolve",
                &json!({ "generations": 1, "max_path_deviation_mm": bad }),
            )
            .await;
        assert_eq!(refused.status, 422, "{bad}: {refused:#?}");
        assert!(
            refused.body["detail"]
                .as_str()
                .unwrap()
                .contains("max_path_deviation_mm must be a number above 0"),
            "{refused:#?}"
        );
    }
    let id = submit(
        &app,
        &json!({ "structure": "type2", "generations": 1, "max_path_deviation_mm": 7.5 }),
    )
    .await;
    let done = app.wait_for_job(&id, Duration::from_secs(120)).await;
    assert_eq!(done["request"]["max_path_deviation_mm"], 7.5, "{done:#?}");
    assert_eq!(done["state"], "succeeded", "{done:#?}");
}

/// The `seed` of `POST /evolve` is optional and changes nothing: a job that omits it is admitted,
/// its record and its snapshot say 0, and it evolves the same primitives as one that sends 3 (the
/// evolution is deterministic and draws no random numbers), whose record and snapshot say 3.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_seed_is_optional_recorded_and_changes_nothing() {
    let app = spawn_app().await;
    let mut unseeded = quick_job(false);
    unseeded.as_object_mut().unwrap().remove("seed");
    let mut evolved = Vec::new();
    for (body, seed) in [(quick_job(false), 3), (unseeded, 0)] {
        let id = submit(&app, &body).await;
        let done = app.wait_for_job(&id, Duration::from_secs(300)).await;
        assert_eq!(done["state"], "succeeded", "{done:#}");
        assert_eq!(done["request"]["seed"], seed, "{done:#}");
        // no band asked: the default, 20 mm times the source's length scale (1: the default robot)
        assert_eq!(done["request"]["max_path_deviation_mm"], 20.0, "{done:#}");
        let file = app
            .dir()
            .join(format!("{}.json", done["snapshot_id"].as_str().unwrap()));
        let snapshot: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&file).unwrap()).unwrap();
        assert_eq!(snapshot["evolution"]["params"]["seed"], seed);
        evolved.push(snapshot);
    }
    assert_eq!(
        evolved[0]["primitives"], evolved[1]["primitives"],
        "the seed changes no primitive"
    );
    assert_eq!(
        evolved[0]["evolution"]["history"],
        evolved[1]["evolution"]["history"]
    );
}

/// `POST /evolve`'s `operator`: a name it does not know is refused with 422 naming the ones it
/// does, and so is a `hand_blend` with another operator or outside 0 to 1; `redundancy` from the
/// line-evolved default with `hand_blend: 0.6` evolves the shipped `hand_blend.json`'s primitives,
/// and `redundancy` from the human database
/// evolves, through the job queue, the primitives
/// `evomotion evolve --operator redundancy` shipped as `keep_hand.json`, its record says so, and
/// the evolved snapshot's answers follow their human ancestors' hand path.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_redundancy_operator_evolves_keep_hand_s_primitives_and_its_answers_follow_the_hand() {
    let dir = snapshot_dir();
    let shipped = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("db_snapshots");
    std::fs::copy(shipped.join("human.json"), dir.path().join("human.json"))
        .expect("copy the human database");
    let app = spawn_app_in(dir, |_| {}).await;

    let detail = refused_detail(&app, &json!({ "from": "human-gen0", "operator": "pca" })).await;
    assert!(
        detail.contains("`pca`") && detail.contains("`redundancy`"),
        "{detail}"
    );

    for (body, said) in [
        (
            json!({ "operator": "polish", "hand_blend": 0.6 }),
            "goes with the `redundancy` operator",
        ),
        (
            json!({ "operator": "redundancy", "hand_blend": 2 }),
            "from 0 to 1, got 2",
        ),
    ] {
        let detail = refused_detail(&app, &body).await;
        assert!(detail.contains(said), "{body}: {detail}");
    }

    let id = submit(
        &app,
        &json!({ "from": "human-gen0", "operator": "redundancy" }),
    )
    .await;
    let done = app.wait_for_job(&id, Duration::from_secs(600)).await;
    assert_eq!(done["state"], "succeeded", "{done:#}");
    assert_eq!(done["request"]["operator"], "redundancy", "{done:#}");
    // its own default band: 1 mm times the length scale (1 on the default robot)
    assert_eq!(done["request"]["max_path_deviation_mm"], 1.0, "{done:#}");
    let evolved = done["snapshot_id"].as_str().unwrap().to_owned();
    let read = |path: std::path::PathBuf| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
    };
    let ours = read(app.dir().join(format!("{evolved}.json")));
    let keep_hand = read(shipped.join("keep_hand.json"));
    assert_eq!(
        ours["evolution"]["params"]["operator"]["hand_from_ancestor"],
        true
    );
    assert_eq!(
        ours["evolution"]["history"], keep_hand["evolution"]["history"],
        "the job's generations are the CLI's"
    );
    assert!(
        ours["primitives"] == keep_hand["primitives"],
        "the job evolves the shipped keep_hand.json's primitives"
    );

    let activated = activate(&app, &evolved).await;
    assert_eq!(activated.status, 200, "{activated:#?}");
    let [x, y, z] = covered_target(&app, 5);
    let answer = app
        .post(
            "/generate",
            "/generate",
            &json!({ "target": [x + 0.02, y - 0.01, z + 0.01] }),
        )
        .await;
    assert_eq!(answer.status, 200, "{answer:#?}");
    assert_eq!(answer.body["snapshot"]["id"], evolved.as_str());
    assert_eq!(
        answer.body["provenance"]["hand_from_ancestors"], true,
        "{:#}",
        answer.body["provenance"]
    );

    // the line-evolved default with a hand blend: the shipped hand_blend.json's primitives
    let id = submit(
        &app,
        &json!({ "from": "default", "operator": "redundancy", "hand_blend": 0.6 }),
    )
    .await;
    let done = app.wait_for_job(&id, Duration::from_secs(600)).await;
    assert_eq!(done["state"], "succeeded", "{done:#}");
    assert_eq!(done["request"]["hand_blend"], 0.6, "{done:#}");
    let blended = read(
        app.dir()
            .join(format!("{}.json", done["snapshot_id"].as_str().unwrap())),
    );
    let shipped_blend = read(shipped.join("hand_blend.json"));
    assert_eq!(
        ours["evolution"]["params"]["operator"]["hand_blend"],
        serde_json::Value::Null
    );
    assert_eq!(
        blended["evolution"]["params"]["operator"]["hand_blend"],
        0.6
    );
    assert!(
        blended["primitives"] == shipped_blend["primitives"],
        "the job evolves the shipped hand_blend.json's primitives"
    );

    // the line operator's record leaves the operator out, as records did before it existed
    let line = submit(&app, &quick_job(false)).await;
    let done = app.wait_for_job(&line, Duration::from_secs(300)).await;
    assert_eq!(done["state"], "succeeded", "{done:#}");
    assert!(done["request"].get("operator").is_none(), "{done:#}");
}
