//! What a real vehicle has that the paper's model does not: rotor lag, command and sensing
//! delays, a thrust error, frame and rotor drag, wind and turbulence (`[plant]` and `[air]` of the
//! scenario, `docs/CONTROL.md` section "The plant that is not its model").
//!
//! The [`Simulator`](crate::sim::Simulator) holds one of these only when the scenario has one of
//! those sections; without them it runs the paper's model alone, exactly as before they existed.
//! Each term is a pure step of its own, tested against its closed form.

use crate::model::{self, BodyState};
use nalgebra::Vector3;
use rlilc_contract::config::{Scenario, delay_periods, rotor_lag_step};
use rlilc_contract::random::{EVERY_ITERATION, NoiseKey, NoiseStream, stream};

/// A uniform draw in [-sqrt 3, sqrt 3) has unit variance.
const UNIT_VARIANCE_BOUND: f64 = 1.732_050_807_568_877_2;

/// The true vehicle's extra terms and their state.
#[derive(Debug, Clone)]
pub struct Physics {
    /// Force produced per force commanded (C_T,true / C_T,model).
    thrust_gain: f64,
    /// The rotor controllers' clip, in commanded force: C_T,model w_max,true^2 [N].
    commanded_force_limit_n: f64,
    /// The model's yaw lever, with which the vehicle's mixer splits a command into rotor forces.
    mixer_yaw_coeff_m: f64,
    /// Per period, the fraction of the gap to the commanded force a rotor closes:
    /// 1 - exp(-dt / tau) (1: no lag).
    motor_step: f64,
    /// Rotor forces produced now [N].
    rotor_force_n: [f64; 4],
    /// Commands waiting to reach the rotors, oldest first at `delay_head` (a ring).
    command_delay: Vec<[f64; 4]>,
    delay_head: usize,
    /// Bodies of the last `sensing_delay` periods (a ring); a state reports the oldest.
    sensed: Vec<BodyState>,
    sensed_head: usize,
    /// The body a state reports now: the truth of the sensing delay ago.
    reported: BodyState,
    frame_drag_n_s_m: Vector3<f64>,
    rotor_drag_s_m: f64,
    thrust_offset_n: f64,
    air: Option<Air>,
}

/// Wind and its turbulence.
#[derive(Debug, Clone)]
struct Air {
    wind_m_s: Vector3<f64>,
    /// Standard deviations of the repeating and fresh parts [m/s].
    repeating_m_s: f64,
    fresh_m_s: f64,
    /// Gauss-Markov pole per period, exp(-dt / T), and its innovation's scale sqrt(1 - a^2).
    pole: f64,
    innovation: f64,
    /// Unit-variance processes, x y z: repeating, then fresh.
    gust: [f64; 6],
    streams: [NoiseStream; 6],
}

impl Air {
    fn new(scenario: &Scenario) -> Option<Self> {
        let a = &scenario.air;
        if a.is_still() {
            return None;
        }
        let pole = (-scenario.timing.dt_s / a.gust_time_constant_s).exp();
        Some(Self {
            wind_m_s: a.wind_m_s.into(),
            repeating_m_s: a.gust_m_s * a.gust_repeating_fraction.sqrt(),
            fresh_m_s: a.gust_m_s * (1.0 - a.gust_repeating_fraction).sqrt(),
            pole,
            innovation: (1.0 - pole * pole).sqrt(),
            gust: [0.0; 6],
            streams: gust_streams(NoiseKey::of_run(scenario.seed, 0)),
        })
    }

    /// Back to sample 0 with `noise`'s fresh turbulence: each process starts from a stationary
    /// draw (sample 0), so the first period is as gusty as any later one.
    fn reset(&mut self, noise: NoiseKey) {
        self.streams = gust_streams(noise);
        for (g, s) in self.gust.iter_mut().zip(&mut self.streams) {
            *g = s.draw(0);
        }
    }

    /// The air's velocity now [m/s, NED].
    fn velocity(&self) -> Vector3<f64> {
        self.wind_m_s
            + Vector3::from_fn(|i, _| self.repeating_m_s * self.gust[i] + self.fresh_m_s * self.gust[3 + i])
    }

