//! The end-of-run summary: what the launcher prints and writes with `--summary-json`.

use rlilc_contract::config::{IlcMode, PAPER_LEARNING_GAINS};
use rlilc_contract::metrics::{self, Convergence};
use rlilc_contract::steal::{self, CpuSteal};
use rlilc_contract::wire::{IterationReport, LatencyPercentiles, LoopStats};
use serde::Serialize;
use std::fmt::Write as _;

/// One iteration's metrics, as in the JSON summary (whose keys carry their unit: `_m_s`, `_m`,
/// `_s`).
#[derive(Debug, Clone, Serialize)]
pub struct IterationRow {
    /// Iteration index.
    pub iteration: u32,
    /// Total absolute error [m s].
    #[serde(rename = "total_error_m_s")]
    pub total_error: f64,
    /// Total error over the first iteration's.
    pub reduction: f64,
    /// Per-axis total error [m s].
    #[serde(rename = "axis_error_m_s")]
    pub axis_error: [f64; 3],
    /// RMS error [m].
    #[serde(rename = "rms_m")]
    pub rms: f64,
    /// Largest error [m].
    #[serde(rename = "max_error_m")]
    pub max_error: f64,
    /// Settling time [s].
    #[serde(rename = "settling_time_s")]
    pub settling_time: f64,
    /// Least-squares feedback lag [s].
    #[serde(rename = "lag_s")]
    pub lag: f64,
    /// Cross-correlation lag [s].
    #[serde(rename = "lag_xcorr_s")]
    pub lag_xcorr: f64,
    /// Total variation per second of U1..U4 [N/s, N/s, N/s, N m/s].
    #[serde(rename = "chattering_per_s")]
    pub chattering: [f64; 4],
    /// ILC gains in force.
    pub kp: f64,
    /// ILC gains in force.
    pub kd: f64,
    /// Divergence guard tripped.
    pub diverged: bool,
    /// Samples received.
    pub samples: u32,
    /// Wall time the iteration took in the controller process [s].
    pub wall_s: f64,
}

/// Child resource use.
#[derive(Debug, Clone, Serialize)]
pub struct ProcessUse {
    /// Role.
    pub role: String,
    /// CPU seconds (user + system).
    pub cpu_s: f64,
    /// Wall seconds.
    pub wall_s: f64,
    /// How it ended.
    pub exit: String,
}

/// How a run ended, as the summary says it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// Every iteration flown, every process ended cleanly.
    Completed,
    /// A process failed (named in `status_reason`); the iterations shown are those flown.
    Failed,
    /// Stopped by a signal.
    Interrupted,
}

/// The whole summary.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// How the run ended.
    pub status: Status,
    /// Why it did not complete (the process and its exit, or the signal).
    pub status_reason: Option<String>,
    /// The vehicle id (its services are `rlilc/v1/<vehicle>/...`).
    pub vehicle: String,
    /// Iterations the run was to fly.
    pub planned_iterations: u32,
    /// "lockstep" or "realtime".
    pub clock: String,
    /// "pid", "ilc" or "smc".
    pub method: String,
    /// Scenario seed.
    pub seed: u64,
    /// Thrust bias in N (every reduction depends on it).
    pub u1_bias_n: f64,
    /// Per-iteration metrics of the iterations learned from.
    pub iterations: Vec<IterationRow>,
    /// Iterations not learned from (failsafe, stale commands, a vehicle's fault, a stranger's
    /// traffic): each flown again. Not in `iterations`.
    pub not_learned: Vec<NotLearned>,
    /// Convergence over the iterations.
    pub convergence: Convergence,
    /// State published -> command received at the plant [ns].
    pub latency_ns: LatencyPercentiles,
    /// The loop split into hops [ns].
    pub hops_ns: Hops,
    /// Realtime: periods whose command missed the next tick.
    pub deadline_misses: Option<u64>,
    /// Realtime: ticks the plant itself slept through (descheduled or stopped).
    pub missed_ticks: Option<u64>,
    /// Realtime: |actual - scheduled| tick time [ns].
    pub period_jitter_ns: Option<LatencyPercentiles>,
    /// Times the plant flew its failsafe.
    pub failsafe_entries: u64,
    /// Commands the plant rejected (NaN/inf, out of reach, impossible stamps).
    pub rejected_commands: u64,
    /// Commands from a publisher other than the commander, ignored.
    pub foreign_commands: u64,
    /// Reset requests the plant refused (without the launch's commander key, or from another
    /// client than the bound one).
    pub refused_resets: u32,
    /// Rotor clip events.
    pub saturations: u64,
    /// Launch to end [s].
    pub wall_time_s: f64,
    /// Realtime: the time the hypervisor took from each CPU during the launch (steal; `None`
    /// in lockstep or where the kernel has no counters). A stolen vCPU delays even SCHED_FIFO.
    pub host_steal: Option<Vec<CpuSteal>>,
    /// Children.
    pub processes: Vec<ProcessUse>,
    /// For ILC runs: the same iterations (same seed and noise) flown in the twin by feedback
    /// alone and by the paper's start gains, for comparison.
    pub baselines: Option<Baselines>,
    /// What the learner chose, when it ran.
    pub learned: Option<rlilc_contract::gains_file::LearnedGains>,
    /// The run's MCAP recording, when the recorder ran.
    pub recording: Option<String>,
    /// The recorder died during the run: the recording ends where it did.
    pub recording_incomplete: bool,
}

