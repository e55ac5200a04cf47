//! The plant's side of the contract, without transport: which commands count, when the
//! failsafe engages and lets go, what each published state says, the reset handshake (and who
//! may reset: [`Sequencer::reset`]), and the loop statistics.
//!
//! The process owns the clock and the ports. It hands the sequencer every command with its
//! publisher and arrival time, tells it when a period ends (a realtime tick, a lockstep answer,
//! a lockstep watchdog), passes reset requests on, and publishes the states it stamps. What
//! changes mode comes back as a [`Transition`] for the log.

use crate::vehicle::{Control, Vehicle};
use hdrhistogram::Histogram;
use rlilc_contract::commander::CommanderKey;
use rlilc_contract::config::{Clock, Scenario};
use rlilc_contract::metrics::{self, LoopLatency};
use rlilc_contract::wire::{
    Command, LoopStats, NO_COMMAND, ResetRequest, ResetResponse, State, port_id_of, state_flags,
};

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

/// Where the plant is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Holding the initial state until the first reset request (and after the end of the run).
    Idle,
    /// Flying commands.
    Flying,
    /// Flying the failsafe: commands are stale.
    Failsafe,
    /// Flying back to the start for a reset (a real vehicle): states are flagged idle, the
    /// request is answered once the vehicle has settled.
    Resetting,
}

/// What came back for the state last published.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Answer {
    /// Nothing yet.
    None,
    /// A valid command: applied from the next step on.
    Valid,
    /// A command with a NaN or infinite input, or stamps that do not fit: refused, and the
    /// period counts as stale.
    Rejected,
}

/// A change of mode worth a log line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Transition {
    /// Valid commands came back: the failsafe let go.
    FailsafeReleased {
        /// Where the vehicle was.
        iteration: u32,
        /// Where the vehicle was.
        sample: u32,
    },
    /// Commands were stale for the limit: the failsafe engaged.
    FailsafeEngaged {
        /// Where the vehicle was.
        iteration: u32,
        /// Where the vehicle was.
        sample: u32,
        /// Periods without a valid command.
        stale_periods: u32,
        /// The sample the last valid command answered, if there was one.
        last_answered: Option<u32>,
        /// What the failsafe does.
        action: &'static str,
    },
}

/// What a reset request did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ResetStep {
    /// The vehicle is at the start of `iteration`: answer now.
    Started {
        /// The iteration begun.
        iteration: u32,
        /// It is the first flight since the plant idled.
        from_idle: bool,
    },
    /// The vehicle flies back to the start of `iteration` first: answer once
    /// [`Sequencer::continue_reset`] says it has settled.
    FlyingBack {
        /// The iteration to begin.
        iteration: u32,
    },
    /// The run is over: answer now; the plant idles.
    Ended {
        /// The last iteration flown.
        after_iteration: u32,
    },
}

/// Why a reset request was refused: it would have made its sender the commander.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ResetRefusal {
    /// The plant has the launch's commander key and the request did not carry it.
    WithoutKey,
    /// The plant has no key and is bound to the client that reset it first this run, which is
    /// still connected.
    NotTheBoundClient {
        /// The client the plant is bound to.
        bound: u128,
    },
}

impl std::fmt::Display for ResetRefusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::WithoutKey => f.write_str("it does not carry the launch's commander key"),
            Self::NotTheBoundClient { bound } => {
                write!(f, "the plant is bound to client {bound:x}, the first to reset it this run")
            }
        }
    }
}

/// Loop-timing statistics.
#[derive(Debug)]
struct Timing {
    hops: LoopLatency,
    jitter: Histogram<u64>,
    deadline_misses: u64,
    missed_ticks: u64,
    failsafe_entries: u64,
    /// Commands ignored because another publisher than the commander sent them.
    foreign_commands: u64,
    /// Reset requests refused ([`ResetRefusal`]).
    refused_resets: u32,
}

/// The plant's contract around a [`Vehicle`].
#[derive(Debug)]
pub struct Sequencer<V: Vehicle> {
    vehicle: V,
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
    /// The launch's commander key: only a reset request carrying it is carried out.
    key: Option<CommanderKey>,
    /// Without a key: the client the first reset of the run came from, the only one whose
    /// resets count until the run ends or it is gone.
    bound_client: Option<u128>,
    stale_periods: u32,
    stale_limit: u32,
    clock: Clock,
    timing: Timing,
    /// Tests only: the contract violation to commit.
    fault: Option<ContractFault>,
}

