//! `rlilc bench latency`: the driver. It plays the plant, starts one peer process per row (the
//! controller's role), measures the loop, and prints the table (see [`crate::report`]).
//!
//! One row, step by step: open the transport (iceoryx2 ports through the contract's services in
//! the bench's own domain; a socket pair; or the shared cache line), start the peer with its end,
//! wait until it says its ports are open, probe until it answers (iceoryx2 connects ports on the
//! next send), then publish warm-up states (answered, not recorded), the measured states and an
//! end marker. Each sample is the real `State` with a fresh `seq`, stamped `published_ns` just
//! before the send; the answer's stamps give the loop and its hops, as in `plant::process`.
//!
//! Pacing `100hz` is the realtime plant's: absolute deadlines (`clock_nanosleep(TIMER_ABSTIME)`),
//! waking `timing.tick_spin_us` early to warm up the send path and spin to the tick, for every
//! transport alike. Pacing `b2b` publishes the next state as soon as the answer is in.
//!
//! Placement is an axis: each row runs with driver and peer pinned to the last two allowed CPUs
//! (`split`, the launcher's placement), unpinned (`free`), or both on the last CPU (`same`, for
//! pairs where neither side spins), so that every transport is compared in its best placement.
//! CPU time: the driver's thread and the peer's process, each over its measured window.

use crate::floor::{Floor, FloorDriver};
use crate::link::{self, DriverLink, IoxDriver, SocketLink, WaiterTiming};
use crate::phase;
use crate::plan::{self, Pacing, Placement, Row, Selection, Transport, WaitMode, WaitPair};
use crate::report::{self, Outcome, RowResult, RunInfo};
use crate::sys::{self, Load, Peer};
use anyhow::{Context, Result, bail};
use rlilc_contract::cli::{EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_USAGE};
use rlilc_contract::clock::{self, now_ns, sleep_until_ns};
use rlilc_contract::config::Timing;
use rlilc_contract::log_line;
use rlilc_contract::metrics::LoopLatency;
use rlilc_contract::services::Endpoint;
use rlilc_contract::signals;
use rlilc_contract::supervise;
use rlilc_contract::wire::{Command, State};
use std::ffi::OsString;
use std::os::fd::{AsRawFd, OwnedFd};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// How long the peer may take to open its ports, and to answer its first probe.
const READY_TIMEOUT: Duration = Duration::from_secs(15);
/// Interval of the probes before the first answer.
const PROBE_INTERVAL: Duration = Duration::from_millis(50);
/// Longest wait for one answer before the row fails (a watchdog, not a measurement limit).
const ANSWER_TIMEOUT: Duration = Duration::from_secs(5);
/// How long the peer may take to report and exit after the end marker.
const PEER_EXIT_TIMEOUT: Duration = Duration::from_secs(5);

/// Vehicle id of the bench's services (inside its own domain).
const BENCH_VEHICLE: &str = "bench";

