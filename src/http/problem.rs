//! RFC 9457 problem details: every error the service answers, 404 and 405 included, is a
//! [`Problem`] sent as `application/problem+json`.
//!
//! 4xx problems carry a `detail` a person can act on and are not logged as errors; 5xx problems carry
//! a generic `detail`, and the cause chain goes into a response extension ([`ProblemCause`]) that the
//! request middleware logs.

use axum::http::{HeaderName, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use serde::ser::SerializeMap;

/// Media type of problem bodies.
pub const PROBLEM_JSON: &str = "application/problem+json";

/// `Retry-After` of the refusals that tell a client when to come back, seconds: one name for each
/// reason a request is refused for now, so that each value says what it waits for.
pub mod retry_after {
    /// 503 `overloaded`: every connection, or every event stream, the service holds is taken; a
    /// place frees as soon as one answer is sent.
    pub const OVERLOADED_SECS: u32 = 1;
    /// 503 `timeout`: the request ran past the request timeout; a smaller one may pass at once.
    pub const TIMEOUT_SECS: u32 = 1;
    /// 429 `queue-full` of the report routes: a place frees when one of the reports being
    /// computed is done.
    pub const REPORT_QUEUE_FULL_SECS: u32 = 1;
    /// 429 `queue-full` of `POST /evolve`: a place frees only when a running evolution ends.
    pub const JOB_QUEUE_FULL_SECS: u32 = 30;
    /// 503 `store-unavailable`: the PostgreSQL store did not answer within its connect timeout
    /// ([`crate::fleet::CONNECT_TIMEOUT`], 2 s); the next attempt may.
    pub const STORE_UNAVAILABLE_SECS: u32 = 2;
    /// 503 `not-ready`: no snapshot is active; an operator has to upload and activate one.
    pub const NOT_READY_SECS: u32 = 5;
}

/// The `type` URIs of the problems this service answers (also listed in `openapi/openapi.yaml`).
pub mod types {
    /// No route or resource at this path (404).
    pub const NOT_FOUND: &str = "urn:evomotion:problem:not-found";
    /// The route exists but not for this method (405).
    pub const METHOD_NOT_ALLOWED: &str = "urn:evomotion:problem:method-not-allowed";
    /// The body is not well-formed JSON (400).
    pub const MALFORMED_BODY: &str = "urn:evomotion:problem:malformed-body";
    /// A path parameter is not usable, e.g. bad percent-encoding (400).
    pub const MALFORMED_PATH: &str = "urn:evomotion:problem:malformed-path";
    /// The body does not have the media type the route reads (415).
    pub const UNSUPPORTED_MEDIA_TYPE: &str = "urn:evomotion:problem:unsupported-media-type";
    /// The body is larger than the route accepts (413).
    pub const BODY_TOO_LARGE: &str = "urn:evomotion:problem:body-too-large";
    /// The body is JSON but a field is missing, unknown, of the wrong type or out of range (422).
    pub const INVALID_REQUEST: &str = "urn:evomotion:problem:invalid-request";
    /// The request is valid but no motion can be generated for it (422).
    pub const GENERATION_FAILED: &str = "urn:evomotion:problem:generation-failed";
    /// The request is valid but every motion of its duration exceeds a joint's URDF velocity
    /// limit (422); the extensions name the joint, its peak and limit and the shortest duration
    /// that is answered.
    pub const VELOCITY_LIMIT_EXCEEDED: &str = "urn:evomotion:problem:velocity-limit-exceeded";
    /// A snapshot file fails verification (422).
    pub const INVALID_SNAPSHOT: &str = "urn:evomotion:problem:invalid-snapshot";
    /// A different snapshot with the same id exists already (409).
    pub const SNAPSHOT_CONFLICT: &str = "urn:evomotion:problem:snapshot-conflict";
    /// The job has finished and cannot change state any more (409).
    pub const JOB_FINISHED: &str = "urn:evomotion:problem:job-finished";
    /// The job queue is full; retry after the `Retry-After` seconds (429).
    pub const QUEUE_FULL: &str = "urn:evomotion:problem:queue-full";
    /// An admin route needs `Authorization: Bearer <token>` (401).
    pub const UNAUTHORIZED: &str = "urn:evomotion:problem:unauthorized";
    /// An admin route refuses this client (403).
    pub const FORBIDDEN: &str = "urn:evomotion:problem:forbidden";
    /// No snapshot is active yet (503).
    pub const NOT_READY: &str = "urn:evomotion:problem:not-ready";
    /// The request took longer than the request timeout (503).
    pub const TIMEOUT: &str = "urn:evomotion:problem:timeout";
    /// The service is shutting down (503).
    pub const SHUTTING_DOWN: &str = "urn:evomotion:problem:shutting-down";
    /// The PostgreSQL store is unreachable; retry after the `Retry-After` seconds (503).
    pub const STORE_UNAVAILABLE: &str = "urn:evomotion:problem:store-unavailable";
    /// Something failed inside the service (500).
    pub const INTERNAL: &str = "urn:evomotion:problem:internal";
    /// The request head is not acceptable HTTP/1.1: a bad, negative or repeated `Content-Length`,
    /// `Transfer-Encoding` with `Content-Length`, another HTTP version, no `Host` in HTTP/1.1 or
    /// two of them, two `Authorization` headers (400).
    pub const MALFORMED_REQUEST: &str = "urn:evomotion:problem:malformed-request";
    /// The request target is longer than the service reads (414).
    pub const URI_TOO_LONG: &str = "urn:evomotion:problem:uri-too-long";
    /// The request's header section is larger, or has more headers, than the service reads (431).
    pub const HEADERS_TOO_LARGE: &str = "urn:evomotion:problem:headers-too-large";
    /// The disk refused a write: no space left (507).
    pub const INSUFFICIENT_STORAGE: &str = "urn:evomotion:problem:insufficient-storage";
    /// The snapshot directory is read-only or refuses writes (503).
    pub const READ_ONLY: &str = "urn:evomotion:problem:read-only";
    /// Too many connections or event streams are open; retry after `Retry-After` seconds (503).
    pub const OVERLOADED: &str = "urn:evomotion:problem:overloaded";
    /// The request uses a transfer coding the service does not decode (501, RFC 9112 §6.1).
    pub const NOT_IMPLEMENTED: &str = "urn:evomotion:problem:not-implemented";
    /// The request's `Accept` or `Accept-Encoding` allows no form or coding the route answers in
    /// (406).
    pub const NOT_ACCEPTABLE: &str = "urn:evomotion:problem:not-acceptable";

    /// Every type above, for the contract test.
    pub const ALL: &[&str] = &[
        NOT_FOUND,
        METHOD_NOT_ALLOWED,
        MALFORMED_BODY,
        MALFORMED_PATH,
        UNSUPPORTED_MEDIA_TYPE,
        BODY_TOO_LARGE,
        INVALID_REQUEST,
        GENERATION_FAILED,
        VELOCITY_LIMIT_EXCEEDED,
        INVALID_SNAPSHOT,
        SNAPSHOT_CONFLICT,
        JOB_FINISHED,
        QUEUE_FULL,
        UNAUTHORIZED,
        FORBIDDEN,
        NOT_READY,
        TIMEOUT,
        SHUTTING_DOWN,
        STORE_UNAVAILABLE,
        INTERNAL,
        MALFORMED_REQUEST,
        URI_TOO_LONG,
        HEADERS_TOO_LARGE,
        INSUFFICIENT_STORAGE,
        READ_ONLY,
        OVERLOADED,
        NOT_IMPLEMENTED,
        NOT_ACCEPTABLE,
    ];
}

/// One problem-details answer.
#[derive(Clone, Debug)]
pub struct Problem {
    /// The `type` URI, one of [`types`].
    pub kind: &'static str,
    /// Short summary of the problem type.
    pub title: &'static str,
    /// HTTP status.
    pub status: StatusCode,
    /// What went wrong in this occurrence and what to do about it.
    pub detail: String,
    /// The request path it happened on, when known.
    pub instance: Option<String>,
    /// Extra members (`"errors"`, `"limit_bytes"`, …).
    pub extensions: serde_json::Map<String, serde_json::Value>,
    /// Headers to send with it (`Retry-After`, `WWW-Authenticate`, `Allow`).
    pub headers: Vec<(HeaderName, HeaderValue)>,
    /// For 5xx: the cause chain, logged, never sent.
    pub cause: Option<String>,
}

/// The cause chain of a 5xx problem, attached to the response for the logging middleware.
#[derive(Clone, Debug)]
pub struct ProblemCause(pub String);

impl Problem {
    /// A problem of type `kind` with status and title.
    pub fn new(
        kind: &'static str,
        title: &'static str,
        status: StatusCode,
        detail: impl Into<String>,
    ) -> Self {
        Self {
            kind,
            title,
            status,
            detail: detail.into(),
            instance: None,
            extensions: serde_json::Map::new(),
            headers: Vec::new(),
            cause: None,
        }
    }

    /// 404.
    pub fn not_found(detail: impl Into<String>) -> Self {
        Self::new(types::NOT_FOUND, "Not found", StatusCode::NOT_FOUND, detail)
    }

    /// 422 for a request that parses but is not acceptable.
    pub fn invalid_request(detail: impl Into<String>) -> Self {
        Self::new(
            types::INVALID_REQUEST,
            "Invalid request",
            StatusCode::UNPROCESSABLE_ENTITY,
            detail,
        )
    }

    /// 500 with a generic detail; `cause` (the error chain) is logged only.
    pub fn internal(cause: &(dyn std::error::Error + 'static)) -> Self {
        let chain = crate::telemetry::error_chain(cause);
        let mut p = Self::new(
            types::INTERNAL,
            "Internal error",
            StatusCode::INTERNAL_SERVER_ERROR,
            "the service failed to answer this request; the cause is in its log, retry later",
        );
        p.cause = Some(chain);
        p
    }

    /// A write the disk refused, named with the operating system's error: 507 when it is out of
    /// space (or quota), 503 when the directory is read-only or not writable; `None` for any
    /// other error (a fault of the service, answered 500).
    ///
    /// `what` says what was being stored, `error` is the whole error whose chain ends in
    /// `source`.
    pub fn storage(
        what: &str,
        source: &std::io::Error,
        error: &(dyn std::error::Error + 'static),
    ) -> Option<Self> {
        use rustix::io::Errno;
        let os = Errno::from_io_error(source)?;
        let (kind, title, status, advice) = match os {
            Errno::NOSPC | Errno::DQUOT => (
                types::INSUFFICIENT_STORAGE,
                "Insufficient storage",
                StatusCode::INSUFFICIENT_STORAGE,
                "free space in the snapshot directory and retry; nothing was changed",
            ),
            Errno::ROFS | Errno::ACCESS | Errno::PERM => (
                types::READ_ONLY,
                "Read-only snapshot directory",
                StatusCode::SERVICE_UNAVAILABLE,
                "the snapshot directory is read-only (or not writable by the service), so it \
                 serves what it holds and refuses admin writes; nothing was changed",
            ),
            _ => return None,
        };
        Some(
            Self::new(
                kind,
                title,
                status,
                format!(
                    "the disk refused to store {what}: {}; {advice}",
                    crate::telemetry::error_chain(error)
                ),
            )
            .with_extension("os_error", serde_json::json!(source.to_string())),
        )
    }

    /// 503 while no snapshot is active.
    pub fn not_ready() -> Self {
        Self::new(
            types::NOT_READY,
            "Not ready",
            StatusCode::SERVICE_UNAVAILABLE,
            "no snapshot is active: upload one with POST /snapshots and activate it with \
             POST /snapshots/{id}/activate",
        )
        .with_header(
            header::RETRY_AFTER,
            HeaderValue::from(retry_after::NOT_READY_SECS),
        )
    }

    /// Adds a header.
    pub fn with_header(mut self, name: HeaderName, value: HeaderValue) -> Self {
        self.headers.push((name, value));
        self
    }

    /// Adds an extension member.
    pub fn with_extension(mut self, key: &str, value: serde_json::Value) -> Self {
        self.extensions.insert(key.to_owned(), value);
        self
    }

    /// Sets `instance`.
    pub fn with_instance(mut self, instance: impl Into<String>) -> Self {
        self.instance = Some(instance.into());
        self
    }
}

impl Serialize for Problem {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut map = serializer.serialize_map(None)?;
        map.serialize_entry("type", self.kind)?;
        map.serialize_entry("title", self.title)?;
        map.serialize_entry("status", &self.status.as_u16())?;
        map.serialize_entry("detail", &self.detail)?;
        if let Some(instance) = &self.instance {
            map.serialize_entry("instance", instance)?;
        }
        for (k, v) in &self.extensions {
            if !matches!(
                k.as_str(),
                "type" | "title" | "status" | "detail" | "instance"
            ) {
                map.serialize_entry(k, v)?;
            }
        }
        map.end()
    }
}

impl std::fmt::Display for Problem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} {}: {}",
            self.status.as_u16(),
            self.title,
            self.detail
        )
    }
}

