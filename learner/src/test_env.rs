//! Environments for the tuners' unit tests.

use crate::env::{Environment, Evaluation};

/// A cheap synthetic environment with a known optimum at (1.0, 0.2): the errors shrink the
/// faster the closer the gains are to it, and gains above K_P = 1.8 diverge.
pub struct Bowl {
    /// Pairs evaluated.
    pub calls: usize,
}

impl Environment for Bowl {
    fn evaluate(&mut self, gains: &[(f64, f64)]) -> anyhow::Result<Vec<Evaluation>> {
        self.calls += gains.len();
        Ok(gains
            .iter()
            .map(|&(kp, kd)| {
                let rate = 0.2 + ((kp - 1.0).powi(2) + (kd - 0.2).powi(2)).min(0.75);
                let errors: Vec<f64> = (0..5).map(|k| 10.0 * rate.powi(k)).collect();
                Evaluation { kp, kd, settling: vec![60.0; 5], diverged: kp > 1.8, errors, flown: None }
            })
            .collect())
    }
    fn name(&self) -> &'static str {
        "bowl"
    }
}
