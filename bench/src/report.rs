//! What a `bench latency` run measured, and how it is shown: the summary of one row's histograms
//! (the plant's [`LoopLatency`]), the human table, the CSV file and the goals. Pure: no clocks, no processes.
//!
//! CSV columns, one line per measured row (times in microseconds with ns resolution):
//!
//! | column | meaning |
//! |---|---|
//! | `date_utc` | start of the run, ISO 8601 UTC |
//! | `host`, `cpu_model`, `cpus` | the machine: host name, `/proc/cpuinfo` model, CPUs usable |
//! | `placement` | `split` (pinned to two CPUs), `free` (not pinned) or `same` (both on one CPU) |
//! | `pinned` | `driver=N peer=M` when both processes were pinned, else `no` |
//! | `load_threads` | busy background threads (`--load`) |
//! | `transport` | `iceoryx2`, `uds`, `udp` or `shm` (the floor) |
//! | `pacing` | `100hz` (absolute deadlines) or `b2b` (back to back) |
//! | `wait_driver`, `wait_peer` | how each side waited: `spin`, `event`, `hybrid`, `block`, `poll` |
//! | `both_spin` | `1` when both sides busy-wait |
//! | `n`, `warmup` | measured samples, and the discarded ones before them |
//! | `period_us`, `spin_budget_us`, `tick_spin_us` | the timing settings the row ran with |
//! | `min_us`, `mean_us`, `p50_us`, `p90_us`, `p99_us`, `p999_us`, `max_us` | loop latency: state published -> command received at the driver |
//! | `out_p50_us`, `out_p99_us` | state published -> state received at the peer |
//! | `compute_p50_us` | state received -> command published, inside the peer |
//! | `back_p50_us`, `back_p99_us` | command published -> command received at the driver |
//! | `deadline_misses` | 100hz: commands that arrived after the next tick |
//! | `driver_cpu_pct`, `peer_cpu_pct` | CPU time of each side over the measured window, % of a core |
//! | `window_s` | length of the measured window at the driver [s] |

use crate::plan::{Pacing, Placement, Row, Transport};
use hdrhistogram::Histogram;
use rlilc_contract::metrics::{self, LoopLatency};
use std::fmt::Write as _;

/// Summary of one distribution [ns].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Percentiles {
    /// Samples.
    pub count: u64,
    /// Smallest sample.
    pub min_ns: u64,
    /// Mean.
    pub mean_ns: f64,
    /// Median.
    pub p50_ns: u64,
    /// 90th percentile.
    pub p90_ns: u64,
    /// 99th percentile.
    pub p99_ns: u64,
    /// 99.9th percentile.
    pub p999_ns: u64,
    /// Largest sample.
    pub max_ns: u64,
}

impl Percentiles {
    /// Reads a histogram: the percentiles the plant publishes, with the minimum and mean the
    /// table adds (all zero when it is empty).
    pub fn of(h: &Histogram<u64>) -> Self {
        if h.is_empty() {
            return Self::default();
        }
        let p = metrics::percentiles(h);
        Self {
            count: p.count,
            min_ns: h.min(),
            mean_ns: h.mean(),
            p50_ns: p.p50,
            p90_ns: p.p90,
            p99_ns: p.p99,
            p999_ns: p.p999,
            max_ns: p.max,
        }
    }
}

/// One measured row.
#[derive(Debug, Clone, PartialEq)]
pub struct RowResult {
    /// What was measured.
    pub row: Row,
    /// State published -> command received at the driver.
    pub latency: Percentiles,
    /// State published -> received at the peer.
    pub out: Percentiles,
    /// State received -> command published, in the peer.
    pub compute: Percentiles,
    /// Command published -> received at the driver.
    pub back: Percentiles,
    /// 100hz: commands that arrived after the next tick.
    pub deadline_misses: u64,
    /// Driver thread CPU time over its measured window [ns].
    pub driver_cpu_ns: u64,
    /// The driver's measured window [ns].
    pub driver_window_ns: u64,
    /// Peer process CPU time over its measured window [ns].
    pub peer_cpu_ns: u64,
    /// The peer's measured window [ns].
    pub peer_window_ns: u64,
}

