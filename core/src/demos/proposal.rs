//! What `evomotion robot init` proposes for a new robot: the links that play the human shoulder,
//! elbow and wrist, and the placement and scale of the people's reaches.
//!
//! **Arm links**, from the chain's geometry at the rest posture. The candidate points are the origins
//! of the links that follow a movable joint not held (where a joint's axis passes), base to tip:
//! - the *wrist* is the last of them that is not the tip itself: the last joint before the hand;
//! - the *shoulder* is the first of them;
//! - the *elbow* is the candidate strictly between them that is farthest from both ends (largest
//!   `min(|e − s|, |w − e|)`, the first on a tie): the joint that splits the arm into an upper arm
//!   and a forearm.
//!
//! A chain with fewer than three such points cannot play an arm; it is refused with its links listed.
//!
//! **Placement.** The people's final fingertip positions are mapped as the retargeting maps them
//! ([`super::mapping`]: shoulder-relative, scaled to the robot's shoulder–wrist length, rotated into
//! the base frame) and tested with the fingertip-only IK ([`Retargeter::reachable`]). A target
//! counts as *comfortably* reached when the IK also reaches the point 5 % of its shoulder distance
//! farther out (the reach does not end on the edge of the workspace, where the arm is straight and
//! a target a centimetre beyond is refused). The candidates, tried in this order until one reaches
//! every trial and 95 % of them comfortably (else the one that reaches the most, then the most
//! comfortably, the earliest on a tie):
//! the people's shoulder at the robot's shoulder link (scale 1), then scales 1, 0.9, …, 0.6 with the
//! shoulder raised by 0, 0.1, …, 0.6 and moved back by 0, 0.1, 0.2, 0.3 robot arm lengths. The
//! people face the way a right arm's shoulder says ([`facing_of`]). With a height bound
//! (`robot init --above-z Z`) a candidate must also keep the people's fingertip at or above `Z` in
//! the base frame over every frame of every trial (the mapping keeps heights, so this is the
//! lowest `(fingertip − shoulder).z` of each trial, scaled and lifted to the candidate's
//! shoulder); on the UR5 at `Z = 0` the shoulder rises from 0.27 to 0.64 m and the retargeted
//! reaches' robot fingertip stays between 0.08 and 0.35 m, where without the bound all of it is
//! below the base (−0.29 to −0.02 m).

use nalgebra::Vector3;

use super::DemosError;
use super::dataset::{Arm, Dataset};
use super::mapping::ArmMapping;
use super::retarget::{RetargetConfig, Retargeter};
use crate::robot::{Placement, RobotModel, RobotProfile, forward_kinematics, frame_position};

/// The proposed arm links, with the reasoning in words.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmProposal {
    /// Shoulder link.
    pub shoulder: String,
    /// Elbow link.
    pub elbow: String,
    /// Wrist link.
    pub wrist: String,
    /// Why each was chosen, one sentence each.
    pub reasons: Vec<String>,
}

