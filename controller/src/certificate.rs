//! The convergence certificate of a learning law and its gains, from the lifted model.
//!
//! Per channel, with the lifted model e_k = e_0 + P u_k (P: the lower-triangular Toeplitz matrix
//! of [`ClosedLoopModel`]'s Markov parameters) a learning law u_{k+1} = Q (u_k + L e_k) flies
//!
//! ```text
//! u_{k+1} = T u_k + Q L e_0,   T = Q (I + L P)
//! ```
//!
//! (the sign of each channel's correction is inside L). The feedforward converges for every
//! e_0 when the spectral radius rho(T) < 1, and monotonically, with no transient growth on the
//! way, when the spectral norm ||T||_2 < 1 (Bristow, Tharayil and Alleyne 2006, section 4). For
//! the PD-type laws T is formed on the first [`WINDOW_S`] of the horizon (a finite section; for a
//! Toeplitz operator its norm grows towards the H-infinity norm as the window grows) and both
//! numbers come from nalgebra (SVD and Schur). For the norm-optimal law the iteration matrix on
//! the basis is I - beta (A + r I)^-1 A, whose eigenvalues are known in closed form from A's.
//!
//! What this certifies is the model. A law that the certificate accepts can still be undone by
//! what the model leaves out (the thrust-attitude coupling, saturation, noise), which is why the
//! divergence guard stays.

use crate::ilc::Ilc;
use crate::model::ClosedLoopModel;
use crate::qfilter::ZeroPhaseFilter;
use nalgebra::DMatrix;
use rlilc_contract::config::Scenario;
use rlilc_contract::wire::Method;

/// The window of the horizon the PD-type laws' matrices are formed on [s]: far longer than the
/// attitude channels' relative degree (4 samples) and the lead, short
/// enough that the SVD and Schur decomposition of three such matrices take about 0.1 s.
pub const WINDOW_S: f64 = 2.0;

/// One channel's bound.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChannelBound {
    /// ||T||_2: below 1, the feedforward error shrinks monotonically.
    pub spectral_norm: f64,
    /// rho(T): below 1, it converges (perhaps after transient growth).
    pub spectral_radius: f64,
}

/// The bound of every channel (thrust, pitch, roll) for one law and gain set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Certificate {
    /// Per channel.
    pub channels: [ChannelBound; 3],
    /// Samples of the window the matrices were formed on (0: closed form, norm-optimal).
    pub window_samples: usize,
}

impl Certificate {
    /// The certificate of `scenario`'s learning law with its gains `ilc.kp`, `ilc.kd`.
    pub fn of(scenario: &Scenario) -> Self {
        let mut learning = scenario.clone();
        learning.run.method = Method::Ilc;
        let scenario = &learning;
        let ilc = Ilc::new(scenario);
        if let Some(law) = ilc.norm_optimal() {
            let channels = std::array::from_fn(|c| {
                let rho = law.model().contraction(c, scenario.ilc.kp, scenario.ilc.kd);
                ChannelBound { spectral_norm: rho, spectral_radius: rho }
            });
            return Self { channels, window_samples: 0 };
        }
        let model = ClosedLoopModel::new(scenario);
        let dt = scenario.timing.dt_s;
        let window = ((WINDOW_S / dt).round() as usize).min(scenario.horizon_samples() + 1).max(1);
        let channels = std::array::from_fn(|c| {
            let t = iteration_matrix(scenario, &ilc, &model, c, window);
            let spectral_norm = t.singular_values().max();
            let spectral_radius = t.complex_eigenvalues().iter().map(|z| z.norm()).fold(0.0, f64::max);
            ChannelBound { spectral_norm, spectral_radius }
        });
        Self { channels, window_samples: window }
    }

    /// The largest spectral norm of the three channels.
    pub fn norm(&self) -> f64 {
        self.channels.iter().map(|c| c.spectral_norm).fold(0.0, f64::max)
    }

    /// The largest spectral radius of the three channels.
    pub fn radius(&self) -> f64 {
        self.channels.iter().map(|c| c.spectral_radius).fold(0.0, f64::max)
    }

