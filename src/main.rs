use clap::Parser;

fn main() -> std::process::ExitCode {
    rlilc::cli::run(rlilc::cli::Cli::parse())
}
