//! `POST /generate` and `POST /generate/batch`.

use evomotion::generate::{GenerateRequest, generate};
use serde_json::{Value, json};

use crate::api::helpers::spawn_app;

/// A target the default snapshot covers: the condition of one of its primitives.
pub fn covered_target(app: &crate::api::helpers::TestApp, index: usize) -> [f64; 3] {
    let active = app.state.serving.active().expect("active snapshot");
    let primitives = active.database().primitives();
    primitives[index % primitives.len()].condition()
}

fn expected(app: &crate::api::helpers::TestApp, request: &Value) -> Value {
    let active = app.state.serving.active().expect("active snapshot");
    let request: GenerateRequest = serde_json::from_value(request.clone()).unwrap();
    serde_json::to_value(generate(&active, &request).expect("in-process generation")).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn generate_answers_the_motion_of_the_active_snapshot() {
    let app = spawn_app().await;
    let target = covered_target(&app, 0);
    let request = json!({ "target": target, "duration": 1.0, "rate_hz": 50.0 });
    let answer = app.post("/generate", "/generate", &request).await;
    assert_eq!(answer.status, 200, "{answer:#?}");
    assert_eq!(answer.content_type, "application/json");
    let body = &answer.body;
    let active = app.state.serving.active().unwrap();
    assert_eq!(body["snapshot"]["id"], active.id());
    assert_eq!(body["snapshot"]["checksum"], active.checksum());
    let joints = body["joint_names"].as_array().unwrap().len();
    assert_eq!(joints, active.robot().joint_names.len());
    let points = body["points"].as_array().unwrap();
    assert_eq!(points.len(), 51, "1 s at 50 Hz, both ends included");
    assert_eq!(points[0]["time_from_start"], 0.0);
    assert!((points[50]["time_from_start"].as_f64().unwrap() - 1.0).abs() < 1e-12);
    for p in points {
        for field in ["positions", "velocities", "accelerations", "effort"] {
            assert_eq!(p[field].as_array().unwrap().len(), joints, "{field}");
        }
    }
    assert!(body["measures"]["reach_error"].as_f64().unwrap() < 1e-3);
    // the service adds nothing and loses nothing: the answer is the library's
    assert_eq!(*body, expected(&app, &request));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn batch_answers_each_request_in_order_with_its_own_result_or_problem() {
    let app = spawn_app().await;
    let a = json!({ "target": covered_target(&app, 0), "rate_hz": 20.0 });
    let bad = json!({ "target": covered_target(&app, 1), "duration": 100.0 });
    let b = json!({ "target": covered_target(&app, 2), "duration": 0.8, "rate_hz": 25.0 });
    let answer = app
        .post(
            "/generate/batch",
            "/generate/batch",
            &json!({ "requests": [a, bad, b] }),
        )
        .await;
    assert_eq!(answer.status, 200, "{answer:#?}");
    let results = answer.body["results"].as_array().unwrap();
    assert_eq!(results.len(), 3);
    assert_eq!(results[0]["ok"], expected(&app, &a));
    assert_eq!(results[1]["error"]["status"], 422);
    assert!(
        results[1]["error"]["detail"]
            .as_str()
            .unwrap()
            .contains("duration"),
        "{:#}",
        results[1]
    );
    assert_eq!(results[2]["ok"], expected(&app, &b));

    // a request without the shape of one refuses the batch, naming it
    let unknown_field = json!({ "target": covered_target(&app, 1), "speed": 3 });
    let refused = app
        .post(
            "/generate/batch",
            "/generate/batch",
            &json!({ "requests": [a, unknown_field] }),
        )
        .await;
    assert_eq!(refused.status, 422, "{refused:#?}");
    assert_eq!(
        refused.body["type"],
        "urn:evomotion:problem:invalid-request"
    );
    assert_eq!(refused.body["index"], 1);
    assert!(
        refused.body["detail"]
            .as_str()
            .unwrap()
            .contains("requests[1]")
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn batch_size_is_bounded() {
    let app = spawn_app().await;
    let one = json!({ "target": covered_target(&app, 0) });
    let too_many: Vec<Value> = (0..257).map(|_| one.clone()).collect();
    let answer = app
        .post(
            "/generate/batch",
            "/generate/batch",
            &json!({ "requests": too_many }),
        )
        .await;
    assert_eq!(answer.status, 422);
    assert!(answer.body["detail"].as_str().unwrap().contains("256"));
    let empty = app
        .post(
            "/generate/batch",
            "/generate/batch",
            &json!({ "requests": [] }),
        )
        .await;
    assert_eq!(empty.status, 422);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn batch_answers_are_bounded_in_points_and_the_document_says_the_bound() {
    use evomotion::generate::LIMITS;
    use evomotion::http::routes::generate::MAX_BATCH_POINTS;
    let app = spawn_app().await;
    // each answer is full size (10 s at 1000 Hz); ten fit the budget exactly, the eleventh does not
    let full = |i: usize| {
        json!({ "target": covered_target(&app, i), "duration": LIMITS.max_duration,
                "rate_hz": LIMITS.max_rate_hz })
    };
    assert_eq!(MAX_BATCH_POINTS, 10 * LIMITS.max_points);
    let requests: Vec<Value> = (0..12).map(full).collect();
    let answer = app
        .post(
            "/generate/batch",
            "/generate/batch",
            &json!({ "requests": requests }),
        )
        .await;
    assert_eq!(answer.status, 422, "{answer:#?}");
    assert_eq!(answer.body["type"], "urn:evomotion:problem:invalid-request");
    assert_eq!(answer.body["index"], 10, "{answer:#?}");
    assert_eq!(answer.body["max_points"], MAX_BATCH_POINTS);
    let detail = answer.body["detail"].as_str().unwrap();
    assert!(
        detail.contains(&format!("requests[0..=10] make {}", 11 * LIMITS.max_points)),
        "{detail}"
    );
    let described = app.doc["paths"]["/generate/batch"]["post"]["description"]
        .as_str()
        .unwrap();
    assert!(
        described.contains(&format!("at most {MAX_BATCH_POINTS} trajectory points")),
        "{described}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_requests_beyond_the_compute_permits_wait_their_turn_and_all_succeed() {
    let app = crate::api::helpers::spawn_app_in(crate::api::helpers::snapshot_dir(), |c| {
        c.generate_concurrency = 1;
    })
    .await;
    assert_eq!(app.state.compute.available_permits(), 1);
    let requests: Vec<Value> = (0..8)
        .map(|i| json!({ "target": covered_target(&app, i), "duration": 1.0, "rate_hz": 20.0 }))
        .collect();
    let answers = futures_util::future::join_all(
        requests
            .iter()
            .map(|request| app.post("/generate", "/generate", request)),
    )
    .await;
    for (request, answer) in requests.iter().zip(&answers) {
        assert_eq!(answer.status, 200, "{answer:#?}");
        assert_eq!(answer.body, expected(&app, request));
    }
    // every permit came back
    assert_eq!(app.state.compute.available_permits(), 1);
}

/// `/generate/batch` used to run all its items on the blocking pool without a compute
/// permit (up to 256 items outside `--generate-concurrency`); each item now waits for one.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn batch_items_wait_for_a_compute_permit() {
    let app = crate::api::helpers::spawn_app_in(crate::api::helpers::snapshot_dir(), |c| {
        c.generate_concurrency = 1;
    })
    .await;
    let compute = std::sync::Arc::clone(&app.state.compute);
    assert_eq!(compute.capacity(), 1);
    // hold the only permit with work that ends when told to
    let (release, held) = std::sync::mpsc::channel::<()>();
    let holder = {
        let compute = std::sync::Arc::clone(&compute);
        tokio::spawn(async move { compute.run(move || held.recv().is_ok()).await })
    };
    let deadline = std::time::Duration::from_secs(30);
    let until = |what: &'static str, check: Box<dyn Fn() -> bool + Send>| async move {
        tokio::time::timeout(deadline, async {
            while !check() {
                tokio::task::yield_now().await;
            }
        })
        .await
        .unwrap_or_else(|_| panic!("{what} within {deadline:?}"));
    };
    let c = std::sync::Arc::clone(&compute);
    until("the holder runs", Box::new(move || c.in_flight() == 1)).await;

    let requests: Vec<Value> = (0..4)
        .map(|i| json!({ "target": covered_target(&app, i), "duration": 1.0, "rate_hz": 20.0 }))
        .collect();
    let batch = {
        let client = app.client.clone();
        let url = app.url("/generate/batch");
        let body = json!({ "requests": requests });
        tokio::spawn(async move {
            let answer = client.post(url).json(&body).send().await.expect("sent");
            let status = answer.status().as_u16();
            (status, answer.json::<Value>().await.expect("json"))
        })
    };
    // the batch's first item queues for the permit and nothing of it runs
    let c = std::sync::Arc::clone(&compute);
    until("a batch item waits", Box::new(move || c.waiting() == 1)).await;
    assert_eq!(compute.in_flight(), 1, "only the holder runs");
    assert!(!batch.is_finished(), "no answer while the permit is held");

    release.send(()).expect("the holder listens");
    assert!(holder.await.expect("task").expect("work"));
    let (status, body) = batch.await.expect("batch task");
    assert_eq!(status, 200, "{body:#?}");
    let results = body["results"].as_array().expect("results");
    assert_eq!(results.len(), requests.len());
    for (request, result) in requests.iter().zip(results) {
        assert_eq!(result["ok"], expected(&app, request));
    }
    assert_eq!(compute.peak_in_flight(), 1, "never beyond the one permit");
    assert_eq!(compute.available_permits(), 1);
    assert_eq!(compute.waiting(), 0);
}
