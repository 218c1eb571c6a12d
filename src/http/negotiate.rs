//! Content negotiation (RFC 9110 §12): the form of a motion answer (`Accept`: JSON, the default,
//! or CBOR) and its content coding (`Accept-Encoding`: zstd, gzip or none, by tower-http's
//! compression layer, which [`router`](super::router) puts in front of every route).
//!
//! A request that accepts none of the forms or codings the service answers in is refused with a
//! 406 problem before any work is done.

use axum::extract::{FromRequestParts, Request};
use axum::http::request::Parts;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use serde_json::json;

use super::problem::{PROBLEM_JSON, Problem, types};

/// Media type of CBOR answers (RFC 8949).
pub const CBOR: &str = "application/cbor";
/// Media type of JSON answers.
pub const JSON: &str = "application/json";

/// The content codings answers are sent in, besides `identity`, in tower-http's order of
/// preference at equal q.
pub const ENCODINGS: [&str; 2] = ["zstd", "gzip"];

/// The form a motion answer is written in, from the request's `Accept`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AnswerFormat {
    /// `application/json`: no `Accept`, or one that prefers JSON or names neither form but allows
    /// both (`*/*`).
    Json,
    /// `application/cbor`: an `Accept` that prefers it, or names it where JSON comes only by a
    /// wildcard at the same q.
    Cbor,
}

impl AnswerFormat {
    /// The `Content-Type` of an answer in this form.
    pub fn content_type(self) -> HeaderValue {
        HeaderValue::from_static(match self {
            Self::Json => JSON,
            Self::Cbor => CBOR,
        })
    }

    /// The form `headers` ask for, or `None` when their `Accept` allows neither form.
    pub fn from_headers(headers: &HeaderMap) -> Option<Self> {
        let mut ranges = Vec::new();
        for value in headers.get_all(header::ACCEPT) {
            // an unreadable value is ignored, as an absent header would be
            let Ok(value) = value.to_str() else { continue };
            ranges.extend(value.split(',').filter_map(MediaRange::parse));
        }
        if ranges.is_empty() {
            return Some(Self::Json);
        }
        let json = preference(&ranges, "application", "json");
        let cbor = preference(&ranges, "application", "cbor");
        match (json, cbor) {
            (None, None) => None,
            (Some(_), None) => Some(Self::Json),
            (None, Some(_)) => Some(Self::Cbor),
            // higher q wins; at equal q the type named exactly wins; else JSON, the default
            (Some(j), Some(c)) => Some(if c > j { Self::Cbor } else { Self::Json }),
        }
    }
}

/// One element of an `Accept` value.
#[derive(Debug, PartialEq)]
struct MediaRange<'a> {
    kind: &'a str,
    subtype: &'a str,
    /// q in thousandths.
    q: u16,
}

impl<'a> MediaRange<'a> {
    /// An element, or `None` for one that is not `type/subtype` with an optional readable q (such
    /// an element is left out, as a lenient reader may).
    fn parse(element: &'a str) -> Option<Self> {
        let mut parts = element.split(';');
        let (kind, subtype) = parts.next()?.trim().split_once('/')?;
        let (kind, subtype) = (kind.trim(), subtype.trim());
        if kind.is_empty() || subtype.is_empty() || (kind == "*" && subtype != "*") {
            return None;
        }
        let mut q = 1000;
        for param in parts {
            if let Some((name, value)) = param.split_once('=')
                && name.trim().eq_ignore_ascii_case("q")
            {
                q = parse_q(value.trim())?;
            }
        }
        Some(Self { kind, subtype, q })
    }

    /// How specifically this range names `kind/subtype`: 3 exactly, 2 `kind/*`, 1 `*/*`, `None`
    /// when it does not match.
    fn specificity(&self, kind: &str, subtype: &str) -> Option<u8> {
        if self.kind == "*" {
            Some(1)
        } else if !self.kind.eq_ignore_ascii_case(kind) {
            None
        } else if self.subtype == "*" {
            Some(2)
        } else if self.subtype.eq_ignore_ascii_case(subtype) {
            Some(3)
        } else {
            None
        }
    }
}