/// Proposes the arm links of `model` at posture `rest`, the joints in `held` not counted.
///
/// # Errors
/// [`DemosError::CannotMap`] when the chain has fewer than three movable-joint links before its tip
/// (the message lists the chain's links); a robot error from forward kinematics.
pub fn propose_arm(
    model: &RobotModel,
    rest: &[f64],
    held: &[(String, f64)],
) -> Result<ArmProposal, DemosError> {
    let mut data = model.make_data();
    forward_kinematics(model, &mut data, rest)?;
    let names = model.joint_names();
    let chain = model.chain_links();
    let tip = model.tip_link();
    // the child link of each movable, not held joint, with its origin at rest
    let mut candidates: Vec<(String, Vector3<f64>)> = Vec::new();
    for (j, body) in model.body_names().iter().enumerate() {
        if held.iter().any(|(h, _)| h == &names[j]) || body == tip {
            continue;
        }
        let frame = model.frame(body).expect("a body's link is a frame");
        candidates.push((body.clone(), frame_position(model, &data, frame)));
    }
    if candidates.len() < 3 {
        return Err(DemosError::CannotMap {
            reason: format!(
                "it has {} movable joint(s) before the tip that are not held, and an arm needs a \
                 shoulder, an elbow and a wrist joint",
                candidates.len()
            ),
            chain: chain.join(", "),
        });
    }
    let (wrist, w) = candidates.last().cloned().expect("three or more");
    let (shoulder, s) = candidates[0].clone();
    if (w - s).norm() <= 1e-9 {
        return Err(DemosError::CannotMap {
            reason: "its first joint and its wrist joint coincide at the rest posture".into(),
            chain: chain.join(", "),
        });
    }
    let mut reasons = vec![format!(
        "shoulder {shoulder}: the child link of the first movable joint not held"
    )];
    // the first of the farthest (a later link at the same point is the same joint centre)
    let score = |p: &Vector3<f64>| (p - s).norm().min((w - p).norm());
    let mut elbow: Option<&(String, Vector3<f64>)> = None;
    for c in &candidates[1..candidates.len() - 1] {
        if elbow.is_none_or(|best| score(&c.1) > score(&best.1) + 1e-9) {
            elbow = Some(c);
        }
    }
    let Some((elbow, e)) = elbow.cloned() else {
        return Err(DemosError::CannotMap {
            reason: "no joint lies between its shoulder and its wrist joint".into(),
            chain: chain.join(", "),
        });
    };
    reasons.push(format!(
        "elbow {elbow}: of the joints between shoulder and wrist, the one farthest from both \
         ({:.0} mm from the shoulder, {:.0} mm from the wrist)",
        1e3 * (e - s).norm(),
        1e3 * (w - e).norm()
    ));
    reasons.push(format!(
        "wrist {wrist}: the child link of the last movable joint before the tip {tip}, {:.0} mm \
         from it",
        1e3 * (model_tip(model, &data) - w).norm()
    ));
    Ok(ArmProposal {
        shoulder,
        elbow,
        wrist,
        reasons,
    })
}

fn model_tip(model: &RobotModel, data: &crate::robot::RobotData) -> Vector3<f64> {
    frame_position(model, data, model.tip_frame())
}

/// One human trial's final fingertip, relative to its shoulder in the body frame, and the
/// subject's shoulder–wrist length.
#[derive(Debug, Clone)]
pub struct ReachEnd {
    /// The trial's name.
    pub trial: String,
    /// Final fingertip minus final shoulder, body frame, m.
    pub fingertip_from_shoulder: Vector3<f64>,
    /// The subject's modelled shoulder–wrist length, m.
    pub subject_shoulder_wrist: f64,
    /// The lowest height of the fingertip above the shoulder over the whole trial,
    /// `min_k (fingertip_k − shoulder_k).z`, body frame, m (of the recorded frames: the retargeting's
    /// low-pass can only raise it).
    pub lowest_fingertip_from_shoulder_z: f64,
}

/// The final fingertips of every right-arm trial of `dataset`, and each trial's lowest.
///
/// # Errors
/// A trial's frames cannot be read, or its subject has no shoulder–wrist length.
pub fn reach_ends(dataset: &Dataset) -> Result<Vec<ReachEnd>, DemosError> {
    dataset
        .trials_of(Arm::Right)
        .map(|trial| {
            let frames = dataset.frames(trial)?;
            let last = frames.len() - 1;
            let length = dataset.shoulder_wrist_of(trial)?;
            let lowest = frames
                .fingertip
                .iter()
                .zip(&frames.shoulder)
                .map(|(f, s)| f.z - s.z)
                .fold(f64::INFINITY, f64::min);
            Ok(ReachEnd {
                trial: trial.name.clone(),
                fingertip_from_shoulder: frames.fingertip[last] - frames.shoulder[last],
                subject_shoulder_wrist: length,
                lowest_fingertip_from_shoulder_z: lowest,
            })
        })
        .collect()
}

