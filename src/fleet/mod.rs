//! The fleet store: snapshots, the active pointer (with its history) and evolve jobs in one
//! PostgreSQL database that several `evomotion serve` replicas share.
//!
//! The single directory (`--snapshot-dir`) stays the default and needs no database; this module is
//! used only when `--store postgres://…` is given (see [`StoreUrl`]), and the service reaches it
//! through its control plane (`crate::control::postgres`).
//!
//! - [`schema`]: the embedded, versioned migrations, run at start under an advisory lock so that
//!   replicas starting together migrate once.
//! - [`snapshot_rows`]: verified snapshot bytes and the activation log; every change is announced with
//!   `NOTIFY`.
//! - [`job_rows`]: the job records' rows, claimed with `FOR UPDATE SKIP LOCKED` and held by a lease that the
//!   owner's heartbeat renews; an expired lease makes the job `interrupted`.
//! - [`replica`]: what one replica runs: the in-memory copy it serves from (kept in step by
//!   `LISTEN` plus a periodic re-check), the store's health, the claimed jobs (each run by
//!   [`crate::jobs::runner`] under a heartbeat) and the reaper.
//!
//! Client crate: tokio-postgres with deadpool-postgres (docs/ARCHITECTURE.md says why).

pub mod job_rows;
pub mod replica;
pub mod schema;
pub mod snapshot_rows;

use std::path::PathBuf;
use std::time::Duration;

use deadpool_postgres::{Manager, ManagerConfig, Pool, RecyclingMethod, Runtime};
use tokio_postgres::NoTls;

pub use replica::Fleet;

use crate::jobs::JobError;
use crate::snapshot::SnapshotError;
use crate::snapshot::store::StoreError;

/// How long a request waits for a connection, or for one to be made, before the store counts as
/// unavailable.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(2);

/// Where the store lives, from `--store` (or `EVOMOTION_STORE`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StoreUrl {
    /// A directory of snapshot files (the default: `--snapshot-dir`).
    Directory(PathBuf),
    /// A PostgreSQL connection string (`postgres://` or `postgresql://`).
    Postgres(String),
}

impl StoreUrl {
    /// Reads `--store`: absent means the snapshot directory, a `postgres://` or `postgresql://`
    /// URL means PostgreSQL, anything else is a directory path.
    pub fn parse(store: Option<&str>, snapshot_dir: &std::path::Path) -> Self {
        match store {
            None | Some("") => Self::Directory(snapshot_dir.to_path_buf()),
            Some(url) if url.starts_with("postgres://") || url.starts_with("postgresql://") => {
                Self::Postgres(url.to_owned())
            }
            Some(dir) => Self::Directory(PathBuf::from(dir)),
        }
    }

    /// What the log may show of `--store`: a directory as is, a PostgreSQL URL without its
    /// password.
    pub fn describe(store: Option<&str>) -> String {
        match store {
            None | Some("") => "directory (--snapshot-dir)".into(),
            Some(url) if url.starts_with("postgres://") || url.starts_with("postgresql://") => {
                redact(url)
            }
            Some(dir) => format!("directory {dir}"),
        }
    }
}

/// `postgres://user:secret@host/db` → `postgres://user:***@host/db`.
fn redact(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else {
        return url.to_owned();
    };
    match rest.split_once('@') {
        Some((userinfo, host)) => match userinfo.split_once(':') {
            Some((user, _)) => format!("{scheme}://{user}:***@{host}"),
            None => url.to_owned(),
        },
        None => url.to_owned(),
    }
}

/// What the fleet store refuses or fails at.
#[derive(Debug, thiserror::Error)]
pub enum FleetError {
    /// The store URL does not parse.
    #[error("the store URL is not a usable PostgreSQL URL: {0}")]
    BadUrl(String),
    /// The database cannot be reached (down, restarting, or no connection free in time).
    #[error("the PostgreSQL store is unreachable ({0}); retry shortly")]
    Unavailable(String),
    /// The database answered with an error (a defect or a schema that is not ours).
    #[error("the PostgreSQL store failed: {0}")]
    Database(String),
    /// The database's schema is newer than this binary.
    #[error(
        "the database schema is at version {found}, newer than this evomotion knows ({known}); \
         upgrade evomotion"
    )]
    SchemaTooNew {
        /// Version in the database.
        found: i32,
        /// Newest version this binary has.
        known: i32,
    },
    /// A refusal the directory store makes as well, with its words: no snapshot with this id
    /// ([`StoreError::NotFound`]), or another snapshot with it ([`StoreError::Conflict`]); at
    /// start, a snapshot file that does not exist ([`StoreError::NoSuchFile`]) or is refused
    /// ([`StoreError::Import`]).
    #[error(transparent)]
    Store(StoreError),
    /// A snapshot does not verify.
    #[error(transparent)]
    Snapshot(#[from] SnapshotError),
    /// A refusal the directory store's jobs make as well, with its words: no job with this id
    /// ([`JobError::NotFound`]), or one that has finished ([`JobError::Finished`]).
    #[error(transparent)]
    Job(JobError),
    /// The fleet's job queue is full.
    #[error(
        "the job queue is full ({capacity} jobs queued across the fleet); retry later or cancel a \
         job with DELETE /jobs/{{id}}"
    )]
    QueueFull {
        /// Jobs that may wait at once.
        capacity: usize,
    },
}

