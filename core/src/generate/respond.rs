//! Stage 6, the answer: the output samples with the inverse dynamics of exactly those samples,
//! the quality measures, the provenance and the support flag.

use nalgebra::Vector3;
use serde::Serialize;

use super::GenerateError;
use super::request::SynthesisMode;
use super::solve::Synthesis;
use crate::database::Database;
use crate::motion::{self, Resampled};
use crate::robot::{self, RobotData, RobotModel};

/// Growth of the conditions' bounding box on every side before a target counts as out of support, m.
pub const SUPPORT_MARGIN: f64 = 0.05;
/// Largest distance to the nearest condition still in support, metres.
pub const SUPPORT_RADIUS: f64 = 0.10;

/// Which snapshot answered.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SnapshotRef {
    /// Snapshot id.
    pub id: String,
    /// Snapshot checksum, `sha256:<hex>`.
    pub checksum: String,
}

/// One output sample (ROS `JointTrajectoryPoint`), borrowed from [`Points`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TrajectoryPoint<'a> {
    /// Time since the start of the motion, seconds.
    pub time_from_start: f64,
    /// Joint positions, rad.
    pub positions: &'a [f64],
    /// Joint velocities, rad/s.
    pub velocities: &'a [f64],
    /// Joint accelerations, rad/s².
    pub accelerations: &'a [f64],
    /// Joint torques by inverse dynamics of exactly this sample, N·m.
    pub effort: &'a [f64],
}

/// The samples of an answer, from t = 0 to t = T inclusive. Stored flat (one allocation per
/// quantity rather than four per sample, which measurably cost a tenth of a request); serialises
/// as the JSON array of [`TrajectoryPoint`] objects.
#[derive(Debug, Clone, PartialEq)]
pub struct Points {
    samples: Resampled,
    /// Sample-major like `samples`: sample `k`, joint `j` at `k · nv + j`.
    effort: Vec<f64>,
}

impl Points {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether there are no samples (never, for an answer).
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Sample `k`, if there is one.
    pub fn get(&self, k: usize) -> Option<TrajectoryPoint<'_>> {
        (k < self.len()).then(|| {
            let nv = self.samples.nv;
            TrajectoryPoint {
                time_from_start: self.samples.times[k],
                positions: self.samples.position(k),
                velocities: self.samples.velocity(k),
                accelerations: self.samples.acceleration(k),
                effort: &self.effort[k * nv..(k + 1) * nv],
            }
        })
    }

    /// The first sample (t = 0).
    pub fn first(&self) -> Option<TrajectoryPoint<'_>> {
        self.get(0)
    }

    /// The last sample (t = T).
    pub fn last(&self) -> Option<TrajectoryPoint<'_>> {
        self.len().checked_sub(1).and_then(|k| self.get(k))
    }

    /// The samples in time order.
    pub fn iter(&self) -> PointsIter<'_> {
        PointsIter {
            points: self,
            next: 0,
        }
    }

    /// Positions, velocities and accelerations of all samples, flat.
    pub fn samples(&self) -> &Resampled {
        &self.samples
    }

    /// Efforts of all samples, flat and sample-major (sample `k`, joint `j` at `k · nv + j`).
    pub fn effort(&self) -> &[f64] {
        &self.effort
    }
}

/// The samples of [`Points`] in time order.
#[derive(Debug, Clone)]
pub struct PointsIter<'a> {
    points: &'a Points,
    next: usize,
}

impl<'a> Iterator for PointsIter<'a> {
    type Item = TrajectoryPoint<'a>;
    fn next(&mut self) -> Option<TrajectoryPoint<'a>> {
        let point = self.points.get(self.next)?;
        self.next += 1;
        Some(point)
    }
    fn size_hint(&self) -> (usize, Option<usize>) {
        let left = self.points.len().saturating_sub(self.next);
        (left, Some(left))
    }
}

impl ExactSizeIterator for PointsIter<'_> {}

impl<'a> IntoIterator for &'a Points {
    type Item = TrajectoryPoint<'a>;
    type IntoIter = PointsIter<'a>;
    fn into_iter(self) -> PointsIter<'a> {
        self.iter()
    }
}

