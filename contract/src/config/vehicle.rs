//! `[vehicle]`: the vehicle of paper Table 1 (the controller's model of it, and the plant's
//! vehicle unless `[plant]` says otherwise) and the rotor limit the paper does not give.

use super::{ConfigError, MAX_MOTOR_TIME_CONSTANT_S, Num, is_zero, plant, value, within};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Vehicle parameters (paper Table 1) and the rotor limit the paper does not give.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Vehicle {
    /// Mass m [kg], in [0.01, 1000]. Paper: 1.5.
    pub mass_kg: f64,
    /// Roll inertia Jxx [kg m^2], in [1e-6, 1e4]; each inertia at most the sum of the other two
    /// (the triangle inequality of a rigid body), and large enough that full rotor torque turns the
    /// vehicle at most [`MAX_TURN_PER_PERIOD_RAD`] in one period. Paper: 1.745e-2.
    pub jxx_kg_m2: f64,
    /// Pitch inertia Jyy [kg m^2], in [1e-6, 1e4]. Paper: 1.745e-2.
    pub jyy_kg_m2: f64,
    /// Yaw inertia Jzz [kg m^2], in [1e-6, 1e4]. Paper: 3.175e-2.
    pub jzz_kg_m2: f64,
    /// Arm length d [m], in [0.01, 10]. Paper: 0.225.
    pub arm_length_m: f64,
    /// Thrust coefficient C_T [N/(rad/s)^2], in [1e-10, 1]. Paper: 1.105e-5.
    pub thrust_coeff: f64,
    /// Reaction-torque coefficient C_m [N m/(rad/s)^2], in [1e-12, 1], with the yaw lever C_m / C_T
    /// from [`MIN_YAW_LEVER_M`] up to the arm length. Paper: 1.489e-7.
    pub moment_coeff: f64,
    /// Largest rotor speed [rad/s], in [1, 1e5]; rotor forces are clipped to [0, C_T w_max^2].
    /// The four rotors must lift more than the weight and at most [`MAX_THRUST_TO_WEIGHT`] times it.
    /// Not in the paper: 1000 rad/s gives thrust-to-weight 3.
    pub max_rotor_speed_rad_s: f64,
    /// Gravity g [m/s^2], in [0.1, 100] (the Moon's 1.6 to well beyond Jupiter's 25).
    pub gravity_m_s2: f64,
    /// Time constant of the rotors' first-order lag, from commanded to produced force [s], in
    /// [0, 1]. Not in the paper (0: the force follows the command within the period).
    #[serde(skip_serializing_if = "is_zero")]
    pub motor_time_constant_s: f64,
    /// Delay from a command to the rotors [s] (transport, flight controller), a whole number of
    /// periods in [0, 1]. The plant applies each command this late; the controller's lifted model
    /// includes it. Not in the paper: 0.
    #[serde(skip_serializing_if = "is_zero")]
    pub command_delay_s: f64,
}

impl Default for Vehicle {
    fn default() -> Self {
        Self {
            mass_kg: 1.5,
            jxx_kg_m2: 1.745e-2,
            jyy_kg_m2: 1.745e-2,
            jzz_kg_m2: 3.175e-2,
            arm_length_m: 0.225,
            thrust_coeff: 1.105e-5,
            moment_coeff: 1.489e-7,
            max_rotor_speed_rad_s: 1000.0,
            gravity_m_s2: 9.81,
            motor_time_constant_s: 0.0,
            command_delay_s: 0.0,
        }
    }
}

impl Vehicle {
    /// Thrust that balances gravity, m g [N].
    pub fn hover_thrust_n(&self) -> f64 {
        self.mass_kg * self.gravity_m_s2
    }
    /// Yaw coefficient kappa = C_m / C_T [m].
    pub fn yaw_coeff_m(&self) -> f64 {
        self.moment_coeff / self.thrust_coeff
    }
    /// Largest force of one rotor, C_T w_max^2 [N].
    pub fn max_rotor_force_n(&self) -> f64 {
        self.thrust_coeff * self.max_rotor_speed_rad_s * self.max_rotor_speed_rad_s
    }

