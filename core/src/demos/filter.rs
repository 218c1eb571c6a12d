//! Zero-phase low-pass filtering of the marker paths before retargeting (signals are
//! smoothed before anything is differentiated), and Winter's residual analysis for the cutoff.
//!
//! **The filter** is the biomechanics standard (Winter, *Biomechanics and Motor Control of Human
//! Movement*, 4th ed., §3.4.4): a second-order Butterworth low-pass run forward and then backward
//! (scipy's `sosfiltfilt` with one section), which cancels its phase lag and makes it a fourth-order
//! zero-phase filter. Two passes lower the −3 dB point, so the single pass is designed with Winter's
//! correction `C = (2^{1/2} − 1)^{1/4} = 0.802` applied to the pre-warped frequency,
//! `Ω = tan(π f_c / f_s) / C` (his eq. 3.7), which makes the combined filter exactly −3 dB (gain 1/√2)
//! at the stated cutoff `f_c`.
//!
//! **Edges**: each pass starts from the steady state of its first input sample (scipy's
//! `sosfilt_zi`), after the signal is extended at both ends by its *even* reflection about the end
//! sample (scipy `padtype="even"`), as long as the trial allows (`n − 1` samples: the whole trial,
//! reflected). A reach starts and ends nearly at rest (the data are cut at 3 % of the peak fingertip
//! speed), so near an end `x(t) ≈ x_0 + v t + a t²/2` with `v ≈ 0`; the even reflection continues it
//! as `x_0 − v t + a t²/2`, which keeps the position and the acceleration continuous across the edge.
//! scipy's default *odd* reflection `2x_0 − x(−t)` keeps the velocity but flips the sign of the
//! acceleration, a kink the filter would smear into the first and last 0.1 s of every reach; a
//! constant pad jumps the acceleration to 0. A long pad (scipy's default is 9 samples) lets the
//! start-up transient of each pass die out before the trial's own samples begin.
//!
//! **Cutoff**: a documented fixed 6 Hz ([`DEFAULT_CUTOFF_HZ`]), the value Winter recommends for
//! the hand in reaching-speed movements and the middle of the 4–8 Hz that residual analysis gives
//! for reaching. [`residual_analysis`] is Winter's procedure (residual `R(f_c)` = RMS difference
//! between the raw and the filtered signal for cutoffs from 1 to 20 Hz; a straight line fitted to
//! the noise-dominated part above 10 Hz; the cutoff where `R` falls to the line's intercept, i.e.
//! where what is removed is no more than the noise). `evomotion demos show` prints its result per
//! trial. On the shipped data it is below 6 Hz (the upstream files are already 10 Hz low-passed and
//! rounded to 0.1 mm, so little broadband noise is left for the line to measure); one fixed
//! cutoff keeps every primitive filtered alike and the database reproducible, and 6 Hz keeps the
//! reach's own content (its fingertip-speed profile has nearly all its energy below 3 Hz).
//!
//! No crate: sci-rs 0.4 has `butter` and `sosfiltfilt`, but pulls a second nalgebra (0.33 beside
//! our 0.35), ndarray, lstsq and kalmanfilt into the build, and its `sosfiltfilt` has only odd
//! padding with scipy's 9-sample default. One biquad is a few lines; its unit tests and
//! `tests/it/demos_filter.rs` check it against scipy.signal's values
//! (`tests/fixtures/filter/scipy_sosfiltfilt.json`, made by `scripts/oracle/scipy_filter.py`).

/// Cutoff of the marker filter, Hz (see the module docs for why 6 Hz).
pub const DEFAULT_CUTOFF_HZ: f64 = 6.0;

/// Winter's correction of the cutoff of a second-order Butterworth applied twice (forward and back):
/// `(2^{1/2} − 1)^{1/4}`.
pub fn dual_pass_correction() -> f64 {
    (2f64.sqrt() - 1.0).powf(0.25)
}

