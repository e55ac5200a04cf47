//! The controller's task logic, without transport: the reference, the control law, the
//! feedforward memory and the iteration bookkeeping. The controller process feeds it states from
//! shared memory; the in-process twin feeds it states from the simulator. Same code, same bits.

use crate::feedback::{AttitudeLoop, LoopInput, Pid, Setpoints, SlidingMode};
use crate::identify;
use crate::ilc::{Feedforward, Ilc};
use nalgebra::Vector3;
use rlilc_contract::config::Scenario;
use rlilc_contract::gains_file::{GainBounds, GainsOutside};
use rlilc_contract::metrics::{self, IterationMetrics, MetricDetail};
use rlilc_contract::trajectory::ReferenceTable;
use rlilc_contract::wire::{
    Command, IterationReport, MAX_STALE_FRACTION, Method, State, Tracking, command_flags, flight_flaws,
    refusal, state_flags,
};

/// Why the controller refused new gains.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum GainsRefused {
    /// A gain is NaN or infinite.
    #[error("a gain is NaN or infinite")]
    NotFinite,
    /// A gain lies outside the configured grid bounds.
    #[error("gains outside the configured bounds K_P in [{kp_min}, {kp_max}], K_D in [{kd_min}, {kd_max}]")]
    OutOfBounds {
        /// Lower K_P bound.
        kp_min: f64,
        /// Upper K_P bound.
        kp_max: f64,
        /// Lower K_D bound.
        kd_min: f64,
        /// Upper K_D bound.
        kd_max: f64,
    },
    /// The controller is not flying an ILC method.
    #[error("the controller is not flying an ILC method")]
    NotLearning,
}

impl From<GainsOutside> for GainsRefused {
    fn from(why: GainsOutside) -> Self {
        match why {
            GainsOutside::NotFinite => Self::NotFinite,
            GainsOutside::OutOfBounds(b) => {
                Self::OutOfBounds { kp_min: b.kp_min, kp_max: b.kp_max, kd_min: b.kd_min, kd_max: b.kd_max }
            }
        }
    }
}

impl GainsRefused {
    /// The wire code of [`refusal`].
    pub fn code(self) -> u32 {
        match self {
            Self::NotFinite => refusal::NOT_FINITE,
            Self::OutOfBounds { .. } => refusal::OUT_OF_BOUNDS,
            Self::NotLearning => refusal::NOT_LEARNING,
        }
    }
}

/// What the controller carries from one iteration to the next; saved after every iteration so a
/// restarted controller resumes its learning.
#[derive(Debug, Clone, PartialEq)]
pub struct LearningState {
    /// The next iteration to fly.
    pub next_iteration: u32,
    /// Learning gains in force.
    pub kp: f64,
    /// Learning gains in force.
    pub kd: f64,
    /// Total error of the first learning iteration (the divergence guard's yardstick), if flown.
    pub first_error: Option<f64>,
    /// The divergence guard tripped: feedback only from here on.
    pub diverged: bool,
    /// Learning updates folded into the feedforward (the iteration-varying gain counts them).
    pub updates: u32,
    /// The learned feedforward.
    pub feedforward: Feedforward,
    /// The loop delay `ilc.identify_delay` identified [periods], once it has: the law's model is
    /// rebuilt with it on a resume.
    pub identified_delay: Option<u32>,
}

/// Signals recorded during one iteration, preallocated for the whole horizon.
#[derive(Debug, Clone)]
struct Recording {
    true_error: Vec<[f64; 3]>,
    measured_error: Vec<[f64; 3]>,
    true_velocity: Vec<[f64; 3]>,
    ref_velocity: Vec<[f64; 3]>,
    inputs: Vec<[f64; 4]>,
    /// U1 cos(roll) cos(pitch): the thrust's vertical part, which delay identification reads
    /// (recorded only while the controller is to identify; empty otherwise).
    vertical_thrust_n: Vec<f64>,
    /// Highest sample index recorded so far, if any.
    last: Option<usize>,
    received: u32,
    /// What the iteration's states said that makes it unfit to learn from ([`flight_flaws`]).
    flaws: u32,
    /// States that followed a period without a valid command.
    stale_states: u32,
}

