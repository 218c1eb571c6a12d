//! evomotion: human-like, torque-efficient reaching motions for robot arms, from a database of motion
//! primitives that starts as human demonstrations and is evolved offline for low joint torque
//! (see `docs/ARCHITECTURE.md`).
//!
//! The domain core (`robot`, `motion`, `database`, `demos`, `evolve`, `snapshot`, `generate`,
//! `quality`) knows nothing of HTTP; `http` is a thin edge over it, `control` the one control plane
//! (snapshots' storage and activation, evolve jobs) it reaches a snapshot directory or PostgreSQL
//! (`fleet`) through, and `cli` is the command-line front end.

pub mod cli;
pub mod config;
pub mod control;
pub mod correct;
pub mod database;
pub mod demos;
pub mod evolve;
pub mod fleet;
pub mod generate;
pub mod http;
pub mod jobs;
pub mod motion;
pub mod quality;
pub mod report;
pub mod robot;
pub mod snapshot;
pub mod telemetry;
