//! System tests: the real binaries as separate processes, each test in its own iceoryx2 domain.

mod util;

mod cli;
mod closed_loop;
mod failures;
mod recorder;
