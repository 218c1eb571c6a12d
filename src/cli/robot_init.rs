//! `evomotion robot init`: a robot profile for a URDF chain, with what was chosen and why.
//!
//! The arm links and the placement are proposed as `evomotion::demos::proposal` describes. The
//! tracking weights: the elbow and wrist weights (equal, the fingertip's is 1) are the largest of
//! [`WEIGHT_CANDIDATES`] under which the retargeted fingertip stays on average within
//! [`FINGERTIP_BUDGET_MM`] of the people's mapped fingertip over a spread of the trials (the rule
//! behind the default robot's 0.15): a chain whose elbow is not where a person's is then lets the
//! elbow give way instead of the fingertip.

// A profile is read once per command, never on a hot path: its errors carry the names a person
// needs (file, field, the chain's links) by value instead of boxing them.
#![allow(clippy::result_large_err)]

use std::collections::BTreeMap;
use std::path::{Component, Path, PathBuf};

use anyhow::{Context, Result};
use serde_json::json;

use super::robot::InitArgs;
use crate::demos::proposal::{propose_arm, propose_placement, reach_ends};
use crate::demos::{Arm, Dataset, RetargetConfig, Retargeter, retarget_trial};
use crate::robot::profile::{profile_from_parts, write_profile_text};
use crate::robot::{Placement, RobotModel, RobotProfile, TrackWeights};

/// Elbow and wrist weights tried, largest first.
pub const WEIGHT_CANDIDATES: [f64; 5] = [0.15, 0.1, 0.05, 0.02, 0.01];
/// The mean fingertip tracking distance the weights must keep, mm.
pub const FINGERTIP_BUDGET_MM: f64 = 2.0;

