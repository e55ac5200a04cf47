//! `[ilc]`: the iterative-learning law (SPEC section 5) and the bounds of its gains, which the
//! learner's grid shares.

use super::{ConfigError, MAX_ITERATIONS, Num, value, within};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// How the ILC learning gains are scaled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum IlcMode {
    /// The paper literally: L_P = K_P, L_D = K_D on every channel, no Q-filter.
    Faithful,
    /// K_P, K_D multiply each loop's DC inverse (m k_pz [N/m], k_pxy/g [rad/m]); zero-phase Q-filter.
    Normalized,
    /// Model-based: the norm-optimal step on a basis of hat functions every
    /// `basis_spacing_samples`, from the lifted model of the closed loop. K_P is the fraction of
    /// the step flown, K_D the relative weight on input change (`docs/CONTROL.md`).
    NormOptimal,
}

impl IlcMode {
    /// The name in a scenario file.
    pub fn name(self) -> &'static str {
        match self {
            Self::Faithful => "faithful",
            Self::Normalized => "normalized",
            Self::NormOptimal => "norm-optimal",
        }
    }
}

/// How the D term of the learning law is formed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum IlcForm {
    /// e(n+lead) - e(n+lead-1): K_D in the units of K_P (Bristow's survey).
    Difference,
    /// (e(n+lead) - e(n+lead-1)) / dt: K_D in seconds.
    Derivative,
}

/// PD-type ILC (SPEC section 5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Ilc {
    /// `norm-optimal` (recommended: model-based), `normalized` (PD-type on each loop's DC inverse,
    /// Q-filtered) or `faithful` (the paper's raw gains, no filter).
    pub mode: IlcMode,
    /// Proportional learning gain K_P, |K_P| at most [`MAX_LEARNING_GAIN`].
    pub kp: f64,
    /// Derivative learning gain K_D, |K_D| at most [`MAX_LEARNING_GAIN`].
    pub kd: f64,
    /// `difference` or `derivative` form of the D term.
    pub form: IlcForm,
    /// Lead of the thrust channel [samples]. Paper: 2 (the relative degree under forward Euler).
    pub lead_z: u32,
    /// Lead of the pitch and roll channels [samples]. Paper: 2.
    pub lead_xy: u32,
    /// Cut-off of the zero-phase Q-filter (normalized mode; 0 disables it) [Hz]: 0, or from
    /// [`MIN_Q_CUTOFF_HZ`] up to below the Nyquist frequency 0.5 / `timing.dt_s`.
    pub q_cutoff_hz: f64,
    /// Cut-off of the Q-filter of the pitch and roll channels [Hz], the same rule; unset: the
    /// same as `q_cutoff_hz`. The horizontal loops are slower than the vertical one, and a filter
    /// set for thrust leaves their start-up transient (`docs/CONTROL.md`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub q_cutoff_xy_hz: Option<f64>,
    /// An iteration whose total error exceeds this factor times the first's marks the run diverged;
    /// in (1, 1e6].
    pub divergence_factor: f64,
    /// Knot spacing of the norm-optimal law's basis [samples], 1 to [`MAX_BASIS_SPACING`]. A
    /// horizon that would need more than [`MAX_BASIS_KNOTS`] knots spaces them further
    /// ([`Scenario::basis_spacing`](super::Scenario::basis_spacing)).
    pub basis_spacing_samples: u32,
    /// Iteration-varying learning gain (every mode): after this many updates the k-th further
    /// update is scaled by 1 / (k + 2), so the feedforward becomes the running mean of what the
    /// iterations taught and non-repeating noise averages out instead of being learned in.
    /// 0 keeps the gain constant. At most [`MAX_ITERATIONS`]. Unset: the law's own default
    /// ([`Ilc::averaging_after`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub averaging_after: Option<u32>,
    /// Identify the loop's delay from the first iteration flown without feedforward and rebuild
    /// the learning law's model with it (`vehicle.command_delay_s` replaced; up to
    /// [`MAX_IDENTIFIED_DELAY_S`]). Off: the model keeps `vehicle.command_delay_s`.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub identify_delay: bool,
}

