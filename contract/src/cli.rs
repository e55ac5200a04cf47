//! Command-line options every process shares: which scenario, which domain, which vehicle, and
//! the overrides the launcher and tests use most.

use crate::config::{Clock, ConfigError, Scenario, WaitStrategy};
use crate::services::{DEFAULT_DOMAIN, DEFAULT_VEHICLE, Endpoint};
use crate::wire::Method;
use std::ffi::OsString;
use std::path::PathBuf;

/// Exit code of a bad command line or scenario (clap uses 2 for usage errors too).
pub const EXIT_USAGE: u8 = 2;
/// Exit code of a failure at run time.
pub const EXIT_FAILURE: u8 = 1;
/// Exit code when interrupted by SIGINT/SIGTERM (128 + SIGINT).
pub const EXIT_INTERRUPTED: u8 = 130;

/// Which scenario, and the overrides every command that reads one takes: what a command that
/// flies in-process (`compare`, `bench lag`, `config show`) needs, without the endpoint options
/// that would do nothing there.
#[derive(Debug, Clone, clap::Args)]
pub struct ScenarioArgs {
    /// Scenario file (TOML). Without it, the built-in default scenario (the paper's landing).
    /// `rlilc config show` prints every key with its default.
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,

    /// Override `timing.clock`: lockstep (as fast as possible) or realtime (100 Hz).
    #[arg(long, value_enum, value_name = "CLOCK")]
    pub clock: Option<Clock>,

    /// Override `seed`.
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
}

/// Options shared by every rlilc process: the scenario and the endpoint it flies on.
#[derive(Debug, Clone, clap::Args)]
pub struct ProcessArgs {
    /// The scenario and its overrides.
    #[command(flatten)]
    pub source: ScenarioArgs,

    /// iceoryx2 domain (file prefix): processes only see peers of the same domain. 1-48
    /// characters of [A-Za-z0-9_-], not starting with '-'.
    #[arg(long, default_value = DEFAULT_DOMAIN, value_name = "NAME", value_parser = parse_domain)]
    pub domain: String,

    /// Vehicle id: the namespace of the service names (rlilc/v1/<vehicle>/...), so several
    /// vehicles can run side by side. 1-48 characters of [A-Za-z0-9_-], not starting with '-'.
    #[arg(long, default_value = DEFAULT_VEHICLE, value_name = "ID", value_parser = parse_vehicle)]
    pub vehicle: String,
}

/// `--domain`, checked where it is parsed ([`crate::services::check_id`]): a bad one is a usage
/// error naming the option, before anything starts.
pub fn parse_domain(text: &str) -> Result<String, String> {
    crate::services::check_id("domain", text).map(|()| text.to_string())
}

/// `--vehicle`, checked where it is parsed, like `--domain`.
fn parse_vehicle(text: &str) -> Result<String, String> {
    crate::services::check_id("vehicle id", text).map(|()| text.to_string())
}

/// Where a run's files go when no directory is given: `runs/<yyyymmdd>-<hhmmss>-<pid>` (UTC).
pub fn default_run_dir() -> PathBuf {
    let (_, stamp) = crate::clock::utc_now();
    PathBuf::from("runs").join(format!("{stamp}-{}", std::process::id()))
}

/// A scenario or endpoint that cannot be used; processes exit with [`EXIT_USAGE`].
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    /// The scenario is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Domain or vehicle id unusable.
    #[error("{0}")]
    Endpoint(String),
}

/// A scenario key set on the command line. Every process applies its options this one way,
/// through [`ScenarioArgs::scenario_with`], so each override is validated with the rest of the
/// scenario (two spinners are refused however they were asked for) and an error names the
/// option.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Override {
    /// `timing.clock`.
    Clock(Clock),
    /// `seed`.
    Seed(u64),
    /// `run.iterations`.
    Iterations(u32),
    /// `run.method`.
    Method(Method),
    /// `timing.plant_wait`.
    PlantWait(WaitStrategy),
    /// `timing.controller_wait`.
    ControllerWait(WaitStrategy),
    /// `fleet.vehicles`.
    Vehicles(u32),
}

impl Override {
    /// The scenario key it sets.
    pub fn key(self) -> &'static str {
        match self {
            Self::Clock(_) => "timing.clock",
            Self::Seed(_) => "seed",
            Self::Iterations(_) => "run.iterations",
            Self::Method(_) => "run.method",
            Self::PlantWait(_) => "timing.plant_wait",
            Self::ControllerWait(_) => "timing.controller_wait",
            Self::Vehicles(_) => "fleet.vehicles",
        }
    }

    fn apply(self, scenario: &mut Scenario) {
        match self {
            Self::Clock(c) => scenario.timing.clock = c,
            Self::Seed(s) => scenario.seed = s,
            Self::Iterations(n) => scenario.run.iterations = n,
            Self::Method(m) => scenario.run.method = m,
            Self::PlantWait(w) => scenario.timing.plant_wait = w,
            Self::ControllerWait(w) => scenario.timing.controller_wait = w,
            Self::Vehicles(n) => scenario.fleet.vehicles = n,
        }
    }
}

