//! The evolutionary process (paper Fig. 1): generations of offspring, survivor selection, history.
//!
//! Generation g (≥ 1) makes one offspring per parent with the genetic operator
//! ([`offspring`]), computed from generation g − 1 only, so the result does not depend on the
//! order or the thread count. Survivor selection keeps the offspring iff it is feasible and strictly
//! cheaper than its parent. The database fitness is the total torque cost; each generation adds a
//! history row with the total and mean cost, the number of survivors and the human drift (RMS joint
//! distance, rad, of every sample to the human original). The loop stops after
//! [`EvolveOptions::generations`] generations or when the relative improvement of the total falls
//! below [`EvolveOptions::tolerance`].
//!
//! Parallelism: each generation's offspring run on a dedicated rayon pool of
//! [`EvolveOptions::threads`] threads; every worker owns its `RobotData`, results are collected in
//! parent order, so the outcome is bit for bit the same for any thread count.
//!
//! Cancellation: the flag is polled before each offspring. A cancelled run returns
//! `Ok(EvolveOutcome { cancelled: true, .. })` holding the last *completed* generation (the partial
//! one is discarded), so a cancelled job still has a consistent, valid database.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use super::EvolveError;
use super::answers::{
    AnswerContext, Coherence, EvolveOperator, PolishSettings, blend_toward_ancestors,
    human_database, polished_offspring,
};
use super::operator::{HandAnchor, LocalOptimum, OPERATOR_COMPONENTS, correct_on_lines};
use crate::correct::{
    ACCELERATION_PENALTY, BandSearch, CORRECTION_FUNCTIONS, CorrectionSettings, OptimizerOptions,
    Smoothing, correct_in_band,
};
use crate::database::{Database, Origin, Primitive, StructureSpec, torque_cost};
use crate::motion::{
    DERIVATIVE_AGREEMENT, ROUGHNESS_BOUND, Trajectory, derivative_disagreement, fit_motion_basis,
    roughness,
};
use crate::robot::fingertip::{chord_removed_rms, fingertip_path};
use crate::robot::{RobotData, RobotModel};
use crate::snapshot::{EvolutionRecord, GenerationRow, Snapshot};

/// Most generations one run may ask for (a service may allow fewer: `--max-generations`).
pub const MAX_GENERATIONS: u32 = 1000;

/// The generations one run asks for, checked: 1 to `max` (itself at most [`MAX_GENERATIONS`]),
/// where `limit` names what sets a lower `max` (a service's `--max-generations`). The one check of
/// `evomotion evolve --generations` and of `POST /evolve`'s `generations`.
///
/// # Errors
/// [`EvolveError::Generations`] outside that range.
pub fn check_generations(
    generations: i64,
    max: u32,
    limit: Option<&'static str>,
) -> Result<u32, EvolveError> {
    let max = max.min(MAX_GENERATIONS);
    match u32::try_from(generations) {
        Ok(g) if (1..=max).contains(&g) => Ok(g),
        _ => Err(EvolveError::Generations {
            got: generations,
            max,
            limit,
        }),
    }
}

/// Settings of an evolution run.
#[derive(Debug, Clone, PartialEq)]
pub struct EvolveOptions {
    /// Generation limit (the paper evolves 6). Default 6.
    pub generations: u32,
    /// Stop when `(total_{g−1} − total_g) / total_{g−1}` falls below this. Default 1e-4.
    pub tolerance: f64,
    /// Worker threads; 0 = all cores. Default 0.
    pub threads: usize,
    /// Recorded in the snapshot's evolution parameters. The operator draws no random numbers (it is
    /// a deterministic local optimisation), so the seed does not change the result.
    pub seed: u64,
    /// Restructure the database before evolving (`None` keeps the input's structure).
    pub structure: Option<StructureSpec>,
    /// Settings of the local optimiser.
    pub optimizer: OptimizerOptions,
    /// Lower the workers' OS scheduling priority (for a service that must keep answering).
    pub low_priority: bool,
    /// Id of the evolved snapshot; `None` derives one from its content (`snap-` + hash digits).
    pub id: Option<String>,
    /// The human anchor: an offspring survives only if its fingertip path stays within this
    /// chord-removed RMS distance of its human ancestor's, mm (see [`offspring`]). `None`: the
    /// paper's operator, torque alone. Default [`DEFAULT_MAX_PATH_DEVIATION_MM`].
    pub max_path_deviation_mm: Option<f64>,
    /// The genetic operator. Default [`EvolveOperator::Line`] ([`offspring`]).
    pub operator: EvolveOperator,
    /// `max_path_deviation_mm` is the default robot's band, times the input database's length
    /// scale ([`Database::length_scale`]: 1 on the default robot, 2 on the Panda, the UR5 and
    /// the iiwa, 0.5 on iCub), so that the band is the same share of the people's reaching space
    /// on every robot. Default true; false takes the band in mm as given (the CLI's and the
    /// service's explicit `max_path_deviation_mm`). See [`EvolveOptions::for_database`].
    pub band_follows_robot: bool,
}

