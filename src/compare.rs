//! `rlilc compare`: the paper's Table 4 with measured numbers.
//!
//! Every row flies the same scenario with another control law, over the same seeds (common
//! random numbers: seed s gives every method the same noise), in the in-process twin (the same
//! code as the processes; `--live` flies them through the processes as well and checks that the
//! per-iteration errors agree exactly). Columns are defined in `docs/RESULTS.md`.

use anyhow::{Context, Result, bail};
use rlilc_contract::cli::ScenarioArgs;
use rlilc_contract::config::{IlcMode, MAX_ITERATIONS, PAPER_LEARNING_GAINS, Scenario, Switching};
use rlilc_contract::gains_file::{GainBounds, LearnedGains};
use rlilc_contract::log::escape_controls;
use rlilc_contract::metrics::{self, MetricDetail};
use rlilc_contract::wire::{IterationReport, Method};
use rlilc_twin::Certificate;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Options of `rlilc compare`.
#[derive(Debug, Clone, clap::Args)]
pub struct CompareArgs {
    #[command(flatten)]
    pub common: ScenarioArgs,

    /// With --live: the iceoryx2 domain whose name starts the live launches' own domains (each
    /// gets `<NAME>cmp<pid>_`). Default: the default domain.
    #[arg(long, value_name = "NAME", requires = "live", value_parser = rlilc_contract::cli::parse_domain)]
    pub domain: Option<String>,

    /// Seeds per row (seed, seed+1, ...), the same for every method; 1 to 1000.
    #[arg(long, default_value_t = 10, value_name = "N")]
    pub seeds: u64,

    /// Iterations flown by the learning rows, 2 to 1000 (PID and SMC do not learn: they fly 5).
    #[arg(long, default_value_t = 20, value_name = "N")]
    pub iterations: u32,

    /// Noise grid for the robustness columns, as multiples of the scenario's noise amplitudes
    /// (at most 16).
    #[arg(long, value_delimiter = ',', default_value = "0,1,2.5,5", value_name = "LIST")]
    pub noise: Vec<f64>,

    /// Learned-gains file for the RL-ILC row. Default: the newest runs/*/learned-gains.toml.
    #[arg(long, value_name = "FILE")]
    pub gains: Option<PathBuf>,

    /// Only these rows (by key: pid, pid-i, smc-sign, smc-bl, smc-i, ilc-faithful, ilc-paper, ilc, rl-ilc,
    /// grid-optimum; and ilc-normalized, the PD law at (1, 0), shown only when asked for)
    #[arg(long, value_delimiter = ',', value_name = "KEYS")]
    pub rows: Vec<String>,

    /// Also fly every row of the first seed through the real processes and check that the
    /// per-iteration errors equal the in-process ones.
    #[arg(long)]
    pub live: bool,

    /// Write the table as CSV here.
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,

    /// Write the table and every per-iteration error as JSON here.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,

    /// Worker threads. Default: the number of CPUs.
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,

    /// Instead of the table, fly the mismatch suite: every law over the landing, the hover with
    /// the paper's bias, the circle and a faster figure-eight, each on true vehicles that differ
    /// from the model (mass x0.8 and x1.25, inertia x1.5 and x3, rotor lag 50 ms, delay 40/80/120
    /// ms, drag, wind with gusts), --seeds held-out seeds per cell (docs/RESULTS.md).
    #[arg(long, value_name = "NAME", value_parser = ["mismatch"])]
    pub suite: Option<String>,
}

/// One method of the comparison.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Short key (`--rows`).
    pub key: String,
    /// Label in the table.
    pub label: String,
    /// The scenario it flies (noise and seed are set per job).
    #[serde(skip)]
    pub scenario: Scenario,
    /// Iterations flown.
    pub iterations: u32,
}

/// Mean and standard deviation over seeds.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Stat {
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation (0 for one seed).
    pub std: f64,
}

impl Stat {
    fn of(values: &[f64]) -> Self {
        let n = values.len() as f64;
        if values.is_empty() {
            return Self { mean: f64::NAN, std: f64::NAN };
        }
        let mean = values.iter().sum::<f64>() / n;
        let var = if values.len() > 1 {
            values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)
        } else {
            0.0
        };
        Self { mean, std: var.sqrt() }
    }

    fn show(&self, digits: usize) -> String {
        format!("{:.*} ± {:.*}", digits, self.mean, digits, self.std)
    }
}

