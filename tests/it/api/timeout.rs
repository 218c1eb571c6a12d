//! The request timeout: a request that takes longer is answered 503 `application/problem+json`
//! naming the limit, with `Retry-After`; the server is healthy afterwards; a timed-out batch stops
//! computing the items nobody will read.

use std::time::Duration;

use serde_json::{Value, json};
use tokio::net::TcpStream;

use crate::api::generate::covered_target;
use crate::api::helpers::{TestApp, snapshot_dir, spawn_app_in};
use crate::api::process::{post_head, read_response, write};
use crate::api::schema;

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

/// Reads until the server closes the connection (up to 10 s); returns what it sent before.
async fn read_until_closed(stream: &mut TcpStream) -> Vec<u8> {
    use tokio::io::AsyncReadExt;
    let read = async {
        let mut seen = Vec::new();
        let mut chunk = [0u8; 1024];
        loop {
            match stream.read(&mut chunk).await {
                Ok(0) | Err(_) => return seen,
                Ok(n) => seen.extend_from_slice(&chunk[..n]),
            }
        }
    };
    tokio::time::timeout(Duration::from_secs(10), read)
        .await
        .expect("the server closes the connection")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_slow_with_its_request_head_or_idle_is_disconnected_after_the_header_timeout() {
    let app = spawn_app_in(snapshot_dir(), |c| c.header_timeout_secs = 0.3).await;
    // a head that never ends: before the fix such a client held its connection for ever
    let mut slow = TcpStream::connect(app.addr).await.expect("connect");
    write(&mut slow, b"POST /generate HTTP/1.1\r\nHost: localhost\r\n").await;
    let answered = read_until_closed(&mut slow).await;
    assert!(
        answered.is_empty() || answered.starts_with(b"HTTP/1.1 408"),
        "closed without an answer (or with 408): {:?}",
        String::from_utf8_lossy(&answered)
    );

    // a keep-alive connection left idle after a whole request is closed too
    let mut idle = TcpStream::connect(app.addr).await.expect("connect");
    write(
        &mut idle,
        b"GET /healthz HTTP/1.1\r\nHost: localhost\r\n\r\n",
    )
    .await;
    let answer = read_response(&mut idle).await;
    assert_eq!(answer.status, 200, "{answer:?}");
    assert_eq!(answer.json()["status"], "ok");
    let more = read_until_closed(&mut idle).await;
    assert!(more.is_empty(), "{:?}", String::from_utf8_lossy(&more));

    assert_healthy(&app).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_event_stream_outlives_the_header_timeout() {
    let app = spawn_app_in(snapshot_dir(), |c| c.header_timeout_secs = 0.3).await;
    let id = crate::api::jobs::submit(&app, &crate::api::jobs::long_job()).await;
    let mut stream = app
        .client
        .get(app.url(&format!("/jobs/{id}/events")))
        .send()
        .await
        .expect("events");
    assert_eq!(stream.status(), 200);
    let opened = tokio::time::Instant::now();
    let mut text = String::new();
    let read = async {
        // progress events keep coming while the job runs; read past three header timeouts
        while opened.elapsed() < Duration::from_secs_f64(0.9) {
            let chunk = stream.chunk().await.expect("chunk").expect("stream open");
            text.push_str(&String::from_utf8_lossy(&chunk));
        }
        app.client
            .delete(app.url(&format!("/jobs/{id}")))
            .send()
            .await
            .expect("cancel");
        while !text.contains("event: state") {
            let chunk = stream
                .chunk()
                .await
                .expect("chunk")
                .expect("the stream ends only after the state event");
            text.push_str(&String::from_utf8_lossy(&chunk));
        }
    };
    tokio::time::timeout(Duration::from_secs(60), read)
        .await
        .expect("the job is cancelled and its stream ends");
    assert!(text.contains("event: progress"), "{text}");
    let state = text.split("event: state").nth(1).unwrap();
    assert!(state.contains("\"state\":\"cancelled\""), "{state}");
}