impl RowResult {
    /// Builds a row from its hops and CPU accounting.
    pub fn new(
        row: Row,
        hops: &LoopLatency,
        deadline_misses: u64,
        driver: (u64, u64),
        peer: (u64, u64),
    ) -> Self {
        Self {
            row,
            latency: Percentiles::of(&hops.loop_latency),
            out: Percentiles::of(&hops.plant_to_controller),
            compute: Percentiles::of(&hops.controller_compute),
            back: Percentiles::of(&hops.controller_to_plant),
            deadline_misses,
            driver_cpu_ns: driver.0,
            driver_window_ns: driver.1,
            peer_cpu_ns: peer.0,
            peer_window_ns: peer.1,
        }
    }

    /// Driver CPU, % of one core.
    pub fn driver_cpu_pct(&self) -> f64 {
        pct(self.driver_cpu_ns, self.driver_window_ns)
    }

    /// Peer CPU, % of one core.
    pub fn peer_cpu_pct(&self) -> f64 {
        pct(self.peer_cpu_ns, self.peer_window_ns)
    }
}

fn pct(cpu_ns: u64, window_ns: u64) -> f64 {
    if window_ns == 0 { 0.0 } else { cpu_ns as f64 / window_ns as f64 * 100.0 }
}

/// A row that was measured, or why it could not be.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Measured.
    Measured(Box<RowResult>),
    /// Failed with this error (the run goes on with the next row).
    Failed(Row, String),
}

/// The conditions a run measured under, printed above the table and repeated in every CSV line.
#[derive(Debug, Clone, PartialEq)]
pub struct RunInfo {
    /// ISO 8601 UTC start time.
    pub date_utc: String,
    /// Host name.
    pub host: String,
    /// CPU model.
    pub cpu_model: String,
    /// CPUs this process may use.
    pub cpus: usize,
    /// (driver CPU, peer CPU) of the `split` placement (`same` puts both on the driver's).
    pub split_cpus: Option<(usize, usize)>,
    /// Busy background threads.
    pub load_threads: usize,
    /// Period of the 100hz pacing [us].
    pub period_us: u64,
    /// Hybrid spin budget [us].
    pub spin_budget_us: u64,
    /// Pre-tick wake-up and spin of the 100hz pacing [us].
    pub tick_spin_us: u64,
    /// Discarded samples per row.
    pub warmup: u64,
}

/// A time in microseconds with as many decimals as a 8-character column shows usefully.
pub fn fmt_us(ns: u64) -> String {
    let us = ns as f64 / 1000.0;
    if ns < 10_000 {
        format!("{us:.2}")
    } else if ns < 1_000_000 {
        format!("{us:.1}")
    } else {
        format!("{us:.0}")
    }
}

