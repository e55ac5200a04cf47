//! The learned-gains file: what the learner writes and `rlilc compare`, the controller and the
//! launcher read. TOML, so people can read and edit it.

use crate::config::IlcMode;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Learned ILC gains and how they were obtained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearnedGains {
    /// K_P.
    pub kp: f64,
    /// K_D.
    pub kd: f64,
    /// The ILC mode the gains were learned for (they mean different things in each).
    pub mode: IlcMode,
    /// Reward of the learned gains.
    pub reward: f64,
    /// How they were chosen, e.g. "q-learning greedy walk".
    pub source: String,
    /// Scenario seed the evaluations used.
    pub seed: u64,
    /// Distinct evaluations (ILC runs) the learner flew.
    pub evaluations: u64,
    /// Actions taken.
    pub actions: u64,
    /// The fixed-gain grid-search optimum over the same grid and seed, if it was run.
    pub grid_optimum: Option<GridOptimum>,
}

/// The best grid point by reward.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridOptimum {
    /// K_P.
    pub kp: f64,
    /// K_D.
    pub kd: f64,
    /// Its reward.
    pub reward: f64,
    /// Grid points evaluated.
    pub points: u64,
}

/// A gains file that cannot be used.
#[derive(Debug, thiserror::Error)]
#[error("learned-gains file {path}: {reason}")]
pub struct GainsFileError {
    /// The file.
    pub path: String,
    /// What went wrong.
    pub reason: String,
}

impl LearnedGains {
    /// Reads a gains file.
    pub fn read(path: &Path) -> Result<Self, GainsFileError> {
        let err = |reason: String| GainsFileError { path: path.display().to_string(), reason };
        let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
        let gains: Self = toml::from_str(&text).map_err(|e| err(e.to_string()))?;
        if !(gains.kp.is_finite() && gains.kd.is_finite()) {
            return Err(err("gains must be finite".into()));
        }
        Ok(gains)
    }

    /// Writes it (atomically: a temporary file renamed over the target).
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        let text = format!(
            "# Learned ILC gains, written by `rlilc learner`; read by `rlilc compare` and `rlilc controller --gains`.\n{}",
            toml::to_string(self).expect("gains serialize")
        );
        let tmp = path.with_extension("tmp");
        std::fs::write(&tmp, text)?;
        std::fs::rename(tmp, path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_refusals() {
        let dir = std::env::temp_dir().join(format!("rlilc-gains-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("g.toml");
        let g = LearnedGains {
            kp: 0.95,
            kd: 0.1,
            mode: IlcMode::Normalized,
            reward: 2.5,
            source: "test".into(),
            seed: 1,
            evaluations: 10,
            actions: 20,
            grid_optimum: Some(GridOptimum { kp: 1.0, kd: 0.0, reward: 2.6, points: 1681 }),
        };
        g.write(&path).unwrap();
        assert_eq!(LearnedGains::read(&path).unwrap(), g);
        std::fs::write(&path, "kp = 1.0\n").unwrap();
        assert!(LearnedGains::read(&path).unwrap_err().to_string().contains("missing field"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
