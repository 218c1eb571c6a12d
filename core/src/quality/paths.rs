//! Hand-path and smoothness measures, as the quality evaluations use them: the fingertip path
//! measures of [`crate::robot::fingertip`] (the chord-removed distance is the human-likeness
//! measure) and the roughness and derivative checks of [`crate::motion`], at their rates.

pub use crate::motion::{
    DERIVATIVE_CHECK_RATES_HZ, ROUGHNESS_RATE_HZ, derivative_disagreement, roughness,
};
pub use crate::robot::fingertip::{
    chord_removed, chord_removed_rms, fingertip_chord_distance, fingertip_path,
    fingertip_path_distance,
};
