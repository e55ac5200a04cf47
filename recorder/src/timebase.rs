//! The time base of a recording and of the live view: the log time a viewer plays.
//!
//! Every stamp inside the messages is `CLOCK_MONOTONIC` (comparable between processes on one
//! host); a viewer (Foxglove, PlotJuggler) wants epoch time it can play. So the log and publish
//! times of a file and of the live view are:
//!
//! - **realtime** ([`TimeBase::Wall`]): wall-clock Unix time, the monotonic stamp plus the offset
//!   measured when the recorder (or the view) started: a message's log time is when it was taken
//!   off the wire, its publish time the publisher's own stamp where it has one;
//! - **lockstep** ([`TimeBase::Simulated`]): a simulated clock that starts at the wall-clock time
//!   of the first state and advances one period (`dt`, 10 ms) per state, so a 60 s lockstep flight
//!   plays 60 s however fast it was flown. A command and a tracking sample carry their state's
//!   time; everything else (loop stats, reports, gains, progress) the time of the latest state.
//!   The clock never runs backward: a plant that restarts (its `seq` starts again) goes on one
//!   period later.
//!
//! Both run over the whole run, not per iteration. [`TimeBase::Received`] keeps the caller's
//! receive times as they are (files that tests and tools write themselves).

use crate::channels::Recorded;

/// Where a message sits on the run's clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SampleTime {
    /// A state: it advances the clock to its `seq`; `published_ns` is its plant's stamp.
    State {
        /// The state's `seq`.
        seq: u64,
        /// When the plant published it [ns, `CLOCK_MONOTONIC`].
        published_ns: u64,
    },
    /// A message answering the state `state_seq` (a command, a tracking sample): its time.
    Answers {
        /// `seq` of the answered state.
        state_seq: u64,
        /// When its publisher sent it, if it says [ns, `CLOCK_MONOTONIC`].
        published_ns: Option<u64>,
    },
    /// Anything else: the latest state's time.
    Latest,
}

/// How log and publish times are made from receive times and stamps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TimeBase {
    /// The receive time as given, and the publisher's stamp as it is (`CLOCK_MONOTONIC`).
    #[default]
    Received,
    /// Wall-clock Unix time: `CLOCK_MONOTONIC` plus `unix_minus_monotonic_ns` (realtime runs).
    Wall {
        /// Unix time minus `CLOCK_MONOTONIC` [ns], measured once.
        unix_minus_monotonic_ns: i128,
    },
    /// The simulated clock of a lockstep run: from the wall-clock time of the first state, one
    /// period per state.
    Simulated {
        /// Unix time minus `CLOCK_MONOTONIC` [ns], measured once (for the first state's time).
        unix_minus_monotonic_ns: i128,
        /// One period [ns].
        period_ns: u64,
    },
}

impl TimeBase {
    /// The time base of a run flown on `clock` with period `dt_s`, with the offset measured now.
    pub fn of_run(clock: rlilc_contract::config::Clock, dt_s: f64) -> Self {
        let unix_minus_monotonic_ns =
            rlilc_contract::clock::unix_ns() as i128 - rlilc_contract::clock::now_ns() as i128;
        match clock {
            rlilc_contract::config::Clock::Realtime => Self::Wall { unix_minus_monotonic_ns },
            rlilc_contract::config::Clock::Lockstep => {
                // A validated scenario's period is positive and far below u64::MAX ns.
                Self::Simulated { unix_minus_monotonic_ns, period_ns: (dt_s * 1e9).round().max(1.0) as u64 }
            }
        }
    }

