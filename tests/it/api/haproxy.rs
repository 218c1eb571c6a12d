//! The shipped `deploy/haproxy/haproxy.cfg` in front of a real fleet: three `evomotion serve`
//! processes on one throwaway PostgreSQL store (the `fleet` harness: `fleet::pg`,
//! `fleet::replica_in`). No `/generate` request through HAProxy fails while one replica is
//! restarted (SIGTERM, drained, stopped, started again on its port, back in the fleet).
//!
//! HAProxy is Debian's `haproxy` package (`scripts/test.sh` installs it); where its binary is
//! absent the test prints why and passes without running. The config is the very file shipped,
//! its addresses given through the environment variables it reads.

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use rustix::process::Signal;
use serde_json::{Value, json};
use tempfile::TempDir;
use tokio::io::{AsyncBufReadExt, BufReader};

use crate::api::process::ServeProcess;
use crate::api::shutdown::shipped_target;
use crate::fleet::pg::Postgres;
use crate::fleet::{import_dir, replica_in};

/// Each replica drains for this long after SIGTERM (the value docs/DEPLOY.md gives).
const DRAIN_SECS: &str = "3";
/// Clients sending `/generate` through HAProxy at once.
const CLIENTS: usize = 4;
/// How long the load runs at least.
const LOAD: Duration = Duration::from_secs(10);

/// `haproxy` on the `PATH`, or in `/usr/sbin` (where Debian puts it, often off a user's `PATH`).
pub fn haproxy_binary() -> Option<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .chain([PathBuf::from("/usr/sbin")])
        .map(|dir| dir.join("haproxy"))
        .find(|candidate| candidate.is_file())
}

/// A loopback address nobody listens on now (bound, read, released).
pub fn free_addr() -> String {
    let listener = TcpListener::bind("127.0.0.1:0").expect("bind port 0");
    listener.local_addr().expect("local addr").to_string()
}

/// A fleet replica on `pg` at `addr`, draining as docs/DEPLOY.md says.
async fn start_replica(pg: &Postgres, dir: TempDir, addr: &str) -> ServeProcess {
    replica_in(
        pg,
        dir,
        addr,
        &["--drain-secs", DRAIN_SECS, "--shutdown-grace-secs", "5"],
    )
    .await
}

/// HAProxy's view of one server (`status` column of the stats CSV: `UP`, `DOWN`, `UP 1/2`, ...).
async fn server_status(client: &reqwest::Client, stats: &str, server: &str) -> Option<String> {
    let csv = client
        .get(format!("http://{stats}/stats;csv"))
        .send()
        .await
        .ok()?
        .text()
        .await
        .ok()?;
    let header: Vec<&str> = csv
        .lines()
        .next()?
        .trim_start_matches("# ")
        .split(',')
        .collect();
    let column = header.iter().position(|c| *c == "status")?;
    csv.lines()
        .map(|l| l.split(',').collect::<Vec<_>>())
        .find(|row| row.first() == Some(&"evomotion") && row.get(1) == Some(&server))
        .and_then(|row| row.get(column).map(|s| (*s).to_owned()))
}

/// Polls HAProxy's stats until `server`'s status satisfies `check`, up to `deadline`.
/// The shipped `deploy/haproxy/haproxy.cfg` run by `haproxy` in the foreground, listening on `lb`
/// (stats on `stats`) in front of the three `replicas`; its stderr lines are collected in the log
/// returned. The process is killed when the child is dropped.
pub fn start_shipped_haproxy(
    haproxy: &Path,
    lb: &str,
    stats: &str,
    replicas: [&str; 3],
) -> (tokio::process::Child, Arc<std::sync::Mutex<Vec<String>>>) {
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/haproxy/haproxy.cfg");
    let mut proxy = tokio::process::Command::new(haproxy)
        .arg("-db")
        .arg("-f")
        .arg(&config)
        .env("EVOMOTION_LB_ADDR", lb)
        .env("EVOMOTION_LB_STATS_ADDR", stats)
        .env("EVOMOTION_REPLICA_1", replicas[0])
        .env("EVOMOTION_REPLICA_2", replicas[1])
        .env("EVOMOTION_REPLICA_3", replicas[2])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .kill_on_drop(true)
        .spawn()
        .expect("start haproxy");
    let proxy_log = Arc::new(std::sync::Mutex::new(Vec::<String>::new()));
    let sink = Arc::clone(&proxy_log);
    let stderr = proxy.stderr.take().expect("piped stderr");
    tokio::spawn(async move {
        let mut lines = BufReader::new(stderr).lines();
        while let Ok(Some(line)) = lines.next_line().await {
            sink.lock().unwrap().push(line);
        }
    });
    (proxy, proxy_log)
}