impl Serialize for Points {
    /// A human-readable format (JSON) gets the array of [`TrajectoryPoint`] objects, each sample
    /// array as an array of numbers; a binary one (CBOR, [`GenerateResponse::to_cbor`]) gets the
    /// same objects with each sample array as an RFC 8746 typed array (tag 86, float64
    /// little-endian, over a byte string), so that a client maps the numbers instead of parsing
    /// them.
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        if serializer.is_human_readable() {
            serializer.collect_seq(self.iter())
        } else {
            serializer.collect_seq(self.iter().map(PackedPoint))
        }
    }
}

/// RFC 8746 tag of a typed array of IEEE 754 binary64 numbers, little-endian.
pub const CBOR_TAG_F64_LE: u64 = 86;

/// A [`TrajectoryPoint`] for a binary format: the same members, each sample array packed.
struct PackedPoint<'a>(TrajectoryPoint<'a>);

impl Serialize for PackedPoint<'_> {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let p = &self.0;
        let mut s = serializer.serialize_struct("TrajectoryPoint", 5)?;
        s.serialize_field("time_from_start", &p.time_from_start)?;
        s.serialize_field("positions", &packed(p.positions))?;
        s.serialize_field("velocities", &packed(p.velocities))?;
        s.serialize_field("accelerations", &packed(p.accelerations))?;
        s.serialize_field("effort", &packed(p.effort))?;
        s.end()
    }
}

fn packed(values: &[f64]) -> ciborium::tag::Required<F64Le<'_>, CBOR_TAG_F64_LE> {
    ciborium::tag::Required(F64Le(values))
}

/// A slice of `f64` serialised as the byte string of its little-endian binary64 numbers.
struct F64Le<'a>(&'a [f64]);

/// Numbers packed on the stack; a longer array (a robot of more than 32 joints) is packed on the
/// heap.
const PACK_ON_STACK: usize = 32;

impl Serialize for F64Le<'_> {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let fill = |out: &mut [u8]| {
            for (chunk, v) in out.chunks_exact_mut(8).zip(self.0) {
                chunk.copy_from_slice(&v.to_le_bytes());
            }
        };
        let len = self.0.len() * 8;
        if self.0.len() <= PACK_ON_STACK {
            let mut buf = [0u8; PACK_ON_STACK * 8];
            fill(&mut buf[..len]);
            serializer.serialize_bytes(&buf[..len])
        } else {
            let mut buf = vec![0u8; len];
            fill(&mut buf);
            serializer.serialize_bytes(&buf)
        }
    }
}

/// Quality measures of the returned motion.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Measures {
    /// ‖FK(q(T)) − target‖, metres.
    pub reach_error: f64,
    /// ½∫‖τ‖²dt over the output samples (trapezoid rule), N²·m²·s.
    pub torque_cost: f64,
    /// Largest |τ| per joint over the output samples, N·m.
    pub peak_effort: Vec<f64>,
    /// Whether any joint's peak |τ| exceeds its URDF effort limit.
    pub effort_limit_exceeded: bool,
    /// Names of the joints whose peak |τ| exceeds their effort limit.
    pub exceeded_joints: Vec<String>,
    /// ∫‖q⃛‖²dt of the spline, rad²/s⁵.
    pub squared_jerk_cost: f64,
    /// T, seconds.
    pub duration: f64,
}

/// Where the motion came from.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Provenance {
    /// The database structure, e.g. `general:6` or `clustered:3x2x1:3`.
    pub structure: String,
    /// Ids of the primitives selected, in selection order.
    pub primitives: Vec<String>,
    /// The grid cell, for clustered structures.
    pub cell: Option<[usize; 3]>,
    /// Principal components used per joint.
    pub pcs_used: Vec<usize>,
    /// The synthesis mode that drew the path.
    pub synthesis: SynthesisMode,
    /// The joints whose synthesised path left their limits even at its most conservative solve
    /// and was corrected inside them ([`super::limits`]); absent when none was.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub limit_corrected_joints: Vec<String>,
    /// Whether the returned motion is the local optimiser's.
    pub optimized: bool,
    /// When `optimize` was asked for but the eq.-5 motion is returned: why (absent otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub optimization_note: Option<String>,
    /// When the optimiser's motion is returned: the chord-removed RMS distance of its fingertip
    /// path to the synthesised motion's, mm, within the request's `max_path_deviation_mm`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub path_deviation_mm: Option<f64>,
    /// When the optimiser's motion is returned: the jerk weight `γ` of its correction,
    /// (N·m·s³/rad)², the first of [`crate::correct::REQUEST_JERK_PENALTIES`] (times √c on
    /// another robot than the default, [`super::optimize::torque_scale`]) whose motion is as
    /// smooth as the primitives.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub optimization_jerk_penalty: Option<f64>,
    /// Whether the fingertip follows the human ancestors' hand path, the arm the evolved
    /// primitives' redundancy (a database evolved by `evomotion evolve --operator redundancy`,
    /// [`super::hand`]); absent when it does not.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub hand_from_ancestors: bool,
    /// When the selection follows its ancestors' hand but this answer could not follow their first
    /// attempt's path: why, and which motion is returned (on the path of the ancestors' own
    /// motion, the ancestors' own motion, or the evolved synthesis); absent otherwise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hand_note: Option<String>,
}

