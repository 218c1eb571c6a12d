//! `/snapshots`: list, show, upload (admin), activate (admin, the hot swap).

use std::sync::Arc;

use axum::extract::State;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde_json::{Value, json};

use crate::http::auth::Admin;
use crate::http::json::{Body, Path};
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
                format!("the snapshot file is refused: {e}"),
            ),
            SnapshotError::Io { .. } => Problem::internal(&e),
        }
    }
}

impl From<StoreError> for Problem {
    fn from(e: StoreError) -> Self {
        match e {
            StoreError::NotFound { .. } => Problem::not_found(e.to_string()),
            StoreError::Conflict { .. } | StoreError::PathTaken { .. } => Problem::new(
                types::SNAPSHOT_CONFLICT,
                "Snapshot conflict",
                StatusCode::CONFLICT,
                e.to_string(),
            ),
            StoreError::Snapshot(inner) => Problem::from(inner),
            StoreError::Io { .. } => Problem::internal(&e),
        }
    }
}

/// The list entry of one snapshot.
pub fn info(entry: &Entry, active_id: Option<&str>) -> Value {
    let s = &entry.snapshot;
    json!({
        "id": s.id,
        "created_at": s.created_at,
        "parent_id": s.parent_id,
        "checksum": s.checksum,
        "structure": s.database.spec().to_string(),
        "primitives": s.database.primitives().len(),
        "size_bytes": entry.size_bytes,
        "active": active_id == Some(s.id.as_str()),
    })
}

/// `{"snapshots": [...]}`, by id.
pub async fn snapshots_list(State(state): State<Arc<AppState>>) -> Response {
    let active = state.store.active_id();
    let list: Vec<Value> = state
        .store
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
        .store
        .get(&id)
        .ok_or_else(|| Problem::from(StoreError::NotFound { id }))?;
    let active = state.store.active_id();
    let summary = {
        let snapshot = Arc::clone(&entry.snapshot);
        tokio::task::spawn_blocking(move || snapshot.summary())
            .await
            .map_err(|e| Problem::internal(&e))?
    };
    let mut body = info(&entry, active.as_deref());
    body["description"] = json!(entry.snapshot.description);
    body["summary"] = summary;
    Ok(axum::Json(body).into_response())
}

/// Uploads a snapshot file (admin): verified off the async threads, then written atomically as
/// `<id>.json`. 201 when new, 200 when the identical snapshot is stored already.
pub async fn snapshots_upload(
    _admin: Admin,
    State(state): State<Arc<AppState>>,
    Body(bytes): Body,
) -> Result<Response, Problem> {
    if let Some(fleet) = &state.fleet {
        return super::fleet::upload(fleet, bytes.to_vec()).await;
    }
    let store = Arc::clone(&state.store);
    let (entry, inserted) = tokio::task::spawn_blocking(move || store.insert_bytes(&bytes))
        .await
        .map_err(|e| Problem::internal(&e))??;
    let active = state.store.active_id();
    let status = match inserted {
        Inserted::Created => StatusCode::CREATED,
        Inserted::Unchanged => StatusCode::OK,
    };
    tracing::info!(snapshot = %entry.snapshot.id, ?inserted, "snapshot uploaded");
    let mut response = (status, axum::Json(info(&entry, active.as_deref()))).into_response();
    if let Ok(location) = HeaderValue::from_str(&format!("/snapshots/{}", entry.snapshot.id)) {
        response.headers_mut().insert(header::LOCATION, location);
    }
    Ok(response)
}

/// Makes a stored snapshot the active one (admin): one atomic swap; requests already running
/// finish on the snapshot they started with.
pub async fn snapshots_activate(
    _admin: Admin,
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<Response, Problem> {
    if let Some(fleet) = &state.fleet {
        return super::fleet::activate(fleet, &id).await;
    }
    let store = Arc::clone(&state.store);
    let activated = tokio::task::spawn_blocking(move || store.activate(&id))
        .await
        .map_err(|e| Problem::internal(&e))??;
    tracing::info!(snapshot = %activated.id, "snapshot activated");
    let entry = state.store.get(&activated.id).ok_or_else(|| {
        Problem::from(StoreError::NotFound {
            id: activated.id.clone(),
        })
    })?;
    Ok(axum::Json(info(&entry, Some(activated.id.as_str()))).into_response())
}