    /// Advances the turbulence to sample `next`: g[n+1] = a g[n] + sqrt(1 - a^2) xi[n+1].
    fn advance(&mut self, next: u64) {
        for (g, s) in self.gust.iter_mut().zip(&mut self.streams) {
            *g = self.pole * *g + self.innovation * s.draw(next);
        }
    }
}

fn gust_streams(noise: NoiseKey) -> [NoiseStream; 6] {
    std::array::from_fn(|k| {
        let (id, iteration) = if k < 3 {
            (stream::REPEATING_GUST + k as u64, EVERY_ITERATION)
        } else {
            (stream::GUST + k as u64 - 3, noise.iteration as u64)
        };
        NoiseStream::new(noise.seed, id, iteration, UNIT_VARIANCE_BOUND)
    })
}

impl Physics {
    /// The terms of `scenario`'s true vehicle, or None when the plant is the model (no `[plant]`
    /// changes that act, still air): the simulator then runs the paper's model alone.
    pub fn new(scenario: &Scenario) -> Option<Self> {
        if scenario.terms_beyond_the_paper().is_empty() {
            return None;
        }
        let (model, truth, p) = (&scenario.vehicle, scenario.true_vehicle(), &scenario.plant);
        let dt = scenario.timing.dt_s;
        Some(Self {
            thrust_gain: truth.thrust_coeff / model.thrust_coeff,
            commanded_force_limit_n: model.thrust_coeff
                * truth.max_rotor_speed_rad_s
                * truth.max_rotor_speed_rad_s,
            mixer_yaw_coeff_m: model.yaw_coeff_m(),
            motor_step: rotor_lag_step(truth.motor_time_constant_s, dt),
            rotor_force_n: [0.0; 4],
            command_delay: vec![[0.0; 4]; delay_periods(truth.command_delay_s, dt)],
            delay_head: 0,
            sensed: vec![BodyState::default(); delay_periods(p.sensing_delay_s, dt)],
            sensed_head: 0,
            reported: BodyState::default(),
            frame_drag_n_s_m: p.frame_drag_n_s_m.into(),
            rotor_drag_s_m: p.rotor_drag_s_m,
            thrust_offset_n: p.thrust_offset_n,
            air: Air::new(scenario),
        })
    }

    /// Back to the start of an iteration: the rotors at `hover` (commanded inputs), every
    /// delayed command `hover`, every delayed measurement `body`, the turbulence of `noise`.
    pub fn reset(&mut self, hover: &[f64; 4], body: &BodyState, noise: NoiseKey) {
        self.rotor_force_n = self.produced(&model::mix(hover, self.mixer_yaw_coeff_m));
        self.command_delay.fill(*hover);
        self.delay_head = 0;
        self.sensed.fill(*body);
        self.sensed_head = 0;
        self.reported = *body;
        if let Some(air) = &mut self.air {
            air.reset(noise);
        }
    }

    /// The forces rotors asked for `commanded` produce, before their lag.
    fn produced(&self, commanded: &[f64; 4]) -> [f64; 4] {
        commanded.map(|f| f * self.thrust_gain)
    }

    /// The command that reaches the rotors this period: `command` itself without a delay, else
    /// the one sent `command_delay` periods ago (`command` joins the queue).
    pub fn delay_command(&mut self, command: [f64; 4]) -> [f64; 4] {
        if self.command_delay.is_empty() {
            return command;
        }
        let out = std::mem::replace(&mut self.command_delay[self.delay_head], command);
        self.delay_head = (self.delay_head + 1) % self.command_delay.len();
        out
    }

    /// Rotor forces after this period's commanded `inputs` (U1..U4): mixed with the model's
    /// lever, clipped where the rotor controllers clip, scaled by the true thrust coefficient,
    /// lagged. Returns (the produced forces, rotors clipped).
    pub fn rotor_forces(&mut self, inputs: &[f64; 4]) -> ([f64; 4], u32) {
        let mut commanded = model::mix(inputs, self.mixer_yaw_coeff_m);
        let clipped = model::clip_rotors(&mut commanded, self.commanded_force_limit_n);
        let target = self.produced(&commanded);
        if self.motor_step < 1.0 {
            for (f, t) in self.rotor_force_n.iter_mut().zip(target) {
                *f += self.motor_step * (t - *f);
            }
        } else {
            self.rotor_force_n = target;
        }
        (self.rotor_force_n, clipped)
    }

