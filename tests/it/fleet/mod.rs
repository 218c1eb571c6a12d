//! A fleet: real `evomotion serve` processes (`CARGO_BIN_EXE_evomotion`) on loopback over
//! one throwaway PostgreSQL cluster (see `pg.rs`).
//!
//! Loads are bounded: the 30 s of `/generate` while activations alternate every 0.5 s, a
//! few seconds around a PostgreSQL restart. `api::haproxy` puts three replicas of this harness
//! behind the shipped HAProxy config.

pub mod pg;

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde_json::{Value, json};
use tempfile::TempDir;

use crate::api::process::{ServeProcess, spawn_serve_with};
use evomotion::snapshot::Snapshot;
use pg::Postgres;

/// Lease used by the tests (`--job-lease-secs`), seconds.
const LEASE_SECS: f64 = 3.0;

/// The admin token every test replica gets (a fleet refuses to start without one): the client of
/// [`replica_in`]'s process sends it on every request.
pub const FLEET_TOKEN: &str = "fleet-test-admin-token-0123456789";

/// A client that sends `Authorization: Bearer` [`FLEET_TOKEN`] on every request.
fn token_client() -> reqwest::Client {
    let mut headers = reqwest::header::HeaderMap::new();
    headers.insert(
        reqwest::header::AUTHORIZATION,
        reqwest::header::HeaderValue::from_str(&format!("Bearer {FLEET_TOKEN}")).expect("header"),
    );
    reqwest::Client::builder()
        .no_proxy()
        .default_headers(headers)
        .build()
        .expect("client")
}

/// [`spawn_serve_with`] with [`FLEET_TOKEN`] set, its client sending it.
async fn spawn_replica(
    dir: TempDir,
    addr: &str,
    args: &[&str],
    envs: &[(&str, &std::ffi::OsStr)],
) -> ServeProcess {
    let mut envs = envs.to_vec();
    envs.push((
        evomotion::config::AdminToken::ENV,
        std::ffi::OsStr::new(FLEET_TOKEN),
    ));
    let mut process = spawn_serve_with(dir, addr, args, &envs).await;
    process.client = token_client();
    process
}

fn shipped(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("db_snapshots")
        .join(name)
}

/// A temp dir with copies of the shipped snapshots (the import source of a replica).
pub fn import_dir() -> TempDir {
    let dir = tempfile::tempdir().expect("temp dir");
    for entry in std::fs::read_dir(shipped("")).expect("db_snapshots") {
        let path = entry.expect("entry").path();
        if path.extension().is_some_and(|e| e == "json") {
            std::fs::copy(&path, dir.path().join(path.file_name().unwrap())).expect("copy");
        }
    }
    dir
}

async fn replica(pg: &Postgres, extra: &[&str]) -> ServeProcess {
    replica_in(pg, import_dir(), "127.0.0.1:0", extra).await
}

/// A replica on `pg` at `addr`, importing from `dir` (a restart passes its old process's `dir`
/// and address), with the test lease and the flags `extra`.
pub async fn replica_in(pg: &Postgres, dir: TempDir, addr: &str, extra: &[&str]) -> ServeProcess {
    let lease = LEASE_SECS.to_string();
    let mut args = vec![
        "--store",
        pg.url.as_str(),
        "--job-lease-secs",
        lease.as_str(),
    ];
    args.extend_from_slice(extra);
    // its scratch directory inside `dir`, so a replica killed with SIGKILL (as every one is when
    // its test ends) leaves nothing in the machine's temp dir
    let tmp = dir.path().join("tmp");
    std::fs::create_dir_all(&tmp).expect("the replica's TMPDIR");
    spawn_replica(dir, addr, &args, &[("TMPDIR", tmp.as_os_str())]).await
}

async fn three(pg: &Postgres) -> [ServeProcess; 3] {
    let (a, b, c) = tokio::join!(replica(pg, &[]), replica(pg, &[]), replica(pg, &[]));
    [a, b, c]
}

