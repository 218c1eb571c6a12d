//! Floods under a low `ulimit -n`: slow connections and event streams beyond every cap leave
//! `/healthz` and `/generate` answering.

use serde_json::{Value, json};
use tokio::io::AsyncWriteExt as _;
use tokio::net::TcpStream;

use super::harness::{Server, Start, seeded_dir};

/// A target the shipped snapshot covers (the condition of its first primitive).
fn covered_target() -> Value {
    let bytes = std::fs::read(crate::api::helpers::default_snapshot_path()).unwrap();
    let snapshot = evomotion::snapshot::Snapshot::from_json_bytes(&bytes).unwrap();
    json!(snapshot.database().primitives()[0].condition())
}

async fn generate_answers(server: &Server) {
    let request = json!({ "target": covered_target(), "duration": 1.0, "rate_hz": 20.0 });
    let (status, _, body) = server
        .post("/generate", serde_json::to_vec(&request).unwrap())
        .await;
    assert_eq!(status, 200, "{body}");
    let (status, body) = server.get("/healthz").await;
    assert_eq!((status, &body["status"]), (200, &json!("ok")));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn slow_connections_and_event_streams_beyond_the_caps_leave_healthz_and_generate_answering() {
    // the flood needs descriptors of its own
    let _ = evomotion::http::edge::raise_open_file_limit();
    let dir = seeded_dir();
    let start = Start {
        shell: Some("ulimit -n 256".into()),
        args: [
            "--max-event-streams",
            "24",
            "--max-event-streams-per-job",
            "16",
        ]
        .map(String::from)
        .to_vec(),
        ..Default::default()
    };
    let server = Server::start(dir.path(), &start).await;
    let logs = server.wait_for_log("\"max_connections\":160").await;
    assert!(
        logs.contains("\"max_connections\":160"),
        "256 descriptors less a reserve of 96: {logs}"
    );

    // 300 slow connections, each holding half a request head: more than the process can open
    let mut slow = Vec::new();
    for _ in 0..300 {
        if let Ok(mut s) = TcpStream::connect(server.addr).await {
            let _ = s.write_all(b"GET /healthz HTTP/1.1\r\nX-Slow: ").await;
            slow.push(s);
        }
    }
    generate_answers(&server).await;

    // event streams: 16 on one job, then 503s; 8 more on a second job reach the cap of 24
    let long = json!({ "generations": 1000, "tolerance": 0.0 });
    let mut jobs = Vec::new();
    for _ in 0..2 {
        let (status, _, job) = server
            .post("/evolve", serde_json::to_vec(&long).unwrap())
            .await;
        assert_eq!(status, 202, "{job}");
        jobs.push(job["id"].as_str().unwrap().to_owned());
    }
    let mut streams = Vec::new();
    let mut refused = Vec::new();
    for (job, count) in [(&jobs[0], 20), (&jobs[1], 12)] {
        for _ in 0..count {
            let response = server
                .client
                .get(server.url(&format!("/jobs/{job}/events")))
                .send()
                .await
                .expect("events request");
            if response.status() == 200 {
                streams.push(response);
            } else {
                let retry = response.headers().get("retry-after").cloned();
                let body: Value = response.json().await.unwrap_or(Value::Null);
                refused.push((retry, body));
            }
        }
    }
    assert_eq!(
        (streams.len(), refused.len()),
        (24, 8),
        "16 on the first job and 8 on the second, 8 refused: {refused:?}"
    );
    for (retry, body) in &refused {
        assert!(retry.is_some(), "a refusal says when to retry: {body}");
        assert_eq!(body["status"], 503);
        assert_eq!(body["type"], "urn:evomotion:problem:overloaded");
    }
    assert!(
        refused[0].1["detail"]
            .as_str()
            .unwrap()
            .contains("--max-event-streams-per-job")
    );
    assert!(
        refused[7].1["detail"]
            .as_str()
            .unwrap()
            .contains("--max-event-streams)")
    );
    generate_answers(&server).await;
    // a closed stream frees its place (once the server sees the connection close)
    drop(streams.pop());
    let reopened = tokio::time::timeout(std::time::Duration::from_secs(20), async {
        loop {
            let response = server
                .client
                .get(server.url(&format!("/jobs/{}/events", jobs[1])))
                .send()
                .await
                .expect("an events request while waiting for a free place");
            if response.status() == 200 {
                return response;
            }
            tokio::time::sleep(std::time::Duration::from_millis(50)).await;
        }
    })
    .await;
    assert!(
        reopened.is_ok(),
        "a place is free again after a stream closed; the server's log: {}",
        server.logs()
    );
    assert!(
        !server.logs().contains("accept failed"),
        "the cap kept accept below the descriptor limit: {}",
        server.logs()
    );
    drop(slow);
    server.kill9().await;

    // a soft limit below the hard one is raised at start
    let start = Start {
        shell: Some("ulimit -Sn 256".into()),
        ..Default::default()
    };
    let server = Server::start(dir.path(), &start).await;
    let hard = rustix::process::getrlimit(rustix::process::Resource::Nofile).maximum;
    let logs = server.wait_for_log("\"soft_before\":256").await;
    assert!(logs.contains("\"soft_before\":256"), "{logs}");
    if let Some(hard) = hard {
        assert!(logs.contains(&format!("\"soft\":{hard}")), "{logs}");
    }
    server.kill9().await;
}
