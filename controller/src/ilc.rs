//! PD-type iterative learning feedforward (`SPEC.md` section 5).
//!
//! Three channels, each indexed by sample number n = 0..=N: the thrust feedforward U1_ff [N] learns
//! from e_z, the pitch feedforward theta_ff [rad] from e_x, the roll feedforward phi_ff [rad] from
//! e_y. After iteration k, with lead lambda and ebar(n) = e_k(n + lambda) (0 past the horizon):
//!
//! ```text
//! U1_ff    <- Q[ U1_ff    - (L_P ebar_z + L_D dbar_z) ]     (NED: more thrust lifts, e_z < 0 above)
//! theta_ff <- Q[ theta_ff - (L_P ebar_x + L_D dbar_x) ]     (nose down moves toward +x)
//! phi_ff   <- Q[ phi_ff   + (L_P ebar_y + L_D dbar_y) ]     (right roll moves toward +y)
//! ```
//!
//! A flipped sign diverges in one iteration; the unit tests pin each one.
//!
//! The `norm-optimal` mode replaces this PD correction by the model-based step of
//! [`crate::norm_optimal`]. In every mode an optional iteration-varying gain
//! (`ilc.averaging_after`, by default on for the norm-optimal law only) scales the k-th correction
//! after the first `a` by 1 / (k + 2).

use crate::norm_optimal::NormOptimal;
use crate::qfilter::ZeroPhaseFilter;
use rlilc_contract::config::{Ilc as IlcConfig, IlcForm, IlcMode, Scenario};
use rlilc_contract::wire::Method;

/// Channel index of the thrust feedforward.
pub const THRUST: usize = 0;
/// Channel index of the pitch feedforward.
pub const PITCH: usize = 1;
/// Channel index of the roll feedforward.
pub const ROLL: usize = 2;

/// For each channel: which error axis it learns from, and the sign of the correction.
const CHANNEL_AXIS: [usize; 3] = [2, 0, 1];
const CHANNEL_SIGN: [f64; 3] = [-1.0, -1.0, 1.0];

/// The learned feedforward: one value per channel and sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Feedforward {
    /// `channels[c][n]`, c in [`THRUST`], [`PITCH`], [`ROLL`].
    pub channels: [Vec<f64>; 3],
}

impl Feedforward {
    /// All zero over `horizon + 1` samples.
    pub fn zeros(horizon: usize) -> Self {
        Self { channels: [vec![0.0; horizon + 1], vec![0.0; horizon + 1], vec![0.0; horizon + 1]] }
    }

    /// The three channels at sample n (zero past the horizon).
    #[inline]
    pub fn at(&self, n: usize) -> [f64; 3] {
        if n < self.channels[0].len() {
            [self.channels[0][n], self.channels[1][n], self.channels[2][n]]
        } else {
            [0.0; 3]
        }
    }

    /// Sets every value to zero.
    pub fn clear(&mut self) {
        for c in &mut self.channels {
            c.fill(0.0);
        }
    }

    /// True when any value is non-zero.
    pub fn is_active(&self) -> bool {
        self.channels.iter().any(|c| c.iter().any(|&v| v != 0.0))
    }

    /// Index of the last sample, N.
    pub fn horizon(&self) -> usize {
        self.channels[0].len() - 1
    }

    /// The first value beyond its channel's limit (|v| > limit, or not finite), as
    /// (channel, sample, value): a feedforward no vehicle can fly
    /// ([`rlilc_contract::limits::feedforward_limits`]).
    pub fn beyond(&self, limits: &[f64; 3]) -> Option<(usize, usize, f64)> {
        self.channels.iter().zip(limits).enumerate().find_map(|(c, (channel, &limit))| {
            channel.iter().position(|v| !(v.is_finite() && v.abs() <= limit)).map(|n| (c, n, channel[n]))
        })
    }
}