/// Options of `rlilc bench latency` (documented on the subcommand in [`crate`]).
#[derive(Debug, Clone, clap::Args)]
pub struct LatencyArgs {
    /// Transports to measure, comma-separated: iceoryx2, uds (Unix SOCK_SEQPACKET), udp
    /// (127.0.0.1), shm (the floor: one shared cache line, both sides spinning).
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = Transport::ALL, value_name = "LIST")]
    pub transport: Vec<Transport>,

    /// Pacings, comma-separated: 100hz (absolute deadlines, as the realtime plant) and b2b (the
    /// next state as soon as the answer arrived).
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = Pacing::ALL, value_name = "LIST")]
    pub pacing: Vec<Pacing>,

    /// iceoryx2 rows: DRIVER/PEER waiting strategies (spin, event, hybrid), comma-separated. The
    /// driver plays the plant, the peer the controller. Default: the pipeline's best realtime
    /// pair, its economical default, pure events, and both spinning (labelled *).
    #[arg(long, value_delimiter = ',', value_parser = WaitPair::parse, default_value = plan::DEFAULT_ICEORYX2_WAITS, value_name = "PAIRS")]
    pub iceoryx2_wait: Vec<WaitPair>,

    /// Socket rows (uds, udp): DRIVER/PEER receive modes, comma-separated: block (blocking recv,
    /// the natural usage) or poll (non-blocking recv in a busy loop).
    #[arg(long, value_delimiter = ',', value_parser = WaitPair::parse, default_value = plan::DEFAULT_SOCKET_WAITS, value_name = "PAIRS")]
    pub socket_wait: Vec<WaitPair>,

    /// Measured samples per 100hz row (2000 take 20 s per row).
    #[arg(long, default_value_t = 1500, value_name = "N")]
    pub samples: u32,

    /// Measured samples per back-to-back row.
    #[arg(long, default_value_t = 20_000, value_name = "N")]
    pub b2b_samples: u32,

    /// Samples discarded at the start of every row (cold caches, the first wake-ups).
    #[arg(long, default_value_t = 100, value_name = "N")]
    pub warmup: u32,

    /// Busy background threads at normal priority for the whole run, to show the tail under
    /// contention (0: none).
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub load: usize,

    /// CSV output file; the plot goes beside it (same name, .png and .svg). Default:
    /// runs/bench-latency-<date>-<time>.csv.
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,

    /// Placements, comma-separated: split (driver and peer pinned to the last two CPUs, as the
    /// launcher places plant and controller), free (not pinned), same (both on the last CPU; only
    /// rows where neither side spins). Each transport is judged by its best placement.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = Placement::ALL, value_name = "LIST")]
    pub placement: Vec<Placement>,

    /// Spin time of the hybrid strategy before it blocks, and how early it wakes before a
    /// periodic message [us]. Default: the scenario's `timing.spin_budget_us`.
    #[arg(long, default_value_t = Timing::default().spin_budget_us, value_name = "US")]
    pub spin_budget_us: u64,

    /// 100hz: wake this long before each tick, warm up the send path and spin to the tick, for
    /// every transport (0: plain absolute sleep) [us]. Default: the scenario's
    /// `timing.tick_spin_us`.
    #[arg(long, default_value_t = Timing::default().tick_spin_us, value_name = "US")]
    pub tick_spin_us: u64,

    /// iceoryx2 domain of the iceoryx2 rows (a second bench in the same domain is refused).
    #[arg(long, default_value = "rlilc_bench_", value_name = "NAME")]
    pub domain: String,
}

/// The validated run.
#[derive(Debug)]
struct Plan {
    rows: Vec<Row>,
    settings: Settings,
}

/// What every row runs with.
#[derive(Debug, Clone)]
struct Settings {
    exe: PathBuf,
    endpoint: Endpoint,
    timing: WaiterTiming,
    period_ns: u64,
    tick_spin_ns: u64,
    warmup: u32,
    samples: u32,
    b2b_samples: u32,
    /// The CPUs this run may use (the bench's own affinity at start).
    cpus: Vec<usize>,
}

impl Plan {
    fn new(args: &LatencyArgs) -> Result<Self, String> {
        let cpus = supervise::allowed_cpus();
        let rows = plan::rows(Selection {
            transports: &args.transport,
            pacings: &args.pacing,
            iceoryx2_waits: &args.iceoryx2_wait,
            socket_waits: &args.socket_wait,
            placements: &args.placement,
            cpus: cpus.len(),
        })?;
        let endpoint = Endpoint { domain: args.domain.clone(), vehicle: BENCH_VEHICLE.into() };
        endpoint.validate()?;
        if args.samples == 0 || args.b2b_samples == 0 {
            return Err("--samples and --b2b-samples must be at least 1".into());
        }
        // Sample indices travel in `State::sample` (u32), the end marker included.
        if args.warmup as u64 + args.samples.max(args.b2b_samples) as u64 >= u32::MAX as u64 {
            return Err("--warmup plus --samples (or --b2b-samples) must stay below 2^32 - 1".into());
        }
        let period = Timing::default().period();
        let period_ns = period.as_nanos() as u64;
        if args.tick_spin_us.saturating_mul(1000) >= period_ns
            || args.spin_budget_us.saturating_mul(1000) >= period_ns
        {
            return Err(format!(
                "--tick-spin-us and --spin-budget-us must be shorter than the period ({} us)",
                period_ns / 1000
            ));
        }
        if args.load > 256 {
            return Err("--load: at most 256 threads".into());
        }
        let settings = Settings {
            exe: PathBuf::new(),
            endpoint,
            timing: WaiterTiming { spin_budget: Duration::from_micros(args.spin_budget_us), period },
            period_ns,
            tick_spin_ns: args.tick_spin_us * 1000,
            warmup: args.warmup,
            samples: args.samples,
            b2b_samples: args.b2b_samples,
            cpus,
        };
        Ok(Self { rows, settings })
    }
}

