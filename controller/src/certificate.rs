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
//! [`Certificate::of`] certifies the model. [`Certificate::on`] flies the same law (built from the
//! model) on another plant: a true vehicle of `[plant]` or a sample of `[uncertainty]`, linearized
//! with its rotor lag, delays and drag; [`Certificate::worst_case`] takes the worst over every plant
//! the scenario declares. For the norm-optimal law on another plant the iteration matrix of the
//! basis coefficients is I - beta (A + r I)^-1 (P Phi)^T (P_true Phi), no longer symmetric.
//! A law the certificate accepts can still be undone by what no linear model holds (the
//! thrust-attitude coupling, saturation, noise), which is why the divergence guard stays.

use crate::ilc::Ilc;
use crate::model::{ClosedLoopModel, LinearPlant};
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
    /// Samples of the window the matrices were formed on (0: the whole horizon, norm-optimal).
    pub window_samples: usize,
    /// The feedback loop settles on the plant certified ([`ClosedLoopModel::decays`]); when it
    /// does not, every bound is infinite.
    pub feedback_settles: bool,
}

impl Certificate {
    /// The certificate of `scenario`'s learning law with its gains `ilc.kp`, `ilc.kd`, on the
    /// controller's model of the vehicle (what the law was built for).
    pub fn of(scenario: &Scenario) -> Self {
        Self::on(scenario, &LinearPlant::model(scenario))
    }

    /// The same law and gains flown on `plant`: the law is built from the model, the errors come
    /// from `plant`'s loop.
    pub fn on(scenario: &Scenario, plant: &LinearPlant) -> Self {
        let mut learning = scenario.clone();
        learning.run.method = Method::Ilc;
        let scenario = &learning;
        let ilc = Ilc::new(scenario);
        // The loop the law meets, when it is not the one the law was built on.
        let truth = (*plant != LinearPlant::model(scenario)).then(|| ClosedLoopModel::of(scenario, plant));
        if truth.as_ref().is_some_and(|t| !t.decays()) {
            let unbounded = ChannelBound { spectral_norm: f64::INFINITY, spectral_radius: f64::INFINITY };
            return Self { channels: [unbounded; 3], window_samples: 0, feedback_settles: false };
        }
        if let Some(law) = ilc.norm_optimal() {
            let (kp, kd) = (scenario.ilc.kp, scenario.ilc.kd);
            let channels = std::array::from_fn(|c| match &truth {
                None => {
                    let rho = law.model().contraction(c, kp, kd);
                    ChannelBound { spectral_norm: rho, spectral_radius: rho }
                }
                Some(truth) => {
                    let (spectral_radius, spectral_norm) =
                        law.model().iteration_on(c, &truth.markov[c], kp, kd);
                    ChannelBound { spectral_norm, spectral_radius }
                }
            });
            return Self { channels, window_samples: 0, feedback_settles: true };
        }
        let model = truth.unwrap_or_else(|| ClosedLoopModel::new(scenario));
        let dt = scenario.timing.dt_s;
        let window = ((WINDOW_S / dt).round() as usize).min(scenario.horizon_samples() + 1).max(1);
        let channels = std::array::from_fn(|c| {
            let t = iteration_matrix(scenario, &ilc, &model, c, window);
            let (spectral_norm, spectral_radius) = norm_and_radius(&t);
            ChannelBound { spectral_norm, spectral_radius }
        });
        Self { channels, window_samples: window, feedback_settles: true }
    }

