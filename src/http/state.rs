//! [`AppState`]: configuration, the snapshot store, the job service, metrics and the contract.

use std::sync::Arc;

use axum::body::Bytes;
use metrics_exporter_prometheus::PrometheusHandle;
use tokio_util::sync::CancellationToken;

use super::compute::Compute;
use super::reports::{REPORT_CACHE_ENTRIES, REPORT_QUEUE, ReportCache};
use crate::config::{Config, ConfigError};
use crate::jobs::{JobError, JobRegistry, JobService, JobServiceOptions};
use crate::snapshot::store::{DirLock, SnapshotStore, StoreError};

/// The OpenAPI document, as written (YAML).
pub const OPENAPI_YAML: &str = include_str!("../../openapi/openapi.yaml");

/// Everything a handler needs, shared as `Arc<AppState>`.
#[derive(Debug)]
pub struct AppState {
    /// The effective configuration.
    pub config: Config,
    /// Snapshots and the active one.
    pub store: Arc<SnapshotStore>,
    /// Evolve jobs.
    pub jobs: Arc<JobService>,
    /// Prometheus rendering.
    pub metrics: PrometheusHandle,
    /// The OpenAPI document as JSON bytes.
    pub openapi: Bytes,
    /// Cancelled when the service shuts down (ends event streams).
    pub shutdown: CancellationToken,
    /// Set on SIGTERM or ctrl-c: from then on `/readyz` answers 503 while the service still serves
    /// for `--drain-secs`, then [`AppState::shutdown`] follows.
    pub draining: std::sync::atomic::AtomicBool,
    /// Computed snapshot reports (`GET /snapshots/{id}/report`).
    pub reports: Arc<ReportCache>,
    /// The one admission to CPU work on the request path (`/generate`, `/generate/batch` items,
    /// reports): `--generate-concurrency` permits, see [`Compute`].
    pub compute: Arc<Compute>,
    /// Admission to receiving a snapshot upload (`--upload-concurrency` permits), so that only so
    /// many large bodies are read, written and verified at once.
    pub uploads: Arc<tokio::sync::Semaphore>,
    /// The memory uploads' verification may take at once (`--upload-memory-bytes`), in MiB
    /// permits: each verification holds what its JSON is estimated to need
    /// ([`crate::snapshot::ParseMemory`]).
    pub upload_memory: Arc<tokio::sync::Semaphore>,
    /// Open event streams, in all and per job (`--max-event-streams`,
    /// `--max-event-streams-per-job`).
    pub streams: Arc<super::edge::StreamCaps>,
    /// The exclusive lock on the snapshot directory, held while the state lives.
    _lock: DirLock,
    /// The fleet store (`--store postgres://…`), `None` on the directory store.
    pub fleet: Option<Arc<crate::fleet::Fleet>>,
    /// The fleet replica's private scratch directory, removed when the state is dropped (last,
    /// after the lock in it); `None` on the directory store.
    _scratch: Option<ScratchDir>,
}

/// A directory under the temp dir that is removed, with everything in it, when this value is
/// dropped: on a clean stop, and on a start-up that fails after it was made.
#[derive(Debug)]
struct ScratchDir(std::path::PathBuf);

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

