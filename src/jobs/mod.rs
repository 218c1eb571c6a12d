//! Evolve jobs: records, a registry that persists them, a fixed pool of worker threads behind a
//! bounded admission queue, and the one runner ([`runner`]) that turns a [`JobSpec`] into an
//! [`End`] on either store.
//!
//! State machine: `queued → running → succeeded | failed | cancelled`; a record found `queued` or
//! `running` when the registry is opened (the process died, or shut down, under it) becomes
//! `interrupted`. Records are written atomically to `<dir>/<job id>.json` at every state change and
//! after every completed generation, so a restart lists every job with its history.
//!
//! A record's changes ([`JobRecord::queued`], [`JobRecord::start`], [`JobRecord::request_cancel`],
//! [`JobRecord::report`], [`JobRecord::finish`], [`JobRecord::interrupt`]) are written here once; the directory registry and
//! the PostgreSQL rows (`crate::fleet::job_rows`) both apply them.
//!
//! This module is synchronous (std threads); the HTTP layer reaches it through `spawn_blocking` and
//! watches jobs through [`tokio::sync::watch`] receivers.

pub mod pool;
pub mod registry;
pub mod runner;

pub use pool::{JobService, JobServiceOptions};
pub use registry::JobRegistry;

use serde::{Deserialize, Serialize};

use crate::database::StructureSpec;
use crate::evolve::{EvolveProgress, OperatorName};
use crate::snapshot::GenerationRow;
use crate::snapshot::format::now_rfc3339;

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
    /// Structure to restructure to before evolving, `None` to keep it. Parsed once, where the
    /// request is read; in a record it is its text (`general:6`, `type1`, …).
    #[serde(default, with = "structure_text")]
    pub structure: Option<StructureSpec>,
    /// The request's seed (0 when it sent none), recorded in the evolved snapshot's parameters; it
    /// changes nothing (the evolution draws no random numbers). A record without it reads as 0.
    #[serde(default)]
    pub seed: u64,
    /// Relative improvement below which the evolution stops early (0 = run every generation).
    pub tolerance: f64,
    /// The hand band of the evolution, mm ([`crate::evolve::EvolveOptions::max_path_deviation_mm`];
    /// absent in records written before it existed, which ran without one).
    #[serde(default)]
    pub max_path_deviation_mm: Option<f64>,
    /// The genetic operator; left out of a record when it is the default `line`, so that the
    /// records written before it existed, and the line operator's, read and look as they did.
    #[serde(default, skip_serializing_if = "OperatorName::is_line")]
    pub operator: OperatorName,
    /// The redundancy operator's hand blend ([`crate::evolve::PolishSettings::hand_blend`]);
    /// left out of a record when not asked.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hand_blend: Option<f64>,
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

/// [`JobSpec::structure`] as its text ([`StructureSpec`]'s `Display` and `FromStr`).
mod structure_text {
    use serde::{Deserialize as _, Deserializer, Serializer};

    use crate::database::StructureSpec;

