//! [`Compute`]: the one admission to CPU work on the request path.
//!
//! Everything a request computes (a `/generate` answer, each item of a `/generate/batch`, a
//! snapshot report) runs on tokio's blocking pool only once it holds one of the
//! `--generate-concurrency` permits ([`crate::config::Config::effective_generate_concurrency`]).
//! The rest wait in arrival order (tokio's semaphore is fair), so the cores are not shared by
//! every request at once, which would stretch each one and most of all the tail, and the blocking
//! threads the request path can hold stay bounded.
//!
//! How the callers take permits, so that nothing deadlocks or starves:
//! - a unit of work holds **exactly one permit** while it runs, and nothing waits for anything
//!   while holding a permit, so no cycle of waits can form;
//! - a batch takes a permit **per item** and gives it back before queueing for the next, so a
//!   256-item batch interleaves with the requests that arrive meanwhile instead of holding the
//!   cores for its whole length (and it never needs more than one permit, so it cannot wait for
//!   permits other batches hold);
//! - a report ([`Compute::run_long`], seconds of work) first waits for the one long slot, holding
//!   no permit, then takes a permit like any other work: at most one report holds a permit at a
//!   time, so `/generate` always keeps the other permits.
//!
//! A permit is moved into the blocking work, so work whose requester has gone (timeout,
//! disconnect) keeps its permit until it really ends. [`Compute::in_flight`],
//! [`Compute::peak_in_flight`] and [`Compute::waiting`] are exported as the gauges
//! [`IN_FLIGHT_METRIC`] and [`WAITING_METRIC`].

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use tokio::sync::{OwnedSemaphorePermit, Semaphore};

use super::problem::Problem;

/// Gauge: computations running now under a permit.
pub const IN_FLIGHT_METRIC: &str = "evomotion_compute_in_flight";

/// Gauge: computations waiting for a permit.
pub const WAITING_METRIC: &str = "evomotion_compute_waiting";

/// The admission: `capacity` permits, one long slot, and counters of what runs and waits.
#[derive(Debug)]
pub struct Compute {
    permits: Arc<Semaphore>,
    capacity: usize,
    long: Semaphore,
    in_flight: AtomicUsize,
    peak: AtomicUsize,
    waiting: AtomicUsize,
}

/// Held by a running computation: its permit and its place in the in-flight count.
struct Running {
    compute: Arc<Compute>,
    _permit: OwnedSemaphorePermit,
}

impl Drop for Running {
    fn drop(&mut self) {
        let now = self.compute.in_flight.fetch_sub(1, Ordering::AcqRel) - 1;
        metrics::gauge!(IN_FLIGHT_METRIC).set(now as f64);
    }
}

/// Counts a waiter until it has its permit or gives up.
struct Waiting<'a>(&'a Compute);

impl Drop for Waiting<'_> {
    fn drop(&mut self) {
        let now = self.0.waiting.fetch_sub(1, Ordering::AcqRel) - 1;
        metrics::gauge!(WAITING_METRIC).set(now as f64);
    }
}

