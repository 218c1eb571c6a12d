//! A picture of one retargeted trial (`evomotion demos plot`): the mapped human fingertip, wrist and
//! elbow paths (dashed) beside the robot's (solid), in the robot's base frame, seen from the side
//! (x forward, z up, looking from the robot's right) and from above (x forward, y left). The robot's
//! shoulder, the scaled human target and the reached condition are marked, and the straight segments
//! shoulder–elbow–wrist–fingertip of the robot are drawn at the first and last frames so the arm's
//! posture is visible. Below them, the joint velocities and accelerations against time of the motion
//! the primitive carries (the spline through the grid samples, at 100 Hz), with the trial's
//! acceleration roughness. The SVG is rendered in memory and written atomically.

use std::path::Path;

use nalgebra::Vector3;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

use super::DemosError;
use super::demonstration::{SMOOTHNESS_RATE_HZ, Smoothness, resample_to_grid};
use super::retarget::Retargeted;
use super::write_atomic;
use crate::motion::{GRID_SAMPLES, Resampled, Trajectory};

const WIDTH: u32 = 1300;
/// Height of the path views with their legend, px.
const PATHS_HEIGHT: u32 = 700;
/// Height of the joint velocity and acceleration panels, px.
const KINEMATICS_HEIGHT: u32 = 420;
const HEIGHT: u32 = PATHS_HEIGHT + KINEMATICS_HEIGHT;
const MARGIN: u32 = 12;
const X_LABELS: u32 = 36;
const Y_LABELS: u32 = 48;
/// Height the panel caption takes (font 15 plus its gap), px.
const CAPTION: u32 = 28;

/// Colours of elbow, wrist and fingertip.
const COLOURS: [RGBColor; 3] = [
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
];
const NAMES: [&str; 3] = ["elbow", "wrist", "fingertip"];

/// Writes the SVG of `r` to `path` (atomically: a temporary file in the same folder, then rename).
///
/// # Errors
/// [`DemosError::Plot`] if drawing fails, [`DemosError::Io`] if the file cannot be written.
pub fn plot_retargeted(r: &Retargeted, path: &Path) -> Result<(), DemosError> {
    let svg = render_svg(r)?;
    write_atomic(path, svg.as_bytes())
}

/// Renders the SVG of `r` to a string.
///
/// # Errors
/// [`DemosError::Plot`] if drawing fails.
pub fn render_svg(r: &Retargeted) -> Result<String, DemosError> {
    let mut svg = String::new();
    draw(r, &mut svg).map_err(|e| DemosError::Plot {
        message: e.to_string(),
    })?;
    Ok(svg)
}

type DrawResult = Result<(), Box<dyn std::error::Error>>;

fn draw(r: &Retargeted, svg: &mut String) -> DrawResult {
    let root = SVGBackend::with_string(svg, (WIDTH, HEIGHT)).into_drawing_area();
    root.fill(&WHITE)?;
    let residuals = r.residuals();
    let mean =
        |i: usize| 1e3 * residuals.iter().map(|d| d[i]).sum::<f64>() / residuals.len() as f64;
    let last = r.len() - 1;
    let title = format!(
        "{}: human (dashed, scaled to the robot) vs retargeted robot (solid); mean residual elbow {:.0} mm, \
         wrist {:.0} mm, fingertip {:.1} mm; final fingertip {:.1} mm",
        r.trial.name,
        mean(0),
        mean(1),
        mean(2),
        1e3 * (r.robot.fingertip[last] - r.human.fingertip[last]).norm()
    );
    let root = root.titled(&title, ("sans-serif", 16))?;
    let (charts, rest) = root.split_vertically(PATHS_HEIGHT - 40 - LEGEND_HEIGHT);
    let (legend_area, kinematics) = rest.split_vertically(LEGEND_HEIGHT);
    let (left, right) = charts.split_horizontally(WIDTH / 2);
    // side view: (x, z); top view: (x, y)
    panel(
        r,
        &left,
        "side view (from the right): x forward, z up [m]",
        |p| (p.x, p.z),
    )?;
    panel(r, &right, "top view: x forward, y left [m]", |p| (p.x, p.y))?;
    legend(&legend_area)?;
    let samples = resample_to_grid(&r.times, &r.postures, GRID_SAMPLES);
    let smooth = Smoothness::of_samples(r.times[last], &samples);
    let motion = Trajectory::new(r.times[last], samples)?.resample(SMOOTHNESS_RATE_HZ)?;
    let roughness = smooth.map_or(f64::NAN, |s| s.acceleration_roughness);
    let (vel_area, acc_area) = kinematics.split_horizontally(WIDTH / 2);
    series_panel(
        &vel_area,
        "joint velocities q̇ [rad/s] against time [s] (the primitive's spline at 100 Hz)",
        &motion,
        &motion.velocities,
    )?;
    series_panel(
        &acc_area,
        &format!("joint accelerations q̈ [rad/s²] against time [s]; roughness {roughness:.3}"),
        &motion,
        &motion.accelerations,
    )?;
    root.present()?;
    Ok(())
}

const LEGEND_HEIGHT: u32 = 70;

