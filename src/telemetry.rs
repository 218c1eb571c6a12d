//! Tracing subscriber setup, shared by the binary and the tests: human or JSON lines on stderr, the
//! level from `RUST_LOG` (default `info`); and the one walk of an error's chain of causes that logs
//! and problems use.
//!
//! Writing a log line never fails anything else: a line stderr refuses (a full log disk, a closed
//! pipe, `2>/dev/full`) is dropped and counted ([`dropped_log_lines`], exported on `/metrics` as
//! `evomotion_log_lines_dropped_total`), so what a client is told and whether the service starts
//! never depend on the log.

use std::io::Write as _;
use std::sync::atomic::{AtomicU64, Ordering};

use tracing_subscriber::EnvFilter;

use crate::config::LogFormat;

/// The log filter: `RUST_LOG` when it is set and parses, else `info`.
pub fn env_filter() -> EnvFilter {
    EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"))
}

/// Installs the global subscriber. A second call (tests start many servers) keeps the first one.
///
/// Returns whether this call installed it.
pub fn init(format: LogFormat) -> bool {
    let builder = tracing_subscriber::fmt()
        .with_env_filter(env_filter())
        .with_writer(|| LossyStderr)
        // the subscriber's own report of a failed write goes to stderr with `eprintln!`, which
        // panics when stderr cannot be written; the writer never fails, and this stays off anyway
        .log_internal_errors(false);
    match format {
        LogFormat::Human => builder.try_init().is_ok(),
        LogFormat::Json => builder
            .json()
            .flatten_event(true)
            .with_current_span(true)
            .try_init()
            .is_ok(),
    }
}

/// Log lines stderr refused since the process started (dropped, not retried).
static DROPPED: AtomicU64 = AtomicU64::new(0);

/// Log lines dropped because stderr refused them (see the module docs).
pub fn dropped_log_lines() -> u64 {
    DROPPED.load(Ordering::Relaxed)
}

/// Stderr for log lines: a write stderr refuses is counted (see [`dropped_log_lines`]) and
/// reported as done, so the subscriber never sees an error (one formatted event is one
/// `write_all`, so one line is counted once).
#[derive(Debug, Clone, Copy)]
pub struct LossyStderr;

impl std::io::Write for LossyStderr {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if std::io::stderr().lock().write_all(buf).is_err() {
            DROPPED.fetch_add(1, Ordering::Relaxed);
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        let _ = std::io::stderr().flush();
        Ok(())
    }
}

/// Writes `text` and a newline to stderr, dropping (and counting) it when stderr refuses it:
/// `eprintln!` for the binary's last words, which panics instead.
pub fn eprintln_lossy(text: &str) {
    let mut line = String::with_capacity(text.len() + 1);
    line.push_str(text);
    line.push('\n');
    let _ = LossyStderr.write(line.as_bytes());
}

/// For tests: installs a subscriber only when `TEST_LOG` is set, so test output stays quiet.
pub fn init_for_tests() {
    if std::env::var_os("TEST_LOG").is_some() {
        init(LogFormat::Human);
    }
}

/// An error and its causes, outermost first.
pub fn error_sources<'a>(
    e: &'a (dyn std::error::Error + 'static),
) -> impl Iterator<Item = &'a (dyn std::error::Error + 'static)> {
    std::iter::successors(Some(e), |e| e.source())
}

/// An error and its causes as one line, `outer: cause: root cause`: how the binary, the logs and
/// the problems print an error. The service's and the core's errors say only their own layer and
/// return their cause from `source()`, so each cause is printed once, here. A cause the layer above
/// already ends with (`…: {cause}` — another library's error that also embeds its source, or an
/// `anyhow` context written that way) is not repeated.
pub fn error_chain(e: &(dyn std::error::Error + 'static)) -> String {
    let mut line = String::new();
    let mut above: Option<String> = None;
    for layer in error_sources(e) {
        let text = layer.to_string();
        let repeated = above
            .as_deref()
            .is_some_and(|a| a == text || a.ends_with(&format!(": {text}")));
        if !repeated && !text.is_empty() {
            if !line.is_empty() {
                line.push_str(": ");
            }
            line.push_str(&text);
        }
        above = Some(text);
    }
    line
}
