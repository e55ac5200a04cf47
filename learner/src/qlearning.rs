//! Tabular Q-learning over the (K_P, K_D) grid (`SPEC.md` section 7, paper Table 2).
//!
//! Every decision draws from one seeded generator in a fixed order, and every evaluation is a
//! pure function of (gains, seed), so the same seed gives the same Q-table bit for bit, however
//! many threads evaluate. Evaluations are cached by grid point.
//!
//! Parallelism without changing the result: the policy at a state reads only that state's row
//! of the Q-table, and an update writes only the row of the state it leaves. So the next few
//! steps of the walk can be planned before the current evaluation is back, as long as none of
//! them leaves a state that an earlier planned step leaves; their evaluations then run at once,
//! and the steps are applied in order afterwards exactly as a sequential learner would.

use crate::env::{Environment, Evaluation};
use crate::grid::{ACTIONS, Grid, Point};
use crate::reward;
use rlilc_contract::config::Rl;
use rlilc_contract::gains_file::GainBounds;
use rlilc_contract::random::SplitMix64;
use std::collections::BTreeMap;

/// An evaluation with its reward.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Scored {
    /// What the environment reported.
    pub evaluation: Evaluation,
    /// Its reward (the divergence penalty if it diverged).
    pub reward: f64,
}

impl Scored {
    /// `evaluation` with its reward under `rl` (the divergence penalty if it diverged).
    pub fn of(rl: &Rl, evaluation: Evaluation) -> Self {
        let reward = if evaluation.diverged {
            rl.divergence_penalty
        } else {
            reward::reward(rl, &evaluation.errors, &evaluation.settling)
        };
        Self { evaluation, reward }
    }

    /// Checks an evaluation read from a state file against what a learner of `rl` records: its
    /// gains inside the grid's bounds ([`GainBounds`], the rule for gains a controller flies),
    /// one error and one settling time per iteration flown (1 to `rl.iterations_per_evaluation`),
    /// none negative, a finite reward. The error names the field.
    pub(crate) fn check_loaded(&self, rl: &Rl) -> Result<(), String> {
        let e = &self.evaluation;
        GainBounds::of(rl)
            .check(e.kp, e.kd)
            .map_err(|why| format!("evaluation.kp, evaluation.kd = ({:?}, {:?}): {why}", e.kp, e.kd))?;
        let most = rl.iterations_per_evaluation as usize;
        if e.errors.is_empty() || e.errors.len() > most || e.settling.len() != e.errors.len() {
            return Err(format!(
                "evaluation.errors, evaluation.settling hold {} and {} values: one each per iteration flown, \
                 1 to {most} (rl.iterations_per_evaluation)",
                e.errors.len(),
                e.settling.len()
            ));
        }
        let negative = |v: &f64| v.is_nan() || *v < 0.0;
        if let Some(k) = e.errors.iter().position(negative) {
            return Err(format!("evaluation.errors[{k}] = {:?}: a total error is not negative", e.errors[k]));
        }
        if let Some(k) = e.settling.iter().position(negative) {
            return Err(format!(
                "evaluation.settling[{k}] = {:?}: a settling time is not negative",
                e.settling[k]
            ));
        }
        if let Some(flown) = &e.flown {
            rlilc_contract::services::check_id("evaluation.flown.vehicle", &flown.vehicle)?;
        }
        if !self.reward.is_finite() {
            return Err("reward is not a finite number".into());
        }
        Ok(())
    }
}

/// The highest reward of `rewarded` and where (the first on ties, so an earlier point, such as the
/// start, keeps its place against a later one that only equals it).
pub fn best_of(rewarded: impl IntoIterator<Item = (Point, f64)>) -> Option<(Point, f64)> {
    rewarded.into_iter().fold(None, |best, (p, r)| match best {
        Some((_, b)) if b >= r => best,
        _ => Some((p, r)),
    })
}

/// Iterations the evaluations flew: what they cost in flights.
pub fn iterations_flown<'a>(scored: impl IntoIterator<Item = &'a Scored>) -> u64 {
    scored.into_iter().map(|s| s.evaluation.errors.len() as u64).sum()
}

/// One action taken during training.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Step {
    /// Episode (0-based).
    pub episode: u32,
    /// Action index within the episode.
    pub action: u32,
    /// The state the action led to.
    pub to: Point,
    /// Its reward.
    pub reward: f64,
    /// The evaluation came from the cache.
    pub cached: bool,
}