async fn get(r: &ServeProcess, path: &str) -> (u16, Value) {
    let response = r.client.get(r.url(path)).send().await.expect("GET");
    let status = response.status().as_u16();
    (status, response.json().await.unwrap_or(Value::Null))
}

async fn post(r: &ServeProcess, path: &str, body: &Value) -> (u16, Value) {
    let response = r
        .client
        .post(r.url(path))
        .json(body)
        .send()
        .await
        .expect("POST");
    let status = response.status().as_u16();
    (status, response.json().await.unwrap_or(Value::Null))
}

async fn activate(r: &ServeProcess, id: &str) -> (u16, Value) {
    post(r, &format!("/snapshots/{id}/activate"), &json!({})).await
}

async fn upload(r: &ServeProcess, bytes: Vec<u8>) -> u16 {
    r.client
        .post(r.url("/snapshots"))
        .header("content-type", "application/json")
        .body(bytes)
        .send()
        .await
        .expect("upload")
        .status()
        .as_u16()
}

fn generate_body() -> Value {
    json!({ "target": [0.3, -0.2, 0.1], "duration": 1.0 })
}

/// Copies of clustered_type2 under the ids `fleet-00`, `fleet-01`, …: distinct snapshots whose
/// order of activation a test can follow.
fn numbered(n: usize) -> Vec<(String, Vec<u8>)> {
    let base = Snapshot::load(&shipped("clustered_type2.json")).expect("shipped snapshot");
    (0..n)
        .map(|i| {
            let id = format!("fleet-{i:02}");
            let s = base
                .derive(
                    Some(id.clone()),
                    format!("fleet test copy {i}"),
                    base.database().clone(),
                    None,
                )
                .expect("derive");
            (id, s.to_json_bytes())
        })
        .collect()
}

