//! The trade-off plot: torque cost against the distance of the hand to people, per method, with
//! the hand-band sweep and the leave-one-subject-out charts.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{DrawResult, PALETTE, range, render};
use crate::report::ReportError;
use crate::report::pareto::{ParetoKind, ParetoPoint, step_label};

/// Colours of the sweep curves, in the order the sweeps come (the line operator's first).
const SWEEP_COLOURS: [RGBColor; 4] = [
    RGBColor(90, 90, 90),
    RGBColor(0, 128, 110),
    RGBColor(176, 72, 20),
    RGBColor(110, 60, 160),
];

/// A sweep: the database label its points share, and its points, narrowest band first.
type Sweep<'p> = (&'p str, Vec<&'p ParetoPoint>);

/// Whether a history point is the last generation of a sweep's evolution (named by its band) rather
/// than a row of a snapshot's own history (named `generation g`).
fn is_sweep_history(p: &ParetoPoint) -> bool {
    p.kind == ParetoKind::History && !p.method.starts_with("generation ")
}

/// The sweeps' points of `kind`, one sweep per database label in the order they first come, each
/// narrowest band first, no band last.
fn sweeps_of(points: &[ParetoPoint], kind: ParetoKind) -> Vec<Sweep<'_>> {
    let mut sweeps: Vec<Sweep<'_>> = Vec::new();
    for p in points.iter().filter(|p| match kind {
        ParetoKind::History => is_sweep_history(p),
        _ => p.kind == kind,
    }) {
        match sweeps.iter_mut().find(|(s, _)| *s == p.structure) {
            Some((_, rows)) => rows.push(p),
            None => sweeps.push((&p.structure, vec![p])),
        }
    }
    for (_, sweep) in &mut sweeps {
        sweep.sort_by(|a, b| {
            let band = |p: &ParetoPoint| p.band_mm.unwrap_or(f64::INFINITY);
            let share = |p: &ParetoPoint| p.hand_blend.unwrap_or(0.0);
            band(a)
                .total_cmp(&band(b))
                .then(share(a).total_cmp(&share(b)))
        });
    }
    sweeps
}

/// The colour of the sweep whose database `structure` is (a sweep's own points) or whose band it
/// is (the method points of one of its bands, named `label, band b mm`), if any.
fn sweep_colour(sweeps: &[Sweep<'_>], structure: &str) -> Option<RGBColor> {
    sweeps
        .iter()
        .zip(SWEEP_COLOURS.iter().cycle())
        .find(|((label, rows), _)| {
            structure == *label
                || rows.iter().any(|p| {
                    structure == format!("{label}, {}", step_label(p.band_mm, p.hand_blend))
                })
        })
        .map(|(_, c)| *c)
}

/// The label of a sweep point on the plot: `10 mm`, `no band`, or `share 0.6` for a hand blend.
fn band_text(p: &ParetoPoint) -> String {
    if let Some(share) = p.hand_blend {
        return format!("share {share}");
    }
    p.band_mm
        .map_or_else(|| "no band".to_owned(), |b| format!("{b} mm"))
}

/// A chart area of the SVG backend.
type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;

/// What a LOSO chart of the trade-off draws besides its points.
struct LosoChart<'p> {
    caption: &'p str,
    x: (f64, f64),
    y: (f64, f64),
    /// Points drawn with a text label: those with a distance above this, mm (0: all).
    label_beyond_mm: f64,
    /// Draw the legend (and leave the top of the chart to it).
    legend: bool,
    /// A rectangle to outline (the zoomed region), (x, y) ranges.
    outline: Option<((f64, f64), (f64, f64))>,
}

/// Wraps `text` into lines of at most `width` characters, at spaces.
fn wrap(text: &str, width: usize) -> Vec<String> {
    let mut lines = vec![String::new()];
    for word in text.split_whitespace() {
        let line = lines.last_mut().expect("one line at least");
        if !line.is_empty() && line.chars().count() + 1 + word.chars().count() > width {
            lines.push(word.to_owned());
        } else {
            if !line.is_empty() {
                line.push(' ');
            }
            line.push_str(word);
        }
    }
    lines
}

/// Whether `(x, y)` lies in the ranges `xr`, `yr`.
fn inside(xr: (f64, f64), yr: (f64, f64), (x, y): (f64, f64)) -> bool {
    xr.0 <= x && x <= xr.1 && yr.0 <= y && y <= yr.1
}

