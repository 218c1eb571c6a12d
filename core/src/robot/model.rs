//! [`RobotModel`]: the immutable description of one serial chain (joints, placements, inertias,
//! limits, frames), built from URDF by [`RobotModel::from_urdf_str`] / [`RobotModel::from_urdf_file`].
//!
//! Body `i` is the rigid body moved by chain joint `i` (0-based, base to tip); its frame is the joint's
//! child frame. Fixed joints are folded into the body they hang from, as are links off the chain
//! (side branches, links beyond the tip), whose own joints are held at zero. `nq == nv` (every
//! supported joint has one coordinate), defined once here.

use super::data::RobotData;
use super::spatial::{Inertia, M3, V3};
use std::collections::HashMap;

/// The kind of a chain joint.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JointKind {
    /// Rotation about the axis, within position limits.
    Revolute,
    /// Rotation about the axis without position limits.
    Continuous,
    /// Translation along the axis.
    Prismatic,
}

impl JointKind {
    /// The URDF spelling: `revolute`, `continuous` or `prismatic`.
    pub fn as_str(self) -> &'static str {
        match self {
            JointKind::Revolute => "revolute",
            JointKind::Continuous => "continuous",
            JointKind::Prismatic => "prismatic",
        }
    }
    /// Whether the joint translates (otherwise it rotates).
    pub fn is_prismatic(self) -> bool {
        matches!(self, JointKind::Prismatic)
    }
}

/// Identifies a link frame of a model (see [`RobotModel::frame`]); only valid for the model that made it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct FrameId(pub(crate) usize);

impl FrameId {
    /// The frame's index in [`RobotModel::frame_names`].
    pub fn index(self) -> usize {
        self.0
    }
}

/// A rigid transform: `rot` is the child's axes in parent coordinates, `trans` the child origin.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Pose {
    pub rot: M3<f64>,
    pub trans: V3<f64>,
}

impl Pose {
    pub fn identity() -> Self {
        Pose {
            rot: M3::identity(),
            trans: V3::zero(),
        }
    }
    /// `self ∘ o` (o given in self's child frame).
    pub fn compose(&self, o: &Pose) -> Pose {
        Pose {
            rot: self.rot.mul_mat(&o.rot),
            trans: self.trans + self.rot.mul_vec(o.trans),
        }
    }
}

/// One body of the chain.
#[derive(Clone, Debug)]
pub(crate) struct Body {
    /// Joint frame (at zero joint position) in the parent body's frame (or the base link's frame).
    pub placement: Pose,
    /// Unit joint axis in the joint frame.
    pub axis: V3<f64>,
    /// Translating joint.
    pub prismatic: bool,
    /// Whether `placement.rot` is exactly the identity (skips a 3×3 product per pass).
    pub aligned: bool,
    /// [`Body::axis_turn`] of this body, kept so the dynamics' every pass does not test it again.
    pub turn: Option<(usize, f64)>,
    /// Whether `placement.trans` is nonzero (an axis turn's step adds it only then).
    pub offset: bool,
    /// Everything rigidly carried by this body, about its frame origin.
    pub inertia: Inertia,
}

impl Body {
    /// A body without its inertia (added once the links below it are gathered), its
    /// [`Body::turn`] and [`Body::offset`] derived from its joint.
    pub fn new(placement: Pose, axis: V3<f64>, prismatic: bool) -> Body {
        let aligned = placement.rot == M3::identity();
        let mut body = Body {
            placement,
            axis,
            prismatic,
            aligned,
            turn: None,
            offset: placement.trans != V3::zero(),
            inertia: Inertia::default(),
        };
        body.turn = body.axis_turn();
        body
    }

    /// `Some((k, sign))` when the joint is revolute, its frame at zero position is its parent's
    /// (up to translation) and its axis is exactly `sign · e_k`: the joint rotation is an
    /// `AxisTurn`.
    fn axis_turn(&self) -> Option<(usize, f64)> {
        if self.prismatic || !self.aligned {
            return None;
        }
        match self.axis.to_array() {
            [x, 0.0, 0.0] if x.abs() == 1.0 => Some((0, x)),
            [0.0, y, 0.0] if y.abs() == 1.0 => Some((1, y)),
            [0.0, 0.0, z] if z.abs() == 1.0 => Some((2, z)),
            _ => None,
        }
    }
}

/// A link frame rigidly attached to a body (`None`: to the base link).
#[derive(Clone, Debug)]
pub(crate) struct Frame {
    pub name: String,
    pub body: Option<usize>,
    pub pose: Pose,
}

