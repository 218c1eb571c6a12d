//! Errors of the robot module: [`UrdfError`] for building a model, [`RobotError`] for evaluating one.

use thiserror::Error;

/// Why a URDF could not be turned into a [`RobotModel`](super::RobotModel).
#[derive(Debug, Error)]
pub enum UrdfError {
    /// The file could not be read.
    #[error("cannot read urdf file {path}")]
    Io {
        /// The path that was read.
        path: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The text is not a well-formed URDF.
    #[error("invalid urdf: {message}")]
    Parse {
        /// What the XML/URDF parser reported.
        message: String,
    },
    /// A link named on the command line or in the request does not exist.
    #[error("unknown link `{link}` (the urdf has: {available})")]
    UnknownLink {
        /// The name asked for.
        link: String,
        /// Comma-separated names of the links present (truncated when long).
        available: String,
    },
    /// The tip link is not a descendant of the base link.
    #[error(
        "no path from base link `{base}` down to tip link `{tip}`: the tip must be a descendant of the base"
    )]
    NoPath {
        /// Base link.
        base: String,
        /// Tip link.
        tip: String,
    },
    /// No revolute, continuous or prismatic joint lies between base and tip.
    #[error("no movable joint between base link `{base}` and tip link `{tip}`")]
    EmptyChain {
        /// Base link.
        base: String,
        /// Tip link.
        tip: String,
    },
    /// A joint on the chain has a type the serial-chain model does not support.
    #[error(
        "joint `{joint}` on the chain has unsupported type {kind} (only revolute, continuous, prismatic and fixed)"
    )]
    UnsupportedJoint {
        /// Joint name.
        joint: String,
        /// Its URDF type.
        kind: String,
    },
    /// A movable joint's axis has zero length.
    #[error("joint `{joint}` has a zero-length axis")]
    ZeroAxis {
        /// Joint name.
        joint: String,
    },
    /// A number in the URDF is NaN or infinite where a finite value is required.
    #[error("non-finite number in {element}")]
    NonFinite {
        /// Which element, e.g. `origin of joint 'j1'`.
        element: String,
    },
    /// A link's mass is negative.
    #[error("link `{link}` has negative mass {mass}")]
    NegativeMass {
        /// Link name.
        link: String,
        /// The mass given.
        mass: f64,
    },
    /// A revolute or prismatic joint on the chain has no `<limit>` (URDF requires one for them).
    #[error(
        "joint `{joint}` on the chain is {kind} but has no <limit> (URDF requires lower and upper \
         limits for revolute and prismatic joints); add one, or make it `continuous` if it turns \
         without limits"
    )]
    MissingLimit {
        /// Joint name.
        joint: String,
        /// Its URDF type.
        kind: String,
    },
    /// A movable joint's lower position limit exceeds its upper limit.
    #[error("joint `{joint}` has lower limit {lower} above upper limit {upper}")]
    InvertedLimits {
        /// Joint name.
        joint: String,
        /// Lower limit.
        lower: f64,
        /// Upper limit.
        upper: f64,
    },
}

/// Why an algorithm refused its inputs.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum RobotError {
    /// An input vector has the wrong length.
    #[error("{name} has length {got}, expected {expected}")]
    Dimension {
        /// Which input (`q`, `v`, `a`, ...).
        name: &'static str,
        /// Expected length.
        expected: usize,
        /// Length given.
        got: usize,
    },
    /// An input holds NaN or an infinity.
    #[error("{name}[{index}] is not finite")]
    NonFinite {
        /// Which input.
        name: &'static str,
        /// Index of the first bad entry.
        index: usize,
    },
    /// An option is out of its valid range.
    #[error("option {name} = {value} is invalid: {reason}")]
    InvalidOption {
        /// Option name.
        name: &'static str,
        /// The value given.
        value: f64,
        /// What the valid range is.
        reason: &'static str,
    },
}

/// Checks length and finiteness of one input vector.
pub(crate) fn check_vec(name: &'static str, x: &[f64], expected: usize) -> Result<(), RobotError> {
    if x.len() != expected {
        return Err(RobotError::Dimension {
            name,
            expected,
            got: x.len(),
        });
    }
    if let Some(index) = x.iter().position(|v| !v.is_finite()) {
        return Err(RobotError::NonFinite { name, index });
    }
    Ok(())
}
