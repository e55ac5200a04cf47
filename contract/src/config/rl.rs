//! `[rl]`: the learner that tunes the learning gains (paper Table 2; `docs/LEARNING.md`), its
//! grid, schedule and reward.

use super::{ConfigError, MAX_LEARNING_GAIN, Num, run::run_samples, unit_interval, value, within};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The Q-learning reward (SPEC section 7).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum RewardKind {
    /// The paper's formula read literally, with every edge case defined.
    Paper,
    /// Bounded per-iteration improvement, 0 when nothing changes.
    Bounded,
    /// The final error reached and how fast, as log10 reductions of the evaluation's first
    /// error; a divergence is penalized. Pays for speed: over a short evaluation it can prefer a
    /// law that gets low fast to one that ends lower.
    Outcome,
    /// What a user of the learned gains gets (the default): the log10 reduction of the
    /// evaluation's first error at its last iteration, and nothing for getting there early.
    Final,
}

impl RewardKind {
    /// The name in scenario files and logs.
    pub fn name(self) -> &'static str {
        match self {
            RewardKind::Paper => "paper",
            RewardKind::Bounded => "bounded",
            RewardKind::Outcome => "outcome",
            RewardKind::Final => "final",
        }
    }
}

/// How the learner searches the gains (`docs/LEARNING.md`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Tuner {
    /// Bayesian optimisation (the default): a Gaussian-process model of the reward over the
    /// grid, which picks each next pair by its expected improvement; `rl.budget` evaluations.
    /// Made for a real vehicle, where every evaluation is flights.
    Bayes,
    /// The paper's tabular Q-learning: `rl.episodes` x `rl.actions_per_episode` actions over the
    /// grid, each an evaluation unless cached.
    QLearning,
}

impl Tuner {
    /// The name in scenario files and logs.
    pub fn name(self) -> &'static str {
        match self {
            Tuner::Bayes => "bayes",
            Tuner::QLearning => "q-learning",
        }
    }
}

/// Q-learning of (K_P, K_D) (paper Table 2). Each bound of the grid is at most
/// [`MAX_LEARNING_GAIN`] in magnitude, and the grid has at most [`MAX_GRID_POINTS`] points.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Rl {
    /// Smallest K_P of the grid.
    pub kp_min: f64,
    /// Largest K_P of the grid.
    pub kp_max: f64,
    /// Smallest K_D of the grid.
    pub kd_min: f64,
    /// Largest K_D of the grid.
    pub kd_max: f64,
    /// Grid step and action size delta (positive; the grid has at most [`MAX_GRID_POINTS`] points).
    pub step: f64,
    /// Start state K_P. Paper: 0.6 (for its PD law, [`PAPER_LEARNING_GAINS`](super::PAPER_LEARNING_GAINS)); default 1, the
    /// norm-optimal law's full step, which the learner refines.
    pub start_kp: f64,
    /// Start state K_D. Paper: 0.9; default 0 (no weight on input change).
    pub start_kd: f64,
    /// Learning rate alpha. Paper: 0.1.
    pub alpha: f64,
    /// Discount gamma. Paper: 0.9.
    pub gamma: f64,
    /// Exploration rate epsilon. Paper: 0.2.
    pub epsilon: f64,
    /// `bayes` (default: few evaluations) or `q-learning` (the paper's).
    pub tuner: Tuner,
    /// Evaluations the Bayesian tuner flies, start included: 2 to [`MAX_TUNER_BUDGET`].
    pub budget: u32,
    /// Episodes, at least 1; episodes x actions at most [`MAX_RL_ACTIONS`]. Paper: 100.
    pub episodes: u32,
    /// Actions per episode, at least 1. Paper: 50.
    pub actions_per_episode: u32,
    /// ILC iterations flown per evaluation ("Iter"), 2 to [`MAX_ITERATIONS_PER_EVALUATION`], and at
    /// most [`MAX_RUN_SAMPLES`](super::MAX_RUN_SAMPLES) samples per evaluation.
    pub iterations_per_evaluation: u32,
    /// `final` (the default: the error the last iteration reaches), `outcome` (final error and
    /// speed), `bounded` or `paper`.
    pub reward: RewardKind,
    /// Weight of the precision term (bounded reward; the scale of the outcome reward), in
    /// [-1000, 1000].
    pub precision_weight: f64,
    /// Weight of the settling term (bounded reward), in [-1000, 1000].
    pub settling_weight: f64,
    /// Reward of a divergent evaluation; it also ends the episode. In [-1e6, 1e6].
    pub divergence_penalty: f64,
    /// Initial value of every Q(s, a). 0 is the convention; optimistic values (e.g. 60, the
    /// largest discounted return of the bounded reward) make the walk explore more. In [-1e6, 1e6].
    pub initial_q: f64,
    /// Paper precision constants (alpha_p, beta_p) = (1.0, 0.5), each in [0, 1000].
    pub paper_precision: [f64; 2],
    /// Paper stability constants (epsilon_s, chi) = (0.8, 0.3), each in [0, 1000].
    pub paper_stability: [f64; 2],
}

