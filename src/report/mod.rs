//! Reports: plots and tables comparing database structures.
