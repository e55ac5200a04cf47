//! `rlilc report RUN.mcap`: a summary table and plots (PNG and SVG) of one recording.
//!
//! Everything comes from the file: the scenario attachment gives the reference trajectory, the
//! states give the flown path (ground truth, as the metrics use), the commands the feedback and
//! feedforward parts, the iteration reports the controller's metrics, the loop stats the plant's
//! latency figures. The table also recomputes each iteration's total error from the recorded
//! states: equal to the controller's own figure when every state of the iteration is in the file.
//!
//! Plots: one PNG and one SVG per [`ReportFigure`].

use crate::channels::Topic;
use crate::plot::{
    self, Bar, Cell, Figure, Panel, Rgb, Scale, Series, Series3, Style, color, decimate, viridis,
};
use crate::read::{ReadError, Recording, Timed};
use rlilc_contract::config::Scenario;
use rlilc_contract::gaps::Tracker;
use rlilc_contract::log::escape_controls;
use rlilc_contract::metrics;
use rlilc_contract::trajectory::ReferenceTable;
use rlilc_contract::wire::*;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// A report that could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The recording could not be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// A plot could not be saved.
    #[error(transparent)]
    Plot(#[from] plot::PlotError),
    /// A file could not be written.
    #[error("write {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The requested iterations are not in the recording.
    #[error("iteration {0} was not flown in this recording (flown: {1})")]
    NoSuchIteration(u32, String),
}

/// What to report.
#[derive(Debug, Clone)]
pub struct ReportOptions {
    /// Iterations to plot in the per-sample plots (default: the first, second and last flown).
    pub iterations: Option<Vec<u32>>,
    /// Directory for the plots and `summary.txt`.
    pub out_dir: PathBuf,
}

/// A finished report.
#[derive(Debug, Clone)]
pub struct Report {
    /// The summary table (also in `summary.txt`).
    pub text: String,
    /// Every file written.
    pub files: Vec<PathBuf>,
}

/// The samples of one flown iteration, indexed by sample number.
struct Flight {
    states: Vec<Option<State>>,
    commands: Vec<Option<Command>>,
}

impl Flight {
    fn complete_states(&self) -> bool {
        self.states.iter().all(Option::is_some)
    }
}

/// The recording's content, decoded.
struct Data {
    scenario: Option<Scenario>,
    horizon: usize,
    dt: f64,
    flights: BTreeMap<u32, Flight>,
    reports: Vec<IterationReport>,
    last_stats: Option<LoopStats>,
    learner: Vec<LearnerProgress>,
    /// State published -> command published, per recorded command [ns].
    answer_ns: Vec<u64>,
}

fn values<T>(v: Vec<Timed<T>>) -> Vec<T> {
    v.into_iter().map(|t| t.value).collect()
}

impl Data {
    fn new(rec: &Recording) -> Result<Self, ReportError> {
        let scenario = rec.scenario_toml().and_then(|t| Scenario::from_toml(t, "recording").ok());
        let dt = scenario.as_ref().map(|s| s.timing.dt_s).unwrap_or(0.01);
        let states = values(rec.decode::<State>()?);
        let commands = values(rec.decode::<Command>()?);
        let horizon = scenario.as_ref().map(|s| s.horizon_samples()).unwrap_or_else(|| {
            states
                .iter()
                .filter(|s| s.flags & state_flags::IDLE == 0)
                .map(|s| s.sample as usize)
                .max()
                .unwrap_or(0)
        });
        let mut flights: BTreeMap<u32, Flight> = BTreeMap::new();
        let new_flight = || Flight { states: vec![None; horizon + 1], commands: vec![None; horizon + 1] };
        for s in states.iter().filter(|s| s.flags & state_flags::IDLE == 0 && (s.sample as usize) <= horizon)
        {
            // A later flight of the same iteration (a restarted plant) replaces the earlier one.
            flights.entry(s.iteration).or_insert_with(new_flight).states[s.sample as usize] = Some(*s);
        }
        for c in commands
            .iter()
            .filter(|c| c.flags & command_flags::PAST_HORIZON == 0 && (c.sample as usize) <= horizon)
        {
            flights.entry(c.iteration).or_insert_with(new_flight).commands[c.sample as usize] = Some(*c);
        }
        Ok(Self {
            horizon,
            dt,
            flights,
            reports: values(rec.decode::<IterationReport>()?),
            last_stats: values(rec.decode::<LoopStats>()?).last().copied(),
            learner: values(rec.decode::<LearnerProgress>()?),
            answer_ns: commands.iter().map(|c| c.published_ns.saturating_sub(c.state_published_ns)).collect(),
            scenario,
        })
    }

    fn reference(&self) -> Option<ReferenceTable> {
        self.scenario.as_ref().map(|s| ReferenceTable::new(&s.trajectory, self.dt, self.horizon))
    }

    /// Total error of a flight recomputed from the recorded ground truth, if all of it is there.
    fn recorded_error(&self, reference: &ReferenceTable, flight: &Flight) -> Option<f64> {
        if !flight.complete_states() {
            return None;
        }
        let errors: Vec<[f64; 3]> = flight
            .states
            .iter()
            .flatten()
            .map(|s| {
                let p = reference.at(s.sample as usize).position_m;
                [p[0] - s.true_position_m[0], p[1] - s.true_position_m[1], p[2] - s.true_position_m[2]]
            })
            .collect();
        Some(metrics::total_error(&errors, self.dt).0)
    }
}

