//! Fingerprints and checksums of what processes leave on disk (the controller's and the
//! learner's state files), so a resumed run refuses a file learned under another scenario or
//! damaged since.
//!
//! FNV-1a, 64 bits: not a security measure (a same-user process may write any file), but every
//! change of a single byte changes the hash (each step is a bijection of the state), which is
//! what catches a flipped bit or a file cut short.

use crate::config::Scenario;

/// FNV-1a of `bytes` (the `fnv` crate's hasher: 64-bit FNV-1a, byte by byte).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut hasher = fnv::FnvHasher::default();
    std::hash::Hasher::write(&mut hasher, bytes);
    std::hash::Hasher::finish(&hasher)
}

/// The fingerprint of a scenario: of its TOML with every key (what the launcher hands to its
/// children, so every process computes the same).
pub fn scenario_fingerprint(scenario: &Scenario) -> u64 {
    fnv1a64(scenario.to_toml().as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_single_byte_change_changes_the_hash() {
        let base = b"rlilc learning state".to_vec();
        let h = fnv1a64(&base);
        for i in 0..base.len() {
            for bit in 0..8 {
                let mut flipped = base.clone();
                flipped[i] ^= 1 << bit;
                assert_ne!(fnv1a64(&flipped), h, "byte {i} bit {bit}");
            }
        }
        assert_ne!(fnv1a64(&base[..base.len() - 1]), h, "cut short");
        // The standard vectors: state files written before the hash came from a crate still read.
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn scenarios_differ_by_fingerprint() {
        let mut other = Scenario::default();
        other.seed = 2;
        assert_ne!(scenario_fingerprint(&Scenario::default()), scenario_fingerprint(&other));
        assert_eq!(scenario_fingerprint(&Scenario::default()), scenario_fingerprint(&Scenario::default()));
    }
}
