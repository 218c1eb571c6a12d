//! `evomotion report`: plots and a structure table comparing the general and the clustered databases,
//! with the trade-off of torque against the hand's distance to people and a representative answer.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use crate::quality::peers::PeerFile;
use crate::report::{ReportInputs, ReportOptions, SweepOptions, write_report_with};
use crate::snapshot::Snapshot;

/// Arguments of `evomotion report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// Folder to write the SVGs, table.md, pareto.md and table.json into (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// The evolved general structure.
    #[arg(long, default_value = "db_snapshots/default.json")]
    pub general: PathBuf,
    /// The evolved clustered type 1 structure.
    #[arg(long, default_value = "db_snapshots/clustered_type1.json")]
    pub type1: PathBuf,
    /// The evolved clustered type 2 structure.
    #[arg(long, default_value = "db_snapshots/clustered_type2.json")]
    pub type2: PathBuf,
    /// The generation-0 (human) snapshot; a table row of its own when the file exists, and the
    /// database the band sweep evolves.
    #[arg(long, default_value = "db_snapshots/human.json")]
    pub human: PathBuf,
    /// An outside method's answers to the general structure's leave-one-subject-out reaches (the
    /// `--cases-out` file of `evomotion quality loso --snapshot <general>` answered by
    /// `scripts/promp_peer.sh`, as `scripts/against_peers.sh` writes them), a point of the trade-off
    /// named NAME. Repeat for several.
    #[arg(long, value_name = "NAME=FILE", value_parser = super::quality::parse_peer)]
    pub peer: Vec<(String, PathBuf)>,
    /// Bands of the sweep of `max_path_deviation_mm`, mm (`inf`: no band), each an evolution of the
    /// human database with the general snapshot's generation limit and tolerance, then left one
    /// subject out (1.5 to 4 s each in release on 2 cores).
    #[arg(long, value_delimiter = ',', default_value = "5,10,20,40,inf", value_parser = parse_band)]
    pub sweep_bands: Vec<Option<f64>>,
    /// Bands of the second sweep, with `evolve --operator polish` at its defaults, mm (`inf`: no
    /// band): the same evolutions and evaluations with the polish operator, a curve of its own, and
    /// at its default band 3 mm that database's generated and `optimize` points (0.3 to 1 s each).
    #[arg(long, value_delimiter = ',', default_value = "1,2,3,5,10,20", value_parser = parse_band)]
    pub polish_sweep_bands: Vec<Option<f64>>,
    /// Leave the polish operator's sweep out (the line operator's stays).
    #[arg(long)]
    pub no_polish_sweep: bool,
    /// Bands of the third sweep, with `evolve --operator redundancy`, mm: its answers follow the
    /// ancestors' hand path; a curve of its own, and at its default band 1 mm that database's
    /// generated and `optimize` points (about 1 s each).
    #[arg(long, value_delimiter = ',', default_value = "0.5,1,2,5", value_parser = parse_band)]
    pub redundancy_sweep_bands: Vec<Option<f64>>,
    /// Leave the redundancy evolution's sweep out.
    #[arg(long)]
    pub no_redundancy_sweep: bool,
    /// Shares of the fourth sweep: the redundancy evolution of the general snapshot itself with
    /// `--hand-blend S` (0: the people's hand, 1: the general's), a curve of its own, and at 0.6
    /// (`hand_blend.json`'s share) that database's generated and `optimize` points (about 1 s each).
    #[arg(long, value_delimiter = ',', default_value = "0,0.3,0.6,0.8,1", value_parser = parse_share)]
    pub hand_blend_sweep: Vec<f64>,
    /// Leave the hand-blend sweep out.
    #[arg(long)]
    pub no_hand_blend_sweep: bool,
    /// Leave every sweep out (the trade-off then has no curve).
    #[arg(long)]
    pub no_sweep: bool,
    /// The robot profile every snapshot must be for (refused when one's robot is another).
    #[arg(long, value_name = "PROFILE")]
    pub robot: Option<PathBuf>,
}

