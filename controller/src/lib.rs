//! The controller: control laws (pure, allocation-free per step, unaware of any transport) and
//! the controller process.
//!
//! - [`feedback`]: PID and sliding-mode position loops over one attitude loop (`SPEC.md` 4, 6).
//! - [`ilc`]: the PD-type learning feedforward (`SPEC.md` 5); [`qfilter`]: its zero-phase filter.
//! - [`controller`]: the task: reference, law, feedforward memory, iterations, metrics.
//! - [`process`]: the controller process around it.

pub mod controller;
pub mod feedback;
pub mod ilc;
pub mod persist;
pub mod process;
pub mod qfilter;

pub use controller::{Controller, GainsRefused, LearningState};
