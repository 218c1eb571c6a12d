//! Tracing subscriber setup, shared by the binary and the tests: human or JSON lines on stderr, the
//! level from `RUST_LOG` (default `info`); and the one walk of an error's chain of causes that logs
//! and problems use.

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
        .with_writer(std::io::stderr);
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

/// An error and its causes as one line, `outer: cause: root cause`.
pub fn error_chain(e: &(dyn std::error::Error + 'static)) -> String {
    error_sources(e)
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join(": ")
}