/// Polls `GET path` on `r` until `check` holds or `deadline` passes; returns whether it held.
async fn eventually(
    r: &ServeProcess,
    path: &str,
    deadline: Duration,
    check: impl Fn(&Value) -> bool,
) -> Option<Value> {
    let end = Instant::now() + deadline;
    while Instant::now() < end {
        if let Ok(response) = r.client.get(r.url(path)).send().await
            && let Ok(body) = response.json::<Value>().await
            && check(&body)
        {
            return Some(body);
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    None
}

/// Sequential `/generate` clients on each replica until `stop`: per client, the snapshot ids
/// answered in order, and the failures.
fn load(
    replicas: &[&ServeProcess],
    per_replica: usize,
    stop: Arc<AtomicBool>,
) -> Vec<tokio::task::JoinHandle<(Vec<String>, Vec<String>)>> {
    let mut tasks = Vec::new();
    for r in replicas {
        for _ in 0..per_replica {
            let client = r.client.clone();
            let url = r.url("/generate");
            let stop = Arc::clone(&stop);
            tasks.push(tokio::spawn(async move {
                let mut ids = Vec::new();
                let mut failures = Vec::new();
                while !stop.load(Ordering::SeqCst) {
                    match client.post(&url).json(&generate_body()).send().await {
                        Ok(response) if response.status() == 200 => {
                            let body: Value = response.json().await.unwrap_or(Value::Null);
                            match body["snapshot"]["id"].as_str() {
                                Some(id) => ids.push(id.to_owned()),
                                None => failures.push(format!("no snapshot.id in {body}")),
                            }
                        }
                        Ok(response) => failures.push(format!(
                            "{}: {}",
                            response.status(),
                            response.text().await.unwrap_or_default()
                        )),
                        Err(e) => failures.push(e.to_string()),
                    }
                }
                (ids, failures)
            }));
        }
    }
    tasks
}

/// Reads `GET /jobs/{id}/events` on `r` until its `state` event; returns that event's record.
async fn events_until_state(r: &ServeProcess, id: &str, deadline: Duration) -> Value {
    let read = async {
        let mut response = r
            .client
            .get(r.url(&format!("/jobs/{id}/events")))
            .send()
            .await
            .expect("events request");
        assert_eq!(response.status(), 200);
        let mut text = String::new();
        loop {
            let chunk = response
                .chunk()
                .await
                .expect("event chunk")
                .expect("the stream ends only after the state event");
            text.push_str(&String::from_utf8_lossy(&chunk));
            if let Some(at) = text.find("event: state\ndata: ") {
                let rest = &text[at + "event: state\ndata: ".len()..];
                if let Some(end) = rest.find('\n') {
                    return serde_json::from_str::<Value>(&rest[..end]).expect("state record");
                }
            }
        }
    };
    tokio::time::timeout(deadline, read)
        .await
        .expect("the state event within the deadline")
}

async fn replica_name(r: &ServeProcess) -> String {
    let (_, ready) = get(r, "/readyz").await;
    ready["store"]["replica"]
        .as_str()
        .expect("a fleet replica names itself in /readyz")
        .to_owned()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn three_replicas_follow_one_activation_log_under_load_and_run_a_job_once() {
    let pg = Postgres::start();
    let [a, b, c] = three(&pg).await;
    // started together on an empty store: one migration, one import, `default` active everywhere
    for r in [&a, &b, &c] {
        let (status, ready) = get(r, "/readyz").await;
        assert_eq!(status, 200, "{ready}");
        assert_eq!(ready["status"], "ready");
        assert_eq!(ready["snapshot"]["id"], "default");
        assert_eq!(ready["store"]["healthy"], true);
        let (_, list) = get(r, "/snapshots").await;
        assert_eq!(
            list["snapshots"].as_array().map(Vec::len),
            Some(6),
            "{list}"
        );
    }

    // 61 distinct snapshots uploaded through A (the first to check the 1 s, then 60 activations
    // every 0.5 s: the 30 s of load); B and C see them
    let copies = numbered(61);
    for (_, bytes) in &copies {
        assert_eq!(upload(&a, bytes.clone()).await, 201);
    }
    assert_eq!(upload(&b, copies[0].1.clone()).await, 200, "the same again");
    for r in [&b, &c] {
        eventually(r, "/snapshots/fleet-60", Duration::from_secs(20), |v| {
            v["id"] == "fleet-60"
        })
        .await
        .expect("an upload through A reaches B and C");
    }

    // an activation on A is served by B and C within 1 s
    let (status, body) = activate(&a, "fleet-00").await;
    assert_eq!(status, 200, "{body}");
    let activated = Instant::now();
    for r in [&b, &c] {
        let left = Duration::from_secs(1).saturating_sub(activated.elapsed());
        eventually(r, "/readyz", left, |v| v["snapshot"]["id"] == "fleet-00")
            .await
            .expect("B and C serve the activation within 1 s");
    }

    // 30 s of load over the three while activations alternate A, B, C every 0.5 s
    let stop = Arc::new(AtomicBool::new(false));
    let tasks = load(&[&a, &b, &c], 2, Arc::clone(&stop));
    let order: Vec<&str> = copies.iter().map(|(id, _)| id.as_str()).collect();
    for (i, id) in order.iter().enumerate().skip(1) {
        tokio::time::sleep(Duration::from_millis(500)).await;
        let via = [&a, &b, &c][i % 3];
        let (status, body) = activate(via, id).await;
        assert_eq!(status, 200, "activating {id}: {body}");
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    stop.store(true, Ordering::SeqCst);
    let mut answers = 0;
    for task in tasks {
        let (ids, failures) = task.await.expect("load task");
        assert!(failures.is_empty(), "failed requests: {failures:?}");
        let positions: Vec<usize> = ids
            .iter()
            .map(|id| {
                order
                    .iter()
                    .position(|o| o == id)
                    .unwrap_or_else(|| panic!("answered from {id}, never activated"))
            })
            .collect();
        assert!(
            positions.windows(2).all(|w| w[0] <= w[1]),
            "a replica went back in activation order: {ids:?}"
        );
        answers += ids.len();
    }
    assert!(answers > 180, "the load ran ({answers} answers)");
    for r in [&a, &b, &c] {
        eventually(r, "/readyz", Duration::from_secs(2), |v| {
            v["snapshot"]["id"] == "fleet-60"
        })
        .await
        .expect("every replica ends on the last activation");
    }

    // the activation log, the same from every replica: newest first, with each snapshot's
    // checksum and the replica that activated it (A, B, C in turn)
    let names = [
        replica_name(&a).await,
        replica_name(&b).await,
        replica_name(&c).await,
    ];
    let checksums: std::collections::HashMap<String, String> = copies
        .iter()
        .map(|(id, bytes)| {
            let s = Snapshot::from_json_bytes(bytes).expect("copy verifies");
            (id.clone(), s.checksum().to_owned())
        })
        .collect();
    let n = order.len();
    let mut logs = Vec::new();
    for r in [&a, &b, &c] {
        let (status, history) = get(r, &format!("/snapshots/active/history?limit={n}")).await;
        assert_eq!(status, 200, "{history}");
        assert_eq!(history["store"], "postgres");
        logs.push(history["activations"].clone());
    }
    assert!(logs.iter().all(|l| *l == logs[0]), "one log for the fleet");
    let log = logs[0].as_array().expect("activations");
    assert_eq!(log.len(), n);
    for (k, entry) in log.iter().enumerate() {
        let i = n - 1 - k;
        let id = order[i];
        assert_eq!(entry["snapshot_id"], id, "{entry}");
        assert_eq!(entry["checksum"], checksums[id].as_str(), "{entry}");
        assert_eq!(entry["activated_by"], names[i % 3].as_str(), "{entry}");
        evomotion::snapshot::format::check_rfc3339_utc(entry["activated_at"].as_str().unwrap())
            .unwrap_or_else(|e| panic!("{e}"));
    }
    // what an operator watches: each replica's active snapshot and the store's health
    for (r, name) in [&a, &b, &c].iter().zip(&names) {
        let metrics = r
            .client
            .get(r.url("/metrics"))
            .send()
            .await
            .expect("metrics")
            .text()
            .await
            .expect("text");
        let (last, before) = (order[n - 1], order[n - 2]);
        for line in [
            "evomotion_store_up{backend=\"postgres\"} 1".to_owned(),
            format!("evomotion_replica_active_snapshot{{replica=\"{name}\",id=\"{last}\"}} 1"),
            format!("evomotion_replica_active_snapshot{{replica=\"{name}\",id=\"{before}\"}} 0"),
        ] {
            assert!(metrics.lines().any(|l| l == line), "{line} in\n{metrics}");
        }
    }
    let (status, problem) = get(&b, "/snapshots/active/history?limit=0").await;
    assert_eq!(status, 400, "{problem}");
    assert_eq!(problem["parameter"], "limit");

    // a job posted to A is seen from B and C and run exactly once, with the operator it asked
    let (status, job) = post(
        &a,
        "/evolve",
        &json!({ "structure": "type2", "generations": 1, "tolerance": 0.0, "seed": 3,
                 "operator": "polish" }),
    )
    .await;
    assert_eq!(status, 202, "{job}");
    let id = job["id"].as_str().expect("job id").to_owned();
    for r in [&b, &c] {
        let (status, seen) = get(r, &format!("/jobs/{id}")).await;
        assert_eq!(status, 200, "{seen}");
        assert_eq!(seen["id"], id.as_str());
        let (_, list) = get(r, "/jobs").await;
        assert!(
            list["jobs"]
                .as_array()
                .is_some_and(|j| j.iter().any(|j| j["id"] == id.as_str())),
            "{list}"
        );
    }
    // followed from B as server-sent events (the one event loop of both stores)
    let streamed = events_until_state(&b, &id, Duration::from_secs(120)).await;
    let done = eventually(&c, &format!("/jobs/{id}"), Duration::from_secs(120), |v| {
        v["state"] == "succeeded" || v["state"] == "failed"
    })
    .await
    .expect("the job ends");
    assert_eq!(done["state"], "succeeded", "{done}");
    assert_eq!(done["request"]["operator"], "polish", "{done}");
    // the polish operator's own band, 3 mm times the length scale (1 on the default robot)
    assert_eq!(done["request"]["max_path_deviation_mm"], 3.0, "{done}");
    assert_eq!(streamed["state"], "succeeded", "{streamed}");
    assert_eq!(streamed["snapshot_id"], done["snapshot_id"]);
    let owner = done["owner"].as_str().expect("owner");
    assert!(names.iter().any(|n| n == owner), "{owner} not in {names:?}");
    let started = [&a, &b, &c]
        .iter()
        .filter(|r| {
            r.logs().lines().any(|l| {
                l.contains("evolve job started") && l.contains(&id) && l.contains("polish")
            })
        })
        .count();
    assert_eq!(started, 1, "exactly one replica ran the job");
    let evolved = done["snapshot_id"].as_str().expect("snapshot id");
    for r in [&a, &b, &c] {
        eventually(
            r,
            &format!("/snapshots/{evolved}"),
            Duration::from_secs(5),
            |v| v["id"] == evolved,
        )
        .await
        .expect("the evolved snapshot is in every replica's listing");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_killed_replica_s_job_is_interrupted_within_the_lease_and_the_others_keep_serving() {
    let pg = Postgres::start();
    let replicas = three(&pg).await;
    let names = [
        replica_name(&replicas[0]).await,
        replica_name(&replicas[1]).await,
        replica_name(&replicas[2]).await,
    ];
    let (status, job) = post(
        &replicas[0],
        "/evolve",
        &json!({ "generations": 1000, "tolerance": 0.0 }),
    )
    .await;
    assert_eq!(status, 202, "{job}");
    let id = job["id"].as_str().expect("job id").to_owned();
    let running = eventually(
        &replicas[1],
        &format!("/jobs/{id}"),
        Duration::from_secs(20),
        |v| v["state"] == "running",
    )
    .await
    .expect("a replica claims the job");
    let owner = running["owner"].as_str().expect("owner");
    let victim = names
        .iter()
        .position(|n| n == owner)
        .expect("a known owner");
    let [a, b, c] = replicas;
    let mut all = [Some(a), Some(b), Some(c)];
    let mut killed = all[victim].take().expect("victim");
    let others: Vec<ServeProcess> = all.into_iter().flatten().collect();

    let stop = Arc::new(AtomicBool::new(false));
    let tasks = load(&[&others[0], &others[1]], 1, Arc::clone(&stop));
    killed.signal(rustix::process::Signal::KILL);
    let killed_at = Instant::now();
    killed.wait_exit(Duration::from_secs(10)).await;
    // the lease, plus one reaper tick (a third of it) and the poll
    let within = Duration::from_secs_f64(LEASE_SECS * 4.0 / 3.0 + 1.0);
    let interrupted = eventually(&others[0], &format!("/jobs/{id}"), within, |v| {
        v["state"] == "interrupted"
    })
    .await
    .unwrap_or_else(|| panic!("not interrupted within {within:?} of the kill"));
    assert!(killed_at.elapsed() <= within + Duration::from_millis(500));
    assert!(
        interrupted["error"]
            .as_str()
            .is_some_and(|e| e.contains("lease")),
        "{interrupted}"
    );
    let (_, seen) = get(&others[1], &format!("/jobs/{id}")).await;
    assert_eq!(seen["state"], "interrupted", "the same record everywhere");
    stop.store(true, Ordering::SeqCst);
    for task in tasks {
        let (ids, failures) = task.await.expect("load task");
        assert!(failures.is_empty(), "failed requests: {failures:?}");
        assert!(!ids.is_empty());
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_postgres_restart_under_load_fails_no_generate_and_admin_routes_recover() {
    let pg = Postgres::start();
    let human = Snapshot::load(&shipped("human.json"))
        .expect("shipped")
        .id()
        .to_string();
    let [a, b, c] = three(&pg).await;
    let stop = Arc::new(AtomicBool::new(false));
    let tasks = load(&[&a, &b, &c], 1, Arc::clone(&stop));
    tokio::time::sleep(Duration::from_millis(500)).await;

    pg.stop_server();
    for r in [&a, &b, &c] {
        eventually(r, "/readyz", Duration::from_secs(10), |v| {
            v["status"] == "degraded"
        })
        .await
        .expect("readyz says degraded while the database is down");
    }
    let response = b
        .client
        .post(b.url(&format!("/snapshots/{human}/activate")))
        .send()
        .await
        .expect("activate");
    assert_eq!(response.status(), 503);
    assert!(response.headers().contains_key("retry-after"));
    assert_eq!(
        response.headers()["content-type"],
        "application/problem+json"
    );
    let problem: Value = response.json().await.expect("problem");
    assert_eq!(problem["type"], "urn:evomotion:problem:store-unavailable");
    let (status, _) = get(&c, "/jobs").await;
    assert_eq!(status, 503);
    let metrics = c
        .client
        .get(c.url("/metrics"))
        .send()
        .await
        .expect("metrics")
        .text()
        .await
        .expect("text");
    assert!(
        metrics.contains("evomotion_store_up{backend=\"postgres\"} 0"),
        "{metrics}"
    );

    pg.start_server();
    let end = Instant::now() + Duration::from_secs(30);
    loop {
        let (status, body) = activate(&b, &human).await;
        if status == 200 {
            break;
        }
        assert!(
            Instant::now() < end,
            "admin routes did not recover: {status} {body}"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    for r in [&a, &b, &c] {
        eventually(r, "/readyz", Duration::from_secs(10), |v| {
            v["status"] == "ready" && v["snapshot"]["id"] == human.as_str()
        })
        .await
        .expect("every replica recovers and follows the activation");
    }
    let (status, _) = get(&a, "/jobs").await;
    assert_eq!(status, 200);
    stop.store(true, Ordering::SeqCst);
    for task in tasks {
        let (ids, failures) = task.await.expect("load task");
        assert!(failures.is_empty(), "failed requests: {failures:?}");
        assert!(ids.len() > 10, "the load ran through the restart");
    }
    let metrics = a
        .client
        .get(a.url("/metrics"))
        .send()
        .await
        .expect("metrics")
        .text()
        .await
        .expect("text");
    let name = replica_name(&a).await;
    assert!(
        metrics.contains(&format!(
            "evomotion_replica_active_snapshot{{replica=\"{name}\",id=\"{human}\"}} 1"
        )),
        "{metrics}"
    );
}

/// A replica on a PostgreSQL store made a private scratch directory
/// (`$TMPDIR/evomotion-replica-<uuid>`, its idle job records and upload temp files) and never
/// removed it, so every start left one behind. A clean stop must leave `$TMPDIR` as it found it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_postgres_replica_leaves_nothing_in_tmpdir_after_a_clean_stop() {
    let pg = Postgres::start();
    let tmp = tempfile::tempdir().expect("temp dir");
    let lease = LEASE_SECS.to_string();
    let mut r = spawn_replica(
        import_dir(),
        "127.0.0.1:0",
        &["--store", &pg.url, "--job-lease-secs", &lease],
        &[("TMPDIR", tmp.path().as_os_str())],
    )
    .await;
    let (status, ready) = get(&r, "/readyz").await;
    assert_eq!(status, 200, "{ready}");
    let listing = |dir: &Path| -> Vec<String> {
        std::fs::read_dir(dir)
            .expect("read TMPDIR")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .collect()
    };
    let during = listing(tmp.path());
    assert!(
        during.iter().any(|n| n.starts_with("evomotion-replica-")),
        "the replica works in $TMPDIR while it runs: {during:?}"
    );
    r.signal(rustix::process::Signal::TERM);
    let exit = r.wait_exit(Duration::from_secs(30)).await;
    assert!(exit.success(), "{exit:?}\n{}", r.logs());
    assert_eq!(
        listing(tmp.path()),
        Vec::<String>::new(),
        "left in $TMPDIR after a clean stop"
    );
}

fn cli(args: &[&str]) -> (bool, Value, String) {
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_evomotion"))
        .args(args)
        .env_remove("EVOMOTION_STORE")
        .output()
        .expect("run evomotion");
    (
        output.status.success(),
        serde_json::from_slice(&output.stdout).unwrap_or(Value::Null),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn push_and_pull_round_trip_byte_for_byte_and_a_clashing_id_is_refused_by_push_and_import() {
    let pg = Postgres::start();
    let file = shipped("clustered_type2.json");
    let file = file.to_str().unwrap();
    let (ok, pushed, err) = cli(&["snapshot", "push", file, "--store", &pg.url]);
    assert!(ok, "{err}");
    assert_eq!(pushed["stored"], "created");
    let id = pushed["id"].as_str().expect("id").to_owned();
    let (ok, again, _) = cli(&["snapshot", "push", file, "--store", &pg.url]);
    assert!(ok);
    assert_eq!(again["stored"], "unchanged");
    let out = tempfile::tempdir().expect("temp dir");
    let pulled = out.path().join("pulled.json");
    let (ok, _, err) = cli(&[
        "snapshot",
        "pull",
        &id,
        "--store",
        &pg.url,
        "--out",
        pulled.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert_eq!(
        std::fs::read(&pulled).unwrap(),
        std::fs::read(file).unwrap(),
        "pulled byte for byte"
    );
    let (ok, _, err) = cli(&[
        "snapshot",
        "pull",
        "nope",
        "--store",
        &pg.url,
        "--out",
        pulled.to_str().unwrap(),
    ]);
    assert!(!ok);
    assert!(err.contains("no snapshot with id `nope`"), "{err}");

    // another snapshot under the same id: push refuses it, and so does a replica's import
    let base = Snapshot::load(Path::new(file)).unwrap();
    let clash = base
        .derive(
            Some(base.id().to_string()),
            "not the stored one".into(),
            base.database().clone(),
            None,
        )
        .unwrap();
    assert_ne!(clash.checksum(), base.checksum());
    let clash_path = out.path().join("clash.json");
    clash.save_atomic(&clash_path).unwrap();
    let (ok, _, err) = cli(&[
        "snapshot",
        "push",
        clash_path.to_str().unwrap(),
        "--store",
        &pg.url,
    ]);
    assert!(!ok);
    assert!(
        err.contains(&format!("a different snapshot with id `{id}`")),
        "{err}"
    );

    let dir = import_dir();
    std::fs::copy(&clash_path, dir.path().join("clustered_type2.json")).unwrap();
    let r = replica_in(&pg, dir, "127.0.0.1:0", &[]).await;
    let (_, shown) = get(&r, &format!("/snapshots/{id}")).await;
    assert_eq!(shown["checksum"], base.checksum(), "the stored one is kept");
    assert!(
        r.logs()
            .contains("the store holds another snapshot with this id"),
        "{}",
        r.logs()
    );
    let (_, ready) = get(&r, "/readyz").await;
    assert_eq!(
        ready["snapshot"]["id"], "default",
        "default activated on an empty log"
    );
    let (ok, _, err) = cli(&["snapshot", "push", file, "--store", "/some/dir"]);
    assert!(!ok);
    assert!(err.contains("must be a postgres:// URL"), "{err}");
}