/// A row's results at the scenario's own noise level.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Row key.
    pub key: String,
    /// Row label.
    pub label: String,
    /// Total error of the first iteration [m s].
    pub first_error: Stat,
    /// Total error of the last iteration [m s].
    pub last_error: Stat,
    /// 1 - E_last / E_PID,last (paired by seed) [fraction].
    pub reduction_vs_pid: Stat,
    /// Seeds whose E_k / E_0 stayed <= 1 % from some iteration on, and the median such iteration.
    pub converged_1pct: Convergence,
    /// The same at 0.2 %.
    pub converged_02pct: Convergence,
    /// Settling time of the last iteration [s].
    pub settling_time: Stat,
    /// Total variation per second of U1 in the last iteration [N/s].
    pub chattering_u1: Stat,
    /// Total variation per second of U3 (pitch) in the last iteration [N/s].
    pub chattering_u3: Stat,
    /// Least-squares feedback lag, first iteration [s].
    pub lag_first: Stat,
    /// Least-squares feedback lag, last iteration [s].
    pub lag_last: Stat,
    /// Velocity cross-correlation lag, first iteration [s].
    pub lag_xcorr_first: Stat,
    /// Velocity cross-correlation lag, last iteration [s].
    pub lag_xcorr_last: Stat,
    /// Seeds in which the divergence guard tripped.
    pub diverged: u64,
    /// The learning law's convergence certificate for the row's gains (learning rows only):
    /// the largest spectral norm and spectral radius of its lifted iteration matrix.
    pub certificate: Option<CertificateSummary>,
    /// Error floor (mean of the last 5 iterations) at each noise multiple [m s].
    pub floor_by_noise: Vec<Stat>,
}

/// A learning row's certificate (`rlilc_controller::certificate`).
#[derive(Debug, Clone, Serialize)]
pub struct CertificateSummary {
    /// Largest spectral norm of the channels' iteration matrices: below 1, monotone convergence.
    pub spectral_norm: f64,
    /// Largest spectral radius: above 1, divergence.
    pub spectral_radius: f64,
    /// "0.998 (monotone)", "1.7 (not monotone)", "diverges".
    pub verdict: String,
}

/// How many seeds reached a reduction, and when.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Convergence {
    /// Seeds that reached it.
    pub seeds: u64,
    /// Out of.
    pub of: u64,
    /// Median iteration among those that did.
    pub median_iteration: Option<usize>,
}

impl Convergence {
    fn show(&self) -> String {
        match self.median_iteration {
            Some(k) if self.seeds == self.of => format!("{k}"),
            Some(k) => format!("{k} ({}/{})", self.seeds, self.of),
            None => "never".into(),
        }
    }
}

/// Everything `compare` measured.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    /// Rows flown.
    pub rows: Vec<Row>,
    /// Seeds used.
    pub seeds: Vec<u64>,
    /// Noise multiples of the robustness columns.
    pub noise: Vec<f64>,
    /// Results at the scenario's own noise.
    pub summaries: Vec<Summary>,
    /// Per-iteration total errors: `errors[row][noise][seed][k]` [m s].
    pub errors: Vec<Vec<Vec<Vec<f64>>>>,
    /// The learned-gains file used for the RL-ILC row.
    pub gains_file: Option<String>,
    /// How those gains were learned: the tuner and the flights it took.
    pub learned_by: Option<String>,
    /// Thrust bias of every row [N].
    pub u1_bias_n: f64,
    /// `--live`: for each row, whether the processes gave the same per-iteration errors.
    pub live_identical: Vec<(String, bool)>,
}

/// The newest `runs/*/learned-gains.toml`, if any.
fn newest_gains_file() -> Option<PathBuf> {
    std::fs::read_dir("runs")
        .ok()?
        .flatten()
        .map(|e| e.path().join(rlilc_learner::process::LEARNED_GAINS_FILE))
        .filter_map(|p| Some((p.metadata().ok()?.modified().ok()?, p)))
        .max()
        .map(|(_, p)| p)
}

