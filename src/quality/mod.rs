//! Leave-one-subject-out (LOSO) and held-out-people quality of online generation on human
//! demonstrations: an offline evaluation, kept out of the online `generate` path.
//!
//! For each subject in turn: build the database from every *other* subject's primitives (same
//! structure as the input, or the one asked for), then for each of the held-out subject's reaches
//! generate a motion for its target with its duration, its start posture and velocities and its end
//! velocities, and compare it with the subject's real (retargeted) reach. As a baseline, a
//! minimum-jerk joint interpolation (quintic with the same boundary positions and velocities, zero
//! boundary accelerations) between the *same* start and final postures as the generated motion is
//! compared the same way. The final posture is shared so the comparison isolates the *shape* the
//! database contributes.
//!
//! Measures per reach (all on the 101-knot normalised grid, i.e. the same instants of both motions):
//! - RMS joint distance to the real reach, rad ([`crate::motion::rms_joint_distance`]);
//! - fingertip path distance: the mean over the knots of ‖FK(q_a(s_k)) − FK(q_b(s_k))‖, metres;
//! - torque cost ½∫‖τ‖²dt by [`crate::database::torque_cost`] (the cost used everywhere), for the
//!   generated, the minimum-jerk and the real motion;
//! - squared-jerk cost, reach error of the generated motion;
//! - fingertip path distance with each path's chord removed, the RMS over the knots ([`paths`]), mm in
//!   the tables: the human-likeness measure, beside the mean distance above;
//! - acceleration roughness at 100 Hz ([`paths::roughness`]) of the generated, minimum-jerk and real
//!   motion;
//! - another person doing the same task: the chord-removed distance from the real reach to the real
//!   reach of the training set's primitive of another person with the same task (the id without its
//!   subject and trial number, e.g. `forward_R`) whose target is nearest, a reference of how much
//!   people differ.
//!
//! Outside methods (the ProMP peer of `scripts/promp_peer.py`) answer the same reaches from the case
//! export and are measured the same way ([`peers`], [`LosoReport::add_peer`]).
//!
//! [`leave_one_subject_out_with`] and [`LosoOptions::optimize`] answer every reach as `/generate`
//! with `optimize: true` does (the `optimize` point of the report's trade-off).
//!
//! A primitive's subject is the text before the first `_` of its human source (trial file names such
//! as `ADL001_forward_R_1.csv`); when a database has been evolved, the real reach is the primitive's
//! kept generation-0 samples (`Primitive::human`), else its samples.

pub mod paths;
pub mod peers;

use std::collections::BTreeMap;

use nalgebra::DMatrix;
use serde::Serialize;
use thiserror::Error;

use paths::{chord_removed_rms, fingertip_path, roughness};
use peers::{CaseExport, CaseInput, PEER_END_TOLERANCE, PeerError, PeerFile, TrainingPrimitive};

use crate::database::{Database, DatabaseError, Origin, Primitive, StructureSpec, torque_cost};
use crate::generate::{GenerateError, GenerateRequest, StartState, synthesize};
use crate::motion::{
    GRID_SAMPLES, Interpolant, JointBoundary, MotionError, Trajectory, fit_joint_basis,
    rms_joint_distance, solve_boundary,
};
use crate::robot::{RobotData, RobotError, RobotModel, tip_position};

