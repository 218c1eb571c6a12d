//! A full and a read-only snapshot directory (a real tmpfs), leftover temp files, a second
//! instance: the client's answer, what is served and what a restart comes back with agree.

use serde_json::json;

use super::harness::{
    Server, Start, Tmpfs, seed, seeded_dir, start_refused, temp_files, variant_bytes,
};
use crate::api::helpers::base_id;

fn assert_storage_problem(
    status: u16,
    content_type: &str,
    body: &serde_json::Value,
    want: u16,
    kind: &str,
    os: &str,
) {
    assert_eq!(status, want, "{body}");
    assert_eq!(content_type, "application/problem+json");
    assert_eq!(
        body["type"],
        format!("urn:evomotion:problem:{kind}"),
        "{body}"
    );
    let detail = body["detail"].as_str().unwrap_or("");
    assert!(
        detail.contains(os),
        "the problem names the OS error `{os}`: {detail}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_disk_refuses_upload_activation_and_evolve_and_a_restart_agrees() {
    let Some(fs) = Tmpfs::mount("4m") else { return };
    seed(fs.path());
    std::fs::write(fs.path().join("full-b.json"), variant_bytes("full-b")).unwrap();
    let server = Server::start(fs.path(), &Start::default()).await;
    let filler = fs.fill();

    let (status, ct, body) = server.post("/snapshots", variant_bytes("full-c")).await;
    assert_storage_problem(
        status,
        &ct,
        &body,
        507,
        "insufficient-storage",
        "No space left on device",
    );
    let (status, ct, body) = server.post("/snapshots/full-b/activate", Vec::new()).await;
    assert_storage_problem(
        status,
        &ct,
        &body,
        507,
        "insufficient-storage",
        "No space left on device",
    );
    // the write that failed was the pointer's, and the answer says so
    assert_eq!(body["file"], "active-snapshot", "{body}");
    let detail = body["detail"].as_str().unwrap_or("");
    assert!(
        detail.contains("the active-snapshot pointer") && !detail.contains("store the snapshot"),
        "{detail}"
    );
    let (status, ct, body) = server
        .post(
            "/evolve",
            serde_json::to_vec(&json!({"generations": 1})).unwrap(),
        )
        .await;
    assert_storage_problem(
        status,
        &ct,
        &body,
        507,
        "insufficient-storage",
        "No space left on device",
    );

    // served: the old snapshot, no job, no new snapshot, no temp file
    assert_eq!(server.serving().await.as_deref(), Some(base_id().as_str()));
    let (_, jobs) = server.get("/jobs").await;
    assert_eq!(jobs["jobs"], json!([]));
    let mut listed = server.listed().await;
    listed.sort();
    let mut expected = vec![base_id(), "full-b".to_owned()];
    expected.sort();
    assert_eq!(listed, expected);
    assert!(
        temp_files(fs.path()).is_empty(),
        "{:?}",
        temp_files(fs.path())
    );

    // a restart on the still-full disk comes back the same
    server.kill9().await;
    let server = Server::start(fs.path(), &Start::default()).await;
    assert_eq!(server.serving().await.as_deref(), Some(base_id().as_str()));
    let (_, jobs) = server.get("/jobs").await;
    assert_eq!(jobs["jobs"], json!([]));
    assert_eq!(server.listed().await.len(), 2);

    // with space again the same activation succeeds and survives a restart
    std::fs::remove_file(filler).unwrap();
    let (status, _, body) = server.post("/snapshots/full-b/activate", Vec::new()).await;
    assert_eq!(status, 200, "{body}");
    assert_eq!(server.serving().await.as_deref(), Some("full-b"));
    server.kill9().await;
    let server = Server::start(fs.path(), &Start::default()).await;
    assert_eq!(server.serving().await.as_deref(), Some("full-b"));
    server.kill9().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_read_only_directory_serves_and_refuses_admin_writes_saying_so() {
    let Some(fs) = Tmpfs::mount("4m") else { return };
    // shipped as a ConfigMap would be: snapshot files only, no pointer, no jobs/, no lock file
    let source = crate::api::helpers::default_snapshot_path();
    std::fs::copy(&source, fs.path().join(source.file_name().unwrap())).unwrap();
    std::fs::write(fs.path().join(".left.json.tmp-1-1"), b"half a file").unwrap();
    fs.remount(true);
    for args in [vec!["--snapshot".to_owned(), base_id()], Vec::new()] {
        let start = Start {
            args,
            ..Default::default()
        };
        let server = Server::start(fs.path(), &start).await;
        assert_eq!(
            server.serving().await.as_deref(),
            Some(base_id().as_str()),
            "{}",
            server.logs()
        );
        assert_eq!(server.listed().await, vec![base_id()]);
        let (status, ct, body) = server.post("/snapshots", variant_bytes("ro-b")).await;
        assert_storage_problem(
            status,
            &ct,
            &body,
            503,
            "read-only",
            "Read-only file system",
        );
        assert!(body["detail"].as_str().unwrap().contains("read-only"));
        let (status, ct, body) = server
            .post(&format!("/snapshots/{}/activate", base_id()), Vec::new())
            .await;
        // no pointer could be written at start, so activating it again must write one: refused
        assert_storage_problem(
            status,
            &ct,
            &body,
            503,
            "read-only",
            "Read-only file system",
        );
        let (status, ct, body) = server
            .post(
                "/evolve",
                serde_json::to_vec(&json!({"generations": 1})).unwrap(),
            )
            .await;
        assert_storage_problem(
            status,
            &ct,
            &body,
            503,
            "read-only",
            "Read-only file system",
        );
        assert!(
            server.logs().contains("could not remove a temporary file"),
            "{}",
            server.logs()
        );
        server.kill9().await;
    }
    fs.remount(false);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restart_removes_the_temp_files_of_interrupted_writes_and_says_so() {
    let dir = seeded_dir();
    std::fs::create_dir_all(dir.path().join("jobs")).unwrap();
    let left = [
        dir.path().join(".big.json.tmp-4242-7"),
        dir.path().join(".upload.tmp-4242-0"),
        dir.path().join(".active-snapshot.tmp-4242-3"),
        dir.path().join("jobs/.0d6c.json.tmp-4242-1"),
    ];
    for path in &left {
        std::fs::write(path, vec![b' '; 100_000]).unwrap();
    }
    let kept = dir.path().join(".notes.tmp");
    std::fs::write(&kept, b"not ours").unwrap();
    let server = Server::start(dir.path(), &Start::default()).await;
    for path in &left {
        assert!(!path.exists(), "{} was removed", path.display());
    }
    assert!(kept.exists(), "a file of another pattern is left alone");
    let logs = server.logs();
    assert_eq!(
        logs.matches("removed a temporary file left by an interrupted write")
            .count(),
        4,
        "{logs}"
    );
    assert_eq!(server.listed().await, vec![base_id()]);
    server.kill9().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_instance_is_refused_naming_the_holder_and_changes_nothing() {
    let dir = seeded_dir();
    std::fs::write(dir.path().join("second-b.json"), variant_bytes("second-b")).unwrap();
    let first = Server::start(dir.path(), &Start::default()).await;
    let pointer = dir.path().join(evomotion::snapshot::store::ACTIVE_FILE);
    let before = std::fs::read(&pointer).unwrap();
    let start = Start {
        args: vec!["--snapshot".into(), "second-b".into()],
        ..Default::default()
    };
    let (ok, log) = start_refused(dir.path(), &start).await;
    assert!(!ok);
    assert!(log.contains(&format!("pid {}", first.pid)), "{log}");
    // on the first one's port it fails binding, before touching the directory
    let start = Start {
        args: vec![
            "--snapshot".into(),
            "second-b".into(),
            "--addr".into(),
            first.addr.to_string(),
        ],
        ..Default::default()
    };
    let (ok, log) = start_refused(dir.path(), &start).await;
    assert!(!ok);
    assert!(log.contains("binding"), "{log}");
    assert_eq!(
        std::fs::read(&pointer).unwrap(),
        before,
        "the pointer is untouched"
    );
    assert_eq!(first.serving().await.as_deref(), Some(base_id().as_str()));
    first.kill9().await;
    let again = Server::start(dir.path(), &Start::default()).await;
    assert_eq!(again.serving().await.as_deref(), Some(base_id().as_str()));
    again.kill9().await;
}

/// The snapshot directory and the server's log on one full tmpfs. Every
/// activation is refused 507 as the disk is full, however many log lines the disk refuses on the
/// way (those are dropped and counted), and what is served does not move.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_the_log_on_the_full_disk_too_admin_writes_stay_507_and_never_500() {
    let Some(fs) = Tmpfs::mount("3m") else { return };
    seed(fs.path());
    std::fs::write(fs.path().join("log-b.json"), variant_bytes("log-b")).unwrap();
    let log = fs.path().join("server.log");
    let start = Start {
        stderr: Some(log.clone()),
        ..Default::default()
    };
    let server = Server::start(fs.path(), &start).await;
    assert_eq!(server.serving().await.as_deref(), Some(base_id().as_str()));
    let filler = fs.fill();
    {
        // the log file's last page too, so that the disk refuses the very next line
        use std::io::Write as _;
        let mut file = std::fs::OpenOptions::new().append(true).open(&log).unwrap();
        while file.write_all(b"\n").is_ok() {}
    }
    let logged = std::fs::metadata(&log).unwrap().len();

    let base = base_id();
    let mut answers = Vec::new();
    for i in 0..60 {
        let id = if i % 2 == 0 { "log-b" } else { base.as_str() };
        let (status, ct, body) = server
            .post(&format!("/snapshots/{id}/activate"), Vec::new())
            .await;
        answers.push((status, ct, body));
    }
    for (i, (status, ct, body)) in answers.iter().enumerate() {
        assert_storage_problem(
            *status,
            ct,
            body,
            507,
            "insufficient-storage",
            "No space left on device",
        );
        assert!(
            !body["detail"]
                .as_str()
                .unwrap_or("")
                .contains("cause is in its log"),
            "answer {i}: {body}"
        );
    }
    assert_eq!(server.serving().await.as_deref(), Some(base.as_str()));
    let dropped = server.metric("evomotion_log_lines_dropped_total").await;
    assert!(
        dropped >= 60.0,
        "each refused activation logs a line the disk refuses: {dropped} dropped"
    );
    assert_eq!(
        std::fs::metadata(&log).unwrap().len(),
        logged,
        "the log could not grow on the full disk"
    );

    // with space again, the log and the activation work
    std::fs::remove_file(filler).unwrap();
    let (status, _, body) = server.post("/snapshots/log-b/activate", Vec::new()).await;
    assert_eq!(status, 200, "{body}");
    assert_eq!(server.serving().await.as_deref(), Some("log-b"));
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(text.contains("snapshot activated"), "{text}");
    server.kill9().await;
}

/// Room for the new pointer but not for the new history. The activation is
/// refused 507 naming the history, and nothing changes: the pointer, the history, what is served
/// and what a restart comes back with; with space again the same activation is recorded.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_activation_whose_history_the_disk_refuses_is_refused_and_changes_nothing() {
    use evomotion::snapshot::store::{ACTIVE_FILE, ActivationRecord, HISTORY_FILE};
    let Some(fs) = Tmpfs::mount("3m") else { return };
    seed(fs.path());
    std::fs::write(fs.path().join("hist-b.json"), variant_bytes("hist-b")).unwrap();
    // a history of two pages (8 KiB and more): its new copy needs more than the one page left
    let base = base_id();
    let mut history = String::new();
    for seq in 1..=40 {
        let record = ActivationRecord {
            seq,
            snapshot_id: base.clone(),
            checksum: None,
            activated_at: "2026-01-01T00:00:00.000Z".into(),
            activated_by: Some("http".into()),
        };
        history.push_str(&serde_json::to_string(&record).unwrap());
        history.push('\n');
    }
    assert!(history.len() > 4096, "{} bytes", history.len());
    std::fs::write(fs.path().join(HISTORY_FILE), &history).unwrap();
    let server = Server::start(fs.path(), &Start::default()).await;
    let (_, before) = server.get("/snapshots/active/history?limit=1000").await;
    assert_eq!(before["activations"].as_array().map(Vec::len), Some(40));

    // the disk full, then one page (4 KiB) freed: the pointer fits, the history does not
    let filler = fs.fill();
    let len = std::fs::metadata(&filler).unwrap().len();
    let page = 4096;
    let pages = len.div_ceil(page);
    std::fs::OpenOptions::new()
        .write(true)
        .open(&filler)
        .unwrap()
        .set_len((pages - 1) * page)
        .unwrap();
    let stat = rustix::fs::statvfs(fs.path()).expect("statvfs");
    assert_eq!(stat.f_bavail * stat.f_frsize, page, "one page free");

    for _ in 0..3 {
        let (status, ct, body) = server.post("/snapshots/hist-b/activate", Vec::new()).await;
        assert_storage_problem(
            status,
            &ct,
            &body,
            507,
            "insufficient-storage",
            "No space left on device",
        );
        assert_eq!(body["file"], HISTORY_FILE, "{body}");
        assert!(
            body["detail"]
                .as_str()
                .unwrap_or("")
                .contains("the activation history"),
            "{body}"
        );
    }
    // told 507, so: served, remembered and recorded as before, and no temporary file is left
    assert_eq!(server.serving().await.as_deref(), Some(base.as_str()));
    let (_, after) = server.get("/snapshots/active/history?limit=1000").await;
    assert_eq!(after["activations"], before["activations"]);
    assert_eq!(after["active_id"], base.as_str());
    assert_eq!(
        std::fs::read_to_string(fs.path().join(ACTIVE_FILE)).unwrap(),
        format!("{base}\n")
    );
    assert!(
        temp_files(fs.path()).is_empty(),
        "{:?}",
        temp_files(fs.path())
    );
    server.kill9().await;
    let server = Server::start(fs.path(), &Start::default()).await;
    assert_eq!(server.serving().await.as_deref(), Some(base.as_str()));

    // with space again: told 200, served, and the newest entry of the history
    std::fs::remove_file(filler).unwrap();
    let (status, _, body) = server.post("/snapshots/hist-b/activate", Vec::new()).await;
    assert_eq!(status, 200, "{body}");
    let (_, now) = server.get("/snapshots/active/history?limit=1").await;
    assert_eq!(now["active_id"], "hist-b", "{now}");
    assert_eq!(now["activations"][0]["snapshot_id"], "hist-b", "{now}");
    assert_eq!(now["activations"][0]["seq"], 41, "{now}");
    server.kill9().await;
}
