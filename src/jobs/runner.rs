//! The one job runner: a [`JobSpec`] and the snapshot it evolves go in, the evolution runs on the
//! calling thread, and what it came to comes out ([`Ran`]). The directory store's worker pool
//! ([`super::pool`]) and a replica on the PostgreSQL store (`crate::fleet::replica`) both run
//! their jobs through [`run`]; each then stores an evolved snapshot its own way (a file, or a row
//! in the transaction that records the end) and records the [`End`].

use std::sync::atomic::AtomicBool;

use super::{End, JobProgress, JobSpec};
use crate::evolve::{EvolveError, EvolveOptions, EvolveProgress, evolve_snapshot};
use crate::snapshot::{GenerationRow, Snapshot};

/// One job to run.
#[derive(Debug, Clone, Copy)]
pub struct Job<'a> {
    /// Its id (for the log).
    pub id: &'a str,
    /// What it does.
    pub spec: &'a JobSpec,
    /// The snapshot `spec.from`, resolved.
    pub source: &'a Snapshot,
    /// Threads the evolution uses for its offspring.
    pub threads: usize,
    /// Set to stop the evolution (a cancellation, a shutdown, a lost lease).
    pub cancel: &'a AtomicBool,
}

/// What a run came to.
#[derive(Debug)]
pub enum Ran {
    /// The evolution finished: the snapshot to store (and activate, if the spec asks).
    Evolved {
        /// The evolved snapshot (boxed: it is large beside the other variants).
        snapshot: Box<Snapshot>,
        /// One row per generation.
        history: Vec<GenerationRow>,
    },
    /// The evolution stopped on its cancel flag; [`End::stopped`] says whether as cancelled or
    /// interrupted.
    Stopped {
        /// The rows of the generations it completed.
        history: Vec<GenerationRow>,
    },
    /// The evolution failed.
    Failed(End),
}

/// The evolution options of `spec` on `source` with `threads` offspring threads, at low priority.
///
/// # Errors
/// When the operator cannot be set up for `source`'s robot ([`crate::evolve::OperatorName::operator`]).
pub fn options(
    spec: &JobSpec,
    source: &Snapshot,
    threads: usize,
) -> Result<EvolveOptions, EvolveError> {
    Ok(EvolveOptions {
        generations: spec.generations,
        tolerance: spec.tolerance,
        threads,
        seed: spec.seed,
        structure: spec.structure,
        low_priority: true,
        max_path_deviation_mm: spec.max_path_deviation_mm,
        // the admission resolved the band in mm for the snapshot's robot
        band_follows_robot: false,
        operator: spec
            .operator
            .operator(source.model(), source.database())?
            .with_hand_blend(spec.hand_blend)?,
        ..EvolveOptions::default()
    })
}

/// Runs `job`'s evolution to its end, reporting each step to `progress` (the progress now, and the
/// row of a generation that just completed). A panic in the evolution is the caller's to catch.
pub fn run(job: &Job<'_>, progress: &(dyn Fn(&JobProgress, Option<&GenerationRow>) + Sync)) -> Ran {
    tracing::info!(
        job = %job.id,
        from = %job.spec.from,
        generations = job.spec.generations,
        operator = %job.spec.operator,
        "evolve job started"
    );
    let options = match options(job.spec, job.source, job.threads) {
        Ok(options) => options,
        Err(e) => {
            let e = crate::telemetry::error_chain(&e);
            tracing::warn!(job = %job.id, error = %e, "evolve job failed");
            return Ran::Failed(End::failed(None, e));
        }
    };
    let report = |p: &EvolveProgress| progress(&JobProgress::of(p), p.row.as_ref());
    match evolve_snapshot(job.source, &options, &report, job.cancel) {
        Err(e) => {
            let e = crate::telemetry::error_chain(&e);
            tracing::warn!(job = %job.id, error = %e, "evolve job failed");
            Ran::Failed(End::failed(None, e))
        }
        Ok(outcome) if outcome.cancelled => Ran::Stopped {
            history: outcome.history,
        },
        Ok(outcome) => Ran::Evolved {
            snapshot: Box::new(outcome.snapshot),
            history: outcome.history,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evolve::OperatorName;

    #[test]
    fn the_options_are_the_spec_s_with_its_parsed_structure_and_its_operator() {
        let source = Snapshot::load(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("db_snapshots/human.json"),
        )
        .expect("the shipped human database");
        let mut spec = JobSpec {
            from: "human-gen0".into(),
            generations: 4,
            structure: Some("type2".parse().expect("a structure")),
            seed: 9,
            tolerance: 0.01,
            max_path_deviation_mm: Some(12.0),
            operator: OperatorName::Line,
            hand_blend: None,
            activate: true,
        };
        let o = options(&spec, &source, 3).expect("the line operator");
        assert_eq!(
            (o.generations, o.tolerance, o.threads, o.seed, o.structure),
            (4, 0.01, 3, 9, spec.structure)
        );
        assert!(o.low_priority);
        assert_eq!(o.max_path_deviation_mm, Some(12.0));
        assert_eq!(o.operator, crate::evolve::EvolveOperator::Line);
        spec.operator = OperatorName::Redundancy;
        let o = options(&spec, &source, 3).expect("the redundancy operator");
        assert!(o.operator.keeps_ancestor_hand(), "{:?}", o.operator);
        spec.hand_blend = Some(0.6);
        let o = options(&spec, &source, 3).expect("the redundancy operator with a hand blend");
        assert!(
            matches!(&o.operator, crate::evolve::EvolveOperator::Polish(s) if s.hand_blend == Some(0.6)),
            "{:?}",
            o.operator
        );
        spec.operator = OperatorName::Polish;
        assert!(
            matches!(
                options(&spec, &source, 3),
                Err(EvolveError::HandBlend { .. })
            ),
            "a hand blend with the polish operator"
        );
        spec.hand_blend = None;
        let o = options(&spec, &source, 3).expect("the polish operator");
        assert_eq!(
            o.operator,
            crate::evolve::EvolveOperator::Polish(crate::evolve::PolishSettings::default())
        );
    }
}
