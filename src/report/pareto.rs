//! The trade-off: torque cost against the hand's distance to people, one point per
//! method, and the curve of the hand band `max_path_deviation_mm`.
//!
//! Two different distances are at hand, so there are two kinds of points, drawn in separate panels:
//!
//! - **Leave one subject out** ([`ParetoKind::Loso`], [`ParetoKind::Sweep`]): the evaluation of
//!   [`crate::quality::leave_one_subject_out`] on a database's primitives under its structure. x is
//!   the mean over the held-out reaches of the chord-removed RMS fingertip distance (mm) between a
//!   method's motion and the held-out person's real reach ([`crate::quality::paths`], the measure of
//!   docs/RESULTS.md), y the mean torque cost ½∫‖τ‖²dt (N²·m²·s) of the method's motions, `n` the
//!   reaches. Methods: [`GENERATED`] (the database's answers), [`QUINTIC`] (minimum jerk between the
//!   same two postures), [`OPTIMIZE`] (`optimize: true`), [`REAL`] (the people's own reaches, x = 0),
//!   [`HUMAN_DATABASE`] (an evolved database's generation-0 ancestors), outside peers (the ProMP of
//!   `scripts/promp_peer.py`, read from a file) and the sweep: the human database evolved inside
//!   each band ([`sweep_points`]), one LOSO point per band.
//! - **The evolution's own record** ([`ParetoKind::History`]): x is the mean chord-removed RMS
//!   fingertip distance of each *primitive* to its *own* human ancestor (the history row's
//!   `mean_path_deviation_mm`), y the mean torque cost of the database's primitives, `n` the
//!   primitives. It is not a distance to other people; generation 0 is (0, the people's mean cost).
//!
//! Cost (release, 2 cores): a LOSO evaluation is a fraction of a second, one with `optimize: true`
//! is one Gauss–Newton solve per reach; the sweep is one evolution per band (seconds each), which is
//! why the service leaves it to the CLI (`evomotion report`).

use std::sync::atomic::AtomicBool;

use serde::Serialize;

use super::ReportError;
use crate::database::{Database, Origin, Primitive, torque_cost};
use crate::evolve::{
    EvolveOperator, EvolveOptions, POLISH_BAND_MM, PolishSettings, REDUNDANCY_BAND_MM,
    evolve_database, torque_scale,
};
use crate::motion::Trajectory;
use crate::quality::{
    LosoOptions, LosoReport, LosoSummary, leave_one_subject_out_with, with_structure,
};
use crate::robot::RobotModel;
use crate::snapshot::{GenerationRow, Snapshot};

/// Method of a database's own answers.
pub const GENERATED: &str = "generated";
/// Method of the minimum-jerk (quintic) joint motion between the generated motion's two postures.
pub const QUINTIC: &str = "quintic";
/// Method of the answers with `optimize: true`.
pub const OPTIMIZE: &str = "optimize";
/// Method of the people's own (retargeted) reaches.
pub const REAL: &str = "real reaches";
/// Method of the generation-0 ancestors of an evolved database.
pub const HUMAN_DATABASE: &str = "human database";

/// Bands of the sweep, mm (`None`: no band, the paper's operator).
pub const SWEEP_BANDS_MM: [Option<f64>; 5] = [Some(5.0), Some(10.0), Some(20.0), Some(40.0), None];

/// What a point's distance is (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ParetoKind {
    /// Leave one subject out: a method's motions against the held-out people's real reaches.
    Loso,
    /// The same, of the human database evolved inside one band (the sweep curve).
    Sweep,
    /// A database per generation: its primitives against their own human ancestors.
    History,
}

/// One point of the trade-off.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ParetoPoint {
    /// What made the motions: [`GENERATED`], [`QUINTIC`], [`OPTIMIZE`], [`REAL`],
    /// [`HUMAN_DATABASE`], a peer's name, `band 10 mm` / `no band` (sweep), `generation 3`
    /// (history).
    pub method: String,
    /// The database it is of (a snapshot id or a report label, with its structure).
    pub structure: String,
    /// What `distance_mm` measures.
    pub kind: ParetoKind,
    /// Mean fingertip path distance, chord-removed RMS, mm (to the held-out people's real reaches
    /// for `loso` and `sweep`, to each primitive's own human ancestor for `history`).
    pub distance_mm: f64,
    /// Mean torque cost ½∫‖τ‖²dt, N²·m²·s (of the motions, or of the database's primitives for
    /// `history`).
    pub torque_cost: f64,
    /// Reaches (or primitives, for `history`) the means are over.
    pub n: usize,
    /// The band the database was evolved in, mm (sweep and its history points; absent: no band).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub band_mm: Option<f64>,
    /// The generation (history points).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub generation: Option<u32>,
    /// The genetic operator of a sweep's evolutions, `line` or `polish` (sweep points, their
    /// history points and the method points of a sweep's band).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub operator: Option<String>,
    /// The hand blend of a redundancy evolution of the line-evolved database (the hand-blend
    /// sweep's points, their history points and its method points; absent otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hand_blend: Option<f64>,
    /// Anything the numbers need to be read right (e.g. how many answers the optimiser changed).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