    /// The acceleration drag, wind and the thrust offset add to the paper's model [m/s^2] for
    /// `body` under total thrust `thrust_n` and mass `mass_kg`.
    pub fn acceleration(&self, body: &BodyState, thrust_n: f64, mass_kg: f64) -> Vector3<f64> {
        let airspeed = body.velocity_m_s - self.air_velocity();
        let thrust_axis = body.rotation() * Vector3::z();
        let in_rotor_plane = airspeed - thrust_axis * thrust_axis.dot(&airspeed);
        let drag_n = -self.frame_drag_n_s_m.component_mul(&airspeed)
            - in_rotor_plane * (self.rotor_drag_s_m * thrust_n);
        (drag_n - thrust_axis * self.thrust_offset_n) / mass_kg
    }

    /// After the step to sample `next`: the turbulence advances, and `body` joins the sensing
    /// delay ([`Self::reported`] is `body` itself without one).
    pub fn advance(&mut self, next: u64, body: &BodyState) {
        if let Some(air) = &mut self.air {
            air.advance(next);
        }
        self.reported = if self.sensed.is_empty() {
            *body
        } else {
            let oldest = std::mem::replace(&mut self.sensed[self.sensed_head], *body);
            self.sensed_head = (self.sensed_head + 1) % self.sensed.len();
            oldest
        };
    }

    /// The body a state reports now: the truth of the sensing delay ago.
    pub fn reported(&self) -> &BodyState {
        &self.reported
    }

