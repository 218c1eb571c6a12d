//! The job service: a fixed pool of worker threads (at a lower OS priority than request handling)
//! behind a bounded admission count, running evolve jobs and storing their results.
//!
//! Admission is deterministic: at most `workers + queue` jobs are queued or running at once; the
//! next one is refused with [`JobError::QueueFull`] (the HTTP layer answers 429 + `Retry-After`).

use std::panic::AssertUnwindSafe;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::{JobError, JobRecord, JobRegistry, JobSpec, JobState};
use crate::database::StructureSpec;
use crate::evolve::{EvolveOptions, EvolveProgress, evolve_snapshot};
use crate::snapshot::Snapshot;
use crate::snapshot::store::SnapshotStore;

/// Settings of the job service.
#[derive(Debug, Clone)]
pub struct JobServiceOptions {
    /// Worker threads (jobs that run at once).
    pub workers: usize,
    /// Jobs admitted beyond the running ones.
    pub queue: usize,
    /// Threads each evolution uses for its offspring.
    pub evolve_threads: usize,
    /// Nice value of the worker threads (the evolution threads they start inherit it, then drop
    /// to the lowest priority, nice 19: `EvolveOptions::low_priority`).
    pub nice: i32,
}

/// A job handed to a worker.
struct Ticket {
    id: String,
    source: Arc<Snapshot>,
    structure: Option<StructureSpec>,
}

/// The worker pool and its registry.
pub struct JobService {
    registry: Arc<JobRegistry>,
    store: Arc<SnapshotStore>,
    sender: Mutex<Option<mpsc::Sender<Ticket>>>,
    capacity: usize,
    in_flight: Arc<AtomicUsize>,
    shutting_down: Arc<AtomicBool>,
    workers: Mutex<Vec<JoinHandle<()>>>,
}

impl std::fmt::Debug for JobService {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("JobService")
            .field("capacity", &self.capacity)
            .field("in_flight", &self.in_flight.load(Ordering::SeqCst))
            .finish_non_exhaustive()
    }
}

impl JobService {
    /// Starts `options.workers` worker threads over `registry`, storing results in `store`.
    ///
    /// # Errors
    /// [`JobError::Spawn`] if a thread cannot be started.
    pub fn start(
        registry: Arc<JobRegistry>,
        store: Arc<SnapshotStore>,
        options: &JobServiceOptions,
    ) -> Result<Self, JobError> {
        let (sender, receiver) = mpsc::channel::<Ticket>();
        let receiver = Arc::new(Mutex::new(receiver));
        let in_flight = Arc::new(AtomicUsize::new(0));
        let shutting_down = Arc::new(AtomicBool::new(false));
        let mut workers = Vec::with_capacity(options.workers);
        for i in 0..options.workers.max(1) {
            let worker = Worker {
                registry: Arc::clone(&registry),
                store: Arc::clone(&store),
                receiver: Arc::clone(&receiver),
                in_flight: Arc::clone(&in_flight),
                shutting_down: Arc::clone(&shutting_down),
                evolve_threads: options.evolve_threads,
                nice: options.nice,
            };
            let handle = std::thread::Builder::new()
                .name(format!("job-worker-{i}"))
                .spawn(move || worker.run())
                .map_err(|source| JobError::Spawn { source })?;
            workers.push(handle);
        }
        Ok(Self {
            registry,
            store,
            sender: Mutex::new(Some(sender)),
            capacity: options.workers.max(1) + options.queue,
            in_flight,
            shutting_down,
            workers: Mutex::new(workers),
        })
    }

    /// The registry (records, watchers, cancel).
    pub fn registry(&self) -> &JobRegistry {
        &self.registry
    }

