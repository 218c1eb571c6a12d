//! Service configuration: one [`Config`], from flags and `EVOMOTION_*` environment variables, with
//! documented defaults and a [`Config::validate`] run once at start.
//!
//! Tests build a `Config` in code (every field is public), usually from [`Config::for_dir`].

use std::fmt;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

/// Largest accepted request body for JSON routes by default (1 MiB).
pub const DEFAULT_BODY_LIMIT_BYTES: usize = 1 << 20;
/// Largest accepted snapshot upload by default (64 MiB).
pub const DEFAULT_UPLOAD_LIMIT_BYTES: usize = 64 << 20;

/// Memory the verification of uploads may take at once by default (384 MiB).
pub const DEFAULT_UPLOAD_MEMORY_BYTES: u64 = 384 << 20;

/// Default listen address (loopback only).
pub const DEFAULT_ADDR: &str = "127.0.0.1:8080";
/// Default snapshot directory.
pub const DEFAULT_SNAPSHOT_DIR: &str = "db_snapshots";
/// Default evolve jobs admitted beyond the running ones.
pub const DEFAULT_JOB_QUEUE: usize = 4;
/// Default job worker threads.
pub const DEFAULT_JOB_WORKERS: usize = 1;
/// Default threads of one evolve job.
pub const DEFAULT_EVOLVE_THREADS: usize = 1;
/// Default nice value of the job worker threads.
pub const DEFAULT_JOB_NICE: i32 = 10;
/// Default request timeout, seconds.
pub const DEFAULT_REQUEST_TIMEOUT_SECS: f64 = 30.0;
/// Default header and keep-alive timeout, seconds.
pub const DEFAULT_HEADER_TIMEOUT_SECS: f64 = 30.0;
/// Default shutdown grace, seconds.
pub const DEFAULT_SHUTDOWN_GRACE_SECS: u64 = 10;

/// Shortest request or header timeout accepted, seconds.
pub const MIN_TIMEOUT_SECS: f64 = 0.01;
/// Longest request or header timeout accepted, seconds.
pub const MAX_TIMEOUT_SECS: f64 = 3600.0;

/// Configuration of `evomotion serve`.
#[derive(Clone, Debug, clap::Args)]
pub struct Config {
    /// Address to listen on (default 127.0.0.1:8080, loopback only; use 0.0.0.0:8080 for the LAN).
    #[arg(long, env = "EVOMOTION_ADDR", default_value = DEFAULT_ADDR)]
    pub addr: SocketAddr,

    /// Directory of snapshot files (`<id>.json`); job records live in its `jobs/` subdirectory
    /// (default `db_snapshots`).
    #[arg(long, env = "EVOMOTION_SNAPSHOT_DIR", default_value = DEFAULT_SNAPSHOT_DIR)]
    pub snapshot_dir: PathBuf,

    /// Where snapshots, the active pointer and jobs live: a directory (the default: the snapshot
    /// directory, `--snapshot-dir`, as a single service) or a PostgreSQL URL
    /// (`postgres://user@host:port/db`) that several replicas share; then `--snapshot-dir` is only
    /// imported from at start (files the database lacks).
    #[arg(long, env = "EVOMOTION_STORE")]
    pub store: Option<String>,

    /// With a PostgreSQL store: how long a replica's claim on a running job lasts without a
    /// heartbeat before another replica records the job `interrupted`, seconds, 1 to 3600
    /// (default 30; the heartbeat renews it every third of that).
    #[arg(long, env = "EVOMOTION_JOB_LEASE_SECS", default_value_t = 30.0)]
    pub job_lease_secs: f64,

    /// Snapshot to activate at start: an id in the snapshot directory or a path to a snapshot file
    /// (imported into the directory). Default: the id remembered from the last activation, else
    /// `default`. An explicit value that cannot be loaded stops the start.
    #[arg(long, env = "EVOMOTION_SNAPSHOT")]
    pub snapshot: Option<String>,

    /// Evolve jobs admitted beyond the running ones before `POST /evolve` answers 429 (default 4).
    #[arg(long, env = "EVOMOTION_JOB_QUEUE", default_value_t = DEFAULT_JOB_QUEUE)]
    pub job_queue: usize,