/// Default [`EvolveOptions::max_path_deviation_mm`], mm: the band inside which an evolved
/// primitive's hand stays around its human ancestor's (docs/RESULTS.md, "The genetic operator in
/// the hand band", shows the sweep that chose it: the largest band tried whose answers stay within
/// 1.05× of the ProMP on the human database on both splits). On another robot the default band
/// is this times its database's length scale ([`EvolveOptions::band_follows_robot`]): the same
/// share of the people's reaching space. Measured (six generations, `--threads 2`, each robot's
/// `demos import --robot robots/NAME.toml --structure general:9`), against the absolute 20 mm:
/// Panda 40 mm 10.64 % (6.70 %), UR5 40 mm 10.79 % (8.31 %), iiwa 40 mm 8.13 % (5.12 %), Talos
/// 20 mm 12.09 %, iCub 10 mm 10.11 % with the in-step search (11.30 % at 20 mm); the condition
/// box's ratio unrounded (Panda 33 mm, UR5 39.4, iiwa 38.6, iCub 11.2) saved 9.96, 10.54, 7.63 and
/// 9.90 % (docs/RESULTS.md). With the acceleration weight relative to the robot and the search
/// aiming at 0.98 of the band ([`evolution_correction`]): Panda 11.89 %, UR5 10.93 %, iiwa
/// 10.01 %, Talos 13.23 %, iCub 10.74 %.
pub const DEFAULT_MAX_PATH_DEVIATION_MM: f64 = 20.0;

/// The largest acceleration roughness an offspring in a hand band may have to survive: 0.9 ×
/// [`ROUGHNESS_BOUND`], the check every human primitive of the default robot passes, so that
/// motions synthesised from several evolved neighbours stay within the bound too (with the bound
/// itself, one of the 36 leave-one-subject-out answers on the evolved default measured 0.200).
/// The primitive's human ancestor's own roughness when that is larger ([`evolved_bounds`]).
pub const EVOLVED_ROUGHNESS_BOUND: f64 = 0.9 * ROUGHNESS_BOUND;

/// The smoothness bounds an offspring of a primitive whose human ancestor measures `roughness`
/// and `(velocity, acceleration)` disagreements with central differences must meet: the larger of
/// the evolved bound ([`EVOLVED_ROUGHNESS_BOUND`], [`EVOLVED_DERIVATIVE_AGREEMENT`]: 0.9 × the
/// product's) and the ancestor's own figure, each on its own. So the evolved bounds for every
/// ancestor within them (all of the default robot's: at most 0.145 and 2.4 %), and for a
/// retargeted reach beyond them "no worse than its ancestor". Why: the retargeted reaches of the
/// public robots disagree with central differences by up to 8.9 % (UR5), 7.3 % (iiwa), 16 %
/// (Panda), 24 % (iCub), 32 % (Talos) in their accelerations, so with the absolute bound alone one
/// third to two thirds of their offspring were refused whatever their torque (docs/RESULTS.md;
/// 0.9 × the ancestor's, tried, saved less on every public robot: Panda 3.8 against 5.0 %).
#[must_use]
pub fn evolved_bounds(roughness: f64, velocity: f64, acceleration: f64) -> (f64, f64, f64) {
    (
        EVOLVED_ROUGHNESS_BOUND.max(roughness),
        EVOLVED_DERIVATIVE_AGREEMENT.0.max(velocity),
        EVOLVED_DERIVATIVE_AGREEMENT.1.max(acceleration),
    )
}

/// How much rougher than its human ancestor (at the same duration) an offspring in a hand band
/// may be to survive. Synthesis plays the neighbours' shapes at the answer's duration, so a shape
/// that is smooth only because its own reach is long is rough in a shorter answer: with the
/// absolute bound alone, one of the 36 leave-one-subject-out answers on the evolved default
/// measured 0.233. Of 1.2, 1.5, 1.6, 1.7, 1.75, 1.85 and 2 (docs/RESULTS.md), 1.7 is the one whose
/// answers all stay within the bound with the most torque saved (1.5 and less keep too few
/// offspring: the evolved default then saves 12 % instead of 16 %).
pub const ROUGHNESS_GROWTH: f64 = 1.7;

/// The largest disagreements with central differences an offspring in a hand band may have to
/// survive ([`derivative_disagreement`]: velocities, accelerations, as fractions of their peak at
/// 100 and 500 Hz): 0.9 × [`DERIVATIVE_AGREEMENT`], the bound of every shipped primitive. A
/// corrected motion is smooth, but on a short reach its accelerations can turn fast enough for
/// the 100 Hz central differences to miss them by more (one offspring of the default database
/// measured 3.4 %).
pub const EVOLVED_DERIVATIVE_AGREEMENT: (f64, f64) =
    (0.9 * DERIVATIVE_AGREEMENT.0, 0.9 * DERIVATIVE_AGREEMENT.1);

/// Weights of the hand penalty ([`HandAnchor::weight`], N·m per metre) tried in turn by
/// [`offspring`] on the default robot: the first whose optimum lies inside the band is kept, so
/// each offspring saves as much torque as the band allows with the weakest pull toward its
/// ancestor's hand. Times √[`torque_scale`] (relative to the torque, as the correction's ladder).
pub const ANCHOR_WEIGHTS: [f64; 5] = [25.0, 100.0, 400.0, 1600.0, 6400.0];

/// The mean torque cost `½∫‖τ‖²dt` of the shipped human database's 36 reaches on the default
/// robot, N²·m²·s: the cost the absolute weights of the evolution were tuned against
/// ([`torque_scale`] is a robot's mean over this).
pub const DEFAULT_ROBOT_REACH_COST: f64 = 10.595615020584919;

