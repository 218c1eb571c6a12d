//! The admin guard for evolve, cancel, upload and activate.
//!
//! With `EVOMOTION_ADMIN_TOKEN` set, a request needs `Authorization: Bearer <token>` (compared in
//! constant time); without it, only loopback clients are admitted, so a service bound to the LAN
//! without a token cannot be steered from the LAN.
//!
//! A request that carries `Forwarded` or `X-Forwarded-For` came through a proxy (the shipped
//! HAProxy config adds `X-Forwarded-For`), so its loopback peer is the proxy, not the client: such a
//! request is never admitted as a loopback client. Behind a proxy, set the token.

use std::net::{IpAddr, SocketAddr};
use std::sync::Arc;

use axum::extract::{ConnectInfo, FromRequestParts};
use axum::http::request::Parts;
use axum::http::{HeaderValue, StatusCode, header};
use sha2::{Digest, Sha256};

use super::problem::{Problem, types};
use super::state::AppState;
use crate::config::AdminToken;

/// Why an admin request is refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum AdminDenied {
    /// A token is configured and the request carries no bearer credentials.
    #[error(
        "this admin route needs the header `Authorization: Bearer <token>` (EVOMOTION_ADMIN_TOKEN)"
    )]
    MissingToken,
    /// A token is configured and the request's token is a different one.
    #[error("the bearer token is not the configured admin token")]
    WrongToken,
    /// No token is configured and the client is not on loopback.
    #[error(
        "admin routes answer only loopback clients while EVOMOTION_ADMIN_TOKEN is unset; set it on \
         the server and send `Authorization: Bearer <token>`"
    )]
    NotLoopback,
    /// No token is configured, the peer is on loopback, but the request carries a forwarding
    /// header: the peer is a proxy, and the client behind it is unknown.
    #[error(
        "admin routes answer only loopback clients while EVOMOTION_ADMIN_TOKEN is unset, and this \
         request came through a proxy (it carries a Forwarded or X-Forwarded-For header), so its \
         client is not known to be local; set EVOMOTION_ADMIN_TOKEN on the server and send \
         `Authorization: Bearer <token>`"
    )]
    Proxied,
}

/// Decides whether an admin request is admitted.
///
/// `authorization` is the raw `Authorization` header if any, `peer` the client address,
/// `forwarded` whether the request carries a `Forwarded` or `X-Forwarded-For` header.
///
/// # Errors
/// The reason for refusing.
pub fn admit(
    token: Option<&AdminToken>,
    authorization: Option<&str>,
    peer: IpAddr,
    forwarded: bool,
) -> Result<(), AdminDenied> {
    match token {
        None => {
            let loopback = match peer {
                IpAddr::V4(v4) => v4.is_loopback(),
                IpAddr::V6(v6) => {
                    v6.is_loopback() || v6.to_ipv4_mapped().is_some_and(|v4| v4.is_loopback())
                }
            };
            match (loopback, forwarded) {
                (true, false) => Ok(()),
                (true, true) => Err(AdminDenied::Proxied),
                (false, _) => Err(AdminDenied::NotLoopback),
            }
        }
        Some(token) => {
            let given = authorization
                .and_then(|value| {
                    let (scheme, rest) = value.trim().split_once(' ')?;
                    scheme.eq_ignore_ascii_case("bearer").then(|| rest.trim())
                })
                .ok_or(AdminDenied::MissingToken)?;
            if constant_time_eq(given.as_bytes(), token.expose().as_bytes()) {
                Ok(())
            } else {
                Err(AdminDenied::WrongToken)
            }
        }
    }
}

/// Compares two secrets in time independent of where they differ and of their lengths: both are
/// hashed to 32 bytes, then every byte is compared.
pub fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    let ha = Sha256::digest(a);
    let hb = Sha256::digest(b);
    let diff = ha
        .iter()
        .zip(hb.iter())
        .fold(0u8, |acc, (x, y)| acc | (x ^ y));
    diff == 0
}

impl From<AdminDenied> for Problem {
    fn from(e: AdminDenied) -> Self {
        match e {
            AdminDenied::MissingToken | AdminDenied::WrongToken => Problem::new(
                types::UNAUTHORIZED,
                "Unauthorized",
                StatusCode::UNAUTHORIZED,
                e.to_string(),
            )
            .with_header(
                header::WWW_AUTHENTICATE,
                HeaderValue::from_static("Bearer realm=\"evomotion-admin\""),
            ),
            AdminDenied::NotLoopback | AdminDenied::Proxied => Problem::new(
                types::FORBIDDEN,
                "Forbidden",
                StatusCode::FORBIDDEN,
                e.to_string(),
            ),
        }
    }
}

/// Extractor that admits the request to an admin route or rejects it with 401/403.
#[derive(Debug, Clone, Copy)]
pub struct Admin;

impl FromRequestParts<Arc<AppState>> for Admin {
    type Rejection = Problem;

