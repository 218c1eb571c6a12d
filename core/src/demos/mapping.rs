//! From the human body frame to the robot's base frame: shoulder-relative, scaled, rotated, placed.
//!
//! For a point `p` (elbow, wrist or fingertip) of a frame whose reaching-shoulder centre is `s`, both
//! in the trial's body frame (x right, y forward, z up; metres):
//!
//! ```text
//! p_base = shoulder_base + k · R · (p − s),   R = [[0, 1, 0], [−1, 0, 0], [0, 0, 1]],
//! k = robot shoulder–wrist length / subject shoulder–wrist length
//! ```
//!
//! - **Shoulder-relative, per frame.** The robot's shoulder cannot translate, so the human shoulder's
//!   own motion during the reach (protraction and elevation of the shoulder girdle, about 2–3 cm in a
//!   forward reach) is removed frame by frame: the robot reproduces the arm's motion about the
//!   shoulder, not the girdle's. The cost is that the scaled reach is that much shorter than the
//!   human's reach measured from the trunk.
//! - **Scale.** One factor for all three points, the ratio of shoulder–wrist lengths. The subject's
//!   length is the *modelled* one (mean shoulder-centre–elbow-centre plus elbow-centre–wrist-centre
//!   distance, from the same joint centres that are tracked), not the tape-measured segment lengths,
//!   which use other landmarks and differ from the modelled ones by up to 6 cm. So the scaled elbow and
//!   wrist lie, on average, exactly at the robot's segment-length sum from its shoulder.
//! - **Rotation.** `R` is a rotation by −90° about z: body forward (+y) becomes base +x, body right
//!   (+x) becomes base −y (base +y is left), up stays up (det R = +1).
//! - **Placement.** `shoulder_base` is the profile's `[placement] shoulder` when it gives one, else
//!   the robot's shoulder point (the origin of the profile's shoulder link) at its rest posture
//!   (`robot::RobotProfile::shoulder_point`).

use nalgebra::{Matrix3, Vector3};

use super::DemosError;

/// The rotation from the body frame (x right, y forward, z up) to the robot base frame
/// (x forward, y left, z up).
pub fn base_from_body() -> Matrix3<f64> {
    Matrix3::new(0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0)
}

/// The per-trial map from body-frame points to robot base-frame targets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmMapping {
    /// Scale factor k (robot shoulder–wrist / subject shoulder–wrist), dimensionless.
    pub scale: f64,
    /// The robot's shoulder point in the base frame, m.
    pub shoulder_base: Vector3<f64>,
    /// Which way the people face in the base frame: a rotation about the base z axis applied after
    /// `R`, rad (0: body forward is base +x).
    pub yaw: f64,
}

impl ArmMapping {
    /// A mapping from the two shoulder–wrist lengths (m) and the robot's shoulder point.
    ///
    /// # Errors
    /// [`DemosError::BadLength`] if a length is not positive and finite.
    pub fn new(
        robot_shoulder_wrist: f64,
        subject_shoulder_wrist: f64,
        shoulder_base: Vector3<f64>,
    ) -> Result<Self, DemosError> {
        for (what, value) in [
            ("robot shoulder-wrist", robot_shoulder_wrist),
            ("subject shoulder-wrist", subject_shoulder_wrist),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(DemosError::BadLength { what, value });
            }
        }
        Ok(ArmMapping {
            scale: robot_shoulder_wrist / subject_shoulder_wrist,
            shoulder_base,
            yaw: 0.0,
        })
    }

    /// The same mapping with the people facing `yaw` (rad about base z; see [`ArmMapping::yaw`]).
    pub fn facing(self, yaw: f64) -> Self {
        ArmMapping { yaw, ..self }
    }

    /// The rotation from the body frame to the base frame: `Rz(yaw) · R`.
    pub fn rotation(&self) -> Matrix3<f64> {
        if self.yaw == 0.0 {
            base_from_body()
        } else {
            *nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), self.yaw).matrix()
                * base_from_body()
        }
    }

    /// Maps a body-frame point `point` of a frame whose reaching shoulder is at `shoulder` (both m,
    /// body frame) to the robot base frame.
    pub fn map(&self, point: &Vector3<f64>, shoulder: &Vector3<f64>) -> Vector3<f64> {
        self.shoulder_base + self.rotation() * ((point - shoulder) * self.scale)
    }

    /// The inverse of [`ArmMapping::map`] for a base-frame point, given the frame's body-frame shoulder.
    pub fn unmap(&self, point_base: &Vector3<f64>, shoulder: &Vector3<f64>) -> Vector3<f64> {
        shoulder + self.rotation().transpose() * ((point_base - self.shoulder_base) / self.scale)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_frame_mapping_matches_a_hand_computed_case() {
        // Subject shoulder-wrist 0.93 m, robot 0.465 m: k = 0.5 exactly.
        // Robot shoulder (0, -0.15, 0.33). Body point (0.10, 0.60, -0.30), shoulder (0.19, 0.02, -0.02):
        //   p - s = (-0.09, 0.58, -0.28); scaled: (-0.045, 0.29, -0.14)
        //   rotated (x_base = y_body, y_base = -x_body, z = z): (0.29, 0.045, -0.14)
        //   placed: (0.29, -0.105, 0.19)
        let m = ArmMapping::new(0.465, 0.93, Vector3::new(0.0, -0.15, 0.33)).expect("lengths");
        assert!((m.scale - 0.5).abs() < 1e-15);
        let p = m.map(
            &Vector3::new(0.10, 0.60, -0.30),
            &Vector3::new(0.19, 0.02, -0.02),
        );
        let expected = Vector3::new(0.29, -0.105, 0.19);
        assert!((p - expected).norm() < 1e-12, "{p:?}");
    }

    #[test]
    fn body_axes_go_to_the_right_base_axes() {
        let r = base_from_body();
        // right -> -y (base y is left), forward -> +x, up -> +z
        assert_eq!(r * Vector3::x(), -Vector3::y());
        assert_eq!(r * Vector3::y(), Vector3::x());
        assert_eq!(r * Vector3::z(), Vector3::z());
        assert!((r.determinant() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn facing_half_a_turn_sends_forward_to_minus_x_and_right_to_plus_y() {
        let m = ArmMapping::new(0.5, 0.5, Vector3::zeros())
            .expect("lengths")
            .facing(std::f64::consts::PI);
        let forward = m.map(&Vector3::y(), &Vector3::zeros());
        let right = m.map(&Vector3::x(), &Vector3::zeros());
        assert!((forward + Vector3::x()).norm() < 1e-12, "{forward:?}");
        assert!((right - Vector3::y()).norm() < 1e-12, "{right:?}");
        let p = Vector3::new(0.1, 0.4, -0.2);
        assert!((m.unmap(&m.map(&p, &Vector3::zeros()), &Vector3::zeros()) - p).norm() < 1e-12);
    }

    #[test]
    fn unmap_inverts_map() {
        let m = ArmMapping::new(0.465, 0.551, Vector3::new(0.0, -0.15, 0.33)).expect("lengths");
        let s = Vector3::new(0.18, 0.01, -0.015);
        let p = Vector3::new(-0.12, 0.52, -0.29);
        assert!((m.unmap(&m.map(&p, &s), &s) - p).norm() < 1e-12);
    }

    #[test]
    fn a_bad_length_is_refused() {
        assert!(matches!(
            ArmMapping::new(0.465, 0.0, Vector3::zeros()),
            Err(DemosError::BadLength { .. })
        ));
        assert!(ArmMapping::new(f64::NAN, 0.5, Vector3::zeros()).is_err());
    }
}
