//! Bayesian optimisation of the learning gains: a Gaussian-process model of the reward over the
//! (K_P, K_D) grid, refitted after every evaluation, picks the next pair by its expected
//! improvement over the best reward so far (`docs/LEARNING.md`).
//!
//! Made for a real vehicle, where an evaluation is minutes of flying: it spends `rl.budget`
//! evaluations, the start first, then a fixed space-filling design, then one pair per round (or
//! one per vehicle of a fleet, the later ones of a round chosen as if the earlier ones had scored
//! what the model predicts). Nothing is random: the same evaluations give the same choices, so a
//! training is reproducible and resumes exactly.
//!
//! The model: a zero-mean GP on the standardized rewards with a Matern 5/2 kernel, one length
//! scale per axis and a noise level, each chosen from a fixed ladder by the marginal likelihood.
//! The K_D axis is warped by a square root, because the weight on input change matters most near
//! 0 (on the circle with three times the model's inertia, w = 0.05 ends 3.4 times lower than w =
//! 0 and 1.6 times lower than w = 0.2). A divergent evaluation enters the model one unit below the
//! worst finite reward, so the penalty's size does not flatten the rest of the landscape.

use crate::env::Environment;
use crate::grid::{Grid, Point};
use crate::qlearning::{Scored, best_of};
use nalgebra::{DMatrix, DVector};
use rlilc_contract::config::Rl;

/// Pairs of the space-filling design flown after the start (fewer when the budget is smaller).
const DESIGN: usize = 5;

/// Length scales tried per axis, in the unit square the model works in.
const LENGTH_SCALES: [f64; 6] = [0.03, 0.06, 0.12, 0.25, 0.5, 1.0];

/// Noise variances tried, relative to the rewards' variance: evaluations are deterministic, but
/// the reward is not a smooth function of the gains (a divergence guard trips, a run saturates).
const NOISE_LEVELS: [f64; 3] = [1e-6, 1e-3, 1e-2];

/// Expected improvement is asked to beat the best by this much (in units of the rewards' standard
/// deviation), so the search does not polish the best pair's neighbours for nothing.
const EXPLORATION: f64 = 0.01;

/// The search's whole state: every evaluation in the order it was flown.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BayesSearch {
    #[serde(skip, default = "crate::qlearning::default_grid")]
    grid: Grid,
    #[serde(skip)]
    rl: Rl,
    history: Vec<(Point, Scored)>,
}

impl BayesSearch {
    /// A search that has flown nothing.
    pub fn new(rl: &Rl) -> Self {
        Self { grid: Grid::new(rl), rl: rl.clone(), history: Vec::new() }
    }

    /// A search restored from [`BayesSearch::to_json`]; refuses one saved on another grid.
    pub fn from_json(json: &str, rl: &Rl) -> Result<Self, String> {
        let mut search: BayesSearch =
            serde_json::from_str(json).map_err(|e| format!("not a Bayesian search state: {e}"))?;
        search.grid = Grid::new(rl);
        search.rl = rl.clone();
        for (k, (p, scored)) in search.history.iter().enumerate() {
            if !search.grid.contains(*p) {
                return Err(format!(
                    "history[{k}]: saved evaluation at {p:?} lies outside the configured grid"
                ));
            }
            scored.check_loaded(rl).map_err(|e| format!("history[{k}] at {p:?}: {e}"))?;
        }
        if search.history.len() > search.rl.budget as usize {
            return Err(format!(
                "history holds {} evaluations, the budget is {} (rl.budget)",
                search.history.len(),
                search.rl.budget
            ));
        }
        Ok(search)
    }

