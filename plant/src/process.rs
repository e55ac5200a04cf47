//! The plant process: owns the clock, flies the [`Simulator`], publishes state, applies commands.
//!
//! - `realtime`: ticks at 100 Hz on absolute deadlines. At each tick it integrates with the newest
//!   command it holds (zero-order hold), publishes the state, and waits for the answer with the
//!   configured strategy, stamping its arrival. A command that misses the next tick is a deadline
//!   miss. A plant whose commands are on time integrates exactly what lockstep integrates.
//! - `lockstep`: publishes a state and waits for the command answering it, then integrates at
//!   once: same physics, as fast as the CPUs allow.
//!
//! In lockstep the plant also keeps within [`services::RECORDER_WINDOW`] states of a running
//! recorder ([`Pacer`]), so the recorder loses nothing at full speed; in realtime it never waits
//! for the recorder.
//!
//! In both, a plant that has had no valid command for `timing.stale_command_periods` periods
//! (a command with a NaN or infinite input is refused and counts as missing) flies its failsafe
//! (level, hover thrust) at 100 Hz, flags it in every state, and gives control back when valid
//! commands return. Before the first reset request the plant idles: it holds
//! the initial state and publishes it, flagged idle, at 100 Hz.
//!
//! Who may reset it: with the launch's commander key in its environment
//! ([`rlilc_contract::commander::KEY_ENV`]) only a request carrying that key; without one (a
//! plant started by hand) only the client that reset it first this run, until the run ends or
//! that client is gone. Other requests are refused (`accepted = 0`) and counted
//! (`LoopStats::refused_resets`).

pub use crate::sequencer::ContractFault;
use crate::sequencer::{Answer, Mode, ResetRefusal, ResetStep, Sequencer, Transition};
use crate::vehicle::{SimVehicle, Vehicle};
use anyhow::{Context, Result};
use rlilc_contract::cli::{Argv, Override, ProcessArgs};
use rlilc_contract::clock::{now_ns, sleep_until_ns};
use rlilc_contract::commander::{CommanderKey, KEY_ENV};
use rlilc_contract::config::{Clock, Scenario};
use rlilc_contract::log_line;
use rlilc_contract::services::IpcError;
use rlilc_contract::services::{self, Depth, Endpoint, IpcContext, Services};
use rlilc_contract::signals;
use rlilc_contract::wait::Waiter;
use rlilc_contract::wire::*;
use std::process::ExitCode;
use std::time::Duration;

/// The plant process: the simulated quadrotor and the pipeline's clock.
#[derive(Debug, clap::Parser)]
#[command(name = "rlilc-plant", version, about, long_about = None)]
pub struct PlantArgs {
    #[command(flatten)]
    pub common: ProcessArgs,

    /// How to wait for each command (overrides `timing.plant_wait`).
    #[arg(long, value_enum, value_name = "STRATEGY")]
    pub wait: Option<rlilc_contract::config::WaitStrategy>,

    /// Break the plant contract on purpose, so tests can show that `rlilc plant-check` catches
    /// it. Never for flying.
    #[arg(long, value_enum, value_name = "FAULT", hide = true)]
    pub break_contract: Option<ContractFault>,
}

impl PlantArgs {
    /// The command line that parses back into these options (the launcher starts the plant with it).
    pub fn to_args(&self) -> Vec<std::ffi::OsString> {
        let Self { common, wait, break_contract } = self;
        Argv::of::<Self>()
            .common(common)
            .choice("wait", *wait)
            .choice("break_contract", *break_contract)
            .into_args()
    }
}

/// Entry point: parses nothing itself (the caller did), maps failures to exit codes.
pub fn main(args: PlantArgs) -> ExitCode {
    let (scenario, endpoint) =
        match args.common.start_process("plant", &[("--wait", args.wait.map(Override::PlantWait))]) {
            Ok(v) => v,
            Err(code) => return code,
        };
    rlilc_contract::clock::tighten_timer_slack();
    if let Some(fault) = args.break_contract {
        log_line!("[plant] WARNING: breaking the plant contract on purpose ({fault:?}), for tests only");
    }
    match run(&scenario, &endpoint, args.break_contract) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            log_line!("[plant] error: {e:#}");
            ExitCode::from(rlilc_contract::cli::EXIT_FAILURE)
        }
    }
}

type ActiveReset = services::ActiveRequest<ResetRequest, ResetResponse>;

