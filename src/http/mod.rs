//! The HTTP edge: the only module that names axum.
