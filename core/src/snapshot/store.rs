//! The snapshot store: a directory of verified snapshot files and the one snapshot that is active.
//!
//! - [`SnapshotStore::open`] loads every `*.json` in the directory that verifies and reports the
//!   others (the caller logs them); nothing is ever served from a file that failed verification.
//! - Inserting (an upload or an evolved result) verifies first, then writes `<id>.json` atomically,
//!   then makes it visible; an id that exists with different content is a conflict.
//! - Activation is one atomic pointer swap ([`ArcSwapOption::store`]); a reader takes
//!   [`SnapshotStore::active`] once and keeps that `Arc` to the end of its request, so every answer
//!   comes wholly from one snapshot. The active id is remembered in the small file
//!   [`ACTIVE_FILE`] (written atomically), so a restart comes back on the same snapshot.
//! - Every activation is also appended to the history [`HISTORY_FILE`] (one JSON line each, the
//!   last [`HISTORY_KEPT`] kept; the whole file rewritten atomically, so it is never torn), which
//!   `GET /snapshots/active/history` shows newest first.
//!
//! The store does blocking file I/O and CPU-bound verification: call it off async executors.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, RwLock};

use arc_swap::ArcSwapOption;

use super::{Snapshot, SnapshotError, write_atomic};

/// Lock file in the snapshot directory, held (`flock`, exclusive) for the life of the process
/// that serves the directory; it holds that process's pid.
pub const LOCK_FILE: &str = ".evomotion.lock";

/// File in the snapshot directory that remembers the active snapshot's id.
pub const ACTIVE_FILE: &str = "active-snapshot";

/// The id activated at start when none is given or remembered.
pub const DEFAULT_ID: &str = "default";

/// File in the snapshot directory that keeps the activation history: one JSON line per
/// activation ([`ActivationRecord`]), oldest first.
pub const HISTORY_FILE: &str = "activation-history.jsonl";

/// Activations the directory store's history keeps (the oldest beyond are dropped).
pub const HISTORY_KEPT: usize = 1000;

/// Who activated, on the directory store: the start-up (`--snapshot`, the remembered id or
/// `default`, when that changed the remembered pointer).
pub const BY_START: &str = "start";

/// Who activated, on the directory store: `POST /snapshots/{id}/activate`.
pub const BY_HTTP: &str = "http";

/// One activation of the active pointer's history.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ActivationRecord {
    /// Position in the history (increases with every activation).
    pub seq: i64,
    /// The snapshot activated.
    pub snapshot_id: String,
    /// Its checksum (`None` where the store no longer knows it).
    pub checksum: Option<String>,
    /// When, RFC 3339 UTC.
    pub activated_at: String,
    /// Who: a replica's name on PostgreSQL; [`BY_START`], [`BY_HTTP`] or `job <id>` on the
    /// directory store.
    pub activated_by: Option<String>,
}

/// The `*.json` files of `dir`, in file name order: the snapshots a directory holds.
///
/// # Errors
/// The directory cannot be listed.
pub fn json_files(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut paths: Vec<PathBuf> = fs::read_dir(dir)?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.is_file() && p.extension().is_some_and(|e| e == "json"))
        .collect();
    paths.sort();
    Ok(paths)
}

/// What the store refuses or fails at.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// No snapshot with this id is in the store.
    #[error("no snapshot with id `{id}` in the store; GET /snapshots lists the ids")]
    NotFound {
        /// The id asked for.
        id: String,
    },
    /// A different snapshot with this id is in the store already.
    #[error(
        "a different snapshot with id `{id}` exists already (checksum {existing}, this one \
         {incoming}); give the new one another id"
    )]
    Conflict {
        /// The id.
        id: String,
        /// Checksum of the stored snapshot.
        existing: String,
        /// Checksum of the refused one.
        incoming: String,
    },
    /// The file the snapshot would be written to holds something else (a file that did not verify
    /// or that carries another id).
    #[error("{path} exists and is not snapshot `{id}`; move it away first", path = path.display())]
    PathTaken {
        /// The id.
        id: String,
        /// The occupied file.
        path: PathBuf,
    },
    /// The snapshot is refused (verification) or could not be read or written.
    #[error(transparent)]
    Snapshot(#[from] SnapshotError),
    /// A start snapshot named by a path ([`looks_like_path`]) that is no file, and no stored id.
    #[error(
        "the snapshot file {path} does not exist, and no stored snapshot has this id",
        path = path.display()
    )]
    NoSuchFile {
        /// The path asked for.
        path: PathBuf,
    },
    /// A start snapshot file could not be imported (it does not verify, or its id is taken).
    #[error("importing the snapshot file {path}", path = path.display())]
    Import {
        /// The file.
        path: PathBuf,
        /// Why it was refused.
        #[source]
        source: Box<StoreError>,
    },
    /// Another process holds the directory's lock ([`LOCK_FILE`]).
    #[error(
        "the snapshot directory {dir} is in use by another evomotion process (pid {holder}); stop \
         it or give this one another --snapshot-dir",
        dir = dir.display(),
        holder = holder.map_or_else(|| "unknown".to_owned(), |p| p.to_string())
    )]
    Locked {
        /// The directory.
        dir: PathBuf,
        /// The pid written in the lock file by its holder, when readable.
        holder: Option<u32>,
    },
    /// The directory could not be created or listed.
    #[error("{action} {path}", path = path.display())]
    Io {
        /// What was being done.
        action: &'static str,
        /// The directory or file.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
}