/// The longest delay the controller looks for in its first iteration's data [s].
pub const MAX_IDENTIFIED_DELAY_S: f64 = 0.3;

impl Default for Ilc {
    fn default() -> Self {
        Self {
            mode: IlcMode::NormOptimal,
            kp: 1.0,
            kd: 0.0,
            form: IlcForm::Difference,
            lead_z: 2,
            lead_xy: 2,
            q_cutoff_hz: 0.2,
            q_cutoff_xy_hz: None,
            divergence_factor: 20.0,
            basis_spacing_samples: 20,
            averaging_after: None,
            identify_delay: false,
        }
    }
}

impl Ilc {
    /// The Q-filter cut-off of the pitch and roll channels [Hz].
    pub fn q_cutoff_xy_hz(&self) -> f64 {
        self.q_cutoff_xy_hz.unwrap_or(self.q_cutoff_hz)
    }

    /// Updates after which the learning gain decays: `averaging_after` if set, else 2 for the
    /// norm-optimal law (it lands in one step, so averaging from the third keeps the noise out)
    /// and 0 (constant gain) for the PD laws, whose slower convergence a decaying gain would
    /// stall (`docs/CONTROL.md`).
    pub fn averaging_after(&self) -> u32 {
        self.averaging_after.unwrap_or(match self.mode {
            IlcMode::NormOptimal => 2,
            IlcMode::Faithful | IlcMode::Normalized => 0,
        })
    }

    /// Checks the section; the Q-filters' cut-offs lie below the Nyquist frequency of the
    /// period `dt_s`.
    pub(super) fn validate(&self, dt_s: f64) -> Result<(), ConfigError> {
        within("ilc.kp", self.kp, -MAX_LEARNING_GAIN, MAX_LEARNING_GAIN, "")?;
        within("ilc.kd", self.kd, -MAX_LEARNING_GAIN, MAX_LEARNING_GAIN, "")?;
        if self.lead_z > 100 {
            return Err(value("ilc.lead_z", format!("at most 100 samples, got {}", self.lead_z)));
        }
        if self.lead_xy > 100 {
            return Err(value("ilc.lead_xy", format!("at most 100 samples, got {}", self.lead_xy)));
        }
        let nyquist = 0.5 / dt_s;
        for (key, cutoff) in
            [("ilc.q_cutoff_hz", self.q_cutoff_hz), ("ilc.q_cutoff_xy_hz", self.q_cutoff_xy_hz())]
        {
            if !(cutoff == 0.0 || (cutoff >= MIN_Q_CUTOFF_HZ && cutoff < nyquist)) {
                return Err(value(
                    key,
                    format!(
                        "must be 0 (no filter) or lie in [{MIN_Q_CUTOFF_HZ}, {nyquist}) Hz (below the Nyquist \
                         frequency of timing.dt_s = {} s), got {}",
                        Num(dt_s),
                        Num(cutoff)
                    ),
                ));
            }
        }
        if !(1..=MAX_BASIS_SPACING).contains(&self.basis_spacing_samples) {
            return Err(value(
                "ilc.basis_spacing_samples",
                format!("must lie in 1 to {MAX_BASIS_SPACING} samples, got {}", self.basis_spacing_samples),
            ));
        }
        if let Some(after) = self.averaging_after.filter(|&a| a > MAX_ITERATIONS) {
            return Err(value(
                "ilc.averaging_after",
                format!("must be 0 (constant gain) to {MAX_ITERATIONS} updates, got {after}"),
            ));
        }
        if !(self.divergence_factor > 1.0 && self.divergence_factor <= 1e6) {
            return Err(value(
                "ilc.divergence_factor",
                format!("must lie in (1, 1e6], got {}", Num(self.divergence_factor)),
            ));
        }
        Ok(())
    }
}

