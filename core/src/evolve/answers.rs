//! An evolution that keeps the human: offspring polished by the request's correction inside a
//! tight hand band, optionally judged by the answers they take part in.
//!
//! The default operator ([`super::offspring`], [`EvolveOperator::Line`]) moves a primitive along
//! the selection's PCA line and then corrects it with the evolution's correction (three functions
//! per joint, `½β∫‖q̈‖²dt`, a ladder of hand weights), inside a band around its human ancestor's
//! fingertip path. [`EvolveOperator::Polish`] uses the machinery of `optimize: true` instead
//! ([`CorrectionSettings::REQUEST`]-like: [`PolishSettings::functions`] smooth functions per joint,
//! `½γ∫‖q⃛‖²dt`, the hand weight chosen inside each Gauss–Newton step so that the optimum ends on
//! the band's edge), anchored to the **human ancestor's** fingertip path within
//! `max_path_deviation_mm`, started at the parent (or, with [`PolishSettings::after_line`], at the
//! default operator's offspring when that one is feasible, or, with
//! [`PolishSettings::coherent_jerk`], at the parent plus its selection's weighted mean of a first
//! polish of every parent, [`Coherence`], or, with [`PolishSettings::selection_jerk`], at the
//! parent plus the synthesis-weighted mean of the corrections of the leave-one-subject-out
//! answers that select it, [`Coherence::from_answers`]). A correction rougher than the survivor
//! bounds of the default operator is solved again with a larger `γ` (3× and 10×), as a request's.
//!
//! With [`PolishSettings::answers_band_mm`] an offspring is also judged by **the answers it takes
//! part in** ([`AnswerContext`]): for every other primitive `j` whose leave-one-subject-out answer
//! selects this parent (the request [`GenerateRequest::replaying`] of `j`, from the
//! generation's database without `j`'s subject), the answer is synthesised with the offspring in
//! the parent's place and compared with the answer of the human database (every primitive's human
//! ancestor) to the same request: the offspring is kept only when the mean chord-removed RMS
//! distance of those answers' fingertip paths to the human database's is within the answers band
//! (or no larger than with the parent, when the parent's answers are already outside) and their
//! mean torque is no higher than with the parent. The band is tried at 1, ½ and ¼ of
//! `max_path_deviation_mm`; the first offspring that passes is returned. Everything an offspring
//! is judged by is computed from the previous generation, so the result does not depend on the
//! thread count.

use nalgebra::Vector3;

use super::EvolveError;
use super::evolution::{
    EVOLVED_DERIVATIVE_AGREEMENT, EVOLVED_ROUGHNESS_BOUND, ROUGHNESS_GROWTH, offspring,
};
use super::operator::LocalOptimum;
use crate::correct::{
    BandSearch, CorrectionSettings, EDGE_TARGET, Kernels, OptimizerOptions, Smoothing,
    correct_in_band, trajectory_within_limits,
};
use crate::database::{Database, Primitive, torque_cost};
use crate::generate::{GenerateRequest, synthesize};
use crate::motion::{Trajectory, derivative_disagreement, roughness};
use crate::robot::fingertip::{chord_removed_rms, fingertip_path};
use crate::robot::{RobotData, RobotModel};

/// Which genetic operator an evolution runs.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum EvolveOperator {
    /// The PCA line operator and the evolution's correction ([`super::offspring`]): the default.
    #[default]
    Line,
    /// The request's correction inside the hand band ([`polished_offspring`]).
    Polish(PolishSettings),
}

impl EvolveOperator {
    /// Whether the offspring keep their ancestors' hand path ([`PolishSettings::hand_from_ancestor`]).
    #[must_use]
    pub fn keeps_ancestor_hand(&self) -> bool {
        matches!(self, EvolveOperator::Polish(s) if s.hand_from_ancestor)
    }

    /// The same operator blending the hands it keeps by `hand_blend`
    /// ([`PolishSettings::hand_blend`]); `None` leaves it as it is.
    ///
    /// # Errors
    /// [`EvolveError::HandBlend`] for a share outside 0 to 1, or for an operator whose offspring
    /// do not keep their ancestors' hand.
    pub fn with_hand_blend(self, hand_blend: Option<f64>) -> Result<Self, EvolveError> {
        let Some(share) = hand_blend else {
            return Ok(self);
        };
        match self {
            EvolveOperator::Polish(s) if s.hand_from_ancestor => {
                OperatorName::Redundancy.check_hand_blend(hand_blend)?;
                Ok(EvolveOperator::Polish(PolishSettings {
                    hand_blend: Some(share),
                    ..s
                }))
            }
            _ => Err(EvolveError::HandBlend {
                problem: "goes with the `redundancy` operator (its offspring keep a hand)".into(),
            }),
        }
    }

