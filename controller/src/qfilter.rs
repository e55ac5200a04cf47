//! The ILC's Q-filter: a zero-phase (forward-backward) 2nd-order Butterworth low-pass.
//!
//! Zero phase matters: a causal low-pass would delay the learned feedforward and undo what the
//! lead is there for. Filtering forward and backward squares the magnitude response (so the
//! -3 dB point of one pass becomes -6 dB) and cancels the phase.

/// A 2nd-order low-pass section (direct form II transposed), designed by the bilinear
/// transform with pre-warping.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Biquad {
    b: [f64; 3],
    a: [f64; 2],
}

impl Biquad {
    /// Butterworth low-pass with cut-off `cutoff_hz` at sample rate `sample_hz`.
    pub fn butterworth_lowpass(cutoff_hz: f64, sample_hz: f64) -> Self {
        let k = (std::f64::consts::PI * cutoff_hz / sample_hz).tan();
        let sqrt2 = std::f64::consts::SQRT_2;
        let norm = 1.0 / (1.0 + sqrt2 * k + k * k);
        let b0 = k * k * norm;
        Self { b: [b0, 2.0 * b0, b0], a: [2.0 * (k * k - 1.0) * norm, (1.0 - sqrt2 * k + k * k) * norm] }
    }

    /// Filter state at rest under a constant input of 1 (scipy's `lfilter_zi`): starting from
    /// `x0 * zi` removes the start-up transient of a signal that begins at x0.
    fn steady_state(&self) -> [f64; 2] {
        let dc = (self.b[0] + self.b[1] + self.b[2]) / (1.0 + self.a[0] + self.a[1]);
        let z2 = self.b[2] - self.a[1] * dc;
        [self.b[1] - self.a[0] * dc + z2, z2]
    }

    /// Filters `LANES` independent signals in place, forward (`backward`: last sample first),
    /// each from `x[first] * steady_state()`. The lanes' recursions interleave, so their
    /// multiply-add chains overlap instead of each waiting on its own previous sample; per lane
    /// the arithmetic is the same as filtering it alone.
    fn run<const LANES: usize>(&self, x: &mut [[f64; LANES]], backward: bool) {
        let [b0, b1, b2] = self.b;
        let [a1, a2] = self.a;
        let zi = self.steady_state();
        let first = if backward { x[x.len() - 1] } else { x[0] };
        let mut z0: [f64; LANES] = std::array::from_fn(|l| zi[0] * first[l]);
        let mut z1: [f64; LANES] = std::array::from_fn(|l| zi[1] * first[l]);
        let mut section = |v: &mut [f64; LANES]| {
            for l in 0..LANES {
                let input = v[l];
                let y = b0 * input + z0[l];
                z0[l] = b1 * input - a1 * y + z1[l];
                z1[l] = b2 * input - a2 * y;
                v[l] = y;
            }
        };
        if backward {
            x.iter_mut().rev().for_each(&mut section);
        } else {
            x.iter_mut().for_each(&mut section);
        }
    }

    /// Magnitude of the single-pass frequency response at `f_hz`.
    pub fn gain(&self, f_hz: f64, sample_hz: f64) -> f64 {
        let w = 2.0 * std::f64::consts::PI * f_hz / sample_hz;
        let (c1, s1, c2, s2) = (w.cos(), w.sin(), (2.0 * w).cos(), (2.0 * w).sin());
        let num = (self.b[0] + self.b[1] * c1 + self.b[2] * c2, -(self.b[1] * s1 + self.b[2] * s2));
        let den = (1.0 + self.a[0] * c1 + self.a[1] * c2, -(self.a[0] * s1 + self.a[1] * s2));
        ((num.0 * num.0 + num.1 * num.1) / (den.0 * den.0 + den.1 * den.1)).sqrt()
    }
}

/// Zero-phase filtering of fixed-length signals, `LANES` at a time, with its scratch buffer
/// allocated once.
#[derive(Debug, Clone)]
pub struct ZeroPhaseFilter<const LANES: usize = 1> {
    section: Biquad,
    pad: usize,
    edge: usize,
    scratch: Vec<[f64; LANES]>,
}

impl<const LANES: usize> ZeroPhaseFilter<LANES> {
    /// A filter for signals of up to `max_len` samples.
    ///
    /// The ends are extended with a constant over three cut-off periods, so the start-up
    /// transient has died out before the signal begins. The constant is the mean of the first
    /// (last) tenth of a cut-off period, so one noisy end sample does not set the edge level.
    /// Constant extension rather than scipy's default odd reflection: in the ILC loop it lets the
    /// feedforward converge at the ends of the horizon, where with odd reflection the landing's
    /// error floor stayed 3-5x higher (measured in the twin, `docs/CONTROL.md`).
    pub fn new(cutoff_hz: f64, sample_hz: f64, max_len: usize) -> Self {
        let period = sample_hz / cutoff_hz;
        let pad = ((3.0 * period).round() as usize).min(max_len.saturating_sub(1));
        let edge = ((period / 10.0).round() as usize).max(1);
        Self {
            section: Biquad::butterworth_lowpass(cutoff_hz, sample_hz),
            pad,
            edge,
            scratch: vec![[0.0; LANES]; max_len + 2 * pad],
        }
    }

