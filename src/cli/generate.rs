//! `evomotion generate`: one reach from a snapshot, printed as the same JSON `POST /generate` answers.

use std::path::PathBuf;

use std::io::Write;

use anyhow::Context;

use crate::generate::{GenerateRequest, StartState, SynthesisMode, generate};
use crate::snapshot::Snapshot;

/// Arguments of `evomotion generate`.
#[derive(Debug, clap::Args)]
pub struct GenerateArgs {
    /// Snapshot file to answer from.
    #[arg(long, default_value = "db_snapshots/default.json")]
    pub snapshot: PathBuf,
    /// Reach target `X,Y,Z` in metres, robot base frame (required unless --request gives it).
    #[arg(long, value_parser = parse_target, allow_hyphen_values = true)]
    pub target: Option<[f64; 3]>,
    /// Time horizon T in seconds (default: distance-weighted mean of the selected primitives').
    #[arg(long)]
    pub duration: Option<f64>,
    /// Output rate in hertz (default 100).
    #[arg(long)]
    pub rate: Option<f64>,
    /// Start joint positions `q1,...,qn` in rad (default: the database's rest posture).
    #[arg(long, value_parser = parse_joint_values, allow_hyphen_values = true)]
    pub start: Option<JointValues>,
    /// Start joint velocities `v1,...,vn` in rad/s (default zero; needs --start).
    #[arg(long, value_parser = parse_joint_values, allow_hyphen_values = true, requires = "start")]
    pub start_velocities: Option<JointValues>,
    /// End joint velocities `v1,...,vn` in rad/s (default zero).
    #[arg(long, value_parser = parse_joint_values, allow_hyphen_values = true)]
    pub end_velocities: Option<JointValues>,
    /// Run the minimum-torque local optimiser on this motion.
    #[arg(long)]
    pub optimize: bool,
    /// With --optimize: the hand band, mm (chord-removed RMS to the synthesised motion's
    /// fingertip path; default as `POST /generate`: 3.4 times the database's length scale, 3.4
    /// on the default robot).
    #[arg(long)]
    pub max_path_deviation_mm: Option<f64>,
    /// Synthesis mode: `conditioned` (the default) or `eq5` (the paper's exact solve).
    #[arg(long)]
    pub synthesis: Option<SynthesisMode>,
    /// A whole request as a JSON file (the body of `POST /generate`); flags given override its fields.
    #[arg(long)]
    pub request: Option<PathBuf>,
}

/// One value per joint, parsed from `a,b,c`. A newtype, because clap's derive reads a bare
/// `Option<Vec<_>>` field as a repeated argument, which does not match a parser returning the
/// whole list (it panicked on `--start` before).
#[derive(Debug, Clone, PartialEq)]
pub struct JointValues(pub Vec<f64>);

fn parse_joint_values(text: &str) -> Result<JointValues, String> {
    parse_list(text).map(JointValues)
}

fn parse_list(text: &str) -> Result<Vec<f64>, String> {
    text.split(',')
        .map(|part| {
            part.trim()
                .parse::<f64>()
                .map_err(|e| format!("{part:?} is not a number: {e}"))
        })
        .collect()
}

fn parse_target(text: &str) -> Result<[f64; 3], String> {
    let values = parse_list(text)?;
    <[f64; 3]>::try_from(values.as_slice()).map_err(|_| {
        format!(
            "a target is X,Y,Z (three numbers), got {} values",
            values.len()
        )
    })
}

/// Builds the request from the flags (and the request file), loads the snapshot, prints the answer.
///
/// # Errors
/// An unreadable or invalid request file or snapshot, or the generation's own refusal.
pub fn run(args: GenerateArgs) -> anyhow::Result<()> {
    let mut request = match &args.request {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading the request file {}", path.display()))?;
            serde_json::from_str::<GenerateRequest>(&text)
                .with_context(|| format!("parsing the request file {}", path.display()))?
        }
        None => {
            let target = args
                .target
                .context("--target X,Y,Z is required (or give --request FILE)")?;
            GenerateRequest::to_target(target)
        }
    };
    if let Some(target) = args.target {
        request.target = target;
    }
    if args.duration.is_some() {
        request.duration = args.duration;
    }
    if args.rate.is_some() {
        request.rate_hz = args.rate;
    }
    if let Some(JointValues(positions)) = args.start {
        request.start = Some(StartState {
            positions,
            velocities: args.start_velocities.map(|JointValues(v)| v),
        });
    }
    if let Some(JointValues(velocities)) = args.end_velocities {
        request.end_velocities = Some(velocities);
    }
    if args.optimize {
        request.optimize = true;
    }
    if args.max_path_deviation_mm.is_some() {
        request.max_path_deviation_mm = args.max_path_deviation_mm;
    }
    if let Some(mode) = args.synthesis {
        request.synthesis = mode;
    }
    let snapshot = Snapshot::load(&args.snapshot)
        .with_context(|| format!("loading the snapshot {}", args.snapshot.display()))?;
    let response = generate(&snapshot, &request).context("generating the motion")?;
    let json = serde_json::to_string(&response).context("serialising the answer")?;
    // a closed pipe (`| head`) is an error to report, not a panic
    let mut stdout = std::io::stdout().lock();
    writeln!(stdout, "{json}").context("writing the answer to stdout")?;
    Ok(())
}
