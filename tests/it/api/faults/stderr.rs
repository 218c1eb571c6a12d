//! A server whose stderr cannot be written (`2>/dev/full`, as a full log disk
//! is) starts, answers and stops cleanly; the log lines it could not write are counted on
//! `/metrics`, and a refused start still exits with its own status (1), not a panic's 101.

use std::path::Path;
use std::time::Duration;

use super::harness::{Server, Start, seeded_dir};
use crate::api::helpers::base_id;

const DROPPED: &str = "evomotion_log_lines_dropped_total";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_stderr_on_dev_full_the_server_starts_answers_and_counts_the_lost_lines() {
    if !Path::new("/dev/full").exists() {
        eprintln!("skipped: no /dev/full");
        return;
    }
    let dir = seeded_dir();
    let start = Start {
        stderr: Some("/dev/full".into()),
        ..Default::default()
    };
    let mut server = Server::start(dir.path(), &start).await;
    assert_eq!(server.serving().await.as_deref(), Some(base_id().as_str()));
    let dropped_at_start = server.metric(DROPPED).await;
    assert!(
        dropped_at_start >= 2.0,
        "the start-up lines (config, listening) were dropped and counted: {dropped_at_start}"
    );
    // a request that logs (a 404 is answered and counted; an activation logs at INFO)
    let (status, _, body) = server
        .post(&format!("/snapshots/{}/activate", base_id()), Vec::new())
        .await;
    assert_eq!(status, 200, "{body}");
    let (status, body) = server.get("/snapshots/nope").await;
    assert_eq!(status, 404, "{body}");
    assert!(server.metric(DROPPED).await > dropped_at_start);
    // SIGTERM: a clean stop, whose last lines are lost as well
    let pid = rustix::process::Pid::from_raw(server.pid).expect("pid");
    rustix::process::kill_process(pid, rustix::process::Signal::TERM).expect("signal");
    let status = tokio::time::timeout(Duration::from_secs(30), server.child.wait())
        .await
        .expect("the server stops within 30 s")
        .expect("wait");
    assert!(status.success(), "{status:?}");
}

#[test]
fn a_refused_start_with_stderr_on_dev_full_exits_1_not_101() {
    let Ok(full) = std::fs::OpenOptions::new().write(true).open("/dev/full") else {
        eprintln!("skipped: no /dev/full");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_evomotion"))
        .args(["serve", "--addr", "127.0.0.1:0", "--job-workers", "0"])
        .arg("--snapshot-dir")
        .arg(dir.path())
        .env_remove(evomotion::config::AdminToken::ENV)
        .stdout(std::process::Stdio::null())
        .stderr(full)
        .status()
        .expect("run evomotion serve");
    assert_eq!(status.code(), Some(1), "{status:?}");
}
