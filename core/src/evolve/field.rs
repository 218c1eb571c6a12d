//! The answer field: one change for every answer, chosen by what the answers do (an experiment,
//! measured in docs/RESULTS.md, "Evolution that keeps the human"; no snapshot uses it).
//!
//! The answers are the leave-one-subject-out answers of a database: for every primitive `j`, the
//! request [`GenerateRequest::replaying`] of `j` asked of the database without `j`'s subject
//! (`A_j`), and the same request asked of the human database (its hand path `H_j`, the anchor).
//! The field is one change `δ(x, s)`: per joint, the correction functions of `optimize` in
//! normalised time, with coefficients that are a fixed low-order function of the target `x`
//! ([`Spread`]). It is chosen to minimise, over all answers at once,
//! `Σ_j [½∫‖τ(A_j + δ(x_j))‖²dt + ½ω²∫‖x_tip − H_j‖²dt + S]` ([`crate::correct::correct_shared`],
//! `S` the smoothness term of [`FieldSettings::smoothing`]).
//!
//! It can be used two ways, both measured:
//! - **online** (what [`measure_field`] measures): the answer to a request is the synthesis plus
//!   `δ(target)`; fitted without the held-out subject's answers ([`fit_field`] on the other
//!   subjects' [`FieldCase`]s) this is a fair leave-one-subject-out;
//! - **baked** ([`bake_field`]): every primitive `i` takes `δ(x_i)` and the synthesis does the
//!   rest. A change common to every member of a selection (vanishing at both ends with its first
//!   two derivatives, as the correction functions do) moves the selection's mean and leaves its
//!   principal components and boundary solve as they were, so an answer moves by exactly that
//!   change (`tests/it/evolve_field.rs`); a change
//!   that varies with the target does not pass exactly.

use nalgebra::{DMatrix, Vector3};

use super::EvolveError;
use super::answers::{fold_database, fold_key, human_database};
use super::evolution::{EVOLVED_DERIVATIVE_AGREEMENT, EVOLVED_ROUGHNESS_BOUND};
use crate::correct::{
    CorrectionSettings, Kernels, OptimizerOptions, SharedCorrection, SharedMember, Smoothing,
    correct_shared, trajectory_within_limits,
};
use crate::database::{Database, Origin, Primitive, torque_cost};
use crate::generate::{GenerateRequest, synthesize};
use crate::motion::{GRID_SAMPLES, Trajectory, derivative_disagreement, roughness};
use crate::quality::quintic_for_reach;
use crate::robot::fingertip::{chord_removed_rms, fingertip_path};
use crate::robot::{RobotData, RobotModel};

/// How the field's coefficients vary with the target `x` (scaled to the conditions' box:
/// `u = (x − centre) / half-extent`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Spread {
    /// One change for every answer.
    Constant,
    /// Affine in `u` (4 terms).
    Linear,
    /// Quadratic in `u` (10 terms).
    Quadratic,
    /// Cubic in `u` (20 terms).
    Cubic,
}

impl Spread {
    /// The spread functions at `x`, the box given by its `centre` and `half` extents.
    #[must_use]
    pub fn at(self, x: [f64; 3], centre: [f64; 3], half: [f64; 3]) -> Vec<f64> {
        let u: [f64; 3] = std::array::from_fn(|a| (x[a] - centre[a]) / half[a].max(1e-9));
        let degree = match self {
            Spread::Constant => 0,
            Spread::Linear => 1,
            Spread::Quadratic => 2,
            Spread::Cubic => 3,
        };
        let mut out = vec![1.0];
        let mut last: Vec<(usize, f64)> = vec![(0, 1.0)];
        for _ in 0..degree {
            // the monomials of the next degree, each once (factors in non-decreasing order)
            let next: Vec<(usize, f64)> = last
                .iter()
                .flat_map(|&(from, v)| (from..3).map(move |a| (a, v * u[a])))
                .collect();
            out.extend(next.iter().map(|&(_, v)| v));
            last = next;
        }
        out
    }
}

