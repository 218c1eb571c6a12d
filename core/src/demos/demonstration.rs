//! A demonstration: one retargeted trial on the normalised time grid, with its condition and
//! retargeting residuals.
//!
//! - **Condition**: the robot-frame fingertip at the end of the reach, i.e. forward kinematics of the
//!   last retargeted frame (so the condition is exactly where the primitive's motion ends). The scaled
//!   human target (the mapped last fingertip frame) is kept beside it; their distance is the final
//!   fingertip residual.
//! - **Samples**: the 100 Hz postures resampled onto the `GRID_SAMPLES` knots `s_k = k/N` of normalised
//!   time by cubic Hermite interpolation in time with finite-difference slopes
//!   (Catmull–Rom on the frame times). It is linear in the frames, C¹, and its error on a 100 Hz,
//!   10 Hz-low-passed signal is far below the IK's own; linear interpolation would leave kinks that
//!   the grid spline turns into spurious accelerations.
//! - **Smoothness**: the acceleration roughness and peak `|q̇|`, `|q̈|` of the motion the primitive
//!   will carry (the spline through the samples, resampled at 100 Hz), the check after retargeting.
//! - **Residuals**: distances between the robot's and the mapped human's elbow, wrist and fingertip,
//!   per frame and summarised (mean, RMS, max), in millimetres.

use nalgebra::DMatrix;

use super::dataset::Task;
use super::retarget::Retargeted;
use crate::motion::{GRID_SAMPLES, Trajectory, acceleration_roughness};

/// Summary of one residual over a trial, mm.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ResidualStats {
    /// Mean, mm.
    pub mean_mm: f64,
    /// Root mean square, mm.
    pub rms_mm: f64,
    /// Maximum, mm.
    pub max_mm: f64,
}

impl ResidualStats {
    /// Stats of a list of distances given in metres.
    pub fn of_metres(values: impl IntoIterator<Item = f64>) -> Self {
        let (mut sum, mut sq, mut max, mut n) = (0.0, 0.0, 0.0f64, 0usize);
        for v in values {
            sum += v;
            sq += v * v;
            max = max.max(v);
            n += 1;
        }
        let n = n.max(1) as f64;
        ResidualStats {
            mean_mm: 1e3 * sum / n,
            rms_mm: 1e3 * (sq / n).sqrt(),
            max_mm: 1e3 * max,
        }
    }
}

/// Residuals of one retargeted trial.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Residuals {
    /// Elbow, over all frames.
    pub elbow: ResidualStats,
    /// Wrist, over all frames.
    pub wrist: ResidualStats,
    /// Fingertip, over all frames.
    pub fingertip: ResidualStats,
    /// Fingertip at the last frame: distance condition − scaled target, mm.
    pub final_fingertip_mm: f64,
}

/// Smoothness of a demonstration's joint paths: the spline through its grid samples, resampled at
/// [`SMOOTHNESS_RATE_HZ`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Smoothness {
    /// [`acceleration_roughness`] (0 smooth, 0.06 a 1 Hz sine, ≈1.4 white noise).
    pub acceleration_roughness: f64,
    /// Largest `|q̇|` of any joint, rad/s.
    pub peak_velocity: f64,
    /// Largest `|q̈|` of any joint, rad/s².
    pub peak_acceleration: f64,
}

/// The rate at which [`Smoothness`] is measured, Hz (the capture rate of the shipped data).
pub const SMOOTHNESS_RATE_HZ: f64 = 100.0;

impl Smoothness {
    /// The smoothness of the motion of `duration` s through the grid `samples` (`GRID_SAMPLES` rows).
    /// `None` if they do not make a trajectory (wrong row count, non-finite values or duration).
    pub fn of_samples(duration: f64, samples: &DMatrix<f64>) -> Option<Self> {
        let trajectory = Trajectory::new(duration, samples.clone()).ok()?;
        let r = trajectory.resample(SMOOTHNESS_RATE_HZ).ok()?;
        let peak = |v: &[f64]| v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        Some(Smoothness {
            acceleration_roughness: acceleration_roughness(&r.accelerations, r.nv),
            peak_velocity: peak(&r.velocities),
            peak_acceleration: peak(&r.accelerations),
        })
    }
}

