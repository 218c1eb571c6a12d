//! Offline evolution of the database: PCA genetic operator, bounded Gauss–Newton, survivor selection.
