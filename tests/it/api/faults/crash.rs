//! `kill -9` at seeded random points of an upload, an evolve and an activation, then a restart on
//! the same directory: nothing the client was told is lost, nothing half-written is served, and
//! the restart serves what the pointer on disk names.

use std::net::SocketAddr;
use std::time::Duration;

use rand::rngs::StdRng;
use rand::{Rng as _, SeedableRng as _};
use serde_json::{Value, json};
use tokio::io::{AsyncReadExt as _, AsyncWriteExt as _};
use tokio::net::TcpStream;

use super::harness::{Server, Start, seeded_dir, temp_files, variant_bytes};
use crate::api::helpers::base_id;

/// Rounds in all (a third each of upload, evolve, activation).
const ROUNDS: usize = 21;

/// Sends `head` and the first `cut` bytes of `body`, then reads until the server closes (it is
/// killed); returns what arrived.
fn fire(
    addr: SocketAddr,
    head: String,
    body: Vec<u8>,
    cut: usize,
) -> tokio::task::JoinHandle<Vec<u8>> {
    tokio::spawn(async move {
        let mut answer = Vec::new();
        let Ok(mut stream) = TcpStream::connect(addr).await else {
            return answer;
        };
        if stream.write_all(head.as_bytes()).await.is_err()
            || stream.write_all(&body[..cut]).await.is_err()
        {
            return answer;
        }
        let _ =
            tokio::time::timeout(Duration::from_secs(30), stream.read_to_end(&mut answer)).await;
        answer
    })
}

/// The status and JSON body of a raw answer, if a whole one arrived.
fn told(answer: &[u8]) -> Option<(u16, Value)> {
    let text = String::from_utf8_lossy(answer);
    let (head, body) = text.split_once("\r\n\r\n")?;
    let status = head.split(' ').nth(1)?.parse().ok()?;
    let length: usize = head
        .lines()
        .find_map(|l| {
            l.to_ascii_lowercase()
                .strip_prefix("content-length:")
                .map(|v| v.trim().to_owned())
        })?
        .parse()
        .ok()?;
    (body.len() >= length).then(|| {
        (
            status,
            serde_json::from_str(&body[..length]).unwrap_or(Value::Null),
        )
    })
}

fn post_head(path: &str, length: usize) -> String {
    format!(
        "POST {path} HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: {length}\r\n\r\n"
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn kill_9_at_random_points_loses_nothing_told_and_serves_what_the_disk_says() {
    let mut rng = StdRng::seed_from_u64(16);
    let dir = seeded_dir();
    let jobs_dir = dir.path().join("jobs");
    let mut server = Server::start(dir.path(), &Start::default()).await;
    let mut uploaded: Vec<String> = Vec::new();
    let mut admitted: Vec<String> = Vec::new();
    let mut active = base_id();
    let mut outcomes = [0usize; 2];
    for round in 0..ROUNDS {
        let mut activation_target = None;
        let mut upload_id = None;
        let task = match round % 3 {
            0 => {
                let id = format!("crash-{round}");
                let bytes = variant_bytes(&id);
                // a cut inside the body, or all of it and a wait into verification and rename
                let cut = if rng.random_bool(0.5) {
                    rng.random_range(0..bytes.len())
                } else {
                    bytes.len()
                };
                upload_id = Some(id);
                fire(
                    server.addr,
                    post_head("/snapshots", bytes.len()),
                    bytes,
                    cut,
                )
            }
            1 => {
                let body = serde_json::to_vec(&json!({ "generations": 2, "seed": round })).unwrap();
                let n = body.len();
                fire(server.addr, post_head("/evolve", n), body, n)
            }
            _ => {
                let listed = server.listed().await;
                let target = listed
                    .iter()
                    .find(|id| **id != active)
                    .cloned()
                    .unwrap_or_else(|| active.clone());
                activation_target = Some(target.clone());
                fire(
                    server.addr,
                    post_head(&format!("/snapshots/{target}/activate"), 0),
                    Vec::new(),
                    0,
                )
            }
        };
        let wait = rng.random_range(0..60u64);
        tokio::time::sleep(Duration::from_millis(wait)).await;
        server.kill9().await;
        let answer = task.await.unwrap_or_default();
        let told = told(&answer);
        outcomes[usize::from(told.is_some())] += 1;

        server = Server::start(dir.path(), &Start::default()).await;
        let logs = server.logs();
        assert!(
            !logs.contains("snapshot file skipped"),
            "round {round}: {logs}"
        );
        assert!(
            temp_files(dir.path()).is_empty(),
            "round {round}: {:?}",
            temp_files(dir.path())
        );
        assert!(temp_files(&jobs_dir).is_empty(), "round {round}");
        let listed = server.listed().await;
        if let (Some(id), Some((status, body))) = (&upload_id, &told) {
            assert!(
                matches!(status, 200 | 201),
                "round {round}: {status} {body}"
            );
            uploaded.push(id.clone());
        }
        if round % 3 == 1
            && let Some((status, body)) = &told
        {
            assert_eq!(*status, 202, "round {round}: {body}");
            admitted.push(body["id"].as_str().unwrap().to_owned());
        }
        for id in &uploaded {
            assert!(
                listed.contains(id),
                "round {round}: upload {id} was answered 201 and is gone"
            );
        }
        for id in &admitted {
            let (status, job) = server.get(&format!("/jobs/{id}")).await;
            assert_eq!(
                status, 200,
                "round {round}: job {id} was answered 202 and is gone"
            );
            assert_ne!(job["state"], "queued", "round {round}: {job}");
            assert_ne!(job["state"], "running", "round {round}: {job}");
        }
        let serving = server.serving().await.expect("a snapshot is served");
        let pointer =
            std::fs::read_to_string(dir.path().join(evomotion::snapshot::store::ACTIVE_FILE))
                .unwrap();
        assert_eq!(
            serving,
            pointer.trim(),
            "round {round}: served and remembered agree"
        );
        if let Some(target) = activation_target {
            match &told {
                Some((200, _)) => assert_eq!(serving, target, "round {round}: told 200"),
                Some((status, body)) => panic!("round {round}: activation {status} {body}"),
                None => assert!(serving == target || serving == active, "round {round}"),
            }
        }
        active = serving;
    }
    server.kill9().await;
    eprintln!(
        "kill -9 rounds: {ROUNDS}, killed before an answer: {}, after: {}",
        outcomes[0], outcomes[1]
    );
}