    /// Every channel converges monotonically (||T|| < 1 up to rounding: 1e-9, so that a mode the
    /// law leaves alone, which has norm exactly 1 in exact arithmetic, does not count).
    pub fn monotone(&self) -> bool {
        self.norm() < 1.0 + 1e-9
    }

    /// Some channel cannot converge (rho(T) > 1).
    pub fn diverges(&self) -> bool {
        self.radius() > 1.0 + 1e-9
    }

    /// One line for a table or a log: "||T|| 0.998 (monotone)".
    pub fn verdict(&self) -> String {
        let what = if self.diverges() {
            "diverges"
        } else if self.monotone() {
            "monotone"
        } else {
            "not monotone"
        };
        format!("{:.3} ({what})", self.norm())
    }
}

/// T = Q (I + L P) of a PD-type law on the first `window` samples of channel `channel`.
fn iteration_matrix(
    scenario: &Scenario,
    ilc: &Ilc,
    model: &ClosedLoopModel,
    channel: usize,
    window: usize,
) -> DMatrix<f64> {
    let h = &model.markov[channel];
    let p = DMatrix::from_fn(
        window,
        window,
        |n, m| if n >= m { h.get(n - m).copied().unwrap_or(0.0) } else { 0.0 },
    );
    let (lp, ld) = ilc.channel_gains(channel);
    let lead = ilc.lead(channel);
    let d_scale = ilc.difference_scale();
    let sign = Ilc::correction_sign(channel);
    // (L e)(n) = sign (lp e(n + lead) + ld d_scale (e(n + lead) - e(n + lead - 1))).
    let mut l = DMatrix::<f64>::zeros(window, window);
    for n in 0..window {
        if n + lead < window {
            l[(n, n + lead)] += sign * (lp + ld * d_scale);
        }
        if n + lead >= 1 && n + lead - 1 < window {
            l[(n, n + lead - 1)] -= sign * ld * d_scale;
        }
    }
    let mut t = DMatrix::<f64>::identity(window, window) + l * p;
    let cutoff = crate::ilc::q_cutoff_hz(&scenario.ilc, channel);
    if cutoff > 0.0 {
        let mut filter = ZeroPhaseFilter::<1>::new(cutoff, 1.0 / scenario.timing.dt_s, window);
        let mut column = vec![0.0; window];
        for j in 0..window {
            column.copy_from_slice(t.column(j).as_slice());
            filter.apply(&mut column);
            t.column_mut(j).copy_from_slice(&column);
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;
    use rlilc_contract::config::IlcMode;

    fn with(mode: IlcMode, kp: f64, kd: f64) -> Scenario {
        let mut s = Scenario::default();
        s.ilc.mode = mode;
        s.ilc.kp = kp;
        s.ilc.kd = kd;
        s
    }

    #[test]
    fn the_papers_gains_used_literally_are_refused() {
        // SPEC section 5: one K_P = 0.6 for thrust [N/m] and attitude [rad/m] is ~6x too large
        // for attitude; the twin shows it diverging in every seed.
        let c = Certificate::of(&with(IlcMode::Faithful, 0.6, 0.9));
        assert!(!c.monotone(), "{c:?}");
        assert!(c.channels[1].spectral_norm > 2.0, "{c:?}");
    }

    #[test]
    fn a_horizon_shorter_than_the_window_is_certified_on_what_there_is() {
        let mut s = with(IlcMode::Normalized, 1.0, 0.0);
        s.trajectory.duration_s = 0.05;
        let c = Certificate::of(&s);
        assert_eq!(c.window_samples, 6);
        assert!(c.norm().is_finite(), "{c:?}");
    }

    #[test]
    fn the_default_law_and_the_norm_optimal_law_are_certified() {
        let c = Certificate::of(&Scenario::default());
        assert!(c.monotone() && !c.diverges(), "{c:?}");
        let c = Certificate::of(&with(IlcMode::NormOptimal, 1.0, 0.05));
        assert!(c.monotone() && c.norm() < 1.0, "{c:?}");
        let c = Certificate::of(&with(IlcMode::NormOptimal, 2.5, 0.0));
        assert!(c.diverges(), "beyond twice the norm-optimal step: {c:?}");
    }
}