/// The immutable model of a serial chain from a base link to a tip link. `Send + Sync`; share it as
/// `Arc<RobotModel>` and give each thread its own [`RobotData`] from [`RobotModel::make_data`].
#[derive(Clone, Debug)]
pub struct RobotModel {
    pub(crate) robot_name: String,
    pub(crate) base_link: String,
    pub(crate) tip_link: String,
    pub(crate) joint_names: Vec<String>,
    pub(crate) joint_kinds: Vec<JointKind>,
    pub(crate) body_names: Vec<String>,
    /// The links of the path base → tip, base first, each with the number of movable joints above
    /// it on the path (the base has 0, the child of the first movable joint 1, ...).
    pub(crate) chain: Vec<(String, usize)>,
    pub(crate) lower: Vec<f64>,
    pub(crate) upper: Vec<f64>,
    pub(crate) velocity: Vec<f64>,
    pub(crate) effort: Vec<f64>,
    pub(crate) body_mass: Vec<f64>,
    pub(crate) gravity: V3<f64>,
    pub(crate) bodies: Vec<Body>,
    pub(crate) frames: Vec<Frame>,
    pub(crate) frame_lookup: HashMap<String, usize>,
    pub(crate) tip_frame: usize,
    pub(crate) urdf: String,
}

/// Standard gravity used for every model (m/s²), along −z of the base link frame.
pub const GRAVITY: f64 = 9.81;
/// Round-off slack of every joint-limit check on stored or computed motions, rad or m (the one
/// tolerance: snapshots, generation, evolution and demonstrations all check limits with it).
pub const LIMIT_TOLERANCE: f64 = 1e-9;

impl RobotModel {
    /// The default robot (`robots/mahru_like_arm.urdf`, `base_link` → `r_fingertip`, 7 joints).
    pub fn default_robot() -> RobotModel {
        super::RobotProfile::default_robot().model
    }

    /// Number of velocity coordinates (equals `nq`: each chain joint has one).
    pub fn nv(&self) -> usize {
        self.bodies.len()
    }
    /// Number of configuration coordinates (equals [`nv`](Self::nv)).
    pub fn nq(&self) -> usize {
        self.bodies.len()
    }
    /// The `<robot name>` of the URDF.
    pub fn robot_name(&self) -> &str {
        &self.robot_name
    }
    /// The base link (fixed; its frame is the base frame of every result).
    pub fn base_link(&self) -> &str {
        &self.base_link
    }
    /// The tip link.
    pub fn tip_link(&self) -> &str {
        &self.tip_link
    }
    /// The URDF text the model was built from.
    pub fn urdf(&self) -> &str {
        &self.urdf
    }
    /// Chain joint names, base to tip.
    pub fn joint_names(&self) -> &[String] {
        &self.joint_names
    }
    /// Chain joint kinds, base to tip.
    pub fn joint_kinds(&self) -> &[JointKind] {
        &self.joint_kinds
    }
    /// Name of the link each chain joint moves (its child link), base to tip.
    pub fn body_names(&self) -> &[String] {
        &self.body_names
    }

    /// The links on the path from the base to the tip, base first (fixed-joint links included; side
    /// branches riding along as payload are not on it).
    pub fn chain_links(&self) -> Vec<&str> {
        self.chain.iter().map(|(l, _)| l.as_str()).collect()
    }

