//! Graceful shutdown of the real binary on SIGTERM and on SIGINT (ctrl-c): the request in flight
//! gets its whole answer, new connections are refused, the process exits 0 within the grace period,
//! and the evolve job that was running is recorded `interrupted`.
//!
//! The request is held in flight without sleeps: it asks `Expect: 100-continue`, so the server's
//! interim `100 Continue` says the handler is running and waiting for the body; the body is sent
//! only once the listener refuses connections, i.e. once the server is shutting down.

use std::io::ErrorKind;
use std::time::Duration;

use rustix::process::Signal;
use serde_json::{Value, json};
use tokio::net::TcpStream;

use crate::api::helpers::{default_snapshot_path, snapshot_dir};
use crate::api::process::{
    ServeProcess, post_head, read_continue, read_response, spawn_serve, write,
};

const GRACE_SECS: u64 = 10;

/// A target the shipped snapshot covers: its first primitive's condition.
pub fn shipped_target() -> Value {
    let snapshot =
        evomotion::snapshot::Snapshot::load(&default_snapshot_path()).expect("shipped snapshot");
    json!(snapshot.database().primitives()[0].condition())
}

/// Starts an evolve job that runs until it is stopped and waits until it runs; returns its id.
pub async fn start_long_job(server: &ServeProcess) -> String {
    let response = server
        .client
        .post(server.url("/evolve"))
        .json(&json!({ "generations": 1000, "tolerance": 0.0 }))
        .send()
        .await
        .expect("POST /evolve");
    assert_eq!(response.status(), 202, "{}", server.logs());
    let job: Value = response.json().await.expect("job JSON");
    let id = job["id"].as_str().expect("job id").to_owned();
    server
        .poll_until(&format!("/jobs/{id}"), Duration::from_secs(60), |j| {
            j["state"] == "running"
        })
        .await;
    id
}

