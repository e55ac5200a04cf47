//! The scenario: one TOML file (or none: the defaults are compiled in) that every process reads.
//!
//! Two stages, as in ripgrep's flags: the raw [`Scenario`] is what serde reads (unknown keys are
//! an error that names the key), and [`Scenario::validate`] checks every value and names the key
//! of the first bad one. Processes only ever see a validated scenario. Defaults are the paper's
//! values where the paper gives one (Table 1, Table 2, Table 3) and the documented choices of
//! `docs/CONTROL.md` where it does not (PID gains, noise, filter).

use serde::{Deserialize, Serialize};
use std::path::Path;

/// A config that could not be read or failed validation.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read scenario file {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// Not valid TOML, or a key the scenario does not have, or a value of the wrong type.
    #[error("invalid scenario {origin}: {message}")]
    Parse {
        /// File name, or "(built-in)" / "(override)".
        origin: String,
        /// The parser's message, which names the key and its line.
        message: String,
    },
    /// A value out of its allowed range.
    #[error("invalid value for `{key}`: {message}")]
    Value {
        /// Dotted key, e.g. `vehicle.mass_kg`.
        key: &'static str,
        /// What is wrong and what is allowed.
        message: String,
    },
}

/// The whole scenario. Every section has defaults; an empty file is the default scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// Seed of every random draw (noise). Same seed, same run, bit for bit.
    pub seed: u64,
    /// What to fly, for how many iterations.
    pub run: Run,
    /// The vehicle (paper Table 1).
    pub vehicle: Vehicle,
    /// The reference trajectory.
    pub trajectory: Trajectory,
    /// Disturbances and measurement noise.
    pub noise: Noise,
    /// PID feedback gains.
    pub pid: Pid,
    /// PD-type iterative learning feedforward.
    pub ilc: Ilc,
    /// Sliding-mode baseline.
    pub smc: Smc,
    /// Q-learning tuner of the ILC gains (paper Table 2).
    pub rl: Rl,
    /// Clock and waiting strategies.
    pub timing: Timing,
}

impl Default for Scenario {
    fn default() -> Self {
        Self {
            seed: 1,
            run: Run::default(),
            vehicle: Vehicle::default(),
            trajectory: Trajectory::default(),
            noise: Noise::default(),
            pid: Pid::default(),
            ilc: Ilc::default(),
            smc: Smc::default(),
            rl: Rl::default(),
            timing: Timing::default(),
        }
    }
}

/// What the controller flies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Run {
    /// Control law: `pid`, `ilc` or `smc`.
    pub method: crate::wire::Method,
    /// Iterations (trials) of the trajectory to fly.
    pub iterations: u32,
}

impl Default for Run {
    fn default() -> Self {
        Self { method: crate::wire::Method::Ilc, iterations: 10 }
    }
}

/// Vehicle parameters (paper Table 1) and the rotor limit the paper does not give.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Vehicle {
    /// Mass m [kg]. Paper: 1.5.
    pub mass_kg: f64,
    /// Roll inertia Jxx [kg m^2]. Paper: 1.745e-2.
    pub jxx_kg_m2: f64,
    /// Pitch inertia Jyy [kg m^2]. Paper: 1.745e-2.
    pub jyy_kg_m2: f64,
    /// Yaw inertia Jzz [kg m^2]. Paper: 3.175e-2.
    pub jzz_kg_m2: f64,
    /// Arm length d [m]. Paper: 0.225.
    pub arm_length_m: f64,
    /// Thrust coefficient C_T [N/(rad/s)^2]. Paper: 1.105e-5.
    pub thrust_coeff: f64,
    /// Reaction-torque coefficient C_m [N m/(rad/s)^2]. Paper: 1.489e-7.
    pub moment_coeff: f64,
    /// Largest rotor speed [rad/s]; rotor forces are clipped to [0, C_T w_max^2].
    /// Not in the paper: 1000 rad/s gives thrust-to-weight 3.
    pub max_rotor_speed_rad_s: f64,
    /// Gravity g [m/s^2].
    pub gravity_m_s2: f64,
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
}

/// Shape of the reference trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrajectoryKind {
    /// The paper's landing from 120 m (SPEC section 3).
    Landing,
    /// Hold the start point.
    Hover,
    /// Horizontal circle at constant altitude, speed ramped up smoothly.
    Circle,
    /// Horizontal figure-eight (lemniscate of Gerono), speed ramped up smoothly.
    FigureEight,
}

