//! The report's plots, each rendered from the motions it shows.

use crate::generate::{GenerateResponse, generate};
use crate::snapshot::Snapshot;

use super::answer::{self, AnswerSummary};
use super::pareto::ParetoPoint;
use super::plots;
use super::requests::{fingertip_path, report_request};
use super::{Labelled, ReportError};

/// Names of the plots of a report, in order (the CLI writes each as `<name>.svg`): the first five
/// by [`draw_plots`], then `pareto` ([`draw_pareto`]) and `answer` ([`draw_answer`]).
pub const PLOT_NAMES: [&str; 7] = [
    "costs",
    "trajectories_A",
    "trajectories_B",
    "fingertip_paths",
    "workspace",
    "pareto",
    "answer",
];

/// One rendered plot.
#[derive(Debug, Clone, PartialEq)]
pub struct Plot {
    /// One of [`PLOT_NAMES`].
    pub name: &'static str,
    /// The title drawn at its top.
    pub title: String,
    /// The SVG document.
    pub svg: String,
}

/// Each structure's motions to `target` (from `start`, with `duration`) with their fingertip paths.
///
/// # Errors
/// [`ReportError::Generate`] naming the structure that cannot answer.
fn motions_to(
    structures: &[Labelled<'_>],
    target: [f64; 3],
    duration: f64,
    start: &[f64],
) -> Result<plots::Motions, ReportError> {
    let mut per = Vec::with_capacity(structures.len());
    for s in structures {
        let r =
            generate(s.snapshot, &report_request(target, duration, start)).map_err(|source| {
                ReportError::Generate {
                    structure: s.label.clone(),
                    target,
                    source,
                }
            })?;
        let tip = fingertip_path(s.snapshot, &r)?;
        per.push((s.label.clone(), r, tip));
    }
    Ok(per)
}

/// Draws the trade-off plot (`pareto`) of `points`, its title naming the databases `what`, with
/// another person's distance (mm) as a vertical line and `notes` under the panels.
///
/// # Errors
/// [`ReportError::Plot`] if drawing fails.
pub fn draw_pareto(
    what: &str,
    points: &[ParetoPoint],
    other_person_mm: Option<f64>,
    notes: &[String],
) -> Result<Plot, ReportError> {
    let title = plots::pareto_title(what);
    let svg = plots::pareto_svg(&title, points, other_person_mm, notes)?;
    Ok(Plot {
        name: PLOT_NAMES[5],
        title,
        svg,
    })
}

/// Draws the answer plot (`answer`): q, q̇, q̈ and τ of `response` (the representative answer of
/// `label`, summarised by `summary`) against time, every joint.
///
/// # Errors
/// [`ReportError::Plot`] if drawing fails.
pub fn draw_answer(
    label: &str,
    snapshot: &Snapshot,
    summary: &AnswerSummary,
    response: &GenerateResponse,
) -> Result<Plot, ReportError> {
    let title = answer::answer_title(label, summary, crate::generate::LIMITS.default_rate_hz);
    let svg = plots::answer_svg(&title, response, &snapshot.robot().joint_names)?;
    Ok(Plot {
        name: PLOT_NAMES[6],
        title,
        svg,
    })
}

/// Draws the report's first five plots ([`PLOT_NAMES`]): joint trajectories to targets A and B
/// (`ab`) and fingertip paths to both under each of `structures` (up to three, drawn in that
/// order), and, for each of `overview` (up to three), the cost per generation with the human drift
/// and a workspace panel with its conditions, its cells and the validation `targets`. Every motion
/// starts at `start` and lasts `duration`.
///
/// # Errors
/// [`ReportError::Generate`] if a structure cannot reach A or B; [`ReportError::Plot`] if drawing
/// fails.
pub fn draw_plots(
    structures: &[Labelled<'_>],
    overview: &[Labelled<'_>],
    targets: &[[f64; 3]],
    ab: [[f64; 3]; 2],
    duration: f64,
    start: &[f64],
) -> Result<Vec<Plot>, ReportError> {
    let Some(first) = structures.first() else {
        return Ok(Vec::new());
    };
    let labels: Vec<&str> = structures.iter().map(|s| s.label.as_str()).collect();
    let joints = &first.snapshot.robot().joint_names;
    let mut out = Vec::with_capacity(PLOT_NAMES.len());
    out.push(Plot {
        name: PLOT_NAMES[0],
        title: plots::COSTS_TITLE.to_string(),
        svg: plots::costs_svg(plots::COSTS_TITLE, overview)?,
    });
    let mut motions = Vec::with_capacity(2);
    for target in ab {
        motions.push((target, motions_to(structures, target, duration, start)?));
    }
    for ((name, letter), (target, per)) in PLOT_NAMES[1..3].iter().zip(["A", "B"]).zip(&motions) {
        let title = plots::trajectories_title(letter, *target, &labels);
        let svg = plots::joints_svg(&title, name, per, joints)?;
        out.push(Plot { name, title, svg });
    }
    let title = plots::fingertip_title(&labels);
    let svg = plots::fingertip_svg(&title, &motions)?;
    out.push(Plot {
        name: PLOT_NAMES[3],
        title,
        svg,
    });
    out.push(Plot {
        name: PLOT_NAMES[4],
        title: plots::WORKSPACE_TITLE.to_string(),
        svg: plots::workspace_svg(plots::WORKSPACE_TITLE, overview, targets, ab[0], ab[1])?,
    });
    Ok(out)
}
