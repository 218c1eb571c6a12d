//! `GET /snapshots/{id}/report` (JSON) and `GET /snapshots/{id}/report/plots/{name}` (SVG): the
//! report of one snapshot ([`crate::report::snapshot_report`]), computed under the compute
//! admission ([`Compute::run_long`]: one report at a time, holding one of the
//! `--generate-concurrency` permits), and cached per snapshot id, checksum and grid.
//!
//! The cache holds at most [`REPORT_CACHE_ENTRIES`] reports (least recently used out first). A
//! request for a report being computed waits for that computation instead of starting its own; a
//! computation whose requester has gone (timeout, disconnect) still finishes and fills the cache.
//! At most [`REPORT_QUEUE`] requests may wait for reports not yet cached; more are answered 429
//! with `Retry-After`, so a flood of distinct reports cannot pile up work nobody waits for.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use axum::extract::{Query, State};
use axum::http::{HeaderValue, StatusCode, Uri, header};
use axum::response::{IntoResponse, Response};
use serde_json::json;
use tokio::sync::OnceCell;

use crate::http::compute::Compute;
use crate::http::json::Path;
use crate::http::problem::{Problem, types};
use crate::http::state::AppState;
use crate::report::single::MAX_GRID;
use crate::report::{PLOT_NAMES, Plot, ReportError, VALIDATION_GRID, snapshot_report};
use crate::snapshot::Snapshot;
use crate::snapshot::store::StoreError;

/// Most reports the cache keeps.
pub const REPORT_CACHE_ENTRIES: usize = 16;

/// Most requests waiting at once for reports not yet cached.
pub const REPORT_QUEUE: usize = 32;

/// `Retry-After` of a 429 when the report queue is full, seconds.
const RETRY_AFTER_SECS: u32 = 1;

/// Media type of the plots.
pub const SVG: &str = "image/svg+xml";

impl From<ReportError> for Problem {
    fn from(e: ReportError) -> Self {
        match &e {
            ReportError::Grid { parameter, .. } => grid_problem(parameter, e.to_string()),
            ReportError::Generate { .. } | ReportError::Empty { .. } => Problem::new(
                types::GENERATION_FAILED,
                "Generation failed",
                StatusCode::UNPROCESSABLE_ENTITY,
                format!("the report of this snapshot cannot be made: {e}"),
            ),
            ReportError::Robot { .. }
            | ReportError::Reference { .. }
            | ReportError::Plot { .. }
            | ReportError::Io { .. } => Problem::internal(&e),
        }
    }
}

fn grid_problem(parameter: &str, detail: String) -> Problem {
    Problem::new(
        types::INVALID_REQUEST,
        "Invalid request",
        StatusCode::BAD_REQUEST,
        detail,
    )
    .with_extension("parameter", json!(parameter))
}

/// A query parameter that cannot be used.
#[derive(Debug)]
struct BadQuery {
    parameter: String,
    detail: String,
}

impl From<BadQuery> for Problem {
    fn from(e: BadQuery) -> Self {
        grid_problem(&e.parameter, e.detail)
    }
}

/// One computed report: the JSON body (with the plots' URLs) and the plots.
#[derive(Debug)]
pub struct Computed {
    /// The JSON answer.
    pub json: Vec<u8>,
    /// The plots, in [`PLOT_NAMES`] order.
    pub plots: Vec<Plot>,
}

#[derive(Debug, Clone, PartialEq, Eq, Hash)]
struct Key {
    id: String,
    checksum: String,
    grid: [usize; 3],
}

type Cell = Arc<OnceCell<Arc<Computed>>>;

#[derive(Debug, Default)]
struct Entries {
    map: HashMap<Key, (Cell, u64)>,
    clock: u64,
}

/// Reports by snapshot id, checksum and grid, at most `capacity` of them, computed one at a time,
/// with at most `queue` requests waiting for uncached ones.
#[derive(Debug)]
pub struct ReportCache {
    entries: Mutex<Entries>,
    capacity: usize,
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
            entries: Mutex::new(Entries::default()),
            capacity: capacity.max(1),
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

