//! The learner's two searches behind one face (`rl.tuner`): what the process trains, saves and
//! reports, whichever it is.

use crate::bayes::BayesSearch;
use crate::env::Environment;
use crate::grid::{Grid, Point};
use crate::qlearning::{Learner, Scored};
use rlilc_contract::config::{Rl, Tuner};
use std::collections::BTreeMap;

/// A training in progress.
#[derive(Debug, Clone, PartialEq)]
pub enum Training {
    /// The paper's tabular Q-learning.
    QLearning(Learner),
    /// Bayesian optimisation.
    Bayes(BayesSearch),
}

/// A training's progress: how much of it ran, of how much, and in what.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Done {
    /// Units finished.
    pub done: u64,
    /// Units in all.
    pub total: u64,
    /// "episode" or "evaluation".
    pub unit: &'static str,
}

/// Tolerance of "reached the best": a final error at most this much above it (5 %).
pub const REACHED: f64 = 0.05;

impl Training {
    /// A fresh training of `rl.tuner`.
    pub fn new(rl: &Rl, seed: u64) -> Self {
        match rl.tuner {
            Tuner::QLearning => Self::QLearning(Learner::new(rl, seed)),
            Tuner::Bayes => Self::Bayes(BayesSearch::new(rl)),
        }
    }

    /// Restores a training of the tuner named `tuner` from its [`Training::state`]; refuses one
    /// of another tuner than the scenario's, or saved on another grid.
    pub fn restore(tuner: &str, state: &str, rl: &Rl) -> Result<Self, String> {
        if tuner != rl.tuner.name() {
            return Err(format!(
                "saved by the {tuner} tuner, and the scenario asks for {}; remove it to train afresh",
                rl.tuner.name()
            ));
        }
        match rl.tuner {
            Tuner::QLearning => Learner::from_json(state, rl).map(Self::QLearning),
            Tuner::Bayes => BayesSearch::from_json(state, rl).map(Self::Bayes),
        }
    }

    /// The tuner's own state as JSON (its name is [`Training::tuner`]'s).
    pub fn state(&self) -> String {
        match self {
            Self::QLearning(l) => l.to_json(),
            Self::Bayes(b) => b.to_json(),
        }
    }

    /// Which tuner.
    pub fn tuner(&self) -> Tuner {
        match self {
            Self::QLearning(_) => Tuner::QLearning,
            Self::Bayes(_) => Tuner::Bayes,
        }
    }

    /// The grid both search.
    pub fn grid(&self) -> &Grid {
        match self {
            Self::QLearning(l) => l.grid(),
            Self::Bayes(b) => b.grid(),
        }
    }

    /// The start pair.
    pub fn start(&self) -> Point {
        match self {
            Self::QLearning(l) => l.start(),
            Self::Bayes(b) => b.start(),
        }
    }

    /// Runs the next part: an episode, or a round of evaluations.
    pub fn step(&mut self, env: &mut dyn Environment, parallel: usize) -> anyhow::Result<()> {
        match self {
            Self::QLearning(l) => l.run_episode(env, parallel),
            Self::Bayes(b) => b.run_round(env, parallel),
        }
    }

    /// Every part ran.
    pub fn done(&self) -> bool {
        match self {
            Self::QLearning(l) => l.done(),
            Self::Bayes(b) => b.done(),
        }
    }

    /// How far it is.
    pub fn progress(&self, rl: &Rl) -> Done {
        match self {
            Self::QLearning(l) => {
                Done { done: l.episode() as u64, total: rl.episodes as u64, unit: "episode" }
            }
            Self::Bayes(b) => Done {
                done: b.evaluations(),
                total: (rl.budget as u64).min(b.grid().len() as u64),
                unit: "evaluation",
            },
        }
    }

    /// Actions taken (Q-learning); the Bayesian search's are its evaluations.
    pub fn actions(&self) -> u64 {
        match self {
            Self::QLearning(l) => l.steps().len() as u64,
            Self::Bayes(b) => b.evaluations(),
        }
    }

    /// Distinct evaluations flown.
    pub fn evaluations(&self) -> u64 {
        match self {
            Self::QLearning(l) => l.evaluations(),
            Self::Bayes(b) => b.evaluations(),
        }
    }

