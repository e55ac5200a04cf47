//! System tests: the real binaries as separate processes, each test in its own iceoryx2 domain.
//!
//! A test of an optional integration (live.rs: `live`; ground.rs: `link`) is ignored in a build
//! without its feature, by name and saying which feature it needs, never passed: `cargo test
//! --workspace --all-features` (CI) runs every test.

mod util;

mod bench;
mod cli;
mod closed_loop;
mod failures;
mod faults;
mod fleet;
mod ground;
mod learning;
mod live;
mod mavlink;
mod plant_swap;
mod recorder;
mod validation;