/// The plant's ports around its [`Sequencer`].
struct Plant<V: Vehicle> {
    core: Sequencer<V>,
    /// A reset the vehicle is still flying back for, answered once it has settled.
    resetting: Option<ActiveReset>,
    state_pub: services::Publisher<State>,
    command_sub: services::Subscriber<Command>,
    reset_server: services::Server<ResetRequest, ResetResponse>,
    /// The reset service, to ask whether the client a keyless plant is bound to is still there.
    reset_service: services::Rpc<ResetRequest, ResetResponse>,
    stats_pub: services::Publisher<LoopStats>,
    wake_controller: services::WakeNotifier,
    notify_controller: bool,
    /// Lockstep only: waits for a lagging recorder.
    pacer: Option<Pacer>,
}

/// What arrived while waiting for a command.
enum Inbox {
    /// The answer to the last state (valid or rejected); a valid one's publish stamp [ns].
    Answer(Option<u64>),
    /// A reset request.
    Reset,
}

/// Runs the simulated plant until SIGINT/SIGTERM.
pub fn run(scenario: &Scenario, endpoint: &Endpoint, fault: Option<ContractFault>) -> Result<()> {
    let vehicle = SimVehicle::new(scenario, fault == Some(ContractFault::FlipThrust));
    run_vehicle(scenario, endpoint, vehicle, fault)
}

/// Runs the plant process around `vehicle` (the simulator, or a bridge's) until SIGINT/SIGTERM
/// or until the vehicle reports that it can no longer be flown.
pub fn run_vehicle<V: Vehicle>(
    scenario: &Scenario,
    endpoint: &Endpoint,
    vehicle: V,
    fault: Option<ContractFault>,
) -> Result<()> {
    let key = CommanderKey::from_env().with_context(|| format!("read the commander key ({KEY_ENV})"))?;
    let node = endpoint.node("plant")?;
    let services = Services::open(&node, endpoint)?;
    let waiter = Waiter::new(
        scenario.timing.plant_wait,
        Duration::from_micros(scenario.timing.spin_budget_us),
        scenario.timing.period(),
        services.wake_plant.listener()?,
    )
    .without_alarm();
    let mut plant = Plant {
        core: Sequencer::new(scenario, vehicle, key, fault),
        resetting: None,
        command_sub: services.command.subscriber(Depth::Newest)?,
        reset_server: services.reset.server()?,
        stats_pub: services.loop_stats.publisher()?,
        wake_controller: services.wake_controller.notifier()?,
        notify_controller: scenario.timing.controller_wait.needs_notification(),
        pacer: match scenario.timing.clock {
            Clock::Lockstep => Some(Pacer::new(&services, endpoint)?),
            Clock::Realtime => None,
        },
        // The state publisher last: the launcher takes it as the sign that the plant is up.
        state_pub: services.state.publisher()?,
        reset_service: services.reset,
    };
    log_line!(
        "[plant] up: {} clock, waiting with {}, services {}; {}",
        scenario.timing.clock.name(),
        scenario.timing.plant_wait.name(),
        endpoint.service_name("*"),
        match key {
            Some(_) => "resets only with the launch's commander key",
            None => "no commander key: the first client to reset it is the only one until the run ends",
        }
    );

    let mut ticks = Ticks::new(scenario);
    plant.publish()?;
    while !signals::stop_requested() {
        let go_on = match (plant.core.mode(), scenario.timing.clock) {
            (Mode::Flying, Clock::Lockstep) => plant.lockstep_step(scenario, &waiter, &mut ticks)?,
            _ => plant.tick(&waiter, &mut ticks)?,
        };
        if !go_on {
            break;
        }
    }
    let stats = plant.core.stats(false);
    plant.stats_pub.send_copy(stats).ipc(|| "publish final loop stats".into())?;
    if let Some(p) = plant.pacer.as_ref().filter(|p| p.waits > 0) {
        log_line!(
            "[plant] waited for the recorder {} times, {:.1} ms in all",
            p.waits,
            p.waited_ns as f64 / 1e6
        );
    }
    log_line!("[plant] stopping on {}", signals::describe());
    Ok(())
}

/// The plant's periodic clock: the next tick's absolute deadline.
struct Ticks {
    next_ns: u64,
    period_ns: u64,
    /// How long before a tick to wake and spin to it (`timing.tick_spin_us`).
    lead_ns: u64,
}

