//! The driver of `rlilc plant-check`: plays the controller against a plant over the contract's
//! services and records everything it sees into a [`Trace`] for [`super::judge`].
//!
//! The script, one iteration per test so each starts from the reset state:
//!
//! | iteration | segments (answers) |
//! |---|---|
//! | before the first reset | `Idle`: 50 states, unanswered |
//! | 0 | `Hover` 10, `Thrust` 30 (U1 = 1.2 m g) |
//! | 1, 2, 3 | `Hover` 10, then `Roll` / `Pitch` / `Yaw` 30 (a step in U2 / U3 / U4) |
//! | 4 | `Hover` 10, `Kick` 10 (a roll step), `Silent` (no answers) until 50 failsafe states, `Recovery` 20 |
//! | 5 | `Hover` 10, `ForeignReset` (a second client asks for a reset naming the second publisher as commander, without the commander key; hover answers until its answer), `Foreign` 20 (that second publisher sends U1 = 2 m g with bogus stamps before each answer), `NotFinite` (NaN/inf answers) until 5 failsafe states, `Recovery` 20 |
//! | end of run | `Ended`: 20 states, unanswered |

use super::judge::{ForeignReset, PortLine, Probe, ResetRecord, Seen, Segment, Trace};
use rlilc_contract::clock::now_ns;
use rlilc_contract::commander::CommanderKey;
use rlilc_contract::config::{Clock, Scenario};
use rlilc_contract::random::NoiseKey;
use rlilc_contract::services::{self, Depth, IpcContext, IpcError, Services};
use rlilc_contract::signals;
use rlilc_contract::wait::Waiter;
use rlilc_contract::wire::*;
use std::time::{Duration, Instant};

type Client = services::Client<ResetRequest, ResetResponse>;

/// Why the script stopped early.
type Abort = String;

/// The ports of a controller, and the script's bookkeeping.
pub struct Driver<'a> {
    scenario: &'a Scenario,
    probe: Probe,
    state_sub: services::Subscriber<State>,
    stats_sub: services::Subscriber<LoopStats>,
    command_pub: services::Publisher<Command>,
    /// A second command publisher: the foreign sender the plant must ignore.
    foreign_pub: services::Publisher<Command>,
    reset_client: Client,
    /// A second client: the stranger whose reset request the plant must refuse.
    stranger_client: Client,
    /// The commander key the check gave the plant it started (none for a running plant).
    key: Option<CommanderKey>,
    wake_plant: services::WakeNotifier,
    waiter: Waiter,
    /// What was seen so far.
    pub trace: Trace,
    command_seq: u64,
    /// The newest state received and not yet answered or passed over (index into the trace).
    current: Option<usize>,
    /// Longest wait for one state.
    state_timeout: Duration,
    /// Longest wait for a reset's answer.
    reset_timeout: Duration,
    /// Says why the plant is gone, if the check started it and it died.
    plant_gone: &'a mut dyn FnMut() -> Option<String>,
}

/// Failsafe states the script watches after the onset (enough to see the vehicle levelled).
const FAILSAFE_WATCH: usize = 50;

impl<'a> Driver<'a> {
    /// Counts the plant's ports (before adding its own, so the census is the plant's), then
    /// creates the controller's ports; its resets carry `key`. `Err` when another controller
    /// already commands the plant.
    pub fn new(
        services: &Services,
        scenario: &'a Scenario,
        key: Option<CommanderKey>,
        probe: Probe,
        reset_timeout: Duration,
        plant_gone: &'a mut dyn FnMut() -> Option<String>,
    ) -> Result<Self, Abort> {
        let mut trace = Trace { ports: census(services, scenario), ..Trace::default() };
        let commanders = services.command.publishers();
        if commanders > 0 {
            return Err(format!(
                "{commanders} other process(es) already publish commands to this plant (a controller?); \
                 stop them first: the check plays the controller"
            ));
        }
        let ipc = |e: IpcError| e.to_string();
        let timing = &scenario.timing;
        let state_timeout = match timing.clock {
            Clock::Realtime => Duration::from_secs(1),
            Clock::Lockstep => Duration::from_secs_f64(timing.lockstep_timeout_s + 1.0),
        };
        let driver = Self {
            scenario,
            probe,
            state_sub: services.state.subscriber(Depth::Every).map_err(ipc)?,
            stats_sub: services.loop_stats.subscriber(Depth::Every).map_err(ipc)?,
            command_pub: services.command.publisher().map_err(ipc)?,
            foreign_pub: services.command.publisher().map_err(ipc)?,
            reset_client: services.reset.client().map_err(ipc)?,
            stranger_client: services.reset.client().map_err(ipc)?,
            key,
            wake_plant: services.wake_plant.notifier().map_err(ipc)?,
            waiter: Waiter::new(
                timing.controller_wait,
                Duration::from_micros(timing.spin_budget_us),
                timing.period(),
                services.wake_controller.listener().map_err(ipc)?,
            ),
            trace: {
                trace.states.reserve(4096);
                trace
            },
            command_seq: 0,
            current: None,
            state_timeout,
            reset_timeout,
            plant_gone,
        };
        Ok(driver)
    }

