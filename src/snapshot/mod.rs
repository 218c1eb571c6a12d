//! Versioned, self-contained, checksummed database snapshot files.

pub mod store;