/// Sequence check of what is in the file (the same rules as the recorder's).
fn file_counts(rec: &Recording) -> Result<Vec<(Topic, rlilc_contract::gaps::Counts)>, ReadError> {
    let mut out = Vec::new();
    let gains_from: std::collections::BTreeSet<u64> =
        rec.decode::<CurrentGains>()?.iter().map(|m| m.value.from_iteration.into()).collect();
    for topic in Topic::ALL {
        let mut tracker = Tracker::new(topic.rule());
        let keys: Vec<Option<u64>> = match topic {
            Topic::State => rec.decode::<State>()?.iter().map(|m| Some(m.value.seq)).collect(),
            Topic::Command => rec.decode::<Command>()?.iter().map(|m| Some(m.value.seq)).collect(),
            Topic::Tracking => rec.decode::<Tracking>()?.iter().map(|m| Some(m.value.command_seq)).collect(),
            Topic::LoopStats => {
                rec.decode::<LoopStats>()?.iter().map(|m| Some(m.value.iteration.into())).collect()
            }
            Topic::IterationReport => {
                rec.decode::<IterationReport>()?.iter().map(|m| Some(m.value.iteration.into())).collect()
            }
            _ => vec![None; rec.count(topic)],
        };
        for k in keys {
            tracker.observe_allowing(k, |k| topic == Topic::IterationReport && gains_from.contains(&k));
        }
        out.push((topic, tracker.counts()));
    }
    Ok(out)
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

/// The report's figures, in the order drawn; each is written as `<stem>.png` and `<stem>.svg`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReportFigure {
    /// The flown path against the reference seen from above, from the side and in 3D, for the
    /// chosen iterations.
    Path,
    /// The tracking error over time per axis, chosen iterations.
    TrackingError,
    /// The error's norm over time for every iteration (log scale), and as an iteration x time map.
    ErrorNorm,
    /// The total error of each iteration (log scale).
    ErrorPerIteration,
    /// Feedforward and feedback of each command channel.
    CommandContributions,
    /// Roll, pitch and yaw over time, chosen iterations.
    Attitude,
    /// The rotor forces against their limits, and the saturated samples per iteration.
    RotorForces,
    /// The loop's latency.
    LatencyHistogram,
    /// The feedback lag per iteration.
    FeedbackLag,
    /// The evaluated gain pairs coloured by reward, and the reward per evaluation: only when a
    /// learner published on `/learner_progress`.
    LearnerGains,
}

impl ReportFigure {
    /// Every figure, in the order drawn.
    pub const ALL: [Self; 10] = [
        Self::Path,
        Self::TrackingError,
        Self::ErrorNorm,
        Self::ErrorPerIteration,
        Self::CommandContributions,
        Self::Attitude,
        Self::RotorForces,
        Self::LatencyHistogram,
        Self::FeedbackLag,
        Self::LearnerGains,
    ];

    /// The file name without its extension.
    pub fn stem(self) -> &'static str {
        match self {
            Self::Path => "path",
            Self::TrackingError => "tracking_error",
            Self::ErrorNorm => "error_norm",
            Self::ErrorPerIteration => "error_per_iteration",
            Self::CommandContributions => "command_contributions",
            Self::Attitude => "attitude",
            Self::RotorForces => "rotor_forces",
            Self::LatencyHistogram => "latency_histogram",
            Self::FeedbackLag => "feedback_lag",
            Self::LearnerGains => "learner_gains",
        }
    }

    /// Drawn only for a run with a learner.
    pub fn needs_learner(self) -> bool {
        self == Self::LearnerGains
    }
}

/// Makes the report of `rec` (read from `source`, named in the table).
pub fn report(rec: &Recording, source: &Path, options: &ReportOptions) -> Result<Report, ReportError> {
    let data = Data::new(rec)?;
    let flown: Vec<u32> = data.flights.keys().copied().collect();
    let chosen = match &options.iterations {
        Some(list) => {
            for k in list {
                if !data.flights.contains_key(k) {
                    let flown = flown.iter().map(u32::to_string).collect::<Vec<_>>().join(", ");
                    return Err(ReportError::NoSuchIteration(
                        *k,
                        if flown.is_empty() { "none".into() } else { flown },
                    ));
                }
            }
            list.clone()
        }
        None => {
            let mut c: Vec<u32> =
                [flown.first(), flown.get(1), flown.last()].into_iter().flatten().copied().collect();
            c.dedup();
            c
        }
    };
    std::fs::create_dir_all(&options.out_dir)
        .map_err(|source| ReportError::Io { path: options.out_dir.display().to_string(), source })?;

    let text = summary_text(rec, source, &data)?;
    let mut files = Vec::new();
    let summary_path = options.out_dir.join("summary.txt");
    std::fs::write(&summary_path, &text)
        .map_err(|source| ReportError::Io { path: summary_path.display().to_string(), source })?;
    files.push(summary_path);

    let reference = data.reference();
    for which in ReportFigure::ALL {
        let figure = match (which, &reference) {
            (ReportFigure::Path, Some(reference)) => path_figure(&data, reference, &chosen),
            (ReportFigure::TrackingError, Some(reference)) => error_figure(&data, reference, &chosen),
            (ReportFigure::ErrorNorm, Some(reference)) => error_norm_figure(&data, reference),
            (ReportFigure::Path | ReportFigure::TrackingError | ReportFigure::ErrorNorm, None) => continue,
            (ReportFigure::ErrorPerIteration, _) => error_per_iteration_figure(&data),
            (ReportFigure::CommandContributions, _) => contributions_figure(&data, &chosen),
            (ReportFigure::Attitude, _) => attitude_figure(&data, &chosen),
            (ReportFigure::RotorForces, _) => rotor_figure(&data, &chosen),
            (ReportFigure::LatencyHistogram, _) => latency_figure(&data),
            (ReportFigure::FeedbackLag, _) => lag_figure(&data),
            (ReportFigure::LearnerGains, _) if data.learner.is_empty() => continue,
            (ReportFigure::LearnerGains, _) => learner_figure(&data.learner),
        };
        files.extend(plot::save(&figure, &options.out_dir.join(which.stem()))?);
    }
    Ok(Report { text, files })
}