/// How well the database covers the target.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Support {
    /// True when the target is outside the conditions' box grown by [`SUPPORT_MARGIN`], or farther
    /// than [`SUPPORT_RADIUS`] from the nearest condition.
    pub out_of_support: bool,
    /// Distance from the target to the nearest condition in the database, metres.
    pub nearest_condition_distance: f64,
}

/// The answer to one request.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GenerateResponse {
    /// The snapshot that answered.
    pub snapshot: SnapshotRef,
    /// Joint names, base to tip.
    pub joint_names: Vec<String>,
    /// The samples, from t = 0 to t = T inclusive.
    pub points: Points,
    /// Quality measures.
    pub measures: Measures,
    /// Provenance.
    pub provenance: Provenance,
    /// Support.
    pub support: Support,
}

/// Bytes of the JSON of one point besides its numbers: the five keys, brackets and commas.
const POINT_JSON_OVERHEAD: usize = 83;
/// Most bytes of one `f64` in JSON with its comma (`-1.2345678901234567e-308,`).
const NUMBER_JSON_BYTES: usize = 25;
/// Room for everything but the points (snapshot, joint names, measures, provenance, support).
const HEAD_JSON_BYTES: usize = 4096;

impl GenerateResponse {
    /// The answer as JSON (the bytes of `serde_json::to_vec`), written into a buffer sized for the
    /// points up front: growing a vector to an answer of 65 KB (1 s at 100 Hz) reallocates and
    /// copies it about ten times.
    ///
    /// # Errors
    /// As `serde_json::to_vec` (none for an answer: every number is finite).
    pub fn to_json(&self) -> serde_json::Result<Vec<u8>> {
        let mut out = Vec::with_capacity(self.json_capacity());
        serde_json::to_writer(&mut out, self)?;
        Ok(out)
    }

    /// The answer as CBOR (RFC 8949): the document of [`Self::to_json`], member for member and in
    /// the same order, with each point's `positions`, `velocities`, `accelerations` and `effort`
    /// as an RFC 8746 typed array (tag 86: the numbers as little-endian binary64 in one byte
    /// string). Other numbers take CBOR's preferred (shortest exact) float encoding, so every
    /// number decodes to the same `f64` as the JSON's.
    ///
    /// # Errors
    /// None for an answer (writing into a vector does not fail); the type is the encoder's.
    pub fn to_cbor(&self) -> Result<Vec<u8>, ciborium::ser::Error<std::io::Error>> {
        let mut out = Vec::with_capacity(self.cbor_capacity());
        ciborium::into_writer(self, &mut out)?;
        Ok(out)
    }

    /// The buffer [`Self::to_cbor`] reserves: 9 bytes a number, 80 a point for the keys and
    /// headers, and 4 KB for the rest.
    pub fn cbor_capacity(&self) -> usize {
        let nv = self.joint_names.len();
        HEAD_JSON_BYTES + (80 + 9 + 8 * 4 * nv) * self.points.len()
    }

    /// The buffer [`Self::to_json`] reserves: the most its points can take, and 4 KB for the rest.
    pub fn json_capacity(&self) -> usize {
        let nv = self.joint_names.len();
        let per_point = POINT_JSON_OVERHEAD + NUMBER_JSON_BYTES * (1 + 4 * nv);
        HEAD_JSON_BYTES + per_point * self.points.len()
    }
}

