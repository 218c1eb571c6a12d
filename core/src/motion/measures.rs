//! Quality measures of motions: torque cost, squared jerk, RMS joint distance, acceleration
//! roughness.
//!
//! Quadrature is the trapezoid rule over whatever samples the torques were evaluated on (the 101
//! grid samples inside the evolution, the output samples of a generated answer), as
//! `docs/ARCHITECTURE.md` fixes it.

use nalgebra::DMatrix;

use super::error::MotionError;
use super::trajectory::{Interpolant, Resampled, Trajectory};
use super::{GRID_INTERVALS, GRID_SAMPLES};

/// `best.max(x)` for a `best` that is not NaN: the same number (a NaN `x` is passed over, as
/// `f64::max` passes it over), by one comparison. `f64::max`'s own NaN handling costs several
/// instructions on x86-64, and the answer's checks take a running maximum of every sample.
#[inline(always)]
pub(crate) fn larger(x: f64, best: f64) -> f64 {
    if x > best { x } else { best }
}

/// `best.min(x)` for a `best` that is not NaN, as [`larger`] is `best.max(x)`.
#[inline(always)]
pub(crate) fn smaller(x: f64, best: f64) -> f64 {
    if x < best { x } else { best }
}

/// Boundary velocities (rad/s) at both ends of grid samples (`GRID_SAMPLES × nv`) of a motion of
/// `duration` seconds, by the shared interpolant.
#[must_use]
pub fn end_velocities(samples: &DMatrix<f64>, duration: f64) -> (Vec<f64>, Vec<f64>) {
    let d1 = Interpolant::grid().d1();
    let last = GRID_SAMPLES - 1;
    let nv = samples.ncols();
    let mut v0 = vec![0.0; nv];
    let mut vf = vec![0.0; nv];
    for j in 0..nv {
        for k in 0..GRID_SAMPLES {
            v0[j] += d1[(0, k)] * samples[(k, j)];
            vf[j] += d1[(last, k)] * samples[(k, j)];
        }
        v0[j] /= duration;
        vf[j] /= duration;
    }
    (v0, vf)
}

/// `√w_k` of the trapezoid rule on the knot grid over `duration` seconds: the weights of a torque
/// cost written as least squares (the residuals `√w_k τ(t_k)`).
#[must_use]
pub fn sqrt_trapezoid_weights(duration: f64) -> [f64; GRID_SAMPLES] {
    let h = duration / (GRID_SAMPLES - 1) as f64;
    let mut sqrt_weights = [h.sqrt(); GRID_SAMPLES];
    sqrt_weights[0] = (0.5 * h).sqrt();
    sqrt_weights[GRID_SAMPLES - 1] = (0.5 * h).sqrt();
    sqrt_weights
}

/// Torque cost `J = ½∫‖τ‖² dt` (N²·m²·s) by the trapezoid rule over samples: `efforts` holds `nv`
/// joint torques (N·m) per sample, sample-major (sample `k`, joint `j` at `k · nv + j`), at `times`
/// (s, nondecreasing). The one quadrature of the torque cost: primitives (at their 101 knots),
/// the evolution's objective and generated answers (at their output samples) all use it.
///
/// # Panics
/// If `efforts` does not hold `nv` values per time (an internal invariant: both come from one
/// resampling or one grid).
pub fn torque_integral(times: &[f64], efforts: &[f64], nv: usize) -> f64 {
    assert_eq!(efforts.len(), times.len() * nv, "nv efforts per time");
    if nv == 0 {
        return 0.0;
    }
    let mut integral = 0.0;
    let mut previous: Option<(f64, f64)> = None;
    for (&time, tau) in times.iter().zip(efforts.chunks_exact(nv)) {
        let squared: f64 = tau.iter().map(|t| t * t).sum();
        if let Some((t_prev, s_prev)) = previous {
            integral += (time - t_prev) * (s_prev + squared);
        }
        previous = Some((time, squared));
    }
    0.25 * integral
}

/// The 101 knot times (s) of a motion of `duration` seconds, `t_k = k · T / N`.
pub fn grid_times(duration: f64) -> [f64; GRID_SAMPLES] {
    std::array::from_fn(|k| duration * k as f64 / GRID_INTERVALS as f64)
}

/// RMS joint distance (rad) between two sample matrices of the same shape:
/// `√(mean over all entries of (a − b)²)`; 0 for empty matrices.
///
/// # Panics
/// If the shapes differ (an internal invariant: compare motions of one robot on one grid).
pub fn rms_joint_distance(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    assert_eq!(
        a.shape(),
        b.shape(),
        "rms_joint_distance needs equal shapes"
    );
    if a.is_empty() {
        return 0.0;
    }
    let sum: f64 = a.iter().zip(b.iter()).map(|(x, y)| (x - y).powi(2)).sum();
    (sum / a.len() as f64).sqrt()
}

