//! One held-out reach answered and measured: the generated motion, the quintic between the same
//! postures, the real reach and another person's, and what an outside method needs to answer it.

use std::collections::BTreeMap;

use nalgebra::DMatrix;

use super::baseline::quintic_for_reach;
use super::paths::{chord_removed_rms, fingertip_path, fingertip_path_distance, roughness};
use super::peers::{CaseInput, TrainingPrimitive};
use super::{CaseRecord, LosoCase, LosoFailure, LosoOptions, QualityError, subject_of, task_of};
use crate::database::{Database, Primitive, torque_cost};
use crate::generate::{GenerateError, GenerateRequest, synthesize};
use crate::motion::{GRID_SAMPLES, Trajectory, rms_joint_distance};
use crate::robot::{RobotData, RobotModel, tip_position};

/// What an evaluation has gathered so far.
#[derive(Default)]
pub(super) struct Evaluated {
    pub(super) cases: Vec<LosoCase>,
    pub(super) failures: Vec<LosoFailure>,
    pub(super) records: Vec<CaseRecord>,
    pub(super) training: BTreeMap<String, TrainingPrimitive>,
}

impl Evaluated {
    /// The keys of `database`'s primitives in the training table, adding those not there yet: the
    /// id, or `subject/id` when the table already holds other samples under that id.
    fn add_training(&mut self, subject: &str, database: &Database) -> Vec<String> {
        database
            .primitives()
            .iter()
            .map(|p| {
                let entry = TrainingPrimitive {
                    id: p.id().to_string(),
                    duration: p.trajectory().duration(),
                    samples: rows(p.trajectory().samples()),
                };
                match self.training.get(p.id()) {
                    None => {
                        self.training.insert(p.id().to_string(), entry);
                        p.id().to_string()
                    }
                    Some(held) if *held == entry => p.id().to_string(),
                    Some(_) => {
                        let key = format!("{subject}/{}", p.id());
                        self.training.insert(
                            key.clone(),
                            TrainingPrimitive {
                                id: key.clone(),
                                ..entry
                            },
                        );
                        key
                    }
                }
            })
            .collect()
    }
}

/// The rows of a sample matrix.
fn rows(samples: &DMatrix<f64>) -> Vec<Vec<f64>> {
    samples
        .row_iter()
        .map(|row| row.iter().copied().collect())
        .collect()
}

/// [`evaluate_case`] of one reach, recorded as a case or, when the generator refuses it, a failure.
pub(super) fn evaluate_into(
    model: &RobotModel,
    data: &mut RobotData,
    database: &Database,
    held: &Primitive,
    subject: &str,
    options: LosoOptions,
    out: &mut Evaluated,
) -> Result<(), QualityError> {
    match evaluate_case(model, data, database, held, subject, options)? {
        Ok((case, q0, qf)) => {
            let training = out.add_training(subject, database);
            out.records.push(CaseRecord {
                input: CaseInput {
                    subject: subject.to_owned(),
                    primitive: held.id().to_string(),
                    target: held.condition(),
                    duration: case.duration,
                    q0,
                    qf,
                    training,
                },
                real: held.real_samples().clone(),
            });
            out.cases.push(case);
        }
        Err(error) => out.failures.push(LosoFailure {
            subject: subject.to_owned(),
            primitive: held.id().to_string(),
            error: error.to_string(),
        }),
    }
    Ok(())
}

/// The request an evaluation asks for a held-out reach: its target and duration, the real reach's
/// start state and end velocities, and `options`' `optimize` and band (the same request for
/// [`leave_one_subject_out`](super::leave_one_subject_out) and
/// [`held_out_people`](super::held_out_people): [`GenerateRequest::replaying`] with `options`).
#[must_use]
pub fn held_out_request(held: &Primitive, options: LosoOptions) -> GenerateRequest {
    GenerateRequest {
        optimize: options.optimize,
        max_path_deviation_mm: options.max_path_deviation_mm,
        ..GenerateRequest::replaying(held)
    }
}

/// The database a held-out reach is asked of in leave-one-subject-out: every primitive of
/// `database` of another person than `held`'s, in `database`'s structure (one reach's fold, as
/// [`leave_one_subject_out`](super::leave_one_subject_out) builds it with [`Database::new`]).
///
/// # Errors
/// [`QualityError::NoSubject`] for a primitive whose subject is unknown;
/// [`QualityError::Database`] when the other people's primitives make no database of that
/// structure.
pub fn others_database(database: &Database, held: &Primitive) -> Result<Database, QualityError> {
    let subject = subject_of(held)?;
    let mut others = Vec::new();
    for p in database.primitives() {
        if subject_of(p)? != subject {
            others.push(p.clone());
        }
    }
    Database::new(others, *database.spec())
        .map_err(|source| QualityError::Database { subject, source })
}