/// One second-order section `H(z) = (b0 + b1 z⁻¹ + b2 z⁻²) / (1 + a1 z⁻¹ + a2 z⁻²)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Biquad {
    /// Numerator `b0, b1, b2`.
    pub b: [f64; 3],
    /// Denominator `a1, a2` (`a0 = 1`).
    pub a: [f64; 2],
}

impl Biquad {
    /// The second-order digital Butterworth low-pass with −3 dB at `cutoff_hz` for samples at
    /// `rate_hz`: scipy's `butter(2, cutoff_hz, fs=rate_hz)` (bilinear transform with pre-warping).
    /// `None` unless `0 < cutoff_hz < rate_hz / 2`, both finite.
    pub fn butterworth_lowpass(cutoff_hz: f64, rate_hz: f64) -> Option<Self> {
        if !(cutoff_hz.is_finite() && rate_hz.is_finite() && cutoff_hz > 0.0)
            || cutoff_hz >= 0.5 * rate_hz
        {
            return None;
        }
        let k = (std::f64::consts::PI * cutoff_hz / rate_hz).tan();
        let k2 = k * k;
        let s2 = std::f64::consts::SQRT_2;
        let norm = 1.0 / (1.0 + s2 * k + k2);
        let b0 = k2 * norm;
        Some(Biquad {
            b: [b0, 2.0 * b0, b0],
            a: [2.0 * (k2 - 1.0) * norm, (1.0 - s2 * k + k2) * norm],
        })
    }

    /// The state of the transposed direct form II after a long constant input of 1 (scipy's
    /// `sosfilt_zi` for one section); scaled by the first sample it starts a pass without a step.
    pub fn steady_state(&self) -> [f64; 2] {
        let [b0, b1, b2] = self.b;
        let [a1, a2] = self.a;
        let (r0, r1) = (b1 - a1 * b0, b2 - a2 * b0);
        let z0 = (r0 + r1) / (1.0 + a1 + a2);
        [z0, r1 - a2 * z0]
    }

    /// Filters `x` in place (transposed direct form II) from the state `z`.
    fn run(&self, x: &mut [f64], mut z: [f64; 2]) {
        let [b0, b1, b2] = self.b;
        let [a1, a2] = self.a;
        for v in x.iter_mut() {
            let input = *v;
            let y = b0 * input + z[0];
            z[0] = b1 * input - a1 * y + z[1];
            z[1] = b2 * input - a2 * y;
            *v = y;
        }
    }

    /// Forward-backward filtering of `x` with an even-reflection pad of `pad` samples at both ends
    /// (`pad` is reduced to `x.len() − 1` if larger): scipy's
    /// `sosfiltfilt([self], x, padtype="even", padlen=pad)`. Fewer than 2 samples are returned as they
    /// are.
    pub fn filtfilt(&self, x: &[f64], pad: usize) -> Vec<f64> {
        let n = x.len();
        if n < 2 {
            return x.to_vec();
        }
        let pad = pad.min(n - 1);
        let mut ext = Vec::with_capacity(n + 2 * pad);
        ext.extend((1..=pad).rev().map(|i| x[i]));
        ext.extend_from_slice(x);
        ext.extend((1..=pad).map(|i| x[n - 1 - i]));
        let zi = self.steady_state();
        let first = ext[0];
        self.run(&mut ext, [zi[0] * first, zi[1] * first]);
        ext.reverse();
        let first = ext[0];
        self.run(&mut ext, [zi[0] * first, zi[1] * first]);
        ext.reverse();
        ext[pad..pad + n].to_vec()
    }
}

/// The marker filter: a zero-phase fourth-order Butterworth (second order, forward and backward)
/// with its −3 dB point at `cutoff_hz`, even-reflection padding of the whole trial (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ZeroPhaseLowpass {
    /// The cutoff of the combined forward-backward filter, Hz.
    pub cutoff_hz: f64,
    /// Sampling rate, Hz.
    pub rate_hz: f64,
    section: Biquad,
}

