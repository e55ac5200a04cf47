//! `rlilc`: the launcher and the user-facing command line of the pipeline.
//!
//! The control logic lives in the workspace's libraries (`rlilc-plant`, `rlilc-controller`,
//! ...); this crate starts and supervises their processes ([`launch`]), and hosts the
//! subcommands that analyse runs. [`cli`] is the whole command line; `rlilc bench` runs the
//! `rlilc-bench` library.

pub mod cli;
pub mod compare;
pub mod contract_export;
pub mod integrations;
pub mod launch;
pub mod plant_check;
pub mod replay;
pub mod suite;
pub mod summary;
