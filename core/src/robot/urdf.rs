//! URDF → [`RobotModel`]: takes the serial chain from a base link down to a tip link.
//!
//! What is used: links' `<inertial>` (origin with rpy, mass, full inertia tensor), joints' type,
//! `<origin>` (xyz, fixed-axis rpy: `R = Rz(y)·Ry(p)·Rx(r)`), `<axis>` (normalised), `<limit>`.
//!
//! What is ignored (it does not change the chain's rigid-body dynamics): `<visual>`, `<collision>`,
//! meshes, materials (these three removed before urdf-rs reads the rest, so nothing in them is
//! validated), `<transmission>`, `<gazebo>` and other tags, `<dynamics>` (damping, friction),
//! `<calibration>`, `<safety_controller>`, and `<mimic>` (a mimic joint on the chain is treated as an
//! independent coordinate; off the chain it is held at zero like every other off-chain joint).
//!
//! Rules: the tip must be a descendant of the base. Revolute, continuous and prismatic joints on the
//! path are the chain joints; fixed joints on the path are folded into the body above them. Every
//! other link below the base (links beyond the tip, side branches, links behind fixed joints) is rigid
//! payload of the chain body it hangs from, with its own joints at zero. Links rigid with the base
//! carry no dynamics (the base is fixed). A link without `<inertial>` is massless. A revolute or
//! prismatic joint on the chain without `<limit>` is refused, as urdfdom refuses it (a continuous
//! joint is the one without position limits); a zero or absent velocity/effort limit means
//! unlimited.

use super::error::UrdfError;
use super::model::{Body, Frame, GRAVITY, JointKind, Pose, RobotModel};
use super::spatial::{Inertia, M3, V3};
use std::collections::{HashMap, HashSet};

fn pose_of(origin: &urdf_rs::Pose, element: impl Fn() -> String) -> Result<Pose, UrdfError> {
    let [x, y, z] = origin.xyz.0;
    let [r, p, w] = origin.rpy.0;
    if ![x, y, z, r, p, w].iter().all(|v| v.is_finite()) {
        return Err(UrdfError::NonFinite { element: element() });
    }
    Ok(Pose {
        rot: M3::from_rpy(r, p, w),
        trans: V3::new(x, y, z),
    })
}

fn kind_name(t: &urdf_rs::JointType) -> &'static str {
    match t {
        urdf_rs::JointType::Revolute => "revolute",
        urdf_rs::JointType::Continuous => "continuous",
        urdf_rs::JointType::Prismatic => "prismatic",
        urdf_rs::JointType::Fixed => "fixed",
        urdf_rs::JointType::Floating => "floating",
        urdf_rs::JointType::Planar => "planar",
        urdf_rs::JointType::Spherical => "spherical",
    }
}

fn list_links(robot: &urdf_rs::Robot) -> String {
    let names: Vec<&str> = robot.links.iter().map(|l| l.name.as_str()).collect();
    if names.len() > 12 {
        format!("{}, ... ({} links)", names[..12].join(", "), names.len())
    } else {
        names.join(", ")
    }
}

/// Inertia of one link (`<inertial>` in link coordinates) expressed about the body origin, given the
/// link's pose in the body frame.
fn link_inertia(link: &urdf_rs::Link, pose: &Pose) -> Result<Inertia, UrdfError> {
    let inertial = &link.inertial;
    let mass = inertial.mass.value;
    let i = &inertial.inertia;
    let values = [mass, i.ixx, i.ixy, i.ixz, i.iyy, i.iyz, i.izz];
    if !values.iter().all(|v| v.is_finite()) {
        return Err(UrdfError::NonFinite {
            element: format!("inertial of link '{}'", link.name),
        });
    }
    if mass < 0.0 {
        return Err(UrdfError::NegativeMass {
            link: link.name.clone(),
            mass,
        });
    }
    let frame = pose.compose(&pose_of(&inertial.origin, || {
        format!("inertial origin of link '{}'", link.name)
    })?);
    let tensor = M3 {
        m: [
            [i.ixx, i.ixy, i.ixz],
            [i.ixy, i.iyy, i.iyz],
            [i.ixz, i.iyz, i.izz],
        ],
    };
    let com = frame.trans;
    Ok(Inertia {
        mass,
        first_moment: com * mass,
        rotational: tensor
            .rotated(&frame.rot)
            .plus(&M3::point_inertia(mass, com)),
    })
}

