//! `rlilc replay`: feed a recorded run's commands, open loop and sample by sample, into the
//! simulator from each iteration's recorded first state, and report how far the simulated
//! states drift from the recorded ones.
//!
//! That is how a model is compared with a flight recorded on hardware (`--noise off`: the model
//! alone). On a recording of the simulator itself it must reproduce every state exactly: the
//! process disturbance is not recorded, but it is a pure function of (seed, iteration, sample)
//! (`rlilc_contract::random`), so replay draws it again from the recording's seed
//! (`--noise recorded`, the default for recordings with ground truth).
//!
//! What was applied in each period is what the plant says it applied: the command whose `seq`
//! the next state names in `applied_command_seq` (the newest valid one it held), or, where it
//! names none, the failsafe, computed on the replayed state as the plant computes it on its own.

use anyhow::{Context, Result, bail};
use rlilc_contract::cli::{EXIT_FAILURE, EXIT_USAGE};
use rlilc_contract::config::{Noise, Scenario};
use rlilc_contract::log_line;
use rlilc_contract::wire::{Command, NO_COMMAND, State, state_flags};
use rlilc_plant::model::BodyState;
use rlilc_plant::sim::Simulator;
use rlilc_recorder::plot::{self, Figure, Panel, Series, Style};
use rlilc_recorder::read::Recording;
use std::collections::HashMap;
use std::fmt::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Options of `rlilc replay`.
#[derive(Debug, Clone, clap::Args)]
pub struct ReplayArgs {
    /// The recording (an MCAP file written by the recorder).
    #[arg(value_name = "RUN.mcap")]
    pub recording: PathBuf,

    /// Directory for residuals.csv, summary.csv and the plot. Default: <RUN>-replay beside the
    /// recording.
    #[arg(long, short, value_name = "DIR")]
    pub out: Option<PathBuf>,

    /// The disturbance and measurement noise of the replay: `recorded` draws them again from
    /// the recording's seed (reproduces a simulated run exactly), `off` replays the model alone
    /// (a flight recorded on hardware), `auto` is `recorded` when the states carry ground truth
    /// (a simulator) and `off` otherwise.
    #[arg(long, value_enum, default_value_t = NoiseMode::Auto, value_name = "MODE")]
    pub noise: NoiseMode,

    /// Replay against this scenario's vehicle instead of the one in the recording (to try a
    /// model's parameters against a flight).
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
}

/// `--noise` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum NoiseMode {
    /// `recorded` for a recording with ground truth, else `off`.
    Auto,
    /// The recording's seed and noise bounds.
    Recorded,
    /// No disturbance, no measurement noise.
    Off,
}

/// Largest absolute and RMS residual of one quantity, per axis.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct AxisStats {
    /// max |residual| per axis.
    pub max: [f64; 3],
    /// RMS of the residual per axis.
    pub rms: [f64; 3],
}

/// Simulated minus recorded, at one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Residual {
    /// Sample index.
    pub sample: u32,
    /// Its time in the iteration [s].
    pub time_s: f64,
    /// Position [m].
    pub position_m: [f64; 3],
    /// Velocity [m/s].
    pub velocity_m_s: [f64; 3],
    /// Roll, pitch, yaw [rad].
    pub attitude_rad: [f64; 3],
}

/// The replay of one recorded flight.
#[derive(Debug, Clone)]
pub struct FlightReplay {
    /// Iteration index.
    pub iteration: u32,
    /// States replayed (after the first, which the replay starts from).
    pub samples: usize,
    /// Position residual, simulated - recorded [m].
    pub position: AxisStats,
    /// Velocity residual [m/s].
    pub velocity: AxisStats,
    /// Attitude residual [rad].
    pub attitude: AxisStats,
    /// Every replayed state equals the recorded one bit for bit (positions, velocities, attitude,
    /// rates, rotor forces, measured values).
    pub exact: bool,
    /// Per replayed sample.
    pub residuals: Vec<Residual>,
    /// Why the replay of this flight stopped before its last recorded state, if it did.
    pub cut_short: Option<String>,
}

