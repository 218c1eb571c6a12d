//! Forward kinematics and geometric Jacobians of frames of the chain.
//!
//! All results are in the base link frame. `forward_kinematics` composes, base to tip, each body's
//! joint placement with its joint motion (rotation about the unit axis by `q_i`, or translation
//! along it); O(n). The Jacobian of a frame attached to body `b` has, for each joint `j ≤ b` with
//! base-frame axis `z_j` through body `j`'s origin `p_j`, the column `[z_j × (p − p_j); z_j]`
//! (revolute, continuous) or `[z_j; 0]` (prismatic); columns of joints beyond `b` are zero.

use crate::robot::data::RobotData;
use crate::robot::dual::Real;
use crate::robot::error::{RobotError, check_vec};
use crate::robot::model::{Body, FrameId, Pose, RobotModel};
use crate::robot::spatial::{M3, V3};
use nalgebra::{Matrix6xX, Vector3};

/// Body `i`'s transform relative to its parent at joint coordinate `q`: rotation parent ← body and
/// the body origin in parent coordinates.
#[inline(always)]
pub(crate) fn joint_transform<T: Real>(body: &Body, q: T) -> (M3<T>, V3<T>) {
    let p = &body.placement;
    if body.prismatic {
        let along = p.rot.mul_vec(body.axis);
        (M3::lift(&p.rot), V3::lift(p.trans) + along.times(q))
    } else if body.aligned {
        (M3::axis_angle(body.axis, q), V3::lift(p.trans))
    } else {
        (
            p.rot.mul_mat(&M3::axis_angle(body.axis, q)),
            V3::lift(p.trans),
        )
    }
}

/// Places every body of the chain at configuration `q` (stored in `data`; read with
/// [`frame_position`], [`frame_jacobian`], [`RobotData::body_position`]).
///
/// # Errors
/// [`RobotError::Dimension`] or [`RobotError::NonFinite`] for a bad `q`.
pub fn forward_kinematics(
    model: &RobotModel,
    data: &mut RobotData,
    q: &[f64],
) -> Result<(), RobotError> {
    check_vec("q", q, model.nv())?;
    fk_unchecked(model, data, q);
    Ok(())
}

pub(crate) fn fk_unchecked(model: &RobotModel, data: &mut RobotData, q: &[f64]) {
    let mut parent = Pose::identity();
    for (i, body) in model.bodies.iter().enumerate() {
        let (rot, trans) = joint_transform(body, q[i]);
        parent = parent.compose(&Pose { rot, trans });
        data.world[i] = parent;
    }
}

fn frame_world(model: &RobotModel, data: &RobotData, frame: FrameId) -> Pose {
    let f = &model.frames[frame.0];
    match f.body {
        Some(b) => data.world[b].compose(&f.pose),
        None => f.pose,
    }
}

/// Base-frame position of a frame's origin, from the last [`forward_kinematics`].
///
/// # Panics
/// If `frame` does not belong to `model`.
pub fn frame_position(model: &RobotModel, data: &RobotData, frame: FrameId) -> Vector3<f64> {
    frame_world(model, data, frame).trans.to_na()
}

/// Base-frame orientation of a frame, from the last [`forward_kinematics`].
///
/// # Panics
/// If `frame` does not belong to `model`.
pub fn frame_rotation(
    model: &RobotModel,
    data: &RobotData,
    frame: FrameId,
) -> nalgebra::Matrix3<f64> {
    frame_world(model, data, frame).rot.to_na()
}

/// Geometric Jacobian of a frame at its origin, from the last [`forward_kinematics`]: rows 0..3
/// linear velocity, rows 3..6 angular velocity, both in the base frame; one column per joint.
///
/// # Panics
/// If `frame` does not belong to `model`.
pub fn frame_jacobian<'d>(
    model: &RobotModel,
    data: &'d mut RobotData,
    frame: FrameId,
) -> &'d Matrix6xX<f64> {
    let p = frame_world(model, data, frame).trans;
    let last = model.frames[frame.0].body;
    data.jacobian.fill(0.0);
    if let Some(b) = last {
        for (j, body) in model.bodies.iter().enumerate().take(b + 1) {
            let pose = &data.world[j];
            let z = pose.rot.mul_vec(body.axis);
            let (lin, ang) = if body.prismatic {
                (z, V3::zero())
            } else {
                (z.cross(p - pose.trans), z)
            };
            let mut col = data.jacobian.column_mut(j);
            col[0] = lin.x;
            col[1] = lin.y;
            col[2] = lin.z;
            col[3] = ang.x;
            col[4] = ang.y;
            col[5] = ang.z;
        }
    }
    &data.jacobian
}

/// Base-frame position of the tip link at `q` (runs [`forward_kinematics`]).
///
/// # Errors
/// [`RobotError::Dimension`] or [`RobotError::NonFinite`] for a bad `q`.
pub fn tip_position(
    model: &RobotModel,
    data: &mut RobotData,
    q: &[f64],
) -> Result<Vector3<f64>, RobotError> {
    forward_kinematics(model, data, q)?;
    Ok(frame_position(model, data, model.tip_frame()))
}

/// Geometric Jacobian of the tip link at `q` (runs [`forward_kinematics`]); layout as [`frame_jacobian`].
///
/// # Errors
/// [`RobotError::Dimension`] or [`RobotError::NonFinite`] for a bad `q`.
pub fn tip_jacobian<'d>(
    model: &RobotModel,
    data: &'d mut RobotData,
    q: &[f64],
) -> Result<&'d Matrix6xX<f64>, RobotError> {
    forward_kinematics(model, data, q)?;
    Ok(frame_jacobian(model, data, model.tip_frame()))
}