    /// Job worker threads, i.e. evolve jobs that run at once (default 1).
    #[arg(long, env = "EVOMOTION_JOB_WORKERS", default_value_t = DEFAULT_JOB_WORKERS)]
    pub job_workers: usize,

    /// Threads one evolve job uses for its offspring (default 1, so two cores keep one for requests).
    #[arg(long, env = "EVOMOTION_EVOLVE_THREADS", default_value_t = DEFAULT_EVOLVE_THREADS)]
    pub evolve_threads: usize,

    /// Most generations one evolve job may ask for, 1 to 1000 (default 1000); a larger
    /// `generations` is answered 422. Lets an operator bound what one job may cost.
    #[arg(long, env = "EVOMOTION_MAX_GENERATIONS", default_value_t = crate::evolve::MAX_GENERATIONS)]
    pub max_generations: u32,

    /// Nice value (0..=19) of the job worker threads, so evolution yields to request handling
    /// (default 10); the evolution's own compute threads go lower still, to the lowest priority
    /// (nice 19).
    #[arg(long, env = "EVOMOTION_JOB_NICE", default_value_t = DEFAULT_JOB_NICE)]
    pub job_nice: i32,

    /// Largest request body on JSON routes, bytes (default 1048576 = 1 MiB).
    #[arg(long, env = "EVOMOTION_BODY_LIMIT_BYTES", default_value_t = DEFAULT_BODY_LIMIT_BYTES)]
    pub body_limit_bytes: usize,

    /// Largest snapshot upload (`POST /snapshots`), bytes (default 67108864 = 64 MiB).
    #[arg(long, env = "EVOMOTION_UPLOAD_LIMIT_BYTES", default_value_t = DEFAULT_UPLOAD_LIMIT_BYTES)]
    pub upload_limit_bytes: usize,

    /// Time a request may take, body upload included, before it is answered 503 with
    /// `Retry-After`, seconds, fractions allowed, 0.01 to 3600 (default 30; event streams are exempt
    /// once their headers are sent). A timed-out batch stops computing its remaining items.
    #[arg(long, env = "EVOMOTION_REQUEST_TIMEOUT_SECS", default_value_t = DEFAULT_REQUEST_TIMEOUT_SECS)]
    pub request_timeout_secs: f64,

    /// Time a client may take to send a request head, and an idle keep-alive connection may stay
    /// open, seconds, fractions allowed, 0.01 to 3600 (default 30); then the connection is closed.
    #[arg(long, env = "EVOMOTION_HEADER_TIMEOUT_SECS", default_value_t = DEFAULT_HEADER_TIMEOUT_SECS)]
    pub header_timeout_secs: f64,

    /// Time shutdown waits for in-flight requests and cancelled jobs, seconds (default 10).
    #[arg(long, env = "EVOMOTION_SHUTDOWN_GRACE_SECS", default_value_t = DEFAULT_SHUTDOWN_GRACE_SECS)]
    pub shutdown_grace_secs: u64,

    /// Time after SIGTERM or ctrl-c during which the service still accepts and serves while
    /// `/readyz` answers 503, so a load balancer's health checks take it out of rotation before the
    /// listener closes, seconds, at most 3600 (default 0: the listener closes at once). Set it above
    /// the balancer's detection time (docs/DEPLOY.md: 3 behind deploy/haproxy/haproxy.cfg, 10 on
    /// Kubernetes).
    /// The shutdown grace starts after it.
    #[arg(long, env = "EVOMOTION_DRAIN_SECS", default_value_t = 0)]
    pub drain_secs: u64,

    /// How many CPU-bound request computations (`/generate`, `/generate/batch` items, reports) run
    /// at once (default 0: one more than the cores). The rest wait in arrival order.
    #[arg(long, env = "EVOMOTION_GENERATE_CONCURRENCY", default_value_t = 0)]
    pub generate_concurrency: usize,

    /// Most open client connections (default 0: the open-file limit, raised to its hard limit at
    /// start, less a reserve of descriptors for files). At the cap, idle connections and those
    /// still sending their request head are closed to make room; `/healthz` is answered even then.
    #[arg(long, env = "EVOMOTION_MAX_CONNECTIONS", default_value_t = 0)]
    pub max_connections: usize,