    /// Runs the whole script; `Err` names why it stopped early (the trace keeps what was seen).
    pub fn run(&mut self) -> Result<(), Abort> {
        self.observe(Segment::Idle, 50)?;
        let tests = [Segment::Thrust, Segment::Roll, Segment::Pitch, Segment::Yaw];
        for (iteration, test) in tests.into_iter().enumerate() {
            self.reset(iteration as u32, false, Segment::Hover)?;
            self.fly(Segment::Hover, 10)?;
            self.fly(test, 30)?;
        }
        self.reset(4, false, Segment::Hover)?;
        self.fly(Segment::Hover, 10)?;
        self.fly(Segment::Kick, 10)?;
        self.until_failsafe(Segment::Silent, FAILSAFE_WATCH)?;
        self.fly(Segment::Recovery, 20)?;
        self.reset(5, false, Segment::Hover)?;
        self.fly(Segment::Hover, 10)?;
        self.foreign_reset()?;
        self.fly(Segment::Foreign, 20)?;
        self.until_failsafe(Segment::NotFinite, 5)?;
        self.fly(Segment::Recovery, 20)?;
        self.reset(0, true, Segment::Ended)?;
        self.observe(Segment::Ended, 20)?;
        self.take_stats().map_err(|e| e.to_string())?;
        Ok(())
    }

    /// Takes every queued loop-statistics message.
    fn take_stats(&mut self) -> Result<(), IpcError> {
        while let Some(s) = self.stats_sub.receive().ipc(|| "receive loop stats".into())? {
            self.trace.stats.push((self.trace.states.len(), *s));
        }
        Ok(())
    }

    /// Waits up to `timeout` for states; records every one that came (the newest becomes
    /// [`Self::current`], so a slow driver answers the newest state, as a controller would).
    fn receive(&mut self, segment: Segment, timeout: Duration) -> Result<bool, Abort> {
        if signals::stop_requested() {
            return Err(format!("interrupted ({})", signals::describe()));
        }
        let Self { waiter, state_sub, .. } = self;
        let first = waiter
            .wait_for(
                timeout,
                || Ok(state_sub.receive().ipc(|| "receive state".into())?.map(|s| (*s, now_ns()))),
                |(s, _)| Some(s.published_ns),
            )
            .map_err(|e| e.to_string())?;
        let Some((state, received_ns)) = first else { return Ok(false) };
        self.record(state, received_ns, segment);
        while let Some(s) = self.state_sub.receive().map_err(|e| format!("receive state: {e:?}"))? {
            self.record(*s, now_ns(), segment);
        }
        self.take_stats().map_err(|e| e.to_string())?;
        Ok(true)
    }

    fn record(&mut self, state: State, received_ns: u64, segment: Segment) {
        self.trace.states.push(Seen { state, received_ns, segment, answer: None });
        self.current = Some(self.trace.states.len() - 1);
    }

    /// The newest unanswered state, waiting for one if there is none; `Err` when none comes.
    fn next(&mut self, segment: Segment) -> Result<usize, Abort> {
        if let Some(i) = self.current.take() {
            self.trace.states[i].segment = segment;
            return Ok(i);
        }
        if self.receive(segment, self.state_timeout)? {
            return Ok(self.current.take().expect("a state was just recorded"));
        }
        Err(self.silence_reason(segment))
    }

    fn silence_reason(&mut self, segment: Segment) -> Abort {
        match (self.plant_gone)() {
            Some(why) => format!("the plant {why} (during {segment:?})"),
            None => format!("no state for {:.1} s (during {segment:?})", self.state_timeout.as_secs_f64()),
        }
    }

    /// Answers the state at `index` with `inputs`.
    fn answer(&mut self, index: usize, inputs: [f64; 4]) -> Result<(), Abort> {
        let received_ns = self.trace.states[index].received_ns;
        let s = self.trace.states[index].state;
        self.command_seq += 1;
        let command = Command {
            seq: self.command_seq,
            state_seq: s.seq,
            state_published_ns: s.published_ns,
            received_ns,
            published_ns: now_ns(),
            iteration: s.iteration,
            sample: s.sample,
            inputs,
            method: Method::Hold as u32,
            ..Command::default()
        };
        self.command_pub.send_copy(command).map_err(|e| format!("publish command: {e:?}"))?;
        if self.scenario.timing.plant_wait.needs_notification() {
            self.wake_plant.notify().map_err(|e| format!("notify the plant: {e:?}"))?;
        }
        self.trace.states[index].answer = Some(command);
        Ok(())
    }

