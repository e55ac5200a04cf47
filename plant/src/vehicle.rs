//! What the plant process flies: the [`Vehicle`] behind the contract's services. The process
//! (`plant::process`) owns the clock, the commands, the reset handshake and the failsafe's
//! timing; a vehicle only says what it measures and does what it is told for one period. The
//! simulator is one ([`SimVehicle`]); a bridge to a real vehicle is another
//! (`rlilc-mavlink`'s), so both keep the same contract by construction.

use crate::failsafe;
use crate::sim::Simulator;
use rlilc_contract::config::{Pid, Scenario};
use rlilc_contract::random::NoiseKey;
use rlilc_contract::wire::{Command, State};

/// What flies one period.
#[derive(Debug, Clone, Copy)]
pub enum Control<'a> {
    /// The newest valid command (zero-order hold).
    Command(&'a Command),
    /// The vehicle's own failsafe: level, hover thrust (commands stale or none yet).
    Failsafe,
}

/// A vehicle the plant process flies.
pub trait Vehicle {
    /// Writes what the vehicle measures now into `state`: iteration, sample, `time_s`, positions,
    /// velocities, attitude and rates, rotor forces, saturation count, and the flags
    /// `GROUND_TRUTH`, `SATURATED` and `COMMAND_REJECTED`. The process fills in the rest.
    fn observe(&mut self, state: &mut State);
    /// Screens a command: false (counted, flagged in the next state) for one the vehicle must
    /// never be given.
    fn admit(&mut self, command: &Command) -> bool;
    /// Counts a command the process refused for its stamps, as [`Self::admit`] counts its own.
    fn refuse(&mut self);
    /// A command just admitted and held, before the tick that flies it. A vehicle on its own
    /// clock (a bridge) sends it on now, a period sooner than the tick would; the simulator
    /// applies it at the tick.
    fn forward(&mut self, _command: &Command) {}
    /// What the failsafe does, for the log (the simulator: level attitude at hover thrust).
    fn failsafe_action(&self) -> &'static str {
        "holding level attitude and hover thrust"
    }
    /// Flies one period under `control` and advances the sample index.
    fn step(&mut self, control: Control<'_>);
    /// Starts a reset to `iteration`'s initial state; true when the vehicle is there at once (a
    /// simulator), false when it has to fly back first ([`Self::continue_reset`]). A simulated
    /// vehicle draws the noise of `noise` in the iteration; a real one has its own.
    fn begin_reset(&mut self, iteration: u32, noise: NoiseKey) -> bool;
    /// One period of a reset in progress; true once the vehicle has settled at the start.
    fn continue_reset(&mut self) -> bool {
        true
    }
    /// One period without a flight (before the first reset, after the end of the run).
    fn idle(&mut self) {}
    /// The run is over: what the vehicle does from now on (a simulator: nothing; a real
    /// vehicle: hold its position).
    fn end_run(&mut self) {}
    /// A vehicle that can no longer be flown (a lost link) ends the plant with this error.
    fn health(&mut self) -> anyhow::Result<()> {
        Ok(())
    }
    /// Iteration being flown.
    fn iteration(&self) -> u32;
    /// Sample index within it.
    fn sample(&self) -> u32;
    /// Commands refused so far (inputs and stamps).
    fn rejected_count(&self) -> u64;
    /// Rotor-force clip events so far.
    fn saturation_count(&self) -> u64;
}

/// A vehicle lent to the process: the caller keeps it (to land it, say) when the process ends.
impl<V: Vehicle + ?Sized> Vehicle for &mut V {
    fn observe(&mut self, state: &mut State) {
        (**self).observe(state)
    }
    fn admit(&mut self, command: &Command) -> bool {
        (**self).admit(command)
    }
    fn refuse(&mut self) {
        (**self).refuse()
    }
    fn forward(&mut self, command: &Command) {
        (**self).forward(command)
    }
    fn failsafe_action(&self) -> &'static str {
        (**self).failsafe_action()
    }
    fn step(&mut self, control: Control<'_>) {
        (**self).step(control)
    }
    fn begin_reset(&mut self, iteration: u32, noise: NoiseKey) -> bool {
        (**self).begin_reset(iteration, noise)
    }
    fn continue_reset(&mut self) -> bool {
        (**self).continue_reset()
    }
    fn idle(&mut self) {
        (**self).idle()
    }
    fn end_run(&mut self) {
        (**self).end_run()
    }
    fn health(&mut self) -> anyhow::Result<()> {
        (**self).health()
    }
    fn iteration(&self) -> u32 {
        (**self).iteration()
    }
    fn sample(&self) -> u32 {
        (**self).sample()
    }
    fn rejected_count(&self) -> u64 {
        (**self).rejected_count()
    }
    fn saturation_count(&self) -> u64 {
        (**self).saturation_count()
    }
}

/// The simulated quadrotor as a [`Vehicle`]: the [`Simulator`] and the failsafe of
/// [`failsafe::inputs`].
#[derive(Debug, Clone)]
pub struct SimVehicle {
    sim: Simulator,
    gains: Pid,
    /// Tests of the contract check only: thrust acts the wrong way.
    flip_thrust: bool,
}

impl SimVehicle {
    /// The scenario's vehicle at the start of its trajectory; `flip_thrust` breaks it on purpose.
    pub fn new(scenario: &Scenario, flip_thrust: bool) -> Self {
        Self { sim: Simulator::new(scenario), gains: scenario.pid.clone(), flip_thrust }
    }
}

impl Vehicle for SimVehicle {
    fn observe(&mut self, state: &mut State) {
        self.sim.observe(state);
    }

    fn admit(&mut self, command: &Command) -> bool {
        self.sim.admit(&command.inputs)
    }

    fn refuse(&mut self) {
        self.sim.refuse();
    }

    fn step(&mut self, control: Control<'_>) {
        let mut inputs = match control {
            Control::Command(c) => c.inputs,
            Control::Failsafe => failsafe::inputs(self.sim.params(), &self.gains, self.sim.body()),
        };
        if self.flip_thrust {
            let hover = self.sim.params().mass_kg * self.sim.params().gravity_m_s2;
            inputs[0] = 2.0 * hover - inputs[0];
        }
        self.sim.step(&inputs);
    }

    fn begin_reset(&mut self, iteration: u32, noise: NoiseKey) -> bool {
        self.sim.reset_with_noise(iteration, noise);
        true
    }

    fn iteration(&self) -> u32 {
        self.sim.iteration()
    }

    fn sample(&self) -> u32 {
        self.sim.sample()
    }

    fn rejected_count(&self) -> u64 {
        self.sim.rejected_count()
    }

    fn saturation_count(&self) -> u64 {
        self.sim.saturation_count()
    }
}
