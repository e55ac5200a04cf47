//! `rlilc compare --suite mismatch`: every law on plants that are not the controller's model.
//!
//! Each case is a trajectory flown by a true vehicle that differs from `[vehicle]` in one term
//! (`[plant]`, `[air]`); the controller keeps the nominal model. Every row flies the case's
//! selection seeds (the scenario's seed, +1, ...) and a held-out set of as many seeds after them;
//! the best fixed gain pair of a small grid is chosen on the selection seeds and reported on the
//! held-out ones, so it is not scored on the noise it was picked for. Each learning row carries the
//! convergence certificate of its gains on the case's true vehicle (`Certificate::on`), and the
//! suite counts the runs the certificate said contract but that grew. `docs/RESULTS.md` reads the
//! table.

use anyhow::{Context, Result, bail};
use rlilc_contract::config::{
    IlcMode, PAPER_LEARNING_GAINS, Plant, Scenario, ThrustBias, TrajectoryKind, Tuner,
};
use rlilc_contract::log_line;
use rlilc_contract::metrics::MetricDetail;
use rlilc_contract::wire::Method;
use rlilc_controller::model::LinearPlant;
use rlilc_learner::tuner::{self, Training};
use rlilc_twin::Certificate;
use std::fmt::Write as _;
use std::sync::atomic::{AtomicUsize, Ordering};

/// A trajectory and a true vehicle.
#[derive(Debug, Clone)]
pub struct Case {
    /// "circle, inertia x3".
    pub name: String,
    /// The scenario: `[vehicle]` the model, `[plant]` and `[air]` the truth.
    pub scenario: Scenario,
}

/// One law of a case.
#[derive(Debug, Clone)]
struct Law {
    key: &'static str,
    scenario: Scenario,
    iterations: u32,
}

/// The gain pairs (beta, w) of the norm-optimal law the best fixed pair is chosen from.
const GRID: [(f64, f64); 12] = [
    (0.25, 0.0),
    (0.5, 0.0),
    (0.75, 0.0),
    (1.0, 0.0),
    (0.25, 0.05),
    (0.5, 0.05),
    (1.0, 0.05),
    (0.5, 0.2),
    (1.0, 0.2),
    (1.0, 0.5),
    (0.5, 0.5),
    (0.25, 0.2),
];

/// The trajectories: the paper's landing, a hover with the paper's thrust bias, the circle, and a
/// figure-eight with a 10 s lap (its lateral part at twice the lap frequency: 4 m/s^2, 22 degrees
/// of tilt, within the 0.6 rad limit; a 6 s lap needs 11 m/s^2, beyond it, and no linear
/// certificate holds where the tilt saturates).
fn trajectories(base: &Scenario) -> Vec<(&'static str, Scenario)> {
    let with = |kind: TrajectoryKind, edit: &dyn Fn(&mut Scenario)| {
        let mut s = base.clone();
        s.trajectory.kind = kind;
        edit(&mut s);
        s
    };
    vec![
        ("landing", with(TrajectoryKind::Landing, &|_| {})),
        ("hover", with(TrajectoryKind::Hover, &|s| s.pid.u1_bias = ThrustBias::Paper)),
        ("circle", with(TrajectoryKind::Circle, &|_| {})),
        ("figure-eight 10 s", with(TrajectoryKind::FigureEight, &|s| s.trajectory.lap_period_s = 10.0)),
    ]
}

