//! `POST /evolve` (admin) and `/jobs`: list, show, cancel (admin), server-sent events.

use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;

use axum::extract::State;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use serde_json::json;
use tokio::sync::watch;

use crate::database::StructureSpec;
use crate::evolve::{EvolveOptions, MAX_GENERATIONS, OperatorName, check_generations};
use crate::http::auth::Admin;
use crate::http::json::{Json, Path};
use crate::http::problem::{Problem, retry_after, types};
use crate::http::state::AppState;
use crate::jobs::{JobError, JobProgress, JobSpec, JobState};

/// Body of `POST /evolve`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvolveBody {
    /// Snapshot to evolve; default the active one.
    pub from: Option<String>,
    /// Generation limit, 1..=1000 (or the service's `--max-generations`); default 6 (or that
    /// maximum when it is smaller).
    pub generations: Option<u32>,
    /// Structure to restructure to first (`general:6`, `clustered:3x2x1:3`, `type1`, `type2`).
    pub structure: Option<String>,
    /// Recorded in the job's request and the evolved snapshot's parameters, default 0; it changes
    /// nothing (the evolution draws no random numbers) and is accepted so that clients that send
    /// it keep working.
    pub seed: Option<u64>,
    /// Stop when the relative improvement of a generation falls below this; default 1e-4.
    pub tolerance: Option<f64>,
    /// The hand band, mm (0 < x ≤ 1000); default the operator's
    /// ([`OperatorName::default_band_mm`]: 20, 3 or 1) times the source database's length scale
    /// (1 on the default robot).
    pub max_path_deviation_mm: Option<f64>,
    /// The genetic operator, `line` (default), `polish` or `redundancy` ([`OperatorName`]).
    pub operator: Option<String>,
    /// With `operator: redundancy`, 0 to 1: the hand blend
    /// ([`crate::evolve::PolishSettings::hand_blend`]); default none (as 1).
    pub hand_blend: Option<f64>,
    /// Activate the evolved snapshot when the job succeeds; default false.
    pub activate: Option<bool>,
}

/// 429 `queue-full`: `capacity` jobs are waiting (or running) already; retry after
/// [`retry_after::JOB_QUEUE_FULL_SECS`].
pub fn queue_full(capacity: usize, detail: String) -> Problem {
    Problem::new(
        types::QUEUE_FULL,
        "Queue full",
        StatusCode::TOO_MANY_REQUESTS,
        detail,
    )
    .with_extension("capacity", json!(capacity))
    .with_header(
        header::RETRY_AFTER,
        HeaderValue::from(retry_after::JOB_QUEUE_FULL_SECS),
    )
}

impl From<JobError> for Problem {
    fn from(e: JobError) -> Self {
        match &e {
            JobError::NotFound { .. } => Problem::not_found(e.to_string()),
            JobError::QueueFull { capacity } => queue_full(*capacity, e.to_string()),
            JobError::Finished { .. } => Problem::new(
                types::JOB_FINISHED,
                "Job finished",
                StatusCode::CONFLICT,
                e.to_string(),
            ),
            JobError::ShuttingDown => Problem::new(
                types::SHUTTING_DOWN,
                "Shutting down",
                StatusCode::SERVICE_UNAVAILABLE,
                e.to_string(),
            ),
            JobError::Io { source, .. } => Problem::storage("the job record", source, &e)
                .unwrap_or_else(|| Problem::internal(&e)),
            JobError::Spawn { .. } => Problem::internal(&e),
        }
    }
}

/// Starts an evolve job (admin): 202 with the job and `Location: /jobs/{id}`; 429 when the queue
/// is full.
pub async fn jobs_create(
    _admin: Admin,
    State(state): State<Arc<AppState>>,
    Json(body): Json<EvolveBody>,
) -> Result<Response, Problem> {
    let max = state.config.max_generations.min(MAX_GENERATIONS);
    let defaults = EvolveOptions::default();
    let generations = body.generations.unwrap_or(defaults.generations.min(max));
    let generations = check_generations(
        i64::from(generations),
        max,
        Some("this service's --max-generations"),
    )
    .map_err(|e| {
        Problem::invalid_request(e.to_string()).with_extension("max_generations", json!(max))
    })?;
    let tolerance = body.tolerance.unwrap_or(defaults.tolerance);
    if !(tolerance.is_finite() && (0.0..=1.0).contains(&tolerance)) {
        return Err(Problem::invalid_request(format!(
            "tolerance must be a number from 0 to 1, got {tolerance}"
        )));
    }
    if let Some(band) = body.max_path_deviation_mm
        && !(band.is_finite() && band > 0.0 && band <= 1000.0)
    {
        return Err(Problem::invalid_request(format!(
            "max_path_deviation_mm must be a number above 0 and at most 1000 (mm), got {band}"
        )));
    }
    let operator = match &body.operator {
        Some(text) => text
            .parse::<OperatorName>()
            .map_err(Problem::invalid_request)?,
        None => OperatorName::Line,
    };
    operator
        .check_hand_blend(body.hand_blend)
        .map_err(|e| Problem::invalid_request(e.to_string()))?;
    let structure = match &body.structure {
        Some(text) => Some(text.parse::<StructureSpec>().map_err(|e| {
            Problem::invalid_request(format!(
                "structure `{text}` is not usable: {e}; use e.g. `general:6`, `clustered:3x2x1:3`, \
                 `type1` or `type2`"
            ))
        })?),
        None => None,
    };
    let source =
        match &body.from {
            Some(id) => state
                .serving
                .get(id)
                .ok_or_else(|| {
                    Problem::not_found(format!(
                        "no snapshot with id `{id}` to evolve from; GET /snapshots lists the ids"
                    ))
                })?
                .snapshot,
            None => state.serving.active().ok_or_else(Problem::not_ready)?,
        };
    // the default band follows the robot (`EvolveOptions::band_follows_robot`); the job records
    // it in mm
    let band = body.max_path_deviation_mm.unwrap_or_else(|| {
        let default_band = operator.default_band_mm();
        EvolveOptions {
            max_path_deviation_mm: Some(default_band),
            ..defaults.clone()
        }
        .for_database(source.database())
        .max_path_deviation_mm
        .unwrap_or(default_band)
    });
    let spec = JobSpec {
        from: source.id().to_string(),
        generations,
        structure,
        seed: body.seed.unwrap_or(0),
        tolerance,
        max_path_deviation_mm: Some(band),
        operator,
        hand_blend: body.hand_blend,
        activate: body.activate.unwrap_or(false),
    };
    let record = state.plane.submit(spec, source).await?;
    tracing::info!(job = %record.id, from = %record.request.from, "evolve job admitted");
    let mut response = (StatusCode::ACCEPTED, axum::Json(&record)).into_response();
    if let Ok(location) = HeaderValue::from_str(&format!("/jobs/{}", record.id)) {
        response.headers_mut().insert(header::LOCATION, location);
    }
    Ok(response)
}

