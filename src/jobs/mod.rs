//! Evolve jobs: records, a registry that persists them, and a fixed pool of worker threads behind a
//! bounded admission queue.
//!
//! State machine: `queued → running → succeeded | failed | cancelled`; a record found `queued` or
//! `running` when the registry is opened (the process died, or shut down, under it) becomes
//! `interrupted`. Records are written atomically to `<dir>/<job id>.json` at every state change and
//! after every completed generation, so a restart lists every job with its history.
//!
//! This module is synchronous (std threads); the HTTP layer reaches it through `spawn_blocking` and
//! watches jobs through [`tokio::sync::watch`] receivers.

pub mod pool;
pub mod registry;

pub use pool::{JobService, JobServiceOptions};
pub use registry::JobRegistry;

use serde::{Deserialize, Serialize};

use crate::snapshot::GenerationRow;

/// Where a job is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JobState {
    /// Admitted, waiting for a worker.
    Queued,
    /// A worker is evolving it.
    Running,
    /// Finished; its snapshot is in the store (`snapshot_id`).
    Succeeded,
    /// Finished with an error (`error`).
    Failed,
    /// Cancelled by `DELETE /jobs/{id}` before it finished.
    Cancelled,
    /// The process stopped while it was queued or running.
    Interrupted,
}

impl JobState {
    /// Every state, in life order.
    pub const ALL: [JobState; 6] = [
        JobState::Queued,
        JobState::Running,
        JobState::Succeeded,
        JobState::Failed,
        JobState::Cancelled,
        JobState::Interrupted,
    ];

    /// Whether the job can still change.
    pub fn is_finished(self) -> bool {
        !matches!(self, JobState::Queued | JobState::Running)
    }

    /// The lowercase name used in JSON and metrics.
    pub fn as_str(self) -> &'static str {
        match self {
            JobState::Queued => "queued",
            JobState::Running => "running",
            JobState::Succeeded => "succeeded",
            JobState::Failed => "failed",
            JobState::Cancelled => "cancelled",
            JobState::Interrupted => "interrupted",
        }
    }
}

/// What an evolve job does, with every default resolved.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JobSpec {
    /// Id of the snapshot it evolves.
    pub from: String,
    /// Generation limit.
    pub generations: u32,
    /// Structure to restructure to before evolving (`general:6`, `type1`, …), `None` to keep it.
    pub structure: Option<String>,
    /// Seed, recorded in the evolved snapshot.
    pub seed: u64,
    /// Relative improvement below which the evolution stops early (0 = run every generation).
    pub tolerance: f64,
    /// The hand band of the evolution, mm ([`crate::evolve::EvolveOptions::max_path_deviation_mm`];
    /// absent in records written before it existed, which ran without one).
    #[serde(default)]
    pub max_path_deviation_mm: Option<f64>,
    /// Activate the evolved snapshot when the job succeeds.
    pub activate: bool,
}

/// Progress of a job.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JobProgress {
    /// Generation being computed (or just completed).
    pub generation: u32,
    /// Generation limit.
    pub generations: u32,
    /// Offspring done in this generation.
    pub offspring_done: usize,
    /// Offspring per generation.
    pub offspring_total: usize,
    /// Overall fraction done, 0..=1.
    pub fraction: f64,
}

/// A job as listed, watched and persisted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JobRecord {
    /// Job id (a UUID).
    pub id: String,
    /// Current state.
    pub state: JobState,
    /// When it was admitted (RFC 3339 UTC).
    pub created_at: String,
    /// When a worker started it.
    pub started_at: Option<String>,
    /// When it reached a finished state.
    pub finished_at: Option<String>,
    /// What it does.
    pub request: JobSpec,
    /// Progress so far.
    pub progress: JobProgress,
    /// One row per completed generation (generation 0 = the starting database).
    pub history: Vec<GenerationRow>,
    /// The evolved snapshot's id, once it succeeded.
    pub snapshot_id: Option<String>,
    /// Whether the evolved snapshot was activated.
    pub activated: bool,
    /// Why it failed.
    pub error: Option<String>,
    /// Whether cancellation was asked for.
    pub cancel_requested: bool,
}

/// What the job registry and pool refuse or fail at.
#[derive(Debug, thiserror::Error)]
pub enum JobError {
    /// No job with this id.
    #[error("no job with id `{id}`; GET /jobs lists the jobs")]
    NotFound {
        /// The id asked for.
        id: String,
    },
    /// Admitting the job would exceed the queue.
    #[error(
        "the job queue is full ({capacity} jobs queued or running); retry later or cancel a job \
         with DELETE /jobs/{{id}}"
    )]
    QueueFull {
        /// Jobs that may be queued or running at once.
        capacity: usize,
    },
    /// The job has finished already.
    #[error("job `{id}` has already finished ({state}); only queued or running jobs can be cancelled", state = state.as_str())]
    Finished {
        /// The job.
        id: String,
        /// Its final state.
        state: JobState,
    },
    /// The service is shutting down and admits no more jobs.
    #[error("the service is shutting down and admits no new jobs")]
    ShuttingDown,
    /// The job directory could not be created or listed.
    #[error("{action} {path}: {source}", path = path.display())]
    Io {
        /// What was being done.
        action: &'static str,
        /// The directory.
        path: std::path::PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// A worker thread could not be started.
    #[error("could not start job worker thread: {source}")]
    Spawn {
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
}
