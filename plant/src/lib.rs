//! The plant: the paper's quadrotor and the process that owns the clock.
//!
//! - [`model`]: the 6-DOF equations, mixer and forward-Euler step (`SPEC.md` section 2).
//! - [`sim`]: the simulated vehicle with seeded noise, shared by the process and the twin.
//! - [`physics`]: what a true vehicle has beyond the model: rotor lag, delays, drag, wind.
//! - [`failsafe`]: what the plant flies when commands go stale.
//! - [`vehicle`]: what the process flies: the simulator, or a bridge's vehicle.
//! - [`sequencer`]: the contract around a vehicle: which commands count, failsafe, the states
//!   published, the reset handshake, loop statistics.
//! - [`process`]: the plant process: clocks, waiting and the ports around the sequencer.

pub mod failsafe;
pub mod model;
pub mod physics;
pub mod process;
pub mod sequencer;
pub mod sim;
pub mod vehicle;
