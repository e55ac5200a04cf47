//! `rlilc bench soak`: the realtime pipeline as a user runs it, for many minutes, judged against
//! the realtime goals. It launches the real pipeline (`rlilc launch --clock realtime
//! --no-learner`, recorder included, every other setting at its default unless passed with
//! `--launch-arg`) for `--minutes` of flight, optionally beside busy threads (`--load`), reads
//! the launcher's summary, prints the goals met or missed, appends a CSV line and plots the
//! recording (`rlilc report`). Meanwhile it samples the host's steal counters, and says how much
//! more the host took around the recording's slow samples than around the others
//! ([`crate::attribution`]).

use crate::attribution::{self, Kind, StealSampler, Tally};
use crate::sys::{self, Load};
use anyhow::{Context, Result, bail};
use rlilc_contract::cli::{EXIT_FAILURE, EXIT_USAGE, ProcessArgs};
use rlilc_contract::config::MAX_ITERATIONS;
use rlilc_contract::log_line;
use rlilc_contract::steal::{self, CpuSteal};
use rlilc_contract::supervise;
use rlilc_contract::wire;
use std::ffi::OsString;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

/// The host's steal counters as sampled during the soak, in its run directory.
pub const STEAL_READINGS_FILE: &str = "host-steal.csv";

/// Options of `rlilc bench soak`.
#[derive(Debug, Clone, clap::Args)]
pub struct SoakArgs {
    #[command(flatten)]
    pub common: ProcessArgs,

    /// Minutes of flight (whole iterations of the scenario's trajectory, at least one), 1 to 600.
    #[arg(long, default_value_t = 10, value_name = "N")]
    pub minutes: u32,

    /// Busy threads at normal priority beside the pipeline for the whole run (0: none), to
    /// measure the loop under contention. The goal then allows misses in 0.1 % of the periods.
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub load: usize,

    /// Run directory (recording, summary, report). Default: runs/soak-<date>-<time>.
    #[arg(long, value_name = "DIR")]
    pub run_dir: Option<PathBuf>,

    /// CSV file the run's line is appended to (created with a header). Default: runs/soak.csv.
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,

    /// Passed on to `rlilc launch`, e.g. `--launch-arg=--realtime-priority=0` (repeatable).
    #[arg(long = "launch-arg", value_name = "ARG", allow_hyphen_values = true)]
    pub launch_args: Vec<OsString>,
}

/// One realtime goal, judged on a summary.
struct Goal {
    what: String,
    measured: String,
    met: bool,
}