/// `base` flying the learning law `mode` at gains (`kp`, `kd`).
pub(crate) fn learning_law(base: &Scenario, mode: IlcMode, kp: f64, kd: f64) -> Scenario {
    let mut s = base.clone();
    s.run.method = Method::Ilc;
    s.ilc.mode = mode;
    s.ilc.kp = kp;
    s.ilc.kd = kd;
    // Each law at its own averaging default (a decaying gain would stall the PD laws' slower
    // convergence, docs/CONTROL.md), whatever the base scenario set for its own law.
    if mode != base.ilc.mode {
        s.ilc.averaging_after = None;
    }
    s
}

/// The rows of the table.
fn rows(base: &Scenario, iterations: u32, learned: Option<&LearnedGains>, wanted: &[String]) -> Vec<Row> {
    let row = |key: &str, label: String, scenario: Scenario, iterations: u32| Row {
        key: key.into(),
        label,
        scenario,
        iterations,
    };
    let feedback = |method: Method, switching: Switching| {
        let mut s = base.clone();
        s.run.method = method;
        s.smc.switching = switching;
        s
    };
    let ilc = |mode: IlcMode, kp: f64, kd: f64| learning_law(base, mode, kp, kd);
    let (pkp, pkd) = PAPER_LEARNING_GAINS;
    // Non-learning rows fly 5 iterations: enough for the noise floor, nothing to converge.
    let mut rows = vec![
        row("pid", "PID".into(), feedback(Method::Pid, base.smc.switching), 5),
        row(
            "pid-i",
            "PID with integral action".into(),
            {
                let mut s = feedback(Method::Pid, base.smc.switching);
                s.pid = s.pid.with_integral_action();
                s
            },
            5,
        ),
        row("smc-sign", "SMC (sign)".into(), feedback(Method::Smc, Switching::Sign), 5),
        row("smc-bl", "SMC (boundary layer)".into(), feedback(Method::Smc, Switching::BoundaryLayer), 5),
        row(
            "smc-i",
            "SMC with integral action".into(),
            {
                let mut s = feedback(Method::Smc, Switching::BoundaryLayer);
                s.smc = s.smc.with_integral_action();
                s
            },
            5,
        ),
        row(
            "ilc-faithful",
            format!("ILC faithful ({pkp}, {pkd})"),
            ilc(IlcMode::Faithful, pkp, pkd),
            iterations,
        ),
        row(
            "ilc-paper",
            format!("ILC normalized ({pkp}, {pkd})"),
            ilc(IlcMode::Normalized, pkp, pkd),
            iterations,
        ),
        row(
            "ilc",
            format!("ILC {} ({}, {}) (default)", base.ilc.mode.name(), base.ilc.kp, base.ilc.kd),
            ilc(base.ilc.mode, base.ilc.kp, base.ilc.kd),
            iterations,
        ),
    ];
    if wanted.iter().any(|k| k == "ilc-normalized") {
        // The PD law at the gains that were the default before the norm-optimal law: on request
        // only (`--rows`), to keep the default run short.
        rows.push(row(
            "ilc-normalized",
            "ILC normalized (1, 0)".into(),
            ilc(IlcMode::Normalized, 1.0, 0.0),
            iterations,
        ));
    }
    if let Some(g) = learned {
        rows.push(row(
            "rl-ilc",
            format!("RL-ILC ({:.2}, {:.2})", g.kp, g.kd),
            ilc(g.mode, g.kp, g.kd),
            iterations,
        ));
        if let Some(o) = &g.grid_optimum {
            rows.push(row(
                "grid-optimum",
                format!("grid optimum ({:.2}, {:.2})", o.kp, o.kd),
                ilc(g.mode, o.kp, o.kd),
                iterations,
            ));
        }
    }
    rows
}

/// One flight series: its reports.
fn fly(row: &Row, seed: u64, noise_multiple: f64) -> Vec<IterationReport> {
    let mut s = row.scenario.clone();
    s.seed = seed;
    s.noise.position_m *= noise_multiple;
    s.noise.velocity_m_s *= noise_multiple;
    s.noise.accel_m_s2 *= noise_multiple;
    s.noise.repeating_accel_m_s2 *= noise_multiple;
    // The cross-correlation lag costs more than the rest of an iteration: only the first and
    // last iterations at the scenario's own noise, which the table shows, compute it (the
    // robustness columns show total errors only).
    let mut twin = rlilc_twin::Twin::new(&s, MetricDetail::Full);
    (0..row.iterations)
        .map(|k| {
            let edge = noise_multiple == 1.0 && (k == 0 || k + 1 == row.iterations);
            twin.controller_mut().set_metric_detail(if edge {
                MetricDetail::Full
            } else {
                MetricDetail::Basic
            });
            twin.fly_iteration().report
        })
        .collect()
}

