//! The paper's Q-learning schedule (100 episodes x 50 actions, Table 2) in the twin, on every
//! CPU: wall time and peak memory. The goal: under 30 s and 200 MB on 2 cores.
//!
//! `cargo bench --bench learner`

use rlilc_contract::config::Scenario;
use rlilc_learner::env::TwinEnv;
use rlilc_learner::qlearning::Learner;
use std::time::Instant;

/// Peak resident memory of this process so far [kB] (`VmHWM`).
fn peak_rss_kb() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

fn main() {
    let scenario = Scenario::default();
    let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let mut env = TwinEnv::new(&scenario, threads);
    let mut learner = Learner::new(&scenario.rl, scenario.seed);
    let started = Instant::now();
    while !learner.done() {
        learner.run_episode(&mut env, threads).expect("the twin cannot fail");
    }
    let trained = started.elapsed();
    let (best, reward) = learner.best().expect("training took actions");
    let (kp, kd) = learner.grid().gains(best);
    let grid_started = Instant::now();
    let (optimum, optimum_reward) = learner.grid_search(&mut env, threads * 8).expect("the twin cannot fail");
    let searched = grid_started.elapsed();
    let (okp, okd) = learner.grid().gains(optimum);
    println!(
        "Q-learning, {} episodes x {} actions, {} iterations per evaluation, {threads} threads:",
        scenario.rl.episodes, scenario.rl.actions_per_episode, scenario.rl.iterations_per_evaluation
    );
    println!(
        "  {:.2} s, {} distinct evaluations for {} actions; learned ({kp:.2}, {kd:.2}), reward {reward:.3}",
        trained.as_secs_f64(),
        learner.evaluations(),
        learner.steps().len()
    );
    println!(
        "grid search (the rest of the {} points): {:.2} s; optimum ({okp:.2}, {okd:.2}), reward {optimum_reward:.3}",
        learner.grid().len(),
        searched.as_secs_f64()
    );
    match peak_rss_kb() {
        Some(kb) => println!("peak memory (VmHWM): {:.1} MB", kb as f64 / 1024.0),
        None => println!("peak memory: /proc/self/status not readable"),
    }
}