/// Why a LOSO evaluation could not run.
#[derive(Debug, Error)]
pub enum QualityError {
    /// A primitive has no human source to read a subject from.
    #[error("primitive {primitive} has no human source, so its subject is unknown")]
    NoSubject {
        /// Primitive id.
        primitive: String,
    },
    /// Fewer than two subjects: nothing to leave out.
    #[error("leave-one-subject-out needs at least two subjects, found {found}")]
    TooFewSubjects {
        /// Subjects found.
        found: usize,
    },
    /// The database of the remaining subjects could not be built.
    #[error("building the database without subject {subject}")]
    Database {
        /// The subject left out.
        subject: String,
        /// Why.
        #[source]
        source: DatabaseError,
    },
    /// A kinematics or dynamics evaluation failed.
    #[error("evaluating the robot")]
    Robot(#[from] RobotError),
    /// A trajectory could not be built.
    #[error("building a trajectory")]
    Motion(#[from] MotionError),
    /// Held-out reaches of people the database has already seen.
    #[error(
        "the reaches of {} are also in the database; a held-out evaluation needs people the \
         database has not seen (`--allow-seen` evaluates them anyway)",
        subjects.join(", ")
    )]
    SubjectsSeen {
        /// The subjects found on both sides.
        subjects: Vec<String>,
    },
    /// No reaches to evaluate.
    #[error("no held-out reaches to evaluate")]
    NoReaches,
    /// A peer's answers cannot be compared.
    #[error(transparent)]
    Peer(#[from] PeerError),
}

/// One held-out reach.
#[derive(Debug, Clone, Serialize)]
pub struct LosoCase {
    /// The subject left out.
    pub subject: String,
    /// The held-out primitive.
    pub primitive: String,
    /// Its target, metres.
    pub target: [f64; 3],
    /// Its duration, seconds.
    pub duration: f64,
    /// Generated vs real: RMS joint distance, rad.
    pub rms_generated: f64,
    /// Minimum-jerk vs real: RMS joint distance, rad.
    pub rms_min_jerk: f64,
    /// Generated vs real: mean fingertip distance, metres.
    pub path_generated: f64,
    /// Minimum-jerk vs real: mean fingertip distance, metres.
    pub path_min_jerk: f64,
    /// Torque cost of the generated motion, N²·m²·s.
    pub torque_generated: f64,
    /// Torque cost of the minimum-jerk motion, N²·m²·s.
    pub torque_min_jerk: f64,
    /// Torque cost of the real reach, N²·m²·s.
    pub torque_real: f64,
    /// Squared-jerk cost of the generated motion, rad²/s⁵.
    pub jerk_generated: f64,
    /// Squared-jerk cost of the minimum-jerk motion, rad²/s⁵.
    pub jerk_min_jerk: f64,
    /// Squared-jerk cost of the real reach, rad²/s⁵.
    pub jerk_real: f64,
    /// Reach error of the generated motion, metres.
    pub reach_error: f64,
    /// Generated vs real: chord-removed RMS fingertip distance, metres.
    pub chord_generated: f64,
    /// Minimum-jerk vs real: chord-removed RMS fingertip distance, metres.
    pub chord_min_jerk: f64,
    /// Acceleration roughness at 100 Hz of the generated motion.
    pub roughness_generated: f64,
    /// Acceleration roughness at 100 Hz of the minimum-jerk motion.
    pub roughness_min_jerk: f64,
    /// Acceleration roughness at 100 Hz of the real reach.
    pub roughness_real: f64,
    /// The training set's nearest-target reach of another person with the same task, if any.
    pub other_person: Option<String>,
    /// Its real reach vs this real reach: chord-removed RMS fingertip distance, metres.
    pub chord_other_person: Option<f64>,
    /// Outside methods' answers to this reach, measured as the generated one, by peer name.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub peers: BTreeMap<String, PeerMeasures>,
    /// With [`LosoOptions::optimize`]: whether the generated motion is the local optimiser's result
    /// (`false`: the optimiser's motion was refused and the synthesis was kept, as `/generate` does);
    /// absent otherwise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub optimized: Option<bool>,
    /// When the optimiser's motion is returned: the jerk weight `γ` of its correction (as
    /// `provenance.optimization_jerk_penalty`); absent otherwise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub jerk_penalty: Option<f64>,
}

/// An outside method's answer to one reach, measured as the generated motion is.
#[derive(Debug, Clone, Serialize)]
pub struct PeerMeasures {
    /// RMS joint distance to the real reach, rad.
    pub rms: f64,
    /// Mean fingertip distance to the real reach, metres.
    pub path: f64,
    /// Chord-removed RMS fingertip distance to the real reach, metres.
    pub chord: f64,
    /// Torque cost, N²·m²·s.
    pub torque: f64,
    /// Squared-jerk cost, rad²/s⁵.
    pub jerk: f64,
    /// Acceleration roughness at 100 Hz.
    pub roughness: f64,
}

/// Means of a peer's measures over a set of cases.
#[derive(Debug, Clone, Serialize)]
pub struct PeerSummary {
    /// Mean RMS joint distance to the real reach, rad.
    pub rms: f64,
    /// Mean fingertip path distance, metres.
    pub path: f64,
    /// Mean chord-removed fingertip distance, metres.
    pub chord: f64,
    /// Mean torque cost.
    pub torque: f64,
    /// Mean acceleration roughness at 100 Hz.
    pub roughness: f64,
}

/// Means over a set of cases.
#[derive(Debug, Clone, Serialize)]
pub struct LosoSummary {
    /// Who (a subject id, or `all`).
    pub subject: String,
    /// Reaches evaluated.
    pub cases: usize,
    /// Mean RMS joint distance, generated vs real, rad.
    pub rms_generated: f64,
    /// Mean RMS joint distance, minimum-jerk vs real, rad.
    pub rms_min_jerk: f64,
    /// Mean fingertip path distance, generated vs real, metres.
    pub path_generated: f64,
    /// Mean fingertip path distance, minimum-jerk vs real, metres.
    pub path_min_jerk: f64,
    /// Mean torque cost, generated.
    pub torque_generated: f64,
    /// Mean torque cost, minimum-jerk.
    pub torque_min_jerk: f64,
    /// Mean torque cost, real.
    pub torque_real: f64,
    /// Mean chord-removed fingertip distance, generated vs real, metres.
    pub chord_generated: f64,
    /// Mean chord-removed fingertip distance, minimum-jerk vs real, metres.
    pub chord_min_jerk: f64,
    /// Mean acceleration roughness at 100 Hz, generated.
    pub roughness_generated: f64,
    /// Mean acceleration roughness at 100 Hz, minimum-jerk.
    pub roughness_min_jerk: f64,
    /// Mean acceleration roughness at 100 Hz, real.
    pub roughness_real: f64,
    /// Mean chord-removed fingertip distance between the real reach and another person's doing the
    /// same task, over the cases that have one, metres.
    pub chord_other_person: Option<f64>,
    /// Cases with another person's reach of the same task in their training set.
    pub other_person_cases: usize,
    /// Each peer's means, by name.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub peers: BTreeMap<String, PeerSummary>,
}

/// A request that failed, with the reason.
#[derive(Debug, Clone, Serialize)]
pub struct LosoFailure {
    /// The subject left out.
    pub subject: String,
    /// The held-out primitive.
    pub primitive: String,
    /// The generation error's message.
    pub error: String,
}

/// The whole evaluation.
#[derive(Debug, Clone, Serialize)]
pub struct LosoReport {
    /// Structure of every fold's database.
    pub structure: String,
    /// Per-reach results.
    pub cases: Vec<LosoCase>,
    /// Per-subject means, then the mean over all cases (subject `all`).
    pub summaries: Vec<LosoSummary>,
    /// Reaches the generator refused.
    pub failures: Vec<LosoFailure>,
    /// The outside methods added ([`LosoReport::add_peer`]): name → what made the answers.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub peers: BTreeMap<String, String>,
    /// The distinct subjects, in order (for the summaries).
    #[serde(skip)]
    subjects: Vec<String>,
    /// Per case, what a peer needs to answer it and the real reach to measure the answer against.
    #[serde(skip)]
    records: Vec<CaseRecord>,
    /// Every training primitive of any case, by key.
    #[serde(skip)]
    training: BTreeMap<String, TrainingPrimitive>,
}

/// What a peer needs for one case, and the real reach it is measured against.
#[derive(Debug, Clone)]
struct CaseRecord {
    input: CaseInput,
    real: DMatrix<f64>,
}

/// The subject of a primitive: the text before the first `_` of its human source.
///
/// An evolved primitive keeps its human ancestor's id (`ADL001_forward_R_3`) and its real reach
/// (`human` samples), so its subject is the text before the first `_` of its id. That lets
/// leave-one-subject-out judge evolved databases against the same real reaches as the human one.
///
/// # Errors
/// [`QualityError::NoSubject`] for a primitive with neither a human source nor a kept real reach
/// under a `subject_…` id.
pub fn subject_of(primitive: &Primitive) -> Result<String, QualityError> {
    let before_underscore = |name: &str| -> Option<String> {
        let (subject, _) = name.split_once('_')?;
        (!subject.is_empty()).then(|| subject.to_owned())
    };
    let found = match &primitive.origin() {
        Origin::Human { source } if !source.is_empty() => {
            let name = std::path::Path::new(source)
                .file_name()
                .and_then(|n| n.to_str())
                .unwrap_or(source);
            Some(name.split('_').next().unwrap_or(name).to_owned())
        }
        Origin::Evolved { .. } if primitive.human().is_some() => before_underscore(primitive.id()),
        _ => None,
    };
    found.ok_or_else(|| QualityError::NoSubject {
        primitive: primitive.id().to_string(),
    })
}

/// The task of a primitive id: the id without its subject prefix and its trial number
/// (`ADL001_drink_reach_R_3` → `drink_reach_R`); `None` for an id without both.
pub fn task_of(id: &str) -> Option<&str> {
    let (_, rest) = id.split_once('_')?;
    let (task, trial) = rest.rsplit_once('_')?;
    (!task.is_empty() && !trial.is_empty() && trial.bytes().all(|b| b.is_ascii_digit()))
        .then_some(task)
}

/// Samples of the real reach of a primitive: its generation-0 samples when kept, else its own.
fn real_samples(primitive: &Primitive) -> &DMatrix<f64> {
    primitive
        .human()
        .as_ref()
        .unwrap_or(&primitive.trajectory().samples())
}

/// Quintic interpolation with the given boundary positions and normalised-time slopes, zero curvature
/// at both ends, sampled on the grid: the minimum-jerk joint motion between two postures.
///
/// The quintic's samples are passed through the boundary solve with no components (the quintic as
/// the "mean", plus the offset and Hermite correction), so the boundary conditions hold exactly for
/// the shared spline interpolant too (its not-a-knot end slopes differ from the quintic's by ~1e-5).
///
/// # Errors
/// A motion error for non-finite inputs.
pub fn min_jerk_samples(
    q0: &[f64],
    qf: &[f64],
    slope0: &[f64],
    slope1: &[f64],
) -> Result<DMatrix<f64>, MotionError> {
    let nv = q0.len();
    let mut samples = DMatrix::<f64>::zeros(GRID_SAMPLES, nv);
    let mut path = vec![0.0; GRID_SAMPLES];
    for j in 0..nv {
        for (k, value) in path.iter_mut().enumerate() {
            let s = k as f64 / (GRID_SAMPLES - 1) as f64;
            let (s3, s4, s5) = (s.powi(3), s.powi(4), s.powi(5));
            let h00 = 1.0 - 10.0 * s3 + 15.0 * s4 - 6.0 * s5;
            let h10 = s - 6.0 * s3 + 8.0 * s4 - 3.0 * s5;
            let h01 = 10.0 * s3 - 15.0 * s4 + 6.0 * s5;
            let h11 = -4.0 * s3 + 7.0 * s4 - 3.0 * s5;
            *value = h00 * q0[j] + h10 * slope0[j] + h01 * qf[j] + h11 * slope1[j];
        }
        let basis = fit_joint_basis(&[&path], 0)?;
        let bc = JointBoundary {
            q0: q0[j],
            qf: qf[j],
            slope0: slope0[j],
            slope1: slope1[j],
        };
        let mut column = samples.column_mut(j);
        solve_boundary(&basis, 0, &bc, column.as_mut_slice())?;
    }
    Ok(samples)
}

/// Mean over the knots of the fingertip distance between two motions (same shape), metres.
///
/// # Errors
/// A robot error if a row has the wrong length or is not finite.
pub fn fingertip_path_distance(
    model: &RobotModel,
    data: &mut RobotData,
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
) -> Result<f64, RobotError> {
    let nv = model.nv();
    let mut qa = vec![0.0; nv];
    let mut qb = vec![0.0; nv];
    let mut total = 0.0;
    for k in 0..a.nrows() {
        for j in 0..nv {
            qa[j] = a[(k, j)];
            qb[j] = b[(k, j)];
        }
        let ta = tip_position(model, data, &qa)?;
        let tb = tip_position(model, data, &qb)?;
        total += (ta - tb).norm();
    }
    Ok(total / a.nrows() as f64)
}

/// Boundary velocities (rad/s) at both ends of a grid path of duration T, by the shared interpolant.
fn end_velocities(samples: &DMatrix<f64>, duration: f64) -> (Vec<f64>, Vec<f64>) {
    let d1 = Interpolant::grid().d1();
    let last = GRID_SAMPLES - 1;
    let nv = samples.ncols();
    let mut v0 = vec![0.0; nv];
    let mut vf = vec![0.0; nv];
    for j in 0..nv {
        for k in 0..GRID_SAMPLES {
            v0[j] += d1[(0, k)] * samples[(k, j)];
            vf[j] += d1[(last, k)] * samples[(k, j)];
        }
        v0[j] /= duration;
        vf[j] /= duration;
    }
    (v0, vf)
}

/// How the held-out reaches of an evaluation are answered.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LosoOptions {
    /// Answer every reach with `optimize: true`: the torque-aware correction after the synthesis,
    /// exactly as `/generate` runs it (its motion replaces the synthesis only when it is feasible,
    /// inside the hand band, no costlier and smooth enough; each case records which was kept in
    /// [`LosoCase::optimized`]). Costs one Gauss–Newton solve per hand weight tried per reach.
    pub optimize: bool,
    /// With `optimize`: the request's `max_path_deviation_mm` (`None`: its default).
    pub max_path_deviation_mm: Option<f64>,
}