impl Recording {
    fn new(horizon: usize, identify: bool) -> Self {
        Self {
            vertical_thrust_n: if identify { vec![0.0; horizon + 1] } else { Vec::new() },
            true_error: vec![[0.0; 3]; horizon + 1],
            measured_error: vec![[0.0; 3]; horizon + 1],
            true_velocity: vec![[0.0; 3]; horizon + 1],
            ref_velocity: vec![[0.0; 3]; horizon + 1],
            inputs: vec![[0.0; 4]; horizon + 1],
            last: None,
            received: 0,
            flaws: 0,
            stale_states: 0,
        }
    }

    fn clear(&mut self) {
        self.last = None;
        self.received = 0;
        self.flaws = 0;
        self.stale_states = 0;
    }

    /// Notes what `state` says about the flight: the plant's failsafe, a stale period, a
    /// vehicle's fault, a stranger's traffic.
    fn note_flaws(&mut self, state: &State) {
        for (flag, flaw) in [
            (state_flags::FAILSAFE, flight_flaws::FAILSAFE),
            (state_flags::VEHICLE_FAULT, flight_flaws::VEHICLE_FAULT),
            (state_flags::UNTRUSTED_TRAFFIC, flight_flaws::UNTRUSTED_TRAFFIC),
        ] {
            if state.flags & flag != 0 {
                self.flaws |= flaw;
            }
        }
        if state.stale_periods > 0 {
            self.stale_states += 1;
        }
    }

    /// Copies sample `from` into every slot up to `to` (a sample lost in realtime mode is
    /// scored as if the previous one had lasted).
    fn hold(&mut self, from: usize, to: usize) {
        for n in from + 1..to {
            self.true_error[n] = self.true_error[from];
            self.measured_error[n] = self.measured_error[from];
            self.true_velocity[n] = self.true_velocity[from];
            self.ref_velocity[n] = self.ref_velocity[from];
            self.inputs[n] = self.inputs[from];
        }
        if !self.vertical_thrust_n.is_empty() {
            let held = self.vertical_thrust_n[from];
            self.vertical_thrust_n[from + 1..to].fill(held);
        }
    }
}

/// The controller.
#[derive(Debug, Clone)]
pub struct Controller {
    method: Method,
    dt_s: f64,
    horizon: usize,
    reference: ReferenceTable,
    pid: Pid,
    smc: SlidingMode,
    attitude: AttitudeLoop,
    ilc: Ilc,
    feedforward: Feedforward,
    delay: usize,
    delayed: Option<LoopInput>,
    iteration: u32,
    /// An iteration has been flown (so the next one is `iteration + 1`).
    has_flown: bool,
    /// The last iteration flown was not learned from: it is flown again.
    reflying: bool,
    flying: bool,
    complete: bool,
    recording: Recording,
    first_error: Option<f64>,
    diverged: bool,
    divergence_factor: f64,
    pending_gains: Option<(f64, f64, bool)>,
    bounds: GainBounds,
    next_seq: u64,
    detail: MetricDetail,
    /// `ilc.identify_delay`: the scenario the law is rebuilt from once the first iteration
    /// without feedforward has shown the loop's delay (taken when it has).
    identify_delay: Option<Box<Scenario>>,
    /// The delay identified [periods], once it has been.
    identified_delay: Option<usize>,
    /// The reference and the errors of the last sample [`Self::step`] answered.
    tracking: Tracking,
}