/// Entry point: usage errors exit 2, a failed launch 1.
pub fn main(args: &SoakArgs) -> ExitCode {
    match run(args) {
        Ok(code) => code,
        Err(e) => {
            log_line!("rlilc: {e:#}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}

fn run(args: &SoakArgs) -> Result<ExitCode> {
    if !(1..=600).contains(&args.minutes) || args.load > 256 {
        log_line!("rlilc: --minutes must lie in [1, 600] and --load in [0, 256]");
        return Ok(ExitCode::from(EXIT_USAGE));
    }
    let scenario = match args.common.scenario() {
        Ok(s) => s,
        Err(e) => {
            log_line!("rlilc: {e}");
            return Ok(ExitCode::from(EXIT_USAGE));
        }
    };
    let per_iteration_s = scenario.trajectory.duration_s;
    let iterations =
        ((f64::from(args.minutes) * 60.0 / per_iteration_s).ceil() as u32).clamp(1, MAX_ITERATIONS);
    let (date_utc, stamp) = rlilc_contract::clock::utc_now();
    let run_dir = args.run_dir.clone().unwrap_or_else(|| PathBuf::from("runs").join(format!("soak-{stamp}")));
    let summary_path = run_dir.join("soak-summary.json");
    std::fs::create_dir_all(&run_dir).with_context(|| format!("create {}", run_dir.display()))?;

    let exe = std::env::current_exe().context("locate the rlilc executable")?;
    let mut launch = launch_command(&exe, args, iterations, &run_dir, &summary_path);
    log_line!(
        "[soak] {iterations} iterations of {per_iteration_s} s ({:.1} min of flight) with {} busy thread(s); \
         the launcher's summary follows",
        f64::from(iterations) * per_iteration_s / 60.0,
        args.load
    );
    let cpus = supervise::allowed_cpus();
    let load = Load::start(args.load, &cpus)?;
    let sampler = StealSampler::start();
    let status = launch.status().context("start rlilc launch")?;
    let readings = sampler.map(StealSampler::finish).unwrap_or_default();
    if !readings.is_empty() {
        attribution::write_readings(&run_dir.join(STEAL_READINGS_FILE), &readings)?;
    }
    drop(load);
    if !status.success() {
        bail!("rlilc launch ended with {status}: no soak result (its log above says why)");
    }
    let text =
        std::fs::read_to_string(&summary_path).with_context(|| format!("read {}", summary_path.display()))?;
    let summary: serde_json::Value = serde_json::from_str(&text).context("parse the launcher's summary")?;
    let goals = judge(&summary, args.load > 0)?;

    // The plots first, so that the goals are the last thing on the terminal.
    let recording = run_dir.join("run.mcap");
    let period_ns = (scenario.timing.dt_s * 1e9) as u64;
    let tallies = if recording.is_file() && !readings.is_empty() {
        match attribute(&recording, period_ns, &readings) {
            Ok(t) => Some(t),
            Err(e) => {
                log_line!("[soak] cannot look up the slow samples in {}: {e:#}", recording.display());
                None
            }
        }
    } else {
        None
    };
    let plots = if recording.is_file() { report_plots(&exe, &recording)? } else { None };
    let csv = args.csv.clone().unwrap_or_else(|| PathBuf::from("runs").join("soak.csv"));
    let mut row = SoakCsvRow::of(&summary, args, &date_utc, cpus.len(), goals.iter().all(|g| g.met))?;
    if let Some([answers, ticks]) = tallies {
        let pct = |x: f64| Some(format!("{x:.2}"));
        row.slow_answers = Some(answers.slow.samples);
        row.slow_answer_steal_pct = pct(answers.slow.stolen_pct());
        row.fast_answer_steal_pct = pct(answers.fast.stolen_pct());
        row.late_ticks = Some(ticks.slow.samples);
        row.late_tick_steal_pct = pct(ticks.slow.stolen_pct());
        row.on_time_tick_steal_pct = pct(ticks.fast.stolen_pct());
    }
    append_csv(&csv, &row)?;
    print!("{}", render(args, &goals, &summary, tallies, &csv, plots));
    Ok(ExitCode::SUCCESS)
}

/// `rlilc launch` of the soak: realtime, no learner, `iterations` long, into `run_dir`.
fn launch_command(
    exe: &Path,
    args: &SoakArgs,
    iterations: u32,
    run_dir: &Path,
    summary_path: &Path,
) -> Command {
    let mut launch = Command::new(exe);
    launch.args(["launch", "--clock", "realtime", "--no-learner", "--iterations"]);
    launch.arg(iterations.to_string()).arg("--run-dir").arg(run_dir).arg("--summary-json").arg(summary_path);
    launch.args(["--domain", &args.common.domain, "--vehicle", &args.common.vehicle]);
    if let Some(path) = &args.common.source.scenario {
        launch.arg("--scenario").arg(path);
    }
    if let Some(seed) = args.common.source.seed {
        launch.arg("--seed").arg(seed.to_string());
    }
    launch.args(&args.launch_args);
    launch
}

/// `rlilc report` of the soak's recording: the line that says where the plots went, or `None`
/// (said why) when the report failed: the numbers stand without it.
fn report_plots(exe: &Path, recording: &Path) -> Result<Option<String>> {
    let report = Command::new(exe).arg("report").arg(recording).output().context("start rlilc report")?;
    let said = String::from_utf8_lossy(&report.stdout);
    Ok(match said.lines().rev().find(|l| l.contains("wrote")) {
        Some(line) if report.status.success() => Some(line.trim().to_string()),
        _ => {
            log_line!(
                "[soak] rlilc report {} failed ({}); the numbers stand",
                recording.display(),
                report.status
            );
            None
        }
    })
}

/// The soak's verdict for the terminal: each goal, where the tail comes from, the files.
fn render(
    args: &SoakArgs,
    goals: &[Goal],
    summary: &serde_json::Value,
    tallies: Option<[Tally; 2]>,
    csv: &Path,
    plots: Option<String>,
) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "\nsoak goals ({} min, {} busy thread(s)):", args.minutes, args.load);
    for g in goals {
        let _ =
            writeln!(out, "  {:<58} {:>22}  {}", g.what, g.measured, if g.met { "met" } else { "MISSED" });
    }
    let steal_said = match host_steal(summary) {
        Some(cpus) => format!("host steal during the launch: {}", steal::describe(&cpus)),
        None => "the host's steal is unknown".into(),
    };
    let _ = writeln!(out, "where the tail comes from ({steal_said}):");
    match tallies {
        Some([answers, ticks]) => {
            let _ = writeln!(
                out,
                "  answers (state published -> command published), slow above {} us: {}",
                attribution::SLOW_ANSWER_NS / 1000,
                answers.describe()
            );
            let _ = writeln!(
                out,
                "  the plant's ticks, slow when {} us late:                        {}",
                attribution::LATE_TICK_NS / 1000,
                ticks.describe()
            );
        }
        None => {
            let _ = writeln!(out, "  not known: no recording, or no steal counters on this kernel");
        }
    }
    let _ = writeln!(out, "CSV: {}", csv.display());
    if let Some(plots) = plots {
        let _ = writeln!(out, "report (plots, latency histogram): {plots}");
    }
    out
}

/// The slow samples of the soak's recording, looked up in the steal readings: slow answers,
/// then late ticks.
fn attribute(recording: &Path, period_ns: u64, readings: &[attribution::Reading]) -> Result<[Tally; 2]> {
    let recording = rlilc_recorder::read::Recording::read(recording)?;
    let states: Vec<wire::State> = recording.decode()?.into_iter().map(|m| m.value).collect();
    let commands: Vec<wire::Command> = recording.decode()?.into_iter().map(|m| m.value).collect();
    let samples = attribution::samples(&states, &commands, period_ns);
    Ok([Kind::Answer, Kind::Tick].map(|kind| attribution::tally(&samples, kind, readings)))
}

/// The summary's `host_steal` (`None` when it has none: not a realtime run, or no counters).
fn host_steal(summary: &serde_json::Value) -> Option<Vec<CpuSteal>> {
    serde_json::from_value(summary.get("host_steal")?.clone()).ok()
}

fn field<'a>(summary: &'a serde_json::Value, path: &[&str]) -> Result<&'a serde_json::Value> {
    path.iter()
        .try_fold(summary, |v, k| v.get(k))
        .with_context(|| format!("the launcher's summary has no {}", path.join(".")))
}

