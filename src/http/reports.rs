//! [`ReportCache`]: computed snapshot reports (`GET /snapshots/{id}/report` and its plots), by
//! snapshot id, checksum and grid.
//!
//! A [`moka`] future cache of at most [`REPORT_CACHE_ENTRIES`] reports (moka's TinyLFU policy picks
//! which ones go beyond that). Loading is single-flight ([`moka::future::Cache::try_get_with`]): a
//! request for a report being computed waits for that computation instead of starting its own, and
//! a failed computation is not cached. Each computation runs in a task of its own under the compute
//! admission ([`Compute::run_long`]), so one whose requester has gone (timeout, disconnect) still
//! finishes and fills the cache. At most [`REPORT_QUEUE`] requests may wait for reports not yet
//! cached; more are answered 429 with `Retry-After`, so a flood of distinct reports cannot pile up
//! work nobody waits for.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};

use axum::http::{HeaderValue, StatusCode, header};
use moka::future::Cache;
use serde_json::json;

use super::compute::Compute;
use super::problem::{Problem, retry_after, types};
use crate::report::{Plot, ReportError, VALIDATION_GRID, snapshot_report};
use crate::snapshot::Snapshot;

/// Most reports the cache keeps.
pub const REPORT_CACHE_ENTRIES: usize = 16;

/// Most requests waiting at once for reports not yet cached.
pub const REPORT_QUEUE: usize = 32;

/// One computed report: the JSON body (with the plots' URLs) and the plots.
#[derive(Debug)]
pub struct Computed {
    /// The JSON answer.
    pub json: Vec<u8>,
    /// The plots, in [`crate::report::PLOT_NAMES`] order.
    pub plots: Vec<Plot>,
}

#[derive(Debug, Clone, PartialEq, Eq, Hash)]
struct Key {
    id: String,
    checksum: String,
    grid: [usize; 3],
}

/// Reports by snapshot id, checksum and grid (at most `capacity`), loaded single-flight, with at
/// most `queue` requests waiting for uncached ones.
#[derive(Debug)]
pub struct ReportCache {
    cache: Cache<Key, Arc<Computed>>,
    computations: AtomicU64,
    waiting: Arc<AtomicUsize>,
    queue: usize,
}

/// Releases a place in the queue when the request's task ends, however it ends.
struct Place(Arc<AtomicUsize>);

impl Drop for Place {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::AcqRel);
    }
}

impl ReportCache {
    /// An empty cache of at most `capacity` (≥ 1) reports, letting at most `queue` requests wait
    /// for uncached reports.
    pub fn new(capacity: usize, queue: usize) -> Self {
        Self {
            cache: Cache::new(capacity.max(1) as u64),
            computations: AtomicU64::new(0),
            waiting: Arc::new(AtomicUsize::new(0)),
            queue,
        }
    }

    /// A place in the queue, or `None` when it is full.
    fn place(&self) -> Option<Place> {
        let before = self.waiting.fetch_add(1, Ordering::AcqRel);
        let place = Place(Arc::clone(&self.waiting));
        (before < self.queue).then_some(place)
    }

    /// Reports computed so far (cache misses that ran to the computation).
    pub fn computations(&self) -> u64 {
        self.computations.load(Ordering::Relaxed)
    }

    /// Reports held now. Evictions beyond the capacity are applied by moka's housekeeping, so
    /// right after an insert this may briefly exceed it.
    pub fn len(&self) -> usize {
        self.cache.iter().count()
    }

    /// Whether no report is held.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The report of `snapshot` over `grid`: from the cache, from a computation under way, or
    /// computed now under `admission`.
    ///
    /// # Errors
    /// 429 when [`REPORT_QUEUE`] requests already wait; the report's own [`Problem`] (4xx for a
    /// snapshot whose report cannot be made, 500 otherwise).
    pub async fn get(
        self: &Arc<Self>,
        admission: &Arc<Compute>,
        snapshot: Arc<Snapshot>,
        grid: [usize; 3],
    ) -> Result<Arc<Computed>, Problem> {
        let key = Key {
            id: snapshot.id().to_owned(),
            checksum: snapshot.checksum().to_owned(),
            grid,
        };
        if let Some(done) = self.cache.get(&key).await {
            return Ok(done);
        }
        let Some(place) = self.place() else {
            return Err(Problem::new(
                types::QUEUE_FULL,
                "Queue full",
                StatusCode::TOO_MANY_REQUESTS,
                format!(
                    "{} requests are already waiting for reports; retry after {} s",
                    self.queue,
                    retry_after::REPORT_QUEUE_FULL_SECS
                ),
            )
            .with_extension("capacity", json!(self.queue))
            .with_header(
                header::RETRY_AFTER,
                HeaderValue::from(retry_after::REPORT_QUEUE_FULL_SECS),
            ));
        };
        let cache = Arc::clone(self);
        let admission = Arc::clone(admission);
        // a task of its own, so a computation outlives a requester that gives up
        let task = tokio::spawn(async move {
            let _place = place;
            let counter = Arc::clone(&cache);
            let load = async move {
                admission
                    .run_long(move || {
                        counter.computations.fetch_add(1, Ordering::Relaxed);
                        compute(&snapshot, grid)
                    })
                    .await?
                    .map(Arc::new)
                    .map_err(Problem::from)
            };
            cache
                .cache
                .try_get_with(key, load)
                .await
                .map_err(|shared| Problem::clone(&shared))
        });
        task.await.map_err(|e| Problem::internal(&e))?
    }
}