impl Controller {
    /// A controller for `scenario`, computing `detail` metrics at the end of each iteration.
    pub fn new(scenario: &Scenario, detail: MetricDetail) -> Self {
        let horizon = scenario.horizon_samples();
        let identify = scenario.run.method == Method::Ilc && scenario.ilc.identify_delay;
        Self {
            method: scenario.run.method,
            dt_s: scenario.timing.dt_s,
            horizon,
            reference: ReferenceTable::new(&scenario.trajectory, scenario.timing.dt_s, horizon),
            pid: Pid::new(scenario),
            smc: SlidingMode::new(scenario),
            attitude: AttitudeLoop::new(scenario),
            ilc: Ilc::new(scenario),
            feedforward: Feedforward::zeros(horizon),
            delay: scenario.pid.feedback_delay_samples as usize,
            delayed: None,
            iteration: 0,
            has_flown: false,
            reflying: false,
            flying: false,
            complete: false,
            recording: Recording::new(horizon, identify),
            first_error: None,
            diverged: false,
            divergence_factor: scenario.ilc.divergence_factor,
            pending_gains: None,
            bounds: GainBounds::of(&scenario.rl),
            next_seq: 0,
            detail,
            identify_delay: identify.then(|| Box::new(scenario.clone())),
            identified_delay: None,
            tracking: Tracking::default(),
        }
    }

    /// The reference and the errors of the last state [`Self::step`] answered: what the
    /// controller tracked, for the `tracking` stream.
    pub fn tracking(&self) -> &Tracking {
        &self.tracking
    }

    /// Which metrics `end_iteration` computes from now on.
    pub fn set_metric_detail(&mut self, detail: MetricDetail) {
        self.detail = detail;
    }

    /// The method flown.
    pub fn method(&self) -> Method {
        self.method
    }

    /// Index of the last sample of an iteration, N.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// The iteration being flown (or last flown).
    pub fn iteration(&self) -> u32 {
        self.iteration
    }

    /// True once the last sample of the current iteration was answered.
    pub fn iteration_complete(&self) -> bool {
        self.complete
    }

    /// The learning gains in force (K_P, K_D).
    pub fn gains(&self) -> (f64, f64) {
        self.ilc.gains()
    }

    /// True once the divergence guard tripped.
    pub fn diverged(&self) -> bool {
        self.diverged
    }

    /// The learned feedforward.
    pub fn feedforward(&self) -> &Feedforward {
        &self.feedforward
    }

    /// Starts recording iteration `iteration`: clears integrators and the delay line, applies
    /// gains requested since the last iteration.
    pub fn begin_iteration(&mut self, iteration: u32) {
        if let Some((kp, kd, reset)) = self.pending_gains.take() {
            self.ilc.set_gains(kp, kd);
            if reset {
                self.feedforward.clear();
                self.ilc.set_updates(0);
                self.first_error = None;
                self.diverged = false;
            }
        }
        self.iteration = iteration;
        self.flying = true;
        self.reflying = false;
        self.complete = false;
        self.pid.reset();
        self.smc.reset();
        self.delayed = None;
        self.recording.clear();
    }

    /// Stops the iteration in flight without learning from it or reporting it (a learner's
    /// evaluation starts at once instead of after it); the iteration after it begins next.
    pub fn abandon_iteration(&mut self) {
        if self.flying {
            self.flying = false;
            self.has_flown = true;
            self.complete = false;
        }
    }

    /// Validates new learning gains; accepted ones apply from the next iteration, which is
    /// returned.
    pub fn request_gains(&mut self, kp: f64, kd: f64, reset_feedforward: bool) -> Result<u32, GainsRefused> {
        if self.method != Method::Ilc {
            return Err(GainsRefused::NotLearning);
        }
        // The same rule as a gains file's (`LearnedGains::read_for`).
        self.bounds.check(kp, kd)?;
        self.pending_gains = Some((kp, kd, reset_feedforward));
        Ok(self.next_iteration())
    }

    /// The iteration that will begin next (accepted gains apply from it).
    pub fn next_iteration(&self) -> u32 {
        if self.flying || (self.has_flown && !self.reflying) { self.iteration + 1 } else { self.iteration }
    }