    /// The operator as recorded in an evolved snapshot's parameters (`None` for the default, so
    /// that the default's snapshots stay as they were).
    #[must_use]
    pub fn params_json(&self) -> Option<serde_json::Value> {
        match self {
            EvolveOperator::Line => None,
            EvolveOperator::Polish(s) => {
                let mut v = serde_json::json!({
                    "kind": "polish",
                    "functions": s.functions,
                    "jerk_penalty": s.jerk_penalty,
                    "after_line": s.after_line,
                    "roughness_growth": s.roughness_growth,
                    "answers_band_mm": s.answers_band_mm,
                    "coherent_jerk": s.coherent_jerk,
                });
                // recorded only when used, so that the other polish records stay as they were
                if s.hand_from_ancestor {
                    v["hand_from_ancestor"] = true.into();
                }
                if let Some(blend) = s.hand_blend {
                    v["hand_blend"] = blend.into();
                }
                if let Some(jerk) = s.selection_jerk {
                    v["selection_jerk"] = jerk.into();
                    v["selection_only"] = s.selection_only.into();
                    v["selection_band_mm"] = s.selection_band_mm.into();
                }
                Some(v)
            }
        }
    }
}

/// A genetic operator by its name, as `evomotion evolve --operator` and `POST /evolve`'s
/// `operator` take it: `line` (the default), `polish` (at [`PolishSettings::default`]) or
/// `redundancy` ([`PolishSettings::redundancy`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OperatorName {
    /// [`EvolveOperator::Line`].
    #[default]
    Line,
    /// [`EvolveOperator::Polish`] at its defaults.
    Polish,
    /// [`EvolveOperator::Polish`] at [`PolishSettings::redundancy`]: the offspring keep their
    /// ancestors' hand and their answers follow it.
    Redundancy,
}

impl OperatorName {
    /// Every name, the default first.
    pub const ALL: [OperatorName; 3] = [
        OperatorName::Line,
        OperatorName::Polish,
        OperatorName::Redundancy,
    ];

    /// The name as written (`line`, `polish`, `redundancy`).
    #[must_use]
    pub fn as_str(self) -> &'static str {
        match self {
            OperatorName::Line => "line",
            OperatorName::Polish => "polish",
            OperatorName::Redundancy => "redundancy",
        }
    }

    /// Whether this is the default operator (records leave it out, so that theirs stay as they
    /// were).
    #[must_use]
    pub fn is_line(&self) -> bool {
        *self == OperatorName::Line
    }

    /// The hand band when none is given, mm on the default robot (times the database's length
    /// scale on another, [`super::EvolveOptions::for_database`]).
    #[must_use]
    pub fn default_band_mm(self) -> f64 {
        match self {
            OperatorName::Line => super::DEFAULT_MAX_PATH_DEVIATION_MM,
            OperatorName::Polish => POLISH_BAND_MM,
            OperatorName::Redundancy => REDUNDANCY_BAND_MM,
        }
    }

    /// Whether `hand_blend` ([`PolishSettings::hand_blend`]) can go with this operator: a share
    /// from 0 to 1, with the redundancy operator only.
    ///
    /// # Errors
    /// [`EvolveError::HandBlend`], saying which.
    pub fn check_hand_blend(self, hand_blend: Option<f64>) -> Result<(), EvolveError> {
        let Some(share) = hand_blend else {
            return Ok(());
        };
        if self != OperatorName::Redundancy {
            return Err(EvolveError::HandBlend {
                problem: format!(
                    "goes with the `redundancy` operator (its offspring keep a hand), not `{self}`"
                ),
            });
        }
        if !(0.0..=1.0).contains(&share) {
            return Err(EvolveError::HandBlend {
                problem: format!("must be a number from 0 to 1, got {share}"),
            });
        }
        Ok(())
    }

    /// The operator this name stands for, on `database` and its `model` (the redundancy
    /// operator's jerk weight follows the robot's torque scale).
    ///
    /// # Errors
    /// The robot's torque scale not to be had ([`super::torque_scale`]).
    pub fn operator(
        self,
        model: &RobotModel,
        database: &Database,
    ) -> Result<EvolveOperator, EvolveError> {
        Ok(match self {
            OperatorName::Line => EvolveOperator::Line,
            OperatorName::Polish => EvolveOperator::Polish(PolishSettings::default()),
            OperatorName::Redundancy => EvolveOperator::Polish(PolishSettings::redundancy(
                super::torque_scale(model, database)?,
            )),
        })
    }
}

impl std::fmt::Display for OperatorName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for OperatorName {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|name| name.as_str() == text)
            .ok_or_else(|| {
                format!("operator `{text}` is not one of `line`, `polish`, `redundancy`")
            })
    }
}

/// The hand band of [`EvolveOperator::Polish`] when none is given, mm (`evomotion evolve
/// --operator polish`). On the shipped human database (docs/RESULTS.md, "Evolution that keeps
/// the human"), with [`POLISH_JERK_PENALTY`] and [`POLISH_FUNCTIONS`], 3 mm keeps the
/// leave-one-subject-out answers within 1.05× the human database's hand distance plain and with
/// `optimize: true` (1.028×, 1.047×); at 4 mm the optimised answers are at 1.051×, and 2 mm
/// (six functions) saves less.
pub const POLISH_BAND_MM: f64 = 3.0;

/// Smooth corrections per joint of [`EvolveOperator::Polish`]: 3 and 6 gave the same answers
/// (24.97 and 24.98 mm, 9.446 and 9.450 N²·m²·s on the leave-one-subject-out reaches), 3 in half
/// the time.
pub const POLISH_FUNCTIONS: usize = 3;