/// An iteration flown but not learned from.
#[derive(Debug, Clone, Serialize)]
pub struct NotLearned {
    /// Its index (flown again under the same index).
    pub iteration: u32,
    /// Its total error [m s] (of a flawed flight: not comparable).
    pub total_error: f64,
    /// Why, e.g. "failsafe, stale".
    pub flaws: String,
}

/// Per-iteration total errors of reference runs in the twin [m s].
#[derive(Debug, Clone, Serialize)]
pub struct Baselines {
    /// Feedback only (PID).
    #[serde(rename = "feedback_only_m_s")]
    pub feedback_only: Vec<f64>,
    /// Feedback only, the PID a practitioner flies: integral action, the weight as thrust bias
    /// ([`rlilc_contract::config::Pid::with_integral_action`]).
    #[serde(rename = "pid_integral_m_s")]
    pub pid_integral: Vec<f64>,
    /// ILC with the scenario's own, fixed (K_P, K_D): what the learned gains replaced.
    #[serde(rename = "default_gains_m_s")]
    pub default_gains: Vec<f64>,
    /// The scenario's K_P.
    pub default_kp: f64,
    /// The scenario's K_D.
    pub default_kd: f64,
    /// ILC with the paper's (K_P, K_D) ([`PAPER_LEARNING_GAINS`], on the normalized PD law when
    /// the scenario's law is the norm-optimal one, whose parameters mean something else).
    #[serde(rename = "paper_gains_m_s")]
    pub paper_gains: Vec<f64>,
    /// The paper's K_P.
    pub paper_kp: f64,
    /// The paper's K_D.
    pub paper_kd: f64,
}

impl Baselines {
    /// Flies the reference runs for the iterations of `reports`.
    pub fn compute(scenario: &rlilc_contract::config::Scenario, reports: &[IterationReport]) -> Option<Self> {
        use rlilc_contract::{metrics::MetricDetail, wire::Method};
        let first = reports.first()?.iteration;
        if scenario.run.method != Method::Ilc {
            return None;
        }
        let fly = |s: &rlilc_contract::config::Scenario| -> Vec<f64> {
            rlilc_twin::Twin::new(s, MetricDetail::Basic)
                .starting_at(first)
                .fly(reports.len() as u32)
                .iter()
                .map(|r| r.total_error_m_s)
                .collect()
        };
        let mut pid = scenario.clone();
        pid.run.method = Method::Pid;
        let mut pid_integral = pid.clone();
        pid_integral.pid = pid.pid.with_integral_action();
        let mut paper = scenario.clone();
        (paper.ilc.kp, paper.ilc.kd) = PAPER_LEARNING_GAINS;
        if paper.ilc.mode == IlcMode::NormOptimal {
            paper.ilc.mode = IlcMode::Normalized;
            paper.ilc.averaging_after = None;
        }
        Some(Self {
            feedback_only: fly(&pid),
            pid_integral: fly(&pid_integral),
            default_gains: fly(scenario),
            default_kp: scenario.ilc.kp,
            default_kd: scenario.ilc.kd,
            paper_gains: fly(&paper),
            paper_kp: paper.ilc.kp,
            paper_kd: paper.ilc.kd,
        })
    }
}