fn parse_share(text: &str) -> Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(s) if (0.0..=1.0).contains(&s) => Ok(s),
        _ => Err(format!("a share is a number from 0 to 1, got {text:?}")),
    }
}

fn parse_band(text: &str) -> Result<Option<f64>, String> {
    match text.trim() {
        "inf" | "none" => Ok(None),
        t => match t.parse::<f64>() {
            Ok(b) if b.is_finite() && b > 0.0 => Ok(Some(b)),
            _ => Err(format!(
                "a band is a positive number of millimetres or `inf`, got {text:?}"
            )),
        },
    }
}

/// Runs `evomotion report`: writes the files and prints the Markdown tables on stdout.
///
/// # Errors
/// If a snapshot or a peer cannot be loaded or the report cannot be built or written.
pub fn run(args: ReportArgs) -> anyhow::Result<()> {
    let load = |p: &PathBuf| {
        Snapshot::load(p).with_context(|| format!("loading snapshot {}", p.display()))
    };
    let general = load(&args.general)?;
    let type1 = load(&args.type1)?;
    let type2 = load(&args.type2)?;
    let human = if args.human.exists() {
        Some(load(&args.human)?)
    } else {
        None
    };
    for (snapshot, path) in [
        (Some(&general), &args.general),
        (Some(&type1), &args.type1),
        (Some(&type2), &args.type2),
        (human.as_ref(), &args.human),
    ] {
        if let Some(snapshot) = snapshot {
            super::quality::check_robot(args.robot.as_deref(), snapshot, path)?;
        }
    }
    let mut peers = Vec::with_capacity(args.peer.len());
    for (name, path) in &args.peer {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading the peer {name} from {}", path.display()))?;
        let file: PeerFile = serde_json::from_str(&text)
            .with_context(|| format!("parsing the peer {name} from {}", path.display()))?;
        peers.push((name.clone(), file));
    }
    let sweep = (!args.no_sweep && !args.sweep_bands.is_empty()).then(|| SweepOptions {
        bands_mm: args.sweep_bands.clone(),
        ..SweepOptions::like(&general)
    });
    let polish_sweep = (!args.no_sweep
        && !args.no_polish_sweep
        && !args.polish_sweep_bands.is_empty())
    .then(|| {
        let mut polish = SweepOptions::polish(&general);
        polish.bands_mm.clone_from(&args.polish_sweep_bands);
        polish
    });
    let redundancy_sweep =
        if !args.no_sweep && !args.no_redundancy_sweep && !args.redundancy_sweep_bands.is_empty() {
            let mut redundancy = SweepOptions::redundancy(&general)?;
            redundancy.bands_mm.clone_from(&args.redundancy_sweep_bands);
            Some(redundancy)
        } else {
            None
        };
    let hand_blend_sweep =
        if !args.no_sweep && !args.no_hand_blend_sweep && !args.hand_blend_sweep.is_empty() {
            let mut blend = SweepOptions::hand_blend(&general)?;
            blend.hand_blends.clone_from(&args.hand_blend_sweep);
            Some(blend)
        } else {
            None
        };
    let options = ReportOptions {
        peers,
        sweep,
        polish_sweep,
        redundancy_sweep,
        hand_blend_sweep,
        ..ReportOptions::default()
    };
    let report = write_report_with(
        ReportInputs {
            general: &general,
            type1: &type1,
            type2: &type2,
            human: human.as_ref(),
        },
        &options,
        &args.out,
    )
    .context("building the report")?;
    print!("{}", crate::report::table_markdown(&report));
    println!();
    print!("{}", crate::report::pareto::pareto_markdown(&report.pareto));
    println!(
        "\nwrote {} into {}",
        report.files.join(", "),
        args.out.display()
    );
    Ok(())
}
