//! The job service of the directory store: a fixed pool of worker threads (at a lower OS priority
//! than request handling) behind a bounded admission count, running evolve jobs through
//! [`super::runner`] and storing their snapshots in the directory.
//!
//! Admission is deterministic: at most `workers + queue` jobs are queued or running at once; the
//! next one is refused with [`JobError::QueueFull`] (the HTTP layer answers 429 + `Retry-After`).

use std::panic::AssertUnwindSafe;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::runner::{self, Ran};
use super::{End, JobError, JobProgress, JobRecord, JobRegistry, JobSpec};
use crate::snapshot::store::SnapshotStore;
use crate::snapshot::{GenerationRow, Snapshot};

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
    spec: JobSpec,
    source: Arc<Snapshot>,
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
    pub fn submit(&self, spec: JobSpec, source: Arc<Snapshot>) -> Result<JobRecord, JobError> {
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
        let record = match self.registry.create(id.clone(), spec.clone()) {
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
                    spec,
                    source,
                })
                .is_ok()
            });
        if !sent {
            self.in_flight.fetch_sub(1, Ordering::SeqCst);
            self.registry.finish(&id, End::not_started());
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
                    End::panicked()
                }
            };
            let state = end.state;
            // release the slot first, so whoever sees the final state can submit again
            self.in_flight.fetch_sub(1, Ordering::SeqCst);
            self.registry.finish(&id, end);
            tracing::info!(job = %id, state = state.as_str(), "evolve job ended");
        }
    }

    /// Runs one job to its end ([`runner::run`]) and stores its snapshot; `None` if it was
    /// cancelled before it started.
    fn run_one(&self, ticket: Ticket) -> Option<End> {
        let Ticket { id, spec, source } = ticket;
        if self.shutting_down.load(Ordering::SeqCst) {
            return Some(End::not_started());
        }
        if !self.registry.start(&id) {
            return None;
        }
        let Some(cancel) = self.registry.cancel_flag(&id) else {
            return Some(End::failed(None, "the job record vanished".into()));
        };
        let registry = &self.registry;
        let progress =
            |p: &JobProgress, row: Option<&GenerationRow>| registry.progress(&id, p, row);
        let job = runner::Job {
            id: &id,
            spec: &spec,
            source: &source,
            threads: self.evolve_threads,
            cancel: &cancel,
        };
        Some(match runner::run(&job, &progress) {
            Ran::Failed(end) => end,
            Ran::Stopped { history } => {
                let asked = self.registry.get(&id).is_some_and(|r| r.cancel_requested);
                End::stopped(
                    history,
                    asked,
                    self.shutting_down.load(Ordering::SeqCst),
                    "service",
                )
            }
            Ran::Evolved { snapshot, history } => self.store_evolved(&id, &spec, snapshot, history),
        })
    }

    /// Stores (and, if the spec asks, activates) a job's evolved snapshot in the directory.
    fn store_evolved(
        &self,
        id: &str,
        spec: &JobSpec,
        snapshot: Box<Snapshot>,
        history: Vec<GenerationRow>,
    ) -> End {
        let snapshot_id = match self.store.insert(*snapshot) {
            Ok((entry, _)) => entry.snapshot.id().to_string(),
            Err(e) => {
                let e = crate::telemetry::error_chain(&e);
                tracing::error!(job = %id, error = %e, "could not store the evolved snapshot");
                return End::failed(
                    Some(history),
                    format!("the evolved snapshot could not be stored: {e}"),
                );
            }
        };
        if spec.activate
            && let Err(e) = self.store.activate_by(&snapshot_id, &format!("job {id}"))
        {
            let e = crate::telemetry::error_chain(&e);
            tracing::error!(job = %id, error = %e, "could not activate the evolved snapshot");
            return End {
                snapshot_id: Some(snapshot_id),
                ..End::failed(
                    Some(history),
                    format!("the evolved snapshot was stored but not activated: {e}"),
                )
            };
        }
        End::succeeded(history, snapshot_id, spec.activate)
    }
}

/// Lowers the calling thread's scheduling priority to `nice` (Linux: per-thread nice value,
/// inherited by the threads it starts), never raising it: in a service started at a higher nice
/// value the worker keeps that one (with the privilege to, setting 7 there would have put the jobs
/// above the request threads). A refusal is logged, not fatal.
fn lower_priority(nice: i32) {
    let tid = rustix::thread::gettid();
    let current = rustix::process::getpriority_process(Some(tid)).unwrap_or(0);
    if nice <= current {
        return;
    }
    if let Err(e) = rustix::process::setpriority_process(Some(tid), nice) {
        tracing::warn!(error = %e, nice, "could not lower the job worker's priority");
    }
}
