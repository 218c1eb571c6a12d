//! The algorithms over a [`RobotModel`](crate::robot::RobotModel) and its
//! [`RobotData`](crate::robot::RobotData): free functions `algo(model, &mut data, inputs)` that check
//! their inputs, run named passes and leave their results in the data.

mod crba;
mod energy;
mod ik;
mod kinematics;
mod partials;
mod rnea;

pub use crba::mass_matrix;
pub use energy::mechanical_energy;
pub(crate) use ik::IkScratch;
pub use ik::{IkOptions, IkSolution, inverse_kinematics};
pub use kinematics::{
    forward_kinematics, frame_jacobian, frame_position, frame_rotation, tip_jacobian, tip_position,
};
pub use rnea::{gravity_torques, rnea, rnea_derivative, rnea_many, rnea_partials};
