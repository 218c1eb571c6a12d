//! The memory an upload takes, read as the real server process's peak resident
//! size (`VmHWM` of `/proc/PID/status`). One upload must peak at most 4× its body over the idle
//! process, and two concurrent uploads at the default upload limit must stay inside the 512 MiB
//! pod limit of docs/DEPLOY.md.

use std::time::Duration;

use evomotion::database::{Database, Primitive};
use evomotion::snapshot::Snapshot;

use crate::api::helpers::{default_snapshot_path, snapshot_dir};
use crate::api::process::{ServeProcess, spawn_serve};

/// `VmHWM` of `pid`, bytes.
fn vm_hwm(pid: i32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).expect("proc status");
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .expect("VmHWM in /proc/PID/status")
        * 1024
}

/// A valid snapshot under `id` of at least `bytes` bytes: the shipped one's primitives copied
/// under new ids until it is that large.
pub fn big_snapshot(id: &str, bytes: usize) -> Vec<u8> {
    let base = Snapshot::load(&default_snapshot_path()).expect("shipped snapshot");
    let originals = base.database().primitives();
    let build = |copies: usize| {
        let primitives: Vec<Primitive> = (0..copies)
            .map(|i| {
                let p = &originals[i % originals.len()];
                let copy = Primitive::new(
                    format!("{}-{id}-{i}", p.id()),
                    p.condition(),
                    p.trajectory().clone(),
                    p.origin().clone(),
                    p.cost(),
                )
                .expect("a copy of a valid primitive");
                match p.human() {
                    Some(h) => copy.with_human(h.clone()).expect("same shape"),
                    None => copy,
                }
            })
            .collect();
        let database =
            Database::new(primitives, *base.database().spec()).expect("database of copies");
        base.derive(Some(id.into()), "memory test".into(), database, None)
            .expect("derived")
            .to_json_bytes()
    };
    let probe = originals.len() * 4;
    let per = build(probe).len() / probe;
    let mut copies = bytes / per + 1;
    loop {
        let out = build(copies);
        if out.len() >= bytes {
            return out;
        }
        copies += (bytes - out.len()) / per + 1;
    }
}

async fn upload(server: &ServeProcess, body: Vec<u8>) -> u16 {
    let response = server
        .client
        .post(server.url("/snapshots"))
        .header("content-type", "application/json")
        .timeout(Duration::from_secs(120))
        .body(body)
        .send()
        .await
        .expect("upload");
    let status = response.status().as_u16();
    assert!(
        status == 201,
        "{status}: {}",
        response.text().await.unwrap_or_default()
    );
    status
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_upload_peaks_at_most_4x_its_size_and_two_at_the_limit_fit_the_pod() {
    const MIB: u64 = 1 << 20;
    let limit = evomotion::config::DEFAULT_UPLOAD_LIMIT_BYTES;
    // a little under the limit: the largest upload the default admits
    let one = big_snapshot("mem-one", 48 << 20);
    let (a, b) = (
        big_snapshot("mem-a", limit - (2 << 20)),
        big_snapshot("mem-b", limit - (2 << 20)),
    );
    assert!(a.len() <= limit && b.len() <= limit);
    let server = spawn_serve(snapshot_dir(), &[]).await;
    server
        .poll_until("/readyz", Duration::from_secs(30), |b| {
            b["snapshot"]["id"].is_string()
        })
        .await;
    let idle = vm_hwm(server.pid);

    upload(&server, one.clone()).await;
    let after_one = vm_hwm(server.pid);
    let over = after_one.saturating_sub(idle);
    eprintln!(
        "one upload of {:.1} MiB: VmHWM {:.1} MiB idle, {:.1} MiB after, {:.2}x the body over idle",
        one.len() as f64 / MIB as f64,
        idle as f64 / MIB as f64,
        after_one as f64 / MIB as f64,
        over as f64 / one.len() as f64
    );
    assert!(
        over <= 4 * one.len() as u64,
        "the upload took {over} bytes over idle, more than 4x its {} bytes",
        one.len()
    );

    let (sa, sb) = tokio::join!(upload(&server, a.clone()), upload(&server, b.clone()));
    assert_eq!((sa, sb), (201, 201));
    let after_two = vm_hwm(server.pid);
    eprintln!(
        "two concurrent uploads of {:.1} MiB: VmHWM {:.1} MiB",
        a.len() as f64 / MIB as f64,
        after_two as f64 / MIB as f64
    );
    assert!(
        after_two <= 512 * MIB,
        "two uploads at the limit peaked at {after_two} bytes, over the 512 MiB pod limit"
    );
}

/// A body of many small values (`[0,0,0,…]`, 32 MiB) would take about 16 times its size to parse:
/// it is refused 413 by its estimated need before any parse, and the process does not grow.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_upload_too_dense_to_verify_within_the_memory_budget_is_refused_before_parsing() {
    const MIB: u64 = 1 << 20;
    let mut body = Vec::with_capacity(32 << 20);
    body.push(b'[');
    while body.len() < (32 << 20) - 2 {
        body.extend_from_slice(b"0,");
    }
    body.extend_from_slice(b"0]");
    let server = spawn_serve(snapshot_dir(), &[]).await;
    server
        .poll_until("/readyz", Duration::from_secs(30), |b| {
            b["snapshot"]["id"].is_string()
        })
        .await;
    let idle = vm_hwm(server.pid);
    let response = server
        .client
        .post(server.url("/snapshots"))
        .header("content-type", "application/json")
        .timeout(Duration::from_secs(120))
        .body(body)
        .send()
        .await
        .expect("upload");
    assert_eq!(response.status(), 413);
    let problem: serde_json::Value = response.json().await.expect("problem");
    assert_eq!(problem["type"], "urn:evomotion:problem:body-too-large");
    assert!(
        problem["detail"]
            .as_str()
            .unwrap_or("")
            .contains("--upload-memory-bytes"),
        "{problem}"
    );
    assert!(
        problem["needed_bytes"].as_u64().unwrap_or(0) > 384 * MIB,
        "{problem}"
    );
    let over = vm_hwm(server.pid).saturating_sub(idle);
    eprintln!(
        "the refused 32 MiB dense upload: {:.1} MiB over idle",
        over as f64 / MIB as f64
    );
    assert!(
        over < 32 * MIB,
        "{over} bytes over idle for a refused upload"
    );
}
