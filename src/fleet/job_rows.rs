//! Evolve jobs in PostgreSQL: the same [`JobRecord`] the directory store writes, in a row with its
//! owner (the replica running it) and lease.
//!
//! - [`create`] queues a job (admission: at most `capacity` jobs queued fleet-wide).
//! - [`claim`] takes the oldest queued job with `FOR UPDATE SKIP LOCKED`, so two replicas never
//!   take the same one, and sets the lease.
//! - [`renew`] is the owner's heartbeat: it extends the lease, writes progress and reads the cancel
//!   flag. It matches only while the caller still owns a running job, so a replica that lost its
//!   lease (the job was reaped) learns so and stops.
//! - [`reap`] (every replica, periodically) marks running jobs whose lease has run out
//!   `interrupted`.
//! - [`finish`] writes the end state, inside the caller's transaction (the evolved snapshot is
//!   stored in the same one).
//!
//! Every change is announced on [`JOBS_CHANNEL`] with the job's id.

use deadpool_postgres::GenericClient;
use tokio_postgres::types::Json;

use super::FleetError;
use crate::jobs::{End, JobError, JobProgress, JobRecord, JobSpec, JobState};
use crate::snapshot::GenerationRow;

/// `NOTIFY` channel of job changes (payload: the job id).
pub const JOBS_CHANNEL: &str = "evomotion_jobs";

/// Advisory lock key serialising admissions ("evojobs!" in ASCII).
const ADMISSION_LOCK: i64 = 0x6576_6f6a_6f62_7321;

/// A job as stored: the record plus who runs it.
#[derive(Debug, Clone)]
pub struct StoredJob {
    /// The record (as the HTTP API shows it).
    pub record: JobRecord,
    /// The replica that claimed it.
    pub owner: Option<String>,
}

async fn notify(c: &impl GenericClient, id: &str) -> Result<(), FleetError> {
    c.execute("SELECT pg_notify($1, $2)", &[&JOBS_CHANNEL, &id])
        .await?;
    Ok(())
}

async fn write(c: &impl GenericClient, record: &JobRecord) -> Result<(), FleetError> {
    c.execute(
        "UPDATE jobs SET state = $2, record = $3, updated_at = now() WHERE id = $1",
        &[&record.id, &record.state.as_str(), &Json(record)],
    )
    .await?;
    notify(c, &record.id).await
}

/// Queues a new job.
///
/// # Errors
/// [`FleetError::QueueFull`] when `capacity` jobs are queued already; connection/database errors.
pub async fn create(
    c: &impl GenericClient,
    spec: JobSpec,
    capacity: usize,
) -> Result<JobRecord, FleetError> {
    c.execute("SELECT pg_advisory_xact_lock($1)", &[&ADMISSION_LOCK])
        .await?;
    let queued: i64 = c
        .query_one("SELECT count(*) FROM jobs WHERE state = 'queued'", &[])
        .await?
        .get(0);
    if usize::try_from(queued).unwrap_or(usize::MAX) >= capacity {
        return Err(FleetError::QueueFull { capacity });
    }
    let record = JobRecord::queued(uuid::Uuid::new_v4().to_string(), spec);
    c.execute(
        "INSERT INTO jobs (id, state, record) VALUES ($1, $2, $3)",
        &[&record.id, &record.state.as_str(), &Json(&record)],
    )
    .await?;
    notify(c, &record.id).await?;
    Ok(record)
}

/// One job.
///
/// # Errors
/// [`JobError::NotFound`]; connection/database errors.
pub async fn get(c: &impl GenericClient, id: &str) -> Result<StoredJob, FleetError> {
    let row = c
        .query_opt("SELECT record, owner FROM jobs WHERE id = $1", &[&id])
        .await?
        .ok_or_else(|| FleetError::Job(JobError::NotFound { id: id.to_owned() }))?;
    let Json(record): Json<JobRecord> = row.get(0);
    Ok(StoredJob {
        record,
        owner: row.get(1),
    })
}

/// Every job, oldest first.
///
/// # Errors
/// Connection/database errors.
pub async fn list(c: &impl GenericClient) -> Result<Vec<JobRecord>, FleetError> {
    let rows = c.query("SELECT record FROM jobs ORDER BY seq", &[]).await?;
    Ok(rows
        .iter()
        .map(|r| r.get::<_, Json<JobRecord>>(0).0)
        .collect())
}

/// How many jobs are in each state.
///
/// # Errors
/// Connection/database errors.
pub async fn counts(c: &impl GenericClient) -> Result<Vec<(JobState, i64)>, FleetError> {
    let rows = c
        .query("SELECT state, count(*) FROM jobs GROUP BY state", &[])
        .await?;
    Ok(JobState::ALL
        .iter()
        .map(|state| {
            let n = rows
                .iter()
                .find(|r| r.get::<_, &str>(0) == state.as_str())
                .map_or(0, |r| r.get::<_, i64>(1));
            (*state, n)
        })
        .collect())
}

/// Asks a job to stop (inside the caller's transaction): a queued job is cancelled at once, a
/// running one by its owner when the heartbeat reads the flag.
///
/// # Errors
/// [`JobError::NotFound`], [`JobError::Finished`]; connection/database errors.
pub async fn cancel(c: &impl GenericClient, id: &str) -> Result<JobRecord, FleetError> {
    let row = c
        .query_opt("SELECT record FROM jobs WHERE id = $1 FOR UPDATE", &[&id])
        .await?
        .ok_or_else(|| FleetError::Job(JobError::NotFound { id: id.to_owned() }))?;
    let Json(mut record): Json<JobRecord> = row.get(0);
    if record.state.is_finished() {
        return Err(FleetError::Job(JobError::Finished {
            id: id.to_owned(),
            state: record.state,
        }));
    }
    record.request_cancel();
    write(c, &record).await?;
    Ok(record)
}