impl Ticks {
    fn new(scenario: &Scenario) -> Self {
        let period_ns = (scenario.timing.dt_s * 1e9).round() as u64;
        Self { next_ns: now_ns() + period_ns, period_ns, lead_ns: scenario.timing.tick_spin_us * 1000 }
    }
}

/// Logs a change of the plant's mode.
fn log_transition(transition: Option<Transition>) {
    match transition {
        None => {}
        Some(Transition::FailsafeReleased { iteration, sample }) => {
            log_line!("[plant] commands back at iteration {iteration} sample {sample}: failsafe released")
        }
        Some(Transition::FailsafeEngaged { iteration, sample, stale_periods, last_answered, action }) => {
            log_line!(
                "[plant] FAILSAFE engaged at iteration {iteration} sample {sample}: no command for {stale_periods} periods \
             (last valid command answered sample {}); {action}",
                last_answered.map_or(-1, i64::from)
            )
        }
    }
}

impl<V: Vehicle> Plant<V> {
    /// One lockstep step: wait for the answer to the last state (or a reset), then publish the
    /// next. False when a stop was requested.
    fn lockstep_step(&mut self, scenario: &Scenario, waiter: &Waiter, ticks: &mut Ticks) -> Result<bool> {
        // Lockstep has no deadline, only a watchdog: a controller descheduled on a loaded
        // machine must not change the physics, so the plant waits far longer than a period
        // before it calls the commands stale.
        let timeout = Duration::from_secs_f64(scenario.timing.lockstep_timeout_s);
        match self.wait_for_command(waiter, timeout)? {
            Some(Inbox::Answer(_)) => {
                log_transition(self.core.answered());
                self.publish()?;
            }
            Some(Inbox::Reset) => {
                self.serve_resets()?;
            }
            None if signals::stop_requested() => return Ok(false),
            None => {
                // No answer for the stale limit: fail safe, and from now on keep time.
                log_transition(self.core.watchdog_expired());
                self.publish()?;
                ticks.next_ns = now_ns() + ticks.period_ns;
            }
        }
        Ok(true)
    }

    /// One tick of a realtime, idle or failsafe plant, on absolute deadlines: until the tick,
    /// wait for the answer to the state just published (and stamp it), then step and publish.
    /// False when a stop was requested.
    fn tick(&mut self, waiter: &Waiter, ticks: &mut Ticks) -> Result<bool> {
        let remaining = ticks.next_ns.saturating_sub(now_ns());
        if self.core.flying() && self.core.answer() == Answer::None {
            self.wait_for_command(waiter, Duration::from_nanos(remaining))?;
        }
        if !sleep_until_ns(ticks.next_ns.saturating_sub(ticks.lead_ns)) && signals::stop_requested() {
            return Ok(false);
        }
        if ticks.lead_ns > 0 {
            // Timer wake-ups on a VM are late by 100+ us, and the first send after 10 ms asleep
            // costs 5-10 us of cold caches: wake early and spin to the tick (timing.tick_spin_us),
            // walking the send path (loan and return a sample) now and then so it is warm when
            // the tick comes.
            rlilc_contract::wait::spin_until_warm(ticks.next_ns, || self.warm_up());
        }
        let woke = now_ns();
        let late_by = woke.abs_diff(ticks.next_ns);
        ticks.next_ns += ticks.period_ns;
        // Overslept a whole period or more (descheduled, stopped, a debugger): count the ticks
        // slept through and re-anchor on now.
        let missed = if woke > ticks.next_ns { (woke - ticks.next_ns) / ticks.period_ns + 1 } else { 0 };
        if missed > 0 {
            ticks.next_ns = woke + ticks.period_ns;
        }
        self.core.woke(late_by, missed);
        self.core.vehicle_mut().health()?;
        self.drain_commands()?;
        if self.serve_resets()? {
            return Ok(true);
        }
        log_transition(self.core.tick());
        self.publish()?;
        Ok(true)
    }

    /// Publishes the next state and wakes the controller.
    fn publish(&mut self) -> Result<(), IpcError> {
        if let Some(pacer) = &mut self.pacer {
            pacer.before_publish(self.core.next_seq())?;
        }
        let state = self.core.next_state(now_ns());
        self.state_pub.send_copy(state).ipc(|| "publish state".into())?;
        if self.notify_controller {
            self.wake_controller.notify().ipc(|| "notify controller".into())?;
        }
        Ok(())
    }

