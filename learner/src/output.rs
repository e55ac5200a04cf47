//! What the learner writes: every evaluation, the Q-table (Q-learning), the grid search, its
//! resumable state.
//! CSV with a header row; columns are documented in `docs/LEARNING.md`.

use crate::env::Evaluation;
use crate::grid::{ACTIONS, Point};
use crate::qlearning::{Learner, Scored, Step};
use crate::tuner::Training;
use anyhow::Context as _;
use std::path::Path;

/// Writes `text` to `path` atomically (temporary file, then rename).
pub fn write_atomic(path: &Path, text: &str) -> std::io::Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text)?;
    std::fs::rename(tmp, path)
}

/// The format tag of `learner-state.json`.
const STATE_FORMAT: &str = "rlilc learner state v3";

/// `learner-state.json`: the training's state, with its tuner, the fingerprint of the scenario it
/// learned under and a checksum of the state, so a resume refuses a foreign or damaged file. The
/// checksum covers the state's JSON as serde_json writes it back from the file (key order
/// sorted), so it is checked on exactly what is parsed.
pub fn encode_state(training: &Training, scenario_fingerprint: u64) -> String {
    let state: serde_json::Value = serde_json::from_str(&training.state()).expect("the state is JSON");
    let canonical = serde_json::to_string(&state).expect("JSON serializes");
    let envelope = serde_json::json!({
        "format": STATE_FORMAT,
        "tuner": training.tuner().name(),
        "scenario_fingerprint": format!("{scenario_fingerprint:016x}"),
        "checksum": format!("{:016x}", rlilc_contract::checksum::fnv1a64(canonical.as_bytes())),
        "state": state,
    });
    serde_json::to_string(&envelope).expect("JSON serializes")
}

/// A `learner-state.json` that cannot be resumed from: of another format or scenario, damaged,
/// or holding values no learner of the scenario records (the message names the file and the
/// field). Bad input: the learner exits with [`rlilc_contract::cli::EXIT_USAGE`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct BadStateFile(pub String);

/// Reads back what [`encode_state`] wrote, refusing a file of another format, another
/// scenario, one damaged since, or one whose values no learner of `rl` records (a checksum to
/// match does not make a hand-written file's values acceptable); `path` names the file in
/// errors.
pub fn decode_state(
    text: &str,
    rl: &rlilc_contract::config::Rl,
    scenario_fingerprint: u64,
    path: &Path,
) -> Result<Training, BadStateFile> {
    let file = path.display();
    let bad = |message: String| BadStateFile(message);
    let value: serde_json::Value = serde_json::from_str(text)
        .map_err(|e| bad(format!("{file} is not a learner state (not JSON: {e})")))?;
    if value["format"] != STATE_FORMAT {
        return Err(bad(format!(
            "{file} is not a learner state of this version (format {})",
            value["format"]
        )));
    }
    if value["scenario_fingerprint"] != format!("{scenario_fingerprint:016x}") {
        return Err(bad(format!("{file} was learned under another scenario; remove it to train afresh")));
    }
    let canonical = serde_json::to_string(&value["state"]).expect("JSON serializes");
    if value["checksum"] != format!("{:016x}", rlilc_contract::checksum::fnv1a64(canonical.as_bytes())) {
        return Err(bad(format!("{file} is damaged (checksum mismatch); remove it to train afresh")));
    }
    let tuner = value["tuner"].as_str().unwrap_or("(none)");
    Training::restore(tuner, &canonical, rl)
        .map_err(|e| bad(format!("{file}: {e}; remove it to train afresh")))
}

