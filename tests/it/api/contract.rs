//! The OpenAPI document and the routes are held to each other.

use std::collections::BTreeSet;

use serde_json::Value;

use crate::api::helpers::spawn_app;
use crate::api::schema::document;

const METHODS: [&str; 5] = ["get", "post", "put", "delete", "patch"];

fn documented(doc: &Value) -> BTreeSet<(String, String)> {
    let mut out = BTreeSet::new();
    for (path, item) in doc["paths"].as_object().expect("paths") {
        for method in METHODS {
            if item.get(method).is_some() {
                out.insert((path.clone(), method.to_ascii_uppercase()));
            }
        }
    }
    out
}

fn routed() -> BTreeSet<(String, String)> {
    evomotion::http::routes()
        .into_iter()
        .map(|r| (r.path.to_owned(), r.method.to_string()))
        .collect()
}

#[test]
fn every_route_is_documented_and_every_documented_operation_is_routed() {
    let doc = document();
    let documented = documented(&doc);
    let routed = routed();
    let undocumented: Vec<_> = routed.difference(&documented).collect();
    let unrouted: Vec<_> = documented.difference(&routed).collect();
    assert!(
        undocumented.is_empty(),
        "routed but not documented: {undocumented:?}"
    );
    assert!(
        unrouted.is_empty(),
        "documented but not routed: {unrouted:?}"
    );
    assert!(routed.len() >= 15, "the table lists the routes: {routed:?}");
}

#[test]
fn every_problem_type_of_the_code_is_in_the_document_and_back() {
    let doc = document();
    let listed: BTreeSet<&str> = doc
        .pointer("/components/schemas/Problem/properties/type/enum")
        .and_then(Value::as_array)
        .expect("problem type enum")
        .iter()
        .filter_map(Value::as_str)
        .collect();
    let coded: BTreeSet<&str> = evomotion::http::problem::types::ALL
        .iter()
        .copied()
        .collect();
    assert_eq!(listed, coded);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn served_document_is_the_yaml_as_json_and_wrong_methods_get_405_problems() {
    let app = spawn_app().await;
    let served = app.get("/openapi.json", "/openapi.json").await;
    assert_eq!(served.status, 200);
    assert_eq!(served.body, document());

    // every path answers 405 (a problem, with Allow) for each method it does not route
    let routed = routed();
    for (template, _) in &routed {
        let path = template.replace("{id}", "some-id");
        for method in METHODS {
            let m = method.to_ascii_uppercase();
            if routed.contains(&(template.clone(), m.clone())) {
                continue;
            }
            let request = app.client.request(
                reqwest::Method::from_bytes(m.as_bytes()).unwrap(),
                app.url(&path),
            );
            let answer = app.send(request).await;
            assert_eq!(answer.status, 405, "{m} {path}: {answer:#?}");
            assert_eq!(answer.content_type, "application/problem+json");
            assert_eq!(
                answer.body["type"],
                "urn:evomotion:problem:method-not-allowed"
            );
            let allow = answer.headers["allow"].to_str().unwrap().to_owned();
            for (t, routed_method) in &routed {
                if t == template {
                    assert!(
                        allow.contains(routed_method.as_str()),
                        "{path}: Allow {allow}"
                    );
                }
            }
        }
    }

    let missing = app.send(app.client.get(app.url("/no/such/route"))).await;
    assert_eq!(missing.status, 404);
    assert_eq!(missing.content_type, "application/problem+json");
    assert_eq!(missing.body["type"], "urn:evomotion:problem:not-found");
    assert_eq!(missing.body["instance"], "/no/such/route");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn operations_routes_answer_as_documented() {
    let app = spawn_app().await;
    assert_eq!(app.get("/healthz", "/healthz").await.status, 200);
    let ready = app.get("/readyz", "/readyz").await;
    assert_eq!(ready.status, 200);
    let base = crate::api::helpers::base_id();
    assert_eq!(ready.body["snapshot"]["id"], base.as_str());
    // a request first, so its route has series in the exposition
    app.get("/snapshots", "/snapshots").await;
    let metrics = app.send(app.client.get(app.url("/metrics"))).await;
    assert_eq!(metrics.status, 200);
    assert!(metrics.content_type.starts_with("text/plain"));
    let text = app
        .client
        .get(app.url("/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(text.contains("http_requests_total{"), "{text}");
    assert!(text.contains("route=\"/snapshots\""), "{text}");
    assert!(
        text.contains("http_request_duration_seconds_bucket{"),
        "{text}"
    );
    assert!(text.contains("evomotion_jobs{state=\"running\"}"), "{text}");
    assert!(
        text.contains(&format!("evomotion_active_snapshot{{id=\"{base}\"}} 1")),
        "{text}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_empty_directory_starts_not_ready() {
    let dir = tempfile::tempdir().unwrap();
    let app = crate::api::helpers::spawn_app_in(dir, |_| {}).await;
    let ready = app.get("/readyz", "/readyz").await;
    assert_eq!(ready.status, 503);
    assert_eq!(ready.body["type"], "urn:evomotion:problem:not-ready");
    let answer = app
        .post(
            "/generate",
            "/generate",
            &serde_json::json!({"target": [0.3, -0.2, 0.1]}),
        )
        .await;
    assert_eq!(answer.status, 503);
    assert_eq!(
        app.get("/snapshots", "/snapshots").await.body["snapshots"],
        serde_json::json!([])
    );
}

#[test]
fn documented_request_bounds_are_the_ones_enforced() {
    let doc = document();
    let props = doc
        .pointer("/components/schemas/GenerateRequest/properties")
        .unwrap();
    let limits = evomotion::generate::LIMITS;
    let text = |field: &str| props[field]["description"].as_str().unwrap().to_owned();
    let duration = format!("allowed {} to {}", limits.min_duration, limits.max_duration);
    assert!(text("duration").contains(&duration), "{}", text("duration"));
    let rate = format!("allowed {} to {}", limits.min_rate_hz, limits.max_rate_hz);
    assert!(text("rate_hz").contains(&rate), "{}", text("rate_hz"));
    assert!(text("rate_hz").contains(&format!("default {}", limits.default_rate_hz)));
    assert!(text("rate_hz").contains(&format!("exceed {} points", limits.max_points)));
    let batch = doc
        .pointer("/components/schemas/BatchRequest/properties/requests/maxItems")
        .and_then(Value::as_u64);
    assert_eq!(
        batch,
        Some(evomotion::http::routes::generate::MAX_BATCH as u64)
    );
    let generations = doc
        .pointer("/components/schemas/EvolveRequest/properties/generations/maximum")
        .and_then(Value::as_u64);
    assert_eq!(
        generations,
        Some(u64::from(evomotion::evolve::MAX_GENERATIONS))
    );
}
