//! Which of a realtime run's slow samples the host explains: `rlilc bench soak` samples the
//! CPUs' steal counters (time the hypervisor ran something else while a vCPU wanted to run)
//! while the pipeline flies, then looks up each slow sample of the recording in those readings.
//!
//! Two kinds of slow sample, both read from the recording, with the plant's and the
//! controller's own stamps (`CLOCK_MONOTONIC`, the clock of the readings):
//! - a **slow answer**: state published -> command published above [`SLOW_ANSWER_NS`]. It is the
//!   loop without its last hop, which carries no tail (the plant spins for its command);
//! - a **late tick**: two consecutive states more than a period plus [`LATE_TICK_NS`] apart (the
//!   plant woke late, or slept through ticks).
//!
//! The counters move in 10 ms steps, so a stall of a few milliseconds shows only sometimes, and
//! the host takes time around fast samples too. So the slow samples are set against the fast
//! ones of the same kind: the host's share of the CPUs' time around each, between the readings
//! before and after it. Far more steal around the slow samples than around the fast ones is
//! the host's doing; the same share says the tail comes from elsewhere.

use rlilc_contract::clock;
use rlilc_contract::steal;
use rlilc_contract::wire::{Command, State};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

/// A slow answer: the goal's p99.9 bound on the loop.
pub const SLOW_ANSWER_NS: u64 = 500_000;
/// A late tick: the same bound on the plant's own period.
pub const LATE_TICK_NS: u64 = 500_000;
/// How often the sampler reads the counters: their resolution (one clock tick).
pub const SAMPLE_PERIOD: Duration = Duration::from_millis(10);

/// The steal counters at one moment (a line of the soak's `host-steal.csv`).
#[derive(Debug, Clone, serde::Serialize)]
pub struct Reading {
    /// When it was read [ns, `CLOCK_MONOTONIC`].
    pub t_ns: u64,
    /// Steal since boot, summed over the CPUs [ns].
    pub stolen_ns: u64,
    /// CPUs summed.
    pub cpus: usize,
}

/// Reads the steal counters every [`SAMPLE_PERIOD`] on a thread of its own, until stopped.
#[derive(Debug)]
pub struct StealSampler {
    stop: Arc<AtomicBool>,
    thread: JoinHandle<Vec<Reading>>,
}

impl StealSampler {
    /// Starts sampling; `None` where the kernel has no steal counters.
    pub fn start() -> Option<Self> {
        steal::read()?;
        let stop = Arc::new(AtomicBool::new(false));
        let stopping = stop.clone();
        let thread = std::thread::spawn(move || {
            let mut readings = Vec::with_capacity(1 << 16);
            while !stopping.load(Ordering::Relaxed) {
                if let Some(s) = steal::read() {
                    let stolen_ns = s.per_cpu_ns.iter().map(|(_, ns)| ns).sum();
                    readings.push(Reading { t_ns: clock::now_ns(), stolen_ns, cpus: s.per_cpu_ns.len() });
                }
                std::thread::sleep(SAMPLE_PERIOD);
            }
            readings
        });
        Some(Self { stop, thread })
    }

    /// Stops and returns the readings, oldest first.
    pub fn finish(self) -> Vec<Reading> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.join().unwrap_or_default()
    }
}

/// Which kind of sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// State published -> command published; slow above [`SLOW_ANSWER_NS`].
    Answer,
    /// Two consecutive states; slow (a late tick) when more than a period plus
    /// [`LATE_TICK_NS`] apart.
    Tick,
}

/// One sample of the flight: the window in which it happened [ns], and whether it was slow.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sample {
    /// Which kind.
    pub kind: Kind,
    /// Beyond its kind's bound.
    pub slow: bool,
    /// How much longer than it should have taken [ns]: an answer's whole time, a tick's
    /// lateness.
    pub excess_ns: u64,
    /// Start of its window [ns].
    pub from_ns: u64,
    /// End of its window [ns].
    pub to_ns: u64,
}

/// Every answer and tick of a recorded flight.
pub fn samples(states: &[State], commands: &[Command], period_ns: u64) -> Vec<Sample> {
    let answers = commands.iter().map(|c| {
        let took = c.published_ns.saturating_sub(c.state_published_ns);
        Sample {
            kind: Kind::Answer,
            slow: took > SLOW_ANSWER_NS,
            excess_ns: took,
            from_ns: c.state_published_ns,
            to_ns: c.published_ns,
        }
    });
    // Consecutive by seq only: a gap in the recording is no tick of the plant.
    let ticks = states.windows(2).filter(|w| w[1].seq == w[0].seq + 1).map(|w| {
        let (a, b) = (w[0].published_ns, w[1].published_ns);
        let late = b.saturating_sub(a).saturating_sub(period_ns);
        Sample { kind: Kind::Tick, slow: late > LATE_TICK_NS, excess_ns: late, from_ns: a, to_ns: b }
    });
    answers.chain(ticks).collect()
}

