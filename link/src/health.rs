//! The link's bookkeeping, without Zenoh or iceoryx2: whether the other side is there, and (on
//! the ground) what arrived of the vehicle's states, how late, and what was lost.

use hdrhistogram::Histogram;
use rlilc_contract::gaps::{Check, Counts, GapRule, Tracker};
use std::time::{Duration, Instant};

/// The other side of the link for one vehicle, as its liveliness token says.
#[derive(Debug)]
pub struct Presence {
    /// Since when it has been there (`Some`) or gone.
    up_since: Option<Instant>,
    /// When it went, if it did (and did not end).
    down_since: Option<Instant>,
    /// Times it went away.
    pub losses: u32,
    /// Time it was away in all, closed periods only.
    pub down: Duration,
    /// The vehicle's plant said its run is over: the other side leaving next is the end.
    run_over: bool,
}

impl Default for Presence {
    fn default() -> Self {
        Self { up_since: None, down_since: None, losses: 0, down: Duration::ZERO, run_over: false }
    }
}

/// A change of the link, for the log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Change {
    /// The other side appeared for the first time.
    Up,
    /// It came back after being away this long.
    Back(Duration),
    /// It went away after being there this long.
    Lost(Duration),
    /// It went away after the run was over, after being there this long: not a loss.
    Ended(Duration),
}

impl Presence {
    /// The other side's token appeared (`present`) or went away; `None` if nothing changed.
    pub fn changed(&mut self, present: bool, now: Instant) -> Option<Change> {
        if present {
            // A vehicle that comes (back) flies a run of its own from here.
            self.run_over = false;
            self.appeared(now)
        } else if self.run_over {
            self.ended(now).map(Change::Ended)
        } else {
            self.vanished(now)
        }
    }

    /// The vehicle's plant published its end-of-run statistics (`LoopStats::end_of_run`).
    pub fn run_is_over(&mut self) {
        self.run_over = true;
    }

    /// The other side's token appeared; `None` if it was already there.
    fn appeared(&mut self, now: Instant) -> Option<Change> {
        if self.up_since.is_some() {
            return None;
        }
        self.up_since = Some(now);
        Some(match self.down_since.take() {
            None => Change::Up,
            Some(since) => {
                let away = now.saturating_duration_since(since);
                self.down += away;
                Change::Back(away)
            }
        })
    }

    /// The other side's token went away; `None` if it was not there.
    fn vanished(&mut self, now: Instant) -> Option<Change> {
        let since = self.up_since.take()?;
        self.down_since = Some(now);
        self.losses += 1;
        Some(Change::Lost(now.saturating_duration_since(since)))
    }

    /// The other side's token went away at the end of the run: not a loss. `None` if it was not
    /// there.
    fn ended(&mut self, now: Instant) -> Option<Duration> {
        self.up_since.take().map(|since| now.saturating_duration_since(since))
    }

    /// Whether the other side is there now.
    pub fn is_up(&self) -> bool {
        self.up_since.is_some()
    }

    /// Time away in all, the current absence included.
    pub fn down_until(&self, now: Instant) -> Duration {
        self.down + self.down_since.map_or(Duration::ZERO, |s| now.saturating_duration_since(s))
    }
}

/// What the ground received of one vehicle's states.
#[derive(Debug)]
pub struct Reception {
    /// States received, lost between two received ones and their runs, by `State::seq` (the
    /// recorder's rule for the state channel).
    sequence: Tracker,
    /// Age of each state on arrival, since the vehicle's plant published it [us].
    age_us: Histogram<u64>,
    /// Time on the wire alone, from the vehicle's link to this one [us].
    transit_us: Histogram<u64>,
    /// Samples whose stamp was missing or from the future (clocks out of step).
    pub unstamped: u64,
}

impl Default for Reception {
    fn default() -> Self {
        let histogram = || Histogram::new_with_bounds(1, 60_000_000, 3).expect("valid bounds");
        Self {
            sequence: Tracker::new(GapRule::Consecutive),
            age_us: histogram(),
            transit_us: histogram(),
            unstamped: 0,
        }
    }
}

/// A run of states that did not arrive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Gap {
    /// The last seq before it.
    pub after_seq: u64,
    /// States missing.
    pub missing: u64,
}

