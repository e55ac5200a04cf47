//! The plant's own last line of defence: when commands go stale it levels the vehicle and holds
//! hover thrust, like a flight controller that has lost its offboard link.

use crate::model::{BodyState, Params};
use nalgebra::Vector3;
use rlilc_contract::config::Pid;

/// Inputs that level the attitude (the scenario's attitude gains) and cancel gravity.
pub fn inputs(p: &Params, gains: &Pid, s: &BodyState) -> [f64; 4] {
    let [phi, theta, psi] = s.attitude_rad.into();
    let [dphi, dtheta, dpsi] = s.rate_rad_s.into();
    let tilt = (phi.cos() * theta.cos()).max(0.5);
    // A PD law on each angle gives the angular acceleration; the inertia makes it a torque.
    let angular_accel = Vector3::new(
        -gains.attitude_kp * phi - gains.attitude_kd * dphi,
        -gains.attitude_kp * theta - gains.attitude_kd * dtheta,
        -gains.yaw_kp * psi - gains.yaw_kd * dpsi,
    );
    let torque_n_m = p.inertia_kg_m2 * angular_accel;
    [p.mass_kg * p.gravity_m_s2 / tilt, torque_n_m.x / p.arm_m, torque_n_m.y / p.arm_m, torque_n_m.z]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::euler_step;
    use rlilc_contract::config::Scenario;

    #[test]
    fn failsafe_levels_a_tilted_vehicle() {
        let scenario = Scenario::default();
        let p = Params::from_vehicle(&scenario.vehicle);
        let mut s = BodyState {
            attitude_rad: Vector3::new(0.3, -0.2, 0.1),
            rate_rad_s: Vector3::new(1.0, 0.5, 0.0),
            ..BodyState::default()
        };
        for _ in 0..300 {
            s = euler_step(&p, &s, &inputs(&p, &scenario.pid, &s), &Vector3::zeros(), 0.01);
        }
        for a in s.attitude_rad.iter() {
            assert!(a.abs() < 1e-3, "{:?}", s.attitude_rad);
        }
        assert!(s.velocity_m_s[2].abs() < 1.0);
    }
}