/// The torque scale of `database`'s robot: the mean torque cost of its primitives' human
/// ancestors (the primitive itself when it has none, as at generation 0) over
/// [`DEFAULT_ROBOT_REACH_COST`], so exactly 1 on the default robot's human database and on every
/// database evolved from it (Panda 50.9, UR5 114, iiwa 59, Talos 7.4, iCub 0.54). The torque
/// weights of the evolution ([`ANCHOR_WEIGHTS`], the correction's ladder and limit weight) are
/// scaled by its square root. Computed from the primitives in order, so deterministic.
///
/// # Errors
/// A robot error from the dynamics ([`Database::reach_cost`]).
pub fn torque_scale(model: &RobotModel, database: &Database) -> Result<f64, EvolveError> {
    Ok(database.reach_cost(model)? / DEFAULT_ROBOT_REACH_COST)
}

/// The torque scale ([`torque_scale`]) from which the evolution's correction finds its hand weight
/// inside each Gauss–Newton step ([`BandSearch::InStep`]: one solve that ends on the band's edge)
/// instead of the weight ladder ([`BandSearch::Ladder`]), [`evolution_correction`]. Below it (the
/// default robot, c = 1; iCub, 0.54) the ladder is cheap, 6.7 and 12.7 Gauss–Newton iterations per
/// first-generation offspring, and the default robot's shipped snapshots and every comparison
/// measured on them are the ladder's. From it on (Talos 7.4, Panda 50.9, iiwa 59, UR5 114) the
/// ladder took 27 to 53 iterations per offspring, its solves often to the 40-iteration limit, and
/// its factor-2 steps ended a median 9.8–13.3 mm into the 20 mm band (the next weaker weight ends
/// outside); the in-step search ends on [`crate::correct::EDGE_TARGET`] of the band in one solve
/// of 15 to 27 iterations per offspring. Six generations saved 6.7 % instead of 5.0 % on the
/// Panda, 8.3 % instead of 7.4 % on the UR5, 5.1 % instead of 4.0 % on the iiwa, 12.1 % instead
/// of 11.8 % on Talos, in 0.37–0.42× the CPU time (docs/RESULTS.md, "Defaults relative to the
/// robot"). On a robot smaller than the default ([`Database::length_scale`] below 1: iCub, 0.5)
/// the band is narrower too, and the ladder's steps leave more of it unused: iCub's six
/// generations in its 10 mm band saved 9.14 % with the ladder and 10.11 % with the in-step search,
/// so there the correction searches in each step whatever the torque scale.
pub const EDGE_SEARCH_TORQUE_SCALE: f64 = 2.0;

/// The settings of the genetic operator's second step ([`correct_in_band`] in [`offspring`]) on a
/// robot of `torque_scale` ([`torque_scale`]) and `length_scale` ([`Database::length_scale`]):
/// [`CorrectionSettings::EVOLUTION`] with the hand and limit weights times `√torque_scale` and the
/// acceleration weight β divided by it, searching the hand weight in each step (on
/// [`crate::correct::EVOLUTION_EDGE_TARGET`] of the band) from [`EDGE_SEARCH_TORQUE_SCALE`] on or
/// on a robot smaller than the default (`length_scale` < 1). So exactly
/// [`CorrectionSettings::EVOLUTION`] on the default robot. The in-step search's band is the plain
/// RMS hand distance when the start's ends are the anchor's; an offspring's ends are its
/// parent's, which are its human ancestor's.
///
/// Why β/√c: the smoothing term keeps an offspring's accelerations smooth enough for its checks
/// (roughness and derivative agreement, [`offspring`]), and on a heavy arm the absolute β held
/// its corrections back more than those checks need: with β × c^p, six generations saved (iiwa,
/// Panda, UR5, Talos, iCub; the search aiming at 0.95 of the band) p = 1: 4.7, 4.6, 6.1, 5.1,
/// 12.2 %; p = ½: 6.7, 8.3, 8.5, 10.0, 11.1 %; p = 0 (absolute): 8.1, 10.6, 10.8, 12.1, 10.1 %;
/// p = −¼: 9.1, 10.6, 11.5, 12.8, 9.4 %; p = −½: 9.8, 10.6, 10.5, 12.4, 10.7 %; aiming at 0.98,
/// p = −½: 10.0, 11.9, 10.9, 13.2, 10.7 % (p = −¾: iiwa 9.7 %, p = −1: 9.1 %). Half of the iiwa's
/// first-generation offspring refused for their accelerations' disagreement with central
/// differences with the absolute β were not with β/√c (docs/RESULTS.md, "History of the figures
/// above").
#[must_use]
pub fn evolution_correction(torque_scale: f64, length_scale: f64) -> CorrectionSettings {
    let mut settings = CorrectionSettings::EVOLUTION.with_torque_scale(torque_scale);
    if torque_scale.is_finite() && torque_scale > 0.0 {
        settings.smoothing = Smoothing::Acceleration(ACCELERATION_PENALTY / torque_scale.sqrt());
    }
    if torque_scale >= EDGE_SEARCH_TORQUE_SCALE || length_scale < 1.0 {
        CorrectionSettings {
            search: BandSearch::InStep,
            ..settings
        }
    } else {
        settings
    }
}

impl Default for EvolveOptions {
    fn default() -> Self {
        Self {
            generations: 6,
            tolerance: 1e-4,
            threads: 0,
            seed: 0,
            structure: None,
            optimizer: OptimizerOptions::default(),
            low_priority: false,
            id: None,
            max_path_deviation_mm: Some(DEFAULT_MAX_PATH_DEVIATION_MM),
            operator: EvolveOperator::Line,
            band_follows_robot: true,
        }
    }
}

