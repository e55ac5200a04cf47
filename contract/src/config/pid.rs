//! `[pid]`: the feedback loops (SPEC section 4), and the sampled loop's stability test that the
//! sliding mode's linear part passes too.

use super::{ConfigError, Num, Vehicle, above_zero_within, value, within};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Thrust bias of the altitude loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum ThrustBias {
    /// The paper's initial U1 = 10 N (Table 3), below the weight: the vehicle sags at first.
    Paper,
    /// The weight m g: hover at the start.
    Hover,
}

/// PID feedback (SPEC section 4). Position gains act on e = p_d - y. Every gain lies in
/// [0, [`MAX_FEEDBACK_GAIN`]], and each loop (attitude, yaw, altitude, horizontal) must be stable
/// when sampled at `timing.dt_s` (Jury's test; roughly k_p > 0, k_p dt < k_d, k_d dt well below 1),
/// with each integral gain below k_p k_d (Routh-Hurwitz).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Pid {
    /// Altitude proportional gain k_pz [1/s^2].
    pub kpz: f64,
    /// Altitude integral gain k_iz [1/s^3].
    pub kiz: f64,
    /// Altitude derivative gain k_dz [1/s].
    pub kdz: f64,
    /// Horizontal proportional gain k_pxy [1/s^2].
    pub kpxy: f64,
    /// Horizontal integral gain k_ixy [1/s^3].
    pub kixy: f64,
    /// Horizontal derivative gain k_dxy [1/s].
    pub kdxy: f64,
    /// Attitude angle gain k_a [1/s^2].
    pub attitude_kp: f64,
    /// Attitude rate gain k_w [1/s].
    pub attitude_kd: f64,
    /// Yaw angle gain [1/s^2].
    pub yaw_kp: f64,
    /// Yaw rate gain [1/s].
    pub yaw_kd: f64,
    /// Largest commanded pitch/roll [rad].
    pub max_tilt_rad: f64,
    /// Thrust bias: `paper` (10 N) or `hover` (m g). Every "% of initial error" depends on it. It
    /// must lie within 0.25 to 4 times the weight m g.
    pub u1_bias: ThrustBias,
    /// Samples of delay on the position error: 1 = the paper's e(t-1), 0 = none.
    pub feedback_delay_samples: u32,
}

impl Default for Pid {
    fn default() -> Self {
        Self {
            kpz: 4.0,
            kiz: 0.0,
            kdz: 4.0,
            kpxy: 1.0,
            kixy: 0.0,
            kdxy: 1.8,
            attitude_kp: 100.0,
            attitude_kd: 20.0,
            yaw_kp: 25.0,
            yaw_kd: 10.0,
            max_tilt_rad: 0.6,
            u1_bias: ThrustBias::Paper,
            feedback_delay_samples: 1,
        }
    }
}

impl Pid {
    /// The PID a practitioner flies as a baseline: these gains with integral action on every
    /// position loop, k_i = k_p k_d / 9 (a ninth of the Routh-Hurwitz limit k_p k_d; the ratio of
    /// a triple real pole, k_p = 3 w^2, k_d = 3 w, k_i = w^3), and the model's weight as thrust
    /// bias, the integral taking the rest.
    pub fn with_integral_action(&self) -> Pid {
        Pid {
            kiz: self.kpz * self.kdz / 9.0,
            kixy: self.kpxy * self.kdxy / 9.0,
            u1_bias: ThrustBias::Hover,
            ..self.clone()
        }
    }

    /// The thrust bias in newtons for a given vehicle.
    pub fn u1_bias_n(&self, vehicle: &Vehicle) -> f64 {
        match self.u1_bias {
            ThrustBias::Paper => PAPER_INITIAL_THRUST_N,
            ThrustBias::Hover => vehicle.hover_thrust_n(),
        }
    }

