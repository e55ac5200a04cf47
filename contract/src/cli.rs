//! Command-line options every process shares: which scenario, which domain, which vehicle, and
//! the overrides the launcher and tests use most.

use crate::config::{Clock, ConfigError, Scenario, WaitStrategy};
use crate::services::{DEFAULT_DOMAIN, DEFAULT_VEHICLE, Endpoint};
use std::path::PathBuf;

/// Exit code of a bad command line or scenario (clap uses 2 for usage errors too).
pub const EXIT_USAGE: u8 = 2;
/// Exit code of a failure at run time.
pub const EXIT_FAILURE: u8 = 1;
/// Exit code when interrupted by SIGINT/SIGTERM (128 + SIGINT).
pub const EXIT_INTERRUPTED: u8 = 130;

/// Options shared by every rlilc process.
#[derive(Debug, Clone, clap::Args)]
pub struct ProcessArgs {
    /// Scenario file (TOML). Without it, the built-in default scenario (the paper's landing).
    /// `rlilc config show` prints every key with its default.
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,

    /// iceoryx2 domain (file prefix): processes only see peers of the same domain.
    #[arg(long, default_value = DEFAULT_DOMAIN, value_name = "NAME")]
    pub domain: String,

    /// Vehicle id: the namespace of the service names (rlilc/v1/<vehicle>/...), so several
    /// vehicles can run side by side.
    #[arg(long, default_value = DEFAULT_VEHICLE, value_name = "ID")]
    pub vehicle: String,

    /// Override `timing.clock`: lockstep (as fast as possible) or realtime (100 Hz).
    #[arg(long, value_enum, value_name = "CLOCK")]
    pub clock: Option<ClockArg>,

    /// Override `seed`.
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
}

/// `--clock` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ClockArg {
    /// The plant waits for each command: deterministic, as fast as the CPUs allow.
    Lockstep,
    /// 100 Hz on absolute deadlines, zero-order hold of the newest command.
    Realtime,
}

impl From<ClockArg> for Clock {
    fn from(c: ClockArg) -> Self {
        match c {
            ClockArg::Lockstep => Clock::Lockstep,
            ClockArg::Realtime => Clock::Realtime,
        }
    }
}

/// `--wait` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum WaitArg {
    /// Busy-poll (a whole core).
    Spin,
    /// Block on an iceoryx2 event.
    Event,
    /// Spin for the budget, then block.
    Hybrid,
}

impl From<WaitArg> for WaitStrategy {
    fn from(w: WaitArg) -> Self {
        match w {
            WaitArg::Spin => WaitStrategy::Spin,
            WaitArg::Event => WaitStrategy::Event,
            WaitArg::Hybrid => WaitStrategy::Hybrid,
        }
    }
}

/// Where a run's files go when no directory is given: `runs/<yyyymmdd>-<hhmmss>-<pid>` (UTC).
pub fn default_run_dir() -> PathBuf {
    // Seconds since the epoch in UTC, formatted without a date crate.
    let secs =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    let (days, rem) = (secs / 86_400, secs % 86_400);
    let (y, m, d) = civil_from_days(days as i64);
    PathBuf::from("runs").join(format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}-{}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60,
        std::process::id()
    ))
}

/// Gregorian date of a day count since 1970-01-01 (H. Hinnant's algorithm).
pub fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (yoe + era * 400 + (m <= 2) as i64, m, d)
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

impl ProcessArgs {
    /// Reads the scenario (file or built-in), applies the overrides, validates.
    pub fn scenario(&self) -> Result<Scenario, ConfigError> {
        let mut scenario = match &self.scenario {
            Some(path) => Scenario::from_file(path)?,
            None => Scenario::default(),
        };
        if let Some(clock) = self.clock {
            scenario.timing.clock = clock.into();
        }
        if let Some(seed) = self.seed {
            scenario.seed = seed;
        }
        scenario.validate()?;
        Ok(scenario)
    }

    /// The domain and vehicle.
    pub fn endpoint(&self) -> Result<Endpoint, SetupError> {
        let endpoint = Endpoint { domain: self.domain.clone(), vehicle: self.vehicle.clone() };
        endpoint.validate().map_err(SetupError::Endpoint)?;
        Ok(endpoint)
    }

    /// Both, as a process needs them at start.
    pub fn load(&self) -> Result<(Scenario, Endpoint), SetupError> {
        Ok((self.scenario()?, self.endpoint()?))
    }

    /// The arguments that hand the same scenario and endpoint to a child process.
    pub fn to_child_args(&self, scenario_file: &std::path::Path) -> Vec<std::ffi::OsString> {
        let mut args: Vec<std::ffi::OsString> = vec!["--scenario".into(), scenario_file.into()];
        args.extend([
            "--domain".into(),
            self.domain.clone().into(),
            "--vehicle".into(),
            self.vehicle.clone().into(),
        ]);
        args
    }
}

#[cfg(test)]
mod tests {
    use super::civil_from_days;

    #[test]
    fn civil_dates() {
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(20_799), (2026, 12, 12));
        assert_eq!(civil_from_days(11_016), (2000, 2, 29));
    }
}