/// Runs the leave-one-subject-out evaluation over `database`'s primitives.
///
/// `build` turns the remaining subjects' primitives into the fold's database (e.g. `Database::new`
/// with a structure, or that followed by an evolution); it receives the subject left out.
///
/// # Errors
/// A primitive without a subject, fewer than two subjects, or a fold database that cannot be built.
/// A request the generator refuses is recorded in `failures`, not an error.
pub fn leave_one_subject_out<F>(
    model: &RobotModel,
    database: &Database,
    structure: &str,
    build: F,
) -> Result<LosoReport, QualityError>
where
    F: FnMut(&str, Vec<Primitive>) -> Result<Database, DatabaseError>,
{
    leave_one_subject_out_with(model, database, structure, build, LosoOptions::default())
}

/// [`leave_one_subject_out`], answering the held-out reaches as `options` says (e.g. with the
/// optimiser).
///
/// # Errors
/// As [`leave_one_subject_out`].
pub fn leave_one_subject_out_with<F>(
    model: &RobotModel,
    database: &Database,
    structure: &str,
    mut build: F,
    options: LosoOptions,
) -> Result<LosoReport, QualityError>
where
    F: FnMut(&str, Vec<Primitive>) -> Result<Database, DatabaseError>,
{
    let primitives = database.primitives();
    let (subjects_of, subjects) = subjects(primitives)?;
    if subjects.len() < 2 {
        return Err(QualityError::TooFewSubjects {
            found: subjects.len(),
        });
    }
    let mut data = model.make_data();
    let mut out = Evaluated::default();
    for subject in &subjects {
        let kept: Vec<Primitive> = primitives
            .iter()
            .zip(&subjects_of)
            .filter(|(_, s)| *s != subject)
            .map(|(p, _)| p.clone())
            .collect();
        let fold = build(subject, kept).map_err(|source| QualityError::Database {
            subject: subject.clone(),
            source,
        })?;
        for (held, _) in primitives
            .iter()
            .zip(&subjects_of)
            .filter(|(_, s)| *s == subject)
        {
            evaluate_into(model, &mut data, &fold, held, subject, options, &mut out)?;
        }
    }
    Ok(LosoReport::new(structure, subjects, out))
}