/// How much the ranges want `kind/subtype`: (q, specificity) of its most specific matching range
/// (RFC 9110 §12.5.1), `None` when none matches or that range has q = 0.
fn preference(ranges: &[MediaRange<'_>], kind: &str, subtype: &str) -> Option<(u16, u8)> {
    ranges
        .iter()
        .filter_map(|r| r.specificity(kind, subtype).map(|s| (s, r.q)))
        .max_by_key(|&(s, q)| (s, q))
        .filter(|&(_, q)| q > 0)
        .map(|(s, q)| (q, s))
}

/// A q-value (`0`, `0.5`, `1.000`) in thousandths, `None` when it is not one.
fn parse_q(value: &str) -> Option<u16> {
    let (int, frac) = value.split_once('.').unwrap_or((value, ""));
    if frac.len() > 3 || !frac.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let frac_value = format!("{frac:0<3}").parse::<u16>().ok()?;
    match int {
        "0" => Some(frac_value),
        "1" if frac_value == 0 => Some(1000),
        _ => None,
    }
}

impl<S: Send + Sync> FromRequestParts<S> for AnswerFormat {
    type Rejection = Problem;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, Problem> {
        Self::from_headers(&parts.headers).ok_or_else(|| {
            let accept = header_text(&parts.headers, &header::ACCEPT);
            not_acceptable(
                format!(
                    "the Accept header `{accept}` allows neither {JSON} nor {CBOR}, the forms \
                     {} answers in; send `Accept: {JSON}`, `Accept: {CBOR}` or no Accept",
                    parts.uri.path()
                ),
                "available",
                json!([JSON, CBOR]),
            )
        })
    }
}

/// Whether `headers`' `Accept-Encoding` allows at least one of `identity` and [`ENCODINGS`]
/// (RFC 9110 §12.5.3: `identity` is acceptable unless `identity;q=0`, or `*;q=0` without
/// `identity` listed, excludes it; a coding is acceptable when listed, or covered by `*`, with
/// q > 0).
pub fn some_encoding_acceptable(headers: &HeaderMap) -> bool {
    let mut codings: Vec<(&str, u16)> = Vec::new();
    for value in headers.get_all(header::ACCEPT_ENCODING) {
        let Ok(value) = value.to_str() else { continue };
        for element in value.split(',') {
            let mut parts = element.split(';');
            let coding = parts.next().unwrap_or("").trim();
            if coding.is_empty() {
                continue;
            }
            let mut q = Some(1000);
            for param in parts {
                if let Some((name, value)) = param.split_once('=')
                    && name.trim().eq_ignore_ascii_case("q")
                {
                    q = parse_q(value.trim());
                }
            }
            // an element with an unreadable q is left out, as tower-http leaves it out
            if let Some(q) = q {
                codings.push((coding, q));
            }
        }
    }
    let q_of = |name: &str| {
        codings
            .iter()
            .find(|(c, _)| c.eq_ignore_ascii_case(name))
            .map(|&(_, q)| q)
    };
    let wildcard = q_of("*");
    let identity = q_of("identity").or(wildcard).unwrap_or(1000);
    identity > 0
        || ENCODINGS
            .iter()
            .any(|name| q_of(name).or(wildcard).is_some_and(|q| q > 0))
}

/// Middleware, outside the compression layer: a request whose `Accept-Encoding` allows none of
/// the codings the service answers in is refused with a 406 problem before it is routed (the
/// compression layer would call the route, then send its body, in no coding the client accepts,
/// with the status 406). Should the layer still answer 406 to a request this check let through,
/// its answer is replaced by the problem, so that no answer is ever a 406 that is not one.
pub async fn acceptable_encoding(request: Request, next: Next) -> Response {
    if !some_encoding_acceptable(request.headers()) {
        return encoding_problem(request.headers(), request.uri().path());
    }
    let accept_encoding = request.headers().get(header::ACCEPT_ENCODING).cloned();
    let path = request.uri().path().to_owned();
    let response = next.run(request).await;
    let is_problem = response
        .headers()
        .get(header::CONTENT_TYPE)
        .is_some_and(|v| v.as_bytes().starts_with(PROBLEM_JSON.as_bytes()));
    if response.status() == StatusCode::NOT_ACCEPTABLE && !is_problem {
        let mut headers = HeaderMap::new();
        if let Some(value) = accept_encoding {
            headers.insert(header::ACCEPT_ENCODING, value);
        }
        return encoding_problem(&headers, &path);
    }
    response
}

fn encoding_problem(headers: &HeaderMap, path: &str) -> Response {
    let value = header_text(headers, &header::ACCEPT_ENCODING);
    let mut response = not_acceptable(
        format!(
            "the Accept-Encoding header `{value}` allows none of the codings {path} answers in \
             (zstd, gzip, identity); ask for one of them (e.g. `Accept-Encoding: zstd, gzip`) or \
             send no Accept-Encoding"
        ),
        "available_encodings",
        json!(["zstd", "gzip", "identity"]),
    )
    .into_response();
    response
        .headers_mut()
        .insert(header::VARY, HeaderValue::from_static("accept-encoding"));
    response
}

fn not_acceptable(detail: String, key: &str, available: serde_json::Value) -> Problem {
    Problem::new(
        types::NOT_ACCEPTABLE,
        "Not acceptable",
        StatusCode::NOT_ACCEPTABLE,
        detail,
    )
    .with_extension(key, available)
}

/// A header's values as text for a detail (joined, cut at 200 characters).
fn header_text(headers: &HeaderMap, name: &header::HeaderName) -> String {
    let joined = headers
        .get_all(name)
        .iter()
        .map(|v| String::from_utf8_lossy(v.as_bytes()).into_owned())
        .collect::<Vec<_>>()
        .join(", ");
    joined.chars().take(200).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn accept(value: &str) -> Option<AnswerFormat> {
        let mut headers = HeaderMap::new();
        headers.insert(header::ACCEPT, HeaderValue::from_str(value).unwrap());
        AnswerFormat::from_headers(&headers)
    }

    fn encodings_ok(value: &str) -> bool {
        let mut headers = HeaderMap::new();
        headers.insert(
            header::ACCEPT_ENCODING,
            HeaderValue::from_str(value).unwrap(),
        );
        some_encoding_acceptable(&headers)
    }

    #[test]
    fn accept_chooses_json_by_default_and_cbor_when_preferred() {
        use AnswerFormat::{Cbor, Json};
        assert_eq!(AnswerFormat::from_headers(&HeaderMap::new()), Some(Json));
        assert_eq!(accept(""), Some(Json));
        assert_eq!(accept("*/*"), Some(Json));
        assert_eq!(accept("application/*"), Some(Json));
        assert_eq!(accept("application/json"), Some(Json));
        assert_eq!(accept("Application/JSON; charset=utf-8"), Some(Json));
        assert_eq!(accept("application/cbor"), Some(Cbor));
        assert_eq!(accept("application/cbor, */*"), Some(Cbor));
        assert_eq!(accept("application/cbor, application/json"), Some(Json));
        assert_eq!(
            accept("application/json;q=0.5, application/cbor"),
            Some(Cbor)
        );
        assert_eq!(
            accept("application/cbor;q=0.9, application/json"),
            Some(Json)
        );
        assert_eq!(accept("*/*, application/json;q=0"), Some(Cbor));
        assert_eq!(accept("*/*;q=0.1, application/cbor;q=0"), Some(Json));
        assert_eq!(accept("text/html"), None);
        assert_eq!(accept("application/xml, text/*"), None);
        assert_eq!(
            accept("application/cbor;q=0, application/json;q=0.000"),
            None
        );
        assert_eq!(accept("*/*;q=0"), None);
        // elements that are not media ranges are left out; if nothing is left, JSON
        assert_eq!(accept("nonsense"), Some(Json));
        assert_eq!(accept("application/cbor;q=2"), Some(Json));
        assert_eq!(accept("nonsense, text/plain"), None);
    }

    #[test]
    fn q_values_follow_the_rfc_grammar() {
        assert_eq!(parse_q("1"), Some(1000));
        assert_eq!(parse_q("1.000"), Some(1000));
        assert_eq!(parse_q("0"), Some(0));
        assert_eq!(parse_q("0.5"), Some(500));
        assert_eq!(parse_q("0.05"), Some(50));
        assert_eq!(parse_q("0.001"), Some(1));
        assert_eq!(parse_q("1.5"), None);
        assert_eq!(parse_q("0.0001"), None);
        assert_eq!(parse_q("2"), None);
        assert_eq!(parse_q("-0"), None);
        assert_eq!(parse_q("0.x"), None);
    }

    #[test]
    fn accept_encoding_refuses_only_when_nothing_is_left() {
        assert!(some_encoding_acceptable(&HeaderMap::new()));
        assert!(encodings_ok("zstd, gzip"));
        assert!(encodings_ok("br"));
        assert!(encodings_ok("identity;q=0, gzip"));
        assert!(encodings_ok("*;q=0, zstd"));
        assert!(encodings_ok("*;q=0, identity"));
        assert!(encodings_ok("*"));
        assert!(!encodings_ok("identity;q=0"));
        assert!(!encodings_ok("br, identity;q=0"));
        assert!(!encodings_ok("*;q=0"));
        assert!(!encodings_ok("gzip;q=0, zstd;q=0, identity;q=0"));
        assert!(!encodings_ok("*;q=0, br"));
    }
}
