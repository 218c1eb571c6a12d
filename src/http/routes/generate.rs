//! `POST /generate` and `POST /generate/batch`.

use std::sync::Arc;

use axum::extract::State;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use serde_json::json;

use crate::generate::{GenerateError, GenerateRequest, generate};
use crate::http::json::Json;
use crate::http::negotiate::{AnswerFormat, Coding};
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
            | GenerateError::BandOutOfRange { .. }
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
            GenerateError::ExceedsVelocityLimits {
                joint,
                time,
                peak,
                limit,
                duration,
                shortest_duration,
            } => Problem::new(
                types::VELOCITY_LIMIT_EXCEEDED,
                "Velocity limit exceeded",
                StatusCode::UNPROCESSABLE_ENTITY,
                e.to_string(),
            )
            .with_extension("joint", json!(joint))
            .with_extension("time", json!(time))
            .with_extension("peak_velocity", json!(peak))
            .with_extension("velocity_limit", json!(limit))
            .with_extension("duration", json!(duration))
            .with_extension("shortest_duration", json!(shortest_duration)),
            GenerateError::Internal { .. } => Problem::internal(&e),
        }
    }
}

/// One motion for one target, from the active snapshot, computed under the compute admission
/// ([`crate::http::compute`]), as JSON or CBOR ([`AnswerFormat`]: a request whose `Accept` allows
/// neither is refused with 406 before its body is read), in the content coding its
/// `Accept-Encoding` asks for ([`Coding`]).
pub async fn generate_one(
    State(state): State<Arc<AppState>>,
    format: AnswerFormat,
    coding: Coding,
    Json(request): Json<GenerateRequest>,
) -> Result<Response, Problem> {
    let snapshot = state.serving.active().ok_or_else(Problem::not_ready)?;
    // the answer is serialised and coded on the blocking pool too: most of the CPU goes into the
    // JSON of the points, or into the coder
    let body = state
        .compute
        .run(move || {
            generate(&snapshot, &request).map(|answer| {
                let body = match format {
                    AnswerFormat::Json => answer.to_json().map_err(EncodeError::Json),
                    AnswerFormat::Cbor => answer.to_cbor().map_err(EncodeError::Cbor),
                }?;
                coding.encode(body, format).map_err(EncodeError::Coding)
            })
        })
        .await??
        .map_err(|e| Problem::internal(&e))?;
    Ok(answer(body, format, coding))
}

/// An answer's body, already in `coding`, with its `Content-Type`, its `Content-Encoding` and
/// `Vary: accept, accept-encoding` (the form and the coding depend on them; the compression
/// layer leaves a body that has a `Content-Encoding` as it is, and adds `accept-encoding` to the
/// `Vary` of one it passes through uncoded).
fn answer(body: Vec<u8>, format: AnswerFormat, coding: Coding) -> Response {
    let mut response = body.into_response();
    let headers = response.headers_mut();
    headers.insert(header::CONTENT_TYPE, format.content_type());
    match coding.content_encoding() {
        Some(value) => {
            headers.insert(header::CONTENT_ENCODING, value);
            headers.insert(
                header::VARY,
                HeaderValue::from_static("accept, accept-encoding"),
            );
        }
        None => {
            headers.insert(header::VARY, HeaderValue::from_static("accept"));
        }
    }
    response
}