impl RobotModel {
    /// Builds the chain `base_link` → `tip_link` from URDF text.
    ///
    /// # Errors
    /// [`UrdfError`] naming the problem: unparsable XML, unknown link, no path (the tip is not below
    /// the base), no movable joint, unsupported joint type on the path, zero axis, non-finite number,
    /// negative mass, inverted limits.
    ///
    /// ```
    /// use evomotion_core::robot::RobotModel;
    /// let xml = r#"<robot name="r"><link name="a"/><link name="b"><inertial><mass value="1"/>
    ///   <inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
    ///   <joint name="j" type="continuous"><parent link="a"/><child link="b"/><axis xyz="0 0 2"/></joint>
    ///   </robot>"#;
    /// let model = RobotModel::from_urdf_str(xml, "a", "b").unwrap();
    /// assert_eq!(model.nv(), 1);
    /// assert_eq!(model.joint_names(), ["j"]);
    /// ```
    pub fn from_urdf_str(
        xml: &str,
        base_link: &str,
        tip_link: &str,
    ) -> Result<RobotModel, UrdfError> {
        let (text, without_limit) = without_geometry(xml)?;
        let robot = urdf_rs::read_from_string(&text).map_err(|e| UrdfError::Parse {
            message: e.to_string(),
        })?;
        build(&robot, xml, base_link, tip_link, &without_limit)
    }

    /// Builds the chain `base_link` → `tip_link` from a URDF file.
    ///
    /// # Errors
    /// [`UrdfError::Io`] if the file cannot be read, otherwise as [`from_urdf_str`](Self::from_urdf_str).
    pub fn from_urdf_file(
        path: &std::path::Path,
        base_link: &str,
        tip_link: &str,
    ) -> Result<RobotModel, UrdfError> {
        let xml = std::fs::read_to_string(path).map_err(|source| UrdfError::Io {
            path: path.display().to_string(),
            source,
        })?;
        RobotModel::from_urdf_str(&xml, base_link, tip_link)
    }
}

/// The URDF text without what the model ignores and urdf-rs would still validate: each link's
/// `<visual>` and `<collision>` and the robot's `<material>`s. urdf-rs refuses some geometry that
/// urdfdom (ROS, Pinocchio) accepts, e.g. the `<texture />` without a filename in every visual
/// material of example-robot-data's iCub (`missing field `filename``); it must not stop a chain
/// whose dynamics do not depend on it. Parsed with RustyXML, the XML reader urdf-rs itself uses.
fn without_geometry(xml: &str) -> Result<(String, HashSet<String>), UrdfError> {
    let mut root: xml::Element = xml
        .parse()
        .map_err(|e: xml::BuilderError| UrdfError::Parse {
            message: e.to_string(),
        })?;
    let element_named = |c: &xml::Xml, names: &[&str]| matches!(c, xml::Xml::ElementNode(e) if names.contains(&e.name.as_str()));
    // revolute and prismatic joints without a <limit> (urdf-rs reads one as all zeros)
    let without_limit: HashSet<String> = root
        .children
        .iter()
        .filter_map(|c| match c {
            xml::Xml::ElementNode(j)
                if j.name == "joint"
                    && matches!(
                        j.get_attribute("type", None),
                        Some("revolute" | "prismatic")
                    )
                    && !j.children.iter().any(|c| element_named(c, &["limit"])) =>
            {
                j.get_attribute("name", None).map(str::to_owned)
            }
            _ => None,
        })
        .collect();
    root.children.retain(|c| !element_named(c, &["material"]));
    for child in &mut root.children {
        if let xml::Xml::ElementNode(link) = child
            && link.name == "link"
        {
            link.children
                .retain(|c| !element_named(c, &["visual", "collision"]));
        }
    }
    Ok((root.to_string(), without_limit))
}

