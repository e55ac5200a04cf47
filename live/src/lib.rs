//! The live view: the pipeline's channels, as they are published, streamed to Foxglove over its
//! WebSocket protocol (the `foxglove` SDK's server). Foxglove connects to `ws://HOST:PORT` and
//! sees the same channels, names and JSON Schemas as in a recording (`/state`, `/command`, ...;
//! `/<vehicle>/state` and so on for a fleet), so a layout made for a recording works live.
//!
//! Like the recorder it only subscribes: nothing in the loop waits for it. It wakes every
//! [`POLL`], takes what came, and hands each message to the server, which sends it to the
//! clients subscribed to that channel (none: nothing is encoded). It runs at nice 10, so a loop
//! process waking on its CPU preempts it. What a slow client cannot take the server drops (its
//! backlog is bounded), and what this process misses between polls is lost to the view only:
//! the view is for watching, the recording for keeping.

use anyhow::{Context as _, Result};
use foxglove::{ChannelBuilder, Context, RawChannel, Schema, WebSocketServer};
use rlilc_contract::cli::{Argv, EXIT_FAILURE, ProcessArgs};
use rlilc_contract::config::Scenario;
use rlilc_contract::log_line;
use rlilc_contract::services::{Depth, Endpoint, IpcContext, IpcError, Payload, Services, Subscriber};
use rlilc_contract::signals;
use rlilc_contract::wire::*;
use rlilc_recorder::channels::Recorded;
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
    /// connects to ws://HOST:PORT. Anyone who reaches the port sees the pipeline: keep it on
    /// 127.0.0.1 unless the network is yours.
    #[arg(long, default_value = DEFAULT_LISTEN, value_name = "HOST:PORT")]
    pub listen: String,
}

/// Foxglove's usual port, on this machine only.
pub const DEFAULT_LISTEN: &str = "127.0.0.1:8765";

impl LiveArgs {
    /// The command line that parses back into these options (the launcher starts it with it).
    pub fn to_args(&self) -> Vec<std::ffi::OsString> {
        let Self { common, listen } = self;
        Argv::of::<Self>().common(common).value("listen", Some(listen)).into_args()
    }
}

/// `HOST:PORT` split, the port a number; the error names what is wrong.
pub fn parse_listen(listen: &str) -> Result<(String, u16), String> {
    let (host, port) = listen
        .rsplit_once(':')
        .ok_or_else(|| format!("--listen {listen:?}: expected HOST:PORT, e.g. {DEFAULT_LISTEN}"))?;
    let port = port.parse().map_err(|_| format!("--listen {listen:?}: the port must be 0 to 65535"))?;
    if host.is_empty() {
        return Err(format!("--listen {listen:?}: the host is missing, e.g. {DEFAULT_LISTEN}"));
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
    let (host, port) = match parse_listen(&args.listen) {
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
        let schema = T::schema().to_string().into_bytes();
        let name = T::TOPIC.channel(vehicle);
        let channel = ChannelBuilder::new(&name)
            .message_encoding("json")
            .schema(Schema::new(T::TOPIC.schema_name(), "jsonschema", schema))
            .context(ctx)
            .build_raw()
            .with_context(|| format!("advertise {name}"))?;
        Ok(Self { subscriber: stream.subscriber(Depth::Every)?, channel })
    }

    /// Takes every queued sample and hands it to the server; the number taken.
    fn forward(&self, buf: &mut Vec<u8>) -> Result<usize, IpcError> {
        let mut taken = 0;
        while let Some(sample) = self.subscriber.receive().ipc(|| format!("receive {}", T::TOPIC.name()))? {
            taken += 1;
            if self.channel.has_sinks() {
                buf.clear();
                sample.encode(buf);
                self.channel.log(buf);
            }
        }
        Ok(taken)
    }
}

/// Every feed of one vehicle.
struct VehicleFeeds {
    state: Feed<State>,
    command: Feed<Command>,
    loop_stats: Feed<LoopStats>,
    iteration_report: Feed<IterationReport>,
    current_gains: Feed<CurrentGains>,
    learner_progress: Feed<LearnerProgress>,
}

impl VehicleFeeds {
    fn open(services: &Services, vehicle: Option<&str>, ctx: &Arc<Context>) -> Result<Self> {
        // The state subscriber last: the launcher takes its appearance as "the view is up".
        let command = Feed::open(&services.command, vehicle, ctx)?;
        let loop_stats = Feed::open(&services.loop_stats, vehicle, ctx)?;
        let iteration_report = Feed::open(&services.iteration_report, vehicle, ctx)?;
        let current_gains = Feed::open(&services.current_gains, vehicle, ctx)?;
        let learner_progress = Feed::open(&services.learner_progress, vehicle, ctx)?;
        let state = Feed::open(&services.state, vehicle, ctx)?;
        Ok(Self { state, command, loop_stats, iteration_report, current_gains, learner_progress })
    }

    fn forward(&self, buf: &mut Vec<u8>) -> Result<usize, IpcError> {
        Ok(self.state.forward(buf)?
            + self.command.forward(buf)?
            + self.loop_stats.forward(buf)?
            + self.iteration_report.forward(buf)?
            + self.current_gains.forward(buf)?
            + self.learner_progress.forward(buf)?)
    }
}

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
    for member in &endpoints {
        let services = Services::open(&node, member)?;
        let vehicle = fleet.then_some(member.vehicle.as_str());
        let vehicle_feeds = VehicleFeeds::open(&services, vehicle, &ctx)?;
        feeds.push((services, vehicle_feeds));
    }
    log_line!(
        "[live] Foxglove live view on ws://{host}:{} (Open connection, Foxglove WebSocket), channels of {}",
        server.port(),
        endpoints.iter().map(|e| e.service_name("*")).collect::<Vec<_>>().join(", ")
    );
    let mut buf = Vec::with_capacity(2048);
    let mut forwarded = 0u64;
    while !signals::stop_requested() {
        for (_, vehicle) in &feeds {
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
