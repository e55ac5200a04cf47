//! The controller process under its own name (same as `rlilc controller`).
use clap::Parser;

fn main() -> std::process::ExitCode {
    rlilc_controller::process::main(rlilc_controller::process::ControllerArgs::parse())
}