/// One human demonstration retargeted to the robot.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Demonstration {
    /// Trial name, e.g. `ADL001_forward_R_1`.
    pub trial: String,
    /// Participant id.
    pub subject: String,
    /// Task.
    pub task: Task,
    /// Repetition number.
    pub repetition: u32,
    /// The condition: robot-frame fingertip at the end of the retargeted reach, base frame, m.
    pub condition: [f64; 3],
    /// The scaled human target (mapped last fingertip frame), base frame, m.
    pub target: [f64; 3],
    /// Duration of the reach, s.
    pub duration: f64,
    /// Scale factor robot / subject shoulder–wrist.
    pub scale: f64,
    /// Frames at the capture rate (100 Hz).
    pub frames: usize,
    /// Largest change of any joint between consecutive 100 Hz frames, rad.
    pub max_joint_step: f64,
    /// Whether the target is within the robot's reach (see [`Demonstration::reachable`] docs in
    /// `retarget`: a fingertip-only IK gets within 1 mm of it).
    pub reachable: bool,
    /// Retargeting residuals.
    pub residuals: Residuals,
    /// Smoothness of the joint paths as the primitive carries them (the grid samples' spline resampled
    /// at 100 Hz, [`crate::motion::Trajectory::resample`]).
    pub smoothness: Smoothness,
    /// Joint samples on the normalised grid: `GRID_SAMPLES` rows × `nv` columns, rad.
    #[serde(skip)]
    pub samples: DMatrix<f64>,
}

impl Demonstration {
    /// Summarises a retargeted trial and resamples it onto the grid. `reachable` is decided by the
    /// caller (see [`super::retarget::Retargeter::reach_fingertip`]).
    pub fn from_retargeted(r: &Retargeted, reachable: bool) -> Self {
        let residuals = r.residuals();
        let last = r.len() - 1;
        let condition = r.robot.fingertip[last];
        let target = r.human.fingertip[last];
        let duration = r.times[last];
        let samples = resample_to_grid(&r.times, &r.postures, GRID_SAMPLES);
        // a retargeted trial has finite postures and a positive duration (the data are checked on
        // reading), so the trajectory exists; NaN would only mark a broken invariant
        let smoothness = Smoothness::of_samples(duration, &samples).unwrap_or(Smoothness {
            acceleration_roughness: f64::NAN,
            peak_velocity: f64::NAN,
            peak_acceleration: f64::NAN,
        });
        Demonstration {
            trial: r.trial.name.clone(),
            subject: r.trial.subject.clone(),
            task: r.trial.task,
            repetition: r.trial.repetition,
            condition: [condition.x, condition.y, condition.z],
            target: [target.x, target.y, target.z],
            duration,
            scale: r.mapping.scale,
            frames: r.len(),
            max_joint_step: r.max_joint_step(),
            reachable,
            residuals: Residuals {
                elbow: ResidualStats::of_metres(residuals.iter().map(|d| d[0])),
                wrist: ResidualStats::of_metres(residuals.iter().map(|d| d[1])),
                fingertip: ResidualStats::of_metres(residuals.iter().map(|d| d[2])),
                final_fingertip_mm: 1e3 * (condition - target).norm(),
            },
            smoothness,
            samples,
        }
    }
}

