//! The ground-station link: one vehicle host and one ground host, each its own iceoryx2 domain,
//! joined over Zenoh (docs/GROUND.md).
//!
//! The loop (plant and controller) stays on the vehicle; recorder, learner and live view run on
//! the ground. On each side a link process is one more observer of the local domain:
//!
//! - **vehicle side** ([`vehicle`]): takes every vehicle-to-ground stream ([`keys::Downlink`])
//!   off shared memory and puts each sample on Zenoh as its wire bytes; answers the ground's gains
//!   requests (a Zenoh queryable) through the local `gains` service, so the controller's own
//!   acknowledgement travels back.
//! - **ground side** ([`ground`]): publishes what arrives into the ground domain under the same
//!   service names, so the recorder, the learner and the live view run there unchanged; serves
//!   the ground domain's `gains` service by asking the vehicle.
//!
//! The link speaks TLS with mutual authentication by default, with the keys of `rlilc link keys`
//! ([`pki`]), and each side's Zenoh access control lets only the other side's certificate do
//! its part, denying the rest ([`security`]); plain TCP only with `--insecure-plain-tcp`.
//!
//! Each side holds a Zenoh liveliness token and watches the other's ([`health`]): a lost link is
//! named on both sides within the session lease (1 s by default). Nothing in the vehicle's loop
//! waits for the link: the link only subscribes there, polling, and iceoryx2 overwrites what a
//! slow subscriber has not taken. Why an own bridge on the `zenoh` crate and not iceoryx2's Zenoh
//! tunnel: the tunnel carries publish-subscribe and events only, and the gains deployment is
//! request-response with the controller's answer (docs/GROUND.md has the measurements).

pub mod config;
pub mod ground;
pub mod health;
pub mod keys;
pub mod pki;
pub mod security;
pub mod vehicle;

use anyhow::Result;
use rlilc_contract::cli::{Argv, EXIT_FAILURE, EXIT_USAGE, ProcessArgs};
use rlilc_contract::log_line;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// Which host a link process serves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Side {
    /// The vehicle's computer: plant (or bridge) and controller; the link sends their streams.
    Vehicle,
    /// The ground station: recorder, learner, live view; the link brings the streams in.
    Ground,
}

impl Side {
    /// Its name in key expressions and log lines.
    pub fn name(self) -> &'static str {
        match self {
            Side::Vehicle => "vehicle",
            Side::Ground => "ground",
        }
    }

    /// The side across the link.
    pub fn other(self) -> Side {
        match self {
            Side::Vehicle => Side::Ground,
            Side::Ground => Side::Vehicle,
        }
    }
}

/// How the link reaches the other host: Zenoh's own configuration file and pinned endpoints.
#[derive(Debug, Clone, Default, PartialEq, clap::Args)]
pub struct ZenohArgs {
    /// Zenoh configuration file (JSON5, Zenoh's own format), e.g. link/zenoh-vehicle.json5.
    /// --zenoh-listen and --zenoh-connect add to its endpoints; multicast scouting stays off
    /// unless --zenoh-scouting.
    #[arg(long = "zenoh", value_name = "FILE")]
    pub file: Option<PathBuf>,

    /// Listen on this Zenoh endpoint (repeat for several), e.g. tcp/0.0.0.0:7447 on the vehicle.
    #[arg(long = "zenoh-listen", value_name = "ENDPOINT")]
    pub listen: Vec<String>,

    /// Connect to this Zenoh endpoint (repeat for several), e.g. tcp/192.168.1.10:7447 on the
    /// ground; reconnects by itself after a cut.
    #[arg(long = "zenoh-connect", value_name = "ENDPOINT")]
    pub connect: Vec<String>,

    /// Let Zenoh discover peers by multicast scouting (off by default: a link to whichever host
    /// answers on the LAN is not a link you chose).
    #[arg(long = "zenoh-scouting")]
    pub scouting: bool,

