//! The controller's run, without transport: which iteration to fly, the reset handshake with the
//! plant, holding while states are stale, and which publisher's states count.
//!
//! The process feeds it events (a state with its publisher, a reset answer or its loss, a gains
//! request, no state for the stale limit) and carries out what it returns (a command to publish,
//! a reset request to send, a report to publish and save). It owns the [`Controller`], so the
//! run has one place for where it is: [`Phase`] here, the recording flags of the iteration in
//! the controller.
//!
//! Reset handshake: the controller asks the plant to start an iteration (or to end the run) and
//! takes the answer's `first_state_seq` as the first state of that iteration; states before it
//! are leftovers. An answer that is lost (the plant died with the request, or the request-response
//! connection closed without a response) makes the sequencer ask again, in every phase: a lost
//! end-of-run answer must not leave the controller waiting forever.

use crate::controller::{Controller, GainsRefused};
use crate::persist;
use rlilc_contract::config::Scenario;
use rlilc_contract::metrics::MetricDetail;
use rlilc_contract::random::NoiseKey;
use rlilc_contract::wire::{
    Command, GainsRequest, GainsResponse, IterationReport, ResetRequest, ResetResponse, State, port_id_of,
    refusal, state_flags,
};

/// Where the controller is in the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Waiting for a learner's gains before flying (`--await-gains`).
    AwaitingGains,
    /// The plant is to start `iteration` (asked, or to be asked).
    Starting {
        /// The iteration to start.
        iteration: u32,
    },
    /// Flying `iteration`.
    Flying {
        /// The iteration flown.
        iteration: u32,
    },
    /// The end of the run is asked for.
    Ending,
    /// The plant confirmed the end of the run: the controller is done.
    Complete,
}

/// Where the reset handshake for the current phase stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Handshake {
    /// Nothing asked yet (or the last request was lost): ask.
    Unasked,
    /// Asked; the answer is awaited.
    Asked,
    /// Answered: the plant's first state after the reset carries this sequence number.
    Answered { first_state_seq: u64 },
}

/// Which noise realisation each iteration asks the plant for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct NoisePlan {
    /// The run's own noise: iteration n draws (run seed, n).
    run_seed: u64,
    /// A learner's evaluation (seed, from): iteration from + k draws (seed, k).
    evaluation: Option<(u64, u32)>,
}

impl NoisePlan {
    fn key(&self, iteration: u32) -> NoiseKey {
        match self.evaluation {
            Some((seed, from)) if iteration >= from => NoiseKey { seed, iteration: iteration - from },
            _ => NoiseKey::of_run(self.run_seed, iteration),
        }
    }
}

/// What a state from shared memory means for the run.
// The answer carries a whole report by value: boxing it would allocate in the loop, and the
// value lives for one call.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StateAction {
    /// A state from another publisher than the plant's: ignored (`first` for the first one,
    /// which is worth a log line).
    Foreign {
        /// The publisher of the state.
        publisher: u128,
        /// The plant's publisher.
        plant: u128,
        /// The first such state of the run.
        first: bool,
    },
    /// An idle state from before the reset asked for: ignored.
    Leftover,
    /// The plant lost the flight (an idle state after the reset, or its sequence started over):
    /// `iteration` is to be flown again, the pending reset request is void.
    PlantRestarted {
        /// The iteration to fly again.
        iteration: u32,
    },
    /// Answer the state with `command`.
    Answer {
        /// The command to publish (its `published_ns` is the process's to stamp).
        command: Command,
        /// The iteration this state began, if it began one.
        began: Option<u32>,
        /// The iteration this state completed: publish its report (`end_of_run` says whether
        /// the run ends with it), save the learning state.
        finished: Option<IterationReport>,
    },
}

/// A state's meaning, and whether it ended a hold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateOutcome {
    /// States came back after the controller held for stale states.
    pub resumed: bool,
    /// What to do with the state.
    pub action: StateAction,
}

/// What the plant's reset answer meant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ResetAnswered {
    /// The next iteration can begin with the named first state.
    Started,
    /// The end of the run was confirmed: the controller is done.
    RunComplete,
    /// The answer to a request that is to be asked again (gains came that change the noise it
    /// named): ignored, the next request's answer counts.
    Superseded,
}

