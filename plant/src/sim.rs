//! The simulated vehicle: the model plus seeded disturbances, measurement noise, iteration
//! bookkeeping and input validation. Transport-free: the plant process and the in-process twin
//! drive the same [`Simulator`], which is why they agree bit for bit.

use crate::model::{self, BodyState, Params};
use crate::physics::Physics;
use nalgebra::Vector3;
use rlilc_contract::config::{Noise, Scenario};
use rlilc_contract::random::{self, NoiseKey, NoiseStream, stream};
use rlilc_contract::trajectory;
use rlilc_contract::wire::{NO_COMMAND, State, state_flags};

/// What one step did besides integrating.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StepOutcome {
    /// Rotors whose force was clipped.
    pub clipped_rotors: u32,
    /// The inputs were NaN/infinite and the previous valid inputs were applied instead.
    pub rejected: bool,
}

/// The simulated quadrotor.
#[derive(Debug, Clone)]
pub struct Simulator {
    params: Params,
    noise: Noise,
    seed: u64,
    dt_s: f64,
    initial: BodyState,
    body: BodyState,
    iteration: u32,
    sample: u32,
    last_valid_inputs: [f64; 4],
    last_rotor_force_n: [f64; 4],
    last_flags: u32,
    /// A command was refused since the last step: flag it in the next state.
    rejection_pending: bool,
    saturation_count: u64,
    rejected_count: u64,
    /// The noise streams of the current iteration: position, velocity, fresh and repeating
    /// acceleration (x, y, z each, indexed by [`stream`]).
    noise_streams: [NoiseStream; 12],
    /// What the true vehicle has beyond the paper's model (`[plant]`, `[air]`); None: the model
    /// alone, exactly as the paper's equations.
    physics: Option<Box<Physics>>,
}

impl Simulator {
    /// A vehicle at rest at the start of the scenario's trajectory, iteration 0: the true
    /// vehicle (`[vehicle]` with `[plant]`'s changes, in `[air]`).
    pub fn new(scenario: &Scenario) -> Self {
        let params = Params::from_vehicle(&scenario.true_vehicle());
        let initial = BodyState::at_rest(trajectory::evaluate(&scenario.trajectory, 0.0).position_m);
        let hover = [params.mass_kg * params.gravity_m_s2, 0.0, 0.0, 0.0];
        Self {
            params,
            noise: scenario.noise.clone(),
            seed: scenario.seed,
            dt_s: scenario.timing.dt_s,
            initial,
            body: initial,
            iteration: 0,
            sample: 0,
            last_valid_inputs: hover,
            last_rotor_force_n: model::mix(&hover, params.yaw_coeff_m),
            last_flags: 0,
            rejection_pending: false,
            saturation_count: 0,
            rejected_count: 0,
            noise_streams: noise_streams(scenario.seed, &scenario.noise, 0),
            physics: Physics::new(scenario).map(|mut p| {
                p.reset(&hover, &initial, NoiseKey::of_run(scenario.seed, 0));
                Box::new(p)
            }),
        }
    }

    /// Back to the initial state (the identical-initial-condition assumption of ILC), starting
    /// `iteration` at sample 0 with the run's own noise, (scenario seed, `iteration`).
    pub fn reset(&mut self, iteration: u32) {
        self.reset_with_noise(iteration, NoiseKey::of_run(self.seed, iteration));
    }

    /// [`Self::reset`], drawing the noise of `noise` instead (a learner's evaluation flies the
    /// same realisations at any iteration of the run).
    pub fn reset_with_noise(&mut self, iteration: u32, noise: NoiseKey) {
        self.body = self.initial;
        // Nothing was applied to reach a reset state: it reports hover, as the first state does.
        let hover = [self.params.mass_kg * self.params.gravity_m_s2, 0.0, 0.0, 0.0];
        self.last_valid_inputs = hover;
        self.last_rotor_force_n = model::mix(&hover, self.params.yaw_coeff_m);
        self.iteration = iteration;
        self.noise_streams = noise_streams(noise.seed, &self.noise, noise.iteration);
        self.sample = 0;
        self.last_flags = 0;
        self.rejection_pending = false;
        if let Some(physics) = &mut self.physics {
            physics.reset(&hover, &self.body, noise);
        }
    }

    /// Back to `iteration`'s start, but from `body` instead of the initial state: replay starts
    /// each iteration from its recorded first state.
    pub fn reset_to(&mut self, iteration: u32, body: BodyState) {
        // Every iteration starts from the initial state; this one from `body` (the sensing
        // delay's past filled with it too).
        let initial = std::mem::replace(&mut self.initial, body);
        self.reset(iteration);
        self.initial = initial;
    }