    async fn from_request_parts(
        parts: &mut Parts,
        state: &Arc<AppState>,
    ) -> Result<Self, Self::Rejection> {
        let peer = parts
            .extensions
            .get::<ConnectInfo<SocketAddr>>()
            .map(|ConnectInfo(addr)| addr.ip())
            // Without connection info the peer is unknown, and an unknown peer is not trusted as
            // loopback (the unspecified address is not loopback): failing closed.
            .unwrap_or(IpAddr::from([0, 0, 0, 0]));
        // two credentials are ambiguous (a proxy may have added one): refuse rather than pick
        let mut all = parts.headers.get_all(header::AUTHORIZATION).iter();
        let first = all.next();
        if all.next().is_some() {
            return Err(Problem::new(
                types::MALFORMED_REQUEST,
                "Malformed request",
                StatusCode::BAD_REQUEST,
                "the request carries more than one Authorization header; send exactly one",
            ));
        }
        let authorization = first.and_then(|v| v.to_str().ok());
        admit(
            state.config.admin_token.as_ref(),
            authorization,
            peer,
            forwarded(&parts.headers),
        )?;
        Ok(Self)
    }
}

/// Whether the request carries a forwarding header (`Forwarded`, RFC 7239, or `X-Forwarded-For`),
/// whatever its value: a proxy put it there, or a client pretends one did; either way the peer
/// address is not the client's.
pub fn forwarded(headers: &axum::http::HeaderMap) -> bool {
    headers.contains_key(header::FORWARDED) || headers.contains_key("x-forwarded-for")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn token() -> AdminToken {
        AdminToken::new("0123456789abcdef-secret").unwrap()
    }

    #[test]
    fn without_a_token_only_loopback_is_admitted() {
        let lan: IpAddr = "192.168.1.20".parse().unwrap();
        let mapped: IpAddr = "::ffff:127.0.0.1".parse().unwrap();
        assert_eq!(admit(None, None, lan, false), Err(AdminDenied::NotLoopback));
        assert_eq!(
            admit(None, Some("Bearer anything"), lan, false),
            Err(AdminDenied::NotLoopback)
        );
        assert_eq!(
            admit(None, None, "127.0.0.1".parse().unwrap(), false),
            Ok(())
        );
        assert_eq!(admit(None, None, "::1".parse().unwrap(), false), Ok(()));
        assert_eq!(admit(None, None, mapped, false), Ok(()));
    }

    #[test]
    fn without_a_token_a_forwarded_request_is_not_loopback() {
        for peer in ["127.0.0.1", "::1", "::ffff:127.0.0.1"] {
            let peer: IpAddr = peer.parse().unwrap();
            assert_eq!(admit(None, None, peer, true), Err(AdminDenied::Proxied));
        }
        let lan: IpAddr = "10.0.0.7".parse().unwrap();
        assert_eq!(admit(None, None, lan, true), Err(AdminDenied::NotLoopback));
        // with a token, a proxy in front changes nothing: the bearer decides
        let t = token();
        let local: IpAddr = "127.0.0.1".parse().unwrap();
        assert_eq!(
            admit(
                Some(&t),
                Some("Bearer 0123456789abcdef-secret"),
                local,
                true
            ),
            Ok(())
        );
        assert_eq!(
            admit(Some(&t), None, local, true),
            Err(AdminDenied::MissingToken)
        );
    }

    #[test]
    fn forwarding_headers_are_recognised_in_any_case() {
        let mut headers = axum::http::HeaderMap::new();
        assert!(!forwarded(&headers));
        headers.insert("X-Forwarded-For", HeaderValue::from_static("10.0.0.7"));
        assert!(forwarded(&headers));
        let mut headers = axum::http::HeaderMap::new();
        headers.insert("forwarded", HeaderValue::from_static("for=10.0.0.7"));
        assert!(forwarded(&headers));
        let mut headers = axum::http::HeaderMap::new();
        headers.insert("x-forwarded-for", HeaderValue::from_static(""));
        assert!(forwarded(&headers), "an empty value still names a proxy");
    }

    #[test]
    fn with_a_token_the_bearer_must_match_from_anywhere() {
        let t = token();
        let lan: IpAddr = "10.0.0.7".parse().unwrap();
        let local: IpAddr = "127.0.0.1".parse().unwrap();
        assert_eq!(
            admit(Some(&t), None, local, false),
            Err(AdminDenied::MissingToken)
        );
        assert_eq!(
            admit(Some(&t), Some("Basic abc"), local, false),
            Err(AdminDenied::MissingToken)
        );
        assert_eq!(
            admit(
                Some(&t),
                Some("Bearer 0123456789abcdef-secreT"),
                local,
                false
            ),
            Err(AdminDenied::WrongToken)
        );
        assert_eq!(
            admit(Some(&t), Some("Bearer 0123456789abcdef-secret"), lan, false),
            Ok(())
        );
        assert_eq!(
            admit(Some(&t), Some("bearer 0123456789abcdef-secret"), lan, false),
            Ok(())
        );
    }

    #[test]
    fn constant_time_eq_compares_content_and_length() {
        assert!(constant_time_eq(b"abc", b"abc"));
        assert!(!constant_time_eq(b"abc", b"abd"));
        assert!(!constant_time_eq(b"abc", b"abcd"));
        assert!(!constant_time_eq(b"", b"a"));
    }
}
