//! The one error type of online generation: every refusal says what is wrong and what is allowed.

use thiserror::Error;

/// Why a generation request was refused or failed.
///
/// Every variant but [`GenerateError::Internal`] is the caller's to fix (the service answers 422);
/// each message names the field or joint, the offending value and the allowed range.
#[derive(Debug, Error)]
pub enum GenerateError {
    /// A number in the request is NaN or infinite.
    #[error("{field} must be a finite number, got {value}")]
    NonFinite {
        /// The request field, e.g. `target[1]` or `start.positions[3]`.
        field: String,
        /// The value as received.
        value: f64,
    },
    /// A vector in the request has the wrong length.
    #[error("{field} must hold {expected} values (one per joint, base to tip), got {got}")]
    Dimension {
        /// The request field, e.g. `end_velocities`.
        field: String,
        /// The robot's number of joints.
        expected: usize,
        /// The length received.
        got: usize,
    },
    /// `duration` is outside the stated bounds.
    #[error("duration {value} s is out of range: allowed {min} s to {max} s")]
    DurationOutOfRange {
        /// The duration asked for or derived, seconds.
        value: f64,
        /// Smallest allowed duration, seconds.
        min: f64,
        /// Largest allowed duration, seconds.
        max: f64,
    },
    /// `rate_hz` is outside the stated bounds.
    #[error("rate_hz {value} is out of range: allowed {min} Hz to {max} Hz")]
    RateOutOfRange {
        /// The rate asked for, hertz.
        value: f64,
        /// Smallest allowed rate, hertz.
        min: f64,
        /// Largest allowed rate, hertz.
        max: f64,
    },
    /// `duration × rate_hz` asks for more trajectory points than one answer may hold.
    #[error(
        "{duration} s at {rate_hz} Hz gives {points} points, more than the allowed {max}: \
         lower the rate or the duration"
    )]
    TooManyPoints {
        /// Points the request would produce.
        points: usize,
        /// Largest allowed number of points.
        max: usize,
        /// The duration used, seconds.
        duration: f64,
        /// The rate used, hertz.
        rate_hz: f64,
    },
    /// A start position lies outside the joint's limits.
    #[error(
        "start position of joint {joint} is {value} rad, outside its limits [{lower}, {upper}] rad"
    )]
    StartOutsideLimits {
        /// Joint name.
        joint: String,
        /// The position asked for, rad.
        value: f64,
        /// Lower limit, rad.
        lower: f64,
        /// Upper limit, rad.
        upper: f64,
    },
    /// A start velocity exceeds the joint's velocity limit.
    #[error("start velocity of joint {joint} is {value} rad/s, beyond its limit ±{limit} rad/s")]
    StartVelocityOutOfRange {
        /// Joint name.
        joint: String,
        /// The velocity asked for, rad/s.
        value: f64,
        /// The joint's velocity limit, rad/s.
        limit: f64,
    },
    /// An end velocity exceeds the joint's velocity limit.
    #[error("end velocity of joint {joint} is {value} rad/s, beyond its limit ±{limit} rad/s")]
    EndVelocityOutOfRange {
        /// Joint name.
        joint: String,
        /// The velocity asked for, rad/s.
        value: f64,
        /// The joint's velocity limit, rad/s.
        limit: f64,
    },
    /// `max_path_deviation_mm` is not a length in the accepted range.
    #[error("max_path_deviation_mm must be a number above 0 and at most {max} (mm), got {value}")]
    BandOutOfRange {
        /// The band asked for, mm.
        value: f64,
        /// Largest accepted band, mm.
        max: f64,
    },
    /// No posture within the joint limits puts the tip on the target.
    #[error(
        "target [{}, {}, {}] m is unreachable: the closest tip position found is {closest_distance} m \
         away (allowed reach error {tolerance} m)",
        target[0], target[1], target[2]
    )]
    Unreachable {
        /// The target, metres, base frame.
        target: [f64; 3],
        /// Distance from the target to the closest tip position found, metres.
        closest_distance: f64,
        /// The largest reach error accepted, metres.
        tolerance: f64,
    },
    /// No motion inside a joint's limits was found for this request: even the most conservative
    /// synthesis leaves them and no smooth correction with the same boundary conditions brings it
    /// inside (e.g. a start on a limit with a velocity out of it). `time` and `value` are the
    /// most conservative synthesis's worst sample.
    #[error(
        "the synthesised motion leaves the limits of joint {joint}: {value} rad at t = {time} s, \
         allowed [{lower}, {upper}] rad; change the start, the duration or the target, or ask for optimize"
    )]
    LeavesJointLimits {
        /// Joint name.
        joint: String,
        /// Time of the worst sample, seconds from the start.
        time: f64,
        /// Position at that sample, rad.
        value: f64,
        /// Lower limit, rad.
        lower: f64,
        /// Upper limit, rad.
        upper: f64,
    },
    /// No motion under a joint's velocity limit was found for this request: even the most
    /// conservative synthesis exceeds the URDF velocity limit somewhere on the motion and no smooth
    /// correction with the same boundary conditions brings it under (the joint must cover more
    /// than its limit allows in the duration, or the correction does not settle). `time` and `peak`
    /// are the most conservative synthesis's worst instant; `shortest_duration` is the shortest
    /// duration (to 10 ms) at which the same request is answered, `None` when none up to the
    /// longest allowed duration is.
    #[error(
        "the synthesised motion exceeds the velocity limit of joint {joint}: {peak} rad/s at \
         t = {time} s, allowed ±{limit} rad/s, in a duration of {duration} s; {}",
        match shortest_duration {
            Some(d) => format!("the same request is answered within the velocity limits with a duration of {d} s or more"),
            None => "no duration up to the longest allowed is answered within them: change the start or the target".to_owned(),
        }
    )]
    ExceedsVelocityLimits {
        /// Joint name.
        joint: String,
        /// Time of the fastest instant, seconds from the start.
        time: f64,
        /// The joint's speed there, rad/s.
        peak: f64,
        /// The joint's velocity limit, rad/s.
        limit: f64,
        /// The duration asked for (or derived), seconds.
        duration: f64,
        /// The shortest duration answered within the velocity limits, seconds.
        shortest_duration: Option<f64>,
    },
    /// The target is so far from the robot that its distances to the database's conditions
    /// overflow, so no primitive can be weighed.
    #[error(
        "target [{}, {}, {}] m is too far away to be weighed against the database's conditions; \
         a reach target lies within the arm's reach of the robot's base (about a metre)",
        target[0], target[1], target[2]
    )]
    TargetTooFar {
        /// The target, metres, base frame.
        target: [f64; 3],
    },
    /// The snapshot's database holds no primitive to learn from.
    #[error("the snapshot's database selected no primitive for this target")]
    EmptySelection,
    /// A computation that should not fail on validated input failed: a bug or a broken snapshot.
    #[error("internal error while {stage}")]
    Internal {
        /// What was being done.
        stage: &'static str,
        /// The underlying error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
}

impl GenerateError {
    /// Wraps an unexpected lower-level error with the stage it happened in.
    pub(crate) fn internal(
        stage: &'static str,
        source: impl std::error::Error + Send + Sync + 'static,
    ) -> Self {
        GenerateError::Internal {
            stage,
            source: Box::new(source),
        }
    }

    /// True for the refusals that are the caller's to fix (everything but `Internal`).
    pub fn is_client_error(&self) -> bool {
        !matches!(self, GenerateError::Internal { .. })
    }
}
