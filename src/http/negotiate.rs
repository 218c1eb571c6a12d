//! Content negotiation (RFC 9110 §12): the form of a motion answer (`Accept`: JSON, the default,
//! or CBOR) and its content coding (`Accept-Encoding`: zstd, gzip or none). Motion answers are
//! coded by their handler ([`Coding`]); every other route by tower-http's compression layer,
//! which [`router`](super::router) puts in front of every route and which leaves a body that
//! is already coded as it is.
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

/// The content coding of a motion answer, from the request's `Accept-Encoding`.
///
/// Motion answers (`POST /generate`, `POST /generate/batch`) are coded by their handler, in one
/// call on the compute pool right after they are serialised, rather than by the compression
/// layer: the layer streams its coder over the body with a fresh coder state per answer and
/// sends the result in chunks, which on the 1 s, 100 Hz CBOR answer cost about 2.5 times the
/// one-shot coding with a coder kept per thread (benches/README.md, `lan_load.sh`). The choice
/// is the layer's own rule, so a route coded here and one coded by the layer answer the same
/// `Accept-Encoding` alike (tested against it): the listed codings (`identity` among them) with
/// q > 0, a `*` giving its q to those not listed, the highest q winning and zstd before gzip
/// before `identity` at equal q; none of them acceptable means `identity` (a request that accepts
/// nothing at all never gets here: [`acceptable_encoding`] refuses it with 406).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Coding {
    /// No coding: the body as serialised.
    Identity,
    /// gzip (RFC 1952) at level 1.
    Gzip,
    /// zstd (RFC 8878) at level 1.
    Zstd,
}

impl Coding {
    /// The coding `headers` ask for.
    pub fn from_headers(headers: &HeaderMap) -> Self {
        let mut listed: Vec<(Self, u16)> = Vec::new();
        let mut wildcard = None;
        for value in headers.get_all(header::ACCEPT_ENCODING) {
            let Ok(value) = value.to_str() else { continue };
            for element in value.split(',') {
                let mut parts = element.splitn(2, ';');
                let name = parts.next().unwrap_or("").trim();
                let q = match parts.next() {
                    None => 1000,
                    // an element whose q does not read is left out
                    Some(param) => match param.trim().strip_prefix(['q', 'Q']) {
                        Some(rest) => match rest.strip_prefix('=').and_then(parse_q) {
                            Some(q) => q,
                            None => continue,
                        },
                        None => continue,
                    },
                };
                if name == "*" {
                    wildcard.get_or_insert(q);
                } else if name.eq_ignore_ascii_case("zstd") {
                    listed.push((Self::Zstd, q));
                } else if name.eq_ignore_ascii_case("gzip") || name.eq_ignore_ascii_case("x-gzip") {
                    listed.push((Self::Gzip, q));
                } else if name.eq_ignore_ascii_case("identity") {
                    listed.push((Self::Identity, q));
                }
            }
        }
        let candidates: Vec<(Self, u16)> = match wildcard {
            None => listed,
            Some(w) => [Self::Identity, Self::Gzip, Self::Zstd]
                .into_iter()
                .map(|coding| {
                    let q = listed.iter().find(|(c, _)| *c == coding).map(|&(_, q)| q);
                    (coding, q.unwrap_or(w))
                })
                .collect(),
        };
        candidates
            .into_iter()
            .filter(|&(_, q)| q > 0)
            .max_by_key(|&(coding, q)| (q, coding))
            .map_or(Self::Identity, |(coding, _)| coding)
    }

    /// The `Content-Encoding` of a body in this coding (`None` for `identity`).
    pub fn content_encoding(self) -> Option<HeaderValue> {
        match self {
            Self::Identity => None,
            Self::Gzip => Some(HeaderValue::from_static("gzip")),
            Self::Zstd => Some(HeaderValue::from_static("zstd")),
        }
    }

