//! Real faults: a full and a read-only tmpfs, kill -9 at seeded random points, floods
//! under a low `ulimit -n`, and raw sockets for the protocol edges. Each case checks that what the
//! client was told, what the server serves and what a restart comes back with agree.

mod crash;
mod disk;
mod floods;
mod harness;
mod memory;
mod protocol;
mod stderr;