/// The plant answered a reset request with a refusal: it has another commander key than this
/// controller, or (a plant without a key) another client reset it first and is still there.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error(
    "the plant refused the reset request (accepted = 0): it obeys another commander (a plant started \
     with another commander key than this controller's, or, without a key, another controller that reset \
     it first and is still running)"
)]
pub struct ResetRefused;

/// The controller's run: the [`Controller`] and the handshake around it.
#[derive(Debug, Clone)]
pub struct Sequencer {
    controller: Controller,
    phase: Phase,
    handshake: Handshake,
    /// Iterations per run (`run.iterations`).
    iterations: u32,
    await_gains: bool,
    /// The run's last iteration: known at start, or once a learner's gains come, or from the
    /// state file when resuming (a resumed run ends where the first would have).
    last_iteration: Option<u32>,
    /// The iteration the run starts with (0, or where a state file says).
    first_iteration: u32,
    holding: bool,
    last_seq: u64,
    /// The plant's state publisher, as its last reset answer named it: states from any other
    /// publisher are ignored (a foreign process must not steer the controller).
    plant_publisher: Option<u128>,
    foreign_states: u64,
    iteration_started_ns: u64,
    /// Not saved in the state file: a resumed run draws its own noise.
    noise: NoisePlan,
    /// Iterations flown again because they were not learned from, at most `iterations` a run.
    reflights: u32,
}

impl Sequencer {
    /// A run of `scenario.run.iterations` iterations from iteration 0; with `await_gains` it
    /// flies nothing until a learner's gains are accepted.
    pub fn new(scenario: &Scenario, await_gains: bool) -> Self {
        let iterations = scenario.run.iterations;
        let last_iteration = (!await_gains).then(|| iterations - 1);
        Self {
            controller: Controller::new(scenario, MetricDetail::Full),
            phase: Self::phase_for(last_iteration, 0),
            handshake: Handshake::Unasked,
            iterations,
            await_gains,
            last_iteration,
            first_iteration: 0,
            holding: false,
            last_seq: 0,
            plant_publisher: None,
            foreign_states: 0,
            iteration_started_ns: 0,
            noise: NoisePlan { run_seed: scenario.seed, evaluation: None },
            reflights: 0,
        }
    }

    fn phase_for(last_iteration: Option<u32>, first_iteration: u32) -> Phase {
        match last_iteration {
            None => Phase::AwaitingGains,
            Some(_) => Phase::Starting { iteration: first_iteration },
        }
    }

    /// Resumes from a state file's learning; before the run starts.
    pub fn resume(&mut self, saved: persist::Saved) -> Result<(), String> {
        self.first_iteration = saved.state.next_iteration;
        if saved.last_iteration.is_some() {
            self.last_iteration = saved.last_iteration;
        }
        self.controller.restore(saved.state)?;
        self.phase = Self::phase_for(self.last_iteration, self.first_iteration);
        Ok(())
    }

    /// The last iteration, when a resumed run has already flown it (nothing is left to do).
    pub fn already_complete(&self) -> Option<u32> {
        self.last_iteration.filter(|last| self.first_iteration > *last)
    }

    /// The controller flown.
    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    /// Where the run is.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The iteration the run starts with.
    pub fn first_iteration(&self) -> u32 {
        self.first_iteration
    }

    /// True while states are stale and the controller holds.
    pub fn holding(&self) -> bool {
        self.holding
    }

    /// What a state file saves now.
    pub fn saved(&self) -> persist::Saved {
        persist::Saved { state: self.controller.learning_state(), last_iteration: self.last_iteration }
    }

