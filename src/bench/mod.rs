//! `rlilc bench ...`: measurements behind the project's claims.
//!
//! `docs/BENCHMARKS.md` explains how to read their tables.

pub mod plan;
pub mod report;