/// Whether a start snapshot's name (`--snapshot`) is meant as a file's path rather than an id: it
/// has a `/` (which no id has) or ends with `.json`.
pub fn looks_like_path(requested: &str) -> bool {
    requested.contains('/') || requested.ends_with(".json")
}

impl StoreError {
    /// The refusal of a start snapshot `requested` that is neither a stored id nor a file:
    /// [`StoreError::NoSuchFile`] when it looks like a path, else [`StoreError::NotFound`].
    pub fn not_found_at_start(requested: &str) -> Self {
        if looks_like_path(requested) {
            Self::NoSuchFile {
                path: requested.into(),
            }
        } else {
            Self::NotFound {
                id: requested.to_owned(),
            }
        }
    }

    /// `error`, refusing the start snapshot file `path`, named with the file.
    pub fn import(path: &Path, error: impl Into<StoreError>) -> Self {
        Self::Import {
            path: path.to_path_buf(),
            source: Box::new(error.into()),
        }
    }
}

/// A file of the directory that was not loaded, and why.
#[derive(Debug)]
pub struct Skipped {
    /// The file.
    pub path: PathBuf,
    /// Why it was skipped.
    pub error: StoreError,
}

/// Whether an insert wrote a new snapshot or found the same content already stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Inserted {
    /// A new file was written.
    Created,
    /// The identical snapshot (same id and checksum) was already stored; nothing was written.
    Unchanged,
}

/// One stored snapshot and its facts, computed once.
#[derive(Debug, Clone)]
pub struct Entry {
    /// The verified snapshot.
    pub snapshot: Arc<Snapshot>,
    /// Its file.
    pub path: PathBuf,
    /// Its file's size, bytes.
    pub size_bytes: u64,
}

/// Where the bytes of a new snapshot file come from.
enum Source<'a> {
    /// The uploaded file's bytes, stored unchanged.
    Bytes(&'a [u8]),
    /// Encoded from the snapshot (made in this process).
    Encode,
    /// A complete temporary file of the directory, renamed into place.
    TempFile(&'a Path),
}

/// The exclusive lock on a snapshot directory ([`LOCK_FILE`], `flock`), held while this value
/// lives (the kernel releases it when the process ends, however it ends).
#[derive(Debug)]
pub struct DirLock {
    /// The open lock file (`None` in a read-only directory that has no lock file to open).
    _file: Option<fs::File>,
}

impl DirLock {
    /// Takes the lock on `dir` (created if missing) without waiting, then writes this process's
    /// pid into the lock file. In a read-only directory the lock file is locked if it exists
    /// (`flock` needs no write access), and otherwise nothing is locked: no process can change
    /// that directory anyway.
    ///
    /// # Errors
    /// [`StoreError::Locked`] naming the holder's pid when another process holds it;
    /// [`StoreError::Io`] when the directory or lock file cannot be made or opened.
    pub fn acquire(dir: &Path) -> Result<Self, StoreError> {
        use rustix::fs::{FlockOperation, flock};
        use std::io::{Read as _, Seek as _, Write as _};
        let io = |action: &'static str, path: &Path| {
            let path = path.to_path_buf();
            move |source| StoreError::Io {
                action,
                path,
                source,
            }
        };
        if !dir.is_dir() {
            fs::create_dir_all(dir).map_err(io("creating", dir))?;
        }
        let path = dir.join(LOCK_FILE);
        let opened = fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path);
        let (mut file, writable) = match opened {
            Ok(file) => (file, true),
            Err(e) if read_only(&e) => match fs::File::open(&path) {
                Ok(file) => (file, false),
                Err(_) => {
                    tracing::warn!(
                        dir = %dir.display(),
                        error = %e,
                        "read-only snapshot directory without a lock file: not locked"
                    );
                    return Ok(Self { _file: None });
                }
            },
            Err(e) => return Err(io("opening", &path)(e)),
        };
        if let Err(e) = flock(&file, FlockOperation::NonBlockingLockExclusive) {
            if e == rustix::io::Errno::WOULDBLOCK {
                let mut text = String::new();
                let _ = file.read_to_string(&mut text);
                return Err(StoreError::Locked {
                    dir: dir.to_path_buf(),
                    holder: text.trim().parse().ok(),
                });
            }
            return Err(io("locking", &path)(e.into()));
        }
        if writable {
            // the pid is for the message a second instance gives; a full disk only loses that
            let pid = format!("{}\n", std::process::id());
            if let Err(e) = file
                .set_len(0)
                .and_then(|()| file.rewind())
                .and_then(|()| file.write_all(pid.as_bytes()))
            {
                tracing::warn!(file = %path.display(), error = %e, "could not write the pid into the lock file");
            }
        }
        Ok(Self { _file: Some(file) })
    }
}

