//! The harness: a real server on 127.0.0.1:0 over a temporary snapshot directory, a reqwest
//! client, answers checked against the OpenAPI document, and waits with deadlines (no sleeps).

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use evomotion::config::Config;
use evomotion::http::AppState;
use serde_json::Value;
use tempfile::TempDir;
use tokio_util::sync::CancellationToken;

use crate::api::schema;

/// The shipped snapshot the tests start from: `db_snapshots/default.json`, or the generation-0
/// `db_snapshots/human.json` where no default is shipped.
pub fn default_snapshot_path() -> PathBuf {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("db_snapshots");
    let default = dir.join("default.json");
    if default.is_file() {
        default
    } else {
        dir.join("human.json")
    }
}

/// The id of [`default_snapshot_path`]'s snapshot.
pub fn base_id() -> String {
    let bytes = std::fs::read(default_snapshot_path()).expect("shipped snapshot readable");
    let value: Value = serde_json::from_slice(&bytes).expect("shipped snapshot is JSON");
    value["id"].as_str().expect("snapshot id").to_owned()
}

/// A temporary snapshot directory holding a copy of the shipped snapshot, remembered as the
/// active one (as if it had been activated before).
pub fn snapshot_dir() -> TempDir {
    let dir = tempfile::tempdir().expect("temp dir");
    let source = default_snapshot_path();
    std::fs::copy(
        &source,
        dir.path().join(source.file_name().expect("file name")),
    )
    .expect("copy the shipped snapshot");
    std::fs::write(
        dir.path().join(evomotion::snapshot::store::ACTIVE_FILE),
        format!("{}\n", base_id()),
    )
    .expect("remember the active snapshot");
    dir
}

/// A running server.
pub struct TestApp {
    /// Where it listens.
    pub addr: SocketAddr,
    /// A client without proxies.
    pub client: reqwest::Client,
    /// Its state (store, jobs), for checks from inside.
    pub state: Arc<AppState>,
    /// The OpenAPI document.
    pub doc: Value,
    dir: Option<TempDir>,
    shutdown: CancellationToken,
    server: Option<tokio::task::JoinHandle<std::io::Result<()>>>,
}

/// A checked answer: status, content type, body as JSON (Null when empty or not JSON).
#[derive(Debug)]
pub struct Answer {
    pub status: u16,
    pub content_type: String,
    pub headers: reqwest::header::HeaderMap,
    pub body: Value,
}

/// Starts a server on the default snapshot with the default configuration.
pub async fn spawn_app() -> TestApp {
    spawn_app_in(snapshot_dir(), |_| {}).await
}

/// Starts a server over `dir` with the configuration changed by `tweak`.
pub async fn spawn_app_in(dir: TempDir, tweak: impl FnOnce(&mut Config)) -> TestApp {
    evomotion::telemetry::init_for_tests();
    let mut config = Config::for_dir(dir.path());
    tweak(&mut config);
    let state = tokio::task::spawn_blocking(move || AppState::new(config))
        .await
        .expect("start task")
        .expect("the service starts");
    let state = Arc::new(state);
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind port 0");
    let addr = listener.local_addr().expect("local addr");
    let shutdown = CancellationToken::new();
    let signal = shutdown.clone();
    let server = tokio::spawn(evomotion::http::serve(
        listener,
        Arc::clone(&state),
        async move { signal.cancelled().await },
    ));
    let client = reqwest::Client::builder()
        .no_proxy()
        .build()
        .expect("client");
    TestApp {
        addr,
        client,
        state,
        doc: schema::document(),
        dir: Some(dir),
        shutdown,
        server: Some(server),
    }
}

impl TestApp {
    /// `http://addr/path`.
    pub fn url(&self, path: &str) -> String {
        format!("http://{}{path}", self.addr)
    }

    /// The snapshot directory.
    pub fn dir(&self) -> &Path {
        self.dir.as_ref().expect("dir present").path()
    }

    /// Stops the server gracefully and hands back its directory (for a restart).
    pub async fn stop(mut self) -> TempDir {
        self.shutdown.cancel();
        let server = self.server.take().expect("running");
        tokio::time::timeout(Duration::from_secs(30), server)
            .await
            .expect("server stops within 30 s")
            .expect("server task")
            .expect("server ends cleanly");
        self.dir.take().expect("dir present")
    }

