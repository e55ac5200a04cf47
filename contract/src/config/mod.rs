//! The scenario: one TOML file (or none: the defaults are compiled in) that every process reads.
//!
//! Two stages, as in ripgrep's flags: the raw [`Scenario`] is what serde reads (unknown keys are
//! an error that names the key), and [`Scenario::validate`] checks every value and names the key
//! of the first bad one. Processes only ever see a validated scenario. Defaults are the paper's
//! values where the paper gives one (Table 1, Table 2, Table 3) and the documented choices of
//! `docs/CONTROL.md` where it does not (PID gains, noise, filter).
//!
//! Each section lives in its own module with its defaults and its own validation (a method of
//! the section, given what it needs of the others); [`Scenario::validate`] calls them in order.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::path::Path;

mod fleet;
mod ilc;
mod noise;
mod pid;
mod plant;
mod rl;
mod run;
mod show;
mod smc;
mod timing;
mod trajectory;
mod vehicle;
pub use fleet::{FLEET_MEMBER_KEYS, Fleet, MAX_FLEET_VEHICLES};
pub use ilc::{
    Ilc, IlcForm, IlcMode, MAX_BASIS_KNOTS, MAX_BASIS_SPACING, MAX_IDENTIFIED_DELAY_S, MAX_LEARNING_GAIN,
    MIN_Q_CUTOFF_HZ, PAPER_LEARNING_GAINS,
};
pub use noise::Noise;
pub use pid::{MAX_FEEDBACK_GAIN, PAPER_INITIAL_THRUST_N, Pid, ThrustBias};
pub use plant::{
    Air, MAX_DELAY_S, MAX_MOTOR_TIME_CONSTANT_S, Plant, Uncertainty, delay_periods, rotor_lag_step,
};
pub use rl::{
    MAX_GRID_POINTS, MAX_ITERATIONS_PER_EVALUATION, MAX_RL_ACTIONS, MAX_TUNER_BUDGET, RewardKind, Rl, Tuner,
};
pub use run::{MAX_ITERATIONS, MAX_RUN_SAMPLES, Run};
pub use smc::{Smc, Switching};
pub use timing::{Clock, Timing, WaitStrategy};
pub use trajectory::{MAX_DURATION_S, MAX_HORIZON_SAMPLES, Trajectory, TrajectoryKind};
pub use vehicle::{MAX_THRUST_TO_WEIGHT, MAX_TURN_PER_PERIOD_RAD, MIN_YAW_LEVER_M, Vehicle};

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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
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

/// Largest scenario file [bytes]; the full default scenario is about 2 kB. Checked before the
/// file is parsed, so a huge file (or a device such as `/dev/zero`) is refused at once.
pub const MAX_SCENARIO_BYTES: usize = 1 << 20;
/// Longest stretch of the input an error message quotes [bytes]; longer is cut, with `...`.
pub const MAX_QUOTED_BYTES: usize = 200;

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
        self.trajectory.horizon_samples(self.timing.dt_s)
    }

    /// The knot spacing the norm-optimal law uses [samples]: `ilc.basis_spacing_samples`, or
    /// wider where the horizon would need more than [`MAX_BASIS_KNOTS`] knots.
    pub fn basis_spacing(&self) -> usize {
        let widest_needed = self.horizon_samples().div_ceil(MAX_BASIS_KNOTS - 1);
        (self.ilc.basis_spacing_samples as usize).max(widest_needed).max(1)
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
        // The period first: several bounds below are in periods. The order of the sections is
        // the order of the checks, so a scenario with several bad keys names the same first one.
        let dt_s = self.timing.dt_s;
        self.timing.validate_period()?;
        self.vehicle.validate(dt_s)?;
        self.plant.validate(&self.vehicle, dt_s)?;
        self.air.validate(&self.plant)?;
        self.uncertainty.validate(&self.vehicle, dt_s)?;
        self.trajectory.validate(dt_s)?;
        let horizon = self.horizon_samples();
        self.noise.validate()?;
        self.pid.validate(&self.vehicle, dt_s)?;
        self.ilc.validate(dt_s)?;
        self.smc.validate(dt_s, self.pid.feedback_delay_samples)?;
        self.rl.validate(horizon)?;
        self.timing.validate_waiting()?;
        self.run.validate(horizon)?;
        // Each vehicle of a fleet flies its own scenario, which must pass all of the above too.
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

fn is_zero(x: &f64) -> bool {
    *x == 0.0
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

/// Asserts that a section's validation refused `expected_key` with a message that `says` this.
#[cfg(test)]
#[track_caller]
fn assert_refused(result: Result<(), ConfigError>, expected_key: &str, says: &str) {
    match result {
        Err(ConfigError::Value { key, message }) => {
            assert_eq!(key, expected_key, "{message}");
            assert!(message.contains(says), "`{key}`: {message:?} does not say {says:?}");
        }
        other => panic!("expected `{expected_key}` refused, got {other:?}"),
    }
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
                "[trajectory]\nkind = \"hover\"\nduration_s = 3600.0\n[rl]\niterations_per_evaluation = 20",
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
            ("[trajectory]\nkind = \"hover\"\nduration_s = 3600.0\n[run]\niterations = 17", "run.iterations"),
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
            "[trajectory]\nkind = \"hover\"\nduration_s = 3600.0",
            "[trajectory]\nkind = \"circle\"\nduration_s = 3600.0",
            "[trajectory]\nduration_s = 60.0",
            "[timing]\ndt_s = 0.0001\ntick_spin_us = 50\n[trajectory]\nduration_s = 36.0",
            "[timing]\ndt_s = 0.05\ntick_spin_us = 0\n[ilc]\nq_cutoff_hz = 9.9\n[trajectory]\nduration_s = 60.0",
            "[run]\niterations = 400",
            "[run]\niterations = 1000",
            "[trajectory]\nkind = \"hover\"\nduration_s = 3600.0\n[run]\niterations = 16",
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
}
