//! The real `evomotion serve` binary as a child process (for what only a process shows: signals,
//! exit codes, thread priorities), and a few raw HTTP/1.1 helpers for requests whose timing the
//! test must hold in its hands (a body still being sent, `Expect: 100-continue`).

use std::net::SocketAddr;
use std::process::{ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde_json::Value;
use tempfile::TempDir;
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpStream;

/// A running `evomotion serve` child process on `127.0.0.1:0`, logging JSON lines.
pub struct ServeProcess {
    /// The process.
    pub child: tokio::process::Child,
    /// Its process id.
    pub pid: i32,
    /// Where it listens (read from its `listening` log line).
    pub addr: SocketAddr,
    /// Its snapshot directory.
    pub dir: TempDir,
    /// A client without proxies.
    pub client: reqwest::Client,
    logs: Arc<Mutex<Vec<String>>>,
}

/// Starts `evomotion serve` over `dir` with the extra flags `extra`, and waits (up to 60 s) until it
/// logs the address it listens on.
pub async fn spawn_serve(dir: TempDir, extra: &[&str]) -> ServeProcess {
    spawn_serve_at(dir, "127.0.0.1:0", extra).await
}

/// [`spawn_serve`] on the address `addr` (a replica restarted on its port).
pub async fn spawn_serve_at(dir: TempDir, addr: &str, extra: &[&str]) -> ServeProcess {
    spawn_serve_with(dir, addr, extra, &[]).await
}

/// [`spawn_serve_at`] with extra environment variables (`TMPDIR`, say).
pub async fn spawn_serve_with(
    dir: TempDir,
    addr: &str,
    extra: &[&str],
    envs: &[(&str, &std::ffi::OsStr)],
) -> ServeProcess {
    let mut child = tokio::process::Command::new(env!("CARGO_BIN_EXE_evomotion"))
        .arg("serve")
        .args(["--addr", addr, "--log-format", "json"])
        .arg("--snapshot-dir")
        .arg(dir.path())
        .args(extra)
        .env("RUST_LOG", "info")
        .env_remove(evomotion::config::AdminToken::ENV)
        .envs(envs.iter().copied())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .kill_on_drop(true)
        .spawn()
        .expect("start evomotion serve");
    let pid = i32::try_from(child.id().expect("a running child has an id")).expect("pid fits i32");
    let stderr = child.stderr.take().expect("piped stderr");
    let logs = Arc::new(Mutex::new(Vec::new()));
    let (addr_tx, addr_rx) = tokio::sync::oneshot::channel::<SocketAddr>();
    let sink = Arc::clone(&logs);
    // drains stderr for the whole life of the process, so the pipe never fills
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
            "evomotion serve did not log its address within 60 s; its log:\n{}",
            logs.lock().unwrap().join("\n")
        ),
    };
    let client = reqwest::Client::builder()
        .no_proxy()
        .build()
        .expect("client");
    ServeProcess {
        child,
        pid,
        addr,
        dir,
        client,
        logs,
    }
}

impl ServeProcess {
    /// `http://addr/path`.
    pub fn url(&self, path: &str) -> String {
        format!("http://{}{path}", self.addr)
    }

    /// Everything the process has logged so far.
    pub fn logs(&self) -> String {
        self.logs.lock().unwrap().join("\n")
    }

    /// The logs once they contain `needle`, or after 5 s (the reader thread may still be draining
    /// the pipe when the process has exited).
    pub async fn logs_with(&self, needle: &str) -> String {
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
        let mut logs = self.logs();
        while !logs.contains(needle) && std::time::Instant::now() < deadline {
            tokio::time::sleep(std::time::Duration::from_millis(50)).await;
            logs = self.logs();
        }
        logs
    }

    /// Sends `signal` to the process.
    pub fn signal(&self, signal: rustix::process::Signal) {
        let pid = rustix::process::Pid::from_raw(self.pid).expect("positive pid");
        rustix::process::kill_process(pid, signal).expect("signal the server");
    }

    /// Waits up to `deadline` for the process to exit.
    ///
    /// # Panics
    /// If it is still running at the deadline.
    pub async fn wait_exit(&mut self, deadline: Duration) -> ExitStatus {
        match tokio::time::timeout(deadline, self.child.wait()).await {
            Ok(status) => status.expect("wait for the server"),
            Err(_) => panic!(
                "the server did not exit within {deadline:?}; its log:\n{}",
                self.logs()
            ),
        }
    }

