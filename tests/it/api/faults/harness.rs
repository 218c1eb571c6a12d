//! The fault harness: `evomotion serve` as a child process over any directory (optionally under
//! a shell `ulimit`), a tmpfs that can be filled and remounted read-only, and raw HTTP helpers.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde_json::Value;
use tempfile::TempDir;
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpStream;

pub use crate::api::process::{RawResponse, read_response};

/// How to start a server.
#[derive(Default, Clone)]
pub struct Start {
    /// Extra flags.
    pub args: Vec<String>,
    /// A shell prefix run before `exec` (e.g. `ulimit -n 256`).
    pub shell: Option<String>,
    /// `EVOMOTION_ADMIN_TOKEN`.
    pub token: Option<String>,
    /// The server's stderr (its log) appended to this file instead of a pipe; the server is then
    /// started on a free port given with `--addr` and is up when it answers `/healthz`.
    pub stderr: Option<PathBuf>,
}

/// A running `evomotion serve`.
pub struct Server {
    pub child: tokio::process::Child,
    pub pid: i32,
    pub addr: SocketAddr,
    pub client: reqwest::Client,
    logs: Arc<Mutex<Vec<String>>>,
}

/// The command line of a server over `dir`, before it is spawned.
fn command(dir: &Path, start: &Start) -> tokio::process::Command {
    let bin = env!("CARGO_BIN_EXE_evomotion");
    let mut argv: Vec<String> = vec!["serve".into()];
    if !start.args.iter().any(|a| a == "--addr") {
        argv.extend(["--addr".into(), "127.0.0.1:0".into()]);
    }
    argv.extend([
        "--log-format".into(),
        "json".into(),
        "--snapshot-dir".into(),
        dir.display().to_string(),
    ]);
    argv.extend(start.args.iter().cloned());
    let mut cmd = match &start.shell {
        Some(prefix) => {
            let mut c = tokio::process::Command::new("sh");
            // "$0" is the binary, "$@" its arguments: no quoting of paths needed
            c.arg("-c")
                .arg(format!("{prefix}; exec \"$0\" \"$@\""))
                .arg(bin)
                .args(&argv);
            c
        }
        None => {
            let mut c = tokio::process::Command::new(bin);
            c.args(&argv);
            c
        }
    };
    cmd.env("RUST_LOG", "info")
        .env_remove(evomotion::config::AdminToken::ENV)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .kill_on_drop(true);
    if let Some(token) = &start.token {
        cmd.env(evomotion::config::AdminToken::ENV, token);
    }
    cmd
}

