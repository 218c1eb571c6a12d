//! The report of one snapshot (what `GET /snapshots/{id}/report` answers): its structure-table row,
//! its evolution history and its similarity to a general structure, with the plots that make sense
//! for one snapshot.
//!
//! The row is computed by the same [`super::structure_row`] as the comparison report, over a
//! validation grid of targets inside the snapshot's own condition box. The similarity reference is
//! the snapshot itself when it is general (so its similarity is 0), else the same primitives
//! restructured as the default general structure ([`StructureSpec::default`]); the answer says
//! which.
//!
//! Its trade-off ([`super::pareto`], plot `pareto`, field `pareto`) has the points the service can
//! compute for one snapshot in a few seconds: leave one subject out on its primitives (generated,
//! quintic, real reaches), the same with `optimize: true`, its human ancestors when it has evolved,
//! its general reference when it is clustered, and its history per generation. The ProMP peer (a
//! Python program) and the band sweep (one evolution per band) are left to `evomotion report`, as
//! the plot says. The plot `answer` is its [`super::representative_answer`].

use serde::Serialize;

use super::pareto::{self, ParetoPoint};
use super::structure::check_comparable;
use super::{
    AnswerSummary, Labelled, Plot, ReportError, StructureRow, draw_answer, draw_pareto, draw_plots,
    mean_duration, reference_motions, representative_answer, structure_row_with_loso, targets_a_b,
    validation_targets,
};
use crate::database::StructureSpec;
use crate::quality::{LosoOptions, LosoReport};
use crate::snapshot::{GenerationRow, Snapshot};

/// Largest validation grid dimension a single-snapshot report accepts (so at most 8³ = 512 targets,
/// about two generations each).
pub const MAX_GRID: usize = 8;

/// What the similarity of a snapshot report was measured against.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimilarityReference {
    /// `self` (a general snapshot against itself) or `restructured` (its primitives as the default
    /// general structure).
    pub kind: &'static str,
    /// The reference's structure spec.
    pub structure: String,
    /// Primitives the reference holds (the snapshot's own).
    pub primitives: usize,
    /// In words.
    pub description: String,
}

/// The validation grid a snapshot report used.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Validation {
    /// Cells per axis of the condition box; the targets are their centres.
    pub grid: [usize; 3],
    /// Corner of the snapshot's condition box, m.
    pub box_min: [f64; 3],
    /// Opposite corner, m.
    pub box_max: [f64; 3],
    /// The targets, m, x fastest.
    pub targets: Vec<[f64; 3]>,
    /// Duration of every motion, s (mean duration of the snapshot's primitives).
    pub duration: f64,
    /// Output rate, Hz.
    pub rate_hz: f64,
    /// Start posture of every motion (the reference's rest posture), rad, at rest.
    pub start: Vec<f64>,
}

/// A plot of the report, by name and title.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlotRef {
    /// One of [`super::PLOT_NAMES`].
    pub name: &'static str,
    /// The title drawn at its top.
    pub title: String,
    /// Where a service serves it (set by the service, absent otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub url: Option<String>,
}

/// The report of one snapshot.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SnapshotReport {
    /// The snapshot's id.
    pub snapshot_id: String,
    /// Its checksum (`sha256:<hex>`).
    pub checksum: String,
    /// Its structure-table row; `similarity_rms` is against [`SnapshotReport::similarity_reference`].
    pub row: StructureRow,
    /// What the similarity was measured against.
    pub similarity_reference: SimilarityReference,
    /// The targets, duration, rate and start posture every motion used.
    pub validation: Validation,
    /// Target A of the trajectory plots, m.
    pub target_a: [f64; 3],
    /// Target B, m.
    pub target_b: [f64; 3],
    /// The evolution's history (the data of paper Fig. 4); empty when the snapshot was not evolved.
    pub history: Vec<GenerationRow>,
    /// The evolution's parameters, if it was evolved.
    pub evolution_params: Option<serde_json::Value>,
    /// The plots drawn with it.
    pub plots: Vec<PlotRef>,
    /// The trade-off's points (plot `pareto`; [`super::pareto`] says what each kind measures).
    pub pareto: Vec<ParetoPoint>,
    /// The representative answer (plot `answer`).
    pub answer: AnswerSummary,
}

/// What the service's trade-off plot says it leaves out, and why.
pub const PARETO_NOTES: [&str; 2] = [
    "ProMP (DFKI movement_primitives, scripts/promp_peer.py) is a Python peer the service cannot run: \
     it appears in the CLI report only (evomotion report --peer promp=FILE).",
    "The sweep of max_path_deviation_mm evolves the human database once per band (seconds each): it \
     appears in the CLI report only (evomotion report); the lower panel is this snapshot's own history.",
];

