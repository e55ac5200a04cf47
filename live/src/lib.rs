//! The live view: the pipeline's channels, as they are published, streamed to Foxglove over its
//! WebSocket protocol (the `foxglove` SDK's server). Foxglove connects to `ws://HOST:PORT` and
//! sees the same channels, names and JSON Schemas as in a recording (`/state`, `/command`, ...;
//! `/<vehicle>/state` and so on for a fleet), with the same log times (the recording's time
//! base, `rlilc_recorder::timebase`) and the same 3D scene (`/transforms`, `/scene`:
//! `rlilc_recorder::scene`), so a layout made for a recording works live.
//!
//! Like the recorder it only subscribes: nothing in the loop waits for it. It wakes every
//! [`POLL`], takes what came, and hands each message to the server, which sends it to the
//! clients subscribed to that channel (none: nothing is encoded). It runs at nice 10, so a loop
//! process waking on its CPU preempts it. What a slow client cannot take the server drops (its
//! backlog is bounded), and what this process misses between polls is lost to the view only:
//! the view is for watching, the recording for keeping.

use anyhow::{Context as _, Result};
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};
use rlilc_contract::cli::{Argv, EXIT_FAILURE, ProcessArgs};
use rlilc_contract::clock::now_ns;
use rlilc_contract::config::Scenario;
use rlilc_contract::log_line;
use rlilc_contract::services::{Depth, Endpoint, IpcContext, IpcError, Payload, Services, Subscriber};
use rlilc_contract::signals;
use rlilc_contract::trajectory::ReferenceTable;
use rlilc_contract::wire::*;
use rlilc_recorder::channels::{Recorded, Topic};
use rlilc_recorder::json::Record;
use rlilc_recorder::scene::{Scene, SceneMessage};
use rlilc_recorder::timebase::{RunClock, TimeBase};
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

/// How often the view takes samples off the wire: two states per channel and wake-up at 100 Hz,
/// few wake-ups beside the loop.
pub const POLL: Duration = Duration::from_millis(20);

/// The live view process.
#[derive(Debug, clap::Parser)]
#[command(name = "rlilc-live", version, about, long_about = None)]
pub struct LiveArgs {
    #[command(flatten)]
    pub common: ProcessArgs,

    /// Where the WebSocket server listens, HOST:PORT (port 0: any free port, logged). Foxglove
    /// connects to ws://HOST:PORT. Anyone who reaches the port sees the pipeline, so a host other
    /// than a loopback address (127.0.0.1, ::1, localhost) is refused unless --expose is given.
    #[arg(long, default_value = DEFAULT_LISTEN, value_name = "HOST:PORT")]
    pub listen: String,

    /// Serve on a non-loopback --listen address (0.0.0.0, a LAN address, a host name): every
    /// channel of the pipeline, read-only, to anyone who can reach it, with no authentication
    /// or encryption. Said in a WARNING line when the server starts.
    #[arg(long)]
    pub expose: bool,
}

/// The names of the two options that set where the view listens and allow it off this
/// machine, as the command the user typed calls them (`rlilc live` or `launch`).
#[derive(Debug, Clone, Copy)]
pub struct ListenOptions {
    /// `--listen` (`rlilc live`) or `--live` (`launch`).
    pub listen: &'static str,
    /// `--expose` (`rlilc live`) or `--live-expose` (`launch`).
    pub expose: &'static str,
}

/// `rlilc live`'s option names.
pub const LIVE_OPTIONS: ListenOptions = ListenOptions { listen: "--listen", expose: "--expose" };

/// What the view serves, for the refusal and the warning: every channel, read-only (it only
/// subscribes; Foxglove's publishing, parameters, services and asset requests are not offered).
const EXPOSED: &str = "every channel of the pipeline (states, commands, references and errors, loop statistics, \
                       iteration reports, gains, learner progress, 3D scene), read-only, with no authentication or encryption";