    /// The best-rewarded pair evaluated (the start among them, winning ties) and its reward.
    pub fn best(&self) -> Option<(Point, f64)> {
        match self {
            Self::QLearning(l) => l.best(),
            Self::Bayes(b) => b.best(),
        }
    }

    /// Every evaluation, in the order first flown (Q-learning: the start, then each state as an
    /// action first led to it).
    pub fn history(&self) -> Vec<(Point, &Scored)> {
        match self {
            Self::QLearning(l) => {
                let mut seen = std::collections::BTreeSet::new();
                let order = std::iter::once(l.start()).chain(l.steps().iter().map(|s| s.to));
                order.filter(|p| seen.insert(*p)).filter_map(|p| l.cache().get(&p).map(|s| (p, s))).collect()
            }
            Self::Bayes(b) => b.history().iter().map(|(p, s)| (*p, s)).collect(),
        }
    }

    /// Every grid point evaluated (what the training knew is reused): the fixed-gain optimum the
    /// learner is measured against. Its evaluations do not count as the learner's.
    pub fn grid_search(
        &mut self,
        rl: &Rl,
        env: &mut dyn Environment,
        batch: usize,
    ) -> anyhow::Result<BTreeMap<Point, Scored>> {
        if let Self::QLearning(l) = self {
            l.grid_search(env, batch)?;
            return Ok(l.cache().clone());
        }
        let mut known: BTreeMap<Point, Scored> =
            self.history().into_iter().map(|(p, s)| (p, s.clone())).collect();
        let missing: Vec<Point> = self.grid().points().filter(|p| !known.contains_key(p)).collect();
        for chunk in missing.chunks(batch.max(1)) {
            let gains: Vec<(f64, f64)> = chunk.iter().map(|&p| self.grid().gains(p)).collect();
            for (&p, evaluation) in chunk.iter().zip(env.evaluate(&gains)?) {
                known.insert(p, Scored::of(rl, evaluation));
            }
        }
        Ok(known)
    }
}

/// The final error of an evaluation that did not diverge [m s].
pub fn final_error(scored: &Scored) -> Option<f64> {
    let e = &scored.evaluation;
    e.errors.last().copied().filter(|x| !e.diverged && x.is_finite())
}

/// How many evaluations (in the order flown) it took to end within [`REACHED`] of `target`, the
/// best final error known [m s]; None if none did.
pub fn evaluations_to_reach<'a>(history: impl IntoIterator<Item = &'a Scored>, target: f64) -> Option<u64> {
    history
        .into_iter()
        .position(|s| final_error(s).is_some_and(|e| e <= target * (1.0 + REACHED)))
        .map(|k| k as u64 + 1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::Evaluation;

    fn scored(errors: &[f64], diverged: bool) -> Scored {
        let evaluation = Evaluation {
            kp: 1.0,
            kd: 0.0,
            errors: errors.to_vec(),
            settling: vec![60.0; errors.len()],
            diverged,
            flown: None,
        };
        Scored { evaluation, reward: 0.0 }
    }

    #[test]
    fn evaluations_to_reach_count_in_the_order_flown() {
        let h = [scored(&[9.0, 2.0], false), scored(&[9.0, 0.0], true), scored(&[9.0, 1.04], false)];
        assert_eq!(evaluations_to_reach(&h, 1.0), Some(3), "a divergence does not reach anything");
        assert_eq!(evaluations_to_reach(&h, 0.5), None);
        assert_eq!(evaluations_to_reach(&h, 2.0), Some(1));
    }

    #[test]
    fn a_saved_training_comes_back_only_under_its_own_tuner() {
        let rl = Rl::default();
        let t = Training::new(&rl, 3);
        let name = t.tuner().name();
        assert_eq!(Training::restore(name, &t.state(), &rl).unwrap(), t);
        let q = Rl { tuner: Tuner::QLearning, ..rl.clone() };
        let err = Training::restore(name, &t.state(), &q).unwrap_err();
        assert!(err.contains("bayes tuner"), "{err}");
        let t = Training::new(&q, 3);
        assert_eq!(Training::restore(t.tuner().name(), &t.state(), &q).unwrap(), t);
    }
}
