//! Protocol edges on raw sockets: every refusal the server writes is a problem, at once, and the
//! connection is closed after it; what is refused never reaches a handler.

use std::time::Duration;

use tokio::io::AsyncWriteExt as _;
use tokio::net::TcpStream;

use super::harness::{RawResponse, raw, read_response};
use crate::api::helpers::{snapshot_dir, spawn_app, spawn_app_in};

fn assert_problem(answer: &RawResponse, status: u16, kind: &str) {
    assert_eq!(answer.status, status, "{answer:?}");
    assert_eq!(
        answer.header("content-type"),
        Some("application/problem+json"),
        "{answer:?}"
    );
    let body = answer.json();
    assert_eq!(body["status"], status, "{body}");
    assert_eq!(
        body["type"],
        format!("urn:evomotion:problem:{kind}"),
        "{body}"
    );
    assert!(
        body["detail"].as_str().is_some_and(|d| d.len() > 20),
        "{body}"
    );
    assert_eq!(answer.header("connection"), Some("close"), "{answer:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn protocol_refusals_are_problems_not_empty_bodies() {
    let app = spawn_app().await;
    let id = "a".repeat(100_000);
    let answer = raw(
        app.addr,
        format!("GET /snapshots/{id} HTTP/1.1\r\nHost: x\r\n\r\n").as_bytes(),
    )
    .await;
    assert_problem(&answer, 414, "uri-too-long");

    let big = format!(
        "GET /healthz HTTP/1.1\r\nHost: x\r\nX-Big: {}\r\n\r\n",
        "b".repeat(1 << 20)
    );
    assert_problem(
        &raw(app.addr, big.as_bytes()).await,
        431,
        "headers-too-large",
    );
    let many: String = (0..10_000).map(|i| format!("X-H{i}: v\r\n")).collect();
    let many = format!("GET /healthz HTTP/1.1\r\nHost: x\r\n{many}\r\n");
    assert_problem(
        &raw(app.addr, many.as_bytes()).await,
        431,
        "headers-too-large",
    );

    for (why, head) in [
        ("a word", "Content-Length: ten\r\n"),
        ("negative", "Content-Length: -2\r\n"),
        ("duplicate", "Content-Length: 2\r\nContent-Length: 2\r\n"),
        ("a list", "Content-Length: 2, 2\r\n"),
        (
            "with chunked",
            "Transfer-Encoding: chunked\r\nContent-Length: 2\r\n",
        ),
    ] {
        let request = format!(
            "POST /generate HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n{head}\r\n{{}}"
        );
        let answer = raw(app.addr, request.as_bytes()).await;
        assert_problem(&answer, 400, "malformed-request");
        assert!(
            answer.json()["detail"]
                .as_str()
                .unwrap()
                .contains("-Length"),
            "{why}: {answer:?}"
        );
    }
    for line in [
        "GET /healthz\r\n\r\n",
        "GET /healthz HTTP/2.0\r\nHost: x\r\n\r\n",
    ] {
        let answer = raw(app.addr, line.as_bytes()).await;
        assert_problem(&answer, 400, "malformed-request");
        assert!(
            answer.json()["detail"]
                .as_str()
                .unwrap()
                .contains("HTTP/1.1")
        );
    }
    // nothing refused reached a handler, and the server still answers
    let ok = app.get("/healthz", "/healthz").await;
    assert_eq!(ok.status, 200);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_declared_length_over_the_limit_is_answered_413_before_the_body_arrives() {
    // the request timeout is long: an answer that waited for the body would come after it
    let app = spawn_app_in(snapshot_dir(), |c| c.request_timeout_secs = 120.0).await;
    let mut stream = TcpStream::connect(app.addr).await.unwrap();
    let head = format!(
        "POST /generate HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n0123456789",
        50 << 20
    );
    stream.write_all(head.as_bytes()).await.unwrap();
    let answer = tokio::time::timeout(Duration::from_secs(20), read_response(&mut stream))
        .await
        .expect("413 comes while the body is still outstanding");
    assert_problem(&answer, 413, "body-too-large");
    assert_eq!(answer.json()["limit_bytes"], 1 << 20);
    // the upload route has its own, larger limit: a declared 10 MB upload is not refused early
    let upload = format!(
        "POST /snapshots HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{{",
        (evomotion::config::DEFAULT_UPLOAD_LIMIT_BYTES) + 1
    );
    assert_problem(
        &raw(app.addr, upload.as_bytes()).await,
        413,
        "body-too-large",
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_head_of_a_keep_alive_connection_is_checked_and_chunked_bodies_close_it() {
    let app = spawn_app().await;
    // one request at a time on one connection (a refused head pipelined right behind a good
    // request is not covered: hyper closes such a connection without answering the good one)
    let mut stream = TcpStream::connect(app.addr).await.unwrap();
    let body = "{}";
    let first = format!(
        "POST /generate HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    );
    stream.write_all(first.as_bytes()).await.unwrap();
    let first = read_response(&mut stream).await;
    assert_eq!(
        first.status, 422,
        "a body of the declared length is passed through: {first:?}"
    );
    stream
        .write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        .await
        .unwrap();
    let second = read_response(&mut stream).await;
    assert_eq!(second.status, 200, "{second:?}");
    stream
        .write_all(
            b"GET /healthz HTTP/1.1\r\nHost: x\r\nContent-Length: 1\r\nContent-Length: 1\r\n\r\nx",
        )
        .await
        .unwrap();
    let third = read_response(&mut stream).await;
    assert_problem(&third, 400, "malformed-request");

    // chunked wins (RFC 9112 §6.3) and the connection closes after the answer
    let mut stream = TcpStream::connect(app.addr).await.unwrap();
    let chunked = "POST /generate HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n\
                   Transfer-Encoding: chunked\r\n\r\n2\r\n{}\r\n0\r\n\r\n";
    stream.write_all(chunked.as_bytes()).await.unwrap();
    let answer = read_response(&mut stream).await;
    assert_eq!(answer.status, 422, "{answer:?}");
    assert_eq!(answer.header("connection"), Some("close"));
    let rest = super::harness::read_to_close(&mut stream).await;
    assert!(rest.is_empty(), "nothing follows on a closed connection");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn duplicate_keys_in_batch_items_and_two_authorization_headers_are_refused() {
    let token = "0123456789abcdef-secret";
    let app = spawn_app_in(snapshot_dir(), |c| {
        c.admin_token = evomotion::config::AdminToken::new(token);
    })
    .await;
    let body = r#"{"requests": [{"target": [0.3, 0.1, 0.2], "target": [9, 9, 9]}]}"#;
    let answer = app
        .checked(
            "POST",
            "/generate/batch",
            app.client
                .post(app.url("/generate/batch"))
                .header("content-type", "application/json")
                .body(body),
        )
        .await;
    assert_eq!(answer.status, 422, "{answer:#?}");
    let detail = answer.body["detail"].as_str().unwrap();
    assert!(
        detail.contains("requests[0]") && detail.contains("duplicate"),
        "{detail}"
    );

    let answer = app
        .checked(
            "POST",
            "/snapshots/{id}/activate",
            app.client
                .post(app.url(&format!(
                    "/snapshots/{}/activate",
                    crate::api::helpers::base_id()
                )))
                .header("authorization", format!("Bearer {token}"))
                .header("authorization", "Bearer something-else-entirely"),
        )
        .await;
    assert_eq!(answer.status, 400, "{answer:#?}");
    assert_eq!(
        answer.body["type"],
        "urn:evomotion:problem:malformed-request"
    );
    let one = app
        .send(
            app.client
                .post(app.url(&format!(
                    "/snapshots/{}/activate",
                    crate::api::helpers::base_id()
                )))
                .header("authorization", format!("Bearer {token}")),
        )
        .await;
    assert_eq!(
        one.status, 200,
        "one header with the token is admitted: {one:#?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_token_with_surrounding_whitespace_is_refused_at_start() {
    let dir = snapshot_dir();
    let start = super::harness::Start {
        token: Some(" 0123456789abcdef-secret".into()),
        ..Default::default()
    };
    let (ok, log) = super::harness::start_refused(dir.path(), &start).await;
    assert!(!ok, "the start is refused");
    assert!(log.contains("whitespace"), "{log}");
}

/// An HTTP/1.1 request without `Host` or with two is 400 (RFC 9112 §3.2); a transfer
/// coding the service does not decode is 501, not ignored (RFC 9112 §6.1).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn host_once_and_no_coding_but_chunked_on_raw_sockets() {
    let app = spawn_app().await;
    let no_host = raw(app.addr, b"GET /healthz HTTP/1.1\r\n\r\n").await;
    assert_problem(&no_host, 400, "malformed-request");
    assert!(no_host.json()["detail"].as_str().unwrap().contains("Host"));
    let two = raw(
        app.addr,
        b"GET /healthz HTTP/1.1\r\nHost: a\r\nHost: b\r\n\r\n",
    )
    .await;
    assert_problem(&two, 400, "malformed-request");
    assert!(
        two.json()["detail"]
            .as_str()
            .unwrap()
            .contains("more than once")
    );
    // HTTP/1.0 needs no Host
    let old = raw(app.addr, b"GET /healthz HTTP/1.0\r\n\r\n").await;
    assert_eq!(old.status, 200, "{old:?}");

    let body = serde_json::to_vec(&serde_json::json!({"target": [0.45, -0.09, 0.08]})).unwrap();
    let chunked = |coding: &str| {
        let mut bytes = format!(
            "POST /generate HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n\
             Transfer-Encoding: {coding}\r\n\r\n{:x}\r\n",
            body.len()
        )
        .into_bytes();
        bytes.extend_from_slice(&body);
        bytes.extend_from_slice(b"\r\n0\r\n\r\n");
        bytes
    };
    let gzip = raw(app.addr, &chunked("gzip, chunked")).await;
    assert_problem(&gzip, 501, "not-implemented");
    let detail = gzip.json()["detail"].as_str().unwrap().to_owned();
    assert!(detail.contains("`gzip`"), "{detail}");
    // the same body with `chunked` alone is computed
    let plain = raw(app.addr, &chunked("chunked")).await;
    assert_eq!(plain.status, 200, "{plain:?}");
}