/// The human table, with its header (conditions) and the goals underneath.
pub fn render(info: &RunInfo, outcomes: &[Outcome]) -> String {
    let mut s = String::new();
    let pin = match info.split_cpus {
        Some((d, p)) => {
            format!("split = driver on CPU {d}, peer on CPU {p}; free = not pinned; same = both on CPU {d}")
        }
        None => "free = not pinned; same = both on one CPU".to_string(),
    };
    let load = match info.load_threads {
        0 => "no background load".to_string(),
        n => format!("background load: {n} busy thread(s) at normal priority"),
    };
    let _ =
        writeln!(s, "rlilc bench latency: state -> command loop between two processes, {}", info.date_utc);
    let _ = writeln!(s, "  machine: {} ({}), {} CPUs; {load}", info.host, info.cpu_model, info.cpus);
    let _ = writeln!(s, "  placements: {pin}");
    let _ = writeln!(
        s,
        "  100hz: absolute deadlines every {} us, waking {} us early to warm up and spin to the tick \
         (same for every transport); hybrid spin budget {} us; {} warm-up samples discarded per row",
        info.period_us, info.tick_spin_us, info.spin_budget_us, info.warmup
    );
    let _ = writeln!(
        s,
        "  latency [us] = state published -> command received at the driver; out/back = the two hops; \
         cpu = % of one core"
    );
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "{:<14} {:<6} {:<14} {:<5} {:>6} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>5} {:>7} {:>7}",
        "transport",
        "pacing",
        "wait drv/peer",
        "place",
        "n",
        "p50",
        "p90",
        "p99",
        "p99.9",
        "max",
        "out p50",
        "back p50",
        "late",
        "cpu drv",
        "cpu peer"
    );
    let mut last_pacing = None;
    for o in outcomes {
        let row = match o {
            Outcome::Measured(r) => r.row,
            Outcome::Failed(row, _) => *row,
        };
        if last_pacing.is_some_and(|p| p != row.pacing) {
            let _ = writeln!(s);
        }
        last_pacing = Some(row.pacing);
        let wait = if row.waits.both_spin() { format!("{} *", row.waits) } else { row.waits.to_string() };
        match o {
            Outcome::Measured(r) => {
                let l = &r.latency;
                let late =
                    if row.pacing == Pacing::Periodic { r.deadline_misses.to_string() } else { "-".into() };
                let _ = writeln!(
                    s,
                    "{:<14} {:<6} {:<14} {:<5} {:>6} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>5} {:>6.1}% {:>6.1}%",
                    row.transport.label(),
                    row.pacing.name(),
                    wait,
                    row.placement.name(),
                    l.count,
                    fmt_us(l.p50_ns),
                    fmt_us(l.p90_ns),
                    fmt_us(l.p99_ns),
                    fmt_us(l.p999_ns),
                    fmt_us(l.max_ns),
                    fmt_us(r.out.p50_ns),
                    fmt_us(r.back.p50_ns),
                    late,
                    r.driver_cpu_pct(),
                    r.peer_cpu_pct()
                );
            }
            Outcome::Failed(_, e) => {
                let _ = writeln!(
                    s,
                    "{:<14} {:<6} {:<14} {:<5} FAILED: {e}",
                    row.transport.label(),
                    row.pacing.name(),
                    wait,
                    row.placement.name()
                );
            }
        }
    }
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "* both sides busy-wait: two spinning processes on {} CPUs (the pipeline's config refuses this \
         for iceoryx2; the floor needs it)",
        info.cpus
    );
    let _ = writeln!(s);
    s.push_str(&render_goals(&goals(outcomes)));
    s
}

/// One of the goals, evaluated on a run.
#[derive(Debug, Clone, PartialEq)]
pub struct Goal {
    /// What is compared, with the numbers.
    pub text: String,
    /// The ratio measured (`None`: the rows it needs were not measured).
    pub ratio: Option<f64>,
    /// Whether it is met.
    pub met: Option<bool>,
}

/// The pair and placement a user runs by default: `launch` pins plant and controller apart and
/// both wait hybrid.
const DEFAULT_PAIR: &str = "hybrid/hybrid";

