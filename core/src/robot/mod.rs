//! Rigid-body model of a serial chain read from URDF: kinematics, inverse dynamics and derivatives.
//!
//! Pinocchio's split: an immutable [`RobotModel`] (built from URDF, `Send + Sync`, shared as
//! `Arc<RobotModel>`), a reusable [`RobotData`] holding every intermediate (from
//! [`RobotModel::make_data`]), and free functions `algo(&model, &mut data, inputs)` that check
//! lengths and finiteness first and allocate nothing on the hot path.
//!
//! Conventions: SI units; every result is in the base link frame; gravity is 9.81 m/s² along −z of
//! the base link frame; joint vectors have length `nv` (= `nq`, one coordinate per revolute,
//! continuous or prismatic joint) in base-to-tip order ([`RobotModel::joint_names`]); `q` positions
//! (rad or m), `v` = q̇, `a` = q̈, τ in N·m (N for prismatic joints). Jacobians are 6×nv, rows 0..3
//! linear and 3..6 angular velocity, at the frame origin.
//!
//! ```
//! use evomotion_core::robot::{RobotModel, rnea, tip_position};
//! let model = RobotModel::default_robot();
//! let mut data = model.make_data();
//! let q = [0.0; 7];
//! let p = tip_position(&model, &mut data, &q).unwrap();
//! // arm hanging straight down from the shoulder at (0, −0.15, 0.33): 0.240 + 0.225 + 0.1515 m
//! assert!((p - nalgebra::Vector3::new(0.0, -0.15, 0.33 - 0.6165)).norm() < 1e-12);
//! let tau = rnea(&model, &mut data, &q, &[0.0; 7], &[0.0; 7]).unwrap();
//! assert_eq!(tau.len(), 7);
//! ```

pub mod algorithms;
pub mod data;
pub mod dual;
pub mod error;
pub mod fingertip;
pub mod model;
pub mod profile;
pub mod spatial;
mod urdf;

pub use algorithms::{
    IkOptions, IkSolution, forward_kinematics, frame_jacobian, frame_position, frame_rotation,
    gravity_torques, inverse_kinematics, mass_matrix, mechanical_energy, rnea, rnea_derivative,
    rnea_many, rnea_partials, tip_jacobian, tip_position,
};
pub use data::RobotData;
pub use dual::{Dual, Real};
pub use error::{RobotError, UrdfError};
pub use model::{FrameId, GRAVITY, JointKind, LIMIT_TOLERANCE, RobotModel};
pub use profile::{
    ArmLinks, DEFAULT_PROFILE, DEFAULT_PROFILE_PATH, DEFAULT_URDF, Placement, ProfileError,
    RobotProfile, TrackWeights,
};
