//! The one interpolant of the project and the joint trajectory it turns samples into.
//!
//! A joint path is stored as `GRID_SAMPLES = N + 1` samples `y_k` on the uniform normalised-time grid
//! `s_k = k / N` (`N = GRID_INTERVALS = 100`, `h = 1 / N`). Between the samples it is the
//! **not-a-knot cubic spline** through them: a C² piecewise cubic whose third derivative is also
//! continuous at `s_1` and `s_{N−1}` (so a cubic is reproduced exactly).
//!
//! Knot second derivatives `M_k = f″(s_k)` solve
//! `M_{k−1} + 4 M_k + M_{k+1} = 6 (y_{k+1} − 2 y_k + y_{k−1}) / h²` for `k = 1..N−1` with the not-a-knot
//! conditions `M_0 − 2 M_1 + M_2 = 0` and `M_{N−2} − 2 M_{N−1} + M_N = 0`. Substituting the end
//! conditions into the first and last interior rows gives `M_1 = r_1 / 6` and `M_{N−1} = r_{N−1} / 6`
//! directly, and a constant (1, 4, 1) tridiagonal system for `M_2..M_{N−2}` (strictly diagonally
//! dominant, solved by the Thomas algorithm with precomputed pivots, O(N), no allocation). Knot slopes
//! follow from the cubic on each interval:
//! `f′(s_k) = (y_{k+1} − y_k)/h − h (2 M_k + M_{k+1}) / 6` and
//! `f′(s_N) = (y_N − y_{N−1})/h + h (M_{N−1} + 2 M_N) / 6`.
//!
//! Everything is linear in `y`, so the same maps are also kept as dense 101×101 matrices `D1`, `D2`
//! (built once, behind a `OnceLock`). Physical time `t = s T`: `q̇ = f′/T`, `q̈ = f″/T²`, `q⃛ = f‴/T³`,
//! and `f‴` is piecewise constant, `(M_{k+1} − M_k)/h` on interval k.

use std::sync::OnceLock;

use nalgebra::DMatrix;

use super::basis::dot2;
use super::boundary::JointBoundary;
use super::error::MotionError;
use super::{GRID_INTERVALS, GRID_SAMPLES};

/// The largest number of samples `Trajectory::resample` will produce (guards absurd rates).
pub const MAX_RESAMPLED_SAMPLES: usize = 1_000_000;

const H: f64 = 1.0 / GRID_INTERVALS as f64;
const H_SIXTH: f64 = H / 6.0;
const H_SQUARED_SIXTH: f64 = H * H / 6.0;
/// Unknowns of the interior tridiagonal system: `M_2 ..= M_{N−2}`.
const INTERIOR: usize = GRID_INTERVALS - 3;

/// The not-a-knot cubic spline on the uniform 101-knot grid, as fixed linear maps.
///
/// Built once per process ([`Interpolant::grid`]); immutable and shared.
#[derive(Debug)]
pub struct Interpolant {
    d1: DMatrix<f64>,
    d2: DMatrix<f64>,
    /// Row 0 of `D1`: the slope at `s = 0` as a functional of the samples.
    slope_first: [f64; GRID_SAMPLES],
    /// Row N of `D1`: the slope at `s = 1` as a functional of the samples.
    slope_last: [f64; GRID_SAMPLES],
    /// Thomas-algorithm reciprocal pivots of the (1, 4, 1) interior system (also its `c′` coefficients).
    inv_pivot: [f64; INTERIOR],
}

