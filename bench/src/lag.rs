//! `rlilc bench lag`: feedback lag against learned feedforward.
//!
//! Feedback lag is a control quantity: the time the vehicle trails the reference. This flies PID
//! alone and PID + ILC on the landing and on a faster trajectory, reports the lag and the total
//! error per iteration, then sweeps an added delay in the command path (what a slow transport
//! would add) to show what feedback pays for latency and what learning gets back.

use anyhow::{Context, Result, bail};
use rlilc_contract::cli::ScenarioArgs;
use rlilc_contract::cli::{EXIT_FAILURE, EXIT_USAGE};
use rlilc_contract::config::{Scenario, TrajectoryKind};
use rlilc_contract::log_line;
use rlilc_contract::metrics::MetricDetail;
use rlilc_contract::wire::{IterationReport, Method};
use rlilc_recorder::plot::{self, Figure, Panel, Scale, Series, Style};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

/// Options of `rlilc bench lag`.
#[derive(Debug, Clone, clap::Args)]
pub struct LagArgs {
    #[command(flatten)]
    pub common: ScenarioArgs,

    /// Iterations per run.
    #[arg(long, default_value_t = 10, value_name = "N")]
    pub iterations: u32,

    /// Delays from command to rotors [ms] (whole periods, at most 1000): the vehicle's
    /// `command_delay_s`, which the learning law's model includes. The whole cascade runs in the
    /// controller, so the delay also reaches the attitude loop: beyond ~80 ms the default gains
    /// go unstable, and by 120 ms the feedback alone diverges.
    #[arg(long, value_delimiter = ',', default_value = "0,20,40,60,80,100,120", value_name = "LIST")]
    pub delays_ms: Vec<f64>,

    /// Trajectories: landing, circle, figure-eight, hover.
    #[arg(long, value_delimiter = ',', default_value = "landing,circle", value_name = "LIST")]
    pub trajectories: Vec<String>,

    /// Write every run's per-iteration numbers as CSV here.
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,

    /// Where the plot goes (STEM.png and STEM.svg).
    #[arg(long, default_value = "runs/bench-lag", value_name = "STEM")]
    pub plot: PathBuf,
}

/// One run: a trajectory, a method and an added delay.
#[derive(Debug, Clone, Serialize)]
pub struct LagRun {
    /// Trajectory name.
    pub trajectory: String,
    /// "pid" or "ilc".
    pub method: String,
    /// Added command delay [ms].
    pub delay_ms: f64,
    /// Per-iteration total error [m s].
    pub errors: Vec<f64>,
    /// Per-iteration least-squares lag [s].
    pub lag_ls: Vec<f64>,
    /// Per-iteration velocity cross-correlation lag [s].
    pub lag_xcorr: Vec<f64>,
    /// The divergence guard tripped.
    pub diverged: bool,
}

fn trajectory(name: &str) -> Result<TrajectoryKind> {
    Ok(match name {
        "landing" => TrajectoryKind::Landing,
        "circle" => TrajectoryKind::Circle,
        "figure-eight" => TrajectoryKind::FigureEight,
        "hover" => TrajectoryKind::Hover,
        other => bail!("unknown trajectory {other:?} (landing, circle, figure-eight, hover)"),
    })
}

