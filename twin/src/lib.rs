//! The in-process twin: the plant's [`Simulator`] and the [`Controller`] linked directly, with
//! the wire [`State`] and [`Command`] between them exactly as the processes exchange them. For
//! the same scenario and seed it produces the same numbers, bit for bit, as a lockstep flight
//! through the processes (a system test checks it), thousands of times faster, which is what
//! training, comparison tables and sweeps run on.
//!
//! ```
//! use rlilc_contract::config::Scenario;
//! use rlilc_contract::metrics::MetricDetail;
//! let mut scenario = Scenario::default();
//! scenario.trajectory.duration_s = 5.0;
//! let reports = rlilc_twin::Twin::new(&scenario, MetricDetail::Basic).fly(3);
//! assert_eq!(reports.len(), 3);
//! ```

use rlilc_contract::config::Scenario;
use rlilc_contract::metrics::{IterationMetrics, MetricDetail};
use rlilc_contract::wire::{Command, IterationReport, State};
use rlilc_controller::Controller;
/// The convergence certificate of the controller's learning law (for the learner and the
/// comparison, which reach the controller only through the twin).
pub use rlilc_controller::certificate::Certificate;
use rlilc_plant::sim::Simulator;

/// One finished iteration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Iteration {
    /// The report the controller process would publish.
    pub report: IterationReport,
    /// The same metrics as a plain struct.
    pub metrics: IterationMetrics,
}

/// Observes every exchanged (state, command) pair, e.g. to record a trace.
pub trait Observer {
    /// Called after the controller answered `state` with `command`.
    fn sample(&mut self, state: &State, command: &Command);
}

impl Observer for () {
    fn sample(&mut self, _: &State, _: &Command) {}
}

/// Plant model and controller, linked.
#[derive(Debug, Clone)]
pub struct Twin {
    sim: Simulator,
    controller: Controller,
    horizon: usize,
    state: State,
    next_iteration: u32,
}

impl Twin {
    /// A twin of `scenario` computing `detail` metrics.
    pub fn new(scenario: &Scenario, detail: MetricDetail) -> Self {
        let controller = Controller::new(scenario, detail);
        Self {
            sim: Simulator::new(scenario),
            horizon: controller.horizon(),
            controller,
            state: State::default(),
            next_iteration: 0,
        }
    }

    /// Starts at iteration `iteration` instead of 0: the noise of iteration k is drawn for index
    /// k, so this reproduces iterations k.. of a run through the processes.
    pub fn starting_at(mut self, iteration: u32) -> Self {
        self.next_iteration = iteration;
        self
    }

    /// The controller (to set gains, read the feedforward).
    pub fn controller_mut(&mut self) -> &mut Controller {
        &mut self.controller
    }

    /// The controller.
    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    /// Flies the next iteration.
    pub fn fly_iteration(&mut self) -> Iteration {
        self.fly_iteration_observed(&mut ())
    }

    /// Flies the next iteration, showing every sample to `observer`.
    pub fn fly_iteration_observed(&mut self, observer: &mut impl Observer) -> Iteration {
        let iteration = self.next_iteration;
        self.next_iteration += 1;
        self.sim.reset(iteration);
        self.controller.begin_iteration(iteration);
        for _ in 0..=self.horizon {
            self.sim.observe(&mut self.state);
            self.state.seq += 1;
            let command = self.controller.step(&self.state, 0);
            observer.sample(&self.state, &command);
            self.sim.step(&command.inputs);
        }
        let (report, metrics) = self.controller.end_iteration();
        Iteration { report, metrics }
    }

    /// Flies `iterations` iterations and returns their reports.
    pub fn fly(&mut self, iterations: u32) -> Vec<IterationReport> {
        (0..iterations).map(|_| self.fly_iteration().report).collect()
    }
}
