//! A robot's profile: one small TOML file per robot (`robots/NAME.toml`) that says which chain of
//! which URDF the product drives, which of its links play the human shoulder, elbow and wrist, the
//! joints held still while human reaches are retargeted, a rest posture, the tracking weights, and
//! where the people's shoulder and reaching space sit relative to the robot.
//!
//! ```toml
//! urdf = "mahru_like_arm.urdf"      # relative to the profile
//! base = "base_link"
//! tip = "r_fingertip"               # plays the human fingertip
//!
//! [arm]                             # links whose origins play the human joint centres
//! shoulder = "r_shoulder_link1"
//! elbow = "r_elbow_link"
//! wrist = "r_hand"
//!
//! [hold]                            # joints held while retargeting, rad or m
//! waist_yaw = 0.0
//!
//! [rest]                            # the rest posture, rad or m (a joint not named: 0, clamped)
//! r_elbow_pitch = 0.0
//!
//! [tracking]                        # weights of the tracked points (dimensionless)
//! fingertip = 1.0
//! wrist = 0.15
//! elbow = 0.15
//!
//! [placement]                       # the people's shoulder and reaching space
//! shoulder = [0.0, -0.15, 0.33]     # base frame, m (default: the shoulder link's origin at rest)
//! scale = 1.0                       # times the robot/person shoulder–wrist length ratio
//! facing_deg = 0.0                  # the people face base +x (180: −x)
//! ```
//!
//! A profile is checked whole when it is loaded ([`RobotProfile::load`]): every link it names must lie
//! on the chain base → tip (the message lists the chain's links), every held joint must be a joint of
//! the chain (the message lists them), the rest posture and held values must be within the joint
//! limits, the tracking weights and the placement finite and positive where they must be. The chain
//! itself is checked by the URDF loader: a floating or planar joint on it, or a link with two parents
//! (a closed loop), is refused there. No robot's names live in code: the default robot is the bundled
//! `robots/mahru_like_arm.toml` ([`RobotProfile::default_robot`]).

// A profile is read once per command, never on a hot path: its errors carry the names a person
// needs (file, field, the chain's links) by value instead of boxing them.
#![allow(clippy::result_large_err)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::{RobotModel, UrdfError};

/// The default robot's profile text (`robots/mahru_like_arm.toml`).
pub const DEFAULT_PROFILE: &str = include_str!("../../../robots/mahru_like_arm.toml");
/// The default robot's URDF text (`robots/mahru_like_arm.urdf`: waist yaw + 6-DOF right arm).
pub const DEFAULT_URDF: &str = include_str!("../../../robots/mahru_like_arm.urdf");
/// Where the default profile lives in the repository (named in messages).
pub const DEFAULT_PROFILE_PATH: &str = "robots/mahru_like_arm.toml";

/// Weights of the tracked points in the retargeting IK (dimensionless; they multiply position
/// errors in m).
///
/// The default robot's 1 : 0.15 : 0.15: the scaled human segments do not match the robot's (the
/// subjects' upper arm is 1.2 times their forearm, the robot's 1.07, so the scaled elbow sits 1–4 cm
/// off the robot's reachable sphere; the scaled hand is 0–3 cm shorter). With squared weights
/// 1 : 0.0225 such a conflict is taken up about 98 % by the elbow and wrist, so the fingertip stays
/// within 2 mm of its path; the elbow and wrist terms still decide the three directions the
/// fingertip leaves free (the swivel of the arm and the hand's direction), which is what makes the
/// joint paths human.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackWeights {
    /// Fingertip weight.
    pub fingertip: f64,
    /// Wrist weight.
    pub wrist: f64,
    /// Elbow weight.
    pub elbow: f64,
}

impl Default for TrackWeights {
    fn default() -> Self {
        TrackWeights {
            fingertip: 1.0,
            wrist: 0.15,
            elbow: 0.15,
        }
    }
}

/// Links of the robot whose origins play the human's joint centres.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ArmLinks {
    /// The shoulder point.
    pub shoulder: String,
    /// The elbow point.
    pub elbow: String,
    /// The wrist point.
    pub wrist: String,
    /// The fingertip: the chain's tip link.
    pub fingertip: String,
}

