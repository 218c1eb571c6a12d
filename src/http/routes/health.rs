//! `/healthz`, `/readyz`, `/metrics`, `/openapi.json`.

use std::sync::Arc;
use std::sync::atomic::Ordering;

use axum::extract::State;
use axum::http::{HeaderValue, header};
use axum::response::{IntoResponse, Response};
use serde_json::json;

use crate::http::problem::Problem;
use crate::http::state::AppState;

/// Liveness: 200 while the process serves.
pub async fn healthz() -> Response {
    axum::Json(json!({ "status": "ok" })).into_response()
}

/// Readiness: 200 with the active snapshot's id once one is active, else a 503 problem; a 503 too
/// from the shutdown signal on, through the drain (`--drain-secs`, when the service still serves)
/// and the grace period.
pub async fn readyz(State(state): State<Arc<AppState>>) -> Result<Response, Problem> {
    if state.shutdown.is_cancelled() || state.draining.load(Ordering::Relaxed) {
        return Err(Problem::new(
            crate::http::problem::types::SHUTTING_DOWN,
            "Shutting down",
            axum::http::StatusCode::SERVICE_UNAVAILABLE,
            "the service is shutting down; send requests to another instance",
        ));
    }
    let active = state.serving.active().ok_or_else(Problem::not_ready)?;
    let mut body = json!({
        "status": "ready",
        "snapshot": { "id": active.id(), "checksum": active.checksum() },
    });
    // a replica of a shared store says which it is and whether the store answers
    if let Some(replica) = state.plane.replica() {
        // degraded, not unready: /generate still answers from the snapshot in memory
        let healthy = state.plane.is_healthy();
        if !healthy {
            body["status"] = json!("degraded");
        }
        body["store"] = json!({
            "backend": state.plane.backend(),
            "healthy": healthy,
            "replica": replica,
        });
    }
    Ok(axum::Json(body).into_response())
}

/// Prometheus text exposition: request metrics plus jobs by state and the active snapshot.
pub async fn metrics(State(state): State<Arc<AppState>>) -> Response {
    let plane = &state.plane;
    let up = plane.is_healthy();
    // counts across the store; left as they were while it is unreachable
    if up && let Ok(counts) = plane.job_counts().await {
        for (job_state, count) in counts {
            metrics::gauge!("evomotion_jobs", "state" => job_state.as_str()).set(count as f64);
        }
    }
    metrics::gauge!("evomotion_store_up", "backend" => plane.backend()).set(if up {
        1.0
    } else {
        0.0
    });
    metrics::counter!("evomotion_log_lines_dropped_total")
        .absolute(crate::telemetry::dropped_log_lines());
    let active = state.serving.active_id();
    let entries = state.serving.list();
    metrics::gauge!("evomotion_snapshots").set(entries.len() as f64);
    for entry in &entries {
        let is_active = active.as_deref() == Some(entry.snapshot.id());
        metrics::gauge!("evomotion_active_snapshot", "id" => entry.snapshot.id().to_string())
            .set(if is_active { 1.0 } else { 0.0 });
        if let Some(replica) = plane.replica() {
            metrics::gauge!(
                "evomotion_replica_active_snapshot",
                "replica" => replica.to_owned(),
                "id" => entry.snapshot.id().to_string()
            )
            .set(if is_active { 1.0 } else { 0.0 });
        }
    }
    state.metrics.run_upkeep();
    let mut response = state.metrics.render().into_response();
    response.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("text/plain; version=0.0.4; charset=utf-8"),
    );
    response
}

/// The OpenAPI document (`openapi/openapi.yaml`) as JSON.
pub async fn openapi(State(state): State<Arc<AppState>>) -> Response {
    let mut response = state.openapi.clone().into_response();
    response.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/json"),
    );
    response
}