/// The trade-off of one snapshot (see the module docs), from the LOSO evaluation `loso` of its row
/// and its general reference `restructured` when it is clustered; with another person's distance
/// (mm).
///
/// # Errors
/// [`ReportError::Evaluate`] if the human ancestors cannot be built.
fn snapshot_pareto(
    snapshot: &Snapshot,
    loso: Option<&LosoReport>,
    restructured: Option<&Snapshot>,
) -> Result<(Vec<ParetoPoint>, Option<f64>), ReportError> {
    let model = snapshot.model();
    let database = snapshot.database();
    let label = format!("{} ({})", snapshot.id(), database.spec());
    let mut points = Vec::new();
    if let Some(report) = loso {
        points.extend(pareto::loso_points(&label, report, true));
    }
    if let Some(report) = pareto::loso(
        model,
        database,
        LosoOptions {
            optimize: true,
            ..LosoOptions::default()
        },
    ) {
        points.extend(pareto::optimize_point(&label, &report));
    }
    if pareto::is_evolved(database) {
        let ancestors = pareto::human_ancestors(model, database)?;
        if let Some(report) = pareto::loso(model, &ancestors, LosoOptions::default()) {
            let ancestors_label = format!("generation-0 ancestors of {label}");
            for mut p in pareto::loso_points(&ancestors_label, &report, false) {
                p.method = pareto::HUMAN_DATABASE.to_owned();
                points.push(p);
            }
        }
    }
    if let Some(reference) = restructured
        && let Some(report) = pareto::loso(model, reference.database(), LosoOptions::default())
    {
        let reference_label = format!("{} reference", reference.database().spec());
        points.extend(pareto::loso_points(&reference_label, &report, false));
    }
    if let Some(e) = snapshot.evolution() {
        points.extend(pareto::history_points(&label, &e.history, database.len()));
    }
    let other_person_mm = loso
        .and_then(pareto::overall)
        .and_then(|s| s.chord_other_person)
        .map(|m| 1e3 * m);
    Ok((points, other_person_mm))
}

