//! The generation-0 database: demonstrations (or a user's imported joint trajectories) as motion
//! primitives with their torque cost.

use nalgebra::DMatrix;

use super::DemosError;
use super::demonstration::Demonstration;
use super::joints::ImportedTrajectory;
use crate::database::{Database, Origin, Primitive, StructureSpec, torque_cost};
use crate::motion::Trajectory;
use crate::robot::RobotModel;

/// The generation-0 database of `demos`: one primitive per demonstration (id = trial name, condition
/// = the demonstration's condition, origin = human with the trial file as source), its torque cost
/// computed by [`torque_cost`], under `structure`.
///
/// # Errors
/// [`DemosError::NothingToImport`] for an empty list, [`DemosError::Motion`] for samples the
/// trajectory refuses, a robot error from the cost, or [`DemosError::Database`].
pub fn build_database(
    model: &RobotModel,
    demos: &[&Demonstration],
    structure: StructureSpec,
) -> Result<Database, DemosError> {
    let parts = demos
        .iter()
        .map(|d| {
            (
                d.trial.clone(),
                format!("{}.csv", d.trial),
                d.condition,
                d.duration,
                d.samples.clone(),
            )
        })
        .collect();
    assemble(model, parts, structure)
}

/// The database of a user's imported joint trajectories (see [`super::joints`]): id as given,
/// condition = fingertip at the last sample, origin human with `source` `<file>#<id>`.
///
/// # Errors
/// As [`build_database`].
pub fn imported_database(
    model: &RobotModel,
    file_label: &str,
    trajectories: &[ImportedTrajectory],
    structure: StructureSpec,
) -> Result<Database, DemosError> {
    let parts = trajectories
        .iter()
        .map(|t| {
            (
                t.id.clone(),
                format!("{file_label}#{}", t.id),
                t.condition,
                t.duration,
                t.samples.clone(),
            )
        })
        .collect();
    assemble(model, parts, structure)
}

type Part = (String, String, [f64; 3], f64, DMatrix<f64>);

fn assemble(
    model: &RobotModel,
    parts: Vec<Part>,
    structure: StructureSpec,
) -> Result<Database, DemosError> {
    if parts.is_empty() {
        return Err(DemosError::NothingToImport);
    }
    let mut data = model.make_data();
    let mut primitives = Vec::with_capacity(parts.len());
    for (id, source, condition, duration, samples) in parts {
        let trajectory =
            Trajectory::new(duration, samples).map_err(|source| DemosError::Motion {
                id: id.clone(),
                source,
            })?;
        let cost = torque_cost(model, &mut data, &trajectory)?;
        let primitive = Primitive::new(id, condition, trajectory, Origin::Human { source }, cost)
            .map_err(|e| e.at(primitives.len()))?;
        primitives.push(primitive);
    }
    Ok(Database::new(primitives, structure)?)
}