/// The reference trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Trajectory {
    /// `landing` (paper), `hover`, `circle` or `figure-eight`.
    pub kind: TrajectoryKind,
    /// Length of one iteration [s]. Paper: 60.
    pub duration_s: f64,
    /// Altitude of hover/circle/figure-eight (z = -altitude) [m].
    pub altitude_m: f64,
    /// Radius of the circle, half-width of the figure-eight [m].
    pub radius_m: f64,
    /// Time of one lap at full speed [s].
    pub lap_period_s: f64,
    /// Time constant of the smooth speed ramp at the start [s].
    pub ramp_s: f64,
}

impl Default for Trajectory {
    fn default() -> Self {
        Self {
            kind: TrajectoryKind::Landing,
            duration_s: 60.0,
            altitude_m: 120.0,
            radius_m: 5.0,
            lap_period_s: 12.0,
            ramp_s: 2.0,
        }
    }
}

/// Bounded random disturbances (uniform), seeded by [`Scenario::seed`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Noise {
    /// Measurement noise on each position axis: uniform in +-a [m].
    pub position_m: f64,
    /// Measurement noise on each velocity axis: uniform in +-a_v [m/s].
    pub velocity_m_s: f64,
    /// Process disturbance on each acceleration axis, fresh every iteration: uniform in +-b [m/s^2].
    pub accel_m_s2: f64,
    /// Repeating process disturbance, drawn once per seed and identical in every iteration
    /// (what ILC can learn): uniform in +-b_r [m/s^2].
    pub repeating_accel_m_s2: f64,
}

impl Default for Noise {
    fn default() -> Self {
        Self { position_m: 0.002, velocity_m_s: 0.002, accel_m_s2: 0.02, repeating_accel_m_s2: 0.0 }
    }
}

/// Thrust bias of the altitude loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ThrustBias {
    /// The paper's initial U1 = 10 N (Table 3), below the weight: the vehicle sags at first.
    Paper,
    /// The weight m g: hover at the start.
    Hover,
}

/// PID feedback (SPEC section 4). Position gains act on e = p_d - y.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Pid {
    /// Altitude proportional gain k_pz [1/s^2].
    pub kpz: f64,
    /// Altitude integral gain k_iz [1/s^3].
    pub kiz: f64,
    /// Altitude derivative gain k_dz [1/s].
    pub kdz: f64,
    /// Horizontal proportional gain k_pxy [1/s^2].
    pub kpxy: f64,
    /// Horizontal integral gain k_ixy [1/s^3].
    pub kixy: f64,
    /// Horizontal derivative gain k_dxy [1/s].
    pub kdxy: f64,
    /// Attitude angle gain k_a [1/s^2].
    pub attitude_kp: f64,
    /// Attitude rate gain k_w [1/s].
    pub attitude_kd: f64,
    /// Yaw angle gain [1/s^2].
    pub yaw_kp: f64,
    /// Yaw rate gain [1/s].
    pub yaw_kd: f64,
    /// Largest commanded pitch/roll [rad].
    pub max_tilt_rad: f64,
    /// Thrust bias: `paper` (10 N) or `hover` (m g). Every "% of initial error" depends on it.
    pub u1_bias: ThrustBias,
    /// Samples of delay on the position error: 1 = the paper's e(t-1), 0 = none.
    pub feedback_delay_samples: u32,
}

impl Default for Pid {
    fn default() -> Self {
        Self {
            kpz: 4.0,
            kiz: 0.0,
            kdz: 4.0,
            kpxy: 1.0,
            kixy: 0.0,
            kdxy: 1.8,
            attitude_kp: 100.0,
            attitude_kd: 20.0,
            yaw_kp: 25.0,
            yaw_kd: 10.0,
            max_tilt_rad: 0.6,
            u1_bias: ThrustBias::Paper,
            feedback_delay_samples: 1,
        }
    }
}

impl Pid {
    /// The thrust bias in newtons for a given vehicle.
    pub fn u1_bias_n(&self, vehicle: &Vehicle) -> f64 {
        match self.u1_bias {
            ThrustBias::Paper => PAPER_INITIAL_THRUST_N,
            ThrustBias::Hover => vehicle.hover_thrust_n(),
        }
    }
}