    pub fn serialize<S: Serializer>(
        spec: &Option<StructureSpec>,
        serializer: S,
    ) -> Result<S::Ok, S::Error> {
        match spec {
            Some(spec) => serializer.collect_str(spec),
            None => serializer.serialize_none(),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(
        deserializer: D,
    ) -> Result<Option<StructureSpec>, D::Error> {
        Option::<String>::deserialize(deserializer)?
            .map(|text| text.parse().map_err(serde::de::Error::custom))
            .transpose()
    }
}

impl JobProgress {
    /// Progress at `generation` of `generations` with `offspring_done` of `offspring_total`
    /// offspring computed; the fraction counts completed generations plus the share of this one
    /// (generation 0, the starting database, is 0).
    pub fn new(
        generation: u32,
        generations: u32,
        offspring_done: usize,
        offspring_total: usize,
    ) -> Self {
        let within = if offspring_total == 0 {
            0.0
        } else {
            offspring_done as f64 / offspring_total as f64
        };
        let fraction = if generation == 0 {
            0.0
        } else {
            ((f64::from(generation) - 1.0 + within) / f64::from(generations.max(1))).clamp(0.0, 1.0)
        };
        Self {
            generation,
            generations,
            offspring_done,
            offspring_total,
            fraction,
        }
    }

    /// The progress of an evolution's report.
    pub fn of(p: &EvolveProgress) -> Self {
        Self::new(
            p.generation,
            p.generations,
            p.offspring_done,
            p.offspring_total,
        )
    }
}

/// Appends a completed generation's row to `history` unless it holds that generation already.
pub fn push_row(history: &mut Vec<GenerationRow>, row: &GenerationRow) {
    if history
        .last()
        .is_none_or(|last| last.generation < row.generation)
    {
        history.push(row.clone());
    }
}

impl JobRecord {
    /// A newly admitted job `id` doing `request`.
    pub fn queued(id: String, request: JobSpec) -> Self {
        Self {
            id,
            state: JobState::Queued,
            created_at: now_rfc3339(),
            started_at: None,
            finished_at: None,
            progress: JobProgress {
                generations: request.generations,
                ..JobProgress::default()
            },
            request,
            history: Vec::new(),
            snapshot_id: None,
            activated: false,
            error: None,
            cancel_requested: false,
        }
    }

    /// A worker takes the job: `running` from now. Returns `false`, changing nothing, when it is
    /// no longer queued (it was cancelled while it waited).
    pub fn start(&mut self) -> bool {
        if self.state != JobState::Queued {
            return false;
        }
        self.state = JobState::Running;
        self.started_at = Some(now_rfc3339());
        true
    }

    /// Cancellation is asked for: a queued job is cancelled at once, a running one stops when the
    /// evolution next reads its flag. Returns whether it was cancelled while queued (so no worker
    /// will run it); a finished job is left as it is.
    pub fn request_cancel(&mut self) -> bool {
        if self.state.is_finished() {
            return false;
        }
        self.cancel_requested = true;
        if self.state != JobState::Queued {
            return false;
        }
        self.state = JobState::Cancelled;
        self.finished_at = Some(now_rfc3339());
        true
    }

    /// The job stopped without its runner recording an end (the process died under it, or its
    /// lease ran out): `interrupted` from now, with `why` when it is known.
    pub fn interrupt(&mut self, why: Option<String>) {
        self.state = JobState::Interrupted;
        self.finished_at = Some(now_rfc3339());
        if why.is_some() {
            self.error = why;
        }
    }

    /// Progress now, and the row of a generation that just completed.
    pub fn report(&mut self, progress: &JobProgress, row: Option<&GenerationRow>) {
        self.progress = progress.clone();
        if let Some(row) = row {
            push_row(&mut self.history, row);
        }
    }

    /// The job ended as `end` says.
    pub fn finish(&mut self, end: End) {
        debug_assert!(end.state.is_finished(), "an end needs a finished state");
        self.state = end.state;
        self.finished_at = Some(now_rfc3339());
        if let Some(history) = end.history {
            self.history = history;
        }
        if end.state == JobState::Succeeded {
            self.progress.fraction = 1.0;
        }
        self.snapshot_id = end.snapshot_id;
        self.activated = end.activated;
        self.error = end.error;
    }
}

/// How a job ended, as its runner records it ([`JobRecord::finish`]).
#[derive(Debug, Clone, PartialEq)]
pub struct End {
    /// The final state.
    pub state: JobState,
    /// The history rows, when the evolution returned them (else the record keeps its own).
    pub history: Option<Vec<GenerationRow>>,
    /// The stored evolved snapshot.
    pub snapshot_id: Option<String>,
    /// Whether it was activated.
    pub activated: bool,
    /// Why it failed or stopped.
    pub error: Option<String>,
}

impl End {
    /// Succeeded: the evolved snapshot `snapshot_id` is stored (and activated, if `activated`).
    pub fn succeeded(history: Vec<GenerationRow>, snapshot_id: String, activated: bool) -> Self {
        Self {
            state: JobState::Succeeded,
            history: Some(history),
            snapshot_id: Some(snapshot_id),
            activated,
            error: None,
        }
    }

    /// Failed with `error`.
    pub fn failed(history: Option<Vec<GenerationRow>>, error: String) -> Self {
        Self {
            state: JobState::Failed,
            history,
            snapshot_id: None,
            activated: false,
            error: Some(error),
        }
    }

    /// Failed because the evolution panicked (the panic itself is in the log).
    pub fn panicked() -> Self {
        Self::failed(
            None,
            "internal error in the evolution; the cause is in the service log".into(),
        )
    }

    /// The evolution stopped on its cancel flag: `cancelled` when cancellation was asked for (or
    /// the flag was set while `who`, the service or the replica, was not shutting down), else
    /// `interrupted` by the shutdown.
    pub fn stopped(
        history: Vec<GenerationRow>,
        cancel_requested: bool,
        shutting_down: bool,
        who: &str,
    ) -> Self {
        let cancelled = cancel_requested || !shutting_down;
        Self {
            state: if cancelled {
                JobState::Cancelled
            } else {
                JobState::Interrupted
            },
            history: Some(history),
            snapshot_id: None,
            activated: false,
            error: (!cancelled).then(|| format!("the {who} shut down while the job ran")),
        }
    }

    /// Interrupted before it started: the service was shutting down.
    pub fn not_started() -> Self {
        Self {
            state: JobState::Interrupted,
            history: None,
            snapshot_id: None,
            activated: false,
            error: Some("the service shut down before the job started".into()),
        }
    }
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
    #[error("{action} {path}", path = path.display())]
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
    #[error("could not start job worker thread")]
    Spawn {
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_spec_without_a_seed_reads_as_seed_0_and_one_with_it_keeps_it() {
        let without = r#"{"from": "default", "generations": 1, "structure": "type2",
                          "tolerance": 0.0, "activate": false}"#;
        let spec: JobSpec = serde_json::from_str(without).expect("a spec without a seed reads");
        assert_eq!(spec.seed, 0);
        let with = without.replace("\"activate\"", "\"seed\": 3, \"activate\"");
        let spec: JobSpec = serde_json::from_str(&with).expect("a spec with a seed reads");
        assert_eq!(spec.seed, 3);
        assert_eq!(
            serde_json::to_value(&spec).unwrap()["seed"],
            3,
            "the record keeps it"
        );
    }

    #[test]
    fn a_spec_without_an_operator_reads_as_line_and_only_another_is_written() {
        let without = r#"{"from": "human-gen0", "generations": 1, "tolerance": 0.0,
                          "activate": false}"#;
        let mut spec: JobSpec = serde_json::from_str(without).expect("a spec without an operator");
        assert_eq!(spec.operator, OperatorName::Line);
        let record = serde_json::to_value(&spec).unwrap();
        assert!(
            record.get("operator").is_none(),
            "the line operator's record stays as it was: {record}"
        );
        spec.operator = OperatorName::Redundancy;
        let record = serde_json::to_value(&spec).unwrap();
        assert_eq!(record["operator"], "redundancy");
        let back: JobSpec = serde_json::from_value(record).unwrap();
        assert_eq!(back, spec);
        let unknown = without.replace("\"activate\"", "\"operator\": \"pca\", \"activate\"");
        assert!(serde_json::from_str::<JobSpec>(&unknown).is_err());
    }
}