/// The learning law, with its gains and scratch space.
#[derive(Debug, Clone)]
pub struct Ilc {
    mode: IlcMode,
    form: IlcForm,
    lead: [usize; 3],
    /// Per-channel scale of K_P and K_D: 1 in faithful mode, the loop's DC inverse in normalized.
    base: [f64; 3],
    kp: f64,
    kd: f64,
    dt_s: f64,
    /// The Q-filters of the PD law (normalized mode).
    filter: QFilter,
    /// `correction[n][c]`: the channels' updated feedforward before the Q-filter.
    correction: Vec<[f64; 3]>,
    /// The model-based law (norm-optimal mode) and one axis of the error for it.
    norm_optimal: Option<NormOptimal>,
    axis_error: Vec<f64>,
    /// Updates after which the gain decays (0: never).
    averaging_after: u32,
    /// Updates folded into the feedforward since it was last zero.
    updates: u32,
}

impl Ilc {
    /// From the scenario's `ilc` section and the PID gains it normalizes by.
    pub fn new(scenario: &Scenario) -> Self {
        let ilc = &scenario.ilc;
        let horizon = scenario.horizon_samples();
        let base = match ilc.mode {
            IlcMode::Faithful | IlcMode::NormOptimal => [1.0; 3],
            IlcMode::Normalized => {
                let xy = scenario.pid.kpxy / scenario.vehicle.gravity_m_s2;
                [scenario.vehicle.mass_kg * scenario.pid.kpz, xy, xy]
            }
        };
        let filter = QFilter::new(
            q_cutoff_hz(ilc, THRUST),
            q_cutoff_hz(ilc, PITCH),
            1.0 / scenario.timing.dt_s,
            horizon + 1,
        );
        Self {
            mode: ilc.mode,
            form: ilc.form,
            lead: [ilc.lead_z as usize, ilc.lead_xy as usize, ilc.lead_xy as usize],
            base,
            kp: ilc.kp,
            kd: ilc.kd,
            dt_s: scenario.timing.dt_s,
            filter,
            correction: vec![[0.0; 3]; horizon + 1],
            // Only a learning controller needs the lifted model (about 0.3 s to factor once per
            // process and loop, then shared).
            norm_optimal: (ilc.mode == IlcMode::NormOptimal && scenario.run.method == Method::Ilc)
                .then(|| NormOptimal::new(scenario)),
            axis_error: vec![0.0; horizon + 1],
            averaging_after: ilc.averaging_after(),
            updates: 0,
        }
    }

    /// Updates folded into the feedforward since it was last zero (the iteration-varying gain
    /// counts them; they are saved with the feedforward).
    pub fn updates(&self) -> u32 {
        self.updates
    }

    /// Sets the update count (a restored or cleared feedforward).
    pub fn set_updates(&mut self, updates: u32) {
        self.updates = updates;
    }

    /// The scale of the next correction: 1, or 1 / (k + 2) for the k-th update after
    /// `averaging_after` (k = 0, 1, ...), which makes the feedforward the running mean of the
    /// corrections from there on.
    pub fn gain_scale(&self) -> f64 {
        match self.updates.checked_sub(self.averaging_after) {
            Some(k) if self.averaging_after > 0 => 1.0 / (f64::from(k) + 2.0),
            _ => 1.0,
        }
    }

    /// The model-based law, in norm-optimal mode.
    pub fn norm_optimal(&self) -> Option<&NormOptimal> {
        self.norm_optimal.as_ref()
    }

    /// The learning gains (K_P, K_D).
    pub fn gains(&self) -> (f64, f64) {
        (self.kp, self.kd)
    }

    /// Sets the learning gains (validated by the caller).
    pub fn set_gains(&mut self, kp: f64, kd: f64) {
        self.kp = kp;
        self.kd = kd;
    }

    /// Faithful or normalized.
    pub fn mode(&self) -> IlcMode {
        self.mode
    }

    /// The lead of a channel [samples].
    pub fn lead(&self, channel: usize) -> usize {
        self.lead[channel]
    }

    /// What the PD law's difference e(n + lead) - e(n + lead - 1) is multiplied by: 1, or 1/dt in
    /// the derivative form.
    pub fn difference_scale(&self) -> f64 {
        match self.form {
            IlcForm::Difference => 1.0,
            IlcForm::Derivative => 1.0 / self.dt_s,
        }
    }