    /// Touches the publish path without publishing, so the send at the tick runs on warm caches.
    fn warm_up(&mut self) {
        services::warm_up(&self.state_pub);
        let _ = self.command_sub.has_samples();
    }

    /// Hands every pending command to the sequencer; returns what answered the last state.
    fn drain_commands(&mut self) -> Result<Answer, IpcError> {
        while let Some(sample) = self.command_sub.receive().ipc(|| "receive command".into())? {
            let received = now_ns();
            let (c, from) = (*sample, sample.origin().value());
            drop(sample);
            self.core.command(&c, from, received);
        }
        Ok(self.core.answer())
    }

    /// Waits until the answer to the last state arrives, a reset request is pending, or timeout.
    fn wait_for_command(&mut self, waiter: &Waiter, timeout: Duration) -> Result<Option<Inbox>, IpcError> {
        waiter.wait_for(
            timeout,
            || {
                match self.drain_commands()? {
                    Answer::None => {}
                    Answer::Valid => return Ok(Some(Inbox::Answer(self.core.held_published_ns()))),
                    Answer::Rejected => return Ok(Some(Inbox::Answer(None))),
                }
                if self.reset_server.has_requests().ipc(|| "poll reset server".into())? {
                    return Ok(Some(Inbox::Reset));
                }
                Ok(None)
            },
            |inbox| match inbox {
                Inbox::Answer(stamp) => *stamp,
                Inbox::Reset => None,
            },
        )
    }

    /// Answers pending reset requests; true if one started a new iteration or ended the run
    /// (then the new state is already published). A vehicle that has to fly back first keeps
    /// the request until it has settled, one period per call.
    fn serve_resets(&mut self) -> Result<bool, IpcError> {
        if let Some(active) = self.resetting.take() {
            if !self.core.continue_reset() {
                self.resetting = Some(active);
                return Ok(false);
            }
            log_line!("[plant] at the start of iteration {}", self.core.vehicle().iteration());
            self.answer_reset(active)?;
            self.publish()?;
            return Ok(true);
        }
        let mut acted = false;
        while let Some(active) = self.reset_server.receive().ipc(|| "receive reset request".into())? {
            let client = active.origin().value();
            let service = &self.reset_service;
            let (stats, step) = match self.core.reset(active.payload(), client, |c| service.has_client(c)) {
                Ok(done) => done,
                Err(refusal) => {
                    self.refuse_reset(active, client, refusal)?;
                    continue;
                }
            };
            self.stats_pub.send_copy(stats).ipc(|| "publish loop stats".into())?;
            match step {
                ResetStep::Ended { after_iteration } => {
                    log_line!("[plant] end of run after iteration {after_iteration}; idle")
                }
                ResetStep::FlyingBack { iteration } => {
                    log_line!("[plant] flying back to the start for iteration {iteration}");
                    self.resetting = Some(active);
                    break;
                }
                ResetStep::Started { iteration, from_idle } => {
                    if from_idle {
                        log_line!("[plant] flying from iteration {iteration}");
                    }
                }
            }
            self.answer_reset(active)?;
            acted = true;
        }
        if acted {
            self.publish()?;
        }
        Ok(acted)
    }

    /// Answers a refused reset request (`accepted = 0`) and says so: the first time, and at
    /// every power of ten after, so that a flood of them cannot flood the log.
    fn refuse_reset(
        &mut self,
        active: ActiveReset,
        client: u128,
        refusal: ResetRefusal,
    ) -> Result<(), IpcError> {
        let refused = self.core.refused_resets();
        if power_of_ten(refused) {
            let named = port_id_of(active.payload().commander);
            log_line!(
                "[plant] REFUSED reset request {refused} from client {client:x} (naming publisher {named:x} \
                 as commander): {refusal}; the commander stays"
            );
        }
        send_reset_response(active, self.core.refused_response())
    }

    /// Answers a reset request (see [`Sequencer::reset_response`]).
    fn answer_reset(&mut self, active: ActiveReset) -> Result<(), IpcError> {
        send_reset_response(active, self.core.reset_response(port_id_halves(self.state_pub.id().value())))
    }
}

fn send_reset_response(active: ActiveReset, response: ResetResponse) -> Result<(), IpcError> {
    active.send_copy(response).ipc(|| "send reset response".into())
}