    /// `body`, an answer in `format`, in this coding. gzip at level 1; zstd at level 1 for JSON
    /// and at level −1 (zstd's first fast level, whose literals are not entropy-coded) for CBOR.
    /// On the 1 s, 100 Hz answer: the JSON, 65 294 bytes, is 26 295 at level 1 and 47 904 at
    /// −1 (its digits are what the entropy coder saves on), so JSON keeps level 1; the CBOR,
    /// 31 843 bytes of mostly float64 mantissas, is 23 174 at level 1 and 23 880 at −1, coded
    /// 3.4 times faster (341 against 101 MB/s, `zstd -b1 -e1` / `zstd -b1 --fast=1` on the
    /// answer) and decoded 5 times faster, so CBOR takes −1 (benches/README.md). Level 1 rather
    /// than the libraries' defaults (zstd 3, gzip 6): on these answers zstd 1 is smaller than
    /// zstd 3 for JSON and within 0.2 % for CBOR, gzip 1 within 3 % of gzip 6, for a fraction of
    /// the time. The zstd coders are kept per thread, so their tables are made once per thread,
    /// not once per answer.
    ///
    /// # Errors
    /// The coder's (only when it cannot allocate its state).
    pub fn encode(self, body: Vec<u8>, format: AnswerFormat) -> std::io::Result<Vec<u8>> {
        use std::io::Write as _;
        match self {
            Self::Identity => Ok(body),
            Self::Gzip => {
                let out = Vec::with_capacity(body.len() / 2);
                let mut coder = flate2::write::GzEncoder::new(out, flate2::Compression::fast());
                coder.write_all(&body)?;
                coder.finish()
            }
            Self::Zstd => {
                let (coders, level) = match format {
                    AnswerFormat::Json => (&ZSTD_JSON, ZSTD_JSON_LEVEL),
                    AnswerFormat::Cbor => (&ZSTD_CBOR, ZSTD_CBOR_LEVEL),
                };
                coders.with(|cell| {
                    let mut slot = cell.borrow_mut();
                    let coder = match &mut *slot {
                        Some(coder) => coder,
                        None => slot.insert(zstd::bulk::Compressor::new(level)?),
                    };
                    coder.compress(&body)
                })
            }
        }
    }
}

/// The zstd level of JSON answers (see [`Coding::encode`]).
pub const ZSTD_JSON_LEVEL: i32 = 1;
/// The zstd level of CBOR answers (see [`Coding::encode`]).
pub const ZSTD_CBOR_LEVEL: i32 = -1;

thread_local! {
    /// This thread's zstd coder of JSON answers (see [`Coding::encode`]).
    static ZSTD_JSON: std::cell::RefCell<Option<zstd::bulk::Compressor<'static>>> =
        const { std::cell::RefCell::new(None) };
    /// This thread's zstd coder of CBOR answers.
    static ZSTD_CBOR: std::cell::RefCell<Option<zstd::bulk::Compressor<'static>>> =
        const { std::cell::RefCell::new(None) };
}

impl<S: Send + Sync> FromRequestParts<S> for Coding {
    type Rejection = std::convert::Infallible;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, Self::Rejection> {
        Ok(Self::from_headers(&parts.headers))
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
    fn the_coding_is_the_highest_q_then_zstd_gzip_identity() {
        let coding = |value: &str| {
            let mut headers = HeaderMap::new();
            headers.insert(
                header::ACCEPT_ENCODING,
                HeaderValue::from_str(value).unwrap(),
            );
            Coding::from_headers(&headers)
        };
        use Coding::{Gzip, Identity, Zstd};
        assert_eq!(Coding::from_headers(&HeaderMap::new()), Identity);
        assert_eq!(coding("gzip, zstd"), Zstd);
        assert_eq!(coding("gzip;q=1, zstd;q=0.9"), Gzip);
        assert_eq!(coding("identity, zstd;q=0.5"), Identity);
        assert_eq!(coding("identity;q=0.5, zstd;q=0.5"), Zstd);
        assert_eq!(coding("x-gzip"), Gzip);
        assert_eq!(coding("zstd;q=0"), Identity);
        assert_eq!(coding("br"), Identity);
        assert_eq!(coding("*"), Zstd);
        assert_eq!(coding("*;q=0.5, gzip"), Gzip);
        assert_eq!(coding("*;q=0, identity"), Identity);
        // a q that does not read leaves its element out
        assert_eq!(coding("zstd;q=2, gzip;q=0.1"), Gzip);
        assert_eq!(coding("zstd; level=3"), Identity);
    }

    #[test]
    fn cbor_and_json_are_zstd_coded_at_their_levels_and_decode_exactly() {
        let json: Vec<u8> = (0..4000)
            .flat_map(|i| format!("{:.6},", (i as f64 * 0.01).sin()).into_bytes())
            .collect();
        let cbor: Vec<u8> = (0..4000)
            .flat_map(|i| (i as f64 * 0.01).sin().to_le_bytes())
            .collect();
        for (body, format, level) in [
            (&json, AnswerFormat::Json, ZSTD_JSON_LEVEL),
            (&cbor, AnswerFormat::Cbor, ZSTD_CBOR_LEVEL),
        ] {
            // twice: the second call reuses the thread's coder
            for _ in 0..2 {
                let coded = Coding::Zstd.encode(body.clone(), format).unwrap();
                assert_eq!(zstd::decode_all(coded.as_slice()).unwrap(), *body);
                assert_eq!(coded, zstd::bulk::compress(body, level).unwrap());
            }
            let gz = Coding::Gzip.encode(body.clone(), format).unwrap();
            let mut out = Vec::new();
            std::io::Read::read_to_end(&mut flate2::read::GzDecoder::new(gz.as_slice()), &mut out)
                .unwrap();
            assert_eq!(out, *body);
            assert_eq!(
                Coding::Identity.encode(body.clone(), format).unwrap(),
                *body
            );
        }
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
