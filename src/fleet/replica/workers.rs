//! The replica's workers: evolve jobs submitted, listed and cancelled fleet-wide (their rows:
//! [`crate::fleet::job_rows`]); claimed under a lease while a worker is free, run through the one
//! runner ([`crate::jobs::runner`]), their end recorded.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::{Fleet, RECHECK};
use crate::fleet::FleetError;
use crate::fleet::job_rows::{self, Beat};
use crate::fleet::snapshot_rows;
use crate::jobs::runner::{self, Ran};
use crate::jobs::{End, JobProgress, JobRecord, JobSpec, JobState};
use crate::snapshot::{GenerationRow, Snapshot};

impl Fleet {
    /// Queues an evolve job fleet-wide.
    ///
    /// # Errors
    /// [`FleetError::QueueFull`], the database unreachable.
    pub async fn submit(&self, spec: JobSpec) -> Result<JobRecord, FleetError> {
        let mut client = self.client().await?;
        let tx = client.transaction().await?;
        let record = job_rows::create(&tx, spec, self.options.queue.max(1)).await?;
        tx.commit().await?;
        self.wake_jobs.notify_one();
        Ok(record)
    }

    /// Every job, oldest first.
    ///
    /// # Errors
    /// The database unreachable.
    pub async fn jobs(&self) -> Result<Vec<JobRecord>, FleetError> {
        job_rows::list(&self.client().await?).await
    }

    /// One job and its owner.
    ///
    /// # Errors
    /// [`crate::jobs::JobError::NotFound`], the database unreachable.
    pub async fn job(&self, id: &str) -> Result<job_rows::StoredJob, FleetError> {
        job_rows::get(&self.client().await?, id).await
    }

    /// How many jobs are in each state, fleet-wide.
    ///
    /// # Errors
    /// The database unreachable.
    pub async fn job_counts(&self) -> Result<Vec<(JobState, i64)>, FleetError> {
        job_rows::counts(&self.client().await?).await
    }

    /// Asks a job to stop (its owner stops it within a heartbeat).
    ///
    /// # Errors
    /// [`crate::jobs::JobError::NotFound`], [`crate::jobs::JobError::Finished`], the database
    /// unreachable.
    pub async fn cancel(&self, id: &str) -> Result<JobRecord, FleetError> {
        let mut client = self.client().await?;
        let tx = client.transaction().await?;
        let record = job_rows::cancel(&tx, id).await?;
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

    fn tick(&self) -> Duration {
        Duration::from_secs_f64((self.options.lease_secs / 3.0).clamp(0.1, 1.0))
    }

    pub(super) async fn claim_loop(self: Arc<Self>) {
        loop {
            tokio::select! {
                () = self.wake_jobs.notified() => {}
                () = tokio::time::sleep(self.tick()) => {}
                () = self.shutdown.cancelled() => return,
            }
            if let Err(e) = self.reap_and_claim().await {
                tracing::debug!(error = %crate::telemetry::error_chain(&e), "job claim failed; retrying");
            }
        }
    }

    async fn reap_and_claim(self: &Arc<Self>) -> Result<(), FleetError> {
        let mut client = self.client().await?;
        {
            let tx = client.transaction().await?;
            let reaped = job_rows::reap(&tx).await?;
            tx.commit().await?;
            for id in reaped {
                tracing::warn!(job = %id, "job interrupted: its replica's lease ran out");
            }
        }
        while self.running.load(Ordering::SeqCst) < self.options.workers.max(1)
            && !self.shutdown.is_cancelled()
        {
            let tx = client.transaction().await?;
            let claimed = job_rows::claim(&tx, &self.replica, self.options.lease_secs).await?;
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
                let e = crate::telemetry::error_chain(&e);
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
                job_rows::renew(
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
                Err(e) => {
                    tracing::warn!(job = %id, error = %crate::telemetry::error_chain(&e), "job heartbeat failed")
                }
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
                        tracing::debug!(error = %crate::telemetry::error_chain(&e), "sync after the job failed; retrying later");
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
                    let e = crate::telemetry::error_chain(&e);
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
            snapshot_rows::insert(&tx, snapshot, bytes, &self.replica).await?;
            if end.activated {
                snapshot_rows::activate(&tx, snapshot.id(), &self.replica).await?;
            }
        }
        if !job_rows::finish(&tx, id, &self.replica, end).await? {
            // dropping the transaction rolls the snapshot back too
            return Ok(false);
        }
        tx.commit().await?;
        Ok(true)
    }
}
