//! The optional integrations, each a cargo feature of this crate: `live`, the live view
//! (`rlilc-live`, the Foxglove SDK on tokio), and `link`, the ground link (`rlilc-link`, Zenoh).
//! Between them they are about half of the tree's packages and most of a clean build's time,
//! and neither the main job nor any analysis needs them, so the default build leaves them out.
//!
//! A build without one still knows its commands and options (`rlilc live`, `rlilc link`,
//! `launch --live`, `launch --side` and the `--zenoh` options), so `--help` shows them to be
//! found, and refuses them with one line naming the feature ([`LIVE_OFF`], [`LINK_OFF`]; exit 2,
//! [`rlilc_contract::cli::EXIT_USAGE`]) before anything starts. The types below stand in for the integration's own
//! argument types in such a build only for that: they carry what the command line said, and
//! nothing runs with them.

use std::process::ExitCode;

/// Why a build without the `live` feature refuses the live view.
pub const LIVE_OFF: &str = "the live view (rlilc live, launch --live) is not in this build; rebuild with \
                            `cargo build --release --features live`";

/// Why a build without the `link` feature refuses the ground link.
pub const LINK_OFF: &str = "the ground link (rlilc link, launch --side, the --zenoh options, --link-keys, \
                            --insecure-plain-tcp) is not in this \
                            build; rebuild with `cargo build --release --features link`";

#[cfg(feature = "live")]
pub use rlilc_live::{DEFAULT_LISTEN, LiveArgs};

#[cfg(feature = "link")]
pub use rlilc_link::{LinkArgs, Side, ZenohArgs};

#[cfg(not(feature = "live"))]
pub use absent::{DEFAULT_LISTEN, NotBuilt as LiveArgs};

#[cfg(not(feature = "link"))]
pub use absent::{NotBuilt as LinkArgs, Side, ZenohArgs};

/// `rlilc live`.
#[cfg(feature = "live")]
pub fn live(args: LiveArgs) -> ExitCode {
    rlilc_live::main(args)
}

/// `rlilc live` in a build without the live view: refused, naming the feature.
#[cfg(not(feature = "live"))]
pub fn live(_: LiveArgs) -> ExitCode {
    refuse(LIVE_OFF)
}

/// `rlilc link`.
#[cfg(feature = "link")]
pub fn link(args: LinkArgs) -> ExitCode {
    rlilc_link::main(args)
}

/// `rlilc link` in a build without the ground link: refused, naming the feature.
#[cfg(not(feature = "link"))]
pub fn link(_: LinkArgs) -> ExitCode {
    refuse(LINK_OFF)
}

#[cfg(not(all(feature = "live", feature = "link")))]
fn refuse(why: &str) -> ExitCode {
    rlilc_contract::log_line!("rlilc: {why}");
    ExitCode::from(rlilc_contract::cli::EXIT_USAGE)
}

/// What a build without an integration parses in its place.
#[cfg(not(all(feature = "live", feature = "link")))]
mod absent {
    /// A subcommand this build lacks: its arguments are taken whole and not parsed, since the
    /// command is refused whatever they say.
    #[derive(Debug, Clone, clap::Args)]
    pub struct NotBuilt {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
        pub args: Vec<std::ffi::OsString>,
    }

    /// What a bare `launch --live` means in a build without the live view, which refuses it with
    /// or without a value.
    #[cfg(not(feature = "live"))]
    pub const DEFAULT_LISTEN: &str = "";

    /// `--side` (`rlilc_link::Side` with the `link` feature): parsed so that the launch can refuse
    /// it by name.
    #[cfg(not(feature = "link"))]
    #[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
    pub enum Side {
        /// The vehicle's computer (needs the `link` feature).
        Vehicle,
        /// The ground station (needs the `link` feature).
        Ground,
    }