/// The learner's whole state: enough to resume training exactly where it stopped.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Learner {
    #[serde(skip, default = "default_grid")]
    grid: Grid,
    #[serde(skip)]
    rl: Rl,
    /// Q(s, a), indexed by grid index.
    q: Vec<[f64; 9]>,
    rng: SplitMix64,
    /// The next episode to run.
    episode: u32,
    /// Evaluations by grid point (ordered, so files list them deterministically).
    #[serde(with = "as_pairs")]
    cache: BTreeMap<Point, Scored>,
    /// Every action taken.
    steps: Vec<Step>,
    /// Distinct evaluations this learner asked its environment for.
    evaluations: u64,
}

pub(crate) fn default_grid() -> Grid {
    Grid::new(&Rl::default())
}

/// Largest number of steps planned ahead of the evaluations.
const MAX_LOOKAHEAD: usize = 64;

impl Learner {
    /// A fresh learner with all Q-values zero.
    pub fn new(rl: &Rl, seed: u64) -> Self {
        let grid = Grid::new(rl);
        Self {
            q: vec![[rl.initial_q; 9]; grid.len()],
            grid,
            rl: rl.clone(),
            rng: SplitMix64::new(seed ^ 0x5eed_1ea2_0000_0000),
            episode: 0,
            cache: BTreeMap::new(),
            steps: Vec::new(),
            evaluations: 0,
        }
    }

    /// A learner restored from [`Learner::to_json`]; refuses one saved under other settings.
    pub fn from_json(json: &str, rl: &Rl) -> Result<Self, String> {
        let mut learner: Learner =
            serde_json::from_str(json).map_err(|e| format!("not a learner state: {e}"))?;
        learner.grid = Grid::new(rl);
        learner.rl = rl.clone();
        if learner.q.len() != learner.grid.len() {
            return Err(format!(
                "saved Q-table has {} states, the configured grid {}",
                learner.q.len(),
                learner.grid.len()
            ));
        }
        learner.check_loaded()?;
        Ok(learner)
    }

    /// Checks what a state file held beyond its shape: every value inside what a learner of
    /// its `rl` records (the error names the field).
    fn check_loaded(&self) -> Result<(), String> {
        if let Some(i) = self.q.iter().position(|row| !row.iter().all(|v| v.is_finite())) {
            return Err(format!("q[{i}] holds a value that is not a finite number"));
        }
        if self.episode > self.rl.episodes {
            return Err(format!(
                "episode = {}: the training has {} (rl.episodes)",
                self.episode, self.rl.episodes
            ));
        }
        for (p, scored) in &self.cache {
            if !self.grid.contains(*p) {
                return Err(format!("cache entry at {p:?} lies outside the configured grid"));
            }
            scored.check_loaded(&self.rl).map_err(|e| format!("cache entry at {p:?}: {e}"))?;
        }
        if let Some((k, step)) = self
            .steps
            .iter()
            .enumerate()
            .find(|(_, s)| !self.cache.contains_key(&s.to) || !s.reward.is_finite())
        {
            return Err(format!(
                "steps[{k}] (episode {}, action {}) leads to {:?}, which has no evaluation, or has a reward that is \
                 not a finite number",
                step.episode, step.action, step.to
            ));
        }
        if self.evaluations < self.cache.len() as u64 {
            return Err(format!(
                "evaluations = {}: fewer than the {} evaluated points it holds",
                self.evaluations,
                self.cache.len()
            ));
        }
        Ok(())
    }