/// The first jerk weight `γ` of [`EvolveOperator::Polish`], (N·m·s³/rad)². A request's 1e-5
/// polishes each primitive by 22 % of its torque within 1 mm of its ancestor's hand, but the
/// primitives' joint paths then differ from their neighbours' (0.22 rad RMS from the people's)
/// and their syntheses put the hand 35 mm from people; 1e-3 keeps the joint paths within 0.09
/// rad and the answers within 1.03× the human database's hand distance (docs/RESULTS.md).
pub const POLISH_JERK_PENALTY: f64 = 1e-3;

/// Settings of [`EvolveOperator::Polish`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolishSettings {
    /// Smooth corrections per joint (1 to [`crate::correct::MAX_CORRECTION_FUNCTIONS`]). Default
    /// [`POLISH_FUNCTIONS`] (a request's: [`crate::correct::REQUEST_CORRECTION_FUNCTIONS`]).
    pub functions: usize,
    /// The first jerk weight `γ`, (N·m·s³/rad)²; 3× and 10× are tried when the correction is
    /// rougher than a survivor may be. Default [`POLISH_JERK_PENALTY`] (a request's:
    /// [`crate::correct::REQUEST_JERK_PENALTY`]).
    pub jerk_penalty: f64,
    /// Start the correction at the default operator's offspring (line and correction in the same
    /// band) when it is feasible, instead of at the parent.
    pub after_line: bool,
    /// How much rougher than its human ancestor an offspring may be. Default
    /// [`ROUGHNESS_GROWTH`].
    pub roughness_growth: f64,
    /// Judge each offspring by the answers it takes part in (see the module docs): the largest
    /// mean distance, mm, of those answers' fingertip paths to the human database's answers.
    /// `None`: the offspring's own band alone.
    pub answers_band_mm: Option<f64>,
    /// Polish every parent first with this jerk weight (a deep, free polish), and start each
    /// offspring at its parent plus the selection's distance-weighted mean of those polishes
    /// ([`Coherence`]), so that neighbours change their redundancy together. `None`: start at the
    /// parent.
    pub coherent_jerk: Option<f64>,
    /// Correct the **answers** rather than each primitive ([`Coherence::from_answers`]): every
    /// primitive's leave-one-subject-out answer is corrected at this jerk weight within the band
    /// of the human database's answer to the same request, and each offspring starts at its
    /// parent plus the synthesis-weighted mean of the corrections of the answers that select it,
    /// so that a selection turns its redundancy the way its blend keeps the hand. Takes the place
    /// of [`PolishSettings::coherent_jerk`]. `None`: not used.
    pub selection_jerk: Option<f64>,
    /// With [`PolishSettings::selection_jerk`]: keep that start itself as the offspring (when it
    /// is inside its own band, cheaper and smooth enough) instead of polishing it further.
    pub selection_only: bool,
    /// With [`PolishSettings::selection_jerk`]: the band of the answers' correction around the
    /// human database's answers, mm. `None`: the evolution's band (`max_path_deviation_mm`).
    pub selection_band_mm: Option<f64>,
    /// Mark the offspring [`crate::database::Origin::Evolved::hand_from_ancestor`]: their answers
    /// take the hand path from the human ancestors and the arm's redundancy from the offspring
    /// (`generate::hand`). Meant with a narrow band, as [`PolishSettings::redundancy`] sets it.
    pub hand_from_ancestor: bool,
    /// With [`PolishSettings::hand_from_ancestor`]: before the first generation, every primitive
    /// that evolved its hand path by another operator is moved to `(1 − s)·its human ancestor +
    /// s·itself` (joint samples; [`blend_toward_ancestors`]), so that the hand the offspring keep
    /// and their answers follow lies between the people's and that evolution's. `None`: as it is
    /// (`s = 1`).
    pub hand_blend: Option<f64>,
}

/// The hand band of [`PolishSettings::redundancy`], mm on the default robot (times the
/// database's length scale on another). Each offspring changes the arm's redundancy and keeps its
/// hand within this band of its ancestor's; the answers then follow the ancestors' hand path.
pub const REDUNDANCY_BAND_MM: f64 = 1.0;

/// Smooth corrections per joint of [`PolishSettings::redundancy`] (a request's count).
pub const REDUNDANCY_FUNCTIONS: usize = crate::correct::REQUEST_CORRECTION_FUNCTIONS;

/// The first jerk weight `γ` of [`PolishSettings::redundancy`] on the default robot,
/// (N·m·s³/rad)² (a request's [`crate::correct::REQUEST_JERK_PENALTY`]; times `√c` on another
/// robot, as a request's).
pub const REDUNDANCY_JERK_PENALTY: f64 = crate::correct::REQUEST_JERK_PENALTY;