    /// The state as JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("the search serializes")
    }

    /// The grid.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// Every evaluation, in the order flown.
    pub fn history(&self) -> &[(Point, Scored)] {
        &self.history
    }

    /// Evaluations flown.
    pub fn evaluations(&self) -> u64 {
        self.history.len() as u64
    }

    /// The budget is spent, or every grid point is evaluated.
    pub fn done(&self) -> bool {
        self.history.len() >= (self.rl.budget as usize).min(self.grid.len())
    }

    /// The start pair.
    pub fn start(&self) -> Point {
        self.grid.nearest(self.rl.start_kp, self.rl.start_kd)
    }

    /// The best-rewarded evaluation and its reward (the first on ties: the start wins a tie).
    pub fn best(&self) -> Option<(Point, f64)> {
        best_of(self.history.iter().map(|(p, s)| (*p, s.reward)))
    }

    /// Flies the next round: the start and the design first (at once), then `parallel` pairs the
    /// model picks.
    pub fn run_round(&mut self, env: &mut dyn Environment, parallel: usize) -> anyhow::Result<()> {
        let left = (self.rl.budget as usize).min(self.grid.len()).saturating_sub(self.history.len());
        let points = if self.history.is_empty() { self.design() } else { self.choose(parallel.max(1)) };
        let points: Vec<Point> = points.into_iter().take(left).collect();
        if points.is_empty() {
            return Ok(());
        }
        let gains: Vec<(f64, f64)> = points.iter().map(|&p| self.grid.gains(p)).collect();
        for (p, evaluation) in points.into_iter().zip(env.evaluate(&gains)?) {
            self.history.push((p, Scored::of(&self.rl, evaluation)));
        }
        Ok(())
    }

    /// The start, then the first points of the Halton sequence in bases 2 and 3 (the unit square
    /// covered evenly), each on its nearest grid point, without repeats.
    fn design(&self) -> Vec<Point> {
        let mut points = vec![self.start()];
        let mut k = 1;
        while points.len() < 1 + DESIGN && k < 64 {
            let p = self.point_at([radical_inverse(k, 2), radical_inverse(k, 3)]);
            if !points.contains(&p) {
                points.push(p);
            }
            k += 1;
        }
        points
    }

    /// `n` unevaluated points of highest expected improvement, each chosen as if the ones before
    /// it had scored what the model predicts for them.
    fn choose(&self, n: usize) -> Vec<Point> {
        let mut x: Vec<[f64; 2]> = self.history.iter().map(|(p, _)| self.unit(*p)).collect();
        let mut y = model_rewards(&self.history);
        let mut fitted = Model::fit(&x, &y);
        let mut chosen = Vec::new();
        let mut evaluated: Vec<Point> = self.history.iter().map(|(p, _)| *p).collect();
        for _ in 0..n {
            let best = y.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let mut pick: Option<(Point, f64, f64)> = None;
            for p in self.grid.points().filter(|p| !evaluated.contains(p)) {
                let (mean, sd) = fitted.predict(self.unit(p));
                let ei = expected_improvement(mean, sd, best + EXPLORATION * fitted.scale);
                if pick.is_none_or(|(_, b, _)| ei > b) {
                    pick = Some((p, ei, mean));
                }
            }
            let Some((p, _, mean)) = pick else { break };
            chosen.push(p);
            evaluated.push(p);
            x.push(self.unit(p));
            y.push(mean);
            fitted = fitted.refit(&x, &y);
        }
        chosen
    }

    /// A point's place in the unit square: K_P linear, K_D under the square-root warp.
    fn unit(&self, p: Point) -> [f64; 2] {
        let (n_kp, n_kd) = self.grid.shape();
        let along = |i: u32, n: u32| if n > 1 { i as f64 / (n - 1) as f64 } else { 0.0 };
        [along(p.i, n_kp), along(p.j, n_kd).sqrt()]
    }

    /// The grid point nearest a place in the unit square.
    fn point_at(&self, [u, v]: [f64; 2]) -> Point {
        let (kp_lo, kp_hi, kd_lo, kd_hi) = (self.rl.kp_min, self.rl.kp_max, self.rl.kd_min, self.rl.kd_max);
        self.grid.nearest(kp_lo + u * (kp_hi - kp_lo), kd_lo + v * v * (kd_hi - kd_lo))
    }
}

/// The rewards the model is fitted to: a divergence one unit below the worst finite reward.
fn model_rewards(history: &[(Point, Scored)]) -> Vec<f64> {
    let worst = history
        .iter()
        .filter(|(_, s)| !s.evaluation.diverged && s.reward.is_finite())
        .map(|(_, s)| s.reward)
        .fold(f64::INFINITY, f64::min);
    let floor = if worst.is_finite() { worst - 1.0 } else { -1.0 };
    history
        .iter()
        .map(|(_, s)| if s.evaluation.diverged || !s.reward.is_finite() { floor } else { s.reward })
        .collect()
}

/// The k-th element of the van der Corput sequence in `base`.
fn radical_inverse(mut k: u32, base: u32) -> f64 {
    let (mut x, mut f) = (0.0, 1.0 / base as f64);
    while k > 0 {
        x += (k % base) as f64 * f;
        k /= base;
        f /= base as f64;
    }
    x
}

