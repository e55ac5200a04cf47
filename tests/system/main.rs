//! System tests: the real binaries as separate processes, each test in its own iceoryx2 domain.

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
