//! The learner process: trains the Q-learning tuner (in the twin by default, or live through the
//! running pipeline), writes its results, and optionally deploys the learned gains to the
//! running controller.

use crate::env::{Environment, TwinEnv};
use crate::live::{self, LiveEnv};
use crate::output;
use crate::progress::Progress;
use crate::qlearning::Learner;
use anyhow::{Context, Result};
use rlilc_contract::cli::{Argv, EXIT_FAILURE, ProcessArgs};
use rlilc_contract::config::Scenario;
use rlilc_contract::gains_file::{GridOptimum, LearnedGains};
use rlilc_contract::log_line;
use rlilc_contract::services::{Endpoint, IpcContext, Services};
use rlilc_contract::signals;
use rlilc_contract::wire::LearnerProgress;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// The learner: Q-learning of the ILC gains (K_P, K_D), paper Table 2.
///
/// Writes into --out: learner-state.json (after every episode; --resume continues from it),
/// q-table.csv, evaluations.csv, grid.csv (with the grid search) and learned-gains.toml, which
/// `rlilc compare` and `rlilc controller --gains` read.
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
    #[arg(long)]
    pub resume: bool,

    /// When trained, send the learned gains to the running controller (it answers with the
    /// iteration from which they apply, or refuses with a reason).
    #[arg(long)]
    pub deploy: bool,

    /// Skip the fixed-gain grid search the learned gains are compared with.
    #[arg(long)]
    pub no_grid_search: bool,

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
        let Self { common, env, out, resume, deploy, no_grid_search, threads, evaluate } = self;
        Argv::of::<Self>()
            .common(common)
            .choice("env", Some(*env))
            .value("out", out.as_ref())
            .flag("resume", *resume)
            .flag("deploy", *deploy)
            .flag("no_grid_search", *no_grid_search)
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