/// A file's new content written and synced to a temporary file beside it, not yet renamed over
/// it: the first half of [`write_atomic`], so that two files can be written before either is
/// replaced. The temporary file is removed when this is dropped uncommitted.
struct Staged {
    temp: Option<PathBuf>,
    target: PathBuf,
}

impl Staged {
    /// Writes and syncs `bytes` to a temporary file beside `target`.
    fn write(target: &Path, bytes: &[u8]) -> Result<Self, SnapshotError> {
        use std::io::Write as _;
        let dir = target.parent().unwrap_or(Path::new("."));
        let name = target
            .file_name()
            .map_or_else(|| "file".into(), |n| n.to_string_lossy());
        let temp = super::temp_path(dir, &name);
        let io = |action: &'static str| {
            let path = temp.clone();
            move |source| SnapshotError::Io {
                action,
                path,
                source,
            }
        };
        let mut file = fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&temp)
            .map_err(io("creating"))?;
        let staged = Self {
            temp: Some(temp.clone()),
            target: target.to_path_buf(),
        };
        file.write_all(bytes).map_err(io("writing"))?;
        file.sync_all().map_err(io("syncing"))?;
        Ok(staged)
    }

    /// Renames the temporary file over the target (the directory is synced by the caller).
    fn commit(mut self) -> Result<(), SnapshotError> {
        let temp = self.temp.take().expect("a staged file is committed once");
        fs::rename(&temp, &self.target).map_err(|source| {
            let _ = fs::remove_file(&temp);
            SnapshotError::Io {
                action: "renaming onto",
                path: self.target.clone(),
                source,
            }
        })
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        if let Some(temp) = self.temp.take() {
            let _ = fs::remove_file(temp);
        }
    }
}

/// Syncs a directory (after renames in it).
fn sync_dir(dir: &Path) -> Result<(), SnapshotError> {
    fs::File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(|source| SnapshotError::Io {
            action: "syncing directory",
            path: dir.to_path_buf(),
            source,
        })
}

/// Whether an I/O error says the file system or directory refuses writes.
pub fn read_only(e: &std::io::Error) -> bool {
    use rustix::io::Errno;
    matches!(
        Errno::from_io_error(e),
        Some(Errno::ROFS | Errno::ACCESS | Errno::PERM)
    )
}

/// The store (see the module docs).
#[derive(Debug)]
pub struct SnapshotStore {
    dir: PathBuf,
    entries: RwLock<BTreeMap<String, Entry>>,
    active: ArcSwapOption<Snapshot>,
    /// Serialises writers (insert, activate) so check-then-write cannot race.
    writer: Mutex<()>,
}