/// Settings of the field.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FieldSettings {
    /// The hand weight ω, N·m per metre (times [`FieldSettings::weight_scale`]).
    pub hand_weight: f64,
    /// Correction functions per joint (1 to 6).
    pub functions: usize,
    /// The smoothness term.
    pub smoothing: Smoothing,
    /// How the change varies with the target.
    pub spread: Spread,
    /// Integrals on every `knot_stride`-th knot (a divisor of 100).
    pub knot_stride: usize,
    /// √ of the robot's torque scale ([`super::torque_scale`]; 1 on the default robot).
    pub weight_scale: f64,
}

/// One answer of the field: the synthesis with its human anchor and spread, the person's real
/// hand path, the quintic's torque between the same postures, and the reach's subject.
#[derive(Debug, Clone)]
pub struct FieldCase {
    /// Subject of the reach (`None`: unknown).
    pub subject: Option<String>,
    /// The answer, its anchor (the human database's answer's hand path) and its spread.
    pub member: SharedMember,
    /// The person's real fingertip path.
    pub real: Vec<Vector3<f64>>,
    /// `½∫‖τ‖²dt` of the quintic from the real start to the answer's final posture, with the
    /// real end velocities (the evaluations' `torque_min_jerk`).
    pub quintic_torque: f64,
}

/// Means over answers of [`measure_field`] (roughness: the largest).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FieldMeasure {
    /// Answers measured.
    pub answers: usize,
    /// Mean torque, N²·m²·s.
    pub torque: f64,
    /// Mean torque of the quintics, N²·m²·s.
    pub quintic_torque: f64,
    /// Mean chord-removed distance to the people's real reaches, mm.
    pub people_mm: f64,
    /// Mean chord-removed distance to the anchors (the human database's answers), mm.
    pub anchor_mm: f64,
    /// The largest acceleration roughness.
    pub roughness: f64,
}

impl FieldMeasure {
    fn zero() -> Self {
        Self {
            answers: 0,
            torque: 0.0,
            quintic_torque: 0.0,
            people_mm: 0.0,
            anchor_mm: 0.0,
            roughness: 0.0,
        }
    }

    /// Sums over `answers` answers made means.
    fn means_of(mut self, answers: usize) -> Self {
        let n = answers.max(1) as f64;
        for v in [
            &mut self.torque,
            &mut self.quintic_torque,
            &mut self.people_mm,
            &mut self.anchor_mm,
        ] {
            *v /= n;
        }
        self.answers = answers;
        self
    }
}

/// The conditions' box of `database`: centre and half extents.
fn spread_box(database: &Database) -> ([f64; 3], [f64; 3]) {
    let (lo, hi) = database.condition_box();
    (
        std::array::from_fn(|a| 0.5 * (lo[a] + hi[a])),
        std::array::from_fn(|a| 0.5 * (hi[a] - lo[a])),
    )
}

/// The answers of the field: each reach of `reaches` asked ([`GenerateRequest::replaying`]) of
/// `database` and of `human`, without the reach's own subject when `leave_out` (then `reaches`
/// is `database` itself: leave one subject out), else of the whole databases (people the
/// database has never seen). Reaches either database refuses are left out.
///
/// # Errors
/// The errors of the measures and of building the folds.
pub fn field_cases(
    model: &RobotModel,
    database: &Database,
    human: &Database,
    reaches: &Database,
    leave_out: bool,
    spread: Spread,
) -> Result<Vec<FieldCase>, EvolveError> {
    let mut data = RobotData::new(model);
    let (centre, half) = spread_box(database);
    let mut out = Vec::new();
    for p in reaches.primitives() {
        let request = GenerateRequest::replaying(p);
        let fold = |db: &Database| -> Result<Database, EvolveError> {
            if !leave_out {
                return Ok(db.clone());
            }
            let key = fold_key(p);
            let others: Vec<usize> = (0..db.len())
                .filter(|&i| fold_key(&db.primitives()[i]) != key)
                .collect();
            fold_database(db, &others, None)
        };
        let (Ok(answer), Ok(reference)) = (
            synthesize(model, &mut data, &fold(database)?, &request),
            synthesize(model, &mut data, &fold(human)?, &request),
        ) else {
            continue;
        };
        let real = p.real_samples();
        let samples = answer.trajectory.samples();
        let qf: Vec<f64> = samples.row(GRID_SAMPLES - 1).iter().copied().collect();
        let quintic = quintic_for_reach(real, answer.trajectory.duration(), &qf)?;
        out.push(FieldCase {
            subject: p.subject(),
            real: fingertip_path(model, &mut data, real)?,
            quintic_torque: torque_cost(model, &mut data, &quintic)?,
            member: SharedMember {
                anchor: fingertip_path(model, &mut data, reference.trajectory.samples())?,
                spread: spread.at(p.condition(), centre, half),
                start: answer.trajectory,
            },
        });
    }
    Ok(out)
}

