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
//! - **Jobs.** Every tick (a third of the lease, at most 1 s) or on a job notification the replica
//!   reaps expired leases and claims queued jobs while it has free workers. A claimed job runs on
//!   its own thread, through the runner the directory store uses too ([`crate::jobs::runner`]);
//!   its heartbeat renews the lease, writes progress and reads the cancel flag. A
//!   success stores the evolved snapshot, marks the job succeeded (and activates, if asked) in one
//!   transaction.

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use deadpool_postgres::Pool;
use tokio::sync::{Notify, watch};
use tokio_postgres::{AsyncMessage, NoTls};
use tokio_util::sync::CancellationToken;

use super::jobs::{self as db_jobs, Beat};
use super::snapshots::{self as db_snapshots, ACTIVE_CHANNEL, SNAPSHOTS_CHANNEL};
use super::{FleetError, jobs::JOBS_CHANNEL};
use crate::jobs::runner::{self, Ran};
use crate::jobs::{End, JobProgress, JobRecord, JobSpec, JobState};
use crate::snapshot::store::{DEFAULT_ID, Entry, Inserted, SnapshotStore, StoreError, json_files};
use crate::snapshot::{GenerationRow, Snapshot};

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
    cache: Arc<SnapshotStore>,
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
    /// `cache` and starts the background tasks. Call from a blocking thread inside the runtime
    /// (`AppState::new` runs in `spawn_blocking`).
    ///
    /// # Errors
    /// The database unreachable for 15 s, a schema newer than this binary, an explicit start
    /// snapshot that is neither stored nor an importable file.
    pub fn start(
        options: FleetOptions,
        cache: Arc<SnapshotStore>,
        shutdown: CancellationToken,
        runtime: &tokio::runtime::Handle,
    ) -> Result<Arc<Self>, FleetError> {
        let replica = replica_name();
        let (files, refused) = read_dir_snapshots(&options.import_dir);
        for r in &refused {
            tracing::warn!(file = %r.path.display(), error = %r.error, "snapshot file not imported");
        }
        let requested_file = match options.requested.as_deref() {
            Some(r) if Path::new(r).is_file() => {
                let bytes = fs::read(r).map_err(|source| crate::snapshot::SnapshotError::Io {
                    action: "reading",
                    path: r.into(),
                    source,
                })?;
                Some((Snapshot::from_json_bytes(&bytes)?, bytes))
            }
            _ => None,
        };
        let pool = runtime.block_on(async {
            let deadline = Instant::now() + START_WAIT;
            loop {
                match super::connect(&options.url, POOL_SIZE).await {
                    Ok(pool) => return Ok(pool),
                    Err(e) if e.is_unavailable() && Instant::now() < deadline => {
                        tracing::warn!(error = %e, "waiting for the PostgreSQL store");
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
            cache,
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
        match fleet.cache.active() {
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
        runtime.spawn(Arc::clone(&fleet).jobs_loop());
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
    pub fn cache(&self) -> &SnapshotStore {
        &self.cache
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
            match db_snapshots::insert(&client, &snapshot, &bytes, &self.replica).await {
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
        if db_snapshots::active(&tx).await?.is_some() {
            return Ok(());
        }
        let id = match (&self.options.requested, requested_file) {
            (_, Some((snapshot, bytes))) => {
                db_snapshots::insert(&tx, &snapshot, &bytes, &self.replica).await?;
                snapshot.id().to_string()
            }
            (Some(id), None) => id.clone(),
            (None, None) => {
                if db_snapshots::content(&tx, DEFAULT_ID).await.is_err() {
                    return Ok(());
                }
                DEFAULT_ID.to_owned()
            }
        };
        db_snapshots::activate(&tx, &id, &self.replica).await?;
        tx.commit().await?;
        tracing::info!(snapshot = %id, "first activation of the fleet store");
        Ok(())
    }

    /// Brings the serving copy in step with the store: loads (and verifies) snapshots it lacks,
    /// then applies the last activation if it is newer than the one applied.
    ///
    /// # Errors
    /// The database unreachable or failing.
    pub async fn sync(&self) -> Result<(), FleetError> {
        let mut applied = self.applied.lock().await;
        let client = self.client().await?;
        let ids = db_snapshots::ids(&client).await?;
        let active = db_snapshots::active(&client).await?;
        for (id, checksum) in ids {
            if self
                .cache
                .get(&id)
                .is_some_and(|e| e.snapshot.checksum() == checksum)
            {
                continue;
            }
            let bytes = db_snapshots::content(&client, &id).await?;
            let verified = tokio::task::spawn_blocking(move || {
                let size = bytes.len() as u64;
                Snapshot::from_json_bytes(&bytes).map(|s| (s, size))
            })
            .await
            .map_err(|e| FleetError::Database(format!("verifying {id}: {e}")))?;
            match verified {
                Ok((snapshot, size)) => {
                    self.cache.cache(Arc::new(snapshot), size);
                }
                Err(e) => tracing::error!(
                    snapshot = %id,
                    error = %e,
                    "a stored snapshot does not verify; it is not served"
                ),
            }
        }
        if let Some(activation) = active
            && activation.seq > *applied
        {
            match self.cache.get(&activation.snapshot_id) {
                Some(entry) => {
                    let changed =
                        self.cache.active_id().as_deref() != Some(activation.snapshot_id.as_str());
                    self.cache.swap_active(entry.snapshot);
                    *applied = activation.seq;
                    if changed {
                        tracing::info!(
                            snapshot = %activation.snapshot_id,
                            seq = activation.seq,
                            "snapshot activated (fleet)"
                        );
                    }
                }
                None => tracing::error!(
                    snapshot = %activation.snapshot_id,
                    "the activated snapshot is not servable here; keeping the current one"
                ),
            }
        }
        Ok(())
    }

    /// A snapshot by id from the serving copy, syncing once if it is not there yet.
    ///
    /// # Errors
    /// [`StoreError::NotFound`], or the database unreachable.
    pub async fn snapshot(&self, id: &str) -> Result<Entry, FleetError> {
        if let Some(entry) = self.cache.get(id) {
            return Ok(entry);
        }
        self.sync().await?;
        self.cache.get(id).ok_or_else(|| FleetError::not_found(id))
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
        let inserted = db_snapshots::insert(&client, &snapshot, &bytes, &self.replica).await?;
        let entry = self.cache.cache(Arc::new(snapshot), bytes.len() as u64);
        Ok((entry, inserted))
    }

    /// Activates a stored snapshot fleet-wide and applies it here before answering (the other
    /// replicas follow on the notification).
    ///
    /// # Errors
    /// [`StoreError::NotFound`], the database unreachable.
    pub async fn activate(&self, id: &str) -> Result<Entry, FleetError> {
        let client = self.client().await?;
        db_snapshots::activate(&client, id, &self.replica).await?;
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
        db_snapshots::activation_log(&self.client().await?, limit).await
    }

    /// Queues an evolve job fleet-wide.
    ///
    /// # Errors
    /// [`FleetError::QueueFull`], the database unreachable.
    pub async fn submit(&self, spec: JobSpec) -> Result<JobRecord, FleetError> {
        let mut client = self.client().await?;
        let tx = client.transaction().await?;
        let record = db_jobs::create(&tx, spec, self.options.queue.max(1)).await?;
        tx.commit().await?;
        self.wake_jobs.notify_one();
        Ok(record)
    }

    /// Every job, oldest first.
    ///
    /// # Errors
    /// The database unreachable.
    pub async fn jobs(&self) -> Result<Vec<JobRecord>, FleetError> {
        db_jobs::list(&self.client().await?).await
    }

    /// One job and its owner.
    ///
    /// # Errors
    /// [`crate::jobs::JobError::NotFound`], the database unreachable.
    pub async fn job(&self, id: &str) -> Result<db_jobs::StoredJob, FleetError> {
        db_jobs::get(&self.client().await?, id).await
    }

    /// How many jobs are in each state, fleet-wide.
    ///
    /// # Errors
    /// The database unreachable.
    pub async fn job_counts(&self) -> Result<Vec<(JobState, i64)>, FleetError> {
        db_jobs::counts(&self.client().await?).await
    }

    /// Asks a job to stop (its owner stops it within a heartbeat).
    ///
    /// # Errors
    /// [`crate::jobs::JobError::NotFound`], [`crate::jobs::JobError::Finished`], the database
    /// unreachable.
    pub async fn cancel(&self, id: &str) -> Result<JobRecord, FleetError> {
        let mut client = self.client().await?;
        let tx = client.transaction().await?;
        let record = db_jobs::cancel(&tx, id).await?;
        tx.commit().await?;
        Ok(record)
    }

    /// Waits up to `grace` for the jobs this replica runs to record their end (they are asked to
    /// stop by the shutdown token).
    pub async fn drain(&self, grace: Duration) -> bool {
        let deadline = Instant::now() + grace;
        while self.running_jobs() > 0 && Instant::now() < deadline {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        self.running_jobs() == 0
    }

    // ── background tasks ───────────────────────────────────────────────────────────────────

    /// `LISTEN` on a dedicated connection, reconnecting after a loss; each notification wakes the
    /// sync or the job loop.
    async fn listen(self: Arc<Self>) {
        let Ok(config) = super::pg_config(&self.options.url) else {
            return;
        };
        while !self.shutdown.is_cancelled() {
            if let Ok((client, mut connection)) = config.connect(NoTls).await {
                let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<String>();
                let driver = tokio::spawn(async move {
                    loop {
                        match std::future::poll_fn(|cx| connection.poll_message(cx)).await {
                            Some(Ok(AsyncMessage::Notification(n))) => {
                                if tx.send(n.channel().to_owned()).is_err() {
                                    return;
                                }
                            }
                            Some(Ok(_)) => {}
                            Some(Err(_)) | None => return,
                        }
                    }
                });
                let listening = client
                    .batch_execute(&format!(
                        "LISTEN {ACTIVE_CHANNEL}; LISTEN {SNAPSHOTS_CHANNEL}; LISTEN {JOBS_CHANNEL}"
                    ))
                    .await;
                if listening.is_ok() {
                    // catch up with what happened while not listening
                    self.wake_sync.notify_one();
                    self.wake_jobs.notify_one();
                    loop {
                        tokio::select! {
                            channel = rx.recv() => match channel.as_deref() {
                                Some(JOBS_CHANNEL) => {
                                    self.job_changes.send_modify(|n| *n += 1);
                                    self.wake_jobs.notify_one();
                                }
                                Some(_) => self.wake_sync.notify_one(),
                                None => break,
                            },
                            () = self.shutdown.cancelled() => break,
                        }
                    }
                }
                driver.abort();
            }
            tokio::select! {
                () = tokio::time::sleep(RECHECK) => {}
                () = self.shutdown.cancelled() => return,
            }
        }
    }

    async fn sync_loop(self: Arc<Self>) {
        loop {
            tokio::select! {
                () = self.wake_sync.notified() => {}
                () = tokio::time::sleep(RECHECK) => {}
                () = self.shutdown.cancelled() => return,
            }
            if let Err(e) = self.sync().await {
                tracing::debug!(error = %e, "fleet sync failed; retrying");
            }
        }
    }

    async fn health_loop(self: Arc<Self>) {
        loop {
            let probe = tokio::time::timeout(Duration::from_millis(1500), async {
                let client = self.pool.get().await.map_err(FleetError::from)?;
                client.execute("SELECT 1", &[]).await?;
                Ok::<(), FleetError>(())
            })
            .await;
            let up = matches!(probe, Ok(Ok(())));
            let was = self.healthy.swap(up, Ordering::SeqCst);
            if up != was {
                if up {
                    tracing::info!("the PostgreSQL store answers again");
                    self.wake_sync.notify_one();
                    self.wake_jobs.notify_one();
                } else {
                    tracing::warn!("the PostgreSQL store is unreachable: serving from memory");
                }
            }
            tokio::select! {
                () = tokio::time::sleep(RECHECK) => {}
                () = self.shutdown.cancelled() => return,
            }
        }
    }

    fn tick(&self) -> Duration {
        Duration::from_secs_f64((self.options.lease_secs / 3.0).clamp(0.1, 1.0))
    }

    async fn jobs_loop(self: Arc<Self>) {
        loop {
            tokio::select! {
                () = self.wake_jobs.notified() => {}
                () = tokio::time::sleep(self.tick()) => {}
                () = self.shutdown.cancelled() => return,
            }
            if let Err(e) = self.reap_and_claim().await {
                tracing::debug!(error = %e, "job claim failed; retrying");
            }
        }
    }

    async fn reap_and_claim(self: &Arc<Self>) -> Result<(), FleetError> {
        let mut client = self.client().await?;
        {
            let tx = client.transaction().await?;
            let reaped = db_jobs::reap(&tx).await?;
            tx.commit().await?;
            for id in reaped {
                tracing::warn!(job = %id, "job interrupted: its replica's lease ran out");
            }
        }
        while self.running.load(Ordering::SeqCst) < self.options.workers.max(1)
            && !self.shutdown.is_cancelled()
        {
            let tx = client.transaction().await?;
            let claimed = db_jobs::claim(&tx, &self.replica, self.options.lease_secs).await?;
            tx.commit().await?;
            let Some(record) = claimed else { break };
            tracing::info!(job = %record.id, replica = %self.replica, "evolve job claimed");
            self.running.fetch_add(1, Ordering::SeqCst);
            let fleet = Arc::clone(self);
            tokio::spawn(async move {
                let id = record.id.clone();
                Arc::clone(&fleet).run_job(record).await;
                fleet.running.fetch_sub(1, Ordering::SeqCst);
                fleet.wake_jobs.notify_one();
                tracing::info!(job = %id, "evolve job left this replica");
            });
        }
        Ok(())
    }

    /// Runs one claimed job to its end ([`runner::run`] on a thread of its own, while this task
    /// beats the heartbeat) and records the end.
    async fn run_job(self: Arc<Self>, record: JobRecord) {
        let id = record.id.clone();
        let spec = record.request.clone();
        let source = match self.snapshot(&spec.from).await {
            Ok(entry) => entry.snapshot,
            Err(e) => {
                let end = End::failed(None, format!("the snapshot to evolve is unusable: {e}"));
                self.record_end(&id, end, None).await;
                return;
            }
        };
        let cancel = Arc::new(AtomicBool::new(false));
        let beat = Arc::new(Mutex::new(Beat {
            progress: record.progress.clone(),
            history: Vec::new(),
        }));
        // a panic drops the sender: the receiver's error is the panic
        let (done_tx, mut done_rx) = tokio::sync::oneshot::channel::<Ran>();
        let thread = {
            let (cancel, beat) = (Arc::clone(&cancel), Arc::clone(&beat));
            let (id, spec) = (id.clone(), spec.clone());
            let threads = self.options.evolve_threads;
            std::thread::Builder::new()
                .name("fleet-job".into())
                .spawn(move || {
                    let progress = |p: &JobProgress, row: Option<&GenerationRow>| {
                        beat.lock()
                            .unwrap_or_else(|e| e.into_inner())
                            .report(p, row);
                    };
                    let job = runner::Job {
                        id: &id,
                        spec: &spec,
                        source: &source,
                        threads,
                        cancel: &cancel,
                    };
                    let _ = done_tx.send(runner::run(&job, &progress));
                })
        };
        if let Err(e) = thread {
            let end = End::failed(None, format!("could not start the job thread: {e}"));
            self.record_end(&id, end, None).await;
            return;
        }
        // heartbeat until the evolution returns
        let mut lost = false;
        let mut cancel_requested = false;
        let outcome = loop {
            tokio::select! {
                outcome = &mut done_rx => break outcome,
                () = tokio::time::sleep(self.tick()) => {}
            }
            if self.shutdown.is_cancelled() {
                cancel.store(true, Ordering::SeqCst);
            }
            let now = beat.lock().unwrap_or_else(|e| e.into_inner()).clone();
            let renewed = async {
                let client = self.client().await?;
                db_jobs::renew(
                    &client,
                    &id,
                    &self.replica,
                    self.options.lease_secs,
                    Some(&now),
                )
                .await
            };
            match renewed.await {
                Ok(Some(asked)) => {
                    if asked {
                        cancel_requested = true;
                        cancel.store(true, Ordering::SeqCst);
                    }
                }
                Ok(None) => {
                    tracing::warn!(job = %id, "this replica lost the job's lease; stopping it");
                    lost = true;
                    cancel.store(true, Ordering::SeqCst);
                }
                Err(e) => tracing::warn!(job = %id, error = %e, "job heartbeat failed"),
            }
        };
        if lost {
            return;
        }
        let (end, evolved) = match outcome {
            Err(_) => {
                tracing::error!(job = %id, "evolve job panicked");
                (End::panicked(), None)
            }
            Ok(Ran::Failed(end)) => (end, None),
            Ok(Ran::Stopped { history }) => {
                let shutting_down = self.shutdown.is_cancelled();
                let end = End::stopped(history, cancel_requested, shutting_down, "replica");
                (end, None)
            }
            Ok(Ran::Evolved { snapshot, history }) => {
                let bytes = snapshot.to_json_bytes();
                let end = End::succeeded(history, snapshot.id().to_string(), spec.activate);
                (end, Some((*snapshot, bytes)))
            }
        };
        self.record_end(&id, end, evolved).await;
    }

    /// Writes a job's end, with the evolved snapshot (and its activation) in the same
    /// transaction; retried while the database is unreachable, for up to a lease.
    async fn record_end(&self, id: &str, end: End, evolved: Option<(Snapshot, Vec<u8>)>) {
        let deadline = Instant::now() + Duration::from_secs_f64(self.options.lease_secs);
        loop {
            let attempt = self.try_record_end(id, end.clone(), evolved.as_ref()).await;
            match attempt {
                Ok(true) => {
                    tracing::info!(job = %id, state = end.state.as_str(), "evolve job ended");
                    if evolved.is_some()
                        && let Err(e) = self.sync().await
                    {
                        tracing::debug!(error = %e, "sync after the job failed; retrying later");
                    }
                    return;
                }
                Ok(false) => {
                    tracing::warn!(job = %id, "the job was taken from this replica before it ended");
                    return;
                }
                Err(e) if e.is_unavailable() && Instant::now() < deadline => {
                    tokio::time::sleep(RECHECK).await;
                }
                Err(e) => {
                    tracing::error!(job = %id, error = %e, "could not record the job's end");
                    if evolved.is_some() {
                        // store the failure instead (a conflicting id, say)
                        let failure = End::failed(
                            end.history.clone(),
                            format!("the evolved snapshot could not be stored: {e}"),
                        );
                        let _ = self.try_record_end(id, failure, None).await;
                    }
                    return;
                }
            }
        }
    }

    async fn try_record_end(
        &self,
        id: &str,
        end: End,
        evolved: Option<&(Snapshot, Vec<u8>)>,
    ) -> Result<bool, FleetError> {
        let mut client = self.client().await?;
        let tx = client.transaction().await?;
        if let Some((snapshot, bytes)) = evolved {
            db_snapshots::insert(&tx, snapshot, bytes, &self.replica).await?;
            if end.activated {
                db_snapshots::activate(&tx, snapshot.id(), &self.replica).await?;
            }
        }
        if !db_jobs::finish(&tx, id, &self.replica, end).await? {
            // dropping the transaction rolls the snapshot back too
            return Ok(false);
        }
        tx.commit().await?;
        Ok(true)
    }
}
