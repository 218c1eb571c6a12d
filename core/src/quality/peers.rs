//! What an outside method needs to answer the same reaches, and its answers brought back.
//!
//! [`CaseExport`] (`evomotion quality loso|holdout --cases-out FILE`) lists every answered reach: the
//! fold (the held-out subject), the ids of the primitives the fold's database holds (its training
//! set), the start posture `q0`, the final posture `qf` that generation chose, and the duration, with
//! the 101-knot samples of every training primitive once. `scripts/promp_peer.py` trains a ProMP per
//! training set on those samples, conditions it on `q0` at `s = 0` and `qf` at `s = 1` and writes a
//! [`PeerFile`]: one 101-knot joint path per reach. `--peer NAME=FILE` reads it back, and every reach
//! is measured exactly as the generated and minimum-jerk motions are ([`super::LosoReport::add_peer`]).
//!
//! Both files are JSON with a `format` tag ([`CASES_FORMAT`], [`PEER_FORMAT`]); samples are rows of
//! joint positions (rad), one row per knot `s_k = k/100`.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::motion::GRID_SAMPLES;

/// `format` of a case export.
pub const CASES_FORMAT: &str = "evomotion-quality-cases/1";
/// `format` of a peer's answers.
pub const PEER_FORMAT: &str = "evomotion-quality-peer/1";
/// Largest allowed gap (rad) between a peer's path ends and the case's `q0` / `qf`: the comparison
/// holds the start and final posture fixed, so a peer that does not meet them is not comparable.
pub const PEER_END_TOLERANCE: f64 = 1e-3;

/// Every answered reach of an evaluation, with what an outside method needs to answer it too.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseExport {
    /// [`CASES_FORMAT`].
    pub format: String,
    /// Structure of the database(s) the reaches were generated from.
    pub structure: String,
    /// Knots per path (101).
    pub grid_samples: usize,
    /// The robot's joint names, in sample column order.
    pub joint_names: Vec<String>,
    /// Every primitive of any training set, once.
    pub primitives: Vec<TrainingPrimitive>,
    /// One per answered reach, in the report's order.
    pub cases: Vec<CaseInput>,
}

/// A primitive of a training set: the samples its database holds (evolved ones for an evolved
/// snapshot).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingPrimitive {
    /// Key the cases' `training` lists use: the primitive id (`FOLD/id` if two folds hold different
    /// samples under one id).
    pub id: String,
    /// Duration, seconds.
    pub duration: f64,
    /// 101 rows of joint positions, rad.
    pub samples: Vec<Vec<f64>>,
}

/// One answered reach.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseInput {
    /// The fold: the subject held out (LOSO) or the held-out person.
    pub subject: String,
    /// The held-out primitive (the real reach).
    pub primitive: String,
    /// Its target, metres.
    pub target: [f64; 3],
    /// Its duration, seconds.
    pub duration: f64,
    /// Start posture (the real reach's first knot), rad.
    pub q0: Vec<f64>,
    /// Final posture generation chose (the generated motion's last knot), rad.
    pub qf: Vec<f64>,
    /// Keys of the training primitives (the fold's database) in [`CaseExport::primitives`].
    pub training: Vec<String>,
}

/// An outside method's answers to the reaches of a [`CaseExport`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PeerFile {
    /// [`PEER_FORMAT`].
    pub format: String,
    /// What made the answers (package, version, settings), reported as given.
    #[serde(default)]
    pub method: String,
    /// One per reach.
    pub trajectories: Vec<PeerTrajectory>,
}

/// A peer's answer to one reach.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PeerTrajectory {
    /// The case's `subject`.
    pub subject: String,
    /// The case's `primitive`.
    pub primitive: String,
    /// 101 rows of joint positions, rad, on the same knots as the case's motions.
    pub samples: Vec<Vec<f64>>,
}

