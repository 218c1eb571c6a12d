//! Regression tests for bugs the property-based API test (scripts/api_fuzz.sh) found.

use serde_json::json;

use crate::api::helpers::spawn_app;

/// Found by schemathesis, seed 1, as a batch item logged "internal error while solving
/// inverse kinematics: initial[0] is not finite": a target so far away that its distances to the
/// conditions overflow (any coordinate beyond about 1e154 m) weighed every primitive 0, so the
/// weighted mean posture was 0/0. With a duration given the IK got NaN and the answer was a 500;
/// without one, a 422 blamed a `duration NaN s`. Now both are a 422 that names the target.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_target_too_far_to_weigh_is_a_422_naming_the_target_not_a_500() {
    let app = spawn_app().await;
    for body in [
        json!({ "target": [1e200, 0.0, 0.0], "duration": 1.0 }),
        json!({ "target": [0.3, -1.7e308, 0.0] }),
        json!({ "target": [1e155, 1e155, 1e155], "duration": 2.0, "optimize": true }),
    ] {
        let answer = app.post("/generate", "/generate", &body).await;
        assert_eq!(answer.status, 422, "{body}: {answer:#?}");
        assert_eq!(answer.body["type"], "urn:evomotion:problem:invalid-request");
        let detail = answer.body["detail"].as_str().unwrap();
        assert!(
            detail.contains("too far away") && !detail.contains("NaN"),
            "{detail}"
        );
    }
    let batch = app
        .post(
            "/generate/batch",
            "/generate/batch",
            &json!({ "requests": [
                { "target": [0.3, -0.2, 0.1], "duration": 1.0 },
                { "target": [1e200, 0.0, 0.0], "duration": 1.0 },
            ] }),
        )
        .await;
    assert_eq!(batch.status, 200, "{batch:#?}");
    let item = &batch.body["results"][1]["error"];
    assert_eq!(item["status"], 422, "{batch:#?}");
    assert_eq!(item["type"], "urn:evomotion:problem:invalid-request");
}
