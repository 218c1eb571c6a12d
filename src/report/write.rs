//! The whole report: the table as Markdown and JSON, the plots as SVG files, the trade-off.

use std::path::Path;

use crate::quality::peers::PeerFile;
use crate::quality::{LosoOptions, LosoReport};
use crate::snapshot::Snapshot;

use super::answer::representative_answer;
use super::draw::{draw_answer, draw_pareto, draw_plots};
use super::pareto::{self, ParetoPoint, SweepOptions};
use super::requests::{mean_duration, targets_a_b, validation_targets};
use super::structure::structure_table_with_loso;
use super::{Labelled, REPORT_RATE_HZ, Report, ReportError, StructureRow, VALIDATION_GRID};

/// The table as Markdown.
pub fn table_markdown(report: &Report) -> String {
    let mut out = String::new();
    out.push_str(&format!(
        "Validation: {} targets (cell centres of a {}×{}×{} grid over the general structure's \
         conditions), duration {:.3} s, {} Hz, all from the general structure's rest posture; means over \
         the targets answered.\n\n",
        report.targets.len(),
        VALIDATION_GRID[0],
        VALIDATION_GRID[1],
        VALIDATION_GRID[2],
        report.duration,
        report.rate_hz
    ));
    out.push_str(
        "| structure | spec | primitives | bytes | generations | database cost | answered / failed | \
         torque cost (N²m²s) | RMS to general (rad) | squared jerk (rad²/s⁵) | reach error mean / max (mm) | LOSO RMS to real, generated / min-jerk (rad) |\n",
    );
    out.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in &report.rows {
        out.push_str(&format!(
            "| {} | `{}` | {} | {} | {} | {:.2} | {} / {} | {:.3} | {:.4} | {:.1} | {:.3} / {:.3} | {} |\n",
            r.label,
            r.structure,
            r.primitives,
            r.bytes,
            r.generations,
            r.database_cost,
            r.answered,
            if r.reference_unanswered > 0 {
                format!("{} ({} the reference did not answer)", r.failed, r.reference_unanswered)
            } else {
                r.failed.to_string()
            },
            r.torque_cost,
            r.similarity_rms,
            r.squared_jerk_cost,
            1e3 * r.reach_error,
            1e3 * r.max_reach_error,
            match (r.loso_rms, r.loso_rms_min_jerk) {
                (Some(g), Some(m)) => format!("{g:.4} / {m:.4}"),
                _ => "n/a".to_string(),
            }
        ));
    }
    out
}

/// The snapshots a report compares.
#[derive(Debug, Clone, Copy)]
pub struct ReportInputs<'a> {
    /// The evolved general structure.
    pub general: &'a Snapshot,
    /// The evolved clustered type 1 structure.
    pub type1: &'a Snapshot,
    /// The evolved clustered type 2 structure.
    pub type2: &'a Snapshot,
    /// The generation-0 (human) snapshot, if any.
    pub human: Option<&'a Snapshot>,
}

/// What a report computes beyond its inputs' table and plots.
#[derive(Debug, Clone)]
pub struct ReportOptions {
    /// Outside methods' answers to the general structure's leave-one-subject-out reaches (the
    /// `--cases-out` file of `evomotion quality loso --snapshot <general>`, answered by e.g.
    /// `scripts/promp_peer.sh`), by name: one trade-off point each.
    pub peers: Vec<(String, PeerFile)>,
    /// The sweep of the hand band on the human database ([`pareto::sweep_points`]); `None` leaves
    /// it out.
    pub sweep: Option<SweepOptions>,
    /// A second sweep, with another operator (`evolve --operator polish`: [`SweepOptions::polish`]),
    /// drawn as its own curve; `None` leaves it out.
    pub polish_sweep: Option<SweepOptions>,
    /// A third sweep, with the redundancy evolution (`evolve --operator redundancy`:
    /// [`SweepOptions::redundancy`]), drawn as its own curve; `None` leaves it out.
    pub redundancy_sweep: Option<SweepOptions>,
    /// A fourth sweep, the redundancy evolution of the general structure itself at each share of
    /// a hand blend ([`SweepOptions::hand_blend`]), drawn as its own curve; `None` leaves it out.
    pub hand_blend_sweep: Option<SweepOptions>,
    /// Whether the trade-off has the `optimize: true` point of the general structure (one
    /// Gauss–Newton solve per held-out reach).
    pub optimize: bool,
}