/// Builds the report of `snapshot` over the validation grid `grid` (each dimension 1 to
/// [`MAX_GRID`]), with its plots.
///
/// # Errors
/// [`ReportError::Grid`] for a grid dimension out of range, [`ReportError::Empty`] for a database
/// without primitives, [`ReportError::Reference`] if the general reference cannot be built,
/// [`ReportError::Generate`] if a structure cannot reach target A or B, [`ReportError::Plot`] if
/// drawing fails.
pub fn snapshot_report(
    snapshot: &Snapshot,
    grid: [usize; 3],
) -> Result<(SnapshotReport, Vec<Plot>), ReportError> {
    for (axis, &n) in ["nx", "ny", "nz"].iter().zip(&grid) {
        if !(1..=MAX_GRID).contains(&n) {
            return Err(ReportError::Grid {
                parameter: axis,
                got: n,
                max: MAX_GRID,
            });
        }
    }
    let this = Labelled {
        label: snapshot.id().to_string(),
        snapshot,
    };
    check_comparable(&this, snapshot.model().nv())?;
    let general = StructureSpec::default();
    let restructured = if snapshot.database().spec().is_clustered() {
        let database =
            snapshot
                .database()
                .restructure(general)
                .map_err(|e| ReportError::Reference {
                    message: crate::telemetry::error_chain(&e),
                })?;
        let reference = snapshot
            .derive(
                None,
                format!("{general} of the primitives of {}", snapshot.id()),
                database,
                None,
            )
            .map_err(|e| ReportError::Reference {
                message: crate::telemetry::error_chain(&e),
            })?;
        Some(reference)
    } else {
        None
    };
    let reference = restructured.as_ref().unwrap_or(snapshot);
    let similarity_reference = match &restructured {
        Some(r) => SimilarityReference {
            kind: "restructured",
            structure: general.to_string(),
            primitives: r.database().len(),
            description: format!(
                "the same {} primitives restructured as the default general structure {general}",
                r.database().len()
            ),
        },
        None => SimilarityReference {
            kind: "self",
            structure: snapshot.database().spec().to_string(),
            primitives: snapshot.database().len(),
            description: "the snapshot itself (a general structure), so the similarity is 0"
                .to_string(),
        },
    };

    let (lo, hi) = snapshot.database().condition_box();
    let targets = validation_targets(lo, hi, grid);
    let duration = mean_duration(snapshot);
    let start = reference.database().rest_posture();
    let motions = reference_motions(reference, &targets, duration, &start);
    let (row, loso) = structure_row_with_loso(&this, &targets, &motions, duration, &start);
    let (pareto, other_person_mm) =
        snapshot_pareto(snapshot, loso.as_ref(), restructured.as_ref())?;

    let (target_a, target_b) = targets_a_b(lo, hi);
    let mut shown = vec![this.clone()];
    if let Some(r) = &restructured {
        shown.push(Labelled {
            label: format!("{general} reference"),
            snapshot: r,
        });
    }
    let mut plots = draw_plots(
        &shown,
        &shown[..1],
        &targets,
        [target_a, target_b],
        duration,
        &start,
    )?;
    let notes: Vec<String> = PARETO_NOTES.iter().map(|n| (*n).to_owned()).collect();
    plots.push(draw_pareto(
        &format!("snapshot {}", snapshot.id()),
        &pareto,
        other_person_mm,
        &notes,
    )?);
    let (answer, response) = representative_answer(snapshot, snapshot.id())?;
    plots.push(draw_answer(snapshot.id(), snapshot, &answer, &response)?);
    let report = SnapshotReport {
        snapshot_id: snapshot.id().to_string(),
        checksum: snapshot.checksum().to_string(),
        row,
        similarity_reference,
        validation: Validation {
            grid,
            box_min: lo,
            box_max: hi,
            targets,
            duration,
            rate_hz: super::REPORT_RATE_HZ,
            start,
        },
        target_a,
        target_b,
        history: snapshot
            .evolution()
            .as_ref()
            .map(|e| e.history.clone())
            .unwrap_or_default(),
        evolution_params: snapshot.evolution().map(|e| e.params.clone()),
        plots: plots
            .iter()
            .map(|p| PlotRef {
                name: p.name,
                title: p.title.clone(),
                url: None,
            })
            .collect(),
        pareto,
        answer,
    };
    Ok((report, plots))
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;

    fn shipped(name: &str) -> Snapshot {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("db_snapshots")
            .join(name);
        Snapshot::load(&path).expect("shipped snapshot loads")
    }

    #[test]
    fn a_grid_dimension_out_of_range_is_refused_by_name() {
        let snapshot = shipped("clustered_type2.json");
        for (grid, name, got) in [
            ([0, 1, 1], "nx", 0),
            ([1, MAX_GRID + 1, 1], "ny", MAX_GRID + 1),
            ([1, 1, 0], "nz", 0),
        ] {
            match snapshot_report(&snapshot, grid) {
                Err(ReportError::Grid {
                    parameter, got: g, ..
                }) => assert_eq!((parameter, g), (name, got)),
                other => panic!("{grid:?}: {other:?}"),
            }
        }
    }

    #[test]
    fn general_is_its_own_reference_and_clustered_is_compared_with_its_primitives_as_general() {
        let general = shipped("human.json");
        let (report, plots) = snapshot_report(&general, [1, 2, 1]).expect("report");
        assert_eq!(report.similarity_reference.kind, "self");
        assert_eq!(report.row.similarity_rms, 0.0);
        assert_eq!(report.validation.targets.len(), 2);
        assert!(
            report.history.is_empty(),
            "the human snapshot was not evolved"
        );
        let names: Vec<_> = plots.iter().map(|p| p.name).collect();
        assert_eq!(names, crate::report::PLOT_NAMES);
        for (plot, listed) in plots.iter().zip(&report.plots) {
            assert_eq!(plot.title, listed.title);
            assert!(plot.svg.contains(&plot.title), "{}", plot.name);
        }

        let clustered = shipped("clustered_type2.json");
        let (report, _) = snapshot_report(&clustered, [1, 2, 1]).expect("report");
        assert_eq!(report.similarity_reference.kind, "restructured");
        assert_eq!(
            report.similarity_reference.primitives,
            clustered.database().len()
        );
        assert!(report.row.similarity_rms > 0.0);
        assert_eq!(report.history, clustered.evolution().unwrap().history);
        // the box, and so the targets, are the snapshot's own
        let (lo, hi) = clustered.database().condition_box();
        assert_eq!(
            (report.validation.box_min, report.validation.box_max),
            (lo, hi)
        );
        assert_eq!(
            report.validation.targets,
            validation_targets(lo, hi, [1, 2, 1])
        );
    }
}