/// A case, its start posture and the final posture generation chose.
type CaseAndEnds = (LosoCase, Vec<f64>, Vec<f64>);

/// One held-out reach: `Ok(Err(_))` when the generator refuses the request.
fn evaluate_case(
    model: &RobotModel,
    data: &mut RobotData,
    fold: &Database,
    held: &Primitive,
    subject: &str,
    options: LosoOptions,
) -> Result<Result<CaseAndEnds, GenerateError>, QualityError> {
    let real = held.real_samples();
    let duration = held.trajectory().duration();
    let real_trajectory = Trajectory::new(duration, real.clone())?;
    let q0: Vec<f64> = real.row(0).iter().copied().collect();
    let request = held_out_request(held, options);
    let synthesis = match synthesize(model, data, fold, &request) {
        Ok(s) => s,
        Err(e) => return Ok(Err(e)),
    };
    let generated = &synthesis.trajectory;
    let qf: Vec<f64> = generated
        .samples()
        .row(GRID_SAMPLES - 1)
        .iter()
        .copied()
        .collect();
    let min_jerk = quintic_for_reach(real, duration, &qf)?;
    let tip = tip_position(model, data, &qf)?;
    let reach_error = ((tip[0] - held.condition()[0]).powi(2)
        + (tip[1] - held.condition()[1]).powi(2)
        + (tip[2] - held.condition()[2]).powi(2))
    .sqrt();
    let real_path = fingertip_path(model, data, real)?;
    let chord = |data: &mut RobotData, samples: &DMatrix<f64>| -> Result<f64, QualityError> {
        Ok(chord_removed_rms(
            &fingertip_path(model, data, samples)?,
            &real_path,
        ))
    };
    let chord_generated = chord(data, generated.samples())?;
    let chord_min_jerk = chord(data, min_jerk.samples())?;
    let other = other_person(fold, held, subject);
    let chord_other_person = match other {
        Some(p) => Some(chord(data, p.real_samples())?),
        None => None,
    };
    let case = LosoCase {
        subject: subject.to_owned(),
        primitive: held.id().to_string(),
        target: held.condition(),
        duration,
        rms_generated: rms_joint_distance(generated.samples(), real),
        rms_min_jerk: rms_joint_distance(min_jerk.samples(), real),
        path_generated: fingertip_path_distance(model, data, generated.samples(), real)?,
        path_min_jerk: fingertip_path_distance(model, data, min_jerk.samples(), real)?,
        torque_generated: torque_cost(model, data, generated)?,
        torque_min_jerk: torque_cost(model, data, &min_jerk)?,
        torque_real: torque_cost(model, data, &real_trajectory)?,
        jerk_generated: generated.squared_jerk_cost(),
        jerk_min_jerk: min_jerk.squared_jerk_cost(),
        jerk_real: real_trajectory.squared_jerk_cost(),
        reach_error,
        chord_generated,
        chord_min_jerk,
        roughness_generated: roughness(generated)?,
        roughness_min_jerk: roughness(&min_jerk)?,
        roughness_real: roughness(&real_trajectory)?,
        other_person: other.map(|p| p.id().to_string()),
        chord_other_person,
        peers: BTreeMap::new(),
        optimized: options.optimize.then_some(synthesis.optimized),
        jerk_penalty: synthesis.optimized_jerk_penalty,
        hand_from_ancestors: synthesis.hand_from_ancestors,
        hand_note: synthesis.hand_note.clone(),
    };
    Ok(Ok((case, q0, qf)))
}

/// The primitive of `database` of another person than `subject` with `held`'s task whose target is
/// nearest to `held`'s (the first of equals); `None` if there is none.
fn other_person<'d>(
    database: &'d Database,
    held: &Primitive,
    subject: &str,
) -> Option<&'d Primitive> {
    let task = task_of(held.id())?;
    let distance = |p: &Primitive| -> f64 {
        (0..3)
            .map(|i| (p.condition()[i] - held.condition()[i]).powi(2))
            .sum()
    };
    database
        .primitives()
        .iter()
        .filter(|p| task_of(p.id()) == Some(task))
        .filter(|p| subject_of(p).is_ok_and(|s| s != subject))
        .min_by(|a, b| distance(a).total_cmp(&distance(b)))
}