    /// Checks `[vehicle]`'s bounds (the model's, and the true vehicle's under `[plant]`), sampled
    /// at `dt_s`.
    pub(super) fn validate(&self, dt_s: f64) -> Result<(), ConfigError> {
        within("vehicle.mass_kg", self.mass_kg, 0.01, 1000.0, "kg")?;
        within("vehicle.jxx_kg_m2", self.jxx_kg_m2, 1e-6, 1e4, "kg m^2")?;
        within("vehicle.jyy_kg_m2", self.jyy_kg_m2, 1e-6, 1e4, "kg m^2")?;
        within("vehicle.jzz_kg_m2", self.jzz_kg_m2, 1e-6, 1e4, "kg m^2")?;
        // A rigid body's principal inertias obey the triangle inequality; the model's gyroscopic
        // terms (J_a - J_b) / J_c stay within [-1, 1] only then.
        for (key, j, others) in [
            ("vehicle.jxx_kg_m2", self.jxx_kg_m2, self.jyy_kg_m2 + self.jzz_kg_m2),
            ("vehicle.jyy_kg_m2", self.jyy_kg_m2, self.jxx_kg_m2 + self.jzz_kg_m2),
            ("vehicle.jzz_kg_m2", self.jzz_kg_m2, self.jxx_kg_m2 + self.jyy_kg_m2),
        ] {
            if j > others * (1.0 + 1e-9) {
                return Err(value(
                    key,
                    format!(
                        "{} kg m^2 exceeds the sum of the other two inertias, {} kg m^2; it must be at most that",
                        Num(j),
                        Num(others)
                    ),
                ));
            }
        }
        within("vehicle.arm_length_m", self.arm_length_m, 0.01, 10.0, "m")?;
        within("vehicle.thrust_coeff", self.thrust_coeff, 1e-10, 1.0, "N/(rad/s)^2")?;
        within("vehicle.moment_coeff", self.moment_coeff, 1e-12, 1.0, "N m/(rad/s)^2")?;
        within("vehicle.max_rotor_speed_rad_s", self.max_rotor_speed_rad_s, 1.0, 1e5, "rad/s")?;
        within("vehicle.gravity_m_s2", self.gravity_m_s2, 0.1, 100.0, "m/s^2")?;
        self.validate_rotors(dt_s)?;
        within(
            "vehicle.motor_time_constant_s",
            self.motor_time_constant_s,
            0.0,
            MAX_MOTOR_TIME_CONSTANT_S,
            "s",
        )?;
        plant::whole_periods("vehicle.command_delay_s", self.command_delay_s, dt_s)?;
        Ok(())
    }