    /// Computes the command answering `state` and records the sample if it belongs to the
    /// iteration being flown. `received_ns` is when the state came off the wire (0 in-process).
    /// Allocation-free.
    pub fn step(&mut self, state: &State, received_ns: u64) -> Command {
        let n = state.sample as usize;
        let in_iteration = self.flying && state.iteration == self.iteration && n <= self.horizon;
        let r = *self.reference.at(n);
        let now = LoopInput {
            error_m: Vector3::from(r.position_m) - Vector3::from(state.measured_position_m),
            error_rate_m_s: Vector3::from(r.velocity_m_s) - Vector3::from(state.measured_velocity_m_s),
            ref_accel_m_s2: r.accel_m_s2.into(),
            tilt_cos: 0.0,
        };
        // One sample of delay on the position loop (the paper's e(t-1)); the first sample of an
        // iteration has no predecessor and uses itself.
        let mut input = if self.delay == 1 { self.delayed.unwrap_or(now) } else { now };
        self.delayed = Some(now);
        let [roll, pitch, _] = state.attitude_rad;
        input.tilt_cos = (roll.cos() * pitch.cos()).max(0.5);

        let feedback: Setpoints = match self.method {
            Method::Smc => self.smc.step(&input),
            _ => self.pid.step(&input),
        };
        let ff = if self.method == Method::Ilc && in_iteration && !self.diverged {
            self.feedforward.at(n)
        } else {
            [0.0; 3]
        };
        let thrust = feedback.thrust_n + ff[0];
        let pitch_sp = self.attitude.limit(feedback.pitch_rad + ff[1]);
        let roll_sp = self.attitude.limit(feedback.roll_rad + ff[2]);
        let [u2, u3, u4] = self.attitude.torques(
            roll_sp,
            pitch_sp,
            &state.attitude_rad.into(),
            &state.attitude_rate_rad_s.into(),
        );
        let inputs = [thrust, u2, u3, u4];

        let mut flags = 0;
        if ff != [0.0; 3] {
            flags |= command_flags::FEEDFORWARD_ACTIVE;
        }
        if self.diverged {
            flags |= command_flags::DIVERGED;
        }
        if !in_iteration {
            flags |= command_flags::PAST_HORIZON;
        }
        let seq = self.next_seq;
        self.next_seq += 1;
        self.tracking = Tracking {
            command_seq: seq,
            state_seq: state.seq,
            iteration: state.iteration,
            sample: state.sample,
            reference_position_m: r.position_m,
            reference_velocity_m_s: r.velocity_m_s,
            reference_yaw_rad: AttitudeLoop::YAW_SETPOINT_RAD,
            position_error_m: now.error_m.into(),
            velocity_error_m_s: now.error_rate_m_s.into(),
            yaw_error_rad: AttitudeLoop::YAW_SETPOINT_RAD - state.attitude_rad[2],
            true_position_error_m: std::array::from_fn(|i| r.position_m[i] - state.true_position_m[i]),
            command_flags: flags,
            reserved: 0,
        };
        if in_iteration {
            self.recording.note_flaws(state);
            self.record(n, state, &inputs);
        }
        Command {
            seq,
            state_seq: state.seq,
            state_published_ns: state.published_ns,
            received_ns,
            published_ns: 0,
            iteration: state.iteration,
            sample: state.sample,
            inputs,
            feedback: [feedback.thrust_n, feedback.pitch_rad, feedback.roll_rad],
            feedforward: ff,
            method: self.method as u32,
            flags,
        }
    }

    /// Records sample `n` of the iteration: the errors of [`Self::tracking`], just formed.
    fn record(&mut self, n: usize, state: &State, inputs: &[f64; 4]) {
        let rec = &mut self.recording;
        if rec.last.is_some_and(|last| n <= last) {
            return; // a duplicate: already scored
        }
        let tracked = &self.tracking;
        rec.true_error[n] = tracked.true_position_error_m;
        rec.measured_error[n] = tracked.position_error_m;
        rec.true_velocity[n] = state.true_velocity_m_s;
        rec.ref_velocity[n] = tracked.reference_velocity_m_s;
        rec.inputs[n] = *inputs;
        if !rec.vertical_thrust_n.is_empty() {
            let [roll, pitch, _] = state.attitude_rad;
            rec.vertical_thrust_n[n] = inputs[0] * roll.cos() * pitch.cos();
        }
        match rec.last {
            Some(last) => rec.hold(last, n),
            None if n > 0 => {
                // The first samples were lost: score them as the first one received.
                for k in 0..n {
                    rec.true_error[k] = rec.true_error[n];
                    rec.measured_error[k] = rec.measured_error[n];
                    rec.true_velocity[k] = rec.true_velocity[n];
                    rec.ref_velocity[k] = rec.ref_velocity[n];
                    rec.inputs[k] = rec.inputs[n];
                }
                if !rec.vertical_thrust_n.is_empty() {
                    let first = rec.vertical_thrust_n[n];
                    rec.vertical_thrust_n[..n].fill(first);
                }
            }
            None => {}
        }
        rec.last = Some(n);
        rec.received += 1;
        if n == self.horizon {
            self.complete = true;
        }
    }

