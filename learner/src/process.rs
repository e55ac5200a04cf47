//! The learner process: trains the Q-learning tuner (in the twin by default, or live through the
//! running pipeline), writes its results, and optionally deploys the learned gains to the
//! running controller.

use crate::env::{Environment, TwinEnv};
use crate::grid::Point;
use crate::live::{self, LiveEnv};
use crate::output::{self, BadStateFile};
use crate::progress::Progress;
use crate::qlearning::{Scored, best_of, iterations_flown};
use crate::tuner::{self, Training};
use anyhow::{Context, Result};
use rlilc_contract::cli::{Argv, EXIT_FAILURE, EXIT_USAGE, ProcessArgs};
use rlilc_contract::config::{Rl, Scenario, Tuner};
use rlilc_contract::gains_file::{GridOptimum, LearnedGains};
use rlilc_contract::log_line;
use rlilc_contract::services::{Endpoint, IpcContext, Publisher, Services};
use rlilc_contract::signals;
use rlilc_contract::wire::LearnerProgress;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// The learner: tunes the ILC gains (K_P, K_D) on flown evaluations, by Bayesian optimisation
/// (`[rl] tuner = "bayes"`, the default: `rl.budget` evaluations) or the paper's Q-learning
/// (`tuner = "q-learning"`, paper Table 2).
///
/// Writes into --out: learner-state.json (after every episode or round; --resume continues from
/// it), evaluations.csv, grid.csv (every evaluated pair; all of the grid with --grid-search),
/// q-table.csv (Q-learning) and learned-gains.toml, which `rlilc compare` and `rlilc controller
/// --gains` read.
#[derive(Debug, clap::Parser)]
#[command(name = "rlilc-learner", version, about, long_about)]
pub struct LearnerArgs {
    #[command(flatten)]
    pub common: ProcessArgs,

    /// Where evaluations are flown: `twin` (in-process, parallel, fast) or `live` (through the
    /// running controller and plant of --domain/--vehicle; with a fleet scenario, every vehicle
    /// like the first flies candidates at once).
    #[arg(long, value_enum, default_value_t = LearnerEnv::Twin, value_name = "ENV")]
    pub env: LearnerEnv,

    /// Output directory. Default: runs/<date>-<time>-<pid>.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,

    /// Continue the training saved in --out (learner-state.json) instead of starting afresh.
    /// The file is held to the scenario's bounds (gains inside [rl], one error per iteration
    /// flown, points on the grid): one outside them is refused, naming the field (exit 2). With
    /// no such file the learner says so in one line and trains afresh.
    #[arg(long)]
    pub resume: bool,

    /// When trained, send the learned gains to the running controller (it answers with the
    /// iteration from which they apply, or refuses with a reason).
    #[arg(long)]
    pub deploy: bool,

    /// After training, also evaluate every point of the grid (1,681 evaluations by default), to
    /// measure the learned gains against the fixed-gain optimum. Off by default: on a real
    /// vehicle it is days of flying.
    #[arg(long)]
    pub grid_search: bool,

    /// Evaluations run at once (twin). Default: the number of CPUs.
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,

    /// Only evaluate this pair (K_P,K_D), print the evaluation as JSON, and exit.
    #[arg(long, value_name = "KP,KD", value_parser = parse_pair)]
    pub evaluate: Option<(f64, f64)>,
}

impl LearnerArgs {
    /// The command line that parses back into these options (the launcher starts the learner
    /// with it).
    pub fn to_args(&self) -> Vec<std::ffi::OsString> {
        let Self { common, env, out, resume, deploy, grid_search, threads, evaluate } = self;
        Argv::of::<Self>()
            .common(common)
            .choice("env", Some(*env))
            .value("out", out.as_ref())
            .flag("resume", *resume)
            .flag("deploy", *deploy)
            .flag("grid_search", *grid_search)
            .value("threads", threads.map(|n| n.to_string()))
            // `{:?}` writes the shortest digits that read back as the same f64.
            .value("evaluate", evaluate.map(|(kp, kd)| format!("{kp:?},{kd:?}")))
            .into_args()
    }
}

