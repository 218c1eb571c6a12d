//! One replica on the fleet store: start-up (migrate, import, first activation), the in-memory copy
//! it serves from, and its background tasks.
//!
//! - **Serving copy.** The replica keeps every stored snapshot verified in memory (a
//!   [`SnapshotStore`] used as a cache, no files) and the active one behind the same atomic swap
//!   as the directory store, so `/generate` never waits on the database and keeps answering while
//!   it is down.
//! - **Activation.** A dedicated connection `LISTEN`s on the snapshot, activation and job
//!   channels; a notification wakes [`Fleet::sync`], and so does a re-check every
//!   [`RECHECK`] (the backstop for a lost connection or notification). A sync applies an
//!   activation only if its sequence number is above the last applied one, so a replica's
//!   snapshot only moves forward in activation order.
//! - **Health.** A probe every [`RECHECK`]; `/readyz` says degraded and the admin routes answer
//!   503 while the database is unreachable; everything resumes when it answers again.
//! - **Jobs** (`workers`). Every tick (a third of the lease, at most 1 s) or on a job notification
//!   the replica reaps expired leases and claims queued jobs while it has free workers. A claimed
//!   job runs on its own thread, through the runner the directory store uses too
//!   ([`crate::jobs::runner`]); its heartbeat renews the lease, writes progress and reads the
//!   cancel flag. A success stores the evolved snapshot, marks the job succeeded (and activates,
//!   if asked) in one transaction.

mod sync;
mod workers;

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use deadpool_postgres::Pool;
use tokio::sync::{Notify, watch};
use tokio_util::sync::CancellationToken;

use super::FleetError;
use super::snapshot_rows;
use crate::snapshot::Snapshot;
use crate::snapshot::store::{
    self, DEFAULT_ID, Entry, Inserted, SnapshotStore, StoreError, json_files,
};

/// Period of the re-check (activation backstop) and of the health probe.
pub const RECHECK: Duration = Duration::from_millis(500);

/// Advisory lock key of the first activation ("evoactiv" in ASCII).
const START_LOCK: i64 = 0x6576_6f61_6374_6976;

/// Connections one replica's pool may open.
const POOL_SIZE: usize = 8;

/// How long start-up waits for the database to answer.
const START_WAIT: Duration = Duration::from_secs(15);

/// Settings of a replica's fleet part (from the service configuration).
#[derive(Debug, Clone)]
pub struct FleetOptions {
    /// The PostgreSQL URL.
    pub url: String,
    /// Directory whose snapshot files are imported at start when the store lacks them.
    pub import_dir: PathBuf,
    /// Snapshot to activate when nothing is active yet: a stored id or a file (imported first).
    pub requested: Option<String>,
    /// Lease of a claimed job, seconds.
    pub lease_secs: f64,
    /// Jobs this replica runs at once.
    pub workers: usize,
    /// Jobs that may wait, fleet-wide.
    pub queue: usize,
    /// Threads one evolution uses.
    pub evolve_threads: usize,
}

/// A replica's connection to the fleet (see the module docs).
pub struct Fleet {
    options: FleetOptions,
    pool: Pool,
    replica: String,
    serving: Arc<SnapshotStore>,
    healthy: AtomicBool,
    /// Sequence number of the last activation applied; the lock also serialises syncs.
    applied: tokio::sync::Mutex<i64>,
    running: AtomicUsize,
    wake_sync: Notify,
    wake_jobs: Notify,
    job_changes: watch::Sender<u64>,
    shutdown: CancellationToken,
}

impl std::fmt::Debug for Fleet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Fleet")
            .field("replica", &self.replica)
            .field("healthy", &self.healthy.load(Ordering::SeqCst))
            .field("running", &self.running.load(Ordering::SeqCst))
            .finish_non_exhaustive()
    }
}

/// A name for this replica: the host name (a pod's name in Kubernetes), the process id and a
/// random suffix, so a restarted process is a new owner.
pub fn replica_name() -> String {
    let host = std::env::var("HOSTNAME")
        .ok()
        .filter(|h| !h.is_empty())
        .or_else(|| {
            fs::read_to_string("/proc/sys/kernel/hostname")
                .ok()
                .map(|h| h.trim().to_owned())
        })
        .unwrap_or_else(|| "host".into());
    let suffix = uuid::Uuid::new_v4().simple().to_string();
    format!("{host}-{}-{}", std::process::id(), &suffix[..8])
}

/// One file of the import directory that was not imported, and why.
#[derive(Debug)]
pub struct NotImported {
    /// The file.
    pub path: PathBuf,
    /// Why.
    pub error: FleetError,
}

