//! Norm-optimal ILC on a basis of hat functions, from the lifted model of the closed loop.
//!
//! The feedforward of a channel is piecewise linear between knots every D samples, u = Phi theta
//! (Phi: N+1 x p, hat functions). With the lifted model e_{k+1} = e_k + P Phi (theta_{k+1} -
//! theta_k), where P is the lower-triangular Toeplitz matrix of [`ClosedLoopModel`]'s Markov
//! parameters, the step that minimizes
//!
//! ```text
//! J = ||e_{k+1}||^2 + r ||theta_{k+1} - theta_k||^2
//! ```
//!
//! is `dtheta = -(A + r I)^-1 Phi^T P^T e_k` with A = Phi^T P^T P Phi. The law flies a fraction
//! `beta` of it. A is factored once per scenario (symmetric eigendecomposition, nalgebra), so any
//! weight r costs two p x p products per update. What the basis cannot represent (faster than
//! about 1 / (2 D dt)) is never learned: the basis is the law's Q-filter, and the weight r slows
//! the modes the loop barely moves (|H| small), which is where measurement noise would otherwise
//! be amplified.
//!
//! In the scenario's terms: `ilc.kp` is beta (1 = the full norm-optimal step) and `ilc.kd` the
//! relative weight w, r = w^2 lambda_max(A): with w = 0.1, a mode the loop moves 10x less than its
//! best-moved one is learned at half speed.

use crate::model::ClosedLoopModel;
use nalgebra::{DMatrix, DVector, SymmetricEigen};
use rlilc_contract::config::Scenario;
use std::sync::{Arc, Mutex};

/// One channel's lifted model on the basis.
#[derive(Debug)]
struct ChannelBasis {
    /// The error response to a whole hat, from its first sample on: column j >= 1 of P Phi is
    /// this from sample j D - D + 1, cut at the horizon (inputs past the horizon would only move
    /// errors past it). Shared by every column, so an update reads a few kB, not p columns.
    hat_response: Vec<f64>,
    /// Column 0: the hat at sample 0 has only its right half.
    first_column: Vec<f64>,
    spacing: usize,
    horizon: usize,
    knots: usize,
    /// A = V diag(lambda) V^T.
    eigenvalues: DVector<f64>,
    eigenvectors: DMatrix<f64>,
}

/// The lifted model of every channel on the hat basis, factored. Shared (it depends only on the
/// scenario's loop, not on the gains), read-only.
#[derive(Debug)]
pub struct NormOptimalModel {
    channels: [ChannelBasis; 3],
}

impl NormOptimalModel {
    /// Builds and factors the model of `scenario` (about 0.1 s per channel for the default
    /// 60 s horizon and 20-sample spacing).
    pub fn new(scenario: &Scenario) -> Self {
        let model = ClosedLoopModel::new(scenario);
        let horizon = scenario.horizon_samples();
        let spacing = scenario.basis_spacing();
        let channels = std::array::from_fn(|c| ChannelBasis::new(&model.markov[c], horizon, spacing));
        Self { channels }
    }

    /// The model of `scenario`, built once per distinct loop and horizon and shared: the learner
    /// builds thousands of controllers of the same scenario.
    pub fn shared(scenario: &Scenario) -> Arc<Self> {
        static CACHE: Mutex<Vec<(String, Arc<NormOptimalModel>)>> = Mutex::new(Vec::new());
        const KEEP: usize = 8;
        // Everything the model depends on, printed exactly (Debug of f64 round-trips).
        let key = format!(
            "{:?}|{:?}|{:?}|{}|{}",
            scenario.vehicle,
            scenario.pid,
            scenario.timing.dt_s,
            scenario.horizon_samples(),
            scenario.basis_spacing()
        );
        let mut cache = CACHE.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        if let Some((_, model)) = cache.iter().find(|(k, _)| *k == key) {
            return Arc::clone(model);
        }
        let model = Arc::new(Self::new(scenario));
        if cache.len() == KEEP {
            cache.remove(0);
        }
        cache.push((key, Arc::clone(&model)));
        model
    }

    /// Number of knots p.
    pub fn knots(&self) -> usize {
        self.channels[0].knots
    }

    /// The weight r of a relative weight w: w^2 lambda_max(A).
    pub fn weight(&self, channel: usize, relative: f64) -> f64 {
        relative * relative * self.channels[channel].eigenvalues.max()
    }

    /// The contraction of the learnable part of the error per iteration (model exact, noise
    /// free): the spectral radius of I - beta (A + r I)^-1 A, max_i |1 - beta lambda_i /
    /// (lambda_i + r)|. Below 1: every learnable mode shrinks monotonically; the error outside
    /// the basis's reach is left as it is (the error-space norm is then exactly 1).
    pub fn contraction(&self, channel: usize, beta: f64, relative_weight: f64) -> f64 {
        let r = self.weight(channel, relative_weight);
        self.channels[channel]
            .eigenvalues
            .iter()
            .map(|&l| (1.0 - beta * l / (l + r)).abs())
            .fold(0.0, f64::max)
    }

