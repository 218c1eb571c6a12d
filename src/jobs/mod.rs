//! Background evolve jobs: a fixed worker pool and the job registry.
