//! The requests of the generation benchmark (`benches/generate.rs`) and of its callgrind loop
//! (`examples/profile_loop.rs`), so both measure the same work: the snapshot's conditions shifted by
//! (+2, −2, +1) cm (so none sits on a condition), 1 s at 100 Hz, those the snapshot answers.

use evomotion::generate::{GenerateRequest, generate};
use evomotion::snapshot::Snapshot;

/// One request per primitive of `snapshot`, kept when it is answered.
pub fn requests(snapshot: &Snapshot, optimize: bool) -> Vec<GenerateRequest> {
    snapshot
        .database()
        .primitives()
        .iter()
        .map(|p| {
            let c = p.condition();
            let mut request = GenerateRequest::to_target([c[0] + 0.02, c[1] - 0.02, c[2] + 0.01]);
            request.duration = Some(1.0);
            request.rate_hz = Some(100.0);
            request.optimize = optimize;
            request
        })
        .filter(|r| generate(snapshot, r).is_ok())
        .collect()
}
