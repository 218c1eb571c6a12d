//! `POST /generate` and `POST /generate/batch`.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use axum::extract::State;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use serde_json::json;

use crate::generate::{GenerateError, GenerateRequest, generate};
use crate::http::json::Json;
use crate::http::problem::{Problem, types};
use crate::http::state::AppState;

/// Most requests one batch may hold.
pub const MAX_BATCH: usize = 256;

/// Body of `POST /generate/batch`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BatchRequest {
    /// The requests, each as for `POST /generate`, kept as their raw text so that each is parsed
    /// as `POST /generate` parses its body (a duplicate key is refused, not the last one kept).
    pub requests: Vec<Box<serde_json::value::RawValue>>,
}

impl From<GenerateError> for Problem {
    fn from(e: GenerateError) -> Self {
        match &e {
            GenerateError::NonFinite { .. }
            | GenerateError::Dimension { .. }
            | GenerateError::DurationOutOfRange { .. }
            | GenerateError::RateOutOfRange { .. }
            | GenerateError::TooManyPoints { .. }
            | GenerateError::StartOutsideLimits { .. }
            | GenerateError::StartVelocityOutOfRange { .. }
            | GenerateError::EndVelocityOutOfRange { .. }
            | GenerateError::TargetTooFar { .. } => Problem::invalid_request(e.to_string()),
            GenerateError::Unreachable { .. }
            | GenerateError::LeavesJointLimits { .. }
            | GenerateError::EmptySelection => Problem::new(
                types::GENERATION_FAILED,
                "Generation failed",
                StatusCode::UNPROCESSABLE_ENTITY,
                e.to_string(),
            ),
            GenerateError::Internal { .. } => Problem::internal(&e),
        }
    }
}

/// One motion for one target, from the active snapshot.
pub async fn generate_one(
    State(state): State<Arc<AppState>>,
    Json(request): Json<GenerateRequest>,
) -> Result<Response, Problem> {
    let snapshot = state.store.active().ok_or_else(Problem::not_ready)?;
    if state.config.generate_offload {
        // the answer is serialised here too: most of the CPU goes into the JSON of the points
        let permit = Arc::clone(&state.compute)
            .acquire_owned()
            .await
            .map_err(|e| Problem::internal(&e))?;
        let body = tokio::task::spawn_blocking(move || {
            let _permit = permit;
            generate(&snapshot, &request).map(|answer| serde_json::to_vec(&answer))
        })
        .await
        .map_err(|e| Problem::internal(&e))??
        .map_err(|e| Problem::internal(&e))?;
        let mut response = body.into_response();
        response.headers_mut().insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/json"),
        );
        return Ok(response);
    }
    // inline: saves the hop to the blocking pool, but holds an async worker (benches/README.md)
    let answer = generate(&snapshot, &request)?;
    Ok(axum::Json(answer).into_response())
}