fn summary_text(rec: &Recording, source: &Path, data: &Data) -> Result<String, ReportError> {
    let mut out = String::new();
    let meta = rec.run_metadata().cloned().unwrap_or_default();
    // The file's strings, escaped for the terminal (a recording may come from anywhere).
    let get = |k: &str| meta.get(k).map_or_else(|| "?".into(), |v| escape_controls(v).into_owned());
    let _ = writeln!(out, "rlilc report: {}", source.display());
    let _ = writeln!(
        out,
        "  run: {} over {} clock, seed {}, {} iterations planned; rlilc {}, contract {}, iceoryx2 {}",
        get("method"),
        get("clock"),
        get("seed"),
        get("iterations"),
        get("rlilc_version"),
        get("contract_version"),
        get("iceoryx2_version")
    );
    match rec.incomplete() {
        None => {
            let ended =
                escape_controls(rec.summary().and_then(|s| s.get("ended")).map_or("?", String::as_str));
            let _ = writeln!(out, "  file: complete ({} chunks; recording ended by {ended})", rec.chunks);
        }
        Some(why) => {
            let _ =
                writeln!(out, "  file: INCOMPLETE: {}; everything read is reported", escape_controls(&why));
        }
    }
    let _ = writeln!(
        out,
        "  {:<20} {:>9} {:>6} {:>9} {:>9}",
        "channel", "messages", "gaps", "missing", "restarts"
    );
    let recorder = rec.summary();
    for (topic, c) in file_counts(rec)? {
        let checked = topic.rule() != rlilc_contract::gaps::GapRule::Unchecked;
        let col = |v: u64| if checked { v.to_string() } else { "-".into() };
        let _ = writeln!(
            out,
            "  {:<20} {:>9} {:>6} {:>9} {:>9}",
            topic.name(),
            c.messages,
            col(c.gaps),
            col(c.missing),
            col(c.restarts)
        );
    }
    if let Some(s) = recorder {
        let _ = writeln!(
            out,
            "  the recorder counted {} gaps ({} samples missing) while recording",
            escape_controls(s.get("gaps").map_or("?", String::as_str)),
            escape_controls(s.get("missing").map_or("?", String::as_str))
        );
    }
    if let Some(s) = &data.scenario {
        let _ = writeln!(out, "  thrust bias {:.3} N (every E_k/E_0 depends on it)", s.u1_bias_n());
    }

    let reference = data.reference();
    let _ = writeln!(
        out,
        "  iter  total error [m s]  E_k/E_0  recorded E_k    rms [m]   max [m]  settle [s]   lag [ms]"
    );
    let e0 = data.reports.first().map(|r| r.total_error_m_s).unwrap_or(0.0);
    for r in &data.reports {
        let recorded = reference
            .as_ref()
            .zip(data.flights.get(&r.iteration))
            .and_then(|(reference, f)| data.recorded_error(reference, f));
        let recorded = match recorded {
            Some(e) if e == r.total_error_m_s => "  = reported".to_string(),
            Some(e) => format!("{e:>12.4}"),
            None => "   (partial)".to_string(),
        };
        let _ = writeln!(
            out,
            "  {:>4}  {:>17.4}  {:>7.4}  {recorded}  {:>9.4}  {:>8.4}  {:>10.2}  {:>9.2}{}",
            r.iteration,
            r.total_error_m_s,
            if e0 > 0.0 { r.total_error_m_s / e0 } else { 1.0 },
            r.rms_m,
            r.max_error_m,
            r.settling_time_s,
            r.lag_ls_s * 1e3,
            if r.diverged != 0 { "  diverged: feedback only" } else { "" }
        );
    }
    if data.reports.is_empty() {
        let _ = writeln!(out, "     (no iteration reports recorded)");
    }
    if let Some(s) = &data.last_stats {
        let l = &s.loop_latency;
        let _ = writeln!(
            out,
            "  loop latency at the plant (last loop stats, {} samples): {}",
            l.count,
            l.summary_us()
        );
        if s.realtime != 0 {
            let j = &s.period_jitter;
            let _ = writeln!(
                out,
                "  realtime: {} deadline misses; period jitter p50 {:.1} us  p99 {:.1} us  max {:.1} us",
                s.deadline_misses,
                us(j.p50),
                us(j.p99),
                us(j.max)
            );
        }
    }
    let mut answer = data.answer_ns.clone();
    answer.sort_unstable();
    if !answer.is_empty() {
        let _ = writeln!(
            out,
            "  state published -> command published, {} recorded commands: p50 {:.1} us  p99 {:.1} us  max {:.1} us",
            answer.len(),
            us(metrics::nearest_rank(&answer, 0.5).unwrap_or(0)),
            us(metrics::nearest_rank(&answer, 0.99).unwrap_or(0)),
            us(*answer.last().unwrap_or(&0))
        );
    }
    if let Some(best) = data.learner.iter().max_by(|a, b| a.best_reward.total_cmp(&b.best_reward)) {
        let _ = writeln!(
            out,
            "  learner: {} evaluations recorded; best reward {:.4} at K_P {:.3}, K_D {:.3}",
            data.learner.len(),
            best.best_reward,
            best.best_kp,
            best.best_kd
        );
    }
    Ok(out)
}

fn time_axis(data: &Data, flight: &Flight, value: impl Fn(&State) -> f64) -> Vec<(f64, f64)> {
    let points: Vec<(f64, f64)> =
        flight.states.iter().flatten().map(|s| (s.sample as f64 * data.dt, value(s))).collect();
    decimate(&points, 1500)
}

/// One line of `value` over time per chosen iteration, in the iteration's colour.
fn iteration_lines(data: &Data, chosen: &[u32], value: impl Fn(&State) -> f64) -> Vec<Series> {
    chosen
        .iter()
        .enumerate()
        .map(|(i, k)| {
            Series::new(
                format!("iteration {k}"),
                color(i),
                Style::Line,
                time_axis(data, &data.flights[k], &value),
            )
        })
        .collect()
}