/// The true vehicles: each differs from the model in one term.
fn plants(model: &Scenario) -> Vec<(&'static str, Plant, Option<rlilc_contract::config::Air>)> {
    let v = &model.vehicle;
    let plant = |edit: &dyn Fn(&mut Plant)| {
        let mut p = Plant::default();
        edit(&mut p);
        p
    };
    let drag = |p: &mut Plant| {
        p.frame_drag_n_s_m = [0.3, 0.3, 0.3];
        p.rotor_drag_s_m = 0.01;
    };
    let gusty = rlilc_contract::config::Air {
        wind_m_s: [3.0, 0.0, 0.0],
        gust_m_s: 1.0,
        gust_time_constant_s: 2.0,
        gust_repeating_fraction: 0.5,
    };
    vec![
        ("the model", Plant::default(), None),
        ("mass x0.8", plant(&|p| p.mass_kg = Some(v.mass_kg * 0.8)), None),
        ("mass x1.25", plant(&|p| p.mass_kg = Some(v.mass_kg * 1.25)), None),
        (
            "inertia x1.5",
            plant(&|p| {
                p.jxx_kg_m2 = Some(v.jxx_kg_m2 * 1.5);
                p.jyy_kg_m2 = Some(v.jyy_kg_m2 * 1.5);
            }),
            None,
        ),
        (
            "inertia x3",
            plant(&|p| {
                p.jxx_kg_m2 = Some(v.jxx_kg_m2 * 3.0);
                p.jyy_kg_m2 = Some(v.jyy_kg_m2 * 3.0);
            }),
            None,
        ),
        ("motor lag 50 ms", plant(&|p| p.motor_time_constant_s = Some(0.05)), None),
        ("delay 40 ms", plant(&|p| p.command_delay_s = Some(0.04)), None),
        ("delay 80 ms", plant(&|p| p.command_delay_s = Some(0.08)), None),
        ("delay 120 ms", plant(&|p| p.command_delay_s = Some(0.12)), None),
        ("drag", plant(&drag), None),
        ("wind 3 m/s, gusts 1 m/s", plant(&drag), Some(gusty)),
    ]
}

/// Every case of the suite.
pub fn cases(base: &Scenario) -> Result<Vec<Case>> {
    let mut out = Vec::new();
    for (trajectory, s) in trajectories(base) {
        for (name, plant, air) in plants(&s) {
            let mut scenario = s.clone();
            scenario.plant = plant;
            scenario.air = air.unwrap_or_default();
            scenario.validate().map_err(|e| anyhow::anyhow!("suite case {trajectory}, {name}: {e}"))?;
            out.push(Case { name: format!("{trajectory}, {name}"), scenario });
        }
    }
    Ok(out)
}

/// The laws flown on each case. `pid-i` is the practitioner's PID
/// ([`rlilc_contract::config::Pid::with_integral_action`]), `smc-i` the sliding mode with
/// integral action on its surface ([`rlilc_contract::config::Smc::with_integral_action`]); `smc`
/// is the paper's, with the boundary layer of `compare`'s best sliding-mode row.
fn laws(case: &Scenario, iterations: u32) -> Vec<Law> {
    let feedback = |method: Method, integral: bool| {
        let mut s = case.clone();
        s.run.method = method;
        s.smc.switching = rlilc_contract::config::Switching::BoundaryLayer;
        if integral {
            s.pid = s.pid.with_integral_action();
            s.smc = s.smc.with_integral_action();
        }
        s
    };
    let ilc = |mode: IlcMode, kp: f64, kd: f64, identify: bool| {
        let mut s = crate::compare::learning_law(case, mode, kp, kd);
        s.ilc.identify_delay = identify;
        s
    };
    let (pkp, pkd) = PAPER_LEARNING_GAINS;
    vec![
        Law { key: "pid", scenario: feedback(Method::Pid, false), iterations: 5 },
        Law { key: "pid-i", scenario: feedback(Method::Pid, true), iterations: 5 },
        Law { key: "smc", scenario: feedback(Method::Smc, false), iterations: 5 },
        Law { key: "smc-i", scenario: feedback(Method::Smc, true), iterations: 5 },
        Law { key: "pd-ilc", scenario: ilc(IlcMode::Normalized, pkp, pkd, false), iterations },
        Law { key: "ilc", scenario: ilc(case.ilc.mode, case.ilc.kp, case.ilc.kd, false), iterations },
        Law { key: "ilc-id", scenario: ilc(case.ilc.mode, case.ilc.kp, case.ilc.kd, true), iterations },
    ]
}

/// Total errors of each iteration of `law` at `seed` [m s], and the delay it identified.
fn fly(law: &Law, seed: u64) -> (Vec<f64>, Option<usize>) {
    let mut s = law.scenario.clone();
    s.seed = seed;
    let mut twin = rlilc_twin::Twin::new(&s, MetricDetail::Basic);
    let errors = (0..law.iterations).map(|_| twin.fly_iteration().report.total_error_m_s).collect();
    (errors, twin.controller().identified_delay())
}