/// The check after retargeting: the largest acceleration roughness
/// ([`acceleration_roughness`] of the trial's grid spline at 100 Hz,
/// `demos::Demonstration::smoothness`) a demonstration may have to become a primitive. A 6 Hz low-passed
/// human reach measures about 0.2; frame-scale oscillation left by the IK
/// measures 0.7–1.0. `demos::select_typical` passes over rougher trials and `demos import` lists them.
pub const ROUGHNESS_BOUND: f64 = 0.20;

/// Acceleration roughness of a motion sampled at a fixed rate (dimensionless): the RMS of the
/// sample-to-sample change of the accelerations over the RMS of the accelerations, every joint pooled,
///
/// ```text
/// ρ = √( Σ_k Σ_j (a_{k+1,j} − a_{k,j})² / (K − 1) )  /  √( Σ_k Σ_j a_{k,j}² / K )
/// ```
///
/// `accelerations` holds `K` samples of `nv` joints, row after row (as [`Resampled`]'s). It is 0 for
/// a path of constant acceleration, `2 sin(π f / f_s)` for a sine of frequency `f` sampled at `f_s`
/// (0.063 for 1 Hz at 100 Hz), and about √2 ≈ 1.41 for white noise (successive samples independent).
/// Measured at 100 Hz: a human reach low-passed at 6 Hz gives about 0.2, frame-scale
/// noise of the retargeting 0.7–1.0. 0 when there are fewer than 2 samples or every acceleration is 0.
///
///
/// # Panics
/// If `nv` is 0 or does not divide `accelerations.len()` (an internal invariant).
pub fn acceleration_roughness(accelerations: &[f64], nv: usize) -> f64 {
    assert!(
        nv > 0 && accelerations.len().is_multiple_of(nv),
        "accelerations are whole samples of nv joints"
    );
    let samples = accelerations.len() / nv;
    if samples < 2 {
        return 0.0;
    }
    let level = accelerations.iter().map(|a| a * a).sum::<f64>() / samples as f64;
    if level == 0.0 {
        return 0.0;
    }
    let change = accelerations
        .iter()
        .zip(&accelerations[nv..])
        .map(|(a, b)| (b - a).powi(2))
        .sum::<f64>()
        / (samples - 1) as f64;
    (change / level).sqrt()
}

/// The largest disagreements a shipped primitive or an answer may have with central differences
/// on its true steps ([`resampled_disagreement`]) at 100 Hz and at 500 Hz: velocities against the
/// positions' (1 % of the velocities' peak), accelerations against the velocities' (3 % of their
/// peak).
pub const DERIVATIVE_AGREEMENT: (f64, f64) = (0.01, 0.03);

/// Largest disagreement of `derivative` with the central differences of `values`,
/// `|(v_{k+1} − v_{k−1}) / 2h − d_k|` over the interior samples and every joint, as a fraction of
/// the largest `|d|` (samples of `nv` joints row after row, step `h`, as [`Resampled`]'s). For a
/// sine of angular frequency `ω` it is `1 − sin(ωh)/(ωh) ≈ (ωh)²/6`. 0 when there are fewer than 3
/// samples or the derivative is 0 everywhere.
///
///
/// # Panics
/// If `nv` is 0, or `values` and `derivative` are not the same whole samples of `nv` joints (an
/// internal invariant).
pub fn central_difference_error(values: &[f64], derivative: &[f64], nv: usize, h: f64) -> f64 {
    assert!(
        nv > 0 && values.len() == derivative.len() && values.len().is_multiple_of(nv),
        "values and derivative are the same whole samples of nv joints"
    );
    worst_disagreement(derivative, nv, |k, j| {
        (values[(k + 1) * nv + j] - values[(k - 1) * nv + j]) / (2.0 * h)
    })
}

/// The largest `|difference(k, j) − d_k,j|` over the interior samples and every joint of
/// `derivative` (samples of `nv` joints row after row), as a fraction of the largest `|d|`; 0 for
/// fewer than 3 samples or a derivative 0 everywhere.
fn worst_disagreement(
    derivative: &[f64],
    nv: usize,
    difference: impl Fn(usize, usize) -> f64,
) -> f64 {
    let samples = derivative.len() / nv;
    let peak = derivative.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    if samples < 3 || peak == 0.0 {
        return 0.0;
    }
    let mut worst = 0.0f64;
    for k in 1..samples - 1 {
        for j in 0..nv {
            worst = worst.max((difference(k, j) - derivative[k * nv + j]).abs());
        }
    }
    worst / peak
}

