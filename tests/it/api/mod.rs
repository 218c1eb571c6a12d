//! Integration tests against a real server on an ephemeral port (see helpers.rs).

mod auth;
mod contract;
mod errors;
mod generate;
mod helpers;
mod hot_swap;
mod jobs;
mod priority;
pub mod process;
mod regressions;
mod report;
mod restart;
mod schema;
mod shutdown;
mod timeout;