/// The field fitted on `cases`.
///
/// # Errors
/// The errors of the shared correction.
pub fn fit_field(
    model: &RobotModel,
    cases: &[&FieldCase],
    settings: &FieldSettings,
    options: &OptimizerOptions,
) -> Result<SharedCorrection, EvolveError> {
    let correction = CorrectionSettings {
        functions: settings.functions,
        smoothing: settings.smoothing,
        knot_stride: settings.knot_stride,
        // on the knots, as the field was measured
        dynamics_nodes: 0,
        weight_scale: settings.weight_scale,
        // the evolution's arithmetic and damping
        kernels: Kernels::Nalgebra,
        fine_damping_floor: 0.0,
        ..CorrectionSettings::REQUEST
    };
    let members: Vec<SharedMember> = cases.iter().map(|c| c.member.clone()).collect();
    Ok(correct_shared(
        model,
        &members,
        settings.hand_weight,
        &correction,
        options,
    )?)
}

/// `cases` measured each with `field`'s change added (none: as they are).
///
/// # Errors
/// The errors of the measures.
pub fn measure_field(
    model: &RobotModel,
    cases: &[&FieldCase],
    field: Option<&SharedCorrection>,
) -> Result<FieldMeasure, EvolveError> {
    let mut data = RobotData::new(model);
    let mut m = FieldMeasure::zero();
    for c in cases {
        let mut samples = c.member.start.samples().clone();
        if let Some(field) = field {
            samples += field.change(model.nv(), &c.member.spread);
        }
        let trajectory = Trajectory::new(c.member.start.duration(), samples)?;
        let path = fingertip_path(model, &mut data, trajectory.samples())?;
        m.torque += torque_cost(model, &mut data, &trajectory)?;
        m.quintic_torque += c.quintic_torque;
        m.people_mm += 1e3 * chord_removed_rms(&path, &c.real);
        m.anchor_mm += 1e3 * chord_removed_rms(&path, &c.member.anchor);
        m.roughness = m.roughness.max(roughness(&trajectory)?);
    }
    Ok(m.means_of(cases.len()))
}

/// The field of every subject's reaches fitted on the other subjects' answers alone and measured
/// on that subject's: leave one subject out of the field as of the database.
///
/// # Errors
/// The errors of the fits and the measures.
pub fn cross_validate_field(
    model: &RobotModel,
    cases: &[FieldCase],
    settings: &FieldSettings,
    options: &OptimizerOptions,
) -> Result<FieldMeasure, EvolveError> {
    let mut subjects: Vec<Option<String>> = cases.iter().map(|c| c.subject.clone()).collect();
    subjects.sort();
    subjects.dedup();
    let mut total = FieldMeasure::zero();
    for subject in &subjects {
        let (test, train): (Vec<&FieldCase>, Vec<&FieldCase>) =
            cases.iter().partition(|c| &c.subject == subject);
        let field = fit_field(model, &train, settings, options)?;
        let m = measure_field(model, &test, Some(&field))?;
        let n = m.answers as f64;
        total.answers += m.answers;
        total.torque += n * m.torque;
        total.quintic_torque += n * m.quintic_torque;
        total.people_mm += n * m.people_mm;
        total.anchor_mm += n * m.anchor_mm;
        total.roughness = total.roughness.max(m.roughness);
    }
    let answers = total.answers;
    Ok(total.means_of(answers))
}