impl Default for ReportOptions {
    /// No peers, no sweeps, the `optimize` point.
    fn default() -> Self {
        Self {
            peers: Vec::new(),
            sweep: None,
            polish_sweep: None,
            redundancy_sweep: None,
            hand_blend_sweep: None,
            optimize: true,
        }
    }
}

/// `label (spec)` of a structure, as the trade-off names its databases.
fn database_label(s: &Labelled<'_>) -> String {
    format!("{} ({})", s.label, s.snapshot.database().spec())
}

/// A trade-off: its points, the notes its plot prints, and another person's distance (mm) drawn as
/// a vertical line.
struct TradeOff {
    points: Vec<ParetoPoint>,
    notes: Vec<String>,
    other_person_mm: Option<f64>,
}

/// The comparison's trade-off: the general structure's generated, quintic, real and peers' points
/// (from its LOSO evaluation `loso[0]`), each other structure's generated point (the `human`
/// structure's named [`pareto::HUMAN_DATABASE`]; without one, the general structure's human
/// ancestors'), `optimize`, the sweep of `options`, and every structure's history.
fn comparison_pareto(
    structures: &[Labelled<'_>],
    loso: &[Option<LosoReport>],
    human: Option<&Snapshot>,
    options: &ReportOptions,
) -> Result<TradeOff, ReportError> {
    let Some(general) = structures.first() else {
        return Ok(TradeOff {
            points: Vec::new(),
            notes: Vec::new(),
            other_person_mm: None,
        });
    };
    let model = general.snapshot.model();
    let database = general.snapshot.database();
    let mut points = Vec::new();
    let mut notes = vec![
        "Top: means over the held-out reaches (leave one subject out on the shipped people) of the \
         chord-removed RMS fingertip distance to the held-out person's real reach and of the \
         torque cost."
            .to_owned(),
        "Lower left: the evolution's own record per generation, each primitive against its own \
         human ancestor."
            .to_owned(),
    ];
    let mut other_person_mm = None;
    if let Some(Some(report)) = loso.first() {
        let mut report = report.clone();
        for (name, file) in &options.peers {
            report
                .add_peer(model, name, file)
                .map_err(|e| ReportError::Evaluate {
                    what: format!("the peer {name} on the LOSO reaches of {}", general.label),
                    message: crate::telemetry::error_chain(&e),
                })?;
        }
        points.extend(pareto::loso_points(&database_label(general), &report, true));
        other_person_mm = pareto::overall(&report)
            .and_then(|s| s.chord_other_person)
            .map(|m| 1e3 * m);
    }
    if options.peers.is_empty() {
        notes.push(
            "No outside peer: ProMP appears with `evomotion report --peer promp=FILE`, FILE the \
             scripts/promp_peer.sh answers to `quality loso --snapshot <general> --cases-out`."
                .to_owned(),
        );
    } else {
        let names: Vec<&str> = options.peers.iter().map(|(n, _)| n.as_str()).collect();
        notes.push(format!(
            "{} answer the general structure's LOSO reaches (scripts/promp_peer.sh: DFKI \
             movement_primitives, one ProMP per fold, conditioned on the same two postures).",
            names.join(", ")
        ));
    }
    for (s, report) in structures.iter().zip(loso).skip(1) {
        let Some(report) = report else { continue };
        let mut own = pareto::loso_points(&database_label(s), report, false);
        if human.is_some_and(|h| std::ptr::eq(h, s.snapshot)) {
            for p in own.iter_mut().filter(|p| p.method == pareto::GENERATED) {
                p.method = pareto::HUMAN_DATABASE.to_owned();
            }
        }
        points.extend(own);
    }
    let ancestors = if human.is_none() && pareto::is_evolved(database) {
        Some(pareto::human_ancestors(model, database)?)
    } else {
        None
    };
    if let Some(ancestors) = &ancestors
        && let Some(report) = pareto::loso(model, ancestors, LosoOptions::default())
    {
        let label = format!("generation-0 ancestors of {}", database_label(general));
        for mut p in pareto::loso_points(&label, &report, false) {
            p.method = pareto::HUMAN_DATABASE.to_owned();
            points.push(p);
        }
    }
    if options.optimize
        && let Some(report) = pareto::loso(
            model,
            database,
            LosoOptions {
                optimize: true,
                ..LosoOptions::default()
            },
        )
    {
        points.extend(pareto::optimize_point(&database_label(general), &report));
    }
    if options.sweep.is_none()
        && options.polish_sweep.is_none()
        && options.redundancy_sweep.is_none()
        && options.hand_blend_sweep.is_none()
    {
        notes.push("No sweep of max_path_deviation_mm in this report.".to_owned());
    }
    // the database the sweeps evolve
    let (from, label) = match (human, &ancestors) {
        (Some(h), _) => (
            h.database(),
            format!("{} ({})", h.id(), h.database().spec()),
        ),
        (None, Some(a)) => (a, format!("generation-0 ancestors of {}", general.label)),
        (None, None) => (database, database_label(general)),
    };
    for sweep in [
        &options.sweep,
        &options.polish_sweep,
        &options.redundancy_sweep,
    ]
    .into_iter()
    .flatten()
    {
        let operator = match sweep.operator_name() {
            "line" => String::new(),
            name => format!(" by the {name} operator,"),
        };
        let structure = format!(
            "{label} evolved{operator} {} generations per band",
            sweep.evolve.generations
        );
        points.extend(pareto::sweep_points(model, from, &structure, sweep)?);
        notes.push(format!(
            "Sweep ({} operator): {label} evolved at each band ({}; generation limit {}, \
             tolerance {}), then left one subject out.",
            sweep.operator_name(),
            sweep
                .bands_mm
                .iter()
                .map(|b| pareto::band_label(*b))
                .collect::<Vec<_>>()
                .join(", "),
            sweep.evolve.generations,
            sweep.evolve.tolerance
        ));
    }
    if let Some(sweep) = &options.hand_blend_sweep {
        let general_label = database_label(general);
        let structure = format!(
            "{general_label} evolved by the redundancy operator, {} generations per hand blend",
            sweep.evolve.generations
        );
        points.extend(pareto::sweep_points(model, database, &structure, sweep)?);
        notes.push(format!(
            "Sweep (redundancy operator, hand blend): {general_label} evolved at each share of \
             the hand toward its human ancestors ({}; band {}; generation limit {}, tolerance \
             {}), then left one subject out.",
            sweep
                .hand_blends
                .iter()
                .map(|s| format!("share {s}"))
                .collect::<Vec<_>>()
                .join(", "),
            pareto::band_label(sweep.bands_mm.first().copied().flatten()),
            sweep.evolve.generations,
            sweep.evolve.tolerance
        ));
    }
    for s in structures {
        if let Some(e) = s.snapshot.evolution() {
            points.extend(pareto::history_points(
                &database_label(s),
                &e.history,
                s.snapshot.database().len(),
            ));
        }
    }
    Ok(TradeOff {
        points,
        notes,
        other_person_mm,
    })
}

/// Builds the report and writes it into `out`: `costs.svg`, `trajectories_A.svg`,
/// `trajectories_B.svg`, `fingertip_paths.svg`, `workspace.svg`, `pareto.svg`, `answer.svg`,
/// `table.md`, `pareto.md`, `table.json`; [`ReportOptions::default`] (no peers, no sweep).
///
/// # Errors
/// A [`ReportError`] naming the structure, target or file that failed.
pub fn write_report(inputs: ReportInputs<'_>, out: &Path) -> Result<Report, ReportError> {
    write_report_with(inputs, &ReportOptions::default(), out)
}

/// [`write_report`] with the trade-off's peers, sweep and `optimize` point as `options` says.
///
/// # Errors
/// A [`ReportError`] naming the structure, target, evaluation or file that failed.
pub fn write_report_with(
    inputs: ReportInputs<'_>,
    options: &ReportOptions,
    out: &Path,
) -> Result<Report, ReportError> {
    std::fs::create_dir_all(out).map_err(|e| ReportError::Io {
        path: out.to_path_buf(),
        message: e.to_string(),
    })?;
    let mut structures = vec![
        Labelled {
            label: "general".into(),
            snapshot: inputs.general,
        },
        Labelled {
            label: "type 1".into(),
            snapshot: inputs.type1,
        },
        Labelled {
            label: "type 2".into(),
            snapshot: inputs.type2,
        },
    ];
    if let Some(h) = inputs.human {
        structures.push(Labelled {
            label: "human (gen 0)".into(),
            snapshot: h,
        });
    }
    if inputs.general.database().is_empty() {
        return Err(ReportError::Empty {
            structure: "general".into(),
        });
    }
    let (lo, hi) = inputs.general.database().condition_box();
    let targets = validation_targets(lo, hi, VALIDATION_GRID);
    let duration = mean_duration(inputs.general);
    let (target_a, target_b) = targets_a_b(lo, hi);
    let start = inputs.general.database().rest_posture();
    let with_loso = structure_table_with_loso(&structures, &targets, duration)?;
    let (rows, loso): (Vec<StructureRow>, Vec<Option<LosoReport>>) = with_loso.into_iter().unzip();
    let TradeOff {
        points: pareto,
        notes: pareto_notes,
        other_person_mm,
    } = comparison_pareto(&structures, &loso, inputs.human, options)?;
    let mut files = Vec::new();
    let mut write = |name: &str, text: String| -> Result<(), ReportError> {
        let path = out.join(name);
        crate::snapshot::write_atomic(&path, text.as_bytes()).map_err(|e| ReportError::Io {
            path: path.clone(),
            message: e.to_string(),
        })?;
        files.push(name.to_string());
        Ok(())
    };
    let evolved = &structures[..3];
    for plot in draw_plots(
        evolved,
        evolved,
        &targets,
        [target_a, target_b],
        duration,
        &start,
    )? {
        write(&format!("{}.svg", plot.name), plot.svg)?;
    }
    let plot = draw_pareto(
        "the structures of docs/RESULTS.md on the shipped reaches of people",
        &pareto,
        other_person_mm,
        &pareto_notes,
    )?;
    write(&format!("{}.svg", plot.name), plot.svg)?;
    let (answer, response) = representative_answer(inputs.general, "general")?;
    let plot = draw_answer("general", inputs.general, &answer, &response)?;
    write(&format!("{}.svg", plot.name), plot.svg)?;
    let mut report = Report {
        duration,
        rate_hz: REPORT_RATE_HZ,
        targets,
        target_a,
        target_b,
        rows,
        files: Vec::new(),
        pareto,
        pareto_notes,
        answer,
    };
    write("table.md", table_markdown(&report))?;
    write("pareto.md", pareto::pareto_markdown(&report.pareto))?;
    files.push("table.json".into());
    report.files = files;
    let json = serde_json::to_string_pretty(&report).map_err(|e| ReportError::Io {
        path: out.join("table.json"),
        message: e.to_string(),
    })?;
    let path = out.join("table.json");
    crate::snapshot::write_atomic(&path, json.as_bytes()).map_err(|e| ReportError::Io {
        path: path.clone(),
        message: e.to_string(),
    })?;
    Ok(report)
}