/// Held-out people: for every reach in `reaches` (the primitives of real reaches of people the
/// database has not seen, e.g. `evomotion demos import --data THEIR_FOLDER`), generate from the
/// whole `database` for its target, duration and boundary state, and compare with the real reach
/// and with minimum-jerk exactly as [`leave_one_subject_out`] does for each fold. `structure` is
/// only reported. The report's `subject` fields are the held-out people.
///
/// # Errors
/// [`QualityError::NoReaches`] for an empty `reaches`, [`QualityError::NoSubject`] for a reach
/// without a subject, [`QualityError::SubjectsSeen`] when a reach's subject also has a primitive
/// in the database (unless `allow_seen`), and the robot and motion errors of the measures.
pub fn held_out_people(
    model: &RobotModel,
    database: &Database,
    structure: &str,
    reaches: &[Primitive],
    allow_seen: bool,
) -> Result<LosoReport, QualityError> {
    held_out_people_with(
        model,
        database,
        structure,
        reaches,
        allow_seen,
        LosoOptions::default(),
    )
}

/// [`held_out_people`], answering the reaches as `options` says.
///
/// # Errors
/// As [`held_out_people`].
pub fn held_out_people_with(
    model: &RobotModel,
    database: &Database,
    structure: &str,
    reaches: &[Primitive],
    allow_seen: bool,
    options: LosoOptions,
) -> Result<LosoReport, QualityError> {
    if reaches.is_empty() {
        return Err(QualityError::NoReaches);
    }
    let (subjects_of, subjects) = subjects(reaches)?;
    if !allow_seen {
        // a database primitive without a subject (imported joint trajectories) names nobody
        let seen: Vec<String> = database
            .primitives()
            .iter()
            .filter_map(|p| subject_of(p).ok())
            .collect();
        let both: Vec<String> = subjects
            .iter()
            .filter(|s| seen.contains(s))
            .cloned()
            .collect();
        if !both.is_empty() {
            return Err(QualityError::SubjectsSeen { subjects: both });
        }
    }
    let mut data = model.make_data();
    let mut out = Evaluated::default();
    for (held, subject) in reaches.iter().zip(&subjects_of) {
        evaluate_into(model, &mut data, database, held, subject, options, &mut out)?;
    }
    Ok(LosoReport::new(structure, subjects, out))
}