/// `--env` values (also the launcher's `--learner-env`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LearnerEnv {
    /// Plant model and controller in-process.
    Twin,
    /// The running pipeline over iceoryx2.
    Live,
}

fn parse_pair(s: &str) -> Result<(f64, f64), String> {
    let (a, b) = s.split_once(',').ok_or("expected KP,KD, e.g. 1.0,0.0")?;
    let num = |x: &str| x.trim().parse::<f64>().map_err(|e| format!("{x:?}: {e}"));
    Ok((num(a)?, num(b)?))
}

/// The training's saved state in `--out`, written after every episode or round.
pub const LEARNER_STATE_FILE: &str = "learner-state.json";

/// Reads the training saved at `path` for `scenario` (the fleet's first vehicle's, which the
/// learner trains on); `Ok(None)` when there is none. A file that is not one, of another
/// scenario, damaged, or out of the scenario's bounds is a [`BadStateFile`] (exit 2); the
/// launcher reads it too, before anything flies.
pub fn read_state(path: &Path, scenario: &Scenario) -> Result<Option<Training>> {
    let json = match std::fs::read_to_string(path) {
        Ok(json) => json,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e).with_context(|| format!("read {}", path.display())),
    };
    let fingerprint = rlilc_contract::checksum::scenario_fingerprint(scenario);
    Ok(Some(output::decode_state(&json, &scenario.rl, fingerprint, path)?))
}

/// Entry point; maps failures to exit codes (a state file that cannot be resumed from is bad
/// input, [`EXIT_USAGE`]).
pub fn main(args: LearnerArgs) -> ExitCode {
    let (scenario, endpoint) = match args.common.start_process("learner", &[]) {
        Ok(v) => v,
        Err(code) => return code,
    };
    match run(&args, &scenario, &endpoint) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            log_line!("[learner] error: {e:#}");
            let bad_input = e.downcast_ref::<BadStateFile>().is_some();
            ExitCode::from(if bad_input { EXIT_USAGE } else { EXIT_FAILURE })
        }
    }
}

fn run(args: &LearnerArgs, fleet: &Scenario, endpoint: &Endpoint) -> Result<()> {
    // A fleet's learner trains on its first vehicle's scenario (publishing its progress on that
    // vehicle's services) and deploys the result to every vehicle.
    let vehicles = endpoint.fleet(fleet.fleet.vehicles).map_err(anyhow::Error::msg)?;
    let scenarios = fleet.fleet_scenarios()?;
    let scenario = &scenarios[0];
    let threads =
        args.threads.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1));
    let flying = evaluating_vehicles(&vehicles, &scenarios);
    let (mut env, parallel) = environment(args.env, scenario, threads, &vehicles, &flying)?;
    if let Some((kp, kd)) = args.evaluate {
        let evaluation = env.evaluate(&[(kp, kd)])?.remove(0);
        println!("{}", serde_json::to_string(&evaluation)?);
        return Ok(());
    }

    let out = args.out.clone().unwrap_or_else(rlilc_contract::cli::default_run_dir);
    std::fs::create_dir_all(&out).with_context(|| format!("create {}", out.display()))?;
    let state_path = out.join(LEARNER_STATE_FILE);
    let mut training = start_training(args.resume, &state_path, scenario)?;
    // Progress goes on the pipeline's bus too (the recorder logs it, `rlilc report` plots it).
    let node = endpoint.node("learner")?;
    let services = Services::open(&node, endpoint)?;
    let progress = ProgressPublisher { publisher: services.learner_progress.publisher()?, rl: &scenario.rl };
    log_line!(
        "[learner] {} environment ({parallel} at once): {}, {} iterations per evaluation ({} s of flight each), {} reward, from ({}, {})",
        env.name(),
        plan(&training, &scenario.rl),
        scenario.rl.iterations_per_evaluation,
        scenario.rl.iterations_per_evaluation as f64 * scenario.trajectory.duration_s,
        scenario.rl.reward.name(),
        scenario.rl.start_kp,
        scenario.rl.start_kd
    );
    // Q-learning's result is the same however many evaluations fly at once; the Bayesian
    // search's rounds are one pair per vehicle that evaluates, in the twin as live, so that the
    // twin learns what the fleet would, whatever the CPU count.
    let at_once = match &training {
        Training::QLearning(_) => parallel,
        Training::Bayes(_) => flying.len(),
    };
    let trained = train(&mut training, env.as_mut(), at_once, &state_path, scenario, &progress)?;
    if !trained {
        return Ok(());
    }
    let (gains, grid) = learned_gains(&mut training, env.as_mut(), args.grid_search, threads, scenario)?;
    write_results(&out, &training, grid.as_ref(), &gains, scenario.rl.iterations_per_evaluation)?;
    progress.send(&training, gains.kp, gains.kd, gains.reward, true)?;
    log_outcome(&training, &gains, grid.as_ref(), scenario);
    log_line!("[learner] results in {}", out.display());
    if args.deploy {
        deploy(&vehicles, gains.kp, gains.kd)?;
    }
    Ok(())
}