    /// The air's velocity now [m/s, NED] (still air: zero).
    pub fn air_velocity(&self) -> Vector3<f64> {
        self.air.as_ref().map_or_else(Vector3::zeros, Air::velocity)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;
    use rlilc_contract::config::Scenario;

    fn scenario(toml: &str) -> Scenario {
        Scenario::from_toml(toml, "test").unwrap()
    }

    fn physics(toml: &str) -> Physics {
        let s = scenario(toml);
        let mut p = Physics::new(&s).expect("extras");
        let hover = [s.vehicle.hover_thrust_n(), 0.0, 0.0, 0.0];
        p.reset(&hover, &BodyState::default(), NoiseKey::of_run(s.seed, 0));
        p
    }

    #[test]
    fn nothing_set_nothing_added() {
        assert!(Physics::new(&Scenario::default()).is_none());
        // A [plant] that only restates the model is the model.
        assert!(Physics::new(&scenario("[plant]\nmass_kg = 1.5\n")).is_none());
    }

    #[test]
    fn rotor_lag_is_the_sampled_first_order_step() {
        let mut p = physics("[plant]\nmotor_time_constant_s = 0.05\n");
        let hover = 1.5 * 9.81;
        let step = hover + 4.0;
        for n in 1..=20 {
            let (f, _) = p.rotor_forces(&[step, 0.0, 0.0, 0.0]);
            // f(n) = target + (f0 - target) exp(-n dt / tau), per rotor (a quarter of U1).
            let expected = (step + (hover - step) * (-(n as f64) * 0.01 / 0.05).exp()) / 4.0;
            assert_abs_diff_eq!(f[0], expected, epsilon = 1e-12);
        }
    }

    #[test]
    fn a_command_reaches_the_rotors_exactly_the_delay_later() {
        let mut p = physics("[plant]\ncommand_delay_s = 0.04\n");
        let hover = [1.5 * 9.81, 0.0, 0.0, 0.0];
        let out: Vec<f64> = (0..8).map(|n| p.delay_command([n as f64, 0.0, 0.0, 0.0])[0]).collect();
        assert_eq!(&out[..4], &[hover[0]; 4], "hover until the first command arrives");
        assert_eq!(&out[4..], &[0.0, 1.0, 2.0, 3.0]);
    }

    #[test]
    fn measurements_report_the_body_the_sensing_delay_ago() {
        let mut p = physics("[plant]\nsensing_delay_s = 0.02\n");
        let body = |x: f64| BodyState::at_rest([x, 0.0, 0.0]);
        let seen: Vec<f64> = (1..=5)
            .map(|n| {
                p.advance(n, &body(n as f64));
                p.reported().position_m[0]
            })
            .collect();
        assert_eq!(seen, [0.0, 0.0, 1.0, 2.0, 3.0]);
    }

    #[test]
    fn the_true_thrust_coefficient_scales_every_rotor() {
        let mut p = physics("[plant]\nthrust_coeff = 1.326e-5\n");
        let (f, _) = p.rotor_forces(&[12.0, 0.0, 0.0, 0.0]);
        assert_abs_diff_eq!(f[2], 3.0 * 1.326e-5 / 1.105e-5, epsilon = 1e-12);
    }

    #[test]
    fn frame_drag_opposes_the_airspeed() {
        let p = physics("[plant]\nframe_drag_n_s_m = [0.3, 0.4, 0.5]\n[air]\nwind_m_s = [2.0, 0.0, 0.0]\n");
        let body = BodyState { velocity_m_s: Vector3::new(1.0, 1.0, -1.0), ..BodyState::default() };
        let a = p.acceleration(&body, 14.715, 1.5);
        // Airspeed (1 - 2, 1, -1): F = -c (v - w).
        assert_abs_diff_eq!(a, Vector3::new(0.3 / 1.5, -0.4 / 1.5, 0.5 / 1.5), epsilon = 1e-12);
    }

    #[test]
    fn rotor_drag_acts_in_the_rotor_plane_in_proportion_to_thrust() {
        let p = physics("[plant]\nrotor_drag_s_m = 0.01\n");
        let body = BodyState { velocity_m_s: Vector3::new(3.0, 0.0, 2.0), ..BodyState::default() };
        let a = p.acceleration(&body, 15.0, 1.5);
        // Level: the rotor plane is horizontal, so the climb rate adds no drag.
        assert_abs_diff_eq!(a, Vector3::new(-0.01 * 15.0 * 3.0 / 1.5, 0.0, 0.0), epsilon = 1e-12);
    }

    #[test]
    fn a_thrust_offset_lifts_along_the_thrust_axis() {
        let p = physics("[plant]\nthrust_offset_n = 1.5\n");
        let a = p.acceleration(&BodyState::default(), 14.715, 1.5);
        assert_abs_diff_eq!(a, Vector3::new(0.0, 0.0, -1.0), epsilon = 1e-12);
    }

    #[test]
    fn turbulence_has_its_variance_and_correlation_time_and_its_repeating_part_repeats() {
        let toml = "[plant]\nframe_drag_n_s_m = [0.3, 0.3, 0.3]\n[air]\ngust_m_s = 2.0\ngust_time_constant_s = 0.5\n\
                    gust_repeating_fraction = 0.25\n";
        let s = scenario(toml);
        let mut p = Physics::new(&s).unwrap();
        let flight = |p: &mut Physics, iteration: u32| {
            p.reset(&[14.715, 0.0, 0.0, 0.0], &BodyState::default(), NoiseKey::of_run(1, iteration));
            let body = BodyState::default();
            (0..60_000u64)
                .map(|n| {
                    let v = p.air_velocity();
                    p.advance(n + 1, &body);
                    (v[0], p.air.as_ref().unwrap().gust[0])
                })
                .collect::<Vec<_>>()
        };
        let (a, b) = (flight(&mut p, 0), flight(&mut p, 1));
        let var = a.iter().map(|(v, _)| v * v).sum::<f64>() / a.len() as f64;
        assert!((var / 4.0 - 1.0).abs() < 0.1, "variance {var}, set 4");
        // Correlation at one time constant (50 periods): exp(-1).
        let lag = 50;
        let corr = a.windows(lag + 1).map(|w| w[0].0 * w[lag].0).sum::<f64>() / (a.len() - lag) as f64 / var;
        assert!((corr - (-1.0f64).exp()).abs() < 0.06, "correlation {corr}");
        assert_eq!(a.iter().map(|x| x.1).collect::<Vec<_>>(), b.iter().map(|x| x.1).collect::<Vec<_>>());
        assert_ne!(a[100].0, b[100].0, "the fresh part differs between iterations");
    }
}
