//! The recorder process: subscribes to every publish-subscribe service of a pipeline and writes
//! them into one MCAP file. It only subscribes to the pipeline's data; the one thing it publishes
//! is its own progress ([`RecorderProgress`]), which only a lockstep plant reads, to pace itself.
//!
//! Two threads, so that taking samples off the wire never waits for the file:
//!
//! - the **receiver** (main thread) wakes every `--poll-ms`, copies every queued sample out of
//!   shared memory, hands the batch over, and publishes how far it got. It does little (a copy
//!   per sample) and never spins: between polls it sleeps.
//! - the **writer** encodes JSON, compresses and writes: it writes when its oldest sample is
//!   [`MAX_DELAY`] old, when it holds [`HIGH_WATER`] samples (then down to half of that), and at
//!   the end. A lockstep flight produces samples faster than JSON can be encoded; the writer then
//!   falls behind (the whole recorder runs at nice 10, so the loop preempts it) and catches up
//!   after the flight.
//!
//! Nothing blocks a publisher: the services overwrite a full queue's oldest sample (safe
//! overflow), and the writer counts every such loss from the sequence numbers. In realtime the
//! queues ([`DEEP_BUFFER`] states: 20 s) cannot fill between polls. In lockstep the plant keeps
//! within [`rlilc_contract::services::RECORDER_WINDOW`] states of the recorder's progress, so a
//! recorder scheduled late makes the loop wait instead of losing samples. Should the writer fall
//! [`MAX_BACKLOG`] samples behind, the receiver pauses (and with it a lockstep plant) until the
//! writer has caught up a little: memory stays bounded.
//!
//! SIGINT/SIGTERM: the receiver polls until the plant and controller have left (at most
//! [`STOP_LINGER`]), then the writer drains its backlog and finishes the file (summary
//! metadata, MCAP summary and indexes). SIGKILL: every chunk already closed is on disk and reads
//! back; what is lost is the open chunk (at most 40 ms of data) and what the writer had not
//! written yet (at most [`MAX_DELAY`] plus a poll in realtime). A write that fails (a full disk)
//! ends the recording at once and says so; everything written before reads back.

use crate::timebase::TimeBase;
use crate::writer::{RecordingWriter, RunInfo, Totals, WriteError, WriterOptions};
use anyhow::{Context, Result};
use rlilc_contract::cli::{Argv, EXIT_FAILURE, EXIT_USAGE, ProcessArgs};
use rlilc_contract::clock::now_ns;
use rlilc_contract::config::{Clock, Scenario};
use rlilc_contract::log_line;
use rlilc_contract::services::{
    self, Depth, Endpoint, IpcContext, IpcError, Payload, Publisher, Services, Subscriber,
};
use rlilc_contract::signals;
use rlilc_contract::trajectory::ReferenceTable;
use rlilc_contract::wire::*;
use std::collections::{BTreeMap, VecDeque};
use std::fmt::Debug;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::Duration;

/// The writer writes once its oldest sample is this old. With the receiver's poll and the
/// writer's chunk span ([`crate::writer::WriterOptions`]) it bounds what a SIGKILL loses: at most
/// poll + 40 + 40 ms of data.
pub const MAX_DELAY: Duration = Duration::from_millis(40);

/// The writer writes once it holds this many samples (about 20 lockstep iterations, 80 MB),
/// down to half of it.
pub const HIGH_WATER: usize = 1 << 18;

/// Samples the writer may fall behind before the receiver pauses (about 230 MB); it resumes
/// [`RESUME_MARGIN`] samples lower.
pub const MAX_BACKLOG: usize = 3 * HIGH_WATER;

/// See [`MAX_BACKLOG`]: about 60 ms of writing.
pub const RESUME_MARGIN: usize = 1 << 14;

/// Receiver poll period in lockstep [ms]: a lockstep flight fills [`DEEP_BUFFER`] in about 5 ms,
/// and the plant waits for a recorder [`rlilc_contract::services::RECORDER_WINDOW`] states
/// behind, so polling every millisecond rarely makes it wait.
pub const LOCKSTEP_POLL_MS: f64 = 1.0;

