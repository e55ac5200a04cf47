//! The plant's own last line of defence: when commands go stale it levels the vehicle and holds
//! hover thrust, like a flight controller that has lost its offboard link.

use crate::model::{BodyState, Params};
use rlilc_contract::config::Pid;

/// Inputs that level the attitude (the scenario's attitude gains) and cancel gravity.
pub fn inputs(p: &Params, gains: &Pid, s: &BodyState) -> [f64; 4] {
    let [phi, theta, psi] = s.attitude_rad;
    let [dphi, dtheta, dpsi] = s.rate_rad_s;
    let tilt = (phi.cos() * theta.cos()).max(0.5);
    let [jxx, jyy, jzz] = p.inertia_kg_m2;
    [
        p.mass_kg * p.gravity_m_s2 / tilt,
        jxx / p.arm_m * (-gains.attitude_kp * phi - gains.attitude_kd * dphi),
        jyy / p.arm_m * (-gains.attitude_kp * theta - gains.attitude_kd * dtheta),
        jzz * (-gains.yaw_kp * psi - gains.yaw_kd * dpsi),
    ]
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
        let mut s =
            BodyState { attitude_rad: [0.3, -0.2, 0.1], rate_rad_s: [1.0, 0.5, 0.0], ..BodyState::default() };
        for _ in 0..300 {
            s = euler_step(&p, &s, &inputs(&p, &scenario.pid, &s), &[0.0; 3], 0.01);
        }
        for a in s.attitude_rad {
            assert!(a.abs() < 1e-3, "{:?}", s.attitude_rad);
        }
        assert!(s.velocity_m_s[2].abs() < 1.0);
    }
}