/// Where evaluations fly, and how many at once.
fn environment(
    env: LearnerEnv,
    scenario: &Scenario,
    threads: usize,
    vehicles: &[Endpoint],
    flying: &[Endpoint],
) -> Result<(Box<dyn Environment>, usize)> {
    Ok(match env {
        LearnerEnv::Twin => (Box::new(TwinEnv::new(scenario, threads)), threads),
        LearnerEnv::Live => {
            if flying.len() < vehicles.len() {
                log_line!(
                    "[learner] evaluating on {} of {} vehicles: the others differ from {} in more than the seed, so their evaluations would not be its",
                    flying.len(),
                    vehicles.len(),
                    vehicles[0].vehicle
                );
            }
            let live = LiveEnv::connect(flying, scenario)?;
            let parallel = live.vehicles();
            (Box::new(live), parallel)
        }
    })
}

/// The training saved at `state_path` when `resume` asks for it and there is one, else a new one.
fn start_training(resume: bool, state_path: &Path, scenario: &Scenario) -> Result<Training> {
    let rl = &scenario.rl;
    let resumed = if resume { read_state(state_path, scenario)? } else { None };
    Ok(match resumed {
        Some(training) => {
            let at = training.progress(rl);
            log_line!("[learner] resuming from {} at {} {}", state_path.display(), at.unit, at.done);
            training
        }
        None => {
            if resume {
                log_line!("[learner] --resume: no {} to resume from; training afresh", state_path.display());
            }
            Training::new(rl, scenario.seed)
        }
    })
}

/// The tuner's plan, for the start line.
fn plan(training: &Training, rl: &Rl) -> String {
    let (rows, columns) = training.grid().shape();
    match rl.tuner {
        Tuner::QLearning => format!(
            "Q-learning, {} episodes x {} actions over a grid {rows}x{columns}",
            rl.episodes, rl.actions_per_episode
        ),
        Tuner::Bayes => {
            format!("Bayesian optimisation, {} evaluations over a grid {rows}x{columns}", rl.budget)
        }
    }
}

/// The training's progress on the pipeline's `learner_progress` stream.
struct ProgressPublisher<'a> {
    publisher: Publisher<LearnerProgress>,
    rl: &'a Rl,
}

