//! The MAVLink bridge plant under its own name (same as `rlilc bridge mavlink`), for
//! `--plant-exe` in `rlilc launch` and `rlilc plant-check`.
use clap::Parser;

fn main() -> std::process::ExitCode {
    rlilc_mavlink::bridge::main(rlilc_mavlink::bridge::BridgeArgs::parse())
}
