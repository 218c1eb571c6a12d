//! Human demonstrations: import of motion-capture reaches and retargeting to the robot.
//!
//! The pipeline (paper §II-A-1 and its ref. \[5\]: scale the human arm to the robot's, then
//! optimisation-based inverse kinematics within joint limits):
//!
//! 1. [`dataset`] reads the shipped UE_ADLdatabase subset (`data/human-reaching/ue-adl-database/`):
//!    the trial index and the 100 Hz fingertip, wrist, elbow and shoulder paths of each reach.
//! 2. [`mapping`] expresses each frame relative to the subject's shoulder, scales it by the robot's
//!    shoulder–wrist length over the subject's, rotates the body frame (x right, y forward, z up) into
//!    the robot's base frame (x forward, y left, z up) and places it at the robot's shoulder.
//! 3. [`retarget`] solves, frame by frame, a weighted damped-least-squares IK of the robot that tracks
//!    the mapped elbow, wrist and fingertip within joint limits, warm-started from and regularised
//!    toward the previous frame.
//!
//! Errors are one enum, [`DemosError`]; every error about an input file names the file and the line.

pub mod build;
pub mod dataset;
pub mod demonstration;
pub mod filter;
pub mod import;
pub mod joints;
pub mod mapping;
pub mod plot;
pub mod proposal;
pub mod retarget;
pub mod trial_ik;

use std::path::PathBuf;

pub use build::{build_database, imported_database};
pub use dataset::{Arm, Dataset, Task, TrialFrames, TrialInfo};
pub use demonstration::{
    Demonstration, ResidualStats, Residuals, SMOOTHNESS_RATE_HZ, Smoothness, resample_to_grid,
};
pub use import::{
    DEFAULT_DATA_DIR, GLITCH_FACTOR, ROUGHNESS_BOUND, demonstrations, demonstrations_where,
    glitches, largest_second_difference, retarget_trial, select_typical, too_rough,
};
pub use joints::{ImportedTrajectory, read_joint_file};
pub use mapping::{ArmMapping, base_from_body};
pub use plot::{plot_retargeted, render_svg};
pub use retarget::{
    ArmLinks, REACH_TOLERANCE, RetargetConfig, Retargeted, Retargeter, TrackWeights, TrackedPaths,
    start_posture,
};