impl Interpolant {
    /// The process-wide interpolant (computed on first use, about 0.1 ms).
    pub fn grid() -> &'static Interpolant {
        static GRID: OnceLock<Interpolant> = OnceLock::new();
        GRID.get_or_init(Interpolant::build)
    }

    fn build() -> Interpolant {
        let mut inv_pivot = [0.0; INTERIOR];
        let mut previous = 0.0;
        for pivot in inv_pivot.iter_mut() {
            *pivot = 1.0 / (4.0 - previous);
            previous = *pivot;
        }
        let mut interpolant = Interpolant {
            d1: DMatrix::zeros(GRID_SAMPLES, GRID_SAMPLES),
            d2: DMatrix::zeros(GRID_SAMPLES, GRID_SAMPLES),
            slope_first: [0.0; GRID_SAMPLES],
            slope_last: [0.0; GRID_SAMPLES],
            inv_pivot,
        };
        // columns of D1, D2 are the derivative paths of the unit sample vectors
        let mut unit = [0.0; GRID_SAMPLES];
        let mut first = [0.0; GRID_SAMPLES];
        let mut second = [0.0; GRID_SAMPLES];
        let mut d1 = DMatrix::zeros(GRID_SAMPLES, GRID_SAMPLES);
        let mut d2 = DMatrix::zeros(GRID_SAMPLES, GRID_SAMPLES);
        for i in 0..GRID_SAMPLES {
            unit[i] = 1.0;
            interpolant.derivatives_into(&unit, &mut first, &mut second);
            unit[i] = 0.0;
            d1.column_mut(i).copy_from_slice(&first);
            d2.column_mut(i).copy_from_slice(&second);
        }
        for i in 0..GRID_SAMPLES {
            interpolant.slope_first[i] = d1[(0, i)];
            interpolant.slope_last[i] = d1[(GRID_INTERVALS, i)];
        }
        interpolant.d1 = d1;
        interpolant.d2 = d2;
        interpolant
    }

    /// `D1`, 101×101: `(D1·y)_k = f′(s_k)`, the first derivative at the knots in normalised time.
    pub fn d1(&self) -> &DMatrix<f64> {
        &self.d1
    }

    /// `D2`, 101×101: `(D2·y)_k = f″(s_k)`, the second derivative at the knots in normalised time.
    pub fn d2(&self) -> &DMatrix<f64> {
        &self.d2
    }

    /// Row 0 of `D1`: `f′(0) = Σ_k slope_first_k · y_k`.
    pub fn slope_first(&self) -> &[f64; GRID_SAMPLES] {
        &self.slope_first
    }

    /// Row N of `D1`: `f′(1) = Σ_k slope_last_k · y_k`.
    pub fn slope_last(&self) -> &[f64; GRID_SAMPLES] {
        &self.slope_last
    }

    /// The four boundary functionals of a path: `(f(0), f(1), f′(0), f′(1))` in normalised time.
    ///
    /// # Panics
    /// If `y` is not `GRID_SAMPLES` long (an internal invariant; public inputs are checked earlier).
    pub fn boundary_functionals(&self, y: &[f64]) -> [f64; 4] {
        assert_eq!(y.len(), GRID_SAMPLES, "path must have GRID_SAMPLES samples");
        // both slopes in one sweep over y, each bitwise `dot(slope, y)`
        let (slope_first, slope_last) = dot2(y, &self.slope_first, &self.slope_last);
        [y[0], y[GRID_INTERVALS], slope_first, slope_last]
    }

    /// Value, first and second derivative (normalised time) at `s ∈ [0, 1]` of the spline through `y`
    /// with knot second derivatives `m` (`= D2·y`, e.g. from [`Interpolant::derivatives_into`]).
    ///
    /// `s` outside `[0, 1]` is clamped to it.
    ///
    /// # Panics
    /// If `y` or `m` is not `GRID_SAMPLES` long (an internal invariant).
    pub fn eval(&self, y: &[f64], m: &[f64], s: f64) -> (f64, f64, f64) {
        assert_eq!(y.len(), GRID_SAMPLES, "path must have GRID_SAMPLES samples");
        assert_eq!(
            m.len(),
            GRID_SAMPLES,
            "curvatures must have GRID_SAMPLES samples"
        );
        let weights = SplineWeights::at(s);
        let k = weights.interval;
        weights.apply(y[k], y[k + 1], m[k], m[k + 1])
    }

    /// Knot derivatives in normalised time of one joint path: `d1_out = D1·y`, `d2_out = D2·y`.
    ///
    /// O(N) (tridiagonal solve), allocates nothing.
    ///
    /// # Panics
    /// If any slice is not `GRID_SAMPLES` long (an internal invariant).
    pub fn derivatives_into(&self, y: &[f64], d1_out: &mut [f64], d2_out: &mut [f64]) {
        assert_eq!(y.len(), GRID_SAMPLES, "path must have GRID_SAMPLES samples");
        assert_eq!(
            d1_out.len(),
            GRID_SAMPLES,
            "d1_out must have GRID_SAMPLES samples"
        );
        assert_eq!(
            d2_out.len(),
            GRID_SAMPLES,
            "d2_out must have GRID_SAMPLES samples"
        );
        self.curvatures_into(y, d2_out);
        self.slopes_into(y, d2_out, d1_out);
    }

    /// Knot slopes `d1_out = D1·y` (normalised time) of the path `y` whose knot curvatures
    /// `m = D2·y` are already known ([`Interpolant::curvatures_into`]): the second half of
    /// [`Interpolant::derivatives_into`], for a caller that has the curvatures.
    ///
    /// # Panics
    /// If any slice is not `GRID_SAMPLES` long (an internal invariant).
    pub fn slopes_into(&self, y: &[f64], m: &[f64], d1_out: &mut [f64]) {
        assert_eq!(y.len(), GRID_SAMPLES, "path must have GRID_SAMPLES samples");
        assert_eq!(
            m.len(),
            GRID_SAMPLES,
            "curvatures must have GRID_SAMPLES samples"
        );
        assert_eq!(
            d1_out.len(),
            GRID_SAMPLES,
            "d1_out must have GRID_SAMPLES samples"
        );
        for k in 0..GRID_INTERVALS {
            d1_out[k] = (y[k + 1] - y[k]) / H - H * (2.0 * m[k] + m[k + 1]) / 6.0;
        }
        let n = GRID_INTERVALS;
        d1_out[n] = (y[n] - y[n - 1]) / H + H * (m[n - 1] + 2.0 * m[n]) / 6.0;
    }

    /// Knot second derivatives `m = D2·y` (normalised time), O(N), no allocation.
    ///
    /// # Panics
    /// If either slice is not `GRID_SAMPLES` long (an internal invariant).
    pub fn curvatures_into(&self, y: &[f64], m: &mut [f64]) {
        assert_eq!(y.len(), GRID_SAMPLES, "path must have GRID_SAMPLES samples");
        assert_eq!(
            m.len(),
            GRID_SAMPLES,
            "curvature buffer must have GRID_SAMPLES samples"
        );
        let n = GRID_INTERVALS;
        let scale = 6.0 / (H * H);
        for k in 1..n {
            m[k] = scale * (y[k + 1] - 2.0 * y[k] + y[k - 1]);
        }
        // not-a-knot ends folded into the first and last interior rows
        m[1] /= 6.0;
        m[n - 1] /= 6.0;
        // interior unknowns M_2..M_{N−2} live at m[2..n−1]; move the known neighbours to the right
        m[2] -= m[1];
        m[n - 2] -= m[n - 1];
        // forward sweep
        let mut previous = 0.0;
        for (i, pivot) in self.inv_pivot.iter().enumerate() {
            let row = i + 2;
            m[row] = (m[row] - previous) * pivot;
            previous = m[row];
        }
        // back substitution (c′_i = inv_pivot_i because the super-diagonal is 1)
        for i in (0..INTERIOR - 1).rev() {
            let row = i + 2;
            m[row] -= self.inv_pivot[i] * m[row + 1];
        }
        m[0] = 2.0 * m[1] - m[2];
        m[n] = 2.0 * m[n - 1] - m[n - 2];
    }
}