/// The loop split into hops.
#[derive(Debug, Clone, Serialize)]
pub struct Hops {
    /// Plant -> controller.
    pub plant_to_controller: LatencyPercentiles,
    /// Inside the controller.
    pub controller_compute: LatencyPercentiles,
    /// Controller -> plant.
    pub controller_to_plant: LatencyPercentiles,
}

impl Summary {
    /// Builds the summary from what the launcher observed.
    pub fn new(
        clock: &str,
        method: &str,
        seed: u64,
        u1_bias_n: f64,
        reports: &[IterationReport],
        stats: Option<&LoopStats>,
        wall_time_s: f64,
        processes: Vec<ProcessUse>,
    ) -> Self {
        let not_learned = reports
            .iter()
            .filter(|r| r.not_learned != 0)
            .map(|r| NotLearned {
                iteration: r.iteration,
                total_error: r.total_error_m_s,
                flaws: rlilc_contract::wire::describe_flaws(r.not_learned),
            })
            .collect();
        let reports: Vec<IterationReport> = reports.iter().filter(|r| r.not_learned == 0).copied().collect();
        let e0 = reports.first().map(|r| r.total_error_m_s).unwrap_or(0.0);
        let iterations: Vec<IterationRow> = reports
            .iter()
            .map(|r| IterationRow {
                iteration: r.iteration,
                total_error: r.total_error_m_s,
                reduction: if e0 > 0.0 { r.total_error_m_s / e0 } else { 1.0 },
                axis_error: r.axis_error_m_s,
                rms: r.rms_m,
                max_error: r.max_error_m,
                settling_time: r.settling_time_s,
                lag: r.lag_ls_s,
                lag_xcorr: r.lag_xcorr_s,
                chattering: r.chattering,
                kp: r.kp,
                kd: r.kd,
                diverged: r.diverged != 0,
                samples: r.samples,
                wall_s: r.wall_ns as f64 * 1e-9,
            })
            .collect();
        let errors: Vec<f64> = reports.iter().map(|r| r.total_error_m_s).collect();
        let s = stats.copied().unwrap_or_default();
        let realtime = clock == "realtime";
        Self {
            status: Status::Completed,
            status_reason: None,
            vehicle: rlilc_contract::services::DEFAULT_VEHICLE.to_string(),
            planned_iterations: reports.len() as u32,
            clock: clock.to_string(),
            method: method.to_string(),
            seed,
            u1_bias_n,
            convergence: metrics::convergence(&errors),
            iterations,
            not_learned,
            latency_ns: s.loop_latency,
            hops_ns: Hops {
                plant_to_controller: s.plant_to_controller,
                controller_compute: s.controller_compute,
                controller_to_plant: s.controller_to_plant,
            },
            deadline_misses: realtime.then_some(s.deadline_misses),
            missed_ticks: realtime.then_some(s.missed_ticks),
            period_jitter_ns: realtime.then_some(s.period_jitter),
            failsafe_entries: s.failsafe_entries,
            rejected_commands: s.rejected_commands,
            foreign_commands: s.foreign_commands,
            refused_resets: s.refused_resets,
            saturations: s.saturation_count,
            wall_time_s,
            host_steal: None,
            processes,
            baselines: None,
            learned: None,
            recording: None,
            recording_incomplete: false,
        }
    }