impl PolishSettings {
    /// The evolution of the arm's redundancy alone (`evomotion evolve --operator redundancy`):
    /// a request's correction of each primitive at [`REDUNDANCY_JERK_PENALTY`] (times
    /// `√torque_scale`) with [`REDUNDANCY_FUNCTIONS`] functions, its hand held within the band
    /// (the caller's: [`REDUNDANCY_BAND_MM`] times the length scale) of its ancestor's, the
    /// offspring marked [`PolishSettings::hand_from_ancestor`].
    #[must_use]
    pub fn redundancy(torque_scale: f64) -> Self {
        Self {
            functions: REDUNDANCY_FUNCTIONS,
            jerk_penalty: REDUNDANCY_JERK_PENALTY * torque_scale.sqrt(),
            hand_from_ancestor: true,
            ..Self::default()
        }
    }
}

impl Default for PolishSettings {
    fn default() -> Self {
        Self {
            functions: POLISH_FUNCTIONS,
            jerk_penalty: POLISH_JERK_PENALTY,
            after_line: false,
            roughness_growth: ROUGHNESS_GROWTH,
            answers_band_mm: None,
            coherent_jerk: None,
            selection_jerk: None,
            selection_only: false,
            selection_band_mm: None,
            hand_from_ancestor: false,
            hand_blend: None,
        }
    }
}

impl PolishSettings {
    /// These settings at the jerk weight `jerk`, with no roughness check on the result (the
    /// corrections a coherent start is made of are judged only as the offspring they start).
    fn unchecked_at(&self, jerk: f64) -> Self {
        Self {
            jerk_penalty: jerk,
            roughness_growth: f64::INFINITY,
            ..*self
        }
    }
}

/// Relative tolerance of a polishing solve (a request's: a torque cost known to three digits).
const POLISH_TOLERANCE: f64 = 1e-3;

/// Factors of `γ` tried in turn when a correction is rougher than a survivor may be.
const JERK_RETRIES: [f64; 3] = [1.0, 3.0, 10.0];

/// Fractions of the hand band tried in turn when the answers judge the offspring.
const BAND_FRACTIONS: [f64; 3] = [1.0, 0.5, 0.25];

/// One answer: its torque `½∫‖τ‖²dt` and its fingertip's chord-removed RMS distance to the human
/// database's answer to the same request, mm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnswerMeasure {
    /// Torque cost of the answer, N²·m²·s.
    pub torque: f64,
    /// Distance of its fingertip path to the human database's answer's, mm.
    pub hand_mm: f64,
}

/// One answer a parent takes part in: its measure with the generation's database and with the
/// child in the parent's place (`None` when the generator refuses the request).
pub type AnswerPair = (Option<AnswerMeasure>, Option<AnswerMeasure>);

/// One held-out request of the answers rule.
#[derive(Debug, Clone)]
struct Held {
    request: GenerateRequest,
    /// Indices (into the generation's database) of the fold's primitives: every primitive of
    /// another subject, in order.
    fold: Vec<usize>,
    /// Indices (into the generation's database) of the primitives the fold's answer selects.
    selected: Vec<usize>,
    /// The human database's answer's fingertip path (`None` when it refused the request).
    human_path: Option<Vec<Vector3<f64>>>,
    /// The generation's own answer (`None` when refused).
    current: Option<AnswerMeasure>,
}

/// What the answers rule needs of one generation: for every primitive, its leave-one-subject-out
/// request, the fold's members, the human database's answer and the generation's own answer.
#[derive(Debug, Clone)]
pub struct AnswerContext {
    held: Vec<Held>,
}

/// The human database of `database`: every primitive with its human ancestor's samples.
///
/// # Errors
/// A database error when a primitive cannot be rebuilt.
pub fn human_database(database: &Database) -> Result<Database, EvolveError> {
    let primitives = database
        .primitives()
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let Some(human) = p.human() else {
                return Ok(p.clone());
            };
            let trajectory = Trajectory::new(p.trajectory().duration(), human.clone())?;
            Primitive::new(
                p.id(),
                p.condition(),
                trajectory,
                p.origin().clone(),
                p.cost(),
            )
            .and_then(|q| q.with_human(human.clone()))
            .map_err(|e| EvolveError::Database(e.at(i)))
        })
        .collect::<Result<Vec<_>, EvolveError>>()?;
    Ok(database.with_primitives(primitives)?)
}

/// `database` with every primitive that evolved its hand path by another operator (one with
/// human samples whose hand is its own motion, [`Primitive::hand_source`]) moved to
/// `(1 − share)·human + share·own`, its cost recomputed ([`PolishSettings::hand_blend`]); human
/// demonstrations and offspring that keep a hand are as they were. The joint limits are a box,
/// so a blend of two motions inside them stays inside.
///
/// # Errors
/// A database error when a primitive cannot be rebuilt, a robot error from its cost.
pub fn blend_toward_ancestors(
    model: &RobotModel,
    data: &mut RobotData,
    database: &Database,
    share: f64,
) -> Result<Database, EvolveError> {
    let primitives = database
        .primitives()
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let own = p.trajectory();
            let Some(human) = p.human() else {
                return Ok(p.clone());
            };
            // its hand is kept from elsewhere (an offspring of this operator)
            if p.follows_ancestor_hand() || p.hand().is_some() {
                return Ok(p.clone());
            }
            let samples = human * (1.0 - share) + own.samples() * share;
            let trajectory = Trajectory::new(own.duration(), samples)?;
            let cost = torque_cost(model, data, &trajectory)?;
            Primitive::new(p.id(), p.condition(), trajectory, p.origin().clone(), cost)
                .and_then(|q| q.with_human(human.clone()))
                .map_err(|e| EvolveError::Database(e.at(i)))
        })
        .collect::<Result<Vec<_>, EvolveError>>()?;
    Ok(database.with_primitives(primitives)?)
}