impl SnapshotStore {
    /// Opens (creating it if needed) the directory and loads every `*.json` that verifies, in file
    /// name order; the first file of an id wins. No snapshot is active yet.
    ///
    /// # Errors
    /// [`StoreError::Io`] if the directory cannot be created or listed. Files that fail are
    /// returned as [`Skipped`], not as an error.
    pub fn open(dir: impl Into<PathBuf>) -> Result<(Self, Vec<Skipped>), StoreError> {
        let dir = dir.into();
        if !dir.is_dir() {
            fs::create_dir_all(&dir).map_err(|source| StoreError::Io {
                action: "creating",
                path: dir.clone(),
                source,
            })?;
        }
        let paths = json_files(&dir).map_err(|source| StoreError::Io {
            action: "listing",
            path: dir.clone(),
            source,
        })?;
        let mut entries = BTreeMap::new();
        let mut skipped = Vec::new();
        for path in paths {
            match Snapshot::load(&path) {
                Ok(snapshot) => {
                    if let Some(first) = entries.get(&snapshot.id) {
                        let first: &Entry = first;
                        skipped.push(Skipped {
                            error: StoreError::PathTaken {
                                id: snapshot.id.clone(),
                                path: first.path.clone(),
                            },
                            path,
                        });
                        continue;
                    }
                    let size_bytes = fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
                    entries.insert(
                        snapshot.id.clone(),
                        Entry {
                            snapshot: Arc::new(snapshot),
                            path,
                            size_bytes,
                        },
                    );
                }
                Err(e) => skipped.push(Skipped {
                    path,
                    error: e.into(),
                }),
            }
        }
        let store = Self {
            dir,
            entries: RwLock::new(entries),
            active: ArcSwapOption::empty(),
            writer: Mutex::new(()),
        };
        Ok((store, skipped))
    }

    /// The directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The active snapshot, if any: take it once per request and use only it.
    pub fn active(&self) -> Option<Arc<Snapshot>> {
        self.active.load_full()
    }

    /// The active snapshot's id, if any.
    pub fn active_id(&self) -> Option<String> {
        self.active.load().as_ref().map(|s| s.id.clone())
    }

    /// A stored snapshot by id.
    pub fn get(&self, id: &str) -> Option<Entry> {
        self.read().get(id).cloned()
    }

    /// Every stored snapshot, by id.
    pub fn list(&self) -> Vec<Entry> {
        self.read().values().cloned().collect()
    }

    /// Number of stored snapshots.
    pub fn len(&self) -> usize {
        self.read().len()
    }

    /// Whether the store holds no snapshot.
    pub fn is_empty(&self) -> bool {
        self.read().is_empty()
    }

    /// Verifies `bytes` as a snapshot file and stores it as `<id>.json` (written atomically, the
    /// bytes unchanged). The same snapshot again is [`Inserted::Unchanged`].
    ///
    /// # Errors
    /// [`StoreError::Snapshot`] if it does not verify (nothing is written),
    /// [`StoreError::Conflict`] / [`StoreError::PathTaken`] for an id in use,
    /// [`StoreError::Snapshot`] with an `Io` cause if writing fails.
    pub fn insert_bytes(&self, bytes: &[u8]) -> Result<(Entry, Inserted), StoreError> {
        let snapshot = Snapshot::from_json_bytes(bytes)?;
        self.insert_verified(snapshot, Source::Bytes(bytes))
    }

    /// Verifies the complete, synced file `temp` (a temporary file of this directory, see
    /// [`super::temp_path`]) as a snapshot and stores it as `<id>.json` by renaming it, so an
    /// upload received to disk is never copied again. `temp` is removed in every other case.
    ///
    /// # Errors
    /// As [`SnapshotStore::insert_bytes`].
    pub fn insert_temp_file(&self, temp: &Path) -> Result<(Entry, Inserted), StoreError> {
        let inserted = Snapshot::load(temp)
            .map_err(StoreError::from)
            .and_then(|snapshot| self.insert_verified(snapshot, Source::TempFile(temp)));
        if !matches!(inserted, Ok((_, Inserted::Created))) {
            let _ = fs::remove_file(temp);
        }
        inserted
    }

    /// Stores a snapshot made in this process (an evolved result) as `<id>.json`.
    ///
    /// # Errors
    /// As [`SnapshotStore::insert_bytes`], verification aside.
    pub fn insert(&self, snapshot: Snapshot) -> Result<(Entry, Inserted), StoreError> {
        self.insert_verified(snapshot, Source::Encode)
    }

