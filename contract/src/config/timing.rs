//! `[timing]`: the clock, the sample time and how each process waits for its peer.

use super::{ConfigError, Num, above_zero_within, value, within};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// How time advances. Its names (scenario files, `--clock`, summaries) are [`Clock::name`]'s;
/// serde and clap derive the same from the variants (a test checks they agree).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema, clap::ValueEnum)]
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema, clap::ValueEnum)]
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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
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

    /// Checks the period, before any other key: several bounds of other sections are in periods.
    pub(super) fn validate_period(&self) -> Result<(), ConfigError> {
        within("timing.dt_s", self.dt_s, 1e-4, 0.1, "s")
    }

    /// Checks the rest of the section, the waiting and its timeouts, once the period has passed
    /// [`Timing::validate_period`].
    pub(super) fn validate_waiting(&self) -> Result<(), ConfigError> {
        if self.tick_spin_us as f64 * 1e-6 >= self.dt_s {
            return Err(value(
                "timing.tick_spin_us",
                format!(
                    "must be shorter than the period ({} s), got {} us",
                    Num(self.dt_s),
                    self.tick_spin_us
                ),
            ));
        }
        if self.spin_budget_us > 1_000_000 {
            return Err(value(
                "timing.spin_budget_us",
                format!("must lie in [0, 1000000] us (1 s), got {}", self.spin_budget_us),
            ));
        }
        above_zero_within("timing.lockstep_timeout_s", self.lockstep_timeout_s, 3600.0, "s")?;
        for (key, periods) in [
            ("timing.stale_command_periods", self.stale_command_periods),
            ("timing.stale_state_periods", self.stale_state_periods),
        ] {
            if !(1..=10_000).contains(&periods) {
                return Err(value(key, format!("must lie in [1, 10000] periods, got {periods}")));
            }
        }
        if self.plant_wait == WaitStrategy::Spin && self.controller_wait == WaitStrategy::Spin {
            return Err(value(
                "timing.controller_wait",
                "plant and controller cannot both spin: two spinners starve a 2-core machine; \
                 make one of them `event` or `hybrid`"
                    .into(),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::assert_refused;

    #[test]
    fn the_defaults_pass() {
        Timing::default().validate_period().unwrap();
        Timing::default().validate_waiting().unwrap();
    }

    #[test]
    fn each_bound_names_its_key() {
        let ok = Timing::default();
        for (bad, key, says) in [
            (Timing { dt_s: 9e-5, ..ok.clone() }, "timing.dt_s", "must lie in [0.0001, 0.1] s, got 9e-5"),
            (Timing { dt_s: 0.11, ..ok.clone() }, "timing.dt_s", "got 0.11"),
            (Timing { dt_s: f64::NAN, ..ok.clone() }, "timing.dt_s", "got NaN"),
        ] {
            assert_refused(bad.validate_period(), key, says);
        }
        for (bad, key, says) in [
            (
                Timing { tick_spin_us: 10_000, ..ok.clone() },
                "timing.tick_spin_us",
                "must be shorter than the period (0.01 s), got 10000 us",
            ),
            (Timing { spin_budget_us: 1_000_001, ..ok.clone() }, "timing.spin_budget_us", "got 1000001"),
            (Timing { lockstep_timeout_s: 0.0, ..ok.clone() }, "timing.lockstep_timeout_s", "(0, 3600] s"),
            (Timing { lockstep_timeout_s: 3600.5, ..ok.clone() }, "timing.lockstep_timeout_s", "got 3600.5"),
            (Timing { stale_command_periods: 0, ..ok.clone() }, "timing.stale_command_periods", "got 0"),
            (
                Timing { stale_command_periods: 10_001, ..ok.clone() },
                "timing.stale_command_periods",
                "must lie in [1, 10000] periods",
            ),
            (Timing { stale_state_periods: 0, ..ok.clone() }, "timing.stale_state_periods", "got 0"),
            (Timing { stale_state_periods: 10_001, ..ok.clone() }, "timing.stale_state_periods", "got 10001"),
            (
                Timing { plant_wait: WaitStrategy::Spin, controller_wait: WaitStrategy::Spin, ..ok.clone() },
                "timing.controller_wait",
                "cannot both spin",
            ),
        ] {
            assert_refused(bad.validate_waiting(), key, says);
        }
    }

    #[test]
    fn the_bounds_themselves_pass() {
        let ok = Timing::default();
        for good in [
            Timing { dt_s: 1e-4, tick_spin_us: 99, ..ok.clone() },
            Timing { dt_s: 0.1, ..ok.clone() },
            Timing { spin_budget_us: 1_000_000, lockstep_timeout_s: 3600.0, ..ok.clone() },
            Timing { stale_command_periods: 10_000, stale_state_periods: 1, tick_spin_us: 0, ..ok.clone() },
            Timing { plant_wait: WaitStrategy::Spin, ..ok.clone() },
        ] {
            good.validate_period().unwrap();
            good.validate_waiting().unwrap();
        }
    }
}