    /// Screens a command's inputs before they are applied: false (refused: see [`Self::refuse`])
    /// for a NaN or infinite input, which must never be integrated, and for one beyond what the
    /// vehicle could ever produce ([`model::plausible`]).
    pub fn admit(&mut self, inputs: &[f64; 4]) -> bool {
        let plausible = model::plausible(&self.params, inputs);
        if !plausible {
            self.refuse();
        }
        plausible
    }

    /// Counts a refused command and flags [`state_flags::COMMAND_REJECTED`] in the next state
    /// (the plant process also refuses commands whose stamps do not fit).
    pub fn refuse(&mut self) {
        self.rejected_count += 1;
        self.rejection_pending = true;
    }

    /// The physical parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// Ground truth.
    pub fn body(&self) -> &BodyState {
        &self.body
    }

    /// Current iteration.
    pub fn iteration(&self) -> u32 {
        self.iteration
    }

    /// Current sample index within the iteration.
    pub fn sample(&self) -> u32 {
        self.sample
    }

    /// Rotor-force clip events so far.
    pub fn saturation_count(&self) -> u64 {
        self.saturation_count
    }

    /// Commands rejected so far.
    pub fn rejected_count(&self) -> u64 {
        self.rejected_count
    }

    /// Writes what the sensors see now into `state` (measurement noise drawn for this iteration
    /// and sample). Leaves the transport fields (`seq`, `published_ns`,
    /// `applied_command_seq`, `stale_periods`) and the plant-mode flags to the caller.
    pub fn observe(&mut self, state: &mut State) {
        let n = self.sample as u64;
        // The sensors report the truth of the sensing delay ago (the truth itself without one).
        let b = self.physics.as_ref().map_or(&self.body, |p| p.reported());
        state.iteration = self.iteration;
        state.sample = self.sample;
        state.time_s = self.sample as f64 * self.dt_s;
        for i in 0..3 {
            let pos_noise = self.noise_streams[stream::POSITION as usize + i].draw(n);
            let vel_noise = self.noise_streams[stream::VELOCITY as usize + i].draw(n);
            state.measured_position_m[i] = b.position_m[i] + pos_noise;
            state.measured_velocity_m_s[i] = b.velocity_m_s[i] + vel_noise;
        }
        state.true_position_m = self.body.position_m.into();
        state.true_velocity_m_s = self.body.velocity_m_s.into();
        state.attitude_rad = b.attitude_rad.into();
        state.attitude_rate_rad_s = b.rate_rad_s.into();
        state.rotor_force_n = self.last_rotor_force_n;
        state.saturation_count = self.saturation_count;
        state.flags = state_flags::GROUND_TRUTH | self.last_flags;
        state.applied_command_seq = NO_COMMAND;
    }

    /// Integrates one period under `inputs` (U1..U4): clips rotor forces, rejects non-finite
    /// inputs ([`Self::admit`]; the last valid ones are applied instead), adds the process
    /// disturbance of this iteration and sample, and advances the sample index.
    pub fn step(&mut self, inputs: &[f64; 4]) -> StepOutcome {
        let rejected = !self.admit(inputs);
        if !rejected {
            self.last_valid_inputs = *inputs;
        }
        if self.physics.is_some() {
            return self.step_true_vehicle(rejected);
        }
        let mut forces = model::mix(&self.last_valid_inputs, self.params.yaw_coeff_m);
        let clipped_rotors = model::clip_rotors(&mut forces, self.params.max_rotor_force_n);
        let applied = model::unmix(&forces, self.params.yaw_coeff_m);
        let w = self.disturbance();
        self.body = model::euler_step(&self.params, &self.body, &applied, &w, self.dt_s);
        self.finish_step(forces, clipped_rotors, rejected)
    }

    /// [`Self::step`] of a vehicle with [`Physics`]: the command delayed, the rotors' true
    /// coefficient and lag, drag and wind, the sensing delay.
    fn step_true_vehicle(&mut self, rejected: bool) -> StepOutcome {
        let mut physics = self.physics.take().expect("called with physics");
        let reaching = physics.delay_command(self.last_valid_inputs);
        let (forces, clipped_rotors) = physics.rotor_forces(&reaching);
        let applied = model::unmix(&forces, self.params.yaw_coeff_m);
        let w = self.disturbance() + physics.acceleration(&self.body, applied[0], self.params.mass_kg);
        self.body = model::euler_step(&self.params, &self.body, &applied, &w, self.dt_s);
        let outcome = self.finish_step(forces, clipped_rotors, rejected);
        physics.advance(self.sample as u64, &self.body);
        self.physics = Some(physics);
        outcome
    }

