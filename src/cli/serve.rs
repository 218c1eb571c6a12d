//! `evomotion serve`: the HTTP service on the snapshot directory.

use std::sync::Arc;

use anyhow::Context as _;

use crate::config::Config;
use crate::http::{self, AppState};

/// Arguments of `evomotion serve` (every flag also reads an `EVOMOTION_*` variable).
#[derive(Debug, clap::Args)]
pub struct ServeArgs {
    /// The service configuration.
    #[command(flatten)]
    pub config: Config,
}

/// Runs the service until SIGTERM or ctrl-c.
///
/// # Errors
/// Invalid configuration, an unusable snapshot directory or start snapshot, or a port that cannot
/// be bound.
pub fn run(args: ServeArgs) -> anyhow::Result<()> {
    let config = args.config;
    crate::telemetry::init(config.log_format);
    config.validate().context("invalid configuration")?;
    tracing::info!(config = %config.summary(), "starting evomotion serve");
    match http::edge::raise_open_file_limit() {
        Ok((before, after)) => tracing::info!(
            soft_before = before,
            soft = after,
            "open-file limit (RLIMIT_NOFILE) raised to its hard limit"
        ),
        Err(e) => tracing::warn!(error = %e, "could not raise the open-file limit"),
    }
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("http-worker")
        .build()
        .context("starting the async runtime")?;
    runtime.block_on(async move {
        let addr = config.addr;
        // signal handlers first: from here on SIGTERM and ctrl-c shut down gracefully
        let shutdown = http::shutdown_signal();
        // the port first, then the directory's lock (in AppState::new): nothing in the snapshot
        // directory is written unless both are held
        let listener = tokio::net::TcpListener::bind(addr)
            .await
            .with_context(|| format!("binding {addr}"))?;
        let local = listener.local_addr().context("reading the bound address")?;
        let state = tokio::task::spawn_blocking(move || AppState::new(config))
            .await
            .context("starting the service")?
            .context("starting the service")?;
        tracing::info!(addr = %local, "listening");
        http::serve(listener, Arc::new(state), shutdown)
            .await
            .context("serving")?;
        tracing::info!("stopped");
        Ok(())
    })
}