/// Many requests, answered in order from one snapshot, each `{"ok": answer}` or
/// `{"error": problem}` (a request the generator refuses); a request that does not have the shape
/// of a generate request refuses the whole batch (422 naming its index), and so do answers that
/// would hold more than [`MAX_BATCH_POINTS`] points in all. When the request times out or the
/// client goes away, the remaining items are not computed (counted in [`ABANDONED_ITEMS_METRIC`]).
pub async fn generate_batch(
    State(state): State<Arc<AppState>>,
    Json(batch): Json<BatchRequest>,
) -> Result<Response, Problem> {
    let count = batch.requests.len();
    if count == 0 || count > MAX_BATCH {
        return Err(Problem::invalid_request(format!(
            "requests must hold 1 to {MAX_BATCH} requests, got {count}; split larger batches"
        ))
        .with_extension("max_requests", json!(MAX_BATCH)));
    }
    // the shape of every request is checked first: a malformed item refuses the whole batch
    let mut requests = Vec::with_capacity(count);
    for (i, value) in batch.requests.into_iter().enumerate() {
        match serde_json::from_str::<GenerateRequest>(value.get()) {
            Ok(request) => requests.push(request),
            Err(e) => {
                return Err(Problem::invalid_request(format!(
                    "requests[{i}] does not fit the generate request: {e}"
                ))
                .with_extension("index", json!(i)));
            }
        }
    }
    let snapshot = state.store.active().ok_or_else(Problem::not_ready)?;
    // dropping this handler (request timeout, client gone) drops the guard, which stops the
    // blocking work before its next item instead of computing answers nobody reads
    let abandoned = Arc::new(AtomicBool::new(false));
    let _guard = AbandonOnDrop(Arc::clone(&abandoned));
    let ended = tokio::task::spawn_blocking(move || {
        // each answer is serialised as soon as it is made, so the batch holds its JSON only
        let mut body = Vec::with_capacity(64 * 1024);
        body.extend_from_slice(b"{\"results\":[");
        let mut points = 0usize;
        for (i, request) in requests.iter().enumerate() {
            if abandoned.load(Ordering::Relaxed) {
                let skipped = count - i;
                metrics::counter!(ABANDONED_ITEMS_METRIC).increment(skipped as u64);
                tracing::info!(
                    done = i,
                    skipped,
                    "batch abandoned: its request timed out or its client went away"
                );
                return BatchEnd::Abandoned;
            }
            if i > 0 {
                body.push(b',');
            }
            let written = match generate(&snapshot, request) {
                Ok(answer) => {
                    points += answer.points.len();
                    if points > MAX_BATCH_POINTS {
                        return BatchEnd::TooManyPoints { index: i, points };
                    }
                    serde_json::to_writer(&mut body, &BatchOk { ok: &answer })
                }
                Err(e) => {
                    let problem = Problem::from(e);
                    if let Some(cause) = &problem.cause {
                        tracing::error!(index = i, cause, "batch item failed");
                    }
                    serde_json::to_writer(&mut body, &BatchErr { error: &problem })
                }
            };
            if let Err(e) = written {
                return BatchEnd::Failed(e);
            }
        }
        body.extend_from_slice(b"]}");
        BatchEnd::Done(body)
    })
    .await
    .map_err(|e| Problem::internal(&e))?;
    match ended {
        BatchEnd::Done(body) => {
            let mut response = body.into_response();
            response.headers_mut().insert(
                header::CONTENT_TYPE,
                HeaderValue::from_static("application/json"),
            );
            Ok(response)
        }
        BatchEnd::TooManyPoints { index, points } => Err(Problem::invalid_request(format!(
            "the batch's answers would hold more than {MAX_BATCH_POINTS} trajectory points in all \
             (requests[0..={index}] make {points}); split the batch or lower rate_hz or duration"
        ))
        .with_extension("index", json!(index))
        .with_extension("max_points", json!(MAX_BATCH_POINTS))),
        BatchEnd::Failed(e) => Err(Problem::internal(&e)),
        // only once the guard is dropped, i.e. when nobody awaits this any more
        BatchEnd::Abandoned => Err(Problem::internal(&std::io::Error::other(
            "batch abandoned while awaited",
        ))),
    }
}

/// Most trajectory points the answers of one batch may hold in all (ten full-size answers), so a
/// small request cannot make the service build gigabytes of JSON.
pub const MAX_BATCH_POINTS: usize = 10 * crate::generate::LIMITS.max_points;

/// How the blocking part of a batch ended.
enum BatchEnd {
    /// The whole answer body.
    Done(Vec<u8>),
    /// The points budget ran out at item `index`.
    TooManyPoints { index: usize, points: usize },
    /// An answer did not serialise.
    Failed(serde_json::Error),
    /// Nobody awaits the answer any more.
    Abandoned,
}

#[derive(serde::Serialize)]
struct BatchOk<'a> {
    ok: &'a crate::generate::GenerateResponse,
}

#[derive(serde::Serialize)]
struct BatchErr<'a> {
    error: &'a Problem,
}

/// Counter of batch items left uncomputed because their request timed out or the client went away.
pub const ABANDONED_ITEMS_METRIC: &str = "evomotion_batch_items_abandoned_total";

/// Sets its flag when dropped (see [`generate_batch`]).
struct AbandonOnDrop(Arc<AtomicBool>);

impl Drop for AbandonOnDrop {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
    }
}