/// An option and the override it asks for; `None` when the option was not given.
pub type OptionOverride = (&'static str, Option<Override>);

impl ScenarioArgs {
    /// Reads the scenario (file or built-in), applies `--clock` and `--seed`, validates.
    pub fn scenario(&self) -> Result<Scenario, ConfigError> {
        self.scenario_with(&[])
    }

    /// Reads the scenario, applies `--clock`, `--seed` and the process's own `options`, and
    /// validates the result once; a value refused because of an option names the option.
    pub fn scenario_with(&self, options: &[OptionOverride]) -> Result<Scenario, ConfigError> {
        let mut scenario = match &self.scenario {
            Some(path) => Scenario::from_file(path)?,
            None => Scenario::default(),
        };
        let common =
            [("--clock", self.clock.map(Override::Clock)), ("--seed", self.seed.map(Override::Seed))];
        let given: Vec<(&'static str, Override)> =
            common.iter().chain(options).filter_map(|&(flag, o)| Some((flag, o?))).collect();
        for &(_, o) in &given {
            o.apply(&mut scenario);
        }
        scenario.validate().map_err(|e| match e {
            ConfigError::Value { key, message } => match given.iter().find(|(_, o)| o.key() == key) {
                Some(&(flag, _)) => ConfigError::Flag { flag, key, message },
                None => ConfigError::Value { key, message },
            },
            e => e,
        })?;
        Ok(scenario)
    }
}

impl ProcessArgs {
    /// Reads the scenario (file or built-in), applies `--clock` and `--seed`, validates.
    pub fn scenario(&self) -> Result<Scenario, ConfigError> {
        self.source.scenario()
    }

    /// [`ScenarioArgs::scenario_with`].
    pub fn scenario_with(&self, options: &[OptionOverride]) -> Result<Scenario, ConfigError> {
        self.source.scenario_with(options)
    }

    /// The domain and vehicle.
    pub fn endpoint(&self) -> Result<Endpoint, SetupError> {
        let endpoint = Endpoint { domain: self.domain.clone(), vehicle: self.vehicle.clone() };
        endpoint.validate().map_err(SetupError::Endpoint)?;
        Ok(endpoint)
    }

    /// Both, as a process needs them at start.
    pub fn load(&self) -> Result<(Scenario, Endpoint), SetupError> {
        self.load_with(&[])
    }

    /// Both, with the process's own overrides ([`ProcessArgs::scenario_with`]).
    pub fn load_with(&self, options: &[OptionOverride]) -> Result<(Scenario, Endpoint), SetupError> {
        Ok((self.scenario_with(options)?, self.endpoint()?))
    }

    /// What every process does first: install the SIGINT/SIGTERM handlers, then load its scenario
    /// (with `options`) and endpoint. What is wrong with them is logged as `[role] error: ...`
    /// and comes back as the exit code to end with ([`EXIT_USAGE`]).
    pub fn start_process(
        &self,
        role: &str,
        options: &[OptionOverride],
    ) -> Result<(Scenario, Endpoint), std::process::ExitCode> {
        crate::signals::install();
        self.load_with(options).map_err(|e| {
            crate::log_line!("[{role}] error: {e}");
            std::process::ExitCode::from(EXIT_USAGE)
        })
    }

    /// The same endpoint with the scenario read from `scenario_file` (the effective scenario a
    /// launcher wrote, overrides included): what a child process gets.
    pub fn for_child(&self, scenario_file: &std::path::Path) -> Self {
        Self {
            source: ScenarioArgs { scenario: Some(scenario_file.to_path_buf()), clock: None, seed: None },
            domain: self.domain.clone(),
            vehicle: self.vehicle.clone(),
        }
    }

    /// The command line that parses back into these options (an external plant gets exactly
    /// this: `--scenario FILE --domain D --vehicle V`).
    pub fn to_args(&self) -> Vec<OsString> {
        Argv::of::<Self>().common(self).into_args()
    }
}

/// Asserts that `argv` parses into options whose `to_args` parses back into the same options:
/// the unit test of each process's `to_args`. Panics with both when they differ.
pub fn assert_parses_back<T: clap::Parser + std::fmt::Debug>(
    argv: &[&str],
    to_args: fn(&T) -> Vec<OsString>,
) {
    let parsed = T::parse_from(std::iter::once("x").chain(argv.iter().copied()));
    let again = T::parse_from(std::iter::once(OsString::from("x")).chain(to_args(&parsed)));
    assert_eq!(format!("{parsed:?}"), format!("{again:?}"), "{argv:?} -> {:?}", to_args(&parsed));
}

/// A child process's command line, built from the options struct it will parse. Each option's
/// spelling is looked up in the struct's clap definition by field name, so it is written once,
/// in its `#[arg]`; each `to_args` has a test that parses its output back.
#[derive(Debug)]
pub struct Argv {
    command: clap::Command,
    args: Vec<OsString>,
}

impl Argv {
    /// An empty command line for the options struct `T`.
    pub fn of<T: clap::Args>() -> Self {
        Self { command: T::augment_args(clap::Command::new("child")), args: Vec::new() }
    }

    fn push_option(&mut self, id: &str) {
        let long = self
            .command
            .get_arguments()
            .find(|a| a.get_id() == id)
            .and_then(|a| a.get_long())
            .unwrap_or_else(|| panic!("`{id}` is not a long option of {}", self.command.get_name()));
        self.args.push(format!("--{long}").into());
    }

    /// `--flag` when `on`.
    pub fn flag(mut self, id: &str, on: bool) -> Self {
        if on {
            self.push_option(id);
        }
        self
    }

    /// `--option VALUE` when given.
    pub fn value(mut self, id: &str, value: Option<impl Into<OsString>>) -> Self {
        if let Some(value) = value {
            self.push_option(id);
            self.args.push(value.into());
        }
        self
    }

    /// `--option NAME` for a value-enum option, when given.
    pub fn choice<V: clap::ValueEnum>(self, id: &str, value: Option<V>) -> Self {
        let name = value.and_then(|v| v.to_possible_value()).map(|p| p.get_name().to_string());
        self.value(id, name)
    }

    /// The options every process shares ([`ProcessArgs`], flattened into `T`).
    pub fn common(self, common: &ProcessArgs) -> Self {
        let ProcessArgs { source: ScenarioArgs { scenario, clock, seed }, domain, vehicle } = common;
        self.value("scenario", scenario.as_ref())
            .value("domain", Some(domain))
            .value("vehicle", Some(vehicle))
            .choice("clock", *clock)
            .value("seed", seed.map(|s| s.to_string()))
    }

    /// The arguments.
    pub fn into_args(self) -> Vec<OsString> {
        self.args
    }
}

#[cfg(test)]
mod tests {
    use crate::config::{Clock, WaitStrategy};
    use crate::wire::Method;

    /// `name()` is each enum's one table of names; clap (`--clock`, `--wait`, `--method`) and
    /// serde (scenario files) derive theirs from the variants: they must agree.
    fn assert_names_agree<T: clap::ValueEnum + serde::Serialize + std::fmt::Debug>(
        name: impl Fn(&T) -> &'static str,
    ) {
        for value in T::value_variants() {
            let clap_name = value.to_possible_value().map(|v| v.get_name().to_string());
            assert_eq!(clap_name.as_deref(), Some(name(value)), "clap name of {value:?}");
            let serde_name = toml::Value::try_from(value).expect("a unit variant serializes");
            assert_eq!(serde_name.as_str(), Some(name(value)), "serde name of {value:?}");
        }
    }

    #[derive(Debug, clap::Parser)]
    struct Process {
        #[command(flatten)]
        common: super::ProcessArgs,
    }

    #[test]
    fn common_options_parse_back() {
        use clap::Parser;
        let parsed = Process::parse_from(["p", "--domain", "d", "--clock", "realtime", "--seed", "7"]).common;
        let again = Process::parse_from(std::iter::once("p".into()).chain(parsed.to_args())).common;
        assert_eq!(format!("{parsed:?}"), format!("{again:?}"));
        let child = parsed.for_child(std::path::Path::new("/r/scenario.toml"));
        assert_eq!(
            child.to_args(),
            ["--scenario", "/r/scenario.toml", "--domain", "d", "--vehicle", super::DEFAULT_VEHICLE]
                .map(std::ffi::OsString::from)
        );
    }

    /// A bad `--vehicle` or `--domain` is a usage error where it is parsed, naming the option:
    /// `--vehicle=-x` once passed and then read as an option by the child it was handed to.
    #[test]
    fn ids_are_checked_where_they_are_parsed() {
        use clap::Parser;
        for (option, value) in
            [("--vehicle", "-x"), ("--vehicle", "a/b"), ("--domain", "-d"), ("--domain", "")]
        {
            let e = Process::try_parse_from(["p", &format!("{option}={value}")]).unwrap_err();
            assert_eq!(e.kind(), clap::error::ErrorKind::ValueValidation, "{option}={value}");
            assert_eq!(e.exit_code(), i32::from(super::EXIT_USAGE), "{option}={value}");
            let shown = e.to_string();
            assert!(shown.contains(option) && shown.contains("[A-Za-z0-9_-]"), "{shown}");
        }
        let ok = Process::try_parse_from(["p", "--vehicle=x-1", "--domain=d_2"]).unwrap().common;
        assert_eq!((ok.vehicle.as_str(), ok.domain.as_str()), ("x-1", "d_2"));
    }

    #[test]
    fn enum_names_have_one_source() {
        assert_names_agree::<Clock>(|c| c.name());
        assert_names_agree::<WaitStrategy>(|w| w.name());
        assert_names_agree::<Method>(|m| m.name());
    }
}