impl ZeroPhaseLowpass {
    /// The filter for `cutoff_hz` at `rate_hz`; the single pass is designed at the pre-warped
    /// `tan(π f_c / f_s) / 0.802` (Winter's correction), i.e. at
    /// `f_s/π · atan(tan(π f_c / f_s) / 0.802)` Hz. `None` unless `0 < cutoff_hz < rate_hz / 2`,
    /// both finite.
    pub fn new(cutoff_hz: f64, rate_hz: f64) -> Option<Self> {
        if !(cutoff_hz.is_finite() && rate_hz.is_finite() && cutoff_hz > 0.0)
            || cutoff_hz >= 0.5 * rate_hz
        {
            return None;
        }
        let pi = std::f64::consts::PI;
        let warped = (pi * cutoff_hz / rate_hz).tan() / dual_pass_correction();
        let section = Biquad::butterworth_lowpass(rate_hz / pi * warped.atan(), rate_hz)?;
        Some(ZeroPhaseLowpass {
            cutoff_hz,
            rate_hz,
            section,
        })
    }

    /// The single-pass section.
    pub fn section(&self) -> Biquad {
        self.section
    }

    /// Filters one signal sampled at `rate_hz` (padding: the whole signal, reflected evenly).
    pub fn apply(&self, x: &[f64]) -> Vec<f64> {
        self.section.filtfilt(x, x.len().saturating_sub(1))
    }

    /// Filters each coordinate of a path of points.
    pub fn apply_points(&self, points: &[nalgebra::Vector3<f64>]) -> Vec<nalgebra::Vector3<f64>> {
        let coordinate = |c: usize| self.apply(&points.iter().map(|p| p[c]).collect::<Vec<_>>());
        let (x, y, z) = (coordinate(0), coordinate(1), coordinate(2));
        (0..points.len())
            .map(|k| nalgebra::Vector3::new(x[k], y[k], z[k]))
            .collect()
    }
}

/// Winter's residual analysis of one signal.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ResidualAnalysis {
    /// The cutoffs tried, Hz (1 to 20 in steps of 0.5).
    pub cutoffs_hz: Vec<f64>,
    /// RMS of raw − filtered at each cutoff, in the signal's unit.
    pub residuals: Vec<f64>,
    /// Intercept at 0 Hz of the straight line fitted to the residuals for cutoffs of 10 Hz and up:
    /// the RMS of the noise (a white noise's residual falls linearly to 0 at the Nyquist frequency).
    pub noise_rms: f64,
    /// The lowest cutoff whose residual is at most `noise_rms`, Hz (the highest tried if none).
    pub cutoff_hz: f64,
}

