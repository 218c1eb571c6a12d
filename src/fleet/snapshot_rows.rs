//! Snapshots and activations in PostgreSQL.
//!
//! A snapshot row holds the file bytes exactly as verified (a pull gives back what was pushed) and
//! the listing fields. The id is the primary key, so ids are unique across the fleet: the same id
//! and checksum again is "unchanged", the same id with other content a conflict. Activations are an
//! append-only log; the active snapshot is the last one. Every insert and activation is announced
//! on [`SNAPSHOTS_CHANNEL`] / [`ACTIVE_CHANNEL`] (delivered when the transaction commits).

use deadpool_postgres::GenericClient;

use super::FleetError;
use crate::snapshot::Snapshot;
use crate::snapshot::store::{ActivationRecord, Inserted, StoreError};

/// `NOTIFY` channel of activations (payload: the activation's sequence number).
pub const ACTIVE_CHANNEL: &str = "evomotion_active";
/// `NOTIFY` channel of stored snapshots (payload: the id).
pub const SNAPSHOTS_CHANNEL: &str = "evomotion_snapshots";

/// The active pointer: the last activation.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Activation {
    /// Position in the activation log (increases with every activation).
    pub seq: i64,
    /// The snapshot activated.
    pub snapshot_id: String,
}

/// Stores a verified snapshot with its file bytes (`bytes` must be what `snapshot` was read from,
/// or its canonical encoding).
///
/// # Errors
/// [`StoreError::Conflict`] for an id that holds other content; connection/database errors.
pub async fn insert(
    c: &impl GenericClient,
    snapshot: &Snapshot,
    bytes: &[u8],
    by: &str,
) -> Result<Inserted, FleetError> {
    let primitives = i32::try_from(snapshot.database().primitives().len()).unwrap_or(i32::MAX);
    let size = i64::try_from(bytes.len()).unwrap_or(i64::MAX);
    let written = c
        .execute(
            "INSERT INTO snapshots (id, checksum, created_at, parent_id, description, structure,
                                    primitives, size_bytes, content, stored_by)
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10)
             ON CONFLICT (id) DO NOTHING",
            &[
                &snapshot.id(),
                &snapshot.checksum(),
                &snapshot.created_at(),
                &snapshot.parent_id(),
                &snapshot.description(),
                &snapshot.database().spec().to_string(),
                &primitives,
                &size,
                &bytes,
                &by,
            ],
        )
        .await?;
    if written == 1 {
        c.execute(
            "SELECT pg_notify($1, $2)",
            &[&SNAPSHOTS_CHANNEL, &snapshot.id()],
        )
        .await?;
        return Ok(Inserted::Created);
    }
    let existing: String = c
        .query_one(
            "SELECT checksum FROM snapshots WHERE id = $1",
            &[&snapshot.id()],
        )
        .await?
        .get(0);
    if existing == snapshot.checksum() {
        Ok(Inserted::Unchanged)
    } else {
        Err(FleetError::Store(StoreError::Conflict {
            id: snapshot.id().to_string(),
            existing,
            incoming: snapshot.checksum().to_string(),
        }))
    }
}

/// Appends an activation of `id` to the log and announces it.
///
/// # Errors
/// [`StoreError::NotFound`] if no such snapshot is stored; connection/database errors.
pub async fn activate(c: &impl GenericClient, id: &str, by: &str) -> Result<i64, FleetError> {
    let row = c
        .query_opt(
            "INSERT INTO activations (snapshot_id, activated_by)
             SELECT id, $2 FROM snapshots WHERE id = $1
             RETURNING seq",
            &[&id, &by],
        )
        .await?
        .ok_or_else(|| FleetError::not_found(id))?;
    let seq: i64 = row.get(0);
    c.execute(
        "SELECT pg_notify($1, $2)",
        &[&ACTIVE_CHANNEL, &seq.to_string()],
    )
    .await?;
    Ok(seq)
}

/// The last activation, if any.
///
/// # Errors
/// Connection/database errors.
pub async fn active(c: &impl GenericClient) -> Result<Option<Activation>, FleetError> {
    let row = c
        .query_opt(
            "SELECT seq, snapshot_id FROM activations ORDER BY seq DESC LIMIT 1",
            &[],
        )
        .await?;
    Ok(row.map(|r| Activation {
        seq: r.get(0),
        snapshot_id: r.get(1),
    }))
}

/// The activation log, oldest first (at most the last `limit` entries).
///
/// # Errors
/// Connection/database errors.
pub async fn history(c: &impl GenericClient, limit: i64) -> Result<Vec<Activation>, FleetError> {
    let rows = c
        .query(
            "SELECT seq, snapshot_id FROM
                 (SELECT seq, snapshot_id FROM activations ORDER BY seq DESC LIMIT $1) last
             ORDER BY seq",
            &[&limit],
        )
        .await?;
    Ok(rows
        .iter()
        .map(|r| Activation {
            seq: r.get(0),
            snapshot_id: r.get(1),
        })
        .collect())
}

/// The activation log newest first, at most `limit` entries, with each snapshot's checksum (rows
/// of `snapshots` never change, so it is the one activated) and who activated it.
///
/// # Errors
/// Connection/database errors.
pub async fn activation_log(
    c: &impl GenericClient,
    limit: i64,
) -> Result<Vec<ActivationRecord>, FleetError> {
    let rows = c
        .query(
            "SELECT a.seq, a.snapshot_id, s.checksum,
                    to_char(a.activated_at AT TIME ZONE 'UTC',
                            'YYYY-MM-DD\"T\"HH24:MI:SS.MS\"Z\"'),
                    a.activated_by
             FROM activations a LEFT JOIN snapshots s ON s.id = a.snapshot_id
             ORDER BY a.seq DESC LIMIT $1",
            &[&limit],
        )
        .await?;
    Ok(rows
        .iter()
        .map(|r| ActivationRecord {
            seq: r.get(0),
            snapshot_id: r.get(1),
            checksum: r.get(2),
            activated_at: r.get(3),
            activated_by: Some(r.get(4)),
        })
        .collect())
}

/// Every stored snapshot's id and checksum, by id.
///
/// # Errors
/// Connection/database errors.
pub async fn ids(c: &impl GenericClient) -> Result<Vec<(String, String)>, FleetError> {
    let rows = c
        .query("SELECT id, checksum FROM snapshots ORDER BY id", &[])
        .await?;
    Ok(rows.iter().map(|r| (r.get(0), r.get(1))).collect())
}

/// The stored file bytes of `id`.
///
/// # Errors
/// [`StoreError::NotFound`]; connection/database errors.
pub async fn content(c: &impl GenericClient, id: &str) -> Result<Vec<u8>, FleetError> {
    c.query_opt("SELECT content FROM snapshots WHERE id = $1", &[&id])
        .await?
        .map(|r| r.get(0))
        .ok_or_else(|| FleetError::not_found(id))
}