/// The part of the segment `a`–`b` inside the rectangle `xr` × `yr` (Liang–Barsky), if any.
fn clip_segment(
    a: (f64, f64),
    b: (f64, f64),
    xr: (f64, f64),
    yr: (f64, f64),
) -> Option<((f64, f64), (f64, f64))> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-dx, a.0 - xr.0),
        (dx, xr.1 - a.0),
        (-dy, a.1 - yr.0),
        (dy, yr.1 - a.1),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let t = q / p;
            if p < 0.0 {
                t0 = t0.max(t);
            } else {
                t1 = t1.min(t);
            }
        }
    }
    (t0 <= t1).then(|| {
        let at = |t: f64| (a.0 + t * dx, a.1 + t * dy);
        (at(t0), at(t1))
    })
}

/// The short name of a point's database: its label without the structure in parentheses.
fn short_structure(p: &ParetoPoint) -> &str {
    p.structure.split(" (").next().unwrap_or(&p.structure)
}

/// One chart of the LOSO points (method points, the sweep curve, another person's line).
fn loso_chart(
    area: &Area<'_>,
    spec: &LosoChart<'_>,
    loso: &[&ParetoPoint],
    sweeps: &[Sweep<'_>],
    other_person_mm: Option<f64>,
    first: Option<&str>,
) -> DrawResult {
    let label_font = ("sans-serif", 13).into_font();
    let mut chart = ChartBuilder::on(area)
        .caption(spec.caption, ("sans-serif", 15))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(spec.x.0..spec.x.1, spec.y.0..spec.y.1)?;
    chart
        .configure_mesh()
        .x_desc(
            "fingertip path distance to the held-out person's real reach, chord-removed RMS (mm)",
        )
        .y_desc("torque cost ½∫‖τ‖²dt, mean over the reaches (N²m²s)")
        .x_labels(8)
        .y_labels(8)
        .draw()?;
    if let Some((x, y)) = spec.outline {
        let c = RGBColor(120, 120, 120);
        chart
            .draw_series([Rectangle::new([(x.0, y.0), (x.1, y.1)], c.stroke_width(1))])?
            .label("the region of the zoomed panel")
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], c.stroke_width(1)));
    }
    if let Some(x) = other_person_mm {
        let c = RGBColor(170, 170, 170);
        chart
            .draw_series(LineSeries::new(
                [(x, spec.y.0), (x, spec.y.1)],
                c.stroke_width(2),
            ))?
            .label(format!(
                "another person, same task: {x:.1} mm (distance only: their reach is to another target)"
            ))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    let shown = |p: &ParetoPoint| inside(spec.x, spec.y, (p.distance_mm, p.torque_cost));
    for (i, ((structure, sweep), colour)) in
        sweeps.iter().zip(SWEEP_COLOURS.iter().cycle()).enumerate()
    {
        let colour = *colour;
        // the curve clipped to the chart, segment by segment
        let segments: Vec<_> = sweep
            .windows(2)
            .filter_map(|w| {
                clip_segment(
                    (w[0].distance_mm, w[0].torque_cost),
                    (w[1].distance_mm, w[1].torque_cost),
                    spec.x,
                    spec.y,
                )
            })
            .collect();
        chart
            .draw_series(
                segments
                    .iter()
                    .map(|(a, b)| PathElement::new(vec![*a, *b], colour.stroke_width(2))),
            )?
            .label(if sweep.iter().any(|p| p.hand_blend.is_some()) {
                format!("sweep of the hand blend: {structure}")
            } else {
                format!("sweep of max_path_deviation_mm: {structure}")
            })
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
        // the first sweep's band labels below left of their points, the next's right; method
        // labels above right
        let offset = if i == 0 { (-44, 6) } else { (8, -2) };
        for p in sweep.iter().filter(|p| shown(p)) {
            let at = (p.distance_mm, p.torque_cost);
            chart.draw_series([Circle::new(at, 4, colour.filled())])?;
            if p.distance_mm > spec.label_beyond_mm {
                chart.draw_series([
                    EmptyElement::at(at) + Text::new(band_text(p), offset, label_font.clone())
                ])?;
            }
        }
    }
    // a sweep's method points in its colour (a triangle for `optimize`), the others by the palette
    let mut palette = PALETTE.iter().cycle();
    let colours: Vec<(RGBColor, bool)> = loso
        .iter()
        .map(|p| match sweep_colour(sweeps, &p.structure) {
            Some(c) => (c, true),
            None => (*palette.next().expect("the palette cycles"), false),
        })
        .collect();
    for (p, &(c, of_sweep)) in loso.iter().zip(&colours) {
        let at = (p.distance_mm, p.torque_cost);
        if !shown(p) {
            continue;
        }
        let triangle = of_sweep && p.method == crate::report::pareto::OPTIMIZE;
        let series = if triangle {
            chart.draw_series([TriangleMarker::new(at, 8, c.filled())])?
        } else {
            chart.draw_series([Circle::new(at, 6, c.filled())])?
        };
        if spec.legend {
            let series = series.label(format!(
                "{} [{}]: {:.1} mm, {:.2}",
                p.method, p.structure, p.distance_mm, p.torque_cost
            ));
            if triangle {
                series.legend(move |(x, y)| TriangleMarker::new((x + 10, y), 7, c.filled()));
            } else {
                series.legend(move |(x, y)| Circle::new((x + 10, y), 5, c.filled()));
            }
        }
        if p.distance_mm > spec.label_beyond_mm {
            // the first database's points by their method, the others' with their name too
            let text = if let (true, Some(operator)) = (of_sweep, &p.operator) {
                format!("{}, {operator} evolution at {}", p.method, band_text(p))
            } else if Some(p.structure.as_str()) == first
                || p.method == crate::report::pareto::HUMAN_DATABASE
            {
                p.method.clone()
            } else {
                format!("{}, {}", p.method, short_structure(p))
            };
            // near the right edge the label goes left of its point (about 7 px per character)
            let right = spec.x.0 + 0.8 * (spec.x.1 - spec.x.0);
            let dx = if p.distance_mm > right {
                -8 - 7 * text.chars().count() as i32
            } else {
                8
            };
            chart.draw_series([
                EmptyElement::at(at) + Text::new(text, (dx, -16), label_font.clone())
            ])?;
        }
    }
    if spec.legend {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()?;
    }
    Ok(())
}