    /// Sends a request and reads the whole answer.
    pub async fn send(&self, request: reqwest::RequestBuilder) -> Answer {
        let response = request.send().await.expect("request sent");
        let status = response.status().as_u16();
        let headers = response.headers().clone();
        let content_type = headers
            .get(reqwest::header::CONTENT_TYPE)
            .and_then(|v| v.to_str().ok())
            .unwrap_or("")
            .to_owned();
        let bytes = response.bytes().await.expect("body read");
        let body = serde_json::from_slice(&bytes).unwrap_or(Value::Null);
        Answer {
            status,
            content_type,
            headers,
            body,
        }
    }

    /// `POST /snapshots` of `body` (a snapshot file's bytes), checked as [`TestApp::checked`] checks.
    pub async fn upload_snapshot(&self, body: impl Into<reqwest::Body>) -> Answer {
        self.checked(
            "POST",
            "/snapshots",
            self.client
                .post(self.url("/snapshots"))
                .header("content-type", "application/json")
                .body(body),
        )
        .await
    }

    /// Sends a request and checks the answer against the document for `method template`: the
    /// status is documented, the content type too, and the body fits its schema. Every problem
    /// answer must be `application/problem+json` with a non-empty `detail`.
    pub async fn checked(
        &self,
        method: &str,
        template: &str,
        request: reqwest::RequestBuilder,
    ) -> Answer {
        let answer = self.send(request).await;
        let schema = schema::response_schema(
            &self.doc,
            template,
            method,
            answer.status,
            &answer.content_type,
        )
        .unwrap_or_else(|e| panic!("{e}; answer {answer:#?}"));
        if answer.content_type.starts_with("application/json")
            || answer.content_type.starts_with("application/problem+json")
        {
            schema::assert_fits(&self.doc, schema, &answer.body);
        }
        if answer.status >= 400 {
            assert_eq!(
                answer.content_type, "application/problem+json",
                "{answer:#?}"
            );
            assert_eq!(answer.body["status"], answer.status, "{answer:#?}");
            assert!(
                answer.body["detail"].as_str().is_some_and(|d| d.len() > 10),
                "a problem says what to do: {answer:#?}"
            );
        }
        answer
    }

    /// GET, checked.
    pub async fn get(&self, template: &str, path: &str) -> Answer {
        self.checked("GET", template, self.client.get(self.url(path)))
            .await
    }

    /// POST of a JSON body, checked.
    pub async fn post(&self, template: &str, path: &str, body: &Value) -> Answer {
        self.checked(
            "POST",
            template,
            self.client.post(self.url(path)).json(body),
        )
        .await
    }

    /// Reads the job's event stream until its final `state` event and returns that record.
    ///
    /// # Panics
    /// If the job does not finish before `deadline`.
    pub async fn wait_for_job(&self, id: &str, deadline: Duration) -> Value {
        let url = self.url(&format!("/jobs/{id}/events"));
        let wait = async {
            let mut response = self.client.get(url).send().await.expect("events request");
            assert_eq!(response.status(), 200);
            let mut text = String::new();
            loop {
                let chunk = response
                    .chunk()
                    .await
                    .expect("event chunk")
                    .expect("the stream ends only after the state event");
                text.push_str(&String::from_utf8_lossy(&chunk));
                for block in text.split("\n\n") {
                    if block.lines().any(|l| l == "event: state") {
                        let data: String = block
                            .lines()
                            .filter_map(|l| l.strip_prefix("data: "))
                            .collect();
                        return serde_json::from_str::<Value>(&data).expect("state event JSON");
                    }
                }
            }
        };
        tokio::time::timeout(deadline, wait)
            .await
            .unwrap_or_else(|_| panic!("job {id} did not finish within {deadline:?}"))
    }

    /// Polls `check` over GETs of `path` until it holds, up to `deadline` (each poll waits for the
    /// previous answer, no sleeps).
    pub async fn poll_until(
        &self,
        path: &str,
        deadline: Duration,
        check: impl Fn(&Value) -> bool,
    ) -> Value {
        let wait = async {
            loop {
                let answer = self.send(self.client.get(self.url(path))).await;
                if check(&answer.body) {
                    return answer.body;
                }
                tokio::task::yield_now().await;
            }
        };
        tokio::time::timeout(deadline, wait)
            .await
            .unwrap_or_else(|_| {
                panic!("{path} did not reach the expected state within {deadline:?}")
            })
    }
}

impl Drop for TestApp {
    fn drop(&mut self) {
        self.shutdown.cancel();
    }
}