/// Where the people's shoulder and reaching space sit relative to the robot.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Placement {
    /// The people's shoulder centre in the base frame, m (`None`: the shoulder link's origin at the
    /// rest posture, as for a humanoid whose shoulder is a person's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shoulder: Option<[f64; 3]>,
    /// Factor on the per-subject scale (robot shoulder–wrist length / subject's); 1 when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<f64>,
    /// Which way the people face, degrees about the base z axis from +x (0 when absent: the base's
    /// x axis is forward, as in ROS's REP 103).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub facing_deg: Option<f64>,
}

impl Placement {
    /// The scale factor (1 when unset).
    pub fn scale(&self) -> f64 {
        self.scale.unwrap_or(1.0)
    }

    /// The facing angle, rad (0 when unset).
    pub fn facing(&self) -> f64 {
        self.facing_deg.map_or(0.0, f64::to_radians)
    }
}

/// The file's shape, as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct ProfileFile {
    urdf: PathBuf,
    base: String,
    tip: String,
    arm: ArmFile,
    #[serde(default)]
    hold: BTreeMap<String, f64>,
    #[serde(default)]
    rest: BTreeMap<String, f64>,
    #[serde(default)]
    tracking: Option<TrackWeights>,
    #[serde(default)]
    placement: Placement,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct ArmFile {
    shoulder: String,
    elbow: String,
    wrist: String,
}

/// Why a profile was refused. Each names the file and the field.
#[derive(Debug, thiserror::Error)]
pub enum ProfileError {
    /// The profile file could not be read.
    #[error("cannot read the robot profile {path}")]
    Io {
        /// The profile's path.
        path: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// Not a TOML profile (syntax, a missing or unknown field, a wrong type).
    #[error("robot profile {path}: {message}")]
    Parse {
        /// The profile's path.
        path: String,
        /// What the TOML reader reported (with the line and the field).
        message: String,
    },
    /// The URDF or the chain in it was refused.
    #[error("robot profile {path}: the chain {base} -> {tip} of {urdf}")]
    Chain {
        /// The profile's path.
        path: String,
        /// The URDF's path.
        urdf: String,
        /// Base link.
        base: String,
        /// Tip link.
        tip: String,
        /// What the loader said.
        #[source]
        source: Box<UrdfError>,
    },
    /// A field names a link that is not on the chain.
    #[error(
        "robot profile {path}: `{field}` = {link:?} is not a link of the chain {base} -> {tip} \
         (its links: {chain})"
    )]
    NotOnChain {
        /// The profile's path.
        path: String,
        /// The field, e.g. `arm.elbow`.
        field: String,
        /// The name given.
        link: String,
        /// Base link.
        base: String,
        /// Tip link.
        tip: String,
        /// The chain's links, base to tip.
        chain: String,
    },
    /// The arm links are not in base-to-tip order, or two coincide.
    #[error(
        "robot profile {path}: the arm links must lie base to tip in the order shoulder, elbow, \
         wrist, tip with distinct joints between them; got shoulder {shoulder:?}, elbow {elbow:?}, \
         wrist {wrist:?} (chain: {chain})"
    )]
    ArmOrder {
        /// The profile's path.
        path: String,
        /// Shoulder link.
        shoulder: String,
        /// Elbow link.
        elbow: String,
        /// Wrist link.
        wrist: String,
        /// The chain's links, base to tip.
        chain: String,
    },
    /// A joint named in `[hold]` or `[rest]` is not a joint of the chain.
    #[error(
        "robot profile {path}: `{field}` names the joint {joint:?}, which is not a movable joint of \
         the chain (its joints: {joints})"
    )]
    UnknownJoint {
        /// The profile's path.
        path: String,
        /// The field, e.g. `hold`.
        field: String,
        /// The name given.
        joint: String,
        /// The chain's joints.
        joints: String,
    },
    /// A joint value outside the joint's limits.
    #[error(
        "robot profile {path}: `{field}.{joint}` = {value} is outside the joint's limits \
         [{lower}, {upper}]"
    )]
    OutsideLimits {
        /// The profile's path.
        path: String,
        /// `hold` or `rest`.
        field: String,
        /// The joint.
        joint: String,
        /// The value given.
        value: f64,
        /// Lower limit.
        lower: f64,
        /// Upper limit.
        upper: f64,
    },
    /// A number that must be finite (and positive where said) is not.
    #[error("robot profile {path}: `{field}` = {value} {must}")]
    BadNumber {
        /// The profile's path.
        path: String,
        /// The field.
        field: String,
        /// The value given.
        value: f64,
        /// What it must be.
        must: &'static str,
    },
}