/// Why a peer's answers cannot be compared.
#[derive(Debug, Error, PartialEq)]
pub enum PeerError {
    /// Not a peer file of this format.
    #[error("peer {peer}: format is {found:?}, expected {PEER_FORMAT:?}")]
    Format {
        /// The peer's name.
        peer: String,
        /// The file's `format`.
        found: String,
    },
    /// The name is empty, or already used in this report.
    #[error("peer name {peer:?} is empty or already used")]
    Name {
        /// The peer's name.
        peer: String,
    },
    /// A reach of the report has no answer in the file.
    #[error("peer {peer} has no trajectory for reach {primitive} (subject {subject})")]
    Missing {
        /// The peer's name.
        peer: String,
        /// The case's subject.
        subject: String,
        /// The case's primitive.
        primitive: String,
    },
    /// Two answers to one reach.
    #[error("peer {peer} answers reach {primitive} (subject {subject}) twice")]
    Duplicate {
        /// The peer's name.
        peer: String,
        /// The case's subject.
        subject: String,
        /// The case's primitive.
        primitive: String,
    },
    /// An answer to a reach the report does not hold.
    #[error(
        "peer {peer} answers reach {primitive} (subject {subject}), which this evaluation did not"
    )]
    Unknown {
        /// The peer's name.
        peer: String,
        /// The answer's subject.
        subject: String,
        /// The answer's primitive.
        primitive: String,
    },
    /// Wrong number of knots or joints.
    #[error(
        "peer {peer}: the path for {primitive} has {rows} knots of {columns} joints, expected \
         {GRID_SAMPLES} of {joints}"
    )]
    Shape {
        /// The peer's name.
        peer: String,
        /// The case's primitive.
        primitive: String,
        /// Knots found.
        rows: usize,
        /// Joints found (of the first knot that differs, else of the first).
        columns: usize,
        /// The robot's joints.
        joints: usize,
    },
    /// A value that is not finite.
    #[error("peer {peer}: the path for {primitive} has a value that is not finite")]
    NotFinite {
        /// The peer's name.
        peer: String,
        /// The case's primitive.
        primitive: String,
    },
    /// The path does not start at the case's `q0` or end at its `qf`.
    #[error(
        "peer {peer}: the path for {primitive} {which} {gap:.2e} rad from the case's posture \
         (at most {PEER_END_TOLERANCE:e}); condition it on q0 at s = 0 and qf at s = 1"
    )]
    Ends {
        /// The peer's name.
        peer: String,
        /// The case's primitive.
        primitive: String,
        /// `starts` or `ends`.
        which: &'static str,
        /// Largest joint gap, rad.
        gap: f64,
    },
}

impl PeerFile {
    /// The answers by (subject, primitive), checked against `format`, duplicates and shape.
    ///
    /// # Errors
    /// [`PeerError::Format`], [`PeerError::Duplicate`], [`PeerError::Shape`],
    /// [`PeerError::NotFinite`].
    pub(crate) fn by_case(
        &self,
        peer: &str,
        joints: usize,
    ) -> Result<BTreeMap<(String, String), &PeerTrajectory>, PeerError> {
        if self.format != PEER_FORMAT {
            return Err(PeerError::Format {
                peer: peer.to_owned(),
                found: self.format.clone(),
            });
        }
        let mut answers = BTreeMap::new();
        for t in &self.trajectories {
            let bad_row = t.samples.iter().find(|row| row.len() != joints);
            if t.samples.len() != GRID_SAMPLES || bad_row.is_some() {
                return Err(PeerError::Shape {
                    peer: peer.to_owned(),
                    primitive: t.primitive.clone(),
                    rows: t.samples.len(),
                    columns: bad_row.or(t.samples.first()).map_or(0, Vec::len),
                    joints,
                });
            }
            if t.samples.iter().flatten().any(|v| !v.is_finite()) {
                return Err(PeerError::NotFinite {
                    peer: peer.to_owned(),
                    primitive: t.primitive.clone(),
                });
            }
            let key = (t.subject.clone(), t.primitive.clone());
            if answers.insert(key, t).is_some() {
                return Err(PeerError::Duplicate {
                    peer: peer.to_owned(),
                    subject: t.subject.clone(),
                    primitive: t.primitive.clone(),
                });
            }
        }
        Ok(answers)
    }
}