    /// Jobs that may be queued or running at once.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Admits an evolve job of `source` (the snapshot `spec.from`, already resolved) and queues it.
    ///
    /// # Errors
    /// [`JobError::QueueFull`] when `capacity` jobs are queued or running;
    /// [`JobError::ShuttingDown`] during shutdown.
    pub fn submit(
        &self,
        spec: JobSpec,
        source: Arc<Snapshot>,
        structure: Option<StructureSpec>,
    ) -> Result<JobRecord, JobError> {
        if self.shutting_down.load(Ordering::SeqCst) {
            return Err(JobError::ShuttingDown);
        }
        let admitted = self
            .in_flight
            .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |n| {
                (n < self.capacity).then_some(n + 1)
            })
            .is_ok();
        if !admitted {
            return Err(JobError::QueueFull {
                capacity: self.capacity,
            });
        }
        let id = uuid::Uuid::new_v4().to_string();
        // the record is on disk before the job is admitted (and before 202 is answered)
        let record = match self.registry.create(id.clone(), spec) {
            Ok(record) => record,
            Err(e) => {
                self.in_flight.fetch_sub(1, Ordering::SeqCst);
                return Err(e);
            }
        };
        let sent = self
            .sender
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .as_ref()
            .is_some_and(|s| {
                s.send(Ticket {
                    id: id.clone(),
                    source,
                    structure,
                })
                .is_ok()
            });
        if !sent {
            self.in_flight.fetch_sub(1, Ordering::SeqCst);
            self.registry.finish(
                &id,
                JobState::Interrupted,
                None,
                None,
                false,
                Some("the service shut down before the job started".into()),
            );
            return Err(JobError::ShuttingDown);
        }
        Ok(record)
    }

    /// Asks a queued or running job to stop (see [`JobRegistry::cancel`]); a queued job gives its
    /// admission slot back at once.
    ///
    /// # Errors
    /// As [`JobRegistry::cancel`].
    pub fn cancel(&self, id: &str) -> Result<JobRecord, JobError> {
        let (record, was_queued) = self.registry.cancel(id)?;
        if was_queued {
            // it was queued: no worker will run it (its `start` fails), so the slot is free now
            self.in_flight.fetch_sub(1, Ordering::SeqCst);
        }
        Ok(record)
    }

    /// The snapshot store results go to.
    pub fn store(&self) -> &SnapshotStore {
        &self.store
    }

    /// Stops admitting jobs, asks every queued and running job to stop (they end `interrupted`)
    /// and waits up to `grace` for the workers. Returns whether every worker ended in time.
    pub fn shutdown(&self, grace: Duration) -> bool {
        self.shutting_down.store(true, Ordering::SeqCst);
        for record in self.registry.list() {
            if !record.state.is_finished()
                && let Some(flag) = self.registry.cancel_flag(&record.id)
            {
                flag.store(true, Ordering::SeqCst);
            }
        }
        // closing the channel ends each worker's loop once the queue is drained
        self.sender.lock().unwrap_or_else(|e| e.into_inner()).take();
        let deadline = Instant::now() + grace;
        let mut workers = self.workers.lock().unwrap_or_else(|e| e.into_inner());
        while workers.iter().any(|w| !w.is_finished()) && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(10));
        }
        let all = workers.iter().all(JoinHandle::is_finished);
        for w in workers.drain(..).filter(JoinHandle::is_finished) {
            let _ = w.join();
        }
        all
    }
}

/// One worker thread's state.
struct Worker {
    registry: Arc<JobRegistry>,
    store: Arc<SnapshotStore>,
    receiver: Arc<Mutex<mpsc::Receiver<Ticket>>>,
    in_flight: Arc<AtomicUsize>,
    shutting_down: Arc<AtomicBool>,
    evolve_threads: usize,
    nice: i32,
}

impl Worker {
    fn run(self) {
        lower_priority(self.nice);
        loop {
            let ticket = {
                let receiver = self.receiver.lock().unwrap_or_else(|e| e.into_inner());
                receiver.recv()
            };
            let Ok(ticket) = ticket else { return };
            let id = ticket.id.clone();
            let outcome = std::panic::catch_unwind(AssertUnwindSafe(|| self.run_one(ticket)));
            let end = match outcome {
                Ok(Some(end)) => end,
                // cancelled while queued: the cancel released the slot and wrote the record
                Ok(None) => continue,
                Err(_) => {
                    tracing::error!(job = %id, "evolve job panicked");
                    End::failed(
                        None,
                        "internal error in the evolution; the cause is in the service log".into(),
                    )
                }
            };
            // release the slot first, so whoever sees the final state can submit again
            self.in_flight.fetch_sub(1, Ordering::SeqCst);
            self.registry.finish(
                &id,
                end.state,
                end.history,
                end.snapshot_id,
                end.activated,
                end.error,
            );
            tracing::info!(job = %id, state = end.state.as_str(), "evolve job ended");
        }
    }