    /// Answers `count` states with the segment's inputs (in `Foreign`, after a foreign
    /// publisher's command that climbs at 1 g, with stamps that tell no possible story).
    fn fly(&mut self, segment: Segment, count: usize) -> Result<(), Abort> {
        let inputs = self.probe.inputs(segment).expect("a flying segment has inputs");
        for _ in 0..count {
            let i = self.next(segment)?;
            if segment == Segment::Foreign {
                let s = self.trace.states[i].state;
                let foreign = Command {
                    seq: s.seq,
                    state_seq: s.seq,
                    iteration: s.iteration,
                    sample: s.sample,
                    inputs: [2.0 * self.probe.hover_n, 0.0, 0.0, 0.0],
                    ..Command::default()
                };
                self.foreign_pub
                    .send_copy(foreign)
                    .map_err(|e| format!("publish the foreign command: {e:?}"))?;
                self.trace.foreign_sent += 1;
            }
            self.answer(i, inputs)?;
        }
        Ok(())
    }

    /// Records `count` states without answering them.
    fn observe(&mut self, segment: Segment, count: usize) -> Result<(), Abort> {
        for _ in 0..count {
            self.next(segment)?;
        }
        Ok(())
    }

    /// Silent: answers nothing; NotFinite: answers every state with a NaN or infinite input. Goes
    /// on until `after` states past the first FAILSAFE one, or gives up when no failsafe comes
    /// within far more than the contract allows (the judge then reports it).
    fn until_failsafe(&mut self, segment: Segment, after: usize) -> Result<(), Abort> {
        let limit = self.scenario.timing.stale_command_periods as usize;
        let give_up_states = limit + 100;
        let give_up_at = Instant::now()
            + match self.scenario.timing.clock {
                Clock::Lockstep => Duration::from_secs_f64(self.scenario.timing.lockstep_timeout_s + 2.0),
                Clock::Realtime => {
                    Duration::from_secs_f64((give_up_states as f64) * self.scenario.timing.dt_s + 1.0)
                }
            };
        let (mut seen, mut past_onset) = (0usize, None::<usize>);
        loop {
            let remaining = give_up_at.saturating_duration_since(Instant::now());
            if past_onset.is_some_and(|n| n >= after) || seen >= give_up_states || remaining.is_zero() {
                return Ok(());
            }
            let index = match self.current.take() {
                Some(i) => i,
                None if self.receive(segment, remaining.min(self.state_timeout))? => {
                    self.current.take().expect("a state was just recorded")
                }
                None if (self.plant_gone)().is_some() => return Err(self.silence_reason(segment)),
                // A lockstep plant says nothing until its timeout; keep waiting until giving up.
                None => continue,
            };
            self.trace.states[index].segment = segment;
            seen += 1;
            if self.trace.states[index].state.flags & state_flags::FAILSAFE != 0 {
                past_onset = Some(past_onset.map_or(0, |n| n + 1));
            }
            if segment == Segment::NotFinite {
                // NaN in U1 and infinity in U3 in turn: both must be refused.
                let inputs = if seen % 2 == 0 {
                    [self.probe.hover_n, 0.0, f64::INFINITY, 0.0]
                } else {
                    self.probe.inputs(segment).expect("NotFinite has inputs")
                };
                self.answer(index, inputs)?;
            }
        }
    }

    /// A second client asks for a reset that names the foreign publisher as the commander,
    /// without the commander key (and, to a plant without a key, after the driver's own client
    /// bound it); the driver hovers on meanwhile, until the answer comes.
    fn foreign_reset(&mut self) -> Result<(), Abort> {
        let stranger = port_id_halves(self.foreign_pub.id().value());
        let request = ResetRequest::start(0, NoiseKey::of_run(self.scenario.seed, 0), stranger);
        let sent_at = self.trace.states.len();
        let pending = self
            .stranger_client
            .send_copy(request)
            .map_err(|e| format!("send the second client's reset request: {e:?}"))?;
        if self.scenario.timing.plant_wait.needs_notification() {
            self.wake_plant.notify().map_err(|e| format!("notify the plant: {e:?}"))?;
        }
        let hover = self.probe.inputs(Segment::ForeignReset).expect("a flying segment has inputs");
        let sent = Instant::now();
        let response = loop {
            if let Some(r) = pending.receive().map_err(|e| format!("receive reset answer: {e:?}"))? {
                break Some(*r);
            }
            if sent.elapsed() > self.reset_timeout {
                break None;
            }
            let i = self.next(Segment::ForeignReset)?;
            self.answer(i, hover)?;
        };
        self.trace.foreign_reset = Some(ForeignReset { request, response, sent_at });
        Ok(())
    }

