//! The controller process: wakes on each state (never on a timer), answers it with a command,
//! asks the plant to reset between iterations, publishes an iteration report after each one,
//! serves gain requests, and saves its learning after every iteration.
//!
//! When states stop coming it holds: it says so once and polls once per period (no spinning)
//! until they return. A plant that restarts (idle again mid-run) gets the interrupted iteration
//! flown again.

use crate::controller::Controller;
use crate::persist;
use anyhow::{Context, Result};
use rlilc_contract::cli::{Argv, EXIT_FAILURE, EXIT_USAGE, Override, ProcessArgs};
use rlilc_contract::clock::now_ns;
use rlilc_contract::config::Scenario;
use rlilc_contract::log_line;
use rlilc_contract::metrics::MetricDetail;
use rlilc_contract::services::{self, Depth, Endpoint, IpcContext, IpcError, Services};
use rlilc_contract::signals;
use rlilc_contract::wait::Waiter;
use rlilc_contract::wire::*;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// The controller process: PID / PID+ILC / sliding mode on the plant's state samples.
#[derive(Debug, clap::Parser)]
#[command(name = "rlilc-controller", version, about, long_about = None)]
pub struct ControllerArgs {
    #[command(flatten)]
    pub common: ProcessArgs,

    /// How to wait for each state (overrides `timing.controller_wait`).
    #[arg(long, value_enum, value_name = "STRATEGY")]
    pub wait: Option<rlilc_contract::config::WaitStrategy>,

    /// Learning state file: saved after every iteration and, if present at start, resumed from
    /// (the feedforward survives a controller crash). Without it nothing is saved.
    #[arg(long, value_name = "FILE")]
    pub state_file: Option<PathBuf>,

    /// Start with the ILC gains of this learned-gains file (written by `rlilc learner`).
    #[arg(long, value_name = "FILE")]
    pub gains: Option<PathBuf>,

    /// Do not fly until a learner sends gains; then fly `run.iterations` iterations from the
    /// one they apply to (each accepted request extends the run that far).
    #[arg(long)]
    pub await_gains: bool,
}

impl ControllerArgs {
    /// The command line that parses back into these options (the launcher starts the
    /// controller with it).
    pub fn to_args(&self) -> Vec<std::ffi::OsString> {
        let Self { common, wait, state_file, gains, await_gains } = self;
        Argv::of::<Self>()
            .common(common)
            .choice("wait", *wait)
            .value("state_file", state_file.as_ref())
            .value("gains", gains.as_ref())
            .flag("await_gains", *await_gains)
            .into_args()
    }
}