    /// Ends the iteration being flown: scores it, runs the divergence guard, and (ILC) learns the
    /// next feedforward. Call once [`iteration_complete`](Self::iteration_complete) is true (or
    /// earlier to abandon an iteration: missing samples hold the last one received).
    pub fn end_iteration(&mut self) -> (IterationReport, IterationMetrics) {
        let rec = &mut self.recording;
        if let Some(last) = rec.last {
            rec.hold(last, self.horizon + 1);
        }
        let m = metrics::iteration_metrics(
            &rec.true_error,
            &rec.true_velocity,
            &rec.ref_velocity,
            &rec.inputs,
            self.dt_s,
            self.detail,
        );
        let feedforward_active = self.method == Method::Ilc && !self.diverged && self.feedforward.is_active();
        let (kp, kd) = if self.method == Method::Ilc { self.ilc.gains() } else { (0.0, 0.0) };
        let mut flaws = self.recording.flaws;
        if f64::from(self.recording.stale_states) > MAX_STALE_FRACTION * (self.horizon + 1) as f64 {
            flaws |= flight_flaws::STALE;
        }
        // A flawed flight teaches nothing true (and is no yardstick for the guard): the
        // feedforward stays as it was, and the iteration is flown again.
        self.reflying = flaws != 0;
        if self.method == Method::Ilc && !self.diverged && flaws == 0 {
            let first = *self.first_error.get_or_insert(m.total_error);
            if !m.total_error.is_finite() || m.total_error > self.divergence_factor * first {
                // Never fly an input that is running away: back to feedback only, and say so.
                self.diverged = true;
                self.feedforward.clear();
                self.ilc.set_updates(0);
            } else {
                if !feedforward_active && let Some(scenario) = self.identify_delay.take() {
                    self.adopt_identified_delay(*scenario);
                }
                self.ilc.update(&mut self.feedforward, &self.recording.measured_error);
            }
        }
        self.flying = false;
        self.has_flown = true;
        self.complete = false;
        let report = IterationReport {
            iteration: self.iteration,
            method: self.method as u32,
            kp,
            kd,
            total_error_m_s: m.total_error,
            axis_error_m_s: m.axis_error,
            rms_m: m.rms,
            max_error_m: m.max_error,
            settling_time_s: m.settling_time,
            time_above_fraction: m.time_above,
            lag_ls_s: m.lag,
            lag_xcorr_s: m.lag_xcorr,
            chattering: m.chattering,
            samples: self.recording.received,
            diverged: self.diverged as u32,
            feedforward_active: feedforward_active as u32,
            end_of_run: 0,
            not_learned: flaws,
            reserved: 0,
            wall_ns: 0,
        };
        (report, m)
    }

    /// The loop delay identified from the first iteration flown without feedforward
    /// (`ilc.identify_delay`) [periods]: None before, or when the data could not tell.
    pub fn identified_delay(&self) -> Option<usize> {
        self.identified_delay
    }