    /// The underlying single-pass section.
    pub fn section(&self) -> &Biquad {
        &self.section
    }

    /// Magnitude of the zero-phase (two-pass) response at `f_hz`.
    pub fn gain(&self, f_hz: f64, sample_hz: f64) -> f64 {
        self.section.gain(f_hz, sample_hz).powi(2)
    }

    /// Filters the `LANES` signals `x[..][lane]` in place, each on its own (no allocation once
    /// constructed for this length).
    pub fn apply_lanes(&mut self, x: &mut [[f64; LANES]]) {
        let n = x.len();
        if n < 2 {
            return;
        }
        let pad = self.pad.min(n - 1);
        let len = n + 2 * pad;
        assert!(len <= self.scratch.len(), "signal longer than the filter was built for");
        let ext = &mut self.scratch[..len];
        let edge = self.edge.min(n);
        let mean = |part: &[[f64; LANES]]| -> [f64; LANES] {
            std::array::from_fn(|l| part.iter().map(|v| v[l]).sum::<f64>() / edge as f64)
        };
        ext[..pad].fill(mean(&x[..edge]));
        ext[pad + n..].fill(mean(&x[n - edge..]));
        ext[pad..pad + n].copy_from_slice(x);
        self.section.run(ext, false);
        self.section.run(ext, true);
        x.copy_from_slice(&ext[pad..pad + n]);
    }
}

impl ZeroPhaseFilter<1> {
    /// Filters one signal in place.
    pub fn apply(&mut self, x: &mut [f64]) {
        let (lanes, _) = x.as_chunks_mut::<1>(); // chunks of one: nothing is left over
        self.apply_lanes(lanes);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    #[test]
    fn butterworth_response() {
        let f = Biquad::butterworth_lowpass(0.2, 100.0);
        assert_abs_diff_eq!(f.gain(0.0, 100.0), 1.0, epsilon = 1e-12);
        assert_abs_diff_eq!(f.gain(0.2, 100.0), std::f64::consts::FRAC_1_SQRT_2, epsilon = 1e-9);
        assert!(f.gain(2.0, 100.0) < 0.011, "-40 dB/decade: {}", f.gain(2.0, 100.0));
    }

    #[test]
    fn constants_and_slow_ramps_pass_unchanged() {
        let mut filter = ZeroPhaseFilter::new(0.2, 100.0, 6001);
        let mut x = vec![3.5; 6001];
        filter.apply(&mut x);
        for v in &x {
            assert_abs_diff_eq!(*v, 3.5, epsilon = 1e-9);
        }
        let mut ramp: Vec<f64> = (0..6001).map(|n| 0.001 * n as f64 - 2.0).collect();
        let want = ramp.clone();
        filter.apply(&mut ramp);
        // Constant extension bends a ramp within a few cut-off periods of the ends only.
        for (a, b) in ramp.iter().zip(&want).skip(1500).take(3000) {
            assert_abs_diff_eq!(*a, *b, epsilon = 1e-6);
        }
    }

    #[test]
    fn zero_phase_keeps_a_slow_sine_in_place_and_kills_a_fast_one() {
        let mut filter = ZeroPhaseFilter::new(0.2, 100.0, 6001);
        let slow = |n: usize| (2.0 * std::f64::consts::PI * 0.02 * n as f64 / 100.0).sin();
        let fast = |n: usize| (2.0 * std::f64::consts::PI * 5.0 * n as f64 / 100.0).sin();
        let mut x: Vec<f64> = (0..6001).map(|n| slow(n) + fast(n)).collect();
        filter.apply(&mut x);
        // Away from the ends the slow sine is kept without delay and the fast one is gone.
        for n in 1000..5000 {
            assert_abs_diff_eq!(x[n], slow(n) * filter.gain(0.02, 100.0), epsilon = 2e-3);
        }
    }

    #[test]
    fn lanes_are_filtered_exactly_as_each_alone() {
        let signals: [Vec<f64>; 3] = std::array::from_fn(|lane| {
            (0..3001)
                .map(|n| ((n * (lane + 1)) as f64 * 0.013).sin() + lane as f64 - 0.002 * n as f64)
                .collect()
        });
        let mut together: Vec<[f64; 3]> = (0..3001).map(|n| std::array::from_fn(|l| signals[l][n])).collect();
        ZeroPhaseFilter::<3>::new(0.2, 100.0, 3001).apply_lanes(&mut together);
        let mut alone = ZeroPhaseFilter::new(0.2, 100.0, 3001);
        for lane in 0..3 {
            let mut x = signals[lane].clone();
            alone.apply(&mut x);
            assert!(x.iter().zip(&together).all(|(a, t)| a.to_bits() == t[lane].to_bits()), "lane {lane}");
        }
    }
}
