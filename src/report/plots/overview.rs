//! The evolution overview: torque cost per generation, joint trajectories and fingertip paths to
//! two targets, and the workspace's conditions seen from above.

use plotters::prelude::*;

use super::{COLOURS, Motions, Series, lines, range, render};
use crate::generate::GenerateResponse;
use crate::report::{Labelled, ReportError};

/// Fig. 4: total and mean torque cost per generation, and the human drift, of each structure.
pub(in crate::report) fn costs_svg(
    title: &str,
    structures: &[Labelled<'_>],
) -> Result<String, ReportError> {
    let series = |f: fn(&crate::snapshot::GenerationRow) -> f64| -> Vec<Series> {
        structures
            .iter()
            .zip(COLOURS)
            .map(|(s, c)| {
                let rows = s
                    .snapshot
                    .evolution()
                    .as_ref()
                    .map(|e| e.history.as_slice())
                    .unwrap_or(&[]);
                (
                    format!("{} ({})", s.label, s.snapshot.database().spec()),
                    c,
                    rows.iter()
                        .map(|r| (f64::from(r.generation), f(r)))
                        .collect(),
                )
            })
            .collect()
    };
    render("costs.svg", (1500, 520), |root| {
        let root = root.titled(title, ("sans-serif", 17))?;
        let panels = root.split_evenly((1, 3));
        lines(
            &panels[0],
            "total torque cost of the database",
            "generation",
            "total cost (N²m²s)",
            &series(|r| r.total_cost),
            true,
        )?;
        lines(
            &panels[1],
            "mean torque cost per primitive",
            "generation",
            "mean cost (N²m²s)",
            &series(|r| r.mean_cost),
            true,
        )?;
        lines(
            &panels[2],
            "human drift",
            "generation",
            "RMS joint distance (rad)",
            &series(|r| r.human_drift),
            true,
        )?;
        Ok(())
    })
}

/// Joint trajectories to one target under each structure (paper Fig. 6), one panel per joint.
pub(in crate::report) fn joints_svg(
    title: &str,
    name: &str,
    motions: &[(String, GenerateResponse, Vec<[f64; 3]>)],
    joints: &[String],
) -> Result<String, ReportError> {
    let nv = joints.len();
    let cols = 4usize;
    let rows = nv.div_ceil(cols).max(1);
    let file = format!("{name}.svg");
    render(&file, (1500, 330 * rows as u32 + 40), |root| {
        let root = root.titled(title, ("sans-serif", 17))?;
        let panels = root.split_evenly((rows, cols));
        for (j, joint) in joints.iter().enumerate() {
            let series: Vec<_> = motions
                .iter()
                .zip(COLOURS)
                .map(|((label, r, _), c)| {
                    (
                        label.clone(),
                        c,
                        r.points
                            .iter()
                            .map(|p| (p.time_from_start, p.positions[j]))
                            .collect(),
                    )
                })
                .collect();
            lines(&panels[j], joint, "time (s)", "angle (rad)", &series, false)?;
        }
        Ok(())
    })
}

/// Fingertip paths to A and B under each structure, top and side views (paper Fig. 7).
pub(in crate::report) fn fingertip_svg(
    title: &str,
    motions: &[([f64; 3], Motions)],
) -> Result<String, ReportError> {
    render("fingertip_paths.svg", (1400, 620), |root| {
        let root = root.titled(title, ("sans-serif", 17))?;
        let panels = root.split_evenly((1, 2));
        for (panel, (axes, caption)) in panels.iter().zip([
            ((0usize, 1usize), "top view: x forward, y left (m)"),
            ((0, 2), "side view: x forward, z up (m)"),
        ]) {
            let pts = || {
                motions.iter().flat_map(|(t, per)| {
                    per.iter()
                        .flat_map(|m| m.2.iter().copied())
                        .chain(std::iter::once(*t))
                })
            };
            let xr = range(pts().map(|p| p[axes.0]));
            let yr = range(pts().map(|p| p[axes.1]));
            let mut chart = ChartBuilder::on(panel)
                .caption(caption, ("sans-serif", 15))
                .margin(10)
                .x_label_area_size(36)
                .y_label_area_size(60)
                .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)?;
            chart.configure_mesh().x_labels(8).y_labels(8).draw()?;
            for (k, (target, per)) in motions.iter().enumerate() {
                for ((label, _, tip), c) in per.iter().zip(COLOURS) {
                    let s = chart.draw_series(LineSeries::new(
                        tip.iter().map(|p| (p[axes.0], p[axes.1])),
                        c.stroke_width(2),
                    ))?;
                    if k == 0 {
                        s.label(label.as_str()).legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                        });
                    }
                }
                let t = (target[axes.0], target[axes.1]);
                chart.draw_series(std::iter::once(Cross::new(t, 7, BLACK.stroke_width(2))))?;
                chart.draw_series(std::iter::once(Text::new(
                    if k == 0 { "A" } else { "B" },
                    t,
                    ("sans-serif", 16).into_font(),
                )))?;
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()?;
        }
        Ok(())
    })
}