    /// Its name in the run metadata (`time_base`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Received => "received",
            Self::Wall { .. } => "wall",
            Self::Simulated { .. } => "simulated",
        }
    }

    /// What the log and publish times mean, for the run metadata (`log_time`, `publish_time`).
    pub fn describe(self) -> (&'static str, &'static str) {
        match self {
            Self::Received => (
                "recorder receive time, CLOCK_MONOTONIC ns",
                "publisher stamp (state, command) or receive time, CLOCK_MONOTONIC ns",
            ),
            Self::Wall { .. } => (
                "recorder receive time, Unix ns (CLOCK_MONOTONIC + unix_minus_monotonic_ns)",
                "publisher stamp (state, command) or receive time, Unix ns",
            ),
            Self::Simulated { .. } => (
                "simulated time, Unix ns: the first state's wall-clock time plus dt_s per state",
                "the same as log_time",
            ),
        }
    }
}

/// A message's log and publish time [ns].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stamped {
    /// MCAP log time.
    pub log_ns: u64,
    /// MCAP publish time.
    pub publish_ns: u64,
}

/// One vehicle's clock: the [`TimeBase`] and, for the simulated one, where it stands.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunClock {
    base: TimeBase,
    /// The latest state: its `seq` and its time [ns].
    latest: Option<(u64, u64)>,
}

impl RunClock {
    /// A clock on `base`, before any state.
    pub fn new(base: TimeBase) -> Self {
        Self { base, latest: None }
    }

    /// Its time base.
    pub fn base(&self) -> TimeBase {
        self.base
    }

    /// The time of the latest state, if any came.
    pub fn latest_ns(&self) -> Option<u64> {
        self.latest.map(|(_, t)| t)
    }

    /// The times of `message`, taken off the wire at `received_ns` (`CLOCK_MONOTONIC`).
    pub fn stamp<R: Recorded>(&mut self, received_ns: u64, message: &R) -> Stamped {
        self.at(received_ns, message.sample_time())
    }

    /// The times of a message at `at`, taken off the wire at `received_ns`.
    pub fn at(&mut self, received_ns: u64, at: SampleTime) -> Stamped {
        let stamp = match at {
            SampleTime::State { published_ns, .. } => Some(published_ns),
            SampleTime::Answers { published_ns, .. } => published_ns,
            SampleTime::Latest => None,
        };
        match self.base {
            TimeBase::Received => Stamped { log_ns: received_ns, publish_ns: stamp.unwrap_or(received_ns) },
            TimeBase::Wall { unix_minus_monotonic_ns } => {
                let log_ns = shift(received_ns, unix_minus_monotonic_ns);
                Stamped { log_ns, publish_ns: stamp.map_or(log_ns, |s| shift(s, unix_minus_monotonic_ns)) }
            }
            TimeBase::Simulated { unix_minus_monotonic_ns, period_ns } => {
                let t = self.simulated(received_ns, at, unix_minus_monotonic_ns, period_ns);
                Stamped { log_ns: t, publish_ns: t }
            }
        }
    }

    fn simulated(&mut self, received_ns: u64, at: SampleTime, offset_ns: i128, period_ns: u64) -> u64 {
        let periods = |n: u64| n.saturating_mul(period_ns);
        match (at, self.latest) {
            (SampleTime::State { seq, published_ns }, None) => {
                let t = shift(published_ns, offset_ns);
                self.latest = Some((seq, t));
                t
            }
            (SampleTime::State { seq, .. }, Some((last_seq, last_t))) => {
                // Lost states still take their periods; a restarted plant (seq back to 1) goes on
                // one period later.
                let t =
                    last_t.saturating_add(periods(seq.checked_sub(last_seq).filter(|&d| d > 0).unwrap_or(1)));
                self.latest = Some((seq, t));
                t
            }
            (SampleTime::Answers { state_seq, .. }, Some((last_seq, last_t))) => {
                if state_seq <= last_seq {
                    last_t.saturating_sub(periods(last_seq - state_seq))
                } else {
                    last_t.saturating_add(periods(state_seq - last_seq))
                }
            }
            (SampleTime::Latest, Some((_, last_t))) => last_t,
            (SampleTime::Answers { .. } | SampleTime::Latest, None) => shift(received_ns, offset_ns),
        }
    }
}

