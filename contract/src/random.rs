//! Seeded randomness that is identical in every process and every build.
//!
//! Noise is *counter-based*: each draw is a hash of (seed, stream, iteration, sample), not the next
//! value of a sequence. So a draw does not depend on how many draws came before, which makes the
//! in-process twin and the separate processes bit-identical, and gives every method the same
//! draws for the same seed (common random numbers) whatever it does with them.

/// One 64-bit mixing round (the SplitMix64 finaliser): a bijection with full avalanche.
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Maps 64 random bits to [0, 1) with 53 bits of precision.
#[inline]
pub fn unit_f64(bits: u64) -> f64 {
    (bits >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Noise streams: one per physical quantity and axis, so adding one never shifts another.
pub mod stream {
    /// Measurement noise on position x, y, z: streams 0, 1, 2.
    pub const POSITION: u64 = 0;
    /// Measurement noise on velocity x, y, z: streams 3, 4, 5.
    pub const VELOCITY: u64 = 3;
    /// Fresh process disturbance on acceleration x, y, z: streams 6, 7, 8.
    pub const ACCEL: u64 = 6;
    /// Repeating process disturbance x, y, z: streams 9, 10, 11.
    pub const REPEATING_ACCEL: u64 = 9;
}

/// Iteration index used for draws that repeat in every iteration.
pub const EVERY_ITERATION: u64 = u64::MAX;

/// The key of one (seed, stream, iteration): every draw of that stream in that iteration is
/// derived from it. Compute it once per iteration; [`uniform_from_key`] then costs one mixing
/// round per sample.
#[inline]
pub fn stream_key(seed: u64, stream: u64, iteration: u64) -> u64 {
    mix64(mix64(mix64(seed ^ 0x9e37_79b9_7f4a_7c15) ^ stream) ^ iteration.rotate_left(32))
}

/// Uniform draw in [-bound, bound) for sample `sample` of the stream with key `key`.
#[inline]
pub fn uniform_from_key(key: u64, sample: u64, bound: f64) -> f64 {
    if bound == 0.0 {
        return 0.0;
    }
    (2.0 * unit_f64(mix64(key ^ sample)) - 1.0) * bound
}

/// Uniform draw in [-bound, bound) for (seed, stream, iteration, sample).
#[inline]
pub fn uniform_symmetric(seed: u64, stream: u64, iteration: u64, sample: u64, bound: f64) -> f64 {
    uniform_from_key(stream_key(seed, stream, iteration), sample, bound)
}

/// A small sequential generator (SplitMix64) for decisions such as epsilon-greedy exploration.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A generator seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        mix64(self.state)
    }

    /// Uniform in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        unit_f64(self.next_u64())
    }

    /// Uniform integer in 0..n (n > 0), without modulo bias worth speaking of for small n.
    pub fn below(&mut self, n: u64) -> u64 {
        ((self.next_u64() as u128 * n as u128) >> 64) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_are_bounded_and_centred() {
        let n = 100_000;
        let mut sum = 0.0;
        for i in 0..n {
            let x = uniform_symmetric(7, stream::ACCEL, 3, i, 0.5);
            assert!((-0.5..0.5).contains(&x));
            sum += x;
        }
        assert!((sum / n as f64).abs() < 0.01, "mean {}", sum / n as f64);
    }

    #[test]
    fn draws_depend_on_every_key_part() {
        let base = uniform_symmetric(1, 0, 0, 0, 1.0);
        assert_ne!(base, uniform_symmetric(2, 0, 0, 0, 1.0));
        assert_ne!(base, uniform_symmetric(1, 1, 0, 0, 1.0));
        assert_ne!(base, uniform_symmetric(1, 0, 1, 0, 1.0));
        assert_ne!(base, uniform_symmetric(1, 0, 0, 1, 1.0));
        assert_eq!(base, uniform_symmetric(1, 0, 0, 0, 1.0));
    }

    #[test]
    fn splitmix_is_reproducible() {
        let (mut a, mut b) = (SplitMix64::new(42), SplitMix64::new(42));
        for _ in 0..100 {
            assert_eq!(a.next_u64(), b.next_u64());
        }
        let mut c = SplitMix64::new(1);
        let mut counts = [0u32; 9];
        for _ in 0..9000 {
            counts[c.below(9) as usize] += 1;
        }
        assert!(counts.iter().all(|&k| (800..1200).contains(&k)), "{counts:?}");
    }
}
