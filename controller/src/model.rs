//! The controller's internal model of its own closed loop: how a unit of feedforward on each
//! channel moves the tracking error, sample by sample (the Markov parameters h_c(j)).
//!
//! The model-based learning law and the convergence certificate are built on it. It is computed,
//! not measured: the controller's own feedback law ([`Pid`] and [`AttitudeLoop`], the same code
//! that flies) closed around the vehicle linearized at hover (small angles, yaw 0, thrust m g),
//! integrated with the plant's forward Euler at the scenario's dt. The controller never sees the
//! plant's code: what it knows of the vehicle is the scenario's `[vehicle]` section, as a
//! controller of a real vehicle knows its nominal parameters. `twin/tests/learning.rs` checks
//! the model against an impulse flown on the nonlinear simulator.

use crate::feedback::{AttitudeLoop, LoopInput, Pid};
use nalgebra::Vector3;
use rlilc_contract::config::{Plant, Scenario, delay_periods, rotor_lag_step};

/// The longest impulse response kept [s]: the slowest default loop (horizontal, zeta 0.9,
/// omega 1 rad/s) has decayed below 1e-6 of its peak well before.
const MAX_RESPONSE_S: f64 = 15.0;

/// Responses are cut where every later sample is below this fraction of the peak.
const TAIL_FRACTION: f64 = 1e-7;

/// The closed loop's impulse responses, one per feedforward channel (thrust, pitch, roll).
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoopModel {
    /// `markov[c][j]`: the error on channel c's axis j samples after a unit feedforward impulse on
    /// channel c [m per N for thrust, m per rad for pitch and roll]. `markov[c][0]` is 0: no input
    /// moves the position it is computed from.
    pub markov: [Vec<f64>; 3],
    /// Sample period [s].
    pub dt_s: f64,
}

impl ClosedLoopModel {
    /// The model of `scenario`'s PID loop (the feedback every learning law flies on), closed
    /// around the controller's model of the vehicle, `[vehicle]`.
    pub fn new(scenario: &Scenario) -> Self {
        Self::of(scenario, &LinearPlant::model(scenario))
    }

    /// The same loop closed around `plant` instead: what the learning law meets on a vehicle that
    /// is not its model (the certificate of the real plant).
    pub fn of(scenario: &Scenario, plant: &LinearPlant) -> Self {
        let dt = scenario.timing.dt_s;
        let max_len = ((MAX_RESPONSE_S / dt).round() as usize).min(scenario.horizon_samples() + 1).max(1);
        let markov = std::array::from_fn(|c| {
            let mut h = impulse_response(scenario, plant, c, max_len);
            let peak = h.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let keep = h.iter().rposition(|v| v.abs() > TAIL_FRACTION * peak).map_or(1, |i| i + 1);
            h.truncate(keep.max(1));
            h
        });
        Self { markov, dt_s: dt }
    }

    /// The first sample a feedforward impulse reaches (the channel's relative degree).
    pub fn relative_degree(&self, channel: usize) -> usize {
        self.markov[channel].iter().position(|&v| v != 0.0).unwrap_or(self.markov[channel].len())
    }

    /// The loop settles: every response is finite and its last tenth is below a hundredth of its
    /// peak. False when the feedback is unstable on the vehicle it was closed around (a delay or
    /// inertia beyond what its gains tolerate): no learning law can converge there.
    pub fn decays(&self) -> bool {
        self.markov.iter().all(|h| {
            let peak = h.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let tail = h[h.len() - h.len().div_ceil(10)..].iter().fold(0.0f64, |m, v| m.max(v.abs()));
            peak.is_finite() && tail <= 1e-2 * peak
        })
    }

    /// The steady-state error per unit of constant feedforward (the sum of the Markov
    /// parameters; 0 when the loop integrates).
    pub fn dc_gain(&self, channel: usize) -> f64 {
        self.markov[channel].iter().sum()
    }
}