const AXIS_NAMES: [&str; 3] = ["x (north)", "y (east)", "z (down)"];

/// Ground truth in the viewer's axes: east, up, north (NED's y, -z, x).
fn east_up_north(p: [f64; 3]) -> [f64; 3] {
    [p[1], -p[2], p[0]]
}

/// About 1500 evenly spaced points of a path (decimation by sample index: a path's x is not
/// ordered, so [`decimate`] does not apply).
fn thin<T: Copy>(points: &[T]) -> Vec<T> {
    let step = points.len().div_ceil(1500).max(1);
    let mut out: Vec<T> = points.iter().step_by(step).copied().collect();
    if let Some(last) = points.last()
        && !(points.len() - 1).is_multiple_of(step)
    {
        out.push(*last);
    }
    out
}

fn path_figure(data: &Data, reference: &ReferenceTable, chosen: &[u32]) -> Figure {
    let reference: Vec<[f64; 3]> =
        thin(reference.points()).iter().map(|p| east_up_north(p.position_m)).collect();
    let flown: Vec<(String, Rgb, Vec<[f64; 3]>)> = chosen
        .iter()
        .enumerate()
        .map(|(i, k)| {
            let states: Vec<[f64; 3]> =
                data.flights[k].states.iter().flatten().map(|s| east_up_north(s.true_position_m)).collect();
            (format!("iteration {k}"), color(i), thin(&states))
        })
        .collect();
    // Each view: (title, x label, y label, the two coordinates of [east, up, north] it shows).
    let views = [
        ("seen from above", "east [m]", "north [m]", (0, 2)),
        ("seen from the side (looking west)", "north [m]", "height [m]", (2, 1)),
    ];
    let mut panels: Vec<Panel> = views
        .iter()
        .map(|&(title, x_label, y_label, (a, b))| {
            let mut series = vec![Series::new(
                "reference",
                (0, 0, 0),
                Style::Dashed,
                reference.iter().map(|p| (p[a], p[b])).collect(),
            )];
            for (label, c, points) in &flown {
                series.push(Series::new(
                    label.clone(),
                    *c,
                    Style::Line,
                    points.iter().map(|p| (p[a], p[b])).collect(),
                ));
            }
            Panel {
                title: title.into(),
                x_label: x_label.into(),
                y_label: y_label.into(),
                series,
                legend: a == 0,
                ..Panel::default()
            }
        })
        .collect();
    let mut series_3d =
        vec![Series3 { label: String::new(), color: (0, 0, 0), style: Style::Dashed, points: reference }];
    series_3d.extend(flown.into_iter().map(|(_, c, points)| Series3 {
        label: String::new(),
        color: c,
        style: Style::Line,
        points,
    }));
    panels.push(Panel {
        title: "in 3D".into(),
        x_label: "east [m]".into(),
        y_label: "height [m]".into(),
        z_label: "north [m]".into(),
        series_3d,
        ..Panel::default()
    });
    Figure {
        title: "Flown path against the reference (ground truth; height = -z of NED)".into(),
        panels,
        columns: 3,
        size: (1800, 620),
    }
}

fn error_figure(data: &Data, reference: &ReferenceTable, chosen: &[u32]) -> Figure {
    let panels = (0..3)
        .map(|axis| Panel {
            title: format!("{} tracking error", AXIS_NAMES[axis]),
            x_label: "t [s]".into(),
            y_label: format!("e_{} [m]", &AXIS_NAMES[axis][..1]),
            series: iteration_lines(data, chosen, |s| {
                reference.at(s.sample as usize).position_m[axis] - s.true_position_m[axis]
            }),
            legend: axis == 0,
            ..Panel::default()
        })
        .collect();
    Figure {
        title: "Tracking error e = p_d - p (ground truth)".into(),
        panels,
        columns: 1,
        size: (1100, 1000),
    }
}

/// |e|(t) of one flight [m], one value per recorded sample: (t, |p_d - p|).
fn error_norm(data: &Data, reference: &ReferenceTable, flight: &Flight) -> Vec<(f64, f64)> {
    flight
        .states
        .iter()
        .flatten()
        .map(|s| {
            let p = reference.at(s.sample as usize).position_m;
            let e: f64 = (0..3).map(|a| (p[a] - s.true_position_m[a]).powi(2)).sum();
            (s.sample as f64 * data.dt, e.sqrt())
        })
        .collect()
}

/// Time bins of the error map.
const MAP_BINS: usize = 240;

