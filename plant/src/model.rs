//! The rigid-body model of `SPEC.md` section 2: NED world frame, ZYX Euler angles, the "+" rotor
//! mixer with clipping, and the paper's forward-Euler step. Pure functions of (state, input, dt).
//! Vectors, the attitude's rotation and the inertia tensor are nalgebra's fixed-size types (on
//! the stack; a step allocates nothing).

use nalgebra::{Matrix3, Rotation3, Vector3};
use rlilc_contract::config::Vehicle;
use rlilc_contract::limits::{IMPLAUSIBLE_FACTOR, input_reach};

/// Physical parameters in the form the equations use.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    /// Mass m [kg].
    pub mass_kg: f64,
    /// Inertia tensor J [kg m^2]: diagonal (Jxx, Jyy, Jzz), the "+" frame's symmetry axes.
    pub inertia_kg_m2: Matrix3<f64>,
    /// Its inverse [1/(kg m^2)], computed once.
    pub inverse_inertia: Matrix3<f64>,
    /// Arm length d [m].
    pub arm_m: f64,
    /// Yaw coefficient kappa = C_m / C_T [m].
    pub yaw_coeff_m: f64,
    /// Largest force of one rotor [N].
    pub max_rotor_force_n: f64,
    /// Gravity [m/s^2].
    pub gravity_m_s2: f64,
}

impl Params {
    /// From the scenario's vehicle section.
    pub fn from_vehicle(v: &Vehicle) -> Self {
        Self {
            mass_kg: v.mass_kg,
            inertia_kg_m2: Matrix3::from_diagonal(&Vector3::new(v.jxx_kg_m2, v.jyy_kg_m2, v.jzz_kg_m2)),
            inverse_inertia: Matrix3::from_diagonal(&Vector3::new(
                1.0 / v.jxx_kg_m2,
                1.0 / v.jyy_kg_m2,
                1.0 / v.jzz_kg_m2,
            )),
            arm_m: v.arm_length_m,
            yaw_coeff_m: v.yaw_coeff_m(),
            max_rotor_force_n: v.max_rotor_force_n(),
            gravity_m_s2: v.gravity_m_s2,
        }
    }
}

/// The vehicle's state. Angular velocity is kept as Euler-angle rates (the paper's simplified
/// rotational model).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct BodyState {
    /// Position [m, NED].
    pub position_m: Vector3<f64>,
    /// Velocity [m/s, NED].
    pub velocity_m_s: Vector3<f64>,
    /// Roll phi, pitch theta, yaw psi [rad].
    pub attitude_rad: Vector3<f64>,
    /// Their rates [rad/s].
    pub rate_rad_s: Vector3<f64>,
}

impl BodyState {
    /// At rest at `position_m`, level.
    pub fn at_rest(position_m: [f64; 3]) -> Self {
        Self { position_m: position_m.into(), ..Self::default() }
    }

    /// The body-to-NED rotation of the attitude (ZYX: yaw, then pitch, then roll).
    pub fn rotation(&self) -> Rotation3<f64> {
        let [phi, theta, psi] = self.attitude_rad.into();
        Rotation3::from_euler_angles(phi, theta, psi)
    }
}

/// True when every input is finite and within [`IMPLAUSIBLE_FACTOR`] times what the rotors can
/// produce (`rlilc_contract::limits`, the bound the controller's feedforward keeps too): |U1| <=
/// 4 F, |U2|, |U3| <= F, |U4| <= 2 kappa F, with F the largest rotor force.
pub fn plausible(p: &Params, u: &[f64; 4]) -> bool {
    let limits = input_reach(IMPLAUSIBLE_FACTOR * p.max_rotor_force_n, p.yaw_coeff_m);
    u.iter().zip(limits).all(|(x, limit)| x.is_finite() && x.abs() <= limit)
}

/// Rotor forces from the control inputs U = (U1, U2, U3, U4), before clipping.
/// "+" layout: rotor 1 front (+x), 2 right (+y), 3 back, 4 left.
#[inline]
pub fn mix(u: &[f64; 4], yaw_coeff_m: f64) -> [f64; 4] {
    let (base, yaw) = (u[0] / 4.0, u[3] / (4.0 * yaw_coeff_m));
    [base + u[2] / 2.0 - yaw, base - u[1] / 2.0 + yaw, base - u[2] / 2.0 - yaw, base + u[1] / 2.0 + yaw]
}

/// Control inputs produced by rotor forces: U1 = sum F, U2 = F4 - F2, U3 = F1 - F3,
/// U4 = kappa (F2 + F4 - F1 - F3).
#[inline]
pub fn unmix(f: &[f64; 4], yaw_coeff_m: f64) -> [f64; 4] {
    [f[0] + f[1] + f[2] + f[3], f[3] - f[1], f[0] - f[2], yaw_coeff_m * (f[1] + f[3] - f[0] - f[2])]
}

