//! Motion primitives and the database structures (general, clustered) that select them.
