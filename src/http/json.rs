//! Extractors whose rejections are [`Problem`]s: [`Json`] for bodies, [`Path`] for path parameters,
//! [`Body`] for raw uploads.

use axum::extract::rejection::{BytesRejection, JsonRejection, PathRejection};
use axum::extract::{FromRequest, FromRequestParts, Request};
use axum::http::StatusCode;
use axum::http::request::Parts;
use serde::de::DeserializeOwned;

use super::problem::{Problem, types};

/// A JSON body (`Content-Type: application/json`), rejected as a [`Problem`]: 400 malformed, 413 too
/// large, 415 wrong media type, 422 wrong shape (unknown or missing field, wrong type).
#[derive(Debug, Clone)]
pub struct Json<T>(pub T);

impl<T, S> FromRequest<S> for Json<T>
where
    T: DeserializeOwned,
    S: Send + Sync,
{
    type Rejection = Problem;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        match axum::Json::<T>::from_request(req, state).await {
            Ok(axum::Json(value)) => Ok(Self(value)),
            Err(rejection) => Err(Problem::from(rejection)),
        }
    }
}

impl From<JsonRejection> for Problem {
    fn from(rejection: JsonRejection) -> Self {
        match rejection {
            JsonRejection::JsonDataError(e) => {
                Problem::invalid_request(format!("the body does not fit this route: {}", inner(&e)))
            }
            JsonRejection::JsonSyntaxError(e) => Problem::new(
                types::MALFORMED_BODY,
                "Malformed body",
                StatusCode::BAD_REQUEST,
                format!("the body is not well-formed JSON: {}", inner(&e)),
            ),
            JsonRejection::MissingJsonContentType(_) => unsupported_media_type(),
            JsonRejection::BytesRejection(e) => from_bytes_rejection(&e),
            other => Problem::new(
                types::MALFORMED_BODY,
                "Malformed body",
                StatusCode::BAD_REQUEST,
                other.body_text(),
            ),
        }
    }
}

/// The innermost message of an axum rejection (serde's, with its line and column).
fn inner(e: &(dyn std::error::Error + 'static)) -> String {
    crate::telemetry::error_sources(e)
        .last()
        .map_or_else(|| e.to_string(), ToString::to_string)
}

fn unsupported_media_type() -> Problem {
    Problem::new(
        types::UNSUPPORTED_MEDIA_TYPE,
        "Unsupported media type",
        StatusCode::UNSUPPORTED_MEDIA_TYPE,
        "send the body as JSON with the header `Content-Type: application/json`",
    )
}

fn from_bytes_rejection(e: &BytesRejection) -> Problem {
    if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
        Problem::new(
            types::BODY_TOO_LARGE,
            "Body too large",
            StatusCode::PAYLOAD_TOO_LARGE,
            "the body is larger than this route accepts; send a smaller body (the limit is in \
             `limit_bytes` where known)",
        )
    } else {
        Problem::new(
            types::MALFORMED_BODY,
            "Malformed body",
            StatusCode::BAD_REQUEST,
            format!("the body could not be read: {}", inner(e)),
        )
    }
}

/// A raw body of bytes with `Content-Type: application/json`, rejected as a [`Problem`].
#[derive(Debug, Clone)]
pub struct Body(pub axum::body::Bytes);

/// Refuses (415) a request whose `Content-Type` is not JSON (`application/json` or `…+json`).
///
/// # Errors
/// The 415 problem.
#[allow(
    clippy::result_large_err,
    reason = "the Problem is the HTTP answer itself, built once per refusal"
)]
pub fn require_json(headers: &axum::http::HeaderMap) -> Result<(), Problem> {
    let json = headers
        .get(axum::http::header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.split(';').next())
        .is_some_and(|mime| {
            let mime = mime.trim().to_ascii_lowercase();
            mime == "application/json" || mime.ends_with("+json")
        });
    if json {
        Ok(())
    } else {
        Err(unsupported_media_type())
    }
}

impl<S: Send + Sync> FromRequest<S> for Body {
    type Rejection = Problem;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        require_json(req.headers())?;
        match axum::body::Bytes::from_request(req, state).await {
            Ok(bytes) => Ok(Self(bytes)),
            Err(e) => Err(from_bytes_rejection(&e)),
        }
    }
}

/// A path parameter, rejected as a [`Problem`].
#[derive(Debug, Clone)]
pub struct Path<T>(pub T);

impl<T, S> FromRequestParts<S> for Path<T>
where
    T: DeserializeOwned + Send,
    S: Send + Sync,
{
    type Rejection = Problem;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, Self::Rejection> {
        match axum::extract::Path::<T>::from_request_parts(parts, state).await {
            Ok(axum::extract::Path(value)) => Ok(Self(value)),
            Err(rejection) => Err(from_path_rejection(&rejection)),
        }
    }
}

fn from_path_rejection(rejection: &PathRejection) -> Problem {
    Problem::new(
        types::MALFORMED_PATH,
        "Malformed path",
        StatusCode::BAD_REQUEST,
        format!(
            "the path parameter is not usable: {}",
            rejection.body_text()
        ),
    )
}