/// The mean over all reaches of a LOSO report (subject `all`).
pub fn overall(report: &LosoReport) -> Option<&LosoSummary> {
    report.summaries.iter().find(|s| s.subject == "all")
}

fn loso_point(
    method: &str,
    structure: &str,
    distance_m: f64,
    torque: f64,
    n: usize,
) -> ParetoPoint {
    ParetoPoint {
        method: method.to_owned(),
        structure: structure.to_owned(),
        kind: ParetoKind::Loso,
        distance_mm: 1e3 * distance_m,
        torque_cost: torque,
        n,
        band_mm: None,
        generation: None,
        operator: None,
        hand_blend: None,
        note: None,
    }
}

/// The points of one LOSO evaluation of the database `structure`: its [`GENERATED`] answers and each
/// peer's; with `baselines`, also the [`QUINTIC`] and the [`REAL`] reaches. Empty when the report
/// has no reaches.
pub fn loso_points(structure: &str, report: &LosoReport, baselines: bool) -> Vec<ParetoPoint> {
    let Some(s) = overall(report) else {
        return Vec::new();
    };
    let mut out = vec![loso_point(
        GENERATED,
        structure,
        s.chord_generated,
        s.torque_generated,
        s.cases,
    )];
    if baselines {
        out.push(loso_point(
            QUINTIC,
            structure,
            s.chord_min_jerk,
            s.torque_min_jerk,
            s.cases,
        ));
        out.push(loso_point(REAL, structure, 0.0, s.torque_real, s.cases));
    }
    for (name, p) in &s.peers {
        let mut point = loso_point(name, structure, p.chord, p.torque, s.cases);
        point.note = report
            .peers
            .get(name)
            .filter(|m| !m.is_empty())
            .map(|m| format!("outside peer: {m}"));
        out.push(point);
    }
    out
}

/// The [`OPTIMIZE`] point of a LOSO evaluation run with [`LosoOptions::optimize`], noting how many
/// answers are the optimiser's (the others are the synthesis, kept because the optimiser's motion
/// was infeasible, costlier or rougher, as `/generate` does).
pub fn optimize_point(structure: &str, report: &LosoReport) -> Option<ParetoPoint> {
    let s = overall(report)?;
    let optimized = report
        .cases
        .iter()
        .filter(|c| c.optimized == Some(true))
        .count();
    let mut point = loso_point(
        OPTIMIZE,
        structure,
        s.chord_generated,
        s.torque_generated,
        s.cases,
    );
    point.note = Some(format!(
        "{optimized} of {} answers are the optimiser's; the others kept the synthesis",
        s.cases
    ));
    Some(point)
}

/// One [`ParetoKind::History`] point per history row that records its path deviation (format
/// version 2), for a database of `primitives` primitives.
pub fn history_points(
    structure: &str,
    history: &[GenerationRow],
    primitives: usize,
) -> Vec<ParetoPoint> {
    history
        .iter()
        .filter_map(|row| {
            Some(ParetoPoint {
                method: format!("generation {}", row.generation),
                structure: structure.to_owned(),
                kind: ParetoKind::History,
                distance_mm: row.mean_path_deviation_mm?,
                torque_cost: row.mean_cost,
                n: primitives,
                band_mm: None,
                generation: Some(row.generation),
                operator: None,
                hand_blend: None,
                note: None,
            })
        })
        .collect()
}

/// Whether any primitive of `database` has evolved (keeps a human ancestor).
pub fn is_evolved(database: &Database) -> bool {
    database.primitives().iter().any(|p| p.human().is_some())
}

