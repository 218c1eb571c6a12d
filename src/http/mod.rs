//! The HTTP service: a thin axum layer over the core (the only module that names axum).
//!
//! [`router`] builds every route from one table ([`routes()`] lists it, and the contract test holds it
//! to `openapi/openapi.yaml`); [`serve`] runs it with graceful shutdown. Every error is a
//! [`Problem`]; every request takes the active snapshot once at its start.

pub mod auth;
pub mod compute;
pub mod control;
pub mod edge;
pub mod json;
pub mod metrics;
pub mod negotiate;
pub mod problem;
pub mod reports;
pub mod routes;
pub mod state;

use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use axum::Router;
use axum::extract::{ConnectInfo, DefaultBodyLimit, Request, State};
use axum::handler::Handler;
use axum::http::{HeaderValue, Method, StatusCode, Uri, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{MethodFilter, on};
use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
use hyper_util::server::conn::auto::Builder as ConnectionBuilder;
use hyper_util::service::TowerToHyperService;
use tower::ServiceExt as _;
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::compression::{CompressionLayer, CompressionLevel};

pub use problem::Problem;
pub use state::{AppState, StartupError};

/// One routed path and method.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RouteEntry {
    /// Path template as in the OpenAPI document (`/jobs/{id}`).
    pub path: &'static str,
    /// The method.
    pub method: Method,
}

struct Table {
    router: Router<Arc<AppState>>,
    routes: Vec<RouteEntry>,
}