    /// Checks every gain, then that each loop is stable at the period `dt_s`, then the tilt
    /// limit and the thrust bias against `vehicle`'s weight.
    pub(super) fn validate(&self, vehicle: &Vehicle, dt_s: f64) -> Result<(), ConfigError> {
        for (key, x, unit) in [
            ("pid.kpz", self.kpz, "1/s^2"),
            ("pid.kiz", self.kiz, "1/s^3"),
            ("pid.kdz", self.kdz, "1/s"),
            ("pid.kpxy", self.kpxy, "1/s^2"),
            ("pid.kixy", self.kixy, "1/s^3"),
            ("pid.kdxy", self.kdxy, "1/s"),
            ("pid.attitude_kp", self.attitude_kp, "1/s^2"),
            ("pid.attitude_kd", self.attitude_kd, "1/s"),
            ("pid.yaw_kp", self.yaw_kp, "1/s^2"),
            ("pid.yaw_kd", self.yaw_kd, "1/s"),
        ] {
            within(key, x, 0.0, MAX_FEEDBACK_GAIN, unit)?;
        }
        above_zero_within("pid.kpz", self.kpz, MAX_FEEDBACK_GAIN, "1/s^2")?;
        above_zero_within("pid.kpxy", self.kpxy, MAX_FEEDBACK_GAIN, "1/s^2")?;
        if self.feedback_delay_samples > 1 {
            return Err(value(
                "pid.feedback_delay_samples",
                format!("must be 0 or 1 (the paper's e(t-1)), got {}", self.feedback_delay_samples),
            ));
        }
        self.validate_loops(dt_s)?;
        if !(self.max_tilt_rad > 0.0 && self.max_tilt_rad < std::f64::consts::FRAC_PI_2) {
            return Err(value(
                "pid.max_tilt_rad",
                format!("must lie in (0, pi/2), got {}", Num(self.max_tilt_rad)),
            ));
        }
        // A bias far from the weight is no bias: the paper's 10 N belongs to its 1.5 kg vehicle.
        let bias_n = self.u1_bias_n(vehicle);
        let bias = bias_n / vehicle.hover_thrust_n();
        if !(0.25..=4.0).contains(&bias) {
            return Err(value(
                "pid.u1_bias",
                format!(
                    "gives {} N of thrust bias, {} times the weight ({} N); it must lie within 0.25 to 4 times \
                     it (`hover` is the weight)",
                    Num(bias_n),
                    Num(bias),
                    Num(vehicle.hover_thrust_n())
                ),
            ));
        }
        Ok(())
    }

