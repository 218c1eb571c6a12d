//! `structure search` on the shipped human snapshot: the answer meets its bounds, no smaller candidate
//! tried does, and impossible bounds give no answer.

use std::path::Path;

use evomotion::report::search::{SearchBounds, candidate_specs, search};
use evomotion::snapshot::Snapshot;

#[test]
fn the_answer_is_the_smallest_candidate_within_bounds() {
    let from = Snapshot::load(Path::new("db_snapshots/human.json")).unwrap();
    let bounds = SearchBounds {
        max_rms: 0.2,
        max_torque_ratio: 1.1,
        max_jerk_ratio: 1.5,
    };
    let (outcome, answer) = search(&from, bounds).unwrap();
    assert_eq!(outcome.candidates.len(), candidate_specs().len());
    let g = &outcome.general;
    let ok = |r: &evomotion::report::StructureRow| {
        r.failed == 0
            && r.answered == g.answered
            && r.similarity_rms <= bounds.max_rms
            && r.torque_cost <= bounds.max_torque_ratio * g.torque_cost
            && r.squared_jerk_cost <= bounds.max_jerk_ratio * g.squared_jerk_cost
    };
    for w in outcome.candidates.windows(2) {
        assert!(
            (w[0].row.primitives, w[0].row.bytes) <= (w[1].row.primitives, w[1].row.bytes),
            "sorted smallest first"
        );
    }
    for c in &outcome.candidates {
        assert_eq!(c.within_bounds, ok(&c.row), "{}", c.row.structure);
    }
    let i = outcome.chosen.expect("some candidate fits these bounds");
    let chosen = &outcome.candidates[i].row;
    assert!(ok(chosen));
    assert!(outcome.candidates[..i].iter().all(|c| !ok(&c.row)));
    let snap = answer.unwrap();
    assert_eq!(snap.database().spec().to_string(), chosen.structure);
    assert_eq!(snap.database().len(), chosen.primitives);
    assert!(chosen.primitives < from.database().len());

    // no clustered structure reproduces the general motions exactly
    let (none, answer) = search(
        &from,
        SearchBounds {
            max_rms: 0.0,
            ..bounds
        },
    )
    .unwrap();
    assert!(none.chosen.is_none() && answer.is_none());
}