/// The derivative at interior sample `k` of joint `j` by the three-point difference on the true
/// steps `h₋ = t_k − t_{k−1}` and `h₊ = t_{k+1} − t_k` (exact for a quadratic):
///
/// ```text
/// (h₋² v_{k+1} − h₊² v_{k−1} + (h₊² − h₋²) v_k) / (h₋ h₊ (h₋ + h₊))
/// ```
///
/// which is the central difference `(v_{k+1} − v_{k−1}) / 2h` when both steps are `h`. `values`
/// holds samples of `nv` joints row after row at `times` (as [`Resampled`]'s).
///
/// # Panics
/// If `k` is not an interior sample (`1 ≤ k < times.len() − 1`) or `values` does not hold `nv`
/// values at each time (an internal invariant).
pub fn three_point_difference(times: &[f64], values: &[f64], nv: usize, k: usize, j: usize) -> f64 {
    let (before, after) = (times[k] - times[k - 1], times[k + 1] - times[k]);
    let v = |i: usize| values[i * nv + j];
    (before * before * v(k + 1) - after * after * v(k - 1)
        + (after * after - before * before) * v(k))
        / (before * after * (before + after))
}

/// Largest disagreement of `derivative` with the three-point differences of `values` on the true
/// steps of `times` ([`three_point_difference`]) over the interior samples and every joint, as a
/// fraction of the largest `|d|` (samples of `nv` joints row after row, as [`Resampled`]'s). On
/// equal steps it is [`central_difference_error`]. 0 when there are fewer than 3 samples or the
/// derivative is 0 everywhere.
///
/// # Panics
/// If `nv` is 0, or `values` and `derivative` are not the same whole samples of `nv` joints at
/// `times` (an internal invariant).
pub fn three_point_difference_error(
    times: &[f64],
    values: &[f64],
    derivative: &[f64],
    nv: usize,
) -> f64 {
    assert!(
        nv > 0 && values.len() == derivative.len() && values.len() == times.len() * nv,
        "values and derivative are the same whole samples of nv joints at the times"
    );
    let samples = times.len();
    let peak = derivative.iter().fold(0.0f64, |m, x| larger(x.abs(), m));
    if samples < 3 || peak == 0.0 {
        return 0.0;
    }
    // [`three_point_difference`] with its step weights taken once per sample for every joint
    // (the same operations in the same order, so the same numbers): every answer checks its
    // motion this way twice, and recomputing the steps per joint was most of the work
    let mut worst = 0.0f64;
    for k in 1..samples - 1 {
        let (before, after) = (times[k] - times[k - 1], times[k + 1] - times[k]);
        let (next_weight, previous_weight) = (before * before, after * after);
        let current_weight = after * after - before * before;
        let denominator = before * after * (before + after);
        let previous = &values[(k - 1) * nv..k * nv];
        let current = &values[k * nv..(k + 1) * nv];
        let next = &values[(k + 1) * nv..(k + 2) * nv];
        let d = &derivative[k * nv..(k + 1) * nv];
        for (((&p, &c), &n), &d) in previous.iter().zip(current).zip(next).zip(d) {
            let difference =
                (next_weight * n - previous_weight * p + current_weight * c) / denominator;
            worst = larger((difference - d).abs(), worst);
        }
    }
    worst / peak
}

/// The disagreements of a resampled motion's velocities with the differences of its positions,
/// and of its accelerations with those of its velocities, on its true steps (the last one is
/// shorter when the duration is not a whole number of periods): [`three_point_difference_error`],
/// fractions of the peak; `(0, 0)` for fewer than three samples.
pub fn resampled_disagreement(r: &Resampled) -> (f64, f64) {
    (
        three_point_difference_error(&r.times, &r.positions, &r.velocities, r.nv),
        three_point_difference_error(&r.times, &r.velocities, &r.accelerations, r.nv),
    )
}

/// Output rate at which the acceleration roughness of every motion is measured, Hz.
pub const ROUGHNESS_RATE_HZ: f64 = 100.0;

/// Acceleration roughness of a motion's spline sampled at [`ROUGHNESS_RATE_HZ`]
/// ([`acceleration_roughness`]).
///
/// # Errors
/// As [`Trajectory::resample`].
pub fn roughness(trajectory: &Trajectory) -> Result<f64, MotionError> {
    let sampled = trajectory.resample(ROUGHNESS_RATE_HZ)?;
    Ok(acceleration_roughness(&sampled.accelerations, sampled.nv))
}

/// The rates at which [`derivative_disagreement`] samples a motion: the usual controller rates of
pub const DERIVATIVE_CHECK_RATES_HZ: [f64; 2] = [100.0, 500.0];

