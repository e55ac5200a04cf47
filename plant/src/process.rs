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

use crate::vehicle::{Control, SimVehicle, Vehicle};
use anyhow::Result;
use hdrhistogram::Histogram;
use rlilc_contract::cli::{Argv, Override, ProcessArgs};
use rlilc_contract::clock::{now_ns, sleep_until_ns};
use rlilc_contract::config::{Clock, Scenario};
use rlilc_contract::log_line;
use rlilc_contract::metrics::{self, LoopLatency};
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

/// Deliberate contract violations (`--break-contract`), one per case `rlilc plant-check` must
/// catch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ContractFault {
    /// Thrust acts the wrong way: U1 above hover accelerates down.
    FlipThrust,
    /// Never fly the failsafe: hold the last valid command forever.
    NoFailsafe,
    /// Skip a sequence number every 200 states.
    SkipSeq,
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

/// Where the plant is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    /// Holding the initial state until the first reset request.
    Idle,
    /// Flying commands.
    Flying,
    /// Flying the failsafe: commands are stale.
    Failsafe,
    /// Flying back to the start for a reset (a real vehicle): states are flagged idle, the
    /// request is answered once the vehicle has settled.
    Resetting,
}

/// Loop-timing statistics.
struct Timing {
    hops: LoopLatency,
    jitter: Histogram<u64>,
    deadline_misses: u64,
    missed_ticks: u64,
    failsafe_entries: u64,
    /// Commands ignored because another publisher than the commander sent them.
    foreign_commands: u64,
}

impl Timing {
    fn new() -> Self {
        Self {
            hops: LoopLatency::default(),
            jitter: metrics::latency_histogram(),
            deadline_misses: 0,
            missed_ticks: 0,
            failsafe_entries: 0,
            foreign_commands: 0,
        }
    }

    fn stats(&self, vehicle: &dyn Vehicle, clock: Clock, end_of_run: bool) -> LoopStats {
        LoopStats {
            iteration: vehicle.iteration(),
            realtime: (clock == Clock::Realtime) as u32,
            loop_latency: metrics::percentiles(&self.hops.loop_latency),
            plant_to_controller: metrics::percentiles(&self.hops.plant_to_controller),
            controller_compute: metrics::percentiles(&self.hops.controller_compute),
            controller_to_plant: metrics::percentiles(&self.hops.controller_to_plant),
            period_jitter: metrics::percentiles(&self.jitter),
            deadline_misses: self.deadline_misses,
            missed_ticks: self.missed_ticks,
            failsafe_entries: self.failsafe_entries,
            rejected_commands: vehicle.rejected_count(),
            foreign_commands: self.foreign_commands,
            saturation_count: vehicle.saturation_count(),
            end_of_run: end_of_run as u32,
            reserved: 0,
        }
    }
}

/// What came back for the state last published.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Answer {
    /// Nothing yet.
    None,
    /// A valid command: applied from the next step on.
    Valid,
    /// A command with a NaN or infinite input: refused, and the period counts as stale.
    Rejected,
}

type ActiveReset = services::ActiveRequest<ResetRequest, ResetResponse>;