    /// The `--zenoh` options (`rlilc_link::ZenohArgs` with the `link` feature): parsed so that
    /// the launch can refuse them by name, not as unknown options.
    #[cfg(not(feature = "link"))]
    #[derive(Debug, Clone, Default, PartialEq, clap::Args)]
    pub struct ZenohArgs {
        /// Zenoh configuration file of the link (needs the `link` feature).
        #[arg(long = "zenoh", value_name = "FILE")]
        pub file: Option<std::path::PathBuf>,
        /// A Zenoh endpoint the link listens on (needs the `link` feature).
        #[arg(long = "zenoh-listen", value_name = "ENDPOINT")]
        pub listen: Vec<String>,
        /// A Zenoh endpoint the link connects to (needs the `link` feature).
        #[arg(long = "zenoh-connect", value_name = "ENDPOINT")]
        pub connect: Vec<String>,
        /// Multicast scouting for the link (needs the `link` feature).
        #[arg(long = "zenoh-scouting")]
        pub scouting: bool,
        /// The link's key directory (needs the `link` feature).
        #[arg(long = "link-keys", value_name = "DIR")]
        pub keys: Option<std::path::PathBuf>,
        /// Plain TCP for the link (needs the `link` feature).
        #[arg(long = "insecure-plain-tcp")]
        pub insecure_plain_tcp: bool,
    }
}

/// A build without an integration: its commands and options parse and are refused, naming the
/// feature. (With the feature, the system tests run them. CI lints these and leaves running them
/// to a local `cargo test -p rlilc --lib integrations`: see `.ci/run`.)
#[cfg(all(test, not(all(feature = "live", feature = "link"))))]
mod tests {
    use crate::cli::{Cli, Command, run};
    use crate::launch::{LaunchError, launch};
    use clap::Parser;
    use std::process::ExitCode;

    fn cli(words: &[&str]) -> Cli {
        Cli::try_parse_from(words).unwrap_or_else(|e| panic!("{words:?}: {e}"))
    }

    /// Why `rlilc launch WORDS` is refused, checked before anything starts.
    fn launch_refusal(words: &[&str]) -> String {
        let all: Vec<&str> = ["rlilc", "launch"].iter().chain(words).copied().collect();
        let Some(Command::Launch(args)) = cli(&all).command else { panic!("{all:?} is a launch") };
        match launch(&args) {
            Err(LaunchError::Usage(why)) => why,
            other => panic!("{all:?} should be refused as usage, got {other:?}"),
        }
    }

    #[cfg(not(feature = "live"))]
    #[test]
    fn a_build_without_live_refuses_the_live_view_naming_the_feature() {
        assert_eq!(run(cli(&["rlilc", "live", "--listen", "127.0.0.1:0"])), ExitCode::from(2));
        for live in [&["--live"][..], &["--live", "127.0.0.1:0"], &["--live=0.0.0.0:8765", "--no-learner"]] {
            assert_eq!(launch_refusal(live), super::LIVE_OFF, "{live:?}");
        }
        assert_eq!(run(cli(&["rlilc", "launch", "--live"])), ExitCode::from(2));
    }

    #[cfg(not(feature = "link"))]
    #[test]
    fn a_build_without_link_refuses_the_ground_link_naming_the_feature() {
        assert_eq!(run(cli(&["rlilc", "link", "--side", "ground"])), ExitCode::from(2));
        assert_eq!(run(cli(&["rlilc", "link", "keys", "link-keys"])), ExitCode::from(2));
        for link in [
            &["--side", "vehicle", "--clock", "realtime"][..],
            &["--side", "ground"],
            &["--zenoh-connect", "tcp/127.0.0.1:7447"],
            &["--zenoh", "link/zenoh-vehicle.json5"],
            &["--link-keys", "link-keys"],
            &["--insecure-plain-tcp"],
        ] {
            assert_eq!(launch_refusal(link), super::LINK_OFF, "{link:?}");
        }
        assert_eq!(run(cli(&["rlilc", "launch", "--side", "vehicle"])), ExitCode::from(2));
    }
}
