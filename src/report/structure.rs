//! A structure's row of the table: size, cost and similarity to the general structure's motions.

use nalgebra::DMatrix;

use crate::generate::generate;
use crate::motion::rms_joint_distance;
use crate::quality::{LosoReport, leave_one_subject_out, with_structure};

use super::pareto;
use super::requests::{positions_matrix, reference_motions, report_request};
use super::{Labelled, ReportError, StructureRow};

/// Checks that a structure can be compared with a general structure of `nv` joints.
pub(super) fn check_comparable(s: &Labelled<'_>, nv: usize) -> Result<(), ReportError> {
    if s.snapshot.database().is_empty() {
        return Err(ReportError::Empty {
            structure: s.label.clone(),
        });
    }
    if s.snapshot.model().nv() != nv {
        return Err(ReportError::Robot {
            structure: s.label.clone(),
            expected: nv,
            got: s.snapshot.model().nv(),
        });
    }
    Ok(())
}

/// One row of the structure table: `s` answers every target whose `reference` motion exists (from
/// `start`, with `duration`), and its means are taken over the targets it answered; one it cannot
/// answer counts as `failed`, one without a reference motion as `reference_unanswered`. Human-likeness is the leave-one-subject-out evaluation of its own
/// primitives under its own structure.
pub fn structure_row(
    s: &Labelled<'_>,
    targets: &[[f64; 3]],
    reference: &[Option<DMatrix<f64>>],
    duration: f64,
    start: &[f64],
) -> StructureRow {
    structure_row_with_loso(s, targets, reference, duration, start).0
}

/// [`structure_row`] with the leave-one-subject-out evaluation its human-likeness comes from (`None`
/// when it cannot run: fewer than two subjects, or primitives without one).
pub fn structure_row_with_loso(
    s: &Labelled<'_>,
    targets: &[[f64; 3]],
    reference: &[Option<DMatrix<f64>>],
    duration: f64,
    start: &[f64],
) -> (StructureRow, Option<LosoReport>) {
    let (mut answered, mut failed, mut reference_unanswered) = (0usize, 0usize, 0usize);
    let (mut torque, mut jerk, mut reach, mut max_reach, mut sim) = (0.0, 0.0, 0.0, 0.0f64, 0.0);
    for (t, reference) in targets.iter().zip(reference) {
        let Some(reference) = reference else {
            reference_unanswered += 1;
            continue;
        };
        match generate(s.snapshot, &report_request(*t, duration, start)) {
            Ok(r) => {
                answered += 1;
                torque += r.measures.torque_cost;
                jerk += r.measures.squared_jerk_cost;
                reach += r.measures.reach_error;
                max_reach = max_reach.max(r.measures.reach_error);
                sim += rms_joint_distance(&positions_matrix(&r), reference);
            }
            Err(_) => failed += 1,
        }
    }
    let n = answered.max(1) as f64;
    let snap = s.snapshot;
    let spec = *snap.database().spec();
    let report = leave_one_subject_out(
        snap.model(),
        snap.database(),
        &spec.to_string(),
        with_structure(spec),
    )
    .ok();
    let loso = report.as_ref().and_then(pareto::overall);
    let row = StructureRow {
        label: s.label.clone(),
        structure: spec.to_string(),
        snapshot_id: snap.id().to_string(),
        primitives: snap.database().len(),
        bytes: snap.size_bytes(),
        generations: snap
            .evolution()
            .as_ref()
            .and_then(|e| e.history.last())
            .map_or(0, |r| r.generation),
        database_cost: snap.database().total_cost(),
        answered,
        failed,
        reference_unanswered,
        torque_cost: torque / n,
        similarity_rms: sim / n,
        squared_jerk_cost: jerk / n,
        reach_error: reach / n,
        max_reach_error: max_reach,
        loso_rms: loso.map(|l| l.rms_generated),
        loso_rms_min_jerk: loso.map(|l| l.rms_min_jerk),
    };
    (row, report)
}

/// Computes the structure table: every structure answers every validation target from the general
/// structure's rest posture; `structures[0]` is the general structure the similarity is measured
/// against. A target the general structure cannot answer is dropped from the comparison; one another
/// structure cannot answer counts as `failed` (see [`structure_row`]).
///
/// # Errors
/// [`ReportError::Empty`] for an empty snapshot, [`ReportError::Robot`] for a different robot.
pub fn structure_table(
    structures: &[Labelled<'_>],
    targets: &[[f64; 3]],
    duration: f64,
) -> Result<Vec<StructureRow>, ReportError> {
    Ok(structure_table_with_loso(structures, targets, duration)?
        .into_iter()
        .map(|(row, _)| row)
        .collect())
}

/// [`structure_table`] with each row's leave-one-subject-out evaluation
/// ([`structure_row_with_loso`]).
///
/// # Errors
/// As [`structure_table`].
pub fn structure_table_with_loso(
    structures: &[Labelled<'_>],
    targets: &[[f64; 3]],
    duration: f64,
) -> Result<Vec<(StructureRow, Option<LosoReport>)>, ReportError> {
    let Some(general) = structures.first() else {
        return Ok(Vec::new());
    };
    let nv = general.snapshot.model().nv();
    for s in structures {
        check_comparable(s, nv)?;
    }
    let start = general.snapshot.database().rest_posture();
    let reference = reference_motions(general.snapshot, targets, duration, &start);
    Ok(structures
        .iter()
        .map(|s| structure_row_with_loso(s, targets, &reference, duration, &start))
        .collect())
}
