//! Fuzz target: the snapshot parser must refuse or accept any bytes, never panic or hang.

#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = evomotion::snapshot::Snapshot::from_json_bytes(data);
});