/// What one round of [`bake_field`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldRound {
    /// The answers the field was fitted on, before it.
    pub before: FieldMeasure,
    /// The same answers with the field added (as modelled: every answer plus its change).
    pub modelled: FieldMeasure,
    /// Primitives that took their change; the others (with it outside their limits, rougher
    /// than an evolved primitive may be or off their derivatives) keep theirs.
    pub changed: usize,
    /// Iterations of the shared correction.
    pub iterations: usize,
}

/// `database` after `rounds` rounds of the baked field: each round fits the field on the
/// database's leave-one-subject-out answers (anchored to its human database's) and adds
/// `δ(x_i)` to every primitive `i` that stays inside its limits and smooth with it.
///
/// # Errors
/// The errors of the answers, the fit and rebuilding the database.
pub fn bake_field(
    model: &RobotModel,
    database: &Database,
    settings: &FieldSettings,
    options: &OptimizerOptions,
    rounds: usize,
) -> Result<(Database, Vec<FieldRound>), EvolveError> {
    let mut data = RobotData::new(model);
    let human = human_database(database)?;
    let (centre, half) = spread_box(database);
    let mut current = database.clone();
    let mut record = Vec::with_capacity(rounds);
    for round in 0..rounds {
        let cases = field_cases(model, &current, &human, &current, true, settings.spread)?;
        let all: Vec<&FieldCase> = cases.iter().collect();
        let field = fit_field(model, &all, settings, options)?;
        let mut changed = 0;
        let mut next = Vec::with_capacity(current.len());
        for p in current.primitives() {
            let change: DMatrix<f64> =
                field.change(model.nv(), &settings.spread.at(p.condition(), centre, half));
            let trajectory =
                Trajectory::new(p.trajectory().duration(), p.trajectory().samples() + change)?;
            let (velocity, acceleration) = derivative_disagreement(&trajectory)?;
            let smooth = roughness(&trajectory)? <= EVOLVED_ROUGHNESS_BOUND
                && velocity <= EVOLVED_DERIVATIVE_AGREEMENT.0
                && acceleration <= EVOLVED_DERIVATIVE_AGREEMENT.1;
            if !(smooth && trajectory_within_limits(model, &trajectory)) {
                next.push(p.clone());
                continue;
            }
            changed += 1;
            let cost = torque_cost(model, &mut data, &trajectory)?;
            let ancestor = p
                .human()
                .unwrap_or_else(|| p.trajectory().samples())
                .clone();
            let generation = u32::try_from(round + 1).unwrap_or(u32::MAX);
            let offspring = Primitive::new(
                p.id(),
                p.condition(),
                trajectory,
                Origin::evolved(generation),
                cost,
            )
            .and_then(|q| q.with_human(ancestor))
            .map_err(|e| e.at(next.len()))?;
            next.push(offspring);
        }
        record.push(FieldRound {
            before: measure_field(model, &all, None)?,
            modelled: measure_field(model, &all, Some(&field))?,
            changed,
            iterations: field.iterations,
        });
        current = current.with_primitives(next)?;
    }
    Ok((current, record))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_spread_has_every_monomial_once() {
        let (c, h) = ([0.0; 3], [1.0; 3]);
        let x = [2.0, 3.0, 5.0];
        assert_eq!(Spread::Constant.at(x, c, h), vec![1.0]);
        assert_eq!(Spread::Linear.at(x, c, h), vec![1.0, 2.0, 3.0, 5.0]);
        let q = Spread::Quadratic.at(x, c, h);
        assert_eq!(q.len(), 10);
        assert_eq!(&q[4..], &[4.0, 6.0, 10.0, 9.0, 15.0, 25.0]);
        assert_eq!(Spread::Cubic.at(x, c, h).len(), 20);
        // scaled to the box
        assert_eq!(
            Spread::Linear.at([1.0, 1.0, 1.0], [0.5, 0.0, 1.0], [0.25, 2.0, 1.0]),
            vec![1.0, 2.0, 0.5, 0.0]
        );
    }
}