fn u64_at(summary: &serde_json::Value, path: &[&str]) -> Result<u64> {
    field(summary, path)?.as_u64().with_context(|| format!("{} is not a count", path.join(".")))
}

/// Share of a core each loop process used over its life [%].
fn cpu_pct(summary: &serde_json::Value, role: &str) -> Result<f64> {
    let processes = field(summary, &["processes"])?.as_array().context("processes is not a list")?;
    let p = processes
        .iter()
        .find(|p| p["role"] == role)
        .with_context(|| format!("no {role} in the summary's processes"))?;
    let (cpu, wall) = (p["cpu_s"].as_f64().unwrap_or(0.0), p["wall_s"].as_f64().unwrap_or(0.0));
    Ok(if wall > 0.0 { 100.0 * cpu / wall } else { 0.0 })
}

/// The realtime goals of the default pipeline: loop p99 <= 50 us, p99.9 <= 500 us, period jitter
/// p99 <= 50 us, no deadline misses (under load: at most 0.1 % of the periods), at most 15 % of a
/// core per loop process.
fn judge(summary: &serde_json::Value, loaded: bool) -> Result<Vec<Goal>> {
    let us = |ns: u64| ns as f64 / 1e3;
    let p99 = u64_at(summary, &["latency_ns", "p99"])?;
    let p999 = u64_at(summary, &["latency_ns", "p999"])?;
    let jitter = u64_at(summary, &["period_jitter_ns", "p99"])?;
    let misses = u64_at(summary, &["deadline_misses"])?;
    let periods = u64_at(summary, &["latency_ns", "count"])?.max(1);
    let miss_limit = if loaded { periods / 1000 } else { 0 };
    let mut goals = vec![
        Goal {
            what: "loop p99 at most 50 us".into(),
            measured: format!("{:.1} us", us(p99)),
            met: p99 <= 50_000,
        },
        Goal {
            what: "loop p99.9 at most 500 us".into(),
            measured: format!("{:.1} us", us(p999)),
            met: p999 <= 500_000,
        },
        Goal {
            what: "period jitter p99 at most 50 us".into(),
            measured: format!("{:.1} us", us(jitter)),
            met: jitter <= 50_000,
        },
        Goal {
            what: format!("deadline misses at most {miss_limit} of {periods} periods"),
            measured: misses.to_string(),
            met: misses <= miss_limit,
        },
    ];
    for role in ["plant", "controller"] {
        let pct = cpu_pct(summary, role)?;
        goals.push(Goal {
            what: format!("{role} CPU at most 15 % of a core"),
            measured: format!("{pct:.1} %"),
            met: pct <= 15.0,
        });
    }
    Ok(goals)
}