impl Reception {
    /// Counts a state: its seq, and its stamp's times (`None`: no stamp) against `now_unix_ns`.
    /// Returns the gap it closes, if states were missing before it. A seq at or below the last
    /// (the vehicle's plant restarted) starts counting afresh.
    pub fn state(&mut self, seq: u64, stamp: Option<crate::keys::Stamp>, now_unix_ns: u64) -> Option<Gap> {
        match stamp {
            Some(s) if now_unix_ns >= s.sent_unix_ns => {
                let transit_us = (now_unix_ns - s.sent_unix_ns) / 1000;
                let _ = self.transit_us.record(transit_us.max(1));
                let _ = self.age_us.record((transit_us + s.waited_ns / 1000).max(1));
            }
            _ => self.unstamped += 1,
        }
        match self.sequence.observe(Some(seq)) {
            Check::Gap { expected, missing, .. } => Some(Gap { after_seq: expected - 1, missing }),
            Check::First | Check::InOrder | Check::Restart { .. } => None,
        }
    }

    /// What was received and lost so far.
    pub fn counts(&self) -> Counts {
        self.sequence.counts()
    }

    /// One line: counts, losses and the age percentiles.
    pub fn describe(&self) -> String {
        let ms = |h: &Histogram<u64>, q: f64| h.value_at_quantile(q) as f64 / 1000.0;
        let counts = self.counts();
        let mut line =
            format!("{} states received, {} lost in {} gap(s)", counts.messages, counts.missing, counts.gaps);
        if !self.age_us.is_empty() {
            line += &format!(
                "; state age on arrival p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms (on the wire p50 {:.2} ms)",
                ms(&self.age_us, 0.5),
                ms(&self.age_us, 0.99),
                self.age_us.max() as f64 / 1000.0,
                ms(&self.transit_us, 0.5)
            );
        }
        if self.unstamped > 0 {
            line += &format!("; {} without a usable stamp (clocks out of step?)", self.unstamped);
        }
        line
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::keys::Stamp;

    #[test]
    fn a_lost_link_is_counted_with_how_long_it_was_up_and_away() {
        let t0 = Instant::now();
        let mut p = Presence::default();
        assert_eq!(p.vanished(t0), None, "never there: nothing lost");
        assert_eq!(p.appeared(t0), Some(Change::Up));
        assert_eq!(p.appeared(t0), None);
        assert_eq!(p.vanished(t0 + Duration::from_secs(5)), Some(Change::Lost(Duration::from_secs(5))));
        assert!(!p.is_up());
        assert_eq!(p.down_until(t0 + Duration::from_secs(6)), Duration::from_secs(1));
        assert_eq!(p.appeared(t0 + Duration::from_secs(7)), Some(Change::Back(Duration::from_secs(2))));
        assert_eq!((p.losses, p.down), (1, Duration::from_secs(2)));
        p.run_is_over();
        assert_eq!(
            p.changed(false, t0 + Duration::from_secs(9)),
            Some(Change::Ended(Duration::from_secs(2)))
        );
        assert_eq!((p.losses, p.down_until(t0 + Duration::from_secs(20))), (1, Duration::from_secs(2)));
        // A new run: a loss counts again.
        assert_eq!(p.changed(true, t0 + Duration::from_secs(30)), Some(Change::Up));
        assert_eq!(
            p.changed(false, t0 + Duration::from_secs(31)),
            Some(Change::Lost(Duration::from_secs(1)))
        );
    }

    #[test]
    fn missing_states_are_counted_by_seq_and_ages_by_stamp() {
        let mut r = Reception::default();
        let stamp = |sent| Some(Stamp { sent_unix_ns: sent, waited_ns: 1_000_000 });
        assert_eq!(r.state(10, stamp(1_000_000_000), 1_000_500_000), None);
        assert_eq!(r.state(11, stamp(1_010_000_000), 1_010_500_000), None);
        assert_eq!(r.state(15, None, 0), Some(Gap { after_seq: 11, missing: 3 }));
        // A restarted plant counts from its new seq.
        assert_eq!(r.state(1, stamp(2_000_000_000), 1_000_000_000), None);
        let counts = r.counts();
        assert_eq!((counts.messages, counts.missing, counts.gaps, r.unstamped), (4, 3, 1, 2));
        let line = r.describe();
        assert!(
            line.starts_with("4 states received, 3 lost in 1 gap(s); state age on arrival p50 1.50 ms"),
            "{line}"
        );
        assert!(line.contains("2 without a usable stamp"), "{line}");
    }
}