/// 1, 10, 100, ...: the counts worth a log line.
fn power_of_ten(n: u32) -> bool {
    let mut k = n;
    while k >= 10 && k.is_multiple_of(10) {
        k /= 10;
    }
    k == 1
}

/// Lockstep only: keeps the plant within [`services::RECORDER_WINDOW`] states of the recorder,
/// whose queue ([`services::DEEP_BUFFER`]) would otherwise overflow when the recorder, sharing
/// the CPUs with a loop that keeps them busy, is scheduled late. The hot path is one comparison
/// per state; the recorder's progress is read about every half window; the plant waits only
/// when the recorder really lags. A recorder that is gone (or makes no progress for
/// [`PACE_STALL_LIMIT`]) is not waited for again; its file then shows the gap.
struct Pacer {
    progress: services::Subscriber<RecorderProgress>,
    endpoint: Endpoint,
    /// The last state seq the recorder confirmed, once a recorder announced itself.
    confirmed: Option<u64>,
    /// State seq at which to read the progress again.
    next_look: u64,
    enabled: bool,
    /// Times the plant waited, and for how long in all [ns] (logged at the end).
    waits: u64,
    waited_ns: u64,
}

/// Longest the plant waits for a recorder that makes no progress at all.
const PACE_STALL_LIMIT: Duration = Duration::from_secs(5);

impl Pacer {
    fn new(services: &Services, endpoint: &Endpoint) -> Result<Self, IpcError> {
        Ok(Self {
            progress: services.recorder_progress.subscriber(Depth::Newest)?,
            endpoint: endpoint.clone(),
            confirmed: None,
            next_look: 0,
            enabled: true,
            waits: 0,
            waited_ns: 0,
        })
    }

    /// Takes the newest progress message, if any came.
    fn refresh(&mut self) -> Result<(), IpcError> {
        while let Some(p) = self.progress.receive().ipc(|| "receive recorder progress".into())? {
            self.confirmed = Some(p.state_seq);
        }
        Ok(())
    }

    /// Called before the state with `seq` is published; waits while the recorder lags too far.
    fn before_publish(&mut self, seq: u64) -> Result<(), IpcError> {
        if seq < self.next_look || !self.enabled {
            return Ok(());
        }
        self.refresh()?;
        let window = services::RECORDER_WINDOW;
        let start = std::time::Instant::now();
        let (mut seen, mut since, mut checked) = (self.confirmed, start, start);
        while let Some(confirmed) = self.confirmed.filter(|c| seq.saturating_sub(*c) >= window) {
            if signals::stop_requested() {
                break;
            }
            if Some(confirmed) != seen {
                (seen, since) = (Some(confirmed), std::time::Instant::now());
            }
            let gone = checked.elapsed() >= Duration::from_millis(50) && {
                checked = std::time::Instant::now();
                {
                    let recorder = self.endpoint.node_name("recorder");
                    !self.endpoint.live_nodes()?.iter().any(|(name, _)| *name == recorder)
                }
            };
            if gone || since.elapsed() >= PACE_STALL_LIMIT {
                log_line!(
                    "[plant] the recorder {} at state {confirmed}: no longer waiting for it (its file will show the gap)",
                    if gone { "is gone" } else { "made no progress for 5 s" }
                );
                self.enabled = false;
                return Ok(());
            }
            std::thread::sleep(Duration::from_micros(200));
            self.refresh()?;
        }
        if start.elapsed() >= Duration::from_micros(200) {
            self.waits += 1;
            self.waited_ns += start.elapsed().as_nanos() as u64;
        }
        // Read again when half the window is used up: by then the recorder has usually moved on.
        self.next_look = self.confirmed.map_or(seq + window / 2, |c| (c + window / 2).max(seq + 1));
        Ok(())
    }
}

#[cfg(test)]
mod argv_tests {
    #[test]
    fn refusals_are_logged_at_powers_of_ten() {
        let logged: Vec<u32> = (0..=1000).filter(|&n| super::power_of_ten(n)).collect();
        assert_eq!(logged, [1, 10, 100, 1000]);
    }

    #[test]
    fn the_command_line_parses_back() {
        rlilc_contract::cli::assert_parses_back(
            &["--scenario", "s.toml", "--wait", "event", "--break-contract", "skip-seq", "--seed", "3"],
            super::PlantArgs::to_args,
        );
    }
}