fn error_norm_figure(data: &Data, reference: &ReferenceTable) -> Figure {
    let flown: Vec<(u32, Vec<(f64, f64)>)> =
        data.flights.iter().map(|(k, flight)| (*k, error_norm(data, reference, flight))).collect();
    let last = flown.last().map_or(0, |(k, _)| *k).max(1) as f64;
    let lines: Vec<Series> = flown
        .iter()
        .map(|(k, e)| {
            let positive: Vec<(f64, f64)> = e.iter().copied().filter(|p| p.1 > 0.0).collect();
            Series::new("", viridis(*k as f64 / last), Style::Line, decimate(&positive, 800))
        })
        .collect();
    // The map: each iteration's mean |e| in each time bin, coloured by its log.
    let span = (data.horizon as f64 + 1.0) * data.dt;
    let width = span / MAP_BINS as f64;
    let mut means: Vec<(u32, usize, f64)> = Vec::new();
    for (k, e) in &flown {
        let mut sums = vec![(0.0, 0u32); MAP_BINS];
        for &(t, v) in e {
            let bin = ((t / width) as usize).min(MAP_BINS - 1);
            sums[bin].0 += v;
            sums[bin].1 += 1;
        }
        means.extend(
            sums.iter()
                .enumerate()
                .filter(|(_, (_, n))| *n > 0)
                .map(|(b, (sum, n))| (*k, b, sum / *n as f64)),
        );
    }
    let logs = || means.iter().map(|m| m.2).filter(|v| *v > 0.0).map(f64::log10);
    let (lo, hi) = (logs().fold(f64::INFINITY, f64::min), logs().fold(f64::NEG_INFINITY, f64::max));
    let (lo, hi) = if lo < hi {
        (lo, hi)
    } else if lo.is_finite() {
        (lo - 0.5, lo + 0.5)
    } else {
        (-3.0, 0.0)
    };
    let cells = means
        .iter()
        .map(|&(k, b, mean)| Cell {
            x0: b as f64 * width,
            x1: (b + 1) as f64 * width,
            y0: k as f64 - 0.5,
            y1: k as f64 + 0.5,
            t: if mean > 0.0 { (mean.log10() - lo) / (hi - lo) } else { 0.0 },
        })
        .collect();
    Figure {
        title: "Tracking error norm |e| = |p_d - p| (ground truth)".into(),
        panels: vec![
            Panel {
                title: "every iteration, log scale (colour: iteration, dark = first)".into(),
                x_label: "t [s]".into(),
                y_label: "|e| [m]".into(),
                y_scale: Scale::Log,
                series: lines,
                color_bar: Some(("iteration".into(), 0.0, last)),
                ..Panel::default()
            },
            Panel {
                title: format!("iteration x time: mean |e| over {:.2} s bins", width),
                x_label: "t [s]".into(),
                y_label: "iteration k".into(),
                cells,
                color_bar: Some(("log10 |e| [m]".into(), lo, hi)),
                ..Panel::default()
            },
        ],
        columns: 1,
        size: (1100, 1000),
    }
}

fn attitude_figure(data: &Data, chosen: &[u32]) -> Figure {
    const ANGLES: [&str; 3] = ["roll phi", "pitch theta", "yaw psi"];
    let panels = (0..3)
        .map(|axis| Panel {
            title: ANGLES[axis].into(),
            x_label: "t [s]".into(),
            y_label: format!("{} [rad]", ANGLES[axis].split(' ').nth(1).unwrap_or_default()),
            series: iteration_lines(data, chosen, |s| s.attitude_rad[axis]),
            legend: axis == 0,
            ..Panel::default()
        })
        .collect();
    Figure { title: "Attitude (ZYX Euler angles)".into(), panels, columns: 1, size: (1100, 1000) }
}

fn rotor_figure(data: &Data, chosen: &[u32]) -> Figure {
    let mut series = Vec::new();
    if let Some(k) = chosen.last() {
        for rotor in 0..4 {
            series.push(Series::new(
                format!("F{} (iteration {k})", rotor + 1),
                color(rotor),
                Style::Line,
                time_axis(data, &data.flights[k], |s| s.rotor_force_n[rotor]),
            ));
        }
    }
    let mut notes = Vec::new();
    if let Some(scenario) = &data.scenario {
        // The plant's vehicle, which clips the forces (the model's, unless `[plant]` differs).
        let vehicle = scenario.true_vehicle();
        let max = vehicle.thrust_coeff * vehicle.max_rotor_speed_rad_s.powi(2);
        let t_end = data.horizon as f64 * data.dt;
        series.push(Series::new("limits", (0, 0, 0), Style::Dashed, vec![(0.0, max), (t_end, max)]));
        series.push(Series::new("", (0, 0, 0), Style::Dashed, vec![(0.0, 0.0), (t_end, 0.0)]));
        notes.push(format!("limits: 0 and C_T w_max^2 = {max:.2} N"));
    }
    let saturated: Vec<Bar> = data
        .flights
        .iter()
        .map(|(k, flight)| Bar {
            x0: *k as f64 - 0.4,
            x1: *k as f64 + 0.4,
            top: flight.states.iter().flatten().filter(|s| s.flags & state_flags::SATURATED != 0).count()
                as f64,
        })
        .collect();
    let none = saturated.iter().all(|b| b.top == 0.0);
    Figure {
        title: "Rotor forces and saturation".into(),
        panels: vec![
            Panel {
                title: "rotor forces after clipping".into(),
                x_label: "t [s]".into(),
                y_label: "F [N]".into(),
                series,
                legend: true,
                notes,
                ..Panel::default()
            },
            Panel {
                title: "samples with a rotor force clipped, per iteration".into(),
                x_label: "iteration k".into(),
                y_label: "samples".into(),
                bars: saturated,
                notes: if none { vec!["no rotor force was clipped".into()] } else { Vec::new() },
                ..Panel::default()
            },
        ],
        columns: 1,
        size: (1100, 900),
    }
}

fn error_per_iteration_figure(data: &Data) -> Figure {
    let k = |r: &IterationReport| r.iteration as f64;
    let mut series = vec![Series::new(
        "total",
        color(0),
        Style::Line,
        data.reports.iter().map(|r| (k(r), r.total_error_m_s)).collect(),
    )];
    series.push(Series::new("", color(0), Style::Points, series[0].points.clone()));
    for axis in 0..3 {
        series.push(Series::new(
            AXIS_NAMES[axis],
            color(axis + 1),
            Style::Dashed,
            data.reports.iter().map(|r| (k(r), r.axis_error_m_s[axis])).collect(),
        ));
    }
    let notes =
        if data.reports.is_empty() { vec!["no iteration reports in the recording".into()] } else { vec![] };
    Figure {
        title: "Error per iteration".into(),
        panels: vec![Panel {
            title: "total absolute error E_k = sum |e| dt (log scale)".into(),
            x_label: "iteration k".into(),
            y_label: "E_k [m s]".into(),
            y_scale: Scale::Log,
            series,
            legend: true,
            notes,
            ..Panel::default()
        }],
        columns: 1,
        size: (1000, 600),
    }
}

