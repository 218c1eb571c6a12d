//! The two evaluations: leave one subject out of the database, and people the database has never
//! seen.

use super::case::{Evaluated, evaluate_into};
use super::{LosoReport, QualityError, subject_of};
use crate::database::{Database, DatabaseError, Primitive};
use crate::robot::RobotModel;

/// How the held-out reaches of an evaluation are answered.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LosoOptions {
    /// Answer every reach with `optimize: true`: the torque-aware correction after the synthesis,
    /// exactly as `/generate` runs it (its motion replaces the synthesis only when it is feasible,
    /// inside the hand band, no costlier and smooth enough; each case records which was kept in
    /// [`LosoCase::optimized`](super::LosoCase::optimized)). Costs one Gauss–Newton solve per hand weight tried per reach.
    pub optimize: bool,
    /// With `optimize`: the request's `max_path_deviation_mm` (`None`: the default of the whole
    /// database evaluated, [`LosoOptions::for_database`]).
    pub max_path_deviation_mm: Option<f64>,
}

impl LosoOptions {
    /// These options with the band of `optimize` given: `max_path_deviation_mm`, or when it is
    /// `None` the default band on `database` ([`crate::generate::default_optimize_band_mm`]),
    /// the database the service would answer from. So a reach asked of a fold (the other
    /// people's primitives, whose box may be smaller) gets the band the whole database's request
    /// gets. Applied by every evaluation here; exactly these options without `optimize`.
    #[must_use]
    pub fn for_database(self, database: &Database) -> LosoOptions {
        LosoOptions {
            max_path_deviation_mm: match (self.optimize, self.max_path_deviation_mm) {
                (true, None) => Some(crate::generate::default_optimize_band_mm(database)),
                (_, band) => band,
            },
            ..self
        }
    }
}

/// Runs the leave-one-subject-out evaluation over `database`'s primitives.
///
/// `build` turns the remaining subjects' primitives into the fold's database (e.g. `Database::new`
/// with a structure, or that followed by an evolution); it receives the subject left out.
///
/// # Errors
/// A primitive without a subject, fewer than two subjects, or a fold database that cannot be built.
/// A request the generator refuses is recorded in `failures`, not an error.
pub fn leave_one_subject_out<F>(
    model: &RobotModel,
    database: &Database,
    structure: &str,
    build: F,
) -> Result<LosoReport, QualityError>
where
    F: FnMut(&str, Vec<Primitive>) -> Result<Database, DatabaseError>,
{
    leave_one_subject_out_with(model, database, structure, build, LosoOptions::default())
}

/// [`leave_one_subject_out`], answering the held-out reaches as `options` says (e.g. with the
/// optimiser).
///
/// # Errors
/// As [`leave_one_subject_out`].
pub fn leave_one_subject_out_with<F>(
    model: &RobotModel,
    database: &Database,
    structure: &str,
    mut build: F,
    options: LosoOptions,
) -> Result<LosoReport, QualityError>
where
    F: FnMut(&str, Vec<Primitive>) -> Result<Database, DatabaseError>,
{
    let options = options.for_database(database);
    let primitives = database.primitives();
    let (subjects_of, subjects) = subjects(primitives)?;
    if subjects.len() < 2 {
        return Err(QualityError::TooFewSubjects {
            found: subjects.len(),
        });
    }
    let mut data = model.make_data();
    let mut out = Evaluated::default();
    for subject in &subjects {
        let kept: Vec<Primitive> = primitives
            .iter()
            .zip(&subjects_of)
            .filter(|(_, s)| *s != subject)
            .map(|(p, _)| p.clone())
            .collect();
        let fold = build(subject, kept).map_err(|source| QualityError::Database {
            subject: subject.clone(),
            source,
        })?;
        for (held, _) in primitives
            .iter()
            .zip(&subjects_of)
            .filter(|(_, s)| *s == subject)
        {
            evaluate_into(model, &mut data, &fold, held, subject, options, &mut out)?;
        }
    }
    Ok(LosoReport::new(structure, subjects, out))
}

/// Held-out people: for every reach in `reaches` (the primitives of real reaches of people the
/// database has not seen, e.g. `evomotion demos import --data THEIR_FOLDER`), generate from the
/// whole `database` for its target, duration and boundary state, and compare with the real reach
/// and with minimum-jerk exactly as [`leave_one_subject_out`] does for each fold. `structure` is
/// only reported. The report's `subject` fields are the held-out people.
///
/// # Errors
/// [`QualityError::NoReaches`] for an empty `reaches`, [`QualityError::NoSubject`] for a reach
/// without a subject, [`QualityError::SubjectsSeen`] when a reach's subject also has a primitive
/// in the database (unless `allow_seen`), and the robot and motion errors of the measures.
pub fn held_out_people(
    model: &RobotModel,
    database: &Database,
    structure: &str,
    reaches: &[Primitive],
    allow_seen: bool,
) -> Result<LosoReport, QualityError> {
    held_out_people_with(
        model,
        database,
        structure,
        reaches,
        allow_seen,
        LosoOptions::default(),
    )
}

/// [`held_out_people`], answering the reaches as `options` says.
///
/// # Errors
/// As [`held_out_people`].
pub fn held_out_people_with(
    model: &RobotModel,
    database: &Database,
    structure: &str,
    reaches: &[Primitive],
    allow_seen: bool,
    options: LosoOptions,
) -> Result<LosoReport, QualityError> {
    if reaches.is_empty() {
        return Err(QualityError::NoReaches);
    }
    let options = options.for_database(database);
    let (subjects_of, subjects) = subjects(reaches)?;
    if !allow_seen {
        // a database primitive without a subject (imported joint trajectories) names nobody
        let seen: Vec<String> = database
            .primitives()
            .iter()
            .filter_map(|p| subject_of(p).ok())
            .collect();
        let both: Vec<String> = subjects
            .iter()
            .filter(|s| seen.contains(s))
            .cloned()
            .collect();
        if !both.is_empty() {
            return Err(QualityError::SubjectsSeen { subjects: both });
        }
    }
    let mut data = model.make_data();
    let mut out = Evaluated::default();
    for (held, subject) in reaches.iter().zip(&subjects_of) {
        evaluate_into(model, &mut data, database, held, subject, options, &mut out)?;
    }
    Ok(LosoReport::new(structure, subjects, out))
}

/// Each primitive's subject, and the distinct subjects in order.
fn subjects(primitives: &[Primitive]) -> Result<(Vec<String>, Vec<String>), QualityError> {
    let each: Vec<String> = primitives
        .iter()
        .map(subject_of)
        .collect::<Result<_, _>>()?;
    let mut distinct = each.clone();
    distinct.sort();
    distinct.dedup();
    Ok((each, distinct))
}