    /// The link's key directory (`rlilc link keys DIR`): ca.pem and this side's certificate and
    /// key (vehicle.pem and vehicle.key, or ground.*). Default: link-keys in the working
    /// directory. Settings of a --zenoh file's transport.link.tls take precedence.
    #[arg(long = "link-keys", value_name = "DIR")]
    pub keys: Option<PathBuf>,

    /// Plain TCP instead of mutual TLS: no encryption, no authentication, no access control. Anyone
    /// on the network reads every stream, and anyone who reaches an endpoint can ask for gains
    /// and publish into the ground station (a WARNING line says so). tcp/ endpoints only.
    #[arg(long = "insecure-plain-tcp")]
    pub insecure_plain_tcp: bool,
}

impl ZenohArgs {
    /// These options as command-line words, for a child process.
    pub fn to_args(&self) -> Vec<std::ffi::OsString> {
        let mut args = Vec::new();
        if let Some(file) = &self.file {
            args.push("--zenoh".into());
            args.push(file.into());
        }
        for endpoint in &self.listen {
            args.push(format!("--zenoh-listen={endpoint}").into());
        }
        for endpoint in &self.connect {
            args.push(format!("--zenoh-connect={endpoint}").into());
        }
        if self.scouting {
            args.push("--zenoh-scouting".into());
        }
        if let Some(dir) = &self.keys {
            args.push("--link-keys".into());
            args.push(dir.into());
        }
        if self.insecure_plain_tcp {
            args.push("--insecure-plain-tcp".into());
        }
        args
    }
}

/// The link process, or `rlilc link keys`.
#[derive(Debug, clap::Parser)]
#[command(
    name = "rlilc-link",
    version,
    about,
    long_about = None,
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true
)]
pub struct LinkArgs {
    #[command(subcommand)]
    pub command: Option<LinkCommand>,

    #[command(flatten)]
    pub common: ProcessArgs,

    /// Which host this is: `vehicle` sends the streams and answers gains requests; `ground`
    /// brings them into its own domain and serves the gains service there.
    #[arg(long, value_enum, value_name = "SIDE", required = true)]
    pub side: Option<Side>,

    #[command(flatten)]
    pub zenoh: ZenohArgs,

    /// Milliseconds between two looks at the local streams (vehicle side), 1 to 100: half of it
    /// is the mean delay the link adds.
    #[arg(long, default_value_t = DEFAULT_POLL_MS, value_name = "MS")]
    pub poll_ms: u64,
}

/// What `rlilc link` does besides carrying a vehicle's services.
#[derive(Debug, Clone, PartialEq, Eq, clap::Subcommand)]
pub enum LinkCommand {
    /// Make the link's keys: a certificate authority and a key pair each for the vehicle and the
    /// ground station, every file mode 0600 (the authority's own key is not kept).
    ///
    /// Copy ca.pem, vehicle.pem and vehicle.key to the vehicle, ca.pem, ground.pem and ground.key
    /// to the ground station, into the directory their launches read (--link-keys, default
    /// link-keys). Existing keys are not replaced unless --force. Exit codes: 0 made; 1 a file
    /// could not be written; 2 keys exist already.
    Keys(pki::KeysArgs),
}

/// The vehicle side's poll period [ms]: 1 ms of mean delay for 500 wake-ups a second of a process
/// at nice 10 (1.8-2.5 % of a core with the sends, measured in docs/GROUND.md).
pub const DEFAULT_POLL_MS: u64 = 2;

impl LinkArgs {
    /// The command line that parses back into these options (the launcher starts it with it).
    pub fn to_args(&self) -> Vec<std::ffi::OsString> {
        let Self { command, common, side, zenoh, poll_ms } = self;
        // The launcher starts the link process, never `keys`.
        debug_assert!(command.is_none(), "to_args of `rlilc link keys`");
        let mut args = Argv::of::<Self>()
            .common(common)
            .value("side", side.map(Side::name))
            .value("poll_ms", Some(poll_ms.to_string()))
            .into_args();
        args.extend(zenoh.to_args());
        args
    }

