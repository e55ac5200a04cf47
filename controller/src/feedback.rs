//! Feedback laws: the PID position loop and the sliding-mode baseline, both over the same
//! attitude loop (`SPEC.md` sections 4 and 6). Signs follow NED with e = p_d - y: more thrust
//! moves the vehicle up (-z), nose-up pitch moves it toward -x, right roll toward +y.

use rlilc_contract::config::{Pid as PidGains, Scenario, Smc as SmcGains, Switching};

/// What the position loop sees at one sample (already delayed if the scenario says so).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LoopInput {
    /// Position error p_d - y [m].
    pub error_m: [f64; 3],
    /// Velocity error v_d - v_measured [m/s] (the derivative term; never a raw difference of
    /// noisy positions).
    pub error_rate_m_s: [f64; 3],
    /// Reference acceleration [m/s^2] (used by SMC only).
    pub ref_accel_m_s2: [f64; 3],
    /// cos(roll) cos(pitch), the tilt compensation of thrust (floored at 0.5).
    pub tilt_cos: f64,
}

/// The outer loop's output before feedforward: thrust and attitude set-points.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Setpoints {
    /// Collective thrust U1 [N].
    pub thrust_n: f64,
    /// Pitch set-point [rad].
    pub pitch_rad: f64,
    /// Roll set-point [rad].
    pub roll_rad: f64,
}

/// The PID position loop with its integrator state.
#[derive(Debug, Clone)]
pub struct Pid {
    gains: PidGains,
    mass_kg: f64,
    gravity_m_s2: f64,
    bias_n: f64,
    dt_s: f64,
    integral_m_s: [f64; 3],
}

impl Pid {
    /// From the scenario.
    pub fn new(scenario: &Scenario) -> Self {
        Self {
            gains: scenario.pid.clone(),
            mass_kg: scenario.vehicle.mass_kg,
            gravity_m_s2: scenario.vehicle.gravity_m_s2,
            bias_n: scenario.u1_bias_n(),
            dt_s: scenario.timing.dt_s,
            integral_m_s: [0.0; 3],
        }
    }

    /// Clears the integrators (start of an iteration).
    pub fn reset(&mut self) {
        self.integral_m_s = [0.0; 3];
    }

    /// One step of the position loop.
    #[inline]
    pub fn step(&mut self, input: &LoopInput) -> Setpoints {
        let g = &self.gains;
        let e = &input.error_m;
        let de = &input.error_rate_m_s;
        for i in 0..3 {
            self.integral_m_s[i] += e[i] * self.dt_s;
        }
        let int = &self.integral_m_s;
        let z = g.kpz * e[2] + g.kiz * int[2] + g.kdz * de[2];
        let x = g.kpxy * e[0] + g.kixy * int[0] + g.kdxy * de[0];
        let y = g.kpxy * e[1] + g.kixy * int[1] + g.kdxy * de[1];
        Setpoints {
            thrust_n: (self.bias_n - self.mass_kg * z) / input.tilt_cos,
            pitch_rad: -x / self.gravity_m_s2,
            roll_rad: y / self.gravity_m_s2,
        }
    }
}

/// Sliding-mode position loop: surface s = de + lambda e per axis.
#[derive(Debug, Clone)]
pub struct SlidingMode {
    gains: SmcGains,
    mass_kg: f64,
    gravity_m_s2: f64,
}

impl SlidingMode {
    /// From the scenario.
    pub fn new(scenario: &Scenario) -> Self {
        Self {
            gains: scenario.smc.clone(),
            mass_kg: scenario.vehicle.mass_kg,
            gravity_m_s2: scenario.vehicle.gravity_m_s2,
        }
    }

    #[inline]
    fn switch(&self, s: f64) -> f64 {
        match self.gains.switching {
            Switching::Sign => {
                if s > 0.0 {
                    1.0
                } else if s < 0.0 {
                    -1.0
                } else {
                    0.0
                }
            }
            Switching::BoundaryLayer => (s / self.gains.boundary_layer).clamp(-1.0, 1.0),
        }
    }

    /// One step: drives s toward 0 with s' = -k sw(s) - c s, using the reference acceleration.
    #[inline]
    pub fn step(&self, input: &LoopInput) -> Setpoints {
        let (lam, k, c) = (self.gains.lambda, self.gains.k, self.gains.c);
        let e = &input.error_m;
        let de = &input.error_rate_m_s;
        let a = &input.ref_accel_m_s2;
        // Desired acceleration along each axis: a_d + lambda de + k sw(s) + c s.
        let mut acc = [0.0; 3];
        for i in 0..3 {
            let s = de[i] + lam * e[i];
            acc[i] = a[i] + lam * de[i] + k * self.switch(s) + c * s;
        }
        let g = self.gravity_m_s2;
        Setpoints {
            thrust_n: self.mass_kg * (g - acc[2]) / input.tilt_cos,
            pitch_rad: -acc[0] / g,
            roll_rad: acc[1] / g,
        }
    }
}