    /// Asks for a reset and waits for the answer (taking, but not answering, the states that
    /// keep coming meanwhile), then for the new iteration's first state, which becomes the next
    /// state to answer.
    fn reset(&mut self, iteration: u32, end_of_run: bool, next: Segment) -> Result<(), Abort> {
        let commander = port_id_halves(self.command_pub.id().value());
        let request = if end_of_run {
            ResetRequest::end_of_run(commander)
        } else {
            // The run's own noise, as the controller asks for it.
            ResetRequest::start(iteration, NoiseKey::of_run(self.scenario.seed, iteration), commander)
        }
        .with_key(self.key);
        let pending =
            self.reset_client.send_copy(request).map_err(|e| format!("send reset request: {e:?}"))?;
        if self.scenario.timing.plant_wait.needs_notification() {
            self.wake_plant.notify().map_err(|e| format!("notify the plant: {e:?}"))?;
        }
        self.current = None;
        let from = self.trace.states.len();
        let sent = Instant::now();
        let response = loop {
            if let Some(r) = pending.receive().map_err(|e| format!("receive reset answer: {e:?}"))? {
                break Some(*r);
            }
            if sent.elapsed() > self.reset_timeout {
                break None;
            }
            if let Some(why) = (self.plant_gone)() {
                return Err(format!("the plant {why} (waiting for a reset answer)"));
            }
            self.receive(Segment::Resetting, Duration::from_millis(1))?;
            self.current = None;
        };
        let wait_s = sent.elapsed().as_secs_f64();
        self.trace.resets.push(ResetRecord { request, response, wait_s, first_state: None });
        let Some(response) = response else {
            return Err(format!(
                "no answer to the reset request (iteration {iteration}{}) within {:.1} s",
                if end_of_run { ", end of run" } else { "" },
                self.reset_timeout.as_secs_f64()
            ));
        };
        // The first state with seq >= first_state_seq starts the new iteration.
        let deadline = Instant::now() + self.state_timeout;
        loop {
            let newer =
                self.trace.states[from..].iter().position(|s| s.state.seq >= response.first_state_seq);
            if let Some(k) = newer {
                let first = from + k;
                // States that came after it (a slow driver in realtime) belong to the new
                // iteration too; the newest is answered next, as a controller would.
                for s in &mut self.trace.states[first..] {
                    s.segment = next;
                }
                self.trace.resets.last_mut().expect("just pushed").first_state = Some(first);
                self.current = Some(self.trace.states.len() - 1);
                return Ok(());
            }
            if Instant::now() > deadline {
                return Err(self.silence_reason(next));
            }
            self.receive(Segment::Resetting, self.state_timeout)?;
            self.current = None;
        }
    }
}

/// True when every port the plant must open is there (the census would pass).
pub fn plant_ports_up(services: &Services, scenario: &Scenario) -> bool {
    census(services, scenario).iter().all(|p| p.ok)
}

/// The plant's side of every service, as the contract asks for it.
fn census(services: &Services, scenario: &Scenario) -> Vec<PortLine> {
    let timing = &scenario.timing;
    let pubsub =
        |name: &str, (type_name, size, align): (String, usize, usize), count: usize, role: &str| PortLine {
            text: format!("{name}: {type_name} ({size} B, align {align}), {count} {role}"),
            ok: count >= 1,
        };
    let mut lines = vec![
        pubsub("state", services.state.payload_layout(), services.state.publishers(), "publisher"),
        pubsub("command", services.command.payload_layout(), services.command.subscribers(), "subscriber"),
        pubsub(
            "loop_stats",
            services.loop_stats.payload_layout(),
            services.loop_stats.publishers(),
            "publisher",
        ),
    ];
    let servers = services.reset.servers();
    lines.push(PortLine { text: format!("reset: {servers} server"), ok: servers >= 1 });
    if timing.plant_wait.needs_notification() {
        let listeners = services.wake_plant.listeners();
        lines.push(PortLine { text: format!("wake_plant: {listeners} listener"), ok: listeners >= 1 });
    }
    if timing.controller_wait.needs_notification() {
        let notifiers = services.wake_controller.notifiers();
        lines.push(PortLine { text: format!("wake_controller: {notifiers} notifier"), ok: notifiers >= 1 });
    }
    lines
}