impl ProgressPublisher<'_> {
    /// One message: the pair just evaluated, its reward, and the best so far.
    fn send(&self, training: &Training, kp: f64, kd: f64, reward: f64, done: bool) -> Result<()> {
        let (best_p, best_r) = training.best().unwrap_or((training.start(), f64::NAN));
        let (best_kp, best_kd) = training.grid().gains(best_p);
        let at = training.progress(self.rl);
        self.publisher
            .send_copy(LearnerProgress {
                episode: at.done.min(u32::MAX as u64) as u32,
                episodes: at.total.min(u32::MAX as u64) as u32,
                actions: training.actions(),
                evaluations: training.evaluations(),
                kp,
                kd,
                reward,
                best_reward: best_r,
                best_kp,
                best_kd,
                done: done as u32,
                reserved: 0,
            })
            .ipc(|| "publish learner progress".into())?;
        Ok(())
    }
}

/// Trains to the end, saving the state after every part and publishing every evaluated pair.
/// `Ok(false)` when a signal stopped it (not a failure: every finished part is saved).
fn train(
    training: &mut Training,
    env: &mut dyn Environment,
    at_once: usize,
    state_path: &Path,
    scenario: &Scenario,
    progress: &ProgressPublisher<'_>,
) -> Result<bool> {
    let rl = &scenario.rl;
    let fingerprint = rlilc_contract::checksum::scenario_fingerprint(scenario);
    let at = training.progress(rl);
    let mut line = Progress::new(at.done, at.total, at.unit);
    while !training.done() {
        if signals::stop_requested() {
            let at = training.progress(rl);
            log_line!(
                "[learner] stopped on {} at {} {}; {} --resume continues from there",
                signals::describe(),
                at.unit,
                at.done,
                state_path.display()
            );
            return Ok(false);
        }
        let before = training.history().len();
        let actions_before = match &*training {
            Training::QLearning(l) => l.steps().len(),
            Training::Bayes(_) => 0,
        };
        training.step(env, at_once)?;
        output::write_atomic(state_path, &output::encode_state(training, fingerprint))
            .with_context(|| format!("save {}", state_path.display()))?;
        // One progress message per action (Q-learning) or evaluation, so the recording holds
        // every evaluated pair (the paper's scatter); sent after the part, which keeps publishing
        // out of its loop.
        match &*training {
            Training::QLearning(l) => {
                for step in &l.steps()[actions_before..] {
                    let (kp, kd) = l.grid().gains(step.to);
                    progress.send(training, kp, kd, step.reward, false)?;
                }
            }
            Training::Bayes(_) => {
                for (p, scored) in &training.history()[before..] {
                    let (kp, kd) = training.grid().gains(*p);
                    progress.send(training, kp, kd, scored.reward, false)?;
                }
            }
        }
        let best = training.best().map(|(p, r)| {
            let (kp, kd) = training.grid().gains(p);
            (kp, kd, r)
        });
        let at = training.progress(rl);
        line.update(at.done, training.evaluations(), best, flight_time_s(training, scenario));
    }
    Ok(true)
}