/// The plant's ports and state.
struct Plant<'a, V: Vehicle> {
    scenario: &'a Scenario,
    vehicle: V,
    /// A reset the vehicle is still flying back for, answered once it has settled.
    resetting: Option<ActiveReset>,
    mode: Mode,
    state: State,
    seq: u64,
    /// The newest valid command (applied until a newer one comes: zero-order hold).
    held: Option<Command>,
    /// What answered the state last published.
    answer: Answer,
    /// The publisher the last reset request introduced: the only one whose commands count.
    commander: Option<u128>,
    /// A foreign command arrived since the last state (flagged in the next).
    foreign_since_publish: bool,
    stale_periods: u32,
    timing: Timing,
    state_pub: services::Publisher<State>,
    command_sub: services::Subscriber<Command>,
    reset_server: services::Server<ResetRequest, ResetResponse>,
    stats_pub: services::Publisher<LoopStats>,
    wake_controller: services::WakeNotifier,
    notify_controller: bool,
    /// Lockstep only: waits for a lagging recorder.
    pacer: Option<Pacer>,
    /// Tests only: the contract violation to commit.
    fault: Option<ContractFault>,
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
    let node = endpoint.node("plant")?;
    let services = Services::open(&node, endpoint)?;
    let period_ns = (scenario.timing.dt_s * 1e9).round() as u64;
    let waiter = Waiter::new(
        scenario.timing.plant_wait,
        Duration::from_micros(scenario.timing.spin_budget_us),
        scenario.timing.period(),
        services.wake_plant.listener()?,
    )
    .without_alarm();
    let mut plant = Plant {
        scenario,
        vehicle,
        resetting: None,
        mode: Mode::Idle,
        state: State::default(),
        seq: 0,
        held: None,
        answer: Answer::None,
        commander: None,
        foreign_since_publish: false,
        stale_periods: 0,
        timing: Timing::new(),
        command_sub: services.command.subscriber(Depth::Newest)?,
        reset_server: services.reset.server()?,
        stats_pub: services.loop_stats.publisher()?,
        wake_controller: services.wake_controller.notifier()?,
        notify_controller: scenario.timing.controller_wait.needs_notification(),
        pacer: match scenario.timing.clock {
            Clock::Lockstep => Some(Pacer::new(&services, endpoint)?),
            Clock::Realtime => None,
        },
        fault,
        // The state publisher last: the launcher takes it as the sign that the plant is up.
        state_pub: services.state.publisher()?,
    };
    log_line!(
        "[plant] up: {} clock, waiting with {}, services {}",
        scenario.timing.clock.name(),
        scenario.timing.plant_wait.name(),
        endpoint.service_name("*")
    );

    let mut next_tick = now_ns() + period_ns;
    plant.publish()?;
    while !signals::stop_requested() {
        match (plant.mode, scenario.timing.clock) {
            (Mode::Flying, Clock::Lockstep) => {
                // Lockstep has no deadline, only a watchdog: a controller descheduled on a loaded
                // machine must not change the physics, so the plant waits far longer than a
                // period before it calls the commands stale.
                let timeout = Duration::from_secs_f64(scenario.timing.lockstep_timeout_s);
                match plant.wait_for_command(&waiter, timeout)? {
                    Some(Inbox::Answer(_)) => {
                        // A rejected answer is a period without a command, as in realtime.
                        if plant.answer == Answer::Rejected {
                            plant.stale_periods += 1;
                        }
                        plant.integrate();
                        plant.publish()?;
                    }
                    Some(Inbox::Reset) => {
                        plant.serve_resets()?;
                    }
                    None if signals::stop_requested() => break,
                    None => {
                        // No answer for the stale limit: fail safe, and from now on keep time.
                        plant.stale_periods = scenario.timing.stale_command_periods;
                        plant.integrate();
                        plant.publish()?;
                        next_tick = now_ns() + period_ns;
                    }
                }
            }
            _ => {
                // Realtime, idle or failsafe: one tick per period on absolute deadlines. Until the
                // tick, wait for the answer to the state just published (and stamp it).
                let remaining = next_tick.saturating_sub(now_ns());
                if plant.flying() && plant.answer == Answer::None {
                    plant.wait_for_command(&waiter, Duration::from_nanos(remaining))?;
                }
                let lead_ns = scenario.timing.tick_spin_us * 1000;
                if !sleep_until_ns(next_tick.saturating_sub(lead_ns)) && signals::stop_requested() {
                    break;
                }
                if lead_ns > 0 {
                    // Timer wake-ups on a VM are late by 100+ us, and the first send after 10 ms
                    // asleep costs 5-10 us of cold caches: wake early and spin to the tick
                    // (timing.tick_spin_us), walking the send path (loan and return a sample)
                    // now and then so it is warm when the tick comes.
                    rlilc_contract::wait::spin_until_warm(next_tick, || plant.warm_up());
                }
                let woke = now_ns();
                if scenario.timing.clock == Clock::Realtime && plant.flying() {
                    let _ = plant.timing.jitter.record(woke.abs_diff(next_tick).max(1));
                }
                next_tick += period_ns;
                if woke > next_tick {
                    // Overslept a whole period or more (descheduled, stopped, a debugger): count
                    // the ticks slept through and re-anchor on now.
                    if scenario.timing.clock == Clock::Realtime && plant.flying() {
                        plant.timing.missed_ticks += (woke - next_tick) / period_ns + 1;
                    }
                    next_tick = woke + period_ns;
                }
                plant.vehicle.health()?;
                plant.drain_commands()?;
                if plant.serve_resets()? {
                    continue;
                }
                if plant.mode == Mode::Idle {
                    plant.vehicle.idle();
                }
                if plant.flying() {
                    // No valid answer by the tick: a stale period. A missing one is also a
                    // deadline miss (flying or in the failsafe: the controller is late either
                    // way); a rejected one is counted as rejected instead.
                    if plant.answer != Answer::Valid {
                        plant.stale_periods += 1;
                        if plant.answer == Answer::None && scenario.timing.clock == Clock::Realtime {
                            plant.timing.deadline_misses += 1;
                        }
                    }
                    plant.integrate();
                }
                plant.publish()?;
            }
        }
    }
    let stats = plant.timing.stats(&plant.vehicle, scenario.timing.clock, false);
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

