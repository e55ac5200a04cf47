//! The contract every rlilc process shares.
//!
//! - [`wire`]: the `#[repr(C)]` shared-memory messages (state, command, reset, reports, gains);
//!   [`layout`]: their byte layout as data, for bindings in other languages.
//! - [`services`]: service names under one versioned prefix, one QoS per service.
//! - [`config`]: the scenario (TOML), with the paper's values compiled in.
//! - [`trajectory`], [`metrics`]: the reference and how tracking is scored, for everyone alike.
//! - [`random`]: counter-based seeded noise, identical in every process.
//! - [`clock`], [`signals`], [`wait`]: time stamps, clean stops, waiting strategies.
//! - [`supervise`]: child processes tied to their parent, and CPU placement, for whoever starts
//!   others (the launcher, plant-check, the benchmarks); [`steal`]: the time a hypervisor took
//!   from the CPUs, reported beside the loop's tail.
//! - [`log`]: status lines on the stderr the launcher's children share, never interleaved, and
//!   the one escape of control characters for a file's strings on a terminal.
//! - [`limits`]: the bound past which an input is refused rather than clipped (the plant's
//!   commands, a state file's feedforward).
//! - [`domain`]: the one file of a domain iceoryx2 leaves open to other users, refused when
//!   foreign, made owner-only when the launch's own.
//! - [`commander`]: the launch's commander key, without which a launched plant refuses a reset.
//! - [`checksum`]: scenario fingerprints and file checksums for the state files.
//! - [`gaps`]: sequence checking; every lost sample is counted (recorder, ground link).
//!
//! ```
//! use rlilc_contract::{config::Scenario, trajectory};
//! let scenario = Scenario::default();
//! assert_eq!(scenario.horizon_samples(), 6000);
//! let p = trajectory::evaluate(&scenario.trajectory, 30.0).position_m;
//! assert!((p[0] - 72.0).abs() < 1e-9);
//! ```
#![deny(missing_docs)]

pub mod checksum;
pub mod cli;
pub mod clock;
pub mod commander;
pub mod config;
pub mod domain;
pub mod gains_file;
pub mod gaps;
pub mod layout;
pub mod limits;
pub mod log;
pub mod metrics;
pub mod random;
pub mod services;
pub mod signals;
pub mod steal;
pub mod supervise;
pub mod trajectory;
pub mod wait;
pub mod wire;