/// Entry point; maps failures to exit codes.
pub fn main(args: ControllerArgs) -> ExitCode {
    let (mut scenario, endpoint) =
        match args.common.start_process("controller", &[("--wait", args.wait.map(Override::ControllerWait))])
        {
            Ok(v) => v,
            Err(code) => return code,
        };
    rlilc_contract::clock::tighten_timer_slack();
    if let Some(path) = &args.gains {
        // Learned for this mode and inside the scenario's [rl] bounds: what the gains service
        // would accept.
        match rlilc_contract::gains_file::LearnedGains::read_for(path, &scenario) {
            Ok(g) => {
                scenario.ilc.kp = g.kp;
                scenario.ilc.kd = g.kd;
            }
            Err(e) => {
                log_line!("[controller] error: {e}");
                return ExitCode::from(EXIT_USAGE);
            }
        }
    }
    match run(&scenario, &endpoint, args.state_file.as_deref(), args.await_gains) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            log_line!("[controller] error: {e:#}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}

type Client = services::Client<ResetRequest, ResetResponse>;
type Pending = services::PendingResponse<ResetRequest, ResetResponse>;

/// Where the controller is in the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// Waiting for a learner's gains before flying (`--await-gains`).
    AwaitingGains,
    /// A reset to `iteration` is to be requested (or was, and is awaited).
    Starting { iteration: u32 },
    /// Flying `iteration`.
    Flying,
    /// The end of the run is requested.
    Ending,
}

/// Runs the controller until the run ends or a signal arrives.
pub fn run(
    scenario: &Scenario,
    endpoint: &Endpoint,
    state_file: Option<&std::path::Path>,
    await_gains: bool,
) -> Result<()> {
    let node = endpoint.node("controller")?;
    let services = Services::open(&node, endpoint)?;
    let fingerprint = rlilc_contract::checksum::scenario_fingerprint(scenario);
    let mut controller = Controller::new(scenario, MetricDetail::Full);
    let total = scenario.run.iterations;
    // The run's last iteration: known now, or once a learner's gains come (--await-gains), or
    // the one the state file says when resuming (a resumed run ends where the first would have).
    let mut last_iteration = (!await_gains).then(|| total - 1);
    let mut first_iteration = 0;
    if let Some(path) = state_file
        && let Some(saved) = persist::load(path, fingerprint)?
    {
        first_iteration = saved.state.next_iteration;
        let s = &saved.state;
        log_line!(
            "[controller] resuming from {}: iteration {first_iteration}, gains ({}, {}){}",
            path.display(),
            s.kp,
            s.kd,
            if s.diverged { ", diverged (feedback only)" } else { "" }
        );
        if saved.last_iteration.is_some() {
            last_iteration = saved.last_iteration;
        }
        controller.restore(saved.state).map_err(anyhow::Error::msg).context("restore learning state")?;
    }
    if let Some(last) = last_iteration
        && first_iteration > last
    {
        log_line!(
            "[controller] all iterations up to {last} already flown according to the state file; nothing to do"
        );
        return Ok(());
    }

    let state_sub = services.state.subscriber(Depth::Newest)?;
    let command_pub = services.command.publisher()?;
    let reset_client: Client = services.reset.client()?;
    let report_pub = services.iteration_report.publisher()?;
    let gains_server = services.gains.server()?;
    let gains_pub = services.current_gains.publisher()?;
    let wake_plant = services.wake_plant.notifier()?;
    let notify_plant = scenario.timing.plant_wait.needs_notification();
    let waiter = Waiter::new(
        scenario.timing.controller_wait,
        Duration::from_micros(scenario.timing.spin_budget_us),
        scenario.timing.period(),
        services.wake_controller.listener()?,
    );
    let publish_gains = |controller: &Controller, from_iteration: u32| -> Result<(), IpcError> {
        let (kp, kd) = controller.gains();
        gains_pub
            .send_copy(CurrentGains { kp, kd, from_iteration, method: controller.method() as u32 })
            .map(|_| ())
            .ipc(|| "publish current gains".into())
    };
    publish_gains(&controller, first_iteration)?;
    log_line!(
        "[controller] up: {} for {total} iterations, waiting with {}",
        controller.method().name(),
        scenario.timing.controller_wait.name()
    );

    let period = scenario.timing.period();
    let stale_after = period * scenario.timing.stale_state_periods;
    let mut phase = if last_iteration.is_none() {
        log_line!("[controller] waiting for gains from a learner before flying");
        Phase::AwaitingGains
    } else {
        Phase::Starting { iteration: first_iteration }
    };
    // A state file that cannot be written must not stop the flight: say so once, fly on.
    let mut save_failing = false;
    let mut pending: Option<Pending> = None;
    // Set once the plant accepted the reset for the iteration we are starting or flying: the
    // sequence number its first state after that reset carries.
    let mut reset_seq: Option<u64> = None;
    let mut holding = false;
    let mut last_seq = 0u64;
    let mut iteration_started_ns = 0u64;
    // The plant's state publisher, as its last reset answer named it: states from any other
    // publisher are ignored (a foreign process must not steer the controller).
    let mut plant_publisher: Option<u128> = None;
    let mut foreign_states = 0u64;
    let commander = port_id_halves(command_pub.id().value());

    while !signals::stop_requested() {
        // Gain requests are rare: poll them once per wake-up.
        while let Some(active) = gains_server.receive().ipc(|| "receive gains request".into())? {
            let g = *active.payload();
            let response = match controller.request_gains(g.kp, g.kd, g.reset_feedforward != 0) {
                Ok(from) => {
                    // 4 decimals: the learner's grid points carry float noise (min + 23 * 0.05).
                    log_line!(
                        "[controller] gains ({:.4}, {:.4}) accepted, apply from iteration {from}",
                        g.kp,
                        g.kd
                    );
                    if await_gains {
                        last_iteration = Some(from + total - 1);
                        if phase == Phase::AwaitingGains {
                            phase = Phase::Starting { iteration: from };
                        }
                    }
                    GainsResponse {
                        accepted: 1,
                        applies_from_iteration: from,
                        refusal: refusal::NONE,
                        reserved: 0,
                        kp: g.kp,
                        kd: g.kd,
                    }
                }
                Err(why) => {
                    log_line!("[controller] gains ({}, {}) refused: {why}", g.kp, g.kd);
                    let (kp, kd) = controller.gains();
                    GainsResponse {
                        accepted: 0,
                        applies_from_iteration: 0,
                        refusal: why.code(),
                        reserved: 0,
                        kp,
                        kd,
                    }
                }
            };
            active
                .loan_uninit()
                .ipc(|| "loan gains response".into())?
                .write_payload(response)
                .send()
                .ipc(|| "send gains response".into())?;
        }

        if poll_reset(&mut pending, &mut reset_seq, &mut plant_publisher)? && phase == Phase::Ending {
            log_line!("[controller] run complete");
            return Ok(());
        }
        if let Phase::Starting { iteration } = phase
            && pending.is_none()
            && reset_seq.is_none()
            && !holding
        {
            {
                pending = Some(request_reset(
                    &reset_client,
                    ResetRequest { next_iteration: iteration, end_of_run: 0, commander },
                )?);
                if notify_plant {
                    wake_plant.notify().ipc(|| "notify plant".into())?;
                }
            }
        }

        let received = if holding {
            // Stale: poll once per period instead of spinning or blocking on a silent peer.
            std::thread::sleep(period);
            state_sub.receive().ipc(|| "receive state".into())?.map(|s| (*s, s.origin().value()))
        } else {
            let mut polls = 0u32;
            waiter.wait_for(
                stale_after,
                || {
                    // While spinning for the next state, keep the command's send path warm.
                    polls = polls.wrapping_add(1);
                    if polls.is_multiple_of(services::WARM_UP_EVERY_POLLS) {
                        services::warm_up(&command_pub);
                    }
                    Ok(state_sub.receive().ipc(|| "receive state".into())?.map(|s| (*s, s.origin().value())))
                },
                |(s, _): &(State, u128)| Some(s.published_ns),
            )?
        };
        let Some((state, from)) = received else {
            if !holding && !signals::stop_requested() && phase != Phase::Ending {
                log_line!(
                    "[controller] no state for {} periods: holding (waiting for the plant)",
                    scenario.timing.stale_state_periods
                );
                holding = true;
            }
            continue;
        };
        let received_ns = now_ns();
        // Only the plant's own states count; while it is silent, an idle state from a new
        // publisher may be the plant restarted (it is reset and names its new publisher then).
        let idle = state.flags & state_flags::IDLE != 0;
        if plant_publisher.is_some_and(|p| p != from) && !(holding && idle) {
            foreign_states += 1;
            if foreign_states == 1 {
                log_line!(
                    "[controller] ignoring states from publisher {from:x}, not the plant's ({:x})",
                    plant_publisher.unwrap_or_default()
                );
            }
            continue;
        }
        if holding {
            log_line!("[controller] states back");
            holding = false;
        }
        let restarted = state.seq < last_seq;
        last_seq = state.seq;
        if state.flags & state_flags::IDLE != 0 {
            // Idle states from before our reset are leftovers in the queue; one from after it
            // (or from a plant whose sequence started over) means the plant lost our flight.
            let lost = restarted || reset_seq.is_some_and(|first| state.seq >= first);
            if lost && !matches!(phase, Phase::Ending | Phase::AwaitingGains) {
                let iteration = controller.iteration().max(match phase {
                    Phase::Starting { iteration } => iteration,
                    _ => 0,
                });
                log_line!("[controller] the plant restarted; flying iteration {iteration} again");
                phase = Phase::Starting { iteration };
                reset_seq = None;
                pending = None;
            }
            continue;
        }
        if let Phase::Starting { iteration } = phase {
            // The plant answers a reset before it publishes the new iteration's first state, so
            // the answer is in by now if this state is that first one.
            poll_reset(&mut pending, &mut reset_seq, &mut plant_publisher)?;
            if state.iteration == iteration
                && state.sample == 0
                && reset_seq.is_some_and(|first| state.seq >= first)
            {
                controller.begin_iteration(iteration);
                iteration_started_ns = received_ns;
                phase = Phase::Flying;
            }
        }

        let mut command = controller.step(&state, received_ns);
        command.published_ns = now_ns();
        command_pub.send_copy(command).ipc(|| "publish command".into())?;
        if notify_plant {
            wake_plant.notify().ipc(|| "notify plant".into())?;
        }

        if phase == Phase::Flying && controller.iteration_complete() {
            let (mut report, _) = controller.end_iteration();
            report.wall_ns = received_ns - iteration_started_ns;
            let last = last_iteration.is_some_and(|l| report.iteration >= l);
            report.end_of_run = last as u32;
            if let Some(path) = state_file {
                let saved = persist::Saved { state: controller.learning_state(), last_iteration };
                match persist::save(path, &saved, fingerprint) {
                    Ok(()) if save_failing => {
                        log_line!("[controller] the learning state is saved again ({})", path.display());
                        save_failing = false;
                    }
                    Ok(()) => {}
                    Err(e) if !save_failing => {
                        log_line!(
                            "[controller] cannot save the learning state: {e}; flying on (a crash from here on \
                             would lose what iteration {} and later learn)",
                            report.iteration
                        );
                        save_failing = true;
                    }
                    Err(_) => {}
                }
            }
            report_pub.send_copy(report).ipc(|| "publish iteration report".into())?;
            log_line!(
                "[controller] iteration {:>3}: total error {:>10.4} m s  rms {:.4} m  max {:.4} m  lag {:+.4} s{}",
                report.iteration,
                report.total_error_m_s,
                report.rms_m,
                report.max_error_m,
                report.lag_ls_s,
                if report.diverged != 0 { "  DIVERGED: feedforward dropped, feedback only" } else { "" }
            );
            if controller.method() == Method::Ilc {
                publish_gains(&controller, report.iteration + 1)?;
            }
            reset_seq = None;
            let request = if last {
                phase = Phase::Ending;
                ResetRequest { next_iteration: 0, end_of_run: 1, commander }
            } else {
                phase = Phase::Starting { iteration: report.iteration + 1 };
                ResetRequest { next_iteration: report.iteration + 1, end_of_run: 0, commander }
            };
            pending = Some(request_reset(&reset_client, request)?);
            if notify_plant {
                wake_plant.notify().ipc(|| "notify plant".into())?;
            }
        }
    }
    log_line!("[controller] stopping on {}", signals::describe());
    Ok(())
}

/// Takes the plant's answer to the pending reset request, if it has come; true when one came
/// (then `reset_seq` and `plant_publisher` hold what it said). A request whose server vanished
/// (the plant died) is dropped, so it is asked again.
fn poll_reset(
    pending: &mut Option<Pending>,
    reset_seq: &mut Option<u64>,
    plant_publisher: &mut Option<u128>,
) -> Result<bool> {
    let Some(p) = pending else { return Ok(false) };
    if let Some(response) = p.receive().ipc(|| "receive reset response".into())? {
        if response.accepted == 0 {
            anyhow::bail!("the plant refused a reset request");
        }
        *reset_seq = Some(response.first_state_seq);
        *plant_publisher = Some(port_id_of(response.state_publisher));
        *pending = None;
        return Ok(true);
    }
    if !p.is_connected() {
        *pending = None;
        *reset_seq = None;
    }
    Ok(false)
}

fn request_reset(client: &Client, request: ResetRequest) -> Result<Pending, IpcError> {
    client
        .loan_uninit()
        .ipc(|| "loan reset request".into())?
        .write_payload(request)
        .send()
        .ipc(|| "send reset request".into())
}

#[cfg(test)]
mod argv_tests {
    #[test]
    fn the_command_line_parses_back() {
        rlilc_contract::cli::assert_parses_back(
            &[
                "--wait",
                "spin",
                "--state-file",
                "st.bin",
                "--gains",
                "g.toml",
                "--await-gains",
                "--vehicle",
                "v2",
            ],
            super::ControllerArgs::to_args,
        );
    }
}
