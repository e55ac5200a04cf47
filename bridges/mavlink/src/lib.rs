//! rlilc over MAVLink: the plant that flies a PX4 vehicle in offboard mode for the controller,
//! and a vehicle simulator that behaves like one, so the bridge is tested end to end without PX4.
//!
//! - [`convert`]: attitude quaternions, normalised thrust, frames (pure).
//! - [`link`]: one MAVLink connection: telemetry, heartbeat, commands and parameters.
//! - [`watch`]: what the bridge watches on the vehicle the whole time (pure).
//! - [`bridge`]: `rlilc bridge mavlink`, the plant ([`bridge::MavVehicle`] in the plant process).
//! - [`vehicle`]: the PX4-like vehicle (pure: messages in, messages out, one step at a time).
//! - [`sim`]: `rlilc sim mavlink`, that vehicle on a UDP socket in real time.

pub mod bridge;
pub mod convert;
pub mod link;
pub mod sim;
pub mod vehicle;
pub mod watch;