impl EvolveOptions {
    /// These options with the band in mm for `database` (the input, before a restructure): with
    /// [`EvolveOptions::band_follows_robot`], `max_path_deviation_mm` times
    /// [`Database::length_scale`], and the flag then false, so that applying it again changes
    /// nothing. Exactly these options on every database of the default robot (scale 1).
    #[must_use]
    pub fn for_database(&self, database: &Database) -> EvolveOptions {
        let mut options = self.clone();
        if options.band_follows_robot {
            let scale = database.length_scale();
            options.max_path_deviation_mm = options.max_path_deviation_mm.map(|b| b * scale);
            options.band_follows_robot = false;
        }
        options
    }

    /// The run's parameters as recorded in the snapshot's evolution record.
    #[must_use]
    pub fn params_json(&self) -> serde_json::Value {
        let mut params = serde_json::json!({
            "generations": self.generations,
            "tolerance": self.tolerance,
            "seed": self.seed,
            "structure": self.structure.map(|s| s.to_string()),
            "operator_components": OPERATOR_COMPONENTS,
            "correction_functions": self.max_path_deviation_mm.map(|_| CORRECTION_FUNCTIONS),
            "optimizer": self.optimizer,
            "max_path_deviation_mm": self.max_path_deviation_mm,
        });
        // the default operator's records stay as they were
        if let (Some(operator), Some(map)) = (self.operator.params_json(), params.as_object_mut()) {
            map.insert("operator".to_owned(), operator);
        }
        params
    }
}

/// The result of [`evolve_snapshot`].
#[derive(Debug, Clone)]
pub struct EvolveOutcome {
    /// The evolved snapshot: a new id, `parent_id` = the input's id, the evolution record.
    pub snapshot: Snapshot,
    /// One row per completed generation, generation 0 (the input) first.
    pub history: Vec<GenerationRow>,
    /// Operator statistics per completed generation ≥ 1.
    pub stats: Vec<GenerationStats>,
    /// True if the run was cancelled; the snapshot then holds the last completed generation.
    pub cancelled: bool,
}

/// Progress of a run, reported after each offspring (`row: None`) and after each completed
/// generation (`row: Some`, generation 0 included).
#[derive(Debug, Clone, PartialEq)]
pub struct EvolveProgress {
    /// The generation being computed (or just completed).
    pub generation: u32,
    /// The generation limit.
    pub generations: u32,
    /// Offspring finished in this generation so far.
    pub offspring_done: usize,
    /// Offspring per generation (= primitives).
    pub offspring_total: usize,
    /// The history row, when a generation has just completed.
    pub row: Option<GenerationRow>,
}

/// Per-generation operator statistics (not part of the snapshot; for benchmarks and logs).
#[derive(Debug, Clone, PartialEq)]
pub struct GenerationStats {
    /// Generation (≥ 1).
    pub generation: u32,
    /// Offspring computed.
    pub offspring: usize,
    /// Of those, how many were feasible.
    pub feasible: usize,
    /// Total Gauss–Newton iterations over the generation's offspring.
    pub iterations: usize,
    /// Most iterations of one offspring.
    pub max_iterations: usize,
}

/// The evolved database and its history.
#[derive(Debug, Clone)]
pub struct DatabaseEvolution {
    /// The last completed generation.
    pub database: Database,
    /// One row per completed generation, generation 0 (the input) first.
    pub history: Vec<GenerationRow>,
    /// Operator statistics per completed generation ≥ 1.
    pub stats: Vec<GenerationStats>,
    /// True if the run was cancelled (then `database` is the last completed generation).
    pub cancelled: bool,
}

