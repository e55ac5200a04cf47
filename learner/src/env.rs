//! Environments evaluate gain pairs: fly an ILC run of `Iter` iterations from zero feedforward
//! with the gains and report E_k and tau_k per iteration. The twin does it in-process, many at
//! once across cores; the live environment (`crate::live`) asks the running controller.

use rlilc_contract::config::{IlcMode, Scenario};
use rlilc_contract::metrics::MetricDetail;
use rlilc_contract::wire::Method;
use rlilc_twin::{Certificate, Twin};

/// One evaluated gain pair.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Evaluation {
    /// K_P.
    pub kp: f64,
    /// K_D.
    pub kd: f64,
    /// Total error E_k of each iteration [m s].
    pub errors: Vec<f64>,
    /// Settling time tau_k of each iteration [s].
    pub settling: Vec<f64>,
    /// The divergence guard tripped.
    pub diverged: bool,
    /// Where a live evaluation flew (None in the twin). Its k-th iteration drew the noise of
    /// (seed, k) wherever it flew, as the twin's does, so this only says where to find it in
    /// the recording.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flown: Option<Flown>,
}

/// The vehicle and iterations of the run that flew a live evaluation.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Flown {
    /// The vehicle's id.
    pub vehicle: String,
    /// The run's iteration the evaluation's first iteration was.
    pub from_iteration: u32,
}

/// Something that can evaluate gain pairs.
pub trait Environment {
    /// Evaluates every pair; results in the same order. Implementations may run them in parallel.
    fn evaluate(&mut self, gains: &[(f64, f64)]) -> anyhow::Result<Vec<Evaluation>>;

    /// Short name for logs ("twin", "live").
    fn name(&self) -> &'static str;
}

/// The in-process twin: plant model and controller linked, one ILC run per pair, pairs spread
/// over `threads` threads.
#[derive(Debug, Clone)]
pub struct TwinEnv {
    scenario: Scenario,
    threads: usize,
}

impl TwinEnv {
    /// Evaluations of `scenario` (its method is forced to ILC, its iteration count to
    /// `rl.iterations_per_evaluation`) on `threads` threads.
    pub fn new(scenario: &Scenario, threads: usize) -> Self {
        let mut scenario = scenario.clone();
        scenario.run.method = Method::Ilc;
        scenario.run.iterations = scenario.rl.iterations_per_evaluation;
        Self { scenario, threads: threads.max(1) }
    }

    /// Evaluates one pair on this thread.
    pub fn evaluate_one(&self, kp: f64, kd: f64) -> Evaluation {
        let mut scenario = self.scenario.clone();
        scenario.ilc.kp = kp;
        scenario.ilc.kd = kd;
        let mut twin = Twin::new(&scenario, MetricDetail::Basic);
        let mut errors = Vec::with_capacity(scenario.run.iterations as usize);
        let mut settling = Vec::with_capacity(errors.capacity());
        let mut diverged = false;
        // Gains the certificate proves divergent are never flown with a learned input: the
        // feedback-only first iteration, then the divergence penalty. (The closed form is cheap
        // for the norm-optimal law; the PD laws' lifted SVD is shown by `rlilc compare` instead.)
        // A scenario that declares the plants it must hold for (`[uncertainty]`) refuses gains not
        // proven monotone on the worst of them (and on `[plant]`): converging in the end is not
        // enough there.
        let refused = scenario.ilc.mode == IlcMode::NormOptimal
            && if scenario.uncertainty.is_none() {
                Certificate::of(&scenario).diverges()
            } else {
                !Certificate::worst_case(&scenario).worst.monotone()
            };
        let iterations = if refused { 1 } else { scenario.run.iterations };
        for _ in 0..iterations {
            let it = twin.fly_iteration();
            errors.push(it.metrics.total_error);
            settling.push(it.metrics.settling_time);
            if it.report.diverged != 0 {
                // The guard dropped the feedforward: the run is over as an evaluation of these gains.
                diverged = true;
                break;
            }
        }
        Evaluation { kp, kd, errors, settling, diverged: diverged || refused, flown: None }
    }
}

impl Environment for TwinEnv {
    fn evaluate(&mut self, gains: &[(f64, f64)]) -> anyhow::Result<Vec<Evaluation>> {
        if gains.len() <= 1 || self.threads == 1 {
            return Ok(gains.iter().map(|&(kp, kd)| self.evaluate_one(kp, kd)).collect());
        }
        let mut out: Vec<Option<Evaluation>> = vec![None; gains.len()];
        let chunk = gains.len().div_ceil(self.threads);
        std::thread::scope(|scope| {
            for (slots, pairs) in out.chunks_mut(chunk).zip(gains.chunks(chunk)) {
                let env = &*self;
                scope.spawn(move || {
                    for (slot, &(kp, kd)) in slots.iter_mut().zip(pairs) {
                        *slot = Some(env.evaluate_one(kp, kd));
                    }
                });
            }
        });
        Ok(out.into_iter().map(|e| e.expect("every slot filled")).collect())
    }

    fn name(&self) -> &'static str {
        "twin"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn short() -> Scenario {
        let mut s = Scenario::default();
        s.trajectory.duration_s = 5.0;
        s.rl.iterations_per_evaluation = 3;
        s
    }

    #[test]
    fn parallel_equals_sequential() {
        let pairs = [(1.0, 0.0), (0.6, 0.9), (0.2, 0.1), (1.5, 0.3), (0.0, 0.0)];
        let seq = TwinEnv::new(&short(), 1).evaluate(&pairs).unwrap();
        let par = TwinEnv::new(&short(), 3).evaluate(&pairs).unwrap();
        assert_eq!(seq, par);
        assert_eq!(seq[0].errors.len(), 3);
        // Zero gains learn nothing: every iteration is the feedback-only one, but with its own noise.
        assert!(seq[4].errors.iter().all(|e| (e / seq[4].errors[0] - 1.0).abs() < 0.05));
    }

    #[test]
    fn norm_optimal_gains_the_certificate_refuses_are_not_flown() {
        let mut s = short();
        s.ilc.mode = IlcMode::NormOptimal;
        let e = TwinEnv::new(&s, 1).evaluate_one(3.0, 0.0);
        assert!(e.diverged && e.errors.len() == 1, "{e:?}");
        let e = TwinEnv::new(&s, 1).evaluate_one(1.0, 0.0);
        assert!(!e.diverged && e.errors.len() == 3, "{e:?}");
    }

    #[test]
    fn a_diverging_pair_is_flagged() {
        let mut s = short();
        s.trajectory.duration_s = 60.0;
        s.rl.iterations_per_evaluation = 6;
        s.ilc.mode = IlcMode::Faithful;
        let e = TwinEnv::new(&s, 1).evaluate_one(0.6, 0.9);
        assert!(e.diverged, "{e:?}");
    }
}