/// The subject of a primitive for the folds, or its id when it names none (then a fold leaves
/// out that primitive alone).
pub(super) fn fold_key(p: &Primitive) -> String {
    p.subject().unwrap_or_else(|| p.id().to_string())
}

/// The fold of `database` without `subject`'s primitives, with `replace` (index, primitive) in
/// place of that index when given.
pub(super) fn fold_database(
    database: &Database,
    fold: &[usize],
    replace: Option<(usize, &Primitive)>,
) -> Result<Database, EvolveError> {
    let primitives = fold
        .iter()
        .map(|&i| match replace {
            Some((at, p)) if at == i => p.clone(),
            _ => database.primitives()[i].clone(),
        })
        .collect();
    Ok(Database::new(primitives, *database.spec())?)
}

/// The answer of `fold` to `request`, measured against `human_path`; `None` when the generator
/// refuses the request.
///
/// # Errors
/// A robot error of the measures.
pub fn measure_answer(
    model: &RobotModel,
    data: &mut RobotData,
    fold: &Database,
    request: &GenerateRequest,
    human_path: &[Vector3<f64>],
) -> Result<Option<AnswerMeasure>, EvolveError> {
    let Ok(answer) = synthesize(model, data, fold, request) else {
        return Ok(None);
    };
    let torque = torque_cost(model, data, &answer.trajectory)?;
    let path = fingertip_path(model, data, answer.trajectory.samples())?;
    Ok(Some(AnswerMeasure {
        torque,
        hand_mm: 1e3 * chord_removed_rms(&path, human_path),
    }))
}

impl AnswerContext {
    /// The context of generation `database` (its human database `human`: the same primitives
    /// with their ancestors' samples, [`human_database`]).
    ///
    /// # Errors
    /// The errors of the syntheses' measures and of building the folds.
    pub fn new(
        model: &RobotModel,
        data: &mut RobotData,
        database: &Database,
        human: &Database,
    ) -> Result<Self, EvolveError> {
        let primitives = database.primitives();
        let keys: Vec<String> = primitives.iter().map(fold_key).collect();
        let mut held = Vec::with_capacity(primitives.len());
        for (j, p) in primitives.iter().enumerate() {
            let request = GenerateRequest::replaying(p);
            let fold: Vec<usize> = (0..primitives.len())
                .filter(|&i| keys[i] != keys[j])
                .collect();
            let current_fold = fold_database(database, &fold, None)?;
            let selected = current_fold
                .select(&request.target)
                .indices
                .iter()
                .filter_map(|&f| database.index_of(current_fold.primitives()[f].id()))
                .collect();
            let human_fold = fold_database(human, &fold, None)?;
            let human_path = match synthesize(model, data, &human_fold, &request) {
                Ok(answer) => Some(fingertip_path(model, data, answer.trajectory.samples())?),
                Err(_) => None,
            };
            let current = match &human_path {
                Some(path) => measure_answer(model, data, &current_fold, &request, path)?,
                None => None,
            };
            held.push(Held {
                request,
                fold,
                selected,
                human_path,
                current,
            });
        }
        Ok(Self { held })
    }

    /// The generation's own answers (those the human database answers too), in primitive order.
    #[must_use]
    pub fn current(&self) -> Vec<Option<AnswerMeasure>> {
        self.held.iter().map(|h| h.current).collect()
    }

    /// The answers primitive `parent` takes part in, with `child` in its place: per answer, the
    /// generation's own measure and the child's (`None` when the generator refuses it). Answers
    /// the human database refuses are left out.
    ///
    /// # Errors
    /// As [`AnswerContext::new`].
    pub fn with_child(
        &self,
        model: &RobotModel,
        data: &mut RobotData,
        database: &Database,
        parent: usize,
        child: &Primitive,
    ) -> Result<Vec<AnswerPair>, EvolveError> {
        let mut out = Vec::new();
        for held in &self.held {
            let Some(human_path) = &held.human_path else {
                continue;
            };
            if !held.selected.contains(&parent) {
                continue;
            }
            let fold = fold_database(database, &held.fold, Some((parent, child)))?;
            let measure = measure_answer(model, data, &fold, &held.request, human_path)?;
            out.push((held.current, measure));
        }
        Ok(out)
    }
}

/// Whether the answers with the child pass the rule: every one answered that the parent's
/// answered, their mean hand distance to the human database's within `band_mm` (or no larger
/// than with the parent), their mean torque no higher than with the parent.
fn answers_pass(pairs: &[AnswerPair], band_mm: f64) -> bool {
    let mut count = 0.0;
    let (mut hand_parent, mut hand_child, mut torque_parent, mut torque_child) =
        (0.0, 0.0, 0.0, 0.0);
    for pair in pairs {
        match pair {
            (Some(p), Some(c)) => {
                count += 1.0;
                hand_parent += p.hand_mm;
                hand_child += c.hand_mm;
                torque_parent += p.torque;
                torque_child += c.torque;
            }
            (Some(_), None) => return false,
            (None, _) => {}
        }
    }
    if count == 0.0 {
        return true;
    }
    let (hand_parent, hand_child) = (hand_parent / count, hand_child / count);
    hand_child <= band_mm.max(hand_parent) && torque_child <= torque_parent
}