/// `q-table.csv`: one row per grid point, `kp,kd,q_<dkp>_<dkd>` for the 9 actions.
pub fn q_table_csv(learner: &Learner) -> anyhow::Result<String> {
    let grid = learner.grid();
    let mut table = Table::new()
        .column("kp", |p: &Point| format!("{:.6}", grid.gains(*p).0))
        .column("kd", |p: &Point| format!("{:.6}", grid.gains(*p).1));
    for (a, (di, dj)) in ACTIONS.into_iter().enumerate() {
        table = table.column(format!("q_{di:+}_{dj:+}"), move |p: &Point| learner.q(*p)[a].to_string());
    }
    table.write(grid.points())
}

/// One row of `evaluations.csv`: the cells that say where in the training it was, its reward
/// and its evaluation.
type EvaluationRow<'a> = (Vec<String>, f64, &'a Evaluation);

/// `evaluations.csv`. Q-learning: one row per action taken, in order, led by its episode, action
/// and whether its evaluation was reused (`cached`); the Bayesian search: one row per evaluation
/// in the order flown, led by its index. Then the gains, reward, diverged, where a live
/// evaluation flew (vehicle and the run's iteration it started at; empty in the twin), and E_k
/// and tau_k for each of `iterations` (empty past a diverged run's last).
pub fn evaluations_csv(training: &Training, iterations: u32) -> anyhow::Result<String> {
    let (lead, rows): (&[&str], Vec<EvaluationRow>) = match training {
        Training::QLearning(learner) => {
            let rows = learner.steps().iter().map(|step: &Step| {
                let scored = learner.cache().get(&step.to).with_context(|| {
                    format!("episode {} action {}: its evaluation is missing", step.episode, step.action)
                })?;
                let lead = vec![
                    step.episode.to_string(),
                    step.action.to_string(),
                    u8::from(step.cached).to_string(),
                ];
                Ok((lead, step.reward, &scored.evaluation))
            });
            (&["episode", "action", "cached"], rows.collect::<anyhow::Result<_>>()?)
        }
        Training::Bayes(search) => {
            let rows = search.history().iter().enumerate();
            (
                &["evaluation"],
                rows.map(|(k, (_, s))| (vec![k.to_string()], s.reward, &s.evaluation)).collect(),
            )
        }
    };
    let mut table = Table::new();
    for (c, header) in lead.iter().enumerate() {
        table = table.column(*header, move |(cells, _, _): &EvaluationRow| cells[c].clone());
    }
    table = table
        .column("kp", |(_, _, e): &EvaluationRow| format!("{:.6}", e.kp))
        .column("kd", |(_, _, e): &EvaluationRow| format!("{:.6}", e.kd))
        .column("reward", |(_, r, _): &EvaluationRow| r.to_string())
        .column("diverged", |(_, _, e): &EvaluationRow| u8::from(e.diverged).to_string())
        .column("vehicle", |(_, _, e): &EvaluationRow| {
            e.flown.as_ref().map(|f| f.vehicle.clone()).unwrap_or_default()
        })
        .column("flown_from_iteration", |(_, _, e): &EvaluationRow| {
            e.flown.as_ref().map(|f| f.from_iteration.to_string()).unwrap_or_default()
        });
    let padded = |values: fn(&Evaluation) -> &[f64], k: usize| {
        move |(_, _, e): &EvaluationRow| values(e).get(k).map(f64::to_string).unwrap_or_default()
    };
    for k in 0..iterations as usize {
        table = table.column(format!("error_{k}_m_s"), padded(|e| &e.errors, k));
    }
    for k in 0..iterations as usize {
        table = table.column(format!("settling_{k}_s"), padded(|e| &e.settling, k));
    }
    table.write(rows)
}

/// `grid.csv`: every evaluated grid point: gains, reward, diverged, last, smallest and first
/// E_k (the header is [`GridRow`]'s field names).
pub fn grid_csv<'a>(scored: impl IntoIterator<Item = &'a Scored>) -> anyhow::Result<String> {
    let mut writer = csv::Writer::from_writer(Vec::new());
    for scored in scored {
        let e = &scored.evaluation;
        writer.serialize(GridRow {
            kp: e.kp,
            kd: e.kd,
            reward: scored.reward,
            diverged: e.diverged as u8,
            final_error_m_s: e.errors.last().copied(),
            min_error_m_s: e.errors.iter().copied().reduce(f64::min),
            first_error_m_s: e.errors.first().copied(),
        })?;
    }
    Ok(String::from_utf8(writer.into_inner()?)?)
}