/// Most seeds per row: each costs a flight of every row.
const MAX_SEEDS: u64 = 1000;
/// Most noise multiples: each is a column of flights.
const MAX_NOISE_MULTIPLES: usize = 16;

/// Runs the comparison in-process.
pub fn compare(args: &CompareArgs) -> Result<Comparison> {
    let base = args.common.scenario()?;
    check_bounds(args)?;
    let gains_file = args.gains.clone().or_else(|| {
        let newest = newest_gains_file();
        if let Some(path) = &newest {
            // Said before the flights, not only under the table: a stale run's gains would
            // otherwise be compared without the user knowing which.
            rlilc_contract::log_line!(
                "[compare] RL-ILC flies the gains of the newest run: {} (--gains FILE chooses another)",
                path.display()
            );
        }
        newest
    });
    let learned = gains_file.as_deref().map(|path| read_flyable_gains(path, &base)).transpose()?;
    let rows = select_rows(rows(&base, args.iterations, learned.as_ref(), &args.rows), &args.rows)?;
    let seeds: Vec<u64> = (0..args.seeds).map(|k| base.seed.wrapping_add(k)).collect();
    // The scenario's own noise is always measured: it is the main table's.
    let mut noise = args.noise.clone();
    if !noise.contains(&1.0) {
        noise.push(1.0);
    }
    let main_noise = noise.iter().position(|&m| m == 1.0).expect("1.0 is in the list");
    let threads = args.threads.unwrap_or_else(rlilc_contract::supervise::available_cpus).max(1);
    let by = fly_every_row(&rows, &seeds, &noise, threads);
    ensure_finite(&by, &rows, &noise, &seeds)?;

    let pid = rows.iter().position(|r| r.key == "pid");
    let summaries = rows
        .iter()
        .enumerate()
        .map(|(r, row)| summarize(row, &by[r], pid.map(|p| &by[p][main_noise]), main_noise))
        .collect();
    let errors = by
        .iter()
        .map(|per_noise| {
            per_noise
                .iter()
                .map(|per_seed| {
                    per_seed
                        .iter()
                        .map(|reports| reports.iter().map(|r| r.total_error_m_s).collect())
                        .collect()
                })
                .collect()
        })
        .collect();
    Ok(Comparison {
        rows,
        seeds,
        noise,
        summaries,
        errors,
        gains_file: gains_file.map(|p| p.display().to_string()),
        learned_by: learned
            .as_ref()
            .map(|l| format!("{}; {} evaluations, {} iterations flown", l.source, l.evaluations, l.flights)),
        u1_bias_n: base.u1_bias_n(),
        live_identical: Vec::new(),
    })
}

/// The options' bounds: every one named, before anything flies.
fn check_bounds(args: &CompareArgs) -> Result<()> {
    if !(1..=MAX_SEEDS).contains(&args.seeds) || !(2..=MAX_ITERATIONS).contains(&args.iterations) {
        bail!(
            "--seeds must lie in [1, {MAX_SEEDS}] and --iterations in [2, {MAX_ITERATIONS}], got {} and {}",
            args.seeds,
            args.iterations
        );
    }
    if args.noise.len() > MAX_NOISE_MULTIPLES || args.noise.iter().any(|m| !(m.is_finite() && *m >= 0.0)) {
        bail!("--noise takes at most {MAX_NOISE_MULTIPLES} multiples, each finite and not negative");
    }
    Ok(())
}

/// A learned-gains file, refused where the controller's gains service would refuse it: a file
/// the controller would not fly is not flown here either.
fn read_flyable_gains(path: &Path, base: &Scenario) -> Result<LearnedGains> {
    let gains = LearnedGains::read(path)?;
    let bounds = GainBounds::of(&base.rl);
    let optimum = gains.grid_optimum.as_ref().map(|o| (o.kp, o.kd));
    for (kp, kd) in std::iter::once((gains.kp, gains.kd)).chain(optimum) {
        bounds
            .check(kp, kd)
            .with_context(|| format!("{}: (K_P, K_D) = ({kp}, {kd}) cannot be flown", path.display()))?;
    }
    Ok(gains)
}

