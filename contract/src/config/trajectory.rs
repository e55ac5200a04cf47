//! `[trajectory]`: the reference every iteration flies, and its horizon in periods.

use super::{ConfigError, Num, above_zero_within, value, within};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Shape of the reference trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum TrajectoryKind {
    /// The paper's landing from 120 m (SPEC section 3).
    Landing,
    /// Hold the start point.
    Hover,
    /// Horizontal circle at constant altitude, speed ramped up smoothly.
    Circle,
    /// Horizontal figure-eight (lemniscate of Gerono), speed ramped up smoothly.
    FigureEight,
}

/// The reference trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Trajectory {
    /// `landing` (paper), `hover`, `circle` or `figure-eight`.
    pub kind: TrajectoryKind,
    /// Length of one iteration [s], at most [`MAX_DURATION_S`] (a landing at most
    /// [`LANDING_DURATION_S`]): a whole number (>= 2) of `timing.dt_s` periods, at most
    /// [`MAX_HORIZON_SAMPLES`] of them. Paper: 60.
    pub duration_s: f64,
    /// Altitude of hover/circle/figure-eight (z = -altitude) [m], in [0, 10000].
    pub altitude_m: f64,
    /// Radius of the circle, half-width of the figure-eight [m], in (0, 1000].
    pub radius_m: f64,
    /// Time of one lap at full speed [s], in [1, 3600].
    pub lap_period_s: f64,
    /// Time constant of the smooth speed ramp at the start [s], in [0.001, 3600].
    pub ramp_s: f64,
}

impl Default for Trajectory {
    fn default() -> Self {
        Self {
            kind: TrajectoryKind::Landing,
            duration_s: 60.0,
            altitude_m: 120.0,
            radius_m: 5.0,
            lap_period_s: 12.0,
            ramp_s: 2.0,
        }
    }
}

/// Longest trajectory [s]: an hour, longer than any battery flies.
pub const MAX_DURATION_S: f64 = 3600.0;
/// Longest landing [s]: it touches down at rest at 60 s (SPEC section 3). Its polynomials are
/// the landing up to there and nothing after: past it the reference climbs and runs away
/// cubically (6e7 m off at 3600 s), the commands that chase it grow beyond what the rotors can
/// give, the plant refuses them and flies its failsafe, and a lockstep run then crawls at the
/// failsafe's 100 Hz: a flight that did not finish.
pub const LANDING_DURATION_S: f64 = 60.0;
/// Most periods N of one iteration: an hour at 100 Hz. Every process sizes its buffers for the
/// horizon when an iteration starts (some 300 bytes a sample in the controller).
pub const MAX_HORIZON_SAMPLES: usize = 360_000;

impl Trajectory {
    /// Samples per iteration minus one at the period `dt_s`: n runs 0..=N.
    pub(super) fn horizon_samples(&self, dt_s: f64) -> usize {
        (self.duration_s / dt_s).round() as usize
    }