/// The cubic weights of the spline at one normalised time `s`: which interval `[s_k, s_{k+1}]` it
/// falls in and the coefficients of `y_k, y_{k+1}, m_k, m_{k+1}` in the value, slope and curvature.
/// Computed once per output time and applied to every joint.
struct SplineWeights {
    interval: usize,
    a: f64,
    b: f64,
    /// `(a³ − a)·h²/6`, `(b³ − b)·h²/6`: curvature weights in the value.
    value_m: (f64, f64),
    /// `−(3a² − 1)·h/6`, `(3b² − 1)·h/6`: curvature weights in the slope.
    slope_m: (f64, f64),
}

impl SplineWeights {
    /// `s` outside `[0, 1]` is clamped to it.
    #[inline(always)]
    fn at(s: f64) -> Self {
        let scaled = s.clamp(0.0, 1.0) * GRID_INTERVALS as f64;
        // interval k = [s_k, s_{k+1}], local coordinate u ∈ [0, 1]
        let interval = (scaled.floor() as usize).min(GRID_INTERVALS - 1);
        let u = scaled - interval as f64;
        let (a, b) = (1.0 - u, u);
        SplineWeights {
            interval,
            a,
            b,
            value_m: (
                (a * a * a - a) * H_SQUARED_SIXTH,
                (b * b * b - b) * H_SQUARED_SIXTH,
            ),
            slope_m: (
                -(3.0 * a * a - 1.0) * H_SIXTH,
                (3.0 * b * b - 1.0) * H_SIXTH,
            ),
        }
    }

    /// Value, slope and curvature (normalised time) from the interval's samples and curvatures.
    #[inline(always)]
    fn apply(&self, y0: f64, y1: f64, m0: f64, m1: f64) -> (f64, f64, f64) {
        let value = self.a * y0 + self.b * y1 + self.value_m.0 * m0 + self.value_m.1 * m1;
        let slope = (y1 - y0) * GRID_INTERVALS as f64 + self.slope_m.0 * m0 + self.slope_m.1 * m1;
        let curvature = self.a * m0 + self.b * m1;
        (value, slope, curvature)
    }
}

/// A joint trajectory: duration `T` (s) and joint samples on the normalised grid.
///
/// `samples` is `GRID_SAMPLES × nv`; **column j is joint j's path** (nalgebra is column-major, so
/// `samples.column(j).as_slice()` is contiguous). Sample k is the posture at `t = k T / N`.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// Duration `T` (s), positive and finite.
    duration: f64,
    /// Joint positions (rad), `GRID_SAMPLES × nv`, at least one column, all finite.
    samples: DMatrix<f64>,
}

