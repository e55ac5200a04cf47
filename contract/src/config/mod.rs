//! The scenario: one TOML file (or none: the defaults are compiled in) that every process reads.
//!
//! Two stages, as in ripgrep's flags: the raw [`Scenario`] is what serde reads (unknown keys are
//! an error that names the key), and [`Scenario::validate`] checks every value and names the key
//! of the first bad one. Processes only ever see a validated scenario. Defaults are the paper's
//! values where the paper gives one (Table 1, Table 2, Table 3) and the documented choices of
//! `docs/CONTROL.md` where it does not (PID gains, noise, filter).

use serde::{Deserialize, Serialize};
use std::path::Path;

mod plant;
pub use plant::{
    Air, MAX_DELAY_S, MAX_MOTOR_TIME_CONSTANT_S, Plant, Uncertainty, delay_periods, rotor_lag_step,
};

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
    /// The file is larger than any scenario.
    #[error("cannot read scenario file {path}: larger than {limit} bytes (a scenario is a few kB)")]
    TooLarge {
        /// The file.
        path: String,
        /// [`MAX_SCENARIO_BYTES`].
        limit: usize,
    },
    /// A value out of its allowed range.
    #[error("invalid value for `{key}`: {message}")]
    Value {
        /// Dotted key, e.g. `vehicle.mass_kg`.
        key: &'static str,
        /// What is wrong and what is allowed.
        message: String,
    },
    /// A value out of its allowed range, set by a command-line option.
    #[error("invalid value for {flag} (`{key}`): {message}")]
    Flag {
        /// The option, e.g. `--iterations`.
        flag: &'static str,
        /// The key it sets.
        key: &'static str,
        /// What is wrong and what is allowed.
        message: String,
    },
    /// One vehicle of a fleet is invalid once its `[[fleet.vehicle]]` changes are applied.
    #[error("fleet vehicle {number} ([[fleet.vehicle]] entry {number}): {source}")]
    Member {
        /// 1-based: the first vehicle is number 1.
        number: usize,
        /// What is wrong with its scenario.
        source: Box<ConfigError>,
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
    /// The vehicle (paper Table 1): the controller's model of it, and the plant's vehicle unless
    /// `[plant]` says otherwise.
    pub vehicle: Vehicle,
    /// Where the vehicle the plant flies differs from the model `[vehicle]` (absent: nowhere).
    #[serde(skip_serializing_if = "Plant::is_nominal")]
    pub plant: Plant,
    /// Wind and turbulence (absent: still air).
    #[serde(skip_serializing_if = "Air::is_still")]
    pub air: Air,
    /// The set of true vehicles the convergence certificate must hold for (absent: the model,
    /// and `[plant]` when there is one).
    #[serde(skip_serializing_if = "Uncertainty::is_none")]
    pub uncertainty: Uncertainty,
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
    /// Several vehicles in one launch, each with its own seed and optional changes. Absent from
    /// the TOML of a single vehicle's scenario (every scenario file before fleets reads the same).
    #[serde(skip_serializing_if = "Fleet::is_single")]
    pub fleet: Fleet,
}

impl Default for Scenario {
    fn default() -> Self {
        Self {
            seed: 1,
            run: Run::default(),
            vehicle: Vehicle::default(),
            plant: Plant::default(),
            air: Air::default(),
            uncertainty: Uncertainty::default(),
            trajectory: Trajectory::default(),
            noise: Noise::default(),
            pid: Pid::default(),
            ilc: Ilc::default(),
            smc: Smc::default(),
            rl: Rl::default(),
            timing: Timing::default(),
            fleet: Fleet::default(),
        }
    }
}

/// Vehicles flown side by side by one launch: each its own plant and controller under
/// `rlilc/v1/<vehicle>/...` (ids from [`crate::services::Endpoint::fleet`]), one recorder and one
/// learner for all. Vehicle k (1-based) flies this scenario with seed `seed + k - 1` and the
/// changes of the k-th `[[fleet.vehicle]]` entry, if there is one; vehicle 1 with no entry is
/// exactly the single-vehicle run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Fleet {
    /// How many vehicles, 1 to [`MAX_FLEET_VEHICLES`].
    pub vehicles: u32,
    /// Per-vehicle changes, in vehicle order (the first entry is vehicle 1's; entries beyond
    /// `vehicles` are not flown, so `--vehicles 2` flies the first two of a longer list): each a partial
    /// scenario of the keys a vehicle may have of its own, [`FLEET_MEMBER_KEYS`] (e.g.
    /// `seed = 7`, `vehicle = { mass_kg = 0.6 }`, `noise = { accel_m_s2 = 0.2 }`,
    /// `pid = { u1_bias = "hover" }`). Run length, clock, trajectory and learning are the fleet's.
    pub vehicle: Vec<toml::Table>,
}

impl Default for Fleet {
    fn default() -> Self {
        Self { vehicles: 1, vehicle: Vec::new() }
    }
}

impl Fleet {
    /// One vehicle and no changes: the TOML leaves the section out.
    pub fn is_single(&self) -> bool {
        *self == Self::default()
    }
}

/// The most vehicles one launch flies.
pub const MAX_FLEET_VEHICLES: u32 = 16;

/// The scenario keys a `[[fleet.vehicle]]` entry may set: the vehicle's physics, its
/// disturbances and seed, and its control law's own parameters.
pub const FLEET_MEMBER_KEYS: [&str; 8] = ["seed", "vehicle", "plant", "air", "noise", "pid", "ilc", "smc"];

/// What the controller flies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Run {
    /// Control law: `pid`, `ilc` or `smc`.
    pub method: crate::wire::Method,
    /// Iterations (trials) of the trajectory to fly: 1 to [`MAX_ITERATIONS`], and at most
    /// [`MAX_RUN_SAMPLES`] samples in all (iterations x (N + 1)), which bounds the recording.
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
    /// Mass m [kg], in [0.01, 1000]. Paper: 1.5.
    pub mass_kg: f64,
    /// Roll inertia Jxx [kg m^2], in [1e-6, 1e4]; each inertia at most the sum of the other two
    /// (the triangle inequality of a rigid body), and large enough that full rotor torque turns the
    /// vehicle at most [`MAX_TURN_PER_PERIOD_RAD`] in one period. Paper: 1.745e-2.
    pub jxx_kg_m2: f64,
    /// Pitch inertia Jyy [kg m^2], in [1e-6, 1e4]. Paper: 1.745e-2.
    pub jyy_kg_m2: f64,
    /// Yaw inertia Jzz [kg m^2], in [1e-6, 1e4]. Paper: 3.175e-2.
    pub jzz_kg_m2: f64,
    /// Arm length d [m], in [0.01, 10]. Paper: 0.225.
    pub arm_length_m: f64,
    /// Thrust coefficient C_T [N/(rad/s)^2], in [1e-10, 1]. Paper: 1.105e-5.
    pub thrust_coeff: f64,
    /// Reaction-torque coefficient C_m [N m/(rad/s)^2], in [1e-12, 1], with the yaw lever C_m / C_T
    /// from [`MIN_YAW_LEVER_M`] up to the arm length. Paper: 1.489e-7.
    pub moment_coeff: f64,
    /// Largest rotor speed [rad/s], in [1, 1e5]; rotor forces are clipped to [0, C_T w_max^2].
    /// The four rotors must lift more than the weight and at most [`MAX_THRUST_TO_WEIGHT`] times it.
    /// Not in the paper: 1000 rad/s gives thrust-to-weight 3.
    pub max_rotor_speed_rad_s: f64,
    /// Gravity g [m/s^2], in [0.1, 100] (the Moon's 1.6 to well beyond Jupiter's 25).
    pub gravity_m_s2: f64,
    /// Time constant of the rotors' first-order lag, from commanded to produced force [s], in
    /// [0, 1]. Not in the paper (0: the force follows the command within the period).
    #[serde(skip_serializing_if = "is_zero")]
    pub motor_time_constant_s: f64,
    /// Delay from a command to the rotors [s] (transport, flight controller), a whole number of
    /// periods in [0, 1]. The plant applies each command this late; the controller's lifted model
    /// includes it. Not in the paper: 0.
    #[serde(skip_serializing_if = "is_zero")]
    pub command_delay_s: f64,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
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
            motor_time_constant_s: 0.0,
            command_delay_s: 0.0,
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
    /// Length of one iteration [s], at most [`MAX_DURATION_S`]: a whole number (>= 2) of
    /// `timing.dt_s` periods, at most [`MAX_HORIZON_SAMPLES`] of them. Paper: 60.
    pub duration_s: f64,
    /// Altitude of hover/circle/figure-eight (z = -altitude) [m], in [0, 10000].
    pub altitude_m: f64,
    /// Radius of the circle, half-width of the figure-eight [m], in (0, 1000].
    pub radius_m: f64,
    /// Time of one lap at full speed [s], in [1, 3600].
    pub lap_period_s: f64,
    /// Time constant of the smooth speed ramp at the start [s], in [0.001, 3600].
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
    /// Measurement noise on each position axis: uniform in +-a [m], a in [0, 100].
    pub position_m: f64,
    /// Measurement noise on each velocity axis: uniform in +-a_v [m/s], a_v in [0, 100].
    pub velocity_m_s: f64,
    /// Process disturbance on each acceleration axis, fresh every iteration: uniform in +-b
    /// [m/s^2], b in [0, 100] (10 g).
    pub accel_m_s2: f64,
    /// Repeating process disturbance, drawn once per seed and identical in every iteration
    /// (what ILC can learn): uniform in +-b_r [m/s^2], b_r in [0, 100].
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