/// The learned gains of a finished training, and the grid search's points when asked for.
///
/// The learned gains are the best-rewarded pair the training evaluated, the start among them
/// (so never below it): for Q-learning the top of the paper's scatter of "high-value
/// parameters"; what its greedy policy alone recommends is reported beside them.
fn learned_gains(
    training: &mut Training,
    env: &mut dyn Environment,
    grid_search: bool,
    threads: usize,
    scenario: &Scenario,
) -> Result<(LearnedGains, Option<BTreeMap<Point, Scored>>)> {
    let rl = &scenario.rl;
    let (learned, reward) = training.best().context("training evaluated nothing")?;
    let (kp, kd) = training.grid().gains(learned);
    if let Training::QLearning(l) = training {
        let (greedy, greedy_reward) = l.greedy_result(env)?;
        let (greedy_kp, greedy_kd) = l.grid().gains(greedy);
        log_line!(
            "[learner] the greedy policy alone recommends ({greedy_kp:.2}, {greedy_kd:.2}), reward {greedy_reward:.3}"
        );
    }
    let grid = if grid_search {
        log_line!("[learner] grid search over {} points for comparison", training.grid().len());
        Some(training.grid_search(rl, env, threads * 8)?)
    } else {
        None
    };
    let grid_optimum = grid.as_ref().map(|grid| {
        let (best, best_reward) =
            best_of(grid.iter().map(|(p, s)| (*p, s.reward))).expect("the grid has points");
        let (gkp, gkd) = training.grid().gains(best);
        GridOptimum { kp: gkp, kd: gkd, reward: best_reward, points: grid.len() as u64 }
    });
    let history = training.history();
    let reached = tuner::evaluations_to_reach(
        history.iter().map(|(_, s)| *s),
        lowest_final_error(training, grid.as_ref()),
    );
    let gains = LearnedGains {
        kp,
        kd,
        mode: scenario.ilc.mode,
        reward,
        source: format!("{}: best-rewarded pair evaluated in training", rl.tuner.name()),
        seed: scenario.seed,
        evaluations: training.evaluations(),
        actions: training.actions(),
        flights: iterations_flown(history.iter().map(|(_, s)| *s)),
        reached_best_after: reached,
        grid_optimum,
    };
    Ok((gains, grid))
}

/// The lowest final error known: the grid search's if it ran, else the training's. "Reached
/// the best" is within 5 % of it.
fn lowest_final_error(training: &Training, grid: Option<&BTreeMap<Point, Scored>>) -> f64 {
    let known: Vec<f64> = match grid {
        Some(g) => g.values().filter_map(tuner::final_error).collect(),
        None => training.history().iter().filter_map(|(_, s)| tuner::final_error(s)).collect(),
    };
    known.into_iter().fold(f64::INFINITY, f64::min)
}

/// What the training found, in the log: the gains, the start's score, when it came near the best,
/// and the grid optimum.
fn log_outcome(
    training: &Training,
    gains: &LearnedGains,
    grid: Option<&BTreeMap<Point, Scored>>,
    scenario: &Scenario,
) {
    let rl = &scenario.rl;
    let (kp, kd, reward) = (gains.kp, gains.kd, gains.reward);
    log_line!(
        "[learner] learned ({kp:.2}, {kd:.2}), reward {reward:.3}, after {} distinct evaluations ({} iterations, {:.1} h of flight)",
        training.evaluations(),
        gains.flights,
        flight_time_s(training, scenario) / 3600.0
    );
    let start = training.start();
    if let Some(r) = training.history().iter().find(|(p, _)| *p == start).map(|(_, s)| s.reward) {
        log_line!("[learner] the start ({}, {}) scores {r:.3}", rl.start_kp, rl.start_kd);
    }
    let whose = if grid.is_some() { "the grid search's" } else { "the training's" };
    let lowest = lowest_final_error(training, grid);
    match gains.reached_best_after {
        Some(n) => {
            let iterations = iterations_flown(training.history().iter().take(n as usize).map(|(_, s)| *s));
            log_line!(
                "[learner] within 5 % of {whose} lowest final error ({lowest:.4} m s) after {n} evaluations ({:.1} h of flight)",
                iterations as f64 * scenario.trajectory.duration_s / 3600.0
            )
        }
        None => log_line!(
            "[learner] no evaluation came within 5 % of {whose} lowest final error ({lowest:.4} m s)"
        ),
    }
    if let Some(g) = &gains.grid_optimum {
        log_line!(
            "[learner] grid-search optimum ({:.2}, {:.2}) scores {:.3} over {} evaluations; the learner reached {:.0} % of it",
            g.kp,
            g.kd,
            g.reward,
            g.points,
            100.0 * reward / g.reward
        );
    }
}

