//! The promises of every answer, measured on the leave-one-subject-out requests of a snapshot
//! on every robot: per answer, the acceleration roughness at 100 Hz, the velocities' and
//! accelerations' agreement with central differences at 100 and 500 Hz, the position limits at
//! 100 and 500 Hz and on the whole spline, and the velocity limits on the whole spline (the exact
//! peak of each joint's cubic pieces). For a velocity that exceeds its limit it also says why:
//! the held-out real (retargeted) reach's own peak on that joint, and the smallest peak any
//! motion with the request's ends and duration can have (`|q(T) − q(0)| / T`).
//!
//! ```sh
//! cargo run --release --example promises -- WORK/human.json WORK/default.json [--optimize] [--verbose]
//! ```
//!
//! Each snapshot's reaches are asked of the database of the other people's, exactly as
//! `evomotion quality loso --snapshot FILE` asks them (`quality::held_out_request`).

use std::path::PathBuf;

use evomotion::generate::synthesize;
use evomotion::generate::velocity::peak_velocity;
use evomotion::motion::{
    DERIVATIVE_AGREEMENT, GRID_INTERVALS, GRID_SAMPLES, Interpolant, ROUGHNESS_BOUND, Trajectory,
    acceleration_roughness, resampled_disagreement,
};
use evomotion::quality::{LosoOptions, held_out_request, others_database};
use evomotion::robot::{LIMIT_TOLERANCE, RobotModel};
use evomotion::snapshot::Snapshot;

/// The largest excess of a joint beyond its position limits on the spline (1000 points per
/// interval would be exact enough; 50 is what is used here).
fn spline_position_excess(path: &[f64], lower: f64, upper: f64) -> f64 {
    let interpolant = Interpolant::grid();
    let mut m = vec![0.0; GRID_SAMPLES];
    interpolant.curvatures_into(path, &mut m);
    let points = GRID_INTERVALS * 50;
    (0..=points)
        .map(|i| {
            let (q, _, _) = interpolant.eval(path, &m, i as f64 / points as f64);
            (lower - q).max(q - upper)
        })
        .fold(f64::NEG_INFINITY, f64::max)
}

#[derive(Default)]
struct Tally {
    asked: usize,
    refused: usize,
    rough: usize,
    worst_rough: f64,
    derivative_100: usize,
    derivative_500: usize,
    worst_acceleration: f64,
    worst_velocity: f64,
    position_100: usize,
    position_500: usize,
    position_spline: usize,
    worst_position: f64,
    velocity: usize,
    worst_velocity_ratio: f64,
    /// velocity failures whose held-out real reach also exceeds the limit on that joint
    velocity_real_too: usize,
    /// velocity failures that no motion with those ends and duration can avoid
    velocity_infeasible: usize,
    /// primitives of the whole database whose own path exceeds a velocity limit
    database_fast: usize,
}

fn positions_outside(model: &RobotModel, positions: &[f64]) -> f64 {
    let nv = model.nv();
    let (lower, upper) = (model.lower_limits(), model.upper_limits());
    positions
        .chunks_exact(nv)
        .flat_map(|q| (0..nv).map(move |j| (lower[j] - q[j]).max(q[j] - upper[j])))
        .fold(f64::NEG_INFINITY, f64::max)
}

/// Per joint, peak |q̇| over the limit of a motion's spline (the exact peak,
/// `generate::velocity::peak_velocity`).
fn velocity_ratios(model: &RobotModel, trajectory: &Trajectory) -> Vec<f64> {
    let t = trajectory.duration();
    (0..model.nv())
        .map(|j| peak_velocity(trajectory.joint_path(j), t).0 / model.velocity_limits()[j])
        .collect()
}

