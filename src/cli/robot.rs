//! `evomotion robot fk|id|info`: forward kinematics, inverse dynamics and model facts as JSON.

use crate::robot::{RobotModel, rnea, tip_position};
use anyhow::{Context, bail};
use clap::{Args, Subcommand};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// `evomotion robot ...`.
#[derive(Debug, Args)]
pub struct RobotArgs {
    /// Which computation.
    #[command(subcommand)]
    pub command: RobotCommand,
}

/// The robot subcommands.
#[derive(Debug, Subcommand)]
pub enum RobotCommand {
    /// Tip positions (base frame, m) for each state's q:
    /// prints `{"joint_names":[..],"tip_positions":[[x,y,z],..]}`.
    Fk(EvalArgs),
    /// Inverse-dynamics torques (N·m; N for prismatic joints) for each state's q, qd, qdd, gravity
    /// 9.81 m/s² along −z of the base link: prints `{"joint_names":[..],"torques":[[..],..]}`.
    Id(EvalArgs),
    /// Joints, kinds, limits and masses of a chain as JSON (unlimited values print as null).
    Info(super::ChainArgs),
    /// Write a robot profile (robots/NAME.toml) for a URDF chain: the links that play the human
    /// shoulder, elbow and wrist (proposed from the chain's geometry unless given), the held joints,
    /// the rest posture, tracking weights the chain can follow and a placement of the people's
    /// reaches that the robot reaches; prints what it chose and why.
    Init(InitArgs),
}

/// Arguments of `robot init`.
#[derive(Debug, Args)]
pub struct InitArgs {
    /// URDF file.
    #[arg(long)]
    pub urdf: PathBuf,
    /// Base link of the chain.
    #[arg(long)]
    pub base: String,
    /// Tip link of the chain: it plays the human fingertip.
    #[arg(long)]
    pub tip: String,
    /// The link whose origin plays the human shoulder [default: proposed].
    #[arg(long)]
    pub shoulder: Option<String>,
    /// The link whose origin plays the human elbow [default: proposed].
    #[arg(long)]
    pub elbow: Option<String>,
    /// The link whose origin plays the human wrist [default: proposed].
    #[arg(long)]
    pub wrist: Option<String>,
    /// A joint held while retargeting, JOINT=VALUE (rad or m); repeat for several.
    #[arg(long, value_name = "JOINT=VALUE", value_parser = parse_joint_value)]
    pub hold: Vec<(String, f64)>,
    /// A joint of the rest posture, JOINT=VALUE (rad or m); joints not named rest at 0 (clamped into
    /// their limits); repeat for several.
    #[arg(long, value_name = "JOINT=VALUE", value_parser = parse_joint_value)]
    pub rest: Vec<(String, f64)>,
    /// Folder of the human data whose reaches the placement is proposed for.
    #[arg(long, default_value = crate::demos::DEFAULT_DATA_DIR)]
    pub data: PathBuf,
    /// Keep the people's fingertip at or above this height of the base frame (m) in every trial,
    /// e.g. 0 for an arm standing on a table at its base: the placement is raised (or moved back,
    /// or scaled down) until it is [default: no bound; the report gives the lowest height].
    #[arg(long, value_name = "Z", allow_negative_numbers = true)]
    pub above_z: Option<f64>,
    /// How many of the people's trials (spread over the data) are retargeted to choose the tracking
    /// weights.
    #[arg(long, default_value_t = 12)]
    pub weight_trials: usize,
    /// Profile to write (atomically).
    #[arg(long)]
    pub out: PathBuf,
}

fn parse_joint_value(text: &str) -> Result<(String, f64), String> {
    let (name, value) = text
        .split_once('=')
        .ok_or_else(|| format!("expected JOINT=VALUE, got {text:?}"))?;
    let value: f64 = value
        .trim()
        .parse()
        .map_err(|_| format!("{text:?}: {value:?} is not a number"))?;
    if name.trim().is_empty() || !value.is_finite() {
        return Err(format!(
            "expected JOINT=VALUE with a finite value, got {text:?}"
        ));
    }
    Ok((name.trim().to_string(), value))
}

/// Arguments of `robot fk` and `robot id`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Robot profile (robots/NAME.toml), instead of --urdf, --base and --tip.
    #[arg(long, value_name = "PROFILE", conflicts_with_all = ["urdf", "base", "tip"])]
    pub robot: Option<PathBuf>,
    /// URDF file.
    #[arg(long, required_unless_present = "robot")]
    pub urdf: Option<PathBuf>,
    /// Base link of the chain (fixed).
    #[arg(long, required_unless_present = "robot")]
    pub base: Option<String>,
    /// Tip link of the chain (a descendant of the base).
    #[arg(long, required_unless_present = "robot")]
    pub tip: Option<String>,
    /// JSON file {"states":[{"q":[..],"qd":[..],"qdd":[..]},..]} (fk needs only q).
    #[arg(long)]
    pub input: PathBuf,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct States {
    states: Vec<State>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct State {
    q: Vec<f64>,
    #[serde(default)]
    qd: Option<Vec<f64>>,
    #[serde(default)]
    qdd: Option<Vec<f64>>,
}

#[derive(Serialize)]
struct FkOutput<'a> {
    joint_names: &'a [String],
    tip_positions: Vec<[f64; 3]>,
}

