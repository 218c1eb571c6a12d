//! `--drain-secs`: on SIGTERM the service first stops being ready (`/readyz` answers 503) while it
//! still accepts and serves new connections, so a load balancer takes it out of rotation before
//! its listener closes; then it shuts down as without a drain.

use std::time::Duration;

use rustix::process::Signal;
use serde_json::{Value, json};

use crate::api::helpers::snapshot_dir;
use crate::api::process::spawn_serve;
use crate::api::shutdown::shipped_target;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_with_a_drain_answers_readyz_503_while_new_connections_are_still_served() {
    let mut server = spawn_serve(
        snapshot_dir(),
        &["--drain-secs", "3", "--shutdown-grace-secs", "1"],
    )
    .await;
    // every request on a new connection, as a balancer's health check makes them
    let fresh = reqwest::Client::builder()
        .no_proxy()
        .pool_max_idle_per_host(0)
        .build()
        .expect("client");
    let ready = fresh
        .get(server.url("/readyz"))
        .send()
        .await
        .expect("GET /readyz");
    assert_eq!(ready.status(), 200);

    server.signal(Signal::TERM);
    let wait = async {
        loop {
            let answer = fresh
                .get(server.url("/readyz"))
                .send()
                .await
                .expect("the draining server still accepts connections");
            if answer.status() == 503 {
                return answer;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    };
    let not_ready = tokio::time::timeout(Duration::from_secs(10), wait)
        .await
        .unwrap_or_else(|_| {
            panic!(
                "/readyz still 200 10 s after SIGTERM; log:\n{}",
                server.logs()
            )
        });
    assert_eq!(
        not_ready
            .headers()
            .get("content-type")
            .and_then(|v| v.to_str().ok()),
        Some("application/problem+json")
    );
    let problem: Value = not_ready.json().await.expect("problem JSON");
    assert_eq!(
        problem["type"], "urn:evomotion:problem:shutting-down",
        "{problem:#}"
    );

    // not ready, yet a new connection is still served
    let answer = fresh
        .post(server.url("/generate"))
        .json(&json!({ "target": shipped_target(), "rate_hz": 20.0 }))
        .send()
        .await
        .expect("POST /generate while draining");
    assert_eq!(answer.status(), 200, "log:\n{}", server.logs());
    let motion: Value = answer.json().await.expect("motion JSON");
    assert!(
        motion["points"].as_array().is_some_and(|p| p.len() > 2),
        "{motion:#}"
    );

    let status = server.wait_exit(Duration::from_secs(20)).await;
    // the log reader may still be draining the pipe when the process has exited
    let logs = server.logs_with("\"stopped\"").await;
    assert!(status.success(), "exit status {status:?}; log:\n{logs}");
    let drained = logs
        .find("draining: /readyz answers 503")
        .expect("the drain is logged");
    let stopped = logs.find("\"stopped\"").expect("the stop is logged");
    assert!(drained < stopped, "{logs}");
}
