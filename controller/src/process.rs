//! The controller process: wakes on each state (never on a timer), answers it with a command,
//! asks the plant to reset between iterations, publishes an iteration report after each one,
//! serves gain requests, and saves its learning after every iteration.
//!
//! When states stop coming it holds: it says so once and polls once per period (no spinning)
//! until they return. A plant that restarts (idle again mid-run) gets the interrupted iteration
//! flown again.

use crate::persist;
use crate::sequencer::{Phase, Sequencer, StateAction};
use anyhow::{Context, Result};
use rlilc_contract::cli::{Argv, EXIT_FAILURE, EXIT_USAGE, Override, ProcessArgs};
use rlilc_contract::clock::now_ns;
use rlilc_contract::commander::{CommanderKey, KEY_ENV};
use rlilc_contract::config::Scenario;
use rlilc_contract::log_line;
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
    /// (the feedforward survives a controller crash). Without it nothing is saved. A file is
    /// held to the scenario's bounds (gains the gains service accepts or the scenario's own,
    /// a feedforward the vehicle can fly, the scenario's horizon): one outside them, damaged or
    /// of another scenario is refused, naming the field (exit 2).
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
    // A state file is input like the scenario: one that is damaged, foreign or out of the
    // scenario's bounds is refused before anything flies.
    let expected = persist::Expected::of(&scenario);
    let resumed = match args.state_file.as_deref().map(|path| persist::load(path, &expected)).transpose() {
        Ok(resumed) => resumed.flatten(),
        Err(e) => {
            log_line!("[controller] error: {e}");
            return ExitCode::from(if e.is_bad_file() { EXIT_USAGE } else { EXIT_FAILURE });
        }
    };
    match run(&scenario, &endpoint, args.state_file.as_deref(), resumed, args.await_gains) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            log_line!("[controller] error: {e:#}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}

type Client = services::Client<ResetRequest, ResetResponse>;
type Pending = services::PendingResponse<ResetRequest, ResetResponse>;

/// Runs the controller until the run ends or a signal arrives, saving its learning into
/// `state_file` after every iteration; `resumed` is what that file held at start
/// ([`persist::load`]). Where the run is, and what each state, answer and request means for it,
/// is the [`Sequencer`]'s; this is the port code.
pub fn run(
    scenario: &Scenario,
    endpoint: &Endpoint,
    state_file: Option<&std::path::Path>,
    resumed: Option<persist::Saved>,
    await_gains: bool,
) -> Result<()> {
    // The launcher's key, for every reset request: a plant it started obeys nothing else.
    let key = CommanderKey::from_env().with_context(|| format!("read the commander key ({KEY_ENV})"))?;
    let node = endpoint.node("controller")?;
    let services = Services::open(&node, endpoint)?;
    let fingerprint = rlilc_contract::checksum::scenario_fingerprint(scenario);
    let mut run = Sequencer::new(scenario, await_gains);
    if let Some(path) = state_file
        && let Some(saved) = resumed
    {
        restore(&mut run, path, saved)?;
    }
    if let Some(last) = run.already_complete() {
        log_line!(
            "[controller] all iterations up to {last} already flown according to the state file; nothing to do"
        );
        return Ok(());
    }

    let ports = Ports::open(&services, scenario)?;
    let commander = port_id_halves(ports.command.id().value());
    ports.publish_gains(&run, run.first_iteration())?;
    log_line!(
        "[controller] up: {} for {} iterations, waiting with {}",
        run.controller().method().name(),
        scenario.run.iterations,
        scenario.timing.controller_wait.name()
    );
    if run.phase() == Phase::AwaitingGains {
        log_line!("[controller] waiting for gains from a learner before flying");
    }

    let period = scenario.timing.period();
    let stale_after = period * scenario.timing.stale_state_periods;
    // A state file that cannot be written must not stop the flight: say so once, fly on.
    let mut save_failing = false;
    let mut pending: Option<Pending> = None;

    while !signals::stop_requested() {
        // Gain requests are rare: poll them once per wake-up.
        ports.answer_gains_requests(&mut run)?;
        poll_reset(&mut pending, &mut run)?;
        if run.phase() == Phase::Complete {
            log_line!("[controller] run complete");
            return Ok(());
        }
        let wake = ports.notify_plant.then_some(&ports.wake_plant);
        send_reset_if_due(&mut run, commander, key, &mut pending, &ports.reset, wake)?;

        let Some((state, from)) = ports.next_state(run.holding(), period, stale_after)? else {
            if !signals::stop_requested() && run.no_state() {
                log_line!(
                    "[controller] no state for {} periods: holding (waiting for the plant)",
                    scenario.timing.stale_state_periods
                );
            }
            continue;
        };
        let received_ns = now_ns();
        if run.awaits_answer() {
            // The plant answers a reset before it publishes the new iteration's first state, so
            // the answer is in by now if this state is that first one.
            poll_reset(&mut pending, &mut run)?;
        }
        let outcome = run.state(&state, from, received_ns);
        if outcome.resumed {
            log_line!("[controller] states back");
        }
        let (command, finished) = match outcome.action {
            StateAction::Foreign { publisher, plant, first } => {
                if first {
                    log_line!(
                        "[controller] ignoring states from publisher {publisher:x}, not the plant's ({plant:x})"
                    );
                }
                continue;
            }
            StateAction::Leftover => continue,
            StateAction::PlantRestarted { iteration } => {
                log_line!("[controller] the plant restarted; flying iteration {iteration} again");
                pending = None;
                continue;
            }
            StateAction::Answer { command, finished, .. } => (command, finished),
        };
        ports.answer(command, &run)?;

        let Some(report) = finished else { continue };
        if let Some(path) = state_file {
            save(path, &run, fingerprint, &mut save_failing, report.iteration);
        }
        ports.report.send_copy(report).ipc(|| "publish iteration report".into())?;
        log_report(&report, &run);
        if run.controller().method() == Method::Ilc {
            ports.publish_gains(&run, report.iteration + 1)?;
        }
        // The next reset (the next iteration, or the end of the run) is due now: the top of the
        // loop sends it.
    }
    log_line!("[controller] stopping on {}", signals::describe());
    Ok(())
}

/// Restores the learning state read from `path` (checked against the scenario by the caller).
fn restore(run: &mut Sequencer, path: &std::path::Path, saved: persist::Saved) -> Result<()> {
    let s = &saved.state;
    log_line!(
        "[controller] resuming from {}: iteration {}, gains ({}, {}){}",
        path.display(),
        s.next_iteration,
        s.kp,
        s.kd,
        if s.diverged { ", diverged (feedback only)" } else { "" }
    );
    run.resume(saved).map_err(anyhow::Error::msg).context("restore learning state")
}

/// Saves the learning state after an iteration. A failure is said once (and its end once), and
/// the flight goes on: a state file must not stop a vehicle.
fn save(path: &std::path::Path, run: &Sequencer, fingerprint: u64, failing: &mut bool, iteration: u32) {
    match persist::save(path, &run.saved(), fingerprint) {
        Ok(()) if *failing => {
            log_line!("[controller] the learning state is saved again ({})", path.display());
            *failing = false;
        }
        Ok(()) => {}
        Err(e) if !*failing => {
            log_line!(
                "[controller] cannot save the learning state: {e}; flying on (a crash from here on \
                 would lose what iteration {iteration} and later learn)"
            );
            *failing = true;
        }
        Err(_) => {}
    }
}

/// The iteration's line: its errors, and whether it diverged or was not learned from.
fn log_report(report: &IterationReport, run: &Sequencer) {
    log_line!(
        "[controller] iteration {:>3}: total error {:>10.4} m s  rms {:.4} m  max {:.4} m  lag {:+.4} s{}",
        report.iteration,
        report.total_error_m_s,
        report.rms_m,
        report.max_error_m,
        report.lag_ls_s,
        match (report.diverged != 0, report.not_learned) {
            (true, _) => "  DIVERGED: feedforward dropped, feedback only".to_string(),
            (false, 0) => String::new(),
            (false, flaws) => format!(
                "  NOT LEARNED ({}): feedforward unchanged, {}",
                rlilc_contract::wire::describe_flaws(flaws),
                if run.phase() == (Phase::Starting { iteration: report.iteration }) {
                    "flown again"
                } else {
                    "not flown again (as many flown again as the run is long)"
                }
            ),
        }
    );
}

/// The controller's ports, and how it waits for states.
struct Ports {
    state: services::Subscriber<State>,
    reset: Client,
    report: services::Publisher<IterationReport>,
    tracking: services::Publisher<Tracking>,
    gains: services::Server<GainsRequest, GainsResponse>,
    current_gains: services::Publisher<CurrentGains>,
    wake_plant: services::WakeNotifier,
    /// The plant waits on a wake-up event (its waiting strategy needs one).
    notify_plant: bool,
    waiter: Waiter,
    command: services::Publisher<Command>,
}

impl Ports {
    fn open(services: &Services, scenario: &Scenario) -> Result<Self> {
        let state = services.state.subscriber(Depth::Newest)?;
        let reset = services.reset.client()?;
        let report = services.iteration_report.publisher()?;
        let tracking = services.tracking.publisher()?;
        let gains = services.gains.server()?;
        let current_gains = services.current_gains.publisher()?;
        let wake_plant = services.wake_plant.notifier()?;
        let waiter = Waiter::new(
            scenario.timing.controller_wait,
            Duration::from_micros(scenario.timing.spin_budget_us),
            scenario.timing.period(),
            services.wake_controller.listener()?,
        );
        // The command publisher last: the launcher takes it as the sign that the controller is
        // up and then starts the learner, whose gains request must find the gains server there.
        let command = services.command.publisher()?;
        Ok(Self {
            state,
            reset,
            report,
            tracking,
            gains,
            current_gains,
            wake_plant,
            notify_plant: scenario.timing.plant_wait.needs_notification(),
            waiter,
            command,
        })
    }

    /// Says which gains are in force from `from_iteration` on.
    fn publish_gains(&self, run: &Sequencer, from_iteration: u32) -> Result<(), IpcError> {
        let controller = run.controller();
        let (kp, kd) = controller.gains();
        self.current_gains
            .send_copy(CurrentGains { kp, kd, from_iteration, method: controller.method() as u32 })
            .map(|_| ())
            .ipc(|| "publish current gains".into())
    }

    /// Answers every waiting gains request.
    fn answer_gains_requests(&self, run: &mut Sequencer) -> Result<()> {
        while let Some(active) = self.gains.receive().ipc(|| "receive gains request".into())? {
            let g = *active.payload();
            let (response, verdict) = run.gains_request(&g);
            match verdict {
                Ok(from) => {
                    // 4 decimals: the learner's grid points carry float noise (min + 23 * 0.05).
                    log_line!(
                        "[controller] gains ({:.4}, {:.4}) accepted, apply from iteration {from}",
                        g.kp,
                        g.kd
                    );
                    // Said at once, not after the next report: the iteration in flight is
                    // abandoned without one, and the recorder reads this to know it.
                    self.publish_gains(run, from)?;
                }
                Err(why) => log_line!("[controller] gains ({}, {}) refused: {why}", g.kp, g.kd),
            }
            active.send_copy(response).ipc(|| "send gains response".into())?;
        }
        Ok(())
    }

    /// The next state and its publisher, waited for with the scenario's strategy; `None` after
    /// `stale_after` without one. While `holding` (states went stale) it polls once per period
    /// instead of spinning or blocking on a silent peer.
    fn next_state(
        &self,
        holding: bool,
        period: Duration,
        stale_after: Duration,
    ) -> Result<Option<(State, u128)>> {
        let receive = || -> Result<Option<(State, u128)>, IpcError> {
            Ok(self.state.receive().ipc(|| "receive state".into())?.map(|s| (*s, s.origin().value())))
        };
        if holding {
            std::thread::sleep(period);
            return Ok(receive()?);
        }
        let mut polls = 0u32;
        let got = self.waiter.wait_for(
            stale_after,
            || {
                // While spinning for the next state, keep the command's send path warm.
                polls = polls.wrapping_add(1);
                if polls.is_multiple_of(services::WARM_UP_EVERY_POLLS) {
                    services::warm_up(&self.command);
                }
                receive()
            },
            |(s, _): &(State, u128)| Some(s.published_ns),
        )?;
        Ok(got)
    }

    /// Publishes the command answering a state, wakes the plant, then what observers read.
    fn answer(&self, mut command: Command, run: &Sequencer) -> Result<()> {
        command.published_ns = now_ns();
        self.command.send_copy(command).ipc(|| "publish command".into())?;
        if self.notify_plant {
            self.wake_plant.notify().ipc(|| "notify plant".into())?;
        }
        // After the command and its wake-up: the plant never waits for what observers read.
        self.tracking.send_copy(*run.controller().tracking()).ipc(|| "publish tracking".into())?;
        Ok(())
    }
}

/// Takes the plant's answer to the pending reset request, if it has come. A request whose
/// answer can no longer come (the plant died, or the connection closed) is dropped and the
/// sequencer asks again.
fn poll_reset(pending: &mut Option<Pending>, run: &mut Sequencer) -> Result<()> {
    let Some(p) = pending else { return Ok(()) };
    // Read the connection before the buffer: the plant sends its answer and then closes the
    // request, so a request seen closed has its answer (if any) in the buffer already. Reading
    // the other way round loses an answer that arrives between the two reads (once seen under
    // load: the end of the run was never confirmed and the controller waited forever).
    let connected = p.is_connected();
    if let Some(response) = p.receive().ipc(|| "receive reset response".into())? {
        *pending = None;
        run.reset_answered(&response)?;
    } else if !connected {
        *pending = None;
        run.reset_lost();
    }
    Ok(())
}

/// Sends the reset request the sequencer says is due, if any (replacing a pending one).
fn send_reset_if_due(
    run: &mut Sequencer,
    commander: [u64; 2],
    key: Option<CommanderKey>,
    pending: &mut Option<Pending>,
    client: &Client,
    wake_plant: Option<&services::WakeNotifier>,
) -> Result<()> {
    let Some(request) = run.reset_due(commander) else { return Ok(()) };
    let request = request.with_key(key);
    *pending = Some(client.send_copy(request).ipc(|| "send reset request".into())?);
    if let Some(wake) = wake_plant {
        wake.notify().ipc(|| "notify plant".into())?;
    }
    Ok(())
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