    /// Most `GET /jobs/{id}/events` streams open at once (default 256); beyond it 503 with
    /// `Retry-After`.
    #[arg(long, env = "EVOMOTION_MAX_EVENT_STREAMS", default_value_t = 256)]
    pub max_event_streams: usize,

    /// Most event streams open at once on one job (default 16); beyond it 503 with `Retry-After`.
    #[arg(
        long,
        env = "EVOMOTION_MAX_EVENT_STREAMS_PER_JOB",
        default_value_t = 16
    )]
    pub max_event_streams_per_job: usize,

    /// Snapshot uploads received at once (default 2); the others wait their turn. Each is streamed
    /// to a temporary file while it is hashed, then verified from that file.
    #[arg(long, env = "EVOMOTION_UPLOAD_CONCURRENCY", default_value_t = 2)]
    pub upload_concurrency: usize,

    /// Memory the verification of uploads may take at once, bytes (default 402653184 = 384 MiB,
    /// inside a 512 MiB pod). Each upload's need is estimated from its JSON as it arrives; uploads
    /// wait until theirs fits, and one that needs more than this is refused with 413.
    #[arg(long, env = "EVOMOTION_UPLOAD_MEMORY_BYTES", default_value_t = DEFAULT_UPLOAD_MEMORY_BYTES)]
    pub upload_memory_bytes: u64,

    /// Log format: `human` or `json` (default human; the level comes from `RUST_LOG`, default info).
    #[arg(long, env = "EVOMOTION_LOG_FORMAT", value_enum, default_value_t = LogFormat::Human)]
    pub log_format: LogFormat,

    /// Bearer token the admin routes require (evolve, cancel, upload, activate). When unset they
    /// answer loopback clients only. Read from the environment only, never logged.
    #[arg(skip = AdminToken::from_env())]
    pub admin_token: Option<AdminToken>,
}

/// How log lines are written (parsed by clap: `human` or `json`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    /// Human-readable lines.
    Human,
    /// One JSON object per line.
    Json,
}

/// The admin bearer token; its `Debug` never shows the value.
#[derive(Clone, PartialEq, Eq)]
pub struct AdminToken(String);

impl AdminToken {
    /// Name of the environment variable the token is read from.
    pub const ENV: &'static str = "EVOMOTION_ADMIN_TOKEN";

    /// Wraps a token; an empty string means no token.
    pub fn new(token: impl Into<String>) -> Option<Self> {
        let token = token.into();
        (!token.is_empty()).then_some(Self(token))
    }

    /// Reads [`Self::ENV`]; unset or empty means no token.
    pub fn from_env() -> Option<Self> {
        std::env::var(Self::ENV).ok().and_then(Self::new)
    }

    /// The secret itself, for the constant-time comparison only.
    pub fn expose(&self) -> &str {
        &self.0
    }
}

impl fmt::Debug for AdminToken {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("AdminToken(<redacted>)")
    }
}

/// A configuration value that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// A count or size that must be at least some minimum is smaller.
    #[error("{name} must be at least {min}, got {got}")]
    TooSmall {
        /// The flag.
        name: &'static str,
        /// The smallest accepted value.
        min: u64,
        /// The value given.
        got: u64,
    },
    /// A count or size that must be at most some maximum is larger.
    #[error("{name} must be at most {max}, got {got}")]
    TooLarge {
        /// The flag.
        name: &'static str,
        /// The largest accepted value.
        max: u64,
        /// The value given.
        got: u64,
    },
    /// `--job-nice` is outside 0..=19.
    #[error("job nice value must be within 0..=19, got {got}")]
    Nice {
        /// The value given.
        got: i32,
    },
    /// A timeout is outside its bounds or not a number.
    #[error(
        "{name} must be a number of seconds from {MIN_TIMEOUT_SECS} to {MAX_TIMEOUT_SECS}, got {got}"
    )]
    Timeout {
        /// The flag.
        name: &'static str,
        /// The value given.
        got: f64,
    },
    /// `--job-lease-secs` is outside 1..=3600 or not a number.
    #[error("--job-lease-secs must be a number of seconds from 1 to 3600, got {got}")]
    LeaseSecs {
        /// The value given.
        got: f64,
    },
    /// The admin token is too short to be a secret.
    #[error("{} must be at least 16 characters long", AdminToken::ENV)]
    ShortToken,
    /// The admin token starts or ends with whitespace, which no `Authorization` header can carry
    /// (the header value is trimmed), so it could never match.
    #[error(
        "{} starts or ends with whitespace, which no Authorization header can carry; remove it",
        AdminToken::ENV
    )]
    TokenWhitespace,
    /// A fleet (`--store postgres://…`) without an admin token: its replicas sit behind a load
    /// balancer, which connects from loopback or the pod network, so "loopback only" would admit
    /// every client of the balancer.
    #[error(
        "a fleet (--store postgres://…) needs an admin token: its replicas are reached through a \
         load balancer, so the loopback-only rule cannot tell an operator from any other client; \
         set {} (at least 16 characters) on every replica",
        AdminToken::ENV
    )]
    FleetWithoutToken,
}