impl<V: Vehicle> Sequencer<V> {
    /// The plant of `scenario` around `vehicle`, idle, obeying resets that carry `key` (or,
    /// without one, those of the first client to reset it); `fault` breaks the contract on
    /// purpose.
    pub fn new(
        scenario: &Scenario,
        vehicle: V,
        key: Option<CommanderKey>,
        fault: Option<ContractFault>,
    ) -> Self {
        Self {
            vehicle,
            mode: Mode::Idle,
            state: State::default(),
            seq: 0,
            held: None,
            answer: Answer::None,
            commander: None,
            foreign_since_publish: false,
            key,
            bound_client: None,
            stale_periods: 0,
            stale_limit: scenario.timing.stale_command_periods,
            clock: scenario.timing.clock,
            timing: Timing {
                hops: LoopLatency::default(),
                jitter: metrics::latency_histogram(),
                deadline_misses: 0,
                missed_ticks: 0,
                failsafe_entries: 0,
                foreign_commands: 0,
                refused_resets: 0,
            },
            fault,
        }
    }

    /// The vehicle flown.
    pub fn vehicle(&self) -> &V {
        &self.vehicle
    }

    /// The vehicle flown, to ask its health or tell it to idle.
    pub fn vehicle_mut(&mut self) -> &mut V {
        &mut self.vehicle
    }

    /// Where the plant is.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Flying an iteration, with commands or the failsafe (not idle, not flying back).
    pub fn flying(&self) -> bool {
        matches!(self.mode, Mode::Flying | Mode::Failsafe)
    }

    /// What answered the state last published.
    pub fn answer(&self) -> Answer {
        self.answer
    }

    /// The newest valid command's publish stamp [ns], if one is held.
    pub fn held_published_ns(&self) -> Option<u64> {
        self.held.map(|c| c.published_ns)
    }

    /// The sequence number the next state will carry (before a deliberately skipped one).
    pub fn next_seq(&self) -> u64 {
        self.seq + 1
    }