/// An answer that could not be written (never for an answer whose numbers are all finite).
#[derive(Debug, thiserror::Error)]
enum EncodeError {
    #[error("writing the answer as JSON")]
    Json(#[from] serde_json::Error),
    #[error("writing the answer as CBOR")]
    Cbor(#[from] ciborium::ser::Error<std::io::Error>),
    #[error("coding the answer: {0}")]
    Coding(std::io::Error),
}

/// Many requests, answered in order from one snapshot, each `{"ok": answer}` or
/// `{"error": problem}` (a request the generator refuses); a request that does not have the shape
/// of a generate request refuses the whole batch (422 naming its index), and so do answers that
/// would hold more than [`MAX_BATCH_POINTS`] points in all. Each item is computed under its own
/// compute permit ([`crate::http::compute`]). When the request times out or the client goes away,
/// the remaining items are not computed (counted in [`ABANDONED_ITEMS_METRIC`]). JSON or CBOR as
/// for `POST /generate`; in CBOR, `{"results": [...]}` is a map holding an array of known length.
pub async fn generate_batch(
    State(state): State<Arc<AppState>>,
    format: AnswerFormat,
    coding: Coding,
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
    let snapshot = state.serving.active().ok_or_else(Problem::not_ready)?;
    // dropping this handler (request timeout, client gone) drops the guard, which counts the
    // items not yet computed; the item under way finishes on the blocking pool (with its permit)
    let mut left = Unfinished(count);
    // each answer is serialised as soon as it is made, so the batch holds its JSON (or CBOR) only
    let mut body = Vec::with_capacity(64 * 1024);
    match format {
        AnswerFormat::Json => body.extend_from_slice(b"{\"results\":["),
        AnswerFormat::Cbor => cbor_results_head(count, &mut body),
    }
    let mut points = 0usize;
    for (i, request) in requests.into_iter().enumerate() {
        let snapshot = Arc::clone(&snapshot);
        // one permit per item (see crate::http::compute): the batch queues again for each
        let computed = state
            .compute
            .run(move || batch_item(i, &snapshot, &request, format))
            .await;
        let (item_points, item) = match computed {
            Ok((item_points, Ok(item))) => (item_points, item),
            // a failure, not an abandonment: nothing is counted as skipped
            Ok((_, Err(e))) => {
                left.0 = 0;
                return Err(Problem::internal(&e));
            }
            Err(problem) => {
                left.0 = 0;
                return Err(problem);
            }
        };
        left.0 -= 1;
        points += item_points;
        if points > MAX_BATCH_POINTS {
            left.0 = 0;
            return Err(Problem::invalid_request(format!(
                "the batch's answers would hold more than {MAX_BATCH_POINTS} trajectory points \
                 in all (requests[0..={i}] make {points}); split the batch or lower rate_hz or \
                 duration"
            ))
            .with_extension("index", json!(i))
            .with_extension("max_points", json!(MAX_BATCH_POINTS)));
        }
        if i > 0 && format == AnswerFormat::Json {
            body.push(b',');
        }
        body.extend_from_slice(&item);
    }
    if format == AnswerFormat::Json {
        body.extend_from_slice(b"]}");
    }
    let body = match coding {
        Coding::Identity => body,
        _ => state
            .compute
            .run(move || coding.encode(body, format))
            .await?
            .map_err(|e| Problem::internal(&EncodeError::Coding(e)))?,
    };
    Ok(answer(body, format, coding))
}

/// One batch item, computed and serialised: its answer's point count (0 for a refusal) and its
/// JSON or CBOR, `{"ok": answer}` or `{"error": problem}`.
fn batch_item(
    index: usize,
    snapshot: &crate::snapshot::Snapshot,
    request: &GenerateRequest,
    format: AnswerFormat,
) -> (usize, Result<Vec<u8>, EncodeError>) {
    match generate(snapshot, request) {
        Ok(answer) => (
            answer.points.len(),
            encode(&BatchOk { ok: &answer }, format),
        ),
        Err(e) => {
            let problem = Problem::from(e);
            if let Some(cause) = &problem.cause {
                tracing::error!(index, cause, "batch item failed");
            }
            (0, encode(&BatchErr { error: &problem }, format))
        }
    }
}

fn encode<T: serde::Serialize>(value: &T, format: AnswerFormat) -> Result<Vec<u8>, EncodeError> {
    match format {
        AnswerFormat::Json => serde_json::to_vec(value).map_err(EncodeError::Json),
        AnswerFormat::Cbor => {
            let mut out = Vec::new();
            ciborium::into_writer(value, &mut out).map_err(EncodeError::Cbor)?;
            Ok(out)
        }
    }
}

/// The head of a CBOR batch, before its items: a map of one member, `results`, an array of
/// `count` items (RFC 8949 §3: major type 5 of length 1, a text string, major type 4 of length
/// `count`).
fn cbor_results_head(count: usize, out: &mut Vec<u8>) {
    out.push(0xa1);
    out.push(0x60 | 7);
    out.extend_from_slice(b"results");
    let count = count as u64;
    match count {
        0..=23 => out.push(0x80 | count as u8),
        24..=0xff => out.extend_from_slice(&[0x98, count as u8]),
        0x100..=0xffff => {
            out.push(0x99);
            out.extend_from_slice(&(count as u16).to_be_bytes());
        }
        0x1_0000..=0xffff_ffff => {
            out.push(0x9a);
            out.extend_from_slice(&(count as u32).to_be_bytes());
        }
        _ => {
            out.push(0x9b);
            out.extend_from_slice(&count.to_be_bytes());
        }
    }
}

/// Most trajectory points the answers of one batch may hold in all (ten full-size answers), so a
/// small request cannot make the service build gigabytes of JSON.
pub const MAX_BATCH_POINTS: usize = 10 * crate::generate::LIMITS.max_points;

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

/// The items of a batch not yet computed; counted in [`ABANDONED_ITEMS_METRIC`] if the batch is
/// dropped before they are (see [`generate_batch`]).
struct Unfinished(usize);

impl Drop for Unfinished {
    fn drop(&mut self) {
        let skipped = self.0;
        if skipped > 0 {
            metrics::counter!(ABANDONED_ITEMS_METRIC).increment(skipped as u64);
            tracing::info!(
                skipped,
                "batch abandoned: its request timed out or its client went away"
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cbor_batch_head_is_a_map_of_results_with_an_array_of_the_count() {
        for count in [0usize, 1, 23, 24, 255, 256, 65_535, 65_536] {
            let mut body = Vec::new();
            cbor_results_head(count, &mut body);
            // `count` nulls
            body.resize(body.len() + count, 0xf6);
            let value: ciborium::Value = ciborium::from_reader(body.as_slice()).unwrap();
            let map = value.as_map().expect("a map");
            assert_eq!(map.len(), 1);
            assert_eq!(map[0].0.as_text(), Some("results"));
            assert_eq!(map[0].1.as_array().expect("an array").len(), count);
        }
    }
}