/// Flies every combination.
pub fn run(args: &LagArgs) -> Result<Vec<LagRun>> {
    let base = args.common.scenario()?;
    if args.iterations < 2 || args.delays_ms.iter().any(|d| !(d.is_finite() && *d >= 0.0)) {
        bail!("--iterations must be at least 2 and --delays-ms finite and not negative");
    }
    let mut jobs = Vec::new();
    for name in &args.trajectories {
        let kind = trajectory(name)?;
        for method in [Method::Pid, Method::Ilc] {
            for &delay_ms in &args.delays_ms {
                jobs.push((name.clone(), kind, method, delay_ms));
            }
        }
    }
    let fly = |(name, kind, method, delay_ms): &(String, TrajectoryKind, Method, f64)| {
        let mut s: Scenario = base.clone();
        s.trajectory.kind = *kind;
        s.run.method = *method;
        let samples = (delay_ms / 1e3 / s.timing.dt_s).round() as usize;
        // The delay is the vehicle's (`vehicle.command_delay_s`): the plant applies every command
        // that late, and the learning law's model knows it.
        s.vehicle.command_delay_s = samples as f64 * s.timing.dt_s;
        s.validate().with_context(|| format!("a delay of {delay_ms} ms"))?;
        let reports: Vec<IterationReport> =
            rlilc_twin::Twin::new(&s, MetricDetail::Full).fly(args.iterations);
        Ok(LagRun {
            trajectory: name.clone(),
            method: method.name().into(),
            delay_ms: samples as f64 * s.timing.dt_s * 1e3,
            errors: reports.iter().map(|r| r.total_error_m_s).collect(),
            lag_ls: reports.iter().map(|r| r.lag_ls_s).collect(),
            lag_xcorr: reports.iter().map(|r| r.lag_xcorr_s).collect(),
            diverged: reports.iter().any(|r| r.diverged != 0),
        })
    };
    let threads = rlilc_contract::supervise::available_cpus();
    let chunk = jobs.len().div_ceil(threads).max(1);
    let runs = std::thread::scope(|scope| {
        let workers: Vec<_> = jobs
            .chunks(chunk)
            .map(|part| scope.spawn(move || part.iter().map(fly).collect::<Vec<_>>()))
            .collect();
        workers.into_iter().flat_map(|w| w.join().expect("a lag worker panicked")).collect::<Result<Vec<_>>>()
    })?;
    Ok(runs)
}

/// The two tables: lag and error per iteration without added delay, and the delay sweep.
pub fn render(runs: &[LagRun]) -> String {
    let mut out = String::new();
    let trajectories: Vec<&str> = runs.iter().map(|r| r.trajectory.as_str()).fold(Vec::new(), |mut v, t| {
        if !v.contains(&t) {
            v.push(t);
        }
        v
    });
    for t in &trajectories {
        let find =
            |m: &str, d: f64| runs.iter().find(|r| r.trajectory == *t && r.method == m && r.delay_ms == d);
        let Some(d0) = runs.iter().filter(|r| r.trajectory == *t).map(|r| r.delay_ms).reduce(f64::min) else {
            continue;
        };
        let (Some(pid), Some(ilc)) = (find("pid", d0), find("ilc", d0)) else { continue };
        let _ = writeln!(
            out,
            "\n{t}, added delay {d0} ms: lag (least squares / velocity cross-correlation) and total error per iteration"
        );
        let _ = writeln!(out, "  iter   PID lag [ms]      PID E [m s]   ILC lag [ms]      ILC E [m s]");
        for k in 0..pid.errors.len() {
            let _ = writeln!(
                out,
                "  {k:>4}  {:>6.1} / {:>6.1}  {:>12.4}   {:>6.1} / {:>6.1}  {:>12.4}",
                1e3 * pid.lag_ls[k],
                1e3 * pid.lag_xcorr[k],
                pid.errors[k],
                1e3 * ilc.lag_ls[k],
                1e3 * ilc.lag_xcorr[k],
                ilc.errors[k]
            );
        }
        let _ = writeln!(out, "\n{t}: added command delay, last iteration");
        let _ = writeln!(
            out,
            "  delay [ms]   PID E [m s]   PID lag xc [ms]   ILC E [m s]   ILC lag xc [ms]   ILC E / PID E"
        );
        for r in runs.iter().filter(|r| r.trajectory == *t && r.method == "pid") {
            let Some(i) = find("ilc", r.delay_ms) else { continue };
            let (pe, ie) = (*r.errors.last().unwrap(), *i.errors.last().unwrap());
            let _ = writeln!(
                out,
                "  {:>10.0}   {:>11.4}   {:>15.1}   {:>11.4}   {:>15.1}   {:>13.4}{}",
                r.delay_ms,
                pe,
                1e3 * r.lag_xcorr.last().unwrap(),
                ie,
                1e3 * i.lag_xcorr.last().unwrap(),
                ie / pe,
                if i.diverged { "  (ILC diverged: guard fell back to feedback)" } else { "" }
            );
        }
    }
    out
}

/// Every run's per-iteration numbers as CSV (the header is [`LagCsvRow`]'s field names).
pub fn csv(runs: &[LagRun]) -> Result<String> {
    let mut writer = csv::Writer::from_writer(Vec::new());
    for r in runs {
        for iteration in 0..r.errors.len() {
            writer.serialize(LagCsvRow {
                trajectory: &r.trajectory,
                method: &r.method,
                delay_ms: r.delay_ms,
                iteration,
                total_error_m_s: r.errors[iteration],
                lag_ls_s: r.lag_ls[iteration],
                lag_xcorr_s: r.lag_xcorr[iteration],
                diverged: r.diverged as u8,
            })?;
        }
    }
    Ok(String::from_utf8(writer.into_inner()?)?)
}

