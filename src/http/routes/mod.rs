//! Route handlers, one module per resource; each is registered in [`super::router`]'s table.

pub mod generate;
pub mod health;
pub mod jobs;
pub mod report;
pub mod snapshots;