    /// A command from `publisher`, taken off the wire at `received_ns`. The newest valid one is
    /// held (a late answer to an older state is still the newest command there is). Only the
    /// commander's commands count: others are ignored, counted and flagged, never timed.
    pub fn command(&mut self, c: &Command, publisher: u128, received_ns: u64) {
        if !self.flying() {
            return;
        }
        if self.commander != Some(publisher) {
            self.timing.foreign_commands += 1;
            self.foreign_since_publish = true;
            return;
        }
        let answers_last = c.state_seq == self.seq;
        if !(answers_last || self.held.is_none_or(|h| c.state_seq > h.state_seq)) {
            return;
        }
        // Never held, never timed: the period it answers counts as stale.
        let stamps_fit = self.stamps_fit(c, received_ns);
        if !stamps_fit {
            self.vehicle.refuse();
        }
        if !(stamps_fit && self.vehicle.admit(c)) {
            if answers_last && self.answer == Answer::None {
                self.answer = Answer::Rejected;
            }
            return;
        }
        self.timing.hops.record(c, received_ns);
        self.vehicle.forward(c);
        self.held = Some(*c);
        if answers_last {
            self.answer = Answer::Valid;
        }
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

    /// The next state to publish, stamped `published_ns`: what the vehicle measures, with the
    /// sequence number, the command applied, the stale count and the mode's flags.
    pub fn next_state(&mut self, published_ns: u64) -> State {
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
        self.state.published_ns = published_ns;
        self.state
    }

    /// Lockstep: the answer to the last state came (valid or rejected); fly its period.
    pub fn answered(&mut self) -> Option<Transition> {
        // A rejected answer is a period without a command, as in realtime.
        if self.answer == Answer::Rejected {
            self.stale_periods += 1;
        }
        self.integrate()
    }

    /// Lockstep: no answer for the watchdog's time; fail safe at once.
    pub fn watchdog_expired(&mut self) -> Option<Transition> {
        self.stale_periods = self.stale_limit;
        self.integrate()
    }

    /// Realtime, idle or failsafe: the tick came. No valid answer by then is a stale period; a
    /// missing one is also a deadline miss in realtime (flying or in the failsafe: the controller
    /// is late either way); a rejected one is counted as rejected instead.
    pub fn tick(&mut self) -> Option<Transition> {
        match self.mode {
            Mode::Idle => {
                self.vehicle.idle();
                None
            }
            Mode::Resetting => None,
            Mode::Flying | Mode::Failsafe => {
                if self.answer != Answer::Valid {
                    self.stale_periods += 1;
                    if self.answer == Answer::None && self.clock == Clock::Realtime {
                        self.timing.deadline_misses += 1;
                    }
                }
                self.integrate()
            }
        }
    }

    /// Realtime: the tick woke `late_by_ns` off its deadline, after `missed` whole ticks slept
    /// through (counted while flying).
    pub fn woke(&mut self, late_by_ns: u64, missed: u64) {
        if self.clock == Clock::Realtime && self.flying() {
            let _ = self.timing.jitter.record(late_by_ns.max(1));
            self.timing.missed_ticks += missed;
        }
    }

    /// Integrates one period with the held command, or the failsafe when commands are stale.
    fn integrate(&mut self) -> Option<Transition> {
        let mut transition = None;
        if self.answer == Answer::Valid {
            if self.mode == Mode::Failsafe {
                transition = Some(Transition::FailsafeReleased {
                    iteration: self.vehicle.iteration(),
                    sample: self.vehicle.sample(),
                });
                self.mode = Mode::Flying;
            }
            self.stale_periods = 0;
        } else if self.stale_periods >= self.stale_limit
            && self.mode == Mode::Flying
            && self.fault != Some(ContractFault::NoFailsafe)
        {
            self.mode = Mode::Failsafe;
            self.timing.failsafe_entries += 1;
            transition = Some(Transition::FailsafeEngaged {
                iteration: self.vehicle.iteration(),
                sample: self.vehicle.sample(),
                stale_periods: self.stale_periods,
                last_answered: self.held.map(|c| c.sample),
                action: self.vehicle.failsafe_action(),
            });
        }
        match (self.mode, self.held) {
            (Mode::Failsafe, _) | (_, None) => self.vehicle.step(Control::Failsafe),
            (_, Some(c)) => self.vehicle.step(Control::Command(&c)),
        }
        transition
    }

    /// A reset request from `client` (the iceoryx2 id of the requester's port). It is carried
    /// out only when it carries the plant's commander key, or, for a plant without one, when it
    /// comes from the client bound to the run: the first to reset it since the run began (or
    /// since the bound client left, which `connected` says of a client id). Anything else is
    /// refused and counted, and changes nothing. From a request carried out on, only its
    /// commander's commands count; it returns the loop statistics up to here (to publish before
    /// anything else) and what the reset did.
    pub fn reset(
        &mut self,
        request: &ResetRequest,
        client: u128,
        connected: impl FnOnce(u128) -> bool,
    ) -> Result<(LoopStats, ResetStep), ResetRefusal> {
        let verdict = match (self.key, self.bound_client) {
            (Some(key), _) if key.matches(request.key) => Ok(()),
            (Some(_), _) => Err(ResetRefusal::WithoutKey),
            (None, Some(bound)) if bound != client && connected(bound) => {
                Err(ResetRefusal::NotTheBoundClient { bound })
            }
            (None, _) => {
                self.bound_client = Some(client);
                Ok(())
            }
        };
        if let Err(refusal) = verdict {
            self.timing.refused_resets = self.timing.refused_resets.saturating_add(1);
            return Err(refusal);
        }
        Ok(self.carry_out(request))
    }

    /// Reset requests refused so far.
    pub fn refused_resets(&self) -> u32 {
        self.timing.refused_resets
    }

    /// Carries out an admitted reset request.
    fn carry_out(&mut self, request: &ResetRequest) -> (LoopStats, ResetStep) {
        self.commander = Some(port_id_of(request.commander));
        let stats = self.stats(request.end_of_run != 0);
        self.held = None;
        self.answer = Answer::None;
        self.stale_periods = 0;
        let step = if request.end_of_run != 0 {
            // The next run may be another client's.
            self.bound_client = None;
            self.mode = Mode::Idle;
            self.vehicle.end_run();
            ResetStep::Ended { after_iteration: self.vehicle.iteration() }
        } else {
            let from_idle = self.mode == Mode::Idle;
            if self.vehicle.begin_reset(request.next_iteration, request.noise()) {
                self.mode = Mode::Flying;
                ResetStep::Started { iteration: request.next_iteration, from_idle }
            } else {
                self.mode = Mode::Resetting;
                ResetStep::FlyingBack { iteration: request.next_iteration }
            }
        };
        (stats, step)
    }

    /// One period of a reset in progress; true once the vehicle has settled (then the plant
    /// flies, and the request is to be answered).
    pub fn continue_reset(&mut self) -> bool {
        let settled = self.vehicle.continue_reset();
        if settled {
            self.mode = Mode::Flying;
        }
        settled
    }

    /// The answer to the reset just carried out: the iteration now flown, the seq its first
    /// state carries, and the publisher whose states the controller shall take.
    pub fn reset_response(&self, state_publisher: [u64; 2]) -> ResetResponse {
        ResetResponse {
            iteration: self.vehicle.iteration(),
            accepted: 1,
            first_state_seq: self.seq + 1,
            state_publisher,
        }
    }

    /// The answer to a refused reset request: nothing carried out, nothing told.
    pub fn refused_response(&self) -> ResetResponse {
        ResetResponse::default()
    }

    /// The loop statistics so far.
    pub fn stats(&self, end_of_run: bool) -> LoopStats {
        let t = &self.timing;
        LoopStats {
            iteration: self.vehicle.iteration(),
            realtime: (self.clock == Clock::Realtime) as u32,
            loop_latency: metrics::percentiles(&t.hops.loop_latency),
            plant_to_controller: metrics::percentiles(&t.hops.plant_to_controller),
            controller_compute: metrics::percentiles(&t.hops.controller_compute),
            controller_to_plant: metrics::percentiles(&t.hops.controller_to_plant),
            period_jitter: metrics::percentiles(&t.jitter),
            deadline_misses: t.deadline_misses,
            missed_ticks: t.missed_ticks,
            failsafe_entries: t.failsafe_entries,
            rejected_commands: self.vehicle.rejected_count(),
            foreign_commands: t.foreign_commands,
            saturation_count: self.vehicle.saturation_count(),
            end_of_run: end_of_run as u32,
            refused_resets: t.refused_resets,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vehicle::SimVehicle;
    use rlilc_contract::random::NoiseKey;
    use rlilc_contract::wire::port_id_halves;

    const COMMANDER: u128 = 0x5EED;
    /// The client port the commander's resets come from.
    const CLIENT: u128 = 0xC11E;

    fn plant(clock: Clock, fault: Option<ContractFault>) -> Sequencer<SimVehicle> {
        let mut scenario = Scenario::default();
        scenario.timing.clock = clock;
        Sequencer::new(&scenario, SimVehicle::new(&scenario, false), None, fault)
    }

    fn start(p: &mut Sequencer<SimVehicle>, iteration: u32) -> ResetStep {
        // The run's own noise, as the controller asks for it.
        let noise = NoiseKey::of_run(Scenario::default().seed, iteration);
        let request = ResetRequest::start(iteration, noise, port_id_halves(COMMANDER));
        p.reset(&request, CLIENT, |_| true).expect("the first client binds").1
    }

    /// A command answering `state` with hover-ish thrust, stamped in order from `t` on.
    fn answer_to(state: &State, inputs: [f64; 4]) -> Command {
        let t = state.published_ns;
        Command {
            seq: state.seq,
            state_seq: state.seq,
            state_published_ns: t,
            received_ns: t + 1,
            published_ns: t + 2,
            sample: state.sample,
            inputs,
            ..Command::default()
        }
    }

    const HOVER: [f64; 4] = [14.7, 0.0, 0.0, 0.0];

    #[test]
    fn it_idles_until_a_reset_and_answers_with_the_next_states_seq() {
        let mut p = plant(Clock::Lockstep, None);
        let idle = p.next_state(10);
        assert_ne!(idle.flags & state_flags::IDLE, 0, "idle before the first reset");
        p.command(&answer_to(&idle, HOVER), COMMANDER, 20);
        assert_eq!(p.answer(), Answer::None, "commands are not taken while idle");
        assert_eq!(start(&mut p, 0), ResetStep::Started { iteration: 0, from_idle: true });
        let response = p.reset_response([1, 2]);
        let first = p.next_state(30);
        assert_eq!(response.first_state_seq, first.seq);
        assert_eq!(first.flags & state_flags::IDLE, 0, "flying");
        assert_eq!(first.applied_command_seq, NO_COMMAND);
    }

    #[test]
    fn only_the_commanders_commands_count_and_a_foreign_one_is_flagged() {
        let mut p = plant(Clock::Lockstep, None);
        start(&mut p, 0);
        let s = p.next_state(100);
        p.command(&answer_to(&s, HOVER), 0xBAD, 200);
        assert_eq!(p.answer(), Answer::None, "a foreign command answers nothing");
        assert_ne!(p.next_state(300).flags & state_flags::FOREIGN_COMMAND, 0);
        assert_eq!(p.stats(false).foreign_commands, 1);
        let s = p.next_state(400);
        assert_eq!(s.flags & state_flags::FOREIGN_COMMAND, 0, "flagged once");
        p.command(&answer_to(&s, HOVER), COMMANDER, 500);
        assert_eq!(p.answer(), Answer::Valid);
        assert_eq!(p.answered(), None);
        assert_eq!(p.next_state(600).applied_command_seq, s.seq);
    }

    #[test]
    fn commands_with_impossible_stamps_or_inputs_are_refused_and_count_as_stale() {
        let mut p = plant(Clock::Lockstep, None);
        start(&mut p, 0);
        let s = p.next_state(100);
        let mut early = answer_to(&s, HOVER);
        early.published_ns = 50; // sent before the state it answers was published
        p.command(&early, COMMANDER, 200);
        assert_eq!(p.answer(), Answer::Rejected);
        p.answered();
        let s = p.next_state(300);
        assert_eq!(s.stale_periods, 1, "a refused answer is a stale period");
        p.command(&answer_to(&s, [f64::NAN, 0.0, 0.0, 0.0]), COMMANDER, 400);
        assert_eq!(p.answer(), Answer::Rejected, "a NaN input");
        assert_eq!(p.stats(false).rejected_commands, 2);
        // An answer to an older state than the one held is not the newest command.
        p.answered();
        let s = p.next_state(500);
        p.command(&answer_to(&s, HOVER), COMMANDER, 600);
        let old = answer_to(&State { seq: s.seq - 1, published_ns: 300, ..s }, HOVER);
        p.command(&old, COMMANDER, 650);
        assert_eq!(p.held_published_ns(), Some(502), "the newest stays held");
    }

    #[test]
    fn stale_commands_engage_the_failsafe_and_valid_ones_release_it() {
        let mut p = plant(Clock::Realtime, None);
        start(&mut p, 0);
        let limit = Scenario::default().timing.stale_command_periods;
        let mut engaged = None;
        for n in 0..limit {
            p.next_state(100 * n as u64 + 100);
            engaged = p.tick();
            assert_eq!(engaged.is_some(), n + 1 == limit, "period {n}");
        }
        assert!(
            matches!(engaged, Some(Transition::FailsafeEngaged { stale_periods, .. }) if stale_periods == limit)
        );
        assert_eq!(p.mode(), Mode::Failsafe);
        let s = p.next_state(10_000);
        assert_ne!(s.flags & state_flags::FAILSAFE, 0);
        let stats = p.stats(false);
        assert_eq!((stats.failsafe_entries, stats.deadline_misses), (1, limit as u64));
        p.command(&answer_to(&s, HOVER), COMMANDER, 10_100);
        assert!(matches!(p.tick(), Some(Transition::FailsafeReleased { .. })));
        assert_eq!(p.mode(), Mode::Flying);
        assert_eq!(p.next_state(10_200).stale_periods, 0);
    }

    #[test]
    fn the_lockstep_watchdog_fails_safe_at_once_and_misses_no_deadline() {
        let mut p = plant(Clock::Lockstep, None);
        start(&mut p, 0);
        p.next_state(1);
        assert!(matches!(p.watchdog_expired(), Some(Transition::FailsafeEngaged { .. })));
        p.next_state(2);
        p.tick();
        assert_eq!(p.stats(false).deadline_misses, 0, "lockstep has no deadlines");
    }

    #[test]
    fn the_no_failsafe_fault_never_engages_it() {
        let mut p = plant(Clock::Realtime, Some(ContractFault::NoFailsafe));
        start(&mut p, 0);
        for n in 0..100 {
            p.next_state(n);
            assert_eq!(p.tick(), None);
        }
        assert_eq!(p.mode(), Mode::Flying);
    }

    #[test]
    fn the_skip_seq_fault_skips_one_number_every_200_states() {
        let mut p = plant(Clock::Lockstep, Some(ContractFault::SkipSeq));
        let seqs: Vec<u64> = (0..201).map(|n| p.next_state(n).seq).collect();
        assert_eq!(seqs[198], 199);
        assert_eq!(seqs[199], 201, "200 skipped");
    }

    #[test]
    fn the_end_of_the_run_idles_and_reports_it_in_the_final_statistics() {
        let mut p = plant(Clock::Lockstep, None);
        start(&mut p, 0);
        p.next_state(1);
        let end = ResetRequest::end_of_run(port_id_halves(COMMANDER));
        let (stats, step) = p.reset(&end, CLIENT, |_| true).unwrap();
        assert_eq!(stats.end_of_run, 1);
        assert_eq!(step, ResetStep::Ended { after_iteration: 0 });
        assert_eq!(p.mode(), Mode::Idle);
        assert_ne!(p.next_state(2).flags & state_flags::IDLE, 0);
        // Asked again (the answer was lost): the same end, harmless.
        assert_eq!(p.reset(&end, CLIENT, |_| true).unwrap().1, ResetStep::Ended { after_iteration: 0 });
    }

    /// A reset that names `commander` as the one to obey, as a stranger would send it.
    fn takeover(commander: u128) -> ResetRequest {
        ResetRequest::start(0, NoiseKey::of_run(1, 0), port_id_halves(commander))
    }

    #[test]
    fn with_a_key_only_a_reset_carrying_it_is_carried_out_and_the_rest_are_counted() {
        let key = CommanderKey::generate().unwrap();
        let scenario = Scenario::default();
        let mut p = Sequencer::new(&scenario, SimVehicle::new(&scenario, false), Some(key), None);
        assert_eq!(p.reset(&takeover(COMMANDER), CLIENT, |_| true), Err(ResetRefusal::WithoutKey));
        assert_eq!(p.mode(), Mode::Idle, "a refused reset changes nothing");
        let own = takeover(COMMANDER).with_key(Some(key));
        assert!(p.reset(&own, CLIENT, |_| true).is_ok());
        let s = p.next_state(100);
        // The stranger's reset, from another client, names its own publisher: refused.
        let other = CommanderKey::generate().unwrap();
        for bid in [takeover(0xBAD), takeover(0xBAD).with_key(Some(other))] {
            assert_eq!(p.reset(&bid, 0xE71, |_| true), Err(ResetRefusal::WithoutKey));
        }
        assert_eq!(p.refused_resets(), 3);
        p.command(&answer_to(&s, HOVER), COMMANDER, 200);
        assert_eq!(p.answer(), Answer::Valid, "the commander still commands");
        p.command(&answer_to(&s, HOVER), 0xBAD, 210);
        assert_eq!(p.stats(false).foreign_commands, 1, "the stranger's commands are still foreign");
        assert_eq!(p.stats(false).refused_resets, 3);
        // The key opens the door to any client of the launch (a controller started again).
        assert!(p.reset(&own, 0xC12, |_| true).is_ok());
        assert_eq!(p.refused_response().accepted, 0);
    }

    #[test]
    fn without_a_key_the_first_client_is_bound_until_the_run_ends_or_it_is_gone() {
        let mut p = plant(Clock::Lockstep, None);
        start(&mut p, 0);
        let stranger = 0xE71;
        let bound = Err(ResetRefusal::NotTheBoundClient { bound: CLIENT });
        assert_eq!(p.reset(&takeover(0xBAD), stranger, |_| true), bound);
        assert_eq!(p.refused_resets(), 1);
        assert!(p.reset(&takeover(COMMANDER), CLIENT, |_| true).is_ok(), "the bound client resets");
        // Gone (its process exited): the next client binds.
        assert!(p.reset(&takeover(COMMANDER), stranger, |c| c != CLIENT).is_ok());
        assert_eq!(
            p.reset(&takeover(COMMANDER), CLIENT, |_| true).map(drop),
            Err(ResetRefusal::NotTheBoundClient { bound: stranger })
        );
        // The end of the run unbinds: the next run may be another controller's.
        assert!(p.reset(&ResetRequest::end_of_run(port_id_halves(COMMANDER)), stranger, |_| true).is_ok());
        assert!(p.reset(&takeover(COMMANDER), CLIENT, |_| true).is_ok());
        assert_eq!(p.stats(true).refused_resets, 2);
    }
}
