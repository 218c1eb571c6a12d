//! Versioned, self-contained, checksummed database snapshot files.
