//! Embedded, versioned migrations of the fleet schema.
//!
//! The SQL files under `src/fleet/migrations/` are compiled in; `evomotion_schema` records which
//! versions are applied. [`migrate`] takes a transaction-scoped advisory lock first, so replicas
//! that start at the same moment apply each migration once, and applies what is missing in one
//! transaction (all or nothing). A database at a newer version than this binary is refused.
//!
//! Why not refinery: its current release needs Rust 1.92 (this crate declares 1.89) and it takes no
//! lock against concurrent runners; the runner below is those two properties and nothing more.

use super::FleetError;

/// Every migration, in order: (version, what it adds, SQL).
pub const MIGRATIONS: &[(i32, &str, &str)] = &[(
    1,
    "snapshots, activations, jobs",
    include_str!("migrations/0001_init.sql"),
)];

/// Advisory lock key held while migrating ("evomotio" in ASCII).
const MIGRATION_LOCK: i64 = 0x6576_6f6d_6f74_696f;

/// The newest schema version this binary knows.
pub fn latest() -> i32 {
    MIGRATIONS.last().map_or(0, |m| m.0)
}

/// Brings the schema to [`latest`]; returns the version found before.
///
/// # Errors
/// [`FleetError::SchemaTooNew`]; [`FleetError::Unavailable`] / [`FleetError::Database`].
pub async fn migrate(client: &mut tokio_postgres::Client) -> Result<i32, FleetError> {
    let tx = client.transaction().await?;
    tx.execute("SELECT pg_advisory_xact_lock($1)", &[&MIGRATION_LOCK])
        .await?;
    tx.batch_execute(
        "CREATE TABLE IF NOT EXISTS evomotion_schema (
             version    integer PRIMARY KEY,
             name       text NOT NULL,
             applied_at timestamptz NOT NULL DEFAULT now()
         )",
    )
    .await?;
    let found: i32 = tx
        .query_one(
            "SELECT COALESCE(MAX(version), 0) FROM evomotion_schema",
            &[],
        )
        .await?
        .get(0);
    if found > latest() {
        return Err(FleetError::SchemaTooNew {
            found,
            known: latest(),
        });
    }
    for (version, name, sql) in MIGRATIONS.iter().filter(|m| m.0 > found) {
        tx.batch_execute(sql).await?;
        tx.execute(
            "INSERT INTO evomotion_schema (version, name) VALUES ($1, $2)",
            &[version, name],
        )
        .await?;
        tracing::info!(version, name, "store schema migrated");
    }
    tx.commit().await?;
    Ok(found)
}