/// `{"jobs": [...]}`, oldest first.
pub async fn jobs_list(State(state): State<Arc<AppState>>) -> Result<Response, Problem> {
    Ok(axum::Json(json!({ "jobs": state.plane.jobs().await? })).into_response())
}

/// One job's record; on the PostgreSQL store with the replica that runs (or ran) it as `owner`.
pub async fn jobs_get(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<Response, Problem> {
    Ok(axum::Json(state.plane.job(&id).await?).into_response())
}

/// Cancels a queued or running job (admin): 202 with the record (a running job turns
/// `cancelled` when the evolution next checks its flag); 409 for a finished job.
pub async fn jobs_cancel(
    _admin: Admin,
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<Response, Problem> {
    let record = state.plane.cancel(&id).await?;
    Ok((StatusCode::ACCEPTED, axum::Json(record)).into_response())
}

struct EventWatch {
    /// Its place among the open streams (freed when the stream ends).
    _permit: crate::http::edge::StreamPermit,
    /// Keeps its connection from being closed to make room at the connection cap.
    _busy: Option<crate::http::edge::BusyGuard>,
    state: Arc<AppState>,
    id: String,
    changes: watch::Receiver<u64>,
    /// Period of the re-read without a change signal, if the plane needs one.
    recheck: Option<Duration>,
    last: Option<(JobState, JobProgress)>,
    done: bool,
}

/// Server-sent events of a job: a `progress` event whenever its state or progress changes, then
/// one `state` event with the final record, then the stream ends. 503 with `Retry-After` beyond
/// `--max-event-streams` open streams, or `--max-event-streams-per-job` on this job. The same
/// stream on both stores: the record is read again on every change signal of the control plane
/// (on the PostgreSQL store a notification from any replica, so it works from every replica) and
/// every [`crate::control::JobWatch::recheck`], and a store that cannot answer for a moment is
/// waited for.
pub async fn jobs_events(
    State(state): State<Arc<AppState>>,
    conn: Option<axum::Extension<Arc<crate::http::edge::ConnState>>>,
    Path(id): Path<String>,
) -> Result<Response, Problem> {
    let crate::control::JobWatch { changes, recheck } = state.plane.watch_job(&id).await?;
    let permit = state.streams.admit(&id)?;
    let watch = EventWatch {
        _permit: permit,
        _busy: conn.map(|axum::Extension(c)| c.busy()),
        state,
        id,
        changes,
        recheck,
        last: None,
        done: false,
    };
    let stream = futures_util::stream::unfold(watch, |mut w| async move {
        if w.done {
            return None;
        }
        loop {
            w.changes.borrow_and_update();
            match w.state.plane.job(&w.id).await.map(|view| view.record) {
                // it no longer exists: the stream ends
                Err(e) if e.is_job_not_found() => return None,
                // the store cannot answer now (the database is down): wait and read again
                Err(_) => {}
                Ok(record) if record.state.is_finished() => {
                    w.done = true;
                    let event = Event::default()
                        .event("state")
                        .json_data(&record)
                        .unwrap_or_else(|_| Event::default().event("state").data("{}"));
                    return Some((Ok::<Event, Infallible>(event), w));
                }
                Ok(record) => {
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
            }
            tokio::select! {
                changed = w.changes.changed() => if changed.is_err() { return None },
                () = wait_for(w.recheck) => {}
                () = w.state.shutdown.cancelled() => return None,
            }
        }
    });
    Ok(Sse::new(stream)
        .keep_alive(KeepAlive::new().interval(Duration::from_secs(15)))
        .into_response())
}

/// Waits `period`, or for ever without one.
async fn wait_for(period: Option<Duration>) {
    match period {
        Some(period) => tokio::time::sleep(period).await,
        None => std::future::pending().await,
    }
}