    /// The iteration matrix of the basis coefficients when the loop the law meets has Markov
    /// parameters `truth` instead of the model's (a true vehicle): theta_{k+1} = T theta_k + c,
    /// T = I - beta (A + r I)^-1 (P Phi)^T (P_true Phi). Returns (rho(T), ||T||_2). On the model
    /// itself this is the closed form of [`Self::contraction`]; on another plant T is not
    /// symmetric, and both numbers come from nalgebra (Schur, SVD) on the p x p matrix.
    pub fn iteration_on(&self, channel: usize, truth: &[f64], beta: f64, relative_weight: f64) -> (f64, f64) {
        let basis = &self.channels[channel];
        let other = ChannelBasis::responses(truth, basis.horizon, basis.spacing);
        let p = basis.knots;
        let mut cross = DMatrix::<f64>::zeros(p, p);
        for i in 0..p {
            let (si, ci) = basis.column(i);
            for j in 0..p {
                let (sj, cj) = other.column(j);
                let (from, to) = (si.max(sj), (si + ci.len()).min(sj + cj.len()));
                if from < to {
                    cross[(i, j)] = dot(&ci[from - si..to - si], &cj[from - sj..]);
                }
            }
        }
        let r = self.weight(channel, relative_weight);
        // (A + r I)^-1 = V diag(1 / (lambda + r)) V^T; a mode A does not move is not learned.
        let inverse = DVector::from_iterator(
            p,
            basis.eigenvalues.iter().map(|&l| if l + r > 0.0 { 1.0 / (l + r) } else { 0.0 }),
        );
        let solve = &basis.eigenvectors * DMatrix::from_diagonal(&inverse) * basis.eigenvectors.transpose();
        let t = DMatrix::<f64>::identity(p, p) - solve * cross * beta;
        let (norm, radius) = crate::certificate::norm_and_radius(&t);
        (radius, norm)
    }
}

impl ChannelBasis {
    /// The responses to the hats alone, without the factorisation.
    fn responses(markov: &[f64], horizon: usize, spacing: usize) -> Self {
        let knots = horizon.div_ceil(spacing) + 1;
        let respond = |hat: &dyn Fn(usize) -> f64, len_hat: usize| {
            let mut out = vec![0.0; len_hat + markov.len() - 1];
            for t in 0..len_hat {
                let weight = hat(t);
                for (o, h) in out[t..].iter_mut().zip(markov) {
                    *o += weight * h;
                }
            }
            out
        };
        let d = spacing as f64;
        Self {
            hat_response: respond(&|t| 1.0 - (t as f64 - (d - 1.0)).abs() / d, 2 * spacing - 1),
            first_column: respond(&|t| 1.0 - t as f64 / d, spacing),
            spacing,
            horizon,
            knots,
            eigenvalues: DVector::zeros(0),
            eigenvectors: DMatrix::zeros(0, 0),
        }
    }

    fn new(markov: &[f64], horizon: usize, spacing: usize) -> Self {
        let mut basis = Self::responses(markov, horizon, spacing);
        let knots = basis.knots;
        let mut a = DMatrix::<f64>::zeros(knots, knots);
        for i in 0..knots {
            let (si, ci) = basis.column(i);
            for j in i..knots {
                let (sj, cj) = basis.column(j);
                let to = (si + ci.len()).min(sj + cj.len());
                if sj >= to {
                    // Columns start in order and end in order: none later overlaps column i.
                    break;
                }
                let value = dot(&cj[..to - sj], &ci[sj - si..]);
                a[(i, j)] = value;
                a[(j, i)] = value;
            }
        }
        let eigen = SymmetricEigen::new(a);
        basis.eigenvalues = eigen.eigenvalues;
        basis.eigenvectors = eigen.eigenvectors;
        basis
    }

    /// Column j of P Phi: its first sample and its values up to the horizon.
    fn column(&self, j: usize) -> (usize, &[f64]) {
        let (start, values) = if j == 0 {
            (0, &self.first_column[..])
        } else {
            (j * self.spacing + 1 - self.spacing, &self.hat_response[..])
        };
        let len = values.len().min((self.horizon + 1).saturating_sub(start));
        (start, &values[..len])
    }
}

/// The law with its gains and scratch space (allocated once).
#[derive(Debug, Clone)]
pub struct NormOptimal {
    model: Arc<NormOptimalModel>,
    /// Phi^T P^T e, then V^T of it, then theta.
    projected: DVector<f64>,
    modal: DVector<f64>,
    step: DVector<f64>,
}

impl NormOptimal {
    /// The law of `scenario` on its (shared) lifted model.
    pub fn new(scenario: &Scenario) -> Self {
        let model = NormOptimalModel::shared(scenario);
        let p = model.knots();
        Self { model, projected: DVector::zeros(p), modal: DVector::zeros(p), step: DVector::zeros(p) }
    }

    /// The lifted model.
    pub fn model(&self) -> &NormOptimalModel {
        &self.model
    }