    /// Reports held.
    pub fn len(&self) -> usize {
        self.lock().map.len()
    }

    /// Whether no report is held.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Entries> {
        // a panic while holding the lock leaves the map consistent (every step is one insert/remove)
        self.entries
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// The cell of `key`, created if missing (evicting the least recently used beyond capacity).
    fn cell(&self, key: Key) -> Cell {
        let mut entries = self.lock();
        entries.clock += 1;
        let now = entries.clock;
        if let Some((cell, used)) = entries.map.get_mut(&key) {
            *used = now;
            return Arc::clone(cell);
        }
        while entries.map.len() >= self.capacity {
            let oldest = entries
                .map
                .iter()
                .min_by_key(|(_, (_, used))| *used)
                .map(|(k, _)| k.clone());
            match oldest {
                Some(k) => entries.map.remove(&k),
                None => break,
            };
        }
        let cell: Cell = Arc::default();
        entries.map.insert(key, (Arc::clone(&cell), now));
        cell
    }

    /// The report of `snapshot` over `grid`: from the cache, from a computation under way, or
    /// computed now on the blocking pool.
    async fn get(
        self: &Arc<Self>,
        admission: &Arc<Compute>,
        snapshot: Arc<Snapshot>,
        grid: [usize; 3],
    ) -> Result<Arc<Computed>, Problem> {
        let cell = self.cell(Key {
            id: snapshot.id().to_string(),
            checksum: snapshot.checksum().to_string(),
            grid,
        });
        if let Some(done) = cell.get() {
            return Ok(Arc::clone(done));
        }
        let Some(place) = self.place() else {
            return Err(Problem::new(
                types::QUEUE_FULL,
                "Queue full",
                StatusCode::TOO_MANY_REQUESTS,
                format!(
                    "{} requests are already waiting for reports; retry after {RETRY_AFTER_SECS} s",
                    self.queue
                ),
            )
            .with_extension("capacity", json!(self.queue))
            .with_header(header::RETRY_AFTER, HeaderValue::from(RETRY_AFTER_SECS)));
        };
        let cache = Arc::clone(self);
        let admission = Arc::clone(admission);
        // a task of its own, so a computation outlives a requester that gives up
        let task = tokio::spawn(async move {
            let _place = place;
            cell.get_or_try_init(|| async {
                let counter = Arc::clone(&cache);
                let computed = admission
                    .run_long(move || {
                        counter.computations.fetch_add(1, Ordering::Relaxed);
                        compute(&snapshot, grid)
                    })
                    .await??;
                Ok::<_, Problem>(Arc::new(computed))
            })
            .await
            .cloned()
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

/// The grid from the query: `nx`, `ny`, `nz`, each 1 to [`MAX_GRID`], defaults
/// [`VALIDATION_GRID`]; anything else is a 400 naming the parameter.
fn grid_of(uri: &Uri) -> Result<[usize; 3], BadQuery> {
    let bad = |parameter: &str, detail: String| BadQuery {
        parameter: parameter.to_owned(),
        detail,
    };
    let pairs = Query::<Vec<(String, String)>>::try_from_uri(uri)
        .map_err(|e| bad("query", format!("the query string is not usable: {e}")))?
        .0;
    let mut grid = VALIDATION_GRID;
    let mut seen = [false; 3];
    for (key, value) in pairs {
        let Some(axis) = ["nx", "ny", "nz"].iter().position(|k| *k == key) else {
            return Err(bad(
                &key,
                format!("unknown query parameter `{key}`; this route takes nx, ny and nz"),
            ));
        };
        if seen[axis] {
            return Err(bad(&key, format!("{key} is given more than once")));
        }
        seen[axis] = true;
        grid[axis] = value
            .parse::<usize>()
            .ok()
            .filter(|n| (1..=MAX_GRID).contains(n))
            .ok_or_else(|| {
                bad(
                    &key,
                    format!(
                        "{key} must be a whole number from 1 to {MAX_GRID} (cells of the \
                         validation grid along that axis), got `{value}`"
                    ),
                )
            })?;
    }
    Ok(grid)
}

/// The stored snapshot `id`, or why there is none.
fn stored(state: &AppState, id: String) -> Result<Arc<Snapshot>, StoreError> {
    state
        .store
        .get(&id)
        .map(|e| e.snapshot)
        .ok_or(StoreError::NotFound { id })
}

/// The report of one snapshot: its structure row over a validation grid (`nx`, `ny`, `nz`), its
/// evolution history, its similarity to the general structure, and the URLs of its plots.
pub async fn snapshots_report(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
    uri: Uri,
) -> Result<Response, Problem> {
    let grid = grid_of(&uri)?;
    let snapshot = stored(&state, id)?;
    let computed = state.reports.get(&state.compute, snapshot, grid).await?;
    let mut response = computed.json.clone().into_response();
    response.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/json"),
    );
    Ok(response)
}

/// One plot of a snapshot's report, as SVG; an unknown name is a 404 listing the plots.
pub async fn snapshots_report_plot(
    State(state): State<Arc<AppState>>,
    Path((id, name)): Path<(String, String)>,
    uri: Uri,
) -> Result<Response, Problem> {
    let grid = grid_of(&uri)?;
    let snapshot = stored(&state, id)?;
    if !PLOT_NAMES.contains(&name.as_str()) {
        return Err(Problem::not_found(format!(
            "no plot `{name}`; the plots are {}",
            PLOT_NAMES.join(", ")
        ))
        .with_extension("plots", json!(PLOT_NAMES)));
    }
    let computed = state.reports.get(&state.compute, snapshot, grid).await?;
    let plot = computed
        .plots
        .iter()
        .find(|p| p.name == name)
        .ok_or_else(|| Problem::not_found(format!("the report has no plot `{name}`")))?;
    let mut response = plot.svg.clone().into_response();
    response
        .headers_mut()
        .insert(header::CONTENT_TYPE, HeaderValue::from_static(SVG));
    Ok(response)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn uri(q: &str) -> Uri {
        format!("/snapshots/x/report{q}").parse().unwrap()
    }

    #[test]
    fn the_grid_defaults_and_bad_parameters_are_named() {
        assert_eq!(grid_of(&uri("")).unwrap(), VALIDATION_GRID);
        assert_eq!(
            grid_of(&uri("?ny=1&nx=2")).unwrap(),
            [2, 1, VALIDATION_GRID[2]]
        );
        for (q, name) in [
            ("?nx=0", "nx"),
            ("?ny=9", "ny"),
            ("?nz=abc", "nz"),
            ("?nz=-1", "nz"),
            ("?nx=1&nx=2", "nx"),
            ("?grid=2", "grid"),
        ] {
            let p = Problem::from(grid_of(&uri(q)).unwrap_err());
            assert_eq!(p.status, StatusCode::BAD_REQUEST, "{q}");
            assert_eq!(p.extensions["parameter"], name, "{q}");
            assert!(p.detail.contains(name), "{q}: {}", p.detail);
        }
    }

    #[test]
    fn the_cache_keeps_at_most_its_capacity_dropping_the_least_recently_used() {
        let cache = ReportCache::new(2, REPORT_QUEUE);
        let key = |id: &str| Key {
            id: id.into(),
            checksum: "c".into(),
            grid: [1, 1, 1],
        };
        let a = cache.cell(key("a"));
        cache.cell(key("b"));
        // touching a makes b the least recently used
        assert!(Arc::ptr_eq(&a, &cache.cell(key("a"))));
        cache.cell(key("c"));
        assert_eq!(cache.len(), 2);
        assert!(Arc::ptr_eq(&a, &cache.cell(key("a"))), "a kept");
        let entries = cache.lock();
        assert!(entries.map.contains_key(&key("c")));
        assert!(!entries.map.contains_key(&key("b")), "b evicted");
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

    #[tokio::test]
    async fn a_full_queue_answers_429_and_a_cached_report_still_answers() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("db_snapshots/human.json");
        let snapshot = Arc::new(Snapshot::load(&path).expect("shipped snapshot"));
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
