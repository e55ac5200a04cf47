//! The learner's state space: (K_P, K_D) on a grid, and the 9 actions that move on it.

use rlilc_contract::config::Rl;

/// A grid point, by index.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
pub struct Point {
    /// Index along K_P.
    pub i: u32,
    /// Index along K_D.
    pub j: u32,
}

/// The (K_P, K_D) grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    kp_min: f64,
    kd_min: f64,
    kp_max: f64,
    kd_max: f64,
    step: f64,
    n_kp: u32,
    n_kd: u32,
}

/// The 9 actions (dK_P, dK_D) in units of the step, in a fixed order (ties in argmax go to the
/// first, so the order is part of the determinism contract).
pub const ACTIONS: [(i32, i32); 9] =
    [(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)];

impl Grid {
    /// From the scenario's `rl` section: [`Rl::grid_shape`] points (bounds inclusive; the step
    /// need not divide the range, the last point is the largest one inside it), at most
    /// `config::MAX_GRID_POINTS` once validated.
    pub fn new(rl: &Rl) -> Self {
        let (n_kp, n_kd) = rl.grid_shape();
        // Validation allows far fewer (config::MAX_GRID_POINTS); then len() cannot overflow.
        assert!(
            n_kp.saturating_mul(n_kd) <= u32::MAX as u64,
            "grid of {n_kp} x {n_kd} points: not validated"
        );
        Self {
            kp_min: rl.kp_min,
            kd_min: rl.kd_min,
            kp_max: rl.kp_max,
            kd_max: rl.kd_max,
            step: rl.step,
            n_kp: n_kp as u32,
            n_kd: n_kd as u32,
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        (self.n_kp * self.n_kd) as usize
    }

    /// Never empty (validation guarantees at least one point per axis).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Points along (K_P, K_D).
    pub fn shape(&self) -> (u32, u32) {
        (self.n_kp, self.n_kd)
    }

    /// The point lies on this grid.
    pub fn contains(&self, p: Point) -> bool {
        p.i < self.n_kp && p.j < self.n_kd
    }

    /// Dense index of a point.
    pub fn index(&self, p: Point) -> usize {
        (p.i * self.n_kd + p.j) as usize
    }

    /// Every point, in index order.
    pub fn points(&self) -> impl Iterator<Item = Point> + '_ {
        (0..self.n_kp).flat_map(move |i| (0..self.n_kd).map(move |j| Point { i, j }))
    }

    /// The gains of a point. Computed from the index (never accumulated), so a point always has
    /// exactly the same gains; never past the upper bounds, which rounding could otherwise cross
    /// (0.1 + 28 x 0.05 = 1.5000000000000002), and the controller refuses gains out of bounds.
    pub fn gains(&self, p: Point) -> (f64, f64) {
        (
            (self.kp_min + p.i as f64 * self.step).min(self.kp_max),
            (self.kd_min + p.j as f64 * self.step).min(self.kd_max),
        )
    }

    /// The grid point nearest to (kp, kd), clamped into the grid.
    pub fn nearest(&self, kp: f64, kd: f64) -> Point {
        let snap = |x: f64, lo: f64, n: u32| (((x - lo) / self.step).round().max(0.0) as u32).min(n - 1);
        Point { i: snap(kp, self.kp_min, self.n_kp), j: snap(kd, self.kd_min, self.n_kd) }
    }

    /// s' = s + a, clamped to the grid.
    pub fn apply(&self, p: Point, action: usize) -> Point {
        let (di, dj) = ACTIONS[action];
        let clamp = |x: u32, d: i32, n: u32| (x as i64 + d as i64).clamp(0, n as i64 - 1) as u32;
        Point { i: clamp(p.i, di, self.n_kp), j: clamp(p.j, dj, self.n_kd) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    #[test]
    fn default_grid() {
        let g = Grid::new(&Rl::default());
        assert_eq!(g.shape(), (41, 41));
        let start = g.nearest(0.6, 0.9);
        let (kp, kd) = g.gains(start);
        assert_abs_diff_eq!(kp, 0.6, epsilon = 1e-12);
        assert_abs_diff_eq!(kd, 0.9, epsilon = 1e-12);
        assert_eq!(g.gains(Point { i: 40, j: 40 }), (2.0, 2.0));
        assert_eq!(g.points().count(), g.len());
        assert_eq!(g.index(Point { i: 1, j: 0 }), 41);
    }

    #[test]
    fn the_last_point_stays_inside_the_bounds() {
        let rl = Rl { kp_min: 0.1, kp_max: 1.5, kd_min: 0.1, kd_max: 3.0, step: 0.05, ..Rl::default() };
        let g = Grid::new(&rl);
        assert_eq!(g.shape(), (29, 59));
        let (kp, kd) = g.gains(Point { i: 28, j: 58 });
        assert_eq!((kp, kd), (1.5, 3.0), "0.1 + 28 x 0.05 rounds above 1.5");
        let bounds = rlilc_contract::gains_file::GainBounds::of(&rl);
        assert!(g.points().all(|p| bounds.check(g.gains(p).0, g.gains(p).1).is_ok()));
    }

    #[test]
    fn actions_clamp_at_the_edges() {
        let g = Grid::new(&Rl::default());
        let corner = Point { i: 0, j: 40 };
        assert_eq!(g.apply(corner, 8), Point { i: 0, j: 39 }); // (-1, -1): K_P clamps at 0
        assert_eq!(g.apply(corner, 5), Point { i: 1, j: 40 }); // (+1, +1): K_D clamps at the top
        assert_eq!(g.apply(corner, 0), corner);
        assert_eq!(g.nearest(-3.0, 9.0), Point { i: 0, j: 40 });
    }
}