/// Runs `robot init` and returns its JSON report.
///
/// # Errors
/// A chain, a link, a held joint or a rest value refused (the message names it); unreadable data;
/// an unwritable output.
pub fn run(a: &InitArgs) -> Result<String> {
    let model = RobotModel::from_urdf_file(&a.urdf, &a.base, &a.tip).with_context(|| {
        format!(
            "loading chain {} -> {} from {}",
            a.base,
            a.tip,
            a.urdf.display()
        )
    })?;
    let out_dir = a
        .out
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or_else(|| Path::new("."));
    let urdf_rel = relative_to(&a.urdf, out_dir)?;
    // the rest posture first: the arm is proposed at it
    let names = model.joint_names().to_vec();
    let mut rest = vec![0.0f64; model.nv()];
    for (j, x) in rest.iter_mut().enumerate() {
        *x = x.clamp(model.lower_limits()[j], model.upper_limits()[j]);
    }
    for (flag, joint, value) in a
        .rest
        .iter()
        .map(|(j, v)| ("--rest", j, v))
        .chain(a.hold.iter().map(|(j, v)| ("--hold", j, v)))
    {
        let j = names.iter().position(|n| n == joint).with_context(|| {
            format!(
                "{flag} {joint}={value}: {joint:?} is not a movable joint of the chain {} -> {} \
                 (its joints: {})",
                a.base,
                a.tip,
                names.join(", ")
            )
        })?;
        rest[j] = *value;
    }
    let check = |shoulder: &str, elbow: &str, wrist: &str, tracking, placement| {
        profile_from_parts(
            a.out.clone(),
            a.urdf.clone(),
            model.clone(),
            shoulder,
            elbow,
            wrist,
            &a.hold,
            &a.rest,
            tracking,
            placement,
        )
    };
    let given = [&a.shoulder, &a.elbow, &a.wrist];
    let (arm, reasons) = if given.iter().all(|g| g.is_some()) {
        (
            [
                a.shoulder.clone().unwrap_or_default(),
                a.elbow.clone().unwrap_or_default(),
                a.wrist.clone().unwrap_or_default(),
            ],
            vec!["shoulder, elbow and wrist as given".to_string()],
        )
    } else {
        let proposal = propose_arm(&model, &rest, &a.hold)
            .with_context(|| format!("proposing the arm links of {} -> {}", a.base, a.tip))?;
        let mut reasons = proposal.reasons.clone();
        let pick = |given: &Option<String>, proposed: String, what: &str, reasons: &mut Vec<_>| {
            given.clone().map_or(proposed, |g| {
                reasons.push(format!("{what} {g}: as given"));
                g
            })
        };
        let arm = [
            pick(&a.shoulder, proposal.shoulder, "shoulder", &mut reasons),
            pick(&a.elbow, proposal.elbow, "elbow", &mut reasons),
            pick(&a.wrist, proposal.wrist, "wrist", &mut reasons),
        ];
        (arm, reasons)
    };
    let first = check(
        &arm[0],
        &arm[1],
        &arm[2],
        TrackWeights::default(),
        Placement::default(),
    )?;
    let data = Dataset::load(&a.data).with_context(|| {
        format!(
            "reading the human data in {} (run from the repository root or pass --data)",
            a.data.display()
        )
    })?;
    let ends = reach_ends(&data).context("reading the people's final fingertips")?;
    if let Some(z) = a.above_z {
        anyhow::ensure!(
            z.is_finite(),
            "--above-z must be a finite height (m), got {z}"
        );
    }
    let (placement_check, tried) =
        propose_placement(&first, &ends, a.above_z).context("proposing the placement")?;
    if !placement_check.keeps_above(a.above_z) {
        anyhow::bail!(
            "no placement of the {} tried keeps the people's fingertip at or above z = {} m of              the base frame (the best reaches down to {:.3} m): lower --above-z, or give              [placement] shoulder in the profile by hand",
            tried,
            a.above_z.unwrap_or_default(),
            placement_check.lowest_fingertip_z
        );
    }
    let placed = check(
        &arm[0],
        &arm[1],
        &arm[2],
        TrackWeights::default(),
        placement_check.placement,
    )?;
    let (tracking, weight_trials) = choose_weights(&placed, &data, a.weight_trials)?;
    let profile = check(
        &arm[0],
        &arm[1],
        &arm[2],
        tracking,
        placement_check.placement,
    )?;
    let header = vec![
        format!(
            "Robot profile written by `evomotion robot init` for the chain {} -> {} of {}.",
            a.base,
            a.tip,
            a.urdf.file_name().map_or_else(
                || a.urdf.display().to_string(),
                |n| n.to_string_lossy().into()
            ),
        ),
        "Edit freely; every command that takes --robot checks it whole.".into(),
    ];
    let mut comments = BTreeMap::new();
    comments.insert("tip", "plays the human fingertip".to_string());
    comments.insert(
        "tracking",
        format!(
            "elbow and wrist: the largest of {WEIGHT_CANDIDATES:?} keeping the fingertip within \
             {FINGERTIP_BUDGET_MM} mm"
        ),
    );
    comments.insert(
        "placement",
        format!(
            "{} of {} people's reaches reached, {} with room to spare",
            placement_check.reached, placement_check.trials, placement_check.comfortable
        ),
    );
    let text = write_profile_text(&urdf_rel.to_string_lossy(), &profile, &header, &comments);
    if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    crate::snapshot::write_atomic(&a.out, text.as_bytes())
        .with_context(|| format!("writing {}", a.out.display()))?;
    // what was written must read back as this profile
    let back = RobotProfile::load(&a.out).context("reading back the profile written")?;
    anyhow::ensure!(
        back.arm == profile.arm && back.rest == profile.rest && back.placement == profile.placement,
        "the profile written to {} does not read back as itself",
        a.out.display()
    );
    Ok(serde_json::to_string_pretty(&json!({
        "out": a.out.display().to_string(),
        "urdf": urdf_rel.display().to_string(),
        "base": a.base,
        "tip": a.tip,
        "arm": {"shoulder": arm[0], "elbow": arm[1], "wrist": arm[2]},
        "why": reasons,
        "hold": a.hold.iter().map(|(j, v)| json!({"joint": j, "value": v})).collect::<Vec<_>>(),
        "rest": names.iter().zip(&profile.rest).map(|(j, v)| json!({"joint": j, "value": v})).collect::<Vec<_>>(),
        "placement": {
            "shoulder": placement_check.placement.shoulder,
            "scale": placement_check.placement.scale(),
            "candidates_tried": tried,
            "trials": placement_check.trials,
            "reached": placement_check.reached,
            "comfortable": placement_check.comfortable,
            "reached_fraction": placement_check.reached as f64 / placement_check.trials.max(1) as f64,
            "unreachable": placement_check.unreachable.iter().map(|(t, d)| json!({"trial": t, "closest_mm": 1e3 * d})).collect::<Vec<_>>(),
            "above_z": a.above_z,
            "lowest_fingertip_z": placement_check.lowest_fingertip_z,
            "trials_below_base": placement_check.trials_below_base,
        },
        "tracking": {"fingertip": tracking.fingertip, "wrist": tracking.wrist, "elbow": tracking.elbow, "tried": weight_trials},
    }))?)
}

