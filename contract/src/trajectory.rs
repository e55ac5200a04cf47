//! Reference trajectories, evaluated in closed form (position, velocity, acceleration).

use crate::config::{Trajectory, TrajectoryKind};
use std::f64::consts::PI;

/// The reference at one instant, NED.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RefPoint {
    /// Desired position p_d [m].
    pub position_m: [f64; 3],
    /// Desired velocity v_d [m/s].
    pub velocity_m_s: [f64; 3],
    /// Desired acceleration a_d [m/s^2].
    pub accel_m_s2: [f64; 3],
}

/// Evaluates the configured trajectory at time `t_s`; times past the end hold the last point
/// (with zero velocity and acceleration only if the trajectory itself ends at rest).
pub fn evaluate(traj: &Trajectory, t_s: f64) -> RefPoint {
    let t = t_s.clamp(0.0, traj.duration_s);
    match traj.kind {
        TrajectoryKind::Landing => landing(t),
        TrajectoryKind::Hover => RefPoint { position_m: [0.0, 0.0, -traj.altitude_m], ..RefPoint::default() },
        TrajectoryKind::Circle => {
            let (s, ds, dds) = ramped_phase(traj, t);
            let r = traj.radius_m;
            let (sn, cs) = s.sin_cos();
            RefPoint {
                position_m: [r * sn, r * (1.0 - cs), -traj.altitude_m],
                velocity_m_s: [r * cs * ds, r * sn * ds, 0.0],
                accel_m_s2: [r * (cs * dds - sn * ds * ds), r * (sn * dds + cs * ds * ds), 0.0],
            }
        }
        TrajectoryKind::FigureEight => {
            let (s, ds, dds) = ramped_phase(traj, t);
            let r = traj.radius_m;
            let (sn, cs) = s.sin_cos();
            let (sn2, cs2) = (2.0 * s).sin_cos();
            RefPoint {
                position_m: [r * sn, 0.5 * r * sn2, -traj.altitude_m],
                velocity_m_s: [r * cs * ds, r * cs2 * ds, 0.0],
                accel_m_s2: [r * (cs * dds - sn * ds * ds), r * (cs2 * dds - 2.0 * sn2 * ds * ds), 0.0],
            }
        }
    }
}

/// The paper's landing (SPEC section 3).
fn landing(t: f64) -> RefPoint {
    let (t2, t3) = (t * t, t * t * t);
    let w = PI / 120.0;
    let (sw, cw) = (w * t).sin_cos();
    RefPoint {
        position_m: [0.12 * t2 - t3 / 750.0, (120.0 / PI) * (1.0 - cw), -120.0 - t3 / 900.0 + t2 / 10.0],
        velocity_m_s: [0.24 * t - t2 / 250.0, sw, -t2 / 300.0 + t / 5.0],
        accel_m_s2: [0.24 - t / 125.0, w * cw, -t / 150.0 + 0.2],
    }
}

/// Phase s(t) = w (t - tau (1 - exp(-t/tau))) with its derivatives: starts at rest and reaches
/// the lap speed w smoothly, so every iteration can start at rest on the reference.
fn ramped_phase(traj: &Trajectory, t: f64) -> (f64, f64, f64) {
    let w = 2.0 * PI / traj.lap_period_s;
    let tau = traj.ramp_s;
    let decay = (-t / tau).exp();
    (w * (t - tau * (1.0 - decay)), w * (1.0 - decay), w * decay / tau)
}

/// The reference sampled at n dt for n = 0..=N, computed once per run so the control step only
/// indexes a table.
#[derive(Debug, Clone)]
pub struct ReferenceTable {
    points: Vec<RefPoint>,
}

impl ReferenceTable {
    /// Samples `traj` at `dt_s` for `horizon + 1` samples.
    pub fn new(traj: &Trajectory, dt_s: f64, horizon: usize) -> Self {
        Self { points: (0..=horizon).map(|n| evaluate(traj, n as f64 * dt_s)).collect() }
    }

    /// The reference at sample `n`; samples past the horizon hold the last point.
    #[inline]
    pub fn at(&self, n: usize) -> &RefPoint {
        &self.points[n.min(self.points.len() - 1)]
    }

    /// All samples, n = 0..=N.
    pub fn points(&self) -> &[RefPoint] {
        &self.points
    }

    /// Index of the last sample, N.
    pub fn horizon(&self) -> usize {
        self.points.len() - 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    fn check(t: f64, p: [f64; 3], v: Option<[f64; 3]>) {
        let r = evaluate(&Trajectory::default(), t);
        for i in 0..3 {
            assert_abs_diff_eq!(r.position_m[i], p[i], epsilon = 1e-4);
            if let Some(v) = v {
                assert_abs_diff_eq!(r.velocity_m_s[i], v[i], epsilon = 1e-4);
            }
        }
    }

    #[test]
    fn landing_matches_spec_check_values() {
        check(0.0, [0.0, 0.0, -120.0], Some([0.0, 0.0, 0.0]));
        // v_y(30) = sin(pi/4).
        check(30.0, [72.0, 11.1877, -60.0], Some([3.6, std::f64::consts::FRAC_1_SQRT_2, 3.0]));
        check(60.0, [144.0, 38.1972, 0.0], Some([0.0, 1.0, 0.0]));
        let a0 = evaluate(&Trajectory::default(), 0.0).accel_m_s2;
        for (got, want) in a0.iter().zip([0.24, 0.02618, 0.2]) {
            assert_abs_diff_eq!(*got, want, epsilon = 1e-5);
        }
    }

    /// Velocity and acceleration of every kind agree with finite differences of position.
    #[test]
    fn derivatives_are_consistent() {
        for kind in [
            TrajectoryKind::Landing,
            TrajectoryKind::Circle,
            TrajectoryKind::FigureEight,
            TrajectoryKind::Hover,
        ] {
            let traj = Trajectory { kind, ..Trajectory::default() };
            let h = 1e-5;
            for t in [0.5, 7.3, 33.0, 59.0] {
                let (a, b, c) = (evaluate(&traj, t - h), evaluate(&traj, t), evaluate(&traj, t + h));
                for i in 0..3 {
                    let v_fd = (c.position_m[i] - a.position_m[i]) / (2.0 * h);
                    let a_fd = (c.velocity_m_s[i] - a.velocity_m_s[i]) / (2.0 * h);
                    assert_abs_diff_eq!(b.velocity_m_s[i], v_fd, epsilon = 1e-5);
                    assert_abs_diff_eq!(b.accel_m_s2[i], a_fd, epsilon = 1e-5);
                }
            }
        }
    }

    #[test]
    fn ramped_trajectories_start_at_rest() {
        for kind in [TrajectoryKind::Circle, TrajectoryKind::FigureEight] {
            let r = evaluate(&Trajectory { kind, ..Trajectory::default() }, 0.0);
            assert_eq!(r.velocity_m_s, [0.0; 3]);
            assert_eq!(r.position_m, [0.0, 0.0, -120.0]);
        }
    }

    #[test]
    fn table_holds_last_point() {
        let table = ReferenceTable::new(&Trajectory::default(), 0.01, 6000);
        assert_eq!(table.horizon(), 6000);
        assert_eq!(table.at(7000), table.at(6000));
        assert_abs_diff_eq!(table.at(3000).position_m[0], 72.0, epsilon = 1e-9);
    }
}