/// The rows `wanted` asks for (all of them when it is empty), each name checked.
fn select_rows(mut rows: Vec<Row>, wanted: &[String]) -> Result<Vec<Row>> {
    if wanted.is_empty() {
        return Ok(rows);
    }
    for key in wanted {
        if !rows.iter().any(|r| &r.key == key) {
            if key == "rl-ilc" {
                bail!(
                    "no row \"rl-ilc\": it flies learned gains, and none were found (no --gains and no \
                     runs/*/learned-gains.toml; run `cargo run --release` or `rlilc learner` first, or pass --gains FILE)"
                );
            }
            let known: Vec<&str> = rows.iter().map(|r| r.key.as_str()).collect();
            bail!("no row {key:?}; rows: {}", known.join(", "));
        }
    }
    rows.retain(|r| wanted.contains(&r.key));
    Ok(rows)
}

/// Every flight's iteration reports, by `[row][noise][seed]`.
type ReportsByRow = Vec<Vec<Vec<Vec<IterationReport>>>>;

/// Every row's reports, `[row][noise][seed]`. Every (row, noise, seed) is an independent job:
/// they are spread over `threads`. A row that flies exactly what an earlier one flies (the
/// learned gains are often the grid optimum, or the default) is flown once and shown twice.
fn fly_every_row(rows: &[Row], seeds: &[u64], noise: &[f64], threads: usize) -> ReportsByRow {
    let (n_noise, n_seeds) = (noise.len(), seeds.len());
    let flown_as: Vec<usize> = (0..rows.len())
        .map(|r| {
            (0..r)
                .find(|&o| rows[o].scenario == rows[r].scenario && rows[o].iterations == rows[r].iterations)
                .unwrap_or(r)
        })
        .collect();
    let jobs: Vec<(usize, usize, usize)> = (0..rows.len())
        .filter(|&r| flown_as[r] == r)
        .flat_map(|r| (0..n_noise).flat_map(move |n| (0..n_seeds).map(move |s| (r, n, s))))
        .collect();
    let next = AtomicUsize::new(0);
    let mut results: Vec<Option<Vec<IterationReport>>> = vec![None; jobs.len()];
    let chunks: Vec<Vec<(usize, Vec<IterationReport>)>> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    let mut done = Vec::new();
                    loop {
                        let j = next.fetch_add(1, Ordering::Relaxed);
                        let Some(&(r, n, s)) = jobs.get(j) else { break };
                        done.push((j, fly(&rows[r], seeds[s], noise[n])));
                    }
                    done
                })
            })
            .collect();
        workers.into_iter().map(|w| w.join().expect("a comparison worker panicked")).collect()
    });
    for (j, reports) in chunks.into_iter().flatten() {
        results[j] = Some(reports);
    }
    let mut by: ReportsByRow = vec![vec![vec![Vec::new(); n_seeds]; n_noise]; rows.len()];
    for (j, &(r, n, s)) in jobs.iter().enumerate() {
        by[r][n][s] = results[j].take().expect("every job ran");
    }
    for (r, &o) in flown_as.iter().enumerate() {
        if o != r {
            by[r] = by[o].clone();
        }
    }
    by
}

/// A table never shows a NaN or infinity silently: the flight that gave one is named.
fn ensure_finite(by: &ReportsByRow, rows: &[Row], noise: &[f64], seeds: &[u64]) -> Result<()> {
    for (r, per_noise) in by.iter().enumerate() {
        for (n, per_seed) in per_noise.iter().enumerate() {
            for (s, reports) in per_seed.iter().enumerate() {
                for rep in reports {
                    let values = [rep.total_error_m_s, rep.rms_m, rep.max_error_m, rep.settling_time_s]
                        .into_iter()
                        .chain([rep.lag_ls_s, rep.lag_xcorr_s])
                        .chain(rep.axis_error_m_s)
                        .chain(rep.chattering);
                    if values.into_iter().any(|x| !x.is_finite()) {
                        bail!(
                            "row {} at noise x{:?}, seed {}, iteration {}: a metric is not a finite number \
                             (total error {:?}, rms {:?}, chattering {:?})",
                            rows[r].key,
                            noise[n],
                            seeds[s],
                            rep.iteration,
                            rep.total_error_m_s,
                            rep.rms_m,
                            rep.chattering
                        );
                    }
                }
            }
        }
    }
    Ok(())
}