#[derive(Serialize)]
struct IdOutput<'a> {
    joint_names: &'a [String],
    torques: Vec<Vec<f64>>,
}

#[derive(Serialize)]
struct JointInfo<'a> {
    name: &'a str,
    kind: &'static str,
    lower: f64,
    upper: f64,
    velocity: f64,
    effort: f64,
    body: &'a str,
    body_mass: f64,
    body_com: [f64; 3],
}

#[derive(Serialize)]
struct InfoOutput<'a> {
    robot: &'a str,
    base_link: &'a str,
    tip_link: &'a str,
    nv: usize,
    joint_names: &'a [String],
    joints: Vec<JointInfo<'a>>,
    total_moving_mass: f64,
    gravity: [f64; 3],
    frames: Vec<&'a str>,
}

impl EvalArgs {
    fn load(&self) -> anyhow::Result<RobotModel> {
        super::ChainArgs {
            robot: self.robot.clone(),
            urdf: self.urdf.clone(),
            base: self.base.clone(),
            tip: self.tip.clone(),
        }
        .load()
    }
}

fn read_states(path: &std::path::Path) -> anyhow::Result<Vec<State>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading states file {}", path.display()))?;
    let states: States = serde_json::from_str(&text)
        .with_context(|| format!("parsing states file {}", path.display()))?;
    Ok(states.states)
}

/// Runs `evomotion robot ...`, printing JSON on stdout.
///
/// # Errors
/// Unreadable or invalid URDF, unknown links, no path, unreadable states, wrong vector lengths or
/// non-finite numbers; the message names the problem (and the state index).
pub fn run(args: RobotArgs) -> anyhow::Result<()> {
    let out = match args.command {
        RobotCommand::Fk(a) => {
            let model = a.load()?;
            let mut data = model.make_data();
            let mut tip_positions = Vec::new();
            for (k, s) in read_states(&a.input)?.iter().enumerate() {
                let p =
                    tip_position(&model, &mut data, &s.q).with_context(|| format!("state {k}"))?;
                tip_positions.push([p.x, p.y, p.z]);
            }
            serde_json::to_string(&FkOutput {
                joint_names: model.joint_names(),
                tip_positions,
            })?
        }
        RobotCommand::Id(a) => {
            let model = a.load()?;
            let mut data = model.make_data();
            let mut torques = Vec::new();
            for (k, s) in read_states(&a.input)?.iter().enumerate() {
                let (Some(qd), Some(qdd)) = (&s.qd, &s.qdd) else {
                    bail!("state {k}: inverse dynamics needs q, qd and qdd");
                };
                let tau =
                    rnea(&model, &mut data, &s.q, qd, qdd).with_context(|| format!("state {k}"))?;
                torques.push(tau.to_vec());
            }
            serde_json::to_string(&IdOutput {
                joint_names: model.joint_names(),
                torques,
            })?
        }
        RobotCommand::Info(a) => info_json(&a.load()?)?,
        RobotCommand::Init(a) => super::robot_init::run(&a)?,
    };
    super::emit(&out.to_string(), true)?;
    Ok(())
}

fn info_json(model: &RobotModel) -> anyhow::Result<String> {
    let joints = (0..model.nv())
        .map(|i| {
            let c = model.body_com(i);
            JointInfo {
                name: &model.joint_names()[i],
                kind: model.joint_kinds()[i].as_str(),
                lower: model.lower_limits()[i],
                upper: model.upper_limits()[i],
                velocity: model.velocity_limits()[i],
                effort: model.effort_limits()[i],
                body: &model.body_names()[i],
                body_mass: model.body_masses()[i],
                body_com: [c.x, c.y, c.z],
            }
        })
        .collect();
    let g = model.gravity();
    Ok(serde_json::to_string_pretty(&InfoOutput {
        robot: model.robot_name(),
        base_link: model.base_link(),
        tip_link: model.tip_link(),
        nv: model.nv(),
        joint_names: model.joint_names(),
        joints,
        total_moving_mass: model.total_moving_mass(),
        gravity: [g.x, g.y, g.z],
        frames: model.frame_names().collect(),
    })?)
}