/// A run grew: its last error is not finite, or half as large again as the smallest it reached
/// after the first iteration (noise moves a settled run's error by a few percent, not by half).
fn grew(errors: &[f64]) -> bool {
    let last = *errors.last().expect("at least one iteration");
    let least = errors.iter().skip(1).copied().fold(f64::INFINITY, f64::min);
    !last.is_finite() || errors.len() > 2 && last > 1.5 * least
}

/// One row of the table.
#[derive(Debug, Clone)]
struct Cell {
    /// Mean final error over the seeds [m s].
    last: f64,
    /// Seeds whose run grew.
    grew: usize,
    /// The certificate on the true vehicle said it contracts.
    certified: Option<bool>,
}

/// What the suite measured.
#[derive(Debug)]
pub struct SuiteResult {
    cases: Vec<String>,
    keys: Vec<&'static str>,
    /// `cells[case][law]`: the laws of [`laws`], then the best fixed pair and the learned gains.
    cells: Vec<Vec<Cell>>,
    best_pairs: Vec<(f64, f64)>,
    /// Per case, what each tuner of [`TUNERS`] learned.
    learned: Vec<Vec<Learned>>,
    identified: Vec<Option<usize>>,
    seeds: u64,
    /// Runs a certificate said contract but that grew, of those certified.
    false_contracts: usize,
}

/// The tuners of the learning rows, with their keys: the default (Bayesian optimisation) and the
/// paper's Q-learning, both with the scenario's reward and evaluation length.
const TUNERS: [(&str, Tuner); 2] = [("rl-ilc", Tuner::Bayes), ("q-learning", Tuner::QLearning)];

/// Runs the suite over `seeds` selection and `seeds` held-out seeds.
pub fn run(base: &Scenario, seeds: u64, iterations: u32, threads: usize) -> Result<SuiteResult> {
    if !(1..=100).contains(&seeds) {
        bail!("--seeds must lie in [1, 100] for the suite, got {seeds}");
    }
    let cases = cases(base)?;
    let laws: Vec<Vec<Law>> = cases.iter().map(|c| laws(&c.scenario, iterations)).collect();
    let seeds_of = |range: std::ops::Range<u64>| range.map(|k| base.seed.wrapping_add(k)).collect::<Vec<_>>();
    let plan = Plan { selection: seeds_of(0..seeds), held_out: seeds_of(seeds..2 * seeds), iterations };
    let started = std::time::Instant::now();
    let mut stage = fly_laws_and_grid(&cases, &laws, &plan, threads, started);
    // Stage 2: the tuners on each case, in the twin of its true vehicle (what live learning on
    // that vehicle would see); then each case's best pair and learned gains on the held-out seeds.
    log_line!(
        "[suite] certified; training the tuners on each case ({:.1} s)",
        started.elapsed().as_secs_f64()
    );
    let trainings: Vec<(usize, Tuner)> =
        (0..cases.len()).flat_map(|c| TUNERS.iter().map(move |&(_, t)| (c, t))).collect();
    let learned = parallel(&trainings, threads, |&(c, tuner)| learn(&cases[c].scenario, tuner))
        .into_iter()
        .collect::<Result<Vec<_>>>()?;
    let learned: Vec<Vec<Learned>> = learned.chunks(TUNERS.len()).map(<[Learned]>::to_vec).collect();
    let mut second: Vec<(Law, u64)> = Vec::new();
    for (c, case) in cases.iter().enumerate() {
        let mut laws = vec![plan.grid_law(case, stage.best_pairs[c])];
        for (t, &(key, _)) in TUNERS.iter().enumerate() {
            laws.push(Law { key, ..plan.grid_law(case, learned[c][t].gains) });
        }
        for law in laws {
            second.extend(plan.held_out.iter().map(|&s| (law.clone(), s)));
        }
    }
    log_line!(
        "[suite] flying the best pairs and the learned gains ({:.1} s)",
        started.elapsed().as_secs_f64()
    );
    let flown = parallel(&second, threads, |(law, seed)| fly(law, *seed));
    // Per case, in case order: the best pair, then each tuner's gains.
    for (k, runs) in flown.chunks(plan.held_out.len()).enumerate() {
        let (c, law) = (k / (1 + TUNERS.len()), &second[k * plan.held_out.len()].0);
        stage.cells[c].push(score(law, &cases[c], runs, &mut stage.false_contracts));
    }
    let mut keys: Vec<&'static str> = laws[0].iter().map(|l| l.key).collect();
    keys.push("best-fixed");
    keys.extend(TUNERS.iter().map(|(key, _)| *key));
    Ok(SuiteResult {
        cases: cases.into_iter().map(|c| c.name).collect(),
        keys,
        cells: stage.cells,
        best_pairs: stage.best_pairs,
        learned,
        identified: stage.identified,
        seeds: plan.selection.len() as u64,
        false_contracts: stage.false_contracts,
    })
}

