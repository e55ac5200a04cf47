//! `rlilc bench ...`: measurements behind the project's claims.
//!
//! `rlilc bench latency` ([`latency`]) is the loop-latency harness: the real state/command
//! exchange between two processes, over iceoryx2 with each waiting strategy, a Unix domain
//! socket, UDP on loopback and a raw shared-memory floor, at 100 Hz and back to back, in one run.
//! `rlilc bench lag` ([`lag`]) shows feedback lag against the learned feedforward, with and
//! without added delay in the command path. `rlilc bench link` ([`ground`]) flies a vehicle and
//! its ground station over the ground link, plain TCP against mutual TLS. `rlilc bench soak` ([`soak`]) runs the realtime
//! pipeline for minutes and judges it against the realtime goals. `docs/BENCHMARKS.md` explains
//! how to read them.
//!
//! The `rlilc` binary dispatches its `bench` subcommand here ([`run`]). The harness runs other
//! processes by re-executing that binary: `latency` its hidden `bench latency-peer` (one peer per
//! row, started through `rlilc_contract::supervise`), `soak` its `launch` and `report`.

pub mod attribution;
pub mod figures;
pub mod floor;
pub mod ground;
pub mod lag;
pub mod latency;
pub mod link;
pub mod peer;
pub mod plan;
pub mod report;
pub mod soak;
pub mod sys;

use std::process::ExitCode;

/// `rlilc bench ...`.
#[derive(Debug, clap::Subcommand)]
pub enum BenchAction {
    /// Loop latency of the state/command exchange between two processes, per transport.
    ///
    /// The driver (this process) plays the plant: it publishes the real `State` and waits for the
    /// `Command` answering it. A peer process (this binary again) plays the controller. Every
    /// transport carries the same messages with the same stamps: iceoryx2 through the contract's
    /// services and waiting strategies, a Unix domain socket (SOCK_SEQPACKET) and UDP on
    /// 127.0.0.1 with the structs' bytes, and the physical floor: one shared cache line, both
    /// sides spinning. Each row runs at 100 Hz on absolute deadlines (as the realtime plant) and
    /// back to back, in each placement (pinned to two CPUs, unpinned, both on one CPU), since
    /// transports gain or lose differently from placement. Prints the table (p50/p90/p99/p99.9/
    /// max, CPU of each side) and the goals, each competitor at its best placement, and writes a
    /// CSV.
    ///
    /// The default table (44 rows) takes about 7 minutes; select rows with --transport,
    /// --pacing, --iceoryx2-wait, --socket-wait and --placement. Exit codes: 0 every row
    /// measured; 1 a row failed (the others are still shown); 2 bad command line; 130
    /// interrupted.
    Latency(latency::LatencyArgs),
    /// Feedback lag and total error per iteration, PID vs PID + ILC, and under added delay in the
    /// command path (in-process twin, the same code as the processes).
    Lag(lag::LagArgs),
    /// The realtime pipeline as a user runs it, for many minutes: `rlilc launch --clock realtime
    /// --no-learner` (recorder included, defaults unless --launch-arg says otherwise) for
    /// --minutes of flight, optionally beside --load busy threads. Prints the launcher's summary
    /// and the realtime goals (loop p99 <= 50 us, p99.9 <= 500 us, jitter p99 <= 50 us, no
    /// deadline misses or under load at most 0.1 %, <= 15 % of a core per loop process) met or
    /// missed, appends a line to a CSV and plots the recording (rlilc report). Meanwhile it
    /// samples the host's steal counters every 10 ms (/proc/stat: time a hypervisor ran
    /// something else while a vCPU wanted to run; written to host-steal.csv in the run
    /// directory) and says how much more of it there was around the slow samples than around
    /// the others: on a VM, where the tail comes from. Exit codes: 0 the soak ran (goals missed
    /// are reported, not an error); 1 the launch failed; 2 bad command line.
    Soak(soak::SoakArgs),
    /// The ground link's cost: a vehicle and its ground station on loopback, over plain TCP and
    /// over mutual TLS, alternating, in one run.
    ///
    /// Each row is `rlilc launch --side vehicle` and `--side ground` (realtime, --no-learner, one
    /// iteration of a --seconds trajectory, the recorder on the ground), each in its own domain.
    /// Prints each row's states at the ground, losses, state age on arrival, time on the wire and
    /// each side's link CPU, then the goals: TLS at most 10 % more link CPU per side and at most
    /// 1 ms more median age than TCP (medians over the rounds). Needs a binary built with the
    /// `link` feature. Exit codes: 0 measured (goals missed are reported, not an error); 1 a row
    /// failed; 2 bad command line.
    Link(ground::LinkBenchArgs),
    /// The peer process of `bench latency` (started by it, one per row).
    #[command(hide = true)]
    LatencyPeer(peer::PeerArgs),
}

/// Runs a bench subcommand.
pub fn run(action: BenchAction) -> ExitCode {
    match action {
        BenchAction::Latency(args) => latency::main(&args),
        BenchAction::LatencyPeer(args) => peer::main(args),
        BenchAction::Lag(args) => lag::main(&args),
        BenchAction::Soak(args) => soak::main(&args),
        BenchAction::Link(args) => ground::main(&args),
    }
}

/// The phase of a row's exchange, carried in `State::iteration` and echoed in
/// `Command::iteration` (the harness flies no iterations, so the field is free; nothing else
/// changes meaning).
pub mod phase {
    /// Probes and warm-up samples: answered, not recorded.
    pub const WARMUP: u32 = 0;
    /// Recorded samples.
    pub const MEASURE: u32 = 1;
    /// The end marker: the peer answers it, reports and exits.
    pub const END: u32 = 2;
}