/// One line per joint of `values` (`motion.len()` rows of `motion.nv`) against time.
fn series_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    caption: &str,
    motion: &Resampled,
    values: &[f64],
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let nv = motion.nv;
    let t1 = motion.times.last().copied().unwrap_or(1.0);
    let peak = values.iter().fold(1e-9f64, |m, v| m.max(v.abs())) * 1.05;
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 14))
        .margin(MARGIN)
        .x_label_area_size(X_LABELS)
        .y_label_area_size(Y_LABELS)
        .build_cartesian_2d(0.0..t1, -peak..peak)?;
    chart.configure_mesh().x_labels(8).y_labels(8).draw()?;
    for j in 0..nv {
        let colour = Palette99::pick(j);
        chart
            .draw_series(LineSeries::new(
                motion
                    .times
                    .iter()
                    .enumerate()
                    .map(|(k, t)| (*t, values[k * nv + j])),
                colour.stroke_width(2),
            ))?
            .label(format!("joint {j}"))
            .legend(move |(x, y)| {
                PathElement::new(
                    vec![(x, y), (x + 16, y)],
                    Palette99::pick(j).stroke_width(2),
                )
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK.mix(0.3))
        .label_font(("sans-serif", 11))
        .draw()?;
    Ok(())
}

/// The legend, drawn once below both views, in three columns.
fn legend<DB: DrawingBackend>(area: &DrawingArea<DB, plotters::coord::Shift>) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let font = ("sans-serif", 13).into_font();
    let column = |i: usize| 60 + 410 * i as i32;
    let row = |j: usize| 12 + 20 * j as i32;
    for (i, (name, colour)) in NAMES.iter().zip(COLOURS).enumerate() {
        let (x, y) = (column(i), row(0));
        area.draw(&DashedPathElement::new(
            vec![(x, y), (x + 34, y)],
            6,
            4,
            colour.mix(0.6).stroke_width(3),
        ))?;
        area.draw(&Text::new(
            format!("human {name} (scaled)"),
            (x + 42, y - 7),
            font.clone(),
        ))?;
        let y = row(1);
        area.draw(&PathElement::new(
            vec![(x, y), (x + 34, y)],
            colour.stroke_width(2),
        ))?;
        area.draw(&Text::new(
            format!("robot {name}"),
            (x + 42, y - 7),
            font.clone(),
        ))?;
    }
    let y = row(2);
    let x = column(0);
    area.draw(&Circle::new((x + 17, y), 5, BLACK.filled()))?;
    area.draw(&Text::new(
        "robot shoulder; robot arm at the first (light) and last (dark) frame",
        (x + 42, y - 7),
        font.clone(),
    ))?;
    let x = column(1) + 90;
    area.draw(&Cross::new((x + 17, y), 6, BLACK.stroke_width(2)))?;
    area.draw(&Text::new(
        "scaled human target",
        (x + 42, y - 7),
        font.clone(),
    ))?;
    let x = column(2);
    area.draw(&Circle::new((x + 17, y), 5, RED.stroke_width(2)))?;
    area.draw(&Text::new(
        "condition (robot fingertip at the end)",
        (x + 42, y - 7),
        font,
    ))?;
    Ok(())
}

fn panel<DB: DrawingBackend>(
    r: &Retargeted,
    area: &DrawingArea<DB, plotters::coord::Shift>,
    caption: &str,
    project: impl Fn(&Vector3<f64>) -> (f64, f64) + Copy,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let shoulder = r.mapping.shoulder_base;
    let human = [&r.human.elbow, &r.human.wrist, &r.human.fingertip];
    let robot = [&r.robot.elbow, &r.robot.wrist, &r.robot.fingertip];
    // equal scales on both axes: a square data box around everything drawn
    let all = human
        .iter()
        .chain(robot.iter())
        .flat_map(|v| v.iter())
        .chain(std::iter::once(&shoulder))
        .map(project);
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (x, y) in all {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    // equal metres per pixel on both axes: size the data ranges to the plotting area's aspect
    let (w, h) = area.dim_in_pixel();
    let plot_w = f64::from(w.saturating_sub(2 * MARGIN + Y_LABELS)).max(1.0);
    let plot_h = f64::from(h.saturating_sub(2 * MARGIN + X_LABELS + CAPTION)).max(1.0);
    let per_pixel = ((x1 - x0) / plot_w).max((y1 - y0) / plot_h) * 1.08 + 1e-4;
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let (half_x, half_y) = (0.5 * per_pixel * plot_w, 0.5 * per_pixel * plot_h);
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 15))
        .margin(MARGIN)
        .x_label_area_size(X_LABELS)
        .y_label_area_size(Y_LABELS)
        .build_cartesian_2d((cx - half_x)..(cx + half_x), (cy - half_y)..(cy + half_y))?;
    chart.configure_mesh().x_labels(8).y_labels(8).draw()?;
    for i in 0..3 {
        let colour = COLOURS[i];
        // robot solid underneath, human dashed and lighter on top: where they agree, both show
        chart.draw_series(LineSeries::new(
            robot[i].iter().map(project),
            colour.stroke_width(2),
        ))?;
        chart.draw_series(DashedLineSeries::new(
            human[i].iter().map(project),
            6,
            4,
            colour.mix(0.6).stroke_width(3),
        ))?;
    }
    // the robot arm at the first and last frames
    let last = r.len() - 1;
    for (k, shade) in [(0usize, 0.35), (last, 0.8)] {
        let arm = [
            shoulder,
            r.robot.elbow[k],
            r.robot.wrist[k],
            r.robot.fingertip[k],
        ];
        chart.draw_series(LineSeries::new(
            arm.iter().map(project),
            BLACK.mix(shade).stroke_width(3),
        ))?;
    }
    let target = r.human.fingertip[last];
    let reached = r.robot.fingertip[last];
    chart.draw_series(std::iter::once(Circle::new(
        project(&shoulder),
        6,
        BLACK.filled(),
    )))?;
    chart.draw_series(std::iter::once(Cross::new(
        project(&target),
        8,
        BLACK.stroke_width(2),
    )))?;
    chart.draw_series(std::iter::once(Circle::new(
        project(&reached),
        5,
        RED.stroke_width(2),
    )))?;
    Ok(())
}
