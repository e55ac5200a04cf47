//! The live environment: evaluations flown by the running controllers and plants (simulators,
//! or real vehicles behind bridges), over iceoryx2.
//!
//! For each gain pair it asks a vehicle's controller to apply the gains with the feedforward
//! cleared and with the evaluation's noise, learns from the answer from which iteration they
//! apply, and reads that many iteration reports. The k-th iteration of an evaluation draws the
//! noise of (seed, k) whatever iteration of the run it is, so an evaluation is a function of the
//! gains alone: the same on any vehicle of a fleet, at any point of the run, and the twin's
//! (a system test pins both). That is what lets a fleet fly one candidate per vehicle at once
//! and still give the sequential learner's result.

use crate::env::{Environment, Evaluation, Flown};
use anyhow::{Context, Result, bail};
use rlilc_contract::config::{Clock, Scenario};
use rlilc_contract::services::{self, Depth, Endpoint, IpcContext, Services};
use rlilc_contract::signals;
use rlilc_contract::wire::{GainsRequest, GainsResponse, IterationReport, State, refusal};
use std::time::{Duration, Instant};

type GainsClient = services::Client<GainsRequest, GainsResponse>;
type ReportSub = services::Subscriber<IterationReport>;
type StateSub = services::Subscriber<State>;

/// Evaluations through the running pipeline: one vehicle, or several flying candidates at once.
#[derive(Debug)]
pub struct LiveEnv {
    vehicles: Vec<LiveVehicle>,
    iterations: u32,
    patience: Patience,
    noise_seed: u64,
}

/// How long a flight may go without a sign of progress before the evaluation fails.
#[derive(Debug, Clone, Copy)]
enum Patience {
    /// Lockstep: the plant steps only when its controller answers, so a new state is progress,
    /// however slow the plant's step (a bridge, a Python plant): this long without a state or a
    /// report means the loop stopped.
    Stepping(Duration),
    /// Realtime: states flow even when nothing flies (the failsafe holds the vehicle), so only
    /// a report is progress: a trajectory and a half, and 5 s, per iteration.
    Reporting(Duration),
}

impl Patience {
    fn limit(self) -> Duration {
        match self {
            Patience::Stepping(d) | Patience::Reporting(d) => d,
        }
    }
}

/// Lockstep: seconds without a new state or report before a live evaluation fails.
const LOCKSTEP_SILENCE: Duration = Duration::from_secs(10);

/// One vehicle's ports.
#[derive(Debug)]
struct LiveVehicle {
    id: String,
    // The node must outlive the ports.
    _node: services::IpcNode,
    client: GainsClient,
    reports: ReportSub,
    /// The plant's states, newest only: a sign the loop is stepping.
    states: StateSub,
}

/// An evaluation in flight on one vehicle.
#[derive(Debug)]
struct Flight {
    /// Its place in the batch.
    index: usize,
    /// The run's iteration it started at.
    first: u32,
    /// What its reports have said so far.
    evaluation: Evaluation,
    deadline: Instant,
}

/// How often to look for answers while waiting.
const POLL: Duration = Duration::from_millis(1);