/// The paper's initial U1 (Table 3) [N].
pub const PAPER_INITIAL_THRUST_N: f64 = 10.0;

/// How the ILC learning gains are scaled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum IlcMode {
    /// The paper literally: L_P = K_P, L_D = K_D on every channel, no Q-filter.
    Faithful,
    /// K_P, K_D multiply each loop's DC inverse (m k_pz [N/m], k_pxy/g [rad/m]); zero-phase Q-filter.
    Normalized,
}

/// How the D term of the learning law is formed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum IlcForm {
    /// e(n+lead) - e(n+lead-1): K_D in the units of K_P (Bristow's survey).
    Difference,
    /// (e(n+lead) - e(n+lead-1)) / dt: K_D in seconds.
    Derivative,
}

/// PD-type ILC (SPEC section 5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ilc {
    /// `normalized` (recommended) or `faithful` (the paper's raw gains, no filter).
    pub mode: IlcMode,
    /// Proportional learning gain K_P.
    pub kp: f64,
    /// Derivative learning gain K_D.
    pub kd: f64,
    /// `difference` or `derivative` form of the D term.
    pub form: IlcForm,
    /// Lead of the thrust channel [samples]. Paper: 2 (the relative degree under forward Euler).
    pub lead_z: u32,
    /// Lead of the pitch and roll channels [samples]. Paper: 2.
    pub lead_xy: u32,
    /// Cut-off of the zero-phase Q-filter (normalized mode; 0 disables it) [Hz].
    pub q_cutoff_hz: f64,
    /// An iteration whose total error exceeds this factor times the first's marks the run diverged.
    pub divergence_factor: f64,
}

impl Default for Ilc {
    fn default() -> Self {
        Self {
            mode: IlcMode::Normalized,
            kp: 1.0,
            kd: 0.0,
            form: IlcForm::Difference,
            lead_z: 2,
            lead_xy: 2,
            q_cutoff_hz: 0.2,
            divergence_factor: 20.0,
        }
    }
}

/// The switching function of the sliding-mode controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Switching {
    /// sign(s): chatters, as the paper reports.
    Sign,
    /// sat(s / Phi): boundary layer of width Phi.
    BoundaryLayer,
}

/// Sliding-mode baseline (SPEC section 6). It uses the reference acceleration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Smc {
    /// Surface slope lambda in s = de + lambda e [1/s].
    pub lambda: f64,
    /// Switching gain k [m/s^2].
    pub k: f64,
    /// Linear reaching gain c [1/s].
    pub c: f64,
    /// Boundary-layer width Phi [m/s].
    pub boundary_layer: f64,
    /// `sign` or `boundary-layer`.
    pub switching: Switching,
}

impl Default for Smc {
    fn default() -> Self {
        Self { lambda: 1.0, k: 0.5, c: 1.0, boundary_layer: 0.1, switching: Switching::Sign }
    }
}

/// The Q-learning reward (SPEC section 7).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RewardKind {
    /// The paper's formula read literally, with every edge case defined.
    Paper,
    /// Bounded per-iteration improvement, 0 when nothing changes (recommended).
    Bounded,
}

/// Q-learning of (K_P, K_D) (paper Table 2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Rl {
    /// Smallest K_P of the grid.
    pub kp_min: f64,
    /// Largest K_P of the grid.
    pub kp_max: f64,
    /// Smallest K_D of the grid.
    pub kd_min: f64,
    /// Largest K_D of the grid.
    pub kd_max: f64,
    /// Grid step and action size delta.
    pub step: f64,
    /// Start state K_P. Paper: 0.6.
    pub start_kp: f64,
    /// Start state K_D. Paper: 0.9.
    pub start_kd: f64,
    /// Learning rate alpha. Paper: 0.1.
    pub alpha: f64,
    /// Discount gamma. Paper: 0.9.
    pub gamma: f64,
    /// Exploration rate epsilon. Paper: 0.2.
    pub epsilon: f64,
    /// Episodes. Paper: 100.
    pub episodes: u32,
    /// Actions per episode. Paper: 50.
    pub actions_per_episode: u32,
    /// ILC iterations flown per evaluation ("Iter").
    pub iterations_per_evaluation: u32,
    /// `bounded` (recommended) or `paper`.
    pub reward: RewardKind,
    /// Weight of the precision term (bounded reward).
    pub precision_weight: f64,
    /// Weight of the settling term (bounded reward).
    pub settling_weight: f64,
    /// Reward of a divergent evaluation; it also ends the episode.
    pub divergence_penalty: f64,
    /// Initial value of every Q(s, a). 0 is the convention; optimistic values (e.g. 60, the
    /// largest discounted return of the bounded reward) make the walk explore more.
    pub initial_q: f64,
    /// Paper precision constants (alpha_p, beta_p) = (1.0, 0.5).
    pub paper_precision: [f64; 2],
    /// Paper stability constants (epsilon_s, chi) = (0.8, 0.3).
    pub paper_stability: [f64; 2],
}

