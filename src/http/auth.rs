//! The admin guard for evolve, cancel, upload and activate.
//!
//! With `EVOMOTION_ADMIN_TOKEN` set, a request needs `Authorization: Bearer <token>` (compared in
//! constant time); without it, only loopback clients are admitted, so a service bound to the LAN
//! without a token cannot be steered from the LAN.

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
}

/// Decides whether an admin request is admitted.
///
/// `authorization` is the raw `Authorization` header if any, `peer` the client address.
///
/// # Errors
/// The reason for refusing.
pub fn admit(
    token: Option<&AdminToken>,
    authorization: Option<&str>,
    peer: IpAddr,
) -> Result<(), AdminDenied> {
    match token {
        None => {
            let loopback = match peer {
                IpAddr::V4(v4) => v4.is_loopback(),
                IpAddr::V6(v6) => {
                    v6.is_loopback() || v6.to_ipv4_mapped().is_some_and(|v4| v4.is_loopback())
                }
            };
            if loopback {
                Ok(())
            } else {
                Err(AdminDenied::NotLoopback)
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
            AdminDenied::NotLoopback => Problem::new(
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
        admit(state.config.admin_token.as_ref(), authorization, peer)?;
        Ok(Self)
    }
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
        assert_eq!(admit(None, None, lan), Err(AdminDenied::NotLoopback));
        assert_eq!(
            admit(None, Some("Bearer anything"), lan),
            Err(AdminDenied::NotLoopback)
        );
        assert_eq!(admit(None, None, "127.0.0.1".parse().unwrap()), Ok(()));
        assert_eq!(admit(None, None, "::1".parse().unwrap()), Ok(()));
        assert_eq!(admit(None, None, mapped), Ok(()));
    }

    #[test]
    fn with_a_token_the_bearer_must_match_from_anywhere() {
        let t = token();
        let lan: IpAddr = "10.0.0.7".parse().unwrap();
        let local: IpAddr = "127.0.0.1".parse().unwrap();
        assert_eq!(admit(Some(&t), None, local), Err(AdminDenied::MissingToken));
        assert_eq!(
            admit(Some(&t), Some("Basic abc"), local),
            Err(AdminDenied::MissingToken)
        );
        assert_eq!(
            admit(Some(&t), Some("Bearer 0123456789abcdef-secreT"), local),
            Err(AdminDenied::WrongToken)
        );
        assert_eq!(
            admit(Some(&t), Some("Bearer 0123456789abcdef-secret"), lan),
            Ok(())
        );
        assert_eq!(
            admit(Some(&t), Some("bearer 0123456789abcdef-secret"), lan),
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
