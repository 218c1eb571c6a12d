//! Peak and settled RSS of an `evomotion serve` process while eight clients upload a 61 MB
//! snapshot at once: the shipped snapshot padded with trailing whitespace to 61 MB,
//! which is still a valid snapshot file, sent eight times concurrently on raw connections.
//!
//! ```text
//! cargo run --release --example upload_rss -- target/release/evomotion
//! ```
//!
//! Prints `VmHWM` (peak resident set) and `VmRSS` (after the uploads) from `/proc/<pid>/status`.

use std::io::{BufRead as _, BufReader, Read as _, Write as _};
use std::net::TcpStream;
use std::process::{Command, Stdio};
use std::time::Duration;

const UPLOADS: usize = 8;
const SIZE_BYTES: usize = 61_000_000;

fn status_kib(pid: u32, key: &str) -> u64 {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).expect("proc status");
    text.lines()
        .find_map(|l| l.strip_prefix(key))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .expect("a kB value")
}

fn main() {
    let binary = std::env::args()
        .nth(1)
        .expect("usage: upload_rss PATH-TO-EVOMOTION-BINARY");
    let dir = tempfile::tempdir().expect("temp dir");
    let shipped =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("db_snapshots/default.json");
    let mut body = std::fs::read(shipped).expect("shipped snapshot");
    body.resize(SIZE_BYTES, b' ');
    let mut child = Command::new(&binary)
        .args(["serve", "--addr", "127.0.0.1:0", "--log-format", "json"])
        .arg("--snapshot-dir")
        .arg(dir.path())
        .args(["--request-timeout-secs", "600"])
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start the server");
    let pid = child.id();
    let mut lines = BufReader::new(child.stderr.take().expect("stderr")).lines();
    let addr = loop {
        let line = lines.next().expect("a listening line").expect("log line");
        let event: serde_json::Value = serde_json::from_str(&line).unwrap_or_default();
        if event["message"] == "listening" {
            break event["addr"].as_str().expect("addr").to_owned();
        }
    };
    std::thread::spawn(move || for _ in lines {});
    let idle_kib = status_kib(pid, "VmRSS:");
    let body = std::sync::Arc::new(body);
    let clients: Vec<_> = (0..UPLOADS)
        .map(|_| {
            let body = std::sync::Arc::clone(&body);
            let addr = addr.clone();
            std::thread::spawn(move || {
                let mut stream = TcpStream::connect(&addr).expect("connect");
                let head = format!(
                    "POST /snapshots HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n\
                     Content-Length: {}\r\nConnection: close\r\n\r\n",
                    body.len()
                );
                stream.write_all(head.as_bytes()).expect("head");
                stream.write_all(&body).expect("body");
                let mut answer = String::new();
                let _ = stream.read_to_string(&mut answer);
                answer.split(' ').nth(1).unwrap_or("none").to_owned()
            })
        })
        .collect();
    let statuses: Vec<String> = clients
        .into_iter()
        .map(|c| c.join().expect("client"))
        .collect();
    std::thread::sleep(Duration::from_secs(2));
    let peak_kib = status_kib(pid, "VmHWM:");
    let settled_kib = status_kib(pid, "VmRSS:");
    println!("binary: {binary}");
    println!("uploads: {UPLOADS} x {SIZE_BYTES} bytes, statuses {statuses:?}");
    println!(
        "rss idle {:.0} MB, peak {:.0} MB, after {:.0} MB",
        idle_kib as f64 / 1024.0,
        peak_kib as f64 / 1024.0,
        settled_kib as f64 / 1024.0
    );
    let _ = child.kill();
    let _ = child.wait();
}