/// A checked robot profile with its chain loaded.
#[derive(Debug, Clone)]
pub struct RobotProfile {
    /// Where the profile was read from (the default profile's repository path for the bundled one).
    pub path: PathBuf,
    /// The URDF file, resolved against the profile's folder.
    pub urdf_path: PathBuf,
    /// The loaded chain.
    pub model: RobotModel,
    /// The links that play shoulder, elbow, wrist and fingertip (the tip).
    pub arm: ArmLinks,
    /// Joints held while retargeting, (name, value) in chain order.
    pub hold: Vec<(String, f64)>,
    /// The rest posture, one value per chain joint (rad or m).
    pub rest: Vec<f64>,
    /// Tracking weights.
    pub tracking: TrackWeights,
    /// The people's placement.
    pub placement: Placement,
}

impl RobotProfile {
    /// Reads and checks the profile at `path` (its URDF relative to its folder).
    ///
    /// # Errors
    /// [`ProfileError`], naming the file and the field.
    pub fn load(path: &Path) -> Result<RobotProfile, ProfileError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ProfileError::Io {
            path: shown.clone(),
            source,
        })?;
        let file = parse(&shown, &text)?;
        let urdf_path = path
            .parent()
            .unwrap_or_else(|| Path::new(""))
            .join(&file.urdf);
        let model =
            RobotModel::from_urdf_file(&urdf_path, &file.base, &file.tip).map_err(|source| {
                ProfileError::Chain {
                    path: shown.clone(),
                    urdf: urdf_path.display().to_string(),
                    base: file.base.clone(),
                    tip: file.tip.clone(),
                    source: Box::new(source),
                }
            })?;
        check(path.to_path_buf(), urdf_path, model, file)
    }

    /// The bundled default robot's profile (`robots/mahru_like_arm.toml` with its URDF).
    pub fn default_robot() -> RobotProfile {
        let file = parse(DEFAULT_PROFILE_PATH, DEFAULT_PROFILE)
            .expect("the bundled default profile is valid");
        let model = RobotModel::from_urdf_str(DEFAULT_URDF, &file.base, &file.tip)
            .expect("the bundled default URDF is valid");
        let urdf_path = Path::new("robots").join(&file.urdf);
        check(DEFAULT_PROFILE_PATH.into(), urdf_path, model, file)
            .expect("the bundled default profile is valid")
    }

    /// The base link.
    pub fn base(&self) -> &str {
        self.model.base_link()
    }

    /// The tip link.
    pub fn tip(&self) -> &str {
        self.model.tip_link()
    }

    /// The people's shoulder in the base frame: the placement's, or the shoulder link's origin at
    /// the rest posture.
    ///
    /// # Errors
    /// None for a checked profile (forward kinematics of an in-limit posture).
    pub fn shoulder_point(&self) -> Result<Vector3<f64>, super::RobotError> {
        match self.placement.shoulder {
            Some(p) => Ok(Vector3::from(p)),
            None => {
                let frame = self
                    .model
                    .frame(&self.arm.shoulder)
                    .expect("a checked profile's shoulder link is on its chain");
                let mut data = self.model.make_data();
                super::forward_kinematics(&self.model, &mut data, &self.rest)?;
                Ok(super::frame_position(&self.model, &data, frame))
            }
        }
    }
}

fn parse(shown: &str, text: &str) -> Result<ProfileFile, ProfileError> {
    toml::from_str(text).map_err(|e| ProfileError::Parse {
        path: shown.to_string(),
        message: e.to_string().trim_end().to_string(),
    })
}