/// Builds the answer from a synthesis: effort, measures, provenance, support.
///
/// # Errors
/// `Internal` when a validated robot still breaks the inverse dynamics or the kinematics.
pub fn respond(
    model: &RobotModel,
    data: &mut RobotData,
    database: &Database,
    snapshot: SnapshotRef,
    synthesis: Synthesis,
) -> Result<GenerateResponse, GenerateError> {
    let nv = model.nv();
    let support = support(database, &synthesis.target);
    let squared_jerk_cost = synthesis.trajectory.squared_jerk_cost();
    let duration = synthesis.trajectory.duration();
    let samples = synthesis.samples;
    let count = samples.len();
    // inverse dynamics of exactly the returned samples, four per pass (bitwise `rnea` per sample)
    let mut effort = vec![0.0; count * nv];
    robot::rnea_many(
        model,
        data,
        &samples.positions,
        &samples.velocities,
        &samples.accelerations,
        &mut effort,
    )
    .map_err(|e| GenerateError::internal("computing inverse dynamics", e))?;
    // ½∫‖τ‖²dt by the trapezoid rule over exactly the returned samples
    let torque_cost = motion::torque_integral(&samples.times, &effort, nv);
    let mut peak_effort = vec![0.0_f64; nv];
    for tau in effort.chunks_exact(nv) {
        for (p, t) in peak_effort.iter_mut().zip(tau) {
            *p = motion::larger(t.abs(), *p);
        }
    }
    let last = count
        .checked_sub(1)
        .expect("a motion has at least two samples");
    let tip = robot::tip_position(model, data, samples.position(last))
        .map_err(|e| GenerateError::internal("computing the reach error", e))?;
    let points = Points { samples, effort };
    let target = Vector3::new(
        synthesis.target[0],
        synthesis.target[1],
        synthesis.target[2],
    );
    let reach_error = (tip - target).norm();
    let exceeded_joints: Vec<String> = model
        .joint_names()
        .iter()
        .zip(model.effort_limits())
        .zip(&peak_effort)
        .filter(|((_, limit), peak)| *peak > *limit)
        .map(|((name, _), _)| name.clone())
        .collect();
    let primitives = database.primitives();
    Ok(GenerateResponse {
        snapshot,
        joint_names: model.joint_names().to_vec(),
        points,
        measures: Measures {
            reach_error,
            torque_cost,
            peak_effort,
            effort_limit_exceeded: !exceeded_joints.is_empty(),
            exceeded_joints,
            squared_jerk_cost,
            duration,
        },
        provenance: Provenance {
            structure: database.spec().to_string(),
            primitives: synthesis
                .selection
                .indices
                .iter()
                .map(|&i| primitives[i].id().to_string())
                .collect(),
            cell: synthesis.selection.cell,
            pcs_used: synthesis.pcs_used,
            synthesis: synthesis.mode,
            limit_corrected_joints: synthesis
                .limit_corrected
                .iter()
                .map(|&j| model.joint_names()[j].clone())
                .collect(),
            optimized: synthesis.optimized,
            optimization_note: synthesis.optimization_note,
            path_deviation_mm: synthesis.optimized_path_deviation_mm,
            optimization_jerk_penalty: synthesis.optimized_jerk_penalty,
            hand_from_ancestors: synthesis.hand_from_ancestors,
            hand_note: synthesis.hand_note,
        },
        support,
    })
}

/// The support flag of a target against all of the database's conditions.
pub fn support(database: &Database, target: &[f64; 3]) -> Support {
    let (lo, hi) = database.condition_box();
    let mut nearest = f64::INFINITY;
    for p in database.primitives() {
        let c = &p.condition();
        let mut d2 = 0.0;
        for a in 0..3 {
            d2 += (c[a] - target[a]).powi(2);
        }
        nearest = nearest.min(d2.sqrt());
    }
    let outside_box =
        (0..3).any(|a| target[a] < lo[a] - SUPPORT_MARGIN || target[a] > hi[a] + SUPPORT_MARGIN);
    Support {
        out_of_support: outside_box || nearest > SUPPORT_RADIUS,
        nearest_condition_distance: nearest,
    }
}
