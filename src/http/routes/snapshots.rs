//! `/snapshots`: list, show, upload (admin), activate (admin, the hot swap).

use std::sync::Arc;

use axum::extract::State;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde_json::{Value, json};

use crate::control::ControlError;
use crate::http::auth::Admin;
use crate::http::json::{Path, require_json};
use crate::http::problem::{Problem, types};
use crate::http::state::AppState;
use crate::snapshot::SnapshotError;
use crate::snapshot::store::{Entry, Inserted, StoreError};

impl From<SnapshotError> for Problem {
    fn from(e: SnapshotError) -> Self {
        match &e {
            SnapshotError::Parse { .. }
            | SnapshotError::UnsupportedVersion { .. }
            | SnapshotError::Field { .. }
            | SnapshotError::Checksum { .. }
            | SnapshotError::Robot { .. }
            | SnapshotError::RobotMismatch { .. } => Problem::new(
                types::INVALID_SNAPSHOT,
                "Invalid snapshot",
                StatusCode::UNPROCESSABLE_ENTITY,
                format!(
                    "the snapshot file is refused: {}",
                    crate::telemetry::error_chain(&e)
                ),
            ),
            SnapshotError::Io { source, .. } => Problem::storage("the snapshot", source, &e)
                .unwrap_or_else(|| Problem::internal(&e)),
        }
    }
}

impl From<StoreError> for Problem {
    fn from(e: StoreError) -> Self {
        match e {
            StoreError::NotFound { .. } | StoreError::NoSuchFile { .. } => {
                Problem::not_found(e.to_string())
            }
            StoreError::Conflict { .. } | StoreError::PathTaken { .. } => Problem::new(
                types::SNAPSHOT_CONFLICT,
                "Snapshot conflict",
                StatusCode::CONFLICT,
                e.to_string(),
            ),
            StoreError::Snapshot(inner) => Problem::from(inner),
            // a start snapshot's refusal (no route imports a file), as its cause
            StoreError::Import { source, .. } => Problem::from(*source),
            StoreError::Locked { .. } => Problem::internal(&e),
            StoreError::Io { ref source, .. } => Problem::storage("the snapshot", source, &e)
                .unwrap_or_else(|| Problem::internal(&e)),
        }
    }
}

/// The list entry of one snapshot.
pub fn info(entry: &Entry, active_id: Option<&str>) -> Value {
    let s = &entry.snapshot;
    json!({
        "id": s.id(),
        "created_at": s.created_at(),
        "parent_id": s.parent_id(),
        "checksum": s.checksum(),
        "structure": s.database().spec().to_string(),
        "primitives": s.database().primitives().len(),
        "size_bytes": entry.size_bytes,
        "active": active_id == Some(s.id()),
    })
}

/// `{"snapshots": [...]}`, by id.
pub async fn snapshots_list(State(state): State<Arc<AppState>>) -> Response {
    let active = state.serving.active_id();
    let list: Vec<Value> = state
        .serving
        .list()
        .iter()
        .map(|e| info(e, active.as_deref()))
        .collect();
    axum::Json(json!({ "snapshots": list })).into_response()
}