impl Config {
    /// The defaults, with the snapshot directory `dir`, port 0 on loopback and no admin token:
    /// what tests and embedders start from.
    pub fn for_dir(dir: impl Into<PathBuf>) -> Self {
        Self {
            addr: SocketAddr::from(([127, 0, 0, 1], 0)),
            snapshot_dir: dir.into(),
            snapshot: None,
            store: None,
            job_lease_secs: 30.0,
            job_queue: DEFAULT_JOB_QUEUE,
            job_workers: DEFAULT_JOB_WORKERS,
            evolve_threads: DEFAULT_EVOLVE_THREADS,
            max_generations: crate::evolve::MAX_GENERATIONS,
            job_nice: DEFAULT_JOB_NICE,
            body_limit_bytes: DEFAULT_BODY_LIMIT_BYTES,
            upload_limit_bytes: DEFAULT_UPLOAD_LIMIT_BYTES,
            request_timeout_secs: DEFAULT_REQUEST_TIMEOUT_SECS,
            header_timeout_secs: DEFAULT_HEADER_TIMEOUT_SECS,
            shutdown_grace_secs: DEFAULT_SHUTDOWN_GRACE_SECS,
            drain_secs: 0,
            generate_concurrency: 0,
            max_connections: 0,
            max_event_streams: 256,
            max_event_streams_per_job: 16,
            upload_concurrency: 2,
            upload_memory_bytes: DEFAULT_UPLOAD_MEMORY_BYTES,
            log_format: LogFormat::Human,
            admin_token: None,
        }
    }

    /// `--generate-concurrency`, with 0 resolved to one more than the cores.
    pub fn effective_generate_concurrency(&self) -> usize {
        match self.generate_concurrency {
            0 => std::thread::available_parallelism().map_or(2, |n| n.get()) + 1,
            n => n,
        }
    }