/// One soak, a line of the soak CSV (the conditions first; times in microseconds, CPU in
/// percent of a core). The header is the field names.
#[derive(Debug, serde::Serialize)]
struct SoakCsvRow {
    date_utc: String,
    host: String,
    cpus: usize,
    minutes: u32,
    load_threads: usize,
    launch_args: String,
    samples: u64,
    p50_us: String,
    p99_us: String,
    p999_us: String,
    max_us: String,
    jitter_p99_us: String,
    jitter_max_us: String,
    deadline_misses: u64,
    missed_ticks: u64,
    plant_cpu_pct: String,
    controller_cpu_pct: String,
    goals_met: u8,
    /// Time the host took, summed over the CPUs [ms].
    host_steal_ms: Option<String>,
    /// Answers (state published -> command published) above 500 us, and the share of the
    /// CPUs' time the host took around them and around the others [%].
    slow_answers: Option<usize>,
    slow_answer_steal_pct: Option<String>,
    fast_answer_steal_pct: Option<String>,
    /// Ticks more than 500 us late, and the same shares for them and the others [%].
    late_ticks: Option<usize>,
    late_tick_steal_pct: Option<String>,
    on_time_tick_steal_pct: Option<String>,
}

impl SoakCsvRow {
    fn of(
        summary: &serde_json::Value,
        args: &SoakArgs,
        date_utc: &str,
        cpus: usize,
        met: bool,
    ) -> Result<Self> {
        let us =
            |path: &[&str]| -> Result<String> { Ok(format!("{:.3}", u64_at(summary, path)? as f64 / 1e3)) };
        let launch_args: Vec<String> =
            args.launch_args.iter().map(|a| a.to_string_lossy().into_owned()).collect();
        Ok(Self {
            date_utc: date_utc.to_string(),
            host: sys::host_name(),
            cpus,
            minutes: args.minutes,
            load_threads: args.load,
            launch_args: launch_args.join(" "),
            samples: u64_at(summary, &["latency_ns", "count"])?,
            p50_us: us(&["latency_ns", "p50"])?,
            p99_us: us(&["latency_ns", "p99"])?,
            p999_us: us(&["latency_ns", "p999"])?,
            max_us: us(&["latency_ns", "max"])?,
            jitter_p99_us: us(&["period_jitter_ns", "p99"])?,
            jitter_max_us: us(&["period_jitter_ns", "max"])?,
            deadline_misses: u64_at(summary, &["deadline_misses"])?,
            missed_ticks: u64_at(summary, &["missed_ticks"])?,
            plant_cpu_pct: format!("{:.2}", cpu_pct(summary, "plant")?),
            controller_cpu_pct: format!("{:.2}", cpu_pct(summary, "controller")?),
            goals_met: met as u8,
            host_steal_ms: host_steal(summary)
                .map(|cpus| format!("{:.0}", cpus.iter().map(|c| c.stolen_ms).sum::<f64>())),
            slow_answers: None,
            slow_answer_steal_pct: None,
            fast_answer_steal_pct: None,
            late_ticks: None,
            late_tick_steal_pct: None,
            on_time_tick_steal_pct: None,
        })
    }
}