/// Reads and verifies every `*.json` of `dir` (file name order): the snapshots and their bytes,
/// and the files that did not verify. A missing directory imports nothing.
pub fn read_dir_snapshots(dir: &Path) -> (Vec<(Snapshot, Vec<u8>)>, Vec<NotImported>) {
    let Ok(paths) = json_files(dir) else {
        return (Vec::new(), Vec::new());
    };
    let mut found = Vec::new();
    let mut refused = Vec::new();
    for path in paths {
        let read = fs::read(&path).map_err(|source| crate::snapshot::SnapshotError::Io {
            action: "reading",
            path: path.clone(),
            source,
        });
        match read.and_then(|bytes| Snapshot::from_json_bytes(&bytes).map(|s| (s, bytes))) {
            Ok(pair) => found.push(pair),
            Err(e) => refused.push(NotImported {
                path,
                error: e.into(),
            }),
        }
    }
    (found, refused)
}

impl Fleet {
    /// Connects (waiting up to 15 s for the database), migrates, imports the snapshot files the
    /// store lacks, activates the start snapshot if nothing is active, loads the serving copy into
    /// `serving` and starts the background tasks. Call from a blocking thread inside the runtime
    /// (`AppState::new` runs in `spawn_blocking`).
    ///
    /// # Errors
    /// The database unreachable for 15 s, a schema newer than this binary, an explicit start
    /// snapshot that is neither stored nor an importable file.
    pub fn start(
        options: FleetOptions,
        serving: Arc<SnapshotStore>,
        shutdown: CancellationToken,
        runtime: &tokio::runtime::Handle,
    ) -> Result<Arc<Self>, FleetError> {
        let replica = replica_name();
        let (files, refused) = read_dir_snapshots(&options.import_dir);
        for r in &refused {
            tracing::warn!(file = %r.path.display(), error = %crate::telemetry::error_chain(&r.error), "snapshot file not imported");
        }
        // as the directory store's start (`SnapshotStore::activate_at_start`): a file, or a path
        // that exists (a directory fails to read, which says what it is)
        let requested_file = match options.requested.as_deref() {
            Some(r)
                if Path::new(r).is_file()
                    || (store::looks_like_path(r) && Path::new(r).exists()) =>
            {
                let bytes = fs::read(r).map_err(|source| crate::snapshot::SnapshotError::Io {
                    action: "reading",
                    path: r.into(),
                    source,
                })?;
                let snapshot = Snapshot::from_json_bytes(&bytes)
                    .map_err(|e| FleetError::Store(StoreError::import(Path::new(r), e)))?;
                Some((snapshot, bytes))
            }
            _ => None,
        };
        let pool = runtime.block_on(async {
            let deadline = Instant::now() + START_WAIT;
            loop {
                match super::connect(&options.url, POOL_SIZE).await {
                    Ok(pool) => return Ok(pool),
                    Err(e) if e.is_unavailable() && Instant::now() < deadline => {
                        tracing::warn!(error = %crate::telemetry::error_chain(&e), "waiting for the PostgreSQL store");
                        tokio::time::sleep(Duration::from_millis(500)).await;
                    }
                    Err(e) => return Err(e),
                }
            }
        })?;
        let (job_changes, _) = watch::channel(0);
        let fleet = Arc::new(Self {
            options,
            pool,
            replica,
            serving,
            healthy: AtomicBool::new(true),
            applied: tokio::sync::Mutex::new(0),
            running: AtomicUsize::new(0),
            wake_sync: Notify::new(),
            wake_jobs: Notify::new(),
            job_changes,
            shutdown,
        });
        runtime.block_on(async {
            fleet.import(files).await?;
            fleet.activate_at_start(requested_file).await?;
            fleet.sync().await
        })?;
        match fleet.serving.active() {
            Some(active) => tracing::info!(
                snapshot = %active.id(),
                replica = %fleet.replica,
                "snapshot active (fleet store)"
            ),
            None => tracing::warn!(
                "no snapshot active in the fleet store: the service is not ready until one is \
                 uploaded and activated"
            ),
        }
        runtime.spawn(Arc::clone(&fleet).listen());
        runtime.spawn(Arc::clone(&fleet).sync_loop());
        runtime.spawn(Arc::clone(&fleet).health_loop());
        runtime.spawn(Arc::clone(&fleet).claim_loop());
        Ok(fleet)
    }

    /// This replica's name (the owner recorded on the jobs it runs).
    pub fn replica(&self) -> &str {
        &self.replica
    }

    /// Whether the database answered the last probe.
    pub fn is_healthy(&self) -> bool {
        self.healthy.load(Ordering::SeqCst)
    }

    /// The connection pool.
    pub fn pool(&self) -> &Pool {
        &self.pool
    }

    /// Jobs this replica runs now.
    pub fn running_jobs(&self) -> usize {
        self.running.load(Ordering::SeqCst)
    }

    /// A receiver that changes whenever some job changes (any replica).
    pub fn job_changes(&self) -> watch::Receiver<u64> {
        self.job_changes.subscribe()
    }

    /// The serving copy.
    pub fn serving(&self) -> &SnapshotStore {
        &self.serving
    }