    /// The first number of the summary that is NaN or infinite, named with where it came from
    /// (`None` when every one is finite): a summary never shows one silently.
    pub fn non_finite(&self) -> Option<String> {
        let bad = |x: f64| !x.is_finite();
        for r in &self.iterations {
            let fields = [
                ("total error", r.total_error),
                ("E_k/E_0", r.reduction),
                ("x error", r.axis_error[0]),
                ("y error", r.axis_error[1]),
                ("z error", r.axis_error[2]),
                ("rms error", r.rms),
                ("max error", r.max_error),
                ("settling time", r.settling_time),
                ("least-squares lag", r.lag),
                ("cross-correlation lag", r.lag_xcorr),
                ("U1 chattering", r.chattering[0]),
                ("U2 chattering", r.chattering[1]),
                ("U3 chattering", r.chattering[2]),
                ("U4 chattering", r.chattering[3]),
                ("K_P", r.kp),
                ("K_D", r.kd),
            ];
            if let Some((name, x)) = fields.into_iter().find(|&(_, x)| bad(x)) {
                return Some(format!(
                    "iteration {}: {name} is {x} (the controller's iteration report)",
                    r.iteration
                ));
            }
        }
        let c = &self.convergence;
        for (name, x) in
            [("final reduction", c.final_reduction), ("regrowth", c.regrowth), ("floor", c.floor)]
        {
            if bad(x) {
                return Some(format!("convergence {name} is {x} (from the iteration reports)"));
            }
        }
        if bad(self.u1_bias_n) {
            return Some(format!("thrust bias is {} (the scenario)", self.u1_bias_n));
        }
        if let Some(b) = &self.baselines {
            for (name, errors) in [
                ("feedback only", &b.feedback_only),
                ("PID with integral action", &b.pid_integral),
                ("default gains", &b.default_gains),
                ("paper gains", &b.paper_gains),
            ] {
                if let Some((k, x)) = errors.iter().enumerate().find(|&(_, &x)| bad(x)) {
                    return Some(format!("twin baseline {name}, iteration {k}: total error is {x}"));
                }
            }
        }
        if let Some(l) = &self.learned {
            let mut fields = vec![("K_P", l.kp), ("K_D", l.kd), ("reward", l.reward)];
            if let Some(g) = &l.grid_optimum {
                fields.extend([
                    ("grid-optimum K_P", g.kp),
                    ("grid-optimum K_D", g.kd),
                    ("grid-optimum reward", g.reward),
                ]);
            }
            if let Some((name, x)) = fields.into_iter().find(|&(_, x)| bad(x)) {
                return Some(format!("learned {name} is {x} (the learner's learned-gains file)"));
            }
        }
        None
    }