/// One offspring of primitive `parent` of `database` by the PCA genetic operator: its selection,
/// a four-component basis, its own boundary conditions, the bounded minimum-torque optimisation
/// started from its best reproduction.
///
/// With a band (`max_path_deviation_mm`), the fingertip is held near the parent's human
/// ancestor's fingertip path (chord-removed RMS, [`crate::robot::fingertip`]), in two steps:
/// 1. the PCA operator, its hand pulled by a penalty ([`HandAnchor`]) of the first of
///    [`ANCHOR_WEIGHTS`] whose optimum lies within the band ([`correct_on_lines_in_band`]): seven
///    coefficients, one per joint, in the span of the selection;
/// 2. the torque-aware correction of that offspring ([`correct_in_band`]: [`CORRECTION_FUNCTIONS`]
///    smooth functions per joint, exact on the boundary conditions, the same anchor and band), which
///    has the freedom of the arm's redundancy and timing that one coefficient per joint lacks
///    (measured on the shipped human database: the line alone saved 3.7 % of the total torque in six
///    generations, the two steps 16.5 %).
///
/// The corrected motion is the offspring when it is feasible and no costlier than the line's. The
/// result's `path_deviation_mm` is its distance to the ancestor; it is marked infeasible when
/// neither step brings it inside the band or when its acceleration roughness exceeds
/// [`ROUGHNESS_GROWTH`] × its human ancestor's, or its roughness or its derivatives' disagreement
/// with central differences exceed [`evolved_bounds`] of its ancestor's.
///
/// `torque_scale` ([`torque_scale`] of the database; 1 on the default robot) scales the hand and
/// limit weights of both steps by its square root, and from [`EDGE_SEARCH_TORQUE_SCALE`] on the
/// correction searches its hand weight on the band's edge ([`evolution_correction`]).
///
/// # Errors
/// [`EvolveError::Dimension`] for a parent index out of range; the errors of [`correct_on_lines`] and
/// of the basis fit.
pub fn offspring(
    model: &RobotModel,
    data: &mut RobotData,
    database: &Database,
    parent: usize,
    options: &OptimizerOptions,
    max_path_deviation_mm: Option<f64>,
    torque_scale: f64,
) -> Result<LocalOptimum, EvolveError> {
    let primitives = database.primitives();
    let Some(p) = primitives.get(parent) else {
        return Err(EvolveError::ParentIndex {
            index: parent,
            count: primitives.len(),
        });
    };
    let selection = database.select_for(parent);
    let members: Vec<_> = selection
        .indices
        .iter()
        .map(|&i| primitives[i].trajectory())
        .collect();
    let basis = fit_motion_basis(&members, OPERATOR_COMPONENTS)?;
    let boundary = p.trajectory().boundary();
    let Some(band_mm) = max_path_deviation_mm else {
        return correct_on_lines(
            model,
            data,
            &basis,
            &boundary,
            p.trajectory().duration(),
            p.trajectory().samples(),
            options,
            None,
        );
    };
    let ancestor = fingertip_path(model, data, p.human().unwrap_or(p.trajectory().samples()))?;
    // the paper's operator inside the band: the selection's PCA gives the offspring its start
    let line = correct_on_lines_in_band(
        model,
        data,
        &basis,
        &boundary,
        p.trajectory().duration(),
        p.trajectory().samples(),
        options,
        &ancestor,
        band_mm,
        torque_scale,
    )?;
    // then the torque-aware correction of that offspring (or of the parent, when the line has
    // no feasible point), with the same anchor and band: the freedom the seven line coefficients
    // do not have
    let start = if line.feasible {
        line.trajectory.clone()
    } else {
        p.trajectory().clone()
    };
    let corrected = correct_in_band(
        model,
        data,
        &start,
        &ancestor,
        band_mm,
        options,
        &evolution_correction(torque_scale, database.length_scale()),
    )?;
    let mut child = if corrected.feasible && (!line.feasible || corrected.cost <= line.cost) {
        LocalOptimum {
            trajectory: corrected.trajectory,
            cost: corrected.cost,
            initial_cost: line.initial_cost,
            iterations: line.iterations + corrected.iterations,
            feasible: true,
            pcs_used: line.pcs_used,
            stop: line.stop,
            path_deviation_mm: Some(corrected.path_deviation_mm),
        }
    } else {
        line
    };
    // the checks after retargeting apply to evolved primitives too, with a margin
    if child.feasible {
        let (velocity, acceleration) = derivative_disagreement(&child.trajectory)?;
        let human = match p.human() {
            Some(samples) => Trajectory::new(p.trajectory().duration(), samples.clone())?,
            None => p.trajectory().clone(),
        };
        let human_roughness = roughness(&human)?;
        let (human_velocity, human_acceleration) = derivative_disagreement(&human)?;
        let (roughness_bound, velocity_bound, acceleration_bound) =
            evolved_bounds(human_roughness, human_velocity, human_acceleration);
        let child_roughness = roughness(&child.trajectory)?;
        child.feasible = child_roughness <= roughness_bound
            && child_roughness <= ROUGHNESS_GROWTH * human_roughness
            && velocity <= velocity_bound
            && acceleration <= acceleration_bound;
    }
    Ok(child)
}

/// The local minimum-torque problem of [`correct_on_lines`] with the fingertip held within
/// `band_mm` (chord-removed RMS, [`crate::robot::fingertip`]) of `anchor` (`GRID_SAMPLES` points, m):
/// the penalty of a [`HandAnchor`] of the first of [`ANCHOR_WEIGHTS`] × `√torque_scale` whose
/// optimum lies inside the band. The result's `path_deviation_mm` is its distance; it is marked
/// infeasible when no weight brings it inside. The genetic operator's first step ([`offspring`]:
/// the anchor is the human ancestor; `optimize: true` uses [`crate::correct::correct_in_band`] instead).
///
/// # Errors
/// The errors of [`correct_on_lines`] and of the kinematics.
#[expect(
    clippy::too_many_arguments,
    reason = "the inputs of correct_on_lines, plus the anchor path, its band and the torque scale"
)]
pub fn correct_on_lines_in_band(
    model: &RobotModel,
    data: &mut RobotData,
    basis: &crate::motion::MotionBasis,
    boundary: &crate::motion::Boundary,
    duration: f64,
    reference: &nalgebra::DMatrix<f64>,
    options: &OptimizerOptions,
    anchor: &[nalgebra::Vector3<f64>],
    band_mm: f64,
    torque_scale: f64,
) -> Result<LocalOptimum, EvolveError> {
    let mut last = None;
    let scale = torque_scale.sqrt();
    for weight in ANCHOR_WEIGHTS {
        let weight = weight * scale;
        let hand = HandAnchor {
            path: anchor,
            weight,
        };
        let mut child = correct_on_lines(
            model,
            data,
            basis,
            boundary,
            duration,
            reference,
            options,
            Some(&hand),
        )?;
        let path = fingertip_path(model, data, child.trajectory.samples())?;
        let deviation_mm = 1e3 * chord_removed_rms(&path, anchor);
        child.path_deviation_mm = Some(deviation_mm);
        if deviation_mm <= band_mm {
            return Ok(child);
        }
        last = Some(child);
    }
    let mut child = last.expect("ANCHOR_WEIGHTS is not empty");
    child.feasible = false;
    Ok(child)
}