    /// Checks every value against its bounds.
    ///
    /// # Errors
    /// The first value out of bounds, by flag name.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let at_least = |name, min: u64, got: u64| {
            if got < min {
                Err(ConfigError::TooSmall { name, min, got })
            } else {
                Ok(())
            }
        };
        let at_most = |name, max: u64, got: u64| {
            if got > max {
                Err(ConfigError::TooLarge { name, max, got })
            } else {
                Ok(())
            }
        };
        at_least("--job-workers", 1, self.job_workers as u64)?;
        at_most("--job-workers", 64, self.job_workers as u64)?;
        at_most("--job-queue", 1024, self.job_queue as u64)?;
        at_least("--max-generations", 1, u64::from(self.max_generations))?;
        at_most(
            "--max-generations",
            u64::from(crate::evolve::MAX_GENERATIONS),
            u64::from(self.max_generations),
        )?;
        at_least("--evolve-threads", 1, self.evolve_threads as u64)?;
        at_most(
            "--generate-concurrency",
            1024,
            self.generate_concurrency as u64,
        )?;
        at_most("--evolve-threads", 256, self.evolve_threads as u64)?;
        at_least("--body-limit-bytes", 1024, self.body_limit_bytes as u64)?;
        at_least("--upload-limit-bytes", 1024, self.upload_limit_bytes as u64)?;
        for (name, got) in [
            ("--request-timeout-secs", self.request_timeout_secs),
            ("--header-timeout-secs", self.header_timeout_secs),
        ] {
            if !(got.is_finite() && (MIN_TIMEOUT_SECS..=MAX_TIMEOUT_SECS).contains(&got)) {
                return Err(ConfigError::Timeout { name, got });
            }
        }
        at_most("--shutdown-grace-secs", 3600, self.shutdown_grace_secs)?;
        at_most("--drain-secs", 3600, self.drain_secs)?;
        if !(self.job_lease_secs.is_finite() && (1.0..=3600.0).contains(&self.job_lease_secs)) {
            return Err(ConfigError::LeaseSecs {
                got: self.job_lease_secs,
            });
        }
        if !(0..=19).contains(&self.job_nice) {
            return Err(ConfigError::Nice { got: self.job_nice });
        }
        at_least(
            "--max-event-streams-per-job",
            1,
            self.max_event_streams_per_job as u64,
        )?;
        at_least("--max-event-streams", 1, self.max_event_streams as u64)?;
        at_least("--upload-concurrency", 1, self.upload_concurrency as u64)?;
        at_most("--upload-concurrency", 64, self.upload_concurrency as u64)?;
        at_least("--upload-memory-bytes", 1 << 20, self.upload_memory_bytes)?;
        if let Some(token) = &self.admin_token {
            if token.expose().trim() != token.expose() {
                return Err(ConfigError::TokenWhitespace);
            }
            if token.expose().len() < 16 {
                return Err(ConfigError::ShortToken);
            }
        }
        if self.admin_token.is_none()
            && matches!(
                crate::fleet::StoreUrl::parse(self.store.as_deref(), &self.snapshot_dir),
                crate::fleet::StoreUrl::Postgres(_)
            )
        {
            return Err(ConfigError::FleetWithoutToken);
        }
        Ok(())
    }

    /// The request timeout.
    ///
    /// # Panics
    /// If the value is negative or not finite (which [`Config::validate`] refuses).
    pub fn request_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.request_timeout_secs)
    }

    /// The header (and keep-alive idle) timeout.
    ///
    /// # Panics
    /// If the value is negative or not finite (which [`Config::validate`] refuses).
    pub fn header_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.header_timeout_secs)
    }

    /// How long shutdown waits.
    pub fn shutdown_grace(&self) -> Duration {
        Duration::from_secs(self.shutdown_grace_secs)
    }

    /// How long the service drains (still serving, not ready) before it stops accepting.
    pub fn drain(&self) -> Duration {
        Duration::from_secs(self.drain_secs)
    }

    /// The effective configuration as one JSON object for the start-up log line; the admin token
    /// appears only as whether it is set.
    pub fn summary(&self) -> serde_json::Value {
        serde_json::json!({
            "addr": self.addr.to_string(),
            "snapshot_dir": self.snapshot_dir.display().to_string(),
            "snapshot": self.snapshot,
            "store": crate::fleet::StoreUrl::describe(self.store.as_deref()),
            "job_lease_secs": self.job_lease_secs,
            "job_queue": self.job_queue,
            "job_workers": self.job_workers,
            "evolve_threads": self.evolve_threads,
            "max_generations": self.max_generations,
            "job_nice": self.job_nice,
            "body_limit_bytes": self.body_limit_bytes,
            "upload_limit_bytes": self.upload_limit_bytes,
            "request_timeout_secs": self.request_timeout_secs,
            "header_timeout_secs": self.header_timeout_secs,
            "shutdown_grace_secs": self.shutdown_grace_secs,
            "drain_secs": self.drain_secs,
            "generate_concurrency": self.effective_generate_concurrency(),
            "max_connections": self.max_connections,
            "max_event_streams": self.max_event_streams,
            "max_event_streams_per_job": self.max_event_streams_per_job,
            "upload_concurrency": self.upload_concurrency,
            "upload_memory_bytes": self.upload_memory_bytes,
            "log_format": format!("{:?}", self.log_format).to_lowercase(),
            "admin_token_set": self.admin_token.is_some(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_summary_hides_the_token() {
        let mut config = Config::for_dir("x");
        config.admin_token = AdminToken::new("a-very-secret-token-value");
        config.validate().expect("defaults are valid");
        let text = config.summary().to_string();
        assert!(!text.contains("a-very-secret-token-value"));
        assert!(text.contains("\"admin_token_set\":true"));
        assert!(!format!("{config:?}").contains("a-very-secret-token-value"));
    }

    #[test]
    fn out_of_range_values_name_their_flag() {
        let mut config = Config::for_dir("x");
        config.job_workers = 0;
        let err = config.validate().unwrap_err().to_string();
        assert!(err.contains("--job-workers"), "{err}");
        let mut config = Config::for_dir("x");
        config.job_nice = 25;
        assert!(matches!(
            config.validate(),
            Err(ConfigError::Nice { got: 25 })
        ));
        let mut config = Config::for_dir("x");
        config.admin_token = AdminToken::new("short");
        assert!(matches!(config.validate(), Err(ConfigError::ShortToken)));
        for padded in [" a-very-secret-token-value", "a-very-secret-token-value\n"] {
            config.admin_token = AdminToken::new(padded);
            assert!(
                matches!(config.validate(), Err(ConfigError::TokenWhitespace)),
                "{padded:?} is refused"
            );
        }
        let mut config = Config::for_dir("x");
        config.generate_concurrency = 5000;
        let err = config.validate().unwrap_err().to_string();
        assert!(err.contains("--generate-concurrency"), "{err}");
        let mut config = Config::for_dir("x");
        config.drain_secs = 3601;
        let err = config.validate().unwrap_err().to_string();
        assert!(err.contains("--drain-secs"), "{err}");
    }

    #[test]
    fn a_fleet_needs_an_admin_token_and_a_directory_store_does_not() {
        let mut config = Config::for_dir("x");
        config.store = Some("postgres://evomotion@127.0.0.1/evomotion".into());
        let err = config.validate().unwrap_err();
        assert!(matches!(err, ConfigError::FleetWithoutToken), "{err}");
        assert!(err.to_string().contains(AdminToken::ENV), "{err}");
        config.admin_token = AdminToken::new("a-very-secret-token-value");
        config.validate().expect("a fleet with a token is valid");
        let mut config = Config::for_dir("x");
        config.store = Some("/var/lib/evomotion/snapshots".into());
        config.validate().expect("a directory store needs no token");
    }

    #[test]
    fn generate_concurrency_zero_means_one_more_than_the_cores() {
        let mut config = Config::for_dir("x");
        let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
        assert_eq!(config.effective_generate_concurrency(), cores + 1);
        assert_eq!(config.summary()["generate_concurrency"], cores + 1);
        config.generate_concurrency = 1;
        assert_eq!(config.effective_generate_concurrency(), 1);
    }

    #[test]
    fn request_timeout_takes_fractions_and_refuses_what_is_not_a_usable_duration() {
        let mut config = Config::for_dir("x");
        config.request_timeout_secs = 0.25;
        config
            .validate()
            .expect("a quarter second is a usable timeout");
        assert_eq!(config.request_timeout(), Duration::from_millis(250));
        for bad in [0.0, 0.001, -1.0, 3601.0, f64::NAN, f64::INFINITY] {
            config.request_timeout_secs = bad;
            let err = config.validate().expect_err("refused");
            assert!(matches!(err, ConfigError::Timeout { .. }), "{bad}: {err}");
            assert!(err.to_string().contains("--request-timeout-secs"), "{err}");
        }
        config.request_timeout_secs = 1.0;
        config.header_timeout_secs = -0.5;
        let err = config.validate().expect_err("refused");
        assert!(err.to_string().contains("--header-timeout-secs"), "{err}");
    }

    #[test]
    fn log_format_parses_only_known_names() {
        use clap::ValueEnum;
        assert_eq!(LogFormat::from_str("json", false).unwrap(), LogFormat::Json);
        assert!(LogFormat::from_str("xml", false).is_err());
        assert_eq!(AdminToken::new(""), None);
    }
}
