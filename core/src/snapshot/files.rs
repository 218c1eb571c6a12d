//! Files written atomically (temporary file, fsync, rename, directory fsync) and the temporary
//! files a crash can leave behind.

use std::fs::{self, File, OpenOptions};
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use super::SnapshotError;

/// Writes `bytes` to `path` atomically: a new temporary file in the same directory, fsync, rename
/// over `path`, fsync of the directory. On a failure before the rename the temporary file is
/// removed and whatever was at `path` is untouched; a failed directory fsync after the rename is
/// reported too (the new file is then in place but its rename may not yet be durable).
///
/// # Errors
/// [`SnapshotError::Io`] naming the step and the file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), SnapshotError> {
    let io = |action: &'static str, path: &Path| {
        let path = path.to_path_buf();
        move |source| SnapshotError::Io {
            action,
            path,
            source,
        }
    };
    let name = path.file_name().ok_or_else(|| SnapshotError::Io {
        action: "writing",
        path: path.to_path_buf(),
        source: std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a file path"),
    })?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let tmp = temp_path(&dir, &name.to_string_lossy());
    let written = (|| {
        let mut file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)
            .map_err(io("creating", &tmp))?;
        file.write_all(bytes).map_err(io("writing", &tmp))?;
        file.sync_all().map_err(io("syncing", &tmp))?;
        drop(file);
        fs::rename(&tmp, path).map_err(io("renaming onto", path))
    })();
    if let Err(e) = written {
        let _ = fs::remove_file(&tmp);
        return Err(e);
    }
    File::open(&dir)
        .and_then(|d| d.sync_all())
        .map_err(io("syncing directory", &dir))
}

/// Whether `name` is a temporary file of this crate's write pattern: `.<name>.tmp-<pid>-<n>`
/// ([`write_atomic`]) or `.upload.tmp-<pid>-<n>` (a snapshot upload being received).
pub fn is_temp_file_name(name: &str) -> bool {
    let Some(rest) = name.strip_prefix('.') else {
        return false;
    };
    let Some((_, tail)) = rest.rsplit_once(".tmp-") else {
        return false;
    };
    let mut parts = tail.split('-');
    let digits =
        |p: Option<&str>| p.is_some_and(|p| !p.is_empty() && p.bytes().all(|b| b.is_ascii_digit()));
    digits(parts.next()) && digits(parts.next()) && parts.next().is_none()
}

/// A temporary file left by a process that died mid-write, and what removing it gave.
#[derive(Debug)]
pub struct StaleTemp {
    /// The file.
    pub path: PathBuf,
    /// Its size, bytes.
    pub size_bytes: u64,
    /// Whether it was removed (the error if not, e.g. a read-only directory).
    pub removed: std::io::Result<()>,
}

/// Removes every temporary file of this crate's write pattern ([`is_temp_file_name`]) in `dir`
/// (not below it). Call it only while holding the directory's lock, so that no other process is
/// writing one of them; a directory that cannot be listed gives an empty list.
pub fn remove_temp_files(dir: &Path) -> Vec<StaleTemp> {
    let Ok(listing) = fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut stale = Vec::new();
    for entry in listing.filter_map(Result::ok) {
        let name = entry.file_name();
        if !name.to_str().is_some_and(is_temp_file_name) {
            continue;
        }
        let path = entry.path();
        let size_bytes = entry.metadata().map(|m| m.len()).unwrap_or(0);
        let removed = fs::remove_file(&path);
        stale.push(StaleTemp {
            path,
            size_bytes,
            removed,
        });
    }
    stale.sort_by(|a, b| a.path.cmp(&b.path));
    stale
}

/// A fresh temporary file name in `dir` for `stem` (`.<stem>.tmp-<pid>-<n>`), unique within the
/// process.
pub fn temp_path(dir: &Path, stem: &str) -> PathBuf {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    dir.join(format!(
        ".{stem}.tmp-{}-{}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    ))
}