fn summarize(
    row: &Row,
    per_noise: &[Vec<Vec<IterationReport>>],
    pid: Option<&Vec<Vec<IterationReport>>>,
    main_noise: usize,
) -> Summary {
    let runs = &per_noise[main_noise];
    let last = |reports: &Vec<IterationReport>| *reports.last().expect("at least one iteration");
    let stat = |f: &dyn Fn(&Vec<IterationReport>) -> f64| Stat::of(&runs.iter().map(f).collect::<Vec<_>>());
    let reduction: Vec<f64> = match pid {
        Some(pid) => runs
            .iter()
            .zip(pid)
            .map(|(run, p)| 1.0 - last(run).total_error_m_s / last(p).total_error_m_s)
            .collect(),
        None => Vec::new(),
    };
    let learning = row.scenario.run.method == Method::Ilc;
    let convergence = |eps: f64| {
        let hits: Vec<usize> = runs
            .iter()
            .filter_map(|run| {
                let e: Vec<f64> = run.iter().map(|r| r.total_error_m_s).collect();
                let e0 = e[0];
                metrics::convergence_iteration(&e.iter().map(|x| x / e0).collect::<Vec<_>>(), eps)
            })
            .collect();
        let mut sorted = hits.clone();
        sorted.sort_unstable();
        Convergence {
            seeds: if learning { hits.len() as u64 } else { 0 },
            of: runs.len() as u64,
            median_iteration: if learning { sorted.get(sorted.len() / 2).copied() } else { None },
        }
    };
    let floor_by_noise = per_noise
        .iter()
        .map(|runs| {
            let floors: Vec<f64> = runs
                .iter()
                .map(|run| {
                    let tail = &run[run.len().saturating_sub(5)..];
                    tail.iter().map(|r| r.total_error_m_s).sum::<f64>() / tail.len() as f64
                })
                .collect();
            Stat::of(&floors)
        })
        .collect();
    Summary {
        key: row.key.clone(),
        label: row.label.clone(),
        first_error: stat(&|r| r[0].total_error_m_s),
        last_error: stat(&|r| last(r).total_error_m_s),
        reduction_vs_pid: Stat::of(&reduction),
        converged_1pct: convergence(0.01),
        converged_02pct: convergence(0.002),
        settling_time: stat(&|r| last(r).settling_time_s),
        chattering_u1: stat(&|r| last(r).chattering[0]),
        chattering_u3: stat(&|r| last(r).chattering[2]),
        lag_first: stat(&|r| r[0].lag_ls_s),
        lag_last: stat(&|r| last(r).lag_ls_s),
        lag_xcorr_first: stat(&|r| r[0].lag_xcorr_s),
        lag_xcorr_last: stat(&|r| last(r).lag_xcorr_s),
        diverged: runs.iter().filter(|run| run.iter().any(|r| r.diverged != 0)).count() as u64,
        certificate: learning.then(|| {
            let c = Certificate::of(&row.scenario);
            CertificateSummary { spectral_norm: c.norm(), spectral_radius: c.radius(), verdict: c.verdict() }
        }),
        floor_by_noise,
    }
}

