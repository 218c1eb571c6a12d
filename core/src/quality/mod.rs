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
mod baseline;
mod case;
mod loso;
pub mod paths;
pub mod peers;
mod summary;

use std::collections::BTreeMap;

use nalgebra::DMatrix;
use serde::Serialize;
use thiserror::Error;

use peers::{CaseInput, PeerError, TrainingPrimitive};

use crate::database::{Database, DatabaseError, Primitive, StructureSpec};
use crate::motion::MotionError;
use crate::robot::RobotError;

pub use baseline::{min_jerk_samples, quintic_for_reach};
pub use case::{held_out_request, others_database};
pub use loso::{
    LosoOptions, held_out_people, held_out_people_with, leave_one_subject_out,
    leave_one_subject_out_with,
};
pub use paths::fingertip_path_distance;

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
    /// Whether the generated motion follows its human ancestors' hand path
    /// (`provenance.hand_from_ancestors`; absent when it does not).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub hand_from_ancestors: bool,
    /// Why it follows another path than the ancestors' first attempt's, or does not follow
    /// (`provenance.hand_note`; absent otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hand_note: Option<String>,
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

/// The subject of a primitive ([`Primitive::subject`]): the text before the first `_` of its human
/// source, or of an evolved primitive's id when it kept its real reach (so leave-one-subject-out
/// judges evolved databases against the same real reaches as the human one).
///
/// # Errors
/// [`QualityError::NoSubject`] for a primitive with neither a human source nor a kept real reach
/// under a `subject_…` id.
pub fn subject_of(primitive: &Primitive) -> Result<String, QualityError> {
    primitive.subject().ok_or_else(|| QualityError::NoSubject {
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

/// The fold builder for a fixed structure: `Database::new(primitives, spec)`.
pub fn with_structure(
    spec: StructureSpec,
) -> impl FnMut(&str, Vec<Primitive>) -> Result<Database, DatabaseError> {
    move |_, primitives| Database::new(primitives, spec)
}