/// Mean chord-removed RMS fingertip distance (mm) of every primitive to its human original (0 at
/// generation 0, when every primitive is its own original).
///
/// # Errors
/// A robot error from the kinematics.
pub fn mean_path_deviation_mm(model: &RobotModel, database: &Database) -> Result<f64, EvolveError> {
    let mut data = model.make_data();
    let mut sum = 0.0;
    for p in database.primitives() {
        if let Some(h) = p.human() {
            let a = fingertip_path(model, &mut data, p.trajectory().samples())?;
            let b = fingertip_path(model, &mut data, h)?;
            sum += 1e3 * chord_removed_rms(&a, &b);
        }
    }
    Ok(sum / database.len().max(1) as f64)
}

/// RMS joint distance (rad) of every primitive's samples to its human original (`human`, or the
/// samples themselves when it has none, as at generation 0).
#[must_use]
pub fn human_drift(database: &Database) -> f64 {
    let mut sum = 0.0;
    let mut count = 0usize;
    for p in database.primitives() {
        let samples = &p.trajectory().samples();
        count += samples.len();
        if let Some(h) = &p.human() {
            sum += samples
                .iter()
                .zip(h.iter())
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>();
        }
    }
    if count == 0 {
        0.0
    } else {
        (sum / count as f64).sqrt()
    }
}

fn history_row(
    model: &RobotModel,
    database: &Database,
    generation: u32,
    survivors: usize,
) -> Result<GenerationRow, EvolveError> {
    let total = database.total_cost();
    Ok(GenerationRow {
        generation,
        total_cost: total,
        mean_cost: total / database.len() as f64,
        survivors,
        human_drift: human_drift(database),
        mean_path_deviation_mm: Some(mean_path_deviation_mm(model, database)?),
    })
}