/// Polls new connections until one is refused (the listener is closed), up to 10 s.
async fn wait_until_refused(server: &ServeProcess) {
    let wait = async {
        loop {
            match TcpStream::connect(server.addr).await {
                Ok(stream) => drop(stream),
                Err(e) if e.kind() == ErrorKind::ConnectionRefused => return,
                // a connection still in the backlog when the listener closed is reset: the
                // listener is going; the next attempt tells whether it is gone
                Err(e) if e.kind() == ErrorKind::ConnectionReset => {}
                Err(e) => panic!("connect failed otherwise than refused: {e}"),
            }
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    };
    tokio::time::timeout(Duration::from_secs(10), wait)
        .await
        .unwrap_or_else(|_| {
            panic!(
                "the listener still accepts 10 s after the signal; log:\n{}",
                server.logs()
            )
        });
}

async fn graceful_shutdown_on(signal: Signal, logged: &str) {
    let grace = GRACE_SECS.to_string();
    let mut server = spawn_serve(snapshot_dir(), &["--shutdown-grace-secs", &grace]).await;
    let job = start_long_job(&server).await;

    // a request in flight: the handler runs and waits for the body
    let body = serde_json::to_vec(&json!({ "target": shipped_target(), "rate_hz": 20.0 })).unwrap();
    let mut in_flight = TcpStream::connect(server.addr).await.expect("connect");
    write(
        &mut in_flight,
        post_head("/generate", body.len(), true).as_bytes(),
    )
    .await;
    read_continue(&mut in_flight).await;

    server.signal(signal);
    wait_until_refused(&server).await;

    // the in-flight request still gets its whole answer
    write(&mut in_flight, &body).await;
    let answer = read_response(&mut in_flight).await;
    assert_eq!(answer.status, 200, "{answer:?}\nlog:\n{}", server.logs());
    let motion = answer.json();
    let joints = motion["joint_names"].as_array().expect("joint names").len();
    let points = motion["points"].as_array().expect("points");
    assert!(points.len() > 2, "{motion:#}");
    assert!(
        points
            .iter()
            .all(|p| p["positions"].as_array().is_some_and(|q| q.len() == joints)),
        "every point is whole"
    );
    assert_eq!(
        answer.header("connection"),
        Some("close"),
        "the draining server closes the connection after the answer"
    );

    let status = server.wait_exit(Duration::from_secs(GRACE_SECS + 5)).await;
    let logs = server.logs();
    assert!(status.success(), "exit status {status:?}; log:\n{logs}");
    assert!(logs.contains(logged), "the log names the signal:\n{logs}");
    assert!(
        !logs.contains("did not stop within the grace period"),
        "the job workers stopped in time:\n{logs}"
    );

    // the job that was running is recorded as interrupted by the shutdown, not lost
    let record = std::fs::read(server.dir.path().join(format!("jobs/{job}.json")))
        .expect("the job record is on disk");
    let record: Value = serde_json::from_slice(&record).expect("job record JSON");
    assert_eq!(record["state"], "interrupted", "{record:#}");
    assert_eq!(record["cancel_requested"], false, "{record:#}");
    assert!(
        record["error"]
            .as_str()
            .is_some_and(|e| e.contains("shut down")),
        "{record:#}"
    );
    assert!(record["finished_at"].is_string(), "{record:#}");
    assert!(
        !record["history"].as_array().unwrap().is_empty(),
        "the history so far is kept: {record:#}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_finishes_the_request_in_flight_refuses_new_ones_and_interrupts_the_job() {
    graceful_shutdown_on(Signal::TERM, "SIGTERM: shutting down").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ctrl_c_finishes_the_request_in_flight_refuses_new_ones_and_interrupts_the_job() {
    graceful_shutdown_on(Signal::INT, "ctrl-c: shutting down").await;
}

/// Found while checking slow clients for this issue (7): a client that never finished its request
/// kept the graceful shutdown waiting, for ever when it was stuck in its request head, until the
/// request timeout (30 s by default) when stuck in its body, so SIGTERM did not end the process
/// in its grace period. Now connections get the grace period, and what is still open then is
/// dropped. (The stuck body is the deterministic case: `100 Continue` says the handler runs.)
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_that_never_finishes_its_request_does_not_hold_shutdown_past_the_grace() {
    let mut server = spawn_serve(snapshot_dir(), &["--shutdown-grace-secs", "1"]).await;
    let mut stuck = TcpStream::connect(server.addr).await.expect("connect");
    write(&mut stuck, post_head("/generate", 100, true).as_bytes()).await;
    read_continue(&mut stuck).await;

    server.signal(Signal::TERM);
    // well inside the 30 s request timeout, which would otherwise end the request
    let status = server.wait_exit(Duration::from_secs(10)).await;
    let logs = server.logs();
    assert!(status.success(), "exit status {status:?}; log:\n{logs}");
    assert!(
        logs.contains("connections still open after the grace period are dropped"),
        "{logs}"
    );
    drop(stuck);
}

/// Seen once in CI: a SIGTERM sent as soon as the server logged `listening` killed it (exit by
/// signal 15), because the signal handlers were installed only when the accept loop first polled
/// its shutdown future. They are now installed before the snapshot loads, so a signal at any point
/// after startup is a graceful stop. (With the handlers installed on first poll, this test failed
/// in 4 runs of 4.)
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_as_soon_as_the_server_listens_is_a_graceful_stop() {
    for _ in 0..3 {
        let mut server = spawn_serve(snapshot_dir(), &["--shutdown-grace-secs", "1"]).await;
        server.signal(Signal::TERM);
        let status = server.wait_exit(Duration::from_secs(10)).await;
        let logs = server.logs_with("SIGTERM: shutting down").await;
        assert!(status.success(), "exit status {status:?}; log:\n{logs}");
        assert!(logs.contains("SIGTERM: shutting down"), "{logs}");
    }
}
