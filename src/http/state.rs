//! [`AppState`]: configuration, the control plane and its serving copy, metrics and the contract.

use std::sync::Arc;

use axum::body::Bytes;
use metrics_exporter_prometheus::PrometheusHandle;
use tokio_util::sync::CancellationToken;

use super::compute::Compute;
use super::reports::{REPORT_CACHE_ENTRIES, REPORT_QUEUE, ReportCache};
use crate::config::{Config, ConfigError};
use crate::control::directory::DirectoryPlane;
use crate::control::postgres::PostgresPlane;
use crate::control::{ControlError, ControlPlane};
use crate::fleet::StoreUrl;
use crate::jobs::JobError;
use crate::snapshot::store::{SnapshotStore, StoreError};

/// The OpenAPI document, as written (YAML).
pub const OPENAPI_YAML: &str = include_str!("../../openapi/openapi.yaml");

/// Everything a handler needs, shared as `Arc<AppState>`.
#[derive(Debug)]
pub struct AppState {
    /// The effective configuration.
    pub config: Config,
    /// The serving copy: the stored snapshots in memory and the active one, which every request
    /// reads without waiting on the control plane (the plane's [`ControlPlane::serving`]).
    pub serving: Arc<SnapshotStore>,
    /// Snapshots' storage and activation, and evolve jobs: the snapshot directory or the
    /// PostgreSQL store (`--store`).
    pub plane: Arc<dyn ControlPlane>,
    /// Prometheus rendering.
    pub metrics: PrometheusHandle,
    /// The OpenAPI document as JSON bytes.
    pub openapi: Bytes,
    /// Cancelled when the service shuts down (ends event streams, and a replica's fleet tasks).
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
}

/// Why the service could not start.
#[derive(Debug, thiserror::Error)]
pub enum StartupError {
    /// A configuration value is out of bounds.
    #[error("configuration")]
    Config(#[from] ConfigError),
    /// The snapshot directory or the requested snapshot is unusable.
    #[error("snapshot store")]
    Store(#[from] StoreError),
    /// The PostgreSQL store is unusable.
    #[error("fleet store")]
    Fleet(#[from] crate::fleet::FleetError),
    /// The job records or workers are unusable.
    #[error("jobs")]
    Jobs(#[from] JobError),
    /// The built-in OpenAPI document does not parse (a build defect).
    #[error("openapi document")]
    OpenApi(#[from] serde_yaml::Error),
    /// The OpenAPI document does not encode as JSON (a build defect).
    #[error("openapi document")]
    OpenApiJson(#[from] serde_json::Error),
    /// A start-up step that runs on a thread of its own failed.
    #[error("start-up: {0}")]
    Task(tokio::task::JoinError),
}

impl From<ControlError> for StartupError {
    fn from(e: ControlError) -> Self {
        match e {
            ControlError::Store(e) => Self::Store(e),
            ControlError::Jobs(e) => Self::Jobs(e),
            ControlError::Fleet(e) => Self::Fleet(e),
            ControlError::Blocking(e) => Self::Task(e),
        }
    }
}

impl AppState {
    /// Validates the configuration and opens the control plane `--store` names: on the
    /// directory store [`DirectoryPlane::open`] (the snapshots, the start snapshot activated, the
    /// job records and workers), on PostgreSQL [`PostgresPlane::start`] (the replica's serving
    /// copy and its fleet tasks). Blocking: call it before the runtime serves, or in
    /// `spawn_blocking` (the PostgreSQL store needs to be inside the runtime).
    ///
    /// # Errors
    /// See [`StartupError`].
    pub fn new(config: Config) -> Result<Self, StartupError> {
        config.validate()?;
        let shutdown = CancellationToken::new();
        let plane: Arc<dyn ControlPlane> =
            match StoreUrl::parse(config.store.as_deref(), &config.snapshot_dir) {
                StoreUrl::Postgres(url) => {
                    Arc::new(PostgresPlane::start(&config, url, shutdown.clone())?)
                }
                StoreUrl::Directory(dir) => Arc::new(DirectoryPlane::open(&config, &dir)?),
            };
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
            config,
            serving: plane.serving(),
            plane,
            metrics: super::metrics::handle(),
            openapi,
            shutdown,
            draining: std::sync::atomic::AtomicBool::new(false),
            reports: Arc::new(ReportCache::new(REPORT_CACHE_ENTRIES, REPORT_QUEUE)),
            compute,
        })
    }
}