/// Runs the evolution of `database` on `model` (see the module docs).
///
/// Generation 0 recomputes every primitive's cost with `database::torque_cost`, so survivor
/// selection compares numbers computed the same way.
///
/// # Errors
/// [`EvolveError::Database`] if restructuring fails; [`EvolveError::ThreadPool`] if the pool cannot
/// start; [`EvolveError::Offspring`] (the first in parent order) if the operator fails for a parent.
pub fn evolve_database(
    model: &RobotModel,
    database: &Database,
    options: &EvolveOptions,
    progress: &(dyn Fn(&EvolveProgress) + Sync),
    cancel: &AtomicBool,
) -> Result<DatabaseEvolution, EvolveError> {
    if !(options.tolerance.is_finite() && options.tolerance >= 0.0) {
        return Err(EvolveError::Tolerance {
            tolerance: options.tolerance,
        });
    }
    let options = &options.for_database(database);
    let mut current = match options.structure {
        Some(spec) => database.restructure(spec)?,
        None => database.clone(),
    };
    // generation 0: costs recomputed by the one cost function
    let mut data = model.make_data();
    let mut primitives = Vec::with_capacity(current.len());
    for p in current.primitives() {
        let cost = torque_cost(model, &mut data, p.trajectory())?;
        primitives.push(
            p.clone()
                .with_cost(cost)
                .map_err(|e| e.at(primitives.len()))?,
        );
    }
    current = current.with_primitives(primitives)?;
    if let EvolveOperator::Polish(PolishSettings {
        hand_blend: Some(share),
        ..
    }) = &options.operator
    {
        current = blend_toward_ancestors(model, &mut data, &current, *share)?;
    }
    let total = current.len();
    // the robot's torque scale, from the input's human reaches (before a restructure, so that
    // every structure evolved from one database weighs its terms alike)
    let scale = torque_scale(model, database)?;
    let mut history = vec![history_row(model, &current, 0, 0)?];
    let mut stats = Vec::new();
    progress(&EvolveProgress {
        generation: 0,
        generations: options.generations,
        offspring_done: total,
        offspring_total: total,
        row: history.last().cloned(),
    });

    let low_priority = options.low_priority;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(options.threads)
        .thread_name(|i| format!("evolve-{i}"))
        .start_handler(move |_| {
            if low_priority {
                lower_current_thread_priority();
            }
        })
        .build()
        .map_err(|e| EvolveError::ThreadPool {
            problem: e.to_string(),
        })?;

    // the answers rule compares with the human database's answers (see `answers`)
    let human = match &options.operator {
        EvolveOperator::Polish(s) if s.answers_band_mm.is_some() || s.selection_jerk.is_some() => {
            Some(human_database(&current)?)
        }
        _ => None,
    };
    let mut cancelled = false;
    for generation in 1..=options.generations {
        if cancel.load(Ordering::Relaxed) {
            cancelled = true;
            break;
        }
        let done = AtomicUsize::new(0);
        let parents = &current;
        let context = match (&human, &options.operator) {
            (Some(human), EvolveOperator::Polish(s)) if s.answers_band_mm.is_some() => {
                Some(AnswerContext::new(model, &mut data, parents, human)?)
            }
            _ => None,
        };
        let coherence = match (&options.operator, &human) {
            (EvolveOperator::Polish(s), Some(human)) if s.selection_jerk.is_some() => {
                Some(Coherence::from_answers(
                    model,
                    &mut data,
                    parents,
                    human,
                    s.selection_band_mm
                        .or(options.max_path_deviation_mm)
                        .unwrap_or(f64::INFINITY),
                    s.selection_jerk.unwrap_or_default(),
                    s,
                    &options.optimizer,
                    scale,
                )?)
            }
            (EvolveOperator::Polish(s), _) => match s.coherent_jerk {
                Some(jerk) => Some(Coherence::new(
                    model,
                    &mut data,
                    parents,
                    options.max_path_deviation_mm.unwrap_or(f64::INFINITY),
                    jerk,
                    s,
                    &options.optimizer,
                    scale,
                )?),
                None => None,
            },
            (EvolveOperator::Line, _) => None,
        };
        let results: Vec<Option<Result<LocalOptimum, EvolveError>>> = pool.install(|| {
            use rayon::prelude::*;
            (0..total)
                .into_par_iter()
                .map_init(
                    || model.make_data(),
                    |data, i| {
                        if cancel.load(Ordering::Relaxed) {
                            return None;
                        }
                        // the stored cost is the database's own `torque_cost` of the offspring
                        // (the optimiser's sum agrees to rounding), so selection and history
                        // compare numbers computed one way
                        let result = match &options.operator {
                            EvolveOperator::Line => offspring(
                                model,
                                data,
                                parents,
                                i,
                                &options.optimizer,
                                options.max_path_deviation_mm,
                                scale,
                            ),
                            EvolveOperator::Polish(settings) => polished_offspring(
                                model,
                                data,
                                parents,
                                i,
                                &options.optimizer,
                                options.max_path_deviation_mm.unwrap_or(f64::INFINITY),
                                settings,
                                context.as_ref(),
                                coherence.as_ref(),
                                scale,
                            ),
                        }
                        .and_then(|mut child| {
                            child.cost = torque_cost(model, data, &child.trajectory)?;
                            Ok(child)
                        });
                        let finished = done.fetch_add(1, Ordering::Relaxed) + 1;
                        progress(&EvolveProgress {
                            generation,
                            generations: options.generations,
                            offspring_done: finished,
                            offspring_total: total,
                            row: None,
                        });
                        Some(result)
                    },
                )
                .collect()
        });
        if results.iter().any(Option::is_none) {
            cancelled = true;
            break;
        }

        // survivor selection, in parent order
        let mut next = Vec::with_capacity(total);
        let mut survivors = 0;
        let mut gen_stats = GenerationStats {
            generation,
            offspring: total,
            feasible: 0,
            iterations: 0,
            max_iterations: 0,
        };
        for (parent, result) in parents.primitives().iter().zip(results) {
            let child = result
                .expect("checked: no offspring was skipped")
                .map_err(|e| EvolveError::Offspring {
                    generation,
                    parent: parent.id().to_string(),
                    source: Box::new(e),
                })?;
            gen_stats.iterations += child.iterations;
            gen_stats.max_iterations = gen_stats.max_iterations.max(child.iterations);
            if child.feasible {
                gen_stats.feasible += 1;
            }
            // survivors: feasible (limits, and inside the hand band when there is one), cheaper
            if child.feasible && child.cost < parent.cost() {
                survivors += 1;
                let human = parent
                    .human()
                    .unwrap_or_else(|| parent.trajectory().samples())
                    .clone();
                let offspring = Primitive::new(
                    parent.id(),
                    parent.condition(),
                    child.trajectory,
                    Origin::Evolved {
                        generation,
                        hand_from_ancestor: options.operator.keeps_ancestor_hand(),
                    },
                    child.cost,
                )
                .and_then(|p| p.with_human(human))
                .and_then(
                    |p| match kept_hand(parent, options.operator.keeps_ancestor_hand()) {
                        Some(hand) => p.with_hand(hand.clone()),
                        None => Ok(p),
                    },
                )
                .map_err(|e| e.at(next.len()))?;
                next.push(offspring);
            } else {
                next.push(parent.clone());
            }
        }
        let previous_total = current.total_cost();
        current = current.with_primitives(next)?;
        let row = history_row(model, &current, generation, survivors)?;
        progress(&EvolveProgress {
            generation,
            generations: options.generations,
            offspring_done: total,
            offspring_total: total,
            row: Some(row.clone()),
        });
        history.push(row);
        stats.push(gen_stats);
        let improvement = if previous_total > 0.0 {
            (previous_total - current.total_cost()) / previous_total
        } else {
            0.0
        };
        if improvement < options.tolerance {
            break;
        }
    }

    Ok(DatabaseEvolution {
        database: current,
        history,
        stats,
        cancelled,
    })
}

