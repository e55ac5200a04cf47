//! The benchmarks' plots, drawn with the recorder's plotting module (PNG and SVG, no system fonts).

use crate::bench::lag::LagRun;
use crate::bench::plan::Pacing;
use crate::bench::report::Outcome;
use rlilc_recorder::plot::{self, Figure, Panel, Scale, Series, Style};
use std::path::{Path, PathBuf};

/// The latency table as a figure: one panel per pacing, p50 / p99 / max of every row on a log
/// scale, the rows numbered in the notes.
pub fn latency(outcomes: &[Outcome]) -> Figure {
    let panel = |pacing: Pacing, title: &str| {
        let rows: Vec<_> = outcomes
            .iter()
            .filter_map(|o| match o {
                Outcome::Measured(r) if r.row.pacing == pacing => Some(r),
                _ => None,
            })
            .collect();
        let us = |ns: u64| ns.max(1) as f64 / 1e3;
        let points = |f: &dyn Fn(usize) -> f64| (0..rows.len()).map(|i| (i as f64, f(i))).collect();
        Panel {
            title: title.into(),
            x_label: "row".into(),
            y_label: "state published -> command received [us]".into(),
            y_scale: Scale::Log,
            series: vec![
                Series::new("p50", plot::color(0), Style::Points, points(&|i| us(rows[i].latency.p50_ns))),
                Series::new("p99", plot::color(1), Style::Points, points(&|i| us(rows[i].latency.p99_ns))),
                Series::new("max", plot::color(3), Style::Points, points(&|i| us(rows[i].latency.max_ns))),
            ],
            legend: true,
            notes: rows.iter().enumerate().map(|(i, r)| format!("{i}: {}", r.row)).collect(),
            ..Panel::default()
        }
    };
    Figure {
        title: "Loop latency by transport and waiting strategy".into(),
        panels: vec![
            panel(Pacing::Periodic, "100 Hz (the realtime plant's clock)"),
            panel(Pacing::BackToBack, "back to back"),
        ],
        columns: 1,
        size: (1100, 1300),
    }
}

/// The lag benchmark as a figure: per trajectory, total error and lag per iteration (PID and
/// PID + ILC without added delay), and the last iteration's error against the added delay.
pub fn lag(runs: &[LagRun]) -> Figure {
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

/// Saves a figure next to `stem` (`.png` and `.svg`), creating the directory; returns the paths.
pub fn save(figure: &Figure, stem: &Path) -> anyhow::Result<[PathBuf; 2]> {
    if let Some(dir) = stem.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    Ok(plot::save(figure, stem)?)
}
