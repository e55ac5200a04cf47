//! Feedback laws: the PID position loop and the sliding-mode baseline, both over the same
//! attitude loop (`SPEC.md` sections 4 and 6). Signs follow NED with e = p_d - y: more thrust
//! moves the vehicle up (-z), nose-up pitch moves it toward -x, right roll toward +y.

use nalgebra::{Matrix3, Vector3};
use rlilc_contract::config::{Pid as PidGains, Scenario, Smc as SmcGains, Switching};

/// What the position loop sees at one sample (already delayed if the scenario says so).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LoopInput {
    /// Position error p_d - y [m].
    pub error_m: Vector3<f64>,
    /// Velocity error v_d - v_measured [m/s] (the derivative term; never a raw difference of
    /// noisy positions).
    pub error_rate_m_s: Vector3<f64>,
    /// Reference acceleration [m/s^2] (used by SMC only).
    pub ref_accel_m_s2: Vector3<f64>,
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
    /// Per-axis gains (x, y, z): the horizontal axes share theirs.
    kp: Vector3<f64>,
    ki: Vector3<f64>,
    kd: Vector3<f64>,
    mass_kg: f64,
    gravity_m_s2: f64,
    bias_n: f64,
    dt_s: f64,
    integral_m_s: Vector3<f64>,
}

impl Pid {
    /// From the scenario.
    pub fn new(scenario: &Scenario) -> Self {
        let g: &PidGains = &scenario.pid;
        Self {
            kp: Vector3::new(g.kpxy, g.kpxy, g.kpz),
            ki: Vector3::new(g.kixy, g.kixy, g.kiz),
            kd: Vector3::new(g.kdxy, g.kdxy, g.kdz),
            mass_kg: scenario.vehicle.mass_kg,
            gravity_m_s2: scenario.vehicle.gravity_m_s2,
            bias_n: scenario.u1_bias_n(),
            dt_s: scenario.timing.dt_s,
            integral_m_s: Vector3::zeros(),
        }
    }

    /// Clears the integrators (start of an iteration).
    pub fn reset(&mut self) {
        self.integral_m_s = Vector3::zeros();
    }

    /// One step of the position loop.
    #[inline]
    pub fn step(&mut self, input: &LoopInput) -> Setpoints {
        let e = &input.error_m;
        self.integral_m_s += e * self.dt_s;
        // The desired acceleration, per axis.
        let u = self.kp.component_mul(e)
            + self.ki.component_mul(&self.integral_m_s)
            + self.kd.component_mul(&input.error_rate_m_s);
        let (x, y, z) = (u.x, u.y, u.z);
        Setpoints {
            thrust_n: (self.bias_n - self.mass_kg * z) / input.tilt_cos,
            pitch_rad: -x / self.gravity_m_s2,
            roll_rad: y / self.gravity_m_s2,
        }
    }
}

/// Sliding-mode position loop: surface s = de + lambda e (+ mu integral(e)) per axis.
#[derive(Debug, Clone)]
pub struct SlidingMode {
    gains: SmcGains,
    mass_kg: f64,
    gravity_m_s2: f64,
    dt_s: f64,
    /// The integral of the error in the surface (`smc.integral` > 0 only) [m s].
    integral_m_s: Vector3<f64>,
}

impl SlidingMode {
    /// From the scenario.
    pub fn new(scenario: &Scenario) -> Self {
        Self {
            gains: scenario.smc.clone(),
            mass_kg: scenario.vehicle.mass_kg,
            gravity_m_s2: scenario.vehicle.gravity_m_s2,
            dt_s: scenario.timing.dt_s,
            integral_m_s: Vector3::zeros(),
        }
    }

    /// Clears the integral (start of an iteration).
    pub fn reset(&mut self) {
        self.integral_m_s = Vector3::zeros();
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
    pub fn step(&mut self, input: &LoopInput) -> Setpoints {
        let (lam, k, c, mu) = (self.gains.lambda, self.gains.k, self.gains.c, self.gains.integral);
        let de = &input.error_rate_m_s;
        let mut surface = de + input.error_m * lam;
        // Desired acceleration along each axis: a_d + lambda de (+ mu e) + k sw(s) + c s.
        let mut equivalent = input.ref_accel_m_s2 + de * lam;
        if mu > 0.0 {
            self.integral_m_s += input.error_m * self.dt_s;
            surface += self.integral_m_s * mu;
            equivalent += input.error_m * mu;
        }
        let acc = equivalent + surface.map(|s| k * self.switch(s)) + surface * c;
        let g = self.gravity_m_s2;
        Setpoints {
            thrust_n: self.mass_kg * (g - acc.z) / input.tilt_cos,
            pitch_rad: -acc.x / g,
            roll_rad: acc.y / g,
        }
    }
}

/// The attitude loop shared by every method: PD on angle and rate, scaled by inertia.
#[derive(Debug, Clone, Copy)]
pub struct AttitudeLoop {
    /// PD gains per angle (roll, pitch, yaw).
    kp: Vector3<f64>,
    kd: Vector3<f64>,
    max_tilt_rad: f64,
    /// The nominal vehicle's inertia tensor [kg m^2] and arm [m]: torque = J angular
    /// acceleration, U2 and U3 = torque / arm.
    inertia_kg_m2: Matrix3<f64>,
    arm_m: f64,
}

impl AttitudeLoop {
    /// The yaw it holds [rad]: north.
    pub const YAW_SETPOINT_RAD: f64 = 0.0;