fn check(
    path: PathBuf,
    urdf_path: PathBuf,
    model: RobotModel,
    file: ProfileFile,
) -> Result<RobotProfile, ProfileError> {
    let shown = path.display().to_string();
    let chain = model.chain_links();
    let chain_text = chain.join(", ");
    let position = |field: &str, link: &str| {
        chain
            .iter()
            .position(|l| *l == link)
            .ok_or_else(|| ProfileError::NotOnChain {
                path: shown.clone(),
                field: field.to_string(),
                link: link.to_string(),
                base: model.base_link().to_string(),
                tip: model.tip_link().to_string(),
                chain: chain_text.clone(),
            })
    };
    let shoulder = position("arm.shoulder", &file.arm.shoulder)?;
    let elbow = position("arm.elbow", &file.arm.elbow)?;
    let wrist = position("arm.wrist", &file.arm.wrist)?;
    // joints between: the index of the last movable joint at or above each link
    let joints_above = |at: usize| model.movable_joints_above(chain[at]);
    let (js, je, jw, jt) = (
        joints_above(shoulder),
        joints_above(elbow),
        joints_above(wrist),
        model.nv(),
    );
    if !(js < je && je < jw && jw <= jt) {
        return Err(ProfileError::ArmOrder {
            path: shown,
            shoulder: file.arm.shoulder,
            elbow: file.arm.elbow,
            wrist: file.arm.wrist,
            chain: chain_text,
        });
    }
    let names = model.joint_names();
    let joint_index = |field: &str, joint: &str| {
        names
            .iter()
            .position(|n| n == joint)
            .ok_or_else(|| ProfileError::UnknownJoint {
                path: shown.clone(),
                field: field.to_string(),
                joint: joint.to_string(),
                joints: names.join(", "),
            })
    };
    let within = |field: &str, j: usize, value: f64| {
        let (lo, hi) = (model.lower_limits()[j], model.upper_limits()[j]);
        if !value.is_finite() {
            return Err(ProfileError::BadNumber {
                path: shown.clone(),
                field: format!("{field}.{}", names[j]),
                value,
                must: "must be a finite number",
            });
        }
        if value < lo || value > hi {
            return Err(ProfileError::OutsideLimits {
                path: shown.clone(),
                field: field.to_string(),
                joint: names[j].clone(),
                value,
                lower: lo,
                upper: hi,
            });
        }
        Ok(())
    };
    let mut hold = Vec::new();
    for (joint, &value) in &file.hold {
        let j = joint_index("hold", joint)?;
        within("hold", j, value)?;
        hold.push((j, joint.clone(), value));
    }
    hold.sort_by_key(|h| h.0);
    let mut rest: Vec<f64> = (0..model.nv())
        .map(|j| 0.0f64.clamp(model.lower_limits()[j], model.upper_limits()[j]))
        .collect();
    for (joint, &value) in &file.rest {
        let j = joint_index("rest", joint)?;
        within("rest", j, value)?;
        rest[j] = value;
    }
    for &(j, _, value) in &hold {
        rest[j] = value;
    }
    let tracking = file.tracking.unwrap_or_default();
    for (field, value) in [
        ("tracking.fingertip", tracking.fingertip),
        ("tracking.wrist", tracking.wrist),
        ("tracking.elbow", tracking.elbow),
    ] {
        if !(value.is_finite() && value >= 0.0) {
            return Err(ProfileError::BadNumber {
                path: shown,
                field: field.into(),
                value,
                must: "must be a finite number, 0 or more",
            });
        }
    }
    if tracking.fingertip <= 0.0 {
        return Err(ProfileError::BadNumber {
            path: shown,
            field: "tracking.fingertip".into(),
            value: tracking.fingertip,
            must: "must be positive (the fingertip is what reaches the target)",
        });
    }
    if let Some(scale) = file.placement.scale
        && !(scale.is_finite() && scale > 0.0)
    {
        return Err(ProfileError::BadNumber {
            path: shown,
            field: "placement.scale".into(),
            value: scale,
            must: "must be a positive number",
        });
    }
    if let Some(yaw) = file.placement.facing_deg
        && !yaw.is_finite()
    {
        return Err(ProfileError::BadNumber {
            path: shown,
            field: "placement.facing_deg".into(),
            value: yaw,
            must: "must be a finite angle in degrees",
        });
    }
    if let Some(p) = file.placement.shoulder
        && let Some(&bad) = p.iter().find(|x| !x.is_finite())
    {
        return Err(ProfileError::BadNumber {
            path: shown,
            field: "placement.shoulder".into(),
            value: bad,
            must: "must hold three finite numbers (base frame, m)",
        });
    }
    let arm = ArmLinks {
        shoulder: file.arm.shoulder,
        elbow: file.arm.elbow,
        wrist: file.arm.wrist,
        fingertip: model.tip_link().to_string(),
    };
    Ok(RobotProfile {
        path,
        urdf_path,
        model,
        arm,
        hold: hold.into_iter().map(|(_, n, v)| (n, v)).collect(),
        rest,
        tracking,
        placement: file.placement,
    })
}