impl Comparison {
    /// The human-readable tables.
    pub fn render(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(
            out,
            "rlilc compare: {} seeds ({}..{}), thrust bias {:.3} N, baseline for reductions: PID (last iteration, same seed)",
            self.seeds.len(),
            self.seeds[0],
            self.seeds[self.seeds.len() - 1],
            self.u1_bias_n
        );
        // Two tables of at most 120 columns (a terminal's width) with the default rows, rather
        // than one of 200.
        let w = self.summaries.iter().map(|s| s.label.chars().count()).max().unwrap_or(0).max("method".len());
        let _ = writeln!(
            out,
            "\n{:<w$} {:>16} {:>16} {:>15} {:>6} {:>7}",
            "method", "E first [m s]", "E last [m s]", "vs PID", "K 1%", "K 0.2%"
        );
        for s in &self.summaries {
            let _ = writeln!(
                out,
                "{:<w$} {:>16} {:>16} {:>15} {:>6} {:>7}",
                s.label,
                s.first_error.show(3),
                s.last_error.show(3),
                if s.reduction_vs_pid.mean.is_nan() {
                    "-".into()
                } else {
                    format!(
                        "{:.1} ± {:.1} %",
                        100.0 * s.reduction_vs_pid.mean,
                        100.0 * s.reduction_vs_pid.std
                    )
                },
                s.converged_1pct.show(),
                s.converged_02pct.show(),
            );
        }
        let _ = writeln!(
            out,
            "\n{:<w$} {:>28} {:>10} {:>13} {:>14} {:>14}",
            "method", "certificate ||T||", "settle [s]", "TV(U1) [N/s]", "lag 1st [ms]", "lag last [ms]"
        );
        for s in &self.summaries {
            let _ = writeln!(
                out,
                "{:<w$} {:>28} {:>10} {:>13} {:>14} {:>14}",
                s.label,
                s.certificate.as_ref().map_or("-", |c| c.verdict.as_str()),
                s.settling_time.show(1),
                s.chattering_u1.show(2),
                format!("{:.1} / {:.1}", 1e3 * s.lag_first.mean, 1e3 * s.lag_xcorr_first.mean),
                format!("{:.1} / {:.1}", 1e3 * s.lag_last.mean, 1e3 * s.lag_xcorr_last.mean),
            );
        }
        for s in self.summaries.iter().filter(|s| s.diverged > 0) {
            let _ = writeln!(
                out,
                "{}: diverged in {}/{} seeds (the guard flew feedback only from then on)",
                s.label,
                s.diverged,
                self.seeds.len()
            );
        }
        let _ =
            write!(out, "\nnoise robustness: error floor (mean of the last 5 iterations) [m s] at noise x");
        for m in &self.noise {
            let _ = write!(out, " {m}");
        }
        let _ = writeln!(out);
        for s in &self.summaries {
            let _ = write!(out, "{:<w$}", s.label);
            for f in &s.floor_by_noise {
                let _ = write!(out, " {:>18}", f.show(3));
            }
            let _ = writeln!(out);
        }
        let _ = writeln!(
            out,
            "\nSMC feeds the reference acceleration forward; PID does not (SPEC section 6).\nLags: least squares on the \
             error (a constant offset aliases into it) / velocity cross-correlation."
        );
        match &self.gains_file {
            Some(f) => {
                // The learner's `source` is a file's string: escaped for the terminal.
                let by = self
                    .learned_by
                    .as_deref()
                    .map_or(String::new(), |b| format!(" ({})", escape_controls(b)));
                let _ = writeln!(out, "\nRL-ILC gains from {f}{by}");
            }
            None => {
                let _ = writeln!(
                    out,
                    "\nno learned gains found (run `cargo run --release` or `rlilc learner`, or pass --gains): RL-ILC row omitted"
                );
            }
        }
        for (key, same) in &self.live_identical {
            let _ = writeln!(
                out,
                "live check {key}: processes {} the in-process errors for seed {}",
                if *same { "match" } else { "DIFFER from" },
                self.seeds[0]
            );
        }
        out
    }

    /// The table as CSV (one row per method and noise multiple; the header is [`CsvRow`]'s
    /// field names).
    pub fn csv(&self) -> Result<String> {
        let mut writer = csv::Writer::from_writer(Vec::new());
        for (r, s) in self.summaries.iter().enumerate() {
            for (n, &noise_multiple) in self.noise.iter().enumerate() {
                let runs = &self.errors[r][n];
                let first = Stat::of(&runs.iter().map(|e| e[0]).collect::<Vec<_>>());
                let last = Stat::of(&runs.iter().map(|e| e[e.len() - 1]).collect::<Vec<_>>());
                writer.serialize(CsvRow {
                    key: &s.key,
                    label: &s.label,
                    noise_multiple,
                    seeds: self.seeds.len(),
                    first_error_mean: first.mean,
                    first_error_std: first.std,
                    last_error_mean: last.mean,
                    last_error_std: last.std,
                    floor_mean: s.floor_by_noise[n].mean,
                    floor_std: s.floor_by_noise[n].std,
                    reduction_vs_pid_mean: s.reduction_vs_pid.mean,
                    reduction_vs_pid_std: s.reduction_vs_pid.std,
                    k_1pct_median: s.converged_1pct.median_iteration,
                    k_1pct_seeds: s.converged_1pct.seeds,
                    k_02pct_median: s.converged_02pct.median_iteration,
                    k_02pct_seeds: s.converged_02pct.seeds,
                    settling_mean: s.settling_time.mean,
                    chattering_u1_mean: s.chattering_u1.mean,
                    chattering_u3_mean: s.chattering_u3.mean,
                    lag_first_s: s.lag_first.mean,
                    lag_last_s: s.lag_last.mean,
                    diverged_seeds: s.diverged,
                    certificate_norm: s.certificate.as_ref().map(|c| c.spectral_norm),
                    certificate_radius: s.certificate.as_ref().map(|c| c.spectral_radius),
                })?;
            }
        }
        Ok(String::from_utf8(writer.into_inner()?)?)
    }
}

