//! The learner process under its own name (same as `rlilc learner`).
use clap::Parser;

fn main() -> std::process::ExitCode {
    rlilc_learner::process::main(rlilc_learner::process::LearnerArgs::parse())
}