    /// Identifies the loop's delay from the iteration just flown (feedback alone) and, when it is
    /// not the model's, rebuilds the learning law on `scenario` with it. Between iterations, once
    /// per run: it allocates.
    fn adopt_identified_delay(&mut self, scenario: Scenario) {
        let rec = &self.recording;
        let climb: Vec<f64> = rec.true_velocity.iter().map(|v| v[2]).collect();
        let max = (rlilc_contract::config::MAX_IDENTIFIED_DELAY_S / self.dt_s).round() as usize;
        let mass = scenario.vehicle.mass_kg;
        if let Some(delay) = identify::command_delay(&rec.vertical_thrust_n, &climb, max, self.dt_s, mass) {
            self.adopt_delay(scenario, delay);
        }
    }

    /// Rebuilds the learning law on `scenario` with a loop delay of `delay` periods (unless that
    /// is the model's already), keeping the gains and the update count.
    fn adopt_delay(&mut self, mut scenario: Scenario, delay: usize) {
        self.identified_delay = Some(delay);
        let delay_s = delay as f64 * self.dt_s;
        if delay_s == scenario.vehicle.command_delay_s {
            return;
        }
        let (kp, kd) = self.ilc.gains();
        let updates = self.ilc.updates();
        scenario.vehicle.command_delay_s = delay_s;
        self.ilc = Ilc::new(&scenario);
        self.ilc.set_gains(kp, kd);
        self.ilc.set_updates(updates);
    }

    /// What must survive a restart.
    pub fn learning_state(&self) -> LearningState {
        let (kp, kd) = self.ilc.gains();
        LearningState {
            next_iteration: if self.flying { self.iteration } else { self.next_iteration() },
            kp,
            kd,
            first_error: self.first_error,
            diverged: self.diverged,
            updates: self.ilc.updates(),
            feedforward: self.feedforward.clone(),
            identified_delay: self.identified_delay.map(|d| d as u32),
        }
    }