/// Resamples rows of `values` (one per time in `times`, strictly increasing, at least 2) onto
/// `samples` equally spaced times from `times[0]` to the last time, by cubic Hermite interpolation with
/// finite-difference slopes (Catmull–Rom on non-uniform times; one-sided slopes at the ends).
///
/// # Panics
/// If `times` has fewer than 2 entries, does not match `values.nrows()`, or `samples < 2`
/// (callers validate their input first).
pub fn resample_to_grid(times: &[f64], values: &DMatrix<f64>, samples: usize) -> DMatrix<f64> {
    let n = times.len();
    assert!(
        n >= 2 && values.nrows() == n && samples >= 2,
        "resample input checked by caller"
    );
    let cols = values.ncols();
    let slope = |i: usize, j: usize| -> f64 {
        let (a, b) = if i == 0 {
            (0, 1)
        } else if i == n - 1 {
            (n - 2, n - 1)
        } else {
            (i - 1, i + 1)
        };
        (values[(b, j)] - values[(a, j)]) / (times[b] - times[a])
    };
    let (t0, t1) = (times[0], times[n - 1]);
    let mut out = DMatrix::zeros(samples, cols);
    let mut seg = 0;
    for k in 0..samples {
        let t = if k == samples - 1 {
            t1
        } else {
            t0 + (t1 - t0) * k as f64 / (samples - 1) as f64
        };
        while seg + 2 < n && times[seg + 1] <= t {
            seg += 1;
        }
        let h = times[seg + 1] - times[seg];
        let u = ((t - times[seg]) / h).clamp(0.0, 1.0);
        let (h00, h10, h01, h11) = (
            (1.0 + 2.0 * u) * (1.0 - u) * (1.0 - u),
            u * (1.0 - u) * (1.0 - u),
            u * u * (3.0 - 2.0 * u),
            u * u * (u - 1.0),
        );
        for j in 0..cols {
            out[(k, j)] = h00 * values[(seg, j)]
                + h10 * h * slope(seg, j)
                + h01 * values[(seg + 1, j)]
                + h11 * h * slope(seg + 1, j);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resampling_reproduces_a_quadratic_in_the_interior_and_hits_the_ends() {
        // Catmull-Rom slopes are exact for quadratics at interior knots; the one-sided end slopes are
        // not, so only the end values are checked there.
        let times: Vec<f64> = (0..=37).map(|i| i as f64 * 0.01).collect();
        let f = |t: f64| 0.3 - 1.5 * t + 4.0 * t * t;
        let values = DMatrix::from_fn(times.len(), 2, |i, j| f(times[i]) * (j as f64 + 1.0));
        let out = resample_to_grid(&times, &values, 101);
        let t_end = *times.last().expect("non-empty");
        assert!((out[(0, 0)] - f(0.0)).abs() < 1e-15);
        assert!((out[(100, 1)] - 2.0 * f(t_end)).abs() < 1e-14);
        for k in 5..96 {
            let t = t_end * k as f64 / 100.0;
            assert!((out[(k, 0)] - f(t)).abs() < 1e-12, "k={k}");
            assert!((out[(k, 1)] - 2.0 * f(t)).abs() < 1e-12, "k={k}");
        }
    }

    #[test]
    fn resampling_a_sine_is_accurate_to_third_order() {
        let times: Vec<f64> = (0..=120).map(|i| i as f64 * 0.01).collect();
        let values = DMatrix::from_fn(times.len(), 1, |i, _| (3.0 * times[i]).sin());
        let out = resample_to_grid(&times, &values, 101);
        let worst = (0..101)
            .map(|k| (out[(k, 0)] - (3.0 * 1.2 * k as f64 / 100.0).sin()).abs())
            .fold(0.0, f64::max);
        // end segments: slope error O(h) times h -> ~ h^2 * f'' / 2 = 4.5e-4 * ... ; interior ~ h^3
        assert!(worst < 1e-4, "worst {worst}");
    }

    #[test]
    fn stats_are_in_millimetres() {
        let s = ResidualStats::of_metres([0.001, 0.003]);
        assert!((s.mean_mm - 2.0).abs() < 1e-12);
        assert!((s.rms_mm - 5.0f64.sqrt()).abs() < 1e-12);
        assert!((s.max_mm - 3.0).abs() < 1e-12);
    }
}
