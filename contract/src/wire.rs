//! The messages that cross process boundaries.
//!
//! Every type here is `#[repr(C)]`, fixed-size and [`ZeroCopySend`], so it lives in shared memory
//! as is. iceoryx2 checks the type *name*, size and alignment when a service is opened, not the
//! fields: **bump the `.vN` suffix of `type_name` whenever a layout or a meaning changes**, so a
//! process built from another version is refused instead of silently misreading bytes.
//!
//! Conventions: positions in metres in the NED world frame (z down), angles in radians
//! (roll, pitch, yaw; ZYX Euler), times as `CLOCK_MONOTONIC` nanoseconds (comparable between
//! processes on one host). Enumerations travel as `u32` codes with conversion helpers, so a code
//! from a newer peer is an error rather than undefined behaviour.
//!
//! The recorded types also derive serde and schemars: the recorder writes them as JSON, and a
//! field's doc comment is its description in the recordings' JSON Schemas, so each says what a
//! reader of the file needs (the unit in brackets, codes and bits spelled out).

use iceoryx2::prelude::ZeroCopySend;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Declares a module of `u32` bit flags and `ALL`, the table of (name, bit, description) that
/// generated bindings and the contract document are written from.
macro_rules! bit_flags {
    ($(#[doc = $mod_doc:literal])+ pub mod $module:ident {
        $($(#[doc = $doc:literal])+ pub const $name:ident = $bit:expr;)+
    }) => {
        $(#[doc = $mod_doc])+
        pub mod $module {
            $($(#[doc = $doc])+ pub const $name: u32 = $bit;)+
            /// Every flag: (name, bit, description).
            pub const ALL: &[(&str, u32, &str)] = &[$((stringify!($name), $name, concat!($($doc),+))),+];
        }
    };
}

bit_flags! {
    /// Bit flags of [`State::flags`].
    pub mod state_flags {
        /// The plant is flying its failsafe (level attitude, hover thrust) because commands went
        /// stale or were rejected.
        pub const FAILSAFE = 1 << 0;
        /// The plant has not started a flight yet (waiting for the first reset request), or the
        /// run ended; it holds its state and does not integrate.
        pub const IDLE = 1 << 1;
        /// `true_position_m`/`true_velocity_m_s` hold ground truth (a simulator). A bridge to a
        /// real vehicle clears it and puts its best estimate there instead.
        pub const GROUND_TRUTH = 1 << 2;
        /// At least one rotor force was clipped to its limits in the step that produced this
        /// state.
        pub const SATURATED = 1 << 3;
        /// The command answering the previous state was rejected (a NaN or infinite input, an
        /// input beyond ten times what the rotors can produce, or stamps that do not fit): it
        /// was not applied and counts as missing toward the failsafe.
        pub const COMMAND_REJECTED = 1 << 4;
        /// Since the previous state, a command came from a publisher other than the commander
        /// the last reset request introduced: it was ignored (never applied, never timed).
        pub const FOREIGN_COMMAND = 1 << 5;
        /// A bridge: the vehicle no longer flies the plant's commands (it left its offboard
        /// mode, disarmed, runs a failsafe of its own, or tumbles). The plant ends right after
        /// this state; the iteration is not learned from.
        pub const VEHICLE_FAULT = 1 << 6;
        /// A bridge: since the previous state, messages from a sender other than the vehicle
        /// (or, with signing, unsigned ones) were dropped; the iteration is not learned from.
        pub const UNTRUSTED_TRAFFIC = 1 << 7;
    }
}

bit_flags! {
    /// Why an iteration is not learned from ([`IterationReport::not_learned`]): what its states
    /// said.
    pub mod flight_flaws {
        /// The plant flew its failsafe (`FAILSAFE`) in at least one state.
        pub const FAILSAFE = 1 << 0;
        /// More than [`super::MAX_STALE_FRACTION`] of its states came after a period without a
        /// valid command (`stale_periods` > 0).
        pub const STALE = 1 << 1;
        /// The vehicle no longer flew the plant's commands (`VEHICLE_FAULT`).
        pub const VEHICLE_FAULT = 1 << 2;
        /// Messages from a stranger reached the plant's vehicle link (`UNTRUSTED_TRAFFIC`).
        pub const UNTRUSTED_TRAFFIC = 1 << 3;
    }
}

/// The names of the flaws in `bits` ([`flight_flaws`]), comma-separated, lower case.
pub fn describe_flaws(bits: u32) -> String {
    flight_flaws::ALL
        .iter()
        .filter(|(_, bit, _)| bits & bit != 0)
        .map(|(name, _, _)| name.to_lowercase().replace('_', " "))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The fraction of an iteration's states that may follow a period without a valid command
/// before the iteration is not learned from: a deadline missed now and then holds the previous
/// command for 10 ms, harmless; a controller stalled for a second of a 15 s flight is not.
pub const MAX_STALE_FRACTION: f64 = 0.01;

bit_flags! {
    /// Bit flags of [`Command::flags`].
    pub mod command_flags {
        /// The learned feedforward contributed to this command.
        pub const FEEDFORWARD_ACTIVE = 1 << 0;
        /// The ILC divergence guard tripped: the feedforward was dropped, feedback only.
        pub const DIVERGED = 1 << 1;
        /// The sample lies past the iteration's horizon (the controller answers it, but it is not
        /// part of the iteration's metrics).
        pub const PAST_HORIZON = 1 << 2;
    }
}

/// One sample of the vehicle, published by the plant once per period (100 Hz).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema)]
#[repr(C)]
#[type_name("rlilc::State.v1")]
pub struct State {
    /// Plant sequence number: +1 per published state, never reset during a plant's life.
    pub seq: u64,
    /// Iteration (trial) index this sample belongs to.
    pub iteration: u32,
    /// Sample index n within the iteration (t = n dt).
    pub sample: u32,
    /// Monotonic time at which the plant published this state [ns].
    pub published_ns: u64,
    /// Simulated time since the iteration started [s].
    pub time_s: f64,
    /// Measured position, what a controller may use (truth plus measurement noise) [m, NED].
    pub measured_position_m: [f64; 3],
    /// Measured velocity [m/s, NED].
    pub measured_velocity_m_s: [f64; 3],
    /// Ground-truth position (see [`state_flags::GROUND_TRUTH`]); metrics use this [m, NED].
    pub true_position_m: [f64; 3],
    /// Ground-truth velocity [m/s, NED].
    pub true_velocity_m_s: [f64; 3],
    /// Euler angles (roll, pitch, yaw), ZYX [rad].
    pub attitude_rad: [f64; 3],
    /// Euler angle rates (roll, pitch, yaw) [rad/s].
    pub attitude_rate_rad_s: [f64; 3],
    /// Rotor forces F1..F4 applied in the step that produced this state, after clipping [N].
    pub rotor_force_n: [f64; 4],
    /// Sequence number of the command applied in the step that produced this state
    /// (`u64::MAX` when none was: idle, failsafe or first sample).
    pub applied_command_seq: u64,
    /// Rotor-force clip events since the plant started.
    pub saturation_count: u64,
    /// Consecutive periods without a valid command (missing or rejected).
    pub stale_periods: u32,
    /// [`state_flags`] bits: 1 failsafe, 2 idle, 4 ground truth, 8 saturated, 16 command
    /// rejected, 32 foreign command, 64 vehicle fault, 128 untrusted traffic.
    pub flags: u32,
}

impl State {
    /// Every floating-point field, in layout order: time, measured and true position and
    /// velocity, attitude and its rates, rotor forces.
    pub fn floats(&self) -> impl Iterator<Item = f64> + '_ {
        [self.time_s]
            .into_iter()
            .chain(self.measured_position_m)
            .chain(self.measured_velocity_m_s)
            .chain(self.true_position_m)
            .chain(self.true_velocity_m_s)
            .chain(self.attitude_rad)
            .chain(self.attitude_rate_rad_s)
            .chain(self.rotor_force_n)
    }
}

/// Which control law produced a command (wire code of [`Command::method`]). Its names (scenario
/// files, `--method`, tables) are [`Method::name`]'s; serde and clap derive the same from the
/// variants (a test checks they agree).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize, JsonSchema, clap::ValueEnum,
)]
#[serde(rename_all = "kebab-case")]
#[repr(u32)]
pub enum Method {
    /// PID feedback alone.
    Pid = 1,
    /// PID feedback plus the PD-type iterative-learning feedforward.
    Ilc = 2,
    /// Sliding-mode control with the reference-acceleration feedforward.
    Smc = 3,
    /// The controller holds (stale state or end of run): level attitude, hover thrust.
    #[value(skip)]
    Hold = 4,
}

impl Method {
    /// Every method, in code order.
    pub const ALL: [Method; 4] = [Self::Pid, Self::Ilc, Self::Smc, Self::Hold];

    /// Decodes a wire code; `None` for codes this build does not know.
    pub fn from_code(code: u32) -> Option<Self> {
        Some(match code {
            1 => Self::Pid,
            2 => Self::Ilc,
            3 => Self::Smc,
            4 => Self::Hold,
            _ => return None,
        })
    }

    /// The short name used in configs, logs and tables.
    pub fn name(self) -> &'static str {
        match self {
            Self::Pid => "pid",
            Self::Ilc => "ilc",
            Self::Smc => "smc",
            Self::Hold => "hold",
        }
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Control inputs answering one [`State`], published by the controller.
///
/// The loop-latency stamps travel with it: the plant subtracts `state_published_ns` from its own
/// receive time, and splits the total with `received_ns` and `published_ns`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema)]
#[repr(C)]
#[type_name("rlilc::Command.v1")]
pub struct Command {
    /// Controller sequence number: +1 per published command.
    pub seq: u64,
    /// Echo of the answered state's `seq`.
    pub state_seq: u64,
    /// Echo of the answered state's `published_ns` [ns].
    pub state_published_ns: u64,
    /// Monotonic time at which the controller took the state off the wire [ns].
    pub received_ns: u64,
    /// Monotonic time at which the controller published this command [ns].
    pub published_ns: u64,
    /// Echo of the answered state's iteration.
    pub iteration: u32,
    /// Echo of the answered state's sample index.
    pub sample: u32,
    /// U1 total thrust [N], U2 roll force difference [N], U3 pitch force difference [N],
    /// U4 yaw torque [N m]. This is what the plant applies.
    pub inputs: [f64; 4],
    /// Feedback part of (U1 [N], pitch set-point [rad], roll set-point [rad]).
    pub feedback: [f64; 3],
    /// Feedforward part of (U1 [N], pitch set-point [rad], roll set-point [rad]); zero for PID.
    pub feedforward: [f64; 3],
    /// [`Method`] code of the law that produced the command: 1 pid, 2 ilc, 3 smc, 4 hold.
    pub method: u32,
    /// [`command_flags`] bits: 1 feedforward active, 2 diverged, 4 past horizon.
    pub flags: u32,
}

/// An iceoryx2 port id (a `u128`) as two 64-bit halves, high first: the wire carries no `u128`
/// (its alignment differs between languages).
pub fn port_id_halves(id: u128) -> [u64; 2] {
    [(id >> 64) as u64, id as u64]
}

/// The port id that [`port_id_halves`] split.
pub fn port_id_of(halves: [u64; 2]) -> u128 {
    (halves[0] as u128) << 64 | halves[1] as u128
}

/// Controller -> plant: end the current iteration and start another from the initial state,
/// or end the run.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("rlilc::ResetRequest.v4")]
pub struct ResetRequest {
    /// Iteration the plant shall fly next (ignored when `end_of_run` is set).
    pub next_iteration: u32,
    /// 1: the run is over; the plant publishes its final loop statistics and idles.
    pub end_of_run: u32,
    /// iceoryx2 id of the requester's command publisher ([`port_id_halves`]): from this request
    /// on the plant applies commands from that publisher only.
    pub commander: [u64; 2],
    /// The noise a simulated plant draws in the next iteration: the realisation of
    /// (`noise_seed`, `noise_iteration`) ([`crate::random::NoiseKey`]). A run's own iterations
    /// draw (scenario seed, iteration); a learner's evaluation draws the same realisations
    /// wherever and whenever it is flown. A real vehicle ignores both.
    pub noise_seed: u64,
    /// See `noise_seed`.
    pub noise_iteration: u32,
    /// Padding, always 0.
    pub reserved: u32,
    /// The launch's commander key ([`crate::commander`]), high half first; `[0, 0]` from a
    /// requester that has none. A plant that has a key refuses a request without it.
    pub key: [u64; 2],
}

impl ResetRequest {
    /// Start `iteration`, drawing the noise of `noise`, obeying `commander` from now on.
    pub fn start(iteration: u32, noise: crate::random::NoiseKey, commander: [u64; 2]) -> Self {
        Self {
            next_iteration: iteration,
            end_of_run: 0,
            commander,
            noise_seed: noise.seed,
            noise_iteration: noise.iteration,
            reserved: 0,
            key: [0, 0],
        }
    }

    /// The same request carrying `key` (none: `[0, 0]`).
    pub fn with_key(self, key: Option<crate::commander::CommanderKey>) -> Self {
        Self { key: key.map_or([0, 0], |k| k.halves()), ..self }
    }

    /// End the run.
    pub fn end_of_run(commander: [u64; 2]) -> Self {
        Self { end_of_run: 1, commander, ..Self::default() }
    }

    /// The noise realisation the request asks for.
    pub fn noise(&self) -> crate::random::NoiseKey {
        crate::random::NoiseKey { seed: self.noise_seed, iteration: self.noise_iteration }
    }
}

/// Plant -> controller: answer to a [`ResetRequest`].
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("rlilc::ResetResponse.v2")]
pub struct ResetResponse {
    /// The iteration the plant now flies.
    pub iteration: u32,
    /// 1 when the request was carried out; 0 when it was refused (it came without the launch's
    /// commander key, or from another client than the one the plant is bound to), and then the
    /// other fields are 0.
    pub accepted: u32,
    /// Sequence number the plant's first state of the new iteration will carry.
    pub first_state_seq: u64,
    /// iceoryx2 id of the plant's state publisher ([`port_id_halves`]): the controller takes
    /// states from that publisher only.
    pub state_publisher: [u64; 2],
}

/// Percentiles of one latency distribution [ns].
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema)]
#[repr(C)]
#[type_name("rlilc::LatencyPercentiles.v1")]
pub struct LatencyPercentiles {
    /// Number of samples.
    pub count: u64,
    /// Median [ns].
    pub p50: u64,
    /// 90th percentile [ns].
    pub p90: u64,
    /// 99th percentile [ns].
    pub p99: u64,
    /// 99.9th percentile [ns].
    pub p999: u64,
    /// Largest sample [ns].
    pub max: u64,
}

impl LatencyPercentiles {
    /// "p50 1.8 us  p90 2.1 us  p99 6.2 us  p99.9 251.6 us  max 8118.3 us", for summaries.
    pub fn summary_us(&self) -> String {
        let us = |ns: u64| ns as f64 / 1e3;
        format!(
            "p50 {:.1} us  p90 {:.1} us  p99 {:.1} us  p99.9 {:.1} us  max {:.1} us",
            us(self.p50),
            us(self.p90),
            us(self.p99),
            us(self.p999),
            us(self.max)
        )
    }
}

/// Plant -> everyone: loop-timing statistics since the plant started, published at every
/// iteration boundary and at the end of the run.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema)]
#[repr(C)]
#[type_name("rlilc::LoopStats.v3")]
pub struct LoopStats {
    /// Iteration that just ended.
    pub iteration: u32,
    /// 1 in realtime mode, 0 in lockstep mode.
    pub realtime: u32,
    /// State published -> command received at the plant.
    pub loop_latency: LatencyPercentiles,
    /// State published (plant) -> state received (controller).
    pub plant_to_controller: LatencyPercentiles,
    /// State received -> command published, inside the controller.
    pub controller_compute: LatencyPercentiles,
    /// Command published (controller) -> command received (plant).
    pub controller_to_plant: LatencyPercentiles,
    /// |actual tick - scheduled tick| in realtime mode (empty in lockstep) [ns].
    pub period_jitter: LatencyPercentiles,
    /// Periods, flying or in the failsafe, whose command had not arrived by the next tick
    /// (realtime mode).
    pub deadline_misses: u64,
    /// Ticks the plant itself missed: it woke a whole period or more late (descheduled,
    /// stopped), and the periods it slept through are counted here (realtime mode).
    pub missed_ticks: u64,
    /// Times the plant entered the failsafe.
    pub failsafe_entries: u64,
    /// Commands rejected: a NaN or infinite input, an input beyond ten times what the rotors
    /// can produce, or stamps that do not fit.
    pub rejected_commands: u64,
    /// Commands ignored because they came from a publisher other than the commander.
    pub foreign_commands: u64,
    /// Rotor-force clip events.
    pub saturation_count: u64,
    /// 1 when this is the final report of the run.
    pub end_of_run: u32,
    /// Reset requests refused since the plant started: without the launch's commander key, or
    /// from another client than the one the plant is bound to. Each is a bid to take the
    /// vehicle over.
    pub refused_resets: u32,
}

/// Number of axes whose error is reported separately (x, y, z).
pub const AXES: usize = 3;

/// Controller -> everyone: the metrics of one finished iteration (`SPEC.md` section 8), computed
/// from ground truth.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema)]
#[repr(C)]
#[type_name("rlilc::IterationReport.v2")]
pub struct IterationReport {
    /// Iteration index (0 = the first, flown with zero feedforward).
    pub iteration: u32,
    /// [`Method`] code: 1 pid, 2 ilc, 3 smc, 4 hold.
    pub method: u32,
    /// Learning gain K_P in force during the iteration (0 for PID/SMC).
    pub kp: f64,
    /// Learning gain K_D in force during the iteration (0 for PID/SMC).
    pub kd: f64,
    /// Total absolute error sum_n sum_axes |e| dt [m s].
    pub total_error_m_s: f64,
    /// Per-axis total absolute error (x, y, z) [m s].
    pub axis_error_m_s: [f64; AXES],
    /// RMS of the error norm [m].
    pub rms_m: f64,
    /// Largest error norm [m].
    pub max_error_m: f64,
    /// Time after which the error norm stays below 0.05 m [s] (0 if never above, T if never settles).
    pub settling_time_s: f64,
    /// Fraction of samples with error norm above 0.05 m.
    pub time_above_fraction: f64,
    /// Least-squares feedback lag (positive: the vehicle trails the reference) [s].
    pub lag_ls_s: f64,
    /// Velocity cross-correlation lag with sub-sample interpolation [s].
    pub lag_xcorr_s: f64,
    /// Total variation per second of U1..U4 (chattering) [N/s, N/s, N/s, N m/s].
    pub chattering: [f64; 4],
    /// Samples recorded in the iteration.
    pub samples: u32,
    /// 1 when the divergence guard tripped during or after this iteration.
    pub diverged: u32,
    /// 1 when a learned feedforward was applied during this iteration.
    pub feedforward_active: u32,
    /// 1 for the last report of the run.
    pub end_of_run: u32,
    /// Not learned from ([`flight_flaws`] bits, 0: learned): the feedforward stays as it was
    /// and the iteration is flown again.
    pub not_learned: u32,
    /// Padding, 0.
    pub reserved: u32,
    /// Wall-clock time from the iteration's first state to its last, in the controller process
    /// (0 in-process) [ns].
    pub wall_ns: u64,
}

/// Learner -> controller: use these ILC learning gains from the next iteration on.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("rlilc::GainsRequest.v2")]
pub struct GainsRequest {
    /// Proportional learning gain K_P (dimensionless in normalized mode).
    pub kp: f64,
    /// Derivative learning gain K_D.
    pub kd: f64,
    /// 1: also clear the learned feedforward, so learning restarts from zero.
    pub reset_feedforward: u32,
    /// 1: an evaluation. The k-th iteration flown with these gains (k = 0 for the one they apply
    /// from) draws the noise of (`noise_seed`, k), so the evaluation is the same on any vehicle
    /// and at any iteration of the run, as the in-process twin flies it. 0: the run's own noise,
    /// (scenario seed, iteration), again from the iteration these gains apply.
    pub evaluation_noise: u32,
    /// The seed of an evaluation's noise (with `evaluation_noise`; otherwise ignored).
    pub noise_seed: u64,
}

/// Why a [`GainsRequest`] was refused (wire code of [`GainsResponse::refusal`]).
pub mod refusal {
    /// Accepted.
    pub const NONE: u32 = 0;
    /// A gain is NaN or infinite.
    pub const NOT_FINITE: u32 = 1;
    /// A gain lies outside the configured bounds.
    pub const OUT_OF_BOUNDS: u32 = 2;
    /// The controller does not fly an ILC method.
    pub const NOT_LEARNING: u32 = 3;

    /// Human-readable reason for a refusal code.
    pub fn describe(code: u32) -> &'static str {
        match code {
            NONE => "accepted",
            NOT_FINITE => "a gain is NaN or infinite",
            OUT_OF_BOUNDS => "a gain is outside the configured bounds",
            NOT_LEARNING => "the controller is not flying an ILC method",
            _ => "unknown refusal code (peer from another version?)",
        }
    }
}