/// The tracking weights (see the module doc) and, per candidate, the mean fingertip distance, mm.
fn choose_weights(
    profile: &RobotProfile,
    data: &Dataset,
    trials: usize,
) -> Result<(TrackWeights, Vec<serde_json::Value>)> {
    let all: Vec<_> = data.trials_of(Arm::Right).collect();
    let n = trials.clamp(1, all.len().max(1));
    let picked: Vec<_> = (0..n)
        .filter_map(|i| all.get(i * all.len() / n))
        .copied()
        .collect();
    let mut tried = Vec::new();
    let mut chosen = None;
    for w in WEIGHT_CANDIDATES {
        let weights = TrackWeights {
            fingertip: 1.0,
            wrist: w,
            elbow: w,
        };
        let config = RetargetConfig {
            weights,
            ..RetargetConfig::for_profile(profile)
        };
        let mut retargeter = Retargeter::new(&profile.model, config)?;
        let mut sum = 0.0;
        let mut count = 0usize;
        for trial in &picked {
            let (_, d) = retarget_trial(data, trial, &mut retargeter)
                .with_context(|| format!("retargeting {}", trial.name))?;
            if d.reachable {
                sum += d.residuals.fingertip.mean_mm;
                count += 1;
            }
        }
        let mean = if count > 0 {
            sum / count as f64
        } else {
            f64::NAN
        };
        tried.push(json!({"elbow_wrist": w, "fingertip_mean_mm": mean, "trials": count}));
        if chosen.is_none() && mean <= FINGERTIP_BUDGET_MM {
            chosen = Some(weights);
            break;
        }
    }
    let weights = chosen.unwrap_or(TrackWeights {
        fingertip: 1.0,
        wrist: WEIGHT_CANDIDATES[WEIGHT_CANDIDATES.len() - 1],
        elbow: WEIGHT_CANDIDATES[WEIGHT_CANDIDATES.len() - 1],
    });
    Ok((weights, tried))
}

/// `path` relative to `dir` (both made absolute first), as the profile names its URDF.
fn relative_to(path: &Path, dir: &Path) -> Result<PathBuf> {
    let abs = |p: &Path| -> Result<PathBuf> {
        let p = if p.is_absolute() {
            p.to_path_buf()
        } else {
            std::env::current_dir()?.join(p)
        };
        // lexical normalisation: `.` dropped, `..` pops
        let mut out = PathBuf::new();
        for c in p.components() {
            match c {
                Component::CurDir => {}
                Component::ParentDir => {
                    out.pop();
                }
                other => out.push(other),
            }
        }
        Ok(out)
    };
    let (path, dir) = (abs(path)?, abs(dir)?);
    let common = path
        .components()
        .zip(dir.components())
        .take_while(|(a, b)| a == b)
        .count();
    let mut out = PathBuf::new();
    for _ in dir.components().skip(common) {
        out.push("..");
    }
    for c in path.components().skip(common) {
        out.push(c);
    }
    Ok(out)
}