    fn poll(&self) -> Result<Duration, String> {
        if !(1..=100).contains(&self.poll_ms) {
            return Err(format!("invalid value for --poll-ms: must lie in [1, 100], got {}", self.poll_ms));
        }
        Ok(Duration::from_millis(self.poll_ms))
    }
}

/// Entry point: maps failures to exit codes.
pub fn main(args: LinkArgs) -> ExitCode {
    if let Some(LinkCommand::Keys(keys)) = &args.command {
        return make_keys(keys);
    }
    let Some(side) = args.side else {
        log_line!("[link] error: give --side vehicle|ground (or `rlilc link keys DIR`)");
        return ExitCode::from(EXIT_USAGE);
    };
    rlilc_contract::supervise::yield_to_the_loop();
    let (scenario, endpoint) = match args.common.start_process("link", &[]) {
        Ok(v) => v,
        Err(code) => return code,
    };
    let setup = args.poll().and_then(|poll| Ok((poll, config::zenoh_config(&args.zenoh, side)?)));
    let (poll, zenoh_config) = match setup {
        Ok(v) => v,
        Err(e) => {
            log_line!("[link] error: {e}");
            return ExitCode::from(EXIT_USAGE);
        }
    };
    let endpoints = match endpoint.fleet(scenario.fleet.vehicles) {
        Ok(v) => v,
        Err(e) => {
            log_line!("[link] error: {e}");
            return ExitCode::from(EXIT_USAGE);
        }
    };
    if args.zenoh.insecure_plain_tcp {
        log_line!("[link] {}", security::PLAIN_TCP_WARNING);
    } else {
        log_line!(
            "[link] {} side: mutual TLS; only the certificate named {} of the link's authority is let in, and only for \
             its part (access control, default deny)",
            side.name(),
            pki::common_name(side.other())
        );
    }
    let result = match side {
        Side::Vehicle => vehicle::run(&endpoints, zenoh_config, poll),
        Side::Ground => ground::run(&endpoints, zenoh_config, poll),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            log_line!("[link] error: {e:#}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}

/// `rlilc link keys`: says what was written where, and which files go to which host.
fn make_keys(args: &pki::KeysArgs) -> ExitCode {
    match pki::make_keys(&args.dir, args.force) {
        Ok(_) => {
            let dir = args.dir.display();
            log_line!(
                "[link] keys made in {dir} (mode 0600; valid {} days): a new authority (ca.pem; its own key is not \
                 kept) and a pair each for the vehicle (vehicle.pem, vehicle.key) and the ground station (ground.pem, \
                 ground.key). Copy ca.pem and vehicle.* to the vehicle, ca.pem and ground.* to the ground station, \
                 into the directory their launches read (--link-keys, default {}).",
                pki::VALID_DAYS,
                pki::DEFAULT_DIR
            );
            ExitCode::SUCCESS
        }
        Err(e @ pki::KeysError::Exists(_)) => {
            log_line!("[link] error: {e}");
            ExitCode::from(EXIT_USAGE)
        }
        Err(e) => {
            log_line!("[link] error: {e}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}

/// Opens the Zenoh session, naming what to check when it fails.
fn open_session(config: zenoh::Config) -> Result<zenoh::Session> {
    use zenoh::Wait;
    zenoh::open(config).wait().map_err(|e| {
        anyhow::anyhow!(
            "open the Zenoh session: {e} (is a --zenoh-listen endpoint already taken? are the --link-keys files \
             PEM certificates and keys of `rlilc link keys`?)"
        )
    })
}

/// Says a change of the link in the log, in the words of `side`.
fn log_change(side: Side, vehicle: &str, change: health::Change) {
    use health::Change;
    let (other, meanwhile, ended) = match side {
        Side::Vehicle => (
            "the ground station",
            "the vehicle flies on, its streams are not delivered until the link is back",
            "the ground station left after the run",
        ),
        Side::Ground => (
            "the vehicle",
            "nothing arrives until it is back (the vehicle flies on by itself)",
            "the vehicle's link ended with its run",
        ),
    };
    let s = |d: std::time::Duration| d.as_secs_f64();
    match change {
        Change::Up => log_line!("[link] {vehicle}: {other} is connected"),
        Change::Back(away) => log_line!("[link] {vehicle}: link to {other} back after {:.1} s", s(away)),
        Change::Lost(up) => {
            log_line!("[link] {vehicle}: link to {other} LOST after {:.1} s up; {meanwhile}", s(up))
        }
        Change::Ended(up) => log_line!("[link] {vehicle}: {ended}, after {:.1} s up", s(up)),
    }
}

/// This side's liveliness token for a vehicle, and a watch on the other side's: `changed(true)`
/// when it appears (or is there already), `changed(false)` when it goes, called on Zenoh's
/// threads. Both are undeclared when dropped.
fn declare_presence(
    session: &zenoh::Session,
    endpoint: &rlilc_contract::services::Endpoint,
    side: Side,
    changed: impl Fn(bool) + Send + Sync + 'static,
) -> Result<PresenceDeclarations> {
    use zenoh::Wait;
    let token = session
        .liveliness()
        .declare_token(keys::presence(endpoint, side))
        .wait()
        .map_err(|e| anyhow::anyhow!("declare the {} side's liveliness token: {e}", side.name()))?;
    let watch = session
        .liveliness()
        .declare_subscriber(keys::presence(endpoint, side.other()))
        .history(true)
        .callback(move |sample| changed(sample.kind() == zenoh::sample::SampleKind::Put))
        .wait()
        .map_err(|e| anyhow::anyhow!("watch the {} side's liveliness token: {e}", side.other().name()))?;
    Ok(PresenceDeclarations { _token: token, _watch: watch })
}

/// A side's liveliness token and its watch on the other side's ([`declare_presence`]), held for
/// their Drop.
#[derive(Debug)]
struct PresenceDeclarations {
    _token: zenoh::liveliness::LivelinessToken,
    _watch: zenoh::pubsub::Subscriber<()>,
}

#[cfg(test)]
mod tests {
    use super::LinkArgs;

    #[test]
    fn the_launchers_command_line_parses_back() {
        rlilc_contract::cli::assert_parses_back::<LinkArgs>(
            &[
                "--side",
                "ground",
                "--zenoh-connect",
                "tls/127.0.0.1:7447",
                "--poll-ms",
                "5",
                "--link-keys",
                "k",
            ],
            LinkArgs::to_args,
        );
        rlilc_contract::cli::assert_parses_back::<LinkArgs>(
            &[
                "--side",
                "vehicle",
                "--zenoh",
                "z.json5",
                "--zenoh-listen",
                "tcp/0.0.0.0:7447",
                "--zenoh-scouting",
                "--insecure-plain-tcp",
            ],
            LinkArgs::to_args,
        );
    }

    #[test]
    fn keys_is_a_command_of_its_own_and_the_link_needs_a_side() {
        use super::{LinkCommand, pki::KeysArgs};
        use clap::Parser;
        let keys = LinkArgs::try_parse_from(["x", "keys", "/tmp/k", "--force"]).unwrap();
        assert_eq!(keys.command, Some(LinkCommand::Keys(KeysArgs { dir: "/tmp/k".into(), force: true })));
        let default = LinkArgs::try_parse_from(["x", "keys"]).unwrap();
        assert_eq!(
            default.command,
            Some(LinkCommand::Keys(KeysArgs { dir: "link-keys".into(), force: false }))
        );
        let err = LinkArgs::try_parse_from(["x", "--poll-ms", "5"]).unwrap_err();
        assert!(err.to_string().contains("--side"), "{err}");
    }
}
