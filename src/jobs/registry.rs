//! The job registry: every job's record, its cancel flag and a change signal, persisted per job.

use std::collections::HashMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};

use tokio::sync::watch;

use super::{End, JobError, JobProgress, JobRecord, JobSpec, JobState};
use crate::snapshot::{GenerationRow, write_atomic};

struct Slot {
    record: JobRecord,
    /// Order of admission (records loaded at start come first, by creation time).
    seq: u64,
    cancel: Arc<AtomicBool>,
    changed: watch::Sender<u64>,
    /// Version of the record last changed in memory.
    version: u64,
    /// Version last written to disk; writes of older versions are skipped.
    written: Arc<Mutex<u64>>,
}

struct Inner {
    slots: HashMap<String, Slot>,
    next_seq: u64,
}

/// Every job of this service (see the module docs of [`crate::jobs`]).
pub struct JobRegistry {
    dir: PathBuf,
    inner: Mutex<Inner>,
    /// Why the record directory could not be made (a read-only snapshot directory): no job can be
    /// admitted, since its record could not be written.
    unwritable: Option<i32>,
}

impl std::fmt::Debug for JobRegistry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("JobRegistry")
            .field("dir", &self.dir)
            .finish_non_exhaustive()
    }
}

/// A record file that could not be read at start, and why.
#[derive(Debug)]
pub struct SkippedRecord {
    /// The file.
    pub path: PathBuf,
    /// The problem.
    pub problem: String,
}

impl JobRegistry {
    /// Opens (creating it if needed) the record directory and loads every `*.json` record; records
    /// found `queued` or `running` become `interrupted` (and are rewritten so).
    ///
    /// # Errors
    /// [`JobError::Io`] if the directory cannot be created or listed.
    pub fn open(dir: impl Into<PathBuf>) -> Result<(Self, Vec<SkippedRecord>), JobError> {
        let dir = dir.into();
        let mut unwritable = None;
        if !dir.is_dir()
            && let Err(source) = fs::create_dir_all(&dir)
        {
            if !crate::snapshot::store::read_only(&source) {
                return Err(JobError::Io {
                    action: "creating",
                    path: dir.clone(),
                    source,
                });
            }
            tracing::warn!(dir = %dir.display(), error = %source, "job record directory cannot be made: evolve jobs are refused");
            unwritable = source.raw_os_error();
        }
        let listing: Vec<_> = if unwritable.is_some() {
            Vec::new()
        } else {
            fs::read_dir(&dir)
                .map_err(|source| JobError::Io {
                    action: "listing",
                    path: dir.clone(),
                    source,
                })?
                .collect()
        };
        let mut skipped = Vec::new();
        let mut records = Vec::new();
        for path in listing.into_iter().filter_map(Result::ok).map(|e| e.path()) {
            if !(path.is_file() && path.extension().is_some_and(|e| e == "json")) {
                continue;
            }
            let parsed = fs::read(&path)
                .map_err(|e| e.to_string())
                .and_then(|b| serde_json::from_slice::<JobRecord>(&b).map_err(|e| e.to_string()));
            match parsed {
                Ok(record) if path.file_stem().is_some_and(|s| *s == *record.id) => {
                    records.push(record);
                }
                Ok(record) => skipped.push(SkippedRecord {
                    path,
                    problem: format!("holds job `{}`, not the one its name says", record.id),
                }),
                Err(problem) => skipped.push(SkippedRecord { path, problem }),
            }
        }
        records.sort_by(|a, b| (&a.created_at, &a.id).cmp(&(&b.created_at, &b.id)));
        let registry = Self {
            dir,
            inner: Mutex::new(Inner {
                slots: HashMap::new(),
                next_seq: 0,
            }),
            unwritable,
        };
        let mut to_rewrite = Vec::new();
        {
            let mut inner = registry.lock();
            for mut record in records {
                if !record.state.is_finished() {
                    record.interrupt(None);
                    to_rewrite.push(record.id.clone());
                }
                let seq = inner.next_seq;
                inner.next_seq += 1;
                inner.slots.insert(record.id.clone(), slot(record, seq));
            }
        }
        for id in to_rewrite {
            if let Err(e) = registry.persist(&id) {
                tracing::error!(job = id, error = %crate::telemetry::error_chain(&e), "could not rewrite job record as interrupted");
            }
        }
        Ok((registry, skipped))
    }

    /// The record directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Registers a new queued job and writes its record; the job exists only once its record is
    /// on disk.
    ///
    /// # Errors
    /// [`JobError::Io`] when the record cannot be written (the job is then not registered).
    pub fn create(&self, id: String, request: JobSpec) -> Result<JobRecord, JobError> {
        if let Some(code) = self.unwritable {
            return Err(JobError::Io {
                action: "creating",
                path: self.dir.clone(),
                source: std::io::Error::from_raw_os_error(code),
            });
        }
        let record = JobRecord::queued(id.clone(), request);
        {
            let mut inner = self.lock();
            let seq = inner.next_seq;
            inner.next_seq += 1;
            inner.slots.insert(id.clone(), slot(record.clone(), seq));
        }
        if let Err(e) = self.persist(&id) {
            self.lock().slots.remove(&id);
            return Err(e);
        }
        Ok(record)
    }

