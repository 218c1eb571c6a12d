//! The report's SVG plots, rendered in memory with plotters: the shared chart helpers and the answer
//! plot here, the evolution overview (costs, trajectories, fingertip paths, workspace) in
//! `overview`, the trade-off in `tradeoff`.

mod overview;
mod tradeoff;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::ReportError;
use crate::generate::GenerateResponse;

pub(super) use overview::{
    COSTS_TITLE, WORKSPACE_TITLE, costs_svg, fingertip_svg, fingertip_title, joints_svg,
    trajectories_title, workspace_svg,
};
pub(super) use tradeoff::{pareto_svg, pareto_title};

type DrawResult = Result<(), Box<dyn std::error::Error>>;
/// A labelled, coloured polyline.
type Series = (String, RGBColor, Vec<(f64, f64)>);
/// One target's motions: (label, response, fingertip path) per structure.
pub(super) type Motions = Vec<(String, GenerateResponse, Vec<[f64; 3]>)>;

/// Colours of general, type 1, type 2.
const COLOURS: [RGBColor; 3] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
];

fn render(
    file: &str,
    size: (u32, u32),
    f: impl FnOnce(&DrawingArea<SVGBackend<'_>, Shift>) -> DrawResult,
) -> Result<String, ReportError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        let result = root
            .fill(&WHITE)
            .map_err(|e| e.into())
            .and_then(|()| f(&root))
            .and_then(|()| root.present().map_err(|e| e.into()));
        result.map_err(|e: Box<dyn std::error::Error>| ReportError::Plot {
            file: file.into(),
            message: e.to_string(),
        })?;
    }
    Ok(svg)
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    // a constant series (the waist the humans never turned) gets a readable ±0.05 window, so its
    // axis ticks are distinct numbers rather than a column of "0.0"
    let pad = if hi - lo < 1e-6 {
        0.05
    } else {
        (hi - lo) * 0.08
    };
    (lo - pad, hi + pad)
}

/// One chart of several labelled polylines, with their legend.
fn lines(
    area: &DrawingArea<SVGBackend<'_>, Shift>,
    caption: &str,
    x_desc: &str,
    y_desc: &str,
    series: &[Series],
    markers: bool,
) -> DrawResult {
    lines_with_legend(
        area,
        caption,
        x_desc,
        y_desc,
        series,
        markers,
        Some(SeriesLabelPosition::MiddleRight),
    )
}

/// [`lines`] with the legend at `legend` (`None`: no legend).
fn lines_with_legend(
    area: &DrawingArea<SVGBackend<'_>, Shift>,
    caption: &str,
    x_desc: &str,
    y_desc: &str,
    series: &[Series],
    markers: bool,
    legend: Option<SeriesLabelPosition>,
) -> DrawResult {
    let xr = range(series.iter().flat_map(|s| s.2.iter().map(|p| p.0)));
    let yr = range(series.iter().flat_map(|s| s.2.iter().map(|p| p.1)));
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 15))
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(60)
        .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .x_labels(8)
        .y_labels(6)
        .draw()?;
    for (name, colour, points) in series {
        let c = *colour;
        chart
            .draw_series(LineSeries::new(points.iter().copied(), c.stroke_width(2)))?
            .label(name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
        if markers {
            chart.draw_series(points.iter().map(|p| Circle::new(*p, 3, c.filled())))?;
        }
    }
    if let Some(position) = legend {
        chart
            .configure_series_labels()
            .position(position)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    Ok(())
}

/// Colours of the trade-off's methods and of the answer's joints (matplotlib's tab10).
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// The answer plot: positions, velocities, accelerations and efforts against time, all joints, one
/// panel each.
pub(super) fn answer_svg(
    title: &str,
    response: &GenerateResponse,
    joints: &[String],
) -> Result<String, ReportError> {
    type Quantity = for<'p> fn(&crate::generate::TrajectoryPoint<'p>) -> &'p [f64];
    let panels: [(&str, &str, Quantity); 4] = [
        ("positions q", "q (rad)", |p| p.positions),
        (
            "velocities q̇ (joint colours as for q)",
            "q̇ (rad/s)",
            |p| p.velocities,
        ),
        (
            "accelerations q̈ (joint colours as for q)",
            "q̈ (rad/s²)",
            |p| p.accelerations,
        ),
        (
            "effort τ, inverse dynamics of the samples (joint colours as for q)",
            "τ (N·m)",
            |p| p.effort,
        ),
    ];
    render("answer.svg", (1500, 1000), |root| {
        let root = root.titled(title, ("sans-serif", 17))?;
        let areas = root.split_evenly((2, 2));
        for (i, (area, (caption, y_desc, quantity))) in areas.iter().zip(panels).enumerate() {
            let series: Vec<Series> = joints
                .iter()
                .enumerate()
                .zip(PALETTE.iter().cycle())
                .map(|((j, name), c)| {
                    (
                        name.clone(),
                        *c,
                        response
                            .points
                            .iter()
                            .map(|p| (p.time_from_start, quantity(&p)[j]))
                            .collect(),
                    )
                })
                .collect();
            let legend = (i == 0).then_some(SeriesLabelPosition::UpperRight);
            lines_with_legend(area, caption, "time (s)", y_desc, &series, false, legend)?;
        }
        Ok(())
    })
}
