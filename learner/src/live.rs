//! The live environment: evaluations flown by the running controller and plant (the simulator,
//! or a real vehicle behind a bridge), over iceoryx2.
//!
//! For each gain pair it asks the controller to apply the gains with the feedforward cleared,
//! learns from the answer from which iteration they apply, and reads that many iteration
//! reports. The twin started at the same iteration gives the same numbers (a system test pins it).

use crate::env::{Environment, Evaluation};
use anyhow::{Context, Result, bail};
use rlilc_contract::config::{Clock, Scenario};
use rlilc_contract::services::{self, Depth, Endpoint, IpcContext, Services};
use rlilc_contract::signals;
use rlilc_contract::wire::{GainsRequest, GainsResponse, IterationReport, refusal};
use std::time::{Duration, Instant};

type GainsClient = services::Client<GainsRequest, GainsResponse>;
type ReportSub = services::Subscriber<IterationReport>;

/// Evaluations through the running pipeline.
#[derive(Debug)]
pub struct LiveEnv {
    // The node must outlive the ports.
    _node: services::IpcNode,
    client: GainsClient,
    reports: ReportSub,
    iterations: u32,
    per_iteration: Duration,
}

/// How often to look for answers while waiting.
const POLL: Duration = Duration::from_millis(1);

impl LiveEnv {
    /// Connects to the pipeline of `endpoint`.
    pub fn connect(endpoint: &Endpoint, scenario: &Scenario) -> Result<Self> {
        let node = endpoint.node("learner-live")?;
        let services = Services::open(&node, endpoint)?;
        let client = services.gains.client()?;
        let reports = services.iteration_report.subscriber(Depth::Every)?;
        let per_iteration = match scenario.timing.clock {
            Clock::Realtime => Duration::from_secs_f64(scenario.trajectory.duration_s * 1.5 + 5.0),
            Clock::Lockstep => Duration::from_secs(30),
        };
        Ok(Self {
            _node: node,
            client,
            reports,
            iterations: scenario.rl.iterations_per_evaluation,
            per_iteration,
        })
    }

    /// Asks the controller to fly (kp, kd) from zero feedforward; returns the iteration from which
    /// they apply.
    pub fn request(&self, kp: f64, kd: f64) -> Result<u32> {
        let response =
            request_gains(&self.client, GainsRequest { kp, kd, reset_feedforward: 1, reserved: 0 })?;
        Ok(response.applies_from_iteration)
    }
}

/// Sends a gains request and waits for the answer; a refusal is an error naming the reason.
pub fn request_gains(client: &GainsClient, request: GainsRequest) -> Result<GainsResponse> {
    let pending = client
        .loan_uninit()
        .ipc(|| "loan gains request".into())?
        .write_payload(request)
        .send()
        .ipc(|| "send gains request".into())?;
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

/// Deploys gains to the running controller (feedforward cleared, so it learns afresh with them).
pub fn deploy(endpoint: &Endpoint, kp: f64, kd: f64) -> Result<GainsResponse> {
    let node = endpoint.node("learner-deploy")?;
    let services = Services::open(&node, endpoint)?;
    let client = services.gains.client()?;
    request_gains(&client, GainsRequest { kp, kd, reset_feedforward: 1, reserved: 0 })
        .context("deploy learned gains")
}

impl Environment for LiveEnv {
    fn evaluate(&mut self, gains: &[(f64, f64)]) -> Result<Vec<Evaluation>> {
        let mut out = Vec::with_capacity(gains.len());
        for &(kp, kd) in gains {
            let first = self.request(kp, kd)?;
            let (mut errors, mut settling, mut diverged) = (Vec::new(), Vec::new(), false);
            let mut deadline = Instant::now() + self.per_iteration;
            while errors.len() < self.iterations as usize && !diverged {
                match self.reports.receive().ipc(|| "receive iteration report".into())? {
                    Some(r) if r.iteration >= first && r.iteration < first + self.iterations => {
                        errors.push(r.total_error_m_s);
                        settling.push(r.settling_time_s);
                        diverged = r.diverged != 0;
                        deadline = Instant::now() + self.per_iteration;
                    }
                    Some(_) => {} // from before these gains applied
                    None => {
                        if Instant::now() > deadline {
                            bail!(
                                "no iteration report within {:?} while evaluating ({kp}, {kd})",
                                self.per_iteration
                            );
                        }
                        if signals::stop_requested() {
                            bail!("interrupted");
                        }
                        std::thread::sleep(POLL);
                    }
                }
            }
            out.push(Evaluation { kp, kd, errors, settling, diverged, first_iteration: first });
        }
        Ok(out)
    }

    fn name(&self) -> &'static str {
        "live"
    }
}