impl Table {
    fn at<H, T>(mut self, method: Method, path: &'static str, handler: H) -> Self
    where
        H: Handler<T, Arc<AppState>>,
        T: 'static,
    {
        self.router = self.router.route(path, on(filter(&method), handler));
        self.routes.push(RouteEntry { path, method });
        self
    }

    fn at_limited<H, T>(
        mut self,
        method: Method,
        path: &'static str,
        handler: H,
        limit: usize,
    ) -> Self
    where
        H: Handler<T, Arc<AppState>>,
        T: 'static,
    {
        self.router = self.router.route(
            path,
            on(filter(&method), handler).layer(DefaultBodyLimit::max(limit)),
        );
        self.routes.push(RouteEntry { path, method });
        self
    }
}

fn filter(method: &Method) -> MethodFilter {
    MethodFilter::try_from(method.clone()).expect("route table uses standard methods")
}

fn table(upload_limit: usize) -> Table {
    use routes::{generate, health, jobs, report, snapshots};
    let t = Table {
        router: Router::new(),
        routes: Vec::new(),
    };
    t.at(Method::GET, "/healthz", health::healthz)
        .at(Method::GET, "/readyz", health::readyz)
        .at(Method::GET, "/metrics", health::metrics)
        .at(Method::GET, "/openapi.json", health::openapi)
        .at(Method::POST, "/generate", generate::generate_one)
        .at(Method::POST, "/generate/batch", generate::generate_batch)
        .at(Method::POST, "/evolve", jobs::jobs_create)
        .at(Method::GET, "/jobs", jobs::jobs_list)
        .at(Method::GET, "/jobs/{id}", jobs::jobs_get)
        .at(Method::DELETE, "/jobs/{id}", jobs::jobs_cancel)
        .at(Method::GET, "/jobs/{id}/events", jobs::jobs_events)
        .at(Method::GET, "/snapshots", snapshots::snapshots_list)
        .at_limited(
            Method::POST,
            "/snapshots",
            snapshots::snapshots_upload,
            upload_limit,
        )
        // a static segment: matched before `/snapshots/{id}`, and a snapshot whose id is
        // `active` keeps every `/snapshots/{id}/…` route (the router backtracks)
        .at(
            Method::GET,
            "/snapshots/active/history",
            snapshots::snapshots_history,
        )
        .at(Method::GET, "/snapshots/{id}", snapshots::snapshots_get)
        .at(
            Method::POST,
            "/snapshots/{id}/activate",
            snapshots::snapshots_activate,
        )
        .at(
            Method::GET,
            "/snapshots/{id}/report",
            report::snapshots_report,
        )
        .at(
            Method::GET,
            "/snapshots/{id}/report/plots/{name}",
            report::snapshots_report_plot,
        )
}

/// Every routed path and method (HEAD is implied by GET and not listed).
pub fn routes() -> Vec<RouteEntry> {
    table(1).routes
}

/// The application: routes, fallbacks (404 and 405 as problems), body limit, request timeout,
/// content coding (zstd or gzip when the request's `Accept-Encoding` asks for it, none otherwise;
/// [`negotiate`]), panic catcher, metrics.
pub fn router(state: Arc<AppState>) -> Router {
    let body_limit = state.config.body_limit_bytes;
    table(state.config.upload_limit_bytes)
        .router
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(DefaultBodyLimit::max(body_limit))
        .layer(middleware::from_fn_with_state(Arc::clone(&state), timeout))
        .layer(compression())
        .layer(middleware::from_fn(negotiate::acceptable_encoding))
        .layer(middleware::from_fn(close_after_chunked))
        .layer(middleware::from_fn(metrics::track))
        .layer(CatchPanicLayer::custom(panic_problem))
        .with_state(state)
}

/// The content codings of answers: zstd and gzip at their fastest levels (1), only when the
/// request's `Accept-Encoding` asks for one (an answer to a request without it passes through
/// untouched), never for event streams or bodies under 32 bytes (tower-http's default predicate).
/// The motion answers come to it already coded by their handler, in the coding this layer
/// would choose ([`negotiate::Coding`]), and pass through.
/// Level 1 rather than the libraries' defaults (zstd 3, gzip 6): on the 1 s, 100 Hz answer zstd 1
/// is smaller than zstd 3 for JSON and within 0.2 % for CBOR, gzip 1 within 3 % of gzip 6, and
/// either takes a fraction of the time, which on a LAN is the scarcer resource
/// (benches/README.md).
fn compression() -> CompressionLayer {
    CompressionLayer::new()
        .no_br()
        .no_deflate()
        .quality(CompressionLevel::Fastest)
}

/// Serves `state` on `listener` until `shutdown` resolves, then drains: `/readyz` answers 503 while
/// connections are still accepted and served for `--drain-secs` (so a load balancer's health checks
/// take the service out of rotation before its listener closes), then stops accepting, lets in-flight
/// requests finish, ends event streams, and stops the jobs ([`crate::control::ControlPlane::shutdown`]).
/// Connections get the configured grace to finish (one that is still open then is dropped), and
/// the jobs get the grace again.
///
/// Each connection is served by hyper with a header timeout (`--header-timeout-secs`): a client
/// that does not finish a request head in time, or a keep-alive connection idle that long, is
/// closed, so slow or silent clients cannot hold connections open for ever.
///
/// # Errors
/// None so far: accept errors are logged and retried (after 1 s unless the error is the client's).
pub async fn serve(
    listener: tokio::net::TcpListener,
    state: Arc<AppState>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    let app = router(Arc::clone(&state));
    let token = state.shutdown.clone();
    let grace = state.config.shutdown_grace();
    let header_timeout = state.config.header_timeout();
    let limits = edge::BodyLimits {
        body: state.config.body_limit_bytes as u64,
        upload: state.config.upload_limit_bytes as u64,
    };
    let (cap, overflow) = edge::connection_cap(state.config.max_connections);
    tracing::info!(
        max_connections = cap,
        overflow,
        "connection cap (below the open-file limit, with a reserve)"
    );
    let connections = Arc::new(edge::Connections::default());
    let overflow = Arc::new(tokio::sync::Semaphore::new(overflow));
    // every connection task holds a receiver: `closed()` resolves once all of them have ended
    let (close_tx, close_rx) = tokio::sync::watch::channel(());
    let drain = state.config.drain();
    let draining = Arc::clone(&state);
    let shutdown = async move {
        shutdown.await;
        draining.draining.store(true, Ordering::Relaxed);
        if !drain.is_zero() {
            tracing::info!(
                drain_secs = drain.as_secs(),
                "draining: /readyz answers 503, requests are still served until the drain ends"
            );
            tokio::time::sleep(drain).await;
        }
    };
    let mut shutdown = std::pin::pin!(shutdown);
    loop {
        let (stream, peer) = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok(accepted) => accepted,
                Err(e) => {
                    accept_error(&e).await;
                    continue;
                }
            },
            () = &mut shutdown => break,
        };
        if connections.len() >= cap {
            if connections.evict_one() {
                // one idle or slow connection closes to make room: wait until its descriptor is
                // closed (bounded, as a closing connection may still be flushing an answer)
                connections.wait_below(cap, EVICTION_WAIT).await;
            } else {
                // every connection is busy: a few more are answered (healthz 200, else 503)
                match Arc::clone(&overflow).try_acquire_owned() {
                    Ok(permit) => {
                        tokio::spawn(async move {
                            edge::answer_overflow(stream).await;
                            drop(permit);
                        });
                    }
                    Err(_) => drop(stream),
                }
                continue;
            }
        }
        let registered = connections.register();
        let conn = Arc::clone(&registered.state);
        let app = app.clone();
        let service = tower::service_fn(move |request: Request<hyper::body::Incoming>| {
            let busy = conn.request();
            let mut request = request.map(axum::body::Body::new);
            request.extensions_mut().insert(ConnectInfo(peer));
            request.extensions_mut().insert(Arc::clone(&conn));
            let app = app.clone();
            async move {
                let response = app.oneshot(request).await;
                drop(busy);
                response
            }
        });
        let token = token.clone();
        let close_rx = close_rx.clone();
        tokio::spawn(async move {
            let mut builder = ConnectionBuilder::new(TokioExecutor::new());
            builder
                .http1()
                .timer(TokioTimer::new())
                .header_read_timeout(header_timeout);
            let io = edge::EdgeIo::new(stream, limits, Arc::clone(&registered.state));
            let connection = builder.serve_connection_with_upgrades(
                TokioIo::new(io),
                TowerToHyperService::new(service),
            );
            let mut connection = std::pin::pin!(connection);
            tokio::select! {
                served = connection.as_mut() => {
                    if let Err(e) = served {
                        tracing::debug!(%peer, error = %e, "connection ended with an error");
                    }
                }
                () = token.cancelled() => {
                    // finish the request in flight, then close
                    connection.as_mut().graceful_shutdown();
                    let _ = connection.as_mut().await;
                }
                () = registered.evict.cancelled() => {
                    // closed to make room at the connection cap: it was idle or sending a head
                    connection.as_mut().graceful_shutdown();
                    let _ = connection.as_mut().await;
                }
            }
            drop(registered);
            drop(close_rx);
        });
    }
    token.cancel();
    drop(listener);
    drop(close_rx);
    if tokio::time::timeout(grace, close_tx.closed())
        .await
        .is_err()
    {
        // their tasks end with the runtime
        tracing::warn!(
            grace_secs = grace.as_secs_f64(),
            open = close_tx.receiver_count(),
            "connections still open after the grace period are dropped"
        );
    }
    if !state.plane.shutdown(grace).await {
        tracing::warn!(
            grace_secs = grace.as_secs(),
            "job workers did not stop within the grace period"
        );
    }
    Ok(())
}