fn build(
    robot: &urdf_rs::Robot,
    xml: &str,
    base_link: &str,
    tip_link: &str,
    without_limit: &HashSet<String>,
) -> Result<RobotModel, UrdfError> {
    let mut link_index: HashMap<&str, usize> = HashMap::new();
    for (i, link) in robot.links.iter().enumerate() {
        if link_index.insert(link.name.as_str(), i).is_some() {
            return Err(UrdfError::Parse {
                message: format!("duplicate link name `{}`", link.name),
            });
        }
    }
    let mut parent_joint: HashMap<&str, usize> = HashMap::new();
    let mut child_joints: HashMap<&str, Vec<usize>> = HashMap::new();
    for (j, joint) in robot.joints.iter().enumerate() {
        for (role, link) in [("parent", &joint.parent.link), ("child", &joint.child.link)] {
            if !link_index.contains_key(link.as_str()) {
                return Err(UrdfError::Parse {
                    message: format!("joint `{}` names unknown {role} link `{link}`", joint.name),
                });
            }
        }
        if parent_joint.insert(joint.child.link.as_str(), j).is_some() {
            return Err(UrdfError::Parse {
                message: format!(
                    "link `{}` is the child of more than one joint",
                    joint.child.link
                ),
            });
        }
        child_joints
            .entry(joint.parent.link.as_str())
            .or_default()
            .push(j);
    }
    for link in [base_link, tip_link] {
        if !link_index.contains_key(link) {
            return Err(UrdfError::UnknownLink {
                link: link.to_string(),
                available: list_links(robot),
            });
        }
    }

    // the path, tip up to base (bounded: a cycle cannot loop forever)
    let no_path = || UrdfError::NoPath {
        base: base_link.to_string(),
        tip: tip_link.to_string(),
    };
    let mut path = Vec::new();
    let mut cur = tip_link;
    while cur != base_link {
        let &j = parent_joint.get(cur).ok_or_else(no_path)?;
        if path.len() > robot.joints.len() {
            return Err(no_path());
        }
        path.push(j);
        cur = robot.joints[j].parent.link.as_str();
    }
    path.reverse();

    // chain joints, with their body index
    let mut body_of_joint: HashMap<usize, usize> = HashMap::new();
    let mut joint_names = Vec::new();
    let mut joint_kinds = Vec::new();
    let mut body_names = Vec::new();
    let mut lower = Vec::new();
    let mut upper = Vec::new();
    let mut velocity = Vec::new();
    let mut effort = Vec::new();
    let mut axes = Vec::new();
    let mut chain = vec![(base_link.to_string(), 0)];
    for &j in &path {
        let joint = &robot.joints[j];
        let movable_above =
            joint_names.len() + usize::from(!matches!(joint.joint_type, urdf_rs::JointType::Fixed));
        chain.push((joint.child.link.clone(), movable_above));
        let kind = match joint.joint_type {
            urdf_rs::JointType::Revolute => JointKind::Revolute,
            urdf_rs::JointType::Continuous => JointKind::Continuous,
            urdf_rs::JointType::Prismatic => JointKind::Prismatic,
            urdf_rs::JointType::Fixed => continue,
            ref other => {
                return Err(UrdfError::UnsupportedJoint {
                    joint: joint.name.clone(),
                    kind: kind_name(other).to_string(),
                });
            }
        };
        let axis = V3::new(joint.axis.xyz[0], joint.axis.xyz[1], joint.axis.xyz[2]);
        if !(axis.x.is_finite() && axis.y.is_finite() && axis.z.is_finite()) {
            return Err(UrdfError::NonFinite {
                element: format!("axis of joint '{}'", joint.name),
            });
        }
        let norm = axis.norm();
        if norm < 1e-12 {
            return Err(UrdfError::ZeroAxis {
                joint: joint.name.clone(),
            });
        }
        if kind != JointKind::Continuous && without_limit.contains(&joint.name) {
            return Err(UrdfError::MissingLimit {
                joint: joint.name.clone(),
                kind: kind_name(&joint.joint_type).to_string(),
            });
        }
        let limit = &joint.limit;
        let (lo, hi) = if kind == JointKind::Continuous {
            (f64::NEG_INFINITY, f64::INFINITY)
        } else {
            (limit.lower, limit.upper)
        };
        if lo.is_nan() || hi.is_nan() {
            return Err(UrdfError::NonFinite {
                element: format!("limit of joint '{}'", joint.name),
            });
        }
        if lo > hi {
            return Err(UrdfError::InvertedLimits {
                joint: joint.name.clone(),
                lower: lo,
                upper: hi,
            });
        }
        let unlimited = |x: f64| if x > 0.0 { x } else { f64::INFINITY };
        body_of_joint.insert(j, joint_names.len());
        joint_names.push(joint.name.clone());
        joint_kinds.push(kind);
        body_names.push(joint.child.link.clone());
        lower.push(lo);
        upper.push(hi);
        velocity.push(unlimited(limit.velocity));
        effort.push(unlimited(limit.effort));
        axes.push(axis * (1.0 / norm));
    }
    let n = joint_names.len();
    if n == 0 {
        return Err(UrdfError::EmptyChain {
            base: base_link.to_string(),
            tip: tip_link.to_string(),
        });
    }

    // walk the subtree below the base: each link's pose in the frame of the body that carries it
    let mut bodies: Vec<Option<Body>> = vec![None; n];
    let mut frames = Vec::new();
    let mut inertias = vec![Inertia::default(); n];
    let mut stack: Vec<(usize, Option<usize>, Pose)> =
        vec![(link_index[base_link], None, Pose::identity())];
    let mut visited = vec![false; robot.links.len()];
    while let Some((li, body, pose)) = stack.pop() {
        if visited[li] {
            continue;
        }
        visited[li] = true;
        let link = &robot.links[li];
        if let Some(b) = body {
            inertias[b] = inertias[b].plus(&link_inertia(link, &pose)?);
        }
        frames.push(Frame {
            name: link.name.clone(),
            body,
            pose,
        });
        for &j in child_joints.get(link.name.as_str()).map_or(&[][..], |v| v) {
            let joint = &robot.joints[j];
            let origin = pose_of(&joint.origin, || {
                format!("origin of joint '{}'", joint.name)
            })?;
            let joint_pose = pose.compose(&origin);
            let child = link_index[joint.child.link.as_str()];
            if let Some(&b) = body_of_joint.get(&j) {
                bodies[b] = Some(Body::new(
                    joint_pose,
                    axes[b],
                    joint_kinds[b].is_prismatic(),
                ));
                stack.push((child, Some(b), Pose::identity()));
            } else {
                stack.push((child, body, joint_pose));
            }
        }
    }
    let mut out_bodies = Vec::with_capacity(n);
    for (b, slot) in bodies.into_iter().enumerate() {
        let mut body = slot.expect("every chain joint lies below the base and is visited");
        body.inertia = inertias[b];
        out_bodies.push(body);
    }
    let frame_lookup: HashMap<String, usize> = frames
        .iter()
        .enumerate()
        .map(|(i, f)| (f.name.clone(), i))
        .collect();
    let tip_frame = frame_lookup[tip_link];
    let body_mass = inertias.iter().map(|i| i.mass).collect();
    Ok(RobotModel {
        robot_name: robot.name.clone(),
        base_link: base_link.to_string(),
        tip_link: tip_link.to_string(),
        joint_names,
        joint_kinds,
        body_names,
        chain,
        lower,
        upper,
        velocity,
        effort,
        body_mass,
        gravity: V3::new(0.0, 0.0, -GRAVITY),
        bodies: out_bodies,
        frames,
        frame_lookup,
        tip_frame,
        urdf: xml.to_string(),
    })
}