/// The generation-0 database of `database`, same structure: every evolved primitive replaced by its
/// kept human ancestor (a human primitive whose source is its id, so its subject is unchanged; cost
/// recomputed), every other primitive as it is.
///
/// # Errors
/// [`ReportError::Evaluate`] if a cost or the database cannot be computed.
pub fn human_ancestors(model: &RobotModel, database: &Database) -> Result<Database, ReportError> {
    let failed = |message: String| ReportError::Evaluate {
        what: "the human ancestors of the database".into(),
        message,
    };
    let mut data = model.make_data();
    let mut primitives = Vec::with_capacity(database.len());
    for p in database.primitives() {
        let Some(human) = p.human() else {
            primitives.push(p.clone());
            continue;
        };
        let trajectory = Trajectory::new(p.trajectory().duration(), human.clone())
            .map_err(|e| failed(e.to_string()))?;
        let cost = torque_cost(model, &mut data, &trajectory).map_err(|e| failed(e.to_string()))?;
        let source = Origin::Human {
            source: p.id().to_owned(),
        };
        primitives.push(
            Primitive::new(p.id(), p.condition(), trajectory, source, cost)
                .map_err(|e| failed(e.to_string()))?,
        );
    }
    Database::new(primitives, *database.spec()).map_err(|e| failed(e.to_string()))
}

/// Leave one subject out on `database` under its own structure, answered as `options` says; `None`
/// when the evaluation cannot run (fewer than two subjects, primitives without one), as the
/// structure table's LOSO column is then absent.
pub fn loso(model: &RobotModel, database: &Database, options: LosoOptions) -> Option<LosoReport> {
    let spec = *database.spec();
    leave_one_subject_out_with(
        model,
        database,
        &spec.to_string(),
        with_structure(spec),
        options,
    )
    .ok()
}

/// Bands of the polish operator's sweep, mm ([`SweepOptions::polish`]).
pub const POLISH_SWEEP_BANDS_MM: [Option<f64>; 6] = [
    Some(1.0),
    Some(2.0),
    Some(POLISH_BAND_MM),
    Some(5.0),
    Some(10.0),
    Some(20.0),
];

/// Bands of the redundancy evolution's sweep, mm ([`SweepOptions::redundancy`]).
pub const REDUNDANCY_SWEEP_BANDS_MM: [Option<f64>; 4] =
    [Some(0.5), Some(REDUNDANCY_BAND_MM), Some(2.0), Some(5.0)];

/// Shares of the hand-blend sweep ([`SweepOptions::hand_blend`]): from the people's hand (0) to
/// the line evolution's (1), with the shipped `hand_blend.json`'s 0.6.
pub const HAND_BLEND_SWEEP: [f64; 5] = [0.0, 0.3, 0.6, 0.8, 1.0];

/// The share of the hand-blend sweep whose database is also on the trade-off with its method
/// points (`hand_blend.json`'s).
pub const HAND_BLEND_METHOD_SHARE: f64 = 0.6;

/// Settings of the band sweep ([`sweep_points`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SweepOptions {
    /// The bands, mm (`None`: no band).
    pub bands_mm: Vec<Option<f64>>,
    /// Every other setting of the evolutions (its `max_path_deviation_mm` is replaced per band;
    /// its `operator` is the sweep's).
    pub evolve: EvolveOptions,
    /// A band of `bands_mm` whose evolution is also a database of its own on the trade-off: its
    /// [`GENERATED`] and [`OPTIMIZE`] points (kind [`ParetoKind::Loso`]) beside the curve, as for
    /// an operator's default band. `None`: the curve alone.
    pub method_points_at_mm: Option<f64>,
    /// Shares of a hand-blend sweep ([`crate::evolve::PolishSettings::hand_blend`]): when not
    /// empty the sweep evolves its source once per share, in the first band of `bands_mm`, and
    /// `method_points_at_mm` is not used.
    pub hand_blends: Vec<f64>,
    /// With `hand_blends`: the share whose evolution is also a database of its own on the
    /// trade-off (its method points).
    pub method_points_at_blend: Option<f64>,
}

impl SweepOptions {
    /// [`SWEEP_BANDS_MM`], with the generation limit and tolerance of `snapshot`'s evolution when it
    /// records them (else [`EvolveOptions::default`]'s), on every core.
    pub fn like(snapshot: &Snapshot) -> Self {
        let mut evolve = EvolveOptions::default();
        if let Some(params) = snapshot.evolution().map(|e| &e.params) {
            if let Some(g) = params["generations"].as_u64() {
                evolve.generations = u32::try_from(g).unwrap_or(evolve.generations);
            }
            if let Some(t) = params["tolerance"].as_f64() {
                evolve.tolerance = t;
            }
        }
        Self {
            bands_mm: SWEEP_BANDS_MM.to_vec(),
            evolve,
            method_points_at_mm: None,
            hand_blends: Vec::new(),
            method_points_at_blend: None,
        }
    }

