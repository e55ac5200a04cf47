//! Where an input stops being a saturating controller's and becomes a bug's or a foreign
//! sender's: [`IMPLAUSIBLE_FACTOR`] times what the vehicle can do. The plant refuses a command
//! beyond it (`rejected_commands`) instead of clipping it, and a controller's state file holding
//! a thrust feedforward beyond it is refused at load (one the plant would refuse to fly).

use crate::config::Scenario;

/// How far past what the vehicle can do an input may ask before it is refused rather than
/// clipped. A controller that saturates asks a little more than the rotors give, and clipping
/// (counted) is the physics of that; ten times the reach is no control law's answer but a bug or
/// a foreign sender (a 1e9 N thrust, say), and is refused like a NaN.
pub const IMPLAUSIBLE_FACTOR: f64 = 10.0;

/// What the rotors can produce of each input U = (U1, U2, U3, U4), with F the largest rotor
/// force [N] and kappa the yaw lever [m]: |U1| <= 4 F, |U2|, |U3| <= F, |U4| <= 2 kappa F.
pub fn input_reach(max_rotor_force_n: f64, yaw_coeff_m: f64) -> [f64; 4] {
    let f = max_rotor_force_n;
    [4.0 * f, f, f, 2.0 * yaw_coeff_m * f]
}

/// The largest |feedforward| a controller of `scenario` may hold, per channel (thrust [N], pitch
/// [rad], roll [rad]). Thrust: [`IMPLAUSIBLE_FACTOR`] times what the nominal vehicle's rotors
/// give (`[vehicle]`), past which the plant refuses the command it is part of. Pitch and roll:
/// any finite angle (infinity here), since the attitude limiter clamps every set-point the
/// feedforward is added to (`pid.max_tilt_rad`), so any finite one flies, saturated; learning in
/// saturation legitimately grows well past the limit (`rlilc compare` learns 15.5 rad of pitch
/// feedforward at the end of a horizon, 26 times `pid.max_tilt_rad`).
pub fn feedforward_limits(scenario: &Scenario) -> [f64; 3] {
    let vehicle = &scenario.vehicle;
    let [thrust_n, ..] = input_reach(IMPLAUSIBLE_FACTOR * vehicle.max_rotor_force_n(), vehicle.yaw_coeff_m());
    [thrust_n, f64::INFINITY, f64::INFINITY]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bounds_of_the_paper_vehicle() {
        let scenario = Scenario::default();
        let f = scenario.vehicle.max_rotor_force_n();
        let reach = input_reach(f, scenario.vehicle.yaw_coeff_m());
        assert_eq!(reach[..3], [4.0 * f, f, f]);
        approx::assert_relative_eq!(reach[3], 2.0 * scenario.vehicle.yaw_coeff_m() * f);
        let [thrust, pitch, roll] = feedforward_limits(&scenario);
        approx::assert_relative_eq!(thrust, 442.0, epsilon = 1e-9);
        assert_eq!((pitch, roll), (f64::INFINITY, f64::INFINITY), "any finite angle flies, clamped");
        assert!(thrust > 10.0 * scenario.vehicle.hover_thrust_n(), "far above any hover");
    }
}
