//! From the shipped data to demonstrations, and the choice of the generation-0 database.
//!
//! [`retarget_trial`] runs one trial through [`Retargeter`]; [`demonstrations`] does every right-arm
//! trial of a data set; [`select_typical`] picks one repetition per (subject, task), the one whose
//! scaled endpoint is most typical of the five (the medoid: least summed distance to the other
//! repetitions' endpoints). With 12 subjects × 3 tasks that is 36 primitives whose targets spread over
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
    let length = dataset
        .subject_shoulder_wrist(&trial.subject, trial.arm)
        .ok_or_else(|| DemosError::UnknownTrial {
            trial: trial.name.clone(),
            path: dataset.root().join(super::dataset::INDEX_FILE),
        })?;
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
    dataset
        .trials_of(Arm::Right)
        .map(|t| retarget_trial(dataset, t, retargeter).map(|(_, d)| d))
        .collect()
}

/// One demonstration per (subject, task): the repetition whose scaled target is the medoid of its
/// group's targets (ties: the lower repetition number). Ordered by subject, then task.
pub fn select_typical(demos: &[Demonstration]) -> Vec<&Demonstration> {
    let mut groups: BTreeMap<(&str, Task), Vec<&Demonstration>> = BTreeMap::new();
    for d in demos {
        groups
            .entry((d.subject.as_str(), d.task))
            .or_default()
            .push(d);
    }
    groups
        .into_values()
        .filter_map(|group| {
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
