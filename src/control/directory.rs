//! The control plane of one process and its snapshot directory: the [`SnapshotStore`] files (the
//! serving copy is the store itself), the job records under `jobs/` and the worker pool.
//!
//! The store and the registry do blocking file I/O: every call that writes runs in
//! `spawn_blocking`.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use super::{ControlError, ControlPlane, JobView, JobWatch};
use crate::config::Config;
use crate::jobs::{
    JobError, JobRecord, JobRegistry, JobService, JobServiceOptions, JobSpec, JobState,
};
use crate::snapshot::Snapshot;
use crate::snapshot::store::{
    ActivationRecord, BY_HTTP, DirLock, Entry, Inserted, SnapshotStore, StoreError,
};

/// The directory store (see the module docs).
#[derive(Debug)]
pub struct DirectoryPlane {
    store: Arc<SnapshotStore>,
    jobs: Arc<JobService>,
    /// The exclusive lock on the snapshot directory, held while the plane lives.
    _lock: DirLock,
}

impl DirectoryPlane {
    /// Locks `dir`, removes the temporary files interrupted writes left, opens the snapshot store
    /// (logging the files it skips), activates the start snapshot (`--snapshot`), opens the job
    /// records and starts the workers. Blocking.
    ///
    /// # Errors
    /// The directory locked by another process or unusable, the requested snapshot missing, the
    /// job records unusable, a worker thread that does not start.
    pub fn open(config: &Config, dir: &Path) -> Result<Self, ControlError> {
        // the lock first: nothing in the directory is changed before this process owns it
        let lock = DirLock::acquire(dir)?;
        for d in [dir.to_path_buf(), dir.join("jobs")] {
            for stale in crate::snapshot::remove_temp_files(&d) {
                match &stale.removed {
                    Ok(()) => tracing::info!(
                        file = %stale.path.display(),
                        size_bytes = stale.size_bytes,
                        "removed a temporary file left by an interrupted write"
                    ),
                    Err(e) => tracing::warn!(
                        file = %stale.path.display(),
                        size_bytes = stale.size_bytes,
                        error = %e,
                        "could not remove a temporary file left by an interrupted write"
                    ),
                }
            }
        }
        let (store, skipped) = SnapshotStore::open(dir)?;
        for s in &skipped {
            tracing::warn!(file = %s.path.display(), error = %crate::telemetry::error_chain(&s.error), "snapshot file skipped");
        }
        let store = Arc::new(store);
        match store.activate_at_start(config.snapshot.as_deref())? {
            Some(active) => tracing::info!(
                snapshot = %active.id(),
                structure = %active.database().spec(),
                primitives = active.database().primitives().len(),
                "snapshot active"
            ),
            None => tracing::warn!(
                dir = %dir.display(),
                "no snapshot to activate: the service is not ready until one is uploaded and activated"
            ),
        }
        let (registry, skipped) = JobRegistry::open(dir.join("jobs"))?;
        for s in &skipped {
            tracing::warn!(file = %s.path.display(), problem = %s.problem, "job record skipped");
        }
        let jobs = JobService::start(
            Arc::new(registry),
            Arc::clone(&store),
            &JobServiceOptions {
                workers: config.job_workers,
                queue: config.job_queue,
                evolve_threads: config.evolve_threads,
                nice: config.job_nice,
            },
        )?;
        Ok(Self {
            store,
            jobs: Arc::new(jobs),
            _lock: lock,
        })
    }

    /// Runs `work` on the job service off the async threads.
    async fn with_jobs<T: Send + 'static>(
        &self,
        work: impl FnOnce(&JobService) -> Result<T, JobError> + Send + 'static,
    ) -> Result<T, ControlError> {
        let jobs = Arc::clone(&self.jobs);
        Ok(tokio::task::spawn_blocking(move || work(&jobs)).await??)
    }

    /// Runs `work` on the snapshot store off the async threads.
    async fn with_store<T: Send + 'static>(
        &self,
        work: impl FnOnce(&SnapshotStore) -> T + Send + 'static,
    ) -> Result<T, ControlError> {
        let store = Arc::clone(&self.store);
        Ok(tokio::task::spawn_blocking(move || work(&store)).await?)
    }
}

#[async_trait::async_trait]
impl ControlPlane for DirectoryPlane {
    fn backend(&self) -> &'static str {
        "directory"
    }

    fn serving(&self) -> Arc<SnapshotStore> {
        Arc::clone(&self.store)
    }

    fn replica(&self) -> Option<&str> {
        None
    }

    fn is_healthy(&self) -> bool {
        true
    }

    fn upload_overhead(&self, _size: u64) -> u64 {
        // the bytes are verified from the file, not held
        0
    }

    async fn store_upload(&self, temp: PathBuf) -> Result<(Entry, Inserted), ControlError> {
        Ok(self
            .with_store(move |store| store.insert_temp_file(&temp))
            .await??)
    }

    async fn activate(&self, id: &str) -> Result<Entry, ControlError> {
        let id = id.to_owned();
        let activated = self
            .with_store(move |store| store.activate_by(&id, BY_HTTP))
            .await??;
        let id = activated.id().to_string();
        Ok(self.store.get(&id).ok_or(StoreError::NotFound { id })?)
    }

    async fn activation_history(
        &self,
        limit: usize,
    ) -> Result<Vec<ActivationRecord>, ControlError> {
        self.with_store(move |store| store.history(limit)).await
    }

    async fn submit(
        &self,
        spec: JobSpec,
        source: Arc<Snapshot>,
    ) -> Result<JobRecord, ControlError> {
        self.with_jobs(move |jobs| jobs.submit(spec, source)).await
    }

    async fn jobs(&self) -> Result<Vec<JobRecord>, ControlError> {
        Ok(self.jobs.registry().list())
    }

    async fn job(&self, id: &str) -> Result<JobView, ControlError> {
        let record = self
            .jobs
            .registry()
            .get(id)
            .ok_or_else(|| JobError::NotFound { id: id.to_owned() })?;
        Ok(JobView {
            record,
            owner: None,
        })
    }

    async fn job_counts(&self) -> Result<Vec<(JobState, usize)>, ControlError> {
        Ok(self.jobs.registry().counts().to_vec())
    }

    async fn cancel(&self, id: &str) -> Result<JobRecord, ControlError> {
        let id = id.to_owned();
        self.with_jobs(move |jobs| jobs.cancel(&id)).await
    }

    async fn watch_job(&self, id: &str) -> Result<JobWatch, ControlError> {
        let changes = self
            .jobs
            .registry()
            .subscribe(id)
            .ok_or_else(|| JobError::NotFound { id: id.to_owned() })?;
        // every change of the record signals
        Ok(JobWatch {
            changes,
            recheck: None,
        })
    }

    async fn shutdown(&self, grace: Duration) -> bool {
        self.with_jobs(move |jobs| Ok(jobs.shutdown(grace)))
            .await
            .unwrap_or(false)
    }
}