    /// Resumes from a saved learning state; refuses one of another horizon.
    pub fn restore(&mut self, state: LearningState) -> Result<(), String> {
        if state.feedforward.horizon() != self.horizon {
            return Err(format!(
                "saved feedforward has {} samples, this scenario {}",
                state.feedforward.horizon() + 1,
                self.horizon + 1
            ));
        }
        if let Some(delay) = state.identified_delay
            && let Some(scenario) = self.identify_delay.take()
        {
            // The law's model as it was rebuilt before the crash (the gains and updates follow).
            self.adopt_delay(*scenario, delay as usize);
        }
        self.ilc.set_gains(state.kp, state.kd);
        self.ilc.set_updates(state.updates);
        self.first_error = state.first_error;
        self.diverged = state.diverged;
        self.feedforward = state.feedforward;
        self.iteration = state.next_iteration.saturating_sub(1);
        self.has_flown = state.next_iteration > 0;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gains_are_validated_and_apply_from_the_next_iteration() {
        let mut c = Controller::new(&Scenario::default(), MetricDetail::Basic);
        assert_eq!(c.request_gains(f64::NAN, 0.0, false), Err(GainsRefused::NotFinite));
        assert!(matches!(c.request_gains(2.5, 0.0, false), Err(GainsRefused::OutOfBounds { .. })));
        assert_eq!(c.gains(), (1.0, 0.0), "refused gains change nothing");
        assert_eq!(c.request_gains(0.8, 0.1, false), Ok(0), "before any flight: from iteration 0");
        c.begin_iteration(0);
        assert_eq!(c.gains(), (0.8, 0.1));
        assert_eq!(c.request_gains(0.7, 0.0, true), Ok(1), "while flying 0: from 1");
        c.end_iteration();
        assert_eq!(c.next_iteration(), 1);
        assert_eq!(c.gains(), (0.8, 0.1), "pending until the next iteration begins");
        c.begin_iteration(1);
        assert_eq!(c.gains(), (0.7, 0.0));
        assert!(!c.feedforward().is_active(), "reset_feedforward cleared the memory");
    }

    #[test]
    fn the_true_vehicle_is_not_the_controllers_to_know() {
        // The same states get the same commands and the same learned feedforward whatever
        // `[plant]` and `[air]` say: only the plant flies them.
        let mut short = Scenario::default();
        short.trajectory.duration_s = 2.0;
        let mut truth = short.clone();
        truth.plant.mass_kg = Some(2.0);
        truth.plant.command_delay_s = Some(0.05);
        truth.plant.frame_drag_n_s_m = [0.3; 3];
        truth.air.wind_m_s = [2.0, 0.0, 0.0];
        let (mut a, mut b) =
            (Controller::new(&short, MetricDetail::Basic), Controller::new(&truth, MetricDetail::Basic));
        for iteration in 0..2 {
            a.begin_iteration(iteration);
            b.begin_iteration(iteration);
            for n in 0..=short.horizon_samples() as u32 {
                let state = State {
                    seq: n as u64 + 1,
                    iteration,
                    sample: n,
                    time_s: n as f64 * 0.01,
                    measured_position_m: [0.001 * n as f64, -0.002, -120.0 + 0.01 * n as f64],
                    true_position_m: [0.001 * n as f64, -0.002, -120.0 + 0.01 * n as f64],
                    ..State::default()
                };
                assert_eq!(
                    a.step(&state, 0).inputs,
                    b.step(&state, 0).inputs,
                    "iteration {iteration}, sample {n}"
                );
            }
            assert_eq!(a.end_iteration().0, b.end_iteration().0);
        }
    }

    /// Flies iteration `iteration` of `c` on states a little off the reference, `flags` and
    /// `stale` on the states of samples 10..20.
    fn fly_flagged(c: &mut Controller, iteration: u32, flags: u32, stale: u32) -> IterationReport {
        c.begin_iteration(iteration);
        for n in 0..=c.horizon() as u32 {
            let mut state = State {
                seq: n as u64 + 1,
                iteration,
                sample: n,
                measured_position_m: [0.01, -0.02, -120.05],
                true_position_m: [0.01, -0.02, -120.05],
                ..State::default()
            };
            if (10..20).contains(&n) {
                (state.flags, state.stale_periods) = (flags, stale);
            }
            c.step(&state, 0);
        }
        c.end_iteration().0
    }

    #[test]
    fn a_flawed_flight_is_not_learned_from_and_is_flown_again() {
        let mut short = Scenario::default();
        short.trajectory.duration_s = 2.0;
        for (flags, stale, flaw) in [
            (state_flags::FAILSAFE, 0, flight_flaws::FAILSAFE),
            (state_flags::VEHICLE_FAULT, 0, flight_flaws::VEHICLE_FAULT),
            (state_flags::UNTRUSTED_TRAFFIC, 0, flight_flaws::UNTRUSTED_TRAFFIC),
            (0, 1, flight_flaws::STALE),
        ] {
            let mut c = Controller::new(&short, MetricDetail::Basic);
            let report = fly_flagged(&mut c, 0, flags, stale);
            assert_eq!(report.not_learned, flaw, "flags {flags:#x}, stale {stale}");
            assert!(!c.feedforward().is_active(), "nothing learned");
            assert_eq!(c.next_iteration(), 0, "flown again");
            assert_eq!(c.learning_state().next_iteration, 0, "a resume flies it again too");
            let again = fly_flagged(&mut c, 0, 0, 0);
            assert_eq!(again.not_learned, 0);
            assert!(c.feedforward().is_active(), "the clean flight is learned from");
            assert_eq!(c.next_iteration(), 1);
        }
        // A stale period now and then (a deadline missed) is no flaw: 1 % of 201 states is 2.
        let mut c = Controller::new(&short, MetricDetail::Basic);
        c.begin_iteration(0);
        for n in 0..=c.horizon() as u32 {
            let stale_periods = u32::from(n < 2);
            c.step(&State { seq: n as u64 + 1, sample: n, stale_periods, ..State::default() }, 0);
        }
        assert_eq!(c.end_iteration().0.not_learned, 0);
    }

    #[test]
    fn methods_without_learning_refuse_gains() {
        let mut s = Scenario::default();
        s.run.method = Method::Pid;
        let mut c = Controller::new(&s, MetricDetail::Basic);
        assert_eq!(c.request_gains(1.0, 0.0, false), Err(GainsRefused::NotLearning));
    }
}