/// Sends the learned gains to every vehicle's controller.
fn deploy(vehicles: &[Endpoint], kp: f64, kd: f64) -> Result<()> {
    for vehicle in vehicles {
        let response = live::deploy(vehicle, kp, kd)
            .with_context(|| format!("deploy to vehicle {}", vehicle.vehicle))?;
        let whose = if vehicles.len() > 1 {
            format!("{}'s controller", vehicle.vehicle)
        } else {
            "the controller".into()
        };
        log_line!(
            "[learner] deployed ({kp:.2}, {kd:.2}): {whose} applies them from iteration {}",
            response.applies_from_iteration
        );
    }
    Ok(())
}

/// The vehicles that fly the first vehicle's evaluations: those whose scenario is its own apart
/// from the seed (an evaluation draws its own noise, so the seed does not matter). A vehicle of
/// another mass or bias would give another evaluation of the same gains.
fn evaluating_vehicles(vehicles: &[Endpoint], scenarios: &[Scenario]) -> Vec<Endpoint> {
    let first = &scenarios[0];
    let same = |s: &Scenario| Scenario { seed: first.seed, ..s.clone() } == *first;
    vehicles.iter().zip(scenarios).filter(|(_, s)| same(s)).map(|(v, _)| v.clone()).collect()
}

/// Seconds of flight the training's evaluations took.
fn flight_time_s(training: &Training, scenario: &Scenario) -> f64 {
    let iterations = iterations_flown(training.history().iter().map(|(_, s)| *s));
    iterations as f64 * scenario.trajectory.duration_s
}

/// evaluations.csv, grid.csv (the grid search's points, or else the training's), q-table.csv
/// (Q-learning) and the learned gains.
fn write_results(
    out: &Path,
    training: &Training,
    grid: Option<&BTreeMap<Point, Scored>>,
    gains: &LearnedGains,
    iterations: u32,
) -> Result<()> {
    let history = training.history();
    let grid_csv = match grid {
        Some(g) => output::grid_csv(g.values())?,
        None => output::grid_csv(history.iter().map(|(_, s)| *s))?,
    };
    let mut files =
        vec![("evaluations.csv", output::evaluations_csv(training, iterations)?), ("grid.csv", grid_csv)];
    if let Training::QLearning(l) = training {
        files.push(("q-table.csv", output::q_table_csv(l)?));
    }
    for (name, text) in files {
        let path = out.join(name);
        output::write_atomic(&path, &text).with_context(|| format!("write {}", path.display()))?;
    }
    let path = out.join(LEARNED_GAINS_FILE);
    gains.write(&path).with_context(|| format!("write {}", path.display()))
}

/// Name of the learned-gains file in a learner's output directory.
pub const LEARNED_GAINS_FILE: &str = "learned-gains.toml";

#[cfg(test)]
mod fleet_tests {
    use super::*;

    #[test]
    fn vehicles_that_differ_in_more_than_the_seed_fly_no_evaluations() {
        let fleet = Scenario::from_toml(
            "[fleet]\nvehicles = 4\n[[fleet.vehicle]]\n[[fleet.vehicle]]\nseed = 99\n[[fleet.vehicle]]\nvehicle = { mass_kg = 1.6 }\n",
            "test",
        )
        .unwrap();
        let endpoints = Endpoint { domain: "d".into(), vehicle: "quad0".into() }.fleet(4).unwrap();
        let flying = evaluating_vehicles(&endpoints, &fleet.fleet_scenarios().unwrap());
        let ids: Vec<&str> = flying.iter().map(|e| e.vehicle.as_str()).collect();
        assert_eq!(
            ids,
            ["quad0", "quad1", "quad3"],
            "quad2 (entry 3) is heavier; quad1 has only another seed"
        );
    }
}

#[cfg(test)]
mod argv_tests {
    #[test]
    fn the_command_line_parses_back() {
        rlilc_contract::cli::assert_parses_back(
            &[
                "--env",
                "live",
                "--out",
                "o",
                "--resume",
                "--deploy",
                "--grid-search",
                "--threads",
                "3",
                "--evaluate",
                "0.1,2.5e-3",
            ],
            super::LearnerArgs::to_args,
        );
    }
}
