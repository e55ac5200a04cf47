//! Tracking metrics (`SPEC.md` section 8) and loop-latency statistics, one definition for every
//! process and table.
//!
//! Errors are e(n) = p_d(n) - p(n) on the **true** position, n = 0..=N, in metres. Functions take
//! plain slices so each is tested against a signal with a known answer.
//!
//! Latencies go into HdrHistograms ([`LoopLatency`]): the plant keeps them for
//! [`LoopStats`](crate::wire::LoopStats), `rlilc bench latency` for each row of its table.

use crate::wire::{AXES, Command, LatencyPercentiles};
use hdrhistogram::Histogram;

/// Error-norm threshold of settling time and time above [m].
pub const SETTLING_THRESHOLD_M: f64 = 0.05;

/// Largest lag searched by the cross-correlation lag [samples] (1 s at 100 Hz).
pub const MAX_XCORR_LAG_SAMPLES: usize = 100;

/// Norm of a 3-vector.
#[inline]
pub fn norm3(v: &[f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// Total absolute error sum_n sum_axes |e| dt [m s], and per axis.
pub fn total_error(errors: &[[f64; 3]], dt_s: f64) -> (f64, [f64; AXES]) {
    let mut axis = [0.0; AXES];
    for e in errors {
        for i in 0..AXES {
            axis[i] += e[i].abs();
        }
    }
    for a in &mut axis {
        *a *= dt_s;
    }
    (axis.iter().sum(), axis)
}

/// RMS of the error norm [m].
pub fn rms(errors: &[[f64; 3]]) -> f64 {
    if errors.is_empty() {
        return 0.0;
    }
    (errors.iter().map(|e| e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sum::<f64>() / errors.len() as f64).sqrt()
}

/// Largest error norm [m].
pub fn max_error(errors: &[[f64; 3]]) -> f64 {
    errors.iter().map(norm3).fold(0.0, f64::max)
}

/// Time after which the error norm stays at or below `threshold_m`: (1 + last n above) dt,
/// 0 if never above, and capped at the iteration length (N dt) if it never settles [s].
pub fn settling_time(errors: &[[f64; 3]], dt_s: f64, threshold_m: f64) -> f64 {
    let horizon_s = errors.len().saturating_sub(1) as f64 * dt_s;
    match errors.iter().rposition(|e| norm3(e) > threshold_m) {
        None => 0.0,
        Some(n) => ((n + 1) as f64 * dt_s).min(horizon_s),
    }
}

/// Fraction of samples whose error norm exceeds `threshold_m`.
pub fn time_above_fraction(errors: &[[f64; 3]], threshold_m: f64) -> f64 {
    if errors.is_empty() {
        return 0.0;
    }
    errors.iter().filter(|e| norm3(e) > threshold_m).count() as f64 / errors.len() as f64
}

/// Least-squares feedback lag sum <e, v_d> / sum |v_d|^2 [s]: if p(t) = p_d(t - tau) then
/// e ~ v_d tau, so this is tau (positive: the vehicle trails the reference). 0 when the
/// reference never moves.
pub fn lag_least_squares(errors: &[[f64; 3]], ref_velocity: &[[f64; 3]]) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for (e, v) in errors.iter().zip(ref_velocity) {
        num += e[0] * v[0] + e[1] * v[1] + e[2] * v[2];
        den += v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    }
    if den > 0.0 { num / den } else { 0.0 }
}

/// Lag of the vehicle's velocity behind the reference velocity: the shift that maximises their
/// correlation coefficient, with parabolic sub-sample interpolation [s]. Velocities are
/// trend-free, unlike positions; the coefficient is computed over each shift's overlap (so a
/// growing signal does not pull the peak toward the edge). Searches +-`max_lag` samples; 0 when
/// the reference velocity is constant.
pub fn lag_cross_correlation(
    velocity: &[[f64; 3]],
    ref_velocity: &[[f64; 3]],
    dt_s: f64,
    max_lag: usize,
) -> f64 {
    let n = velocity.len().min(ref_velocity.len());
    if n < 3 {
        return 0.0;
    }
    let max_lag = max_lag.min(n / 2) as isize;
    // rho(tau): correlation coefficient of v(k + tau) and v_d(k) over the overlap, all axes pooled.
    let rho = |tau: isize| -> f64 {
        let (start, end) = ((-tau).max(0) as usize, (n as isize - tau.max(0)) as usize);
        let count = (end - start) as f64;
        let (mut cov, mut var_v, mut var_r) = (0.0, 0.0, 0.0);
        for i in 0..3 {
            let (mut sv, mut sr, mut svv, mut srr, mut svr) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for k in start..end {
                let v = velocity[(k as isize + tau) as usize][i];
                let r = ref_velocity[k][i];
                sv += v;
                sr += r;
                svv += v * v;
                srr += r * r;
                svr += v * r;
            }
            cov += svr - sv * sr / count;
            var_v += svv - sv * sv / count;
            var_r += srr - sr * sr / count;
        }
        let den = (var_v * var_r).sqrt();
        if den > 1e-12 { cov / den } else { 0.0 }
    };
    let (mut best_tau, mut best) = (0isize, f64::NEG_INFINITY);
    for tau in -max_lag..=max_lag {
        let c = rho(tau);
        if c > best {
            best = c;
            best_tau = tau;
        }
    }
    // No positive correlation at any shift (or NaN): no meaningful lag.
    if best.is_nan() || best <= 0.0 {
        return 0.0;
    }
    let mut offset = 0.0;
    if best_tau > -max_lag && best_tau < max_lag {
        let (l, r) = (rho(best_tau - 1), rho(best_tau + 1));
        let denom = l - 2.0 * best + r;
        if denom < 0.0 {
            offset = 0.5 * (l - r) / denom;
        }
    }
    (best_tau as f64 + offset) * dt_s
}

/// Total variation per second of each command channel, sum |u(n+1) - u(n)| / T.
pub fn chattering(inputs: &[[f64; 4]], dt_s: f64) -> [f64; 4] {
    let mut tv = [0.0; 4];
    if inputs.len() < 2 {
        return tv;
    }
    for w in inputs.windows(2) {
        for c in 0..4 {
            tv[c] += (w[1][c] - w[0][c]).abs();
        }
    }
    let t = (inputs.len() - 1) as f64 * dt_s;
    tv.map(|x| x / t)
}

/// The metrics of one iteration.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct IterationMetrics {
    /// Total absolute error [m s].
    pub total_error: f64,
    /// Per-axis total absolute error (x, y, z) [m s].
    pub axis_error: [f64; AXES],
    /// RMS error norm [m].
    pub rms: f64,
    /// Largest error norm [m].
    pub max_error: f64,
    /// Settling time [s].
    pub settling_time: f64,
    /// Fraction of time above the settling threshold.
    pub time_above: f64,
    /// Least-squares feedback lag [s].
    pub lag: f64,
    /// Cross-correlation lag of the velocities [s] (0 when not computed).
    pub lag_xcorr: f64,
    /// Total variation per second of U1..U4.
    pub chattering: [f64; 4],
}

/// Which metrics to compute: the cross-correlation lag costs ~200x the rest, and the learner,
/// which needs only total error and settling time, evaluates thousands of runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MetricDetail {
    /// Everything.
    Full,
    /// Everything but the cross-correlation lag.
    Basic,
}