    /// How many movable joints lie on the path between the base and `link` (0 for the base or a link
    /// off the path).
    pub fn movable_joints_above(&self, link: &str) -> usize {
        self.chain
            .iter()
            .find(|(l, _)| l == link)
            .map_or(0, |&(_, n)| n)
    }
    /// Lower position limits (rad or m); `-inf` for continuous joints or absent limits.
    pub fn lower_limits(&self) -> &[f64] {
        &self.lower
    }
    /// Upper position limits (rad or m); `+inf` for continuous joints or absent limits.
    pub fn upper_limits(&self) -> &[f64] {
        &self.upper
    }
    /// Velocity limits (rad/s or m/s) from `<limit velocity>`; `inf` if absent or 0.
    pub fn velocity_limits(&self) -> &[f64] {
        &self.velocity
    }
    /// Effort limits (N·m or N) from `<limit effort>`; `inf` if absent or 0.
    pub fn effort_limits(&self) -> &[f64] {
        &self.effort
    }
    /// Mass carried by each body (its link plus everything folded into it), kg.
    pub fn body_masses(&self) -> &[f64] {
        &self.body_mass
    }
    /// Total moving mass (sum of [`body_masses`](Self::body_masses)), kg.
    pub fn total_moving_mass(&self) -> f64 {
        self.body_mass.iter().sum()
    }
    /// Centre of mass of body `i` in its own frame (origin for a massless body).
    ///
    /// # Panics
    /// If `i >= nv()`.
    pub fn body_com(&self, i: usize) -> nalgebra::Vector3<f64> {
        let inertia = &self.bodies[i].inertia;
        if inertia.mass > 0.0 {
            (inertia.first_moment * (1.0 / inertia.mass)).to_na()
        } else {
            nalgebra::Vector3::zeros()
        }
    }
    /// Rotational inertia of body `i` about its own frame origin, in its frame (kg·m²).
    ///
    /// # Panics
    /// If `i >= nv()`.
    pub fn body_inertia_about_origin(&self, i: usize) -> nalgebra::Matrix3<f64> {
        self.bodies[i].inertia.rotational.to_na()
    }
    /// Gravity acceleration in the base link frame: `(0, 0, -9.81)` unless changed by
    /// [`with_gravity`](Self::with_gravity).
    pub fn gravity(&self) -> nalgebra::Vector3<f64> {
        self.gravity.to_na()
    }
    /// The same model under another gravity vector (e.g. zero, to get pure inertial torques).
    pub fn with_gravity(mut self, gravity: nalgebra::Vector3<f64>) -> RobotModel {
        self.gravity = V3::from_na(&gravity);
        self
    }
    /// The frame of a link rigidly attached to a chain body or to the base link (any link below
    /// the base in the URDF tree), or `None` if there is no such link.
    pub fn frame(&self, link: &str) -> Option<FrameId> {
        self.frame_lookup.get(link).map(|&i| FrameId(i))
    }
    /// Names of all frames, indexed by [`FrameId::index`].
    pub fn frame_names(&self) -> impl Iterator<Item = &str> {
        self.frames.iter().map(|f| f.name.as_str())
    }
    /// The tip link's frame.
    pub fn tip_frame(&self) -> FrameId {
        FrameId(self.tip_frame)
    }
    /// The chain body a frame is attached to (`None`: the fixed base).
    pub fn frame_body(&self, frame: FrameId) -> Option<usize> {
        self.frames[frame.0].body
    }
    /// Fresh scratch data for this model.
    pub fn make_data(&self) -> RobotData {
        RobotData::new(self)
    }
    /// Clamps `q` into the position limits in place.
    pub fn clamp_to_limits(&self, q: &mut [f64]) {
        for ((x, lo), hi) in q.iter_mut().zip(&self.lower).zip(&self.upper) {
            *x = x.clamp(*lo, *hi);
        }
    }
    /// How far `q` lies outside joint `j`'s position limits (rad or m; zero or negative inside).
    pub fn limit_excess(&self, j: usize, q: f64) -> f64 {
        (self.lower[j] - q).max(q - self.upper[j])
    }
    /// Whether `q` is within joint `j`'s position limits up to [`LIMIT_TOLERANCE`] (false for NaN).
    pub fn within_joint_limits(&self, j: usize, q: f64) -> bool {
        q >= self.lower[j] - LIMIT_TOLERANCE && q <= self.upper[j] + LIMIT_TOLERANCE
    }
    /// Whether `q` (of length `nv`) lies within the position limits.
    pub fn posture_within_limits(&self, q: &[f64]) -> bool {
        q.len() == self.nv()
            && q.iter()
                .zip(&self.lower)
                .zip(&self.upper)
                .all(|((x, lo), hi)| *x >= *lo && *x <= *hi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn model_is_send_and_sync() {
        fn check<T: Send + Sync>() {}
        check::<RobotModel>();
    }

    #[test]
    fn default_robot_has_the_seven_arm_joints_in_chain_order() {
        let model = RobotModel::default_robot();
        assert_eq!(model.nv(), 7);
        assert_eq!(
            model.joint_names(),
            [
                "waist_yaw",
                "r_shoulder_pitch",
                "r_shoulder_roll",
                "r_shoulder_yaw",
                "r_elbow_pitch",
                "r_wrist_yaw",
                "r_wrist_pitch"
            ]
        );
        // torso 28.71 + 3 · 0.01 + 1.761 + 1.053 + 0.397 kg; the base link is not moving mass
        assert!((model.total_moving_mass() - (28.71 + 0.03 + 1.761 + 1.053 + 0.397)).abs() < 1e-12);
        assert!(model.frame("r_palm").is_some());
        assert!(model.frame("world").is_none());
    }
}