impl LiveEnv {
    /// Connects to the pipelines of `endpoints`, which fly `scenario` (apart from their seeds):
    /// evaluations draw the noise of `scenario.seed`, whichever vehicle flies them.
    pub fn connect(endpoints: &[Endpoint], scenario: &Scenario) -> Result<Self> {
        let vehicles = endpoints
            .iter()
            .map(|endpoint| {
                let node = endpoint.node("learner-live")?;
                let services = Services::open(&node, endpoint)?;
                Ok(LiveVehicle {
                    id: endpoint.vehicle.clone(),
                    client: services.gains.client()?,
                    reports: services.iteration_report.subscriber(Depth::Every)?,
                    states: services.state.subscriber(Depth::Newest)?,
                    _node: node,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        if vehicles.is_empty() {
            bail!("live evaluations need at least one vehicle");
        }
        let patience = match scenario.timing.clock {
            Clock::Realtime => {
                Patience::Reporting(Duration::from_secs_f64(scenario.trajectory.duration_s * 1.5 + 5.0))
            }
            Clock::Lockstep => Patience::Stepping(LOCKSTEP_SILENCE),
        };
        Ok(Self {
            vehicles,
            iterations: scenario.rl.iterations_per_evaluation,
            patience,
            noise_seed: scenario.seed,
        })
    }

    /// How many evaluations fly at once (one per vehicle).
    pub fn vehicles(&self) -> usize {
        self.vehicles.len()
    }

    /// Asks vehicle `v`'s controller to fly (kp, kd) from zero feedforward with the evaluation's
    /// noise; returns the iteration from which they apply.
    fn request(&self, v: usize, kp: f64, kd: f64) -> Result<u32> {
        let request =
            GainsRequest { kp, kd, reset_feedforward: 1, evaluation_noise: 1, noise_seed: self.noise_seed };
        let response = request_gains(&self.vehicles[v].client, request)
            .with_context(|| format!("evaluate on vehicle {}", self.vehicles[v].id))?;
        Ok(response.applies_from_iteration)
    }

    /// Takes vehicle `v`'s reports; true when its flight is complete.
    fn collect(&self, v: usize, flight: &mut Flight) -> Result<bool> {
        let last = flight.first + self.iterations;
        while let Some(r) = self.vehicles[v].reports.receive().ipc(|| "receive iteration report".into())? {
            // Reports from before these gains applied are not the evaluation's.
            // Not learned from (a flawed flight) is no evaluation either: it is flown again.
            if r.iteration >= flight.first && r.iteration < last && r.not_learned == 0 {
                let e = &mut flight.evaluation;
                e.errors.push(r.total_error_m_s);
                e.settling.push(r.settling_time_s);
                e.diverged = r.diverged != 0;
                flight.deadline = Instant::now() + self.patience.limit();
                if e.diverged || e.errors.len() == self.iterations as usize {
                    return Ok(true);
                }
            }
        }
        let mut stepped = false;
        while self.vehicles[v].states.receive().ipc(|| "receive state".into())?.is_some() {
            stepped = true;
        }
        if stepped && matches!(self.patience, Patience::Stepping(_)) {
            flight.deadline = Instant::now() + self.patience.limit();
        }
        if Instant::now() > flight.deadline {
            let what = match self.patience {
                Patience::Stepping(_) => "no state and no iteration report",
                Patience::Reporting(_) => "no iteration report",
            };
            bail!(
                "{what} from vehicle {} within {:?} while evaluating ({}, {})",
                self.vehicles[v].id,
                self.patience.limit(),
                flight.evaluation.kp,
                flight.evaluation.kd
            );
        }
        Ok(false)
    }
}

/// Sends a gains request and waits for the answer; a refusal is an error naming the reason.
pub fn request_gains(client: &GainsClient, request: GainsRequest) -> Result<GainsResponse> {
    let pending = client.send_copy(request).ipc(|| "send gains request".into())?;
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        if let Some(response) = pending.receive().ipc(|| "receive gains response".into())? {
            if response.accepted == 0 {
                bail!(
                    "the controller refused gains ({}, {}): {}; it keeps flying ({}, {})",
                    request.kp,
                    request.kd,
                    refusal::describe(response.refusal),
                    response.kp,
                    response.kd
                );
            }
            return Ok(*response);
        }
        if Instant::now() > deadline {
            bail!("no answer from the controller within 20 s (is it running, in this domain?)");
        }
        if signals::stop_requested() {
            bail!("interrupted");
        }
        std::thread::sleep(POLL);
    }
}

/// Deploys gains to the running controller (feedforward cleared, so it learns afresh with them;
/// the run's own noise from then on).
pub fn deploy(endpoint: &Endpoint, kp: f64, kd: f64) -> Result<GainsResponse> {
    let node = endpoint.node("learner-deploy")?;
    let services = Services::open(&node, endpoint)?;
    let client = services.gains.client()?;
    request_gains(&client, GainsRequest { kp, kd, reset_feedforward: 1, ..GainsRequest::default() })
        .context("deploy learned gains")
}

impl Environment for LiveEnv {
    /// Every vehicle takes the next pair as soon as it is free; results in the pairs' order.
    fn evaluate(&mut self, gains: &[(f64, f64)]) -> Result<Vec<Evaluation>> {
        let mut out: Vec<Option<Evaluation>> = vec![None; gains.len()];
        let mut flights: Vec<Option<Flight>> = (0..self.vehicles.len()).map(|_| None).collect();
        let mut next = 0;
        loop {
            for (v, slot) in flights.iter_mut().enumerate() {
                if slot.is_none() && next < gains.len() {
                    let (kp, kd) = gains[next];
                    let first = self.request(v, kp, kd)?;
                    let evaluation = Evaluation {
                        kp,
                        kd,
                        errors: Vec::with_capacity(self.iterations as usize),
                        settling: Vec::with_capacity(self.iterations as usize),
                        diverged: false,
                        flown: Some(Flown { vehicle: self.vehicles[v].id.clone(), from_iteration: first }),
                    };
                    *slot = Some(Flight {
                        index: next,
                        first,
                        evaluation,
                        deadline: Instant::now() + self.patience.limit(),
                    });
                    next += 1;
                }
            }
            if flights.iter().all(Option::is_none) {
                break;
            }
            let mut landed = false;
            for (v, slot) in flights.iter_mut().enumerate() {
                let Some(flight) = slot else { continue };
                if self.collect(v, flight)? {
                    let flight = slot.take().expect("in flight");
                    out[flight.index] = Some(flight.evaluation);
                    landed = true;
                }
            }
            if !landed {
                if signals::stop_requested() {
                    bail!("interrupted");
                }
                std::thread::sleep(POLL);
            }
        }
        Ok(out.into_iter().map(|e| e.expect("every pair evaluated")).collect())
    }

    fn name(&self) -> &'static str {
        "live"
    }
}