/// Writes a profile's text: the fields of [`RobotProfile`] with comments, in the order a reader
/// expects. `urdf` is written as given (relative to the profile's folder).
pub fn write_profile_text(
    urdf: &str,
    profile: &RobotProfile,
    header: &[String],
    comments: &BTreeMap<&str, String>,
) -> String {
    use std::fmt::Write as _;
    let quote = |s: &str| toml::Value::String(s.to_string()).to_string();
    let comment = |key: &str| {
        comments
            .get(key)
            .map(|c| format!("  # {c}"))
            .unwrap_or_default()
    };
    let mut out = String::new();
    for line in header {
        let _ = writeln!(out, "# {line}");
    }
    let _ = writeln!(out, "urdf = {}{}", quote(urdf), comment("urdf"));
    let _ = writeln!(out, "base = {}", quote(profile.base()));
    let _ = writeln!(out, "tip = {}{}", quote(profile.tip()), comment("tip"));
    let _ = writeln!(
        out,
        "\n[arm]  # links whose origins play the human joint centres"
    );
    for (key, link) in [
        ("shoulder", &profile.arm.shoulder),
        ("elbow", &profile.arm.elbow),
        ("wrist", &profile.arm.wrist),
    ] {
        let _ = writeln!(out, "{key} = {}{}", quote(link), comment(key));
    }
    let names = profile.model.joint_names();
    let _ = writeln!(out, "\n[hold]  # joints held while retargeting, rad or m");
    for (joint, value) in &profile.hold {
        let _ = writeln!(out, "{} = {value:?}", quote(joint));
    }
    let _ = writeln!(out, "\n[rest]  # the rest posture, rad or m");
    for (j, value) in profile.rest.iter().enumerate() {
        let _ = writeln!(out, "{} = {value:?}", quote(&names[j]));
    }
    let t = profile.tracking;
    let _ = writeln!(
        out,
        "\n[tracking]  # weights of the tracked points{}",
        comments
            .get("tracking")
            .map(|c| format!("; {c}"))
            .unwrap_or_default()
    );
    let _ = writeln!(out, "fingertip = {:?}", t.fingertip);
    let _ = writeln!(out, "wrist = {:?}", t.wrist);
    let _ = writeln!(out, "elbow = {:?}", t.elbow);
    let _ = writeln!(
        out,
        "\n[placement]  # the people's shoulder and reaching space{}",
        comments
            .get("placement")
            .map(|c| format!("; {c}"))
            .unwrap_or_default()
    );
    if let Some(p) = profile.placement.shoulder {
        let _ = writeln!(
            out,
            "shoulder = [{:?}, {:?}, {:?}]  # base frame, m",
            p[0], p[1], p[2]
        );
    }
    if let Some(yaw) = profile.placement.facing_deg {
        let _ = writeln!(
            out,
            "facing_deg = {yaw:?}  # the people face this way, degrees about base z from +x"
        );
    }
    if let Some(s) = profile.placement.scale {
        let _ = writeln!(
            out,
            "scale = {s:?}  # times the robot/person shoulder-wrist ratio"
        );
    }
    out
}