/// A trajectory sampled at an output rate: one entry per output time, each a joint vector, stored
/// flat and sample-major (sample `k`, joint `j` at index `k · nv + j`), one allocation per quantity.
#[derive(Debug, Clone, PartialEq)]
pub struct Resampled {
    /// Output times (s), from 0 to `T` inclusive.
    pub times: Vec<f64>,
    /// Joints per sample.
    pub nv: usize,
    /// Joint positions (rad), `times.len() · nv`.
    pub positions: Vec<f64>,
    /// Joint velocities (rad/s), `times.len() · nv`.
    pub velocities: Vec<f64>,
    /// Joint accelerations (rad/s²), `times.len() · nv`.
    pub accelerations: Vec<f64>,
}

impl Resampled {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.times.len()
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// Joint positions of sample `k` (rad).
    ///
    /// # Panics
    /// If `k >= len()`.
    pub fn position(&self, k: usize) -> &[f64] {
        &self.positions[k * self.nv..(k + 1) * self.nv]
    }

    /// Joint velocities of sample `k` (rad/s).
    ///
    /// # Panics
    /// If `k >= len()`.
    pub fn velocity(&self, k: usize) -> &[f64] {
        &self.velocities[k * self.nv..(k + 1) * self.nv]
    }

    /// Joint accelerations of sample `k` (rad/s²).
    ///
    /// # Panics
    /// If `k >= len()`.
    pub fn acceleration(&self, k: usize) -> &[f64] {
        &self.accelerations[k * self.nv..(k + 1) * self.nv]
    }
}

/// Boundary state of a trajectory in physical units.
#[derive(Debug, Clone, PartialEq)]
pub struct Boundary {
    /// Initial posture `q(0)` (rad).
    pub q0: Vec<f64>,
    /// Final posture `q(T)` (rad).
    pub qf: Vec<f64>,
    /// Initial velocity `q̇(0)` (rad/s).
    pub qd0: Vec<f64>,
    /// Final velocity `q̇(T)` (rad/s).
    pub qdf: Vec<f64>,
}

impl Boundary {
    /// Joint `joint`'s boundary conditions in normalised time for a motion of `duration` seconds
    /// (slopes are `T·q̇`).
    ///
    /// # Panics
    /// If `joint` is out of range for these vectors (an internal invariant).
    pub fn joint(&self, joint: usize, duration: f64) -> JointBoundary {
        JointBoundary {
            q0: self.q0[joint],
            qf: self.qf[joint],
            slope0: duration * self.qd0[joint],
            slope1: duration * self.qdf[joint],
        }
    }
}

impl Trajectory {
    /// A trajectory from a duration (s) and `GRID_SAMPLES × nv` samples (rad, column per joint).
    ///
    /// # Errors
    /// [`MotionError::InvalidDuration`] unless `duration` is positive and finite;
    /// [`MotionError::SampleCount`] unless there are `GRID_SAMPLES` rows; [`MotionError::NoJoints`] for
    /// zero columns; [`MotionError::NonFinite`] naming the first NaN or infinite sample.
    pub fn new(duration: f64, samples: DMatrix<f64>) -> Result<Self, MotionError> {
        if !(duration.is_finite() && duration > 0.0) {
            return Err(MotionError::InvalidDuration { duration });
        }
        if samples.nrows() != GRID_SAMPLES {
            return Err(MotionError::SampleCount {
                what: "trajectory samples".into(),
                expected: GRID_SAMPLES,
                got: samples.nrows(),
            });
        }
        if samples.ncols() == 0 {
            return Err(MotionError::NoJoints);
        }
        // one branch-free pass on the common path; the column walk only to name a bad sample
        // (over the contiguous storage: the matrix's own iterator does not vectorise)
        let finite = samples
            .as_slice()
            .iter()
            .fold(true, |ok, v| ok & v.is_finite());
        for (joint, column) in samples.column_iter().enumerate().filter(|_| !finite) {
            if let Some(sample) = column.iter().position(|v| !v.is_finite()) {
                return Err(MotionError::NonFinite {
                    what: "trajectory samples".into(),
                    sample,
                    joint,
                });
            }
        }
        Ok(Trajectory { duration, samples })
    }

    /// Duration `T` (s), positive and finite.
    pub fn duration(&self) -> f64 {
        self.duration
    }

    /// Joint positions (rad), `GRID_SAMPLES × nv`, column per joint, all finite.
    pub fn samples(&self) -> &DMatrix<f64> {
        &self.samples
    }

    /// The duration (s) and the samples, giving up the trajectory (e.g. to edit the samples and
    /// build a new one with [`Trajectory::new`], which checks them again).
    pub fn into_parts(self) -> (f64, DMatrix<f64>) {
        (self.duration, self.samples)
    }