    /// The certificate on every plant `scenario` declares: the model, `[plant]` if there is one,
    /// and each corner and the centre of `[uncertainty]` (sampled, not bounded: a plant between
    /// the samples is not covered).
    pub fn worst_case(scenario: &Scenario) -> WorstCase {
        let nominal = Self::of(scenario);
        let model = LinearPlant::model(scenario);
        let mut plants = vec![("the model".to_string(), model.clone())];
        if !scenario.plant.is_nominal() {
            plants.push(("[plant]".into(), LinearPlant::of(scenario, &scenario.plant)));
        }
        for (k, sample) in
            scenario.uncertainty.samples(&scenario.vehicle, scenario.timing.dt_s).iter().enumerate()
        {
            let v = sample.vehicle(&scenario.vehicle);
            let name = format!(
                "[uncertainty] plant {}: mass x{:.3}, inertia x{:.3}, rotor lag {:.3} s, delay {:.3} s",
                k + 1,
                v.mass_kg / scenario.vehicle.mass_kg,
                v.jxx_kg_m2 / scenario.vehicle.jxx_kg_m2,
                v.motor_time_constant_s,
                v.command_delay_s
            );
            plants.push((name, LinearPlant::of(scenario, sample)));
        }
        let count = plants.len();
        let (worst_plant, worst) = plants
            .into_iter()
            .map(|(name, plant)| (name, if plant == model { nominal } else { Self::on(scenario, &plant) }))
            .max_by(|a, b| a.1.severity().total_cmp(&b.1.severity()))
            .expect("the model is always one");
        WorstCase { nominal, worst, worst_plant, plants: count }
    }

    /// What ranks plants from the best to the worst: the radius once it reaches 1, the norm below.
    fn severity(&self) -> f64 {
        if self.radius() >= 1.0 - BOUNDARY { 10.0 + self.radius() } else { self.norm() }
    }

    /// The largest spectral norm of the three channels.
    pub fn norm(&self) -> f64 {
        self.channels.iter().map(|c| c.spectral_norm).fold(0.0, f64::max)
    }

    /// The largest spectral radius of the three channels.
    pub fn radius(&self) -> f64 {
        self.channels.iter().map(|c| c.spectral_radius).fold(0.0, f64::max)
    }

    /// Every channel converges monotonically (||T|| < 1 up to rounding: [`BOUNDARY`], so that a
    /// mode the law leaves alone, which has norm exactly 1 in exact arithmetic, does not count):
    /// the error shrinks every iteration. A radius below 1 with a norm above it converges only in
    /// the end, after growth a plant at the edge of its model can stall in (the circle at three
    /// times the inertia: norm 2.35, radius 0.75); with `[uncertainty]` the learner accepts only
    /// gains monotone on the worst sample.
    pub fn monotone(&self) -> bool {
        self.norm() < 1.0 + BOUNDARY
    }

    /// Some channel cannot converge (rho(T) > 1, beyond rounding).
    pub fn diverges(&self) -> bool {
        self.radius() > 1.0 + BOUNDARY
    }

    /// Neither proven to converge nor to diverge: rho(T) is 1 within rounding (a mode the law
    /// cannot move, as a lead below the relative degree leaves), and ||T|| is not below 1.
    pub fn undecided(&self) -> bool {
        !self.monotone() && !self.diverges() && self.radius() > 1.0 - BOUNDARY
    }

    /// One line for a table or a log: "||T|| 0.998 (monotone)".
    pub fn verdict(&self) -> String {
        let what = if !self.feedback_settles {
            "the feedback loop itself is unstable on this plant"
        } else if self.diverges() {
            "diverges"
        } else if self.monotone() {
            "monotone"
        } else if self.undecided() {
            "not proven: rho = 1"
        } else {
            "not monotone"
        };
        format!("{:.3} ({what})", self.norm())
    }
}

/// How close to 1 a norm or radius is taken to be 1 (rounding of the SVD and Schur
/// decompositions; an eigenvalue of a defective matrix is far less exact, which is why a
/// triangular matrix's radius is read off its diagonal instead).
pub const BOUNDARY: f64 = 1e-9;

/// The certificate over the plants a scenario declares ([`Certificate::worst_case`]).
#[derive(Debug, Clone, PartialEq)]
pub struct WorstCase {
    /// On the model.
    pub nominal: Certificate,
    /// On the plant where it is worst.
    pub worst: Certificate,
    /// Which plant that is.
    pub worst_plant: String,
    /// Plants checked (the model included).
    pub plants: usize,
}

impl WorstCase {
    /// "nominal 0.000 (monotone), worst 1.672 (diverges) on [plant] (2 plants, sampled)".
    pub fn verdict(&self) -> String {
        if self.plants == 1 {
            return self.nominal.verdict();
        }
        format!(
            "nominal {}, worst {} on {} ({} plants, sampled)",
            self.nominal.verdict(),
            self.worst.verdict(),
            self.worst_plant,
            self.plants
        )
    }
}