/// Entry point; maps failures to exit codes.
pub fn main(args: LearnerArgs) -> ExitCode {
    let (scenario, endpoint) = match args.common.start_process("learner", &[]) {
        Ok(v) => v,
        Err(code) => return code,
    };
    match run(&args, &scenario, &endpoint) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            log_line!("[learner] error: {e:#}");
            ExitCode::from(EXIT_FAILURE)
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
    let (mut env, parallel): (Box<dyn Environment>, usize) = match args.env {
        LearnerEnv::Twin => (Box::new(TwinEnv::new(scenario, threads)), threads),
        LearnerEnv::Live => {
            let flying = evaluating_vehicles(&vehicles, &scenarios);
            if flying.len() < vehicles.len() {
                log_line!(
                    "[learner] evaluating on {} of {} vehicles: the others differ from {} in more than the seed, so their evaluations would not be its",
                    flying.len(),
                    vehicles.len(),
                    vehicles[0].vehicle
                );
            }
            let live = LiveEnv::connect(&flying, scenario)?;
            let parallel = live.vehicles();
            (Box::new(live), parallel)
        }
    };
    if let Some((kp, kd)) = args.evaluate {
        let evaluation = env.evaluate(&[(kp, kd)])?.remove(0);
        println!("{}", serde_json::to_string(&evaluation)?);
        return Ok(());
    }

    let out = args.out.clone().unwrap_or_else(rlilc_contract::cli::default_run_dir);
    std::fs::create_dir_all(&out).with_context(|| format!("create {}", out.display()))?;
    let state_path = out.join("learner-state.json");
    let rl = &scenario.rl;
    let fingerprint = rlilc_contract::checksum::scenario_fingerprint(scenario);
    let mut learner = if args.resume && state_path.exists() {
        let json =
            std::fs::read_to_string(&state_path).with_context(|| format!("read {}", state_path.display()))?;
        let learner = output::decode_state(&json, rl, fingerprint, &state_path)
            .map_err(anyhow::Error::msg)
            .context("resume")?;
        log_line!("[learner] resuming from {} at episode {}", state_path.display(), learner.episode());
        learner
    } else {
        Learner::new(rl, scenario.seed)
    };

    // Progress goes on the pipeline's bus too (the recorder logs it, `rlilc report` plots it).
    let node = endpoint.node("learner")?;
    let services = Services::open(&node, endpoint)?;
    let progress_pub = services.learner_progress.publisher()?;
    let publish = |learner: &Learner, kp: f64, kd: f64, reward: f64, done: bool| -> Result<()> {
        let (best_p, best_r) = learner.best().unwrap_or((learner.start(), f64::NAN));
        let (best_kp, best_kd) = learner.grid().gains(best_p);
        progress_pub
            .send_copy(LearnerProgress {
                episode: learner.episode(),
                episodes: rl.episodes,
                actions: learner.steps().len() as u64,
                evaluations: learner.evaluations(),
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
    };

    log_line!(
        "[learner] {} environment ({parallel} at once): {} episodes x {} actions, {} iterations per evaluation, {} reward, grid {}x{} from ({}, {})",
        env.name(),
        rl.episodes,
        rl.actions_per_episode,
        rl.iterations_per_evaluation,
        match rl.reward {
            rlilc_contract::config::RewardKind::Paper => "paper",
            rlilc_contract::config::RewardKind::Bounded => "bounded",
            rlilc_contract::config::RewardKind::Outcome => "outcome",
        },
        learner.grid().shape().0,
        learner.grid().shape().1,
        rl.start_kp,
        rl.start_kd
    );
    let mut progress = Progress::new(learner.episode(), rl.episodes);
    while !learner.done() {
        if signals::stop_requested() {
            // Stopped as asked, with every finished episode saved: not a failure.
            log_line!(
                "[learner] stopped on {} at episode {}; {} --resume continues from there",
                signals::describe(),
                learner.episode(),
                state_path.display()
            );
            return Ok(());
        }
        let before = learner.steps().len();
        learner.run_episode(env.as_mut(), parallel)?;
        output::write_atomic(&state_path, &output::encode_state(&learner, fingerprint))
            .with_context(|| format!("save {}", state_path.display()))?;
        // One progress message per action, so the recording holds every evaluated pair (the
        // paper's scatter); sent after the episode, which keeps publishing out of its loop.
        for step in &learner.steps()[before..] {
            let (kp, kd) = learner.grid().gains(step.to);
            publish(&learner, kp, kd, step.reward, false)?;
        }
        let best = learner.best().map(|(p, r)| {
            let (kp, kd) = learner.grid().gains(p);
            (kp, kd, r)
        });
        progress.update(learner.episode(), learner.evaluations(), best);
    }

    // The learned gains are the best-rewarded pair the training evaluated: the top of the
    // paper's scatter of "high-value parameters". What the greedy policy alone recommends is
    // reported beside them.
    let (learned, reward) = learner.best().expect("training took at least one action");
    let (kp, kd) = learner.grid().gains(learned);
    let (greedy, greedy_reward) = learner.greedy_result(env.as_mut())?;
    let (greedy_kp, greedy_kd) = learner.grid().gains(greedy);
    let paper = learner.grid().nearest(rl.start_kp, rl.start_kd);
    let grid_optimum = if args.no_grid_search {
        None
    } else {
        log_line!("[learner] grid search over {} points for comparison", learner.grid().len());
        let (best, best_reward) = learner.grid_search(env.as_mut(), threads * 8)?;
        let (gkp, gkd) = learner.grid().gains(best);
        Some(GridOptimum { kp: gkp, kd: gkd, reward: best_reward, points: learner.grid().len() as u64 })
    };
    let gains = LearnedGains {
        kp,
        kd,
        mode: scenario.ilc.mode,
        reward,
        source: "q-learning: best-rewarded pair evaluated in training".into(),
        seed: scenario.seed,
        evaluations: learner.evaluations(),
        actions: learner.steps().len() as u64,
        grid_optimum: grid_optimum.clone(),
    };
    write_results(&out, &learner, &gains, rl.iterations_per_evaluation)?;
    publish(&learner, kp, kd, reward, true)?;

    let paper_reward = learner.cache().get(&paper).map(|s| s.reward);
    log_line!(
        "[learner] learned ({kp:.2}, {kd:.2}), reward {reward:.3}, after {} actions and {} distinct evaluations",
        learner.steps().len(),
        learner.evaluations()
    );
    log_line!(
        "[learner] the greedy policy alone recommends ({greedy_kp:.2}, {greedy_kd:.2}), reward {greedy_reward:.3}"
    );
    if let Some(r) = paper_reward {
        log_line!("[learner] the start ({}, {}) scores {r:.3}", rl.start_kp, rl.start_kd);
    }
    if let Some(g) = &grid_optimum {
        log_line!(
            "[learner] grid-search optimum ({:.2}, {:.2}) scores {:.3} over {} evaluations; Q-learning reached {:.0} % of it",
            g.kp,
            g.kd,
            g.reward,
            g.points,
            100.0 * reward / g.reward
        );
    }
    log_line!("[learner] results in {}", out.display());

    if args.deploy {
        for vehicle in &vehicles {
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

fn write_results(out: &Path, learner: &Learner, gains: &LearnedGains, iterations: u32) -> Result<()> {
    let files = [
        ("q-table.csv", output::q_table_csv(learner)?),
        ("evaluations.csv", output::evaluations_csv(learner, iterations)?),
        ("grid.csv", output::grid_csv(learner)?),
    ];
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
                "--no-grid-search",
                "--threads",
                "3",
                "--evaluate",
                "0.1,2.5e-3",
            ],
            super::LearnerArgs::to_args,
        );
    }
}