/// What the host took around `[from_ns, to_ns]`, between the last reading before it and the
/// first after it. `None` when the readings do not cover it.
pub fn steal_in(readings: &[Reading], from_ns: u64, to_ns: u64) -> Option<Around> {
    let after = readings.partition_point(|r| r.t_ns < to_ns);
    let before = &readings[readings.partition_point(|r| r.t_ns <= from_ns).checked_sub(1)?];
    let end = readings.get(after)?;
    Some(Around {
        stolen_ns: end.stolen_ns.saturating_sub(before.stolen_ns),
        cpu_ns: (end.t_ns - before.t_ns).saturating_mul(end.cpus as u64),
    })
}

/// The steal around one window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Around {
    /// Taken by the host, all CPUs [ns].
    pub stolen_ns: u64,
    /// The readings' span times the CPUs [ns].
    pub cpu_ns: u64,
}

/// Steal around a set of samples.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Part {
    /// Samples the readings cover.
    pub samples: usize,
    /// Of these, those whose readings moved.
    pub with_steal: usize,
    /// Taken by the host around them, all CPUs [ns].
    pub stolen_ns: u64,
    /// The readings' spans around them times the CPUs [ns].
    pub cpu_ns: u64,
    /// Sum over the samples of the chance that the counters move if the host took a sample's
    /// whole excess: excess / clock tick, at most 1.
    pub chance_if_stolen: f64,
}

impl Part {
    fn add(&mut self, a: Around, excess_ns: u64, tick_ns: f64) {
        self.chance_if_stolen += (excess_ns as f64 / tick_ns).min(1.0);
        self.samples += 1;
        self.with_steal += usize::from(a.stolen_ns > 0);
        self.stolen_ns += a.stolen_ns;
        self.cpu_ns += a.cpu_ns;
    }

    /// Share of the samples with steal around them [%].
    pub fn with_steal_pct(&self) -> f64 {
        pct(self.with_steal as f64, self.samples as f64)
    }

    /// Share of the CPUs' time the host took around them [%].
    pub fn stolen_pct(&self) -> f64 {
        pct(self.stolen_ns as f64, self.cpu_ns as f64)
    }
}

/// Writes the readings as CSV (`t_ns,stolen_ns,cpus`), for a look of one's own.
pub fn write_readings(path: &std::path::Path, readings: &[Reading]) -> anyhow::Result<()> {
    use anyhow::Context as _;
    let mut writer = csv::Writer::from_path(path).with_context(|| format!("create {}", path.display()))?;
    for r in readings {
        writer.serialize(r).with_context(|| format!("write {}", path.display()))?;
    }
    writer.flush().with_context(|| format!("write {}", path.display()))
}

fn pct(part: f64, whole: f64) -> f64 {
    if whole > 0.0 { 100.0 * part / whole } else { 0.0 }
}

/// The slow samples of one kind against the others of that kind, and what the counters would
/// show if the host had taken every slow sample's whole excess.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Tally {
    /// Beyond the bound.
    pub slow: Part,
    /// Within it.
    pub fast: Part,
}

impl Tally {
    /// The share of slow samples that would have steal around them [%] if the host had taken
    /// each one's whole excess: the fast samples' share (steal that happens anyway), plus, for
    /// the rest, the chance that a stall of that length moves a counter of 10 ms steps.
    pub fn expected_if_stolen_pct(&self) -> f64 {
        if self.slow.samples == 0 {
            return 0.0;
        }
        let anyway = self.fast.with_steal_pct() / 100.0;
        let mean_chance = self.slow.chance_if_stolen / self.slow.samples as f64;
        100.0 * (anyway + (1.0 - anyway) * mean_chance)
    }

    /// `317 slow: 26 % with host steal around them (28 % if the host took all of their delay),
    /// which took 14.0 % of the CPUs' time; the 5685 others: 9 %, 3.0 %`.
    pub fn describe(&self) -> String {
        format!(
            "{} slow: {:.0} % with host steal around them ({:.0} % if the host took all of their delay), \
             which took {:.1} % of the CPUs' time; the {} others: {:.0} %, {:.1} %",
            self.slow.samples,
            self.slow.with_steal_pct(),
            self.expected_if_stolen_pct(),
            self.slow.stolen_pct(),
            self.fast.samples,
            self.fast.with_steal_pct(),
            self.fast.stolen_pct()
        )
    }
}

