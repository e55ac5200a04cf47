//! The latency table's plot, and saving the benchmarks' figures (PNG and SVG, no system fonts),
//! drawn with the recorder's plotting module. The lag benchmark draws its own ([`crate::lag::figure`]).

use crate::plan::Pacing;
use crate::report::Outcome;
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

/// Saves a figure next to `stem` (`.png` and `.svg`), creating the directory; returns the paths.
pub fn save(figure: &Figure, stem: &Path) -> anyhow::Result<[PathBuf; 2]> {
    if let Some(dir) = stem.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    Ok(plot::save(figure, stem)?)
}