/// Most sweeps of the SVD and Schur iterations per row of the matrix (they need two or three):
/// a matrix they have not resolved by then is reported unbounded, never waited on.
const SWEEPS_PER_ROW: usize = 50;

/// (||t||_2, rho(t)); both infinite for a matrix with a non-finite entry or one whose
/// decompositions do not converge within [`SWEEPS_PER_ROW`] per row.
pub(crate) fn norm_and_radius(t: &DMatrix<f64>) -> (f64, f64) {
    if t.iter().any(|x| !x.is_finite()) {
        return (f64::INFINITY, f64::INFINITY);
    }
    let norm = nalgebra::SVD::try_new(t.clone(), false, false, f64::EPSILON, SWEEPS_PER_ROW * t.nrows())
        .map_or(f64::INFINITY, |svd| svd.singular_values.max());
    (norm, spectral_radius(t))
}

/// rho(t): read off the diagonal when `t` is triangular (its eigenvalues exactly; the Schur
/// decomposition of a unit triangular matrix, a Jordan block, is off by the n-th root of the
/// rounding: 1.00135 for the paper's PD law where 1 is exact), else from the Schur form.
fn spectral_radius(t: &DMatrix<f64>) -> f64 {
    let n = t.nrows();
    let lower = (0..n).all(|i| (i + 1..n).all(|j| t[(i, j)] == 0.0));
    let upper = (0..n).all(|i| (0..i).all(|j| t[(i, j)] == 0.0));
    if lower || upper {
        return (0..n).map(|i| t[(i, i)].abs()).fold(0.0, f64::max);
    }
    nalgebra::Schur::try_new(t.clone(), f64::EPSILON, SWEEPS_PER_ROW * t.nrows())
        .map_or(f64::INFINITY, |schur| {
            schur.complex_eigenvalues().iter().map(|z| z.norm()).fold(0.0, f64::max)
        })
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
    fn a_unit_triangular_matrix_is_not_proven_either_way() {
        // The faithful law has no Q-filter and a lead of 2 below the attitude channels' relative
        // degree of 4: L P is strictly lower triangular, T unit lower triangular, rho exactly 1.
        let c = Certificate::of(&with(IlcMode::Faithful, 0.6, 0.9));
        assert_eq!(c.channels[1].spectral_radius, 1.0, "{c:?}");
        assert!(c.undecided() && !c.diverges() && !c.monotone(), "{c:?}");
        assert!(c.verdict().contains("not proven"), "{}", c.verdict());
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

#[cfg(test)]
mod plant_tests {
    use super::*;
    use rlilc_contract::config::TrajectoryKind;

    fn circle() -> Scenario {
        let mut s = Scenario::default();
        s.trajectory.kind = TrajectoryKind::Circle;
        s
    }

    #[test]
    fn on_the_model_the_certificate_on_a_plant_is_the_closed_form() {
        let s = circle();
        let closed = Certificate::of(&s);
        let mut same = s.clone();
        same.plant.mass_kg = Some(s.vehicle.mass_kg);
        let worst = Certificate::worst_case(&same);
        assert_eq!(worst.nominal, closed);
        assert_eq!(worst.worst, closed, "a [plant] equal to the model is the model");
    }

    #[test]
    fn the_worst_case_flags_the_circle_at_three_times_the_inertia() {
        let mut s = circle();
        s.uncertainty.inertia_factor = [1.0, 3.0];
        let worst = Certificate::worst_case(&s);
        assert!(worst.nominal.monotone(), "{worst:?}");
        assert!(!worst.worst.monotone(), "{worst:?}");
        assert!(worst.worst_plant.contains("inertia x3.000"), "{}", worst.worst_plant);
        // ||T|| 2.352 there, rho 0.745: it converges in the end, not monotonically.
        assert!(worst.worst.norm() > 2.0 && worst.worst.radius() < 1.0, "{worst:?}");
    }
}