/// The recorded flights: runs of consecutive states of one iteration from sample 0, in the
/// order flown (an iteration flown twice, after a restart, is two flights).
fn flights(states: &[State]) -> Vec<&[State]> {
    let mut out = Vec::new();
    let mut start = None;
    for (i, s) in states.iter().enumerate() {
        let flying = s.flags & state_flags::IDLE == 0;
        let continues = start.is_some()
            && flying
            && s.sample != 0
            && states[i - 1].iteration == s.iteration
            && states[i - 1].sample + 1 == s.sample;
        if continues {
            continue;
        }
        if let Some(from) = start.take() {
            out.push(&states[from..i]);
        }
        if flying && s.sample == 0 {
            start = Some(i);
        }
    }
    if let Some(from) = start {
        out.push(&states[from..]);
    }
    out.into_iter().filter(|f: &&[State]| f.len() >= 2).collect()
}

/// Position and velocity the comparison uses: ground truth when the plant had it.
fn best(s: &State) -> ([f64; 3], [f64; 3]) {
    if s.flags & state_flags::GROUND_TRUTH != 0 {
        (s.true_position_m, s.true_velocity_m_s)
    } else {
        (s.measured_position_m, s.measured_velocity_m_s)
    }
}

/// Replays one flight.
pub fn replay_flight(
    scenario: &Scenario,
    flight: &[State],
    commands: &HashMap<u64, Command>,
) -> FlightReplay {
    let first = &flight[0];
    let (position_m, velocity_m_s) = best(first);
    let mut sim = Simulator::new(scenario);
    sim.reset_to(
        first.iteration,
        BodyState {
            position_m: position_m.into(),
            velocity_m_s: velocity_m_s.into(),
            attitude_rad: first.attitude_rad.into(),
            rate_rad_s: first.attitude_rate_rad_s.into(),
        },
    );
    let (mut sums, mut out) = (
        [[0.0; 3]; 3],
        FlightReplay {
            iteration: first.iteration,
            samples: 0,
            position: AxisStats::default(),
            velocity: AxisStats::default(),
            attitude: AxisStats::default(),
            exact: true,
            residuals: Vec::with_capacity(flight.len()),
            cut_short: None,
        },
    );
    let mut observed = State::default();
    sim.observe(&mut observed);
    out.exact &= same_physics(&observed, first);
    for recorded in &flight[1..] {
        let inputs = match recorded.applied_command_seq {
            NO_COMMAND => rlilc_plant::failsafe::inputs(sim.params(), &scenario.pid, sim.body()),
            seq => match commands.get(&seq) {
                Some(c) => c.inputs,
                None => {
                    out.cut_short = Some(format!(
                        "sample {}: command seq {seq} is not in the recording",
                        recorded.sample
                    ));
                    break;
                }
            },
        };
        sim.step(&inputs);
        sim.observe(&mut observed);
        out.exact &= same_physics(&observed, recorded);
        let (p, v) = best(recorded);
        let (sp, sv) = best(&observed);
        let residual = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
        let r = [residual(sp, p), residual(sv, v), residual(observed.attitude_rad, recorded.attitude_rad)];
        for (q, stats) in [&mut out.position, &mut out.velocity, &mut out.attitude].into_iter().enumerate() {
            for axis in 0..3 {
                stats.max[axis] = stats.max[axis].max(r[q][axis].abs());
                sums[q][axis] += r[q][axis] * r[q][axis];
            }
        }
        out.residuals.push(Residual {
            sample: recorded.sample,
            time_s: recorded.time_s,
            position_m: r[0],
            velocity_m_s: r[1],
            attitude_rad: r[2],
        });
        out.samples += 1;
    }
    let n = out.samples.max(1) as f64;
    for (q, stats) in [&mut out.position, &mut out.velocity, &mut out.attitude].into_iter().enumerate() {
        stats.rms = sums[q].map(|s| (s / n).sqrt());
    }
    out
}

/// The simulator's part of two states is bitwise equal (not the plant's transport and mode
/// fields: seq, stamps, applied command, stale periods, flags).
fn same_physics(a: &State, b: &State) -> bool {
    a.iteration == b.iteration
        && a.sample == b.sample
        && a.floats().map(f64::to_bits).eq(b.floats().map(f64::to_bits))
}

