//! Joint trajectories on the normalised time grid: the interpolant, PCA bases, boundary solves, measures.