/// The survivor checks of the default operator, with the settings' roughness growth: as smooth
/// as its human ancestor allows and its derivatives within the evolved bounds.
fn smooth_enough(
    trajectory: &Trajectory,
    human_roughness: f64,
    growth: f64,
) -> Result<bool, EvolveError> {
    let (velocity, acceleration) = derivative_disagreement(trajectory)?;
    let (velocity_bound, acceleration_bound) = EVOLVED_DERIVATIVE_AGREEMENT;
    let r = roughness(trajectory)?;
    Ok(r <= EVOLVED_ROUGHNESS_BOUND
        && r <= growth * human_roughness
        && velocity <= velocity_bound
        && acceleration <= acceleration_bound)
}

/// The polishing correction of `start` within `band_mm` of `ancestor`: the first of the jerk
/// weights whose result is feasible, inside the band, no costlier than `start` and smooth enough;
/// `None` when none is.
#[expect(
    clippy::too_many_arguments,
    reason = "the correction's inputs, the band and the survivor checks' reference"
)]
fn polish(
    model: &RobotModel,
    data: &mut RobotData,
    start: &Trajectory,
    ancestor: &[Vector3<f64>],
    band_mm: f64,
    options: &OptimizerOptions,
    settings: &PolishSettings,
    human_roughness: f64,
    torque_scale: f64,
) -> Result<Option<(Trajectory, f64, f64, usize)>, EvolveError> {
    let options = OptimizerOptions {
        tolerance: POLISH_TOLERANCE,
        ..*options
    };
    let mut iterations = 0;
    for factor in JERK_RETRIES {
        let correction = correct_in_band(
            model,
            data,
            start,
            ancestor,
            band_mm,
            &options,
            &CorrectionSettings {
                functions: settings.functions,
                smoothing: Smoothing::Jerk(factor * settings.jerk_penalty),
                search: BandSearch::InStep,
                knot_stride: 2,
                dynamics_nodes: 0,
                // the hand and limit weights relative to the robot's torque, as the default
                // operator's (exactly 1 on the default robot, where the polish was measured)
                weight_scale: torque_scale.sqrt(),
                edge_target: EDGE_TARGET,
                // the evolution's arithmetic and damping
                kernels: Kernels::Nalgebra,
                fine_damping_floor: 0.0,
            },
        )?;
        iterations += correction.iterations;
        if !correction.feasible
            || correction.path_deviation_mm > band_mm
            || correction.cost > correction.initial_cost
        {
            return Ok(None);
        }
        if smooth_enough(
            &correction.trajectory,
            human_roughness,
            settings.roughness_growth,
        )? {
            return Ok(Some((
                correction.trajectory,
                correction.cost,
                correction.path_deviation_mm,
                iterations,
            )));
        }
    }
    Ok(None)
}

/// The first, free polish of every primitive of a generation ([`PolishSettings::coherent_jerk`]):
/// per primitive, its change on the grid (zero when no polish was feasible). The change keeps
/// the boundary conditions of any motion it is added to (positions, velocities and
/// accelerations at both ends vanish with the correction functions).
#[derive(Debug, Clone)]
pub struct Coherence {
    changes: Vec<nalgebra::DMatrix<f64>>,
    /// Whether `changes` are each primitive's own start change ([`Coherence::from_answers`])
    /// rather than changes its selection's mean is taken of ([`Coherence::new`]).
    direct: bool,
}