/// Longest the accept loop waits, at the connection cap, for the connection it chose to close.
const EVICTION_WAIT: Duration = Duration::from_secs(1);

/// An accept error: the client's (reset before it was accepted) is skipped; any other (e.g. out of
/// file descriptors, which the connection cap is there to prevent) is logged and the loop waits
/// 100 ms before accepting again.
async fn accept_error(e: &std::io::Error) {
    use std::io::ErrorKind;
    if matches!(
        e.kind(),
        ErrorKind::ConnectionRefused | ErrorKind::ConnectionAborted | ErrorKind::ConnectionReset
    ) {
        return;
    }
    tracing::error!(error = %e, "accept failed; retrying in 100 ms");
    tokio::time::sleep(Duration::from_millis(100)).await;
}

/// A future that resolves on SIGTERM or ctrl-c (SIGINT).
///
/// The handlers are registered when this is *called*, not when the future is first polled: call it
/// before the listener is announced, so that a signal sent as soon as the service says it is
/// listening ends it gracefully (registered on first poll, a SIGTERM in that window still killed
/// the process, seen once in CI). Must be called inside the tokio runtime.
pub fn shutdown_signal() -> impl Future<Output = ()> + Send + 'static {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        let wait = |registered: std::io::Result<tokio::signal::unix::Signal>,
                    name: &'static str| async move {
            match registered {
                Ok(mut s) => {
                    s.recv().await;
                }
                Err(e) => {
                    tracing::error!(error = %e, "cannot listen for {name}");
                    std::future::pending::<()>().await;
                }
            }
        };
        let ctrl_c = wait(signal(SignalKind::interrupt()), "ctrl-c");
        let terminate = wait(signal(SignalKind::terminate()), "SIGTERM");
        async move {
            tokio::select! {
                () = ctrl_c => tracing::info!("ctrl-c: shutting down"),
                () = terminate => tracing::info!("SIGTERM: shutting down"),
            }
        }
    }
    #[cfg(not(unix))]
    {
        async {
            match tokio::signal::ctrl_c().await {
                Ok(()) => tracing::info!("ctrl-c: shutting down"),
                Err(e) => {
                    tracing::error!(error = %e, "cannot listen for ctrl-c");
                    std::future::pending::<()>().await;
                }
            }
        }
    }
}