impl Default for Rl {
    fn default() -> Self {
        Self {
            kp_min: 0.0,
            kp_max: 2.0,
            kd_min: 0.0,
            kd_max: 2.0,
            step: 0.05,
            start_kp: 0.6,
            start_kd: 0.9,
            alpha: 0.1,
            gamma: 0.9,
            epsilon: 0.2,
            episodes: 100,
            actions_per_episode: 50,
            iterations_per_evaluation: 5,
            reward: RewardKind::Bounded,
            precision_weight: 1.0,
            settling_weight: 0.5,
            divergence_penalty: -10.0,
            initial_q: 0.0,
            paper_precision: [1.0, 0.5],
            paper_stability: [0.8, 0.3],
        }
    }
}

/// How time advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Clock {
    /// 100 Hz on absolute deadlines; the newest command is held (zero-order hold).
    Realtime,
    /// The plant waits for the command answering each state: same physics, as fast as possible.
    Lockstep,
}

impl Clock {
    /// The name used on the command line and in summaries.
    pub fn name(self) -> &'static str {
        match self {
            Self::Realtime => "realtime",
            Self::Lockstep => "lockstep",
        }
    }
}

/// How a process waits for its peer's next message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WaitStrategy {
    /// Busy-poll: lowest latency, a whole core. At most one process may spin on 2 cores.
    Spin,
    /// Block on an iceoryx2 event in a WaitSet: no CPU while waiting, tens of us to wake.
    Event,
    /// Spin for `spin_budget_us`, then block on the event.
    Hybrid,
}

impl WaitStrategy {
    /// The name used on the command line and in tables.
    pub fn name(self) -> &'static str {
        match self {
            Self::Spin => "spin",
            Self::Event => "event",
            Self::Hybrid => "hybrid",
        }
    }
    /// True when the waiter may be asleep, so the sender must notify it after each send.
    pub fn needs_notification(self) -> bool {
        !matches!(self, Self::Spin)
    }
}

/// Clock, sample time and waiting strategies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Timing {
    /// `lockstep` (tests, training, sweeps) or `realtime` (100 Hz).
    pub clock: Clock,
    /// Sample time of plant, controller and trajectory [s]. Paper: 0.01.
    pub dt_s: f64,
    /// The plant flies its failsafe after this many periods without a valid command (missing, or
    /// rejected as NaN or infinite); in lockstep also after `lockstep_timeout_s` without any.
    pub stale_command_periods: u32,
    /// Lockstep: the plant flies its failsafe after waiting this long for a command [s]
    /// (generous, so a busy machine never changes the physics).
    pub lockstep_timeout_s: f64,
    /// The controller holds after this many periods without a state.
    pub stale_state_periods: u32,
    /// How the plant waits for a command.
    pub plant_wait: WaitStrategy,
    /// How the controller waits for a state.
    pub controller_wait: WaitStrategy,
    /// Spin time of the `hybrid` strategy before it blocks, and how early it wakes before a
    /// periodic message is due [us].
    pub spin_budget_us: u64,
    /// Realtime plant: wake this long before each tick and spin to it, because timer wake-ups
    /// are late by 100+ us on a VM (0: plain absolute sleep) [us].
    pub tick_spin_us: u64,
}

impl Default for Timing {
    fn default() -> Self {
        Self {
            clock: Clock::Lockstep,
            dt_s: 0.01,
            stale_command_periods: 3,
            lockstep_timeout_s: 1.0,
            stale_state_periods: 5,
            plant_wait: WaitStrategy::Hybrid,
            controller_wait: WaitStrategy::Hybrid,
            spin_budget_us: 300,
            tick_spin_us: 300,
        }
    }
}