    /// Every loop must be stable at the sample time `dt_s`, or the vehicle tumbles and the numbers
    /// overflow. The attitude and yaw loops act at once; the position loops (and the sliding
    /// mode's linear part) `feedback_delay_samples` late.
    fn validate_loops(&self, dt_s: f64) -> Result<(), ConfigError> {
        let delay = self.feedback_delay_samples;
        for (kp_key, kd_key, kp, kd, delay, what) in [
            ("pid.attitude_kp", "pid.attitude_kd", self.attitude_kp, self.attitude_kd, 0, "attitude"),
            ("pid.yaw_kp", "pid.yaw_kd", self.yaw_kp, self.yaw_kd, 0, "yaw"),
            ("pid.kpz", "pid.kdz", self.kpz, self.kdz, delay, "altitude"),
            ("pid.kpxy", "pid.kdxy", self.kpxy, self.kdxy, delay, "horizontal"),
        ] {
            if !loop_stable(kp, kd, dt_s, delay, false) {
                // Blame the derivative gain when it is missing or too fast for the period.
                let (key, other, x, y) = if kd == 0.0 || kd * dt_s > 0.5 {
                    (kd_key, kp_key, kd, kp)
                } else {
                    (kp_key, kd_key, kp, kd)
                };
                return Err(value(
                    key,
                    format!(
                        "{} with {other} = {} makes the {what} loop unstable at timing.dt_s = {} s ({}): it \
                         must have k_p > 0, k_d well above k_p dt and k_d dt well below 1",
                        Num(x),
                        Num(y),
                        Num(dt_s),
                        if delay == 0 { "no delay" } else { "one period of delay" }
                    ),
                ));
            }
        }
        // The integral term by Routh-Hurwitz (s^3 + k_d s^2 + k_p s + k_i): k_i < k_p k_d.
        for (key, ki, kp, kd) in
            [("pid.kiz", self.kiz, self.kpz, self.kdz), ("pid.kixy", self.kixy, self.kpxy, self.kdxy)]
        {
            if ki > 0.0 && ki >= kp * kd {
                return Err(value(
                    key,
                    format!(
                        "{} makes the loop unstable: it must be below k_p k_d = {}",
                        Num(ki),
                        Num(kp * kd)
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// The paper's initial U1 (Table 3) [N].
pub const PAPER_INITIAL_THRUST_N: f64 = 10.0;

/// Largest PID and attitude gain [1/s, 1/s^2, 1/s^3].
pub const MAX_FEEDBACK_GAIN: f64 = 1e4;

/// True when the sampled loop e'' = -k_p e - k_d e' (forward Euler at `dt`, the gains acting
/// `delay` periods late, 0 or 1) has every pole inside the unit circle, by Jury's test of
/// z^2 + (a - 2) z + (1 - a + b), or with the delay z^3 - 2 z^2 + (1 + a) z + (b - a), where
/// a = k_d dt and b = k_p dt^2. `marginal` accepts k_p = 0 (a pole at 1: no restoring term).
pub(super) fn loop_stable(kp: f64, kd: f64, dt: f64, delay: u32, marginal: bool) -> bool {
    let (a, b) = (kd * dt, kp * dt * dt);
    let restoring = if marginal { b >= 0.0 } else { b > 0.0 };
    if delay == 0 {
        return restoring && b < a && a < 2.0 + b / 2.0;
    }
    let (c2, c1, c0) = (-2.0, 1.0 + a, b - a);
    restoring && 4.0 + 2.0 * a - b > 0.0 && c0.abs() < 1.0 && (c0 * c0 - 1.0).abs() > (c0 * c2 - c1).abs()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::assert_refused;

    /// Where one gain lives in the section.
    type GainOf = fn(&mut Pid) -> &mut f64;

    #[test]
    fn the_defaults_pass() {
        Pid::default().validate(&Vehicle::default(), 0.01).unwrap();
        Pid::default().with_integral_action().validate(&Vehicle::default(), 0.01).unwrap();
    }

    #[test]
    fn each_gain_lies_within_its_bounds() {
        let gains: [(&str, GainOf); 10] = [
            ("pid.kpz", |p| &mut p.kpz),
            ("pid.kiz", |p| &mut p.kiz),
            ("pid.kdz", |p| &mut p.kdz),
            ("pid.kpxy", |p| &mut p.kpxy),
            ("pid.kixy", |p| &mut p.kixy),
            ("pid.kdxy", |p| &mut p.kdxy),
            ("pid.attitude_kp", |p| &mut p.attitude_kp),
            ("pid.attitude_kd", |p| &mut p.attitude_kd),
            ("pid.yaw_kp", |p| &mut p.yaw_kp),
            ("pid.yaw_kd", |p| &mut p.yaw_kd),
        ];
        for (key, gain) in gains {
            for (x, says) in [(-1.0, "must lie in [0, 10000]"), (2e4, "got 20000"), (f64::NAN, "got NaN")] {
                let mut bad = Pid::default();
                *gain(&mut bad) = x;
                assert_refused(bad.validate(&Vehicle::default(), 0.01), key, says);
            }
        }
    }

    #[test]
    fn each_bound_names_its_key() {
        let ok = Pid::default();
        for (bad, key, says) in [
            (Pid { kpz: 0.0, ..ok.clone() }, "pid.kpz", "must lie in (0, 10000] 1/s^2, got 0"),
            (Pid { kpxy: 0.0, ..ok.clone() }, "pid.kpxy", "must lie in (0, 10000] 1/s^2, got 0"),
            (Pid { feedback_delay_samples: 2, ..ok.clone() }, "pid.feedback_delay_samples", "must be 0 or 1"),
            (
                Pid { attitude_kp: 7275.0, ..ok.clone() },
                "pid.attitude_kp",
                "makes the attitude loop unstable",
            ),
            (Pid { attitude_kd: 0.0, ..ok.clone() }, "pid.attitude_kd", "with pid.attitude_kp = 100 makes"),
            (Pid { yaw_kp: 0.0, ..ok.clone() }, "pid.yaw_kp", "makes the yaw loop unstable"),
            (Pid { yaw_kd: 500.0, ..ok.clone() }, "pid.yaw_kd", "(no delay)"),
            (Pid { kpz: 5000.0, ..ok.clone() }, "pid.kpz", "makes the altitude loop unstable"),
            (Pid { kdz: 9764.0, ..ok.clone() }, "pid.kdz", "(one period of delay)"),
            (Pid { kpxy: 5000.0, ..ok.clone() }, "pid.kpxy", "makes the horizontal loop unstable"),
            (Pid { kdxy: 0.0, ..ok.clone() }, "pid.kdxy", "makes the horizontal loop unstable"),
            (Pid { kiz: 100.0, ..ok.clone() }, "pid.kiz", "must be below k_p k_d = 16"),
            (Pid { kixy: 1.8, ..ok.clone() }, "pid.kixy", "must be below k_p k_d = 1.8"),
            (Pid { max_tilt_rad: 0.0, ..ok.clone() }, "pid.max_tilt_rad", "must lie in (0, pi/2), got 0"),
            (Pid { max_tilt_rad: 2.0, ..ok.clone() }, "pid.max_tilt_rad", "got 2"),
        ] {
            assert_refused(bad.validate(&Vehicle::default(), 0.01), key, says);
        }
    }

    #[test]
    fn the_thrust_bias_lies_within_a_quarter_and_four_times_the_weight() {
        let pid = Pid::default();
        let heavy = Vehicle { mass_kg: 10.0, ..Vehicle::default() };
        assert_refused(pid.validate(&heavy, 0.01), "pid.u1_bias", "0.25 to 4 times");
        let light = Vehicle { mass_kg: 0.2, ..Vehicle::default() };
        assert_refused(pid.validate(&light, 0.01), "pid.u1_bias", "gives 10 N of thrust bias");
        let hover = Pid { u1_bias: ThrustBias::Hover, ..pid };
        hover.validate(&heavy, 0.01).unwrap();
        hover.validate(&light, 0.01).unwrap();
    }
}