/// Controller -> learner: answer to a [`GainsRequest`].
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("rlilc::GainsResponse.v1")]
pub struct GainsResponse {
    /// 1 when the gains were accepted.
    pub accepted: u32,
    /// Iteration from which the accepted gains apply.
    pub applies_from_iteration: u32,
    /// [`refusal`] code.
    pub refusal: u32,
    /// Padding, always 0.
    pub reserved: u32,
    /// Gains in force after the request (the previous ones when refused): K_P.
    pub kp: f64,
    /// Gains in force after the request: K_D.
    pub kd: f64,
}

/// Controller -> everyone: the ILC gains currently in force (history 1: late joiners see it).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema)]
#[repr(C)]
#[type_name("rlilc::CurrentGains.v1")]
pub struct CurrentGains {
    /// K_P.
    pub kp: f64,
    /// K_D.
    pub kd: f64,
    /// Iteration from which they apply.
    pub from_iteration: u32,
    /// [`Method`] code the controller flies: 1 pid, 2 ilc, 3 smc, 4 hold.
    pub method: u32,
}

/// Learner -> everyone: training progress, one message per action taken (its gains and reward),
/// sent at the end of each episode, and a last one when training is done.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema)]
#[repr(C)]
#[type_name("rlilc::LearnerProgress.v1")]
pub struct LearnerProgress {
    /// Current episode (0-based).
    pub episode: u32,
    /// Total episodes planned.
    pub episodes: u32,
    /// Actions taken so far.
    pub actions: u64,
    /// Distinct evaluations (ILC runs) actually flown, cache misses.
    pub evaluations: u64,
    /// Gains evaluated by the last action: K_P.
    pub kp: f64,
    /// Gains evaluated by the last action: K_D.
    pub kd: f64,
    /// Reward of the last action.
    pub reward: f64,
    /// Best reward so far.
    pub best_reward: f64,
    /// Gains of the best reward: K_P.
    pub best_kp: f64,
    /// Gains of the best reward: K_D.
    pub best_kd: f64,
    /// 1 when training is over.
    pub done: u32,
    /// Padding, always 0.
    pub reserved: u32,
}