/// One iteration of one run, a line of `bench lag --csv`.
#[derive(Debug, Serialize)]
struct LagCsvRow<'a> {
    trajectory: &'a str,
    method: &'a str,
    delay_ms: f64,
    iteration: usize,
    total_error_m_s: f64,
    lag_ls_s: f64,
    lag_xcorr_s: f64,
    diverged: u8,
}

/// The lag benchmark as a figure: per trajectory, total error and lag per iteration (PID and
/// PID + ILC without added delay), and the last iteration's error against the added delay.
pub fn figure(runs: &[LagRun]) -> Figure {
    let mut trajectories: Vec<&str> = Vec::new();
    for r in runs {
        if !trajectories.contains(&r.trajectory.as_str()) {
            trajectories.push(&r.trajectory);
        }
    }
    let mut panels = Vec::new();
    for t in &trajectories {
        let of = |method: &'static str| runs.iter().filter(move |r| r.trajectory == *t && r.method == method);
        let undelayed = |method: &'static str| of(method).min_by(|a, b| a.delay_ms.total_cmp(&b.delay_ms));
        let per_iteration = |values: &dyn Fn(&LagRun) -> Vec<f64>| -> Vec<Series> {
            ["pid", "ilc"]
                .into_iter()
                .enumerate()
                .filter_map(|(i, m)| {
                    let r = undelayed(m)?;
                    let points = values(r).into_iter().enumerate().map(|(k, v)| (k as f64, v)).collect();
                    Some(Series::new(
                        if m == "pid" { "PID" } else { "PID + ILC" },
                        plot::color(i),
                        Style::Line,
                        points,
                    ))
                })
                .collect()
        };
        panels.push(Panel {
            title: format!("{t}: total error per iteration"),
            x_label: "iteration".into(),
            y_label: "total error [m s]".into(),
            y_scale: Scale::Log,
            series: per_iteration(&|r| r.errors.clone()),
            legend: true,
            ..Panel::default()
        });
        panels.push(Panel {
            title: format!("{t}: feedback lag per iteration (velocity cross-correlation)"),
            x_label: "iteration".into(),
            y_label: "lag [ms]".into(),
            series: per_iteration(&|r| r.lag_xcorr.iter().map(|l| l * 1e3).collect()),
            legend: true,
            ..Panel::default()
        });
        let sweep = ["pid", "ilc"]
            .into_iter()
            .enumerate()
            .map(|(i, m)| {
                let mut points: Vec<(f64, f64)> =
                    of(m).map(|r| (r.delay_ms, *r.errors.last().expect("iterations >= 2"))).collect();
                points.sort_by(|a, b| a.0.total_cmp(&b.0));
                Series::new(if m == "pid" { "PID" } else { "PID + ILC" }, plot::color(i), Style::Line, points)
            })
            .collect();
        panels.push(Panel {
            title: format!("{t}: last iteration against added command delay"),
            x_label: "added delay [ms]".into(),
            y_label: "total error [m s]".into(),
            y_scale: Scale::Log,
            series: sweep,
            legend: true,
            ..Panel::default()
        });
    }
    Figure {
        title: "Feedback lag and learned feedforward".into(),
        panels,
        columns: 3,
        size: (1500, 450 * trajectories.len().max(1) as u32),
    }
}

/// Entry point of `rlilc bench lag`.
pub fn main(args: &LagArgs) -> ExitCode {
    let runs = match run(args) {
        Ok(r) => r,
        Err(e) => {
            log_line!("rlilc: {e:#}");
            return ExitCode::from(EXIT_USAGE);
        }
    };
    print!("{}", render(&runs));
    match crate::figures::save(&figure(&runs), &args.plot) {
        Ok([png, svg]) => println!("\nplot: {} and {}", png.display(), svg.display()),
        Err(e) => {
            log_line!("rlilc: cannot write the plot: {e:#}");
            return ExitCode::from(EXIT_FAILURE);
        }
    }
    if let Some(path) = &args.csv
        && let Err(e) = csv(&runs).and_then(|text| Ok(std::fs::write(path, text)?))
    {
        log_line!("rlilc: cannot write {}: {e}", path.display());
        return ExitCode::from(EXIT_FAILURE);
    }
    ExitCode::SUCCESS
}