/// The whole replay of a recording.
#[derive(Debug)]
pub struct Replay {
    /// One per recorded flight.
    pub flights: Vec<FlightReplay>,
    /// The noise the replay drew (`recorded` or `off`).
    pub noise: &'static str,
}

/// Replays every flight of `recording` (read and decoded) under `scenario`.
pub fn replay(recording: &Recording, scenario_override: Option<Scenario>, mode: NoiseMode) -> Result<Replay> {
    let recorded_scenario = recording
        .scenario_toml()
        .context("the recording has no scenario attachment (not written by rlilc's recorder?)")?;
    let mut scenario = match scenario_override {
        Some(s) => s,
        None => Scenario::from_toml(recorded_scenario, "the recording's scenario")?,
    };
    let states: Vec<State> = recording.decode::<State>()?.into_iter().map(|t| t.value).collect();
    let commands: HashMap<u64, Command> =
        recording.decode::<Command>()?.into_iter().map(|t| (t.value.seq, t.value)).collect();
    let flights = flights(&states);
    if flights.is_empty() {
        bail!("the recording holds no flight (no states from a reset on)");
    }
    let ground_truth = states.iter().any(|s| s.flags & state_flags::GROUND_TRUTH != 0);
    let noise = match mode {
        NoiseMode::Recorded => "recorded",
        NoiseMode::Off => "off",
        NoiseMode::Auto if ground_truth => "recorded",
        NoiseMode::Auto => "off",
    };
    if noise == "off" {
        scenario.noise =
            Noise { position_m: 0.0, velocity_m_s: 0.0, accel_m_s2: 0.0, repeating_accel_m_s2: 0.0 };
    }
    let flights = flights.iter().map(|f| replay_flight(&scenario, f, &commands)).collect();
    Ok(Replay { flights, noise })
}

impl Replay {
    /// The table printed on stdout.
    pub fn render(&self, source: &Path) -> String {
        let mut out = format!(
            "rlilc replay: {} (noise {}), {} flights\n",
            source.display(),
            self.noise,
            self.flights.len()
        );
        let _ = writeln!(
            out,
            "  iter  samples  position max |sim - rec| x y z [m]        rms x y z [m]                      vel max [m/s]  att max [rad]  exact"
        );
        for f in &self.flights {
            let fmt3 = |v: [f64; 3]| format!("{:>10.3e} {:>10.3e} {:>10.3e}", v[0], v[1], v[2]);
            let _ = writeln!(
                out,
                "  {:>4}  {:>7}  {}  {}  {:>13.3e}  {:>13.3e}  {}{}",
                f.iteration,
                f.samples,
                fmt3(f.position.max),
                fmt3(f.position.rms),
                f.velocity.max.iter().copied().fold(0.0, f64::max),
                f.attitude.max.iter().copied().fold(0.0, f64::max),
                if f.exact { "yes" } else { "no" },
                f.cut_short.as_ref().map(|w| format!("  (stopped: {w})")).unwrap_or_default()
            );
        }
        if self.flights.iter().all(|f| f.exact && f.cut_short.is_none()) {
            out += "  every replayed state equals the recorded one, bit for bit\n";
        }
        out
    }

