//! Time the hypervisor took from this machine's CPUs: "steal", the time a virtual CPU wanted to
//! run while the host ran something else (`/proc/stat`, 8th field of each `cpuN` line).
//!
//! It is the part of a realtime loop's tail that no setting inside a guest reaches: a process
//! at SCHED_FIFO on a stolen vCPU waits like any other. The launcher reports it beside the loop's
//! latency, and `rlilc bench soak` samples it to tell which of the tail's samples coincide with
//! it. On bare metal it stays 0.
//!
//! The kernel keeps steal in nanoseconds but `/proc/stat` shows it in clock ticks
//! (`sysconf(_SC_CLK_TCK)`, 100 per second on Linux), so one reading resolves 10 ms: a stall of
//! 2 ms moves the counter with a chance of about one in five.

use std::time::Instant;

/// Cumulative steal of every CPU at one moment.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StealSample {
    /// `(cpu number, steal since boot [ns])`, in the order of `/proc/stat` (ascending).
    pub per_cpu_ns: Vec<(usize, u64)>,
}

/// Steal of one CPU over an interval (as a summary's `host_steal` holds it).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CpuSteal {
    /// CPU number.
    pub cpu: usize,
    /// Time taken by the host [ms] (a multiple of the clock tick, 10 ms).
    pub stolen_ms: f64,
    /// The same as a share of the interval's wall time [%].
    pub share_pct: f64,
}

/// Nanoseconds per clock tick of `/proc/stat`: the counters' step.
pub fn ns_per_tick() -> u64 {
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if hz > 0 { 1_000_000_000 / hz as u64 } else { 10_000_000 }
}

/// The steal counters of `/proc/stat`'s text, in ticks converted with `ns_per_tick`. `None` when
/// no `cpuN` line has a steal field (kernels before 2.6.11, or not Linux).
pub fn parse_proc_stat(text: &str, ns_per_tick: u64) -> Option<StealSample> {
    let per_cpu_ns: Vec<(usize, u64)> = text
        .lines()
        .filter_map(|line| {
            let mut fields = line.split_ascii_whitespace();
            let cpu = fields.next()?.strip_prefix("cpu")?.parse::<usize>().ok()?;
            let steal = fields.nth(7)?.parse::<u64>().ok()?;
            Some((cpu, steal.saturating_mul(ns_per_tick)))
        })
        .collect();
    (!per_cpu_ns.is_empty()).then_some(StealSample { per_cpu_ns })
}

/// This machine's steal counters now (`None` where `/proc/stat` has none).
pub fn read() -> Option<StealSample> {
    parse_proc_stat(&std::fs::read_to_string("/proc/stat").ok()?, ns_per_tick())
}

/// Steal from a start reading to now, for a summary.
#[derive(Debug, Clone)]
pub struct StealMeter {
    start: Option<StealSample>,
    started: Instant,
}

impl StealMeter {
    /// Reads the counters now.
    pub fn start() -> Self {
        Self { start: read(), started: Instant::now() }
    }

    /// Each CPU's steal since [`StealMeter::start`] (`None` where the counters cannot be read).
    pub fn so_far(&self) -> Option<Vec<CpuSteal>> {
        let wall_ns = self.started.elapsed().as_nanos() as f64;
        Some(between(self.start.as_ref()?, &read()?, wall_ns))
    }
}

/// Each CPU's steal between two readings `wall_ns` apart (CPUs in both readings only).
pub fn between(start: &StealSample, end: &StealSample, wall_ns: f64) -> Vec<CpuSteal> {
    end.per_cpu_ns
        .iter()
        .filter_map(|&(cpu, ns)| {
            let (_, before) = start.per_cpu_ns.iter().find(|(c, _)| *c == cpu)?;
            let stolen = ns.saturating_sub(*before) as f64;
            let share_pct = if wall_ns > 0.0 { 100.0 * stolen / wall_ns } else { 0.0 };
            Some(CpuSteal { cpu, stolen_ms: stolen / 1e6, share_pct })
        })
        .collect()
}

/// `cpu0 140 ms (0.7 %), cpu1 430 ms (2.1 %)`.
pub fn describe(steal: &[CpuSteal]) -> String {
    let parts: Vec<String> =
        steal.iter().map(|s| format!("cpu{} {:.0} ms ({:.1} %)", s.cpu, s.stolen_ms, s.share_pct)).collect();
    parts.join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    const PROC_STAT: &str = "cpu  2016214 55083 226013 1345934 7172 0 8105 59176 0 0\n\
        cpu0 1031847 20648 112788 655426 4469 0 2606 29657 0 0\n\
        cpu1 984367 34434 113225 690507 2703 0 5499 29519 0 0\n\
        intr 123 4 5\n\
        ctxt 99\n";

    #[test]
    fn steal_is_the_eighth_field_of_each_cpu_line_and_the_total_line_is_skipped() {
        let s = parse_proc_stat(PROC_STAT, 10_000_000).unwrap();
        assert_eq!(s.per_cpu_ns, [(0, 296_570_000_000), (1, 295_190_000_000)]);
    }

    #[test]
    fn text_without_a_steal_field_reads_as_none() {
        assert_eq!(parse_proc_stat("cpu0 1 2 3 4\nintr 5\n", 10_000_000), None);
        assert_eq!(parse_proc_stat("", 10_000_000), None);
    }

    #[test]
    fn steal_between_readings_is_per_cpu_with_its_share_of_the_wall_time() {
        let a = StealSample { per_cpu_ns: vec![(0, 1_000_000_000), (1, 5_000_000_000)] };
        let b = StealSample { per_cpu_ns: vec![(0, 1_140_000_000), (1, 5_430_000_000), (2, 7)] };
        let d = between(&a, &b, 20e9);
        assert_eq!(d.len(), 2, "cpu2 was not in the first reading");
        assert_eq!((d[0].cpu, d[0].stolen_ms), (0, 140.0));
        assert!((d[1].share_pct - 2.15).abs() < 1e-12, "{d:?}");
        assert_eq!(describe(&d), "cpu0 140 ms (0.7 %), cpu1 430 ms (2.1 %)");
    }

    #[test]
    fn this_machine_has_counters_and_they_do_not_go_back() {
        // Linux has had the field since 2.6.11; the test suite runs on Linux only.
        let a = read().expect("/proc/stat has steal counters");
        let b = read().unwrap();
        for ((c0, s0), (c1, s1)) in a.per_cpu_ns.iter().zip(&b.per_cpu_ns) {
            assert!(c0 == c1 && s1 >= s0);
        }
    }
}