/// One line of `rlilc compare --csv`: a row of the table at one noise multiple (columns:
/// docs/RESULTS.md). Empty cells: never converged, or no certificate for the law.
#[derive(Debug, Serialize)]
struct CsvRow<'a> {
    key: &'a str,
    label: &'a str,
    noise_multiple: f64,
    seeds: usize,
    first_error_mean: f64,
    first_error_std: f64,
    last_error_mean: f64,
    last_error_std: f64,
    floor_mean: f64,
    floor_std: f64,
    reduction_vs_pid_mean: f64,
    reduction_vs_pid_std: f64,
    k_1pct_median: Option<usize>,
    k_1pct_seeds: u64,
    k_02pct_median: Option<usize>,
    k_02pct_seeds: u64,
    settling_mean: f64,
    chattering_u1_mean: f64,
    chattering_u3_mean: f64,
    lag_first_s: f64,
    lag_last_s: f64,
    diverged_seeds: u64,
    certificate_norm: Option<f64>,
    certificate_radius: Option<f64>,
}

/// `--live`: flies each row's first seed through `rlilc launch` and compares per-iteration
/// errors with the in-process ones.
pub fn check_live(comparison: &mut Comparison, args: &CompareArgs) -> Result<()> {
    let domain = args.domain.as_deref().unwrap_or(rlilc_contract::services::DEFAULT_DOMAIN);
    let exe = std::env::current_exe().context("locate the rlilc executable")?;
    let dir = std::env::temp_dir().join(format!("rlilc-compare-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let main_noise = comparison.noise.iter().position(|&m| m == 1.0).expect("1.0 is in the list");
    for (r, row) in comparison.rows.iter().enumerate() {
        let mut scenario = row.scenario.clone();
        scenario.seed = comparison.seeds[0];
        scenario.run.iterations = row.iterations;
        let scenario_file = dir.join(format!("{}.toml", row.key));
        std::fs::write(&scenario_file, scenario.to_toml())?;
        let summary = dir.join(format!("{}.json", row.key));
        let status = std::process::Command::new(&exe)
            .arg("launch")
            .args(["--scenario".as_ref(), scenario_file.as_os_str()])
            .args(["--no-learner", "--domain", &format!("{domain}cmp{}_", std::process::id())])
            .args(["--summary-json".as_ref(), summary.as_os_str()])
            .args(["--run-dir".as_ref(), dir.join(&row.key).as_os_str()])
            .stderr(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .status()
            .with_context(|| format!("launch the pipeline for {}", row.key))?;
        if !status.success() {
            bail!("the live run of {} failed ({status})", row.key);
        }
        let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&summary)?)?;
        let live: Vec<f64> = json["iterations"]
            .as_array()
            .context("summary without iterations")?
            .iter()
            .map(|i| i["total_error_m_s"].as_f64().unwrap_or(f64::NAN))
            .collect();
        let same = live == comparison.errors[r][main_noise][0];
        comparison.live_identical.push((row.key.clone(), same));
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

/// Writes the optional outputs.
pub fn write_outputs(comparison: &Comparison, args: &CompareArgs) -> Result<()> {
    if let Some(path) = &args.csv {
        write(path, &comparison.csv()?)?;
    }
    if let Some(path) = &args.json {
        write(path, &(serde_json::to_string_pretty(comparison)? + "\n"))?;
    }
    Ok(())
}

fn write(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).with_context(|| format!("write {}", path.display()))
}