/// Receiver poll period in realtime [ms]: two samples per channel per wake-up, few enough
/// wake-ups that they rarely coincide with a tick; the queues would last 20 s.
pub const REALTIME_POLL_MS: f64 = 20.0;

/// Longest the recorder goes on recording after a stop request while the pipeline still
/// publishes (see [`run`]).
pub const STOP_LINGER: Duration = Duration::from_secs(2);

/// The recorder process: every service of a pipeline into one MCAP file.
#[derive(Debug, clap::Parser)]
#[command(name = "rlilc-recorder", version, about, long_about = None)]
pub struct RecorderArgs {
    #[command(flatten)]
    pub common: ProcessArgs,

    /// MCAP file to write. An existing file is never overwritten (exit 2).
    #[arg(long, short, default_value = "run.mcap", value_name = "FILE")]
    pub output: PathBuf,

    /// How often to take samples off the wire [ms]. Default: 1 in lockstep, 20 in realtime.
    #[arg(long, value_name = "MS")]
    pub poll_ms: Option<f64>,
}

impl RecorderArgs {
    /// The command line that parses back into these options (the launcher starts the recorder
    /// with it).
    pub fn to_args(&self) -> Vec<std::ffi::OsString> {
        let Self { common, output, poll_ms } = self;
        Argv::of::<Self>()
            .common(common)
            .value("output", Some(output))
            .value("poll_ms", poll_ms.map(|ms| format!("{ms:?}")))
            .into_args()
    }
}