    /// Writes residuals.csv, summary.csv and the residual plot into `dir`; returns the files.
    pub fn write(&self, dir: &Path) -> Result<Vec<PathBuf>> {
        std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
        let residuals_path = dir.join("residuals.csv");
        let summary_path = dir.join("summary.csv");
        let open =
            |path: &Path| csv::Writer::from_path(path).with_context(|| format!("write {}", path.display()));
        let (mut residuals, mut summary) = (open(&residuals_path)?, open(&summary_path)?);
        for f in &self.flights {
            for r in &f.residuals {
                let (p, v, a) = (r.position_m, r.velocity_m_s, r.attitude_rad);
                residuals.serialize(ResidualRow {
                    iteration: f.iteration,
                    sample: r.sample,
                    time_s: r.time_s,
                    dx_m: p[0],
                    dy_m: p[1],
                    dz_m: p[2],
                    dvx_m_s: v[0],
                    dvy_m_s: v[1],
                    dvz_m_s: v[2],
                    droll_rad: a[0],
                    dpitch_rad: a[1],
                    dyaw_rad: a[2],
                })?;
            }
            for (quantity, stats, axes) in [
                ("position_m", f.position, ["x", "y", "z"]),
                ("velocity_m_s", f.velocity, ["x", "y", "z"]),
                ("attitude_rad", f.attitude, ["roll", "pitch", "yaw"]),
            ] {
                for (i, axis) in axes.into_iter().enumerate() {
                    summary.serialize(SummaryRow {
                        iteration: f.iteration,
                        samples: f.samples,
                        quantity,
                        axis,
                        max_abs: stats.max[i],
                        rms: stats.rms[i],
                        exact: f.exact,
                    })?;
                }
            }
        }
        residuals.flush().with_context(|| format!("write {}", residuals_path.display()))?;
        summary.flush().with_context(|| format!("write {}", summary_path.display()))?;
        let mut written = vec![residuals_path, summary_path];
        written.extend(plot::save(&self.figure(), &dir.join("residual"))?);
        Ok(written)
    }

    /// Position residual against time, one panel per axis, one line per flight.
    fn figure(&self) -> Figure {
        let panels = ["x", "y", "z"]
            .iter()
            .enumerate()
            .map(|(axis, name)| Panel {
                title: format!("{name}: simulated - recorded position"),
                x_label: "time [s]".into(),
                y_label: "residual [m]".into(),
                series: self
                    .flights
                    .iter()
                    .enumerate()
                    .map(|(k, f)| {
                        let points =
                            f.residuals.iter().map(|r| (r.time_s, r.position_m[axis])).collect::<Vec<_>>();
                        Series::new(
                            format!("iteration {}", f.iteration),
                            plot::color(k),
                            Style::Line,
                            plot::decimate(&points, 2000),
                        )
                    })
                    .collect(),
                legend: self.flights.len() <= 12,
                ..Panel::default()
            })
            .collect();
        Figure {
            title: format!("replay: open-loop model against the recording (noise {})", self.noise),
            panels,
            columns: 1,
            size: (1100, 1000),
        }
    }
}