impl Compute {
    /// An admission of `capacity` permits (at least 1).
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            permits: Arc::new(Semaphore::new(capacity)),
            capacity,
            long: Semaphore::new(1),
            in_flight: AtomicUsize::new(0),
            peak: AtomicUsize::new(0),
            waiting: AtomicUsize::new(0),
        }
    }

    /// Runs `work` on the blocking pool once a permit is free, holding it until `work` returns.
    ///
    /// # Errors
    /// A 500 [`Problem`] if the semaphore is closed or `work` panics.
    pub async fn run<T, F>(self: &Arc<Self>, work: F) -> Result<T, Problem>
    where
        T: Send + 'static,
        F: FnOnce() -> T + Send + 'static,
    {
        let running = self.admit().await?;
        tokio::task::spawn_blocking(move || {
            let _running = running;
            work()
        })
        .await
        .map_err(|e| Problem::internal(&e))
    }

    /// [`Compute::run`] for long work (a report): waits for the one long slot first, holding no
    /// permit, so at most one long computation holds a permit at a time.
    ///
    /// # Errors
    /// As [`Compute::run`].
    pub async fn run_long<T, F>(self: &Arc<Self>, work: F) -> Result<T, Problem>
    where
        T: Send + 'static,
        F: FnOnce() -> T + Send + 'static,
    {
        let _slot = self
            .long
            .acquire()
            .await
            .map_err(|e| Problem::internal(&e))?;
        self.run(work).await
    }

    async fn admit(self: &Arc<Self>) -> Result<Running, Problem> {
        let waiting = self.waiting.fetch_add(1, Ordering::AcqRel) + 1;
        metrics::gauge!(WAITING_METRIC).set(waiting as f64);
        let guard = Waiting(self);
        let permit = Arc::clone(&self.permits)
            .acquire_owned()
            .await
            .map_err(|e| Problem::internal(&e))?;
        drop(guard);
        let now = self.in_flight.fetch_add(1, Ordering::AcqRel) + 1;
        self.peak.fetch_max(now, Ordering::AcqRel);
        metrics::gauge!(IN_FLIGHT_METRIC).set(now as f64);
        Ok(Running {
            compute: Arc::clone(self),
            _permit: permit,
        })
    }

    /// The number of permits (`--generate-concurrency`, resolved).
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Permits free now.
    pub fn available_permits(&self) -> usize {
        self.permits.available_permits()
    }

    /// Computations running now under a permit.
    pub fn in_flight(&self) -> usize {
        self.in_flight.load(Ordering::Acquire)
    }

    /// The most computations that ever ran at once (never above [`Compute::capacity`]).
    pub fn peak_in_flight(&self) -> usize {
        self.peak.load(Ordering::Acquire)
    }

    /// Computations waiting for a permit now.
    pub fn waiting(&self) -> usize {
        self.waiting.load(Ordering::Acquire)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn work_beyond_the_permits_waits_and_the_counters_come_back_to_zero() {
        let compute = Arc::new(Compute::new(2));
        let tasks: Vec<_> = (0..16u64)
            .map(|i| {
                let compute = Arc::clone(&compute);
                tokio::spawn(async move {
                    compute
                        .run(move || {
                            // some real work, so that runs overlap
                            (0..20_000u64).fold(i, |a, b| a.wrapping_mul(31).wrapping_add(b))
                        })
                        .await
                })
            })
            .collect();
        for task in tasks {
            task.await.expect("task").expect("work");
        }
        assert!(compute.peak_in_flight() >= 1);
        assert!(
            compute.peak_in_flight() <= 2,
            "{}",
            compute.peak_in_flight()
        );
        assert_eq!(compute.in_flight(), 0);
        assert_eq!(compute.waiting(), 0);
        assert_eq!(compute.available_permits(), 2);
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_long_computation_holds_at_most_one_permit_and_short_work_still_runs() {
        let compute = Arc::new(Compute::new(2));
        // hold the long slot from a long computation that waits for a signal
        let (release, wait) = std::sync::mpsc::channel::<()>();
        let long = {
            let compute = Arc::clone(&compute);
            tokio::spawn(async move { compute.run_long(move || wait.recv().is_ok()).await })
        };
        while compute.in_flight() == 0 {
            tokio::task::yield_now().await;
        }
        // a second long computation waits for the slot without taking a permit ...
        let second = {
            let compute = Arc::clone(&compute);
            tokio::spawn(async move { compute.run_long(|| 2).await })
        };
        tokio::task::yield_now().await;
        assert_eq!(compute.available_permits(), 1);
        // ... so short work still gets the other permit (a deadline, not a timing: without the
        // slot the second report would hold it until the first is released)
        let short = tokio::time::timeout(std::time::Duration::from_secs(30), compute.run(|| 7));
        assert_eq!(
            short
                .await
                .expect("short work admitted")
                .expect("short work"),
            7
        );
        release.send(()).expect("the long work listens");
        assert!(long.await.expect("task").expect("long work"));
        assert_eq!(second.await.expect("task").expect("long work"), 2);
        assert_eq!(compute.available_permits(), 2);
    }
}