    /// The same samples over another duration (s).
    ///
    /// # Errors
    /// [`MotionError::InvalidDuration`] unless `duration` is positive and finite.
    pub fn with_duration(self, duration: f64) -> Result<Self, MotionError> {
        if !(duration.is_finite() && duration > 0.0) {
            return Err(MotionError::InvalidDuration { duration });
        }
        Ok(Trajectory { duration, ..self })
    }

    /// Number of joints (columns).
    pub fn nv(&self) -> usize {
        self.samples.ncols()
    }

    /// Joint `joint`'s path (`GRID_SAMPLES` values, rad).
    ///
    /// # Panics
    /// If `joint >= nv()`.
    pub fn joint_path(&self, joint: usize) -> &[f64] {
        let rows = self.samples.nrows();
        &self.samples.as_slice()[joint * rows..(joint + 1) * rows]
    }

    /// Boundary state `q0, qf` (rad) and `q̇0, q̇f` (rad/s) of the spline.
    pub fn boundary(&self) -> Boundary {
        let interpolant = Interpolant::grid();
        let nv = self.nv();
        let mut boundary = Boundary {
            q0: Vec::with_capacity(nv),
            qf: Vec::with_capacity(nv),
            qd0: Vec::with_capacity(nv),
            qdf: Vec::with_capacity(nv),
        };
        for column in self.samples.column_iter() {
            let [q0, qf, slope0, slope1] = interpolant.boundary_functionals(column.as_slice());
            boundary.q0.push(q0);
            boundary.qf.push(qf);
            boundary.qd0.push(slope0 / self.duration);
            boundary.qdf.push(slope1 / self.duration);
        }
        boundary
    }

    /// Knot-wise `q` (rad), `q̇` (rad/s), `q̈` (rad/s²) in physical time, each `GRID_SAMPLES × nv`.
    pub fn knot_states(&self) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        let interpolant = Interpolant::grid();
        let nv = self.nv();
        let mut velocity = DMatrix::zeros(GRID_SAMPLES, nv);
        let mut acceleration = DMatrix::zeros(GRID_SAMPLES, nv);
        let inv_t = 1.0 / self.duration;
        for joint in 0..nv {
            let mut d1 = velocity.column_mut(joint);
            let mut d2 = acceleration.column_mut(joint);
            interpolant.derivatives_into(
                self.samples.column(joint).as_slice(),
                d1.as_mut_slice(),
                d2.as_mut_slice(),
            );
            d1.iter_mut().for_each(|v| *v *= inv_t);
            d2.iter_mut().for_each(|v| *v *= inv_t * inv_t);
        }
        (self.samples.clone(), velocity, acceleration)
    }

    /// The output times for `rate_hz`: `0, 1/rate, 2/rate, …` and finally exactly `T`.
    ///
    /// A grid time within a millionth of a period of `T` is replaced by `T` rather than followed by
    /// a tiny last step.
    ///
    /// # Errors
    /// [`MotionError::InvalidRate`] unless `rate_hz` is positive and finite;
    /// [`MotionError::TooManySamples`] beyond `MAX_RESAMPLED_SAMPLES`.
    pub fn output_times(&self, rate_hz: f64) -> Result<Vec<f64>, MotionError> {
        if !(rate_hz.is_finite() && rate_hz > 0.0) {
            return Err(MotionError::InvalidRate { rate_hz });
        }
        let periods = self.duration * rate_hz;
        let count = periods.floor() + 2.0;
        if count.is_nan() || count > MAX_RESAMPLED_SAMPLES as f64 {
            return Err(MotionError::TooManySamples {
                rate_hz,
                duration: self.duration,
                count,
                limit: MAX_RESAMPLED_SAMPLES,
            });
        }
        let whole = periods.floor() as usize;
        let mut times: Vec<f64> = (0..=whole).map(|k| k as f64 / rate_hz).collect();
        let gap = self.duration - times[whole];
        if gap <= 1e-6 / rate_hz && whole > 0 {
            times[whole] = self.duration;
        } else {
            times.push(self.duration);
        }
        Ok(times)
    }

    /// The spline sampled at `rate_hz` from `t = 0` to `T` inclusive (last sample exactly at `T`):
    /// positions (rad), velocities (rad/s), accelerations (rad/s²).
    ///
    /// # Errors
    /// As [`Trajectory::output_times`].
    pub fn resample(&self, rate_hz: f64) -> Result<Resampled, MotionError> {
        self.resample_with_curvatures(rate_hz)
            .map(|(resampled, _)| resampled)
    }

    /// [`Trajectory::resample`] and the knot curvatures it samples from (`GRID_SAMPLES × nv`,
    /// column j is `D2·y_j`, normalised time), for a caller that checks the spline itself too
    /// and would otherwise compute them again.
    ///
    /// # Errors
    /// As [`Trajectory::output_times`].
    pub fn resample_with_curvatures(
        &self,
        rate_hz: f64,
    ) -> Result<(Resampled, DMatrix<f64>), MotionError> {
        let times = self.output_times(rate_hz)?;
        let interpolant = Interpolant::grid();
        let nv = self.nv();
        let mut curvatures = DMatrix::zeros(GRID_SAMPLES, nv);
        for joint in 0..nv {
            interpolant.curvatures_into(
                self.samples.column(joint).as_slice(),
                curvatures.column_mut(joint).as_mut_slice(),
            );
        }
        let inv_t = 1.0 / self.duration;
        let count = times.len();
        let mut positions = vec![0.0; count * nv];
        let mut velocities = vec![0.0; count * nv];
        let mut accelerations = vec![0.0; count * nv];
        let (y, m) = (self.samples.as_slice(), curvatures.as_slice());
        let inv_t2 = inv_t * inv_t;
        for (((&t, q), v), a) in times
            .iter()
            .zip(positions.chunks_exact_mut(nv))
            .zip(velocities.chunks_exact_mut(nv))
            .zip(accelerations.chunks_exact_mut(nv))
        {
            // the interval and its cubic weights are the same for every joint (see `eval`)
            let weights = SplineWeights::at(t * inv_t);
            let k = weights.interval;
            for (joint, ((q, v), a)) in q.iter_mut().zip(v).zip(a).enumerate() {
                let at = joint * GRID_SAMPLES + k;
                let (value, slope, curvature) = weights.apply(y[at], y[at + 1], m[at], m[at + 1]);
                *q = value;
                *v = slope * inv_t;
                *a = curvature * inv_t2;
            }
        }
        let resampled = Resampled {
            times,
            nv,
            positions,
            velocities,
            accelerations,
        };
        Ok((resampled, curvatures))
    }

    /// Squared-jerk cost `∫₀ᵀ ‖q⃛‖² dt` (rad²/s⁵) of the spline (its jerk is piecewise constant).
    pub fn squared_jerk_cost(&self) -> f64 {
        let interpolant = Interpolant::grid();
        let mut m = [0.0; GRID_SAMPLES];
        let mut total = 0.0;
        for column in self.samples.column_iter() {
            interpolant.curvatures_into(column.as_slice(), &mut m);
            // Σ_k h (ΔM_k / h)² = Σ_k ΔM_k² / h
            total += m.windows(2).map(|w| (w[1] - w[0]).powi(2)).sum::<f64>() / H;
        }
        total / self.duration.powi(5)
    }
}