impl Coherence {
    /// The polishes of every primitive of `database` within `band_mm` of its human ancestor, at
    /// the jerk weight `jerk`.
    ///
    /// # Errors
    /// The errors of the corrections.
    #[expect(
        clippy::too_many_arguments,
        reason = "the correction's inputs, the band, the jerk weight and the robot's torque scale"
    )]
    pub fn new(
        model: &RobotModel,
        data: &mut RobotData,
        database: &Database,
        band_mm: f64,
        jerk: f64,
        settings: &PolishSettings,
        options: &OptimizerOptions,
        torque_scale: f64,
    ) -> Result<Self, EvolveError> {
        let free = settings.unchecked_at(jerk);
        let mut changes = Vec::with_capacity(database.len());
        for p in database.primitives() {
            let human_samples = p.human().unwrap_or(p.trajectory().samples());
            let ancestor = fingertip_path(model, data, human_samples)?;
            let polished = polish(
                model,
                data,
                p.trajectory(),
                &ancestor,
                band_mm,
                options,
                &free,
                f64::INFINITY,
                torque_scale,
            )?;
            changes.push(match polished {
                Some((trajectory, ..)) => trajectory.samples() - p.trajectory().samples(),
                None => nalgebra::DMatrix::zeros(p.trajectory().samples().nrows(), p.nv()),
            });
        }
        Ok(Self {
            changes,
            direct: false,
        })
    }

    /// The corrections of the answers ([`PolishSettings::selection_jerk`]): for every primitive
    /// `j` of `database`, its leave-one-subject-out request ([`GenerateRequest::replaying`], the
    /// fold without `j`'s subject) is answered, and the answer is corrected at the jerk weight
    /// `jerk` within `band_mm` of the fingertip path of `human`'s answer to the same request
    /// (the human database, [`human_database`]; answers either fold refuses are skipped). Each
    /// primitive's change is the mean of the corrections of the answers that select it, weighted
    /// as the synthesis weights it in them (`1 / (d + ε)`); zero when none selects it. Every
    /// correction vanishes at both ends with the correction functions, so the changes keep the
    /// boundary conditions.
    ///
    /// # Errors
    /// The errors of the corrections and of building the folds;
    /// [`EvolveError::Dimension`] when an answer is not on the primitives' grid.
    #[expect(
        clippy::too_many_arguments,
        reason = "the correction's inputs, the human database, the band, the jerk weight and the robot's torque scale"
    )]
    pub fn from_answers(
        model: &RobotModel,
        data: &mut RobotData,
        database: &Database,
        human: &Database,
        band_mm: f64,
        jerk: f64,
        settings: &PolishSettings,
        options: &OptimizerOptions,
        torque_scale: f64,
    ) -> Result<Self, EvolveError> {
        let free = settings.unchecked_at(jerk);
        let primitives = database.primitives();
        let keys: Vec<String> = primitives.iter().map(fold_key).collect();
        let mut sums: Vec<nalgebra::DMatrix<f64>> = primitives
            .iter()
            .map(|p| nalgebra::DMatrix::zeros(p.trajectory().samples().nrows(), p.nv()))
            .collect();
        let mut totals = vec![0.0; primitives.len()];
        for (j, p) in primitives.iter().enumerate() {
            let request = GenerateRequest::replaying(p);
            let fold: Vec<usize> = (0..primitives.len())
                .filter(|&i| keys[i] != keys[j])
                .collect();
            let human_fold = fold_database(human, &fold, None)?;
            let Ok(human_answer) = synthesize(model, data, &human_fold, &request) else {
                continue;
            };
            let human_path = fingertip_path(model, data, human_answer.trajectory.samples())?;
            let current_fold = fold_database(database, &fold, None)?;
            let Ok(answer) = synthesize(model, data, &current_fold, &request) else {
                continue;
            };
            let Some((corrected, ..)) = polish(
                model,
                data,
                &answer.trajectory,
                &human_path,
                band_mm,
                options,
                &free,
                f64::INFINITY,
                torque_scale,
            )?
            else {
                continue;
            };
            let change = corrected.samples() - answer.trajectory.samples();
            let selection = &answer.selection;
            for (&f, &d) in selection.indices.iter().zip(&selection.distances) {
                let i = fold[f];
                if sums[i].shape() != change.shape() {
                    return Err(EvolveError::Dimension {
                        name: "answer samples",
                        expected: sums[i].len(),
                        got: change.len(),
                    });
                }
                let w = crate::generate::selection_weight(d);
                sums[i] += w * &change;
                totals[i] += w;
            }
        }
        let changes = sums
            .into_iter()
            .zip(totals)
            .map(|(sum, total)| if total > 0.0 { sum / total } else { sum })
            .collect();
        Ok(Self {
            changes,
            direct: true,
        })
    }

    /// Primitive `index`'s start: its samples plus the distance-weighted mean
    /// (`1 / (d + ε)`, the synthesis's weights) of its selection's changes.
    ///
    /// # Errors
    /// A motion error for samples that make no trajectory.
    pub fn start(&self, database: &Database, index: usize) -> Result<Trajectory, EvolveError> {
        let p = &database.primitives()[index];
        if self.direct {
            return Ok(Trajectory::new(
                p.trajectory().duration(),
                p.trajectory().samples() + &self.changes[index],
            )?);
        }
        let selection = database.select_for(index);
        let mut mean = nalgebra::DMatrix::zeros(p.trajectory().samples().nrows(), p.nv());
        let mut total = 0.0;
        for (&k, &d) in selection.indices.iter().zip(&selection.distances) {
            let w = crate::generate::selection_weight(d);
            mean += w * &self.changes[k];
            total += w;
        }
        Ok(Trajectory::new(
            p.trajectory().duration(),
            p.trajectory().samples() + mean / total,
        )?)
    }
}

