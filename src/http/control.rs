//! The control plane's errors as problems: a refusal both stores make answers the same on both
//! (the same status, type and words); the PostgreSQL store being unreachable is a 503 with
//! `Retry-After`.

use axum::http::{HeaderValue, StatusCode, header};

use crate::control::ControlError;
use crate::fleet::FleetError;
use crate::http::problem::{Problem, retry_after, types};
use crate::http::routes::jobs::queue_full;

impl From<ControlError> for Problem {
    fn from(e: ControlError) -> Self {
        match e {
            ControlError::Store(e) => e.into(),
            ControlError::Jobs(e) => e.into(),
            ControlError::Fleet(e) => e.into(),
            ControlError::Blocking(e) => Problem::internal(&e),
        }
    }
}

impl From<FleetError> for Problem {
    fn from(e: FleetError) -> Self {
        match e {
            FleetError::Unavailable(_) => Problem::new(
                types::STORE_UNAVAILABLE,
                "Store unavailable",
                StatusCode::SERVICE_UNAVAILABLE,
                "the snapshot and job store (PostgreSQL) is unreachable; /generate keeps \
                 answering from memory; retry this request shortly",
            )
            .with_header(
                header::RETRY_AFTER,
                HeaderValue::from(retry_after::STORE_UNAVAILABLE_SECS),
            ),
            FleetError::Store(inner) => inner.into(),
            FleetError::Snapshot(inner) => inner.into(),
            FleetError::Job(inner) => inner.into(),
            FleetError::QueueFull { capacity } => queue_full(capacity, e.to_string()),
            FleetError::BadUrl(_) | FleetError::Database(_) | FleetError::SchemaTooNew { .. } => {
                Problem::internal(&e)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::jobs::{JobError, JobState};
    use crate::snapshot::store::StoreError;

    /// The PostgreSQL store refuses a missing or conflicting snapshot, a missing or finished job,
    /// as the directory store does: the same status, type and words.
    #[test]
    fn the_fleet_store_refuses_as_the_directory_store_does() {
        let conflict = || StoreError::Conflict {
            id: "default".into(),
            existing: "sha256:aa".into(),
            incoming: "sha256:bb".into(),
        };
        let finished = || JobError::Finished {
            id: "j".into(),
            state: JobState::Succeeded,
        };
        let cases = [
            (
                FleetError::not_found("nope"),
                ControlError::Store(StoreError::NotFound { id: "nope".into() }),
                StatusCode::NOT_FOUND,
            ),
            (
                FleetError::Store(conflict()),
                ControlError::Store(conflict()),
                StatusCode::CONFLICT,
            ),
            (
                FleetError::Job(JobError::NotFound { id: "j".into() }),
                ControlError::Jobs(JobError::NotFound { id: "j".into() }),
                StatusCode::NOT_FOUND,
            ),
            (
                FleetError::Job(finished()),
                ControlError::Jobs(finished()),
                StatusCode::CONFLICT,
            ),
        ];
        for (fleet, store, status) in cases {
            let (fleet, store) = (
                Problem::from(ControlError::Fleet(fleet)),
                Problem::from(store),
            );
            assert_eq!(fleet.status, status);
            assert_eq!(
                (fleet.kind, fleet.title, fleet.status, &fleet.detail),
                (store.kind, store.title, store.status, &store.detail)
            );
        }
        let detail = Problem::from(FleetError::not_found("nope")).detail;
        assert!(detail.contains("no snapshot with id `nope`"), "{detail}");
    }

    #[test]
    fn an_unreachable_store_is_503_with_retry_after_and_a_full_queue_429() {
        let p = Problem::from(ControlError::Fleet(FleetError::Unavailable("down".into())));
        assert_eq!(p.status, StatusCode::SERVICE_UNAVAILABLE);
        assert_eq!(p.kind, types::STORE_UNAVAILABLE);
        assert!(
            p.headers
                .iter()
                .any(|(name, _)| name == header::RETRY_AFTER)
        );
        let p = Problem::from(FleetError::QueueFull { capacity: 3 });
        assert_eq!(p.status, StatusCode::TOO_MANY_REQUESTS);
        assert_eq!(p.extensions["capacity"], 3);
    }
}
