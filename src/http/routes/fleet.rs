//! The snapshot and job routes on a PostgreSQL store (`--store postgres://…`): the handlers in
//! `snapshots.rs` and `jobs.rs` hand over to these when `AppState::fleet` is set (the job event
//! stream is one loop for both stores, in `jobs.rs`). Answers are the same as on the directory
//! store; the database being unreachable is a 503 problem with `Retry-After`.

use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde_json::json;

use crate::fleet::{Fleet, FleetError, RETRY_AFTER_SECS};
use crate::http::problem::{Problem, types};
use crate::http::routes::jobs::RETRY_AFTER_SECS as QUEUE_RETRY_AFTER_SECS;
use crate::http::routes::snapshots::info;
use crate::jobs::JobSpec;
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
            FleetError::Store(inner) => Problem::from(inner),
            FleetError::JobNotFound { .. } => Problem::not_found(e.to_string()),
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::snapshot::store::StoreError;

    /// The PostgreSQL store refuses a missing or conflicting snapshot as the directory store does:
    /// the same status, type and words.
    #[test]
    fn the_fleet_store_refuses_as_the_directory_store_does() {
        let conflict = || StoreError::Conflict {
            id: "default".into(),
            existing: "sha256:aa".into(),
            incoming: "sha256:bb".into(),
        };
        let cases = [
            (
                FleetError::not_found("nope"),
                StoreError::NotFound { id: "nope".into() },
                StatusCode::NOT_FOUND,
            ),
            (
                FleetError::Store(conflict()),
                conflict(),
                StatusCode::CONFLICT,
            ),
        ];
        for (fleet, store, status) in cases {
            let (fleet, store) = (Problem::from(fleet), Problem::from(store));
            assert_eq!(fleet.status, status);
            assert_eq!(
                (fleet.kind, fleet.title, fleet.status, &fleet.detail),
                (store.kind, store.title, store.status, &store.detail)
            );
        }
        let detail = Problem::from(FleetError::not_found("nope")).detail;
        assert!(detail.contains("no snapshot with id `nope`"), "{detail}");
    }
}