/// Runs a server over `dir` that is expected to refuse to start; returns its exit success and
/// everything it logged.
pub async fn start_refused(dir: &Path, start: &Start) -> (bool, String) {
    let output = tokio::time::timeout(Duration::from_secs(60), command(dir, start).output())
        .await
        .expect("a refused start ends within 60 s")
        .expect("run evomotion serve");
    (
        output.status.success(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

impl Server {
    /// Starts a server over `dir` and waits (60 s at most) for its `listening` line.
    pub async fn start(dir: &Path, start: &Start) -> Server {
        if let Some(log) = &start.stderr {
            return Self::start_logging_to(dir, start, log).await;
        }
        let mut child = command(dir, start).spawn().expect("start evomotion serve");
        let pid = i32::try_from(child.id().expect("running")).expect("pid fits");
        let stderr = child.stderr.take().expect("piped stderr");
        let logs = Arc::new(Mutex::new(Vec::new()));
        let (addr_tx, addr_rx) = tokio::sync::oneshot::channel::<SocketAddr>();
        let sink = Arc::clone(&logs);
        tokio::spawn(async move {
            let mut lines = BufReader::new(stderr).lines();
            let mut addr_tx = Some(addr_tx);
            while let Ok(Some(line)) = lines.next_line().await {
                if let Ok(event) = serde_json::from_str::<Value>(&line)
                    && event["message"] == "listening"
                    && let Some(addr) = event["addr"].as_str().and_then(|a| a.parse().ok())
                    && let Some(tx) = addr_tx.take()
                {
                    let _ = tx.send(addr);
                }
                sink.lock().unwrap().push(line);
            }
        });
        let addr = match tokio::time::timeout(Duration::from_secs(60), addr_rx).await {
            Ok(Ok(addr)) => addr,
            _ => panic!(
                "evomotion serve did not start within 60 s; its log:\n{}",
                logs.lock().unwrap().join("\n")
            ),
        };
        Server {
            child,
            pid,
            addr,
            client: reqwest::Client::builder()
                .no_proxy()
                .build()
                .expect("client"),
            logs,
        }
    }

    /// [`Server::start`] with stderr appended to `log` (a file that may sit on a full disk, or
    /// `/dev/full`): the port is chosen here, and the server is up once `/healthz` answers.
    async fn start_logging_to(dir: &Path, start: &Start, log: &Path) -> Server {
        let addr: SocketAddr = {
            let probe = std::net::TcpListener::bind("127.0.0.1:0").expect("bind port 0");
            probe.local_addr().expect("local addr")
        };
        let mut start = start.clone();
        start.args.extend(["--addr".into(), addr.to_string()]);
        let file = std::fs::OpenOptions::new()
            .append(true)
            .create(true)
            .open(log)
            .expect("open the log file");
        let mut cmd = command(dir, &start);
        cmd.stderr(file);
        let mut child = cmd.spawn().expect("start evomotion serve");
        let pid = i32::try_from(child.id().expect("running")).expect("pid fits");
        let client = reqwest::Client::builder()
            .no_proxy()
            .build()
            .expect("client");
        let up = async {
            loop {
                if let Ok(response) = client.get(format!("http://{addr}/healthz")).send().await
                    && response.status().is_success()
                {
                    return Ok(());
                }
                if let Ok(Some(status)) = child.try_wait() {
                    return Err(status);
                }
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        };
        match tokio::time::timeout(Duration::from_secs(60), up).await {
            Ok(Ok(())) => {}
            Ok(Err(status)) => panic!("evomotion serve exited at start: {status:?}"),
            Err(_) => panic!("evomotion serve did not answer /healthz within 60 s"),
        }
        Server {
            child,
            pid,
            addr,
            client,
            logs: Arc::new(Mutex::new(Vec::new())),
        }
    }

    /// A counter or gauge of `/metrics` without labels (0 when absent).
    pub async fn metric(&self, name: &str) -> f64 {
        let text = self
            .client
            .get(self.url("/metrics"))
            .send()
            .await
            .expect("GET /metrics")
            .text()
            .await
            .expect("metrics text");
        text.lines()
            .filter_map(|l| l.strip_prefix(name)?.strip_prefix(' '))
            .find_map(|v| v.trim().parse().ok())
            .unwrap_or(0.0)
    }

    /// `http://addr/path`.
    pub fn url(&self, path: &str) -> String {
        format!("http://{}{path}", self.addr)
    }

    /// The log once it contains `needle`, polled for up to 10 s (the server writes some lines
    /// after it says it is listening); the log as it is then otherwise.
    pub async fn wait_for_log(&self, needle: &str) -> String {
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        loop {
            let logs = self.logs();
            if logs.contains(needle) || std::time::Instant::now() > deadline {
                return logs;
            }
            tokio::time::sleep(std::time::Duration::from_millis(50)).await;
        }
    }

    /// Its log so far.
    pub fn logs(&self) -> String {
        self.logs.lock().unwrap().join("\n")
    }

    /// `kill -9`, then waits for the process to be gone.
    pub async fn kill9(mut self) {
        let pid = rustix::process::Pid::from_raw(self.pid).expect("pid");
        let _ = rustix::process::kill_process(pid, rustix::process::Signal::KILL);
        let _ = tokio::time::timeout(Duration::from_secs(30), self.child.wait()).await;
    }

    /// GET `path` as JSON: status and body.
    pub async fn get(&self, path: &str) -> (u16, Value) {
        let response = self
            .client
            .get(self.url(path))
            .send()
            .await
            .unwrap_or_else(|e| panic!("GET {path}: {e}; log:\n{}", self.logs()));
        let status = response.status().as_u16();
        (status, response.json().await.unwrap_or(Value::Null))
    }

    /// POST `body` (JSON bytes) to `path`: status, content type and body.
    pub async fn post(&self, path: &str, body: Vec<u8>) -> (u16, String, Value) {
        let response = self
            .client
            .post(self.url(path))
            .header("content-type", "application/json")
            .body(body)
            .send()
            .await
            .unwrap_or_else(|e| panic!("POST {path}: {e}; log:\n{}", self.logs()));
        let status = response.status().as_u16();
        let content_type = response
            .headers()
            .get("content-type")
            .and_then(|v| v.to_str().ok())
            .unwrap_or("")
            .to_owned();
        (
            status,
            content_type,
            response.json().await.unwrap_or(Value::Null),
        )
    }

    /// The id `/readyz` names (None when not ready).
    pub async fn serving(&self) -> Option<String> {
        let (status, body) = self.get("/readyz").await;
        (status == 200).then(|| body["snapshot"]["id"].as_str().unwrap_or("").to_owned())
    }

    /// The ids `/snapshots` lists.
    pub async fn listed(&self) -> Vec<String> {
        let (_, body) = self.get("/snapshots").await;
        body["snapshots"]
            .as_array()
            .expect("snapshot list")
            .iter()
            .map(|s| s["id"].as_str().unwrap_or("").to_owned())
            .collect()
    }
}

/// A directory with the shipped snapshot remembered as active (as `api::helpers::snapshot_dir`).
pub fn seeded_dir() -> TempDir {
    crate::api::helpers::snapshot_dir()
}

/// Copies the shipped snapshot into `dir` and remembers it as active.
pub fn seed(dir: &Path) {
    let source = crate::api::helpers::default_snapshot_path();
    std::fs::copy(&source, dir.join(source.file_name().unwrap())).expect("copy snapshot");
    std::fs::write(
        dir.join(evomotion::snapshot::store::ACTIVE_FILE),
        format!("{}\n", crate::api::helpers::base_id()),
    )
    .expect("remember the active snapshot");
}

/// The shipped snapshot restructured under a new id, as file bytes.
pub fn variant_bytes(id: &str) -> Vec<u8> {
    let bytes = std::fs::read(crate::api::helpers::default_snapshot_path()).unwrap();
    let base = evomotion::snapshot::Snapshot::from_json_bytes(&bytes).unwrap();
    crate::api::hot_swap::variant(&base, id, "type1").to_json_bytes()
}

/// Names of the files in `dir` that are temporary files of the service's write pattern.
pub fn temp_files(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .map(|l| {
            l.filter_map(Result::ok)
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| evomotion::snapshot::is_temp_file_name(n))
                .collect()
        })
        .unwrap_or_default()
}

/// A tmpfs mounted on a temporary directory; unmounted when dropped.
pub struct Tmpfs {
    dir: TempDir,
}

impl Tmpfs {
    /// Mounts a tmpfs of `size` (e.g. `4m`), or prints why not and gives `None` (not root, no
    /// `mount`, a container that refuses it).
    pub fn mount(size: &str) -> Option<Tmpfs> {
        let dir = tempfile::tempdir().expect("mount point");
        let out = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir.path())
            .output();
        match out {
            Ok(o) if o.status.success() => Some(Tmpfs { dir }),
            Ok(o) => {
                eprintln!(
                    "skipped: mount -t tmpfs was refused: {}",
                    String::from_utf8_lossy(&o.stderr).trim()
                );
                None
            }
            Err(e) => {
                eprintln!("skipped: cannot run mount: {e}");
                None
            }
        }
    }

    /// The mount point.
    pub fn path(&self) -> &Path {
        self.dir.path()
    }

    /// Fills the file system to 0 bytes free with the file `filler`; returns its path.
    pub fn fill(&self) -> PathBuf {
        use std::io::Write as _;
        let path = self.path().join("filler");
        let mut file = std::fs::File::create(&path).expect("filler");
        let big = vec![0u8; 64 * 1024];
        while file.write_all(&big).is_ok() {}
        while file.write_all(&[0u8]).is_ok() {}
        let _ = file.sync_all();
        let stat = rustix::fs::statvfs(self.path()).expect("statvfs");
        assert_eq!(stat.f_bavail, 0, "the tmpfs is full");
        path
    }

    /// Remounts it read-only (`ro`) or read-write.
    pub fn remount(&self, read_only: bool) {
        let mode = if read_only {
            "remount,ro"
        } else {
            "remount,rw"
        };
        let status = std::process::Command::new("mount")
            .args(["-o", mode])
            .arg(self.path())
            .status()
            .expect("run mount");
        assert!(status.success(), "mount -o {mode}");
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount")
            .arg("-l")
            .arg(self.dir.path())
            .status();
    }
}

/// Sends `bytes` on a new connection and reads one response (30 s at most).
pub async fn raw(addr: SocketAddr, bytes: &[u8]) -> RawResponse {
    let mut stream = TcpStream::connect(addr).await.expect("connect");
    let _ = stream.write_all(bytes).await;
    tokio::time::timeout(Duration::from_secs(30), read_response(&mut stream))
        .await
        .expect("an answer within 30 s")
}

/// Reads whatever the server sends until it closes (10 s at most).
pub async fn read_to_close(stream: &mut TcpStream) -> Vec<u8> {
    let mut all = Vec::new();
    let _ = tokio::time::timeout(Duration::from_secs(10), stream.read_to_end(&mut all)).await;
    all
}