impl<V: Vehicle> Plant<'_, V> {
    /// Flying an iteration, with commands or the failsafe (not idle, not flying back).
    fn flying(&self) -> bool {
        matches!(self.mode, Mode::Flying | Mode::Failsafe)
    }

    /// Publishes the current state and wakes the controller.
    fn publish(&mut self) -> Result<(), IpcError> {
        if let Some(pacer) = &mut self.pacer {
            pacer.before_publish(self.seq + 1)?;
        }
        self.vehicle.observe(&mut self.state);
        self.seq += 1;
        if self.fault == Some(ContractFault::SkipSeq) && self.seq.is_multiple_of(200) {
            self.seq += 1;
        }
        self.state.seq = self.seq;
        self.state.stale_periods = self.stale_periods;
        self.state.applied_command_seq = match (&self.held, self.mode) {
            (Some(c), Mode::Flying) => c.seq,
            _ => NO_COMMAND,
        };
        self.state.flags |= match self.mode {
            Mode::Idle | Mode::Resetting => state_flags::IDLE,
            Mode::Failsafe => state_flags::FAILSAFE,
            Mode::Flying => 0,
        } | if self.foreign_since_publish { state_flags::FOREIGN_COMMAND } else { 0 };
        self.foreign_since_publish = false;
        self.answer = Answer::None;
        self.state.published_ns = now_ns();
        self.state_pub.send_copy(self.state).ipc(|| "publish state".into())?;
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

    /// Takes every pending command and keeps the newest valid one (a late answer to an older
    /// state is still the newest command we have); returns what answered the last state. Only
    /// the commander's commands count: others are ignored, counted and flagged, never timed.
    fn drain_commands(&mut self) -> Result<Answer, IpcError> {
        while let Some(sample) = self.command_sub.receive().ipc(|| "receive command".into())? {
            let received = now_ns();
            let (c, from) = (*sample, sample.origin().value());
            drop(sample);
            if !self.flying() {
                continue;
            }
            if self.commander != Some(from) {
                self.timing.foreign_commands += 1;
                self.foreign_since_publish = true;
                continue;
            }
            let answers_last = c.state_seq == self.seq;
            if !(answers_last || self.held.is_none_or(|h| c.state_seq > h.state_seq)) {
                continue;
            }
            // Never held, never timed: the period it answers counts as stale.
            let stamps_fit = self.stamps_fit(&c, received);
            if !stamps_fit {
                self.vehicle.refuse();
            }
            if !(stamps_fit && self.vehicle.admit(&c)) {
                if answers_last && self.answer == Answer::None {
                    self.answer = Answer::Rejected;
                }
                continue;
            }
            self.timing.hops.record(&c, received);
            self.vehicle.forward(&c);
            self.held = Some(c);
            if answers_last {
                self.answer = Answer::Valid;
            }
        }
        Ok(self.answer)
    }

    /// A command's stamps tell a possible story: it answers a state already published (the
    /// last one with that state's very stamp), and was received and sent in order, before it
    /// arrived here at `arrived_ns`. Stamps that do not fit would falsify the loop statistics.
    fn stamps_fit(&self, c: &Command, arrived_ns: u64) -> bool {
        c.state_seq <= self.seq
            && (c.state_seq != self.seq || c.state_published_ns == self.state.published_ns)
            && c.state_published_ns <= c.received_ns
            && c.received_ns <= c.published_ns
            && c.published_ns <= arrived_ns
    }

    /// Waits until the answer to the last state arrives, a reset request is pending, or timeout.
    fn wait_for_command(&mut self, waiter: &Waiter, timeout: Duration) -> Result<Option<Inbox>, IpcError> {
        waiter.wait_for(
            timeout,
            || {
                match self.drain_commands()? {
                    Answer::None => {}
                    Answer::Valid => return Ok(Some(Inbox::Answer(self.held.map(|c| c.published_ns)))),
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

    /// Integrates one period with the held command, or the failsafe when commands are stale.
    fn integrate(&mut self) {
        let limit = self.scenario.timing.stale_command_periods;
        if self.answer == Answer::Valid {
            if self.mode == Mode::Failsafe {
                log_line!(
                    "[plant] commands back at iteration {} sample {}: failsafe released",
                    self.vehicle.iteration(),
                    self.vehicle.sample()
                );
                self.mode = Mode::Flying;
            }
            self.stale_periods = 0;
        } else if self.stale_periods >= limit
            && self.mode == Mode::Flying
            && self.fault != Some(ContractFault::NoFailsafe)
        {
            self.mode = Mode::Failsafe;
            self.timing.failsafe_entries += 1;
            log_line!(
                "[plant] FAILSAFE engaged at iteration {} sample {}: no command for {} periods \
                 (last valid command answered sample {}); {}",
                self.vehicle.iteration(),
                self.vehicle.sample(),
                self.stale_periods,
                self.held.map(|c| c.sample as i64).unwrap_or(-1),
                self.vehicle.failsafe_action()
            );
        }
        match (self.mode, self.held) {
            (Mode::Failsafe, _) | (_, None) => self.vehicle.step(Control::Failsafe),
            (_, Some(c)) => self.vehicle.step(Control::Command(&c)),
        }
    }

    /// Answers pending reset requests; true if one started a new iteration or ended the run
    /// (then the new state is already published). A vehicle that has to fly back first keeps
    /// the request until it has settled, one period per call.
    fn serve_resets(&mut self) -> Result<bool, IpcError> {
        if self.resetting.is_some() {
            if !self.vehicle.continue_reset() {
                return Ok(false);
            }
            log_line!("[plant] at the start of iteration {}", self.vehicle.iteration());
            let active = self.resetting.take().expect("a reset in progress");
            self.mode = Mode::Flying;
            self.answer_reset(active)?;
            self.publish()?;
            return Ok(true);
        }
        let mut acted = false;
        while let Some(active) = self.reset_server.receive().ipc(|| "receive reset request".into())? {
            let request = *active.payload();
            self.commander = Some(port_id_of(request.commander));
            let stats = self.timing.stats(&self.vehicle, self.scenario.timing.clock, request.end_of_run != 0);
            self.stats_pub.send_copy(stats).ipc(|| "publish loop stats".into())?;
            self.held = None;
            self.answer = Answer::None;
            self.stale_periods = 0;
            if request.end_of_run != 0 {
                self.mode = Mode::Idle;
                self.vehicle.end_run();
                log_line!("[plant] end of run after iteration {}; idle", self.vehicle.iteration());
            } else {
                let was_idle = self.mode == Mode::Idle;
                if !self.vehicle.begin_reset(request.next_iteration) {
                    log_line!("[plant] flying back to the start for iteration {}", request.next_iteration);
                    self.mode = Mode::Resetting;
                    self.resetting = Some(active);
                    break;
                }
                if was_idle {
                    log_line!("[plant] flying from iteration {}", request.next_iteration);
                }
                self.mode = Mode::Flying;
            }
            self.answer_reset(active)?;
            acted = true;
        }
        if acted {
            self.publish()?;
        }
        Ok(acted)
    }

    /// Answers a reset request: the iteration now flown, the seq its first state carries, and
    /// the publisher whose states the controller shall take.
    fn answer_reset(&mut self, active: ActiveReset) -> Result<(), IpcError> {
        let response = ResetResponse {
            iteration: self.vehicle.iteration(),
            accepted: 1,
            first_state_seq: self.seq + 1,
            state_publisher: port_id_halves(self.state_pub.id().value()),
        };
        active
            .loan_uninit()
            .ipc(|| "loan reset response".into())?
            .write_payload(response)
            .send()
            .ipc(|| "send reset response".into())?;
        Ok(())
    }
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
    fn the_command_line_parses_back() {
        rlilc_contract::cli::assert_parses_back(
            &["--scenario", "s.toml", "--wait", "event", "--break-contract", "skip-seq", "--seed", "3"],
            super::PlantArgs::to_args,
        );
    }
}
