//! From the shipped data to demonstrations, and the choice of the generation-0 database.
//!
//! [`retarget_trial`] runs one trial through [`Retargeter`]; [`demonstrations`] does every right-arm
//! trial of a data set; [`select_typical`] picks one repetition per (subject, task), the one whose
//! scaled endpoint is most typical of the five (the medoid: least summed distance to the other
//! repetitions' endpoints), passing over retargeting glitches ([`glitches`]: one trial in the
//! shipped data jumps by up to 0.1 rad between knots, 25× the median largest second difference, and its jumps
//! passed into every motion synthesised near it). With 12 subjects × 3 tasks that is 36 primitives whose targets spread over
//! the table the way different people's reaches do (forward, across, and to a cup), like the paper's
//! 30 captured motions.

use std::collections::BTreeMap;

use nalgebra::{DMatrix, Vector3};

use super::DemosError;
use super::dataset::{Arm, Dataset, Task, TrialInfo};
use super::demonstration::Demonstration;
use super::retarget::{Retargeted, Retargeter};
use crate::robot::RobotModel;

/// Retargets one trial of `dataset` and summarises it as a demonstration (including whether its
/// target is reachable by the robot at all).
///
/// # Errors
/// Reading the trial's frames ([`Dataset::frames`]), a left-arm trial, a subject without a
/// shoulder–wrist length, or a robot error.
pub fn retarget_trial(
    dataset: &Dataset,
    trial: &TrialInfo,
    retargeter: &mut Retargeter<'_>,
) -> Result<(Retargeted, Demonstration), DemosError> {
    let frames = dataset.frames(trial)?;
    let length = dataset.shoulder_wrist_of(trial)?;
    let retargeted = retargeter.retarget(trial, &frames, length)?;
    let last = retargeted.len() - 1;
    let target = retargeted.human.fingertip[last];
    let posture: Vec<f64> = retargeted.postures.row(last).iter().copied().collect();
    let (reachable, _) = retargeter.reachable(&target, &posture)?;
    let mut demo = Demonstration::from_retargeted(&retargeted, reachable);
    clamp_rows(retargeter.model(), &mut demo.samples);
    Ok((retargeted, demo))
}

/// Clamps every row of `samples` into the joint limits: the cubic resampling can overshoot a path
/// that rests on a limit by a few µrad.
pub(crate) fn clamp_rows(model: &RobotModel, samples: &mut DMatrix<f64>) {
    let (lo, hi) = (model.lower_limits(), model.upper_limits());
    for k in 0..samples.nrows() {
        for j in 0..samples.ncols() {
            samples[(k, j)] = samples[(k, j)].clamp(lo[j], hi[j]);
        }
    }
}

/// Every right-arm trial of `dataset` as a demonstration, in index order.
///
/// # Errors
/// The first trial that fails (see [`retarget_trial`]).
pub fn demonstrations(
    dataset: &Dataset,
    retargeter: &mut Retargeter<'_>,
) -> Result<Vec<Demonstration>, DemosError> {
    demonstrations_where(dataset, retargeter, |_| true)
}

/// The right-arm trials of `dataset` that `keep` accepts, as demonstrations, in index order (the
/// others are not retargeted at all).
///
/// # Errors
/// The first trial that fails (see [`retarget_trial`]).
pub fn demonstrations_where(
    dataset: &Dataset,
    retargeter: &mut Retargeter<'_>,
    keep: impl Fn(&TrialInfo) -> bool,
) -> Result<Vec<Demonstration>, DemosError> {
    dataset
        .trials_of(Arm::Right)
        .filter(|t| keep(t))
        .map(|t| retarget_trial(dataset, t, retargeter).map(|(_, d)| d))
        .collect()
}

/// A retargeted reach is a glitch when its [`largest_second_difference`] exceeds this many times
/// the median of all the trials': a marker dropout or a posture flip in the retargeting shows as a
/// jump in the joint paths, tens of times rougher than any smooth human reach.
pub const GLITCH_FACTOR: f64 = 8.0;

/// The largest second difference `|q_{k+1} − 2q_k + q_{k−1}|` of any joint of a joint trajectory
/// on the normalised grid, rad (a glitch detector; the roughness of a motion is
/// [`crate::motion::roughness`], at 100 Hz). A smooth reach of duration `T` has
/// `≈ q̈ T² / 100²`; one jump of a few hundredths of a radian between knots dominates it.
pub fn largest_second_difference(samples: &DMatrix<f64>) -> f64 {
    let mut worst = 0.0f64;
    for column in samples.column_iter() {
        for k in 1..column.len().saturating_sub(1) {
            worst = worst.max((column[k + 1] - 2.0 * column[k] + column[k - 1]).abs());
        }
    }
    worst
}

pub use crate::motion::ROUGHNESS_BOUND;

/// Whether `d` is above [`ROUGHNESS_BOUND`] (or its roughness could not be measured).
pub fn too_rough(d: &Demonstration) -> bool {
    let r = d.smoothness.acceleration_roughness;
    r.is_nan() || r > ROUGHNESS_BOUND
}

/// The demonstrations that are glitches ([`GLITCH_FACTOR`] × the median
/// [`largest_second_difference`]).
pub fn glitches(demos: &[Demonstration]) -> Vec<&Demonstration> {
    let values: Vec<f64> = demos
        .iter()
        .map(|d| largest_second_difference(&d.samples))
        .collect();
    let mut sorted = values.clone();
    sorted.sort_by(f64::total_cmp);
    let Some(&median) = sorted.get(sorted.len() / 2) else {
        return Vec::new();
    };
    demos
        .iter()
        .zip(&values)
        .filter(|(_, r)| **r > GLITCH_FACTOR * median)
        .map(|(d, _)| d)
        .collect()
}

/// One demonstration per (subject, task): among the repetitions that are not [`glitches`] nor
/// [`too_rough`] (all of
/// them if every one is), the one whose scaled target is the medoid of the group's targets (ties:
/// the lower repetition number). Ordered by subject, then task.
pub fn select_typical(demos: &[Demonstration]) -> Vec<&Demonstration> {
    let glitched: Vec<&str> = glitches(demos)
        .iter()
        .map(|d| d.trial.as_str())
        .chain(
            demos
                .iter()
                .filter(|d| too_rough(d))
                .map(|d| d.trial.as_str()),
        )
        .collect();
    let mut groups: BTreeMap<(&str, Task), Vec<&Demonstration>> = BTreeMap::new();
    for d in demos {
        groups
            .entry((d.subject.as_str(), d.task))
            .or_default()
            .push(d);
    }
    groups
        .into_values()
        .filter_map(|mut group| {
            if group.iter().any(|d| !glitched.contains(&d.trial.as_str())) {
                group.retain(|d| !glitched.contains(&d.trial.as_str()));
            }
            let spread = |d: &Demonstration| -> f64 {
                let a = Vector3::from(d.target);
                group
                    .iter()
                    .map(|o| (Vector3::from(o.target) - a).norm())
                    .sum()
            };
            group.iter().copied().min_by(|a, b| {
                spread(a)
                    .total_cmp(&spread(b))
                    .then(a.repetition.cmp(&b.repetition))
            })
        })
        .collect()
}

/// Where the shipped data live, relative to the repository root.
pub const DEFAULT_DATA_DIR: &str = "data/human-reaching/ue-adl-database";
