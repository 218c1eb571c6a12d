//! The one error type of the `motion` module.

/// Everything that can be wrong with the input of a `motion` function.
///
/// Every variant names the offending quantity; messages are lowercase with no trailing period.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MotionError {
    /// A joint path or sample matrix does not have `GRID_SAMPLES` rows.
    #[error("{what} has {got} samples, expected {expected} (the normalised time grid)")]
    SampleCount {
        /// Which input (e.g. "trajectory samples", "path 3").
        what: String,
        /// The required number of samples.
        expected: usize,
        /// The number given.
        got: usize,
    },
    /// A trajectory has no joints (zero columns).
    #[error("trajectory has no joints (zero columns)")]
    NoJoints,
    /// A value that must be finite is NaN or infinite.
    #[error("{what} is not finite at sample {sample}, joint {joint}")]
    NonFinite {
        /// Which input.
        what: String,
        /// Row (sample index) of the bad value.
        sample: usize,
        /// Column (joint index) of the bad value (0 for single paths).
        joint: usize,
    },
    /// The duration is not a positive finite number of seconds.
    #[error("duration must be a positive finite number of seconds, got {duration}")]
    InvalidDuration {
        /// The duration given (s).
        duration: f64,
    },
    /// The output rate is not a positive finite number of hertz.
    #[error("output rate must be a positive finite number of hertz, got {rate_hz}")]
    InvalidRate {
        /// The rate given (Hz).
        rate_hz: f64,
    },
    /// Resampling would produce more samples than allowed.
    #[error(
        "resampling at {rate_hz} Hz over {duration} s gives {count} samples, more than the limit {limit}"
    )]
    TooManySamples {
        /// The rate asked for (Hz).
        rate_hz: f64,
        /// The trajectory duration (s).
        duration: f64,
        /// The number of samples it would produce.
        count: f64,
        /// The largest number allowed (`MAX_RESAMPLED_SAMPLES`).
        limit: usize,
    },
    /// A PCA was asked of no paths at all.
    #[error("a basis needs at least one path, got none")]
    NoPaths,
    /// The trajectories given to `fit_motion_basis` do not all have the same joint count.
    #[error("trajectory {index} has {got} joints, expected {expected} like the first")]
    JointCount {
        /// Index of the offending trajectory.
        index: usize,
        /// The joint count of the first trajectory.
        expected: usize,
        /// The joint count of this one.
        got: usize,
    },
    /// A basis is malformed (mean or a component not of grid length, or not finite).
    #[error("basis {field} is malformed: {problem}")]
    MalformedBasis {
        /// Which field of the basis (e.g. "mean", "component 2").
        field: String,
        /// What is wrong with it.
        problem: &'static str,
    },
    /// A boundary condition value is not finite.
    #[error("boundary condition {field} is not finite ({value})")]
    NonFiniteBoundary {
        /// Which boundary value (`q0`, `qf`, `slope0`, `slope1`).
        field: &'static str,
        /// The value given.
        value: f64,
    },
    /// An output buffer has the wrong length.
    #[error("{what} buffer has length {got}, expected {expected}")]
    BufferLength {
        /// Which buffer.
        what: &'static str,
        /// Required length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// The eigendecomposition or SVD of the PCA did not converge.
    #[error("the {route} decomposition of the pca did not converge")]
    Decomposition {
        /// Which route failed ("gram eigendecomposition" or "thin svd").
        route: &'static str,
    },
    /// The 4×4 boundary system could not be solved (should not happen: the Hermite columns complete it).
    #[error("the boundary system is singular even with the hermite correction")]
    SingularBoundarySystem,
}