/// Winter's residual analysis (§3.4.4.3) of `x` sampled at `rate_hz`: `R(f_c)` for `f_c` = 1, 1.5,
/// …, 20 Hz with [`ZeroPhaseLowpass`], a least-squares line through `R` over 10–20 Hz, and the
/// cutoff where `R` meets the line's intercept. `None` if `rate_hz` is not above 40 Hz or
/// `x` has fewer than 2 samples.
pub fn residual_analysis(x: &[f64], rate_hz: f64) -> Option<ResidualAnalysis> {
    if x.len() < 2 {
        return None;
    }
    let cutoffs: Vec<f64> = (2..=40).map(|i| 0.5 * i as f64).collect();
    let mut residuals = Vec::with_capacity(cutoffs.len());
    for &fc in &cutoffs {
        let filter = ZeroPhaseLowpass::new(fc, rate_hz)?;
        let y = filter.apply(x);
        let sq: f64 = x.iter().zip(&y).map(|(a, b)| (a - b).powi(2)).sum();
        residuals.push((sq / x.len() as f64).sqrt());
    }
    let tail: Vec<(f64, f64)> = cutoffs
        .iter()
        .zip(&residuals)
        .filter(|(f, _)| **f >= 10.0)
        .map(|(f, r)| (*f, *r))
        .collect();
    let m = tail.len() as f64;
    let (mf, mr) = (
        tail.iter().map(|p| p.0).sum::<f64>() / m,
        tail.iter().map(|p| p.1).sum::<f64>() / m,
    );
    let sff: f64 = tail.iter().map(|p| (p.0 - mf).powi(2)).sum();
    let sfr: f64 = tail.iter().map(|p| (p.0 - mf) * (p.1 - mr)).sum();
    let slope = sfr / sff;
    let noise_rms = (mr - slope * mf).max(0.0);
    let cutoff_hz = cutoffs
        .iter()
        .zip(&residuals)
        .find(|(_, r)| **r <= noise_rms)
        .map_or(cutoffs[cutoffs.len() - 1], |(f, _)| *f);
    Some(ResidualAnalysis {
        cutoffs_hz: cutoffs,
        residuals,
        noise_rms,
        cutoff_hz,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn butterworth_matches_the_closed_form_of_scipy_butter() {
        let s = Biquad::butterworth_lowpass(10.0, 100.0).expect("valid");
        // butter(2, 10, fs=100): b = [0.0674552739, 0.1349105478, 0.0674552739],
        // a = [1, -1.1429805025, 0.4128015981]
        assert!((s.b[0] - 0.067_455_273_889_071_9).abs() < 1e-12);
        assert!((s.b[1] - 0.134_910_547_778_143_8).abs() < 1e-12);
        assert!((s.a[0] + 1.142_980_502_539_901_1).abs() < 1e-12);
        assert!((s.a[1] - 0.412_801_598_096_188_8).abs() < 1e-12);
    }

    #[test]
    fn the_combined_filter_is_minus_3_db_at_the_cutoff() {
        // gain of the forward-backward pair at f is |H(e^{iω})|², which must be 1/√2 at f_c
        let f = ZeroPhaseLowpass::new(6.0, 100.0).expect("valid");
        let s = f.section();
        let w = 2.0 * std::f64::consts::PI * 6.0 / 100.0;
        let z1 = nalgebra::Complex::new(w.cos(), -w.sin());
        let z2 = z1 * z1;
        let num = s.b[0] + z1 * s.b[1] + z2 * s.b[2];
        let den = 1.0 + z1 * s.a[0] + z2 * s.a[1];
        let gain = (num / den).norm_sqr();
        assert!((gain - 0.5f64.sqrt()).abs() < 1e-12, "gain {gain}");
    }

    #[test]
    fn constants_and_lines_pass_unchanged_and_a_fast_sine_is_removed() {
        let f = ZeroPhaseLowpass::new(6.0, 100.0).expect("valid");
        let c = f.apply(&[0.3; 50]);
        assert!(c.iter().all(|v| (v - 0.3).abs() < 1e-12));
        let x: Vec<f64> = (0..200)
            .map(|k| (2.0 * std::f64::consts::PI * 25.0 * k as f64 / 100.0).sin())
            .collect();
        let y = f.apply(&x);
        let rms = (y[20..180].iter().map(|v| v * v).sum::<f64>() / 160.0).sqrt();
        assert!(rms < 0.01, "25 Hz left with RMS {rms}");
    }

    #[test]
    fn bad_cutoffs_are_refused() {
        assert!(ZeroPhaseLowpass::new(50.0, 100.0).is_none());
        assert!(ZeroPhaseLowpass::new(45.0, 100.0).is_some());
        assert!(ZeroPhaseLowpass::new(0.0, 100.0).is_none());
        assert!(ZeroPhaseLowpass::new(f64::NAN, 100.0).is_none());
        assert!(Biquad::butterworth_lowpass(50.0, 100.0).is_none());
    }

    #[test]
    fn residual_analysis_finds_a_cutoff_between_signal_and_noise() {
        // a 2 Hz movement plus deterministic pseudo-noise of RMS ~1e-3
        let mut state = 12345u64;
        let x: Vec<f64> = (0..300)
            .map(|k| {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let u = (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
                0.1 * (2.0 * std::f64::consts::PI * 1.0 * k as f64 / 100.0).sin() + 3.5e-3 * u
            })
            .collect();
        let r = residual_analysis(&x, 100.0).expect("valid");
        assert!(r.noise_rms > 5e-4 && r.noise_rms < 2e-3, "{}", r.noise_rms);
        assert!(r.cutoff_hz > 1.0 && r.cutoff_hz < 10.0, "{}", r.cutoff_hz);
    }
}