/// What can go wrong reading or retargeting demonstrations.
#[derive(Debug, thiserror::Error)]
pub enum DemosError {
    /// A file could not be read or written.
    #[error("{}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A CSV file has no header line.
    #[error("{}: empty file, expected a header line", path.display())]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// A required column is absent from the header.
    #[error("{}:{line}: missing column `{column}`", path.display())]
    MissingColumn {
        /// The file.
        path: PathBuf,
        /// The header's line (1-based).
        line: usize,
        /// The column that is needed.
        column: String,
    },
    /// A column name appears twice in the header.
    #[error("{}:{line}: column `{column}` appears twice", path.display())]
    DuplicateColumn {
        /// The file.
        path: PathBuf,
        /// The header's line.
        line: usize,
        /// The repeated column.
        column: String,
    },
    /// A row has a different number of fields from the header.
    #[error("{}:{line}: {found} fields, the header has {expected}", path.display())]
    FieldCount {
        /// The file.
        path: PathBuf,
        /// The row's line.
        line: usize,
        /// Fields in the header.
        expected: usize,
        /// Fields in this row.
        found: usize,
    },
    /// A field does not parse as the number (or name) it should be.
    #[error("{}:{line}: column `{column}`: cannot read `{value}`", path.display())]
    Malformed {
        /// The file.
        path: PathBuf,
        /// The row's line.
        line: usize,
        /// The column.
        column: String,
        /// The text found.
        value: String,
    },
    /// A number is NaN or infinite.
    #[error("{}:{line}: column `{column}`: `{value}` is not a finite number", path.display())]
    NonFinite {
        /// The file.
        path: PathBuf,
        /// The row's line.
        line: usize,
        /// The column.
        column: String,
        /// The text found.
        value: String,
    },
    /// A length or duration that must be positive is not.
    #[error("{}:{line}: column `{column}`: {value} must be positive", path.display())]
    NotPositive {
        /// The file.
        path: PathBuf,
        /// The row's line.
        line: usize,
        /// The column.
        column: String,
        /// The value found.
        value: f64,
    },
    /// The `arm` column is neither `R` nor `L`.
    #[error("{}:{line}: unknown arm `{arm}` (expected R or L)", path.display())]
    UnknownArm {
        /// The file.
        path: PathBuf,
        /// The row's line.
        line: usize,
        /// The text found.
        arm: String,
    },
    /// The `task` column is not one of the known tasks.
    #[error("{}:{line}: unknown task `{task}` (expected forward, across or drink_reach)", path.display())]
    UnknownTask {
        /// The file.
        path: PathBuf,
        /// The row's line.
        line: usize,
        /// The text found.
        task: String,
    },
    /// The same trial is listed twice in the index.
    #[error("{}:{line}: trial `{trial}` is already listed on line {first_line}", path.display())]
    DuplicateTrial {
        /// The index file.
        path: PathBuf,
        /// The repeated row's line.
        line: usize,
        /// The trial name.
        trial: String,
        /// The line of its first row.
        first_line: usize,
    },
    /// The first time is not 0, or a time does not increase.
    #[error("{}:{line}: time {time} s {}", path.display(),
        match previous { Some(p) => format!("does not follow {p} s"), None => "is not 0 (first frame)".into() })]
    BadTime {
        /// The file.
        path: PathBuf,
        /// The row's line.
        line: usize,
        /// The time found, s.
        time: f64,
        /// The previous row's time, s (`None` for the first row).
        previous: Option<f64>,
    },
    /// A trial has too few frames to be a reach.
    #[error("{}:{line}: {frames} frames, a trial needs at least {min}", path.display())]
    TooFewFrames {
        /// The file (trial file, or the index whose `n_frames` says so).
        path: PathBuf,
        /// The last data line (trial file) or the row's line (index).
        line: usize,
        /// Frames found.
        frames: usize,
        /// The minimum, [`dataset::MIN_FRAMES`].
        min: usize,
    },
    /// A trial file holds a different number of frames from its index row.
    #[error("{}: {found} frames, but {}:{line} says {expected}", path.display(), index.display())]
    FrameCountMismatch {
        /// The trial file.
        path: PathBuf,
        /// The index file.
        index: PathBuf,
        /// The index row's line.
        line: usize,
        /// Frames the index gives.
        expected: usize,
        /// Frames in the file.
        found: usize,
    },
    /// No trial of that name in the index.
    #[error("no trial `{trial}` in {}", path.display())]
    UnknownTrial {
        /// The name asked for.
        trial: String,
        /// The index searched.
        path: PathBuf,
    },
    /// A length used for scaling is not positive and finite.
    #[error("{what} length {value} m must be positive and finite")]
    BadLength {
        /// Which length.
        what: &'static str,
        /// The value, m.
        value: f64,
    },
    /// The robot has no link of that name.
    #[error("the robot has no link `{link}`")]
    UnknownLink {
        /// The link asked for.
        link: String,
    },
    /// The robot has no joint of that name.
    #[error("the robot has no joint `{joint}`")]
    UnknownJoint {
        /// The joint asked for.
        joint: String,
    },
    /// The chain cannot play a human arm.
    #[error("the chain cannot play a human arm: {reason} (its links, base to tip: {chain})")]
    CannotMap {
        /// Why.
        reason: String,
        /// The chain's links, base to tip.
        chain: String,
    },
    /// A left-arm trial was given to the right-arm retargeting.
    #[error(
        "trial `{trial}` is a left-arm reach; the robot has a right arm and left reaches are not mirrored"
    )]
    LeftArm {
        /// The trial.
        trial: String,
    },
    /// Forward kinematics or a Jacobian failed.
    #[error("robot")]
    Robot(#[from] crate::robot::RobotError),
    /// A joint-trajectory file with an extension other than `.json` or `.csv`.
    #[error("{}: unknown joint-trajectory format (expected a .json or .csv file)", path.display())]
    UnknownFormat {
        /// The file.
        path: PathBuf,
    },
    /// A JSON file does not parse into the expected shape.
    #[error("{}:{line}:{column}: {message}", path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// Line of the problem.
        line: usize,
        /// Column of the problem.
        column: usize,
        /// The parser's message.
        message: String,
    },
    /// A joint-trajectory file names other joints than the robot's.
    #[error("{}: joint_names [{found}] differ from the robot's [{expected}]", path.display())]
    JointNames {
        /// The file.
        path: PathBuf,
        /// The names in the file, comma-separated.
        found: String,
        /// The robot's joint names.
        expected: String,
    },
    /// A user trajectory is unusable.
    #[error("{}: {location} (`{id}`): {problem}", path.display())]
    BadTrajectory {
        /// The file.
        path: PathBuf,
        /// The trajectory's id.
        id: String,
        /// Where in the file (`primitive 3`, `line 12`).
        location: String,
        /// What is wrong.
        problem: String,
    },
    /// Drawing the plot failed.
    #[error("plot: {message}")]
    Plot {
        /// What the plotting library reported.
        message: String,
    },
    /// A trajectory could not be built from the samples.
    #[error("trajectory of `{id}`")]
    Motion {
        /// The primitive's id.
        id: String,
        /// The motion error.
        #[source]
        source: crate::motion::MotionError,
    },
    /// The database could not be assembled.
    #[error("database")]
    Database(#[from] crate::database::DatabaseError),
    /// Nothing to import.
    #[error("no demonstrations to import")]
    NothingToImport,
    /// The marker filter's cutoff is not usable at the trial's frame rate.
    #[error(
        "trial `{trial}`: low-pass cutoff {cutoff_hz} Hz must be positive and below half the frame rate ({rate_hz} Hz)"
    )]
    BadCutoff {
        /// The trial.
        trial: String,
        /// The cutoff asked for, Hz.
        cutoff_hz: f64,
        /// The trial's frame rate, Hz.
        rate_hz: f64,
    },
}

/// Writes `bytes` to `path` atomically (the snapshot module's [`crate::snapshot::write_atomic`]: a
/// temporary file in the same folder, fsync, rename, fsync of the folder). A reader sees the old file
/// or the new one, never a part; on error `path` is untouched.
///
/// # Errors
/// [`DemosError::Io`] naming the file.
pub fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> Result<(), DemosError> {
    crate::snapshot::write_atomic(path, bytes).map_err(|e| match e {
        crate::snapshot::SnapshotError::Io { source, .. } => DemosError::Io {
            path: path.to_path_buf(),
            source,
        },
        other => DemosError::Io {
            path: path.to_path_buf(),
            source: std::io::Error::other(other.to_string()),
        },
    })
}