    /// Runs one job to its end; `None` if it was cancelled before it started.
    fn run_one(&self, ticket: Ticket) -> Option<End> {
        let id = ticket.id;
        if self.shutting_down.load(Ordering::SeqCst) {
            return Some(End {
                state: JobState::Interrupted,
                history: None,
                snapshot_id: None,
                activated: false,
                error: Some("the service shut down before the job started".into()),
            });
        }
        if !self.registry.start(&id) {
            return None;
        }
        let (Some(cancel), Some(spec)) = (
            self.registry.cancel_flag(&id),
            self.registry.get(&id).map(|r| r.request),
        ) else {
            return Some(End::failed(None, "the job record vanished".into()));
        };
        tracing::info!(job = %id, from = %spec.from, generations = spec.generations, "evolve job started");
        let options = EvolveOptions {
            generations: spec.generations,
            tolerance: spec.tolerance,
            threads: self.evolve_threads,
            seed: spec.seed,
            structure: ticket.structure,
            low_priority: true,
            max_path_deviation_mm: spec.max_path_deviation_mm,
            ..EvolveOptions::default()
        };
        let registry = &self.registry;
        let progress = |p: &EvolveProgress| {
            registry.progress(
                &id,
                p.generation,
                p.offspring_done,
                p.offspring_total,
                p.row.as_ref(),
            );
        };
        let outcome = match evolve_snapshot(&ticket.source, &options, &progress, &cancel) {
            Ok(outcome) => outcome,
            Err(e) => {
                tracing::warn!(job = %id, error = %e, "evolve job failed");
                return Some(End::failed(None, crate::telemetry::error_chain(&e)));
            }
        };
        let history = Some(outcome.history);
        if outcome.cancelled {
            let by_user = self.registry.get(&id).is_some_and(|r| r.cancel_requested);
            return Some(if by_user || !self.shutting_down.load(Ordering::SeqCst) {
                End {
                    state: JobState::Cancelled,
                    history,
                    snapshot_id: None,
                    activated: false,
                    error: None,
                }
            } else {
                End {
                    state: JobState::Interrupted,
                    history,
                    snapshot_id: None,
                    activated: false,
                    error: Some("the service shut down while the job ran".into()),
                }
            });
        }
        let snapshot_id = match self.store.insert(outcome.snapshot) {
            Ok((entry, _)) => entry.snapshot.id().to_string(),
            Err(e) => {
                tracing::error!(job = %id, error = %e, "could not store the evolved snapshot");
                return Some(End::failed(
                    history,
                    format!("the evolved snapshot could not be stored: {e}"),
                ));
            }
        };
        if spec.activate
            && let Err(e) = self.store.activate_by(&snapshot_id, &format!("job {id}"))
        {
            tracing::error!(job = %id, error = %e, "could not activate the evolved snapshot");
            return Some(End {
                state: JobState::Failed,
                history,
                snapshot_id: Some(snapshot_id),
                activated: false,
                error: Some(format!(
                    "the evolved snapshot was stored but not activated: {e}"
                )),
            });
        }
        Some(End {
            state: JobState::Succeeded,
            history,
            snapshot_id: Some(snapshot_id),
            activated: spec.activate,
            error: None,
        })
    }
}

/// How a job ended.
struct End {
    state: JobState,
    history: Option<Vec<crate::snapshot::GenerationRow>>,
    snapshot_id: Option<String>,
    activated: bool,
    error: Option<String>,
}

impl End {
    fn failed(history: Option<Vec<crate::snapshot::GenerationRow>>, error: String) -> Self {
        Self {
            state: JobState::Failed,
            history,
            snapshot_id: None,
            activated: false,
            error: Some(error),
        }
    }
}

/// Lowers the calling thread's scheduling priority (Linux: per-thread nice value, inherited by the
/// threads it starts). A refusal is logged, not fatal.
fn lower_priority(nice: i32) {
    if nice == 0 {
        return;
    }
    let tid = rustix::thread::gettid();
    if let Err(e) = rustix::process::setpriority_process(Some(tid), nice) {
        tracing::warn!(error = %e, nice, "could not lower the job worker's priority");
    }
}
