//! `[smc]`: the sliding-mode baseline (SPEC section 6).

use super::{ConfigError, Num, above_zero_within, is_zero, pid::loop_stable, value, within};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The switching function of the sliding-mode controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Switching {
    /// sign(s): chatters, as the paper reports.
    Sign,
    /// sat(s / Phi): boundary layer of width Phi.
    BoundaryLayer,
}

/// Sliding-mode baseline (SPEC section 6). It uses the reference acceleration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Smc {
    /// Surface slope lambda in s = de + lambda e [1/s], in (0, 1000].
    pub lambda: f64,
    /// Switching gain k [m/s^2], in [0, 1000].
    pub k: f64,
    /// Linear reaching gain c [1/s], in [0, 1000].
    pub c: f64,
    /// Boundary-layer width Phi [m/s], in [1e-6, 1000].
    pub boundary_layer: f64,
    /// `sign` or `boundary-layer`.
    pub switching: Switching,
    /// Integral action mu in the surface s = de + lambda e + mu integral(e) [1/s^2], in [0, 1000]:
    /// on the surface the error obeys e'' + lambda e' + mu e = 0, so any mu > 0 removes a constant
    /// disturbance (a mass the law does not know); lambda^2 / 4 is critically damped. Not in the
    /// paper: 0.
    #[serde(skip_serializing_if = "is_zero")]
    pub integral: f64,
}

impl Default for Smc {
    fn default() -> Self {
        Self { lambda: 1.0, k: 0.5, c: 1.0, boundary_layer: 0.1, switching: Switching::Sign, integral: 0.0 }
    }
}

impl Smc {
    /// The sliding mode a fair baseline flies on a vehicle it does not know: the boundary layer
    /// (no chattering) and integral action at the critically damped lambda^2 / 4.
    pub fn with_integral_action(&self) -> Smc {
        Smc { switching: Switching::BoundaryLayer, integral: self.lambda * self.lambda / 4.0, ..self.clone() }
    }

    /// Checks the section; its linear part must be stable at the period `dt_s` with the position
    /// loops' `feedback_delay_samples` (`pid.feedback_delay_samples`).
    pub(super) fn validate(&self, dt_s: f64, feedback_delay_samples: u32) -> Result<(), ConfigError> {
        above_zero_within("smc.lambda", self.lambda, 1000.0, "1/s")?;
        within("smc.k", self.k, 0.0, 1000.0, "m/s^2")?;
        within("smc.c", self.c, 0.0, 1000.0, "1/s")?;
        // Its linear part is a PD loop with k_d = lambda + c, k_p = c lambda (c = 0 leaves the
        // switching term alone to pull the error in).
        if !loop_stable(self.c * self.lambda, self.lambda + self.c, dt_s, feedback_delay_samples, true) {
            return Err(value(
                "smc.c",
                format!(
                    "{} with smc.lambda = {} makes the sliding-mode loop unstable at timing.dt_s = {} s: \
                     (lambda + c) dt must stay well below 1",
                    Num(self.c),
                    Num(self.lambda),
                    Num(dt_s)
                ),
            ));
        }
        within("smc.boundary_layer", self.boundary_layer, 1e-6, 1000.0, "m/s")?;
        within("smc.integral", self.integral, 0.0, 1000.0, "1/s^2")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::assert_refused;

    #[test]
    fn the_defaults_pass() {
        Smc::default().validate(0.01, 1).unwrap();
        Smc::default().with_integral_action().validate(0.01, 1).unwrap();
    }

    #[test]
    fn each_bound_names_its_key() {
        let ok = Smc::default();
        for (bad, delay, key, says) in [
            (Smc { lambda: 0.0, ..ok.clone() }, 1, "smc.lambda", "must lie in (0, 1000] 1/s, got 0"),
            (Smc { lambda: 1001.0, ..ok.clone() }, 1, "smc.lambda", "got 1001"),
            (Smc { k: -1.0, ..ok.clone() }, 1, "smc.k", "must lie in [0, 1000] m/s^2, got -1"),
            (Smc { k: 1e308, ..ok.clone() }, 1, "smc.k", "got 1e308"),
            (Smc { c: -1.0, ..ok.clone() }, 1, "smc.c", "[0, 1000] 1/s, got -1"),
            (Smc { c: 1001.0, ..ok.clone() }, 1, "smc.c", "got 1001"),
            (
                Smc { c: 1000.0, lambda: 1000.0, ..ok.clone() },
                1,
                "smc.c",
                "makes the sliding-mode loop unstable",
            ),
            (Smc { c: 250.0, ..ok.clone() }, 0, "smc.c", "(lambda + c) dt must stay well below 1"),
            (Smc { boundary_layer: 1e-7, ..ok.clone() }, 1, "smc.boundary_layer", "[1e-6, 1000] m/s"),
            (Smc { boundary_layer: 1001.0, ..ok.clone() }, 1, "smc.boundary_layer", "got 1001"),
            (Smc { integral: -1.0, ..ok.clone() }, 1, "smc.integral", "[0, 1000] 1/s^2, got -1"),
            (Smc { integral: 1001.0, ..ok.clone() }, 1, "smc.integral", "got 1001"),
        ] {
            assert_refused(bad.validate(0.01, delay), key, says);
        }
    }
}