/// Computes every per-iteration metric from the recorded signals.
pub fn iteration_metrics(
    errors: &[[f64; 3]],
    velocity: &[[f64; 3]],
    ref_velocity: &[[f64; 3]],
    inputs: &[[f64; 4]],
    dt_s: f64,
    detail: MetricDetail,
) -> IterationMetrics {
    let (total_error, axis_error) = total_error(errors, dt_s);
    IterationMetrics {
        total_error,
        axis_error,
        rms: rms(errors),
        max_error: max_error(errors),
        settling_time: settling_time(errors, dt_s, SETTLING_THRESHOLD_M),
        time_above: time_above_fraction(errors, SETTLING_THRESHOLD_M),
        lag: lag_least_squares(errors, ref_velocity),
        lag_xcorr: match detail {
            MetricDetail::Full => lag_cross_correlation(velocity, ref_velocity, dt_s, MAX_XCORR_LAG_SAMPLES),
            MetricDetail::Basic => 0.0,
        },
        chattering: chattering(inputs, dt_s),
    }
}

/// Run-level convergence figures over the per-iteration total errors E_0..E_K.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Convergence {
    /// E_last / E_0.
    pub final_reduction: f64,
    /// First k with E_j / E_0 <= 1 % for every later j (None: never).
    pub iterations_to_1pct: Option<usize>,
    /// First k with E_j / E_0 <= 0.2 % for every later j (None: never).
    pub iterations_to_02pct: Option<usize>,
    /// E_{k+1} <= E_k for every k.
    pub monotone: bool,
    /// Index of the smallest E_k.
    pub argmin: usize,
    /// E_last / E_min (1 when the last is the best; > 1 means the error grew back).
    pub regrowth: f64,
    /// Mean of the last (up to) 5 E_k [m s].
    #[serde(rename = "floor_m_s")]
    pub floor: f64,
}