/// How a placement does on the people's reaches.
#[derive(Debug, Clone, PartialEq)]
pub struct PlacementCheck {
    /// The placement tried.
    pub placement: Placement,
    /// Trials whose final fingertip the robot reaches (the fingertip-only IK within
    /// [`super::REACH_TOLERANCE`], as `demos import` decides).
    pub reached: usize,
    /// Of those, the trials it reaches comfortably (the point [`COMFORT_MARGIN`] farther out too).
    pub comfortable: usize,
    /// Trials tried.
    pub trials: usize,
    /// The trials not reached: (trial, closest fingertip distance to the target, m).
    pub unreachable: Vec<(String, f64)>,
    /// The lowest the people's fingertip goes in the base frame over every trial, m (the mapping
    /// keeps heights: `shoulder.z + scale·(fingertip − shoulder).z`).
    pub lowest_fingertip_z: f64,
    /// Trials whose fingertip goes below the base frame's `z = 0` plane.
    pub trials_below_base: usize,
}

impl PlacementCheck {
    /// Whether every trial's fingertip stays at or above `above_z` (m, base frame); `None`: no
    /// bound.
    pub fn keeps_above(&self, above_z: Option<f64>) -> bool {
        above_z.is_none_or(|z| self.lowest_fingertip_z >= z)
    }
}

/// How far beyond a target the IK must also reach for the target to count as comfortably reached,
/// as a fraction of the target's distance from the shoulder.
pub const COMFORT_MARGIN: f64 = 0.05;

/// The share of the trials a placement must reach comfortably to be taken without looking further.
pub const COMFORTABLE_SHARE: f64 = 0.95;

/// Tests `placement` on `ends` with the profile's chain, held joints and rest posture.
///
/// # Errors
/// A robot error, or a degenerate arm.
pub fn check_placement(
    profile: &RobotProfile,
    placement: Placement,
    ends: &[ReachEnd],
) -> Result<PlacementCheck, DemosError> {
    let config = RetargetConfig {
        placement,
        ..RetargetConfig::for_profile(profile)
    };
    let mut retargeter = Retargeter::new(&profile.model, config)?;
    let start = super::retarget::start_posture(&profile.model, &profile.rest, retargeter.held());
    let mut reached = 0;
    let mut comfortable = 0;
    let mut unreachable = Vec::new();
    let (mut lowest_fingertip_z, mut trials_below_base) = (f64::INFINITY, 0);
    for end in ends {
        let mapping = ArmMapping::new(
            retargeter.shoulder_wrist(),
            end.subject_shoulder_wrist,
            retargeter.shoulder_base(),
        )?
        .facing(placement.facing());
        let lowest = mapping.shoulder_base.z + mapping.scale * end.lowest_fingertip_from_shoulder_z;
        lowest_fingertip_z = lowest_fingertip_z.min(lowest);
        if lowest < 0.0 {
            trials_below_base += 1;
        }
        let target = mapping.map(&end.fingertip_from_shoulder, &Vector3::zeros());
        let beyond =
            mapping.shoulder_base + (target - mapping.shoulder_base) * (1.0 + COMFORT_MARGIN);
        let (ok, d) = retargeter.reachable(&target, &start)?;
        if ok {
            reached += 1;
            if retargeter.reachable(&beyond, &start)?.0 {
                comfortable += 1;
            }
        } else {
            unreachable.push((end.trial.clone(), d));
        }
    }
    Ok(PlacementCheck {
        placement,
        reached,
        comfortable,
        trials: ends.len(),
        unreachable,
        lowest_fingertip_z,
        trials_below_base,
    })
}

/// Which way the people face (degrees about base z, `None` for +x), from where a right arm's
/// shoulder sits: a shoulder off the base's vertical axis by more than a quarter of the arm's length
/// is on the robot's right, so forward is up × right; an arm on the axis (an industrial arm) faces
/// base +x.
pub fn facing_of(shoulder: Vector3<f64>, arm_length: f64) -> Option<f64> {
    let right = Vector3::new(shoulder.x, shoulder.y, 0.0);
    if right.norm() <= 0.25 * arm_length {
        return None;
    }
    let forward = Vector3::z().cross(&(right / right.norm()));
    let deg = forward.y.atan2(forward.x).to_degrees();
    // a few degrees off an axis is the shoulder's own offset, not another facing
    let snapped = (deg / 90.0).round() * 90.0;
    let deg = if (deg - snapped).abs() < 20.0 {
        snapped
    } else {
        deg
    };
    (deg.abs() > 1e-9).then_some(if deg == -180.0 { 180.0 } else { deg })
}

