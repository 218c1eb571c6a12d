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