#[cfg(test)]
mod tests {
    use std::f64::consts::PI;

    use nalgebra::DMatrix;

    use super::*;
    use crate::motion::test_paths::{max_diff, rng, smooth_path};

    fn grid_s(k: usize) -> f64 {
        k as f64 / GRID_INTERVALS as f64
    }

    fn on_grid(f: impl Fn(f64) -> f64) -> Vec<f64> {
        (0..GRID_SAMPLES).map(|k| f(grid_s(k))).collect()
    }

    const CUBIC: [f64; 4] = [0.3, -1.2, 2.5, -1.7];

    fn cubic(s: f64) -> (f64, f64, f64) {
        let [c0, c1, c2, c3] = CUBIC;
        (
            c0 + c1 * s + c2 * s * s + c3 * s * s * s,
            c1 + 2.0 * c2 * s + 3.0 * c3 * s * s,
            2.0 * c2 + 6.0 * c3 * s,
        )
    }

    #[test]
    fn spline_reproduces_a_cubic_at_knots_and_between() {
        let interpolant = Interpolant::grid();
        let y = on_grid(|s| cubic(s).0);
        let mut d1 = vec![0.0; GRID_SAMPLES];
        let mut d2 = vec![0.0; GRID_SAMPLES];
        interpolant.derivatives_into(&y, &mut d1, &mut d2);
        for k in 0..GRID_SAMPLES {
            let (_, slope, curvature) = cubic(grid_s(k));
            assert!(
                (d1[k] - slope).abs() < 1e-9,
                "d1 at knot {k}: {} vs {slope}",
                d1[k]
            );
            assert!(
                (d2[k] - curvature).abs() < 1e-7,
                "d2 at knot {k}: {} vs {curvature}",
                d2[k]
            );
        }
        for i in 0..=1000 {
            let s = i as f64 / 1000.0 + 0.000_37 * (i % 3) as f64;
            let s = s.min(1.0);
            let (value, slope, curvature) = interpolant.eval(&y, &d2, s);
            let exact = cubic(s);
            assert!((value - exact.0).abs() < 1e-12, "value at {s}");
            assert!((slope - exact.1).abs() < 1e-9, "slope at {s}");
            assert!((curvature - exact.2).abs() < 1e-7, "curvature at {s}");
        }
    }

