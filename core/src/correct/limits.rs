//! The hard-limit check of a whole motion: positions at every knot and velocities at every knot.

use crate::motion::{GRID_SAMPLES, Interpolant, Trajectory};
use crate::robot::{LIMIT_TOLERANCE, RobotModel};

/// True if every sample is within the joint limits and every knot velocity within the velocity
/// limits, both to [`LIMIT_TOLERANCE`] (rad, rad/s).
#[must_use]
pub fn trajectory_within_limits(model: &RobotModel, trajectory: &Trajectory) -> bool {
    let d1 = Interpolant::grid().d1();
    let vmax = model.velocity_limits();
    for (j, &vmax) in vmax.iter().enumerate().take(trajectory.nv()) {
        let path = trajectory.joint_path(j);
        if path.iter().any(|&q| !model.within_joint_limits(j, q)) {
            return false;
        }
        if has_velocity_limit(vmax) {
            for k in 0..GRID_SAMPLES {
                let v: f64 = (0..GRID_SAMPLES).map(|l| d1[(k, l)] * path[l]).sum::<f64>()
                    / trajectory.duration();
                if v.abs() > vmax + LIMIT_TOLERANCE {
                    return false;
                }
            }
        }
    }
    true
}

/// A velocity limit is enforced only if positive and finite (URDF `velocity="0"` means unspecified).
pub(crate) fn has_velocity_limit(v: f64) -> bool {
    v.is_finite() && v > 0.0
}