/// The attitude loop shared by every method: PD on angle and rate, scaled by inertia.
#[derive(Debug, Clone, Copy)]
pub struct AttitudeLoop {
    kp: f64,
    kd: f64,
    yaw_kp: f64,
    yaw_kd: f64,
    max_tilt_rad: f64,
    /// J/d for roll and pitch, Jzz for yaw.
    scale: [f64; 3],
}

impl AttitudeLoop {
    /// From the scenario.
    pub fn new(scenario: &Scenario) -> Self {
        let v = &scenario.vehicle;
        let g = &scenario.pid;
        Self {
            kp: g.attitude_kp,
            kd: g.attitude_kd,
            yaw_kp: g.yaw_kp,
            yaw_kd: g.yaw_kd,
            max_tilt_rad: g.max_tilt_rad,
            scale: [v.jxx_kg_m2 / v.arm_length_m, v.jyy_kg_m2 / v.arm_length_m, v.jzz_kg_m2],
        }
    }

    /// Clips a set-point to the tilt limit.
    #[inline]
    pub fn limit(&self, angle_rad: f64) -> f64 {
        angle_rad.clamp(-self.max_tilt_rad, self.max_tilt_rad)
    }

    /// U2, U3, U4 for the (already limited) roll and pitch set-points; yaw is held at 0.
    #[inline]
    pub fn torques(&self, roll_sp: f64, pitch_sp: f64, attitude: &[f64; 3], rate: &[f64; 3]) -> [f64; 3] {
        [
            self.scale[0] * (self.kp * (roll_sp - attitude[0]) - self.kd * rate[0]),
            self.scale[1] * (self.kp * (pitch_sp - attitude[1]) - self.kd * rate[1]),
            self.scale[2] * (self.yaw_kp * (0.0 - attitude[2]) - self.yaw_kd * rate[2]),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn input(e: [f64; 3]) -> LoopInput {
        LoopInput { error_m: e, tilt_cos: 1.0, ..LoopInput::default() }
    }

    /// The NED sign conventions of SPEC section 4, on each axis.
    #[test]
    fn pid_pushes_toward_the_reference() {
        let scenario = Scenario::default();
        let mut pid = Pid::new(&scenario);
        let bias = scenario.u1_bias_n();
        // Reference above the vehicle (e_z < 0 in NED): more thrust.
        assert!(pid.step(&input([0.0, 0.0, -1.0])).thrust_n > bias);
        pid.reset();
        // Reference ahead (+x): nose down (negative pitch) to accelerate toward +x.
        assert!(pid.step(&input([1.0, 0.0, 0.0])).pitch_rad < 0.0);
        pid.reset();
        // Reference to the right (+y): roll right (positive).
        assert!(pid.step(&input([0.0, 1.0, 0.0])).roll_rad > 0.0);
    }

    #[test]
    fn sliding_mode_pushes_toward_the_reference_and_feeds_acceleration_forward() {
        let mut scenario = Scenario::default();
        let smc = SlidingMode::new(&scenario);
        let g = scenario.vehicle.gravity_m_s2;
        assert!(smc.step(&input([0.0, 0.0, -1.0])).thrust_n > scenario.vehicle.hover_thrust_n());
        assert!(smc.step(&input([1.0, 0.0, 0.0])).pitch_rad < 0.0);
        assert!(smc.step(&input([0.0, 1.0, 0.0])).roll_rad > 0.0);
        // On the surface with no error, the command is the reference acceleration's inverse.
        let on = LoopInput { ref_accel_m_s2: [0.5, -0.2, 0.0], tilt_cos: 1.0, ..LoopInput::default() };
        let sp = smc.step(&on);
        assert!((sp.pitch_rad + 0.5 / g).abs() < 1e-12 && (sp.roll_rad + 0.2 / g).abs() < 1e-12);
        scenario.smc.switching = Switching::BoundaryLayer;
        let smooth = SlidingMode::new(&scenario);
        let tiny = smooth.step(&input([0.0, 0.0, 1e-3]));
        let sign = smc.step(&input([0.0, 0.0, 1e-3]));
        assert!(
            (tiny.thrust_n - scenario.vehicle.hover_thrust_n()).abs()
                < (sign.thrust_n - scenario.vehicle.hover_thrust_n()).abs()
        );
    }

    #[test]
    fn attitude_loop_corrects_and_limits() {
        let att = AttitudeLoop::new(&Scenario::default());
        let t = att.torques(0.1, -0.1, &[0.0; 3], &[0.0; 3]);
        assert!(t[0] > 0.0 && t[1] < 0.0 && t[2] == 0.0);
        assert_eq!(att.limit(2.0), 0.6);
        assert_eq!(att.limit(-2.0), -0.6);
    }
}