    #[test]
    fn dense_matrices_match_the_tridiagonal_solve() {
        let interpolant = Interpolant::grid();
        let mut r = rng(1);
        let y = smooth_path(&mut r);
        let mut d1 = vec![0.0; GRID_SAMPLES];
        let mut d2 = vec![0.0; GRID_SAMPLES];
        interpolant.derivatives_into(&y, &mut d1, &mut d2);
        let column = nalgebra::DVector::from_column_slice(&y);
        let dense1 = interpolant.d1() * &column;
        let dense2 = interpolant.d2() * &column;
        assert!(max_diff(dense1.as_slice(), &d1) < 1e-9);
        assert!(max_diff(dense2.as_slice(), &d2) < 1e-6);
        let [v0, v1, s0, s1] = interpolant.boundary_functionals(&y);
        assert_eq!((v0, v1), (y[0], y[GRID_INTERVALS]));
        assert!((s0 - d1[0]).abs() < 1e-10 && (s1 - d1[GRID_INTERVALS]).abs() < 1e-10);
        // a constant has exactly zero derivatives
        interpolant.derivatives_into(&[0.7; GRID_SAMPLES], &mut d1, &mut d2);
        assert!(d1.iter().chain(&d2).all(|&v| v == 0.0));
    }

    /// Relative max error of D1 and D2 on sin(ωπs) at the knots.
    fn sine_errors(omega: f64) -> (f64, f64) {
        let interpolant = Interpolant::grid();
        let w = omega * PI;
        let y = on_grid(|s| (w * s).sin());
        let mut d1 = vec![0.0; GRID_SAMPLES];
        let mut d2 = vec![0.0; GRID_SAMPLES];
        interpolant.derivatives_into(&y, &mut d1, &mut d2);
        let e1 = on_grid(|s| w * (w * s).cos());
        let e2 = on_grid(|s| -w * w * (w * s).sin());
        (max_diff(&d1, &e1) / w, max_diff(&d2, &e2) / (w * w))
    }

    #[test]
    fn derivatives_of_a_sine_converge_at_fourth_and_second_order() {
        // on a fixed grid, doubling the frequency halves the step in units of the wavelength. Relative
        // knot errors: f″ is O(h²); f′ is O(h³) between knots but O(h⁴) at the knots of a uniform
        // grid (the classical superconvergence of cubic-spline slopes), and that is what D1 gives.
        let errors: Vec<(f64, f64)> = [1.0, 2.0, 4.0].into_iter().map(sine_errors).collect();
        for pair in errors.windows(2) {
            let first = (pair[1].0 / pair[0].0).log2();
            let second = (pair[1].1 / pair[0].1).log2();
            assert!((first - 4.0).abs() < 0.3, "d1 order {first}");
            assert!((second - 2.0).abs() < 0.3, "d2 order {second}");
        }
        let (e1, e2) = errors[0];
        assert!(e1 < 1e-6 && e2 < 1e-4, "sin(πs): d1 {e1}, d2 {e2}");
    }

    fn two_joint(duration: f64) -> Trajectory {
        let mut r = rng(7);
        let a = smooth_path(&mut r);
        let b = on_grid(|s| cubic(s).0);
        let samples = DMatrix::from_fn(GRID_SAMPLES, 2, |k, j| if j == 0 { a[k] } else { b[k] });
        Trajectory::new(duration, samples).expect("valid trajectory")
    }

    #[test]
    fn resampling_on_the_knots_reproduces_knot_states() {
        // T = 2 s at 50 Hz puts every output sample on a knot
        let trajectory = two_joint(2.0);
        let out = trajectory.resample(50.0).unwrap();
        assert_eq!(out.times.len(), GRID_SAMPLES);
        assert_eq!(*out.times.last().unwrap(), 2.0);
        let (q, qd, qdd) = trajectory.knot_states();
        for k in 0..GRID_SAMPLES {
            for j in 0..2 {
                assert!((out.position(k)[j] - q[(k, j)]).abs() < 1e-12);
                assert!((out.velocity(k)[j] - qd[(k, j)]).abs() < 1e-9);
                assert!((out.acceleration(k)[j] - qdd[(k, j)]).abs() < 1e-7);
            }
        }
    }