/// The trade-off, four panels: top left, torque cost against the fingertip distance of the LOSO
/// answers to the held-out people's real reaches, a point per method, the band sweep as a curve and
/// another person's distance as a vertical line; top right, the same zoomed on the distances up to
/// twice another person's (or the generated answers'); bottom left, each database per generation
/// against its own human ancestors; bottom right, `notes`.
pub(in crate::report) fn pareto_svg(
    title: &str,
    points: &[ParetoPoint],
    other_person_mm: Option<f64>,
    notes: &[String],
) -> Result<String, ReportError> {
    let loso: Vec<&ParetoPoint> = points
        .iter()
        .filter(|p| p.kind == ParetoKind::Loso)
        .collect();
    let sweeps = sweeps_of(points, ParetoKind::Sweep);
    let sweep_histories = sweeps_of(points, ParetoKind::History);
    let mut histories: Vec<(&str, Vec<&ParetoPoint>)> = Vec::new();
    for p in points
        .iter()
        .filter(|p| p.kind == ParetoKind::History && !is_sweep_history(p))
    {
        match histories.iter_mut().find(|(s, _)| *s == p.structure) {
            Some((_, rows)) => rows.push(p),
            None => histories.push((&p.structure, vec![p])),
        }
    }
    let first = points.first().map(|p| p.structure.as_str());
    let on_people = || {
        loso.iter()
            .copied()
            .chain(sweeps.iter().flat_map(|(_, s)| s.iter().copied()))
    };
    // the full chart: its upper part is left to the legend
    let full_y = range(on_people().map(|p| p.torque_cost));
    let full_y = (full_y.0, full_y.1 + 0.9 * (full_y.1 - full_y.0));
    let full_x = range(
        on_people()
            .map(|p| p.distance_mm)
            .chain(other_person_mm)
            .chain(std::iter::once(0.0)),
    );
    // the zoom: distances up to twice another person's (else the generated answers')
    let reference = other_person_mm.or_else(|| {
        loso.iter()
            .find(|p| p.method == crate::report::pareto::GENERATED)
            .map(|p| p.distance_mm)
    });
    let zoom_limit = reference.map_or(full_x.1, |r| 2.0 * r);
    let zoomed = || on_people().filter(|p| p.distance_mm <= zoom_limit);
    let zoom_x = range(
        zoomed()
            .map(|p| p.distance_mm)
            .chain(other_person_mm)
            .chain(std::iter::once(0.0)),
    );
    let zoom_y = range(zoomed().map(|p| p.torque_cost));
    let history_y = range(
        points
            .iter()
            .filter(|p| p.kind == ParetoKind::History)
            .map(|p| p.torque_cost),
    );
    let history_y = (history_y.0, history_y.1 + 0.5 * (history_y.1 - history_y.0));
    let history_x = range(
        points
            .iter()
            .filter(|p| p.kind == ParetoKind::History)
            .map(|p| p.distance_mm)
            .chain(std::iter::once(0.0)),
    );
    render("pareto.svg", (1500, 1300), |root| {
        let root = root.titled(title, ("sans-serif", 17))?;
        let panels = root.split_evenly((2, 2));
        loso_chart(
            &panels[0],
            &LosoChart {
                caption: "answers to the held-out reaches (leave one subject out)",
                x: full_x,
                y: full_y,
                label_beyond_mm: zoom_limit,
                legend: true,
                outline: Some((zoom_x, zoom_y)),
            },
            &loso,
            &sweeps,
            other_person_mm,
            first,
        )?;
        loso_chart(
            &panels[1],
            &LosoChart {
                caption: "the same, zoomed on the distances of people to each other",
                x: zoom_x,
                y: zoom_y,
                label_beyond_mm: f64::NEG_INFINITY,
                legend: false,
                outline: None,
            },
            &loso,
            &sweeps,
            other_person_mm,
            first,
        )?;

        let mut chart = ChartBuilder::on(&panels[2])
            .caption(
                "the databases per generation (their own record, not a distance to other people)",
                ("sans-serif", 15),
            )
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(history_x.0..history_x.1, history_y.0..history_y.1)?;
        chart
            .configure_mesh()
            .x_desc("mean fingertip path deviation of a primitive from its own human ancestor (mm)")
            .y_desc("mean torque cost of the database's primitives (N²m²s)")
            .x_labels(8)
            .y_labels(8)
            .draw()?;
        let label_font = ("sans-serif", 13).into_font();
        for ((structure, rows), c) in histories.iter().zip(PALETTE.iter().cycle()) {
            let c = *c;
            let line = rows.iter().map(|p| (p.distance_mm, p.torque_cost));
            chart
                .draw_series(LineSeries::new(line, c.stroke_width(2)))?
                .label(format!("{structure}: generations 0 to {}", rows.len() - 1))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
            chart.draw_series(
                rows.iter()
                    .map(|p| Circle::new((p.distance_mm, p.torque_cost), 3, c.filled())),
            )?;
            if let Some(last) = rows.last() {
                chart.draw_series([EmptyElement::at((last.distance_mm, last.torque_cost))
                    + Text::new(
                        format!("g{}", last.generation.unwrap_or_default()),
                        (6, -16),
                        label_font.clone(),
                    )])?;
            }
        }
        for ((structure, sweep_history), colour) in
            sweep_histories.iter().zip(SWEEP_COLOURS.iter().cycle())
        {
            let colour = *colour;
            chart
                .draw_series(LineSeries::new(
                    sweep_history.iter().map(|p| (p.distance_mm, p.torque_cost)),
                    colour.stroke_width(2),
                ))?
                .label(format!("sweep, last generation per band: {structure}"))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
            for p in sweep_history {
                let at = (p.distance_mm, p.torque_cost);
                chart.draw_series([Circle::new(at, 4, colour.filled())])?;
                chart.draw_series([
                    EmptyElement::at(at) + Text::new(band_text(p), (6, 4), label_font.clone())
                ])?;
            }
        }
        if !histories.is_empty() || !sweep_histories.is_empty() {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()?;
        }

        let lines: Vec<String> = notes
            .iter()
            .flat_map(|note| {
                let mut wrapped = wrap(note, 95);
                wrapped.push(String::new());
                wrapped
            })
            .collect();
        for (i, line) in lines.iter().enumerate() {
            panels[3].draw(&Text::new(
                line.clone(),
                (16, 40 + 19 * i as i32),
                ("sans-serif", 14).into_font(),
            ))?;
        }
        Ok(())
    })
}

