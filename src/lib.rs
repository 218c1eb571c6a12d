//! evomotion: human-like, torque-efficient reaching motions for robot arms, from a database of motion
//! primitives that starts as human demonstrations and is evolved offline for low joint torque
//! (see `docs/ARCHITECTURE.md`).
//!
//! The domain core (`robot`, `motion`, `database`, `snapshot`, `demos`, `correct`, `generate`,
//! `evolve`, `quality`) is its own crate, `evomotion-core` (`core/`), which does not depend on the
//! web stack; this crate re-exports its modules at its root, so `evomotion::robot::…` names the
//! core's items. Here: `http`, a thin edge over it; `control`, the one control plane (snapshots'
//! storage and activation, evolve jobs) it reaches a snapshot directory or PostgreSQL (`fleet`)
//! through; `jobs`, the evolve jobs' runner and pool; `report`, the written report and its plots;
//! and `cli`, the command-line front end.

pub use evomotion_core::{
    correct, database, demos, evolve, generate, motion, quality, robot, snapshot,
};

pub mod cli;
pub mod config;
pub mod control;
pub mod fleet;
pub mod http;
pub mod jobs;
pub mod report;
pub mod telemetry;