/// One snapshot: its list entry plus the full summary (robot, structure, primitives, history).
pub async fn snapshots_get(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<Response, Problem> {
    let entry = state
        .serving
        .get(&id)
        .ok_or_else(|| Problem::from(StoreError::NotFound { id }))?;
    let active = state.serving.active_id();
    let summary = {
        let snapshot = Arc::clone(&entry.snapshot);
        tokio::task::spawn_blocking(move || snapshot.summary())
            .await
            .map_err(|e| Problem::internal(&e))?
    };
    let mut body = info(&entry, active.as_deref());
    body["description"] = json!(entry.snapshot.description());
    body["summary"] = summary;
    Ok(axum::Json(body).into_response())
}

/// Entries `GET /snapshots/active/history` answers without `limit`.
pub const HISTORY_DEFAULT_LIMIT: usize = 100;

/// The most `limit` may ask for (also what the directory store keeps).
pub const HISTORY_MAX_LIMIT: usize = crate::snapshot::store::HISTORY_KEPT;

/// A query parameter of the history route that cannot be used (a 400 naming it).
#[derive(Debug)]
struct BadParameter {
    parameter: String,
    detail: String,
}

impl From<BadParameter> for Problem {
    fn from(e: BadParameter) -> Self {
        Problem::new(
            types::INVALID_REQUEST,
            "Invalid request",
            StatusCode::BAD_REQUEST,
            e.detail,
        )
        .with_extension("parameter", json!(e.parameter))
    }
}

/// `limit` of the history route: a whole number from 1 to [`HISTORY_MAX_LIMIT`], given at most
/// once, and no other parameter.
fn history_limit(uri: &axum::http::Uri) -> Result<usize, BadParameter> {
    let bad = |parameter: &str, detail: String| BadParameter {
        parameter: parameter.to_owned(),
        detail,
    };
    let pairs = axum::extract::Query::<Vec<(String, String)>>::try_from_uri(uri)
        .map_err(|e| bad("query", format!("the query string is not usable: {e}")))?
        .0;
    let mut limit = None;
    for (key, value) in pairs {
        if key != "limit" {
            return Err(bad(
                &key,
                format!("unknown query parameter `{key}`; this route takes limit"),
            ));
        }
        if limit.is_some() {
            return Err(bad("limit", "limit is given more than once".into()));
        }
        limit = Some(
            value
                .parse::<usize>()
                .ok()
                .filter(|n| (1..=HISTORY_MAX_LIMIT).contains(n))
                .ok_or_else(|| {
                    bad(
                        "limit",
                        format!(
                            "limit must be a whole number from 1 to {HISTORY_MAX_LIMIT} \
                             (activations to list, newest first), got `{value}`"
                        ),
                    )
                })?,
        );
    }
    Ok(limit.unwrap_or(HISTORY_DEFAULT_LIMIT))
}

/// The active pointer's history, newest first: `{"store": …, "activations": [...]}`, each with
/// the snapshot id, its checksum, when (RFC 3339) and who activated it: the control plane's
/// record. On PostgreSQL it is the fleet's activation log (every replica answers the same); on
/// the directory store the history file ([`crate::snapshot::store::HISTORY_FILE`], the last
/// [`crate::snapshot::store::HISTORY_KEPT`]).
pub async fn snapshots_history(
    State(state): State<Arc<AppState>>,
    uri: axum::http::Uri,
) -> Result<Response, Problem> {
    let limit = history_limit(&uri)?;
    let activations = state.plane.activation_history(limit).await?;
    Ok(axum::Json(json!({
        "store": state.plane.backend(),
        "active_id": state.serving.active_id(),
        "activations": activations,
    }))
    .into_response())
}

/// Uploads a snapshot file (admin): at most `--upload-concurrency` at once (the others wait
/// their turn), each streamed to a temporary file in the serving copy's directory while it is
/// hashed, then verified off the async threads and stored by the control plane (on the directory
/// store: renamed to `<id>.json`; on PostgreSQL: a row every replica loads). 201 when new,
/// 200 when the identical snapshot is stored already; a disk that refuses the file is answered
/// 507 (full) or 503 (read-only) naming the operating system's error.
pub async fn snapshots_upload(
    _admin: Admin,
    State(state): State<Arc<AppState>>,
    request: axum::extract::Request,
) -> Result<Response, Problem> {
    use futures_util::StreamExt as _;
    use sha2::{Digest as _, Sha256};
    require_json(request.headers())?;
    let _permit = Arc::clone(&state.uploads)
        .acquire_owned()
        .await
        .map_err(|e| Problem::internal(&e))?;
    let limit = state.config.upload_limit_bytes as u64;
    let temp = crate::snapshot::temp_path(state.serving.dir(), "upload");
    let io = |action: &'static str, path: &std::path::Path| {
        let path = path.to_path_buf();
        move |source| {
            Problem::from(SnapshotError::Io {
                action,
                path,
                source,
            })
        }
    };
    // std's File on the blocking pool, a batch at a time: tokio's File keeps only the kind of a
    // failed write, and the problem must name the operating system's error
    let opened = {
        let temp = temp.clone();
        tokio::task::spawn_blocking(move || {
            std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&temp)
        })
        .await
        .map_err(|e| Problem::internal(&e))?
    };
    let mut file = opened.map_err(io("creating", &temp))?;
    // removes the temporary file if this handler fails or is dropped (timeout, client gone)
    let mut cleanup = RemoveOnDrop(Some(temp.clone()));
    let mut hasher = Sha256::new();
    let mut parse_memory = crate::snapshot::ParseMemory::default();
    let mut size = 0u64;
    let mut batch: Vec<u8> = Vec::with_capacity(UPLOAD_BATCH_BYTES);
    let mut body = request.into_body().into_data_stream();
    loop {
        let chunk = body.next().await.transpose().map_err(|e| {
            Problem::new(
                types::MALFORMED_BODY,
                "Malformed body",
                StatusCode::BAD_REQUEST,
                format!("the body could not be read: {e}"),
            )
        })?;
        let done = chunk.is_none();
        if let Some(chunk) = chunk {
            size += chunk.len() as u64;
            if size > limit {
                return Err(Problem::new(
                    types::BODY_TOO_LARGE,
                    "Body too large",
                    StatusCode::PAYLOAD_TOO_LARGE,
                    format!(
                        "the upload is larger than --upload-limit-bytes ({limit} bytes); send a \
                         smaller snapshot"
                    ),
                )
                .with_extension("limit_bytes", json!(limit)));
            }
            hasher.update(&chunk);
            parse_memory.feed(&chunk);
            batch.extend_from_slice(&chunk);
        }
        if batch.len() >= UPLOAD_BATCH_BYTES || (done && !batch.is_empty()) {
            let written = tokio::task::spawn_blocking(move || {
                use std::io::Write as _;
                let result = file.write_all(&batch);
                batch.clear();
                (file, batch, result)
            })
            .await
            .map_err(|e| Problem::internal(&e))?;
            (file, batch) = (written.0, written.1);
            written.2.map_err(io("writing", &temp))?;
        }
        if done {
            break;
        }
    }
    let synced = tokio::task::spawn_blocking(move || file.sync_all())
        .await
        .map_err(|e| Problem::internal(&e))?;
    synced.map_err(io("syncing", &temp))?;
    let sha256: String = hasher
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    // the verification's memory, admitted before it starts (with what the plane holds besides)
    let need = parse_memory.estimate() + state.plane.upload_overhead(size);
    let _memory = admit_memory(&state, need).await?;
    // from here the plane removes or renames the temporary file itself
    cleanup.0 = None;
    let (entry, inserted) = state.plane.store_upload(temp).await?;
    let active = state.serving.active_id();
    let status = match inserted {
        Inserted::Created => StatusCode::CREATED,
        Inserted::Unchanged => StatusCode::OK,
    };
    tracing::info!(snapshot = %entry.snapshot.id(), ?inserted, size_bytes = size, %sha256, "snapshot uploaded");
    let mut response = (status, axum::Json(info(&entry, active.as_deref()))).into_response();
    if let Ok(location) = HeaderValue::from_str(&format!("/snapshots/{}", entry.snapshot.id())) {
        response.headers_mut().insert(header::LOCATION, location);
    }
    Ok(response)
}