    fn insert_verified(
        &self,
        snapshot: Snapshot,
        source: Source<'_>,
    ) -> Result<(Entry, Inserted), StoreError> {
        let _writer = self.writer.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(existing) = self.get(&snapshot.id) {
            return if existing.snapshot.checksum == snapshot.checksum {
                Ok((existing, Inserted::Unchanged))
            } else {
                Err(StoreError::Conflict {
                    id: snapshot.id.clone(),
                    existing: existing.snapshot.checksum.clone(),
                    incoming: snapshot.checksum.clone(),
                })
            };
        }
        let path = self.dir.join(format!("{}.json", snapshot.id));
        if path.exists() {
            return Err(StoreError::PathTaken {
                id: snapshot.id.clone(),
                path,
            });
        }
        let size_bytes = match source {
            Source::Bytes(bytes) => {
                write_atomic(&path, bytes)?;
                bytes.len() as u64
            }
            Source::Encode => {
                let bytes = snapshot.to_json_bytes();
                write_atomic(&path, &bytes)?;
                bytes.len() as u64
            }
            Source::TempFile(temp) => {
                let io = |action: &'static str, at: &Path| {
                    let at = at.to_path_buf();
                    move |source| SnapshotError::Io {
                        action,
                        path: at,
                        source,
                    }
                };
                let size = fs::metadata(temp).map_err(io("reading", temp))?.len();
                fs::rename(temp, &path).map_err(io("renaming onto", &path))?;
                fs::File::open(&self.dir)
                    .and_then(|d| d.sync_all())
                    .map_err(io("syncing directory", &self.dir))?;
                size
            }
        };
        let entry = Entry {
            snapshot: Arc::new(snapshot),
            path,
            size_bytes,
        };
        self.write()
            .insert(entry.snapshot.id.clone(), entry.clone());
        Ok((entry, Inserted::Created))
    }

    /// Makes the stored snapshot `id` the active one and remembers its id: the id is written to
    /// [`ACTIVE_FILE`] first (atomically), then the active snapshot is swapped (one atomic store),
    /// so a write the disk refuses changes nothing, and what is served is what a restart comes
    /// back with.
    ///
    /// # Errors
    /// [`StoreError::NotFound`]; [`StoreError::Snapshot`] (`Io`) if the id cannot be remembered,
    /// in which case nothing changed (the old snapshot is still active and remembered).
    pub fn activate(&self, id: &str) -> Result<Arc<Snapshot>, StoreError> {
        self.activate_by(id, BY_HTTP)
    }

    /// [`SnapshotStore::activate`], recording `by` as who activated in the history
    /// ([`HISTORY_FILE`]). What is told, served and recorded agree: the new history and the new
    /// pointer are both written to temporary files (and synced) before either is renamed into
    /// place, so a disk that refuses either leaves the old pointer, the old history and the old
    /// active snapshot, and the error names the file that was refused.
    ///
    /// # Errors
    /// As [`SnapshotStore::activate`].
    pub fn activate_by(&self, id: &str, by: &str) -> Result<Arc<Snapshot>, StoreError> {
        self.activate_recorded(id, Some(by))
    }

    /// Activates `id`; appends to the history when `by` is given.
    fn activate_recorded(&self, id: &str, by: Option<&str>) -> Result<Arc<Snapshot>, StoreError> {
        let _writer = self.writer.lock().unwrap_or_else(|e| e.into_inner());
        let entry = self
            .get(id)
            .ok_or_else(|| StoreError::NotFound { id: id.into() })?;
        let remembered = self.remembered_active();
        let pointer = self.dir.join(ACTIVE_FILE);
        let staged_pointer = if remembered.as_deref() == Some(id) {
            None
        } else {
            Some(Staged::write(&pointer, format!("{id}\n").as_bytes())?)
        };
        // a refused history drops the staged pointer with it (its temporary file is removed)
        let history = by
            .map(|by| {
                let text = self.history_with(&entry.snapshot, by);
                Staged::write(&self.dir.join(HISTORY_FILE), text.as_bytes())
            })
            .transpose()?;
        if let Some(staged) = staged_pointer {
            staged.commit()?;
        }
        if let Some(staged) = history
            && let Err(e) = staged.commit()
        {
            // a rename in the directory the pointer was just renamed in failed: put the old
            // pointer back, so that the activation changes nothing, as its answer will say
            let restored = match &remembered {
                Some(old) if old != id => write_atomic(&pointer, format!("{old}\n").as_bytes()),
                Some(_) => Ok(()),
                None => fs::remove_file(&pointer).map_err(|source| SnapshotError::Io {
                    action: "removing",
                    path: pointer.clone(),
                    source,
                }),
            };
            if let Err(undo) = restored {
                tracing::error!(
                    snapshot = id,
                    error = %undo,
                    "the activation history could not be renamed into place and the old \
                     active-snapshot pointer not restored: a restart comes back on the new one"
                );
            }
            return Err(e.into());
        }
        sync_dir(&self.dir)?;
        self.active.store(Some(Arc::clone(&entry.snapshot)));
        Ok(entry.snapshot)
    }

    /// The activation history, newest first, at most `limit` entries. Lines of the file that do
    /// not parse are skipped; a missing file is an empty history.
    pub fn history(&self, limit: usize) -> Vec<ActivationRecord> {
        let mut records = self.read_history();
        records.reverse();
        records.truncate(limit);
        records
    }

    fn read_history(&self) -> Vec<ActivationRecord> {
        fs::read_to_string(self.dir.join(HISTORY_FILE))
            .map(|text| {
                text.lines()
                    .filter_map(|l| serde_json::from_str(l).ok())
                    .collect()
            })
            .unwrap_or_default()
    }

    /// The history file's text with one activation more (holding the writer lock): the kept
    /// history plus the new line.
    fn history_with(&self, snapshot: &Snapshot, by: &str) -> String {
        let mut records = self.read_history();
        let seq = records.last().map_or(1, |r| r.seq + 1);
        records.push(ActivationRecord {
            seq,
            snapshot_id: snapshot.id.clone(),
            checksum: Some(snapshot.checksum.clone()),
            activated_at: super::format::now_rfc3339_millis(),
            activated_by: Some(by.to_owned()),
        });
        let skip = records.len().saturating_sub(HISTORY_KEPT);
        let mut text = String::new();
        for r in &records[skip..] {
            text.push_str(&serde_json::to_string(r).expect("an activation record encodes"));
            text.push('\n');
        }
        text
    }

    /// At start only: activates `id`, and if the disk refuses to remember it (a read-only
    /// directory), serves it all the same with a warning, since no client was told otherwise and a
    /// restart with the same flags activates the same snapshot again.
    fn activate_for_start(&self, id: &str) -> Result<Arc<Snapshot>, StoreError> {
        // recorded in the history only when it moves the remembered pointer (a first start, or
        // --snapshot naming another one), not on every restart
        let by = (self.remembered_active().as_deref() != Some(id)).then_some(BY_START);
        match self.activate_recorded(id, by) {
            Err(StoreError::Snapshot(SnapshotError::Io {
                action,
                path,
                source,
            })) => {
                tracing::warn!(
                    snapshot = id,
                    file = %path.display(),
                    error = %source,
                    "{action} the active-snapshot pointer failed; serving it without remembering it"
                );
                let entry = self
                    .get(id)
                    .ok_or_else(|| StoreError::NotFound { id: id.into() })?;
                self.active.store(Some(Arc::clone(&entry.snapshot)));
                Ok(entry.snapshot)
            }
            other => other,
        }
    }

    /// Holds an already verified snapshot in memory only (no file is written): how a replica on a
    /// PostgreSQL store keeps its copy of what the database holds (the service's `fleet`). Replaces an
    /// entry of the same id.
    pub fn cache(&self, snapshot: Arc<Snapshot>, size_bytes: u64) -> Entry {
        let entry = Entry {
            path: PathBuf::from(format!("postgres:{}", snapshot.id)),
            snapshot,
            size_bytes,
        };
        self.write()
            .insert(entry.snapshot.id.clone(), entry.clone());
        entry
    }

    /// Makes `snapshot` the active one in memory only (one atomic swap; nothing is remembered on
    /// disk): the fleet's activation, whose record is in the database.
    pub fn swap_active(&self, snapshot: Arc<Snapshot>) {
        self.active.store(Some(snapshot));
    }

    /// The id remembered by the last activation, if the file exists.
    pub fn remembered_active(&self) -> Option<String> {
        let text = fs::read_to_string(self.dir.join(ACTIVE_FILE)).ok()?;
        let id = text.trim();
        (!id.is_empty()).then(|| id.to_owned())
    }

    /// Activates the snapshot to serve at start.
    ///
    /// `requested` (the `--snapshot` flag) is a stored id or a path to a snapshot file, which is
    /// verified and imported into the store first. Without it: the remembered id if it is stored,
    /// else [`DEFAULT_ID`] if stored, else nothing (the service starts not ready).
    ///
    /// # Errors
    /// Only for an explicit `requested` that is neither a stored id nor an importable file:
    /// [`StoreError::NotFound`] for an id, [`StoreError::NoSuchFile`] for a path
    /// ([`looks_like_path`]) with no file, [`StoreError::Import`] naming a file that is refused.
    pub fn activate_at_start(
        &self,
        requested: Option<&str>,
    ) -> Result<Option<Arc<Snapshot>>, StoreError> {
        if let Some(requested) = requested {
            if self.get(requested).is_some() {
                return self.activate_for_start(requested).map(Some);
            }
            let path = Path::new(requested);
            // a directory named as a path fails to read, which says what it is
            if path.is_file() || (looks_like_path(requested) && path.exists()) {
                let bytes = fs::read(path).map_err(|source| StoreError::Io {
                    action: "reading",
                    path: path.to_path_buf(),
                    source,
                })?;
                let (entry, _) = self
                    .insert_bytes(&bytes)
                    .map_err(|e| StoreError::import(path, e))?;
                return self.activate_for_start(&entry.snapshot.id).map(Some);
            }
            return Err(StoreError::not_found_at_start(requested));
        }
        let candidates = self
            .remembered_active()
            .into_iter()
            .chain([DEFAULT_ID.into()]);
        for id in candidates {
            if self.get(&id).is_some() {
                return self.activate_for_start(&id).map(Some);
            }
        }
        Ok(None)
    }

    fn read(&self) -> std::sync::RwLockReadGuard<'_, BTreeMap<String, Entry>> {
        self.entries.read().unwrap_or_else(|e| e.into_inner())
    }

    fn write(&self) -> std::sync::RwLockWriteGuard<'_, BTreeMap<String, Entry>> {
        self.entries.write().unwrap_or_else(|e| e.into_inner())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped default snapshot, or the generation-0 one where no default is shipped.
    fn default_bytes() -> Vec<u8> {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../db_snapshots");
        let default = dir.join("default.json");
        let path = if default.is_file() {
            default
        } else {
            dir.join("human.json")
        };
        fs::read(path).expect("a shipped snapshot")
    }

    fn base_id() -> String {
        Snapshot::from_json_bytes(&default_bytes()).unwrap().id
    }

    fn variant(base: &Snapshot, id: &str, spec: &str) -> Snapshot {
        let database = base
            .database
            .restructure(spec.parse().expect("spec"))
            .expect("restructure");
        base.derive(Some(id.into()), "variant".into(), database, None)
            .expect("derive")
    }

    #[test]
    fn open_loads_what_verifies_and_reports_the_rest() {
        let dir = tempfile::tempdir().unwrap();
        fs::write(dir.path().join("base.json"), default_bytes()).unwrap();
        fs::write(dir.path().join("broken.json"), b"{\"format\": 1").unwrap();
        fs::write(dir.path().join("notes.txt"), b"not a snapshot").unwrap();
        let (store, skipped) = SnapshotStore::open(dir.path()).unwrap();
        assert_eq!(store.len(), 1);
        assert!(store.get(&base_id()).is_some());
        assert_eq!(skipped.len(), 1);
        assert!(skipped[0].path.ends_with("broken.json"));
        assert!(
            store.active().is_none(),
            "nothing is active before activation"
        );
    }

    #[test]
    fn inserts_are_verified_idempotent_and_refuse_id_clashes() {
        let dir = tempfile::tempdir().unwrap();
        let (store, _) = SnapshotStore::open(dir.path()).unwrap();
        let (entry, how) = store.insert_bytes(&default_bytes()).unwrap();
        assert_eq!(how, Inserted::Created);
        assert_eq!(
            fs::read(dir.path().join(format!("{}.json", base_id()))).unwrap(),
            default_bytes(),
            "an upload is stored byte for byte"
        );
        let (_, how) = store.insert_bytes(&default_bytes()).unwrap();
        assert_eq!(how, Inserted::Unchanged);
        let clash = variant(&entry.snapshot, &base_id(), "type1");
        assert!(matches!(
            store.insert(clash),
            Err(StoreError::Conflict { .. })
        ));
        // the first decimal of a number past the middle: a change there changes the value (a
        // digit past f64's precision may not, and the file would still verify)
        let mut tampered = default_bytes();
        let at = (tampered.len() / 2..tampered.len() - 1)
            .find(|&i| tampered[i] == b'.' && tampered[i + 1].is_ascii_digit())
            .expect("a decimal number past the middle")
            + 1;
        tampered[at] = if tampered[at] == b'1' { b'2' } else { b'1' };
        assert!(matches!(
            store.insert_bytes(&tampered),
            Err(StoreError::Snapshot(_))
        ));
        fs::write(dir.path().join("other.json"), b"occupied").unwrap();
        let other = variant(&entry.snapshot, "other", "type1");
        assert!(matches!(
            store.insert(other),
            Err(StoreError::PathTaken { .. })
        ));
        assert_eq!(store.len(), 1);
    }

    #[test]
    fn activation_swaps_and_is_remembered_across_reopening() {
        let dir = tempfile::tempdir().unwrap();
        fs::write(dir.path().join("base.json"), default_bytes()).unwrap();
        {
            let (store, _) = SnapshotStore::open(dir.path()).unwrap();
            let base = store
                .activate_at_start(Some(&base_id()))
                .unwrap()
                .expect("base");
            assert_eq!(base.id, base_id());
            let held = store.active().unwrap();
            store.insert(variant(&base, "b", "type1")).unwrap();
            store.activate("b").unwrap();
            assert_eq!(store.active_id().as_deref(), Some("b"));
            assert_eq!(held.id, base_id(), "a reader keeps the snapshot it took");
            assert!(matches!(
                store.activate("missing"),
                Err(StoreError::NotFound { .. })
            ));
        }
        let (store, _) = SnapshotStore::open(dir.path()).unwrap();
        assert_eq!(store.remembered_active().as_deref(), Some("b"));
        let active = store.activate_at_start(None).unwrap().unwrap();
        assert_eq!(active.id, "b");
        assert!(matches!(
            store.activate_at_start(Some("missing")),
            Err(StoreError::NotFound { .. })
        ));
    }

    #[test]
    fn the_history_keeps_activations_newest_first_and_a_restart_on_the_same_one_adds_none() {
        let dir = tempfile::tempdir().unwrap();
        fs::write(dir.path().join("base.json"), default_bytes()).unwrap();
        {
            let (store, _) = SnapshotStore::open(dir.path()).unwrap();
            let base = store.activate_at_start(Some(&base_id())).unwrap().unwrap();
            store.insert(variant(&base, "b", "type1")).unwrap();
            store.activate("b").unwrap();
            store.activate_by(&base.id, "job 7").unwrap();
            store.activate("b").unwrap();
        }
        let (store, _) = SnapshotStore::open(dir.path()).unwrap();
        store.activate_at_start(None).unwrap().unwrap();
        let history = store.history(10);
        let seen: Vec<(i64, &str, &str)> = history
            .iter()
            .map(|r| {
                (
                    r.seq,
                    r.snapshot_id.as_str(),
                    r.activated_by.as_deref().unwrap(),
                )
            })
            .collect();
        let base = base_id();
        assert_eq!(
            seen,
            [
                (4, "b", BY_HTTP),
                (3, base.as_str(), "job 7"),
                (2, "b", BY_HTTP),
                (1, base.as_str(), BY_START),
            ],
            "the restart on the remembered `b` is not an activation"
        );
        assert_eq!(store.history(2).len(), 2);
        let b = store.get("b").unwrap();
        assert_eq!(
            history[0].checksum.as_deref(),
            Some(b.snapshot.checksum.as_str())
        );
        for r in &history {
            super::super::format::check_rfc3339_utc(&r.activated_at).unwrap();
        }
    }

    #[test]
    fn a_start_snapshot_given_as_a_file_is_imported() {
        let source = tempfile::tempdir().unwrap();
        let file = source.path().join("elsewhere.json");
        fs::write(&file, default_bytes()).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let (store, _) = SnapshotStore::open(dir.path()).unwrap();
        let active = store
            .activate_at_start(Some(file.to_str().unwrap()))
            .unwrap()
            .unwrap();
        assert_eq!(active.id, base_id());
        assert!(dir.path().join(format!("{}.json", base_id())).is_file());
    }

    #[test]
    fn a_start_snapshot_path_without_a_file_or_a_snapshot_says_so_and_names_the_file() {
        let source = tempfile::tempdir().unwrap();
        let dir = tempfile::tempdir().unwrap();
        let (store, _) = SnapshotStore::open(dir.path()).unwrap();
        let start = |requested: &Path| store.activate_at_start(requested.to_str()).err();

        let missing = source.path().join("missing.json");
        let e = start(&missing).expect("refused");
        assert!(
            matches!(&e, StoreError::NoSuchFile { path } if *path == missing),
            "{e:?}"
        );
        assert!(e.to_string().contains("does not exist"), "{e}");
        // `.json` alone makes it a path too; a bare name stays an id
        let e = start(Path::new("missing.json")).expect("refused");
        assert!(matches!(e, StoreError::NoSuchFile { .. }), "{e:?}");
        let e = start(Path::new("missing")).expect("refused");
        assert!(matches!(e, StoreError::NotFound { .. }), "{e:?}");

        // a file that does not verify is named, its cause chained
        let bad = source.path().join("bad.json");
        fs::write(&bad, b"{ not json").unwrap();
        let e = start(&bad).expect("refused");
        let StoreError::Import { path, source } = &e else {
            panic!("{e:?}");
        };
        assert_eq!(*path, bad);
        assert!(
            matches!(**source, StoreError::Snapshot(SnapshotError::Parse { .. })),
            "{source:?}"
        );
        assert!(e.to_string().contains(&*bad.to_string_lossy()), "{e}");
        assert!(store.is_empty());
    }
}