/// Largest |K_P|, |K_D| of the learning law and of the learner's grid: in normalized mode 1 is
/// the loop's DC inverse, so 100 is far past divergence.
pub const MAX_LEARNING_GAIN: f64 = 100.0;
/// The paper's learning gains (K_P, K_D) (its Table 2 start state), for its PD-type law.
pub const PAPER_LEARNING_GAINS: (f64, f64) = (0.6, 0.9);
/// Largest knot spacing of the norm-optimal law's basis [samples] (10 s at the default rate).
pub const MAX_BASIS_SPACING: u32 = 1000;
/// Most knots of the norm-optimal law's basis: its matrix is factored once, in O(knots^3)
/// (0.3 s for 301 knots, the default landing's; a few seconds for this many).
pub const MAX_BASIS_KNOTS: usize = 601;
/// Lowest non-zero Q-filter cut-off [Hz]: below it the filter's coefficients lose every digit.
pub const MIN_Q_CUTOFF_HZ: f64 = 1e-3;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::assert_refused;

    #[test]
    fn the_defaults_pass() {
        Ilc::default().validate(0.01).unwrap();
    }

    #[test]
    fn each_bound_names_its_key() {
        let ok = Ilc::default();
        for (bad, key, says) in [
            (Ilc { kp: -100.5, ..ok.clone() }, "ilc.kp", "must lie in [-100, 100], got -100.5"),
            (Ilc { kp: 1e300, ..ok.clone() }, "ilc.kp", "got 1e300"),
            (Ilc { kd: -101.0, ..ok.clone() }, "ilc.kd", "got -101"),
            (Ilc { kd: f64::NAN, ..ok.clone() }, "ilc.kd", "got NaN"),
            (Ilc { lead_z: 101, ..ok.clone() }, "ilc.lead_z", "at most 100 samples, got 101"),
            (Ilc { lead_xy: 101, ..ok.clone() }, "ilc.lead_xy", "at most 100 samples, got 101"),
            (
                Ilc { q_cutoff_hz: 1e-300, ..ok.clone() },
                "ilc.q_cutoff_hz",
                "must be 0 (no filter) or lie in [0.001, 50)",
            ),
            (Ilc { q_cutoff_hz: 50.0, ..ok.clone() }, "ilc.q_cutoff_hz", "timing.dt_s = 0.01 s), got 50"),
            (Ilc { q_cutoff_xy_hz: Some(-1.0), ..ok.clone() }, "ilc.q_cutoff_xy_hz", "got -1"),
            (Ilc { q_cutoff_xy_hz: Some(50.0), ..ok.clone() }, "ilc.q_cutoff_xy_hz", "got 50"),
            (
                Ilc { basis_spacing_samples: 0, ..ok.clone() },
                "ilc.basis_spacing_samples",
                "1 to 1000 samples, got 0",
            ),
            (Ilc { basis_spacing_samples: 1001, ..ok.clone() }, "ilc.basis_spacing_samples", "got 1001"),
            (
                Ilc { averaging_after: Some(1001), ..ok.clone() },
                "ilc.averaging_after",
                "0 (constant gain) to 1000",
            ),
            (
                Ilc { divergence_factor: 1.0, ..ok.clone() },
                "ilc.divergence_factor",
                "must lie in (1, 1e6], got 1",
            ),
            (Ilc { divergence_factor: f64::INFINITY, ..ok.clone() }, "ilc.divergence_factor", "got inf"),
        ] {
            assert_refused(bad.validate(0.01), key, says);
        }
    }

    #[test]
    fn the_bounds_themselves_pass() {
        let ok = Ilc::default();
        for good in [
            Ilc { kp: -100.0, kd: 100.0, lead_z: 100, lead_xy: 0, ..ok.clone() },
            Ilc { q_cutoff_hz: 0.0, q_cutoff_xy_hz: Some(MIN_Q_CUTOFF_HZ), ..ok.clone() },
            Ilc { q_cutoff_hz: 49.9, basis_spacing_samples: 1000, averaging_after: Some(1000), ..ok.clone() },
            Ilc { divergence_factor: 1e6, averaging_after: Some(0), ..ok.clone() },
        ] {
            good.validate(0.01).unwrap();
        }
    }
}
