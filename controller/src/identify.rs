//! What the flown data say about the loop that the model may not know: its delay.
//!
//! A command reaches the vertical acceleration some periods after it is sent (transport, the
//! flight controller, the rotors' lag, late measurements). From one flown iteration, the measured
//! vertical velocity's change each period is regressed on the thrust commanded d periods before
//! (a gain, for the unknown mass; an offset, for gravity and a thrust error; the velocity, for
//! drag), for each d; the delay is the shortest d whose fit is as good as the best. Under forward
//! Euler the thrust of period k moves the velocity of k + 1, so d = 0 is the model's own loop.

/// The delay [periods] that best explains `velocity_z_m_s` (measured, NED, one per sample) by
/// `thrust_n` (the commanded thrust's vertical part U1 cos(roll) cos(pitch), one per sample), among 0..=`max_periods`. None when the data cannot
/// tell: too short, a thrust that never varies, or a best fit that explains less than
/// [`MIN_EXPLAINED`] of the velocity change.
///
/// Each candidate d is a least-squares fit of dv[k] = v[k+1] - v[k] on (1, U1[k - d], v[k]): the
/// offset takes gravity and a thrust error, the velocity term drag. A longer delay is preferred
/// to a shorter one only when it explains [`SIGNIFICANT`] more of the change (a drag or tilt the
/// fit cannot hold would otherwise pass for delay).
pub fn command_delay(
    thrust_n: &[f64],
    velocity_z_m_s: &[f64],
    max_periods: usize,
    dt_s: f64,
    model_mass_kg: f64,
) -> Option<usize> {
    let n = thrust_n.len().min(velocity_z_m_s.len());
    if n < max_periods + 10 {
        return None;
    }
    // Under forward Euler one newton more for one period changes the climb rate by -dt / m.
    let expected = -dt_s / model_mass_kg;
    let fits: Vec<Option<f64>> = (0..=max_periods)
        .map(|d| {
            let rows = (max_periods..n - 1).map(|k| {
                ([1.0, thrust_n[k - d], velocity_z_m_s[k]], velocity_z_m_s[k + 1] - velocity_z_m_s[k])
            });
            let (residual, coeffs) = least_squares(rows)?;
            // A fit whose thrust gain is not the vehicle's (wrong sign, or a mass off by more
            // than MASS_RANGE) has found a periodic echo, not the delay.
            let ratio = coeffs[1] / expected;
            (1.0 / MASS_RANGE..=MASS_RANGE).contains(&ratio).then_some(residual)
        })
        .collect();
    let best = fits.iter().flatten().copied().fold(f64::INFINITY, f64::min);
    // The spread of the velocity change: a best fit that leaves most of it unexplained (a flight
    // that hardly moves the thrust, or gusts) says nothing of the delay.
    let changes = (max_periods..n - 1).map(|k| velocity_z_m_s[k + 1] - velocity_z_m_s[k]);
    let count = (n - 1 - max_periods) as f64;
    let mean = changes.clone().sum::<f64>() / count;
    let spread = changes.map(|y| (y - mean) * (y - mean)).sum::<f64>();
    // (A NaN in the data makes every comparison false: unidentified, too.)
    if best.is_nan() || best > (1.0 - MIN_EXPLAINED) * spread {
        return None;
    }
    // The shortest delay whose fit is as good as the best one, within the margin.
    fits.iter().position(|r| r.is_some_and(|r| r <= best * (1.0 + SIGNIFICANT)))
}

/// How far the thrust gain a fit finds may be from the model's, as a factor on the mass.
pub const MASS_RANGE: f64 = 2.0;

/// The share of the velocity change's variance the best fit must explain (R^2) for the data to
/// name a delay.
pub const MIN_EXPLAINED: f64 = 0.9;

/// How much more of the velocity change a longer delay must explain to be chosen: 2 % of the
/// residual.
pub const SIGNIFICANT: f64 = 0.02;