/// PID feedback (SPEC section 4). Position gains act on e = p_d - y. Every gain lies in
/// [0, [`MAX_FEEDBACK_GAIN`]], and each loop (attitude, yaw, altitude, horizontal) must be stable
/// when sampled at `timing.dt_s` (Jury's test; roughly k_p > 0, k_p dt < k_d, k_d dt well below 1),
/// with each integral gain below k_p k_d (Routh-Hurwitz).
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
    /// Thrust bias: `paper` (10 N) or `hover` (m g). Every "% of initial error" depends on it. It
    /// must lie within 0.25 to 4 times the weight m g.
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
    /// The PID a practitioner flies as a baseline: these gains with integral action on every
    /// position loop, k_i = k_p k_d / 9 (a ninth of the Routh-Hurwitz limit k_p k_d; the ratio of
    /// a triple real pole, k_p = 3 w^2, k_d = 3 w, k_i = w^3), and the model's weight as thrust
    /// bias, the integral taking the rest.
    pub fn with_integral_action(&self) -> Pid {
        Pid {
            kiz: self.kpz * self.kdz / 9.0,
            kixy: self.kpxy * self.kdxy / 9.0,
            u1_bias: ThrustBias::Hover,
            ..self.clone()
        }
    }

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
    /// Model-based: the norm-optimal step on a basis of hat functions every
    /// `basis_spacing_samples`, from the lifted model of the closed loop. K_P is the fraction of
    /// the step flown, K_D the relative weight on input change (`docs/CONTROL.md`).
    NormOptimal,
}

impl IlcMode {
    /// The name in a scenario file.
    pub fn name(self) -> &'static str {
        match self {
            Self::Faithful => "faithful",
            Self::Normalized => "normalized",
            Self::NormOptimal => "norm-optimal",
        }
    }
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
    /// `norm-optimal` (recommended: model-based), `normalized` (PD-type on each loop's DC inverse,
    /// Q-filtered) or `faithful` (the paper's raw gains, no filter).
    pub mode: IlcMode,
    /// Proportional learning gain K_P, |K_P| at most [`MAX_LEARNING_GAIN`].
    pub kp: f64,
    /// Derivative learning gain K_D, |K_D| at most [`MAX_LEARNING_GAIN`].
    pub kd: f64,
    /// `difference` or `derivative` form of the D term.
    pub form: IlcForm,
    /// Lead of the thrust channel [samples]. Paper: 2 (the relative degree under forward Euler).
    pub lead_z: u32,
    /// Lead of the pitch and roll channels [samples]. Paper: 2.
    pub lead_xy: u32,
    /// Cut-off of the zero-phase Q-filter (normalized mode; 0 disables it) [Hz]: 0, or from
    /// [`MIN_Q_CUTOFF_HZ`] up to below the Nyquist frequency 0.5 / `timing.dt_s`.
    pub q_cutoff_hz: f64,
    /// Cut-off of the Q-filter of the pitch and roll channels [Hz], the same rule; unset: the
    /// same as `q_cutoff_hz`. The horizontal loops are slower than the vertical one, and a filter
    /// set for thrust leaves their start-up transient (`docs/CONTROL.md`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub q_cutoff_xy_hz: Option<f64>,
    /// An iteration whose total error exceeds this factor times the first's marks the run diverged;
    /// in (1, 1e6].
    pub divergence_factor: f64,
    /// Knot spacing of the norm-optimal law's basis [samples], 1 to [`MAX_BASIS_SPACING`]. A
    /// horizon that would need more than [`MAX_BASIS_KNOTS`] knots spaces them further
    /// ([`Scenario::basis_spacing`]).
    pub basis_spacing_samples: u32,
    /// Iteration-varying learning gain (every mode): after this many updates the k-th further
    /// update is scaled by 1 / (k + 2), so the feedforward becomes the running mean of what the
    /// iterations taught and non-repeating noise averages out instead of being learned in.
    /// 0 keeps the gain constant. At most [`MAX_ITERATIONS`]. Unset: the law's own default
    /// ([`Ilc::averaging_after`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub averaging_after: Option<u32>,
    /// Identify the loop's delay from the first iteration flown without feedforward and rebuild
    /// the learning law's model with it (`vehicle.command_delay_s` replaced; up to
    /// [`MAX_IDENTIFIED_DELAY_S`]). Off: the model keeps `vehicle.command_delay_s`.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub identify_delay: bool,
}

/// The longest delay the controller looks for in its first iteration's data [s].
pub const MAX_IDENTIFIED_DELAY_S: f64 = 0.3;

impl Default for Ilc {
    fn default() -> Self {
        Self {
            mode: IlcMode::NormOptimal,
            kp: 1.0,
            kd: 0.0,
            form: IlcForm::Difference,
            lead_z: 2,
            lead_xy: 2,
            q_cutoff_hz: 0.2,
            q_cutoff_xy_hz: None,
            divergence_factor: 20.0,
            basis_spacing_samples: 20,
            averaging_after: None,
            identify_delay: false,
        }
    }
}

impl Ilc {
    /// The Q-filter cut-off of the pitch and roll channels [Hz].
    pub fn q_cutoff_xy_hz(&self) -> f64 {
        self.q_cutoff_xy_hz.unwrap_or(self.q_cutoff_hz)
    }

    /// Updates after which the learning gain decays: `averaging_after` if set, else 2 for the
    /// norm-optimal law (it lands in one step, so averaging from the third keeps the noise out)
    /// and 0 (constant gain) for the PD laws, whose slower convergence a decaying gain would
    /// stall (`docs/CONTROL.md`).
    pub fn averaging_after(&self) -> u32 {
        self.averaging_after.unwrap_or(match self.mode {
            IlcMode::NormOptimal => 2,
            IlcMode::Faithful | IlcMode::Normalized => 0,
        })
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
    /// Surface slope lambda in s = de + lambda e [1/s], in (0, 1000].
    pub lambda: f64,
    /// Switching gain k [m/s^2], in [0, 1000].
    pub k: f64,
    /// Linear reaching gain c [1/s], in [0, 1000].
    pub c: f64,
    /// Boundary-layer width Phi [m/s], in [1e-6, 1000].
    pub boundary_layer: f64,
    /// `sign` or `boundary-layer`.
    pub switching: Switching,
    /// Integral action mu in the surface s = de + lambda e + mu integral(e) [1/s^2], in [0, 1000]:
    /// on the surface the error obeys e'' + lambda e' + mu e = 0, so any mu > 0 removes a constant
    /// disturbance (a mass the law does not know); lambda^2 / 4 is critically damped. Not in the
    /// paper: 0.
    #[serde(skip_serializing_if = "is_zero")]
    pub integral: f64,
}

impl Default for Smc {
    fn default() -> Self {
        Self { lambda: 1.0, k: 0.5, c: 1.0, boundary_layer: 0.1, switching: Switching::Sign, integral: 0.0 }
    }
}

impl Smc {
    /// The sliding mode a fair baseline flies on a vehicle it does not know: the boundary layer
    /// (no chattering) and integral action at the critically damped lambda^2 / 4.
    pub fn with_integral_action(&self) -> Smc {
        Smc { switching: Switching::BoundaryLayer, integral: self.lambda * self.lambda / 4.0, ..self.clone() }
    }
}

/// The Q-learning reward (SPEC section 7).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RewardKind {
    /// The paper's formula read literally, with every edge case defined.
    Paper,
    /// Bounded per-iteration improvement, 0 when nothing changes.
    Bounded,
    /// The final error reached and how fast, as log10 reductions of the evaluation's first
    /// error; a divergence is penalized. Pays for speed: over a short evaluation it can prefer a
    /// law that gets low fast to one that ends lower.
    Outcome,
    /// What a user of the learned gains gets (the default): the log10 reduction of the
    /// evaluation's first error at its last iteration, and nothing for getting there early.
    Final,
}

impl RewardKind {
    /// The name in scenario files and logs.
    pub fn name(self) -> &'static str {
        match self {
            RewardKind::Paper => "paper",
            RewardKind::Bounded => "bounded",
            RewardKind::Outcome => "outcome",
            RewardKind::Final => "final",
        }
    }
}

/// How the learner searches the gains (`docs/LEARNING.md`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Tuner {
    /// Bayesian optimisation (the default): a Gaussian-process model of the reward over the
    /// grid, which picks each next pair by its expected improvement; `rl.budget` evaluations.
    /// Made for a real vehicle, where every evaluation is flights.
    Bayes,
    /// The paper's tabular Q-learning: `rl.episodes` x `rl.actions_per_episode` actions over the
    /// grid, each an evaluation unless cached.
    QLearning,
}

