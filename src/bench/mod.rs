//! `rlilc bench ...`: measurements behind the project's claims.
//!
//! `docs/BENCHMARKS.md` explains how to read their tables.

pub mod floor;
pub mod link;
pub mod plan;
pub mod report;
pub mod sys;
