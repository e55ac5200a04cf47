//! The plant process under its own name (same as `rlilc plant`).
use clap::Parser;

fn main() -> std::process::ExitCode {
    rlilc_plant::process::main(rlilc_plant::process::PlantArgs::parse())
}
