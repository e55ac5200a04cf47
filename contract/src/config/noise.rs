//! `[noise]`: the bounded random disturbances and measurement noise.

use super::{ConfigError, within};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Bounded random disturbances (uniform), seeded by [`Scenario::seed`](super::Scenario::seed).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Noise {
    /// Measurement noise on each position axis: uniform in +-a [m], a in [0, 100].
    pub position_m: f64,
    /// Measurement noise on each velocity axis: uniform in +-a_v [m/s], a_v in [0, 100].
    pub velocity_m_s: f64,
    /// Process disturbance on each acceleration axis, fresh every iteration: uniform in +-b
    /// [m/s^2], b in [0, 100] (10 g).
    pub accel_m_s2: f64,
    /// Repeating process disturbance, drawn once per seed and identical in every iteration
    /// (what ILC can learn): uniform in +-b_r [m/s^2], b_r in [0, 100].
    pub repeating_accel_m_s2: f64,
}

impl Default for Noise {
    fn default() -> Self {
        Self { position_m: 0.002, velocity_m_s: 0.002, accel_m_s2: 0.02, repeating_accel_m_s2: 0.0 }
    }
}

impl Noise {
    /// Checks each amplitude.
    pub(super) fn validate(&self) -> Result<(), ConfigError> {
        within("noise.position_m", self.position_m, 0.0, 100.0, "m")?;
        within("noise.velocity_m_s", self.velocity_m_s, 0.0, 100.0, "m/s")?;
        within("noise.accel_m_s2", self.accel_m_s2, 0.0, 100.0, "m/s^2")?;
        within("noise.repeating_accel_m_s2", self.repeating_accel_m_s2, 0.0, 100.0, "m/s^2")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::assert_refused;

    #[test]
    fn the_defaults_pass() {
        Noise::default().validate().unwrap();
    }

    #[test]
    fn each_bound_names_its_key() {
        let ok = Noise::default();
        for (bad, key, says) in [
            (
                Noise { position_m: -0.1, ..ok.clone() },
                "noise.position_m",
                "must lie in [0, 100] m, got -0.1",
            ),
            (Noise { position_m: 101.0, ..ok.clone() }, "noise.position_m", "got 101"),
            (Noise { velocity_m_s: -0.1, ..ok.clone() }, "noise.velocity_m_s", "[0, 100] m/s, got -0.1"),
            (Noise { velocity_m_s: 101.0, ..ok.clone() }, "noise.velocity_m_s", "got 101"),
            (Noise { accel_m_s2: -0.1, ..ok.clone() }, "noise.accel_m_s2", "[0, 100] m/s^2, got -0.1"),
            (Noise { accel_m_s2: 1e308, ..ok.clone() }, "noise.accel_m_s2", "got 1e308"),
            (Noise { repeating_accel_m_s2: -0.1, ..ok.clone() }, "noise.repeating_accel_m_s2", "got -0.1"),
            (Noise { repeating_accel_m_s2: f64::NAN, ..ok.clone() }, "noise.repeating_accel_m_s2", "got NaN"),
        ] {
            assert_refused(bad.validate(), key, says);
        }
    }
}
