//! Seeded randomness that is identical in every process and every build.
//!
//! Noise is *counter-based*: each draw is a pure function of (seed, stream, iteration, sample),
//! not the next value of a sequence. So a draw does not depend on how many draws came before,
//! which makes the in-process twin and the separate processes bit-identical, and gives every
//! method the same draws for the same seed (common random numbers) whatever it does with them.
//!
//! The generator is ChaCha8 (`rand`'s `ChaCha8Rng`), which is seekable by construction: the key
//! holds (seed, iteration), the 64-bit stream id the noise stream, and sample `n`'s draw is the
//! 64-bit word at position `2 n` of that keystream, mapped to the bound by `rand`'s
//! [`Uniform`]. A [`NoiseStream`] drawn in sample order walks its keystream and costs a ChaCha
//! block per 8 samples; a seek happens only when a sample is skipped or repeated.

use rand::SeedableRng;
use rand::distr::{Distribution, Uniform};
use rand::rngs::ChaCha8Rng;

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
    /// Turbulence that is fresh every iteration, x, y, z (`[air]`): streams 12, 13, 14.
    pub const GUST: u64 = 12;
    /// Turbulence that repeats in every iteration, x, y, z: streams 15, 16, 17.
    pub const REPEATING_GUST: u64 = 15;
}

/// Iteration index used for draws that repeat in every iteration.
pub const EVERY_ITERATION: u64 = u64::MAX;

/// Which noise realisation an iteration flies: the draws of (seed, iteration). A run's
/// iteration n flies (scenario seed, n); a learner's evaluation flies (its seed, k) in its k-th
/// iteration, whatever iteration of the run that is and whichever vehicle flies it
/// ([`crate::wire::GainsRequest::evaluation_noise`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NoiseKey {
    /// The seed.
    pub seed: u64,
    /// The iteration whose draws are taken.
    pub iteration: u32,
}

impl NoiseKey {
    /// The run's own noise for its iteration `iteration`: (scenario seed, iteration).
    pub fn of_run(seed: u64, iteration: u32) -> Self {
        Self { seed, iteration }
    }
}

/// The uniform draws in [-bound, bound) of one (seed, stream, iteration), for any sample.
#[derive(Debug)]
pub struct NoiseStream {
    keystream: ChaCha8Rng,
    /// None for a zero bound: every draw is 0 and no keystream is generated.
    uniform: Option<Uniform<f64>>,
    /// The sample whose word the keystream is at: drawing it needs no seek. Kept here because
    /// asking the generator for its position costs a fifth of a draw.
    next_sample: u64,
}

impl NoiseStream {
    /// The stream `stream` of (`seed`, `iteration`), drawing in [-bound, bound). A bound that is
    /// zero, negative or not finite (the scenario refuses the last two) draws zeros.
    pub fn new(seed: u64, stream: u64, iteration: u64, bound: f64) -> Self {
        let mut key = [0u8; 32];
        key[..8].copy_from_slice(&seed.to_le_bytes());
        key[8..16].copy_from_slice(&iteration.to_le_bytes());
        let mut keystream = ChaCha8Rng::from_seed(key);
        keystream.set_stream(stream);
        Self { keystream, uniform: Uniform::new(-bound, bound).ok(), next_sample: 0 }
    }

    /// The draw of sample `sample`: a pure function of (seed, stream, iteration, sample).
    #[inline]
    pub fn draw(&mut self, sample: u64) -> f64 {
        let Some(uniform) = &self.uniform else { return 0.0 };
        // One 64-bit draw per sample: the sample's word, whatever was drawn before.
        if sample != self.next_sample {
            self.keystream.set_word_pos(2 * u128::from(sample));
        }
        self.next_sample = sample.wrapping_add(1);
        uniform.sample(&mut self.keystream)
    }
}

/// The generator does not derive `Clone` (a copied keystream is a cryptographic mistake); a
/// noise stream is no secret, and a cloned simulator must draw what the original draws.
impl Clone for NoiseStream {
    fn clone(&self) -> Self {
        let mut keystream = ChaCha8Rng::from_seed(self.keystream.get_seed());
        keystream.set_stream(self.keystream.get_stream());
        keystream.set_word_pos(self.keystream.get_word_pos());
        Self { keystream, uniform: self.uniform, next_sample: self.next_sample }
    }
}

/// Uniform draw in [-bound, bound) for (seed, stream, iteration, sample). Sets a generator up
/// for the one draw: a loop draws through a [`NoiseStream`].
pub fn uniform_symmetric(seed: u64, stream: u64, iteration: u64, sample: u64, bound: f64) -> f64 {
    NoiseStream::new(seed, stream, iteration, bound).draw(sample)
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
    fn a_stream_draws_the_same_in_any_order() {
        let mut forward = NoiseStream::new(11, stream::POSITION, 2, 0.3);
        let in_order: Vec<f64> = (0..40).map(|n| forward.draw(n)).collect();
        let mut jumping = NoiseStream::new(11, stream::POSITION, 2, 0.3);
        for n in [39, 0, 17, 17, 5, 38, 1] {
            assert_eq!(jumping.draw(n).to_bits(), in_order[n as usize].to_bits(), "sample {n}");
        }
        assert_eq!(uniform_symmetric(11, stream::POSITION, 2, 17, 0.3), in_order[17]);
        assert_eq!(NoiseStream::new(11, 0, 2, 0.0).draw(3), 0.0, "a zero bound draws zeros");
        let mut clone = jumping.clone();
        assert_eq!(clone.draw(2).to_bits(), jumping.draw(2).to_bits(), "a clone draws the same");
    }

    /// The draws of a seed are part of the contract (a plant in another language draws them
    /// too: `bridges/python/rlilc_model.py`, checked against these bits).
    #[test]
    fn the_draws_of_a_seed_never_change() {
        let mut s = NoiseStream::new(42, 3, 7, 0.25);
        let pinned = [
            (0, 4596468865883369148),
            (1, 4597557465141106560),
            (2, 13808921426200790288),
            (8, 4583535826698673152),
            (33, 13816204267575667160),
            (1000, 4590369705075454688),
        ];
        for (n, bits) in pinned {
            assert_eq!(s.draw(n).to_bits(), bits, "sample {n}");
        }
        assert_eq!(NoiseStream::new(42, 9, EVERY_ITERATION, 0.05).draw(5).to_bits(), 13809220102242525018);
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
