//! The control plane of a replica on the PostgreSQL store: snapshots, activations and jobs in the
//! database the fleet shares ([`crate::fleet`]), the serving copy in memory ([`Fleet::serving`]).
//!
//! The serving copy's directory, where uploads are streamed before they are stored, is a private
//! scratch directory under the temp dir, removed again when the plane is dropped; so the snapshot
//! directory (only read, for the import at start) may be read-only.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use tokio_util::sync::CancellationToken;

use super::{ControlError, ControlPlane, JobView, JobWatch};
use crate::config::Config;
use crate::fleet::replica::FleetOptions;
use crate::fleet::{Fleet, FleetError};
use crate::jobs::{JobRecord, JobSpec, JobState};
use crate::snapshot::store::{
    ActivationRecord, DirLock, Entry, Inserted, SnapshotStore, StoreError,
};
use crate::snapshot::{Snapshot, SnapshotError};

/// Re-read period of a followed job (the backstop to the job notifications).
const JOB_RECHECK: Duration = Duration::from_secs(1);

/// A fleet replica (see the module docs).
#[derive(Debug)]
pub struct PostgresPlane {
    fleet: Arc<Fleet>,
    /// The serving copy (the fleet keeps it in step with the database).
    serving: Arc<SnapshotStore>,
    /// The lock on the serving copy's directory (dropped before the scratch directory goes).
    _lock: DirLock,
    /// Removed, with everything in it, when the plane is dropped (last).
    _scratch: ScratchDir,
}

impl PostgresPlane {
    /// Makes the scratch directory and the serving copy in it, then connects to `url` and starts
    /// the replica ([`Fleet::start`]); its background tasks end on `shutdown`. Blocking; call it
    /// inside the runtime (`spawn_blocking`).
    ///
    /// # Errors
    /// No runtime, the scratch directory not made, or as [`Fleet::start`].
    pub fn start(
        config: &Config,
        url: String,
        shutdown: CancellationToken,
    ) -> Result<Self, ControlError> {
        let runtime = tokio::runtime::Handle::try_current().map_err(|e| {
            FleetError::Unavailable(format!("the fleet store needs a runtime: {e}"))
        })?;
        let scratch = ScratchDir::create()?;
        let dir = scratch.0.join("snapshots");
        let lock = DirLock::acquire(&dir)?;
        let (serving, _) = SnapshotStore::open(&dir)?;
        let serving = Arc::new(serving);
        let fleet = Fleet::start(
            FleetOptions {
                url,
                import_dir: config.snapshot_dir.clone(),
                requested: config.snapshot.clone(),
                lease_secs: config.job_lease_secs,
                workers: config.job_workers,
                queue: config.job_queue,
                evolve_threads: config.evolve_threads,
            },
            Arc::clone(&serving),
            shutdown,
            &runtime,
        )?;
        Ok(Self {
            fleet,
            serving,
            _lock: lock,
            _scratch: scratch,
        })
    }
}

#[async_trait::async_trait]
impl ControlPlane for PostgresPlane {
    fn backend(&self) -> &'static str {
        "postgres"
    }

    fn serving(&self) -> Arc<SnapshotStore> {
        Arc::clone(&self.serving)
    }

    fn replica(&self) -> Option<&str> {
        Some(self.fleet.replica())
    }

    fn is_healthy(&self) -> bool {
        self.fleet.is_healthy()
    }

    fn upload_overhead(&self, size: u64) -> u64 {
        // the bytes are held to be sent to the database
        size
    }

    async fn store_upload(&self, temp: PathBuf) -> Result<(Entry, Inserted), ControlError> {
        // read and removed on a blocking thread, which finishes even if this call is dropped
        let bytes = tokio::task::spawn_blocking(move || {
            let read = std::fs::read(&temp).map_err(|source| SnapshotError::Io {
                action: "reading",
                path: temp.clone(),
                source,
            });
            let _ = std::fs::remove_file(&temp);
            read
        })
        .await?
        .map_err(StoreError::Snapshot)?;
        Ok(self.fleet.upload(bytes).await?)
    }

    async fn activate(&self, id: &str) -> Result<Entry, ControlError> {
        Ok(self.fleet.activate(id).await?)
    }

    async fn activation_history(
        &self,
        limit: usize,
    ) -> Result<Vec<ActivationRecord>, ControlError> {
        Ok(self.fleet.activation_history(limit).await?)
    }

    async fn submit(
        &self,
        spec: JobSpec,
        _source: Arc<Snapshot>,
    ) -> Result<JobRecord, ControlError> {
        // queued in the database; the replica that claims it reads `spec.from` from its own copy
        Ok(self.fleet.submit(spec).await?)
    }

    async fn jobs(&self) -> Result<Vec<JobRecord>, ControlError> {
        Ok(self.fleet.jobs().await?)
    }

    async fn job(&self, id: &str) -> Result<JobView, ControlError> {
        let job = self.fleet.job(id).await?;
        Ok(JobView {
            record: job.record,
            owner: Some(job.owner),
        })
    }

    async fn job_counts(&self) -> Result<Vec<(JobState, usize)>, ControlError> {
        let counts = self.fleet.job_counts().await?;
        Ok(counts
            .into_iter()
            .map(|(state, n)| (state, usize::try_from(n).unwrap_or(0)))
            .collect())
    }

    async fn cancel(&self, id: &str) -> Result<JobRecord, ControlError> {
        Ok(self.fleet.cancel(id).await?)
    }

    async fn watch_job(&self, id: &str) -> Result<JobWatch, ControlError> {
        // subscribed before the job is read, so no change between them is missed; a change of
        // any job (from any replica) signals
        let changes = self.fleet.job_changes();
        self.fleet.job(id).await?;
        Ok(JobWatch {
            changes,
            recheck: Some(JOB_RECHECK),
        })
    }

    async fn shutdown(&self, grace: Duration) -> bool {
        // the shutdown token, cancelled by now, asks the running jobs to stop
        self.fleet.drain(grace).await
    }
}

/// A directory under the temp dir that is removed, with everything in it, when this value is
/// dropped: on a clean stop, and on a start-up that fails after it was made.
#[derive(Debug)]
struct ScratchDir(PathBuf);

impl ScratchDir {
    /// A new, empty `evomotion-replica-<uuid>` under [`std::env::temp_dir`] (`$TMPDIR`).
    fn create() -> Result<Self, StoreError> {
        let path = std::env::temp_dir().join(format!(
            "evomotion-replica-{}",
            uuid::Uuid::new_v4().simple()
        ));
        std::fs::create_dir(&path).map_err(|source| StoreError::Io {
            action: "creating",
            path: path.clone(),
            source,
        })?;
        Ok(Self(path))
    }
}

impl Drop for ScratchDir {
    fn drop(&mut self) {
        if let Err(e) = std::fs::remove_dir_all(&self.0) {
            tracing::warn!(dir = %self.0.display(), error = %e, "could not remove the scratch directory");
        }
    }
}