    /// The human-readable table.
    pub fn render(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(
            out,
            "\nrlilc: {} over {} clock, seed {}, thrust bias {:.3} N, {} iterations",
            self.method,
            self.clock,
            self.seed,
            self.u1_bias_n,
            self.iterations.len()
        );
        if self.status != Status::Completed {
            let _ = writeln!(
                out,
                "  {}: {}; {} of {} iterations flown",
                if self.status == Status::Failed { "FAILED" } else { "INTERRUPTED" },
                self.status_reason.as_deref().unwrap_or("see the log above"),
                self.iterations.len(),
                self.planned_iterations
            );
        }
        if !self.not_learned.is_empty() {
            let each: Vec<String> =
                self.not_learned.iter().map(|n| format!("{} ({})", n.iteration, n.flaws)).collect();
            let _ = writeln!(
                out,
                "  {} iterations flown again, not learned from: {}",
                self.not_learned.len(),
                each.join(", ")
            );
        }
        if let Some(l) = &self.learned {
            let reached =
                l.reached_best_after.map_or(String::new(), |n| format!(", within 5 % of the best after {n}"));
            let _ = write!(
                out,
                "  learned gains ({:.2}, {:.2}), reward {:.3}, {} evaluations ({} iterations flown{reached})",
                l.kp, l.kd, l.reward, l.evaluations, l.flights
            );
            match &l.grid_optimum {
                Some(g) => {
                    let _ = writeln!(
                        out,
                        "; grid-search optimum ({:.2}, {:.2}) scores {:.3} over {} points",
                        g.kp, g.kd, g.reward, g.points
                    );
                }
                None => out.push('\n'),
            }
        }
        let _ = write!(out, "  iter  total error [m s]  E_k/E_0    rms [m]   max [m]  settle [s]   lag [ms]");
        if let Some(b) = &self.baselines {
            let default = format!("default ({:.2}, {:.2})", b.default_kp, b.default_kd);
            let paper = format!("paper ({:.1}, {:.1})", b.paper_kp, b.paper_kd);
            let _ = write!(out, "  | twin: PID only   PID+I {default:>20} {paper:>17}");
        }
        out.push('\n');
        for (k, r) in self.iterations.iter().enumerate() {
            let _ = write!(
                out,
                "  {:>4}  {:>17.4}  {:>7.4}  {:>9.4}  {:>8.4}  {:>10.2}  {:>9.2}",
                r.iteration,
                r.total_error,
                r.reduction,
                r.rms,
                r.max_error,
                r.settling_time,
                r.lag * 1e3,
            );
            if let Some(b) = &self.baselines {
                let _ = write!(
                    out,
                    "  | {:>13.4} {:>7.4} {:>20.4} {:>17.4}",
                    b.feedback_only[k], b.pid_integral[k], b.default_gains[k], b.paper_gains[k]
                );
            }
            let _ = writeln!(out, "{}", if r.diverged { "  diverged: feedback only" } else { "" });
        }
        let l = &self.latency_ns;
        let us = |ns: u64| ns as f64 / 1e3;
        let _ = writeln!(
            out,
            "  loop latency (state published -> command at plant), {} samples: {}",
            l.count,
            l.summary_us()
        );
        let h = &self.hops_ns;
        let _ = writeln!(
            out,
            "    hops p50/p99: plant->controller {:.1}/{:.1} us, controller compute {:.1}/{:.1} us, controller->plant {:.1}/{:.1} us",
            us(h.plant_to_controller.p50),
            us(h.plant_to_controller.p99),
            us(h.controller_compute.p50),
            us(h.controller_compute.p99),
            us(h.controller_to_plant.p50),
            us(h.controller_to_plant.p99)
        );
        if let (Some(misses), Some(j)) = (self.deadline_misses, &self.period_jitter_ns) {
            let _ = writeln!(
                out,
                "  realtime: {misses} deadline misses, {} ticks missed by the plant; period jitter p50 {:.1} us  p99 {:.1} us  max {:.1} us",
                self.missed_ticks.unwrap_or(0),
                us(j.p50),
                us(j.p99),
                us(j.max)
            );
        }
        if self.failsafe_entries + self.rejected_commands + self.foreign_commands > 0
            || self.refused_resets > 0
        {
            let _ = writeln!(
                out,
                "  plant: {} failsafe entries, {} rejected commands, {} foreign commands ignored{}",
                self.failsafe_entries,
                self.rejected_commands,
                self.foreign_commands,
                match self.refused_resets {
                    0 => String::new(),
                    n => format!(", {n} reset requests refused"),
                }
            );
        }
        if let Some(steal) = &self.host_steal {
            let _ = writeln!(out, "{}", host_steal_line(steal));
        }
        let cpu: Vec<String> = self
            .processes
            .iter()
            .map(|p| format!("{} {:.2} s CPU / {:.2} s", p.role, p.cpu_s, p.wall_s))
            .collect();
        let _ = writeln!(out, "  wall time {:.2} s; {}", self.wall_time_s, cpu.join(", "));
        if let Some(path) = &self.recording {
            if self.recording_incomplete {
                let _ = writeln!(
                    out,
                    "  recording: {path} INCOMPLETE: the recorder died during the run; what it wrote reads back (rlilc report {path})"
                );
            } else {
                let _ = writeln!(out, "  recording: {path} (rlilc report {path})");
            }
        }
        out
    }
}

/// The summary's line on the time the host took (said when it is 0 too: the host took nothing).
fn host_steal_line(steal: &[CpuSteal]) -> String {
    format!(
        "  host steal (time the hypervisor ran something else while a vCPU wanted to run): {}",
        steal::describe(steal)
    )
}