impl Timing {
    /// The period as a `Duration`.
    pub fn period(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f64(self.dt_s)
    }
}

impl Scenario {
    /// Reads and validates a scenario file.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| ConfigError::Io { path: path.display().to_string(), source })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// Parses and validates scenario TOML; `origin` names the source in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let scenario: Scenario = toml::from_str(text).map_err(|e| ConfigError::Parse {
            origin: origin.to_string(),
            message: e.to_string().trim_end().to_string(),
        })?;
        scenario.validate()?;
        Ok(scenario)
    }

    /// The scenario as TOML (what `rlilc config show` prints and what the launcher hands to
    /// its children, so every process runs the same numbers).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a scenario always serializes")
    }

    /// Samples per iteration minus one: n runs 0..=N. Paper: N = 6000.
    pub fn horizon_samples(&self) -> usize {
        (self.trajectory.duration_s / self.timing.dt_s).round() as usize
    }

    /// The thrust bias of the altitude loop [N].
    pub fn u1_bias_n(&self) -> f64 {
        self.pid.u1_bias_n(&self.vehicle)
    }

    /// Checks every value; the error names the first bad key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let v = &self.vehicle;
        positive("vehicle.mass_kg", v.mass_kg)?;
        positive("vehicle.jxx_kg_m2", v.jxx_kg_m2)?;
        positive("vehicle.jyy_kg_m2", v.jyy_kg_m2)?;
        positive("vehicle.jzz_kg_m2", v.jzz_kg_m2)?;
        positive("vehicle.arm_length_m", v.arm_length_m)?;
        positive("vehicle.thrust_coeff", v.thrust_coeff)?;
        positive("vehicle.moment_coeff", v.moment_coeff)?;
        positive("vehicle.max_rotor_speed_rad_s", v.max_rotor_speed_rad_s)?;
        positive("vehicle.gravity_m_s2", v.gravity_m_s2)?;
        if 4.0 * v.max_rotor_force_n() <= v.hover_thrust_n() {
            return Err(value(
                "vehicle.max_rotor_speed_rad_s",
                format!(
                    "{} rad/s gives at most {:.3} N of thrust, not enough to hover ({:.3} N)",
                    v.max_rotor_speed_rad_s,
                    4.0 * v.max_rotor_force_n(),
                    v.hover_thrust_n()
                ),
            ));
        }

        let t = &self.trajectory;
        positive("trajectory.duration_s", t.duration_s)?;
        non_negative("trajectory.altitude_m", t.altitude_m)?;
        positive("trajectory.radius_m", t.radius_m)?;
        positive("trajectory.lap_period_s", t.lap_period_s)?;
        positive("trajectory.ramp_s", t.ramp_s)?;

        let n = &self.noise;
        non_negative("noise.position_m", n.position_m)?;
        non_negative("noise.velocity_m_s", n.velocity_m_s)?;
        non_negative("noise.accel_m_s2", n.accel_m_s2)?;
        non_negative("noise.repeating_accel_m_s2", n.repeating_accel_m_s2)?;

        let p = &self.pid;
        for (key, x) in [
            ("pid.kpz", p.kpz),
            ("pid.kiz", p.kiz),
            ("pid.kdz", p.kdz),
            ("pid.kpxy", p.kpxy),
            ("pid.kixy", p.kixy),
            ("pid.kdxy", p.kdxy),
            ("pid.attitude_kp", p.attitude_kp),
            ("pid.attitude_kd", p.attitude_kd),
            ("pid.yaw_kp", p.yaw_kp),
            ("pid.yaw_kd", p.yaw_kd),
        ] {
            non_negative(key, x)?;
        }
        positive("pid.kpz", p.kpz)?;
        positive("pid.kpxy", p.kpxy)?;
        if !(p.max_tilt_rad > 0.0 && p.max_tilt_rad < std::f64::consts::FRAC_PI_2) {
            return Err(value("pid.max_tilt_rad", format!("must lie in (0, pi/2), got {}", p.max_tilt_rad)));
        }
        if p.feedback_delay_samples > 1 {
            return Err(value(
                "pid.feedback_delay_samples",
                format!("must be 0 or 1 (the paper's e(t-1)), got {}", p.feedback_delay_samples),
            ));
        }

        let i = &self.ilc;
        finite("ilc.kp", i.kp)?;
        finite("ilc.kd", i.kd)?;
        if i.lead_z > 100 {
            return Err(value("ilc.lead_z", format!("at most 100 samples, got {}", i.lead_z)));
        }
        if i.lead_xy > 100 {
            return Err(value("ilc.lead_xy", format!("at most 100 samples, got {}", i.lead_xy)));
        }
        non_negative("ilc.q_cutoff_hz", i.q_cutoff_hz)?;
        if i.q_cutoff_hz >= 0.5 / self.timing.dt_s {
            return Err(value(
                "ilc.q_cutoff_hz",
                format!("must be below the Nyquist frequency {} Hz", 0.5 / self.timing.dt_s),
            ));
        }
        if i.divergence_factor.is_nan() || i.divergence_factor <= 1.0 {
            return Err(value(
                "ilc.divergence_factor",
                format!("must exceed 1, got {}", i.divergence_factor),
            ));
        }

        let s = &self.smc;
        positive("smc.lambda", s.lambda)?;
        non_negative("smc.k", s.k)?;
        non_negative("smc.c", s.c)?;
        positive("smc.boundary_layer", s.boundary_layer)?;

        let r = &self.rl;
        for (key, x) in [
            ("rl.kp_min", r.kp_min),
            ("rl.kp_max", r.kp_max),
            ("rl.kd_min", r.kd_min),
            ("rl.kd_max", r.kd_max),
            ("rl.start_kp", r.start_kp),
            ("rl.start_kd", r.start_kd),
            ("rl.precision_weight", r.precision_weight),
            ("rl.settling_weight", r.settling_weight),
            ("rl.divergence_penalty", r.divergence_penalty),
            ("rl.initial_q", r.initial_q),
        ] {
            finite(key, x)?;
        }
        positive("rl.step", r.step)?;
        if r.kp_max < r.kp_min {
            return Err(value("rl.kp_max", format!("{} is below rl.kp_min = {}", r.kp_max, r.kp_min)));
        }
        if r.kd_max < r.kd_min {
            return Err(value("rl.kd_max", format!("{} is below rl.kd_min = {}", r.kd_max, r.kd_min)));
        }
        if !(r.kp_min..=r.kp_max).contains(&r.start_kp) {
            return Err(value(
                "rl.start_kp",
                format!("{} is outside [{}, {}]", r.start_kp, r.kp_min, r.kp_max),
            ));
        }
        if !(r.kd_min..=r.kd_max).contains(&r.start_kd) {
            return Err(value(
                "rl.start_kd",
                format!("{} is outside [{}, {}]", r.start_kd, r.kd_min, r.kd_max),
            ));
        }
        unit_interval("rl.alpha", r.alpha)?;
        unit_interval("rl.gamma", r.gamma)?;
        unit_interval("rl.epsilon", r.epsilon)?;
        if r.episodes == 0 {
            return Err(value("rl.episodes", "must be at least 1".into()));
        }
        if r.actions_per_episode == 0 {
            return Err(value("rl.actions_per_episode", "must be at least 1".into()));
        }
        if r.iterations_per_evaluation < 2 {
            return Err(value(
                "rl.iterations_per_evaluation",
                format!("needs at least 2 iterations to see a change, got {}", r.iterations_per_evaluation),
            ));
        }

        let tm = &self.timing;
        positive("timing.dt_s", tm.dt_s)?;
        let steps = t.duration_s / tm.dt_s;
        if (steps - steps.round()).abs() > 1e-6 || steps.round() < 2.0 {
            return Err(value(
                "trajectory.duration_s",
                format!(
                    "must be a whole number (>= 2) of timing.dt_s = {} periods, got {}",
                    tm.dt_s, t.duration_s
                ),
            ));
        }
        if tm.tick_spin_us as f64 * 1e-6 >= tm.dt_s {
            return Err(value(
                "timing.tick_spin_us",
                format!("must be shorter than the period ({} s)", tm.dt_s),
            ));
        }
        positive("timing.lockstep_timeout_s", tm.lockstep_timeout_s)?;
        if tm.stale_command_periods == 0 {
            return Err(value("timing.stale_command_periods", "must be at least 1".into()));
        }
        if tm.stale_state_periods == 0 {
            return Err(value("timing.stale_state_periods", "must be at least 1".into()));
        }
        if tm.plant_wait == WaitStrategy::Spin && tm.controller_wait == WaitStrategy::Spin {
            return Err(value(
                "timing.controller_wait",
                "plant and controller cannot both spin: two spinners starve a 2-core machine; \
                 make one of them `event` or `hybrid`"
                    .into(),
            ));
        }
        if self.run.iterations == 0 {
            return Err(value("run.iterations", "must be at least 1".into()));
        }
        if self.run.method == crate::wire::Method::Hold {
            return Err(value("run.method", "must be `pid`, `ilc` or `smc`".into()));
        }
        Ok(())
    }
}

