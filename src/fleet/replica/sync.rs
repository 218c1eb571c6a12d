//! The serving copy kept in step with the store: the sync, the `LISTEN` connection that wakes it,
//! its re-check, and the health probe.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use tokio_postgres::{AsyncMessage, NoTls};

use super::{Fleet, RECHECK};
use crate::fleet::FleetError;
use crate::fleet::job_rows::JOBS_CHANNEL;
use crate::fleet::snapshot_rows::{self, ACTIVE_CHANNEL, SNAPSHOTS_CHANNEL};
use crate::snapshot::Snapshot;

impl Fleet {
    /// Brings the serving copy in step with the store: loads (and verifies) snapshots it lacks,
    /// then applies the last activation if it is newer than the one applied.
    ///
    /// # Errors
    /// The database unreachable or failing.
    pub async fn sync(&self) -> Result<(), FleetError> {
        let mut applied = self.applied.lock().await;
        let client = self.client().await?;
        let ids = snapshot_rows::ids(&client).await?;
        let active = snapshot_rows::active(&client).await?;
        for (id, checksum) in ids {
            if self
                .serving
                .get(&id)
                .is_some_and(|e| e.snapshot.checksum() == checksum)
            {
                continue;
            }
            let bytes = snapshot_rows::content(&client, &id).await?;
            let verified = tokio::task::spawn_blocking(move || {
                let size = bytes.len() as u64;
                Snapshot::from_json_bytes(&bytes).map(|s| (s, size))
            })
            .await
            .map_err(|e| FleetError::Database(format!("verifying {id}: {e}")))?;
            match verified {
                Ok((snapshot, size)) => {
                    self.serving.cache(Arc::new(snapshot), size);
                }
                Err(e) => tracing::error!(
                    snapshot = %id,
                    error = %crate::telemetry::error_chain(&e),
                    "a stored snapshot does not verify; it is not served"
                ),
            }
        }
        if let Some(activation) = active
            && activation.seq > *applied
        {
            match self.serving.get(&activation.snapshot_id) {
                Some(entry) => {
                    let changed = self.serving.active_id().as_deref()
                        != Some(activation.snapshot_id.as_str());
                    self.serving.swap_active(entry.snapshot);
                    *applied = activation.seq;
                    if changed {
                        tracing::info!(
                            snapshot = %activation.snapshot_id,
                            seq = activation.seq,
                            "snapshot activated (fleet)"
                        );
                    }
                }
                None => tracing::error!(
                    snapshot = %activation.snapshot_id,
                    "the activated snapshot is not servable here; keeping the current one"
                ),
            }
        }
        Ok(())
    }

    /// `LISTEN` on a dedicated connection, reconnecting after a loss; each notification wakes the
    /// sync or the job loop.
    pub(super) async fn listen(self: Arc<Self>) {
        let Ok(config) = crate::fleet::pg_config(&self.options.url) else {
            return;
        };
        while !self.shutdown.is_cancelled() {
            if let Ok((client, mut connection)) = config.connect(NoTls).await {
                let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<String>();
                let driver = tokio::spawn(async move {
                    loop {
                        match std::future::poll_fn(|cx| connection.poll_message(cx)).await {
                            Some(Ok(AsyncMessage::Notification(n))) => {
                                if tx.send(n.channel().to_owned()).is_err() {
                                    return;
                                }
                            }
                            Some(Ok(_)) => {}
                            Some(Err(_)) | None => return,
                        }
                    }
                });
                let listening = client
                    .batch_execute(&format!(
                        "LISTEN {ACTIVE_CHANNEL}; LISTEN {SNAPSHOTS_CHANNEL}; LISTEN {JOBS_CHANNEL}"
                    ))
                    .await;
                if listening.is_ok() {
                    // catch up with what happened while not listening
                    self.wake_sync.notify_one();
                    self.wake_jobs.notify_one();
                    loop {
                        tokio::select! {
                            channel = rx.recv() => match channel.as_deref() {
                                Some(JOBS_CHANNEL) => {
                                    self.job_changes.send_modify(|n| *n += 1);
                                    self.wake_jobs.notify_one();
                                }
                                Some(_) => self.wake_sync.notify_one(),
                                None => break,
                            },
                            () = self.shutdown.cancelled() => break,
                        }
                    }
                }
                driver.abort();
            }
            tokio::select! {
                () = tokio::time::sleep(RECHECK) => {}
                () = self.shutdown.cancelled() => return,
            }
        }
    }

    pub(super) async fn sync_loop(self: Arc<Self>) {
        loop {
            tokio::select! {
                () = self.wake_sync.notified() => {}
                () = tokio::time::sleep(RECHECK) => {}
                () = self.shutdown.cancelled() => return,
            }
            if let Err(e) = self.sync().await {
                tracing::debug!(error = %crate::telemetry::error_chain(&e), "fleet sync failed; retrying");
            }
        }
    }

    pub(super) async fn health_loop(self: Arc<Self>) {
        loop {
            let probe = tokio::time::timeout(Duration::from_millis(1500), async {
                let client = self.pool.get().await.map_err(FleetError::from)?;
                client.execute("SELECT 1", &[]).await?;
                Ok::<(), FleetError>(())
            })
            .await;
            let up = matches!(probe, Ok(Ok(())));
            let was = self.healthy.swap(up, Ordering::SeqCst);
            if up != was {
                if up {
                    tracing::info!("the PostgreSQL store answers again");
                    self.wake_sync.notify_one();
                    self.wake_jobs.notify_one();
                } else {
                    tracing::warn!("the PostgreSQL store is unreachable: serving from memory");
                }
            }
            tokio::select! {
                () = tokio::time::sleep(RECHECK) => {}
                () = self.shutdown.cancelled() => return,
            }
        }
    }
}
