//! The connection edge, before hyper: request heads checked as they arrive, a cap on open
//! connections below the descriptor limit, and caps on event streams.
//!
//! - **Request heads.** Every connection is read through an [`EdgeIo`], which holds back each
//!   request head until it is complete and checks it with `httparse` (the parser hyper itself uses,
//!   so both agree on what a head is). A head that hyper would refuse with an empty body, or that
//!   declares a body over the route's limit, is answered here with a problem+json body and the
//!   connection is closed: 414 for a request line over [`MAX_REQUEST_LINE`] bytes, 431 for a head
//!   over [`MAX_HEAD`] bytes or with more than [`MAX_HEADERS`] headers, 400 for a bad, negative or
//!   repeated `Content-Length`, `Transfer-Encoding` together with `Content-Length` (RFC 9112
//!   §6.3), any version but HTTP/1.0 and HTTP/1.1 (`HTTP/0.9`, `HTTP/2.0`), an HTTP/1.1 request
//!   without `Host` or any with two (RFC 9112 §3.2), 501 for a transfer coding other than
//!   `chunked` (`gzip, chunked`; RFC 9112 §6.1), 413 at once for a declared `Content-Length` over
//!   the limit. The bodies of the requests it lets through are
//!   counted (`Content-Length`), so every head of a keep-alive connection is checked; after a
//!   chunked body the connection is closed once answered.
//! - **Connections.** [`connection_cap`] puts the cap below the open-file limit with a reserve (for
//!   snapshot and job files, the listener, the runtime). At the cap, a connection that is idle or
//!   still sending its head is closed to make room (slow clients cannot starve others); if every
//!   connection is busy, a few more are answered by [`answer_overflow`]: `/healthz` 200, anything
//!   else 503 with `Retry-After`.
//! - **Event streams.** [`StreamCaps`] counts open `GET /jobs/{id}/events` streams in all and per
//!   job; beyond either cap the answer is 503 with `Retry-After`.

mod connections;
mod head;
mod streams;

use axum::http::{HeaderValue, StatusCode, header};

use super::problem::{Problem, retry_after, types};

pub use connections::{
    BusyGuard, ConnState, Connections, Registered, RequestGuard, answer_overflow, connection_cap,
    raise_open_file_limit,
};
pub use head::{BodyLimits, EdgeIo, MAX_HEAD, MAX_HEADERS, MAX_REQUEST_LINE};
pub use streams::{StreamCaps, StreamPermit};

fn overloaded(detail: impl Into<String>) -> Problem {
    Problem::new(
        types::OVERLOADED,
        "Overloaded",
        StatusCode::SERVICE_UNAVAILABLE,
        detail,
    )
    .with_header(
        header::RETRY_AFTER,
        HeaderValue::from(retry_after::OVERLOADED_SECS),
    )
}
