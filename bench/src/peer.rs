//! `rlilc bench latency-peer` (hidden; started by `bench latency`): the controller's side of one
//! row. It answers every [`State`] with a [`Command`] stamped exactly as the controller process
//! stamps it (`received_ns` when the state came off the wire, `published_ns` just before the
//! send, the state's `seq` and `published_ns` echoed), but computes no control law: the row
//! measures the transport and the wake-ups, not the PID. It prints [`READY_LINE`] once its ports
//! are open, and a [`PeerReport`] after answering the end marker.

use crate::floor::{Floor, FloorPeer};
use crate::link::{IoxPeer, PeerLink, SocketLink, WaiterTiming};
use crate::phase;
use crate::plan::{Transport, WaitMode};
use crate::sys::{PeerReport, READY_LINE};
use anyhow::{Context, Result, bail};
use rlilc_contract::cli::EXIT_FAILURE;
use rlilc_contract::clock::{self, now_ns, process_cpu_ns};
use rlilc_contract::config::WaitStrategy;
use rlilc_contract::log_line;
use rlilc_contract::services::Endpoint;
use rlilc_contract::signals;
use rlilc_contract::wire::Command;
use std::io::Write as _;
use std::os::fd::{FromRawFd, OwnedFd};
use std::process::ExitCode;
use std::time::Duration;

/// Longest silence between two states before the peer gives up (the driver probes every 50 ms
/// and publishes at least every 10 ms once the row runs).
const STATE_TIMEOUT: Duration = Duration::from_secs(10);

/// Options of the peer (set by the driver, not meant for people).
#[derive(Debug, Clone, clap::Args)]
pub struct PeerArgs {
    /// Transport of the row.
    #[arg(long, value_enum)]
    pub transport: Transport,
    /// How this side waits for each state.
    #[arg(long, value_enum)]
    pub wait: WaitMode,
    /// How the driver waits for each command (iceoryx2: whether to notify it).
    #[arg(long, value_enum)]
    pub driver_wait: WaitMode,
    /// iceoryx2 domain of the row.
    #[arg(long, default_value = "")]
    pub domain: String,
    /// iceoryx2 vehicle id of the row.
    #[arg(long, default_value = "")]
    pub vehicle: String,
    /// Inherited descriptor: the socket (uds, udp) or the shared-memory segment (shm).
    #[arg(long)]
    pub fd: Option<i32>,
    /// Hybrid spin budget [us].
    #[arg(long)]
    pub spin_budget_us: u64,
    /// Period of periodic traffic [us].
    #[arg(long)]
    pub period_us: u64,
}

/// Entry point; any failure is printed and exits 1.
pub fn main(args: PeerArgs) -> ExitCode {
    signals::install();
    clock::tighten_timer_slack();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            log_line!("[bench-peer] error: {e:#}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}

fn strategy(wait: WaitMode) -> Result<WaitStrategy> {
    wait.strategy().with_context(|| format!("iceoryx2 cannot wait with {}", wait.name()))
}

fn run(args: &PeerArgs) -> Result<()> {
    let timing = WaiterTiming {
        spin_budget: Duration::from_micros(args.spin_budget_us),
        period: Duration::from_micros(args.period_us),
    };
    match args.transport {
        Transport::Iceoryx2 => {
            let endpoint = Endpoint { domain: args.domain.clone(), vehicle: args.vehicle.clone() };
            endpoint.validate().map_err(anyhow::Error::msg)?;
            serve(IoxPeer::open(&endpoint, strategy(args.wait)?, strategy(args.driver_wait)?, timing)?)
        }
        Transport::Uds | Transport::Udp => {
            let poll = match args.wait {
                WaitMode::Block => false,
                WaitMode::Poll => true,
                other => bail!("a socket cannot wait with {}", other.name()),
            };
            serve(SocketLink::new(inherited(args.fd)?, poll, "peer socket")?)
        }
        Transport::Shm => serve(FloorPeer::new(Floor::map(inherited(args.fd)?)?)),
    }
}

/// Takes ownership of the descriptor the driver handed down.
fn inherited(fd: Option<i32>) -> Result<OwnedFd> {
    let fd = fd.context("--fd is required for this transport")?;
    // SAFETY: F_GETFD only reads the descriptor's flags; an invalid number gives -1.
    if fd <= 2 || unsafe { libc::fcntl(fd, libc::F_GETFD) } < 0 {
        bail!("--fd {fd} is not a descriptor inherited from the driver");
    }
    // SAFETY: the driver passed this open descriptor to us alone (it cleared close-on-exec only
    // for it); nothing else in this process owns or closes it.
    Ok(unsafe { OwnedFd::from_raw_fd(fd) })
}

/// Answers states until the end marker.
fn serve<L: PeerLink>(mut link: L) -> Result<()> {
    let mut out = std::io::stdout();
    writeln!(out, "{READY_LINE}").and_then(|()| out.flush()).context("tell the driver we are ready")?;
    let mut seq = 0u64;
    // (CPU, wall) at the start of the measured window, read *after* answering the first
    // measured state: CLOCK_PROCESS_CPUTIME_ID is a system call, kept out of the measured path.
    let mut window: Option<(u64, u64)> = None;
    loop {
        let Some((state, received_ns)) = link.wait_state(STATE_TIMEOUT)? else {
            if signals::stop_requested() {
                // The driver stopped the row (or the terminal's Ctrl-C reached us too): it
                // reports that itself.
                return Ok(());
            }
            bail!("no state for {STATE_TIMEOUT:?}: is the driver gone?");
        };
        seq += 1;
        let mut command = Command {
            seq,
            state_seq: state.seq,
            state_published_ns: state.published_ns,
            received_ns,
            iteration: state.iteration,
            sample: state.sample,
            ..Command::default()
        };
        link.send_command(&mut command)?;
        match state.iteration {
            phase::MEASURE if window.is_none() => window = Some((process_cpu_ns(), now_ns())),
            phase::END => {
                let (cpu_ns, wall_ns) = (process_cpu_ns(), now_ns());
                let (cpu0, wall0) = window.unwrap_or((cpu_ns, wall_ns));
                let report = PeerReport {
                    cpu_ns: cpu_ns - cpu0,
                    window_ns: wall_ns.saturating_sub(wall0),
                    answered: seq,
                };
                writeln!(out, "{}", report.line())
                    .and_then(|()| out.flush())
                    .context("report to the driver")?;
                return Ok(());
            }
            _ => {}
        }
    }
}