async fn not_found(uri: Uri) -> Problem {
    Problem::not_found(format!(
        "no route for {}; GET /openapi.json lists the routes",
        uri.path()
    ))
    .with_instance(uri.path())
}

async fn method_not_allowed(method: Method, uri: Uri) -> Response {
    let allowed = allowed_methods(uri.path());
    let mut problem = Problem::new(
        problem::types::METHOD_NOT_ALLOWED,
        "Method not allowed",
        StatusCode::METHOD_NOT_ALLOWED,
        format!(
            "{} does not answer {method}; it answers {}",
            uri.path(),
            allowed.join(", ")
        ),
    )
    .with_instance(uri.path());
    if let Ok(value) = HeaderValue::from_str(&allowed.join(",")) {
        problem = problem.with_header(header::ALLOW, value);
    }
    problem.into_response()
}

/// Methods of the table's routes whose template matches `path`.
fn allowed_methods(path: &str) -> Vec<String> {
    let mut methods: Vec<String> = routes()
        .into_iter()
        .filter(|r| template_matches(r.path, path))
        .map(|r| r.method.to_string())
        .collect();
    if methods.iter().any(|m| m == "GET") {
        methods.push("HEAD".into());
    }
    methods
}

fn template_matches(template: &str, path: &str) -> bool {
    let t: Vec<&str> = template.split('/').collect();
    let p: Vec<&str> = path.split('/').collect();
    t.len() == p.len()
        && t.iter()
            .zip(&p)
            .all(|(t, p)| (t.starts_with('{') && !p.is_empty()) || t == p)
}

/// Middleware: answers 503 (a problem naming the limit, with `Retry-After`) when the handler has
/// not produced a response in time; the time includes reading the body, so a client that sends its
/// body too slowly is answered too. The handler's future is dropped, which tells a batch's blocking
/// work to stop (see `routes::generate`). Event streams are exempt once their headers are sent (the
/// timeout covers the head only).
async fn timeout(State(state): State<Arc<AppState>>, request: Request, next: Next) -> Response {
    let limit: Duration = state.config.request_timeout();
    match tokio::time::timeout(limit, next.run(request)).await {
        Ok(response) => response,
        Err(_) => Problem::new(
            problem::types::TIMEOUT,
            "Request timeout",
            StatusCode::SERVICE_UNAVAILABLE,
            format!(
                "the request took longer than the request timeout of {} s; send a smaller request \
                 (a smaller batch, fewer points, no `optimize`) or retry later",
                state.config.request_timeout_secs
            ),
        )
        .with_extension(
            "timeout_secs",
            serde_json::json!(state.config.request_timeout_secs),
        )
        .with_header(
            header::RETRY_AFTER,
            HeaderValue::from(problem::retry_after::TIMEOUT_SECS),
        )
        .into_response(),
    }
}

/// Middleware: a request with a chunked body is answered with `Connection: close` (RFC 9112 §6.3
/// lets chunked win, then closes): the edge reader counts only `Content-Length` bodies, so the
/// next head on that connection would go unchecked.
async fn close_after_chunked(request: Request, next: Next) -> Response {
    let chunked = request.headers().contains_key(header::TRANSFER_ENCODING);
    let mut response = next.run(request).await;
    if chunked {
        response
            .headers_mut()
            .insert(header::CONNECTION, HeaderValue::from_static("close"));
    }
    response
}

fn panic_problem(payload: Box<dyn std::any::Any + Send + 'static>) -> Response {
    let message = payload
        .downcast_ref::<String>()
        .map(String::as_str)
        .or_else(|| payload.downcast_ref::<&str>().copied())
        .unwrap_or("(no message)");
    let cause = std::io::Error::other(format!("handler panicked: {message}"));
    Problem::internal(&cause).into_response()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn templates_match_whole_segments() {
        assert!(template_matches("/jobs/{id}", "/jobs/abc"));
        assert!(!template_matches("/jobs/{id}", "/jobs/"));
        assert!(!template_matches("/jobs/{id}", "/jobs/abc/events"));
        assert!(template_matches("/jobs/{id}/events", "/jobs/abc/events"));
        assert!(!template_matches("/generate", "/generate/batch"));
    }

    #[test]
    fn route_table_has_no_duplicates() {
        let routes = routes();
        for (i, a) in routes.iter().enumerate() {
            for b in &routes[i + 1..] {
                assert!(a != b, "{a:?} routed twice");
            }
        }
        assert!(allowed_methods("/snapshots").contains(&"POST".to_owned()));
        assert!(allowed_methods("/snapshots").contains(&"HEAD".to_owned()));
    }
}