    /// The sign of a channel's PD correction (NED, e = p_d - y).
    pub fn correction_sign(channel: usize) -> f64 {
        CHANNEL_SIGN[channel]
    }

    /// The effective (L_P, L_D) of a channel in physical units.
    pub fn channel_gains(&self, channel: usize) -> (f64, f64) {
        (self.kp * self.base[channel], self.kd * self.base[channel])
    }

    /// One learning step: updates `ff` from the measured errors e_k(n), n = 0..=N, of the
    /// iteration just flown. No allocation.
    pub fn update(&mut self, ff: &mut Feedforward, errors: &[[f64; 3]]) {
        let horizon = ff.horizon();
        assert_eq!(errors.len(), horizon + 1, "one error per sample of the horizon");
        let scale = self.gain_scale();
        self.updates = self.updates.saturating_add(1);
        if let Some(law) = &mut self.norm_optimal {
            for (c, channel) in ff.channels.iter_mut().enumerate() {
                for (e, sample) in self.axis_error.iter_mut().zip(errors) {
                    *e = sample[CHANNEL_AXIS[c]];
                }
                law.update(c, channel, &self.axis_error, scale * self.kp, self.kd);
            }
            return;
        }
        let d_scale = self.difference_scale();
        let gains: [(f64, f64); 3] = std::array::from_fn(|c| {
            let (lp, ld) = self.channel_gains(c);
            (scale * lp, scale * ld)
        });
        let err = |m: usize, axis: usize| if m <= horizon { errors[m][axis] } else { 0.0 };
        for (n, corrected) in self.correction.iter_mut().enumerate() {
            for c in 0..3 {
                let (axis, lead, (lp, ld)) = (CHANNEL_AXIS[c], self.lead[c], gains[c]);
                let ebar = err(n + lead, axis);
                // e(n + lead - 1); with lead 0 the "previous" sample is n - 1 (0 at n = 0).
                let before = if n + lead >= 1 { err(n + lead - 1, axis) } else { 0.0 };
                let dbar = (ebar - before) * d_scale;
                corrected[c] = ff.channels[c][n] + CHANNEL_SIGN[c] * (lp * ebar + ld * dbar);
            }
        }
        self.filter.apply(&mut self.correction);
        for (c, channel) in ff.channels.iter_mut().enumerate() {
            for (v, corrected) in channel.iter_mut().zip(&self.correction) {
                *v = corrected[c];
            }
        }
    }
}

/// The Q-filter cut-off of a channel [Hz]: `q_cutoff_hz` for thrust, `q_cutoff_xy_hz` for pitch
/// and roll, in the one mode that filters (normalized); 0 (no filter) otherwise.
pub fn q_cutoff_hz(ilc: &IlcConfig, channel: usize) -> f64 {
    match (ilc.mode, channel) {
        (IlcMode::Normalized, THRUST) => ilc.q_cutoff_hz,
        (IlcMode::Normalized, _) => ilc.q_cutoff_xy_hz(),
        _ => 0.0,
    }
}

/// The PD law's zero-phase Q-filters: none, one cut-off for all three channels (filtered in one
/// interleaved pass), or one for thrust and another for pitch and roll.
#[derive(Debug, Clone)]
enum QFilter {
    None,
    Shared(ZeroPhaseFilter<3>),
    Split {
        z: Option<ZeroPhaseFilter<1>>,
        xy: Option<ZeroPhaseFilter<2>>,
        z_lane: Vec<[f64; 1]>,
        xy_lanes: Vec<[f64; 2]>,
    },
}