/// Controller -> all: what the controller tracked at one sample, the reference and the error, one
/// per command and published right after it (so the loop never waits for it). The numbers are
/// the controller's own: the reference table its control step indexes, and the errors it
/// formed from the state it answered.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema)]
#[repr(C)]
#[type_name("rlilc::Tracking.v1")]
pub struct Tracking {
    /// `seq` of the command this sample belongs to.
    pub command_seq: u64,
    /// `seq` of the answered state.
    pub state_seq: u64,
    /// The answered state's iteration.
    pub iteration: u32,
    /// The answered state's sample index n (past the horizon the reference holds its last point).
    pub sample: u32,
    /// Reference position p_d, NED [m].
    pub reference_position_m: [f64; 3],
    /// Reference velocity v_d, NED [m/s].
    pub reference_velocity_m_s: [f64; 3],
    /// Reference yaw [rad]: the attitude loop holds 0 (north).
    pub reference_yaw_rad: f64,
    /// Position error p_d - measured position, x, y, z: what the feedback loop sees (before
    /// its feedback delay) and the learning law learns from [m].
    pub position_error_m: [f64; 3],
    /// Velocity error v_d - measured velocity, x, y, z [m/s].
    pub velocity_error_m_s: [f64; 3],
    /// Yaw error: reference yaw - yaw [rad].
    pub yaw_error_rad: f64,
    /// Tracking error p_d - true position, x, y, z: the error the iteration's metrics score
    /// (ground truth when the state's flag GROUND_TRUTH is set, else the vehicle's estimate) [m].
    pub true_position_error_m: [f64; 3],
    /// The command's flags: 1 feedforward active, 2 diverged, 4 past horizon (not scored).
    pub command_flags: u32,
    /// Padding, always 0.
    pub reserved: u32,
}