/// First k with `ratios[j] <= eps` for every j >= k.
pub fn convergence_iteration(ratios: &[f64], eps: f64) -> Option<usize> {
    let mut first = None;
    for (k, &r) in ratios.iter().enumerate().rev() {
        if r <= eps {
            first = Some(k);
        } else {
            break;
        }
    }
    first
}

/// Convergence figures of a run; `errors` are E_0..E_K, E_0 being the baseline.
pub fn convergence(errors: &[f64]) -> Convergence {
    let Some(&e0) = errors.first() else {
        return Convergence::default();
    };
    let ratios: Vec<f64> = errors.iter().map(|e| if e0 > 0.0 { e / e0 } else { 1.0 }).collect();
    let (argmin, &emin) = errors.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1)).expect("non-empty");
    let last = *errors.last().expect("non-empty");
    let tail = &errors[errors.len().saturating_sub(5)..];
    Convergence {
        final_reduction: *ratios.last().expect("non-empty"),
        iterations_to_1pct: convergence_iteration(&ratios, 0.01),
        iterations_to_02pct: convergence_iteration(&ratios, 0.002),
        monotone: errors.windows(2).all(|w| w[1] <= w[0]),
        argmin,
        regrowth: if emin > 0.0 { last / emin } else { 1.0 },
        floor: tail.iter().sum::<f64>() / tail.len() as f64,
    }
}

/// A latency histogram [ns]: 1 ns to 100 s at 3 significant digits. Its counts are allocated
/// here, once; recording allocates only if a freak sample beyond 100 s makes it grow (auto-resize),
/// rather than fail.
pub fn latency_histogram() -> Histogram<u64> {
    let mut h = Histogram::new_with_bounds(1, 100_000_000_000, 3).expect("valid histogram bounds");
    h.auto(true);
    h
}

/// The q-quantile of `sorted` (ascending) by nearest rank: the smallest value with at least a
/// fraction q of the values at or below it. hdrhistogram's `value_at_quantile` answers the same
/// (to its precision), so a percentile of raw samples and one of a histogram mean the same thing.
/// `None` when there are no values.
pub fn nearest_rank<T: Copy>(sorted: &[T], q: f64) -> Option<T> {
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len().max(1));
    sorted.get(rank - 1).copied()
}

/// The percentiles of `h` that the wire carries (all zero when it is empty).
pub fn percentiles(h: &Histogram<u64>) -> LatencyPercentiles {
    if h.is_empty() {
        return LatencyPercentiles::default();
    }
    LatencyPercentiles {
        count: h.len(),
        p50: h.value_at_quantile(0.5),
        p90: h.value_at_quantile(0.9),
        p99: h.value_at_quantile(0.99),
        p999: h.value_at_quantile(0.999),
        max: h.max(),
    }
}

/// The loop's latency and its three hops, recorded from each command's stamps [ns]. The side that
/// publishes states (the plant; the driver of `rlilc bench latency`) records the commands it
/// receives; the answering side plays the controller.
#[derive(Debug)]
pub struct LoopLatency {
    /// State published -> command received.
    pub loop_latency: Histogram<u64>,
    /// State published -> state received by the controller.
    pub plant_to_controller: Histogram<u64>,
    /// State received -> command published, inside the controller.
    pub controller_compute: Histogram<u64>,
    /// Command published -> command received.
    pub controller_to_plant: Histogram<u64>,
}