/// What the suite flies each law with: the grid's pairs are chosen on the `selection` seeds,
/// every row is scored on the `held_out` ones, learning laws fly `iterations`.
struct Plan {
    selection: Vec<u64>,
    held_out: Vec<u64>,
    iterations: u32,
}

impl Plan {
    /// The norm-optimal law at a fixed pair of the grid.
    fn grid_law(&self, case: &Case, (kp, kd): (f64, f64)) -> Law {
        Law {
            key: "best-fixed",
            scenario: crate::compare::learning_law(&case.scenario, case.scenario.ilc.mode, kp, kd),
            iterations: self.iterations,
        }
    }
}

/// What stage 1 found: each case's cells of the fixed laws, its best grid pair, the delay
/// `ilc-id` identified, and the false contracts so far.
struct StageOne {
    cells: Vec<Vec<Cell>>,
    best_pairs: Vec<(f64, f64)>,
    identified: Vec<Option<usize>>,
    false_contracts: usize,
}

/// Stage 1: every law on the held-out seeds, and every grid pair on the selection seeds.
fn fly_laws_and_grid(
    cases: &[Case],
    laws: &[Vec<Law>],
    plan: &Plan,
    threads: usize,
    started: std::time::Instant,
) -> StageOne {
    let (selection, held_out) = (&plan.selection, &plan.held_out);
    let mut jobs: Vec<(Law, u64)> = Vec::new();
    for (c, case) in cases.iter().enumerate() {
        for law in &laws[c] {
            jobs.extend(held_out.iter().map(|&s| (law.clone(), s)));
        }
        for &pair in &GRID {
            jobs.extend(selection.iter().map(|&s| (plan.grid_law(case, pair), s)));
        }
    }
    let results = parallel(&jobs, threads, |(law, seed)| fly(law, *seed));
    log_line!(
        "[suite] {} flights series in {:.1} s; certifying",
        jobs.len(),
        started.elapsed().as_secs_f64()
    );
    let per_case = laws[0].len() * held_out.len() + GRID.len() * selection.len();
    let mut stage =
        StageOne { cells: Vec::new(), best_pairs: Vec::new(), identified: Vec::new(), false_contracts: 0 };
    for (c, case) in cases.iter().enumerate() {
        let chunk = &results[c * per_case..(c + 1) * per_case];
        let (flown, grid) = chunk.split_at(laws[0].len() * held_out.len());
        let mut row = Vec::new();
        for (l, law) in laws[c].iter().enumerate() {
            let runs = &flown[l * held_out.len()..(l + 1) * held_out.len()];
            if law.key == "ilc-id" {
                stage.identified.push(runs[0].1);
            }
            row.push(score(law, case, runs, &mut stage.false_contracts));
        }
        let best = GRID
            .iter()
            .enumerate()
            .map(|(g, &pair)| (pair, mean_last(&grid[g * selection.len()..(g + 1) * selection.len()])))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .expect("a grid")
            .0;
        stage.best_pairs.push(best);
        stage.cells.push(row);
    }
    stage
}

/// A law's cell from its held-out runs; a run that grew under gains certified to contract on the
/// case's true vehicle is a false contract, added to `false_contracts`.
fn score(law: &Law, case: &Case, runs: &[(Vec<f64>, Option<usize>)], false_contracts: &mut usize) -> Cell {
    let certified = (law.scenario.run.method == Method::Ilc).then(|| certify(law, &case.scenario, runs[0].1));
    let grown = runs.iter().filter(|(e, _)| grew(e)).count();
    if certified == Some(true) {
        *false_contracts += grown;
    }
    Cell { last: mean_last(runs), grew: grown, certified }
}

