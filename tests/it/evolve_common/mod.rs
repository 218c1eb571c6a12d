//! Test support shared by the evolution test binaries: synthetic reaches of any chain.

use evomotion::motion::{GRID_SAMPLES, Trajectory};
use evomotion::robot::RobotModel;
use nalgebra::DMatrix;

/// A smooth rest-to-rest reach varied by `p` (minimum jerk plus two end-vanishing bumps).
pub fn synthetic(model: &RobotModel, p: usize) -> Trajectory {
    let (lo, hi) = (model.lower_limits(), model.upper_limits());
    let pf = p as f64;
    let samples = DMatrix::from_fn(GRID_SAMPLES, model.nv(), |k, j| {
        let (mid, range) = (0.5 * (lo[j] + hi[j]), hi[j] - lo[j]);
        let jf = j as f64;
        let s = k as f64 / (GRID_SAMPLES - 1) as f64;
        let start = mid + 0.1 * range * (1.3 * pf + jf).sin();
        let end = mid + 0.12 * range * (0.7 * pf + 2.0 * jf).cos();
        let min_jerk = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
        let bump = (std::f64::consts::PI * s).sin().powi(2);
        start
            + (end - start) * min_jerk
            + 0.03
                * range
                * bump
                * ((0.9 * pf + jf).sin()
                    + (1.7 * pf + 0.5 * jf).cos() * (2.0 * std::f64::consts::PI * s).sin())
    });
    Trajectory::new(1.0 + 0.1 * (p % 3) as f64, samples).expect("valid synthetic trajectory")
}
