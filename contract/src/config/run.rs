//! `[run]`: the control law flown and for how many iterations, and the bound on a run's samples
//! (a learner's evaluation is a run too).

use super::{ConfigError, value};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// What the controller flies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Run {
    /// Control law: `pid`, `ilc` or `smc`.
    pub method: crate::wire::Method,
    /// Iterations (trials) of the trajectory to fly: 1 to [`MAX_ITERATIONS`], and at most
    /// [`MAX_RUN_SAMPLES`] samples in all (iterations x (N + 1)), which bounds the recording.
    pub iterations: u32,
}

impl Default for Run {
    fn default() -> Self {
        Self { method: crate::wire::Method::Ilc, iterations: 10 }
    }
}

/// Most iterations of one run.
pub const MAX_ITERATIONS: u32 = 1000;
/// Most samples one run (or one learner evaluation) flies, iterations x (N + 1): 1000 iterations
/// of the paper's 60 s landing. The recorder writes about 600 bytes a sample (3.6 GB here).
pub const MAX_RUN_SAMPLES: u64 = 6_001_000;

impl Run {
    /// Checks the section; each iteration flies `horizon` + 1 samples.
    pub(super) fn validate(&self, horizon: usize) -> Result<(), ConfigError> {
        if !(1..=MAX_ITERATIONS).contains(&self.iterations) {
            return Err(value(
                "run.iterations",
                format!("must lie in [1, {MAX_ITERATIONS}], got {}", self.iterations),
            ));
        }
        run_samples("run.iterations", self.iterations, horizon)?;
        if self.method == crate::wire::Method::Hold {
            return Err(value("run.method", "must be `pid`, `ilc` or `smc`".into()));
        }
        Ok(())
    }
}

/// `iterations` of `horizon + 1` samples within [`MAX_RUN_SAMPLES`].
pub(super) fn run_samples(key: &'static str, iterations: u32, horizon: usize) -> Result<(), ConfigError> {
    let samples = iterations as u64 * (horizon as u64 + 1);
    if samples <= MAX_RUN_SAMPLES {
        return Ok(());
    }
    Err(value(
        key,
        format!(
            "{iterations} iterations of {} samples (trajectory.duration_s / timing.dt_s + 1) make {samples}; \
             at most {MAX_RUN_SAMPLES} are allowed, so at most {} iterations of this trajectory",
            horizon + 1,
            MAX_RUN_SAMPLES / (horizon as u64 + 1)
        ),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::assert_refused;
    use crate::wire::Method;

    #[test]
    fn the_defaults_pass() {
        Run::default().validate(6000).unwrap();
    }

    #[test]
    fn each_bound_names_its_key() {
        let ok = Run::default();
        for (bad, horizon, key, says) in [
            (Run { iterations: 0, ..ok.clone() }, 6000, "run.iterations", "must lie in [1, 1000], got 0"),
            (Run { iterations: 1001, ..ok.clone() }, 6000, "run.iterations", "got 1001"),
            (
                Run { iterations: 17, ..ok.clone() },
                360_000,
                "run.iterations",
                "17 iterations of 360001 samples (trajectory.duration_s / timing.dt_s + 1) make 6120017; at most \
                 6001000 are allowed, so at most 16 iterations of this trajectory",
            ),
            (Run { method: Method::Hold, ..ok.clone() }, 6000, "run.method", "must be `pid`, `ilc` or `smc`"),
        ] {
            assert_refused(bad.validate(horizon), key, says);
        }
        for good in [Run { iterations: 1000, ..ok.clone() }, Run { method: Method::Pid, iterations: 1 }] {
            good.validate(6000).unwrap();
        }
        Run { iterations: 16, ..ok }.validate(360_000).unwrap();
    }
}
