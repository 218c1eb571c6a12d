//! The fingertip path of a motion and its distance to another: the hand-path measures that the
//! evolution's hand band, `optimize`'s band and the quality evaluations all use.
//!
//! A fingertip path `p(s_k)` is the forward kinematics of a motion's 101 knots (`s_k = k/100`). Its
//! chord-removed form is `p̃(s) = p(s) − [p(0) + s·(p(1) − p(0))]`: the straight line from the start
//! to the end of the reach taken away, so that two reaches between different points (another person,
//! another target) are compared by the *shape* of their hand paths. The distance between two motions
//! is the RMS over the knots of `‖p̃_a(s_k) − p̃_b(s_k)‖` (metres). Two motions with the same start and
//! final posture have the same chord, so for them it is the RMS of `‖p_a(s_k) − p_b(s_k)‖`.

use nalgebra::{DMatrix, Vector3};

use super::{RobotData, RobotError, RobotModel, tip_position};

/// The fingertip positions (metres, base frame) of every row of `samples` (one posture per row).
///
/// # Errors
/// A robot error if a row has the wrong length or is not finite.
pub fn fingertip_path(
    model: &RobotModel,
    data: &mut RobotData,
    samples: &DMatrix<f64>,
) -> Result<Vec<Vector3<f64>>, RobotError> {
    let mut q = vec![0.0; samples.ncols()];
    (0..samples.nrows())
        .map(|k| {
            for (j, value) in q.iter_mut().enumerate() {
                *value = samples[(k, j)];
            }
            tip_position(model, data, &q)
        })
        .collect()
}

/// The path with its chord removed: `p̃(s_k) = p(s_k) − [p(0) + s_k·(p(1) − p(0))]`, `s_k = k/(K−1)`
/// for `K` points (a single point or none: returned as zeros).
pub fn chord_removed(path: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
    let (Some(first), Some(last)) = (path.first(), path.last()) else {
        return Vec::new();
    };
    let intervals = (path.len().max(2) - 1) as f64;
    path.iter()
        .enumerate()
        .map(|(k, p)| {
            let s = k as f64 / intervals;
            p - (first + s * (last - first))
        })
        .collect()
}

/// Chord-removed RMS distance between two paths of the same length (metres):
/// `√(mean_k ‖p̃_a(s_k) − p̃_b(s_k)‖²)`; 0 for empty paths.
///
/// # Panics
/// If the lengths differ (an internal invariant: both are paths on one grid).
pub fn chord_removed_rms(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> f64 {
    assert_eq!(a.len(), b.len(), "paths on one grid have one length");
    if a.is_empty() {
        return 0.0;
    }
    let (ca, cb) = (chord_removed(a), chord_removed(b));
    let sum: f64 = ca
        .iter()
        .zip(&cb)
        .map(|(x, y)| (x - y).norm_squared())
        .sum();
    (sum / a.len() as f64).sqrt()
}

/// Chord-removed RMS fingertip distance (metres) between two motions on the same grid.
///
/// # Errors
/// A robot error if a row has the wrong length or is not finite.
///
/// # Panics
/// If the two sample matrices have different row counts.
pub fn fingertip_chord_distance(
    model: &RobotModel,
    data: &mut RobotData,
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
) -> Result<f64, RobotError> {
    let pa = fingertip_path(model, data, a)?;
    let pb = fingertip_path(model, data, b)?;
    Ok(chord_removed_rms(&pa, &pb))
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