/// Entry point: maps failures to exit codes.
pub fn main(args: RecorderArgs) -> ExitCode {
    rlilc_contract::supervise::yield_to_the_loop();
    let (scenario, endpoint) = match args.common.start_process("recorder", &[]) {
        Ok(v) => v,
        Err(code) => return code,
    };
    let poll_ms = args.poll_ms.unwrap_or(match scenario.timing.clock {
        Clock::Lockstep => LOCKSTEP_POLL_MS,
        Clock::Realtime => REALTIME_POLL_MS,
    });
    if !(poll_ms > 0.0 && poll_ms <= 1000.0) {
        log_line!("[recorder] error: --poll-ms must be in (0, 1000], got {poll_ms}");
        return ExitCode::from(EXIT_USAGE);
    }
    if args.output.exists() {
        log_line!("[recorder] error: {} exists; a recording is never overwritten", args.output.display());
        return ExitCode::from(EXIT_USAGE);
    }
    let poll = Duration::from_secs_f64(poll_ms / 1000.0);
    match run(&scenario, &endpoint, &args.output, poll) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            log_line!("[recorder] error: {e:#}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}

/// One sample taken off the wire.
#[derive(Debug, Clone, Copy)]
enum Item {
    State(State),
    Command(Command),
    Tracking(Tracking),
    LoopStats(LoopStats),
    IterationReport(IterationReport),
    CurrentGains(CurrentGains),
    LearnerProgress(LearnerProgress),
}

/// A sample and when the receiver took it [ns, `CLOCK_MONOTONIC`].
#[derive(Debug, Clone, Copy)]
struct Received {
    log_ns: u64,
    /// Which vehicle of the fleet (0 for one vehicle).
    vehicle: usize,
    /// iceoryx2 id of the publisher that sent it.
    origin: u128,
    item: Item,
}

/// The receiver's ports: one subscriber per recorded service, and the progress publisher.
struct Inbox {
    loop_stats: Subscriber<LoopStats>,
    iteration_report: Subscriber<IterationReport>,
    current_gains: Subscriber<CurrentGains>,
    learner_progress: Subscriber<LearnerProgress>,
    command: Subscriber<Command>,
    tracking: Subscriber<Tracking>,
    state: Subscriber<State>,
    progress: Publisher<RecorderProgress>,
    /// The last state and command seq taken off the wire.
    last_state: u64,
    last_command: u64,
}

impl Inbox {
    fn open(services: &Services) -> Result<Self, IpcError> {
        let progress = services.recorder_progress.publisher()?;
        // "Nothing received yet": a plant that subscribes later gets it as history and knows a
        // recorder is there before its first state.
        progress.send_copy(RecorderProgress::default()).ipc(|| "publish recorder progress".into())?;
        // Every sample of every service. The state subscriber comes last: the launcher takes its
        // appearance as "the recorder is up", so every other port exists by then.
        Ok(Self {
            loop_stats: services.loop_stats.subscriber(Depth::Every)?,
            iteration_report: services.iteration_report.subscriber(Depth::Every)?,
            current_gains: services.current_gains.subscriber(Depth::Every)?,
            learner_progress: services.learner_progress.subscriber(Depth::Every)?,
            command: services.command.subscriber(Depth::Every)?,
            tracking: services.tracking.subscriber(Depth::Every)?,
            state: services.state.subscriber(Depth::Every)?,
            progress,
            last_state: 0,
            last_command: 0,
        })
    }

    /// Takes every queued sample of fleet vehicle `vehicle`, appending to `batch`; then says
    /// how far it got.
    fn drain(&mut self, vehicle: usize, batch: &mut Vec<Received>, backlog: usize) -> Result<(), IpcError> {
        fn take<T: Payload + Copy>(
            sub: &Subscriber<T>,
            vehicle: usize,
            batch: &mut Vec<Received>,
            wrap: fn(T) -> Item,
            what: &str,
        ) -> Result<(), IpcError> {
            // One receive time per poll and channel: a lockstep poll takes hundreds of samples
            // that all arrived within the last millisecond anyway.
            let log_ns = now_ns();
            while let Some(sample) = sub.receive().ipc(|| format!("receive {what}"))? {
                let origin = sample.origin().value();
                batch.push(Received { log_ns, vehicle, origin, item: wrap(*sample) });
            }
            Ok(())
        }
        let before = batch.len();
        // The fast streams first, so their queues are emptied soonest.
        take(&self.state, vehicle, batch, Item::State, "state")?;
        take(&self.command, vehicle, batch, Item::Command, "command")?;
        take(&self.tracking, vehicle, batch, Item::Tracking, "tracking")?;
        take(&self.loop_stats, vehicle, batch, Item::LoopStats, "loop stats")?;
        take(&self.iteration_report, vehicle, batch, Item::IterationReport, "iteration report")?;
        take(&self.current_gains, vehicle, batch, Item::CurrentGains, "current gains")?;
        take(&self.learner_progress, vehicle, batch, Item::LearnerProgress, "learner progress")?;
        let (mut state, mut command) = (None, None);
        for r in &batch[before..] {
            match r.item {
                Item::State(s) => state = Some(s.seq),
                Item::Command(c) => command = Some(c.seq),
                _ => {}
            }
        }
        if state.is_some() || command.is_some() {
            self.last_state = state.unwrap_or(self.last_state);
            self.last_command = command.unwrap_or(self.last_command);
            let progress = RecorderProgress {
                state_seq: self.last_state,
                command_seq: self.last_command,
                backlog: (backlog + batch.len() - before) as u64,
            };
            self.progress.send_copy(progress).ipc(|| "publish recorder progress".into())?;
        } else {
            // Hands the history to a plant that subscribed since.
            services::update_connections(&self.progress)?;
        }
        Ok(())
    }
}

/// True while a plant or a controller still has its publisher (a process that exits removes
/// its ports; one killed is swept by the next node created in the domain).
fn publishers_alive(fleet: &[Services]) -> bool {
    fleet.iter().any(|services| services.state.publishers() > 0 || services.command.publishers() > 0)
}

/// What the run metadata says. `fleet`: each vehicle's endpoint and scenario (one for a single
/// vehicle).
fn run_info(scenario: &Scenario, endpoint: &Endpoint, fleet: &[(Endpoint, Scenario)]) -> RunInfo {
    let started_ns = now_ns();
    let unix_ns = rlilc_contract::clock::unix_ns() as i128;
    let time_base = TimeBase::of_run(scenario.timing.clock, scenario.timing.dt_s);
    let (log_time, publish_time) = time_base.describe();
    let m: BTreeMap<String, String> = [
        ("rlilc_version", env!("CARGO_PKG_VERSION").to_string()),
        ("contract_version", services::CONTRACT_VERSION.to_string()),
        ("iceoryx2_version", services::ICEORYX2_VERSION.to_string()),
        ("mcap_version", mcap::VERSION.to_string()),
        ("domain", endpoint.domain.clone()),
        ("vehicle", endpoint.vehicle.clone()),
        ("vehicles", fleet.iter().map(|(e, _)| e.vehicle.as_str()).collect::<Vec<_>>().join(",")),
        ("services", endpoint.service_name("*")),
        ("clock", scenario.timing.clock.name().to_string()),
        ("method", scenario.run.method.name().to_string()),
        ("seed", scenario.seed.to_string()),
        ("iterations", scenario.run.iterations.to_string()),
        ("dt_s", scenario.timing.dt_s.to_string()),
        ("started_monotonic_ns", started_ns.to_string()),
        ("unix_minus_monotonic_ns", (unix_ns - started_ns as i128).to_string()),
        ("time_base", time_base.name().to_string()),
        ("log_time", log_time.to_string()),
        ("publish_time", publish_time.to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    let references = fleet
        .iter()
        .map(|(_, s)| {
            ReferenceTable::new(&s.trajectory, s.timing.dt_s, s.horizon_samples()).points().to_vec()
        })
        .collect();
    let fleet = match fleet {
        [_] => Vec::new(),
        fleet => fleet.iter().map(|(e, s)| (e.vehicle.clone(), s.to_toml())).collect(),
    };
    RunInfo { scenario_toml: scenario.to_toml(), metadata: m, started_ns, fleet, time_base, references }
}

/// What the writer thread reports at the end.
struct WriterEnd {
    totals: Totals,
    max_backlog: usize,
}

/// The writer thread: see the module doc for when it writes.
fn write_loop(
    mut writer: RecordingWriter<BufWriter<std::fs::File>>,
    batches: mpsc::Receiver<Vec<Received>>,
    backlog: Arc<AtomicUsize>,
) -> Result<WriterEnd, WriteError> {
    let mut pending: VecDeque<Vec<Received>> = VecDeque::new();
    let mut held = 0usize;
    let mut max_backlog = 0;
    let mut reported = 0u64;
    let mut closed = false;
    while !(closed && pending.is_empty()) {
        let oldest_ns = pending.front().and_then(|b| b.first()).map(|r| r.log_ns);
        let wait = match oldest_ns {
            Some(t) => Duration::from_nanos((t + MAX_DELAY.as_nanos() as u64).saturating_sub(now_ns())),
            None => Duration::from_millis(100),
        };
        if !closed {
            match batches.recv_timeout(wait.max(Duration::from_millis(1))) {
                Ok(b) => {
                    held += b.len();
                    pending.push_back(b);
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {}
                Err(mpsc::RecvTimeoutError::Disconnected) => closed = true,
            }
            while let Ok(b) = batches.try_recv() {
                held += b.len();
                pending.push_back(b);
            }
        }
        max_backlog = max_backlog.max(held);
        let old = pending
            .front()
            .and_then(|b| b.first())
            .is_some_and(|r| now_ns().saturating_sub(r.log_ns) >= MAX_DELAY.as_nanos() as u64);
        let target = if closed || old {
            0
        } else if held >= HIGH_WATER {
            HIGH_WATER / 2
        } else {
            usize::MAX
        };
        while held > target
            && let Some(batch) = pending.pop_front()
        {
            for r in &batch {
                let event = match r.item {
                    Item::State(m) => writer.write_vehicle(r.vehicle, r.log_ns, &m, r.origin)?,
                    Item::Command(m) => writer.write_vehicle(r.vehicle, r.log_ns, &m, r.origin)?,
                    Item::Tracking(m) => writer.write_vehicle(r.vehicle, r.log_ns, &m, r.origin)?,
                    Item::LoopStats(m) => writer.write_vehicle(r.vehicle, r.log_ns, &m, r.origin)?,
                    Item::IterationReport(m) => writer.write_vehicle(r.vehicle, r.log_ns, &m, r.origin)?,
                    Item::CurrentGains(m) => writer.write_vehicle(r.vehicle, r.log_ns, &m, r.origin)?,
                    Item::LearnerProgress(m) => writer.write_vehicle(r.vehicle, r.log_ns, &m, r.origin)?,
                };
                if let Some(e) = event {
                    // Every break is in the file; the log names the first few.
                    reported += 1;
                    if reported <= 5 {
                        log_line!(
                            "[recorder] {} on {}: expected {}, got {} ({} missing)",
                            e.kind,
                            e.topic,
                            e.expected,
                            e.received,
                            e.missing
                        );
                    } else if reported == 6 {
                        log_line!("[recorder] more breaks follow; all are recorded on /recorder/gaps");
                    }
                }
            }
            held -= batch.len();
            backlog.fetch_sub(batch.len(), Ordering::Relaxed);
        }
        writer.tick(now_ns())?;
    }
    let ended = if signals::stop_requested() { signals::describe() } else { "receiver stopped" };
    let (mut out, totals) = writer.finish(ended)?;
    out.flush()?;
    Ok(WriterEnd { totals, max_backlog })
}

/// Records until SIGINT/SIGTERM.
pub fn run(scenario: &Scenario, endpoint: &Endpoint, output: &Path, poll: Duration) -> Result<()> {
    // A fleet's recorder records every vehicle into the one file (see `RunInfo::fleet`).
    let endpoints = endpoint.fleet(scenario.fleet.vehicles).map_err(anyhow::Error::msg)?;
    let fleet: Vec<(Endpoint, Scenario)> = endpoints.into_iter().zip(scenario.fleet_scenarios()?).collect();
    let node = endpoint.node("recorder")?;
    let services: Vec<Services> =
        fleet.iter().map(|(e, _)| Services::open(&node, e)).collect::<Result<_, _>>()?;
    let file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(output)
        .with_context(|| format!("create {}", output.display()))?;
    let writer = RecordingWriter::create(
        BufWriter::with_capacity(1 << 18, file),
        &run_info(scenario, endpoint, &fleet),
        WriterOptions::default(),
    )
    .with_context(|| format!("start {}", output.display()))?;
    // In fleet order: the launcher takes the last vehicle's state subscriber as "up".
    let mut inboxes: Vec<Inbox> = services.iter().map(Inbox::open).collect::<Result<_, _>>()?;

    let (tx, rx) = mpsc::channel::<Vec<Received>>();
    let backlog = Arc::new(AtomicUsize::new(0));
    let writer_thread = spawn_writer(writer, rx, backlog.clone(), output)?;
    let recorded: Vec<String> = fleet.iter().map(|(e, _)| e.service_name("*")).collect();
    log_line!(
        "[recorder] up: recording {} into {}, polling every {:.1} ms",
        recorded.join(", "),
        output.display(),
        poll.as_secs_f64() * 1e3
    );

    let received = receive(&services, &mut inboxes, &tx, &backlog, poll);
    drop(tx);
    let end = writer_thread.join().map_err(|_| anyhow::anyhow!("the writer thread panicked"))?;
    let end = end.with_context(|| format!("write {}", output.display()))?;
    received?;
    let t = &end.totals;
    let count = |topic| t.get(topic).messages;
    use crate::channels::Topic;
    log_line!(
        "[recorder] wrote {}: {} messages ({} states, {} commands, {} iteration reports), {} chunks; \
         {} gaps ({} samples missing); writer backlog peaked at {} samples",
        output.display(),
        t.messages(),
        count(Topic::State),
        count(Topic::Command),
        count(Topic::IterationReport),
        t.chunks,
        t.gaps(),
        t.missing(),
        end.max_backlog
    );
    Ok(())
}

/// The writer thread: writes every batch `rx` hands over into the file, and says at once why it
/// stopped if it could not.
fn spawn_writer(
    writer: RecordingWriter<BufWriter<std::fs::File>>,
    rx: mpsc::Receiver<Vec<Received>>,
    backlog: Arc<AtomicUsize>,
    output: &Path,
) -> Result<std::thread::JoinHandle<Result<WriterEnd, WriteError>>> {
    let output = output.to_path_buf();
    std::thread::Builder::new()
        .name("recorder-writer".into())
        .spawn(move || {
            let end = write_loop(writer, rx, backlog);
            if let Err(e) = &end {
                // Said at once: the receiver stops at its next hand-over, the process after.
                let mut why = e.to_string();
                let mut source = std::error::Error::source(e);
                while let Some(s) = source {
                    why = format!("{why}: {s}");
                    source = s.source();
                }
                log_line!(
                    "[recorder] error: cannot write {}: {why}; recording stopped (what was written reads back)",
                    output.display()
                );
            }
            end
        })
        .context("start the writer thread")
}

/// Polls every vehicle's services and hands what arrived to the writer, until a stop request
/// (and the publishers' end, or [`STOP_LINGER`]); pauses while the writer is [`MAX_BACKLOG`]
/// samples behind.
fn receive(
    services: &[Services],
    inboxes: &mut [Inbox],
    tx: &mpsc::Sender<Vec<Received>>,
    backlog: &AtomicUsize,
    poll: Duration,
) -> Result<()> {
    let mut capacity = 256;
    let mut paused = false;
    let mut warned = false;
    let mut stop_since: Option<std::time::Instant> = None;
    loop {
        // A stop request ends the recording once the pipeline's publishers are gone (the
        // launcher stops the recorder last, so at once), or after STOP_LINGER: a Ctrl-C at the
        // terminal reaches every process at the same moment, and the plant's last failsafe
        // states and final loop stats are still worth having. Whether they are gone is read
        // before the poll, so what they sent before leaving is in this last poll.
        let stop = signals::stop_requested();
        if stop && stop_since.is_none() {
            stop_since = Some(std::time::Instant::now());
        }
        let lingered = stop_since.is_some_and(|t| t.elapsed() >= STOP_LINGER);
        let last_poll = stop && (lingered || !publishers_alive(services));
        let held = backlog.load(Ordering::Relaxed);
        // Hysteresis: once paused, resume only when the writer has made some room.
        paused = if paused { held + RESUME_MARGIN >= MAX_BACKLOG } else { held >= MAX_BACKLOG };
        if !paused {
            let mut batch = Vec::with_capacity(capacity);
            let drained =
                inboxes.iter_mut().enumerate().try_for_each(|(k, inbox)| inbox.drain(k, &mut batch, held));
            if let Err(e) = drained {
                return Err(anyhow::Error::from(e));
            }
            if !batch.is_empty() {
                capacity = capacity.max(batch.len());
                backlog.fetch_add(batch.len(), Ordering::Relaxed);
                if tx.send(batch).is_err() {
                    // The writer ended early: its error is reported by `run`.
                    return Ok(());
                }
            }
        } else if !warned {
            warned = true;
            log_line!(
                "[recorder] the writer is {MAX_BACKLOG} samples behind: pausing until it catches up \
                 (a lockstep plant waits; elsewhere losses are counted as gaps)"
            );
        }
        if last_poll {
            return Ok(());
        }
        std::thread::sleep(poll);
    }
}

#[cfg(test)]
mod argv_tests {
    #[test]
    fn the_command_line_parses_back() {
        rlilc_contract::cli::assert_parses_back(
            &["--output", "r.mcap", "--poll-ms", "2.5", "--domain", "d"],
            super::RecorderArgs::to_args,
        );
    }
}