/// Appends `row` to `path`, writing the header first when the file is new.
fn append_csv(path: &Path, row: &SoakCsvRow) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
    }
    let new = !path.exists();
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .with_context(|| format!("open {}", path.display()))?;
    let mut writer = csv::WriterBuilder::new().has_headers(new).from_writer(file);
    writer
        .serialize(row)
        .and_then(|()| Ok(writer.flush()?))
        .with_context(|| format!("write {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn summary(p99_ns: u64, misses: u64) -> serde_json::Value {
        serde_json::json!({
            "latency_ns": {"count": 60010, "p50": 6000, "p99": p99_ns, "p999": 1_300_000, "max": 52_000_000},
            "period_jitter_ns": {"p99": 1500, "max": 77_000_000},
            "deadline_misses": misses,
            "missed_ticks": 22,
            "host_steal": [
                {"cpu": 0, "stolen_ms": 140.0, "share_pct": 0.7},
                {"cpu": 1, "stolen_ms": 430.0, "share_pct": 2.1}
            ],
            "processes": [
                {"role": "plant", "cpu_s": 16.35, "wall_s": 604.8},
                {"role": "controller", "cpu_s": 34.29, "wall_s": 604.8}
            ]
        })
    }

    #[test]
    fn goals_are_judged_on_the_summary() {
        let goals = judge(&summary(30_300, 5), false).unwrap();
        let verdicts: Vec<bool> = goals.iter().map(|g| g.met).collect();
        assert_eq!(verdicts, [true, false, true, false, true, true]);
        assert_eq!(goals[0].measured, "30.3 us");
        // Under load, 0.1 % of the periods may miss.
        let loaded = judge(&summary(30_300, 60), true).unwrap();
        assert!(loaded[3].met && loaded[3].what.contains("at most 60 of 60010"), "{}", loaded[3].what);
        assert!(!judge(&summary(30_300, 61), true).unwrap()[3].met);
    }

    #[test]
    fn a_summary_without_a_field_is_an_error_naming_it() {
        let mut s = summary(1, 0);
        s.as_object_mut().unwrap().remove("period_jitter_ns");
        let e = judge(&s, false).err().unwrap().to_string();
        assert!(e.contains("period_jitter_ns.p99"), "{e}");
    }

    #[test]
    fn the_csv_has_one_header_and_a_field_per_column() {
        let args = SoakArgs {
            common: <ProcessArgs as clap::FromArgMatches>::from_arg_matches(
                &<ProcessArgs as clap::Args>::augment_args(clap::Command::new("t")).get_matches_from(["t"]),
            )
            .unwrap(),
            minutes: 10,
            load: 0,
            run_dir: None,
            csv: None,
            launch_args: vec!["--realtime-priority=0".into()],
        };
        let row = SoakCsvRow::of(&summary(30_300, 5), &args, "2026-12-15T09:00:00Z", 2, false).unwrap();
        let path = std::env::temp_dir().join(format!("rlilc-soak-csv-{}.csv", std::process::id()));
        let _ = std::fs::remove_file(&path);
        append_csv(&path, &row).unwrap();
        append_csv(&path, &row).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3, "one header, then one line per soak:\n{text}");
        assert!(lines[0].starts_with("date_utc,host,cpus,minutes,"), "{text}");
        assert_eq!(lines[1].split(',').count(), lines[0].split(',').count(), "{text}");
        assert!(lines[1].contains(",30.300,"), "{text}");
        assert!(lines[1].contains(",0,570,"), "goals not met, then the host's steal summed: {text}");
    }
}
