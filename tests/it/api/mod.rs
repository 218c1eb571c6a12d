//! Integration tests against a real server on an ephemeral port (see helpers.rs).

mod auth;
mod contract;
mod drain;
mod errors;
mod faults;
mod generate;
mod haproxy;
mod helpers;
mod history;
mod hot_swap;
mod jobs;
mod negotiate;
mod priority;
pub mod process;
mod proxy_trust;
mod regressions;
mod report;
mod restart;
mod schema;
mod shutdown;
mod timeout;
