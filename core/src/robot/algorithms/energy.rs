//! Mechanical energy of the chain: kinetic `½ Σ v_iᵀ I_i v_i` (spatial velocities of the bodies) and
//! potential `−Σ m_i g·c_i` (centres of mass in the base frame, zero at the base origin height).

use crate::robot::data::RobotData;
use crate::robot::error::{RobotError, check_vec};
use crate::robot::model::RobotModel;
use crate::robot::spatial::Motion;

use super::kinematics::{fk_unchecked, joint_transform};

/// `(kinetic, potential)` energy in J at `(q, v = q̇)`, potential relative to the base origin height.
///
/// # Errors
/// [`RobotError::Dimension`] or [`RobotError::NonFinite`] for a bad input.
pub fn mechanical_energy(
    model: &RobotModel,
    data: &mut RobotData,
    q: &[f64],
    v: &[f64],
) -> Result<(f64, f64), RobotError> {
    let n = model.nv();
    check_vec("q", q, n)?;
    check_vec("v", v, n)?;
    fk_unchecked(model, data, q);
    let mut kinetic = 0.0;
    let mut potential = 0.0;
    let mut vel = Motion::<f64>::default();
    for (i, body) in model.bodies.iter().enumerate() {
        let (rot, trans) = joint_transform(body, q[i]);
        vel = vel.to_child(&rot, trans);
        let sq = body.axis * v[i];
        if body.prismatic {
            vel.lin += sq;
        } else {
            vel.ang += sq;
        }
        let inertia = &body.inertia;
        kinetic += 0.5 * vel.dot(&inertia.apply(&vel));
        let pose = &data.world[i];
        let moment = pose.rot.mul_vec(inertia.first_moment) + pose.trans * inertia.mass;
        potential -= model.gravity.dot(moment);
    }
    Ok((kinetic, potential))
}