    /// A learner's gains request; the response to send. Accepted gains apply from the iteration
    /// the response names, and so does the noise they ask for (an evaluation's, or the run's
    /// own). An evaluation's start at once: an iteration in flight is abandoned (no report, no
    /// learning from it), and its successor starts from the reset. With `--await-gains` accepted
    /// gains also start the run, or extend it: by the run's length for deployed gains, until the
    /// next request for an evaluation's.
    pub fn gains_request(&mut self, request: &GainsRequest) -> (GainsResponse, Result<u32, GainsRefused>) {
        let verdict = self.controller.request_gains(request.kp, request.kd, request.reset_feedforward != 0);
        let response = match verdict {
            Ok(from) => {
                let evaluation = request.evaluation_noise != 0;
                if let Phase::Flying { iteration } = self.phase
                    && evaluation
                {
                    // The iteration in flight is of no use to the evaluation: it starts now.
                    self.controller.abandon_iteration();
                    self.phase = Phase::Starting { iteration: iteration + 1 };
                    self.handshake = Handshake::Unasked;
                }
                let asked_noise = self.noise.key(from);
                self.noise.evaluation = evaluation.then_some((request.noise_seed, from));
                // The reset that starts `from` may be asked for already, with the noise it drew
                // before these gains: ask again, so that the iteration draws theirs.
                if self.phase == (Phase::Starting { iteration: from })
                    && self.handshake != Handshake::Unasked
                    && self.noise.key(from) != asked_noise
                {
                    self.handshake = Handshake::Unasked;
                }
                if self.await_gains {
                    // Deployed gains fly the run's length; an evaluation's keep the controller
                    // flying until the next gains come (the learner's next candidate, or its
                    // result), however long the learner takes to ask.
                    self.last_iteration = (!evaluation).then(|| from + self.iterations - 1);
                    if self.phase == Phase::AwaitingGains {
                        self.phase = Phase::Starting { iteration: from };
                    }
                }
                GainsResponse {
                    accepted: 1,
                    applies_from_iteration: from,
                    refusal: refusal::NONE,
                    reserved: 0,
                    kp: request.kp,
                    kd: request.kd,
                }
            }
            Err(why) => {
                let (kp, kd) = self.controller.gains();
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
        (response, verdict)
    }

    /// The reset request to send now, if one is due: the start of the iteration to fly (not
    /// while holding: a silent plant is not asked) with the noise it draws, or the end of the
    /// run. It names `commander`,
    /// the id of the controller's command publisher ([`rlilc_contract::wire::port_id_halves`]),
    /// as the one whose commands the plant shall obey. Once returned it is taken as sent.
    pub fn reset_due(&mut self, commander: [u64; 2]) -> Option<ResetRequest> {
        if self.handshake != Handshake::Unasked {
            return None;
        }
        let request = match self.phase {
            Phase::Starting { iteration } if !self.holding => {
                ResetRequest::start(iteration, self.noise.key(iteration), commander)
            }
            Phase::Ending => ResetRequest::end_of_run(commander),
            _ => return None,
        };
        self.handshake = Handshake::Asked;
        Some(request)
    }

    /// True while a reset answer is awaited.
    pub fn awaits_answer(&self) -> bool {
        self.handshake == Handshake::Asked
    }

    /// The plant's answer to the reset request last sent.
    pub fn reset_answered(&mut self, answer: &ResetResponse) -> Result<ResetAnswered, ResetRefused> {
        if answer.accepted == 0 {
            return Err(ResetRefused);
        }
        if self.handshake == Handshake::Unasked {
            // Taken for a first state now, it would start the iteration with the old noise.
            return Ok(ResetAnswered::Superseded);
        }
        self.handshake = Handshake::Answered { first_state_seq: answer.first_state_seq };
        self.plant_publisher = Some(port_id_of(answer.state_publisher));
        if self.phase == Phase::Ending {
            self.phase = Phase::Complete;
            return Ok(ResetAnswered::RunComplete);
        }
        Ok(ResetAnswered::Started)
    }

    /// The reset request last sent will not be answered (its server is gone, or the connection
    /// closed without an answer): it is asked again.
    pub fn reset_lost(&mut self) {
        self.handshake = Handshake::Unasked;
    }

    /// No state came for the stale limit; true when that starts a hold (worth a log line).
    pub fn no_state(&mut self) -> bool {
        let starts = !self.holding && !matches!(self.phase, Phase::Ending | Phase::Complete);
        self.holding |= starts;
        starts
    }

    /// A state from `publisher`, received at `received_ns`.
    pub fn state(&mut self, state: &State, publisher: u128, received_ns: u64) -> StateOutcome {
        let idle = state.flags & state_flags::IDLE != 0;
        // Only the plant's own states count; while it is silent, an idle state from a new
        // publisher may be the plant restarted (it is reset and names its new publisher then).
        if let Some(plant) = self.plant_publisher.filter(|p| *p != publisher)
            && !(self.holding && idle)
        {
            self.foreign_states += 1;
            let action = StateAction::Foreign { publisher, plant, first: self.foreign_states == 1 };
            return StateOutcome { resumed: false, action };
        }
        let resumed = std::mem::take(&mut self.holding);
        let restarted = state.seq < self.last_seq;
        self.last_seq = state.seq;
        let after_reset =
            matches!(self.handshake, Handshake::Answered { first_state_seq } if state.seq >= first_state_seq);
        let action = if idle {
            // Idle states from before our reset are leftovers in the queue; one from after it
            // (or from a plant whose sequence started over) means the plant lost our flight.
            match self.phase {
                Phase::Starting { iteration } | Phase::Flying { iteration } if restarted || after_reset => {
                    self.phase = Phase::Starting { iteration };
                    self.handshake = Handshake::Unasked;
                    StateAction::PlantRestarted { iteration }
                }
                _ => StateAction::Leftover,
            }
        } else {
            let mut began = None;
            if let Phase::Starting { iteration } = self.phase
                && state.iteration == iteration
                && state.sample == 0
                && after_reset
            {
                self.controller.begin_iteration(iteration);
                self.iteration_started_ns = received_ns;
                self.phase = Phase::Flying { iteration };
                began = Some(iteration);
            }
            let command = self.controller.step(state, received_ns);
            let finished = self.finish_if_complete(received_ns);
            StateAction::Answer { command, began, finished }
        };
        StateOutcome { resumed, action }
    }

    /// Ends the iteration flown if its last sample was just answered: the next phase is the next
    /// iteration or the end of the run, whose reset is then due.
    fn finish_if_complete(&mut self, received_ns: u64) -> Option<IterationReport> {
        if !matches!(self.phase, Phase::Flying { .. }) || !self.controller.iteration_complete() {
            return None;
        }
        let (mut report, _) = self.controller.end_iteration();
        report.wall_ns = received_ns - self.iteration_started_ns;
        // Not learned from: flown again (with the same noise), up to the run's length in all.
        if report.not_learned != 0 && self.reflights < self.iterations {
            self.reflights += 1;
            self.phase = Phase::Starting { iteration: report.iteration };
            self.handshake = Handshake::Unasked;
            return Some(report);
        }
        let last = self.last_iteration.is_some_and(|l| report.iteration >= l);
        report.end_of_run = last as u32;
        self.phase = if last { Phase::Ending } else { Phase::Starting { iteration: report.iteration + 1 } };
        self.handshake = Handshake::Unasked;
        Some(report)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rlilc_contract::wire::port_id_halves;

    const COMMANDER: [u64; 2] = [7, 9];
    const PLANT: u128 = 0xABCD;

    fn scenario(iterations: u32) -> Scenario {
        let mut s = Scenario::default();
        s.run.iterations = iterations;
        s.trajectory.duration_s = 0.05; // 5 samples: a short iteration
        s.validate().expect("valid scenario");
        s
    }

    fn answer(first_state_seq: u64) -> ResetResponse {
        ResetResponse { iteration: 0, accepted: 1, first_state_seq, state_publisher: port_id_halves(PLANT) }
    }

    fn state(seq: u64, iteration: u32, sample: u32, idle: bool) -> State {
        State { seq, iteration, sample, flags: if idle { state_flags::IDLE } else { 0 }, ..State::default() }
    }

    /// A plant for the sequencer: answers each reset at once, then flies the iteration's samples.
    struct Plant {
        seq: u64,
    }

    impl Plant {
        /// Answers `request` and returns the reset answer.
        fn reset(&mut self, s: &mut Sequencer, request: ResetRequest) -> ResetAnswered {
            assert_eq!(request.commander, COMMANDER, "every request names the commander");
            s.reset_answered(&answer(self.seq + 1)).expect("accepted")
        }

        /// Flies iteration `iteration` to its end; the report of the state that finished it.
        fn fly(&mut self, s: &mut Sequencer, iteration: u32) -> IterationReport {
            for sample in 0.. {
                self.seq += 1;
                let outcome = s.state(&state(self.seq, iteration, sample, false), PLANT, self.seq * 10);
                let StateAction::Answer { began, finished, .. } = outcome.action else {
                    panic!("sample {sample}: {outcome:?}");
                };
                assert_eq!(began.is_some(), sample == 0, "sample {sample} begins the iteration");
                if let Some(report) = finished {
                    assert_eq!(report.iteration, iteration);
                    return report;
                }
                assert!(sample < 100, "the iteration never finished");
            }
            unreachable!()
        }
    }

    #[test]
    fn a_run_starts_flies_and_ends_each_iteration_after_the_plants_answer() {
        let mut s = Sequencer::new(&scenario(2), false);
        let mut plant = Plant { seq: 3 };
        for iteration in 0..2 {
            let request = s.reset_due(COMMANDER).expect("a reset is due");
            assert_eq!((request.next_iteration, request.end_of_run), (iteration, 0));
            assert_eq!(s.reset_due(COMMANDER), None, "asked once");
            assert_eq!(plant.reset(&mut s, request), ResetAnswered::Started);
            let report = plant.fly(&mut s, iteration);
            assert_eq!(report.end_of_run, (iteration == 1) as u32);
        }
        assert_eq!(s.phase(), Phase::Ending);
        let end = s.reset_due(COMMANDER).expect("the end of the run is asked");
        assert_eq!(end.end_of_run, 1);
        assert_eq!(plant.reset(&mut s, end), ResetAnswered::RunComplete);
        assert_eq!(s.phase(), Phase::Complete, "done, whichever call took the answer");
        assert_eq!(s.reset_due(COMMANDER), None);
        let idle = s.state(&state(plant.seq + 1, 1, 0, true), PLANT, 0);
        assert_eq!(idle.action, StateAction::Leftover, "the idle plant's states change nothing");
    }

    #[test]
    fn a_refused_reset_is_an_error_that_names_the_other_commander_not_a_wait() {
        let mut s = Sequencer::new(&scenario(1), false);
        s.reset_due(COMMANDER).expect("a reset is due");
        let refused = ResetResponse::default();
        let e = s.reset_answered(&refused).unwrap_err();
        assert_eq!(e, ResetRefused);
        let text = e.to_string();
        assert!(text.contains("accepted = 0") && text.contains("another commander"), "{text}");
    }

    #[test]
    fn a_lost_answer_is_asked_again_in_every_phase_also_at_the_end() {
        let mut s = Sequencer::new(&scenario(1), false);
        let mut plant = Plant { seq: 0 };
        let first = s.reset_due(COMMANDER).unwrap();
        s.reset_lost();
        assert_eq!(s.reset_due(COMMANDER), Some(first), "the start is asked again");
        plant.reset(&mut s, first);
        plant.fly(&mut s, 0);
        let end = s.reset_due(COMMANDER).unwrap();
        s.reset_lost();
        // The lost end-of-run answer once left the controller waiting forever.
        assert_eq!(s.reset_due(COMMANDER), Some(end), "the end of the run is asked again");
        assert_eq!(plant.reset(&mut s, end), ResetAnswered::RunComplete);
    }

    #[test]
    fn states_before_the_reset_or_of_another_iteration_do_not_begin_one() {
        let mut s = Sequencer::new(&scenario(3), false);
        let request = s.reset_due(COMMANDER).unwrap();
        assert_eq!(request.next_iteration, 0);
        // Before the answer: answered (the plant may fly a failsafe), never begun.
        let before = s.state(&state(5, 0, 0, false), PLANT, 0);
        assert!(matches!(before.action, StateAction::Answer { began: None, finished: None, .. }));
        s.reset_answered(&answer(10)).unwrap();
        let old = s.state(&state(9, 0, 0, false), PLANT, 0);
        assert!(matches!(old.action, StateAction::Answer { began: None, .. }), "seq before the first state");
        let leftover = s.state(&state(9, 0, 0, true), PLANT, 0);
        assert_eq!(leftover.action, StateAction::Leftover, "idle from before the reset");
        let wrong = s.state(&state(10, 1, 0, false), PLANT, 0);
        assert!(matches!(wrong.action, StateAction::Answer { began: None, .. }), "another iteration");
        let mid = s.state(&state(11, 0, 3, false), PLANT, 0);
        assert!(matches!(mid.action, StateAction::Answer { began: None, .. }), "not sample 0");
        let first = s.state(&state(12, 0, 0, false), PLANT, 0);
        assert!(matches!(first.action, StateAction::Answer { began: Some(0), .. }));
        assert_eq!(s.phase(), Phase::Flying { iteration: 0 });
    }

    #[test]
    fn foreign_states_are_ignored_and_named_once() {
        let mut s = Sequencer::new(&scenario(3), false);
        s.reset_due(COMMANDER).unwrap();
        s.reset_answered(&answer(1)).unwrap();
        let foreign = |s: &mut Sequencer| s.state(&state(1, 0, 0, false), 0x66, 0).action;
        assert_eq!(foreign(&mut s), StateAction::Foreign { publisher: 0x66, plant: PLANT, first: true });
        assert_eq!(foreign(&mut s), StateAction::Foreign { publisher: 0x66, plant: PLANT, first: false });
        assert_eq!(s.phase(), Phase::Starting { iteration: 0 }, "a foreign state begins nothing");
        // While holding, an idle state from a new publisher may be the restarted plant.
        assert!(s.no_state(), "the hold starts");
        assert!(!s.no_state(), "and is reported once");
        let back = s.state(&state(1, 0, 0, true), 0x77, 0);
        assert!(back.resumed);
    }

    #[test]
    fn a_plant_that_restarts_mid_flight_gets_the_iteration_flown_again() {
        let mut s = Sequencer::new(&scenario(3), false);
        let mut plant = Plant { seq: 0 };
        let r = s.reset_due(COMMANDER).unwrap();
        plant.reset(&mut s, r);
        plant.fly(&mut s, 0);
        let r = s.reset_due(COMMANDER).unwrap();
        plant.reset(&mut s, r);
        s.state(&state(plant.seq + 1, 1, 0, false), PLANT, 0);
        assert_eq!(s.phase(), Phase::Flying { iteration: 1 });
        // The restarted plant's sequence starts over, idle.
        let restarted = s.state(&state(1, 0, 0, true), PLANT, 0);
        assert_eq!(restarted.action, StateAction::PlantRestarted { iteration: 1 });
        let again = s.reset_due(COMMANDER).expect("asked again");
        assert_eq!((again.next_iteration, again.end_of_run), (1, 0));
    }

    #[test]
    fn an_iteration_not_learned_from_is_flown_again_up_to_the_runs_length() {
        let mut s = Sequencer::new(&scenario(2), false);
        let mut plant = Plant { seq: 0 };
        let mut flown = Vec::new();
        for _ in 0..10 {
            let Some(request) = s.reset_due(COMMANDER) else { break };
            if request.end_of_run != 0 {
                break;
            }
            plant.reset(&mut s, request);
            let iteration = request.next_iteration;
            // Every flight of iteration 0 is flawed: the plant flies its failsafe in each.
            let mut report = None;
            for sample in 0.. {
                plant.seq += 1;
                let mut st = state(plant.seq, iteration, sample, false);
                if iteration == 0 {
                    st.flags = state_flags::FAILSAFE;
                }
                if let StateAction::Answer { finished: Some(r), .. } = s.state(&st, PLANT, 0).action {
                    report = Some(r);
                    break;
                }
            }
            let report = report.unwrap();
            flown.push((report.iteration, report.not_learned != 0, report.end_of_run));
        }
        // Flown again twice (the run's length), then on: iteration 1 ends the run.
        assert_eq!(flown, [(0, true, 0), (0, true, 0), (0, true, 0), (1, false, 1)]);
    }

    #[test]
    fn a_silent_plant_is_not_asked_to_reset_until_it_speaks() {
        let mut s = Sequencer::new(&scenario(3), false);
        assert!(s.no_state());
        assert_eq!(s.reset_due(COMMANDER), None, "not while holding");
        let back = s.state(&state(1, 0, 0, true), PLANT, 0);
        assert!(back.resumed && back.action == StateAction::Leftover);
        assert!(s.reset_due(COMMANDER).is_some());
    }

    #[test]
    fn await_gains_flies_from_the_accepted_iteration_for_the_runs_length() {
        let mut s = Sequencer::new(&scenario(2), true);
        assert_eq!(s.phase(), Phase::AwaitingGains);
        assert_eq!(s.reset_due(COMMANDER), None, "nothing flies before gains");
        let bad = GainsRequest { kp: f64::NAN, kd: 0.0, ..GainsRequest::default() };
        let (response, verdict) = s.gains_request(&bad);
        assert_eq!((response.accepted, response.refusal), (0, refusal::NOT_FINITE));
        assert!(verdict.is_err());
        assert_eq!(s.phase(), Phase::AwaitingGains, "a refused request starts nothing");
        let good = GainsRequest { kp: 0.8, kd: 0.1, ..GainsRequest::default() };
        let (response, _) = s.gains_request(&good);
        assert_eq!((response.accepted, response.applies_from_iteration), (1, 0));
        assert_eq!(s.phase(), Phase::Starting { iteration: 0 });
        assert_eq!(s.saved().last_iteration, Some(1), "two iterations from the accepted one");
    }

    /// An evaluation's iterations ask for its noise counted from its first iteration; gains
    /// without evaluation noise (a deployment) return to the run's own.
    #[test]
    fn an_evaluation_flies_its_own_noise_wherever_it_starts() {
        let seed = scenario(3).seed;
        let mut s = Sequencer::new(&scenario(3), true);
        let mut plant = Plant { seq: 0 };
        let fly_next = |s: &mut Sequencer, plant: &mut Plant| {
            let request = s.reset_due(COMMANDER).expect("a reset is due");
            plant.reset(s, request);
            let Phase::Starting { iteration } = s.phase() else { panic!("{:?}", s.phase()) };
            plant.fly(s, iteration);
            (iteration, request.noise())
        };
        let evaluation =
            GainsRequest { kp: 0.8, kd: 0.1, reset_feedforward: 1, evaluation_noise: 1, noise_seed: 99 };
        assert_eq!(s.gains_request(&evaluation).0.applies_from_iteration, 0);
        assert_eq!(fly_next(&mut s, &mut plant), (0, NoiseKey { seed: 99, iteration: 0 }));
        let from = s.gains_request(&evaluation).0.applies_from_iteration;
        assert_eq!(from, 1);
        assert_eq!(
            fly_next(&mut s, &mut plant),
            (1, NoiseKey { seed: 99, iteration: 0 }),
            "counted from its start"
        );
        for k in 1..5 {
            let flown = fly_next(&mut s, &mut plant);
            assert_eq!(flown, (1 + k, NoiseKey { seed: 99, iteration: k }), "flying on until the next gains");
        }
        // Gains that come after the next iteration's reset was asked for, before it began: the
        // reset is asked for again, with their noise, and the first request's answer, when it
        // comes, is not taken for the second's.
        let asked = s.reset_due(COMMANDER).expect("the next reset is due");
        assert_eq!(asked.noise(), NoiseKey { seed: 99, iteration: 5 });
        assert_eq!(s.reset_due(COMMANDER), None, "asked once");
        let deploy = GainsRequest { kp: 0.8, kd: 0.1, reset_feedforward: 1, ..GainsRequest::default() };
        s.gains_request(&deploy).1.expect("accepted");
        assert_eq!(s.reset_answered(&answer(plant.seq + 1)), Ok(ResetAnswered::Superseded));
        assert_eq!(s.saved().last_iteration, Some(8), "deployed gains fly the run's 3 iterations");
        assert_eq!(
            fly_next(&mut s, &mut plant),
            (6, NoiseKey { seed, iteration: 6 }),
            "the run's own noise again"
        );

        // An evaluation that comes mid-flight starts at once: the iteration in flight is
        // abandoned, never reported.
        let request = s.reset_due(COMMANDER).expect("iteration 7's reset");
        plant.reset(&mut s, request);
        for sample in 0..2 {
            plant.seq += 1;
            let outcome = s.state(&state(plant.seq, 7, sample, false), PLANT, 0);
            assert!(matches!(outcome.action, StateAction::Answer { finished: None, .. }));
        }
        assert_eq!(s.phase(), Phase::Flying { iteration: 7 });
        assert_eq!(s.gains_request(&evaluation).0.applies_from_iteration, 8);
        assert_eq!(s.phase(), Phase::Starting { iteration: 8 });
        assert_eq!(fly_next(&mut s, &mut plant), (8, NoiseKey { seed: 99, iteration: 0 }));
    }

    #[test]
    fn a_resumed_run_starts_where_the_file_says_and_knows_when_it_is_done() {
        let fresh = Sequencer::new(&scenario(4), false);
        let mut saved = fresh.saved();
        saved.state.next_iteration = 2;
        let mut s = Sequencer::new(&scenario(4), false);
        s.resume(saved.clone()).unwrap();
        assert_eq!(s.phase(), Phase::Starting { iteration: 2 });
        assert_eq!(s.already_complete(), None);
        saved.state.next_iteration = 4;
        let mut done = Sequencer::new(&scenario(4), false);
        done.resume(saved).unwrap();
        assert_eq!(done.already_complete(), Some(3));
    }
}