impl QFilter {
    /// Cut-offs of 0 disable a channel's filter.
    fn new(cutoff_z_hz: f64, cutoff_xy_hz: f64, sample_hz: f64, len: usize) -> Self {
        if cutoff_z_hz == cutoff_xy_hz {
            return if cutoff_z_hz > 0.0 {
                Self::Shared(ZeroPhaseFilter::new(cutoff_z_hz, sample_hz, len))
            } else {
                Self::None
            };
        }
        Self::Split {
            z: (cutoff_z_hz > 0.0).then(|| ZeroPhaseFilter::new(cutoff_z_hz, sample_hz, len)),
            xy: (cutoff_xy_hz > 0.0).then(|| ZeroPhaseFilter::new(cutoff_xy_hz, sample_hz, len)),
            z_lane: vec![[0.0]; len],
            xy_lanes: vec![[0.0; 2]; len],
        }
    }

    /// Filters `x[n][channel]` in place (no allocation: per lane the arithmetic is that of
    /// filtering the lane alone, so a split filter with equal cut-offs gives the shared one's
    /// numbers).
    fn apply(&mut self, x: &mut [[f64; 3]]) {
        match self {
            Self::None => {}
            Self::Shared(filter) => filter.apply_lanes(x),
            Self::Split { z, xy, z_lane, xy_lanes } => {
                if let Some(z) = z {
                    let lane = &mut z_lane[..x.len()];
                    lane.iter_mut().zip(x.iter()).for_each(|(l, v)| l[0] = v[THRUST]);
                    z.apply_lanes(lane);
                    x.iter_mut().zip(lane.iter()).for_each(|(v, l)| v[THRUST] = l[0]);
                }
                if let Some(xy) = xy {
                    let lanes = &mut xy_lanes[..x.len()];
                    lanes.iter_mut().zip(x.iter()).for_each(|(l, v)| *l = [v[PITCH], v[ROLL]]);
                    xy.apply_lanes(lanes);
                    x.iter_mut().zip(lanes.iter()).for_each(|(v, l)| [v[PITCH], v[ROLL]] = *l);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    fn scenario(mode: IlcMode) -> Scenario {
        let mut s = Scenario::default();
        s.trajectory.duration_s = 1.0;
        s.ilc.mode = mode;
        s.ilc.kp = 0.5;
        s.ilc.kd = 0.0;
        s
    }

    #[test]
    fn signs_follow_ned() {
        let s = scenario(IlcMode::Faithful);
        let mut ilc = Ilc::new(&s);
        let mut ff = Feedforward::zeros(s.horizon_samples());
        // Vehicle below the reference (e_z < 0), behind it (e_x > 0), left of it (e_y > 0).
        let errors = vec![[0.2, 0.3, -0.1]; s.horizon_samples() + 1];
        ilc.update(&mut ff, &errors);
        let [thrust, pitch, roll] = ff.at(10);
        assert!(thrust > 0.0, "more thrust to climb");
        assert!(pitch < 0.0, "nose down to move forward");
        assert!(roll > 0.0, "roll right to move right");
        assert_abs_diff_eq!(thrust, 0.05, epsilon = 1e-12);
    }

    #[test]
    fn lead_shifts_and_the_horizon_end_is_padded_with_zero() {
        let s = scenario(IlcMode::Faithful);
        let horizon = s.horizon_samples();
        let mut ilc = Ilc::new(&s);
        let mut ff = Feedforward::zeros(horizon);
        let mut errors = vec![[0.0; 3]; horizon + 1];
        errors[50][2] = -1.0;
        ilc.update(&mut ff, &errors);
        // lead 2: the error at n = 50 teaches the input at n = 48.
        assert_abs_diff_eq!(ff.channels[THRUST][48], 0.5, epsilon = 1e-12);
        assert_eq!(ff.channels[THRUST][50], 0.0);
        // The last two samples have no e(n + 2): left unchanged.
        let mut errors = vec![[0.0, 0.0, -1.0]; horizon + 1];
        errors[horizon][2] = -1.0;
        let mut ff = Feedforward::zeros(horizon);
        ilc.update(&mut ff, &errors);
        assert_eq!(ff.channels[THRUST][horizon], 0.0);
        assert_eq!(ff.channels[THRUST][horizon - 1], 0.0);
        assert_ne!(ff.channels[THRUST][horizon - 2], 0.0);
    }

    #[test]
    fn derivative_form_scales_by_one_over_dt() {
        let mut s = scenario(IlcMode::Faithful);
        s.ilc.kp = 0.0;
        s.ilc.kd = 0.1;
        let horizon = s.horizon_samples();
        let ramp: Vec<[f64; 3]> = (0..=horizon).map(|n| [0.0, 0.0, -0.001 * n as f64]).collect();
        let mut diff_ff = Feedforward::zeros(horizon);
        Ilc::new(&s).update(&mut diff_ff, &ramp);
        s.ilc.form = IlcForm::Derivative;
        let mut deriv_ff = Feedforward::zeros(horizon);
        Ilc::new(&s).update(&mut deriv_ff, &ramp);
        assert_abs_diff_eq!(diff_ff.channels[THRUST][10], 0.1 * 0.001, epsilon = 1e-15);
        assert_abs_diff_eq!(deriv_ff.channels[THRUST][10], 0.1 * 0.001 / 0.01, epsilon = 1e-12);
    }

    #[test]
    fn normalized_gains_are_dc_inverses() {
        let s = scenario(IlcMode::Normalized);
        let ilc = Ilc::new(&s);
        assert_abs_diff_eq!(ilc.channel_gains(THRUST).0, 0.5 * 1.5 * s.pid.kpz, epsilon = 1e-12);
        assert_abs_diff_eq!(ilc.channel_gains(PITCH).0, 0.5 * s.pid.kpxy / 9.81, epsilon = 1e-12);
    }

    #[test]
    fn pitch_and_roll_can_have_their_own_cutoff() {
        let mut s = scenario(IlcMode::Normalized);
        s.trajectory.duration_s = 20.0;
        let horizon = s.horizon_samples();
        let errors: Vec<[f64; 3]> = (0..=horizon)
            .map(|n| [0.1 * (n as f64 * 0.05).sin(), 0.0, 0.1 * (n as f64 * 0.05).sin()])
            .collect();
        let run = |xy: Option<f64>| {
            let mut s = s.clone();
            s.ilc.q_cutoff_xy_hz = xy;
            let mut ff = Feedforward::zeros(horizon);
            Ilc::new(&s).update(&mut ff, &errors);
            ff
        };
        let (shared, same, wide) = (run(None), run(Some(0.2 + 1e-12)), run(Some(2.0)));
        // A 0.8 Hz error: the 0.2 Hz filter removes most of it, a 2 Hz one keeps it.
        let amplitude = |c: &[f64]| c[500..1500].iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(amplitude(&wide.channels[PITCH]) > 5.0 * amplitude(&shared.channels[PITCH]));
        assert_eq!(wide.channels[THRUST], shared.channels[THRUST], "thrust keeps q_cutoff_hz");
        // Split filters with (almost) the same cut-off give the shared pass's numbers.
        for c in [THRUST, PITCH] {
            let diff = same.channels[c]
                .iter()
                .zip(&shared.channels[c])
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(diff < 1e-9, "channel {c}: {diff}");
        }
    }

    #[test]
    fn normalized_mode_filters() {
        let mut s = scenario(IlcMode::Normalized);
        s.trajectory.duration_s = 20.0;
        let horizon = s.horizon_samples();
        let mut ilc = Ilc::new(&s);
        let mut ff = Feedforward::zeros(horizon);
        // Alternating error: pure high frequency, removed by the Q-filter.
        let errors: Vec<[f64; 3]> =
            (0..=horizon).map(|n| [0.0, 0.0, if n % 2 == 0 { 0.1 } else { -0.1 }]).collect();
        ilc.update(&mut ff, &errors);
        // +-0.3 N alternating in, nothing out: < 1 mN in the middle, < 2 % of the input at the edges.
        let thrust = &ff.channels[THRUST];
        assert!(thrust[500..1500].iter().all(|v| v.abs() < 1e-3), "{:?}", &thrust[500..510]);
        assert!(thrust.iter().all(|v| v.abs() < 6e-3), "{:?}", &thrust[..10]);
    }
}