fn contributions_figure(data: &Data, chosen: &[u32]) -> Figure {
    const CHANNELS: [(&str, &str); 3] = [
        ("U1 thrust", "U1 [N]"),
        ("pitch set-point theta_d", "theta_d [rad]"),
        ("roll set-point phi_d", "phi_d [rad]"),
    ];
    let panels = CHANNELS
        .iter()
        .enumerate()
        .map(|(ch, (title, unit))| {
            let mut series = Vec::new();
            for (i, k) in chosen.iter().enumerate() {
                let flight = &data.flights[k];
                let pick = |f: fn(&Command) -> [f64; 3]| -> Vec<(f64, f64)> {
                    let points: Vec<(f64, f64)> = flight
                        .commands
                        .iter()
                        .flatten()
                        .map(|c| (c.sample as f64 * data.dt, f(c)[ch]))
                        .collect();
                    decimate(&points, 1500)
                };
                series.push(Series::new(
                    format!("feedforward, iteration {k}"),
                    color(i),
                    Style::Line,
                    pick(|c| c.feedforward),
                ));
                series.push(Series::new(
                    format!("feedback, iteration {k}"),
                    color(i),
                    Style::Dashed,
                    pick(|c| c.feedback),
                ));
            }
            Panel {
                title: format!("{title}: feedforward (solid) and feedback (dashed)"),
                x_label: "t [s]".into(),
                y_label: unit.to_string(),
                series,
                legend: ch == 0,
                ..Panel::default()
            }
        })
        .collect();
    Figure {
        title: "What each part contributes to the command".into(),
        panels,
        columns: 1,
        size: (1100, 1000),
    }
}

/// Log-spaced histogram bins of `values` [us]: `(x0, x1, count)`.
fn log_histogram(values_us: &[f64], bins: usize) -> Vec<Bar> {
    let positive: Vec<f64> = values_us.iter().copied().filter(|v| *v > 0.0 && v.is_finite()).collect();
    let (Some(lo), Some(hi)) = (
        positive.iter().copied().min_by(|a, b| a.total_cmp(b)),
        positive.iter().copied().max_by(|a, b| a.total_cmp(b)),
    ) else {
        return Vec::new();
    };
    let (l0, l1) = (lo.log10(), (hi * 1.000_001).log10().max(lo.log10() + 1e-3));
    let width = (l1 - l0) / bins as f64;
    let mut counts = vec![0u64; bins];
    for v in positive {
        counts[(((v.log10() - l0) / width) as usize).min(bins - 1)] += 1;
    }
    counts
        .iter()
        .enumerate()
        .filter(|(_, c)| **c > 0)
        .map(|(i, c)| Bar {
            x0: 10f64.powf(l0 + i as f64 * width),
            x1: 10f64.powf(l0 + (i + 1) as f64 * width),
            top: *c as f64,
        })
        .collect()
}

fn latency_figure(data: &Data) -> Figure {
    let values: Vec<f64> = data.answer_ns.iter().map(|&ns| us(ns)).collect();
    let mut notes = vec![format!("{} commands; bars: state published -> command published", values.len())];
    if let Some(s) = &data.last_stats {
        let l = &s.loop_latency;
        notes.push(format!(
            "loop latency at the plant (its histogram, {} samples): p50 {:.1} us, p99 {:.1} us, p99.9 {:.1} us, max {:.1} us",
            l.count,
            us(l.p50),
            us(l.p99),
            us(l.p999),
            us(l.max)
        ));
    }
    Figure {
        title: "Loop latency".into(),
        panels: vec![Panel {
            title: "state published (plant) -> command published (controller), per command".into(),
            x_label: "latency [us] (log scale)".into(),
            y_label: "commands (log scale)".into(),
            x_scale: Scale::Log,
            y_scale: Scale::Log,
            bars: log_histogram(&values, 60),
            notes,
            ..Panel::default()
        }],
        columns: 1,
        size: (1000, 600),
    }
}

fn lag_figure(data: &Data) -> Figure {
    let k = |r: &IterationReport| r.iteration as f64;
    let ls: Vec<(f64, f64)> = data.reports.iter().map(|r| (k(r), r.lag_ls_s * 1e3)).collect();
    let xc: Vec<(f64, f64)> = data.reports.iter().map(|r| (k(r), r.lag_xcorr_s * 1e3)).collect();
    Figure {
        title: "Feedback lag per iteration".into(),
        panels: vec![Panel {
            title: "time the vehicle trails the reference (positive: lags)".into(),
            x_label: "iteration k".into(),
            y_label: "lag [ms]".into(),
            series: vec![
                Series::new("least squares", color(0), Style::Line, ls.clone()),
                Series::new("", color(0), Style::Points, ls),
                Series::new("velocity cross-correlation", color(1), Style::Dashed, xc.clone()),
                Series::new("", color(1), Style::Points, xc),
            ],
            legend: true,
            ..Panel::default()
        }],
        columns: 1,
        size: (1000, 600),
    }
}