/// `ns + offset`, held to `u64` (a clock set before 1970 gives 0, one past 2554 the maximum).
fn shift(ns: u64, offset_ns: i128) -> u64 {
    (ns as i128 + offset_ns).clamp(0, u64::MAX as i128) as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    const OFFSET: i128 = 1_800_000_000_000_000_000 - 5_000_000_000;

    fn state(seq: u64, published_ns: u64) -> SampleTime {
        SampleTime::State { seq, published_ns }
    }

    fn answer(state_seq: u64) -> SampleTime {
        SampleTime::Answers { state_seq, published_ns: Some(1) }
    }

    #[test]
    fn received_keeps_the_callers_times() {
        let mut c = RunClock::new(TimeBase::Received);
        assert_eq!(c.at(7, state(1, 5)), Stamped { log_ns: 7, publish_ns: 5 });
        assert_eq!(c.at(9, SampleTime::Latest), Stamped { log_ns: 9, publish_ns: 9 });
    }

    #[test]
    fn wall_time_is_monotonic_plus_the_offset() {
        let mut c = RunClock::new(TimeBase::Wall { unix_minus_monotonic_ns: OFFSET });
        let t = c.at(5_000_000_100, state(1, 5_000_000_000));
        assert_eq!(t, Stamped { log_ns: 1_800_000_000_000_000_100, publish_ns: 1_800_000_000_000_000_000 });
        assert_eq!(c.at(5_000_000_200, SampleTime::Latest).publish_ns, 1_800_000_000_000_000_200);
        let before_1970 = RunClock::new(TimeBase::Wall { unix_minus_monotonic_ns: -10 }).at(3, answer(1));
        assert_eq!(before_1970.log_ns, 0, "held at the epoch, never wrapped");
    }

    #[test]
    fn the_simulated_clock_advances_a_period_per_state_and_never_backward() {
        let period = 10_000_000;
        let mut c = RunClock::new(TimeBase::Simulated { unix_minus_monotonic_ns: OFFSET, period_ns: period });
        let start = 1_800_000_000_000_000_000;
        assert_eq!(c.at(99, SampleTime::Latest).log_ns, 99 + OFFSET as u64, "before any state: received");
        // The first state: its own wall-clock time, whenever it was received.
        assert_eq!(c.at(123_456_789_000, state(1, 5_000_000_000)).log_ns, start);
        // 6000 states later, 60 s later, whatever the receive times say.
        let mut last = 0;
        for seq in 2..=6001 {
            last = c.at(5_000_000_001, state(seq, 5_000_000_001)).log_ns;
        }
        assert_eq!(last, start + 6000 * period);
        // A command and a tracking sample carry their state's time, also one not yet seen.
        assert_eq!(c.at(0, answer(6001)).log_ns, last);
        assert_eq!(c.at(0, answer(6000)), Stamped { log_ns: last - period, publish_ns: last - period });
        assert_eq!(c.at(0, answer(6003)).log_ns, last + 2 * period);
        assert_eq!(c.at(0, SampleTime::Latest).log_ns, last);
        // Lost states take their time; a restarted plant goes on one period later.
        assert_eq!(c.at(0, state(6004, 0)).log_ns, last + 3 * period);
        assert_eq!(c.at(0, state(1, 0)).log_ns, last + 4 * period);
        assert_eq!(c.at(0, state(2, 0)).log_ns, last + 5 * period);
        assert_eq!(c.latest_ns(), Some(last + 5 * period));
    }

    #[test]
    fn a_run_gets_the_base_of_its_clock() {
        use rlilc_contract::config::Clock;
        assert_eq!(TimeBase::of_run(Clock::Realtime, 0.01).name(), "wall");
        let TimeBase::Simulated { period_ns, unix_minus_monotonic_ns } =
            TimeBase::of_run(Clock::Lockstep, 0.01)
        else {
            panic!("lockstep is simulated")
        };
        assert_eq!(period_ns, 10_000_000);
        assert!(unix_minus_monotonic_ns > 0, "this host's clock is past 1970");
    }
}