/// One offspring of primitive `parent` of `database` by [`EvolveOperator::Polish`] (see the module
/// docs). `answers` is the generation's [`AnswerContext`] when the settings judge by the answers.
/// The result is feasible only when it is inside the band and smooth enough (and, with the
/// answers rule, passes it); otherwise it is the parent, marked infeasible.
///
/// # Errors
/// [`EvolveError::ParentIndex`] for a parent out of range; the errors of the correction, of the
/// default operator (with `after_line`) and of the answers' measures.
#[expect(
    clippy::too_many_arguments,
    reason = "the operator's inputs, the band, the settings and the generation's answers"
)]
pub fn polished_offspring(
    model: &RobotModel,
    data: &mut RobotData,
    database: &Database,
    parent: usize,
    options: &OptimizerOptions,
    band_mm: f64,
    settings: &PolishSettings,
    answers: Option<&AnswerContext>,
    coherence: Option<&Coherence>,
    torque_scale: f64,
) -> Result<LocalOptimum, EvolveError> {
    let primitives = database.primitives();
    let Some(p) = primitives.get(parent) else {
        return Err(EvolveError::ParentIndex {
            index: parent,
            count: primitives.len(),
        });
    };
    let human_samples = if settings.hand_from_ancestor {
        p.hand_source().samples()
    } else {
        p.human().unwrap_or(p.trajectory().samples())
    };
    let ancestor = fingertip_path(model, data, human_samples)?;
    let human_roughness = roughness(&Trajectory::new(
        p.trajectory().duration(),
        human_samples.clone(),
    )?)?;
    let start = if let Some(coherence) = coherence {
        coherence.start(database, parent)?
    } else if settings.after_line {
        let line = offspring(
            model,
            data,
            database,
            parent,
            options,
            Some(band_mm),
            torque_scale,
        )?;
        if line.feasible {
            line.trajectory
        } else {
            p.trajectory().clone()
        }
    } else {
        p.trajectory().clone()
    };
    let initial_cost = torque_cost(model, data, p.trajectory())?;
    let mut rejected = LocalOptimum {
        trajectory: p.trajectory().clone(),
        cost: initial_cost,
        initial_cost,
        iterations: 0,
        feasible: false,
        pcs_used: Vec::new(),
        stop: None,
        path_deviation_mm: None,
    };
    if settings.selection_only && settings.selection_jerk.is_some() && coherence.is_some() {
        // the answers' correction itself, kept when it passes the survivor checks
        let cost = torque_cost(model, data, &start)?;
        let path = fingertip_path(model, data, start.samples())?;
        let deviation_mm = 1e3 * chord_removed_rms(&path, &ancestor);
        if deviation_mm <= band_mm
            && cost < initial_cost
            && trajectory_within_limits(model, &start)
            && smooth_enough(&start, human_roughness, settings.roughness_growth)?
        {
            return Ok(LocalOptimum {
                trajectory: start,
                cost,
                initial_cost,
                iterations: 0,
                feasible: true,
                pcs_used: Vec::new(),
                stop: None,
                path_deviation_mm: Some(deviation_mm),
            });
        }
        return Ok(rejected);
    }
    let fractions: &[f64] = if settings.answers_band_mm.is_some() {
        &BAND_FRACTIONS
    } else {
        &BAND_FRACTIONS[..1]
    };
    for &fraction in fractions {
        let band = fraction * band_mm;
        let Some((trajectory, cost, deviation_mm, iterations)) = polish(
            model,
            data,
            &start,
            &ancestor,
            band,
            options,
            settings,
            human_roughness,
            torque_scale,
        )?
        else {
            continue;
        };
        rejected.iterations += iterations;
        if let (Some(answers_band), Some(context)) = (settings.answers_band_mm, answers) {
            let child = Primitive::new(
                p.id(),
                p.condition(),
                trajectory.clone(),
                p.origin().clone(),
                cost,
            )
            .map_err(|e| EvolveError::Database(e.at(parent)))?;
            let pairs = context.with_child(model, data, database, parent, &child)?;
            if !answers_pass(&pairs, answers_band) {
                continue;
            }
        }
        return Ok(LocalOptimum {
            trajectory,
            cost,
            initial_cost,
            iterations: rejected.iterations,
            feasible: true,
            pcs_used: Vec::new(),
            stop: None,
            path_deviation_mm: Some(deviation_mm),
        });
    }
    Ok(rejected)
}

#[cfg(test)]
mod tests {
    use super::{AnswerMeasure, answers_pass};

    fn m(torque: f64, hand_mm: f64) -> Option<AnswerMeasure> {
        Some(AnswerMeasure { torque, hand_mm })
    }

    #[test]
    fn the_rule_takes_the_mean_hand_within_the_band_or_the_parents_and_no_more_torque() {
        // mean hand 1.5 mm within a 2 mm band, torque 19 against 20
        assert!(answers_pass(
            &[(m(10.0, 0.0), m(9.0, 1.0)), (m(10.0, 0.0), m(10.0, 2.0))],
            2.0
        ));
        // the same answers outside a 1 mm band
        assert!(!answers_pass(
            &[(m(10.0, 0.0), m(9.0, 1.0)), (m(10.0, 0.0), m(10.0, 2.0))],
            1.0
        ));
        // outside the band but no farther than with the parent
        assert!(answers_pass(&[(m(10.0, 3.0), m(9.0, 3.0))], 1.0));
        // costlier in the mean
        assert!(!answers_pass(
            &[(m(10.0, 0.0), m(8.0, 0.0)), (m(10.0, 0.0), m(12.5, 0.0))],
            5.0
        ));
        // an answer the parent's generation gave and the child's refuses
        assert!(!answers_pass(&[(m(10.0, 0.0), None)], 5.0));
        // answers refused before count for nothing; none left passes
        assert!(answers_pass(&[(None, m(1.0, 50.0))], 1.0));
        assert!(answers_pass(&[], 1.0));
    }
}