pub async fn wait_for_status(
    client: &reqwest::Client,
    stats: &str,
    server: &str,
    deadline: Duration,
    check: impl Fn(&str) -> bool,
) {
    let wait = async {
        loop {
            if server_status(client, stats, server)
                .await
                .is_some_and(|s| check(&s))
            {
                return;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    };
    let last = tokio::time::timeout(deadline, wait).await;
    assert!(
        last.is_ok(),
        "HAProxy did not report {server} as expected within {deadline:?}; last status {:?}",
        server_status(client, stats, server).await
    );
}

/// `http_requests_total` of `POST /generate` answered 200 by one replica (its `/metrics`).
async fn generate_count(server: &ServeProcess) -> u64 {
    let text = server
        .client
        .get(server.url("/metrics"))
        .send()
        .await
        .expect("GET /metrics")
        .text()
        .await
        .expect("metrics text");
    text.lines()
        .filter(|l| {
            l.starts_with("http_requests_total{")
                && l.contains("route=\"/generate\"")
                && l.contains("method=\"POST\"")
                && l.contains("status=\"200\"")
        })
        .filter_map(|l| l.rsplit(' ').next()?.parse::<f64>().ok())
        .map(|v| v as u64)
        .sum()
}

/// What the load saw.
#[derive(Default)]
struct Tally {
    ok: AtomicU64,
    failed: AtomicU64,
    failures: std::sync::Mutex<Vec<String>>,
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn no_generate_request_through_haproxy_fails_while_a_replica_restarts() {
    let Some(haproxy) = haproxy_binary() else {
        eprintln!(
            "skipped: no haproxy binary on PATH or in /usr/sbin (scripts/test.sh installs \
             Debian's haproxy package)"
        );
        return;
    };

    let pg = Postgres::start();
    let addrs: Vec<String> = (0..3).map(|_| free_addr()).collect();
    let (r1, r2, r3) = tokio::join!(
        start_replica(&pg, import_dir(), &addrs[0]),
        start_replica(&pg, import_dir(), &addrs[1]),
        start_replica(&pg, import_dir(), &addrs[2]),
    );
    let mut replicas = vec![r1, r2, r3];
    for r in &replicas {
        let ready: Value = r
            .client
            .get(r.url("/readyz"))
            .send()
            .await
            .expect("readyz")
            .json()
            .await
            .expect("readyz body");
        assert_eq!(ready["store"]["backend"], "postgres", "{ready}");
        assert_eq!(ready["snapshot"]["id"], "default", "{ready}");
    }
    let lb = free_addr();
    let stats = free_addr();
    let (mut proxy, proxy_log) =
        start_shipped_haproxy(&haproxy, &lb, &stats, [&addrs[0], &addrs[1], &addrs[2]]);

    let client = reqwest::Client::builder()
        .no_proxy()
        .timeout(Duration::from_secs(30))
        .build()
        .expect("client");
    for server in ["replica1", "replica2", "replica3"] {
        wait_for_status(&client, &stats, server, Duration::from_secs(30), |s| {
            s == "UP"
        })
        .await;
    }

    // the load: CLIENTS connections sending /generate through HAProxy until told to stop; every
    // answer must be the 200 the same request gets from any replica (one store, one active
    // snapshot, deterministic)
    let body = json!({ "target": shipped_target(), "rate_hz": 20.0 });
    let reference: Value = client
        .post(format!("http://{lb}/generate"))
        .json(&body)
        .send()
        .await
        .expect("first request through HAProxy")
        .json()
        .await
        .expect("a motion");
    assert!(
        reference["points"].as_array().is_some_and(|p| p.len() > 2),
        "{reference:#}"
    );
    let stop = Arc::new(AtomicBool::new(false));
    let tally = Arc::new(Tally::default());
    let load: Vec<_> = (0..CLIENTS)
        .map(|_| {
            let (client, stop, tally) = (client.clone(), Arc::clone(&stop), Arc::clone(&tally));
            let (url, body, reference) = (
                format!("http://{lb}/generate"),
                body.clone(),
                reference.clone(),
            );
            tokio::spawn(async move {
                while !stop.load(Ordering::Relaxed) {
                    let outcome = match client.post(&url).json(&body).send().await {
                        Ok(response) if response.status() == 200 => {
                            match response.json::<Value>().await {
                                Ok(answer) if answer == reference => Ok(()),
                                Ok(answer) => Err(format!("another answer: {answer}")),
                                Err(e) => Err(format!("body: {e}")),
                            }
                        }
                        Ok(response) => {
                            let status = response.status();
                            Err(format!(
                                "{status}: {}",
                                response.text().await.unwrap_or_default()
                            ))
                        }
                        Err(e) => Err(format!("request: {e:?}")),
                    };
                    match outcome {
                        Ok(()) => tally.ok.fetch_add(1, Ordering::Relaxed),
                        Err(e) => {
                            tally.failures.lock().unwrap().push(e);
                            tally.failed.fetch_add(1, Ordering::Relaxed)
                        }
                    };
                }
            })
        })
        .collect();
    let started = Instant::now();

    // let the load reach all three, then restart replica 2 under it
    tokio::time::sleep(Duration::from_secs(2)).await;
    let mut restarted = replicas.remove(1);
    let served_before = generate_count(&restarted).await;
    restarted.signal(Signal::TERM);
    wait_for_status(&client, &stats, "replica2", Duration::from_secs(20), |s| {
        s.starts_with("DOWN")
    })
    .await;
    let status = restarted.wait_exit(Duration::from_secs(30)).await;
    let logs = restarted.logs();
    assert!(status.success(), "exit status {status:?}; log:\n{logs}");
    assert!(logs.contains("draining"), "the replica drained:\n{logs}");
    let ServeProcess { dir, .. } = restarted;
    let restarted = start_replica(&pg, dir, &addrs[1]).await;
    wait_for_status(&client, &stats, "replica2", Duration::from_secs(30), |s| {
        s == "UP"
    })
    .await;
    let rejoined: Value = restarted
        .client
        .get(restarted.url("/readyz"))
        .send()
        .await
        .expect("readyz")
        .json()
        .await
        .expect("readyz body");
    assert_eq!(rejoined["store"]["healthy"], true, "{rejoined}");
    assert_eq!(
        rejoined["snapshot"]["id"], "default",
        "back on the fleet's snapshot"
    );

    // the load goes on until LOAD has passed and the restarted replica has answered through HAProxy
    let back = async {
        loop {
            if started.elapsed() >= LOAD && generate_count(&restarted).await > 0 {
                return;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    };
    let served_again = tokio::time::timeout(Duration::from_secs(60), back).await;
    stop.store(true, Ordering::Relaxed);
    for task in load {
        task.await.expect("load task");
    }
    assert!(
        served_again.is_ok(),
        "HAProxy sent no request to the restarted replica within 60 s"
    );

    let ok = tally.ok.load(Ordering::Relaxed);
    let failed = tally.failed.load(Ordering::Relaxed);
    let failures = tally.failures.lock().unwrap().clone();
    assert_eq!(
        failed,
        0,
        "{failed} of {} requests failed through HAProxy; first ones: {:#?}\nHAProxy log:\n{}",
        ok + failed,
        &failures[..failures.len().min(5)],
        proxy_log.lock().unwrap().join("\n")
    );
    assert!(
        served_before > 0,
        "the replica that was restarted served before"
    );
    for replica in &replicas {
        assert!(
            generate_count(replica).await > 0,
            "every replica took part of the load"
        );
    }
    eprintln!(
        "through HAProxy: {ok} /generate answers, 0 failed, in {:.1} s",
        started.elapsed().as_secs_f64()
    );
    assert!(
        proxy.try_wait().expect("haproxy status").is_none(),
        "HAProxy still runs"
    );
}