/// The report path of a plot (with the grid as a query when it is not the default).
fn plot_url(id: &str, name: &str, grid: [usize; 3]) -> String {
    let mut url = format!("/snapshots/{id}/report/plots/{name}");
    if grid != VALIDATION_GRID {
        url.push_str(&format!("?nx={}&ny={}&nz={}", grid[0], grid[1], grid[2]));
    }
    url
}

fn compute(snapshot: &Snapshot, grid: [usize; 3]) -> Result<Computed, ReportError> {
    let (mut report, plots) = snapshot_report(snapshot, grid)?;
    for plot in &mut report.plots {
        plot.url = Some(plot_url(snapshot.id(), plot.name, grid));
    }
    // plain data: serialising cannot fail (serde_json writes a non-finite number as null)
    let json = serde_json::to_vec(&report).expect("a report serialises to JSON");
    Ok(Computed { json, plots })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped() -> Arc<Snapshot> {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("db_snapshots/human.json");
        Arc::new(Snapshot::load(&path).expect("shipped snapshot"))
    }

    #[test]
    fn plot_urls_carry_a_non_default_grid() {
        assert_eq!(
            plot_url("d", "costs", VALIDATION_GRID),
            "/snapshots/d/report/plots/costs"
        );
        assert_eq!(
            plot_url("d", "workspace", [2, 1, 1]),
            "/snapshots/d/report/plots/workspace?nx=2&ny=1&nz=1"
        );
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn the_cache_keeps_at_most_its_capacity() {
        let snapshot = shipped();
        let admission = Arc::new(Compute::new(2));
        let cache = Arc::new(ReportCache::new(2, REPORT_QUEUE));
        for grid in [[1, 1, 1], [2, 1, 1], [1, 2, 1]] {
            cache
                .get(&admission, Arc::clone(&snapshot), grid)
                .await
                .expect("computed");
        }
        assert_eq!(cache.computations(), 3);
        cache.cache.run_pending_tasks().await;
        assert!(
            cache.cache.entry_count() <= 2,
            "{}",
            cache.cache.entry_count()
        );
        assert!(cache.len() <= 2 && !cache.is_empty(), "{}", cache.len());
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn concurrent_requests_for_one_report_share_one_computation() {
        let snapshot = shipped();
        let admission = Arc::new(Compute::new(2));
        let cache = Arc::new(ReportCache::new(4, REPORT_QUEUE));
        let (a, b) = tokio::join!(
            cache.get(&admission, Arc::clone(&snapshot), [1, 1, 1]),
            cache.get(&admission, Arc::clone(&snapshot), [1, 1, 1]),
        );
        assert!(Arc::ptr_eq(&a.expect("a"), &b.expect("b")));
        assert_eq!(cache.computations(), 1);
    }

    #[tokio::test]
    async fn a_full_queue_answers_429_and_a_cached_report_still_answers() {
        let snapshot = shipped();
        let open = Arc::new(ReportCache::new(4, 1));
        let admission = Arc::new(Compute::new(2));
        let done = open
            .get(&admission, Arc::clone(&snapshot), [1, 1, 1])
            .await
            .expect("computed");
        assert_eq!(open.computations(), 1);
        assert_eq!(
            open.waiting.load(Ordering::Acquire),
            0,
            "the place is released"
        );
        // hold the only place: an uncached report is refused, the cached one is served
        let held = open.place().expect("a free place");
        let refused = open
            .get(&admission, Arc::clone(&snapshot), [2, 1, 1])
            .await
            .unwrap_err();
        assert_eq!(refused.status, StatusCode::TOO_MANY_REQUESTS);
        assert_eq!(refused.kind, types::QUEUE_FULL);
        assert!(
            refused
                .headers
                .iter()
                .any(|(h, _)| h == header::RETRY_AFTER)
        );
        let again = open
            .get(&admission, Arc::clone(&snapshot), [1, 1, 1])
            .await
            .expect("cached");
        assert!(Arc::ptr_eq(&done, &again));
        drop(held);
        open.get(&admission, snapshot, [2, 1, 1])
            .await
            .expect("a place again");
        assert_eq!(open.computations(), 2);
    }
}
