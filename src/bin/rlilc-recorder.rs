//! The recorder process under its own name (same as `rlilc recorder`).
use clap::Parser;

fn main() -> std::process::ExitCode {
    rlilc_recorder::process::main(rlilc_recorder::process::RecorderArgs::parse())
}