/// Title of the trade-off plot for the databases `what`.
pub(in crate::report) fn pareto_title(what: &str) -> String {
    format!("Trade-off: torque cost against the distance of the hand to people, {what}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::pareto::{GENERATED, OPTIMIZE, QUINTIC};

    fn point(method: &str, structure: &str, kind: ParetoKind, at: (f64, f64)) -> ParetoPoint {
        ParetoPoint {
            method: method.to_owned(),
            structure: structure.to_owned(),
            kind,
            distance_mm: at.0,
            torque_cost: at.1,
            n: 36,
            band_mm: None,
            generation: None,
            operator: None,
            hand_blend: None,
            note: None,
        }
    }

    fn swept(structure: &str, operator: &str, bands: &[(f64, f64, f64)]) -> Vec<ParetoPoint> {
        bands
            .iter()
            .map(|&(band, x, y)| {
                let mut p = point(
                    &format!("band {band} mm"),
                    structure,
                    ParetoKind::Sweep,
                    (x, y),
                );
                p.band_mm = Some(band);
                p.operator = Some(operator.to_owned());
                p
            })
            .collect()
    }

    #[test]
    fn each_sweep_is_a_curve_of_its_own_colour_and_its_band_s_points_share_it() {
        let (line, polish, redundancy) = (
            "people evolved",
            "people evolved by the polish operator",
            "people evolved by the redundancy operator",
        );
        let mut points = vec![
            point(GENERATED, "general", ParetoKind::Loso, (27.6, 8.7)),
            point(QUINTIC, "general", ParetoKind::Loso, (41.5, 9.4)),
        ];
        // given out of band order: each curve is drawn narrowest band first
        points.extend(swept(line, "line", &[(20.0, 27.6, 8.7), (5.0, 25.7, 9.3)]));
        points.extend(swept(
            polish,
            "polish",
            &[(10.0, 26.0, 9.1), (3.0, 24.9, 9.4)],
        ));
        points.extend(swept(
            redundancy,
            "redundancy",
            &[(2.0, 24.3, 8.7), (1.0, 24.3, 8.6)],
        ));
        let blend = "general evolved by the redundancy operator";
        // given out of share order: drawn from the people's hand to the line evolution's
        for (share, at) in [(0.6, (24.7, 8.2)), (0.0, (24.3, 8.7)), (1.0, (27.6, 7.8))] {
            let mut p = point(&format!("share {share}"), blend, ParetoKind::Sweep, at);
            p.band_mm = Some(1.0);
            p.hand_blend = Some(share);
            p.operator = Some("redundancy".to_owned());
            points.push(p);
        }
        let at_band = format!("{polish}, band 3 mm");
        for (method, at) in [(GENERATED, (24.9, 9.4)), (OPTIMIZE, (25.3, 7.8))] {
            let mut p = point(method, &at_band, ParetoKind::Loso, at);
            p.band_mm = Some(3.0);
            p.operator = Some("polish".to_owned());
            points.push(p);
        }
        let sweeps = sweeps_of(&points, ParetoKind::Sweep);
        let bands: Vec<(&str, Vec<Option<f64>>)> = sweeps
            .iter()
            .map(|(s, rows)| (*s, rows.iter().map(|p| p.band_mm).collect()))
            .collect();
        assert_eq!(
            bands,
            [
                (line, vec![Some(5.0), Some(20.0)]),
                (polish, vec![Some(3.0), Some(10.0)]),
                (redundancy, vec![Some(1.0), Some(2.0)]),
                (blend, vec![Some(1.0); 3])
            ]
        );
        let shares: Vec<Option<f64>> = sweeps[3].1.iter().map(|p| p.hand_blend).collect();
        assert_eq!(shares, [Some(0.0), Some(0.6), Some(1.0)]);
        assert_eq!(sweep_colour(&sweeps, blend), Some(SWEEP_COLOURS[3]));
        assert_eq!(sweep_colour(&sweeps, &at_band), Some(SWEEP_COLOURS[1]));
        assert_eq!(sweep_colour(&sweeps, redundancy), Some(SWEEP_COLOURS[2]));
        assert_eq!(sweep_colour(&sweeps, "general"), None);

        let svg = pareto_svg("t", &points, Some(29.0), &[]).expect("the plot draws");
        for label in [
            format!("sweep of max_path_deviation_mm: {line}"),
            format!("sweep of max_path_deviation_mm: {polish}"),
            format!("sweep of max_path_deviation_mm: {redundancy}"),
            format!("sweep of the hand blend: {blend}"),
            "share 0.6".to_owned(),
            "optimize, polish evolution at 3 mm".to_owned(),
            "generated, polish evolution at 3 mm".to_owned(),
        ] {
            assert!(svg.contains(&label), "the plot lacks {label:?}");
        }
        let colour = |c: RGBColor| format!("#{:02X}{:02X}{:02X}", c.0, c.1, c.2);
        for c in SWEEP_COLOURS {
            assert!(svg.contains(&colour(c)), "no {} in the plot", colour(c));
        }
        // the `optimize` point of the band is a triangle (the plot's only polygons besides it: none)
        assert!(svg.contains("<polygon"), "no triangle");
    }
}