fn main() {
    let mut paths = Vec::new();
    let mut options = LosoOptions::default();
    let mut verbose = false;
    for arg in std::env::args().skip(1) {
        match arg.as_str() {
            "--optimize" => options.optimize = true,
            "--verbose" => verbose = true,
            _ => paths.push(PathBuf::from(arg)),
        }
    }
    println!(
        "| snapshot | answered | rough > {ROUGHNESS_BOUND} | derivatives off at 100 / 500 Hz (worst v, a) | outside position limits at 100 / 500 Hz / spline (worst rad) | over a velocity limit (worst ×) | of them: real reach over too / no motion can fit | database primitives over a velocity limit |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for path in &paths {
        let snapshot = Snapshot::load(path).expect("the snapshot loads");
        let model = snapshot.model().as_ref();
        let database = snapshot.database();
        let nv = model.nv();
        let mut data = model.make_data();
        let mut tally = Tally::default();
        for p in database.primitives() {
            if velocity_ratios(model, p.trajectory())
                .iter()
                .any(|&r| r > 1.0 + 1e-9)
            {
                tally.database_fast += 1;
            }
        }
        for held in database.primitives() {
            let fold = others_database(database, held).expect("the other people's database");
            // the band of the whole database, as `quality loso` asks
            let request = held_out_request(held, options.for_database(database));
            tally.asked += 1;
            let synthesis = match synthesize(model, &mut data, &fold, &request) {
                Ok(s) => s,
                Err(e) => {
                    tally.refused += 1;
                    if verbose {
                        println!("  {}: refused: {e}", held.id());
                    }
                    continue;
                }
            };
            let trajectory = &synthesis.trajectory;
            let at_100 = trajectory.resample(100.0).expect("resamples");
            let at_500 = trajectory.resample(500.0).expect("resamples");
            let rough = acceleration_roughness(&at_100.accelerations, nv);
            tally.worst_rough = tally.worst_rough.max(rough);
            if rough > ROUGHNESS_BOUND {
                tally.rough += 1;
            }
            let (v100, a100) = resampled_disagreement(&at_100);
            let (v500, a500) = resampled_disagreement(&at_500);
            tally.worst_velocity = tally.worst_velocity.max(v100).max(v500);
            tally.worst_acceleration = tally.worst_acceleration.max(a100).max(a500);
            let off = |v: f64, a: f64| v > DERIVATIVE_AGREEMENT.0 || a > DERIVATIVE_AGREEMENT.1;
            if off(v100, a100) {
                tally.derivative_100 += 1;
            }
            if off(v500, a500) {
                tally.derivative_500 += 1;
            }
            let p100 = positions_outside(model, &at_100.positions);
            let p500 = positions_outside(model, &at_500.positions);
            let pspline = (0..nv)
                .map(|j| {
                    spline_position_excess(
                        trajectory.joint_path(j),
                        model.lower_limits()[j],
                        model.upper_limits()[j],
                    )
                })
                .fold(f64::NEG_INFINITY, f64::max);
            tally.position_100 += usize::from(p100 > LIMIT_TOLERANCE);
            tally.position_500 += usize::from(p500 > LIMIT_TOLERANCE);
            tally.position_spline += usize::from(pspline > LIMIT_TOLERANCE);
            tally.worst_position = tally.worst_position.max(pspline);
            let ratios = velocity_ratios(model, trajectory);
            let real = Trajectory::new(
                trajectory.duration(),
                held.human().unwrap_or(held.trajectory().samples()).clone(),
            )
            .expect("the real reach");
            let real_ratios = velocity_ratios(model, &real);
            let over: Vec<usize> = (0..nv).filter(|&j| ratios[j] > 1.0 + 1e-9).collect();
            if !over.is_empty() {
                tally.velocity += 1;
                let worst = over
                    .iter()
                    .copied()
                    .max_by(|&a, &b| ratios[a].total_cmp(&ratios[b]))
                    .expect("one");
                tally.worst_velocity_ratio = tally.worst_velocity_ratio.max(ratios[worst]);
                if real_ratios[worst] > 1.0 + 1e-9 {
                    tally.velocity_real_too += 1;
                }
                let path = trajectory.joint_path(worst);
                let chord = (path[GRID_INTERVALS] - path[0]).abs()
                    / trajectory.duration()
                    / model.velocity_limits()[worst];
                if chord > 1.0 {
                    tally.velocity_infeasible += 1;
                }
                if verbose {
                    println!(
                        "  {}: T {:.3} s, {} peak {:.2}× its limit {:.3} rad/s (real reach {:.2}×, chord {:.2}×)",
                        held.id(),
                        trajectory.duration(),
                        model.joint_names()[worst],
                        ratios[worst],
                        model.velocity_limits()[worst],
                        real_ratios[worst],
                        chord
                    );
                }
            }
            if verbose && (rough > ROUGHNESS_BOUND || off(v100, a100) || off(v500, a500)) {
                println!(
                    "  {}: roughness {rough:.3}, derivatives 100 Hz {v100:.4}/{a100:.4}, 500 Hz {v500:.4}/{a500:.4}, corrected {:?}",
                    held.id(),
                    synthesis.limit_corrected
                );
            }
            if verbose && pspline > LIMIT_TOLERANCE {
                println!(
                    "  {}: outside position limits by {pspline:.3e} rad (100 Hz {p100:.3e}, 500 Hz {p500:.3e})",
                    held.id()
                );
            }
        }
        let answered = tally.asked - tally.refused;
        println!(
            "| {} | {answered} of {} | {} (worst {:.2}) | {} / {} ({:.3}, {:.3}) | {} / {} / {} ({:.1e}) | {} ({:.2}×) | {} / {} | {} of {} |",
            path.display(),
            tally.asked,
            tally.rough,
            tally.worst_rough,
            tally.derivative_100,
            tally.derivative_500,
            tally.worst_velocity,
            tally.worst_acceleration,
            tally.position_100,
            tally.position_500,
            tally.position_spline,
            tally.worst_position.max(0.0),
            tally.velocity,
            tally.worst_velocity_ratio,
            tally.velocity_real_too,
            tally.velocity_infeasible,
            tally.database_fast,
            database.primitives().len(),
        );
    }
}