impl Default for Rl {
    fn default() -> Self {
        Self {
            kp_min: 0.0,
            kp_max: 2.0,
            kd_min: 0.0,
            kd_max: 2.0,
            step: 0.05,
            start_kp: 1.0,
            start_kd: 0.0,
            alpha: 0.1,
            gamma: 0.9,
            epsilon: 0.2,
            tuner: Tuner::Bayes,
            budget: 30,
            episodes: 100,
            actions_per_episode: 50,
            iterations_per_evaluation: 10,
            reward: RewardKind::Final,
            precision_weight: 1.0,
            settling_weight: 0.5,
            divergence_penalty: -10.0,
            initial_q: 60.0,
            paper_precision: [1.0, 0.5],
            paper_stability: [0.8, 0.3],
        }
    }
}

/// Most points of the learner's (K_P, K_D) grid: a 201 x 201 grid (step 0.01 over the default
/// bounds; the default has 41 x 41). A grid search evaluates every one.
pub const MAX_GRID_POINTS: u64 = 201 * 201;
/// Most ILC iterations per learner evaluation.
pub const MAX_ITERATIONS_PER_EVALUATION: u32 = 100;
/// Most actions of a whole training, `rl.episodes` x `rl.actions_per_episode` (the paper's
/// schedule takes 5000); the learner keeps and saves every one.
pub const MAX_RL_ACTIONS: u64 = 100_000;
/// Most evaluations of the Bayesian tuner: its model is refitted over all of them each round
/// (cubic in their number), and past a few hundred a grid search is the better tool.
pub const MAX_TUNER_BUDGET: u32 = 400;

impl Rl {
    /// Points of the (K_P, K_D) grid along each axis: bounds inclusive, the last point the
    /// largest one inside the range (the step need not divide it). Saturates instead of
    /// overflowing, so validation can refuse a grid too large to build.
    pub fn grid_shape(&self) -> (u64, u64) {
        let count = |lo: f64, hi: f64| (((hi - lo) / self.step + 1e-9).floor() as u64).saturating_add(1);
        (count(self.kp_min, self.kp_max), count(self.kd_min, self.kd_max))
    }

    /// Checks the section: the grid, then the schedule (each evaluation `horizon` + 1 samples an
    /// iteration), then the reward's constants.
    pub(super) fn validate(&self, horizon: usize) -> Result<(), ConfigError> {
        self.validate_grid()?;
        unit_interval("rl.alpha", self.alpha)?;
        unit_interval("rl.gamma", self.gamma)?;
        unit_interval("rl.epsilon", self.epsilon)?;
        if self.episodes == 0 {
            return Err(value("rl.episodes", "must be at least 1".into()));
        }
        if self.actions_per_episode == 0 {
            return Err(value("rl.actions_per_episode", "must be at least 1".into()));
        }
        let actions = self.episodes as u64 * self.actions_per_episode as u64;
        if actions > MAX_RL_ACTIONS {
            return Err(value(
                "rl.episodes",
                format!(
                    "{} episodes x rl.actions_per_episode = {} make {actions} actions; at most {MAX_RL_ACTIONS} \
                     are allowed",
                    self.episodes, self.actions_per_episode
                ),
            ));
        }
        if !(2..=MAX_TUNER_BUDGET).contains(&self.budget) {
            return Err(value(
                "rl.budget",
                format!("must lie in [2, {MAX_TUNER_BUDGET}], got {}", self.budget),
            ));
        }
        let per_evaluation = self.iterations_per_evaluation;
        if !(2..=MAX_ITERATIONS_PER_EVALUATION).contains(&per_evaluation) {
            return Err(value(
                "rl.iterations_per_evaluation",
                format!(
                    "must lie in [2, {MAX_ITERATIONS_PER_EVALUATION}] (2 to see a change), got {per_evaluation}"
                ),
            ));
        }
        run_samples("rl.iterations_per_evaluation", per_evaluation, horizon)?;
        for (key, x, limit) in [
            ("rl.precision_weight", self.precision_weight, 1000.0),
            ("rl.settling_weight", self.settling_weight, 1000.0),
            ("rl.divergence_penalty", self.divergence_penalty, 1e6),
            ("rl.initial_q", self.initial_q, 1e6),
        ] {
            within(key, x, -limit, limit, "")?;
        }
        for (key, pair) in
            [("rl.paper_precision", self.paper_precision), ("rl.paper_stability", self.paper_stability)]
        {
            if let Some(x) = pair.into_iter().find(|x| !(0.0..=1000.0).contains(x)) {
                return Err(value(key, format!("each constant must lie in [0, 1000], got {}", Num(x))));
            }
        }
        Ok(())
    }