/// What a launch ends with: one vehicle's [`Summary`], or a fleet's, one per vehicle.
#[derive(Debug, Clone, Serialize)]
pub struct Summaries {
    /// How the run ended (every vehicle's summary says the same).
    pub status: Status,
    /// Why it did not complete.
    pub status_reason: Option<String>,
    /// Launch to end [s].
    pub wall_time_s: f64,
    /// Every child of the launch, named "plant of <vehicle>" and so on in a fleet.
    pub processes: Vec<ProcessUse>,
    /// The recording, which holds every vehicle (`/<vehicle>/state`, ... in a fleet).
    pub recording: Option<String>,
    /// One per vehicle, in fleet order.
    pub vehicles: Vec<Summary>,
}

impl Summaries {
    /// The first number that is not finite, in any vehicle's summary.
    pub fn non_finite(&self) -> Option<String> {
        let alone = self.vehicles.len() == 1;
        self.vehicles.iter().find_map(|v| {
            let what = v.non_finite()?;
            Some(if alone { what } else { format!("vehicle {}: {what}", v.vehicle) })
        })
    }

    /// The JSON of `--summary-json`: one vehicle's summary as it always was, or the fleet's
    /// (every field of this struct, each vehicle's summary under `vehicles`).
    pub fn to_json(&self) -> serde_json::Value {
        let json = match self.vehicles.as_slice() {
            [alone] => serde_json::to_value(alone),
            _ => serde_json::to_value(self),
        };
        json.expect("a summary serializes")
    }