/// A fitted Gaussian process: hyperparameters, the Cholesky factor of the kernel matrix and the
/// weights, in standardized units (`offset`, `scale` map them back).
#[derive(Debug, Clone)]
struct Model {
    lengths: [f64; 2],
    noise: f64,
    offset: f64,
    scale: f64,
    x: Vec<[f64; 2]>,
    chol: nalgebra::Cholesky<f64, nalgebra::Dyn>,
    alpha: DVector<f64>,
}

impl Model {
    /// The hyperparameters of the ladder with the largest marginal likelihood.
    fn fit(x: &[[f64; 2]], y: &[f64]) -> Self {
        let mut best: Option<(f64, Model)> = None;
        for &l0 in &LENGTH_SCALES {
            for &l1 in &LENGTH_SCALES {
                for &noise in &NOISE_LEVELS {
                    let Some((evidence, model)) = Self::with([l0, l1], noise, x, y) else { continue };
                    if best.as_ref().is_none_or(|(b, _)| evidence > *b) {
                        best = Some((evidence, model));
                    }
                }
            }
        }
        // The largest noise keeps the kernel matrix positive definite for any distinct points.
        best.map(|(_, m)| m)
            .or_else(|| Self::with([1.0, 1.0], 1.0, x, y).map(|(_, m)| m))
            .expect("a kernel matrix with unit noise is positive definite")
    }

    /// The same hyperparameters on other data.
    fn refit(&self, x: &[[f64; 2]], y: &[f64]) -> Self {
        Self::with(self.lengths, self.noise, x, y).map_or_else(|| Self::fit(x, y), |(_, m)| m)
    }

    /// The model with these hyperparameters and its log marginal likelihood; None when the
    /// kernel matrix is not numerically positive definite.
    fn with(lengths: [f64; 2], noise: f64, x: &[[f64; 2]], y: &[f64]) -> Option<(f64, Self)> {
        let n = x.len();
        let offset = y.iter().sum::<f64>() / n.max(1) as f64;
        let var = y.iter().map(|v| (v - offset).powi(2)).sum::<f64>() / n.max(1) as f64;
        let scale = var.sqrt().max(1e-9);
        let z = DVector::from_iterator(n, y.iter().map(|v| (v - offset) / scale));
        let k = DMatrix::from_fn(n, n, |i, j| kernel(x[i], x[j], lengths) + if i == j { noise } else { 0.0 });
        let chol = k.cholesky()?;
        let alpha = chol.solve(&z);
        let log_det: f64 = chol.l_dirty().diagonal().iter().map(|d| d.ln()).sum::<f64>() * 2.0;
        let evidence = -0.5 * z.dot(&alpha) - 0.5 * log_det;
        let model = Self { lengths, noise, offset, scale, x: x.to_vec(), chol, alpha };
        Some((evidence, model))
    }

    /// Predicted reward and its standard deviation at `at` (original units).
    fn predict(&self, at: [f64; 2]) -> (f64, f64) {
        let k = DVector::from_iterator(self.x.len(), self.x.iter().map(|&xi| kernel(xi, at, self.lengths)));
        let mean = k.dot(&self.alpha);
        let v = self.chol.l_dirty().solve_lower_triangular(&k).unwrap_or_else(|| DVector::zeros(k.len()));
        let var = (1.0 - v.dot(&v)).max(0.0);
        (self.offset + self.scale * mean, self.scale * var.sqrt())
    }
}

/// Matern 5/2 with one length scale per axis and unit variance.
fn kernel(a: [f64; 2], b: [f64; 2], lengths: [f64; 2]) -> f64 {
    let r = (((a[0] - b[0]) / lengths[0]).powi(2) + ((a[1] - b[1]) / lengths[1]).powi(2)).sqrt();
    let s = 5f64.sqrt() * r;
    (1.0 + s + s * s / 3.0) * (-s).exp()
}

/// E[max(f - target, 0)] for f ~ N(mean, sd^2).
fn expected_improvement(mean: f64, sd: f64, target: f64) -> f64 {
    if sd <= 0.0 {
        return (mean - target).max(0.0);
    }
    let z = (mean - target) / sd;
    (mean - target) * normal_cdf(z) + sd * normal_pdf(z)
}

fn normal_pdf(z: f64) -> f64 {
    (-0.5 * z * z).exp() / (2.0 * std::f64::consts::PI).sqrt()
}