    /// A job's record.
    pub fn get(&self, id: &str) -> Option<JobRecord> {
        self.lock().slots.get(id).map(|s| s.record.clone())
    }

    /// Every job, oldest first.
    pub fn list(&self) -> Vec<JobRecord> {
        let inner = self.lock();
        let mut slots: Vec<&Slot> = inner.slots.values().collect();
        slots.sort_by_key(|s| s.seq);
        slots.into_iter().map(|s| s.record.clone()).collect()
    }

    /// How many jobs are in each state.
    pub fn counts(&self) -> [(JobState, usize); 6] {
        let inner = self.lock();
        JobState::ALL.map(|state| {
            (
                state,
                inner
                    .slots
                    .values()
                    .filter(|s| s.record.state == state)
                    .count(),
            )
        })
    }

    /// A receiver that changes whenever the job's record does.
    pub fn subscribe(&self, id: &str) -> Option<watch::Receiver<u64>> {
        self.lock().slots.get(id).map(|s| s.changed.subscribe())
    }

    /// The job's cancel flag (what the evolution polls).
    pub fn cancel_flag(&self, id: &str) -> Option<Arc<AtomicBool>> {
        self.lock().slots.get(id).map(|s| Arc::clone(&s.cancel))
    }

    /// Asks a queued or running job to stop: a queued job is cancelled at once, a running one
    /// when the evolution next checks its flag. Returns the record and whether the job was
    /// cancelled while queued (so no worker will run it).
    ///
    /// # Errors
    /// [`JobError::NotFound`]; [`JobError::Finished`] for a job that has finished.
    pub fn cancel(&self, id: &str) -> Result<(JobRecord, bool), JobError> {
        let state = self
            .get(id)
            .ok_or_else(|| JobError::NotFound { id: id.into() })?
            .state;
        if state.is_finished() {
            return Err(JobError::Finished {
                id: id.into(),
                state,
            });
        }
        let mut was_queued = false;
        let record = self.update(id, |r| was_queued = r.request_cancel());
        if let Some(flag) = self.cancel_flag(id) {
            flag.store(true, Ordering::SeqCst);
        }
        record
            .map(|r| (r, was_queued))
            .ok_or_else(|| JobError::NotFound { id: id.into() })
    }

    /// Records that a worker took the job. Returns `false` (and changes nothing) if the job is no
    /// longer queued (it was cancelled while waiting).
    pub fn start(&self, id: &str) -> bool {
        let mut started = false;
        self.update(id, |r| started = r.start());
        started
    }

    /// Records progress; writes the record when a generation completed (`row` is set).
    pub fn progress(&self, id: &str, progress: &JobProgress, row: Option<&GenerationRow>) {
        let apply = |r: &mut JobRecord| r.report(progress, row);
        if row.is_some() {
            self.update(id, apply);
        } else {
            self.update_in_memory(id, apply);
        }
    }

    /// Moves the job to its end ([`JobRecord::finish`]) and writes the record.
    pub fn finish(&self, id: &str, end: End) -> Option<JobRecord> {
        self.update(id, |r| r.finish(end))
    }

    /// Changes a record, signals watchers and writes the record to disk.
    fn update(&self, id: &str, change: impl FnOnce(&mut JobRecord)) -> Option<JobRecord> {
        let record = self.update_in_memory(id, change)?;
        if let Err(e) = self.persist(id) {
            tracing::error!(job = id, error = %crate::telemetry::error_chain(&e), "could not write job record");
        }
        Some(record)
    }

    fn update_in_memory(&self, id: &str, change: impl FnOnce(&mut JobRecord)) -> Option<JobRecord> {
        let mut inner = self.lock();
        let slot = inner.slots.get_mut(id)?;
        change(&mut slot.record);
        slot.version += 1;
        slot.changed.send_replace(slot.version);
        Some(slot.record.clone())
    }

    /// Writes the job's current record atomically; an older version never overwrites a newer one.
    /// The callers of a running job log a failed write and go on (only its record on disk is
    /// stale); [`JobRegistry::create`] refuses the job instead.
    fn persist(&self, id: &str) -> Result<(), JobError> {
        let (version, bytes, written) = {
            let inner = self.lock();
            let Some(slot) = inner.slots.get(id) else {
                return Ok(());
            };
            let bytes = serde_json::to_vec_pretty(&slot.record).map_err(|e| JobError::Io {
                action: "encoding",
                path: self.dir.join(format!("{id}.json")),
                source: std::io::Error::other(e),
            })?;
            (slot.version, bytes, Arc::clone(&slot.written))
        };
        let mut last = written.lock().unwrap_or_else(|e| e.into_inner());
        if *last > version {
            return Ok(());
        }
        let path = self.dir.join(format!("{id}.json"));
        match write_atomic(&path, &bytes) {
            Ok(()) => {
                *last = version;
                Ok(())
            }
            Err(crate::snapshot::SnapshotError::Io {
                action,
                path,
                source,
            }) => Err(JobError::Io {
                action,
                path,
                source,
            }),
            Err(other) => Err(JobError::Io {
                action: "writing",
                path,
                source: std::io::Error::other(other.to_string()),
            }),
        }
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }
}