    async fn client(&self) -> Result<deadpool_postgres::Object, FleetError> {
        match self.pool.get().await {
            Ok(c) => Ok(c),
            Err(e) => {
                let e = FleetError::from(e);
                if e.is_unavailable() {
                    self.healthy.store(false, Ordering::SeqCst);
                }
                Err(e)
            }
        }
    }

    async fn import(&self, files: Vec<(Snapshot, Vec<u8>)>) -> Result<(), FleetError> {
        let client = self.client().await?;
        for (snapshot, bytes) in files {
            match snapshot_rows::insert(&client, &snapshot, &bytes, &self.replica).await {
                Ok(Inserted::Created) => {
                    tracing::info!(snapshot = %snapshot.id(), "snapshot imported into the store");
                }
                Ok(Inserted::Unchanged) => {}
                Err(e @ FleetError::Store(StoreError::Conflict { .. })) => tracing::error!(
                    snapshot = %snapshot.id(),
                    error = %e,
                    "snapshot file not imported: the store holds another snapshot with this id"
                ),
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }

    /// Activates the start snapshot when the store has no activation yet (one replica does it;
    /// the others find it done).
    async fn activate_at_start(
        &self,
        requested_file: Option<(Snapshot, Vec<u8>)>,
    ) -> Result<(), FleetError> {
        let mut client = self.client().await?;
        let tx = client.transaction().await?;
        tx.execute("SELECT pg_advisory_xact_lock($1)", &[&START_LOCK])
            .await?;
        if snapshot_rows::active(&tx).await?.is_some() {
            return Ok(());
        }
        let (id, named) = match (&self.options.requested, requested_file) {
            (_, Some((snapshot, bytes))) => {
                snapshot_rows::insert(&tx, &snapshot, &bytes, &self.replica).await?;
                (snapshot.id().to_string(), false)
            }
            (Some(id), None) => (id.clone(), true),
            (None, None) => {
                if snapshot_rows::content(&tx, DEFAULT_ID).await.is_err() {
                    return Ok(());
                }
                (DEFAULT_ID.to_owned(), false)
            }
        };
        snapshot_rows::activate(&tx, &id, &self.replica)
            .await
            .map_err(|e| match e {
                // the requested id is not stored: a path without a file says so
                FleetError::Store(StoreError::NotFound { .. }) if named => {
                    FleetError::Store(StoreError::not_found_at_start(&id))
                }
                e => e,
            })?;
        tx.commit().await?;
        tracing::info!(snapshot = %id, "first activation of the fleet store");
        Ok(())
    }

    /// A snapshot by id from the serving copy, syncing once if it is not there yet.
    ///
    /// # Errors
    /// [`StoreError::NotFound`], or the database unreachable.
    pub async fn snapshot(&self, id: &str) -> Result<Entry, FleetError> {
        if let Some(entry) = self.serving.get(id) {
            return Ok(entry);
        }
        self.sync().await?;
        self.serving
            .get(id)
            .ok_or_else(|| FleetError::not_found(id))
    }

    /// Stores uploaded bytes (verified first, off the async threads) and adds them to the serving
    /// copy.
    ///
    /// # Errors
    /// [`FleetError::Snapshot`] for bytes that do not verify, [`StoreError::Conflict`], the
    /// database unreachable.
    pub async fn upload(&self, bytes: Vec<u8>) -> Result<(Entry, Inserted), FleetError> {
        let (snapshot, bytes) = tokio::task::spawn_blocking(move || {
            Snapshot::from_json_bytes(&bytes).map(|s| (s, bytes))
        })
        .await
        .map_err(|e| FleetError::Database(format!("verifying the upload: {e}")))??;
        let client = self.client().await?;
        let inserted = snapshot_rows::insert(&client, &snapshot, &bytes, &self.replica).await?;
        let entry = self.serving.cache(Arc::new(snapshot), bytes.len() as u64);
        Ok((entry, inserted))
    }

    /// Activates a stored snapshot fleet-wide and applies it here before answering (the other
    /// replicas follow on the notification).
    ///
    /// # Errors
    /// [`StoreError::NotFound`], the database unreachable.
    pub async fn activate(&self, id: &str) -> Result<Entry, FleetError> {
        let client = self.client().await?;
        snapshot_rows::activate(&client, id, &self.replica).await?;
        drop(client);
        self.sync().await?;
        self.snapshot(id).await
    }

    /// The fleet's activation history, newest first (at most `limit` entries).
    ///
    /// # Errors
    /// The database unreachable.
    pub async fn activation_history(
        &self,
        limit: usize,
    ) -> Result<Vec<crate::snapshot::store::ActivationRecord>, FleetError> {
        let limit = i64::try_from(limit).unwrap_or(i64::MAX);
        snapshot_rows::activation_log(&self.client().await?, limit).await
    }
}