impl IntoResponse for Problem {
    fn into_response(self) -> Response {
        let body = serde_json::to_vec(&self).unwrap_or_else(|_| {
            br#"{"type":"urn:evomotion:problem:internal","title":"Internal error","status":500,"detail":"failed to encode the problem"}"#.to_vec()
        });
        let mut response = (self.status, body).into_response();
        let headers = response.headers_mut();
        headers.insert(header::CONTENT_TYPE, HeaderValue::from_static(PROBLEM_JSON));
        for (name, value) in self.headers {
            headers.insert(name, value);
        }
        if let Some(cause) = self.cause {
            response.extensions_mut().insert(ProblemCause(cause));
        }
        response
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn problem_serialises_the_rfc_members_then_extensions() {
        let p = Problem::invalid_request("duration must be positive")
            .with_instance("/generate")
            .with_extension("field", serde_json::json!("duration"))
            .with_extension("status", serde_json::json!(1));
        let v: serde_json::Value = serde_json::to_value(&p).unwrap();
        assert_eq!(v["type"], types::INVALID_REQUEST);
        assert_eq!(v["status"], 422);
        assert_eq!(v["detail"], "duration must be positive");
        assert_eq!(v["instance"], "/generate");
        assert_eq!(v["field"], "duration");
        assert_eq!(
            v.as_object().unwrap().len(),
            6,
            "a clashing extension is dropped"
        );
    }

    #[test]
    fn internal_problem_hides_the_cause_but_keeps_it_for_the_log() {
        let io = std::io::Error::other("disk on fire");
        let p = Problem::internal(&io);
        assert!(!p.detail.contains("disk"));
        let response = p.into_response();
        assert_eq!(response.status(), StatusCode::INTERNAL_SERVER_ERROR);
        assert_eq!(response.headers()[header::CONTENT_TYPE], PROBLEM_JSON);
        let cause = response.extensions().get::<ProblemCause>().unwrap();
        assert!(cause.0.contains("disk on fire"));
    }
}