    /// The same sweep with the polish operator ([`EvolveOperator::Polish`], its defaults) over
    /// [`POLISH_SWEEP_BANDS_MM`], its default band [`POLISH_BAND_MM`] with method points.
    pub fn polish(snapshot: &Snapshot) -> Self {
        let line = Self::like(snapshot);
        Self {
            bands_mm: POLISH_SWEEP_BANDS_MM.to_vec(),
            evolve: EvolveOptions {
                operator: EvolveOperator::Polish(PolishSettings::default()),
                ..line.evolve
            },
            method_points_at_mm: Some(POLISH_BAND_MM),
            ..line
        }
    }

    /// The same sweep with the redundancy evolution (`evolve --operator redundancy`:
    /// [`PolishSettings::redundancy`] at the robot's torque scale, its answers following the
    /// ancestors' hand) over [`REDUNDANCY_SWEEP_BANDS_MM`], its default band
    /// [`REDUNDANCY_BAND_MM`] with method points.
    ///
    /// # Errors
    /// [`ReportError::Evaluate`] when the robot's torque scale cannot be computed.
    pub fn redundancy(snapshot: &Snapshot) -> Result<Self, ReportError> {
        let line = Self::like(snapshot);
        let scale = torque_scale(snapshot.model(), snapshot.database()).map_err(|e| {
            ReportError::Evaluate {
                what: "the robot's torque scale".to_owned(),
                message: crate::telemetry::error_chain(&e),
            }
        })?;
        Ok(Self {
            bands_mm: REDUNDANCY_SWEEP_BANDS_MM.to_vec(),
            evolve: EvolveOptions {
                operator: EvolveOperator::Polish(PolishSettings::redundancy(scale)),
                ..line.evolve
            },
            method_points_at_mm: Some(REDUNDANCY_BAND_MM),
            ..line
        })
    }

    /// The redundancy evolution of a line-evolved database at each share of
    /// [`HAND_BLEND_SWEEP`] (`evolve --operator redundancy --hand-blend S`, its default band),
    /// [`HAND_BLEND_METHOD_SHARE`] with method points.
    ///
    /// # Errors
    /// As [`SweepOptions::redundancy`].
    pub fn hand_blend(snapshot: &Snapshot) -> Result<Self, ReportError> {
        Ok(Self {
            bands_mm: vec![Some(REDUNDANCY_BAND_MM)],
            method_points_at_mm: None,
            hand_blends: HAND_BLEND_SWEEP.to_vec(),
            method_points_at_blend: Some(HAND_BLEND_METHOD_SHARE),
            ..Self::redundancy(snapshot)?
        })
    }

    /// The operator's name in labels: `line`, `polish` or `redundancy`.
    pub fn operator_name(&self) -> &'static str {
        match &self.evolve.operator {
            EvolveOperator::Line => "line",
            EvolveOperator::Polish(s) if s.hand_from_ancestor => "redundancy",
            EvolveOperator::Polish(_) => "polish",
        }
    }
}

/// The name of a band: `band 10 mm` or `no band`.
pub fn band_label(band_mm: Option<f64>) -> String {
    match band_mm {
        Some(b) => format!("band {b} mm"),
        None => "no band".to_owned(),
    }
}

/// The name of a sweep's step: `share 0.6` for a hand blend, else its band ([`band_label`]).
pub fn step_label(band_mm: Option<f64>, hand_blend: Option<f64>) -> String {
    match hand_blend {
        Some(share) => format!("share {share}"),
        None => band_label(band_mm),
    }
}