/// Clips each rotor force to [0, max]; returns the number of rotors clipped.
#[inline]
pub fn clip_rotors(f: &mut [f64; 4], max_n: f64) -> u32 {
    let mut clipped = 0;
    for x in f.iter_mut() {
        if *x < 0.0 {
            *x = 0.0;
            clipped += 1;
        } else if *x > max_n {
            *x = max_n;
            clipped += 1;
        }
    }
    clipped
}

/// Time derivative of the state under (already clipped) inputs `u` and an acceleration
/// disturbance `w` [m/s^2]: `SPEC.md` section 2. Thrust acts along the body's -z axis; the
/// rotational model is Euler's equation on the Euler-angle rates (the paper's simplification):
/// J rate' = torque - rate x (J rate).
#[inline]
pub fn derivative(p: &Params, s: &BodyState, u: &[f64; 4], w: &Vector3<f64>) -> BodyState {
    let body_z = s.rotation() * Vector3::z();
    let torque_n_m = Vector3::new(p.arm_m * u[1], p.arm_m * u[2], u[3]);
    let rate = &s.rate_rad_s;
    BodyState {
        position_m: s.velocity_m_s,
        velocity_m_s: Vector3::z() * p.gravity_m_s2 - body_z * (u[0] / p.mass_kg) + w,
        attitude_rad: s.rate_rad_s,
        rate_rad_s: p.inverse_inertia * (torque_n_m - rate.cross(&(p.inertia_kg_m2 * rate))),
    }
}

/// One explicit (forward) Euler step, s[n+1] = s[n] + dt f(s[n], u[n]): the paper's integrator,
/// which makes thrust -> z a relative degree of exactly 2 samples.
#[inline]
pub fn euler_step(p: &Params, s: &BodyState, u: &[f64; 4], w: &Vector3<f64>, dt_s: f64) -> BodyState {
    let d = derivative(p, s, u, w);
    BodyState {
        position_m: s.position_m + d.position_m * dt_s,
        velocity_m_s: s.velocity_m_s + d.velocity_m_s * dt_s,
        attitude_rad: s.attitude_rad + d.attitude_rad * dt_s,
        rate_rad_s: s.rate_rad_s + d.rate_rad_s * dt_s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    fn params() -> Params {
        Params::from_vehicle(&Vehicle::default())
    }

    #[test]
    fn mixer_round_trips() {
        let p = params();
        let u = [14.715, 0.3, -0.2, 0.01];
        let back = unmix(&mix(&u, p.yaw_coeff_m), p.yaw_coeff_m);
        for i in 0..4 {
            assert_abs_diff_eq!(back[i], u[i], epsilon = 1e-12);
        }
    }

    #[test]
    fn mixer_signs_follow_the_plus_layout() {
        let p = params();
        // Positive U3 (pitch up) loads the front rotor, positive U2 (roll right) the left one.
        let f = mix(&[4.0, 0.0, 1.0, 0.0], p.yaw_coeff_m);
        assert!(f[0] > f[2]);
        let f = mix(&[4.0, 1.0, 0.0, 0.0], p.yaw_coeff_m);
        assert!(f[3] > f[1]);
    }

    #[test]
    fn clipping_counts_each_rotor() {
        let mut f = [-1.0, 5.0, 20.0, 3.0];
        assert_eq!(clip_rotors(&mut f, 11.05), 2);
        assert_eq!(f, [0.0, 5.0, 11.05, 3.0]);
    }

    #[test]
    fn hover_is_an_equilibrium() {
        let p = params();
        let s = BodyState::at_rest([0.0, 0.0, -120.0]);
        let d = derivative(&p, &s, &[p.mass_kg * p.gravity_m_s2, 0.0, 0.0, 0.0], &Vector3::zeros());
        assert_abs_diff_eq!(d.velocity_m_s[2], 0.0, epsilon = 1e-12);
        assert_abs_diff_eq!((p.mass_kg * p.gravity_m_s2 / (4.0 * 1.105e-5)).sqrt(), 576.99, epsilon = 0.01);
    }

    #[test]
    fn tilt_directions_in_ned() {
        let p = params();
        let hover = [p.mass_kg * p.gravity_m_s2, 0.0, 0.0, 0.0];
        let mut s = BodyState { attitude_rad: Vector3::new(0.0, 0.1, 0.0), ..BodyState::default() }; // nose up
        assert!(
            derivative(&p, &s, &hover, &Vector3::zeros()).velocity_m_s[0] < 0.0,
            "pitch up accelerates toward -x"
        );
        s.attitude_rad = Vector3::new(0.1, 0.0, 0.0); // roll right
        assert!(
            derivative(&p, &s, &hover, &Vector3::zeros()).velocity_m_s[1] > 0.0,
            "roll right accelerates toward +y"
        );
    }
}