/// The standard normal CDF through erfc (W. J. Cody's rational approximation is overkill for a
/// ranking; Abramowitz and Stegun 7.1.26, absolute error below 1.5e-7, is plenty).
fn normal_cdf(z: f64) -> f64 {
    let x = z.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * x);
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736 + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erfc = poly * (-x * x).exp();
    if z >= 0.0 { 1.0 - 0.5 * erfc } else { 0.5 * erfc }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_env::Bowl;

    fn search(rl: &Rl, parallel: usize) -> BayesSearch {
        let mut s = BayesSearch::new(rl);
        let mut env = Bowl { calls: 0 };
        while !s.done() {
            s.run_round(&mut env, parallel).unwrap();
        }
        assert_eq!(env.calls as u64, s.evaluations());
        s
    }

    #[test]
    fn finds_the_optimum_within_the_budget() {
        let rl = Rl { start_kp: 0.6, start_kd: 0.9, ..Rl::default() };
        let s = search(&rl, 1);
        assert_eq!(s.evaluations(), 30);
        assert_eq!(s.history()[0].0, s.start(), "the start is flown first");
        let (p, _) = s.best().unwrap();
        let (kp, kd) = s.grid().gains(p);
        let distance = ((kp - 1.0).powi(2) + (kd - 0.2).powi(2)).sqrt();
        assert!(distance <= 0.08, "best ({kp}, {kd}) is {distance:.3} from the optimum (1, 0.2)");
        let distinct: std::collections::BTreeSet<Point> = s.history().iter().map(|(p, _)| *p).collect();
        assert_eq!(distinct.len(), 30, "no pair is flown twice");
    }

    #[test]
    fn deterministic_and_resumable() {
        let rl = Rl::default();
        let whole = search(&rl, 2);
        assert!(whole == search(&rl, 2), "same evaluations, same choices");
        let mut part = BayesSearch::new(&rl);
        let mut env = Bowl { calls: 0 };
        for _ in 0..4 {
            part.run_round(&mut env, 2).unwrap();
        }
        let mut resumed = BayesSearch::from_json(&part.to_json(), &rl).unwrap();
        while !resumed.done() {
            resumed.run_round(&mut env, 2).unwrap();
        }
        assert!(resumed == whole, "a resumed search ends where an uninterrupted one does");
        let smaller = Rl { kp_max: 0.5, ..rl };
        assert!(BayesSearch::from_json(&part.to_json(), &smaller).is_err(), "another grid is refused");
    }

    #[test]
    fn the_start_wins_ties_and_a_divergence_does_not_flatten_the_model() {
        let rl = Rl { budget: 6, start_kp: 1.9, ..Rl::default() };
        let s = search(&rl, 1);
        assert!(s.history()[0].1.evaluation.diverged, "the start (1.9, 0) diverges on the bowl");
        let y = model_rewards(s.history());
        let finite = s.history().iter().filter(|(_, x)| !x.evaluation.diverged).map(|(_, x)| x.reward);
        let worst = finite.fold(f64::INFINITY, f64::min);
        assert_eq!(y[0], worst - 1.0);
        assert!(s.best().unwrap().1 > rl.divergence_penalty);
    }

    #[test]
    fn the_normal_cdf_and_expected_improvement() {
        assert!((normal_cdf(0.0) - 0.5).abs() < 1e-7);
        assert!((normal_cdf(1.96) - 0.975).abs() < 1e-4);
        assert!((normal_cdf(-1.96) - 0.025).abs() < 1e-4);
        assert_eq!(expected_improvement(2.0, 0.0, 1.0), 1.0);
        assert!(expected_improvement(0.0, 1.0, 0.0) > expected_improvement(0.0, 0.5, 0.0));
        assert!(expected_improvement(-5.0, 1.0, 0.0) < 1e-5);
    }

    #[test]
    fn the_model_interpolates_what_it_saw() {
        let x = [[0.1, 0.1], [0.5, 0.9], [0.9, 0.3], [0.3, 0.6]];
        let y = [1.0, 3.0, -2.0, 0.5];
        let m = Model::fit(&x, &y);
        for (xi, yi) in x.iter().zip(y) {
            let (mean, sd) = m.predict(*xi);
            assert!((mean - yi).abs() < 0.2 && sd < 0.5, "at {xi:?}: {mean} +- {sd}, saw {yi}");
        }
    }
}
