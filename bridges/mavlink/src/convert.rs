//! The arithmetic between rlilc's contract and MAVLink: attitude quaternions, normalised thrust,
//! and the translation between the trajectory's frame and the vehicle's local NED frame. Pure
//! functions, tested here; the bridge and the simulator both use them, so they agree by
//! construction.

/// Unit quaternion (w, x, y, z) of ZYX Euler angles (roll phi, pitch theta, yaw psi): the
/// rotation from the local NED frame to the body FRD frame, as SET_ATTITUDE_TARGET carries it.
pub fn quaternion_from_euler(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
    let (sr, cr) = (0.5 * roll).sin_cos();
    let (sp, cp) = (0.5 * pitch).sin_cos();
    let (sy, cy) = (0.5 * yaw).sin_cos();
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

/// ZYX Euler angles (roll, pitch, yaw) of a quaternion (w, x, y, z); `None` for one that is
/// not finite or far from unit length (PX4 would not fly it either).
pub fn euler_from_quaternion(q: [f64; 4]) -> Option<[f64; 3]> {
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if !norm.is_finite() || (norm - 1.0).abs() > 0.01 {
        return None;
    }
    let [w, x, y, z] = q.map(|v| v / norm);
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    Some([roll, pitch, yaw])
}

/// The thrust calibration: normalised collective thrust (0..1, what PX4 takes) against
/// newtons (what rlilc's U1 is). The vehicle's hover throttle (PX4's `MPC_THR_HOVER`) is the
/// thrust that carries its weight m g; the map is linear through zero, as a multicopter's
/// thrust is near-linear in PX4's normalised command once its thrust curve is calibrated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThrustMap {
    /// Normalised thrust at hover (0..1).
    pub hover_throttle: f64,
    /// The weight it carries, m g [N].
    pub hover_thrust_n: f64,
}

impl ThrustMap {
    /// Normalised thrust for `newtons`, clipped to 0..1 (and whether it had to be).
    pub fn normalise(&self, newtons: f64) -> (f64, bool) {
        let raw = self.hover_throttle * newtons / self.hover_thrust_n;
        let clipped = raw.clamp(0.0, 1.0);
        (clipped, clipped != raw)
    }

    /// Newtons for a normalised thrust.
    pub fn newtons(&self, normalised: f64) -> f64 {
        normalised * self.hover_thrust_n / self.hover_throttle
    }
}

/// Where the trajectory's frame sits in the vehicle's local NED frame: `local = world - offset`,
/// so a trajectory that starts 120 m up (z = -120) can start wherever the vehicle is flown.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Frame {
    /// The trajectory frame's origin, expressed in the vehicle's local frame, negated [m].
    pub offset_m: [f64; 3],
}

impl Frame {
    /// A point of the trajectory's frame in the vehicle's local frame.
    pub fn to_local(&self, world_m: [f64; 3]) -> [f64; 3] {
        [world_m[0] - self.offset_m[0], world_m[1] - self.offset_m[1], world_m[2] - self.offset_m[2]]
    }

    /// A point of the vehicle's local frame in the trajectory's frame.
    pub fn to_world(&self, local_m: [f64; 3]) -> [f64; 3] {
        [local_m[0] + self.offset_m[0], local_m[1] + self.offset_m[1], local_m[2] + self.offset_m[2]]
    }
}

/// Parses `X,Y,Z` in metres (a command-line point: an offset, a spawn point), each finite and
/// within 10 km.
pub fn parse_point_m(s: &str) -> Result<[f64; 3], String> {
    let v: Vec<f64> =
        s.split(',').map(|x| x.trim().parse::<f64>()).collect::<Result<_, _>>().map_err(|e| e.to_string())?;
    match v.as_slice() {
        [x, y, z] if v.iter().all(|c| c.is_finite() && c.abs() <= 1e4) => Ok([*x, *y, *z]),
        _ => Err("expected X,Y,Z in metres, each finite and within 10 km".into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_parse_in_metres_and_out_of_reach_is_refused() {
        assert_eq!(parse_point_m("1, 2,-3.5"), Ok([1.0, 2.0, -3.5]));
        for bad in ["1,2", "1,2,3,4", "nan,0,0", "1e5,0,0", "a,b,c", ""] {
            assert!(parse_point_m(bad).is_err(), "{bad:?}");
        }
    }
    use approx::assert_abs_diff_eq;

    #[test]
    fn quaternions_round_trip_euler_angles() {
        for (r, p, y) in [(0.0, 0.0, 0.0), (0.3, -0.2, 0.1), (-0.5, 0.4, 2.5), (0.01, 0.6, -3.0)] {
            let q = quaternion_from_euler(r, p, y);
            assert_abs_diff_eq!(q.iter().map(|v| v * v).sum::<f64>(), 1.0, epsilon = 1e-12);
            let [r2, p2, y2] = euler_from_quaternion(q).unwrap();
            assert_abs_diff_eq!(r2, r, epsilon = 1e-12);
            assert_abs_diff_eq!(p2, p, epsilon = 1e-12);
            assert_abs_diff_eq!(y2, y, epsilon = 1e-12);
        }
        assert_eq!(quaternion_from_euler(0.0, 0.0, 0.0), [1.0, 0.0, 0.0, 0.0]);
        assert!(euler_from_quaternion([0.0; 4]).is_none());
        assert!(euler_from_quaternion([f64::NAN, 0.0, 0.0, 0.0]).is_none());
    }

    /// Positive roll is right wing down: the body y axis turns toward +z (down) in NED.
    #[test]
    fn positive_roll_is_a_rotation_about_north() {
        let q = quaternion_from_euler(0.2, 0.0, 0.0);
        assert!(q[1] > 0.0 && q[2] == 0.0 && q[3] == 0.0, "{q:?}");
        let q = quaternion_from_euler(0.0, 0.2, 0.0);
        assert!(q[2] > 0.0 && q[1] == 0.0, "{q:?}");
    }

    #[test]
    fn hover_throttle_carries_the_weight() {
        let map = ThrustMap { hover_throttle: 0.333, hover_thrust_n: 14.715 };
        assert_eq!(map.normalise(14.715), (0.333, false));
        assert_eq!(map.normalise(0.0), (0.0, false));
        assert_eq!(map.normalise(-1.0), (0.0, true));
        assert_eq!(map.normalise(100.0), (1.0, true));
        assert_abs_diff_eq!(map.newtons(map.normalise(20.0).0), 20.0, epsilon = 1e-12);
    }

    #[test]
    fn frames_translate_both_ways() {
        let f = Frame { offset_m: [0.0, 0.0, -110.0] };
        assert_eq!(f.to_local([0.0, 0.0, -120.0]), [0.0, 0.0, -10.0]);
        assert_eq!(f.to_world(f.to_local([3.0, 4.0, -50.0])), [3.0, 4.0, -50.0]);
    }
}