fn value(key: &'static str, message: String) -> ConfigError {
    ConfigError::Value { key, message }
}

fn finite(key: &'static str, x: f64) -> Result<(), ConfigError> {
    if x.is_finite() { Ok(()) } else { Err(value(key, format!("must be a finite number, got {x}"))) }
}

fn positive(key: &'static str, x: f64) -> Result<(), ConfigError> {
    if x.is_finite() && x > 0.0 { Ok(()) } else { Err(value(key, format!("must be positive, got {x}"))) }
}

fn non_negative(key: &'static str, x: f64) -> Result<(), ConfigError> {
    if x.is_finite() && x >= 0.0 {
        Ok(())
    } else {
        Err(value(key, format!("must be zero or positive, got {x}")))
    }
}

fn unit_interval(key: &'static str, x: f64) -> Result<(), ConfigError> {
    if (0.0..=1.0).contains(&x) { Ok(()) } else { Err(value(key, format!("must lie in [0, 1], got {x}"))) }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn error_of(toml: &str) -> String {
        Scenario::from_toml(toml, "test").unwrap_err().to_string()
    }

    #[test]
    fn empty_file_is_the_default_scenario() {
        assert_eq!(Scenario::from_toml("", "test").unwrap(), Scenario::default());
        assert_eq!(Scenario::default().horizon_samples(), 6000);
    }

    #[test]
    fn default_round_trips_through_toml() {
        let text = Scenario::default().to_toml();
        assert_eq!(Scenario::from_toml(&text, "round trip").unwrap(), Scenario::default());
    }

    #[test]
    fn unknown_keys_are_named() {
        assert!(error_of("sede = 3").contains("sede"), "{}", error_of("sede = 3"));
        let e = error_of("[vehicle]\nmass = 2.0");
        assert!(e.contains("mass") && e.contains("mass_kg"), "{e}");
    }

    #[test]
    fn bad_values_are_named() {
        for (toml, key) in [
            ("[vehicle]\nmass_kg = -1.5", "vehicle.mass_kg"),
            ("[vehicle]\nmax_rotor_speed_rad_s = 100.0", "vehicle.max_rotor_speed_rad_s"),
            ("[timing]\ndt_s = 0.0", "timing.dt_s"),
            ("[trajectory]\nduration_s = 60.005", "trajectory.duration_s"),
            ("[rl]\nstart_kp = 5.0", "rl.start_kp"),
            ("[rl]\nalpha = 1.5", "rl.alpha"),
            ("[pid]\nmax_tilt_rad = 2.0", "pid.max_tilt_rad"),
            ("[timing]\nplant_wait = \"spin\"\ncontroller_wait = \"spin\"", "timing.controller_wait"),
            ("[run]\nmethod = \"hold\"", "run.method"),
        ] {
            let e = error_of(toml);
            assert!(e.contains(key), "{toml:?} gave {e:?}, expected it to name {key}");
        }
    }

    #[test]
    fn wrong_type_is_a_parse_error() {
        let e = error_of("[run]\nmethod = \"lqr\"");
        assert!(e.contains("lqr") || e.contains("method"), "{e}");
    }

    #[test]
    fn derived_vehicle_values() {
        let v = Vehicle::default();
        approx::assert_relative_eq!(v.hover_thrust_n(), 14.715, epsilon = 1e-12);
        approx::assert_relative_eq!(v.yaw_coeff_m(), 0.013475, epsilon = 1e-6);
        approx::assert_relative_eq!(v.max_rotor_force_n(), 11.05, epsilon = 1e-9);
    }
}