    /// Checks the section; `dt_s`, the validated period, sizes the horizon.
    pub(super) fn validate(&self, dt_s: f64) -> Result<(), ConfigError> {
        if !(self.duration_s > 0.0 && self.duration_s <= MAX_DURATION_S) {
            return Err(value(
                "trajectory.duration_s",
                format!("must lie in (0, {MAX_DURATION_S}] s, got {}", Num(self.duration_s)),
            ));
        }
        let steps = self.duration_s / dt_s;
        if (steps - steps.round()).abs() > 1e-6 || steps.round() < 2.0 {
            return Err(value(
                "trajectory.duration_s",
                format!(
                    "must be a whole number (>= 2) of timing.dt_s = {} periods, got {}",
                    Num(dt_s),
                    Num(self.duration_s)
                ),
            ));
        }
        let horizon = self.horizon_samples(dt_s);
        if horizon > MAX_HORIZON_SAMPLES {
            return Err(value(
                "trajectory.duration_s",
                format!(
                    "{} s is {horizon} periods of timing.dt_s = {} s; at most {MAX_HORIZON_SAMPLES} are allowed",
                    self.duration_s, dt_s
                ),
            ));
        }
        if self.kind == TrajectoryKind::Landing && self.duration_s > LANDING_DURATION_S {
            return Err(value(
                "trajectory.duration_s",
                format!(
                    "a landing touches down at {LANDING_DURATION_S} s and runs away past it: must be at most \
                     {LANDING_DURATION_S} s for kind = \"landing\" (hover, circle and figure-eight fly up to \
                     {MAX_DURATION_S} s), got {}",
                    Num(self.duration_s)
                ),
            ));
        }
        within("trajectory.altitude_m", self.altitude_m, 0.0, 10_000.0, "m")?;
        above_zero_within("trajectory.radius_m", self.radius_m, 1000.0, "m")?;
        within("trajectory.lap_period_s", self.lap_period_s, 1.0, 3600.0, "s")?;
        within("trajectory.ramp_s", self.ramp_s, 1e-3, 3600.0, "s")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::assert_refused;

    #[test]
    fn the_defaults_pass() {
        Trajectory::default().validate(0.01).unwrap();
        assert_eq!(Trajectory::default().horizon_samples(0.01), 6000);
    }

    #[test]
    fn each_bound_names_its_key() {
        let ok = Trajectory::default();
        for (bad, dt_s, key, says) in [
            (
                Trajectory { duration_s: 0.0, ..ok.clone() },
                0.01,
                "trajectory.duration_s",
                "(0, 3600] s, got 0",
            ),
            (Trajectory { duration_s: 3600.01, ..ok.clone() }, 0.01, "trajectory.duration_s", "got 3600.01"),
            // Past its touchdown the landing runs away (issue 28: 14,400 km, and no end).
            (Trajectory { duration_s: 60.01, ..ok.clone() }, 0.01, "trajectory.duration_s", "at most 60 s"),
            (Trajectory { duration_s: 3600.0, ..ok.clone() }, 0.01, "trajectory.duration_s", "got 3600"),
            (Trajectory { duration_s: f64::NAN, ..ok.clone() }, 0.01, "trajectory.duration_s", "got NaN"),
            (
                Trajectory { duration_s: 60.005, ..ok.clone() },
                0.01,
                "trajectory.duration_s",
                "whole number (>= 2)",
            ),
            (
                Trajectory { duration_s: 0.01, ..ok.clone() },
                0.01,
                "trajectory.duration_s",
                "whole number (>= 2)",
            ),
            (
                Trajectory { duration_s: 60.0, ..ok.clone() },
                1e-4,
                "trajectory.duration_s",
                "is 600000 periods of timing.dt_s = 0.0001 s; at most 360000",
            ),
            (Trajectory { altitude_m: -1.0, ..ok.clone() }, 0.01, "trajectory.altitude_m", "[0, 10000] m"),
            (Trajectory { altitude_m: 10_001.0, ..ok.clone() }, 0.01, "trajectory.altitude_m", "got 10001"),
            (Trajectory { radius_m: 0.0, ..ok.clone() }, 0.01, "trajectory.radius_m", "(0, 1000] m, got 0"),
            (Trajectory { radius_m: 1001.0, ..ok.clone() }, 0.01, "trajectory.radius_m", "got 1001"),
            (Trajectory { lap_period_s: 0.5, ..ok.clone() }, 0.01, "trajectory.lap_period_s", "[1, 3600] s"),
            (Trajectory { lap_period_s: 3601.0, ..ok.clone() }, 0.01, "trajectory.lap_period_s", "got 3601"),
            (Trajectory { ramp_s: 1e-4, ..ok.clone() }, 0.01, "trajectory.ramp_s", "[0.001, 3600] s"),
            (Trajectory { ramp_s: 3601.0, ..ok.clone() }, 0.01, "trajectory.ramp_s", "got 3601"),
        ] {
            assert_refused(bad.validate(dt_s), key, says);
        }
    }
}
