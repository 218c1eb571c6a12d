//! The snapshot and job routes on a PostgreSQL store (`--store postgres://…`): the handlers in
//! `snapshots.rs` and `jobs.rs` hand over to these when `AppState::fleet` is set. Answers are the
//! same as on the directory store; the database being unreachable is a 503 problem with
//! `Retry-After`.

use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;

use axum::http::{HeaderValue, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use serde_json::json;

use crate::fleet::{Fleet, FleetError, RETRY_AFTER_SECS};
use crate::http::problem::{Problem, types};
use crate::http::routes::jobs::RETRY_AFTER_SECS as QUEUE_RETRY_AFTER_SECS;
use crate::http::routes::snapshots::info;
use crate::http::state::AppState;
use crate::jobs::{JobProgress, JobSpec, JobState};
use crate::snapshot::store::Inserted;

impl From<FleetError> for Problem {
    fn from(e: FleetError) -> Self {
        match e {
            FleetError::Unavailable(_) => Problem::new(
                types::STORE_UNAVAILABLE,
                "Store unavailable",
                StatusCode::SERVICE_UNAVAILABLE,
                "the snapshot and job store (PostgreSQL) is unreachable; /generate keeps \
                 answering from memory; retry this request shortly",
            )
            .with_header(header::RETRY_AFTER, HeaderValue::from(RETRY_AFTER_SECS)),
            FleetError::NotFound { .. } | FleetError::JobNotFound { .. } => {
                Problem::not_found(e.to_string())
            }
            FleetError::Conflict { .. } => Problem::new(
                types::SNAPSHOT_CONFLICT,
                "Snapshot conflict",
                StatusCode::CONFLICT,
                e.to_string(),
            ),
            FleetError::Snapshot(inner) => Problem::from(inner),
            FleetError::JobFinished { .. } => Problem::new(
                types::JOB_FINISHED,
                "Job finished",
                StatusCode::CONFLICT,
                e.to_string(),
            ),
            FleetError::QueueFull { capacity } => Problem::new(
                types::QUEUE_FULL,
                "Queue full",
                StatusCode::TOO_MANY_REQUESTS,
                e.to_string(),
            )
            .with_extension("capacity", json!(capacity))
            .with_header(
                header::RETRY_AFTER,
                HeaderValue::from(QUEUE_RETRY_AFTER_SECS),
            ),
            FleetError::BadUrl(_) | FleetError::Database(_) | FleetError::SchemaTooNew { .. } => {
                Problem::internal(&e)
            }
        }
    }
}

/// `POST /snapshots` on the fleet store.
pub async fn upload(fleet: &Fleet, bytes: Vec<u8>) -> Result<Response, Problem> {
    let (entry, inserted) = fleet.upload(bytes).await?;
    let active = fleet.cache().active_id();
    let status = match inserted {
        Inserted::Created => StatusCode::CREATED,
        Inserted::Unchanged => StatusCode::OK,
    };
    tracing::info!(snapshot = %entry.snapshot.id(), ?inserted, "snapshot uploaded (fleet)");
    let mut response = (status, axum::Json(info(&entry, active.as_deref()))).into_response();
    if let Ok(location) = HeaderValue::from_str(&format!("/snapshots/{}", entry.snapshot.id())) {
        response.headers_mut().insert(header::LOCATION, location);
    }
    Ok(response)
}

/// `POST /snapshots/{id}/activate` on the fleet store: every replica follows.
pub async fn activate(fleet: &Fleet, id: &str) -> Result<Response, Problem> {
    let entry = fleet.activate(id).await?;
    tracing::info!(snapshot = %entry.snapshot.id(), "snapshot activated fleet-wide");
    Ok(axum::Json(info(&entry, Some(entry.snapshot.id()))).into_response())
}

/// `POST /evolve` on the fleet store: queued in the database, run by whichever replica claims it.
pub async fn submit(fleet: &Fleet, spec: JobSpec) -> Result<Response, Problem> {
    let record = fleet.submit(spec).await?;
    tracing::info!(job = %record.id, from = %record.request.from, "evolve job queued (fleet)");
    let mut response = (StatusCode::ACCEPTED, axum::Json(&record)).into_response();
    if let Ok(location) = HeaderValue::from_str(&format!("/jobs/{}", record.id)) {
        response.headers_mut().insert(header::LOCATION, location);
    }
    Ok(response)
}

/// `GET /jobs` on the fleet store.
pub async fn list(fleet: &Fleet) -> Result<Response, Problem> {
    Ok(axum::Json(json!({ "jobs": fleet.jobs().await? })).into_response())
}

/// `GET /jobs/{id}` on the fleet store, with the replica that runs (or ran) it as `owner`.
pub async fn get(fleet: &Fleet, id: &str) -> Result<Response, Problem> {
    let job = fleet.job(id).await?;
    let mut body = serde_json::to_value(&job.record).map_err(|e| Problem::internal(&e))?;
    body["owner"] = json!(job.owner);
    Ok(axum::Json(body).into_response())
}

/// `DELETE /jobs/{id}` on the fleet store.
pub async fn cancel(fleet: &Fleet, id: &str) -> Result<Response, Problem> {
    let record = fleet.cancel(id).await?;
    Ok((StatusCode::ACCEPTED, axum::Json(record)).into_response())
}

/// `GET /jobs/{id}/events` on the fleet store: the record is re-read on every job notification
/// (and every second), so the stream works from any replica.
pub async fn events(
    state: Arc<AppState>,
    fleet: Arc<Fleet>,
    id: String,
) -> Result<Response, Problem> {
    fleet.job(&id).await?;
    struct Watch {
        state: Arc<AppState>,
        fleet: Arc<Fleet>,
        id: String,
        changes: tokio::sync::watch::Receiver<u64>,
        last: Option<(JobState, JobProgress)>,
        done: bool,
    }
    let watch = Watch {
        changes: fleet.job_changes(),
        state,
        fleet,
        id,
        last: None,
        done: false,
    };
    let stream = futures_util::stream::unfold(watch, |mut w| async move {
        if w.done {
            return None;
        }
        loop {
            w.changes.borrow_and_update();
            if let Ok(job) = w.fleet.job(&w.id).await {
                let record = job.record;
                if record.state.is_finished() {
                    w.done = true;
                    let event = Event::default()
                        .event("state")
                        .json_data(&record)
                        .unwrap_or_else(|_| Event::default().event("state").data("{}"));
                    return Some((Ok::<Event, Infallible>(event), w));
                }
                let now = (record.state, record.progress.clone());
                if w.last.as_ref() != Some(&now) {
                    w.last = Some(now);
                    let data = json!({
                        "id": record.id,
                        "state": record.state,
                        "progress": record.progress,
                        "row": record.history.last(),
                    });
                    let event = Event::default().event("progress").data(data.to_string());
                    return Some((Ok(event), w));
                }
            }
            tokio::select! {
                _ = w.changes.changed() => {}
                () = tokio::time::sleep(Duration::from_secs(1)) => {}
                () = w.state.shutdown.cancelled() => return None,
            }
        }
    });
    Ok(Sse::new(stream)
        .keep_alive(KeepAlive::new().interval(Duration::from_secs(15)))
        .into_response())
}