/// Builds a profile from parts (for `robot init`), checked as a loaded one is.
///
/// # Errors
/// As [`RobotProfile::load`].
#[allow(clippy::too_many_arguments)]
pub fn profile_from_parts(
    path: PathBuf,
    urdf_path: PathBuf,
    model: RobotModel,
    shoulder: &str,
    elbow: &str,
    wrist: &str,
    hold: &[(String, f64)],
    rest: &[(String, f64)],
    tracking: TrackWeights,
    placement: Placement,
) -> Result<RobotProfile, ProfileError> {
    let file = ProfileFile {
        urdf: urdf_path.clone(),
        base: model.base_link().to_string(),
        tip: model.tip_link().to_string(),
        arm: ArmFile {
            shoulder: shoulder.into(),
            elbow: elbow.into(),
            wrist: wrist.into(),
        },
        hold: hold.iter().cloned().collect(),
        rest: rest.iter().cloned().collect(),
        tracking: Some(tracking),
        placement,
    };
    check(path, urdf_path, model, file)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_profile_names_the_default_arm() {
        let p = RobotProfile::default_robot();
        assert_eq!(p.model.nv(), 7);
        assert_eq!(p.arm.fingertip, p.model.tip_link());
        assert_eq!(p.rest, vec![0.0; 7]);
        assert_eq!(p.hold.len(), 1);
        // the shoulder link's origin at rest (0, -0.15, 0.33): see the robot module's doc example
        let s = p.shoulder_point().expect("fk");
        assert!((s - Vector3::new(0.0, -0.15, 0.33)).norm() < 1e-12, "{s:?}");
    }

    fn with(text: &str) -> Result<RobotProfile, ProfileError> {
        let dir = tempfile::tempdir().expect("tempdir");
        std::fs::write(dir.path().join("arm.urdf"), DEFAULT_URDF).expect("write");
        let path = dir.path().join("arm.toml");
        std::fs::write(&path, text).expect("write");
        RobotProfile::load(&path)
    }

    fn edited(from: &str, to: &str) -> String {
        assert!(DEFAULT_PROFILE.contains(from), "{from}");
        DEFAULT_PROFILE
            .replace("mahru_like_arm.urdf", "arm.urdf")
            .replacen(from, to, 1)
    }

    #[test]
    fn a_written_default_profile_loads_from_a_file() {
        let p = with(&edited("", "")).expect("loads");
        assert_eq!(p.arm, RobotProfile::default_robot().arm);
    }

    #[test]
    fn a_link_off_the_chain_is_refused_with_the_chain_listed() {
        let e = with(&edited(
            "elbow = \"r_elbow_link\"",
            "elbow = \"r_forearm_nope\"",
        ))
        .expect_err("refused")
        .to_string();
        assert!(
            e.contains("`arm.elbow`") && e.contains("r_forearm_nope"),
            "{e}"
        );
        assert!(
            e.contains("base_link, ") && e.contains("r_fingertip"),
            "{e}"
        );
    }

    #[test]
    fn arm_links_out_of_order_are_refused() {
        let e = with(&edited(
            "elbow = \"r_elbow_link\"",
            "elbow = \"r_shoulder_link1\"",
        ))
        .expect_err("refused")
        .to_string();
        assert!(e.contains("base to tip"), "{e}");
    }

    #[test]
    fn a_held_joint_off_the_chain_is_refused_with_the_joints_listed() {
        let e = with(&edited("\"waist_yaw\" = 0.0", "\"l_knee\" = 0.0"))
            .expect_err("refused")
            .to_string();
        assert!(e.contains("`hold`") && e.contains("l_knee"), "{e}");
        assert!(e.contains("r_wrist_pitch"), "{e}");
    }

    #[test]
    fn a_rest_posture_outside_the_limits_is_refused() {
        let e = with(&edited(
            "\"r_elbow_pitch\" = 0.0",
            "\"r_elbow_pitch\" = 9.0",
        ))
        .expect_err("refused")
        .to_string();
        assert!(e.contains("`rest.r_elbow_pitch` = 9"), "{e}");
        assert!(e.contains("outside the joint's limits"), "{e}");
    }

    #[test]
    fn an_unknown_field_and_a_bad_weight_are_refused() {
        let e = with(&edited("[tracking]", "[tracking]\nknee = 1.0"))
            .expect_err("refused")
            .to_string();
        assert!(e.contains("knee"), "{e}");
        let e = with(&edited("fingertip = 1.0", "fingertip = -1.0"))
            .expect_err("refused")
            .to_string();
        assert!(e.contains("tracking.fingertip"), "{e}");
    }

    #[test]
    fn the_profile_text_written_reads_back_the_same() {
        let p = RobotProfile::default_robot();
        let text = write_profile_text("arm.urdf", &p, &["a test".into()], &BTreeMap::new());
        let back = with(&text).expect("reads back");
        assert_eq!(back.arm, p.arm);
        assert_eq!(back.rest, p.rest);
        assert_eq!(back.hold, p.hold);
        assert_eq!(back.tracking, p.tracking);
        assert_eq!(back.placement, p.placement);
    }
}