    /// The state as JSON (what the learner saves after every episode).
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("the learner serializes")
    }

    /// The grid.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// Q-values of a state.
    pub fn q(&self, p: Point) -> &[f64; 9] {
        &self.q[self.grid.index(p)]
    }

    /// The next episode to run.
    pub fn episode(&self) -> u32 {
        self.episode
    }

    /// True when every configured episode ran.
    pub fn done(&self) -> bool {
        self.episode >= self.rl.episodes
    }

    /// Every action taken so far.
    pub fn steps(&self) -> &[Step] {
        &self.steps
    }

    /// Distinct evaluations asked of the environment.
    pub fn evaluations(&self) -> u64 {
        self.evaluations
    }

    /// Every evaluated point.
    pub fn cache(&self) -> &BTreeMap<Point, Scored> {
        &self.cache
    }

    /// The start state (the paper's (0.6, 0.9) by default).
    pub fn start(&self) -> Point {
        self.grid.nearest(self.rl.start_kp, self.rl.start_kd)
    }

    /// The best reward seen in training, and where: the start (evaluated before the first
    /// action, so the result is never below it; it wins ties) and every state an action led to.
    pub fn best(&self) -> Option<(Point, f64)> {
        let start = self.cache.get(&self.start()).map(|s| (self.start(), s.reward));
        best_of(start.into_iter().chain(self.steps.iter().map(|s| (s.to, s.reward))))
    }

    /// epsilon-greedy action at `s`, drawing from `rng`. Ties are broken at random (with the
    /// same generator, so still deterministic): with ties going to a fixed action, an unvisited
    /// state would always take that action, and the walk locks in.
    fn policy(&self, s: Point, rng: &mut SplitMix64, epsilon: f64) -> usize {
        if rng.next_f64() < epsilon {
            return rng.below(ACTIONS.len() as u64) as usize;
        }
        let q = self.q(s);
        let best = q[greedy(q)];
        let ties = q.iter().filter(|&&v| v == best).count();
        if ties == 1 {
            return greedy(q);
        }
        let pick = rng.below(ties as u64) as usize;
        (0..q.len()).filter(|&a| q[a] == best).nth(pick).expect("pick < ties")
    }

    /// Evaluates (or takes from the cache) every point in `points`, in one batch.
    fn ensure(&mut self, env: &mut dyn Environment, points: &[Point]) -> anyhow::Result<()> {
        let missing: Vec<Point> = points.iter().copied().filter(|p| !self.cache.contains_key(p)).collect();
        if missing.is_empty() {
            return Ok(());
        }
        let gains: Vec<(f64, f64)> = missing.iter().map(|&p| self.grid.gains(p)).collect();
        let evaluations = env.evaluate(&gains)?;
        for (p, evaluation) in missing.into_iter().zip(evaluations) {
            self.cache.insert(p, Scored::of(&self.rl, evaluation));
            self.evaluations += 1;
        }
        Ok(())
    }

    /// Runs the next episode; `parallel` is how many evaluations to run at once.
    pub fn run_episode(&mut self, env: &mut dyn Environment, parallel: usize) -> anyhow::Result<()> {
        let episode = self.episode;
        let mut s = self.start();
        // The start is what the learner must beat: scored before the first action.
        self.ensure(env, &[s])?;
        let mut action = 0u32;
        'episode: while action < self.rl.actions_per_episode {
            // Plan ahead with a copy of the generator: the steps whose rows no earlier planned
            // step updates are exactly the ones the sequential learner will take.
            let mut plan_rng = self.rng.clone();
            let (mut from, mut left, mut wanted) = (s, Vec::new(), Vec::new());
            for k in 0..MAX_LOOKAHEAD {
                if action as usize + k >= self.rl.actions_per_episode as usize || left.contains(&from) {
                    break;
                }
                left.push(from);
                let to = self.grid.apply(from, self.policy(from, &mut plan_rng, self.rl.epsilon));
                match self.cache.get(&to) {
                    Some(scored) if scored.evaluation.diverged => break, // the episode would end there
                    Some(_) => {}
                    None if !wanted.contains(&to) => {
                        wanted.push(to);
                        if wanted.len() >= parallel {
                            break;
                        }
                    }
                    None => {}
                }
                from = to;
            }
            self.ensure(env, &wanted)?;
            // Apply steps while their evaluation is known; replan at the first unknown one.
            loop {
                if action >= self.rl.actions_per_episode {
                    break 'episode;
                }
                let mut rng = self.rng.clone();
                let a = self.policy(s, &mut rng, self.rl.epsilon);
                let to = self.grid.apply(s, a);
                let Some(scored) = self.cache.get(&to) else { break };
                let (r, diverged) = (scored.reward, scored.evaluation.diverged);
                self.rng = rng;
                let future =
                    if diverged { 0.0 } else { self.q(to).iter().copied().fold(f64::NEG_INFINITY, f64::max) };
                let idx = self.grid.index(s);
                let q = &mut self.q[idx][a];
                *q += self.rl.alpha * (r + self.rl.gamma * future - *q);
                let cached = self.steps.iter().any(|st| st.to == to);
                self.steps.push(Step { episode, action, to, reward: r, cached });
                action += 1;
                if diverged {
                    break 'episode;
                }
                s = to;
            }
        }
        self.episode += 1;
        Ok(())
    }

    /// Follows the greedy policy from the start for one episode's length (no exploration) and
    /// returns the best-rewarded state on that walk: what the Q-table alone recommends.
    pub fn greedy_result(&mut self, env: &mut dyn Environment) -> anyhow::Result<(Point, f64)> {
        let mut s = self.start();
        let mut visited = vec![s];
        let mut best: Option<(Point, f64)> = None;
        for _ in 0..self.rl.actions_per_episode {
            let to = self.grid.apply(s, greedy(self.q(s)));
            self.ensure(env, &[to])?;
            let scored = &self.cache[&to];
            if best.is_none_or(|(_, b)| scored.reward > b) {
                best = Some((to, scored.reward));
            }
            if scored.evaluation.diverged || visited.contains(&to) {
                break; // the greedy walk ends or cycles
            }
            visited.push(to);
            s = to;
        }
        Ok(best.expect("at least one step"))
    }

    /// Evaluates every grid point: the fixed-gain optimum the learner is measured against.
    pub fn grid_search(&mut self, env: &mut dyn Environment, batch: usize) -> anyhow::Result<(Point, f64)> {
        let points: Vec<Point> = self.grid.points().collect();
        for chunk in points.chunks(batch.max(1)) {
            self.ensure_uncounted(env, chunk)?;
        }
        Ok(best_of(points.iter().map(|p| (*p, self.cache[p].reward))).expect("the grid has points"))
    }

    /// Like `ensure`, but evaluations for the grid search do not count as the learner's.
    fn ensure_uncounted(&mut self, env: &mut dyn Environment, points: &[Point]) -> anyhow::Result<()> {
        let counted = self.evaluations;
        self.ensure(env, points)?;
        self.evaluations = counted;
        Ok(())
    }
}