    /// From the scenario.
    pub fn new(scenario: &Scenario) -> Self {
        let v = &scenario.vehicle;
        let g = &scenario.pid;
        Self {
            kp: Vector3::new(g.attitude_kp, g.attitude_kp, g.yaw_kp),
            kd: Vector3::new(g.attitude_kd, g.attitude_kd, g.yaw_kd),
            max_tilt_rad: g.max_tilt_rad,
            inertia_kg_m2: Matrix3::from_diagonal(&Vector3::new(v.jxx_kg_m2, v.jyy_kg_m2, v.jzz_kg_m2)),
            arm_m: v.arm_length_m,
        }
    }

    /// Clips a set-point to the tilt limit.
    #[inline]
    pub fn limit(&self, angle_rad: f64) -> f64 {
        angle_rad.clamp(-self.max_tilt_rad, self.max_tilt_rad)
    }

    /// U2, U3, U4 for the (already limited) roll and pitch set-points; yaw is held at 0.
    #[inline]
    pub fn torques(
        &self,
        roll_sp: f64,
        pitch_sp: f64,
        attitude: &Vector3<f64>,
        rate: &Vector3<f64>,
    ) -> [f64; 3] {
        let setpoint = Vector3::new(roll_sp, pitch_sp, Self::YAW_SETPOINT_RAD);
        let angular_accel = self.kp.component_mul(&(setpoint - attitude)) - self.kd.component_mul(rate);
        let torque_n_m = self.inertia_kg_m2 * angular_accel;
        [torque_n_m.x / self.arm_m, torque_n_m.y / self.arm_m, torque_n_m.z]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn input(e: [f64; 3]) -> LoopInput {
        LoopInput { error_m: e.into(), tilt_cos: 1.0, ..LoopInput::default() }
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
    fn sliding_mode_with_integral_action_removes_a_mass_it_does_not_know() {
        // The vertical axis of a vehicle 25 % heavier than the model, held at its reference:
        // without integral action the surface settles where k sw(s) + c s balances the missing
        // thrust; with it the error goes to zero.
        let settle = |integral: bool| {
            let mut scenario = Scenario::default();
            scenario.smc.switching = Switching::BoundaryLayer;
            if integral {
                scenario.smc = scenario.smc.with_integral_action();
            }
            let mut smc = SlidingMode::new(&scenario);
            let (g, m_true, dt) = (9.81, 1.25 * scenario.vehicle.mass_kg, 0.01);
            let (mut z, mut vz) = (0.0f64, 0.0f64);
            for _ in 0..6000 {
                let sp = smc.step(&LoopInput {
                    error_m: Vector3::new(0.0, 0.0, -z),
                    error_rate_m_s: Vector3::new(0.0, 0.0, -vz),
                    tilt_cos: 1.0,
                    ..LoopInput::default()
                });
                z += dt * vz;
                vz += dt * (g - sp.thrust_n / m_true);
            }
            z.abs()
        };
        assert!(settle(false) > 0.05, "{}", settle(false));
        assert!(settle(true) < 1e-3, "{}", settle(true));
    }

    #[test]
    fn sliding_mode_pushes_toward_the_reference_and_feeds_acceleration_forward() {
        let mut scenario = Scenario::default();
        let mut smc = SlidingMode::new(&scenario);
        let g = scenario.vehicle.gravity_m_s2;
        assert!(smc.step(&input([0.0, 0.0, -1.0])).thrust_n > scenario.vehicle.hover_thrust_n());
        assert!(smc.step(&input([1.0, 0.0, 0.0])).pitch_rad < 0.0);
        assert!(smc.step(&input([0.0, 1.0, 0.0])).roll_rad > 0.0);
        // On the surface with no error, the command is the reference acceleration's inverse.
        let on =
            LoopInput { ref_accel_m_s2: Vector3::new(0.5, -0.2, 0.0), tilt_cos: 1.0, ..LoopInput::default() };
        let sp = smc.step(&on);
        assert!((sp.pitch_rad + 0.5 / g).abs() < 1e-12 && (sp.roll_rad + 0.2 / g).abs() < 1e-12);
        scenario.smc.switching = Switching::BoundaryLayer;
        let mut smooth = SlidingMode::new(&scenario);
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
        let t = att.torques(0.1, -0.1, &Vector3::zeros(), &Vector3::zeros());
        assert!(t[0] > 0.0 && t[1] < 0.0 && t[2] == 0.0);
        assert_eq!(att.limit(2.0), 0.6);
        assert_eq!(att.limit(-2.0), -0.6);
    }
}