/// The candidate placements, in the order they are tried (see the module doc).
pub fn placement_candidates(profile: &RobotProfile) -> Result<Vec<Placement>, DemosError> {
    let shoulder = profile.shoulder_point()?;
    let retargeter = Retargeter::new(&profile.model, RetargetConfig::for_profile(profile))?;
    let arm = retargeter.shoulder_wrist() / profile.placement.scale();
    let facing_deg = facing_of(shoulder, arm);
    let mut out = vec![Placement {
        facing_deg,
        ..Placement::default()
    }];
    for scale in [1.0, 0.9, 0.8, 0.7, 0.6] {
        for up in [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6] {
            for back in [0.0, 0.1, 0.2, 0.3] {
                if scale == 1.0 && up == 0.0 && back == 0.0 {
                    continue;
                }
                let back_dir = Vector3::new(
                    -facing_deg.unwrap_or(0.0).to_radians().cos(),
                    -facing_deg.unwrap_or(0.0).to_radians().sin(),
                    0.0,
                );
                let p = shoulder + back_dir * (back * arm) + Vector3::new(0.0, 0.0, up * arm);
                out.push(Placement {
                    shoulder: Some([p.x, p.y, p.z]),
                    scale: (scale != 1.0).then_some(scale),
                    facing_deg,
                });
            }
        }
    }
    Ok(out)
}

/// Tries the candidates in order and returns the first that reaches every trial and
/// [`COMFORTABLE_SHARE`] of them comfortably, with every fingertip at or above `above_z` (m, base
/// frame) when one is given, or else the best (above the bound before below it, then the most
/// reached, then the most comfortably; the earliest on a tie), with how many were tried.
///
/// # Errors
/// As [`check_placement`].
pub fn propose_placement(
    profile: &RobotProfile,
    ends: &[ReachEnd],
    above_z: Option<f64>,
) -> Result<(PlacementCheck, usize), DemosError> {
    let mut best: Option<PlacementCheck> = None;
    let candidates = placement_candidates(profile)?;
    let rank = |c: &PlacementCheck| (c.keeps_above(above_z), c.reached, c.comfortable);
    for (i, placement) in candidates.iter().enumerate() {
        let check = check_placement(profile, *placement, ends)?;
        if check.reached == check.trials
            && check.comfortable as f64 >= COMFORTABLE_SHARE * check.trials as f64
            && check.keeps_above(above_z)
        {
            return Ok((check, i + 1));
        }
        if best.as_ref().is_none_or(|b| rank(&check) > rank(b)) {
            best = Some(check);
        }
    }
    Ok((best.expect("at least one candidate"), candidates.len()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_robots_arm_is_proposed_as_its_profile_names_it() {
        let p = RobotProfile::default_robot();
        let proposal = propose_arm(&p.model, &p.rest, &p.hold).expect("maps");
        assert_eq!(proposal.shoulder, p.arm.shoulder, "{:?}", proposal.reasons);
        assert_eq!(proposal.elbow, p.arm.elbow, "{:?}", proposal.reasons);
        assert_eq!(proposal.wrist, p.arm.wrist, "{:?}", proposal.reasons);
        assert_eq!(proposal.reasons.len(), 3);
    }

    #[test]
    fn a_chain_too_short_for_an_arm_is_refused_with_its_links() {
        let p = RobotProfile::default_robot();
        let model =
            RobotModel::from_urdf_str(crate::robot::DEFAULT_URDF, "base_link", "r_upper_arm")
                .expect("chain");
        let rest = vec![0.0; model.nv()];
        let e = propose_arm(&model, &rest, &p.hold)
            .expect_err("refused")
            .to_string();
        assert!(e.contains("base_link, torso, r_shoulder_link1"), "{e}");
    }
}