/// The certificate of `law`'s gains on the case's true vehicle: true when it proves convergence.
/// A law that identified its delay (`identified`, in the first held-out run) is certified with
/// the model it rebuilt.
fn certify(law: &Law, case: &Scenario, identified: Option<usize>) -> bool {
    let mut model = law.scenario.clone();
    if let Some(d) = identified.filter(|_| model.ilc.identify_delay) {
        model.vehicle.command_delay_s = d as f64 * model.timing.dt_s;
    }
    model.plant = Plant::default();
    Certificate::on(&model, &LinearPlant::of(&model, &case.plant)).monotone()
}

fn mean_last(runs: &[(Vec<f64>, Option<usize>)]) -> f64 {
    runs.iter().map(|(e, _)| *e.last().expect("iterations")).sum::<f64>() / runs.len() as f64
}

/// `f` of every item, spread over `threads` workers, in the items' order.
fn parallel<T: Sync, R: Send>(items: &[T], threads: usize, f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let next = AtomicUsize::new(0);
    let done: Vec<Vec<(usize, R)>> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads.max(1))
            .map(|_| {
                scope.spawn(|| {
                    let mut done = Vec::new();
                    loop {
                        let j = next.fetch_add(1, Ordering::Relaxed);
                        let Some(item) = items.get(j) else { break };
                        done.push((j, f(item)));
                    }
                    done
                })
            })
            .collect();
        workers.into_iter().map(|w| w.join().expect("a suite worker panicked")).collect()
    });
    let mut out: Vec<Option<R>> = (0..items.len()).map(|_| None).collect();
    for (j, r) in done.into_iter().flatten() {
        out[j] = Some(r);
    }
    out.into_iter().map(|r| r.expect("every item ran")).collect()
}

/// What a tuner learned on a case.
#[derive(Debug, Clone, Copy)]
struct Learned {
    gains: (f64, f64),
    /// Distinct evaluations it flew.
    evaluations: u64,
    /// Evaluations until one ended within 5 % of the lowest final error it found.
    reached: Option<u64>,
}

/// `tuner` on `case` in the twin (its true vehicle: what live learning on that vehicle would
/// see), one thread: the best-rewarded pair it evaluated, as the main job deploys.
fn learn(case: &Scenario, tuner: Tuner) -> Result<Learned> {
    let mut rl = case.rl.clone();
    rl.tuner = tuner;
    let mut env = rlilc_learner::env::TwinEnv::new(&Scenario { rl: rl.clone(), ..case.clone() }, 1);
    let mut training = Training::new(&rl, case.seed);
    while !training.done() {
        training.step(&mut env, 1)?;
    }
    let (point, _) = training.best().context("the tuner evaluated nothing")?;
    let history = training.history();
    let lowest = history.iter().filter_map(|(_, s)| tuner::final_error(s)).fold(f64::INFINITY, f64::min);
    let reached = tuner::evaluations_to_reach(history.iter().map(|(_, s)| *s), lowest);
    Ok(Learned { gains: training.grid().gains(point), evaluations: training.evaluations(), reached })
}