/// Recorder -> lockstep plant: how far the recorder has taken the streams off the wire.
///
/// A lockstep plant runs as fast as the CPUs allow, faster than an observer sharing those CPUs
/// can be relied on to poll; it reads this to stay within the recorder's queue
/// ([`crate::services::DEEP_BUFFER`]) so nothing is lost. Realtime plants never read it: there,
/// nothing waits for the recorder. History 1: a plant that starts later sees the newest.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("rlilc::RecorderProgress.v1")]
pub struct RecorderProgress {
    /// `seq` of the last state the recorder received (0: none yet).
    pub state_seq: u64,
    /// `seq` of the last command the recorder received (0: none yet).
    pub command_seq: u64,
    /// Samples the recorder holds in memory, not yet written [samples].
    pub backlog: u64,
}

/// Sentinel for "no command" in [`State::applied_command_seq`].
pub const NO_COMMAND: u64 = u64::MAX;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn method_codes_round_trip_and_unknown_codes_are_refused() {
        for m in Method::ALL {
            assert_eq!(Method::from_code(m as u32), Some(m));
        }
        assert_eq!(Method::from_code(0), None);
        assert_eq!(Method::from_code(99), None);
    }

    #[test]
    fn port_ids_survive_the_split() {
        for id in [0u128, 1, u128::MAX, 0x0123_4567_89ab_cdef_fedc_ba98_7654_3210] {
            assert_eq!(port_id_of(port_id_halves(id)), id);
        }
        assert_eq!(port_id_halves(1 << 64 | 2), [1, 2]);
    }

    #[test]
    fn flag_tables_list_distinct_bits_with_text() {
        for table in [state_flags::ALL, command_flags::ALL] {
            let mut seen = 0u32;
            for &(name, bit, doc) in table {
                assert!(bit.is_power_of_two() && seen & bit == 0, "{name}");
                assert!(doc.len() > 10, "{name} has a description");
                seen |= bit;
            }
        }
        assert_eq!(state_flags::ALL[4], ("COMMAND_REJECTED", 16, state_flags::ALL[4].2));
    }
}