/// The paper's view of the tuner: every evaluated gain pair, coloured by its reward; and the
/// reward of each action with the best so far.
fn learner_figure(progress: &[LearnerProgress]) -> Figure {
    let rewards: Vec<f64> = progress.iter().map(|p| p.reward).filter(|r| r.is_finite()).collect();
    let lo = rewards.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = rewards.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let (lo, hi) = if lo <= hi { (lo, hi) } else { (0.0, 1.0) };
    let span = if hi > lo { hi - lo } else { 1.0 };
    let points: Vec<(f64, f64)> = progress.iter().map(|p| (p.kp, p.kd)).collect();
    let colors = progress.iter().map(|p| viridis((p.reward - lo) / span)).collect();
    let mut series =
        vec![Series { point_colors: Some(colors), ..Series::new("", color(0), Style::Points, points) }];
    if let Some(best) = progress.iter().max_by(|a, b| a.best_reward.total_cmp(&b.best_reward)) {
        series.push(Series::new(
            format!("best: ({:.2}, {:.2}), reward {:.3}", best.best_kp, best.best_kd, best.best_reward),
            (214, 39, 40),
            Style::Points,
            vec![(best.best_kp, best.best_kd)],
        ));
    }
    // A Q-learner repeats actions on cached pairs: each message is an action, `evaluations`
    // counts the distinct flights.
    let actions = progress.len();
    let distinct = progress.iter().map(|p| p.evaluations).max().unwrap_or(0);
    let counted = if distinct as usize == actions {
        format!("{actions} evaluations")
    } else {
        format!("{actions} actions on {distinct} distinct evaluations")
    };
    let by_action: Vec<(f64, f64)> = progress
        .iter()
        .enumerate()
        .filter(|(_, p)| p.reward.is_finite())
        .map(|(i, p)| (i as f64 + 1.0, p.reward))
        .collect();
    let best_so_far: Vec<(f64, f64)> = progress
        .iter()
        .enumerate()
        .filter(|(_, p)| p.best_reward.is_finite())
        .map(|(i, p)| (i as f64 + 1.0, p.best_reward))
        .collect();
    Figure {
        title: "Learner: evaluated ILC gain pairs".into(),
        panels: vec![
            Panel {
                title: format!("{counted}, coloured by reward"),
                x_label: "K_P (norm-optimal: step beta)".into(),
                y_label: "K_D (norm-optimal: weight w)".into(),
                series,
                legend: true,
                color_bar: Some(("reward".into(), lo, hi)),
                ..Panel::default()
            },
            Panel {
                title: "reward of each action, and the best so far".into(),
                x_label: "action".into(),
                y_label: "reward".into(),
                series: vec![
                    Series::new("reward", color(0), Style::Points, by_action),
                    Series::new("best so far", color(3), Style::Line, best_so_far),
                ],
                legend: true,
                ..Panel::default()
            },
        ],
        columns: 1,
        size: (1000, 1100),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::writer::{RecordingWriter, RunInfo, WriterOptions};

    /// A recording made here, not by the pipeline: two short flights, their reports, loop stats,
    /// and (optionally) a learner's progress. Returns its bytes and the scenario.
    fn synthetic(learner_evaluations: usize) -> (Vec<u8>, Scenario) {
        let mut scenario = Scenario::default();
        scenario.trajectory.duration_s = 2.0;
        let horizon = scenario.horizon_samples();
        let reference = ReferenceTable::new(&scenario.trajectory, scenario.timing.dt_s, horizon);
        let mut meta = BTreeMap::new();
        meta.insert("clock".to_string(), "lockstep".to_string());
        let run = RunInfo {
            scenario_toml: scenario.to_toml(),
            metadata: meta,
            started_ns: 1,
            fleet: Vec::new(),
            ..RunInfo::default()
        };
        let mut file = std::io::Cursor::new(Vec::new());
        let mut w = RecordingWriter::create(&mut file, &run, WriterOptions::default()).unwrap();
        let (mut seq, mut t) = (0u64, 1_000_000u64);
        for k in 0..2u32 {
            let mut errors = Vec::new();
            for n in 0..=horizon {
                seq += 1;
                t += 10_000;
                let p = reference.at(n).position_m;
                let off = 0.1 / (k as f64 + 1.0) * (n as f64 * 0.05).sin();
                let s = State {
                    seq,
                    iteration: k,
                    sample: n as u32,
                    published_ns: t,
                    time_s: n as f64 * 0.01,
                    true_position_m: [p[0] + off, p[1] - off, p[2] + 2.0 * off],
                    flags: state_flags::GROUND_TRUTH,
                    ..State::default()
                };
                let q = s.true_position_m;
                errors.push([p[0] - q[0], p[1] - q[1], p[2] - q[2]]);
                w.write(t, &s).unwrap();
                let c = Command {
                    seq,
                    state_seq: seq,
                    state_published_ns: t,
                    received_ns: t + 1_000,
                    published_ns: t + 1_200 + (n as u64 % 7) * 300,
                    iteration: k,
                    sample: n as u32,
                    feedback: [9.0 + off, off, -off],
                    feedforward: [k as f64, 0.01 * k as f64, 0.0],
                    method: 2,
                    ..Command::default()
                };
                w.write(t + 2_000, &c).unwrap();
            }
            let (total, axis) = metrics::total_error(&errors, scenario.timing.dt_s);
            let report = IterationReport {
                iteration: k,
                total_error_m_s: total,
                axis_error_m_s: axis,
                lag_ls_s: 0.1 / (k as f64 + 1.0),
                samples: horizon as u32 + 1,
                ..IterationReport::default()
            };
            w.write(t + 3_000, &report).unwrap();
            let mut stats = LoopStats { iteration: k, ..LoopStats::default() };
            stats.loop_latency = LatencyPercentiles {
                count: 2 * (horizon as u64 + 1),
                p50: 2_000,
                p90: 2_500,
                p99: 4_000,
                p999: 9_000,
                max: 20_000,
            };
            w.write(t + 4_000, &stats).unwrap();
        }
        for i in 0..learner_evaluations {
            let (kp, kd) = (0.3 + 0.05 * (i % 6) as f64, 0.5 + 0.05 * (i / 6) as f64);
            let reward = -((kp - 0.5).powi(2) + (kd - 0.6).powi(2));
            let p = LearnerProgress {
                actions: i as u64 + 1,
                evaluations: i as u64 + 1,
                kp,
                kd,
                reward,
                best_reward: 0.0,
                best_kp: 0.5,
                best_kd: 0.6,
                ..LearnerProgress::default()
            };
            w.write(t + 10_000 + i as u64, &p).unwrap();
        }
        w.finish("end").unwrap();
        (file.into_inner(), scenario)
    }

    fn out_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("rlilc-report-test-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    fn names(files: &[PathBuf]) -> Vec<String> {
        files.iter().map(|f| f.file_name().unwrap().to_string_lossy().into_owned()).collect()
    }

    #[test]
    fn a_learner_channel_adds_the_gain_scatter() {
        let (bytes, _) = synthetic(30);
        let rec = Recording::from_bytes(&bytes).unwrap();
        let dir = out_dir("learner");
        let r = report(
            &rec,
            Path::new("synthetic.mcap"),
            &ReportOptions { iterations: None, out_dir: dir.clone() },
        )
        .unwrap();
        let files = names(&r.files);
        for figure in ReportFigure::ALL {
            for ext in ["png", "svg"] {
                let name = format!("{}.{ext}", figure.stem());
                assert!(files.contains(&name), "{name} in {files:?}");
                assert!(std::fs::metadata(dir.join(&name)).unwrap().len() > 1000, "{name}");
            }
        }
        assert!(files.contains(&"summary.txt".to_string()));
        assert!(
            r.text.contains("learner: 30 evaluations recorded; best reward 0.0000 at K_P 0.500, K_D 0.600"),
            "{}",
            r.text
        );
        let svg =
            std::fs::read_to_string(dir.join(format!("{}.svg", ReportFigure::LearnerGains.stem()))).unwrap();
        assert!(svg.contains("30 evaluations, coloured by reward") && svg.contains("reward"));
        // Both iterations recomputed from the recorded states equal the reports.
        assert_eq!(r.text.matches("= reported").count(), 2, "{}", r.text);
        assert!(r.text.contains("file: complete"), "{}", r.text);
        assert!(r.text.contains("p50 2.0 us"), "{}", r.text);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A Q-learner's progress repeats cached pairs: the figure counts actions and distinct
    /// evaluations apart (it once said "5001 evaluations" where 230 were flown).
    #[test]
    fn repeated_actions_are_not_counted_as_evaluations() {
        let progress: Vec<LearnerProgress> = (0..12u64)
            .map(|i| LearnerProgress {
                actions: i + 1,
                evaluations: i / 3 + 1,
                kp: 0.5,
                kd: (i / 3) as f64 * 0.1,
                reward: -(i as f64),
                best_reward: 0.0,
                ..LearnerProgress::default()
            })
            .collect();
        let figure = learner_figure(&progress);
        assert_eq!(figure.panels[0].title, "12 actions on 4 distinct evaluations, coloured by reward");
        assert_eq!(figure.panels[1].series[0].points.len(), 12);
    }

    /// The error map has one row per flown iteration, and its colours span its scale.
    #[test]
    fn the_error_map_covers_every_iteration() {
        let (bytes, _) = synthetic(0);
        let rec = Recording::from_bytes(&bytes).unwrap();
        let data = Data::new(&rec).unwrap();
        let figure = error_norm_figure(&data, &data.reference().unwrap());
        let map = &figure.panels[1];
        for k in [0.0, 1.0] {
            assert!(map.cells.iter().any(|c| c.y0 < k && c.y1 > k), "iteration {k}");
        }
        let ts: Vec<f64> = map.cells.iter().map(|c| c.t).collect();
        assert!(ts.iter().all(|t| (0.0..=1.0).contains(t)), "{ts:?}");
        assert!(ts.contains(&0.0) && ts.contains(&1.0));
        assert_eq!(figure.panels[0].series.len(), 2);
    }

    #[test]
    fn without_a_learner_there_is_no_scatter() {
        let (bytes, _) = synthetic(0);
        let rec = Recording::from_bytes(&bytes).unwrap();
        let dir = out_dir("no-learner");
        let r = report(
            &rec,
            Path::new("x.mcap"),
            &ReportOptions { iterations: Some(vec![1]), out_dir: dir.clone() },
        )
        .unwrap();
        assert!(!names(&r.files).iter().any(|f| f.starts_with(ReportFigure::LearnerGains.stem())));
        assert!(!r.text.contains("learner:"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn an_iteration_not_flown_is_refused() {
        let (bytes, _) = synthetic(0);
        let rec = Recording::from_bytes(&bytes).unwrap();
        let options = ReportOptions { iterations: Some(vec![0, 7]), out_dir: out_dir("refused") };
        match report(&rec, Path::new("x.mcap"), &options) {
            Err(ReportError::NoSuchIteration(7, flown)) => assert_eq!(flown, "0, 1"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_truncated_recording_is_reported_as_incomplete_with_what_it_holds() {
        let (bytes, _) = synthetic(0);
        // Cut into the summary section and the last chunks.
        let rec = Recording::from_bytes(&bytes[..bytes.len() * 2 / 3]).unwrap();
        assert!(!rec.finished);
        let dir = out_dir("truncated");
        let r = report(&rec, Path::new("x.mcap"), &ReportOptions { iterations: None, out_dir: dir.clone() })
            .unwrap();
        assert!(r.text.contains("INCOMPLETE"), "{}", r.text);
        assert!(
            r.text.contains("= reported") || r.text.contains("(no iteration reports recorded)"),
            "{}",
            r.text
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn log_histogram_covers_every_value() {
        let values = [1.0, 1.5, 2.0, 10.0, 100.0, 1000.0, 0.0, f64::NAN];
        let bars = log_histogram(&values, 12);
        assert_eq!(bars.iter().map(|b| b.top).sum::<f64>(), 6.0);
        assert!(bars.first().unwrap().x0 <= 1.0 && bars.last().unwrap().x1 >= 1000.0);
        assert!(bars.windows(2).all(|w| w[0].x1 <= w[1].x0 + 1e-9));
        assert!(log_histogram(&[0.0], 10).is_empty());
        assert_eq!(log_histogram(&[5.0, 5.0], 10).iter().map(|b| b.top).sum::<f64>(), 2.0);
    }
}