/// Claims the oldest queued job for `owner` with a lease of `lease_secs` (inside the caller's
/// transaction); `None` when nothing is queued (or every queued job is being claimed by others).
///
/// # Errors
/// Connection/database errors.
pub async fn claim(
    c: &impl GenericClient,
    owner: &str,
    lease_secs: f64,
) -> Result<Option<JobRecord>, FleetError> {
    let Some(row) = c
        .query_opt(
            "SELECT record FROM jobs WHERE state = 'queued' ORDER BY seq
             LIMIT 1 FOR UPDATE SKIP LOCKED",
            &[],
        )
        .await?
    else {
        return Ok(None);
    };
    let Json(mut record): Json<JobRecord> = row.get(0);
    record.start();
    c.execute(
        "UPDATE jobs SET state = $2, record = $3, owner = $4,
                         lease_until = now() + make_interval(secs => $5), updated_at = now()
         WHERE id = $1",
        &[
            &record.id,
            &record.state.as_str(),
            &Json(&record),
            &owner,
            &lease_secs,
        ],
    )
    .await?;
    notify(c, &record.id).await?;
    Ok(Some(record))
}

/// What the owner reports with each heartbeat.
#[derive(Debug, Clone, Default)]
pub struct Beat {
    /// Progress now.
    pub progress: JobProgress,
    /// History rows so far.
    pub history: Vec<GenerationRow>,
}

impl Beat {
    /// Progress now, and the row of a generation that just completed (as
    /// [`JobRecord::report`] takes them).
    pub fn report(&mut self, progress: &JobProgress, row: Option<&GenerationRow>) {
        self.progress = progress.clone();
        if let Some(row) = row {
            crate::jobs::push_row(&mut self.history, row);
        }
    }
}

/// The record of job `id` while `owner` holds it running, locked for this transaction; `None`
/// once it does not (reaped, or finished elsewhere).
async fn owned(
    c: &impl GenericClient,
    id: &str,
    owner: &str,
) -> Result<Option<JobRecord>, FleetError> {
    let row = c
        .query_opt(
            "SELECT record FROM jobs WHERE id = $1 AND owner = $2 AND state = 'running'
             FOR UPDATE",
            &[&id, &owner],
        )
        .await?;
    Ok(row.map(|row| row.get::<_, Json<JobRecord>>(0).0))
}

/// The owner's heartbeat: extends the lease by `lease_secs` and writes progress. Returns
/// `Some(cancel_requested)` while `owner` still holds the running job, `None` once it does not
/// (reaped, or finished elsewhere).
///
/// # Errors
/// Connection/database errors.
pub async fn renew(
    c: &impl GenericClient,
    id: &str,
    owner: &str,
    lease_secs: f64,
    beat: Option<&Beat>,
) -> Result<Option<bool>, FleetError> {
    let Some(mut record) = owned(c, id, owner).await? else {
        return Ok(None);
    };
    let changed =
        beat.is_some_and(|b| b.progress != record.progress || b.history != record.history);
    if let Some(beat) = beat {
        record.progress = beat.progress.clone();
        record.history = beat.history.clone();
    }
    c.execute(
        "UPDATE jobs SET record = $2, lease_until = now() + make_interval(secs => $3),
                         updated_at = now()
         WHERE id = $1",
        &[&id, &Json(&record), &lease_secs],
    )
    .await?;
    if changed {
        notify(c, id).await?;
    }
    Ok(Some(record.cancel_requested))
}

/// Marks every running job whose lease ran out `interrupted`; returns their ids.
///
/// # Errors
/// Connection/database errors.
pub async fn reap(c: &impl GenericClient) -> Result<Vec<String>, FleetError> {
    let rows = c
        .query(
            "SELECT record, owner FROM jobs WHERE state = 'running' AND lease_until < now()
             FOR UPDATE SKIP LOCKED",
            &[],
        )
        .await?;
    let mut reaped = Vec::new();
    for row in rows {
        let Json(mut record): Json<JobRecord> = row.get(0);
        let owner: Option<String> = row.get(1);
        record.interrupt(Some(format!(
            "the replica running it ({}) stopped renewing its lease",
            owner.as_deref().unwrap_or("unknown")
        )));
        write(c, &record).await?;
        reaped.push(record.id);
    }
    Ok(reaped)
}

/// Records the end of a job `owner` runs (inside the caller's transaction). Returns `false`, and
/// changes nothing, if `owner` no longer holds it running (it was reaped meanwhile).
///
/// # Errors
/// Connection/database errors.
pub async fn finish(
    c: &impl GenericClient,
    id: &str,
    owner: &str,
    end: End,
) -> Result<bool, FleetError> {
    let Some(mut record) = owned(c, id, owner).await? else {
        return Ok(false);
    };
    record.finish(end);
    c.execute(
        "UPDATE jobs SET state = $2, record = $3, lease_until = NULL, updated_at = now()
         WHERE id = $1",
        &[&id, &record.state.as_str(), &Json(&record)],
    )
    .await?;
    notify(c, id).await?;
    Ok(true)
}