impl Tuner {
    /// The name in scenario files and logs.
    pub fn name(self) -> &'static str {
        match self {
            Tuner::Bayes => "bayes",
            Tuner::QLearning => "q-learning",
        }
    }
}

/// Q-learning of (K_P, K_D) (paper Table 2). Each bound of the grid is at most
/// [`MAX_LEARNING_GAIN`] in magnitude, and the grid has at most [`MAX_GRID_POINTS`] points.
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
    /// Grid step and action size delta (positive; the grid has at most [`MAX_GRID_POINTS`] points).
    pub step: f64,
    /// Start state K_P. Paper: 0.6 (for its PD law, [`PAPER_LEARNING_GAINS`]); default 1, the
    /// norm-optimal law's full step, which the learner refines.
    pub start_kp: f64,
    /// Start state K_D. Paper: 0.9; default 0 (no weight on input change).
    pub start_kd: f64,
    /// Learning rate alpha. Paper: 0.1.
    pub alpha: f64,
    /// Discount gamma. Paper: 0.9.
    pub gamma: f64,
    /// Exploration rate epsilon. Paper: 0.2.
    pub epsilon: f64,
    /// `bayes` (default: few evaluations) or `q-learning` (the paper's).
    pub tuner: Tuner,
    /// Evaluations the Bayesian tuner flies, start included: 2 to [`MAX_TUNER_BUDGET`].
    pub budget: u32,
    /// Episodes, at least 1; episodes x actions at most [`MAX_RL_ACTIONS`]. Paper: 100.
    pub episodes: u32,
    /// Actions per episode, at least 1. Paper: 50.
    pub actions_per_episode: u32,
    /// ILC iterations flown per evaluation ("Iter"), 2 to [`MAX_ITERATIONS_PER_EVALUATION`], and at
    /// most [`MAX_RUN_SAMPLES`] samples per evaluation.
    pub iterations_per_evaluation: u32,
    /// `final` (the default: the error the last iteration reaches), `outcome` (final error and
    /// speed), `bounded` or `paper`.
    pub reward: RewardKind,
    /// Weight of the precision term (bounded reward; the scale of the outcome reward), in
    /// [-1000, 1000].
    pub precision_weight: f64,
    /// Weight of the settling term (bounded reward), in [-1000, 1000].
    pub settling_weight: f64,
    /// Reward of a divergent evaluation; it also ends the episode. In [-1e6, 1e6].
    pub divergence_penalty: f64,
    /// Initial value of every Q(s, a). 0 is the convention; optimistic values (e.g. 60, the
    /// largest discounted return of the bounded reward) make the walk explore more. In [-1e6, 1e6].
    pub initial_q: f64,
    /// Paper precision constants (alpha_p, beta_p) = (1.0, 0.5), each in [0, 1000].
    pub paper_precision: [f64; 2],
    /// Paper stability constants (epsilon_s, chi) = (0.8, 0.3), each in [0, 1000].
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
            start_kp: 1.0,
            start_kd: 0.0,
            alpha: 0.1,
            gamma: 0.9,
            epsilon: 0.2,
            tuner: Tuner::Bayes,
            budget: 30,
            episodes: 100,
            actions_per_episode: 50,
            iterations_per_evaluation: 10,
            reward: RewardKind::Final,
            precision_weight: 1.0,
            settling_weight: 0.5,
            divergence_penalty: -10.0,
            initial_q: 60.0,
            paper_precision: [1.0, 0.5],
            paper_stability: [0.8, 0.3],
        }
    }
}

/// How time advances. Its names (scenario files, `--clock`, summaries) are [`Clock::name`]'s;
/// serde and clap derive the same from the variants (a test checks they agree).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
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

/// How a process waits for its peer's next message. Named like [`Clock`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum WaitStrategy {
    /// Busy-poll: lowest latency, a whole core. At most one process may spin on 2 cores.
    Spin,
    /// Block on an iceoryx2 event in a WaitSet: no CPU while waiting, tens of us to wake.
    Event,
    /// Spin for `spin_budget_us`, then block on the event.
    Hybrid,
}

impl std::fmt::Display for Clock {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::fmt::Display for WaitStrategy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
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
    /// Sample time of plant, controller and trajectory [s], in [1e-4, 0.1] (10 kHz to 10 Hz). Paper: 0.01.
    pub dt_s: f64,
    /// The plant flies its failsafe after this many periods without a valid command (missing, or
    /// rejected as NaN or infinite); in lockstep also after `lockstep_timeout_s` without any.
    /// 1 to 10000.
    pub stale_command_periods: u32,
    /// Lockstep: the plant flies its failsafe after waiting this long for a command [s]
    /// (generous, so a busy machine never changes the physics); in (0, 3600].
    pub lockstep_timeout_s: f64,
    /// The controller holds after this many periods without a state; 1 to 10000.
    pub stale_state_periods: u32,
    /// How the plant waits for a command.
    pub plant_wait: WaitStrategy,
    /// How the controller waits for a state.
    pub controller_wait: WaitStrategy,
    /// Spin time of the `hybrid` strategy before it blocks, and how early it wakes before a
    /// periodic message is due [us]; at most 1000000 (1 s).
    pub spin_budget_us: u64,
    /// Realtime plant: wake this long before each tick and spin to it, because timer wake-ups
    /// are late by 100+ us on a VM (0: plain absolute sleep) [us]; shorter than the period.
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

/// Largest scenario file [bytes]; the full default scenario is about 2 kB. Checked before the
/// file is parsed, so a huge file (or a device such as `/dev/zero`) is refused at once.
pub const MAX_SCENARIO_BYTES: usize = 1 << 20;
/// Longest stretch of the input an error message quotes [bytes]; longer is cut, with `...`.
pub const MAX_QUOTED_BYTES: usize = 200;
/// Longest trajectory [s]: an hour, longer than any battery flies.
pub const MAX_DURATION_S: f64 = 3600.0;
/// Most periods N of one iteration: an hour at 100 Hz. Every process sizes its buffers for the
/// horizon when an iteration starts (some 300 bytes a sample in the controller).
pub const MAX_HORIZON_SAMPLES: usize = 360_000;
/// Most iterations of one run.
pub const MAX_ITERATIONS: u32 = 1000;
/// Most samples one run (or one learner evaluation) flies, iterations x (N + 1): 1000 iterations
/// of the paper's 60 s landing. The recorder writes about 600 bytes a sample (3.6 GB here).
pub const MAX_RUN_SAMPLES: u64 = 6_001_000;
/// Largest |K_P|, |K_D| of the learning law and of the learner's grid: in normalized mode 1 is
/// the loop's DC inverse, so 100 is far past divergence.
pub const MAX_LEARNING_GAIN: f64 = 100.0;
/// The paper's learning gains (K_P, K_D) (its Table 2 start state), for its PD-type law.
pub const PAPER_LEARNING_GAINS: (f64, f64) = (0.6, 0.9);
/// Largest knot spacing of the norm-optimal law's basis [samples] (10 s at the default rate).
pub const MAX_BASIS_SPACING: u32 = 1000;
/// Most knots of the norm-optimal law's basis: its matrix is factored once, in O(knots^3)
/// (0.3 s for 301 knots, the default landing's; a few seconds for this many).
pub const MAX_BASIS_KNOTS: usize = 601;
/// Largest PID and attitude gain [1/s, 1/s^2, 1/s^3].
pub const MAX_FEEDBACK_GAIN: f64 = 1e4;
/// Most points of the learner's (K_P, K_D) grid: a 201 x 201 grid (step 0.01 over the default
/// bounds; the default has 41 x 41). A grid search evaluates every one.
pub const MAX_GRID_POINTS: u64 = 201 * 201;
/// Most ILC iterations per learner evaluation.
pub const MAX_ITERATIONS_PER_EVALUATION: u32 = 100;
/// Most actions of a whole training, `rl.episodes` x `rl.actions_per_episode` (the paper's
/// schedule takes 5000); the learner keeps and saves every one.
pub const MAX_RL_ACTIONS: u64 = 100_000;
/// Most evaluations of the Bayesian tuner: its model is refitted over all of them each round
/// (cubic in their number), and past a few hundred a grid search is the better tool.
pub const MAX_TUNER_BUDGET: u32 = 400;
/// Most lift of the four rotors as a multiple of the weight: no vehicle accelerates at 100 g.
pub const MAX_THRUST_TO_WEIGHT: f64 = 100.0;
/// Most the vehicle may turn in one period at full rotor authority, torque / inertia x dt^2
/// [rad] (the default vehicle: 0.014 rad at 100 Hz).
pub const MAX_TURN_PER_PERIOD_RAD: f64 = 0.5;
/// Shortest yaw lever C_m / C_T [m] (the default vehicle: 0.013 m).
pub const MIN_YAW_LEVER_M: f64 = 1e-3;
/// Lowest non-zero Q-filter cut-off [Hz]: below it the filter's coefficients lose every digit.
pub const MIN_Q_CUTOFF_HZ: f64 = 1e-3;

impl Rl {
    /// Points of the (K_P, K_D) grid along each axis: bounds inclusive, the last point the
    /// largest one inside the range (the step need not divide it). Saturates instead of
    /// overflowing, so validation can refuse a grid too large to build.
    pub fn grid_shape(&self) -> (u64, u64) {
        let count = |lo: f64, hi: f64| (((hi - lo) / self.step + 1e-9).floor() as u64).saturating_add(1);
        (count(self.kp_min, self.kp_max), count(self.kd_min, self.kd_max))
    }
}

impl Scenario {
    /// Reads and validates a scenario file of at most [`MAX_SCENARIO_BYTES`].
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let name = shorten(&path.display().to_string());
        let text = read_capped(path, MAX_SCENARIO_BYTES).map_err(|e| match e {
            Capped::Io(source) => ConfigError::Io { path: name.clone(), source },
            Capped::TooLarge => ConfigError::TooLarge { path: name.clone(), limit: MAX_SCENARIO_BYTES },
        })?;
        Self::from_toml(&text, &name)
    }