/// Entry point: usage errors exit 2, a failed row 1, an interruption 130.
pub fn main(args: &LatencyArgs) -> ExitCode {
    let plan = match Plan::new(args) {
        Ok(p) => p,
        Err(e) => {
            log_line!("rlilc: {e}");
            return ExitCode::from(EXIT_USAGE);
        }
    };
    signals::install();
    clock::tighten_timer_slack();
    match run(args, plan) {
        Ok(outcomes) if signals::stop_requested() => {
            log_line!("[bench] interrupted after {} row(s)", outcomes.len());
            ExitCode::from(EXIT_INTERRUPTED)
        }
        Ok(outcomes) if outcomes.iter().any(|o| matches!(o, Outcome::Failed(..))) => {
            ExitCode::from(EXIT_FAILURE)
        }
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => {
            log_line!("rlilc: {e:#}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}

fn run(args: &LatencyArgs, mut plan: Plan) -> Result<Vec<Outcome>> {
    if plan.rows.iter().any(|r| r.transport == Transport::Iceoryx2) {
        let endpoint = &plan.settings.endpoint;
        endpoint.ensure_vacant("bench")?;
        endpoint.remove_stale_resources()?;
    }
    plan.settings.exe = std::env::current_exe().context("locate the rlilc executable")?;

    let cpus = plan.settings.cpus.clone();
    // Load first: its threads must not inherit a row's pinning (they widen it anyway).
    let load = Load::start(args.load, &cpus)?;
    let (date_utc, stamp) = rlilc_contract::clock::utc_now();
    let info = RunInfo {
        date_utc,
        host: sys::host_name(),
        cpu_model: sys::cpu_model(),
        cpus: cpus.len(),
        split_cpus: split_cpus(&cpus),
        load_threads: args.load,
        period_us: plan.settings.period_ns / 1000,
        spin_budget_us: args.spin_budget_us,
        tick_spin_us: args.tick_spin_us,
        warmup: args.warmup as u64,
    };
    let periodic_rows = plan.rows.iter().filter(|r| r.pacing == Pacing::Periodic).count() as u64;
    let periodic_s =
        periodic_rows * (args.warmup + args.samples) as u64 * plan.settings.period_ns / 1_000_000_000;
    log_line!(
        "[bench] {} rows ({periodic_rows} at 100hz: about {periodic_s} s, plus the back-to-back rows); \
         the table follows on stdout",
        plan.rows.len()
    );

    let mut outcomes = Vec::new();
    for (k, row) in plan.rows.iter().enumerate() {
        if signals::stop_requested() {
            break;
        }
        log_line!("[bench] {}/{}: {row}", k + 1, plan.rows.len());
        match measure_row(*row, &plan.settings) {
            Ok(r) => outcomes.push(Outcome::Measured(Box::new(r))),
            Err(_) if signals::stop_requested() => break,
            Err(e) => {
                log_line!("[bench] {row} failed: {e:#}");
                outcomes.push(Outcome::Failed(*row, format!("{e:#}")));
            }
        }
    }
    drop(load);

    print!("{}", report::render(&info, &outcomes));
    let path =
        args.csv.clone().unwrap_or_else(|| PathBuf::from("runs").join(format!("bench-latency-{stamp}.csv")));
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
    }
    std::fs::write(&path, report::csv(&info, &outcomes)?)
        .with_context(|| format!("write {}", path.display()))?;
    println!("\nCSV: {}", path.display());
    let [png, svg] = crate::figures::save(&crate::figures::latency(&outcomes), &path.with_extension(""))?;
    println!("plot: {} and {}", png.display(), svg.display());
    Ok(outcomes)
}

/// (driver CPU, peer CPU) of the `split` placement: the last two allowed CPUs.
fn split_cpus(cpus: &[usize]) -> Option<(usize, usize)> {
    match cpus {
        [.., peer, driver] => Some((*driver, *peer)),
        _ => None,
    }
}

/// Pins the driver (this thread) for the row's placement; returns the CPU for its peer (`None`:
/// the peer inherits the driver's now unpinned affinity).
fn place(placement: Placement, cpus: &[usize]) -> Result<Option<usize>> {
    let last = *cpus.last().context("no CPU allowed")?;
    match placement {
        Placement::Split => {
            let (driver, peer) = split_cpus(cpus).context("split placement needs two CPUs")?;
            supervise::pin_current_thread(&[driver])?;
            Ok(Some(peer))
        }
        Placement::Free => {
            supervise::pin_current_thread(cpus)?;
            Ok(None)
        }
        Placement::Same => {
            supervise::pin_current_thread(&[last])?;
            Ok(Some(last))
        }
    }
}

/// Opens the row's transport, starts its peer, measures.
fn measure_row(row: Row, s: &Settings) -> Result<RowResult> {
    let peer_cpu = place(row.placement, &s.cpus)?;
    let mut args: Vec<OsString> = ["bench", "latency-peer", "--transport", row.transport.name()]
        .into_iter()
        .map(OsString::from)
        .collect();
    let mut push = |k: &str, v: String| args.extend([OsString::from(k), OsString::from(v)]);
    push("--wait", row.waits.peer.name().into());
    push("--driver-wait", row.waits.driver.name().into());
    push("--spin-budget-us", s.timing.spin_budget.as_micros().to_string());
    push("--period-us", (s.period_ns / 1000).to_string());
    match row.transport {
        Transport::Iceoryx2 => {
            let strategy = |w: WaitMode| w.strategy().context("iceoryx2 row with a socket wait mode");
            let link = IoxDriver::open(
                &s.endpoint,
                strategy(row.waits.driver)?,
                strategy(row.waits.peer)?,
                s.timing,
            )?;
            push("--domain", s.endpoint.domain.clone());
            push("--vehicle", s.endpoint.vehicle.clone());
            let peer = Peer::spawn(&s.exe, &args, peer_cpu, None)?;
            exchange(link, peer, row, s)
        }
        Transport::Uds | Transport::Udp => {
            let (mine, theirs) =
                if row.transport == Transport::Uds { link::uds_pair()? } else { link::udp_pair()? };
            let what =
                if row.transport == Transport::Uds { "driver's Unix socket" } else { "driver's UDP socket" };
            let link = SocketLink::new(mine, row.waits.driver == WaitMode::Poll, what)?;
            let peer = spawn_with_fd(s, args, theirs, peer_cpu)?;
            exchange(link, peer, row, s)
        }
        Transport::Shm => {
            let (floor, theirs) = Floor::create()?;
            let peer = spawn_with_fd(s, args, theirs, peer_cpu)?;
            exchange(FloorDriver(floor), peer, row, s)
        }
    }
}

/// Starts the peer with `fd` inherited, then closes the driver's copy of it, so that the
/// driver's own end reads end-of-file (uds) if the peer dies.
fn spawn_with_fd(s: &Settings, mut args: Vec<OsString>, fd: OwnedFd, cpu: Option<usize>) -> Result<Peer> {
    args.extend([OsString::from("--fd"), OsString::from(fd.as_raw_fd().to_string())]);
    let peer = Peer::spawn(&s.exe, &args, cpu, Some(&fd))?;
    drop(fd);
    Ok(peer)
}

/// The row's exchange: probes, warm-up, measured samples, end marker.
fn exchange<L: DriverLink>(mut link: L, mut peer: Peer, row: Row, s: &Settings) -> Result<RowResult> {
    peer.wait_ready(READY_TIMEOUT)?;
    let mut seq = 0u64;
    let started = Instant::now();
    loop {
        seq += 1;
        let mut probe = State { seq, iteration: phase::WARMUP, ..State::default() };
        link.send_state(&mut probe)?;
        if answer(&mut link, seq, PROBE_INTERVAL)?.is_some() {
            break;
        }
        peer.check_alive()?;
        if signals::stop_requested() {
            bail!("interrupted by {}", signals::describe());
        }
        if started.elapsed() > READY_TIMEOUT {
            bail!("the peer answered no probe within {READY_TIMEOUT:?}");
        }
    }

    let periodic = row.pacing == Pacing::Periodic;
    let samples = if periodic { s.samples } else { s.b2b_samples };
    let total = s.warmup + samples + 1;
    let mut hops = LoopLatency::default();
    let mut misses = 0u64;
    let mut window = (0, 0);
    let mut next_tick = now_ns() + s.period_ns;
    for i in 0..total {
        let phase = if i < s.warmup {
            phase::WARMUP
        } else if i < s.warmup + samples {
            phase::MEASURE
        } else {
            phase::END
        };
        if i == s.warmup {
            window = (sys::thread_cpu_ns(), now_ns());
        }
        if periodic {
            sleep_to_tick(&mut link, next_tick, s.tick_spin_ns);
            next_tick += s.period_ns;
            let now = now_ns();
            if now > next_tick {
                // Overslept a whole period (machine suspended, heavy load): re-anchor, as the plant does.
                next_tick = now + s.period_ns;
            }
        }
        seq += 1;
        let mut state = State { seq, iteration: phase, sample: i, ..State::default() };
        link.send_state(&mut state)?;
        let Some((command, received_ns)) = answer(&mut link, seq, ANSWER_TIMEOUT)? else {
            peer.check_alive()?;
            if signals::stop_requested() {
                bail!("interrupted by {}", signals::describe());
            }
            bail!("no answer to state {seq} (sample {i}) within {ANSWER_TIMEOUT:?}");
        };
        if phase == phase::MEASURE {
            hops.record(&command, received_ns);
            if periodic && received_ns > next_tick {
                misses += 1;
            }
        }
    }
    let driver = (sys::thread_cpu_ns() - window.0, now_ns() - window.1);
    let report = peer.finish(PEER_EXIT_TIMEOUT)?;
    if report.answered < total as u64 {
        bail!("the peer answered {} states, the driver sent at least {total}", report.answered);
    }
    Ok(RowResult::new(row, &hops, misses, driver, (report.cpu_ns, report.window_ns)))
}

/// Waits for the answer to state `seq`, skipping answers to older states (probes, or the
/// previous row's last state that an iceoryx2 history replays).
fn answer<L: DriverLink>(link: &mut L, seq: u64, timeout: Duration) -> Result<Option<(Command, u64)>> {
    let deadline = Instant::now() + timeout;
    loop {
        match link.wait_command(deadline.saturating_duration_since(Instant::now()))? {
            Some((c, received_ns)) if c.state_seq == seq => return Ok(Some((c, received_ns))),
            Some(_) => {}
            None => return Ok(None),
        }
    }
}

/// The realtime plant's tick: sleep to an absolute deadline `lead_ns` early, warm up the send
/// path, spin to the tick.
fn sleep_to_tick<L: DriverLink>(link: &mut L, tick_ns: u64, lead_ns: u64) {
    sleep_until_ns(tick_ns.saturating_sub(lead_ns));
    if lead_ns > 0 {
        rlilc_contract::wait::spin_until_warm(tick_ns, || link.warm_up());
    }
}
