//! Both tuners of the default scenario in the twin, on every CPU: the Bayesian search (the
//! default, 30 evaluations) and the paper's Q-learning schedule (100 episodes x 50 actions, Table
//! 2); wall time, peak memory, the evaluations and flight time each took to come within 5 % of the
//! grid search's lowest final error. The goals: under 30 s and 200 MB on 2 cores; the
//! sample-efficient tuner within 5 % of the best in at most 30 evaluations.
//!
//! `cargo bench --bench learner`

use rlilc_contract::config::{Scenario, Tuner};
use rlilc_learner::env::TwinEnv;
use rlilc_learner::qlearning;
use rlilc_learner::tuner::{self, Training};
use std::time::Instant;

/// Peak resident memory of this process so far [kB] (`VmHWM`).
fn peak_rss_kb() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

fn main() {
    let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let mut lowest = None;
    for tuner in [Tuner::Bayes, Tuner::QLearning] {
        let mut scenario = Scenario::default();
        scenario.rl.tuner = tuner;
        let rl = &scenario.rl;
        let mut env = TwinEnv::new(&scenario, threads);
        let mut training = Training::new(rl, scenario.seed);
        let started = Instant::now();
        while !training.done() {
            // The Bayesian search picks one pair per round (one vehicle), as the learner does.
            let at_once = if tuner == Tuner::Bayes { 1 } else { threads };
            training.step(&mut env, at_once).expect("the twin cannot fail");
        }
        let trained = started.elapsed();
        let (best, reward) = training.best().expect("training evaluated");
        let (kp, kd) = training.grid().gains(best);
        println!(
            "{}, {} iterations per evaluation, {threads} threads: {:.2} s, {} distinct evaluations; learned ({kp:.2}, {kd:.2}), reward {reward:.3}",
            tuner.name(),
            rl.iterations_per_evaluation,
            trained.as_secs_f64(),
            training.evaluations()
        );
        // The grid search once (it is the same for both): the lowest final error of the grid.
        let lowest = *lowest.get_or_insert_with(|| {
            let grid_started = Instant::now();
            let grid = training.grid_search(rl, &mut env, threads * 8).expect("the twin cannot fail");
            let lowest = grid.values().filter_map(tuner::final_error).fold(f64::INFINITY, f64::min);
            println!(
                "grid search ({} points): {:.2} s; lowest final error {lowest:.4} m s",
                grid.len(),
                grid_started.elapsed().as_secs_f64()
            );
            lowest
        });
        let history = training.history();
        match tuner::evaluations_to_reach(history.iter().map(|(_, s)| *s), lowest) {
            Some(n) => {
                let flights = qlearning::iterations_flown(history.iter().take(n as usize).map(|(_, s)| *s));
                println!(
                    "  within 5 % of the grid's lowest final error after {n} evaluations ({flights} flights, {:.1} h)",
                    flights as f64 * scenario.trajectory.duration_s / 3600.0
                );
            }
            None => println!("  never within 5 % of the grid's lowest final error"),
        }
    }
    match peak_rss_kb() {
        Some(kb) => println!("peak memory (VmHWM): {:.1} MB", kb as f64 / 1024.0),
        None => println!("peak memory: /proc/self/status not readable"),
    }
}