    /// Parses and validates scenario TOML; `origin` names the source in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let scenario: Scenario = toml::from_str(text).map_err(|e| ConfigError::Parse {
            origin: shorten(origin),
            message: toml_error_line(text, &e),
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

    /// The knot spacing the norm-optimal law uses [samples]: `ilc.basis_spacing_samples`, or
    /// wider where the horizon would need more than [`MAX_BASIS_KNOTS`] knots.
    pub fn basis_spacing(&self) -> usize {
        let widest_needed = self.horizon_samples().div_ceil(MAX_BASIS_KNOTS - 1);
        (self.ilc.basis_spacing_samples as usize).max(widest_needed).max(1)
    }

    /// The scenario of each vehicle of the fleet, in order (one for a single vehicle: this
    /// scenario itself), each validated and with no fleet of its own. See [`Fleet`].
    pub fn fleet_scenarios(&self) -> Result<Vec<Scenario>, ConfigError> {
        if self.fleet.is_single() {
            return Ok(vec![self.clone()]);
        }
        let fleet = &self.fleet;
        if !(1..=MAX_FLEET_VEHICLES).contains(&fleet.vehicles) {
            return Err(value(
                "fleet.vehicles",
                format!("must lie in [1, {MAX_FLEET_VEHICLES}], got {}", fleet.vehicles),
            ));
        }
        let mut base = self.clone();
        base.fleet = Fleet::default();
        // The seed is set on the typed scenario below: TOML's integers are i64, seeds u64.
        base.seed = 0;
        let base_table = match toml::Value::try_from(&base) {
            Ok(toml::Value::Table(t)) => t,
            _ => unreachable!("a scenario serializes to a table"),
        };
        (0..fleet.vehicles as usize)
            .map(|k| {
                let member_error = |source| ConfigError::Member { number: k + 1, source: Box::new(source) };
                let mut table = base_table.clone();
                for (key, change) in fleet.vehicle.get(k).into_iter().flatten() {
                    if !FLEET_MEMBER_KEYS.contains(&key.as_str()) {
                        return Err(member_error(value(
                            "fleet.vehicle",
                            format!(
                                "`{}` is not a key a vehicle of a fleet may set; those are {}",
                                shorten(key),
                                FLEET_MEMBER_KEYS.join(", ")
                            ),
                        )));
                    }
                    match (table.get_mut(key), change) {
                        (Some(toml::Value::Table(section)), toml::Value::Table(changes)) => {
                            section.extend(changes.iter().map(|(k, v)| (k.clone(), v.clone())));
                        }
                        _ => {
                            table.insert(key.clone(), change.clone());
                        }
                    }
                }
                let own_seed = fleet.vehicle.get(k).is_some_and(|e| e.contains_key("seed"));
                let mut member: Scenario =
                    toml::Value::Table(table).try_into().map_err(|e: toml::de::Error| {
                        member_error(ConfigError::Parse {
                            origin: "[[fleet.vehicle]]".into(),
                            message: shorten(e.message()),
                        })
                    })?;
                if !own_seed {
                    member.seed = self.seed.wrapping_add(k as u64);
                }
                member.validate().map_err(member_error)?;
                Ok(member)
            })
            .collect()
    }

    /// The thrust bias of the altitude loop [N].
    pub fn u1_bias_n(&self) -> f64 {
        self.pid.u1_bias_n(&self.vehicle)
    }