/// Runs the evolution of `snapshot`'s database on its robot and wraps the result in a new snapshot
/// (parent = `snapshot`). `progress` is called from worker threads; `cancel` is polled before each
/// offspring. Cancellation is **not** an error: the outcome has `cancelled: true` and holds the last
/// completed generation (see the module docs).
///
/// # Errors
/// As [`evolve_database`], and [`EvolveError::Snapshot`] if the new snapshot cannot be built.
pub fn evolve_snapshot(
    snapshot: &Snapshot,
    options: &EvolveOptions,
    progress: &(dyn Fn(&EvolveProgress) + Sync),
    cancel: &AtomicBool,
) -> Result<EvolveOutcome, EvolveError> {
    // the band in mm for this robot, as recorded in the evolution's parameters
    let options = &options.for_database(snapshot.database());
    let run = evolve_database(
        snapshot.model(),
        snapshot.database(),
        options,
        progress,
        cancel,
    )?;
    let generations = run.history.len() - 1;
    let description = format!(
        "{} evolved {} generation{} ({} structure){}",
        snapshot.id(),
        generations,
        if generations == 1 { "" } else { "s" },
        run.database.spec(),
        if run.cancelled { ", cancelled" } else { "" }
    );
    let record = EvolutionRecord {
        params: options.params_json(),
        history: run.history.clone(),
    };
    let evolved = snapshot.derive(options.id.clone(), description, run.database, Some(record))?;
    Ok(EvolveOutcome {
        snapshot: evolved,
        history: run.history,
        stats: run.stats,
        cancelled: run.cancelled,
    })
}

/// Lowers the calling thread's scheduling priority to the minimum; a refusal by the OS is logged,
/// not fatal (the run is only slower to yield).
fn lower_current_thread_priority() {
    // the same mechanism as the job workers' (per-thread nice value), at the lowest priority
    let tid = rustix::thread::gettid();
    if let Err(e) = rustix::process::setpriority_process(Some(tid), 19) {
        tracing::warn!(error = %e, "could not lower the evolution worker's priority");
    }
}

/// The hand motion an offspring of `parent` keeps beside its human ancestor's samples: when the
/// offspring keeps its ancestor's hand and the parent's hand source is not the samples the
/// offspring keeps as its human ancestor's (the parent evolved its hand path by another operator,
/// or kept such a hand itself).
fn kept_hand(parent: &Primitive, keeps_hand: bool) -> Option<&nalgebra::DMatrix<f64>> {
    let source = parent.hand_source().samples();
    let human = parent.human().unwrap_or(parent.trajectory().samples());
    (keeps_hand && source != human).then_some(source)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generations_are_checked_to_one_through_the_limit_in_one_wording() {
        assert_eq!(check_generations(1, MAX_GENERATIONS, None).unwrap(), 1);
        assert_eq!(check_generations(1000, 5000, None).unwrap(), 1000);
        for (got, max, limit, said) in [
            (
                0,
                MAX_GENERATIONS,
                None,
                "generations must be 1 to 1000, got 0",
            ),
            (
                -1,
                MAX_GENERATIONS,
                None,
                "generations must be 1 to 1000, got -1",
            ),
            (
                1001,
                MAX_GENERATIONS,
                None,
                "generations must be 1 to 1000, got 1001",
            ),
            (
                3,
                2,
                Some("this service's --max-generations"),
                "generations must be 1 to 2 (this service's --max-generations), got 3",
            ),
        ] {
            let e = check_generations(got, max, limit).unwrap_err();
            assert!(matches!(e, EvolveError::Generations { .. }), "{e:?}");
            assert_eq!(e.to_string(), said);
        }
    }

    #[test]
    fn the_correction_searches_on_the_band_edge_from_the_edge_torque_scale_on() {
        // the default robot: the evolution's settings, bit for bit (the ladder)
        assert_eq!(
            evolution_correction(1.0, 1.0),
            CorrectionSettings::EVOLUTION
        );
        let light = evolution_correction(0.54, 1.0);
        assert_eq!(light.search, BandSearch::Ladder);
        // a robot smaller than the default (iCub): its narrower band's edge
        assert_eq!(evolution_correction(0.54, 0.5).search, BandSearch::InStep);
        assert_eq!(light.weight_scale, 0.54_f64.sqrt());
        // a heavy arm: the same weights times √c, the weight found in each step
        for c in [EDGE_SEARCH_TORQUE_SCALE, 50.88] {
            let heavy = evolution_correction(c, 1.0);
            assert_eq!(heavy.search, BandSearch::InStep);
            assert_eq!(
                heavy,
                CorrectionSettings {
                    search: BandSearch::InStep,
                    smoothing: Smoothing::Acceleration(ACCELERATION_PENALTY / c.sqrt()),
                    ..CorrectionSettings::EVOLUTION.with_torque_scale(c)
                }
            );
        }
        // the acceleration term relative to the robot's torque: β/√c
        assert_eq!(
            light.smoothing,
            Smoothing::Acceleration(ACCELERATION_PENALTY / 0.54_f64.sqrt())
        );
    }

    #[test]
    fn evolved_bounds_are_the_absolute_ones_within_them_and_relative_to_the_ancestor_beyond() {
        // an ancestor within the evolved bounds: those bounds, bit for bit
        assert_eq!(
            evolved_bounds(0.5 * ROUGHNESS_BOUND, 0.0, EVOLVED_DERIVATIVE_AGREEMENT.1),
            (
                EVOLVED_ROUGHNESS_BOUND,
                EVOLVED_DERIVATIVE_AGREEMENT.0,
                EVOLVED_DERIVATIVE_AGREEMENT.1
            )
        );
        // beyond them: the ancestor's own figure, each on its own
        let (r, v, a) = evolved_bounds(0.3, 0.5 * DERIVATIVE_AGREEMENT.0, 0.16);
        assert_eq!((r, v, a), (0.3, EVOLVED_DERIVATIVE_AGREEMENT.0, 0.16));
        // between the evolved bound and the product's: still the ancestor's
        let a = 0.95 * DERIVATIVE_AGREEMENT.1;
        assert_eq!(evolved_bounds(0.0, 0.0, a).2, a);
    }
}