/// Why the service could not start.
#[derive(Debug, thiserror::Error)]
pub enum StartupError {
    /// A configuration value is out of bounds.
    #[error("configuration: {0}")]
    Config(#[from] ConfigError),
    /// The snapshot directory or the requested snapshot is unusable.
    #[error("snapshot store: {0}")]
    Store(#[from] StoreError),
    /// The PostgreSQL store is unusable.
    #[error("fleet store: {0}")]
    Fleet(#[from] crate::fleet::FleetError),
    /// The job records or workers are unusable.
    #[error("jobs: {0}")]
    Jobs(#[from] JobError),
    /// The built-in OpenAPI document does not parse (a build defect).
    #[error("openapi document: {0}")]
    OpenApi(#[from] serde_yaml::Error),
    /// The OpenAPI document does not encode as JSON (a build defect).
    #[error("openapi document: {0}")]
    OpenApiJson(#[from] serde_json::Error),
}

impl AppState {
    /// Validates the configuration, opens the snapshot store (logging files it skips), activates
    /// the start snapshot, opens the job records and starts the workers. Blocking: call it before
    /// the runtime serves, or in `spawn_blocking`.
    ///
    /// # Errors
    /// See [`StartupError`].
    pub fn new(config: Config) -> Result<Self, StartupError> {
        config.validate()?;
        let snapshot_dir =
            match crate::fleet::StoreUrl::parse(config.store.as_deref(), &config.snapshot_dir) {
                crate::fleet::StoreUrl::Postgres(url) => return Self::new_fleet(config, url),
                crate::fleet::StoreUrl::Directory(dir) => dir,
            };
        // the lock first: nothing in the directory is changed before this process owns it
        let lock = DirLock::acquire(&snapshot_dir)?;
        for dir in [snapshot_dir.clone(), snapshot_dir.join("jobs")] {
            for stale in crate::snapshot::remove_temp_files(&dir) {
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
        let (store, skipped) = SnapshotStore::open(&snapshot_dir)?;
        for s in &skipped {
            tracing::warn!(file = %s.path.display(), error = %s.error, "snapshot file skipped");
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
                dir = %snapshot_dir.display(),
                "no snapshot to activate: the service is not ready until one is uploaded and activated"
            ),
        }
        let (registry, skipped) = JobRegistry::open(snapshot_dir.join("jobs"))?;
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
        Self::assemble(config, store, jobs, lock, CancellationToken::new(), None)
    }

    /// [`AppState::new`] on a PostgreSQL store: the replica's serving copy and the fleet tasks.
    /// The directory job service exists but is idle (jobs run through the fleet); its records and
    /// the snapshot cache's directory are a private scratch directory under the temp dir (removed
    /// again when the state is dropped), so the snapshot directory may be read-only.
    fn new_fleet(config: Config, url: String) -> Result<Self, StartupError> {
        let runtime = tokio::runtime::Handle::try_current().map_err(|e| {
            crate::fleet::FleetError::Unavailable(format!("the fleet store needs a runtime: {e}"))
        })?;
        let scratch = ScratchDir::create()?;
        let lock = DirLock::acquire(&scratch.0.join("snapshots"))?;
        let (store, _) = SnapshotStore::open(scratch.0.join("snapshots"))?;
        let store = Arc::new(store);
        let shutdown = CancellationToken::new();
        let fleet = crate::fleet::Fleet::start(
            crate::fleet::replica::FleetOptions {
                url,
                import_dir: config.snapshot_dir.clone(),
                requested: config.snapshot.clone(),
                lease_secs: config.job_lease_secs,
                workers: config.job_workers,
                queue: config.job_queue,
                evolve_threads: config.evolve_threads,
            },
            Arc::clone(&store),
            shutdown.clone(),
            &runtime,
        )?;
        let (registry, _) = JobRegistry::open(scratch.0.join("jobs"))?;
        let jobs = JobService::start(
            Arc::new(registry),
            Arc::clone(&store),
            &JobServiceOptions {
                workers: 1,
                queue: 0,
                evolve_threads: 1,
                nice: config.job_nice,
            },
        )?;
        let mut state = Self::assemble(config, store, jobs, lock, shutdown, Some(fleet))?;
        state._scratch = Some(scratch);
        Ok(state)
    }

    /// The parts both stores share: the OpenAPI bytes, the admission semaphores and stream caps.
    fn assemble(
        config: Config,
        store: Arc<SnapshotStore>,
        jobs: JobService,
        lock: DirLock,
        shutdown: CancellationToken,
        fleet: Option<Arc<crate::fleet::Fleet>>,
    ) -> Result<Self, StartupError> {
        let document: serde_json::Value = serde_yaml::from_str(OPENAPI_YAML)?;
        let openapi = Bytes::from(serde_json::to_vec(&document)?);
        let compute = Arc::new(Compute::new(config.effective_generate_concurrency()));
        let uploads = Arc::new(tokio::sync::Semaphore::new(config.upload_concurrency));
        let upload_memory = Arc::new(tokio::sync::Semaphore::new(
            usize::try_from(config.upload_memory_bytes.div_ceil(1 << 20))
                .unwrap_or(usize::MAX)
                .min(tokio::sync::Semaphore::MAX_PERMITS),
        ));
        let streams = Arc::new(super::edge::StreamCaps::new(
            config.max_event_streams,
            config.max_event_streams_per_job,
        ));
        Ok(Self {
            uploads,
            upload_memory,
            streams,
            _lock: lock,
            config,
            store,
            jobs: Arc::new(jobs),
            metrics: super::metrics::handle(),
            openapi,
            shutdown,
            draining: std::sync::atomic::AtomicBool::new(false),
            reports: Arc::new(ReportCache::new(REPORT_CACHE_ENTRIES, REPORT_QUEUE)),
            compute,
            fleet,
            _scratch: None,
        })
    }
}
