//! The representative answer of a report (plot `answer`): what `POST /generate` answers for the centre
//! of the box of a snapshot's conditions with every other field at its default (duration from the
//! selection, the rest posture at rest, 100 Hz), so that its positions, velocities, accelerations and
//! efforts can be looked at, and checked for smoothness, sample by sample.

use serde::Serialize;

use super::ReportError;
use crate::generate::{GenerateRequest, GenerateResponse, generate};
use crate::motion::acceleration_roughness;
use crate::snapshot::Snapshot;

/// The representative answer, in numbers (its samples are the `/generate` answer to `request`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AnswerSummary {
    /// The body of `POST /generate` that gives this answer from the snapshot.
    pub request: serde_json::Value,
    /// Its target, m: the centre of the box of the snapshot's conditions.
    pub target: [f64; 3],
    /// Output samples.
    pub points: usize,
    /// Duration, s.
    pub duration: f64,
    /// Torque cost ½∫‖τ‖²dt over the output samples, N²·m²·s.
    pub torque_cost: f64,
    /// Acceleration roughness of the output samples ([`acceleration_roughness`]; at the default
    /// 100 Hz, the measure every primitive is held to, bound 0.20).
    pub acceleration_roughness: f64,
    /// Largest |q̈| over joints and samples, rad/s².
    pub peak_acceleration: f64,
    /// Largest |τ| over joints and samples, N·m.
    pub peak_effort: f64,
}

/// The centre of the box of `snapshot`'s conditions, m.
pub fn centre_target(snapshot: &Snapshot) -> [f64; 3] {
    let (lo, hi) = snapshot.database().condition_box();
    [
        0.5 * (lo[0] + hi[0]),
        0.5 * (lo[1] + hi[1]),
        0.5 * (lo[2] + hi[2]),
    ]
}

/// A request with only a target: every other field takes `/generate`'s default.
pub fn target_request(target: [f64; 3]) -> GenerateRequest {
    GenerateRequest::to_target(target)
}

/// `snapshot`'s answer to [`target_request`] of its [`centre_target`], with its summary.
///
/// # Errors
/// [`ReportError::Generate`] (structure `label`) if the snapshot cannot answer it.
pub fn representative_answer(
    snapshot: &Snapshot,
    label: &str,
) -> Result<(AnswerSummary, GenerateResponse), ReportError> {
    let target = centre_target(snapshot);
    let response =
        generate(snapshot, &target_request(target)).map_err(|source| ReportError::Generate {
            structure: label.to_owned(),
            target,
            source,
        })?;
    let samples = response.points.samples();
    let peak = |values: &[f64]| values.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let summary = AnswerSummary {
        request: serde_json::json!({ "target": target }),
        target,
        points: response.points.len(),
        duration: response.measures.duration,
        torque_cost: response.measures.torque_cost,
        acceleration_roughness: acceleration_roughness(&samples.accelerations, samples.nv),
        peak_acceleration: peak(&samples.accelerations),
        peak_effort: peak(response.points.effort()),
    };
    Ok((summary, response))
}

/// Title of the answer plot (no character the SVG would escape, so the title is found verbatim).
pub(super) fn answer_title(label: &str, summary: &AnswerSummary, rate_hz: f64) -> String {
    let t = summary.target;
    format!(
        "Answer of {label} to POST /generate with target [{:.3}, {:.3}, {:.3}] m only (box centre): \
         {} samples at {rate_hz} Hz over {:.3} s, acceleration roughness {:.3}, torque cost {:.2} N²m²s",
        t[0],
        t[1],
        t[2],
        summary.points,
        summary.duration,
        summary.acceleration_roughness,
        summary.torque_cost
    )
}
