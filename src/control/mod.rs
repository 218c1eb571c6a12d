//! The control plane: where snapshots are stored and activated and where evolve jobs are queued,
//! run and recorded, behind one trait, [`ControlPlane`], with two implementations:
//!
//! - [`directory::DirectoryPlane`]: one process and its snapshot directory (`--snapshot-dir`):
//!   the [`SnapshotStore`] files and the job records and worker pool of [`crate::jobs`].
//! - [`postgres::PostgresPlane`]: a replica of a fleet that shares one PostgreSQL database
//!   (`--store postgres://…`, [`crate::fleet`]).
//!
//! Requests read snapshots from the serving copy ([`ControlPlane::serving`]), which both keep in
//! memory, so `/generate` never waits on the plane; every change goes through the plane. Each HTTP
//! handler has one path over `Arc<dyn ControlPlane>`.
//!
//! The trait is object-safe through `async-trait` (one boxed future a call): the calls are
//! admin and job routes that wait on the disk or the database anyway, and a trait object keeps the
//! handlers free of any knowledge of which plane serves them.

pub mod directory;
pub mod postgres;

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use serde::Serialize;
use tokio::sync::watch;

use crate::fleet::FleetError;
use crate::jobs::{JobError, JobRecord, JobSpec, JobState};
use crate::snapshot::Snapshot;
use crate::snapshot::store::{ActivationRecord, Entry, Inserted, SnapshotStore, StoreError};

/// What a control plane refuses or fails at: its store's own error.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// The snapshot directory.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// The job records and workers of the directory store.
    #[error(transparent)]
    Jobs(#[from] JobError),
    /// The PostgreSQL store.
    #[error(transparent)]
    Fleet(#[from] FleetError),
    /// Blocking work the plane handed to a thread did not finish (it panicked).
    #[error("a blocking task of the control plane failed")]
    Blocking(#[from] tokio::task::JoinError),
}

impl ControlError {
    /// Whether this says the job asked for does not exist.
    pub fn is_job_not_found(&self) -> bool {
        matches!(
            self,
            Self::Jobs(JobError::NotFound { .. })
                | Self::Fleet(FleetError::Job(JobError::NotFound { .. }))
        )
    }
}

/// A job as `GET /jobs/{id}` shows it: its record and, on a shared store, its owner.
#[derive(Debug, Clone, Serialize)]
pub struct JobView {
    /// The record.
    #[serde(flatten)]
    pub record: JobRecord,
    /// On a store several replicas share, the replica that claimed the job (`Some(None)` while
    /// none has); `None` (and absent from the JSON) on the directory store, where this process
    /// runs every job.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub owner: Option<Option<String>>,
}

/// How to follow one job: a signal, and how often to read it again without one.
#[derive(Debug)]
pub struct JobWatch {
    /// Changes whenever the job may have changed.
    pub changes: watch::Receiver<u64>,
    /// Period of the re-read that backs up the signal (a notification lost with a database
    /// connection); `None` where the signal never misses a change.
    pub recheck: Option<Duration>,
}

/// Snapshots and jobs of the service (see the module docs).
#[async_trait::async_trait]
pub trait ControlPlane: Send + Sync + std::fmt::Debug {
    /// The store's name in answers and metrics: `directory` or `postgres`.
    fn backend(&self) -> &'static str;

    /// The serving copy: every stored snapshot verified in memory and the active one, read by
    /// requests without waiting on the plane.
    fn serving(&self) -> Arc<SnapshotStore>;

    /// This replica's name on a store several replicas share; `None` on the directory store.
    fn replica(&self) -> Option<&str>;

    /// Whether the store answered its last probe (the directory store always does).
    fn is_healthy(&self) -> bool;

    /// Memory, in bytes, that storing an upload of `size` bytes holds beyond its verification.
    fn upload_overhead(&self, size: u64) -> u64;

    /// Stores the snapshot uploaded to the temporary file `temp` (in the serving copy's
    /// directory), verifying it first. Takes the file over: it is renamed or removed, whatever
    /// happens to the caller.
    async fn store_upload(&self, temp: PathBuf) -> Result<(Entry, Inserted), ControlError>;

    /// Makes a stored snapshot the active one (on a shared store: for every replica), applied
    /// here before it returns.
    async fn activate(&self, id: &str) -> Result<Entry, ControlError>;

    /// The activations, newest first, at most `limit`.
    async fn activation_history(&self, limit: usize)
    -> Result<Vec<ActivationRecord>, ControlError>;

    /// Admits an evolve job of `source` (the snapshot `spec.from`, resolved from the serving
    /// copy).
    async fn submit(&self, spec: JobSpec, source: Arc<Snapshot>)
    -> Result<JobRecord, ControlError>;

    /// Every job, oldest first.
    async fn jobs(&self) -> Result<Vec<JobRecord>, ControlError>;

    /// One job.
    async fn job(&self, id: &str) -> Result<JobView, ControlError>;

    /// How many jobs are in each state.
    async fn job_counts(&self) -> Result<Vec<(JobState, usize)>, ControlError>;

    /// Asks a queued or running job to stop.
    async fn cancel(&self, id: &str) -> Result<JobRecord, ControlError>;

    /// Starts following a job (before its first read, so that no change is missed).
    async fn watch_job(&self, id: &str) -> Result<JobWatch, ControlError>;

    /// After the shutdown signal: stops admitting jobs, stops the running ones (they end
    /// `interrupted`) and waits up to `grace` for their ends to be recorded. Returns whether
    /// every one was.
    async fn shutdown(&self, grace: Duration) -> bool;
}