/// True when `host` is this machine only: a loopback address (127.0.0.0/8, ::1) or `localhost`.
/// Any other name may resolve to an address others reach.
pub fn is_loopback(host: &str) -> bool {
    host.eq_ignore_ascii_case("localhost")
        || host.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

/// Checks where the view is to listen: `HOST:PORT` ([`parse_listen`]) on a loopback address,
/// or anywhere else only when `expose` was given. Returns the host and port; the error names
/// the options.
pub fn check_listen(listen: &str, expose: bool, options: ListenOptions) -> Result<(String, u16), String> {
    let (host, port) = parse_listen(listen).map_err(|e| format!("{} {e}", options.listen))?;
    if !is_loopback(&host) && !expose {
        return Err(format!(
            "{} {listen:?} is not a loopback address: the live view would serve {EXPOSED} to anyone who can \
             reach it. Add {} to mean that, or listen on {DEFAULT_LISTEN}",
            options.listen, options.expose
        ));
    }
    Ok((host, port))
}

/// The warning line of a view listening off this machine (`None` on a loopback address).
pub fn exposure_warning(host: &str, port: u16, channels: &str) -> Option<String> {
    (!is_loopback(host)).then(|| {
        format!(
            "[live] WARNING: exposed on ws://{host}:{port}: {EXPOSED} ({channels}), to anyone who can reach it"
        )
    })
}

/// Foxglove's usual port, on this machine only.
pub const DEFAULT_LISTEN: &str = "127.0.0.1:8765";

impl LiveArgs {
    /// The command line that parses back into these options (the launcher starts it with it).
    pub fn to_args(&self) -> Vec<std::ffi::OsString> {
        let Self { common, listen, expose } = self;
        Argv::of::<Self>().common(common).value("listen", Some(listen)).flag("expose", *expose).into_args()
    }
}

/// `HOST:PORT` split, the port a number; the error says what is wrong with it (the caller
/// names the option).
pub fn parse_listen(listen: &str) -> Result<(String, u16), String> {
    let (host, port) = listen
        .rsplit_once(':')
        .ok_or_else(|| format!("{listen:?}: expected HOST:PORT, e.g. {DEFAULT_LISTEN}"))?;
    let port = port.parse().map_err(|_| format!("{listen:?}: the port must be 0 to 65535"))?;
    if host.is_empty() {
        return Err(format!("{listen:?}: the host is missing, e.g. {DEFAULT_LISTEN}"));
    }
    Ok((host.trim_start_matches('[').trim_end_matches(']').to_string(), port))
}

/// Entry point: maps failures to exit codes.
pub fn main(args: LiveArgs) -> ExitCode {
    rlilc_contract::supervise::yield_to_the_loop();
    let (scenario, endpoint) = match args.common.start_process("live", &[]) {
        Ok(v) => v,
        Err(code) => return code,
    };
    let (host, port) = match check_listen(&args.listen, args.expose, LIVE_OPTIONS) {
        Ok(v) => v,
        Err(e) => {
            log_line!("[live] error: {e}");
            return ExitCode::from(rlilc_contract::cli::EXIT_USAGE);
        }
    };
    match run(&scenario, &endpoint, &host, port) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            log_line!("[live] error: {e:#}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}

/// A channel of the server, with the recording's name and schema.
fn advertise(topic: Topic, vehicle: Option<&str>, ctx: &Arc<Context>) -> Result<Arc<RawChannel>> {
    let schema = topic.schema().to_string().into_bytes();
    let name = topic.channel(vehicle);
    ChannelBuilder::new(&name)
        .message_encoding("json")
        .schema(Schema::new(topic.schema_name(), "jsonschema", schema))
        .context(ctx)
        .build_raw()
        .with_context(|| format!("advertise {name}"))
}

/// Hands `message` to the channel's clients at `log_ns`, if it has any (nothing is encoded
/// otherwise).
fn send<R: Record>(channel: &RawChannel, message: &R, log_ns: u64, buf: &mut Vec<u8>) {
    if channel.has_sinks() {
        buf.clear();
        message.encode(buf);
        channel.log_with_meta(buf, PartialMetadata { log_time: Some(log_ns) });
    }
}

/// One recorded topic of one vehicle: its subscriber and the server's channel.
struct Feed<T: Payload> {
    subscriber: Subscriber<T>,
    channel: Arc<RawChannel>,
}

impl<T: Payload + Copy + Recorded> Feed<T> {
    fn open(
        stream: &rlilc_contract::services::Stream<T>,
        vehicle: Option<&str>,
        ctx: &Arc<Context>,
    ) -> Result<Self> {
        let channel = advertise(T::TOPIC, vehicle, ctx)?;
        Ok(Self { subscriber: stream.subscriber(Depth::Every)?, channel })
    }

    /// Takes every queued sample and hands it to the server at its time on `clock` (the
    /// recording's time base), and to `then` with that time; the number taken.
    fn forward(
        &self,
        clock: &mut RunClock,
        buf: &mut Vec<u8>,
        mut then: impl FnMut(&T, u64),
    ) -> Result<usize, IpcError> {
        // One receive time per poll and channel, as the recorder takes it.
        let received_ns = now_ns();
        let mut taken = 0;
        while let Some(sample) = self.subscriber.receive().ipc(|| format!("receive {}", T::TOPIC.name()))? {
            taken += 1;
            let log_ns = clock.stamp(received_ns, &*sample).log_ns;
            send(&self.channel, &*sample, log_ns, buf);
            then(&sample, log_ns);
        }
        Ok(taken)
    }
}

/// Every feed of one vehicle, its clock and its 3D scene.
struct VehicleFeeds {
    state: Feed<State>,
    command: Feed<Command>,
    tracking: Feed<Tracking>,
    loop_stats: Feed<LoopStats>,
    iteration_report: Feed<IterationReport>,
    current_gains: Feed<CurrentGains>,
    learner_progress: Feed<LearnerProgress>,
    transforms: Arc<RawChannel>,
    scene_channel: Arc<RawChannel>,
    clock: RunClock,
    scene: Scene,
    /// What a state added to the scene, and its encoding; reused.
    scene_out: Vec<SceneMessage>,
    scene_buf: Vec<u8>,
}

impl VehicleFeeds {
    fn open(
        services: &Services,
        scenario: &Scenario,
        vehicle: Option<&str>,
        ctx: &Arc<Context>,
    ) -> Result<Self> {
        // The state subscriber last: the launcher takes its appearance as "the view is up".
        let command = Feed::open(&services.command, vehicle, ctx)?;
        let tracking = Feed::open(&services.tracking, vehicle, ctx)?;
        let loop_stats = Feed::open(&services.loop_stats, vehicle, ctx)?;
        let iteration_report = Feed::open(&services.iteration_report, vehicle, ctx)?;
        let current_gains = Feed::open(&services.current_gains, vehicle, ctx)?;
        let learner_progress = Feed::open(&services.learner_progress, vehicle, ctx)?;
        let transforms = advertise(Topic::Transforms, vehicle, ctx)?;
        let scene_channel = advertise(Topic::Scene, vehicle, ctx)?;
        let reference =
            ReferenceTable::new(&scenario.trajectory, scenario.timing.dt_s, scenario.horizon_samples());
        let state = Feed::open(&services.state, vehicle, ctx)?;
        Ok(Self {
            state,
            command,
            tracking,
            loop_stats,
            iteration_report,
            current_gains,
            learner_progress,
            transforms,
            scene_channel,
            clock: RunClock::new(TimeBase::of_run(scenario.timing.clock, scenario.timing.dt_s)),
            scene: Scene::new(reference.points(), vehicle),
            scene_out: Vec::new(),
            scene_buf: Vec::with_capacity(2048),
        })
    }

    fn forward(&mut self, buf: &mut Vec<u8>) -> Result<usize, IpcError> {
        let Self {
            state,
            command,
            tracking,
            loop_stats,
            iteration_report,
            current_gains,
            learner_progress,
            transforms,
            scene_channel,
            clock,
            scene,
            scene_out,
            scene_buf,
        } = self;
        // The scene is fed every state (it keeps the paths), and sends only to subscribed clients.
        let states = state.forward(clock, buf, |state, log_ns| {
            scene.on_state(state, log_ns, scene_out);
            for m in scene_out.drain(..) {
                match m {
                    SceneMessage::Transform(t) => send(transforms, &t, log_ns, scene_buf),
                    SceneMessage::Update(u) => send(scene_channel, &u, log_ns, scene_buf),
                }
            }
        })?;
        Ok(states
            + command.forward(clock, buf, ignore)?
            + tracking.forward(clock, buf, ignore)?
            + loop_stats.forward(clock, buf, ignore)?
            + iteration_report.forward(clock, buf, ignore)?
            + current_gains.forward(clock, buf, ignore)?
            + learner_progress.forward(clock, buf, ignore)?)
    }
}

/// What a feed does after sending a message it draws nothing from.
fn ignore<T>(_: &T, _: u64) {}

/// Serves the pipeline's channels until SIGINT/SIGTERM.
pub fn run(scenario: &Scenario, endpoint: &Endpoint, host: &str, port: u16) -> Result<()> {
    signals::install();
    let endpoints = endpoint.fleet(scenario.fleet.vehicles).map_err(anyhow::Error::msg)?;
    let fleet = endpoints.len() > 1;
    // A context of its own: channels reach only this server, not the SDK's global sinks.
    let ctx = Context::new();
    let server = WebSocketServer::new()
        .name(format!("rlilc {}", endpoint.service_name("*")))
        .bind(host, port)
        .context(&ctx)
        .start_blocking()
        .with_context(|| format!("serve the live view on {host}:{port}"))?;
    let node = endpoint.node("live")?;
    let mut feeds = Vec::with_capacity(endpoints.len());
    for (member, member_scenario) in endpoints.iter().zip(scenario.fleet_scenarios()?) {
        let services = Services::open(&node, member)?;
        let vehicle = fleet.then_some(member.vehicle.as_str());
        let vehicle_feeds = VehicleFeeds::open(&services, &member_scenario, vehicle, &ctx)?;
        feeds.push((services, vehicle_feeds));
    }
    let channels = endpoints.iter().map(|e| e.service_name("*")).collect::<Vec<_>>().join(", ");
    if let Some(warning) = exposure_warning(host, server.port(), &channels) {
        log_line!("{warning}");
    }
    log_line!(
        "[live] Foxglove live view on ws://{host}:{} (Open connection, Foxglove WebSocket), channels of {channels}",
        server.port()
    );
    let mut buf = Vec::with_capacity(2048);
    let mut forwarded = 0u64;
    while !signals::stop_requested() {
        for (_, vehicle) in &mut feeds {
            forwarded += vehicle.forward(&mut buf)? as u64;
        }
        std::thread::sleep(POLL);
    }
    let clients = server.client_count();
    server.stop().wait_blocking();
    log_line!(
        "[live] stopped on {}: {forwarded} messages taken, {clients} clients connected at the end",
        signals::describe()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_loopback_listens_without_expose() {
        let check = |listen: &str, expose: bool| check_listen(listen, expose, LIVE_OPTIONS);
        for listen in ["127.0.0.1:8765", "127.0.0.2:0", "localhost:1", "LOCALHOST:1", "[::1]:8765"] {
            assert!(check(listen, false).is_ok(), "{listen}");
        }
        for listen in ["0.0.0.0:8765", "[::]:0", "192.168.1.5:8765", "example.org:80", "10.0.0.1:0"] {
            let e = check(listen, false).unwrap_err();
            assert!(e.contains("not a loopback address") && e.contains("--expose"), "{listen}: {e}");
            assert!(e.contains("every channel of the pipeline") && e.contains("read-only"), "{e}");
            assert!(check(listen, true).is_ok(), "{listen} with --expose");
        }
        assert_eq!(check("[::]:9", true).unwrap(), ("::".to_string(), 9));
        let launch = ListenOptions { listen: "--live", expose: "--live-expose" };
        let e = check_listen("0.0.0.0:1", false, launch).unwrap_err();
        assert!(e.starts_with("--live \"0.0.0.0:1\"") && e.contains("Add --live-expose"), "{e}");
        assert!(
            check_listen("nohost", true, launch)
                .unwrap_err()
                .starts_with("--live \"nohost\": expected HOST:PORT")
        );
        assert!(check("a:99999", true).unwrap_err().contains("0 to 65535"));
        assert!(check(":80", true).unwrap_err().contains("host is missing"));
    }

    #[test]
    fn an_exposed_view_warns_naming_what_it_serves() {
        assert_eq!(exposure_warning("127.0.0.1", 8765, "rlilc/v1/quad0/*"), None);
        let w = exposure_warning("0.0.0.0", 8765, "rlilc/v1/quad0/*").unwrap();
        assert!(
            w.starts_with("[live] WARNING: exposed on ws://0.0.0.0:8765: every channel of the pipeline"),
            "{w}"
        );
        assert!(
            w.contains("read-only")
                && w.contains("rlilc/v1/quad0/*")
                && w.contains("anyone who can reach it")
        );
    }

    #[test]
    fn the_command_line_parses_back() {
        rlilc_contract::cli::assert_parses_back(
            &["--listen", "0.0.0.0:0", "--expose", "--vehicle", "v2"],
            LiveArgs::to_args,
        );
    }
}