/// JSON objects need string keys: the cache travels as a list of (point, evaluation) pairs.
mod as_pairs {
    use super::{Point, Scored};
    use serde::{Deserialize, Deserializer, Serialize, Serializer};
    use std::collections::BTreeMap;

    pub fn serialize<S: Serializer>(map: &BTreeMap<Point, Scored>, s: S) -> Result<S::Ok, S::Error> {
        map.iter().collect::<Vec<_>>().serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<BTreeMap<Point, Scored>, D::Error> {
        Ok(Vec::<(Point, Scored)>::deserialize(d)?.into_iter().collect())
    }
}

/// Index of the largest value (the first one on ties).
fn greedy(q: &[f64; 9]) -> usize {
    let mut best = 0;
    for a in 1..q.len() {
        if q[a] > q[best] {
            best = a;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_env::Bowl;

    fn small_rl() -> Rl {
        Rl { episodes: 30, actions_per_episode: 25, ..Rl::default() }
    }

    fn train(parallel: usize) -> Learner {
        let mut learner = Learner::new(&small_rl(), 7);
        let mut env = Bowl { calls: 0 };
        while !learner.done() {
            learner.run_episode(&mut env, parallel).unwrap();
        }
        assert_eq!(env.calls as u64, learner.evaluations());
        learner
    }

    #[test]
    fn same_seed_same_q_table_whatever_the_parallelism() {
        let a = train(1);
        let b = train(1);
        let c = train(4);
        assert!(a == b, "same seed, same learner");
        assert!(a == c, "planned-ahead parallel evaluation changes nothing");
        assert_eq!(a.steps().len(), 30 * 25);
        assert_ne!(Learner::new(&small_rl(), 8).rng, a.rng);
    }

    #[test]
    fn learns_toward_the_optimum() {
        let mut learner = train(2);
        let (p, _) = learner.greedy_result(&mut Bowl { calls: 0 }).unwrap();
        let (kp, kd) = learner.grid().gains(p);
        let start = learner.grid().gains(learner.start());
        let dist = |(kp, kd): (f64, f64)| ((kp - 1.0).powi(2) + (kd - 0.2).powi(2)).sqrt();
        assert!(dist((kp, kd)) < dist(start), "learned ({kp}, {kd}) is no closer than the start {start:?}");
        let (grid_best, _) = learner.grid_search(&mut Bowl { calls: 0 }, 64).unwrap();
        assert_eq!(learner.grid().gains(grid_best), (1.0, 0.2));
    }

    #[test]
    fn resumes_exactly_from_saved_state() {
        let uninterrupted = train(2);
        let mut env = Bowl { calls: 0 };
        let mut first = Learner::new(&small_rl(), 7);
        for _ in 0..12 {
            first.run_episode(&mut env, 2).unwrap();
        }
        let mut resumed = Learner::from_json(&first.to_json(), &small_rl()).unwrap();
        assert_eq!(resumed.episode(), 12);
        while !resumed.done() {
            resumed.run_episode(&mut env, 2).unwrap();
        }
        assert!(resumed == uninterrupted, "resumed training ends exactly where uninterrupted training does");
        assert!(Learner::from_json(&first.to_json(), &Rl { step: 0.1, ..small_rl() }).is_err());
    }

    #[test]
    fn divergence_ends_the_episode_with_the_penalty() {
        let rl = Rl { episodes: 1, actions_per_episode: 50, start_kp: 1.8, epsilon: 0.0, ..Rl::default() };
        let mut learner = Learner::new(&rl, 1);
        // Bias the greedy choice toward +K_P so the first step diverges.
        let start = learner.start();
        let idx = learner.grid.index(start);
        learner.q[idx][1] = 1.0;
        learner.run_episode(&mut Bowl { calls: 0 }, 1).unwrap();
        assert_eq!(learner.steps().len(), 1);
        assert_eq!(learner.steps()[0].reward, rl.divergence_penalty);
    }
}