    /// The process disturbance of this sample, fresh and repeating [m/s^2].
    fn disturbance(&mut self) -> Vector3<f64> {
        let n = self.sample as u64;
        Vector3::from_fn(|i, _| {
            self.noise_streams[stream::ACCEL as usize + i].draw(n)
                + self.noise_streams[stream::REPEATING_ACCEL as usize + i].draw(n)
        })
    }

    /// After the body has moved: the next sample, and what its state reports of this step.
    fn finish_step(&mut self, forces: [f64; 4], clipped_rotors: u32, rejected: bool) -> StepOutcome {
        self.saturation_count += clipped_rotors as u64;
        self.sample += 1;
        self.last_rotor_force_n = forces;
        self.last_flags = if clipped_rotors > 0 { state_flags::SATURATED } else { 0 }
            | if self.rejection_pending { state_flags::COMMAND_REJECTED } else { 0 };
        self.rejection_pending = false;
        StepOutcome { clipped_rotors, rejected }
    }
}

/// The noise streams of iteration `iteration` (the repeating disturbance draws the same in
/// every iteration).
fn noise_streams(seed: u64, noise: &Noise, iteration: u32) -> [NoiseStream; 12] {
    std::array::from_fn(|k| {
        let s = k as u64;
        let (bound, it) = match s {
            _ if s >= stream::REPEATING_ACCEL => (noise.repeating_accel_m_s2, random::EVERY_ITERATION),
            _ if s >= stream::ACCEL => (noise.accel_m_s2, iteration as u64),
            _ if s >= stream::VELOCITY => (noise.velocity_m_s, iteration as u64),
            _ => (noise.position_m, iteration as u64),
        };
        NoiseStream::new(seed, s, it, bound)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    fn quiet() -> Scenario {
        Scenario {
            noise: Noise { position_m: 0.0, velocity_m_s: 0.0, accel_m_s2: 0.0, repeating_accel_m_s2: 0.0 },
            ..Scenario::default()
        }
    }

    fn hold(sim: &mut Simulator, u: [f64; 4], steps: usize) {
        for _ in 0..steps {
            sim.step(&u);
        }
    }

    #[test]
    fn ten_newtons_for_one_second() {
        // SPEC section 9: from hover at rest, U1 = 10 N for 1 s: Euler gives dz = 1.5560 m down.
        let mut sim = Simulator::new(&quiet());
        let z0 = sim.body().position_m[2];
        hold(&mut sim, [10.0, 0.0, 0.0, 0.0], 100);
        assert_abs_diff_eq!(sim.body().position_m[2] - z0, 1.5560, epsilon = 5e-5);
        // v_z = 100 dt (g - 10/m): the analytic value 3.1433 m/s, exact under Euler for velocity.
        assert_abs_diff_eq!(sim.body().velocity_m_s[2], 3.1433, epsilon = 5e-5);
    }

    #[test]
    fn pitch_force_for_half_a_second() {
        // SPEC section 9: U3 = 0.01 N for 0.5 s from rest: Euler theta = 0.015795 rad. Hover
        // thrust keeps every rotor force positive, so nothing is clipped.
        let mut sim = Simulator::new(&quiet());
        hold(&mut sim, [14.715, 0.0, 0.01, 0.0], 50);
        assert_abs_diff_eq!(sim.body().attitude_rad[1], 0.015795, epsilon = 5e-7);
        assert_eq!(sim.saturation_count(), 0);
    }

    #[test]
    fn thrust_impulse_reaches_z_two_samples_later() {
        // SPEC section 9: a unit impulse in U1 at n0 first changes z at n0 + 2, by -dt^2/m.
        let run = |impulse: bool| {
            let mut sim = Simulator::new(&quiet());
            let mut z = Vec::new();
            for n in 0..10 {
                z.push(sim.body().position_m[2]);
                let extra = if impulse && n == 3 { 1.0 } else { 0.0 };
                sim.step(&[14.715 + extra, 0.0, 0.0, 0.0]);
            }
            z
        };
        let (base, kicked) = (run(false), run(true));
        for n in 0..=4 {
            assert_eq!(base[n], kicked[n], "no change before n0 + 2 (n = {n})");
        }
        assert_abs_diff_eq!(kicked[5] - base[5], -0.01 * 0.01 / 1.5, epsilon = 1e-12);
    }

    #[test]
    fn a_true_vehicle_differs_from_the_model_in_exactly_the_set_terms() {
        // [plant] mass 2 kg: SPEC section 9's 10 N for 1 s with m = 2, dz = dt^2 4950 (g - 10/m).
        let mut truth = quiet();
        truth.plant.mass_kg = Some(2.0);
        let mut sim = Simulator::new(&truth);
        let z0 = sim.body().position_m[2];
        hold(&mut sim, [10.0, 0.0, 0.0, 0.0], 100);
        assert_abs_diff_eq!(
            sim.body().position_m[2] - z0,
            1e-4 * 4950.0 * (9.81 - 10.0 / 2.0),
            epsilon = 1e-9
        );
        // A command delay of 3 periods moves SPEC's thrust impulse from n0 + 2 to n0 + 5.
        let mut delayed = quiet();
        delayed.plant.command_delay_s = Some(0.03);
        let run = |scenario: &Scenario, impulse: bool| {
            let mut sim = Simulator::new(scenario);
            (0..12)
                .map(|n| {
                    let z = sim.body().position_m[2];
                    sim.step(&[14.715 + if impulse && n == 3 { 1.0 } else { 0.0 }, 0.0, 0.0, 0.0]);
                    z
                })
                .collect::<Vec<_>>()
        };
        let (base, kicked) = (run(&delayed, false), run(&delayed, true));
        assert_eq!(&base[..8], &kicked[..8], "nothing before n0 + 2 + 3");
        assert_abs_diff_eq!(kicked[8] - base[8], -0.01 * 0.01 / 1.5, epsilon = 1e-12);
        // A sensing delay of 2 periods: the state reports the body of two periods ago, the
        // ground truth is now.
        let mut late = quiet();
        late.plant.sensing_delay_s = 0.02;
        let mut sim = Simulator::new(&late);
        let mut st = State::default();
        let mut seen = Vec::new();
        for _ in 0..6 {
            sim.observe(&mut st);
            seen.push((st.measured_position_m[2], st.true_position_m[2]));
            sim.step(&[10.0, 0.0, 0.0, 0.0]);
        }
        for n in 2..6 {
            assert_eq!(seen[n].0, seen[n - 2].1, "sample {n}");
        }
    }

    #[test]
    fn non_finite_inputs_are_rejected_and_the_last_valid_held() {
        let mut sim = Simulator::new(&quiet());
        sim.step(&[14.715, 0.0, 0.0, 0.0]);
        let outcome = sim.step(&[f64::NAN, 0.0, 0.0, 0.0]);
        assert!(outcome.rejected);
        assert!(sim.body().position_m.iter().all(|x| x.is_finite()));
        assert_abs_diff_eq!(sim.body().velocity_m_s[2], 0.0, epsilon = 1e-12);
        assert_eq!(sim.rejected_count(), 1);
        let mut st = State::default();
        sim.observe(&mut st);
        assert_ne!(st.flags & state_flags::COMMAND_REJECTED, 0);
    }

    #[test]
    fn saturation_is_counted() {
        let mut sim = Simulator::new(&quiet());
        let outcome = sim.step(&[100.0, 0.0, 0.0, 0.0]);
        assert_eq!(outcome.clipped_rotors, 4);
        assert_eq!(sim.saturation_count(), 4);
        // Clipped to 4 x C_T w_max^2 = 44.2 N.
        assert_abs_diff_eq!(sim.body().velocity_m_s[2], 0.01 * (9.81 - 44.2 / 1.5), epsilon = 1e-9);
    }

    #[test]
    fn same_seed_same_noise_and_reset_restores_the_start() {
        let scenario = Scenario::default();
        let run = |sim: &mut Simulator| {
            let mut out = Vec::new();
            let mut st = State::default();
            for _ in 0..50 {
                sim.observe(&mut st);
                out.push(st.measured_position_m);
                sim.step(&[14.0, 0.01, -0.01, 0.0]);
            }
            out
        };
        let mut a = Simulator::new(&scenario);
        let first = run(&mut a);
        a.reset(0);
        assert_eq!(run(&mut a), first, "same iteration, same draws");
        a.reset(1);
        let second = run(&mut a);
        assert_ne!(second, first, "fresh draws in another iteration");
        a.reset_with_noise(7, NoiseKey { seed: scenario.seed, iteration: 0 });
        assert_eq!(run(&mut a), first, "iteration 7 with iteration 0's noise draws iteration 0's");
        assert_eq!(a.iteration(), 7);
        let mut other_seed = scenario.clone();
        other_seed.seed += 1;
        let mut b = Simulator::new(&other_seed);
        b.reset_with_noise(1, NoiseKey { seed: scenario.seed, iteration: 1 });
        assert_eq!(run(&mut b), second, "the key's seed, not the scenario's");
    }
}
