//! The learned-gains file: what the learner writes and `rlilc compare`, the controller and the
//! launcher read. TOML, so people can read and edit it.
//!
//! [`GainBounds`] is the one rule for gains a controller flies: the controller's gains service
//! applies it to every request and [`LearnedGains::read_for`] to a file, so a file cannot fly
//! what the service would refuse.

use crate::config::{self, IlcMode, Rl, Scenario};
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
    /// Actions taken (Q-learning; the Bayesian tuner's are its evaluations).
    pub actions: u64,
    /// Iterations flown over all evaluations: what the training cost in flights.
    #[serde(default)]
    pub flights: u64,
    /// Evaluations, in the order flown, until one ended within 5 % of the best final error known
    /// (the grid search's when it ran, else the training's own best).
    #[serde(default)]
    pub reached_best_after: Option<u64>,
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

/// Largest gains file [bytes]; one the learner writes has about 300.
pub const MAX_GAINS_FILE_BYTES: usize = 64 << 10;

/// The (K_P, K_D) a controller accepts: finite and inside the scenario's `[rl]` grid bounds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GainBounds {
    /// Lower K_P bound (`rl.kp_min`).
    pub kp_min: f64,
    /// Upper K_P bound (`rl.kp_max`).
    pub kp_max: f64,
    /// Lower K_D bound (`rl.kd_min`).
    pub kd_min: f64,
    /// Upper K_D bound (`rl.kd_max`).
    pub kd_max: f64,
}

/// Why [`GainBounds::check`] refused a pair.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum GainsOutside {
    /// A gain is NaN or infinite.
    #[error("a gain is NaN or infinite")]
    NotFinite,
    /// A gain lies outside the bounds.
    #[error(
        "gains outside the configured bounds K_P in [{}, {}], K_D in [{}, {}]",
        .0.kp_min, .0.kp_max, .0.kd_min, .0.kd_max
    )]
    OutOfBounds(GainBounds),
}

impl GainBounds {
    /// The bounds of the learner's grid.
    pub fn of(rl: &Rl) -> Self {
        Self { kp_min: rl.kp_min, kp_max: rl.kp_max, kd_min: rl.kd_min, kd_max: rl.kd_max }
    }

    /// Accepts finite gains inside the bounds (inclusive).
    pub fn check(&self, kp: f64, kd: f64) -> Result<(), GainsOutside> {
        if !(kp.is_finite() && kd.is_finite()) {
            return Err(GainsOutside::NotFinite);
        }
        if !(self.kp_min..=self.kp_max).contains(&kp) || !(self.kd_min..=self.kd_max).contains(&kd) {
            return Err(GainsOutside::OutOfBounds(*self));
        }
        Ok(())
    }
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
    /// Reads a gains file of at most [`MAX_GAINS_FILE_BYTES`].
    pub fn read(path: &Path) -> Result<Self, GainsFileError> {
        let err =
            |reason: String| GainsFileError { path: config::shorten(&path.display().to_string()), reason };
        let text = config::read_capped(path, MAX_GAINS_FILE_BYTES).map_err(|e| match e {
            config::Capped::Io(e) => err(e.to_string()),
            config::Capped::TooLarge => err(format!("larger than {MAX_GAINS_FILE_BYTES} bytes")),
        })?;
        let gains: Self = toml::from_str(&text).map_err(|e| err(config::toml_error_line(&text, &e)))?;
        if !(gains.kp.is_finite() && gains.kd.is_finite()) {
            return Err(err("gains must be finite".into()));
        }
        Ok(gains)
    }

    /// Reads a gains file that `scenario` can fly: learned for its ILC mode and inside its
    /// `[rl]` bounds ([`GainBounds::check`], the controller's gains service's rule).
    pub fn read_for(path: &Path, scenario: &Scenario) -> Result<Self, GainsFileError> {
        let gains = Self::read(path)?;
        let err =
            |reason: String| GainsFileError { path: config::shorten(&path.display().to_string()), reason };
        if gains.mode != scenario.ilc.mode {
            return Err(err(format!(
                "holds gains learned for the {} ILC law, the scenario flies {} (`ilc.mode`)",
                gains.mode.name(),
                scenario.ilc.mode.name()
            )));
        }
        GainBounds::of(&scenario.rl).check(gains.kp, gains.kd).map_err(|why| {
            err(format!(
                "(K_P, K_D) = ({}, {}): {why} (the scenario's rl.kp_min..rl.kp_max, rl.kd_min..rl.kd_max; \
                 the controller's gains service refuses them too)",
                gains.kp, gains.kd
            ))
        })?;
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
            flights: 50,
            reached_best_after: Some(4),
            grid_optimum: Some(GridOptimum { kp: 1.0, kd: 0.0, reward: 2.6, points: 1681 }),
        };
        g.write(&path).unwrap();
        assert_eq!(LearnedGains::read(&path).unwrap(), g);
        std::fs::write(&path, "kp = 1.0\n").unwrap();
        assert!(LearnedGains::read(&path).unwrap_err().to_string().contains("missing field"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_gains_service_rule() {
        let b = GainBounds::of(&Rl::default());
        assert_eq!(b.check(0.0, 2.0), Ok(()), "bounds are inclusive");
        assert_eq!(b.check(f64::NAN, 0.0), Err(GainsOutside::NotFinite));
        assert_eq!(b.check(0.0, f64::INFINITY), Err(GainsOutside::NotFinite));
        for (kp, kd) in [(-1.0, 0.0), (2.5, 0.0), (1e300, 0.0), (1.0, -0.01), (1.0, 2.01)] {
            assert_eq!(b.check(kp, kd), Err(GainsOutside::OutOfBounds(b)), "({kp}, {kd})");
        }
    }

    #[test]
    fn files_outside_the_scenario_are_refused() {
        let dir = std::env::temp_dir().join(format!("rlilc-gains-for-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("g.toml");
        let scenario = Scenario::default();
        let write = |kp: &str, mode: &str| {
            std::fs::write(
                &path,
                format!(
                    "kp = {kp}\nkd = 0.0\nmode = \"{mode}\"\nreward = 1.0\nsource = \"t\"\nseed = 1\n\
                     evaluations = 1\nactions = 1\n"
                ),
            )
            .unwrap()
        };
        write("1.0", "norm-optimal");
        assert_eq!(LearnedGains::read_for(&path, &scenario).unwrap().kp, 1.0);
        for kp in ["-1.0", "2.5", "1e300"] {
            write(kp, "norm-optimal");
            let e = LearnedGains::read_for(&path, &scenario).unwrap_err().to_string();
            assert!(e.contains("outside the configured bounds") && e.contains("rl.kp_min"), "{kp}: {e}");
        }
        write("nan", "norm-optimal");
        assert!(LearnedGains::read_for(&path, &scenario).unwrap_err().to_string().contains("finite"));
        write("1.0", "faithful");
        assert!(LearnedGains::read_for(&path, &scenario).unwrap_err().to_string().contains("faithful"));
        std::fs::write(&path, "x".repeat(MAX_GAINS_FILE_BYTES + 1)).unwrap();
        assert!(LearnedGains::read(&path).unwrap_err().to_string().contains("larger than"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
