//! The targets and requests every structure answers, and what is read off an answer.

use nalgebra::DMatrix;

use crate::generate::{GenerateRequest, GenerateResponse, StartState, generate};
use crate::robot::tip_position;
use crate::snapshot::Snapshot;

use super::{REPORT_RATE_HZ, ReportError};

/// Validation targets: the centres of the `n[0]×n[1]×n[2]` equal cells of the box `(lo, hi)`, x
/// fastest.
pub fn validation_targets(lo: [f64; 3], hi: [f64; 3], n: [usize; 3]) -> Vec<[f64; 3]> {
    let mut out = Vec::with_capacity(n[0] * n[1] * n[2]);
    let at = |a: usize, i: usize| lo[a] + (hi[a] - lo[a]) * (i as f64 + 0.5) / n[a] as f64;
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                out.push([at(0, i), at(1, j), at(2, k)]);
            }
        }
    }
    out
}

/// Targets A and B of the trajectory plots: the middle of the box in x and z, at a quarter and at three
/// quarters of its y extent (a reach to the right and one to the left).
pub fn targets_a_b(lo: [f64; 3], hi: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    let mid = |a: usize| 0.5 * (lo[a] + hi[a]);
    let y = |f: f64| lo[1] + f * (hi[1] - lo[1]);
    ([mid(0), y(0.25), mid(2)], [mid(0), y(0.75), mid(2)])
}

/// The request every structure answers for `target`: one duration, the report's rate, and one common
/// start posture (at rest), so two structures' motions differ only in their shape.
pub fn report_request(target: [f64; 3], duration: f64, start: &[f64]) -> GenerateRequest {
    GenerateRequest {
        target,
        duration: Some(duration),
        rate_hz: Some(REPORT_RATE_HZ),
        start: Some(StartState {
            positions: start.to_vec(),
            velocities: None,
        }),
        end_velocities: None,
        optimize: false,
        max_path_deviation_mm: None,
        synthesis: Default::default(),
    }
}

/// Mean duration of a snapshot's primitives, s.
pub fn mean_duration(snapshot: &Snapshot) -> f64 {
    let p = snapshot.database().primitives();
    p.iter().map(|p| p.trajectory().duration()).sum::<f64>() / p.len().max(1) as f64
}

/// Output positions of a response as a matrix (one row per output sample, one column per joint).
pub fn positions_matrix(response: &GenerateResponse) -> DMatrix<f64> {
    let samples = response.points.samples();
    DMatrix::from_fn(samples.len(), samples.nv, |r, c| samples.position(r)[c])
}

/// Fingertip positions (m) along a response's output samples.
///
/// # Errors
/// [`ReportError::Generate`] never; a forward-kinematics failure on a generated posture is reported as
/// [`ReportError::Plot`] naming `fingertip`.
pub fn fingertip_path(
    snapshot: &Snapshot,
    response: &GenerateResponse,
) -> Result<Vec<[f64; 3]>, ReportError> {
    let mut data = snapshot.model().make_data();
    response
        .points
        .iter()
        .map(|p| {
            tip_position(snapshot.model(), &mut data, p.positions)
                .map(|v| [v.x, v.y, v.z])
                .map_err(|e| ReportError::Plot {
                    file: "fingertip".into(),
                    message: e.to_string(),
                })
        })
        .collect()
}

/// The general structure's motions to `targets` (output positions, one matrix per target), from
/// `start` with `duration`: what every structure's similarity is measured against. `None` where the
/// general structure cannot answer (that target is then left out of every comparison).
pub fn reference_motions(
    general: &Snapshot,
    targets: &[[f64; 3]],
    duration: f64,
    start: &[f64],
) -> Vec<Option<DMatrix<f64>>> {
    targets
        .iter()
        .map(|t| {
            generate(general, &report_request(*t, duration, start))
                .ok()
                .map(|r| positions_matrix(&r))
        })
        .collect()
}