    /// The (K_P, K_D) grid: bounds of at most [`MAX_LEARNING_GAIN`], a step that makes at most
    /// [`MAX_GRID_POINTS`] points, and a start state on it.
    fn validate_grid(&self) -> Result<(), ConfigError> {
        for (key, x) in [
            ("rl.kp_min", self.kp_min),
            ("rl.kp_max", self.kp_max),
            ("rl.kd_min", self.kd_min),
            ("rl.kd_max", self.kd_max),
        ] {
            within(key, x, -MAX_LEARNING_GAIN, MAX_LEARNING_GAIN, "")?;
        }
        if self.kp_max < self.kp_min {
            return Err(value(
                "rl.kp_max",
                format!("{} is below rl.kp_min = {}", Num(self.kp_max), Num(self.kp_min)),
            ));
        }
        if self.kd_max < self.kd_min {
            return Err(value(
                "rl.kd_max",
                format!("{} is below rl.kd_min = {}", Num(self.kd_max), Num(self.kd_min)),
            ));
        }
        if !(self.step.is_finite() && self.step > 0.0) {
            return Err(value("rl.step", format!("must be positive, got {}", Num(self.step))));
        }
        let (n_kp, n_kd) = self.grid_shape();
        if n_kp.saturating_mul(n_kd) > MAX_GRID_POINTS {
            return Err(value(
                "rl.step",
                format!(
                    "{} makes a grid of {n_kp} x {n_kd} points over rl.kp_min..kp_max, rl.kd_min..kd_max; \
                     at most {MAX_GRID_POINTS} points are allowed",
                    Num(self.step)
                ),
            ));
        }
        if !(self.kp_min..=self.kp_max).contains(&self.start_kp) {
            return Err(value(
                "rl.start_kp",
                format!("{} is outside [{}, {}]", Num(self.start_kp), Num(self.kp_min), Num(self.kp_max)),
            ));
        }
        if !(self.kd_min..=self.kd_max).contains(&self.start_kd) {
            return Err(value(
                "rl.start_kd",
                format!("{} is outside [{}, {}]", Num(self.start_kd), Num(self.kd_min), Num(self.kd_max)),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::assert_refused;

    #[test]
    fn the_learner_names_are_the_scenario_file_names() {
        for kind in [RewardKind::Paper, RewardKind::Bounded, RewardKind::Outcome, RewardKind::Final] {
            assert_eq!(toml::Value::try_from(kind).unwrap().as_str(), Some(kind.name()));
        }
        for tuner in [Tuner::Bayes, Tuner::QLearning] {
            assert_eq!(toml::Value::try_from(tuner).unwrap().as_str(), Some(tuner.name()));
        }
    }

    #[test]
    fn grid_shape_saturates_instead_of_overflowing() {
        assert_eq!(Rl::default().grid_shape(), (41, 41));
        let huge = Rl { kp_min: -1e300, kp_max: 1e300, step: 1e-300, ..Rl::default() };
        assert_eq!(huge.grid_shape().0, u64::MAX);
        let nan = Rl { step: f64::NAN, ..Rl::default() };
        assert_eq!(nan.grid_shape(), (1, 1));
    }

    #[test]
    fn the_defaults_pass() {
        Rl::default().validate(6000).unwrap();
    }

    #[test]
    fn each_bound_of_the_grid_names_its_key() {
        let ok = Rl::default();
        for (bad, key, says) in [
            (Rl { kp_min: -101.0, ..ok.clone() }, "rl.kp_min", "must lie in [-100, 100], got -101"),
            (Rl { kp_min: 101.0, ..ok.clone() }, "rl.kp_min", "got 101"),
            (Rl { kp_max: -101.0, ..ok.clone() }, "rl.kp_max", "got -101"),
            (Rl { kp_max: 1e300, ..ok.clone() }, "rl.kp_max", "got 1e300"),
            (Rl { kd_min: -101.0, ..ok.clone() }, "rl.kd_min", "got -101"),
            (Rl { kd_min: f64::NAN, ..ok.clone() }, "rl.kd_min", "got NaN"),
            (Rl { kd_max: -101.0, ..ok.clone() }, "rl.kd_max", "got -101"),
            (Rl { kd_max: 101.0, ..ok.clone() }, "rl.kd_max", "got 101"),
            (Rl { kp_min: 1.0, kp_max: 0.5, ..ok.clone() }, "rl.kp_max", "0.5 is below rl.kp_min = 1"),
            (Rl { kd_min: 1.0, kd_max: 0.5, ..ok.clone() }, "rl.kd_max", "0.5 is below rl.kd_min = 1"),
            (Rl { step: 0.0, ..ok.clone() }, "rl.step", "must be positive, got 0"),
            (Rl { step: f64::INFINITY, ..ok.clone() }, "rl.step", "must be positive, got inf"),
            (Rl { step: 0.005, ..ok.clone() }, "rl.step", "makes a grid of 401 x 401 points"),
            (Rl { start_kp: 5.0, ..ok.clone() }, "rl.start_kp", "5 is outside [0, 2]"),
            (Rl { start_kd: -0.5, ..ok.clone() }, "rl.start_kd", "-0.5 is outside [0, 2]"),
        ] {
            assert_refused(bad.validate(6000), key, says);
        }
    }

    #[test]
    fn each_bound_of_the_schedule_and_the_reward_names_its_key() {
        let ok = Rl::default();
        for (bad, horizon, key, says) in [
            (Rl { alpha: -0.1, ..ok.clone() }, 6000, "rl.alpha", "must lie in [0, 1], got -0.1"),
            (Rl { alpha: 1.5, ..ok.clone() }, 6000, "rl.alpha", "got 1.5"),
            (Rl { gamma: -0.1, ..ok.clone() }, 6000, "rl.gamma", "got -0.1"),
            (Rl { gamma: 1.5, ..ok.clone() }, 6000, "rl.gamma", "got 1.5"),
            (Rl { epsilon: -0.1, ..ok.clone() }, 6000, "rl.epsilon", "got -0.1"),
            (Rl { epsilon: f64::NAN, ..ok.clone() }, 6000, "rl.epsilon", "got NaN"),
            (Rl { episodes: 0, ..ok.clone() }, 6000, "rl.episodes", "must be at least 1"),
            (
                Rl { actions_per_episode: 0, ..ok.clone() },
                6000,
                "rl.actions_per_episode",
                "must be at least 1",
            ),
            (
                Rl { episodes: 10_000, actions_per_episode: 11, ..ok.clone() },
                6000,
                "rl.episodes",
                "make 110000 actions; at most 100000",
            ),
            (Rl { budget: 1, ..ok.clone() }, 6000, "rl.budget", "must lie in [2, 400], got 1"),
            (Rl { budget: 401, ..ok.clone() }, 6000, "rl.budget", "got 401"),
            (
                Rl { iterations_per_evaluation: 1, ..ok.clone() },
                6000,
                "rl.iterations_per_evaluation",
                "got 1",
            ),
            (
                Rl { iterations_per_evaluation: 101, ..ok.clone() },
                6000,
                "rl.iterations_per_evaluation",
                "must lie in [2, 100] (2 to see a change), got 101",
            ),
            (
                Rl { iterations_per_evaluation: 20, ..ok.clone() },
                360_000,
                "rl.iterations_per_evaluation",
                "20 iterations of 360001 samples",
            ),
            (Rl { precision_weight: -1001.0, ..ok.clone() }, 6000, "rl.precision_weight", "[-1000, 1000]"),
            (Rl { precision_weight: 1e308, ..ok.clone() }, 6000, "rl.precision_weight", "got 1e308"),
            (Rl { settling_weight: -1001.0, ..ok.clone() }, 6000, "rl.settling_weight", "got -1001"),
            (Rl { settling_weight: 1001.0, ..ok.clone() }, 6000, "rl.settling_weight", "got 1001"),
            (
                Rl { divergence_penalty: -1.1e6, ..ok.clone() },
                6000,
                "rl.divergence_penalty",
                "[-1000000, 1000000]",
            ),
            (Rl { divergence_penalty: 1.1e6, ..ok.clone() }, 6000, "rl.divergence_penalty", "got 1100000"),
            (Rl { initial_q: -1.1e6, ..ok.clone() }, 6000, "rl.initial_q", "got -1100000"),
            (Rl { initial_q: 1e308, ..ok.clone() }, 6000, "rl.initial_q", "got 1e308"),
            (Rl { paper_precision: [-1.0, 0.5], ..ok.clone() }, 6000, "rl.paper_precision", "got -1"),
            (Rl { paper_precision: [1.0, f64::NAN], ..ok.clone() }, 6000, "rl.paper_precision", "got NaN"),
            (
                Rl { paper_stability: [1001.0, 0.3], ..ok.clone() },
                6000,
                "rl.paper_stability",
                "[0, 1000], got 1001",
            ),
            (
                Rl { paper_stability: [0.8, f64::INFINITY], ..ok.clone() },
                6000,
                "rl.paper_stability",
                "got inf",
            ),
        ] {
            assert_refused(bad.validate(horizon), key, says);
        }
    }
}