/// The sweep: `human` (a generation-0 database) evolved inside each band of `options`, then left one
/// subject out under its structure. Per band, a [`ParetoKind::Sweep`] point (its LOSO answers) and a
/// [`ParetoKind::History`] point (its last generation's own record), both with `band_mm` and named
/// `structure`; at [`SweepOptions::method_points_at_mm`] also that evolution's [`GENERATED`] and
/// [`OPTIMIZE`] points, named `structure` at that band.
///
/// # Errors
/// [`ReportError::Evaluate`] naming the band whose evolution failed.
pub fn sweep_points(
    model: &RobotModel,
    human: &Database,
    structure: &str,
    options: &SweepOptions,
) -> Result<Vec<ParetoPoint>, ReportError> {
    let never = AtomicBool::new(false);
    let mut out = Vec::with_capacity(2 * options.bands_mm.len());
    let operator = Some(options.operator_name().to_owned());
    let steps: Vec<(Option<f64>, Option<f64>)> = if options.hand_blends.is_empty() {
        options.bands_mm.iter().map(|&b| (b, None)).collect()
    } else {
        let band = options.bands_mm.first().copied().flatten();
        options
            .hand_blends
            .iter()
            .map(|&s| (band, Some(s)))
            .collect()
    };
    for (band, share) in steps {
        let label = step_label(band, share);
        let evolve = EvolveOptions {
            max_path_deviation_mm: band,
            band_follows_robot: false,
            operator: options
                .evolve
                .operator
                .clone()
                .with_hand_blend(share)
                .map_err(|e| ReportError::Evaluate {
                    what: format!("the sweep's evolution at {label}"),
                    message: crate::telemetry::error_chain(&e),
                })?,
            ..options.evolve.clone()
        };
        let run = evolve_database(model, human, &evolve, &|_| {}, &never).map_err(|e| {
            ReportError::Evaluate {
                what: format!("the sweep's evolution at {label}"),
                message: crate::telemetry::error_chain(&e),
            }
        })?;
        let method_step = match share {
            Some(s) => options.method_points_at_blend == Some(s),
            None => band.is_some() && band == options.method_points_at_mm,
        };
        let last = run.history.last().cloned();
        if let Some(report) = loso(model, &run.database, LosoOptions::default())
            && let Some(s) = overall(&report)
        {
            let mut point = loso_point(
                &label,
                structure,
                s.chord_generated,
                s.torque_generated,
                s.cases,
            );
            point.kind = ParetoKind::Sweep;
            point.band_mm = band;
            point.hand_blend = share;
            point.operator = operator.clone();
            point.generation = last.as_ref().map(|r| r.generation);
            out.push(point);
            if method_step {
                let database = format!("{structure}, {label}");
                let mut generated = loso_point(
                    GENERATED,
                    &database,
                    s.chord_generated,
                    s.torque_generated,
                    s.cases,
                );
                generated.band_mm = band;
                generated.hand_blend = share;
                generated.operator = operator.clone();
                out.push(generated);
                let optimized = loso(
                    model,
                    &run.database,
                    LosoOptions {
                        optimize: true,
                        ..LosoOptions::default()
                    },
                );
                if let Some(mut point) = optimized.and_then(|r| optimize_point(&database, &r)) {
                    point.band_mm = band;
                    point.hand_blend = share;
                    point.operator = operator.clone();
                    out.push(point);
                }
            }
        }
        if let Some(mut point) =
            last.and_then(|row| history_points(structure, &[row], run.database.len()).pop())
        {
            point.method = label;
            point.band_mm = band;
            point.hand_blend = share;
            point.operator = operator.clone();
            out.push(point);
        }
    }
    Ok(out)
}

/// The points as a Markdown table: the LOSO and sweep points (with the torque as a multiple of the
/// quintic's, when there is a quintic point), then the history points.
pub fn pareto_markdown(points: &[ParetoPoint]) -> String {
    let quintic = points
        .iter()
        .find(|p| p.kind == ParetoKind::Loso && p.method == QUINTIC)
        .map(|p| p.torque_cost);
    let mut out = String::from(
        "| method | database | fingertip path distance to the held-out person's real reach, \
         chord-removed RMS (mm) | torque cost ½∫‖τ‖²dt (N²m²s) | × quintic torque | reaches | note |\n\
         |---|---|---:|---:|---:|---:|---|\n",
    );
    for p in points.iter().filter(|p| p.kind != ParetoKind::History) {
        let ratio = quintic.map_or_else(String::new, |q| format!("{:.2}", p.torque_cost / q));
        out.push_str(&format!(
            "| {} | {} | {:.1} | {:.2} | {ratio} | {} | {} |\n",
            p.method,
            p.structure,
            p.distance_mm,
            p.torque_cost,
            p.n,
            p.note.as_deref().unwrap_or("")
        ));
    }
    if points.iter().any(|p| p.kind == ParetoKind::History) {
        out.push_str(
            "\n| database | generation | mean fingertip path deviation of a primitive from its own \
             human ancestor, chord-removed RMS (mm) | mean torque cost of the primitives (N²m²s) | \
             primitives |\n|---|---|---:|---:|---:|\n",
        );
        for p in points.iter().filter(|p| p.kind == ParetoKind::History) {
            let database = match (p.band_mm, p.method.starts_with("generation")) {
                (_, true) => p.structure.clone(),
                (band, false) => format!("{} ({})", p.structure, step_label(band, p.hand_blend)),
            };
            out.push_str(&format!(
                "| {database} | {} | {:.2} | {:.3} | {} |\n",
                p.generation.map_or_else(String::new, |g| g.to_string()),
                p.distance_mm,
                p.torque_cost,
                p.n
            ));
        }
    }
    out
}