    /// Checks every value against the bounds in the fields' documentation; the error names the
    /// first bad key and what it allows. Every process relies on it: a validated scenario sizes
    /// no buffer beyond memory, overflows no counter or duration, and samples every feedback loop
    /// fast enough to be stable. (A vehicle can still be driven out of control, its rotors
    /// saturated; a result that is then not finite is an error where it is reported.)
    pub fn validate(&self) -> Result<(), ConfigError> {
        // The period first: several bounds below are in periods.
        let tm = &self.timing;
        within("timing.dt_s", tm.dt_s, 1e-4, 0.1, "s")?;

        let v = &self.vehicle;
        validate_vehicle(v, tm.dt_s)?;
        plant::validate(self, |v| validate_vehicle(v, tm.dt_s))?;

        let t = &self.trajectory;
        if !(t.duration_s > 0.0 && t.duration_s <= MAX_DURATION_S) {
            return Err(value(
                "trajectory.duration_s",
                format!("must lie in (0, {MAX_DURATION_S}] s, got {}", Num(t.duration_s)),
            ));
        }
        let steps = t.duration_s / tm.dt_s;
        if (steps - steps.round()).abs() > 1e-6 || steps.round() < 2.0 {
            return Err(value(
                "trajectory.duration_s",
                format!(
                    "must be a whole number (>= 2) of timing.dt_s = {} periods, got {}",
                    Num(tm.dt_s),
                    Num(t.duration_s)
                ),
            ));
        }
        let horizon = self.horizon_samples();
        if horizon > MAX_HORIZON_SAMPLES {
            return Err(value(
                "trajectory.duration_s",
                format!(
                    "{} s is {horizon} periods of timing.dt_s = {} s; at most {MAX_HORIZON_SAMPLES} are allowed",
                    t.duration_s, tm.dt_s
                ),
            ));
        }
        within("trajectory.altitude_m", t.altitude_m, 0.0, 10_000.0, "m")?;
        above_zero_within("trajectory.radius_m", t.radius_m, 1000.0, "m")?;
        within("trajectory.lap_period_s", t.lap_period_s, 1.0, 3600.0, "s")?;
        within("trajectory.ramp_s", t.ramp_s, 1e-3, 3600.0, "s")?;

        let n = &self.noise;
        within("noise.position_m", n.position_m, 0.0, 100.0, "m")?;
        within("noise.velocity_m_s", n.velocity_m_s, 0.0, 100.0, "m/s")?;
        within("noise.accel_m_s2", n.accel_m_s2, 0.0, 100.0, "m/s^2")?;
        within("noise.repeating_accel_m_s2", n.repeating_accel_m_s2, 0.0, 100.0, "m/s^2")?;

        let p = &self.pid;
        for (key, x, unit) in [
            ("pid.kpz", p.kpz, "1/s^2"),
            ("pid.kiz", p.kiz, "1/s^3"),
            ("pid.kdz", p.kdz, "1/s"),
            ("pid.kpxy", p.kpxy, "1/s^2"),
            ("pid.kixy", p.kixy, "1/s^3"),
            ("pid.kdxy", p.kdxy, "1/s"),
            ("pid.attitude_kp", p.attitude_kp, "1/s^2"),
            ("pid.attitude_kd", p.attitude_kd, "1/s"),
            ("pid.yaw_kp", p.yaw_kp, "1/s^2"),
            ("pid.yaw_kd", p.yaw_kd, "1/s"),
        ] {
            within(key, x, 0.0, MAX_FEEDBACK_GAIN, unit)?;
        }
        above_zero_within("pid.kpz", p.kpz, MAX_FEEDBACK_GAIN, "1/s^2")?;
        above_zero_within("pid.kpxy", p.kpxy, MAX_FEEDBACK_GAIN, "1/s^2")?;
        if p.feedback_delay_samples > 1 {
            return Err(value(
                "pid.feedback_delay_samples",
                format!("must be 0 or 1 (the paper's e(t-1)), got {}", p.feedback_delay_samples),
            ));
        }
        // Every loop must be stable at the sample time, or the vehicle tumbles and the numbers
        // overflow. The attitude and yaw loops act at once; the position loops (and the
        // sliding mode's linear part) `feedback_delay_samples` late.
        let delay = p.feedback_delay_samples;
        for (kp_key, kd_key, kp, kd, delay, what) in [
            ("pid.attitude_kp", "pid.attitude_kd", p.attitude_kp, p.attitude_kd, 0, "attitude"),
            ("pid.yaw_kp", "pid.yaw_kd", p.yaw_kp, p.yaw_kd, 0, "yaw"),
            ("pid.kpz", "pid.kdz", p.kpz, p.kdz, delay, "altitude"),
            ("pid.kpxy", "pid.kdxy", p.kpxy, p.kdxy, delay, "horizontal"),
        ] {
            if !loop_stable(kp, kd, tm.dt_s, delay, false) {
                // Blame the derivative gain when it is missing or too fast for the period.
                let (key, other, x, y) = if kd == 0.0 || kd * tm.dt_s > 0.5 {
                    (kd_key, kp_key, kd, kp)
                } else {
                    (kp_key, kd_key, kp, kd)
                };
                return Err(value(
                    key,
                    format!(
                        "{} with {other} = {} makes the {what} loop unstable at timing.dt_s = {} s ({}): it \
                         must have k_p > 0, k_d well above k_p dt and k_d dt well below 1",
                        Num(x),
                        Num(y),
                        Num(tm.dt_s),
                        if delay == 0 { "no delay" } else { "one period of delay" }
                    ),
                ));
            }
        }
        // The integral term by Routh-Hurwitz (s^3 + k_d s^2 + k_p s + k_i): k_i < k_p k_d.
        for (key, ki, kp, kd) in [("pid.kiz", p.kiz, p.kpz, p.kdz), ("pid.kixy", p.kixy, p.kpxy, p.kdxy)] {
            if ki > 0.0 && ki >= kp * kd {
                return Err(value(
                    key,
                    format!(
                        "{} makes the loop unstable: it must be below k_p k_d = {}",
                        Num(ki),
                        Num(kp * kd)
                    ),
                ));
            }
        }
        if !(p.max_tilt_rad > 0.0 && p.max_tilt_rad < std::f64::consts::FRAC_PI_2) {
            return Err(value(
                "pid.max_tilt_rad",
                format!("must lie in (0, pi/2), got {}", Num(p.max_tilt_rad)),
            ));
        }
        // A bias far from the weight is no bias: the paper's 10 N belongs to its 1.5 kg vehicle.
        let bias = self.u1_bias_n() / v.hover_thrust_n();
        if !(0.25..=4.0).contains(&bias) {
            return Err(value(
                "pid.u1_bias",
                format!(
                    "gives {} N of thrust bias, {} times the weight ({} N); it must lie within 0.25 to 4 times \
                     it (`hover` is the weight)",
                    Num(self.u1_bias_n()),
                    Num(bias),
                    Num(v.hover_thrust_n())
                ),
            ));
        }

        let i = &self.ilc;
        within("ilc.kp", i.kp, -MAX_LEARNING_GAIN, MAX_LEARNING_GAIN, "")?;
        within("ilc.kd", i.kd, -MAX_LEARNING_GAIN, MAX_LEARNING_GAIN, "")?;
        if i.lead_z > 100 {
            return Err(value("ilc.lead_z", format!("at most 100 samples, got {}", i.lead_z)));
        }
        if i.lead_xy > 100 {
            return Err(value("ilc.lead_xy", format!("at most 100 samples, got {}", i.lead_xy)));
        }
        let nyquist = 0.5 / tm.dt_s;
        for (key, cutoff) in [("ilc.q_cutoff_hz", i.q_cutoff_hz), ("ilc.q_cutoff_xy_hz", i.q_cutoff_xy_hz())]
        {
            if !(cutoff == 0.0 || (cutoff >= MIN_Q_CUTOFF_HZ && cutoff < nyquist)) {
                return Err(value(
                    key,
                    format!(
                        "must be 0 (no filter) or lie in [{MIN_Q_CUTOFF_HZ}, {nyquist}) Hz (below the Nyquist \
                         frequency of timing.dt_s = {} s), got {}",
                        Num(tm.dt_s),
                        Num(cutoff)
                    ),
                ));
            }
        }
        if !(1..=MAX_BASIS_SPACING).contains(&i.basis_spacing_samples) {
            return Err(value(
                "ilc.basis_spacing_samples",
                format!("must lie in 1 to {MAX_BASIS_SPACING} samples, got {}", i.basis_spacing_samples),
            ));
        }
        if let Some(after) = i.averaging_after.filter(|&a| a > MAX_ITERATIONS) {
            return Err(value(
                "ilc.averaging_after",
                format!("must be 0 (constant gain) to {MAX_ITERATIONS} updates, got {after}"),
            ));
        }
        if !(i.divergence_factor > 1.0 && i.divergence_factor <= 1e6) {
            return Err(value(
                "ilc.divergence_factor",
                format!("must lie in (1, 1e6], got {}", Num(i.divergence_factor)),
            ));
        }

        let s = &self.smc;
        above_zero_within("smc.lambda", s.lambda, 1000.0, "1/s")?;
        within("smc.k", s.k, 0.0, 1000.0, "m/s^2")?;
        within("smc.c", s.c, 0.0, 1000.0, "1/s")?;
        // Its linear part is a PD loop with k_d = lambda + c, k_p = c lambda (c = 0 leaves the
        // switching term alone to pull the error in).
        if !loop_stable(s.c * s.lambda, s.lambda + s.c, tm.dt_s, p.feedback_delay_samples, true) {
            return Err(value(
                "smc.c",
                format!(
                    "{} with smc.lambda = {} makes the sliding-mode loop unstable at timing.dt_s = {} s: \
                     (lambda + c) dt must stay well below 1",
                    Num(s.c),
                    Num(s.lambda),
                    Num(tm.dt_s)
                ),
            ));
        }
        within("smc.boundary_layer", s.boundary_layer, 1e-6, 1000.0, "m/s")?;
        within("smc.integral", s.integral, 0.0, 1000.0, "1/s^2")?;

        let r = &self.rl;
        for (key, x) in [
            ("rl.kp_min", r.kp_min),
            ("rl.kp_max", r.kp_max),
            ("rl.kd_min", r.kd_min),
            ("rl.kd_max", r.kd_max),
        ] {
            within(key, x, -MAX_LEARNING_GAIN, MAX_LEARNING_GAIN, "")?;
        }
        if r.kp_max < r.kp_min {
            return Err(value(
                "rl.kp_max",
                format!("{} is below rl.kp_min = {}", Num(r.kp_max), Num(r.kp_min)),
            ));
        }
        if r.kd_max < r.kd_min {
            return Err(value(
                "rl.kd_max",
                format!("{} is below rl.kd_min = {}", Num(r.kd_max), Num(r.kd_min)),
            ));
        }
        if !(r.step.is_finite() && r.step > 0.0) {
            return Err(value("rl.step", format!("must be positive, got {}", Num(r.step))));
        }
        let (n_kp, n_kd) = r.grid_shape();
        if n_kp.saturating_mul(n_kd) > MAX_GRID_POINTS {
            return Err(value(
                "rl.step",
                format!(
                    "{} makes a grid of {n_kp} x {n_kd} points over rl.kp_min..kp_max, rl.kd_min..kd_max; \
                     at most {MAX_GRID_POINTS} points are allowed",
                    Num(r.step)
                ),
            ));
        }
        if !(r.kp_min..=r.kp_max).contains(&r.start_kp) {
            return Err(value(
                "rl.start_kp",
                format!("{} is outside [{}, {}]", Num(r.start_kp), Num(r.kp_min), Num(r.kp_max)),
            ));
        }
        if !(r.kd_min..=r.kd_max).contains(&r.start_kd) {
            return Err(value(
                "rl.start_kd",
                format!("{} is outside [{}, {}]", Num(r.start_kd), Num(r.kd_min), Num(r.kd_max)),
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
        let actions = r.episodes as u64 * r.actions_per_episode as u64;
        if actions > MAX_RL_ACTIONS {
            return Err(value(
                "rl.episodes",
                format!(
                    "{} episodes x rl.actions_per_episode = {} make {actions} actions; at most {MAX_RL_ACTIONS} \
                     are allowed",
                    r.episodes, r.actions_per_episode
                ),
            ));
        }
        if !(2..=MAX_TUNER_BUDGET).contains(&r.budget) {
            return Err(value("rl.budget", format!("must lie in [2, {MAX_TUNER_BUDGET}], got {}", r.budget)));
        }
        let per_evaluation = r.iterations_per_evaluation;
        if !(2..=MAX_ITERATIONS_PER_EVALUATION).contains(&per_evaluation) {
            return Err(value(
                "rl.iterations_per_evaluation",
                format!(
                    "must lie in [2, {MAX_ITERATIONS_PER_EVALUATION}] (2 to see a change), got {per_evaluation}"
                ),
            ));
        }
        run_samples("rl.iterations_per_evaluation", per_evaluation, horizon)?;
        for (key, x, limit) in [
            ("rl.precision_weight", r.precision_weight, 1000.0),
            ("rl.settling_weight", r.settling_weight, 1000.0),
            ("rl.divergence_penalty", r.divergence_penalty, 1e6),
            ("rl.initial_q", r.initial_q, 1e6),
        ] {
            within(key, x, -limit, limit, "")?;
        }
        for (key, pair) in
            [("rl.paper_precision", r.paper_precision), ("rl.paper_stability", r.paper_stability)]
        {
            if let Some(x) = pair.into_iter().find(|x| !(0.0..=1000.0).contains(x)) {
                return Err(value(key, format!("each constant must lie in [0, 1000], got {}", Num(x))));
            }
        }

        if tm.tick_spin_us as f64 * 1e-6 >= tm.dt_s {
            return Err(value(
                "timing.tick_spin_us",
                format!("must be shorter than the period ({} s), got {} us", Num(tm.dt_s), tm.tick_spin_us),
            ));
        }
        if tm.spin_budget_us > 1_000_000 {
            return Err(value(
                "timing.spin_budget_us",
                format!("must lie in [0, 1000000] us (1 s), got {}", tm.spin_budget_us),
            ));
        }
        above_zero_within("timing.lockstep_timeout_s", tm.lockstep_timeout_s, 3600.0, "s")?;
        for (key, periods) in [
            ("timing.stale_command_periods", tm.stale_command_periods),
            ("timing.stale_state_periods", tm.stale_state_periods),
        ] {
            if !(1..=10_000).contains(&periods) {
                return Err(value(key, format!("must lie in [1, 10000] periods, got {periods}")));
            }
        }
        if tm.plant_wait == WaitStrategy::Spin && tm.controller_wait == WaitStrategy::Spin {
            return Err(value(
                "timing.controller_wait",
                "plant and controller cannot both spin: two spinners starve a 2-core machine; \
                 make one of them `event` or `hybrid`"
                    .into(),
            ));
        }
        if !(1..=MAX_ITERATIONS).contains(&self.run.iterations) {
            return Err(value(
                "run.iterations",
                format!("must lie in [1, {MAX_ITERATIONS}], got {}", self.run.iterations),
            ));
        }
        run_samples("run.iterations", self.run.iterations, horizon)?;
        if self.run.method == crate::wire::Method::Hold {
            return Err(value("run.method", "must be `pid`, `ilc` or `smc`".into()));
        }
        if !self.fleet.is_single() {
            self.fleet_scenarios()?;
        }
        Ok(())
    }
}

/// A number as an error message shows it: `1e300`, not three hundred digits.
struct Num(f64);

impl std::fmt::Display for Num {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let a = self.0.abs();
        if self.0 == 0.0 || !self.0.is_finite() || (1e-4..1e9).contains(&a) {
            write!(f, "{}", self.0)
        } else {
            write!(f, "{:e}", self.0)
        }
    }
}

/// `[vehicle]`'s bounds (the model's, and the true vehicle's under `[plant]`), sampled at `dt_s`.
fn validate_vehicle(v: &Vehicle, dt_s: f64) -> Result<(), ConfigError> {
    within("vehicle.mass_kg", v.mass_kg, 0.01, 1000.0, "kg")?;
    within("vehicle.jxx_kg_m2", v.jxx_kg_m2, 1e-6, 1e4, "kg m^2")?;
    within("vehicle.jyy_kg_m2", v.jyy_kg_m2, 1e-6, 1e4, "kg m^2")?;
    within("vehicle.jzz_kg_m2", v.jzz_kg_m2, 1e-6, 1e4, "kg m^2")?;
    // A rigid body's principal inertias obey the triangle inequality; the model's gyroscopic
    // terms (J_a - J_b) / J_c stay within [-1, 1] only then.
    for (key, j, others) in [
        ("vehicle.jxx_kg_m2", v.jxx_kg_m2, v.jyy_kg_m2 + v.jzz_kg_m2),
        ("vehicle.jyy_kg_m2", v.jyy_kg_m2, v.jxx_kg_m2 + v.jzz_kg_m2),
        ("vehicle.jzz_kg_m2", v.jzz_kg_m2, v.jxx_kg_m2 + v.jyy_kg_m2),
    ] {
        if j > others * (1.0 + 1e-9) {
            return Err(value(
                key,
                format!(
                    "{} kg m^2 exceeds the sum of the other two inertias, {} kg m^2; it must be at most that",
                    Num(j),
                    Num(others)
                ),
            ));
        }
    }
    within("vehicle.arm_length_m", v.arm_length_m, 0.01, 10.0, "m")?;
    within("vehicle.thrust_coeff", v.thrust_coeff, 1e-10, 1.0, "N/(rad/s)^2")?;
    within("vehicle.moment_coeff", v.moment_coeff, 1e-12, 1.0, "N m/(rad/s)^2")?;
    within("vehicle.max_rotor_speed_rad_s", v.max_rotor_speed_rad_s, 1.0, 1e5, "rad/s")?;
    within("vehicle.gravity_m_s2", v.gravity_m_s2, 0.1, 100.0, "m/s^2")?;
    let lift = 4.0 * v.max_rotor_force_n();
    if lift <= v.hover_thrust_n() {
        return Err(value(
            "vehicle.max_rotor_speed_rad_s",
            format!(
                "{} rad/s gives at most {:.3} N of thrust, not enough to hover ({:.3} N)",
                Num(v.max_rotor_speed_rad_s),
                lift,
                v.hover_thrust_n()
            ),
        ));
    }
    if lift > MAX_THRUST_TO_WEIGHT * v.hover_thrust_n() {
        return Err(value(
            "vehicle.max_rotor_speed_rad_s",
            format!(
                "{} rad/s gives {:.4e} N of thrust, {:.0} times the weight; at most {MAX_THRUST_TO_WEIGHT} \
                 times is allowed (lower it, or vehicle.thrust_coeff)",
                Num(v.max_rotor_speed_rad_s),
                lift,
                lift / v.hover_thrust_n()
            ),
        ));
    }

    // The yaw lever: a propeller's drag acts within its radius (so within the arm), and a
    // vanishing one makes the mixer turn any yaw command into rotor forces that clip.
    if !(MIN_YAW_LEVER_M..=v.arm_length_m).contains(&v.yaw_coeff_m()) {
        return Err(value(
            "vehicle.moment_coeff",
            format!(
                "gives a yaw lever C_m / C_T = {} m; it must lie in [{MIN_YAW_LEVER_M}, {}] m (up to the \
                 arm length)",
                Num(v.yaw_coeff_m()),
                Num(v.arm_length_m)
            ),
        ));
    }
    // One period at full rotor authority must not spin the vehicle round: the forward-Euler
    // model (and any controller at this rate) cannot resolve a faster body.
    let force = v.max_rotor_force_n();
    for (key, axis, torque, inertia) in [
        ("vehicle.jxx_kg_m2", "roll", v.arm_length_m * force, v.jxx_kg_m2),
        ("vehicle.jyy_kg_m2", "pitch", v.arm_length_m * force, v.jyy_kg_m2),
        ("vehicle.jzz_kg_m2", "yaw", 2.0 * v.yaw_coeff_m() * force, v.jzz_kg_m2),
    ] {
        let turn = torque / inertia * dt_s * dt_s;
        if turn > MAX_TURN_PER_PERIOD_RAD {
            return Err(value(
                key,
                format!(
                    "at full rotor authority the {axis} turns {} rad in one period of timing.dt_s = {} s; \
                     at most {MAX_TURN_PER_PERIOD_RAD} rad is allowed (a larger inertia, weaker rotors or a \
                     shorter period)",
                    Num(turn),
                    Num(dt_s)
                ),
            ));
        }
    }
    within("vehicle.motor_time_constant_s", v.motor_time_constant_s, 0.0, MAX_MOTOR_TIME_CONSTANT_S, "s")?;
    plant::whole_periods("vehicle.command_delay_s", v.command_delay_s, dt_s)?;
    Ok(())
}

fn value(key: &'static str, message: String) -> ConfigError {
    ConfigError::Value { key, message }
}

/// `x` in [lo, hi] (`unit` after the bounds in the message).
fn within(key: &'static str, x: f64, lo: f64, hi: f64, unit: &str) -> Result<(), ConfigError> {
    if (lo..=hi).contains(&x) {
        Ok(())
    } else {
        let unit = if unit.is_empty() { String::new() } else { format!(" {unit}") };
        Err(value(key, format!("must lie in [{}, {}]{unit}, got {}", Num(lo), Num(hi), Num(x))))
    }
}

/// `x` in (0, hi].
fn above_zero_within(key: &'static str, x: f64, hi: f64, unit: &str) -> Result<(), ConfigError> {
    if x > 0.0 && x <= hi {
        Ok(())
    } else {
        Err(value(key, format!("must lie in (0, {}] {unit}, got {}", Num(hi), Num(x))))
    }
}

fn unit_interval(key: &'static str, x: f64) -> Result<(), ConfigError> {
    if (0.0..=1.0).contains(&x) {
        Ok(())
    } else {
        Err(value(key, format!("must lie in [0, 1], got {}", Num(x))))
    }
}

/// True when the sampled loop e'' = -k_p e - k_d e' (forward Euler at `dt`, the gains acting
/// `delay` periods late, 0 or 1) has every pole inside the unit circle, by Jury's test of
/// z^2 + (a - 2) z + (1 - a + b), or with the delay z^3 - 2 z^2 + (1 + a) z + (b - a), where
/// a = k_d dt and b = k_p dt^2. `marginal` accepts k_p = 0 (a pole at 1: no restoring term).
fn loop_stable(kp: f64, kd: f64, dt: f64, delay: u32, marginal: bool) -> bool {
    let (a, b) = (kd * dt, kp * dt * dt);
    let restoring = if marginal { b >= 0.0 } else { b > 0.0 };
    if delay == 0 {
        return restoring && b < a && a < 2.0 + b / 2.0;
    }
    let (c2, c1, c0) = (-2.0, 1.0 + a, b - a);
    restoring && 4.0 + 2.0 * a - b > 0.0 && c0.abs() < 1.0 && (c0 * c0 - 1.0).abs() > (c0 * c2 - c1).abs()
}

/// `iterations` of `horizon + 1` samples within [`MAX_RUN_SAMPLES`].
fn run_samples(key: &'static str, iterations: u32, horizon: usize) -> Result<(), ConfigError> {
    let samples = iterations as u64 * (horizon as u64 + 1);
    if samples <= MAX_RUN_SAMPLES {
        return Ok(());
    }
    Err(value(
        key,
        format!(
            "{iterations} iterations of {} samples (trajectory.duration_s / timing.dt_s + 1) make {samples}; \
             at most {MAX_RUN_SAMPLES} are allowed, so at most {} iterations of this trajectory",
            horizon + 1,
            MAX_RUN_SAMPLES / (horizon as u64 + 1)
        ),
    ))
}

/// Why [`read_capped`] failed.
#[derive(Debug)]
pub enum Capped {
    /// The OS refused (or the text is not UTF-8).
    Io(std::io::Error),
    /// More than the limit.
    TooLarge,
}

/// Reads a text file of at most `limit` bytes, reading no more than `limit + 1` of it whatever
/// it is (a device, a FIFO's stream).
pub fn read_capped(path: &Path, limit: usize) -> Result<String, Capped> {
    use std::io::Read as _;
    let file = std::fs::File::open(path).map_err(Capped::Io)?;
    let mut bytes = Vec::new();
    file.take(limit as u64 + 1).read_to_end(&mut bytes).map_err(Capped::Io)?;
    if bytes.len() > limit {
        return Err(Capped::TooLarge);
    }
    String::from_utf8(bytes).map_err(|e| Capped::Io(std::io::Error::new(std::io::ErrorKind::InvalidData, e)))
}

/// `text` cut to [`MAX_QUOTED_BYTES`] (at a character boundary) with `...` and the full length,
/// so an error quoting a huge value stays one short line.
pub fn shorten(text: &str) -> String {
    if text.len() <= MAX_QUOTED_BYTES {
        return text.to_string();
    }
    let mut end = MAX_QUOTED_BYTES;
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    format!("{}... ({} bytes)", &text[..end], text.len())
}

/// A TOML error as one line: where it is (line, column and the line itself, shortened) and the
/// parser's message, which names the key or the value (shortened).
pub fn toml_error_line(text: &str, error: &toml::de::Error) -> String {
    let message: Vec<String> =
        error.message().lines().map(str::trim).filter(|l| !l.is_empty()).map(shorten).collect();
    let message = message.join("; ");
    let Some(span) = error.span() else { return message };
    let mut start = span.start.min(text.len());
    while !text.is_char_boundary(start) {
        start -= 1;
    }
    let before = text.as_bytes()[..start].iter().filter(|&&b| b == b'\n').count();
    let line_start = text[..start].rfind('\n').map_or(0, |i| i + 1);
    let line_text = text[line_start..].lines().next().unwrap_or("").trim();
    format!("line {}, column {}: `{}`: {message}", before + 1, start - line_start + 1, shorten(line_text))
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
    fn a_single_vehicle_has_no_fleet_section_and_is_its_own_fleet() {
        let single = Scenario::default();
        assert!(!single.to_toml().contains("fleet"));
        assert_eq!(single.fleet_scenarios().unwrap(), vec![single]);
    }

    #[test]
    fn each_vehicle_of_a_fleet_has_its_seed_and_its_changes() {
        let text = "seed = 10\n[fleet]\nvehicles = 3\n\
                    [[fleet.vehicle]]\n\
                    [[fleet.vehicle]]\nvehicle = { mass_kg = 0.6 }\nnoise = { accel_m_s2 = 0.0 }\n";
        let fleet = Scenario::from_toml(text, "test").unwrap();
        assert_eq!(Scenario::from_toml(&fleet.to_toml(), "round trip").unwrap(), fleet);
        let members = fleet.fleet_scenarios().unwrap();
        let base = Scenario { seed: 10, ..Scenario::default() };
        // Vehicle 1 with an empty entry is the single-vehicle run; the others differ only in
        // their seed and their own changes.
        assert_eq!(members[0], base);
        let mut second = Scenario { seed: 11, ..base.clone() };
        second.vehicle.mass_kg = 0.6;
        second.noise.accel_m_s2 = 0.0;
        assert_eq!(members[1], second);
        assert_eq!(members[2], Scenario { seed: 12, ..base.clone() });
        let own =
            Scenario::from_toml("[fleet]\nvehicles = 2\n[[fleet.vehicle]]\n[[fleet.vehicle]]\nseed = 0", "t");
        assert_eq!(own.unwrap().fleet_scenarios().unwrap()[1].seed, 0, "a vehicle's own seed wins");
        // Entries beyond the vehicles flown are not flown: `--vehicles 1` of that fleet is
        // vehicle 1 alone.
        let one = Scenario { fleet: Fleet { vehicles: 1, ..fleet.fleet.clone() }, ..fleet.clone() };
        assert_eq!(one.fleet_scenarios().unwrap(), vec![base]);
    }

    #[test]
    fn the_learner_names_are_the_scenario_file_names() {
        for kind in [RewardKind::Paper, RewardKind::Bounded, RewardKind::Outcome, RewardKind::Final] {
            assert_eq!(toml::Value::try_from(kind).unwrap().as_str(), Some(kind.name()));
        }
        for tuner in [Tuner::Bayes, Tuner::QLearning] {
            assert_eq!(toml::Value::try_from(tuner).unwrap().as_str(), Some(tuner.name()));
        }
    }

    #[test]
    fn a_bad_fleet_is_named() {
        for (toml, expected) in [
            ("[fleet]\nvehicles = 0", "`fleet.vehicles`: must lie in [1, 16], got 0"),
            ("[fleet]\nvehicles = 17", "`fleet.vehicles`"),
            ("[fleet]\nvehicles = 2\n[[fleet.vehicle]]\nrun = { iterations = 3 }", "`run` is not a key"),
            (
                "[fleet]\nvehicles = 2\n[[fleet.vehicle]]\n[[fleet.vehicle]]\nvehicle = { mass_kg = -1.0 }",
                "fleet vehicle 2 ([[fleet.vehicle]] entry 2): invalid value for `vehicle.mass_kg`",
            ),
            ("[fleet]\nvehicles = 2\n[[fleet.vehicle]]\nvehicle = { mas_kg = 1.0 }", "mas_kg"),
            ("[fleet]\nvehicles = 2\n[[fleet.vehicle]]\nnoise = 3", "fleet vehicle 1"),
        ] {
            let e = error_of(toml);
            assert!(e.contains(expected), "{toml:?}: {e}");
        }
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

    /// Every value the robustness issue found accepted (or crashing a process), refused here.
    #[test]
    fn out_of_bounds_values_are_named() {
        for (toml, key) in [
            // Panics and aborts in the processes.
            ("[timing]\nlockstep_timeout_s = 1e300", "timing.lockstep_timeout_s"),
            ("[trajectory]\nduration_s = 1e9", "trajectory.duration_s"),
            ("[trajectory]\nduration_s = 1e17", "trajectory.duration_s"),
            ("[trajectory]\nduration_s = 3600.01", "trajectory.duration_s"),
            ("[timing]\ndt_s = 0.0001\n[trajectory]\nduration_s = 60.0", "trajectory.duration_s"),
            ("[rl]\nstep = 1e-9", "rl.step"),
            ("[rl]\nstep = 0.005", "rl.step"),
            ("[rl]\nkp_min = -1e300\nkp_max = 1e300", "rl.kp_min"),
            ("[rl]\nkp_max = 1e300", "rl.kp_max"),
            ("[rl]\niterations_per_evaluation = 4294967295", "rl.iterations_per_evaluation"),
            ("[rl]\niterations_per_evaluation = 101", "rl.iterations_per_evaluation"),
            (
                "[trajectory]\nduration_s = 3600.0\n[rl]\niterations_per_evaluation = 20",
                "rl.iterations_per_evaluation",
            ),
            ("[rl]\nepisodes = 10000\nactions_per_episode = 11", "rl.episodes"),
            // Accepted, then NaN or infinite results.
            ("[noise]\naccel_m_s2 = 1e308", "noise.accel_m_s2"),
            ("[noise]\nposition_m = 1e300", "noise.position_m"),
            ("[trajectory]\nkind = \"circle\"\nradius_m = 1.7e308", "trajectory.radius_m"),
            ("[trajectory]\nkind = \"circle\"\nlap_period_s = 1e-320", "trajectory.lap_period_s"),
            ("[trajectory]\nramp_s = 1e-300", "trajectory.ramp_s"),
            ("[trajectory]\naltitude_m = 1e300", "trajectory.altitude_m"),
            ("[vehicle]\nmass_kg = 1e-300", "vehicle.mass_kg"),
            ("[vehicle]\njxx_kg_m2 = 1e-300", "vehicle.jxx_kg_m2"),
            ("[vehicle]\nthrust_coeff = 1e300", "vehicle.thrust_coeff"),
            ("[vehicle]\nmax_rotor_speed_rad_s = 100000.0", "vehicle.max_rotor_speed_rad_s"),
            ("[vehicle]\ngravity_m_s2 = 1e-300", "vehicle.gravity_m_s2"),
            ("[rl]\npaper_precision = [nan, 0.5]", "rl.paper_precision"),
            ("[rl]\npaper_stability = [0.8, inf]", "rl.paper_stability"),
            ("[rl]\nprecision_weight = 1e308", "rl.precision_weight"),
            ("[rl]\nsettling_weight = 1e308", "rl.settling_weight"),
            ("[rl]\ndivergence_penalty = -1e308", "rl.divergence_penalty"),
            ("[rl]\ninitial_q = 1e308", "rl.initial_q"),
            ("[pid]\nkpz = 1e308", "pid.kpz"),
            ("[pid]\nattitude_kp = 1e300", "pid.attitude_kp"),
            ("[ilc]\nkp = 1e300", "ilc.kp"),
            ("[ilc]\nq_cutoff_hz = 1e-300", "ilc.q_cutoff_hz"),
            ("[ilc]\ndivergence_factor = inf", "ilc.divergence_factor"),
            ("[smc]\nk = 1e308", "smc.k"),
            ("[smc]\nboundary_layer = 1e-320", "smc.boundary_layer"),
            // Physics no vehicle has, and loops too fast for their period.
            ("[vehicle]\njxx_kg_m2 = 767.0", "vehicle.jxx_kg_m2"),
            ("[vehicle]\njzz_kg_m2 = 7.8e-6", "vehicle.jzz_kg_m2"),
            ("[vehicle]\nmoment_coeff = 1.0", "vehicle.moment_coeff"),
            ("[vehicle]\nmoment_coeff = 1e-12", "vehicle.moment_coeff"),
            ("[timing]\ndt_s = 0.1\ntick_spin_us = 0", "vehicle.jxx_kg_m2"),
            ("[vehicle]\ngravity_m_s2 = 1.0", "pid.u1_bias"),
            ("[vehicle]\nmass_kg = 10.0\nmax_rotor_speed_rad_s = 5000.0", "pid.u1_bias"),
            ("[pid]\nattitude_kp = 7275.0", "pid.attitude_kp"),
            ("[pid]\nattitude_kd = 0.0", "pid.attitude_kd"),
            ("[pid]\nyaw_kd = 500.0", "pid.yaw_kd"),
            ("[pid]\nkdz = 9764.0", "pid.kdz"),
            ("[pid]\nkpxy = 5000.0", "pid.kpxy"),
            ("[pid]\nkiz = 100.0", "pid.kiz"),
            ("[pid]\nfeedback_delay_samples = 5", "pid.feedback_delay_samples"),
            ("[smc]\nc = 1000.0\nlambda = 1000.0", "smc.c"),
            // The period is named, not the filter whose bound depends on it.
            ("[timing]\ndt_s = 30.0", "timing.dt_s"),
            ("[timing]\ndt_s = 1e-9", "timing.dt_s"),
            ("[timing]\nspin_budget_us = 18446744073709551615", "timing.spin_budget_us"),
            ("[timing]\nstale_state_periods = 4294967295", "timing.stale_state_periods"),
            ("[run]\niterations = 100000000", "run.iterations"),
            ("[run]\niterations = 1001", "run.iterations"),
            ("[trajectory]\nduration_s = 3600.0\n[run]\niterations = 17", "run.iterations"),
        ] {
            let e = error_of(toml);
            assert!(e.contains(&format!("`{key}`")), "{toml:?} gave {e:?}, expected it to name {key}");
            assert!(e.contains("must") || e.contains("at most"), "{toml:?}: {e:?} says what is allowed");
            assert!(!e.contains('\n'), "{toml:?}: one line, got {e:?}");
        }
    }

    /// Values the tests, docs and benchmarks use stay valid, and so does each bound itself.
    #[test]
    fn documented_values_and_the_bounds_themselves_are_valid() {
        for toml in [
            "[trajectory]\nduration_s = 1.0",
            "[trajectory]\nduration_s = 4.0",
            "[trajectory]\nduration_s = 20.0",
            "[trajectory]\nduration_s = 3600.0",
            "[timing]\ndt_s = 0.0001\ntick_spin_us = 50\n[trajectory]\nduration_s = 36.0",
            "[timing]\ndt_s = 0.05\ntick_spin_us = 0\n[ilc]\nq_cutoff_hz = 9.9\n[trajectory]\nduration_s = 60.0",
            "[run]\niterations = 400",
            "[run]\niterations = 1000",
            "[trajectory]\nduration_s = 3600.0\n[run]\niterations = 16",
            "[rl]\nstep = 0.01",
            "[rl]\nkp_min = -100.0\nkp_max = 100.0\nkd_min = -100.0\nkd_max = 100.0\nstep = 1.0",
            "[rl]\niterations_per_evaluation = 100",
            "[rl]\nepisodes = 2000\nactions_per_episode = 50",
            "[rl]\nepisodes = 4\nactions_per_episode = 10\niterations_per_evaluation = 2",
            "[ilc]\nq_cutoff_hz = 0.0",
            "[ilc]\nq_cutoff_hz = 0.001",
            "[ilc]\nkp = -0.1",
            "[trajectory]\nkind = \"circle\"\nradius_m = 1000.0\nlap_period_s = 1.0\nramp_s = 0.001",
            "[vehicle]\nmass_kg = 0.01\nmax_rotor_speed_rad_s = 1000.0\nthrust_coeff = 3e-8\nmoment_coeff = 4e-10\n[pid]\nu1_bias = \"hover\"",
            "[timing]\nlockstep_timeout_s = 3600.0\nspin_budget_us = 1000000",
        ] {
            if let Err(e) = Scenario::from_toml(toml, "test") {
                panic!("{toml:?} should be valid: {e}");
            }
        }
    }

    #[test]
    fn grid_shape_saturates_instead_of_overflowing() {
        assert_eq!(Rl::default().grid_shape(), (41, 41));
        let huge = Rl { kp_min: -1e300, kp_max: 1e300, step: 1e-300, ..Rl::default() };
        assert_eq!(huge.grid_shape().0, u64::MAX);
        let nan = Rl { step: f64::NAN, ..Rl::default() };
        assert_eq!(nan.grid_shape(), (1, 1));
    }

    #[test]
    fn errors_quote_at_most_a_few_hundred_bytes_on_one_line() {
        let long = "a".repeat(5 << 20);
        for toml in [
            format!("[run]\nmethod = \"{long}\""),
            format!("[trajectory]\nkind = \"{long}\""),
            format!("{long} = 1"),
            format!("seed = \"{long}\""),
        ] {
            let e = error_of(&toml);
            assert!(e.len() < 4 * MAX_QUOTED_BYTES, "{} bytes: {}", e.len(), &e[..400.min(e.len())]);
            assert!(!e.contains('\n'), "{e}");
            assert!(e.contains("line "), "{e}");
        }
        assert_eq!(shorten("short"), "short");
        let cut = shorten(&"é".repeat(300));
        assert!(cut.starts_with('é') && cut.ends_with("... (600 bytes)"), "{cut}");
    }

    #[test]
    fn oversized_files_are_refused_before_parsing() {
        let e = Scenario::from_file(Path::new("/dev/zero")).unwrap_err();
        assert!(matches!(e, ConfigError::TooLarge { .. }), "{e}");
        let dir = std::env::temp_dir().join(format!("rlilc-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("big.toml");
        std::fs::write(&path, format!("# {}\n", "x".repeat(MAX_SCENARIO_BYTES))).unwrap();
        let e = Scenario::from_file(&path).unwrap_err().to_string();
        assert!(e.contains("larger than"), "{e}");
        std::fs::write(&path, format!("# {}\n", "x".repeat(MAX_SCENARIO_BYTES - 3))).unwrap();
        assert_eq!(Scenario::from_file(&path).unwrap(), Scenario::default(), "the limit itself is allowed");
        std::fs::remove_dir_all(&dir).unwrap();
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