/// Tallies the samples of `kind` against the readings.
pub fn tally(samples: &[Sample], kind: Kind, readings: &[Reading]) -> Tally {
    let mut t = Tally::default();
    let tick_ns = steal::ns_per_tick() as f64;
    for s in samples.iter().filter(|s| s.kind == kind) {
        if let Some(around) = steal_in(readings, s.from_ns, s.to_ns) {
            if s.slow { &mut t.slow } else { &mut t.fast }.add(around, s.excess_ns, tick_ns);
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn state(seq: u64, published_ns: u64) -> State {
        State { seq, published_ns, ..State::default() }
    }

    fn command(state_published_ns: u64, published_ns: u64) -> Command {
        Command { state_published_ns, published_ns, ..Command::default() }
    }

    /// Readings every 10 ms from 0 to 3 s; the counter steps by 10 ms at each `steps_at` [ms].
    fn readings(steps_at_ms: &[u64]) -> Vec<Reading> {
        (0..=300)
            .map(|k| {
                let t_ns = k * 10 * MS;
                let stolen_ns = steps_at_ms.iter().filter(|&&s| s * MS <= t_ns).count() as u64 * 10 * MS;
                Reading { t_ns, stolen_ns, cpus: 2 }
            })
            .collect()
    }

    #[test]
    fn answers_and_ticks_are_slow_beyond_their_bounds() {
        let period = 10 * MS;
        let states = [state(1, 0), state(2, 10 * MS), state(3, 20 * MS + 600_000), state(5, 50 * MS)];
        let commands = [command(10 * MS, 10 * MS + 600_000), command(20 * MS, 20 * MS + 500_000)];
        let all = samples(&states, &commands, period);
        let slow = |kind| all.iter().filter(|s| s.kind == kind).map(|s| s.slow).collect::<Vec<_>>();
        assert_eq!(slow(Kind::Answer), [true, false], "exactly 500 us is not slow");
        assert_eq!(slow(Kind::Tick), [false, true], "seq 3 -> 5 is a gap in the recording, no tick");
        assert_eq!(
            all[3],
            Sample {
                kind: Kind::Tick,
                slow: true,
                excess_ns: 600_000,
                from_ns: 10 * MS,
                to_ns: 20 * MS + 600_000
            }
        );
    }

    #[test]
    fn steal_counts_when_the_counter_moves_between_the_readings_around_the_window() {
        let r = readings(&[105]);
        let around = |a: u64, b: u64| steal_in(&r, a * MS, b * MS).map(|s| (s.stolen_ns / MS, s.cpu_ns / MS));
        assert_eq!(around(101, 103), Some((10, 20)), "read at 100 and 110: moved; 10 ms on 2 CPUs");
        assert_eq!(around(111, 113), Some((0, 20)));
        assert_eq!(around(95, 99), Some((0, 20)), "read at 90 and 100: not yet");
        assert_eq!(around(95, 101), Some((10, 40)), "read at 90 and 110");
        assert_eq!(around(2_995, 3_005), None, "beyond the last reading");
    }

    #[test]
    fn a_tally_sets_the_slow_samples_against_the_fast_ones() {
        let sample = |kind, slow, from_ms: u64, to_ms: u64| Sample {
            kind,
            slow,
            excess_ns: (to_ms - from_ms) * MS,
            from_ns: from_ms * MS,
            to_ns: to_ms * MS,
        };
        let all = [
            sample(Kind::Answer, true, 101, 102),
            sample(Kind::Answer, false, 201, 202),
            sample(Kind::Answer, false, 301, 302),
            sample(Kind::Answer, true, 2_995, 3_001),
            sample(Kind::Tick, true, 101, 112),
        ];
        let r = readings(&[105]);
        let answers = tally(&all, Kind::Answer, &r);
        assert_eq!(
            answers.slow,
            Part { samples: 1, with_steal: 1, stolen_ns: 10 * MS, cpu_ns: 20 * MS, chance_if_stolen: 0.1 },
            "the last one is not covered; a 1 ms stall moves a counter of 10 ms steps one time in ten"
        );
        assert_eq!((answers.fast.samples, answers.fast.with_steal, answers.fast.cpu_ns), (2, 0, 40 * MS));
        // 10 ms taken of 2 x 20 ms around the late tick; an 11 ms stall would move it surely.
        let ticks = tally(&all, Kind::Tick, &r);
        assert_eq!((ticks.slow.stolen_pct(), ticks.expected_if_stolen_pct()), (25.0, 100.0));
        assert_eq!(
            answers.describe(),
            "1 slow: 100 % with host steal around them (10 % if the host took all of their delay), \
             which took 50.0 % of the CPUs' time; the 2 others: 0 %, 0.0 %"
        );
    }

    #[test]
    fn the_sampler_reads_this_machines_counters_in_time_order() {
        let sampler = StealSampler::start().expect("Linux has steal counters");
        std::thread::sleep(Duration::from_millis(50));
        let r = sampler.finish();
        assert!(!r.is_empty());
        assert!(r.windows(2).all(|w| w[0].t_ns <= w[1].t_ns && w[0].stolen_ns <= w[1].stolen_ns));
    }
}