/// A vehicle linearized at hover, as the lifted model needs it: the model's `[vehicle]`, or a
/// true vehicle (`[plant]`, a corner of `[uncertainty]`).
#[derive(Debug, Clone, PartialEq)]
pub struct LinearPlant {
    /// Mass [kg].
    pub mass_kg: f64,
    /// Roll inertia [kg m^2].
    pub jxx_kg_m2: f64,
    /// Pitch inertia [kg m^2].
    pub jyy_kg_m2: f64,
    /// Arm length [m].
    pub arm_m: f64,
    /// Force produced per force commanded (true over model thrust coefficient).
    pub thrust_gain: f64,
    /// Rotor lag per period: 1 - exp(-dt / tau) (1: none).
    pub motor_step: f64,
    /// Periods from command to rotors.
    pub command_delay: usize,
    /// Periods by which measurements are late.
    pub sensing_delay: usize,
    /// Frame drag per NED axis [N s/m].
    pub frame_drag_n_s_m: [f64; 3],
    /// Rotor drag at hover thrust, horizontal [N s/m] (k m g).
    pub rotor_drag_n_s_m: f64,
}

impl LinearPlant {
    /// What the controller knows: `[vehicle]`, its rotor lag and command delay included.
    pub fn model(scenario: &Scenario) -> Self {
        Self::of(scenario, &Plant::default())
    }

    /// The true vehicle of `plant` (a `[plant]` section over the model).
    pub fn of(scenario: &Scenario, plant: &Plant) -> Self {
        let (model, truth, dt) = (&scenario.vehicle, plant.vehicle(&scenario.vehicle), scenario.timing.dt_s);
        Self {
            mass_kg: truth.mass_kg,
            jxx_kg_m2: truth.jxx_kg_m2,
            jyy_kg_m2: truth.jyy_kg_m2,
            arm_m: truth.arm_length_m,
            thrust_gain: truth.thrust_coeff / model.thrust_coeff,
            motor_step: rotor_lag_step(truth.motor_time_constant_s, dt),
            command_delay: delay_periods(truth.command_delay_s, dt),
            sensing_delay: delay_periods(plant.sensing_delay_s, dt),
            frame_drag_n_s_m: plant.frame_drag_n_s_m,
            rotor_drag_n_s_m: plant.rotor_drag_s_m * truth.hover_thrust_n(),
        }
    }

    /// Terms beyond the paper's rigid body (lag, delays, drag, a thrust error).
    fn has_extras(&self) -> bool {
        self.thrust_gain != 1.0
            || self.motor_step != 1.0
            || self.command_delay > 0
            || self.sensing_delay > 0
            || self.frame_drag_n_s_m.iter().any(|&c| c > 0.0)
            || self.rotor_drag_n_s_m > 0.0
    }
}

/// Deviation from hover of the linearized vehicle: position, velocity, attitude (roll, pitch)
/// and their rates.
#[derive(Debug, Clone, Copy, Default)]
struct Deviation {
    position_m: Vector3<f64>,
    velocity_m_s: Vector3<f64>,
    attitude_rad: [f64; 2],
    rate_rad_s: [f64; 2],
}