/// Each primitive's subject, and the distinct subjects in order.
fn subjects(primitives: &[Primitive]) -> Result<(Vec<String>, Vec<String>), QualityError> {
    let each: Vec<String> = primitives
        .iter()
        .map(subject_of)
        .collect::<Result<_, _>>()?;
    let mut distinct = each.clone();
    distinct.sort();
    distinct.dedup();
    Ok((each, distinct))
}

/// What an evaluation has gathered so far.
#[derive(Default)]
struct Evaluated {
    cases: Vec<LosoCase>,
    failures: Vec<LosoFailure>,
    records: Vec<CaseRecord>,
    training: BTreeMap<String, TrainingPrimitive>,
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
fn evaluate_into(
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
                real: real_samples(held).clone(),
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
/// [`leave_one_subject_out`] and [`held_out_people`]; the evolution's answers rule asks it too,
/// [`crate::evolve::answers`]).
#[must_use]
pub fn held_out_request(held: &Primitive, options: LosoOptions) -> GenerateRequest {
    let real = real_samples(held);
    let duration = held.trajectory().duration();
    let (v0, vf) = end_velocities(real, duration);
    GenerateRequest {
        target: held.condition(),
        duration: Some(duration),
        rate_hz: None,
        start: Some(StartState {
            positions: real.row(0).iter().copied().collect(),
            velocities: Some(v0),
        }),
        end_velocities: Some(vf),
        optimize: options.optimize,
        max_path_deviation_mm: options.max_path_deviation_mm,
        synthesis: Default::default(),
    }
}

/// A row of the methods table: label, generated, minimum jerk, a peer's value, real, another person.
type MethodsRow = (
    &'static str,
    f64,
    f64,
    fn(&PeerSummary) -> f64,
    String,
    String,
);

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
    let real = real_samples(held);
    let duration = held.trajectory().duration();
    let real_trajectory = Trajectory::new(duration, real.clone())?;
    let (v0, vf) = end_velocities(real, duration);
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
    let slope0: Vec<f64> = v0.iter().map(|v| v * duration).collect();
    let slope1: Vec<f64> = vf.iter().map(|v| v * duration).collect();
    let min_jerk = Trajectory::new(duration, min_jerk_samples(&q0, &qf, &slope0, &slope1)?)?;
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
        Some(p) => Some(chord(data, real_samples(p))?),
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

fn summarize(subject: &str, cases: &[&LosoCase]) -> Option<LosoSummary> {
    if cases.is_empty() {
        return None;
    }
    let n = cases.len() as f64;
    let mean = |f: &dyn Fn(&LosoCase) -> f64| cases.iter().map(|c| f(c)).sum::<f64>() / n;
    let others: Vec<f64> = cases.iter().filter_map(|c| c.chord_other_person).collect();
    // a peer's mean only over a set where every case has its answer (add_peer sees to that)
    let names: Vec<&String> = cases[0].peers.keys().collect();
    let peers = names
        .into_iter()
        .filter(|name| cases.iter().all(|c| c.peers.contains_key(*name)))
        .map(|name| {
            let of = |f: fn(&PeerMeasures) -> f64| mean(&|c: &LosoCase| f(&c.peers[name]));
            let summary = PeerSummary {
                rms: of(|p| p.rms),
                path: of(|p| p.path),
                chord: of(|p| p.chord),
                torque: of(|p| p.torque),
                roughness: of(|p| p.roughness),
            };
            (name.clone(), summary)
        })
        .collect();
    Some(LosoSummary {
        subject: subject.to_owned(),
        cases: cases.len(),
        rms_generated: mean(&|c| c.rms_generated),
        rms_min_jerk: mean(&|c| c.rms_min_jerk),
        path_generated: mean(&|c| c.path_generated),
        path_min_jerk: mean(&|c| c.path_min_jerk),
        torque_generated: mean(&|c| c.torque_generated),
        torque_min_jerk: mean(&|c| c.torque_min_jerk),
        torque_real: mean(&|c| c.torque_real),
        chord_generated: mean(&|c| c.chord_generated),
        chord_min_jerk: mean(&|c| c.chord_min_jerk),
        roughness_generated: mean(&|c| c.roughness_generated),
        roughness_min_jerk: mean(&|c| c.roughness_min_jerk),
        roughness_real: mean(&|c| c.roughness_real),
        chord_other_person: (!others.is_empty())
            .then(|| others.iter().sum::<f64>() / others.len() as f64),
        other_person_cases: others.len(),
        peers,
    })
}

/// Per-subject means in `subjects` order, then the mean over all (subject `all`).
fn summaries(subjects: &[String], cases: &[LosoCase]) -> Vec<LosoSummary> {
    let mut summaries: Vec<LosoSummary> = subjects
        .iter()
        .filter_map(|s| {
            let own: Vec<&LosoCase> = cases.iter().filter(|c| &c.subject == s).collect();
            summarize(s, &own)
        })
        .collect();
    let all: Vec<&LosoCase> = cases.iter().collect();
    summaries.extend(summarize("all", &all));
    summaries
}

impl LosoReport {
    /// A report from its cases: per-subject means in `subjects` order, then the mean over all.
    fn new(structure: &str, subjects: Vec<String>, out: Evaluated) -> Self {
        LosoReport {
            structure: structure.to_owned(),
            summaries: summaries(&subjects, &out.cases),
            cases: out.cases,
            failures: out.failures,
            peers: BTreeMap::new(),
            subjects,
            records: out.records,
            training: out.training,
        }
    }

    /// What an outside method needs to answer every case of this report (`--cases-out`): per case
    /// the fold, the training primitives' keys, `q0`, the chosen `qf`, the duration; each training
    /// primitive's samples once. `model` names the joints.
    pub fn case_export(&self, model: &RobotModel) -> CaseExport {
        CaseExport {
            format: peers::CASES_FORMAT.to_owned(),
            structure: self.structure.clone(),
            grid_samples: GRID_SAMPLES,
            joint_names: model.joint_names().to_vec(),
            primitives: self.training.values().cloned().collect(),
            cases: self.records.iter().map(|r| r.input.clone()).collect(),
        }
    }

    /// Adds an outside method's answers as the peer `name`: every case must have exactly one
    /// answer (101 knots of the robot's joints, finite) that starts at the case's `q0` and ends at
    /// its `qf` within [`PEER_END_TOLERANCE`]; each is measured as the generated motion is (RMS joint
    /// and fingertip distances to the real reach, chord-removed distance, torque cost, squared jerk,
    /// roughness at 100 Hz) and the summaries gain the peer's means.
    ///
    /// # Errors
    /// [`QualityError::Peer`] for a name that is empty or taken, a file of another format, a case
    /// without an answer, an answer to no case, a duplicate, a wrong shape, a value that is not
    /// finite, or ends away from the case's postures; robot and motion errors of the measures. The
    /// report is unchanged on error.
    pub fn add_peer(
        &mut self,
        model: &RobotModel,
        name: &str,
        file: &PeerFile,
    ) -> Result<(), QualityError> {
        if name.is_empty() || self.peers.contains_key(name) {
            return Err(PeerError::Name {
                peer: name.to_owned(),
            }
            .into());
        }
        let mut answers = file.by_case(name, model.nv())?;
        let mut data = model.make_data();
        let mut measured = Vec::with_capacity(self.records.len());
        for record in &self.records {
            let input = &record.input;
            let answer = answers
                .remove(&(input.subject.clone(), input.primitive.clone()))
                .ok_or_else(|| PeerError::Missing {
                    peer: name.to_owned(),
                    subject: input.subject.clone(),
                    primitive: input.primitive.clone(),
                })?;
            let samples = DMatrix::from_fn(GRID_SAMPLES, model.nv(), |k, j| answer.samples[k][j]);
            for (which, row, posture) in [
                ("starts", 0, &input.q0),
                ("ends", GRID_SAMPLES - 1, &input.qf),
            ] {
                let gap = (0..model.nv())
                    .map(|j| (samples[(row, j)] - posture[j]).abs())
                    .fold(0.0, f64::max);
                if gap > PEER_END_TOLERANCE {
                    return Err(PeerError::Ends {
                        peer: name.to_owned(),
                        primitive: input.primitive.clone(),
                        which,
                        gap,
                    }
                    .into());
                }
            }
            let trajectory = Trajectory::new(input.duration, samples)?;
            let real = &record.real;
            let real_path = fingertip_path(model, &mut data, real)?;
            measured.push(PeerMeasures {
                rms: rms_joint_distance(trajectory.samples(), real),
                path: fingertip_path_distance(model, &mut data, trajectory.samples(), real)?,
                chord: chord_removed_rms(
                    &fingertip_path(model, &mut data, trajectory.samples())?,
                    &real_path,
                ),
                torque: torque_cost(model, &mut data, &trajectory)?,
                jerk: trajectory.squared_jerk_cost(),
                roughness: roughness(&trajectory)?,
            });
        }
        if let Some(((subject, primitive), _)) = answers.into_iter().next() {
            return Err(PeerError::Unknown {
                peer: name.to_owned(),
                subject,
                primitive,
            }
            .into());
        }
        for (case, m) in self.cases.iter_mut().zip(measured) {
            case.peers.insert(name.to_owned(), m);
        }
        self.peers.insert(name.to_owned(), file.method.clone());
        self.summaries = summaries(&self.subjects, &self.cases);
        Ok(())
    }

    /// The summaries as Markdown (distances in degrees and millimetres): the per-subject table,
    /// then the mean over all reaches per method (generated, minimum jerk, each peer, the real
    /// reach, another person doing the same task).
    pub fn markdown(&self) -> String {
        let mut out = String::new();
        out.push_str(&format!(
            "structure `{}`; {} reaches, {} refused\n\n",
            self.structure,
            self.cases.len(),
            self.failures.len()
        ));
        out.push_str("| subject | reaches | RMS joint dist. generated (°) | min-jerk (°) | fingertip path dist. generated (mm) | min-jerk (mm) | torque cost generated | min-jerk | real |\n");
        out.push_str("|---|---:|---:|---:|---:|---:|---:|---:|---:|\n");
        for s in &self.summaries {
            out.push_str(&format!(
                "| {} | {} | {:.2} | {:.2} | {:.1} | {:.1} | {:.2} | {:.2} | {:.2} |\n",
                s.subject,
                s.cases,
                s.rms_generated.to_degrees(),
                s.rms_min_jerk.to_degrees(),
                s.path_generated * 1e3,
                s.path_min_jerk * 1e3,
                s.torque_generated,
                s.torque_min_jerk,
                s.torque_real
            ));
        }
        if let Some(all) = self.summaries.last() {
            out.push('\n');
            out.push_str(&self.methods_table(all));
        }
        out
    }

    /// One summary as a table of methods (columns) and measures (rows).
    fn methods_table(&self, s: &LosoSummary) -> String {
        let peers: Vec<(&String, &PeerSummary)> = s.peers.iter().collect();
        let mut out = format!(
            "| mean over {} reaches | generated | minimum jerk (quintic)",
            s.cases
        );
        for (name, _) in &peers {
            out.push_str(&format!(" | {name}"));
        }
        out.push_str(" | real | another person, same task |\n|---|---:|---:|");
        out.push_str(&"---:|".repeat(peers.len() + 2));
        out.push('\n');
        let other = |f: f64| format!("{f:.1} ({} reaches)", s.other_person_cases);
        let rows: [MethodsRow; 5] = [
            (
                "fingertip path distance to the real reach, chord-removed RMS (mm)",
                s.chord_generated * 1e3,
                s.chord_min_jerk * 1e3,
                |p| p.chord * 1e3,
                "0".to_owned(),
                s.chord_other_person
                    .map_or_else(String::new, |c| other(c * 1e3)),
            ),
            (
                "fingertip path distance to the real reach, mean (mm)",
                s.path_generated * 1e3,
                s.path_min_jerk * 1e3,
                |p| p.path * 1e3,
                "0".to_owned(),
                String::new(),
            ),
            (
                "RMS joint distance to the real reach (°)",
                s.rms_generated.to_degrees(),
                s.rms_min_jerk.to_degrees(),
                |p| p.rms.to_degrees(),
                "0".to_owned(),
                String::new(),
            ),
            (
                "torque cost ½∫‖τ‖²dt (N²m²s)",
                s.torque_generated,
                s.torque_min_jerk,
                |p| p.torque,
                format!("{:.2}", s.torque_real),
                String::new(),
            ),
            (
                "acceleration roughness at 100 Hz",
                s.roughness_generated,
                s.roughness_min_jerk,
                |p| p.roughness,
                format!("{:.2}", s.roughness_real),
                String::new(),
            ),
        ];
        for (label, generated, min_jerk, peer, real, other) in rows {
            out.push_str(&format!("| {label} | {generated:.2} | {min_jerk:.2}"));
            for (_, p) in &peers {
                out.push_str(&format!(" | {:.2}", peer(p)));
            }
            out.push_str(&format!(" | {real} | {other} |\n"));
        }
        out
    }
}

/// The fold builder for a fixed structure: `Database::new(primitives, spec)`.
pub fn with_structure(
    spec: StructureSpec,
) -> impl FnMut(&str, Vec<Primitive>) -> Result<Database, DatabaseError> {
    move |_, primitives| Database::new(primitives, spec)
}