    /// Adds the norm-optimal step for `errors` (the error on channel `channel`'s axis, samples
    /// 0..=N) to `feedforward`, scaled by the step fraction `beta`, with relative weight `w`.
    /// No allocation.
    pub fn update(&mut self, channel: usize, feedforward: &mut [f64], errors: &[f64], beta: f64, w: f64) {
        let model = &*self.model;
        let basis = &model.channels[channel];
        debug_assert_eq!(errors.len(), basis.horizon + 1);
        for (j, b) in self.projected.iter_mut().enumerate() {
            let (start, column) = basis.column(j);
            *b = dot(column, &errors[start..]);
        }
        let r = model.weight(channel, w);
        self.modal.gemv_tr(1.0, &basis.eigenvectors, &self.projected, 0.0);
        for (m, &l) in self.modal.iter_mut().zip(basis.eigenvalues.iter()) {
            // A is positive semi-definite; a mode it does not move (l ~ 0) with r = 0 is not learned.
            *m = if l + r > 0.0 { -beta * *m / (l + r) } else { 0.0 };
        }
        self.step.gemv(1.0, &basis.eigenvectors, &self.modal, 0.0);
        // u += Phi dtheta: linear between knots.
        let d = basis.spacing;
        for (n, u) in feedforward.iter_mut().enumerate() {
            let (j, offset) = (n / d, n % d);
            let t = offset as f64 / d as f64;
            let next = if j + 1 < self.step.len() { self.step[j + 1] } else { 0.0 };
            *u += (1.0 - t) * self.step[j] + t * next;
        }
    }
}

/// The dot product of `a` with the start of `b`, in eight independent sums: a single running sum
/// waits on each addition's latency and was most of an update's time. The order is fixed, so the
/// twin and the processes still agree bit for bit.
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let b = &b[..a.len()];
    let mut lanes = [0.0f64; 8];
    let (a_chunks, a_rest) = a.as_chunks::<8>();
    let (b_chunks, b_rest) = b.as_chunks::<8>();
    for (x, y) in a_chunks.iter().zip(b_chunks) {
        for l in 0..8 {
            lanes[l] += x[l] * y[l];
        }
    }
    let tail: f64 = a_rest.iter().zip(b_rest).map(|(x, y)| x * y).sum();
    lanes.iter().sum::<f64>() + tail
}

#[cfg(test)]
mod tests {
    use super::*;

    fn short(duration_s: f64) -> Scenario {
        let mut s = Scenario::default();
        s.trajectory.duration_s = duration_s;
        s
    }

    /// Simulates the lifted model itself (a known linear system): e = e0 + P u.
    fn lifted_error(markov: &[f64], e0: &[f64], u: &[f64]) -> Vec<f64> {
        (0..e0.len())
            .map(|n| e0[n] + (0..=n).map(|m| markov.get(n - m).copied().unwrap_or(0.0) * u[m]).sum::<f64>())
            .collect()
    }

    #[test]
    fn converges_in_a_few_iterations_on_the_model_it_was_built_from() {
        let s = short(10.0);
        let horizon = s.horizon_samples();
        let markov = ClosedLoopModel::new(&s).markov;
        let mut law = NormOptimal::new(&s);
        for c in 0..3 {
            // A smooth error the basis can represent (after the relative degree), as a bias
            // and a slow transient leave.
            let e0: Vec<f64> = (0..=horizon)
                .map(|n| 0.3 * (1.0 - (-(n as f64) * 0.01).exp()) + 0.05 * (n as f64 * 0.005).sin())
                .collect();
            let mut u = vec![0.0; horizon + 1];
            let norm = |e: &[f64]| e.iter().map(|v| v.abs()).sum::<f64>();
            let first = norm(&e0);
            let mut e = e0.clone();
            let mut trace = vec![];
            for _ in 0..3 {
                law.update(c, &mut u, &e, 1.0, 0.0);
                e = lifted_error(&markov[c], &e0, &u);
                trace.push(norm(&e) / first);
            }
            // One step does what the basis can (least squares); what is left is finer than the
            // knots and the samples before the relative degree.
            assert!(trace[0] < 5e-3 && trace[2] <= trace[0] * (1.0 + 1e-9), "channel {c}: {trace:?}");
        }
    }

    #[test]
    fn the_contraction_is_below_one_for_steps_between_zero_and_two() {
        let s = short(10.0);
        let model = NormOptimalModel::new(&s);
        for c in 0..3 {
            assert!(model.contraction(c, 1.0, 0.01) < 1.0);
            assert!(model.contraction(c, 1.9, 0.0) < 1.0);
            assert!(model.contraction(c, 2.5, 0.0) > 1.0, "beyond 2 the best-moved mode overshoots");
        }
    }

    #[test]
    fn the_model_is_shared_between_controllers_of_one_loop() {
        let s = short(5.0);
        let (a, b) = (NormOptimalModel::shared(&s), NormOptimalModel::shared(&s));
        assert!(Arc::ptr_eq(&a, &b));
        let mut other = s.clone();
        other.pid.kpz = 5.0;
        assert!(!Arc::ptr_eq(&a, &NormOptimalModel::shared(&other)));
    }
}