/// Error e = -position on `channel`'s axis, as the controller measures it, after a unit impulse
/// of feedforward `channel` at sample 0, through the controller's own loop closed around `plant`,
/// for `len` samples.
fn impulse_response(scenario: &Scenario, plant: &LinearPlant, channel: usize, len: usize) -> Vec<f64> {
    let g = scenario.vehicle.gravity_m_s2;
    let (m, dt) = (plant.mass_kg, scenario.timing.dt_s);
    let mut pid = Pid::new(scenario);
    let attitude = AttitudeLoop::new(scenario);
    let bias = scenario.u1_bias_n();
    let delay = scenario.pid.feedback_delay_samples == 1;
    let axis = [2, 0, 1][channel];
    let extras = plant.has_extras();
    let mut s = Deviation::default();
    let mut delayed: Option<LoopInput> = None;
    // The measurements of the last `sensing_delay` samples, and the commands on their way to the
    // rotors (rings), and what the rotors produce (thrust, roll and pitch torque inputs).
    let mut sensed = vec![Deviation::default(); plant.sensing_delay];
    let mut commands = vec![[0.0f64; 3]; plant.command_delay];
    let mut produced = [0.0f64; 3];
    let mut out = Vec::with_capacity(len);
    for n in 0..len {
        let measured =
            if sensed.is_empty() { s } else { std::mem::replace(&mut sensed[n % plant.sensing_delay], s) };
        out.push(-measured.position_m[axis]);
        // The controller's step (`Controller::step`), with reference 0.
        let now = LoopInput {
            error_m: -measured.position_m,
            error_rate_m_s: -measured.velocity_m_s,
            tilt_cos: 1.0,
            ..LoopInput::default()
        };
        let input = if delay { delayed.unwrap_or(now) } else { now };
        delayed = Some(now);
        let sp = pid.step(&input);
        let mut ff = [0.0; 3];
        if n == 0 {
            ff[channel] = 1.0;
        }
        // Deviations from hover: the thrust the loop adds to its bias, the set-points as flown.
        let thrust_n = sp.thrust_n - bias + ff[0];
        let (pitch_sp, roll_sp) = (sp.pitch_rad + ff[1], sp.roll_rad + ff[2]);
        let attitude_rad = Vector3::new(measured.attitude_rad[0], measured.attitude_rad[1], 0.0);
        let rate = Vector3::new(measured.rate_rad_s[0], measured.rate_rad_s[1], 0.0);
        let [u2, u3, _] = attitude.torques(roll_sp, pitch_sp, &attitude_rad, &rate);
        // The plant's equations (`plant::model::derivative`) linearized at hover, forward Euler;
        // with the true vehicle's extras (`plant::physics`) where it has them.
        let [roll, pitch] = s.attitude_rad;
        let (thrust_n, u2, u3, drag) = if extras {
            let command = [thrust_n, u2, u3];
            let reaching = if commands.is_empty() {
                command
            } else {
                std::mem::replace(&mut commands[n % plant.command_delay], command)
            };
            for (p, r) in produced.iter_mut().zip(reaching) {
                *p += plant.motor_step * (plant.thrust_gain * r - *p);
            }
            let c = plant.frame_drag_n_s_m;
            let k = plant.rotor_drag_n_s_m;
            let v = s.velocity_m_s;
            let drag = Vector3::new(-(c[0] + k) * v[0], -(c[1] + k) * v[1], -c[2] * v[2]) / m;
            (produced[0], produced[1], produced[2], drag)
        } else {
            (thrust_n, u2, u3, Vector3::zeros())
        };
        let accel = Vector3::new(-g * pitch, g * roll, -thrust_n / m);
        let angular = [plant.arm_m * u2 / plant.jxx_kg_m2, plant.arm_m * u3 / plant.jyy_kg_m2];
        s.position_m += s.velocity_m_s * dt;
        if extras {
            s.velocity_m_s += (accel + drag) * dt;
        } else {
            s.velocity_m_s += accel * dt;
        }
        for i in 0..2 {
            s.attitude_rad[i] += dt * s.rate_rad_s[i];
            s.rate_rad_s[i] += dt * angular[i];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    #[test]
    fn relative_degrees_follow_forward_euler() {
        let model = ClosedLoopModel::new(&Scenario::default());
        // Thrust -> velocity -> position: 2 samples; pitch set-point -> rate -> angle -> velocity
        // -> position: 4.
        assert_eq!(model.relative_degree(0), 2);
        assert_eq!(model.relative_degree(1), 4);
        assert_eq!(model.relative_degree(2), 4);
    }

    #[test]
    fn first_markov_parameters_are_the_integrator_chain() {
        let s = Scenario::default();
        let model = ClosedLoopModel::new(&s);
        let (dt, m, g) = (s.timing.dt_s, s.vehicle.mass_kg, s.vehicle.gravity_m_s2);
        // +1 N lifts the vehicle (-z in NED), so the error p_d - y grows by dt^2/m.
        assert_abs_diff_eq!(model.markov[0][2], dt * dt / m, epsilon = 1e-15);
        // +1 rad of pitch set-point tilts the nose up: toward -x, the error grows.
        let ka = s.pid.attitude_kp;
        assert_abs_diff_eq!(model.markov[1][4], g * ka * dt.powi(4), epsilon = 1e-15);
        // +1 rad of roll moves toward +y: the error falls.
        assert_abs_diff_eq!(model.markov[2][4], -g * ka * dt.powi(4), epsilon = 1e-15);
    }

    #[test]
    fn a_proportional_loop_holds_the_dc_inverse() {
        // No integrator by default: a constant feedforward F leaves a steady error F / (m kpz) on
        // z and theta g / kpxy on x, the inverses of the normalized law's DC scale.
        let s = Scenario::default();
        let model = ClosedLoopModel::new(&s);
        assert_abs_diff_eq!(model.dc_gain(0), 1.0 / (s.vehicle.mass_kg * s.pid.kpz), epsilon = 1e-6);
        assert_abs_diff_eq!(model.dc_gain(1), s.vehicle.gravity_m_s2 / s.pid.kpxy, epsilon = 1e-5);
        assert!(model.markov.iter().all(|h| h.len() < 1501), "responses decay within 15 s");
    }
}