/// The goals at 100 Hz, for two iceoryx2 rows: the best pair the pipeline can run in its best
/// placement (lowest p50; both spinning is excluded since the config refuses it), and the
/// default pair as the launcher places it (split). Each against UDP loopback with blocking
/// receive in *its* best placement (5x lower p50, 3x lower p99) and against the floor in its
/// best placement (p50 within 3x). Returns the two rows and the goals, three per row.
pub fn goals(outcomes: &[Outcome]) -> (Vec<(&'static str, Row)>, Vec<Goal>) {
    let measured: Vec<&RowResult> = outcomes
        .iter()
        .filter_map(|o| match o {
            Outcome::Measured(r) if r.row.pacing == Pacing::Periodic && r.latency.count > 0 => Some(&**r),
            _ => None,
        })
        .collect();
    let lowest_p50 = |keep: &dyn Fn(&Row) -> bool| {
        measured.iter().copied().filter(|r| keep(&r.row)).min_by_key(|r| r.latency.p50_ns)
    };
    let best = lowest_p50(&|r| r.transport == Transport::Iceoryx2 && !r.waits.both_spin());
    let default = lowest_p50(&|r| {
        r.transport == Transport::Iceoryx2
            && r.waits.to_string() == DEFAULT_PAIR
            && r.placement == Placement::Split
    });
    let udp = lowest_p50(&|r| r.transport == Transport::Udp && r.waits.to_string() == "block/block");
    let floor = lowest_p50(&|r| r.transport == Transport::Shm);
    let ratio = |a: u64, b: u64| a as f64 / b.max(1) as f64;
    let missing = |what: String| Goal {
        text: format!("{what}: not evaluated (a row it needs was not measured)"),
        ratio: None,
        met: None,
    };
    let at = |r: &RowResult| format!("{} {}", r.row.waits, r.row.placement.name());
    // (goal, competitor, the percentile compared, the factor, whether ours must be that far below).
    type Metric = fn(&Percentiles) -> u64;
    let specs: [(&str, Option<&RowResult>, Metric, f64, bool); 3] = [
        ("p50 5x below udp block/block", udp, |l| l.p50_ns, 5.0, true),
        ("p99 3x below udp block/block", udp, |l| l.p99_ns, 3.0, true),
        ("p50 within 3x of the shm floor", floor, |l| l.p50_ns, 3.0, false),
    ];
    let mut out = Vec::new();
    let mut subjects = Vec::new();
    for (who, subject) in [("best", best), ("default", default)] {
        if let Some(i) = subject {
            subjects.push((who, i.row));
        }
        for &(what, against, metric, factor, below) in &specs {
            out.push(match (subject, against) {
                (Some(i), Some(c)) => {
                    let (ours, theirs) = (metric(&i.latency), metric(&c.latency));
                    let r = if below { ratio(theirs, ours) } else { ratio(ours, theirs) };
                    Goal {
                        text: format!(
                            "{who} ({}): {what} at its best ({}): {} vs {} us",
                            at(i),
                            c.row.placement.name(),
                            fmt_us(ours),
                            fmt_us(theirs)
                        ),
                        ratio: Some(r),
                        met: Some(if below { r >= factor } else { r <= factor }),
                    }
                }
                _ => missing(format!("{who} pair: {what}")),
            });
        }
    }
    (subjects, out)
}

fn render_goals((subjects, goals): &(Vec<(&'static str, Row)>, Vec<Goal>)) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "goals at 100hz: the best iceoryx2 pair the pipeline can run, and the default pair as the launcher \
         places it, each against every competitor in its best placement{}",
        if subjects.is_empty() {
            " (no iceoryx2 row the pipeline can run was measured at 100hz)"
        } else {
            ":"
        }
    );
    for g in goals {
        let verdict = match g.met {
            Some(true) => "met",
            Some(false) => "MISSED",
            None => "-",
        };
        match g.ratio {
            Some(r) => {
                let _ = writeln!(s, "  {:<96} {:>6.1}x  {verdict}", g.text, r);
            }
            None => {
                let _ = writeln!(s, "  {}", g.text);
            }
        }
    }
    s
}

/// The CSV file: a header (the field names of [`CsvRow`], described in the module docs) and one
/// line per measured row (failed rows are left out; the table names them).
pub fn csv(info: &RunInfo, outcomes: &[Outcome]) -> anyhow::Result<String> {
    let mut writer = csv::Writer::from_writer(Vec::new());
    for o in outcomes {
        if let Outcome::Measured(r) = o {
            writer.serialize(CsvRow::of(info, r))?;
        }
    }
    Ok(String::from_utf8(writer.into_inner()?)?)
}

/// One line of the CSV: times in microseconds with ns resolution, CPU in percent of a core.
#[derive(Debug, serde::Serialize)]
struct CsvRow<'a> {
    date_utc: &'a str,
    host: &'a str,
    cpu_model: &'a str,
    cpus: usize,
    placement: &'static str,
    pinned: String,
    load_threads: usize,
    transport: &'static str,
    pacing: &'static str,
    wait_driver: &'static str,
    wait_peer: &'static str,
    both_spin: u8,
    n: u64,
    warmup: u64,
    period_us: u64,
    spin_budget_us: u64,
    tick_spin_us: u64,
    min_us: String,
    mean_us: String,
    p50_us: String,
    p90_us: String,
    p99_us: String,
    p999_us: String,
    max_us: String,
    out_p50_us: String,
    out_p99_us: String,
    compute_p50_us: String,
    back_p50_us: String,
    back_p99_us: String,
    deadline_misses: u64,
    driver_cpu_pct: String,
    peer_cpu_pct: String,
    window_s: String,
}

impl<'a> CsvRow<'a> {
    fn of(info: &'a RunInfo, r: &RowResult) -> Self {
        let us = |ns: u64| format!("{:.3}", ns as f64 / 1000.0);
        let l = &r.latency;
        Self {
            date_utc: &info.date_utc,
            host: &info.host,
            cpu_model: &info.cpu_model,
            cpus: info.cpus,
            placement: r.row.placement.name(),
            pinned: match (r.row.placement, info.split_cpus) {
                (Placement::Split, Some((d, p))) => format!("driver={d} peer={p}"),
                (Placement::Same, Some((d, _))) => format!("driver={d} peer={d}"),
                _ => "no".into(),
            },
            load_threads: info.load_threads,
            transport: r.row.transport.name(),
            pacing: r.row.pacing.name(),
            wait_driver: r.row.waits.driver.name(),
            wait_peer: r.row.waits.peer.name(),
            both_spin: r.row.waits.both_spin() as u8,
            n: l.count,
            warmup: info.warmup,
            period_us: info.period_us,
            spin_budget_us: info.spin_budget_us,
            tick_spin_us: info.tick_spin_us,
            min_us: us(l.min_ns),
            mean_us: format!("{:.3}", l.mean_ns / 1000.0),
            p50_us: us(l.p50_ns),
            p90_us: us(l.p90_ns),
            p99_us: us(l.p99_ns),
            p999_us: us(l.p999_ns),
            max_us: us(l.max_ns),
            out_p50_us: us(r.out.p50_ns),
            out_p99_us: us(r.out.p99_ns),
            compute_p50_us: us(r.compute.p50_ns),
            back_p50_us: us(r.back.p50_ns),
            back_p99_us: us(r.back.p99_ns),
            deadline_misses: r.deadline_misses,
            driver_cpu_pct: format!("{:.2}", r.driver_cpu_pct()),
            peer_cpu_pct: format!("{:.2}", r.peer_cpu_pct()),
            window_s: format!("{:.3}", r.driver_window_ns as f64 / 1e9),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::{WaitMode, WaitPair};
    use rlilc_contract::wire::Command;

    fn row(transport: Transport, pacing: Pacing, driver: WaitMode, peer: WaitMode) -> Row {
        Row { transport, pacing, waits: WaitPair { driver, peer }, placement: Placement::Split }
    }

    fn placed(row: Row, placement: Placement) -> Row {
        Row { placement, ..row }
    }

    /// A row of 100 samples whose loop latency is `p50_ns` for 98 and `p99_ns` for two, so these
    /// are its p50 and p99 (to the histogram's 3 significant digits).
    fn measured(row: Row, p50_ns: u64, p99_ns: u64) -> Outcome {
        let mut hops = LoopLatency::default();
        for k in 0..100u64 {
            let total = if k >= 98 { p99_ns } else { p50_ns };
            let c = Command {
                state_published_ns: 1_000,
                received_ns: 1_000 + total / 2,
                published_ns: 1_000 + total / 2,
                ..Command::default()
            };
            hops.record(&c, 1_000 + total);
        }
        Outcome::Measured(Box::new(RowResult::new(
            row,
            &hops,
            0,
            (5_000_000, 100_000_000),
            (100_000_000, 100_000_000),
        )))
    }

    fn info() -> RunInfo {
        RunInfo {
            date_utc: "2026-08-21T10:00:00Z".into(),
            host: "vm".into(),
            cpu_model: "Xeon, 2 vCPU \"test\"".into(),
            cpus: 2,
            split_cpus: Some((1, 0)),
            load_threads: 0,
            period_us: 10_000,
            spin_budget_us: 300,
            tick_spin_us: 300,
            warmup: 100,
        }
    }

    #[test]
    fn microsecond_formatting() {
        let check = |ns, s: &str| assert_eq!(fmt_us(ns), s, "{ns} ns");
        check(0, "0.00");
        check(1_234, "1.23");
        check(9_999, "10.00");
        check(10_000, "10.0");
        check(194_050, "194.1");
        check(20_012_500, "20012");
    }

    #[test]
    fn a_row_reads_each_hop_and_both_cpu_shares() {
        let mut hops = LoopLatency::default();
        // Below 2048 ns the histogram is exact to the nanosecond.
        for (h, ns) in [
            (&mut hops.loop_latency, 2_000),
            (&mut hops.plant_to_controller, 1_000),
            (&mut hops.controller_compute, 50),
            (&mut hops.controller_to_plant, 950),
        ] {
            h.record(ns).unwrap();
        }
        let r = RowResult::new(
            row(Transport::Udp, Pacing::BackToBack, WaitMode::Block, WaitMode::Block),
            &hops,
            0,
            (1, 2),
            (1, 4),
        );
        assert_eq!(
            (r.latency.p50_ns, r.out.p50_ns, r.compute.p50_ns, r.back.p50_ns),
            (2_000, 1_000, 50, 950)
        );
        assert_eq!((r.driver_cpu_pct(), r.peer_cpu_pct()), (50.0, 25.0));
    }

    #[test]
    fn goals_compare_the_pipeline_with_each_competitor_at_its_best_placement() {
        let p = Pacing::Periodic;
        let udp = row(Transport::Udp, p, WaitMode::Block, WaitMode::Block);
        let default = row(Transport::Iceoryx2, p, WaitMode::Hybrid, WaitMode::Hybrid);
        let outcomes = vec![
            measured(row(Transport::Iceoryx2, p, WaitMode::Hybrid, WaitMode::Spin), 4_000, 20_000),
            measured(default, 7_900, 40_000),
            // The default pair is judged where the launcher puts it, even if it is faster elsewhere.
            measured(placed(default, Placement::Free), 7_000, 40_000),
            measured(row(Transport::Iceoryx2, p, WaitMode::Event, WaitMode::Event), 60_000, 200_000),
            // Both spinning is faster but not a pair the pipeline runs: not the "best".
            measured(row(Transport::Iceoryx2, p, WaitMode::Spin, WaitMode::Spin), 1_000, 2_000),
            // UDP pinned apart is slow; unpinned is its best, and that is what counts.
            measured(udp, 160_000, 500_000),
            measured(placed(udp, Placement::Free), 40_000, 50_000),
            measured(row(Transport::Udp, p, WaitMode::Poll, WaitMode::Poll), 5_000, 9_000),
            measured(row(Transport::Shm, p, WaitMode::Spin, WaitMode::Spin), 1_000, 1_500),
            // Back-to-back rows do not count.
            measured(row(Transport::Iceoryx2, Pacing::BackToBack, WaitMode::Hybrid, WaitMode::Spin), 10, 20),
        ];
        let (subjects, goals) = goals(&outcomes);
        let names: Vec<String> = subjects.iter().map(|(who, r)| format!("{who} {r}")).collect();
        assert_eq!(
            names,
            ["best iceoryx2 100hz hybrid/spin split", "default iceoryx2 100hz hybrid/hybrid split"]
        );
        let expected = [(10.0, true), (2.5, false), (4.0, false), (5.06, true), (1.25, false), (7.9, false)];
        assert_eq!(goals.len(), expected.len());
        for (goal, (ratio, met)) in goals.iter().zip(expected) {
            approx::assert_relative_eq!(goal.ratio.unwrap(), ratio, max_relative = 0.01);
            assert_eq!(goal.met, Some(met), "{}", goal.text);
        }
        assert!(goals[0].text.contains("at its best (free): 4.00 vs 40.0 us"), "{}", goals[0].text);
    }

    #[test]
    fn goals_without_their_rows_are_not_evaluated() {
        let outcomes = vec![measured(
            row(Transport::Uds, Pacing::Periodic, WaitMode::Block, WaitMode::Block),
            30_000,
            40_000,
        )];
        let (subjects, goals) = goals(&outcomes);
        assert!(subjects.is_empty());
        assert_eq!(goals.len(), 6);
        assert!(goals.iter().all(|g| g.met.is_none() && g.text.contains("not evaluated")));
    }

    #[test]
    fn csv_has_a_header_and_one_line_per_measured_row() {
        let ok = row(Transport::Iceoryx2, Pacing::Periodic, WaitMode::Hybrid, WaitMode::Spin);
        let outcomes = vec![measured(ok, 1_000, 2_000), Outcome::Failed(ok, "peer died".into())];
        let text = csv(&info(), &outcomes).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 2, "{text}");
        let header = lines[0];
        let columns = header.split(',').count();
        assert_eq!(columns, 33);
        // The quoted CPU model holds a comma: split on the unquoted ones.
        let line = lines[1];
        assert!(
            line.starts_with(
                "2026-08-21T10:00:00Z,vm,\"Xeon, 2 vCPU \"\"test\"\"\",2,split,driver=1 peer=0,0,"
            ),
            "{line}"
        );
        let rest = line.rsplit_once("\",").unwrap().1;
        let fields: Vec<&str> = rest.split(',').collect();
        assert_eq!(fields.len(), columns - 3);
        let field = |name: &str| {
            let i = header.split(',').position(|c| c == name).unwrap();
            fields[i - 3]
        };
        assert_eq!(
            [field("transport"), field("pacing"), field("wait_driver"), field("wait_peer"), field("n")],
            ["iceoryx2", "100hz", "hybrid", "spin", "100"]
        );
        assert_eq!((field("p50_us"), field("p99_us"), field("max_us")), ("1.000", "2.000", "2.000"));
        assert_eq!(
            (field("driver_cpu_pct"), field("peer_cpu_pct"), field("window_s")),
            ("5.00", "100.00", "0.100")
        );
    }

    #[test]
    fn table_shows_every_row_and_failures() {
        let p = Pacing::Periodic;
        let ok = row(Transport::Shm, p, WaitMode::Spin, WaitMode::Spin);
        let bad = row(Transport::Udp, Pacing::BackToBack, WaitMode::Poll, WaitMode::Poll);
        let text = render(&info(), &[measured(ok, 1_000, 2_000), Outcome::Failed(bad, "peer died".into())]);
        assert!(text.contains("shm floor      100hz  spin/spin *    split"), "{text}");
        assert!(text.contains("udp loopback   b2b    poll/poll *    split FAILED: peer died"), "{text}");
        assert!(text.contains("split = driver on CPU 1, peer on CPU 0"), "{text}");
        assert!(text.contains("p50 within 3x of the shm floor: not evaluated"), "{text}");
    }
}
