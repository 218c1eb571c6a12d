//! The request timeout: a request that takes longer is answered 503 `application/problem+json`
//! naming the limit, with `Retry-After`; the server is healthy afterwards; a timed-out batch stops
//! computing the items nobody will read.

use std::time::Duration;

use serde_json::{Value, json};
use tokio::net::TcpStream;

use crate::generate::covered_target;
use crate::helpers::{TestApp, snapshot_dir, spawn_app_in};
use crate::process::{post_head, read_response, write};
use crate::schema;

const TIMEOUT_SECS: f64 = 0.2;

async fn spawn_with_tiny_timeout() -> TestApp {
    spawn_app_in(snapshot_dir(), |c| c.request_timeout_secs = TIMEOUT_SECS).await
}

/// The timeout problem's fields, and its fit to the document's 503 answer of `template`.
fn assert_timeout_problem(app: &TestApp, template: &str, body: &Value, retry_after: Option<&str>) {
    assert_eq!(body["type"], "urn:evomotion:problem:timeout", "{body:#}");
    assert_eq!(body["status"], 503, "{body:#}");
    assert_eq!(body["timeout_secs"], TIMEOUT_SECS, "{body:#}");
    let detail = body["detail"].as_str().unwrap_or_default();
    assert!(
        detail.contains("request timeout of 0.2 s"),
        "the detail names the limit: {detail}"
    );
    assert_eq!(retry_after, Some("1"), "a client is told when to retry");
    let schema =
        schema::response_schema(&app.doc, template, "POST", 503, "application/problem+json")
            .expect("503 is documented");
    schema::assert_fits(&app.doc, schema, body);
}

async fn assert_healthy(app: &TestApp) {
    assert_eq!(app.get("/healthz", "/healthz").await.status, 200);
    let target = covered_target(app, 1);
    let answer = app
        .post("/generate", "/generate", &json!({ "target": target }))
        .await;
    assert_eq!(answer.status, 200, "{answer:#?}");
}

/// The value of an unlabelled counter in the Prometheus text (0 while it was never incremented).
async fn counter(app: &TestApp, name: &str) -> f64 {
    let text = app
        .client
        .get(app.url("/metrics"))
        .send()
        .await
        .expect("metrics")
        .text()
        .await
        .expect("metrics text");
    text.lines()
        .filter_map(|l| l.strip_prefix(name))
        .filter_map(|rest| rest.trim().parse::<f64>().ok())
        .next()
        .unwrap_or(0.0)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_body_sent_too_slowly_is_answered_503_naming_the_limit_and_the_server_stays_healthy() {
    let app = spawn_with_tiny_timeout().await;
    let mut stream = TcpStream::connect(app.addr).await.expect("connect");
    // the head promises 100 bytes; 10 arrive and the rest never does, so only the timeout answers
    write(&mut stream, post_head("/generate", 100, false).as_bytes()).await;
    write(&mut stream, br#"{"target":"#).await;
    let answer = read_response(&mut stream).await;
    assert_eq!(answer.status, 503, "{answer:?}");
    assert_eq!(
        answer.header("content-type"),
        Some("application/problem+json")
    );
    assert_timeout_problem(
        &app,
        "/generate",
        &answer.json(),
        answer.header("retry-after"),
    );
    drop(stream);
    assert_healthy(&app).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_timed_out_batch_stops_computing_its_remaining_items() {
    let app = spawn_with_tiny_timeout().await;
    let metric = evomotion::http::routes::generate::ABANDONED_ITEMS_METRIC;
    let before = counter(&app, metric).await;
    // 256 optimised motions take seconds (about 3 s here in the test profile), far beyond 0.2 s
    let requests: Vec<Value> = (0..256)
        .map(|i| {
            json!({ "target": covered_target(&app, i), "duration": 4.0, "rate_hz": 10.0,
                    "optimize": true })
        })
        .collect();
    let answer = app
        .post(
            "/generate/batch",
            "/generate/batch",
            &json!({ "requests": requests }),
        )
        .await;
    assert_eq!(answer.status, 503, "{answer:#?}");
    let retry_after = answer
        .headers
        .get("retry-after")
        .and_then(|v| v.to_str().ok());
    assert_timeout_problem(&app, "/generate/batch", &answer.body, retry_after);

    // the blocking work notices before its next item and counts what it left undone
    let wait = async {
        loop {
            let now = counter(&app, metric).await;
            if now > before {
                return now - before;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    };
    let skipped = tokio::time::timeout(Duration::from_secs(30), wait)
        .await
        .expect("the abandoned batch reports the items it skipped");
    assert!(
        (1.0..=256.0).contains(&skipped),
        "some of the 256 items left uncomputed: {skipped}"
    );
    assert_healthy(&app).await;
}
