//! The controller: control laws (pure, allocation-free per step, unaware of any transport) and
//! the controller process.
//!
//! - [`feedback`]: PID and sliding-mode position loops over one attitude loop (`SPEC.md` 4, 6).
//! - [`ilc`]: the learning feedforward (`SPEC.md` 5); [`qfilter`]: its zero-phase filter;
//!   [`model`]: the lifted model of the closed loop; [`norm_optimal`]: the model-based law on it;
//!   [`certificate`]: the convergence bound of a law and its gains, on the model and on the
//!   plants the scenario declares; [`identify`]: the loop delay from flown data.
//! - [`controller`]: the task: reference, law, feedforward memory, iterations, metrics.
//! - [`sequencer`]: the run around it: iterations, the reset handshake, holding, whose states
//!   count.
//! - [`process`]: the controller process: the ports around the sequencer.

pub mod certificate;
pub mod controller;
pub mod feedback;
pub mod identify;
pub mod ilc;
pub mod model;
pub mod norm_optimal;
pub mod persist;
pub mod process;
pub mod qfilter;
pub mod sequencer;

pub use controller::{Controller, GainsRefused, LearningState};