    /// The human-readable summary: one vehicle's in full; a fleet's as a row per vehicle.
    pub fn render(&self) -> String {
        if let [alone] = self.vehicles.as_slice() {
            return alone.render();
        }
        let mut out = String::new();
        let Some(first) = self.vehicles.first() else { return out };
        let _ = writeln!(
            out,
            "\nrlilc: a fleet of {} vehicles, {} over {} clock",
            self.vehicles.len(),
            first.method,
            first.clock
        );
        if self.status != Status::Completed {
            let _ = writeln!(
                out,
                "  {}: {}",
                if self.status == Status::Failed { "FAILED" } else { "INTERRUPTED" },
                self.status_reason.as_deref().unwrap_or("see the log above")
            );
        }
        if let Some(l) = &first.learned {
            let _ = writeln!(
                out,
                "  learned gains ({:.2}, {:.2}), reward {:.3} (trained on {}'s scenario), deployed to every vehicle",
                l.kp, l.kd, l.reward, first.vehicle
            );
        }
        let width = self.vehicles.iter().map(|v| v.vehicle.len()).max().unwrap_or(0).max(7);
        let _ = writeln!(
            out,
            "  {:<width$}  {:>20}  {:>6}  {:>5}  {:>11}  {:>10}  {:>8}  {:>11}  {:>7}  {:>8}",
            "vehicle",
            "seed",
            "bias N",
            "iters",
            "E_0 [m s]",
            "E_last",
            "E_last/E_0",
            "loop p99",
            "misses",
            "failsafe"
        );
        for v in &self.vehicles {
            let (e0, last) = match (v.iterations.first(), v.iterations.last()) {
                (Some(a), Some(b)) => (format!("{:.4}", a.total_error), format!("{:.4}", b.total_error)),
                _ => ("-".into(), "-".into()),
            };
            let reduction = v.iterations.last().map(|r| format!("{:.4}", r.reduction)).unwrap_or("-".into());
            let misses = v.deadline_misses.map(|m| m.to_string()).unwrap_or("-".into());
            let _ = writeln!(
                out,
                "  {:<width$}  {:>20}  {:>6.3}  {:>2}/{:<2}  {:>11}  {:>10}  {:>10}  {:>8.1} us  {:>7}  {:>8}",
                v.vehicle,
                v.seed,
                v.u1_bias_n,
                v.iterations.len(),
                v.planned_iterations,
                e0,
                last,
                reduction,
                v.latency_ns.p99 as f64 / 1e3,
                misses,
                v.failsafe_entries
            );
        }
        if let Some(steal) = &first.host_steal {
            let _ = writeln!(out, "{}", host_steal_line(steal));
        }
        let cpu: Vec<String> =
            self.processes.iter().map(|p| format!("{} {:.2} s CPU", p.role, p.cpu_s)).collect();
        let _ = writeln!(out, "  wall time {:.2} s; {}", self.wall_time_s, cpu.join(", "));
        if let Some(path) = &self.recording {
            let incomplete = if first.recording_incomplete {
                " INCOMPLETE: the recorder died during the run;"
            } else {
                ""
            };
            let _ = writeln!(
                out,
                "  recording: {path}{incomplete} every vehicle's channels (rlilc report {path} --vehicle {})",
                first.vehicle
            );
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn summary(reports: &[IterationReport]) -> Summary {
        Summary::new("lockstep", "ilc", 1, 10.0, reports, None, 1.0, Vec::new())
    }

    #[test]
    fn a_non_finite_number_is_named_with_where_it_came_from() {
        let good = IterationReport { total_error_m_s: 2.0, rms_m: 0.1, ..IterationReport::default() };
        assert_eq!(summary(&[good, good]).non_finite(), None);
        for (bad, names) in [
            (IterationReport { total_error_m_s: f64::NAN, ..good }, "iteration 1: total error is NaN"),
            (IterationReport { max_error_m: f64::INFINITY, ..good }, "iteration 1: max error is inf"),
            (IterationReport { chattering: [0.0, f64::NAN, 0.0, 0.0], ..good }, "U2 chattering is NaN"),
        ] {
            let bad = IterationReport { iteration: 1, ..bad };
            let found = summary(&[good, bad]).non_finite().expect("found");
            assert!(found.contains(names) && found.contains("iteration report"), "{found}");
        }
        let mut s = summary(&[good]);
        s.baselines = Some(Baselines {
            feedback_only: vec![f64::NAN],
            pid_integral: vec![1.0],
            default_gains: vec![1.0],
            default_kp: 1.0,
            default_kd: 0.0,
            paper_gains: vec![1.0],
            paper_kp: 0.6,
            paper_kd: 0.9,
        });
        assert!(s.non_finite().unwrap().contains("twin baseline feedback only, iteration 0"));
        s.baselines = None;
        s.learned = Some(rlilc_contract::gains_file::LearnedGains {
            kp: 1.0,
            kd: 0.0,
            mode: rlilc_contract::config::IlcMode::Normalized,
            reward: f64::NAN,
            source: "test".into(),
            seed: 1,
            evaluations: 1,
            actions: 1,
            flights: 5,
            reached_best_after: Some(1),
            grid_optimum: None,
        });
        assert!(s.non_finite().unwrap().contains("learned reward is NaN"));
    }

    #[test]
    fn an_unfinished_run_says_so_first_and_a_lost_recorder_at_its_file() {
        let good = IterationReport { total_error_m_s: 2.0, ..IterationReport::default() };
        let mut s = summary(&[good, good]);
        assert!(!s.render().contains("FAILED") && !s.render().contains("INTERRUPTED"));
        s.status = Status::Failed;
        s.status_reason = Some("the controller (pid 7) killed by SIGKILL".into());
        s.planned_iterations = 10;
        s.recording = Some("runs/x/run.mcap".into());
        s.recording_incomplete = true;
        let text = s.render();
        let second = text.lines().nth(2).unwrap();
        assert_eq!(second, "  FAILED: the controller (pid 7) killed by SIGKILL; 2 of 10 iterations flown");
        assert!(text.contains("runs/x/run.mcap INCOMPLETE"), "{text}");
        s.status = Status::Interrupted;
        s.status_reason = Some("stopped by SIGINT".into());
        assert!(s.render().contains("INTERRUPTED: stopped by SIGINT; 2 of 10"));
        let json = serde_json::to_value(&s).unwrap();
        assert_eq!(json["status"], "interrupted");
    }
}