    /// The rotors against the body: enough lift to hover and not absurdly more, a yaw lever
    /// within the arm, and at most [`MAX_TURN_PER_PERIOD_RAD`] of turn in one period of `dt_s`.
    fn validate_rotors(&self, dt_s: f64) -> Result<(), ConfigError> {
        let lift = 4.0 * self.max_rotor_force_n();
        if lift <= self.hover_thrust_n() {
            return Err(value(
                "vehicle.max_rotor_speed_rad_s",
                format!(
                    "{} rad/s gives at most {:.3} N of thrust, not enough to hover ({:.3} N)",
                    Num(self.max_rotor_speed_rad_s),
                    lift,
                    self.hover_thrust_n()
                ),
            ));
        }
        if lift > MAX_THRUST_TO_WEIGHT * self.hover_thrust_n() {
            return Err(value(
                "vehicle.max_rotor_speed_rad_s",
                format!(
                    "{} rad/s gives {:.4e} N of thrust, {:.0} times the weight; at most {MAX_THRUST_TO_WEIGHT} \
                     times is allowed (lower it, or vehicle.thrust_coeff)",
                    Num(self.max_rotor_speed_rad_s),
                    lift,
                    lift / self.hover_thrust_n()
                ),
            ));
        }

        // The yaw lever: a propeller's drag acts within its radius (so within the arm), and a
        // vanishing one makes the mixer turn any yaw command into rotor forces that clip.
        if !(MIN_YAW_LEVER_M..=self.arm_length_m).contains(&self.yaw_coeff_m()) {
            return Err(value(
                "vehicle.moment_coeff",
                format!(
                    "gives a yaw lever C_m / C_T = {} m; it must lie in [{MIN_YAW_LEVER_M}, {}] m (up to the \
                     arm length)",
                    Num(self.yaw_coeff_m()),
                    Num(self.arm_length_m)
                ),
            ));
        }
        // One period at full rotor authority must not spin the vehicle round: the forward-Euler
        // model (and any controller at this rate) cannot resolve a faster body.
        let force = self.max_rotor_force_n();
        for (key, axis, torque, inertia) in [
            ("vehicle.jxx_kg_m2", "roll", self.arm_length_m * force, self.jxx_kg_m2),
            ("vehicle.jyy_kg_m2", "pitch", self.arm_length_m * force, self.jyy_kg_m2),
            ("vehicle.jzz_kg_m2", "yaw", 2.0 * self.yaw_coeff_m() * force, self.jzz_kg_m2),
        ] {
            let turn = torque / inertia * dt_s * dt_s;
            if turn > MAX_TURN_PER_PERIOD_RAD {
                return Err(value(
                    key,
                    format!(
                        "at full rotor authority the {axis} turns {} rad in one period of timing.dt_s = {} s; \
                         at most {MAX_TURN_PER_PERIOD_RAD} rad is allowed (a larger inertia, weaker rotors or a \
                         shorter period)",
                        Num(turn),
                        Num(dt_s)
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// Most lift of the four rotors as a multiple of the weight: no vehicle accelerates at 100 g.
pub const MAX_THRUST_TO_WEIGHT: f64 = 100.0;
/// Most the vehicle may turn in one period at full rotor authority, torque / inertia x dt^2
/// [rad] (the default vehicle: 0.014 rad at 100 Hz).
pub const MAX_TURN_PER_PERIOD_RAD: f64 = 0.5;
/// Shortest yaw lever C_m / C_T [m] (the default vehicle: 0.013 m).
pub const MIN_YAW_LEVER_M: f64 = 1e-3;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::assert_refused;

    #[test]
    fn derived_vehicle_values() {
        let v = Vehicle::default();
        approx::assert_relative_eq!(v.hover_thrust_n(), 14.715, epsilon = 1e-12);
        approx::assert_relative_eq!(v.yaw_coeff_m(), 0.013475, epsilon = 1e-6);
        approx::assert_relative_eq!(v.max_rotor_force_n(), 11.05, epsilon = 1e-9);
    }

    #[test]
    fn the_defaults_pass() {
        Vehicle::default().validate(0.01).unwrap();
    }

    #[test]
    fn each_range_names_its_key() {
        let ok = Vehicle::default();
        for (bad, key, says) in [
            (Vehicle { mass_kg: 0.001, ..ok.clone() }, "vehicle.mass_kg", "must lie in [0.01, 1000] kg"),
            (Vehicle { mass_kg: 1001.0, ..ok.clone() }, "vehicle.mass_kg", "got 1001"),
            (Vehicle { mass_kg: f64::NAN, ..ok.clone() }, "vehicle.mass_kg", "got NaN"),
            (Vehicle { jxx_kg_m2: 1e-7, ..ok.clone() }, "vehicle.jxx_kg_m2", "got 1e-7"),
            (Vehicle { jxx_kg_m2: 2e4, ..ok.clone() }, "vehicle.jxx_kg_m2", "kg m^2, got 20000"),
            (Vehicle { jyy_kg_m2: 1e-7, ..ok.clone() }, "vehicle.jyy_kg_m2", "got 1e-7"),
            (Vehicle { jyy_kg_m2: 2e4, ..ok.clone() }, "vehicle.jyy_kg_m2", "got 20000"),
            (Vehicle { jzz_kg_m2: 1e-7, ..ok.clone() }, "vehicle.jzz_kg_m2", "got 1e-7"),
            (Vehicle { jzz_kg_m2: 2e4, ..ok.clone() }, "vehicle.jzz_kg_m2", "got 20000"),
            (Vehicle { arm_length_m: 0.001, ..ok.clone() }, "vehicle.arm_length_m", "[0.01, 10] m"),
            (Vehicle { arm_length_m: 11.0, ..ok.clone() }, "vehicle.arm_length_m", "got 11"),
            (Vehicle { thrust_coeff: 1e-11, ..ok.clone() }, "vehicle.thrust_coeff", "got 1e-11"),
            (Vehicle { thrust_coeff: 2.0, ..ok.clone() }, "vehicle.thrust_coeff", "N/(rad/s)^2, got 2"),
            (Vehicle { moment_coeff: 1e-13, ..ok.clone() }, "vehicle.moment_coeff", "got 1e-13"),
            (Vehicle { moment_coeff: 2.0, ..ok.clone() }, "vehicle.moment_coeff", "got 2"),
            (
                Vehicle { max_rotor_speed_rad_s: 0.5, ..ok.clone() },
                "vehicle.max_rotor_speed_rad_s",
                "got 0.5",
            ),
            (
                Vehicle { max_rotor_speed_rad_s: 2e5, ..ok.clone() },
                "vehicle.max_rotor_speed_rad_s",
                "got 200000",
            ),
            (Vehicle { gravity_m_s2: 0.05, ..ok.clone() }, "vehicle.gravity_m_s2", "[0.1, 100] m/s^2"),
            (Vehicle { gravity_m_s2: 101.0, ..ok.clone() }, "vehicle.gravity_m_s2", "got 101"),
            (
                Vehicle { motor_time_constant_s: -0.1, ..ok.clone() },
                "vehicle.motor_time_constant_s",
                "[0, 1] s",
            ),
            (
                Vehicle { motor_time_constant_s: 1.5, ..ok.clone() },
                "vehicle.motor_time_constant_s",
                "got 1.5",
            ),
            (Vehicle { command_delay_s: -0.01, ..ok.clone() }, "vehicle.command_delay_s", "got -0.01"),
            (Vehicle { command_delay_s: 1.5, ..ok.clone() }, "vehicle.command_delay_s", "[0, 1] s"),
            (Vehicle { command_delay_s: 0.015, ..ok.clone() }, "vehicle.command_delay_s", "whole number"),
        ] {
            assert_refused(bad.validate(0.01), key, says);
        }
    }

    #[test]
    fn the_body_and_its_rotors_name_the_key_at_fault() {
        let ok = Vehicle::default();
        // Roll and pitch slowed enough for a 0.1 s period, so that the axis named is the one set.
        let slow = Vehicle { jxx_kg_m2: 0.06, jyy_kg_m2: 0.06, jzz_kg_m2: 0.05, ..ok.clone() };
        let sum = "exceeds the sum of the other two";
        for (bad, dt_s, key, says) in [
            (Vehicle { jxx_kg_m2: 1.0, ..ok.clone() }, 0.01, "vehicle.jxx_kg_m2", sum),
            (Vehicle { jyy_kg_m2: 1.0, ..ok.clone() }, 0.01, "vehicle.jyy_kg_m2", sum),
            (Vehicle { jzz_kg_m2: 1.0, ..ok.clone() }, 0.01, "vehicle.jzz_kg_m2", sum),
            (
                Vehicle { max_rotor_speed_rad_s: 100.0, ..ok.clone() },
                0.01,
                "vehicle.max_rotor_speed_rad_s",
                "hover",
            ),
            (
                Vehicle { max_rotor_speed_rad_s: 1e5, ..ok.clone() },
                0.01,
                "vehicle.max_rotor_speed_rad_s",
                "at most 100 times is allowed",
            ),
            (
                Vehicle { moment_coeff: 1.0e-4, ..ok.clone() },
                0.01,
                "vehicle.moment_coeff",
                "up to the arm length",
            ),
            (Vehicle { moment_coeff: 1e-12, ..ok.clone() }, 0.01, "vehicle.moment_coeff", "[0.001, 0.225] m"),
            (ok.clone(), 0.1, "vehicle.jxx_kg_m2", "the roll turns"),
            (Vehicle { jyy_kg_m2: 0.01745, ..slow.clone() }, 0.1, "vehicle.jyy_kg_m2", "the pitch turns"),
            (Vehicle { jzz_kg_m2: 0.005, ..slow.clone() }, 0.1, "vehicle.jzz_kg_m2", "the yaw turns"),
        ] {
            assert_refused(bad.validate(dt_s), key, says);
        }
        slow.validate(0.1).unwrap();
    }
}