/// The worst disagreement of a motion's spline velocities with central differences of its
/// positions (on the true steps), and of its accelerations with those of its velocities, over
/// [`DERIVATIVE_CHECK_RATES_HZ`] ([`resampled_disagreement`]: fractions of the peak).
///
/// # Errors
/// As [`Trajectory::resample`].
pub fn derivative_disagreement(trajectory: &Trajectory) -> Result<(f64, f64), MotionError> {
    let (mut velocity, mut acceleration) = (0.0f64, 0.0f64);
    for rate in DERIVATIVE_CHECK_RATES_HZ {
        let (v, a) = resampled_disagreement(&trajectory.resample(rate)?);
        velocity = velocity.max(v);
        acceleration = acceleration.max(a);
    }
    Ok((velocity, acceleration))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn central_differences_of_a_sine_are_off_by_the_closed_form() {
        // q = sin ωt sampled at 100 Hz: the central difference of q is ω cos ωt · sin(ωh)/(ωh)
        let (omega, h) = (2.0 * std::f64::consts::PI * 1.5, 0.01);
        let q: Vec<f64> = (0..200).map(|k| (omega * h * k as f64).sin()).collect();
        let v: Vec<f64> = (0..200)
            .map(|k| omega * (omega * h * k as f64).cos())
            .collect();
        let expected = 1.0 - (omega * h).sin() / (omega * h);
        let error = central_difference_error(&q, &v, 1, h);
        assert!(
            (error - expected).abs() < 1e-6 * expected,
            "{error} vs {expected}"
        );
        assert_eq!(central_difference_error(&q, &vec![0.0; 200], 1, h), 0.0);
        // on equal steps the three-point difference is the central one
        let times: Vec<f64> = (0..200).map(|k| h * k as f64).collect();
        let on_times = three_point_difference_error(&times, &q, &v, 1);
        assert!(
            (on_times - expected).abs() < 1e-6 * expected,
            "{on_times} vs {expected}"
        );
    }

    /// Samples at 100 Hz of a motion of 1.234 s (the last step 4 ms): a quadratic per joint,
    /// with its exact velocities and accelerations.
    fn quadratic_with_a_short_last_step() -> Resampled {
        let mut times: Vec<f64> = (0..=123).map(|k| k as f64 / 100.0).collect();
        times.push(1.234);
        let joint = |t: f64, c: f64| (c * t * t - t + 0.5, 2.0 * c * t - 1.0, 2.0 * c);
        let (mut positions, mut velocities, mut accelerations) = (vec![], vec![], vec![]);
        for &t in &times {
            for c in [3.0, -1.5] {
                let (q, v, a) = joint(t, c);
                positions.push(q);
                velocities.push(v);
                accelerations.push(a);
            }
        }
        Resampled {
            times,
            nv: 2,
            positions,
            velocities,
            accelerations,
        }
    }

    #[test]
    fn the_true_last_step_is_used_where_it_is_shorter() {
        // exact for a quadratic on any steps: round-off only, also at the sample before the short
        // last step (the first step taken as every step puts it 30 % of the peak off there)
        let r = quadratic_with_a_short_last_step();
        let (velocity, acceleration) = resampled_disagreement(&r);
        assert!(
            velocity < 1e-9 && acceleration < 1e-9,
            "{velocity}, {acceleration}"
        );
        let k = r.len() - 2;
        let v = three_point_difference(&r.times, &r.positions, 2, k, 0);
        assert!((v - r.velocities[k * 2]).abs() < 1e-9, "{v}");
    }

    #[test]
    fn roughness_of_a_smooth_path_is_zero() {
        // constant acceleration (a parabola), two joints
        let a: Vec<f64> = (0..101).flat_map(|_| [2.0, -0.5]).collect();
        assert_eq!(acceleration_roughness(&a, 2), 0.0);
        assert_eq!(acceleration_roughness(&[0.0; 20], 2), 0.0);
    }

    #[test]
    fn roughness_of_a_1_hz_sine_at_100_hz_is_0_06() {
        // accelerations of sin(2π t) over two periods at 100 Hz
        let w = 2.0 * std::f64::consts::PI;
        let a: Vec<f64> = (0..=200)
            .map(|k| -w * w * (w * k as f64 / 100.0).sin())
            .collect();
        let r = acceleration_roughness(&a, 1);
        let exact = 2.0 * (std::f64::consts::PI / 100.0).sin();
        assert!((r - exact).abs() < 1e-3, "{r} vs {exact}");
        assert!((r - 0.063).abs() < 0.001, "{r}");
    }

    #[test]
    fn roughness_of_white_noise_is_about_1_4() {
        // deterministic pseudo-random uniform noise (LCG), 3 joints × 20000 samples
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let a: Vec<f64> = (0..60_000)
            .map(|_| {
                state = state
                    .wrapping_mul(6_364_136_223_846_793_005)
                    .wrapping_add(1_442_695_040_888_963_407);
                (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
            })
            .collect();
        let r = acceleration_roughness(&a, 3);
        assert!((r - 2f64.sqrt()).abs() < 0.02, "{r}");
    }
}