/// Waits until `need` bytes of `--upload-memory-bytes` are free and holds them (MiB permits), or
/// refuses an upload that needs more than all of it (413).
async fn admit_memory(
    state: &AppState,
    need: u64,
) -> Result<tokio::sync::OwnedSemaphorePermit, Problem> {
    let budget = state.config.upload_memory_bytes;
    let mib = need.div_ceil(1 << 20).max(1);
    let permits = u32::try_from(mib).ok().filter(|&p| {
        u64::from(p) <= budget.div_ceil(1 << 20)
            && p as usize <= tokio::sync::Semaphore::MAX_PERMITS
    });
    let Some(permits) = permits else {
        return Err(Problem::new(
            types::BODY_TOO_LARGE,
            "Body too large",
            StatusCode::PAYLOAD_TOO_LARGE,
            format!(
                "verifying this upload would take about {mib} MiB of memory (its JSON holds many \
                 small values), more than --upload-memory-bytes ({} MiB) allows; send a smaller \
                 snapshot or raise that limit",
                budget >> 20
            ),
        )
        .with_extension("limit_bytes", json!(budget))
        .with_extension("needed_bytes", json!(need)));
    };
    Arc::clone(&state.upload_memory)
        .acquire_many_owned(permits)
        .await
        .map_err(|e| Problem::internal(&e))
}

/// Bytes of an upload collected before they are written to its temporary file.
const UPLOAD_BATCH_BYTES: usize = 1 << 20;

/// Removes its file when dropped, unless disarmed (`.0 = None`).
struct RemoveOnDrop(Option<std::path::PathBuf>);

impl Drop for RemoveOnDrop {
    fn drop(&mut self) {
        if let Some(path) = self.0.take() {
            let _ = std::fs::remove_file(path);
        }
    }
}

/// Makes a stored snapshot the active one (admin): one atomic swap; requests already running
/// finish on the snapshot they started with.
pub async fn snapshots_activate(
    _admin: Admin,
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<Response, Problem> {
    let entry = state.plane.activate(&id).await.map_err(|e| match e {
        ControlError::Store(e) => activation_problem(e),
        e => Problem::from(e),
    })?;
    tracing::info!(snapshot = %entry.snapshot.id(), store = state.plane.backend(), "snapshot activated");
    Ok(axum::Json(info(&entry, Some(entry.snapshot.id()))).into_response())
}

/// The problem of a refused activation: a write the disk refused names the file it was for (the
/// active-snapshot pointer or the activation history; an activation stores no snapshot).
fn activation_problem(e: StoreError) -> Problem {
    use crate::snapshot::store::{ACTIVE_FILE, HISTORY_FILE};
    if let StoreError::Snapshot(SnapshotError::Io { path, source, .. }) = &e {
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let written = if name.contains(HISTORY_FILE) {
            Some((
                HISTORY_FILE,
                "the activation history (activation-history.jsonl)",
            ))
        } else if name.contains(ACTIVE_FILE) {
            Some((
                ACTIVE_FILE,
                "the active-snapshot pointer (active-snapshot, the id a restart comes back on)",
            ))
        } else {
            None
        };
        if let Some((file, what)) = written
            && let Some(problem) = Problem::storage(what, source, &e)
        {
            return problem.with_extension("file", json!(file));
        }
    }
    Problem::from(e)
}
