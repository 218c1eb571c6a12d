//! Stage 3, the basis: per joint, the mean and principal components of the selected primitives.

use super::GenerateError;
use crate::database::{Database, Selection};
use crate::motion::{MotionBasis, Trajectory, fit_motion_basis};

/// Principal components per joint in the online model (eq. 5).
pub const ONLINE_COMPONENTS: usize = 3;

/// The PCA of the selection's joint paths with at most `components` components per joint.
///
/// # Errors
/// `Internal` when a validated database still breaks the decomposition.
pub fn fit(
    database: &Database,
    selection: &Selection,
    components: usize,
) -> Result<MotionBasis, GenerateError> {
    let primitives = database.primitives();
    let trajectories: Vec<&Trajectory> = selection
        .indices
        .iter()
        .map(|&i| primitives[i].trajectory())
        .collect();
    fit_motion_basis(&trajectories, components)
        .map_err(|e| GenerateError::internal("fitting the principal components", e))
}