/// Runs `rlilc replay`. Exit codes: 0 done; 1 an output could not be written; 2 the recording or
/// the scenario cannot be used.
pub fn main(args: ReplayArgs) -> ExitCode {
    let recording = match Recording::read(&args.recording) {
        Ok(r) => r,
        Err(e) => {
            log_line!("rlilc replay: {e}");
            return ExitCode::from(EXIT_USAGE);
        }
    };
    if let Some(why) = recording.incomplete() {
        log_line!("rlilc replay: {} is incomplete: {why}; replaying what it holds", args.recording.display());
    }
    let scenario = match args.scenario.as_deref().map(Scenario::from_file).transpose() {
        Ok(s) => s,
        Err(e) => {
            log_line!("rlilc replay: {e}");
            return ExitCode::from(EXIT_USAGE);
        }
    };
    let replay = match replay(&recording, scenario, args.noise) {
        Ok(r) => r,
        Err(e) => {
            log_line!("rlilc replay: {e:#}");
            return ExitCode::from(EXIT_USAGE);
        }
    };
    print!("{}", replay.render(&args.recording));
    let dir = args.out.clone().unwrap_or_else(|| {
        let stem = args
            .recording
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "run".into());
        args.recording.with_file_name(format!("{stem}-replay"))
    });
    match replay.write(&dir) {
        Ok(files) => {
            println!("  wrote {} files into {}", files.len(), dir.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            log_line!("rlilc replay: {e:#}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}

/// One line of residuals.csv: replayed minus recorded, per sample.
#[derive(Debug, serde::Serialize)]
struct ResidualRow {
    iteration: u32,
    sample: u32,
    time_s: f64,
    dx_m: f64,
    dy_m: f64,
    dz_m: f64,
    dvx_m_s: f64,
    dvy_m_s: f64,
    dvz_m_s: f64,
    droll_rad: f64,
    dpitch_rad: f64,
    dyaw_rad: f64,
}

/// One line of summary.csv: a quantity's axis over one flight.
#[derive(Debug, serde::Serialize)]
struct SummaryRow {
    iteration: u32,
    samples: usize,
    quantity: &'static str,
    axis: &'static str,
    max_abs: f64,
    rms: f64,
    exact: bool,
}

#[cfg(test)]
mod tests {
    use super::*;
    use rlilc_plant::sim::Simulator;

    /// A flight flown in-process: states as a plant publishes them, with a command per state.
    fn fly(
        scenario: &Scenario,
        samples: u32,
        failsafe_from: Option<u32>,
    ) -> (Vec<State>, HashMap<u64, Command>) {
        let mut sim = Simulator::new(scenario);
        sim.reset(3);
        let (mut states, mut commands) = (Vec::new(), HashMap::new());
        let mut s = State::default();
        sim.observe(&mut s);
        states.push(s);
        for n in 0..samples {
            let failsafe = failsafe_from.is_some_and(|f| n >= f);
            let inputs = if failsafe {
                rlilc_plant::failsafe::inputs(sim.params(), &scenario.pid, sim.body())
            } else {
                let c = Command {
                    seq: n as u64 + 1,
                    inputs: [15.0 + 0.01 * n as f64, 0.01, -0.02, 0.001],
                    ..Command::default()
                };
                commands.insert(c.seq, c);
                c.inputs
            };
            sim.step(&inputs);
            sim.observe(&mut s);
            s.applied_command_seq = if failsafe { NO_COMMAND } else { n as u64 + 1 };
            states.push(s);
        }
        (states, commands)
    }

    #[test]
    fn a_simulated_flight_is_reproduced_bit_for_bit() {
        let scenario = Scenario::default();
        let (states, commands) = fly(&scenario, 300, Some(250));
        let r = replay_flight(&scenario, &states, &commands);
        assert!(r.exact && r.cut_short.is_none());
        assert_eq!(r.samples, 300);
        assert_eq!(r.position.max, [0.0; 3]);
    }

    #[test]
    fn another_model_shows_its_residual() {
        let scenario = Scenario::default();
        let (states, commands) = fly(&scenario, 300, None);
        let mut heavier = scenario.clone();
        heavier.vehicle.mass_kg *= 1.1;
        let r = replay_flight(&heavier, &states, &commands);
        assert!(!r.exact);
        // Thrust above the weight: the heavier model climbs less (sim z - recorded z > 0).
        let dz = r.residuals.last().unwrap().position_m[2];
        assert!(dz > 0.01, "dz {dz}");
        assert!(r.position.rms[2] > 0.0 && r.position.rms[2] <= r.position.max[2]);
    }

    #[test]
    fn a_missing_command_stops_the_flight_and_says_so() {
        let scenario = Scenario::default();
        let (states, mut commands) = fly(&scenario, 50, None);
        commands.remove(&20);
        let r = replay_flight(&scenario, &states, &commands);
        assert_eq!(r.samples, 19);
        assert!(r.cut_short.unwrap().contains("command seq 20"));
    }

    #[test]
    fn flights_are_runs_from_sample_zero() {
        let s = |seq: u64, iteration: u32, sample: u32, idle: bool| State {
            seq,
            iteration,
            sample,
            flags: if idle { state_flags::IDLE } else { 0 },
            ..State::default()
        };
        let states = vec![
            s(1, 0, 0, true),
            s(2, 0, 0, false),
            s(3, 0, 1, false),
            s(4, 0, 2, false),
            s(5, 1, 0, false),
            s(6, 1, 1, false),
            // The plant restarted: iteration 1 again.
            s(1, 1, 0, false),
            s(2, 1, 1, false),
            s(3, 1, 1, true),
        ];
        let f = flights(&states);
        assert_eq!(
            f.iter().map(|f| (f[0].iteration, f.len())).collect::<Vec<_>>(),
            vec![(0, 3), (1, 2), (1, 2)]
        );
    }
}