/// Top view (x–y) of the workspace: each structure's conditions and cells, the validation targets
/// and A, B.
pub(in crate::report) fn workspace_svg(
    title: &str,
    structures: &[Labelled<'_>],
    targets: &[[f64; 3]],
    a: [f64; 3],
    b: [f64; 3],
) -> Result<String, ReportError> {
    render("workspace.svg", (1500, 560), |root| {
        let root = root.titled(title, ("sans-serif", 17))?;
        let panels = root.split_evenly((1, structures.len().max(1)));
        let all = || {
            structures
                .iter()
                .flat_map(|s| {
                    s.snapshot
                        .database()
                        .primitives()
                        .iter()
                        .map(|p| p.condition())
                })
                .chain(structures.iter().flat_map(|s| {
                    s.snapshot
                        .database()
                        .cell_boxes()
                        .into_iter()
                        .flat_map(|(lo, hi)| [lo, hi])
                }))
                .chain(targets.iter().copied())
        };
        let xr = range(all().map(|p| p[0]));
        let yr = range(all().map(|p| p[1]));
        for ((panel, s), c) in panels.iter().zip(structures).zip(COLOURS) {
            let db = &s.snapshot.database();
            let mut chart = ChartBuilder::on(panel)
                .caption(
                    format!("{}: {} ({} primitives)", s.label, db.spec(), db.len()),
                    ("sans-serif", 15),
                )
                .margin(10)
                .x_label_area_size(36)
                .y_label_area_size(50)
                .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)?;
            chart.configure_mesh().x_labels(6).y_labels(6).draw()?;
            for (lo, hi) in db.cell_boxes() {
                chart.draw_series(std::iter::once(Rectangle::new(
                    [(lo[0], lo[1]), (hi[0], hi[1])],
                    c.mix(0.7).stroke_width(1),
                )))?;
            }
            chart.draw_series(
                targets
                    .iter()
                    .map(|t| Cross::new((t[0], t[1]), 4, RGBColor(150, 150, 150).stroke_width(1))),
            )?;
            chart.draw_series(
                db.primitives()
                    .iter()
                    .map(|p| Circle::new((p.condition()[0], p.condition()[1]), 4, c.filled())),
            )?;
            for (t, name) in [(a, "A"), (b, "B")] {
                chart.draw_series(std::iter::once(Cross::new(
                    (t[0], t[1]),
                    8,
                    BLACK.stroke_width(2),
                )))?;
                chart.draw_series(std::iter::once(Text::new(
                    name,
                    (t[0], t[1]),
                    ("sans-serif", 16).into_font(),
                )))?;
            }
        }
        Ok(())
    })
}

/// Title of the cost plot.
pub(in crate::report) const COSTS_TITLE: &str = "Torque cost per generation (paper Fig. 4) and human drift (RMS rad from the generation-0 reaches)";

/// Title of the workspace plot.
pub(in crate::report) const WORKSPACE_TITLE: &str = "Workspace, top view (x forward, y left, m): conditions (dots), \
     cells (rectangles), validation targets (grey ×), A and B (black ×)";

/// Title of the joint-trajectory plot to target `name` under the structures `labels`.
pub(in crate::report) fn trajectories_title(
    name: &str,
    target: [f64; 3],
    labels: &[&str],
) -> String {
    format!(
        "Joint trajectories to target {name} = ({:.3}, {:.3}, {:.3}) m: {} (paper Fig. 6)",
        target[0],
        target[1],
        target[2],
        labels.join(", ")
    )
}

/// Title of the fingertip-path plot under the structures `labels`.
pub(in crate::report) fn fingertip_title(labels: &[&str]) -> String {
    format!(
        "Fingertip paths to targets A and B (crosses) under {} (paper Fig. 7)",
        labels.join(", ")
    )
}