impl SuiteResult {
    /// The table: final error per case and law (mean over the held-out seeds), with a mark for
    /// runs that grew and for gains the certificate on the true vehicle does not prove.
    pub fn render(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(
            out,
            "mismatch suite: final error [m s], mean of {} held-out seeds; best fixed pair chosen on {} other seeds",
            self.seeds, self.seeds
        );
        let _ = writeln!(
            out,
            "  ^ = some runs grew;  ? = the certificate on the true vehicle does not prove convergence"
        );
        let _ = write!(out, "{:<42}", "case");
        for k in &self.keys {
            let _ = write!(out, "{k:>11}");
        }
        let _ = write!(out, "  {:>12}", "best pair");
        for (key, _) in TUNERS {
            let _ = write!(out, " {:>12} {:>5}", key, "evals");
        }
        let _ = writeln!(out, " {:>6}", "delay");
        for (c, name) in self.cases.iter().enumerate() {
            let _ = write!(out, "{name:<42}");
            for cell in &self.cells[c] {
                let mark = format!(
                    "{}{}",
                    if cell.grew > 0 { "^" } else { "" },
                    if cell.certified == Some(false) { "?" } else { "" }
                );
                if cell.last.is_finite() && cell.last >= 1e5 {
                    // The unstable cases: their size, not their digits.
                    let _ = write!(out, "{:>9.2e}{:<2}", cell.last, mark);
                } else if cell.last.is_finite() {
                    let _ = write!(out, "{:>9.3}{:<2}", cell.last, mark);
                } else {
                    // A seed whose vehicle left every bound: no mean to show.
                    let _ = write!(out, "{:>9}{:<2}", "unbounded", mark);
                }
            }
            let (b, w) = self.best_pairs[c];
            let _ = write!(out, "  {:>12}", format!("({b:.2}, {w:.2})"));
            for learned in &self.learned[c] {
                let (lb, lw) = learned.gains;
                let _ = write!(out, " {:>12} {:>5}", format!("({lb:.2}, {lw:.2})"), learned.evaluations);
            }
            let delay = self.identified[c].map_or("-".to_string(), |d| format!("{d}"));
            let _ = writeln!(out, " {delay:>6}");
        }
        for (t, (key, tuner)) in TUNERS.iter().enumerate() {
            let n = self.learned.len().max(1) as f64;
            let evaluations: u64 = self.learned.iter().map(|l| l[t].evaluations).sum();
            let reached: Vec<u64> = self.learned.iter().filter_map(|l| l[t].reached).collect();
            let (met, goal) = self.goals(key);
            let _ = writeln!(
                out,
                "{key} ({}): {:.0} evaluations per case on average, its own best reached after {:.1}; \
                 goal met on {met} of {goal} cases (at most 1.05x best-fixed, and 0.75x the default where that is 1.3x best-fixed or more)",
                tuner.name(),
                evaluations as f64 / n,
                reached.iter().sum::<u64>() as f64 / reached.len().max(1) as f64,
            );
        }
        let _ = writeln!(out, "runs certified to contract that grew: {} (goal 0)", self.false_contracts);
        out
    }

    /// Cases where the row `key` meets issue 26's goal, and the cases: at most 1.05 times the
    /// best fixed pair's final error, and where the default (`ilc`) is 1.3 times that or more,
    /// at most 0.75 times the default.
    fn goals(&self, key: &str) -> (usize, usize) {
        let column = |k: &str| self.keys.iter().position(|x| *x == k);
        let (Some(row), Some(best), Some(default)) = (column(key), column("best-fixed"), column("ilc"))
        else {
            return (0, 0);
        };
        let met = self
            .cells
            .iter()
            .filter(|cells| {
                let (learned, best, default) = (cells[row].last, cells[best].last, cells[default].last);
                let near_best = learned <= 1.05 * best;
                let beats_default = default < 1.3 * best || learned <= 0.75 * default;
                learned.is_finite() && near_best && beats_default
            })
            .count();
        (met, self.cells.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_case_is_valid_and_differs_from_the_model_in_one_term() {
        let cases = cases(&Scenario::default()).unwrap();
        assert_eq!(cases.len(), 4 * 11);
        for case in &cases {
            let (s, d) = (&case.scenario, Plant::default());
            assert_eq!(s.vehicle, Scenario::default().vehicle, "{}: the model is kept", case.name);
            let p = &s.plant;
            let terms = [
                p.mass_kg != d.mass_kg,
                p.jxx_kg_m2 != d.jxx_kg_m2 || p.jyy_kg_m2 != d.jyy_kg_m2,
                p.motor_time_constant_s != d.motor_time_constant_s,
                p.command_delay_s != d.command_delay_s,
                p.frame_drag_n_s_m != d.frame_drag_n_s_m || p.rotor_drag_s_m != d.rotor_drag_s_m,
            ];
            let changed = terms.iter().filter(|&&t| t).count();
            assert_eq!(changed, usize::from(!case.name.ends_with("the model")), "{}: {p:?}", case.name);
            assert_eq!(!s.air.is_still(), case.name.contains("wind"), "{}", case.name);
        }
    }
}