impl FleetError {
    /// [`StoreError::NotFound`] for `id`.
    pub fn not_found(id: &str) -> Self {
        FleetError::Store(StoreError::NotFound { id: id.to_owned() })
    }
}

impl From<tokio_postgres::Error> for FleetError {
    fn from(e: tokio_postgres::Error) -> Self {
        // an error the server sent is about the statement; anything else is the connection
        match e.as_db_error() {
            Some(db) if !is_shutdown_code(db.code()) => Self::Database(db.to_string()),
            _ => Self::Unavailable(e.to_string()),
        }
    }
}

impl From<deadpool_postgres::PoolError> for FleetError {
    fn from(e: deadpool_postgres::PoolError) -> Self {
        match e {
            deadpool_postgres::PoolError::Backend(e) => e.into(),
            other => Self::Unavailable(other.to_string()),
        }
    }
}

/// Server errors that mean "the server is going away or not up yet", not "your statement".
fn is_shutdown_code(code: &tokio_postgres::error::SqlState) -> bool {
    use tokio_postgres::error::SqlState;
    [
        SqlState::ADMIN_SHUTDOWN,
        SqlState::CRASH_SHUTDOWN,
        SqlState::CANNOT_CONNECT_NOW,
        SqlState::CONNECTION_FAILURE,
        SqlState::CONNECTION_EXCEPTION,
        SqlState::TOO_MANY_CONNECTIONS,
    ]
    .contains(code)
}

impl FleetError {
    /// Whether retrying later may succeed (the database is down or busy).
    pub fn is_unavailable(&self) -> bool {
        matches!(self, Self::Unavailable(_))
    }
}

/// The connection settings of `url`, with the connect timeout and application name set.
///
/// # Errors
/// [`FleetError::BadUrl`].
pub fn pg_config(url: &str) -> Result<tokio_postgres::Config, FleetError> {
    let mut config: tokio_postgres::Config = url
        .parse()
        .map_err(|e: tokio_postgres::Error| FleetError::BadUrl(e.to_string()))?;
    config.connect_timeout(CONNECT_TIMEOUT);
    if config.get_application_name().is_none() {
        config.application_name("evomotion");
    }
    Ok(config)
}

/// A connection pool on `url` (no connection is made yet). Connections are checked with a round
/// trip before reuse, so a database restart costs one failed check, not a failed request.
///
/// # Errors
/// [`FleetError::BadUrl`].
pub fn pool(url: &str, max_size: usize) -> Result<Pool, FleetError> {
    let manager = Manager::from_config(
        pg_config(url)?,
        NoTls,
        ManagerConfig {
            recycling_method: RecyclingMethod::Verified,
        },
    );
    Pool::builder(manager)
        .max_size(max_size)
        .runtime(Runtime::Tokio1)
        .wait_timeout(Some(CONNECT_TIMEOUT))
        .create_timeout(Some(CONNECT_TIMEOUT))
        .recycle_timeout(Some(CONNECT_TIMEOUT))
        .build()
        .map_err(|e| FleetError::BadUrl(e.to_string()))
}

/// Opens a pool on `url` and migrates the schema: what the CLI and every replica do first.
///
/// # Errors
/// As [`pool`] and [`schema::migrate`].
pub async fn connect(url: &str, max_size: usize) -> Result<Pool, FleetError> {
    let pool = pool(url, max_size)?;
    let mut client = pool.get().await?;
    schema::migrate(&mut client).await?;
    Ok(pool)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn store_urls_choose_the_backend_and_hide_passwords() {
        let dir = std::path::Path::new("db_snapshots");
        assert_eq!(StoreUrl::parse(None, dir), StoreUrl::Directory(dir.into()));
        assert_eq!(
            StoreUrl::parse(Some("/srv/snaps"), dir),
            StoreUrl::Directory("/srv/snaps".into())
        );
        assert_eq!(
            StoreUrl::parse(Some("postgresql://u@h/db"), dir),
            StoreUrl::Postgres("postgresql://u@h/db".into())
        );
        let shown = StoreUrl::describe(Some("postgres://evo:s3cret@db:5432/evomotion"));
        assert_eq!(shown, "postgres://evo:***@db:5432/evomotion");
        assert!(!shown.contains("s3cret"));
    }

    #[test]
    fn a_url_that_does_not_parse_is_refused() {
        assert!(matches!(
            pg_config("postgres://h:notaport/db"),
            Err(FleetError::BadUrl(_))
        ));
    }
}
