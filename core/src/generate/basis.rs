//! Stage 3, the basis: per joint, what the solve draws on from the selected primitives (their PCA
//! for eq. 5, their prior for the conditioned mode).

use super::GenerateError;
use super::request::SynthesisMode;
use crate::database::{Database, Selection};
use crate::motion::{MotionBasis, MotionPrior, Trajectory, fit_motion_basis, fit_motion_prior};

/// Principal components per joint in the online model (eq. 5).
pub const ONLINE_COMPONENTS: usize = 3;

/// The selection as the solve of one mode needs it.
#[derive(Debug, Clone)]
pub enum Basis {
    /// Eq. 5: the mean and at most [`ONLINE_COMPONENTS`] principal components per joint.
    Eq5(MotionBasis),
    /// The conditioned mode: the Gaussian prior of every component the selection supports.
    Conditioned(MotionPrior),
}

impl Basis {
    /// The synthesis mode this basis serves.
    pub fn mode(&self) -> SynthesisMode {
        match self {
            Basis::Eq5(_) => SynthesisMode::Eq5,
            Basis::Conditioned(_) => SynthesisMode::Conditioned,
        }
    }
}

/// The basis of `mode` over the selection.
///
/// # Errors
/// `Internal` when a validated database still breaks the decomposition.
pub fn fit(
    database: &Database,
    selection: &Selection,
    mode: SynthesisMode,
) -> Result<Basis, GenerateError> {
    let primitives = database.primitives();
    let trajectories: Vec<&Trajectory> = selection
        .indices
        .iter()
        .map(|&i| primitives[i].trajectory())
        .collect();
    fit_trajectories(&trajectories, mode)
}

/// The basis of `mode` over `trajectories` (a selection's motions, or their hand motions:
/// [`super::hand::ancestors_basis`]).
///
/// # Errors
/// As [`fit`].
pub fn fit_trajectories(
    trajectories: &[&Trajectory],
    mode: SynthesisMode,
) -> Result<Basis, GenerateError> {
    let fitted = match mode {
        SynthesisMode::Eq5 => fit_motion_basis(trajectories, ONLINE_COMPONENTS).map(Basis::Eq5),
        SynthesisMode::Conditioned => fit_motion_prior(trajectories).map(Basis::Conditioned),
    };
    fitted.map_err(|e| GenerateError::internal("fitting the principal components", e))
}
