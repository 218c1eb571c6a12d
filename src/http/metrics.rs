//! Prometheus metrics: per-route request counts and latency histograms (recorded by [`track`]), jobs
//! by state and the active snapshot (set when `/metrics` is rendered).
//!
//! Metric names:
//! - `http_requests_total{method, route, status}` (counter);
//! - `http_request_duration_seconds{method, route}` (histogram, seconds);
//! - `evomotion_jobs{state}` (gauge: jobs in each state);
//! - `evomotion_active_snapshot{id}` (gauge: 1 for the active snapshot, 0 for the others);
//! - `evomotion_snapshots` (gauge: snapshots in the store);
//! - `evomotion_batch_items_abandoned_total` (counter: batch items left uncomputed because their
//!   request timed out or the client went away);
//! - `evomotion_compute_in_flight`, `evomotion_compute_waiting` (gauges: request computations
//!   running under a `--generate-concurrency` permit, and waiting for one; see
//!   [`super::compute`]);
//! - `evomotion_log_lines_dropped_total` (counter: log lines stderr refused, a full log disk or
//!   `2>/dev/full`; see [`crate::telemetry`]).

use std::sync::OnceLock;
use std::time::Instant;

use axum::extract::{MatchedPath, Request};
use axum::http::StatusCode;
use axum::middleware::Next;
use axum::response::Response;
use metrics_exporter_prometheus::{Matcher, PrometheusBuilder, PrometheusHandle};

use super::problem::ProblemCause;

/// Histogram buckets for request latency, seconds (50 µs … 10 s).
const LATENCY_BUCKETS: &[f64] = &[
    0.00005, 0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0,
    2.5, 10.0,
];

static HANDLE: OnceLock<PrometheusHandle> = OnceLock::new();

/// The process-wide Prometheus handle; the first call installs the global recorder (later servers in
/// the same process, as in tests, share it).
pub fn handle() -> PrometheusHandle {
    HANDLE
        .get_or_init(|| {
            let builder = PrometheusBuilder::new();
            let builder = builder
                .set_buckets_for_metric(
                    Matcher::Full("http_request_duration_seconds".to_owned()),
                    LATENCY_BUCKETS,
                )
                .expect("latency buckets are a non-empty constant");
            let recorder = builder.build_recorder();
            let handle = recorder.handle();
            if metrics::set_global_recorder(recorder).is_err() {
                tracing::warn!("a metrics recorder was installed before; /metrics will be empty");
            }
            handle
        })
        .clone()
}

/// Middleware: counts and times every request by its matched route (`unmatched` for 404s, so
/// scanners cannot blow up the label set), and logs the cause of 5xx answers.
pub async fn track(request: Request, next: Next) -> Response {
    let start = Instant::now();
    let method = request.method().as_str().to_owned();
    let route = request
        .extensions()
        .get::<MatchedPath>()
        .map_or_else(|| "unmatched".to_owned(), |m| m.as_str().to_owned());
    let path = request.uri().path().to_owned();
    let response = next.run(request).await;
    let status = response.status();
    let elapsed = start.elapsed().as_secs_f64();
    metrics::counter!(
        "http_requests_total",
        "method" => method.clone(),
        "route" => route.clone(),
        "status" => status.as_str().to_owned()
    )
    .increment(1);
    metrics::histogram!("http_request_duration_seconds", "method" => method.clone(), "route" => route)
        .record(elapsed);
    if status.is_server_error() {
        let cause = response.extensions().get::<ProblemCause>();
        if cause.is_some() || status == StatusCode::INTERNAL_SERVER_ERROR {
            let cause = cause.map_or("", |c| c.0.as_str());
            tracing::error!(%method, %path, status = status.as_u16(), cause, "request failed");
        } else {
            // a 503 without a cause (timeout, not ready, shutting down) is the service protecting
            // itself, not a defect
            tracing::warn!(%method, %path, status = status.as_u16(), "request refused");
        }
    } else {
        tracing::debug!(%method, %path, status = status.as_u16(), seconds = elapsed, "request");
    }
    response
}