fn slot(record: JobRecord, seq: u64) -> Slot {
    let (changed, _) = watch::channel(0);
    Slot {
        record,
        seq,
        cancel: Arc::new(AtomicBool::new(false)),
        changed,
        version: 0,
        written: Arc::new(Mutex::new(0)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> JobSpec {
        JobSpec {
            from: "default".into(),
            generations: 2,
            structure: None,
            seed: 7,
            tolerance: 0.0,
            max_path_deviation_mm: Some(10.0),
            operator: crate::evolve::OperatorName::Line,
            hand_blend: None,
            activate: false,
        }
    }

    fn row(generation: u32) -> GenerationRow {
        GenerationRow {
            generation,
            total_cost: 10.0 - f64::from(generation),
            mean_cost: 1.0,
            survivors: 3,
            human_drift: 0.01 * f64::from(generation),
            mean_path_deviation_mm: None,
        }
    }

    #[test]
    fn records_survive_reopening_and_unfinished_ones_become_interrupted() {
        let dir = tempfile::tempdir().unwrap();
        {
            let (jobs, skipped) = JobRegistry::open(dir.path()).unwrap();
            assert!(skipped.is_empty());
            jobs.create("a".into(), spec()).unwrap();
            jobs.create("b".into(), spec()).unwrap();
            jobs.create("c".into(), spec()).unwrap();
            assert!(jobs.start("a"));
            jobs.progress("a", &JobProgress::new(0, 2, 4, 4), Some(&row(0)));
            jobs.progress("a", &JobProgress::new(1, 2, 2, 4), None);
            jobs.progress("a", &JobProgress::new(1, 2, 4, 4), Some(&row(1)));
            assert!(jobs.start("b"));
            jobs.finish(
                "b",
                End {
                    state: JobState::Succeeded,
                    history: None,
                    snapshot_id: Some("s1".into()),
                    activated: true,
                    error: None,
                },
            );
            assert!(jobs.cancel("c").unwrap().1, "c was queued");
        }
        std::fs::write(dir.path().join("junk.json"), b"{not json").unwrap();
        let (jobs, skipped) = JobRegistry::open(dir.path()).unwrap();
        assert_eq!(skipped.len(), 1, "the junk file is reported");
        let a = jobs.get("a").unwrap();
        assert_eq!(a.state, JobState::Interrupted);
        assert_eq!(a.history, vec![row(0), row(1)]);
        assert!(a.finished_at.is_some());
        let b = jobs.get("b").unwrap();
        assert_eq!(b.state, JobState::Succeeded);
        assert_eq!(b.snapshot_id.as_deref(), Some("s1"));
        assert_eq!(jobs.get("c").unwrap().state, JobState::Cancelled);
        // the rewrite is on disk too
        let (again, _) = JobRegistry::open(dir.path()).unwrap();
        assert_eq!(again.get("a").unwrap().state, JobState::Interrupted);
        assert_eq!(again.list().len(), 3);
    }

    #[test]
    fn cancel_refuses_finished_and_unknown_jobs() {
        let dir = tempfile::tempdir().unwrap();
        let (jobs, _) = JobRegistry::open(dir.path()).unwrap();
        jobs.create("a".into(), spec()).unwrap();
        assert!(jobs.start("a"));
        let flag = jobs.cancel_flag("a").unwrap();
        let (r, was_queued) = jobs.cancel("a").unwrap();
        assert!(r.cancel_requested);
        assert!(!was_queued);
        assert_eq!(
            r.state,
            JobState::Running,
            "a running job stops when the evolution sees the flag"
        );
        assert!(flag.load(Ordering::SeqCst));
        jobs.finish(
            "a",
            End {
                state: JobState::Cancelled,
                history: None,
                snapshot_id: None,
                activated: false,
                error: None,
            },
        );
        assert!(matches!(
            jobs.cancel("a"),
            Err(JobError::Finished {
                state: JobState::Cancelled,
                ..
            })
        ));
        assert!(matches!(jobs.cancel("zz"), Err(JobError::NotFound { .. })));
        assert!(!jobs.start("a"), "a finished job is not started");
    }

    #[test]
    fn progress_fraction_counts_generations_and_offspring() {
        let dir = tempfile::tempdir().unwrap();
        let (jobs, _) = JobRegistry::open(dir.path()).unwrap();
        jobs.create("a".into(), spec()).unwrap();
        let mut rx = jobs.subscribe("a").unwrap();
        jobs.progress("a", &JobProgress::new(2, 2, 2, 4), None);
        assert!(rx.has_changed().unwrap());
        rx.mark_unchanged();
        let p = jobs.get("a").unwrap().progress;
        assert!((p.fraction - 0.75).abs() < 1e-12, "{p:?}");
        assert_eq!(
            jobs.counts()
                .iter()
                .find(|(s, _)| *s == JobState::Queued)
                .unwrap()
                .1,
            1
        );
    }
}
