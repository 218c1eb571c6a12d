//! evomotion-core: the domain core of evomotion. Human-like, torque-efficient reaching motions for
//! robot arms, from a database of motion primitives that starts as human demonstrations and is
//! evolved offline for low joint torque (see `docs/ARCHITECTURE.md`).
//!
//! It knows nothing of HTTP, async runtimes or PostgreSQL: it does not depend on them, so it
//! cannot name them. Its modules, each importing only those below it:
//!
//! - [`robot`]: the URDF chain, its profile, the dynamics (RNEA, CRBA, partials) and the
//!   kinematics, the fingertip path;
//! - [`motion`]: the 101-knot grid, its spline, the PCA and conditioned bases, the boundary solves
//!   and the motion measures;
//! - [`database`]: primitives, the structures (general, clustered) and the selection;
//! - [`snapshot`]: the versioned, checksummed snapshot file and the snapshot directory;
//! - [`demos`]: from mocap trials to a generation-0 database (retargeting, the whole-trial IK);
//! - [`correct`]: the bounded Gauss–Newton and the torque-aware correction in a hand band;
//! - [`generate`]: one answer to a request, stage by stage;
//! - [`evolve`]: the evolution of a database (the genetic operators, survivors, history);
//! - [`quality`]: the offline evaluations (leave one subject out, unseen people).
//!
//! The service (`evomotion`, the root package) serves it over HTTP and re-exports these modules at
//! its root, so `evomotion::robot::…` names the same items as `evomotion_core::robot::…`.

pub mod correct;
pub mod database;
pub mod demos;
pub mod evolve;
pub mod generate;
pub mod motion;
pub mod quality;
pub mod robot;
pub mod snapshot;
