//! `evomotion structure search`: the smallest clustered structure whose motions stay within given
//! bounds of the general structure's on the validation grid.

use serde::Serialize;

use super::{
    Labelled, ReportError, StructureRow, VALIDATION_GRID, mean_duration, structure_table,
    validation_targets,
};
use crate::database::StructureSpec;
use crate::snapshot::Snapshot;

/// Bounds a candidate must meet, relative to the general structure.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SearchBounds {
    /// Largest mean RMS joint distance to the general structure's motions, rad.
    pub max_rms: f64,
    /// Largest mean torque cost as a multiple of the general structure's.
    pub max_torque_ratio: f64,
    /// Largest mean squared-jerk cost as a multiple of the general structure's.
    pub max_jerk_ratio: f64,
}

/// One candidate tried.
#[derive(Debug, Clone, Serialize)]
pub struct Candidate {
    /// Its table row (against the general structure).
    pub row: StructureRow,
    /// Whether it meets the bounds (and answered every target the general one did).
    pub within_bounds: bool,
}

/// What the search found.
#[derive(Debug, Clone, Serialize)]
pub struct SearchOutcome {
    /// The bounds.
    pub bounds: SearchBounds,
    /// The general structure's row.
    pub general: StructureRow,
    /// Every candidate tried, smallest (fewest primitives, then bytes) first.
    pub candidates: Vec<Candidate>,
    /// Index into `candidates` of the answer: the first within bounds; `None` if none is.
    pub chosen: Option<usize>,
}

/// Candidate grids: `nx, ny ∈ 1..=3`, `nz ∈ 1..=2`, `per_cell ∈ 1..=4`.
pub fn candidate_specs() -> Vec<StructureSpec> {
    let mut out = Vec::new();
    for nx in 1..=3 {
        for ny in 1..=3 {
            for nz in 1..=2 {
                for per_cell in 1..=4 {
                    out.push(StructureSpec::Clustered {
                        nx,
                        ny,
                        nz,
                        per_cell,
                    });
                }
            }
        }
    }
    out
}

fn within(row: &StructureRow, general: &StructureRow, b: &SearchBounds) -> bool {
    row.failed == 0
        && row.answered == general.answered
        && row.similarity_rms <= b.max_rms
        && row.torque_cost <= b.max_torque_ratio * general.torque_cost
        && row.squared_jerk_cost <= b.max_jerk_ratio * general.squared_jerk_cost
}

/// Tries every candidate restructuring of `from` (kept unevolved), measured against `from` itself as
/// the general structure, sorted smallest first; the answer is the smallest within `bounds`.
///
/// # Errors
/// [`ReportError::Empty`] for an empty database; a candidate that cannot be built is skipped.
pub fn search(
    from: &Snapshot,
    bounds: SearchBounds,
) -> Result<(SearchOutcome, Option<Snapshot>), ReportError> {
    if from.database().is_empty() {
        return Err(ReportError::Empty {
            structure: "from".into(),
        });
    }
    let (lo, hi) = from.database().condition_box();
    let targets = validation_targets(lo, hi, VALIDATION_GRID);
    let duration = mean_duration(from);
    let general = structure_table(
        &[Labelled {
            label: "general".into(),
            snapshot: from,
        }],
        &targets,
        duration,
    )?
    .remove(0);
    let mut snaps = Vec::new();
    for spec in candidate_specs() {
        let Ok(db) = from.database().restructure(spec) else {
            continue;
        };
        let Ok(snap) = from.derive(None, format!("{spec} of {}", from.id()), db, None) else {
            continue;
        };
        snaps.push(snap);
    }
    snaps.sort_by_key(|s| (s.database().len(), s.size_bytes()));
    let mut candidates = Vec::with_capacity(snaps.len());
    for snap in &snaps {
        let rows = structure_table(
            &[
                Labelled {
                    label: "general".into(),
                    snapshot: from,
                },
                Labelled {
                    label: snap.database().spec().to_string(),
                    snapshot: snap,
                },
            ],
            &targets,
            duration,
        )?;
        let row = rows[1].clone();
        let within_bounds = within(&row, &general, &bounds);
        candidates.push(Candidate { row, within_bounds });
    }
    let chosen = candidates.iter().position(|c| c.within_bounds);
    let answer = chosen.map(|i| snaps.swap_remove(i));
    Ok((
        SearchOutcome {
            bounds,
            general,
            candidates,
            chosen,
        },
        answer,
    ))
}