impl Default for LoopLatency {
    fn default() -> Self {
        Self {
            loop_latency: latency_histogram(),
            plant_to_controller: latency_histogram(),
            controller_compute: latency_histogram(),
            controller_to_plant: latency_histogram(),
        }
    }
}

impl LoopLatency {
    /// Records command `c`, received at `received_ns`. A hop of 0 ns (two stamps in the same
    /// clock tick) is recorded as 1 ns, the histogram's floor; stamps out of order count as 0.
    pub fn record(&mut self, c: &Command, received_ns: u64) {
        let hop = |later: u64, earlier: u64| later.saturating_sub(earlier).max(1);
        // A sample beyond the auto-resizing histogram's reach cannot occur; nothing to report.
        let _ = self.loop_latency.record(hop(received_ns, c.state_published_ns));
        let _ = self.plant_to_controller.record(hop(c.received_ns, c.state_published_ns));
        let _ = self.controller_compute.record(hop(c.published_ns, c.received_ns));
        let _ = self.controller_to_plant.record(hop(received_ns, c.published_ns));
    }

    /// Commands recorded.
    pub fn len(&self) -> u64 {
        self.loop_latency.len()
    }

    /// True before the first command.
    pub fn is_empty(&self) -> bool {
        self.loop_latency.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    #[test]
    fn loop_latency_splits_the_loop_into_hops() {
        let mut hops = LoopLatency::default();
        assert!(hops.is_empty());
        assert_eq!(percentiles(&hops.loop_latency), LatencyPercentiles::default());
        assert_eq!(nearest_rank::<u64>(&[], 0.5), None);
        let v: Vec<u64> = (1..=100).collect();
        assert_eq!(
            [0.0, 0.5, 0.99, 1.0].map(|q| nearest_rank(&v, q)),
            [Some(1), Some(50), Some(99), Some(100)]
        );
        // The histogram's percentile of the same values agrees.
        let mut h = latency_histogram();
        v.iter().for_each(|&x| h.record(x).unwrap());
        assert_eq!(h.value_at_quantile(0.99), 99);
        // Below 2048 ns the histogram is exact to the nanosecond.
        let c = Command {
            state_published_ns: 100,
            received_ns: 1_100,
            published_ns: 1_150,
            ..Command::default()
        };
        hops.record(&c, 2_100);
        let p50 = |h: &Histogram<u64>| percentiles(h).p50;
        assert_eq!(
            [
                &hops.loop_latency,
                &hops.plant_to_controller,
                &hops.controller_compute,
                &hops.controller_to_plant
            ]
            .map(p50),
            [2_000, 1_000, 50, 950]
        );
        // Stamps in the same clock tick, or a peer clock a hair behind: 1 ns, never an underflow.
        hops.record(&Command::default(), 0);
        assert_eq!(hops.len(), 2);
        assert_eq!(hops.loop_latency.min(), 1);
        assert_eq!(
            percentiles(&hops.loop_latency),
            LatencyPercentiles { count: 2, p50: 1, p90: 2_000, p99: 2_000, p999: 2_000, max: 2_000 }
        );
    }

    const DT: f64 = 0.01;

    fn constant(e: [f64; 3], n: usize) -> Vec<[f64; 3]> {
        vec![e; n]
    }

    #[test]
    fn constant_offset_gives_its_total_error() {
        // 6001 samples of (0.1, -0.2, 0) m: |e| sums to 0.3 m per sample, times dt.
        let (total, axis) = total_error(&constant([0.1, -0.2, 0.0], 6001), DT);
        assert_abs_diff_eq!(total, 0.3 * 6001.0 * DT, epsilon = 1e-9);
        assert_abs_diff_eq!(axis[1], 0.2 * 6001.0 * DT, epsilon = 1e-9);
        assert_abs_diff_eq!(rms(&constant([0.3, 0.4, 0.0], 10)), 0.5, epsilon = 1e-12);
        assert_abs_diff_eq!(max_error(&constant([0.3, 0.4, 0.0], 10)), 0.5, epsilon = 1e-12);
    }

    #[test]
    fn settling_time_cases() {
        let mut e = constant([0.0; 3], 101);
        assert_eq!(settling_time(&e, DT, 0.05), 0.0, "never above");
        e[20] = [0.1, 0.0, 0.0];
        assert_abs_diff_eq!(settling_time(&e, DT, 0.05), 0.21, epsilon = 1e-12);
        assert_abs_diff_eq!(time_above_fraction(&e, 0.05), 1.0 / 101.0, epsilon = 1e-12);
        e[100] = [0.1, 0.0, 0.0];
        assert_abs_diff_eq!(settling_time(&e, DT, 0.05), 1.0, epsilon = 1e-12);
    }

    /// A vehicle that follows the landing exactly `delay` seconds late has lag `delay`.
    #[test]
    fn delayed_reference_gives_its_lag() {
        let traj = crate::config::Trajectory::default();
        let delay = 0.25;
        let n = 6001;
        let mut err = Vec::with_capacity(n);
        let mut vel = Vec::with_capacity(n);
        let mut vref = Vec::with_capacity(n);
        for k in 0..n {
            let t = k as f64 * DT;
            let r = crate::trajectory::evaluate(&traj, t);
            let late = crate::trajectory::evaluate(&traj, (t - delay).max(0.0));
            err.push([0, 1, 2].map(|i| r.position_m[i] - late.position_m[i]));
            vel.push(late.velocity_m_s);
            vref.push(r.velocity_m_s);
        }
        assert_abs_diff_eq!(lag_least_squares(&err, &vref), delay, epsilon = 0.01);
        assert_abs_diff_eq!(lag_cross_correlation(&vel, &vref, DT, 100), delay, epsilon = 0.01);
    }

    #[test]
    fn sub_sample_lag_is_interpolated() {
        // A sinusoid delayed by 3.4 samples.
        let w = 2.0 * std::f64::consts::PI * 0.5;
        let vref: Vec<[f64; 3]> = (0..2000).map(|k| [(w * k as f64 * DT).sin(), 0.0, 0.0]).collect();
        let vel: Vec<[f64; 3]> = (0..2000).map(|k| [(w * (k as f64 - 3.4) * DT).sin(), 0.0, 0.0]).collect();
        assert_abs_diff_eq!(lag_cross_correlation(&vel, &vref, DT, 100), 0.034, epsilon = 0.002);
    }

    #[test]
    fn still_reference_has_zero_lag() {
        let z = constant([0.0; 3], 100);
        assert_eq!(lag_least_squares(&constant([1.0; 3], 100), &z), 0.0);
        assert_eq!(lag_cross_correlation(&z, &z, DT, 10), 0.0);
    }

    #[test]
    fn chattering_of_a_square_wave() {
        // U1 toggles between 0 and 2 every sample for 1 s: 100 jumps of 2 N in 1 s.
        let u: Vec<[f64; 4]> = (0..101).map(|k| [2.0 * (k % 2) as f64, 1.0, 0.0, 0.0]).collect();
        let tv = chattering(&u, DT);
        assert_abs_diff_eq!(tv[0], 200.0, epsilon = 1e-9);
        assert_eq!(tv[1], 0.0);
    }

    #[test]
    fn convergence_figures() {
        let e = [100.0, 10.0, 0.5, 0.1, 0.15, 0.1];
        let c = convergence(&e);
        assert_eq!(c.iterations_to_1pct, Some(2));
        assert_eq!(c.iterations_to_02pct, Some(3));
        assert!(!c.monotone);
        assert_eq!(c.argmin, 3);
        assert_abs_diff_eq!(c.regrowth, 1.0, epsilon = 1e-12);
        assert_abs_diff_eq!(c.floor, (10.0 + 0.5 + 0.1 + 0.15 + 0.1) / 5.0, epsilon = 1e-12);
        assert_abs_diff_eq!(c.final_reduction, 0.001, epsilon = 1e-12);
        // A dip that does not last does not count.
        assert_eq!(convergence_iteration(&[1.0, 0.001, 0.5, 0.001], 0.01), Some(3));
        assert_eq!(convergence_iteration(&[1.0, 0.5], 0.01), None);
        assert!(convergence(&[3.0, 2.0, 2.0, 1.0]).monotone);
    }
}