/// The least-squares fit y ~ x (3 regressors) by the normal equations: its residual sum of
/// squares and coefficients; None when they are singular (a regressor that never varies).
fn least_squares(rows: impl Iterator<Item = ([f64; 3], f64)>) -> Option<(f64, [f64; 3])> {
    let mut xtx = nalgebra::Matrix3::<f64>::zeros();
    let mut xty = nalgebra::Vector3::<f64>::zeros();
    let mut yty = 0.0;
    for (x, y) in rows {
        let x = nalgebra::Vector3::from(x);
        xtx += x * x.transpose();
        xty += x * y;
        yty += y * y;
    }
    // Scale each regressor to unit size first: thrust (~15 N) and velocity (~1 m/s) differ.
    let scale = nalgebra::Vector3::from_fn(|i, _| xtx[(i, i)].sqrt().max(f64::MIN_POSITIVE));
    let scaled = xtx.component_div(&(scale * scale.transpose()));
    let eigenvalues = scaled.symmetric_eigenvalues();
    if eigenvalues.min() < 1e-12 * eigenvalues.max() {
        return None;
    }
    let scaled_rhs = xty.component_div(&scale);
    let solution = scaled.cholesky()?.solve(&scaled_rhs);
    // Rounding can leave an exact fit a hair below zero.
    let residual = (yty - solution.dot(&scaled_rhs)).max(0.0);
    Some((residual, solution.component_div(&scale).into()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A vertical channel with `delay` periods from thrust to the rotors, a rotor lag, under a
    /// thrust that varies as a PID's would, with measurement noise.
    fn flight(delay: usize, lag_step: f64) -> (Vec<f64>, Vec<f64>) {
        let (m, g, dt) = (1.5, 9.81, 0.01);
        let mut v = 0.0;
        let mut produced = m * g;
        let mut thrust = Vec::new();
        let mut velocity = Vec::new();
        let mut rng = rlilc_contract::random::SplitMix64::new(7);
        for k in 0..3000 {
            let t = k as f64 * dt;
            let u = m * g + 2.0 * (0.7 * t).sin() + 1.0 * (3.1 * t).sin() + 0.3 * (rng.next_f64() - 0.5);
            thrust.push(u);
            velocity.push(v + 0.002 * (rng.next_f64() - 0.5));
            let reaching = if k >= delay { thrust[k - delay] } else { m * g };
            produced += lag_step * (reaching - produced);
            v += dt * (g - produced / m);
        }
        (thrust, velocity)
    }

    #[test]
    fn a_set_delay_is_recovered_within_one_period() {
        for delay in [0, 2, 4, 8, 12] {
            let (u, v) = flight(delay, 1.0);
            assert_eq!(command_delay(&u, &v, 20, 0.01, 1.5), Some(delay), "set {delay}");
            // A 50 ms rotor lag smears the response; the estimate stays within a period of the
            // delay plus the lag's own time.
            let (u, v) = flight(delay, 1.0 - (-0.01f64 / 0.05).exp());
            let got = command_delay(&u, &v, 20, 0.01, 1.5).unwrap();
            assert!(got >= delay && got <= delay + 5, "set {delay} with lag: {got}");
        }
    }

    #[test]
    fn drag_is_not_taken_for_delay() {
        // The same flight with a frame drag of 0.3 N s/m on the climb rate.
        let (m, dt, c) = (1.5, 0.01, 0.3);
        let (u, _) = flight(0, 1.0);
        let mut v = 0.0;
        let mut climb = Vec::new();
        for &thrust in &u {
            climb.push(v);
            v += dt * (9.81 - thrust / m - c * v / m);
        }
        assert_eq!(command_delay(&u, &climb, 30, 0.01, 1.5), Some(0));
    }

    #[test]
    fn data_that_cannot_tell_say_so() {
        assert_eq!(command_delay(&[1.0; 100], &[0.0; 100], 10, 0.01, 1.5), None, "a constant thrust");
        assert_eq!(command_delay(&[1.0, 2.0], &[0.0, 1.0], 10, 0.01, 1.5), None, "too short");
        // A velocity that is all noise, whatever the thrust did.
        let (u, _) = flight(3, 1.0);
        let mut rng = rlilc_contract::random::SplitMix64::new(3);
        let noise: Vec<f64> = u.iter().map(|_| rng.next_f64() - 0.5).collect();
        assert_eq!(command_delay(&u, &noise, 10, 0.01, 1.5), None, "unexplained");
    }
}