    #[test]
    fn resampled_derivatives_match_finite_differences_of_positions() {
        let trajectory = two_joint(1.5);
        let out = trajectory.resample(100.0).unwrap();
        let dt = 0.01;
        assert_eq!(out.times.len(), 151);
        let peak = |values: &[f64]| values.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        let peak_acceleration = peak(&out.accelerations);
        // the central-difference velocity error is at most dt²/6 · max|q⃛|; jerk from the accelerations
        let peak_jerk = (1..out.times.len())
            .flat_map(|k| (0..2).map(move |j| (k, j)))
            .fold(0.0_f64, |m, (k, j)| {
                m.max((out.acceleration(k)[j] - out.acceleration(k - 1)[j]).abs() / dt)
            });
        for k in 1..out.times.len() - 1 {
            assert!((out.times[k] - k as f64 * dt).abs() < 1e-12);
            for j in 0..2 {
                let p = |i: usize| out.position(i)[j];
                // central differences: O(dt²) truncation
                let velocity = (p(k + 1) - p(k - 1)) / (2.0 * dt);
                let acceleration = (p(k + 1) - 2.0 * p(k) + p(k - 1)) / (dt * dt);
                let (v, a) = (out.velocity(k)[j], out.acceleration(k)[j]);
                assert!(
                    (velocity - v).abs() < dt * dt / 3.0 * peak_jerk,
                    "velocity {k},{j}: {velocity} vs {v}"
                );
                assert!(
                    (acceleration - a).abs() < 5e-3 * peak_acceleration,
                    "accel {k},{j}: {acceleration} vs {a}"
                );
            }
        }
    }

    #[test]
    fn resampling_ends_exactly_at_the_duration() {
        let trajectory = two_joint(1.234);
        let out = trajectory.resample(100.0).unwrap();
        assert_eq!(out.times.len(), 125);
        assert_eq!(out.times[0], 0.0);
        assert_eq!(*out.times.last().unwrap(), 1.234);
        assert!(
            out.times
                .windows(2)
                .all(|w| w[1] > w[0] && w[1] - w[0] <= 0.01 + 1e-12)
        );
        let last = out.position(out.len() - 1);
        assert!((last[0] - trajectory.samples[(GRID_INTERVALS, 0)]).abs() < 1e-12);
    }

    #[test]
    fn jerk_of_a_cubic_is_its_constant_third_derivative() {
        // q(t) = c3 (t/T)³ + …: q⃛ = 6 c3 / T³, so ∫₀ᵀ q⃛² dt = 36 c3² / T⁵
        let duration = 1.7;
        let trajectory = Trajectory::new(
            duration,
            DMatrix::from_fn(GRID_SAMPLES, 1, |k, _| cubic(grid_s(k)).0),
        )
        .unwrap();
        let expected = 36.0 * CUBIC[3].powi(2) / duration.powi(5);
        let got = trajectory.squared_jerk_cost();
        assert!(
            (got - expected).abs() < 1e-6 * expected,
            "{got} vs {expected}"
        );
    }

    #[test]
    fn boundary_of_a_ramp_is_its_end_postures_and_constant_velocity() {
        let duration = 2.5;
        let samples = DMatrix::from_fn(GRID_SAMPLES, 2, |k, j| {
            0.2 * j as f64 + (0.4 - j as f64) * grid_s(k) * duration
        });
        let boundary = Trajectory::new(duration, samples).unwrap().boundary();
        assert!((boundary.q0[1] - 0.2).abs() < 1e-15);
        assert!((boundary.qf[0] - 0.4 * duration).abs() < 1e-14);
        for (j, v) in [0.4, -0.6].into_iter().enumerate() {
            assert!((boundary.qd0[j] - v).abs() < 1e-10 && (boundary.qdf[j] - v).abs() < 1e-10);
        }
        let joint = boundary.joint(1, duration);
        assert!((joint.slope0 - -0.6 * duration).abs() < 1e-10);
    }

    #[test]
    fn bad_trajectories_and_rates_are_typed_errors() {
        let ok = DMatrix::zeros(GRID_SAMPLES, 3);
        assert_eq!(
            Trajectory::new(0.0, ok.clone()),
            Err(MotionError::InvalidDuration { duration: 0.0 })
        );
        assert!(matches!(
            Trajectory::new(f64::NAN, ok.clone()),
            Err(MotionError::InvalidDuration { .. })
        ));
        assert!(matches!(
            Trajectory::new(1.0, DMatrix::zeros(100, 3)),
            Err(MotionError::SampleCount {
                expected: 101,
                got: 100,
                ..
            })
        ));
        assert_eq!(
            Trajectory::new(1.0, DMatrix::zeros(GRID_SAMPLES, 0)),
            Err(MotionError::NoJoints)
        );
        let mut bad = ok.clone();
        bad[(17, 2)] = f64::INFINITY;
        assert!(matches!(
            Trajectory::new(1.0, bad),
            Err(MotionError::NonFinite {
                sample: 17,
                joint: 2,
                ..
            })
        ));
        let trajectory = Trajectory::new(1.0, ok).unwrap();
        assert!(matches!(
            trajectory.resample(0.0),
            Err(MotionError::InvalidRate { .. })
        ));
        assert!(matches!(
            trajectory.resample(-5.0),
            Err(MotionError::InvalidRate { .. })
        ));
        assert!(matches!(
            trajectory.resample(1e9),
            Err(MotionError::TooManySamples { .. })
        ));
        let message = trajectory.resample(f64::INFINITY).unwrap_err().to_string();
        assert!(message.contains("output rate"), "{message}");
    }
}
