//! Sequence checking per channel: every sample lost between a publisher and an observer (the
//! recorder, the ground station's link) is counted, by the one rule of each channel.
//!
//! A subscriber whose queue is full loses its *oldest* samples (safe overflow: the pipeline
//! never waits for an observer), so a loss shows up as a jump in the publisher's sequence
//! numbers. State and command carry `seq` (+1 per message); iteration reports and loop stats
//! carry an iteration index instead, which is checked the same way with the repeats each one
//! allows. A sequence that goes *back* means the publisher restarted: that is counted as a
//! restart, not as a gap. The writer keeps one tracker per publisher of a channel, so a second
//! publisher (a plant restarted under a new id, a foreign sender) is a restart too, and never
//! breaks the first one's sequence.

/// How a channel's sequence key advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GapRule {
    /// +1 per message (`seq` of state and command).
    Consecutive,
    /// +0 or +1 per message: loop stats are published at every reset request, twice for the
    /// same iteration at the start and at the end of a run.
    NonDecreasing,
    /// No sequence to check (gains, learner progress: published when something changes).
    Unchecked,
}

/// What one observed key means.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Check {
    /// The first message of the channel (nothing before it can be judged).
    First,
    /// As expected.
    InOrder,
    /// Keys `expected..received` never arrived: `missing` messages (or iterations) lost.
    Gap {
        /// Key expected next.
        expected: u64,
        /// Key that arrived.
        received: u64,
        /// How many are missing.
        missing: u64,
    },
    /// The key went back: the publisher restarted.
    Restart {
        /// Key expected next.
        expected: u64,
        /// Key that arrived.
        received: u64,
    },
}

/// Counts of one channel.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counts {
    /// Messages received.
    pub messages: u64,
    /// Breaks with samples missing.
    pub gaps: u64,
    /// Samples (or iterations) missing in all gaps.
    pub missing: u64,
    /// Times the sequence went back.
    pub restarts: u64,
    /// First key seen.
    pub first_key: Option<u64>,
    /// Last key seen.
    pub last_key: Option<u64>,
}

/// Checks one channel's sequence.
#[derive(Debug, Clone)]
pub struct Tracker {
    rule: GapRule,
    counts: Counts,
}

impl Tracker {
    /// A tracker for a channel with `rule`.
    pub fn new(rule: GapRule) -> Self {
        Self { rule, counts: Counts::default() }
    }

    /// Notes a message (its key, if the channel has one) and says whether anything was lost.
    pub fn observe(&mut self, key: Option<u64>) -> Check {
        self.observe_allowing(key, |_| false)
    }

    /// [`Self::observe`], where a jump forward to a key `may_jump_to` accepts is in order: the
    /// publisher skipped the keys between on purpose (iteration reports jump over an iteration
    /// abandoned for new gains, to the one they apply from).
    pub fn observe_allowing(&mut self, key: Option<u64>, may_jump_to: impl Fn(u64) -> bool) -> Check {
        self.counts.messages += 1;
        let (Some(key), Some(last)) = (key, self.counts.last_key) else {
            if key.is_some() {
                self.counts.first_key = key;
                self.counts.last_key = key;
            }
            return Check::First;
        };
        self.counts.last_key = Some(key);
        let expected = last.saturating_add(1);
        let check = match self.rule {
            GapRule::Unchecked => Check::InOrder,
            GapRule::Consecutive if key == expected => Check::InOrder,
            GapRule::NonDecreasing if key == last || key == expected => Check::InOrder,
            _ if key > expected && may_jump_to(key) => Check::InOrder,
            _ if key > expected => Check::Gap { expected, received: key, missing: key - expected },
            _ => Check::Restart { expected, received: key },
        };
        match check {
            Check::Gap { missing, .. } => {
                self.counts.gaps += 1;
                self.counts.missing += missing;
            }
            Check::Restart { .. } => self.counts.restarts += 1,
            Check::First | Check::InOrder => {}
        }
        check
    }

    /// The counts so far.
    pub fn counts(&self) -> Counts {
        self.counts
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(rule: GapRule, keys: &[u64]) -> (Vec<Check>, Counts) {
        let mut t = Tracker::new(rule);
        let checks = keys.iter().map(|&k| t.observe(Some(k))).collect();
        (checks, t.counts())
    }

    #[test]
    fn a_jump_to_where_new_gains_apply_is_in_order() {
        let mut t = Tracker::new(GapRule::Consecutive);
        let allowed = |k: u64| k == 7;
        let checks: Vec<Check> = [4, 5, 7, 9].iter().map(|&k| t.observe_allowing(Some(k), allowed)).collect();
        assert_eq!(checks[..3], [Check::First, Check::InOrder, Check::InOrder]);
        assert_eq!(
            checks[3],
            Check::Gap { expected: 8, received: 9, missing: 1 },
            "only to where they apply"
        );
        assert_eq!((t.counts().gaps, t.counts().missing), (1, 1));
    }

    #[test]
    fn consecutive_sequences() {
        use Check::*;
        let check = |keys: &[u64], expected: &[Check], gaps, missing, restarts| {
            let (checks, counts) = run(GapRule::Consecutive, keys);
            assert_eq!(checks, expected, "{keys:?}");
            assert_eq!((counts.gaps, counts.missing, counts.restarts), (gaps, missing, restarts), "{keys:?}");
            assert_eq!(counts.messages, keys.len() as u64);
        };
        check(&[5, 6, 7], &[First, InOrder, InOrder], 0, 0, 0);
        check(&[1, 3], &[First, Gap { expected: 2, received: 3, missing: 1 }], 1, 1, 0);
        check(
            &[1, 2, 2050, 2051],
            &[First, InOrder, Gap { expected: 3, received: 2050, missing: 2047 }, InOrder],
            1,
            2047,
            0,
        );
        check(
            &[1, 4, 9],
            &[
                First,
                Gap { expected: 2, received: 4, missing: 2 },
                Gap { expected: 5, received: 9, missing: 4 },
            ],
            2,
            6,
            0,
        );
        check(&[900, 1, 2], &[First, Restart { expected: 901, received: 1 }, InOrder], 0, 0, 1);
        check(&[3, 3], &[First, Restart { expected: 4, received: 3 }], 0, 0, 1);
        check(&[u64::MAX - 1, u64::MAX], &[First, InOrder], 0, 0, 0);
    }

    #[test]
    fn non_decreasing_allows_repeats_but_not_jumps() {
        use Check::*;
        let (checks, counts) = run(GapRule::NonDecreasing, &[0, 0, 1, 2, 2, 4, 1]);
        assert_eq!(
            checks,
            [
                First,
                InOrder,
                InOrder,
                InOrder,
                InOrder,
                Gap { expected: 3, received: 4, missing: 1 },
                Restart { expected: 5, received: 1 }
            ]
        );
        assert_eq!((counts.gaps, counts.missing, counts.restarts), (1, 1, 1));
        assert_eq!((counts.first_key, counts.last_key), (Some(0), Some(1)));
    }

    #[test]
    fn unchecked_channels_only_count() {
        let mut t = Tracker::new(GapRule::Unchecked);
        assert_eq!(t.observe(None), Check::First);
        assert_eq!(t.observe(None), Check::First);
        let (checks, counts) = run(GapRule::Unchecked, &[3, 1, 9]);
        assert_eq!(checks, [Check::First, Check::InOrder, Check::InOrder]);
        assert_eq!((counts.messages, counts.gaps, counts.restarts), (3, 0, 0));
    }
}