/// One line of `grid.csv` (empty errors: no iteration was flown).
#[derive(Debug, serde::Serialize)]
struct GridRow {
    kp: f64,
    kd: f64,
    reward: f64,
    diverged: u8,
    final_error_m_s: Option<f64>,
    min_error_m_s: Option<f64>,
    first_error_m_s: Option<f64>,
}

/// A CSV table as a list of columns, each its header and how it writes a row's cell, so that a
/// header cannot drift from its values (the tables whose columns depend on the run; fixed ones
/// are `Serialize` rows, as [`GridRow`]).
struct Table<'a, R> {
    columns: Vec<(String, Cell<'a, R>)>,
}

/// How a column writes its cell of a row.
type Cell<'a, R> = Box<dyn Fn(&R) -> String + 'a>;

impl<'a, R> Table<'a, R> {
    fn new() -> Self {
        Self { columns: Vec::new() }
    }

    fn column(mut self, header: impl Into<String>, cell: impl Fn(&R) -> String + 'a) -> Self {
        self.columns.push((header.into(), Box::new(cell)));
        self
    }

    /// The header row, then a row per item.
    fn write(&self, rows: impl IntoIterator<Item = R>) -> anyhow::Result<String> {
        let mut writer = csv::Writer::from_writer(Vec::new());
        writer.write_record(self.columns.iter().map(|(header, _)| header))?;
        for row in rows {
            writer.write_record(self.columns.iter().map(|(_, cell)| cell(&row)))?;
        }
        Ok(String::from_utf8(writer.into_inner()?)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{Environment, Flown};
    use rlilc_contract::config::Rl;

    /// Three iterations, except above K_P = 1: those diverge after one.
    struct Short;

    impl Environment for Short {
        fn evaluate(&mut self, gains: &[(f64, f64)]) -> anyhow::Result<Vec<Evaluation>> {
            Ok(gains
                .iter()
                .map(|&(kp, kd)| {
                    let n = if kp > 1.0 { 1 } else { 3 };
                    Evaluation {
                        kp,
                        kd,
                        errors: (0..n).map(|k| 1.0 / f64::from(k + 1)).collect(),
                        settling: vec![60.0; n as usize],
                        diverged: n == 1,
                        flown: Some(Flown { vehicle: "quad0".into(), from_iteration: 4 }),
                    }
                })
                .collect())
        }
        fn name(&self) -> &'static str {
            "short"
        }
    }

    #[test]
    fn tables_have_a_header_cell_for_every_value() {
        let rl = Rl { episodes: 2, actions_per_episode: 40, ..Rl::default() };
        let mut learner = Learner::new(&rl, 3);
        while !learner.done() {
            learner.run_episode(&mut Short, 1).unwrap();
        }
        let training = Training::QLearning(learner.clone());
        let evaluations = evaluations_csv(&training, 3).unwrap();
        let mut lines = evaluations.lines();
        assert_eq!(
            lines.next(),
            Some(
                "episode,action,cached,kp,kd,reward,diverged,vehicle,flown_from_iteration,\
                 error_0_m_s,error_1_m_s,error_2_m_s,settling_0_s,settling_1_s,settling_2_s"
            )
        );
        let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
        assert_eq!(rows.len(), learner.steps().len());
        assert!(rows.iter().all(|r| r.len() == 15
            && (r[7], r[8]) == ("quad0", "4")
            && r[3].split('.').nth(1).unwrap().len() == 6));
        let diverged = rows.iter().find(|r| r[6] == "1").expect("a diverged evaluation");
        assert_eq!((diverged[9], diverged[10], diverged[11]), ("1", "", ""));
        assert_eq!((diverged[12], diverged[13], diverged[14]), ("60", "", ""));
        let flown = rows.iter().find(|r| r[6] == "0").expect("a full evaluation");
        assert_eq!(&flown[9..], ["1", "0.5", "0.3333333333333333", "60", "60", "60"]);

        let mut search = crate::bayes::BayesSearch::new(&Rl { budget: 8, ..rl.clone() });
        while !search.done() {
            search.run_round(&mut Short, 1).unwrap();
        }
        let evaluations = evaluations_csv(&Training::Bayes(search), 3).unwrap();
        let mut lines = evaluations.lines();
        assert!(lines.next().unwrap().starts_with("evaluation,kp,kd,reward,diverged,vehicle,"));
        let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
        assert_eq!(rows.len(), 8);
        assert!(rows.iter().enumerate().all(|(k, r)| r.len() == 13 && r[0] == k.to_string()));

        let q = q_table_csv(&learner).unwrap();
        let mut lines = q.lines();
        // The actions in `ACTIONS` order: stay first.
        assert_eq!(
            lines.next(),
            Some("kp,kd,q_+0_+0,q_+1_+0,q_-1_+0,q_+0_+1,q_+0_-1,q_+1_+1,q_+1_-1,q_-1_+1,q_-1_-1")
        );
        let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
        assert_eq!(rows.len(), learner.grid().points().count());
        assert!(rows.iter().all(|r| r.len() == 11));
        let start = learner.start();
        let row = learner.grid().points().position(|p| p == start).unwrap();
        let (kp, kd) = learner.grid().gains(start);
        assert_eq!(rows[row][..2], [format!("{kp:.6}"), format!("{kd:.6}")]);
        let q: Vec<f64> = rows[row][2..].iter().map(|c| c.parse().unwrap()).collect();
        assert_eq!(q, learner.q(start));
        assert!(q.iter().any(|&v| v != 0.0), "the start state was learned from");
    }

    /// A `learner-state.json` edited by hand and given a checksum to match is refused when it
    /// holds what no learner of the scenario records (gains outside the grid's bounds, lengths
    /// that disagree, points off the grid), the error naming the file and the field.
    #[test]
    fn a_state_with_a_matching_checksum_and_values_out_of_bounds_is_refused() {
        use serde_json::{Value, json};
        let rl = Rl {
            episodes: 2,
            actions_per_episode: 40,
            tuner: rlilc_contract::config::Tuner::QLearning,
            ..Rl::default()
        };
        let mut learner = Learner::new(&rl, 3);
        while !learner.done() {
            learner.run_episode(&mut Short, 1).unwrap();
        }
        let bayes_rl = Rl { budget: 8, tuner: rlilc_contract::config::Tuner::Bayes, ..rl.clone() };
        let mut search = crate::bayes::BayesSearch::new(&bayes_rl);
        while !search.done() {
            search.run_round(&mut Short, 1).unwrap();
        }
        let path = Path::new("run/learner-state.json");
        let edited = |training: &Training, rl: &Rl, edit: &dyn Fn(&mut Value)| {
            let mut file: Value = serde_json::from_str(&encode_state(training, 42)).unwrap();
            edit(&mut file["state"]);
            let canonical = serde_json::to_string(&file["state"]).unwrap();
            file["checksum"] =
                format!("{:016x}", rlilc_contract::checksum::fnv1a64(canonical.as_bytes())).into();
            decode_state(&file.to_string(), rl, 42, path)
        };
        let (q, b) = (Training::QLearning(learner), Training::Bayes(search));
        assert_eq!(edited(&q, &rl, &|_| {}).unwrap(), q, "unedited, the file comes back");
        assert_eq!(edited(&b, &bayes_rl, &|_| {}).unwrap(), b);
        let refused = |training: &Training, rl: &Rl, edit: &dyn Fn(&mut Value), says: &str| {
            let e = edited(training, rl, edit).unwrap_err().0;
            assert!(e.starts_with("run/learner-state.json: ") && e.contains(says), "{says}: {e}");
        };
        fn cached(state: &mut Value) -> &mut Value {
            &mut state["cache"][0][1]["evaluation"]
        }
        refused(
            &q,
            &rl,
            &|s| {
                cached(s)["kp"] = json!(1e300);
                cached(s)["kd"] = json!(-5.0);
            },
            "evaluation.kp, evaluation.kd = (1e300, -5.0): gains outside the configured bounds",
        );
        refused(
            &q,
            &rl,
            &|s| cached(s)["errors"] = json!([1.0, 0.5]),
            "evaluation.errors, evaluation.settling hold 2 and",
        );
        refused(
            &q,
            &rl,
            &|s| {
                cached(s)["errors"] = json!(vec![1.0; 11]);
                cached(s)["settling"] = json!(vec![1.0; 11]);
            },
            "1 to 10 (rl.iterations_per_evaluation)",
        );
        refused(&q, &rl, &|s| cached(s)["errors"][0] = json!(-1.0), "evaluation.errors[0] = -1.0");
        refused(
            &q,
            &rl,
            &|s| cached(s)["flown"]["vehicle"] = json!("\u{1b}[31m"),
            "evaluation.flown.vehicle",
        );
        refused(&q, &rl, &|s| s["cache"][0][0] = json!({"i": 41, "j": 0}), "outside the configured grid");
        refused(
            &q,
            &rl,
            &|s| s["steps"][0]["to"] = json!({"i": 1000, "j": 0}),
            "steps[0] (episode 0, action 0)",
        );
        refused(&q, &rl, &|s| s["episode"] = json!(3), "episode = 3: the training has 2 (rl.episodes)");
        refused(&q, &rl, &|s| s["evaluations"] = json!(0), "evaluations = 0");
        refused(
            &b,
            &bayes_rl,
            &|s| s["history"][2][1]["evaluation"]["kd"] = json!(2.5),
            "history[2] at Point",
        );
        refused(&b, &bayes_rl, &|s| s["history"][0][0]["j"] = json!(99), "history[0]: saved evaluation at");
        refused(
            &b,
            &bayes_rl,
            &|s| {
                let first = s["history"][0].clone();
                s["history"].as_array_mut().unwrap().push(first);
            },
            "history holds 9 evaluations, the budget is 8 (rl.budget)",
        );
    }

    #[test]
    fn the_state_file_round_trips_and_refuses_foreign_or_damaged_files() {
        let rl = Rl::default();
        let rl = Rl { tuner: rlilc_contract::config::Tuner::QLearning, ..rl };
        let learner = Training::new(&rl, 7);
        let path = Path::new("learner-state.json");
        let text = encode_state(&learner, 42);
        let back = decode_state(&text, &rl, 42, path).unwrap();
        assert_eq!(back, learner);
        assert!(decode_state(&text, &rl, 43, path).unwrap_err().0.contains("another scenario"));
        // Damage inside the learner's part: one digit of the exploration generator changed.
        let at = text.find("\"rng\"").expect("the generator is saved");
        let digit = at + text[at..].find(|c: char| c.is_ascii_digit()).unwrap();
        let mut damaged = text.clone().into_bytes();
        damaged[digit] = if damaged[digit] == b'1' { b'2' } else { b'1' };
        let e = decode_state(std::str::from_utf8(&damaged).unwrap(), &rl, 42, path).unwrap_err();
        assert!(e.0.contains("checksum"), "{e}");
        assert!(decode_state("{}", &rl, 42, path).unwrap_err().0.contains("not a learner state"));
        assert!(decode_state("not json", &rl, 42, path).is_err());
    }
}