    /// Polls `GET path` until `check` holds, up to `deadline` (each poll waits for its answer).
    pub async fn poll_until(
        &self,
        path: &str,
        deadline: Duration,
        check: impl Fn(&Value) -> bool,
    ) -> Value {
        let wait = async {
            loop {
                let response = self.client.get(self.url(path)).send().await;
                if let Ok(response) = response
                    && let Ok(body) = response.json::<Value>().await
                    && check(&body)
                {
                    return body;
                }
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        };
        match tokio::time::timeout(deadline, wait).await {
            Ok(body) => body,
            Err(_) => panic!(
                "{path} did not reach the expected state within {deadline:?}; the server's log:\n{}",
                self.logs()
            ),
        }
    }
}

/// An answer read off a raw connection.
#[derive(Debug)]
pub struct RawResponse {
    /// Status code.
    pub status: u16,
    /// Header lines, names lowercased.
    pub headers: Vec<(String, String)>,
    /// The body bytes (`Content-Length` of them).
    pub body: Vec<u8>,
}

impl RawResponse {
    /// The first header named `name` (lowercase).
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_str())
    }

    /// The body as JSON (Null if it is not JSON).
    pub fn json(&self) -> Value {
        serde_json::from_slice(&self.body).unwrap_or(Value::Null)
    }
}

/// The head of a `POST path` with a JSON body of `content_length` bytes; `expect_continue` adds
/// `Expect: 100-continue`.
pub fn post_head(path: &str, content_length: usize, expect_continue: bool) -> String {
    let expect = if expect_continue {
        "Expect: 100-continue\r\n"
    } else {
        ""
    };
    format!(
        "POST {path} HTTP/1.1\r\nHost: localhost\r\nContent-Type: application/json\r\n\
         Content-Length: {content_length}\r\n{expect}\r\n"
    )
}

/// Reads bytes until a blank line ends a response head; returns the head and any body bytes read
/// past it.
async fn read_head(stream: &mut TcpStream) -> (String, Vec<u8>) {
    let mut buf = Vec::new();
    let mut chunk = [0u8; 4096];
    loop {
        if let Some(end) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
            let rest = buf.split_off(end + 4);
            return (String::from_utf8_lossy(&buf).into_owned(), rest);
        }
        let n = stream.read(&mut chunk).await.expect("read a response head");
        assert!(
            n > 0,
            "the connection closed before a response head; read so far: {:?}",
            String::from_utf8_lossy(&buf)
        );
        buf.extend_from_slice(&chunk[..n]);
    }
}

/// Waits for the interim `100 Continue` the server sends when the handler starts reading the body.
pub async fn read_continue(stream: &mut TcpStream) {
    let (head, rest) = read_head(stream).await;
    assert!(
        head.starts_with("HTTP/1.1 100"),
        "expected 100 Continue, got {head:?}"
    );
    assert!(rest.is_empty(), "nothing follows the interim answer yet");
}

/// Reads one whole response (head and `Content-Length` body).
pub async fn read_response(stream: &mut TcpStream) -> RawResponse {
    let (head, mut body) = read_head(stream).await;
    let mut lines = head.split("\r\n");
    let status_line = lines.next().expect("status line");
    let status = status_line
        .split(' ')
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("bad status line {status_line:?}"));
    let headers: Vec<(String, String)> = lines
        .filter(|l| !l.is_empty())
        .filter_map(|l| l.split_once(':'))
        .map(|(n, v)| (n.trim().to_ascii_lowercase(), v.trim().to_owned()))
        .collect();
    let length: usize = headers
        .iter()
        .find(|(n, _)| n == "content-length")
        .and_then(|(_, v)| v.parse().ok())
        .unwrap_or_else(|| panic!("the answer has a content-length: {head}"));
    let mut chunk = [0u8; 16384];
    while body.len() < length {
        let n = stream.read(&mut chunk).await.expect("read the body");
        assert!(n > 0, "the connection closed inside the body");
        body.extend_from_slice(&chunk[..n]);
    }
    body.truncate(length);
    RawResponse {
        status,
        headers,
        body,
    }
}

/// Writes `bytes` and flushes.
pub async fn write(stream: &mut TcpStream, bytes: &[u8]) {
    stream.write_all(bytes).await.expect("write to the server");
    stream.flush().await.expect("flush");
}
