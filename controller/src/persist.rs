//! The controller's learning state on disk, so a crash loses no learning.
//!
//! A small little-endian binary file, written to a temporary name and renamed over the old one
//! after every iteration (a crash mid-write leaves the previous file intact). It records a
//! fingerprint of the scenario it was learned under: resuming under another scenario is refused.

use crate::controller::LearningState;
use crate::ilc::Feedforward;
use std::io::Write;
use std::path::Path;

const MAGIC: &[u8; 8] = b"RLILCFF1";

/// Why a state file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum PersistError {
    /// Reading or writing failed.
    #[error("{action} {path}: {source}")]
    Io {
        /// "read" or "write".
        action: &'static str,
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// Not a state file, or a truncated one.
    #[error("{path} is not an rlilc controller state file ({reason})")]
    Format {
        /// The file.
        path: String,
        /// What was wrong.
        reason: &'static str,
    },
    /// Written under another scenario.
    #[error(
        "{path} was learned under another scenario; remove it (or use another --state-file) to start afresh"
    )]
    OtherScenario {
        /// The file.
        path: String,
    },
}

/// FNV-1a of the scenario's TOML: a fingerprint, not a security measure.
pub fn fingerprint(scenario_toml: &str) -> u64 {
    scenario_toml.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3))
}

/// Serializes a learning state.
pub fn encode(state: &LearningState, fingerprint: u64) -> Vec<u8> {
    let horizon = state.feedforward.horizon();
    let mut out = Vec::with_capacity(64 + 24 * (horizon + 1));
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&fingerprint.to_le_bytes());
    out.extend_from_slice(&(horizon as u64).to_le_bytes());
    out.extend_from_slice(&state.next_iteration.to_le_bytes());
    out.extend_from_slice(&(state.diverged as u32).to_le_bytes());
    out.extend_from_slice(&state.first_error.unwrap_or(f64::NAN).to_le_bytes());
    out.extend_from_slice(&state.kp.to_le_bytes());
    out.extend_from_slice(&state.kd.to_le_bytes());
    for channel in &state.feedforward.channels {
        for v in channel {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

/// Parses a learning state; `path` only names the file in errors.
pub fn decode(bytes: &[u8], fingerprint: u64, path: &str) -> Result<LearningState, PersistError> {
    let format = |reason| PersistError::Format { path: path.to_string(), reason };
    let mut at = 0usize;
    let mut take = |n: usize| -> Result<&[u8], PersistError> {
        let slice = bytes.get(at..at + n).ok_or_else(|| format("truncated"))?;
        at += n;
        Ok(slice)
    };
    if take(8)? != MAGIC {
        return Err(format("bad magic"));
    }
    let u64_of = |b: &[u8]| u64::from_le_bytes(b.try_into().expect("8 bytes"));
    let f64_of = |b: &[u8]| f64::from_le_bytes(b.try_into().expect("8 bytes"));
    if u64_of(take(8)?) != fingerprint {
        return Err(PersistError::OtherScenario { path: path.to_string() });
    }
    let horizon = u64_of(take(8)?) as usize;
    if horizon > 10_000_000 {
        return Err(format("implausible horizon"));
    }
    let next_iteration = u32::from_le_bytes(take(4)?.try_into().expect("4 bytes"));
    let diverged = u32::from_le_bytes(take(4)?.try_into().expect("4 bytes")) != 0;
    let first = f64_of(take(8)?);
    let kp = f64_of(take(8)?);
    let kd = f64_of(take(8)?);
    let mut feedforward = Feedforward::zeros(horizon);
    for channel in &mut feedforward.channels {
        for v in channel.iter_mut() {
            *v = f64_of(take(8)?);
        }
    }
    if at != bytes.len() {
        return Err(format("trailing bytes"));
    }
    Ok(LearningState {
        next_iteration,
        kp,
        kd,
        first_error: (!first.is_nan()).then_some(first),
        diverged,
        feedforward,
    })
}

/// Writes atomically: to `<path>.tmp`, then renamed over `path`.
pub fn save(path: &Path, state: &LearningState, fingerprint: u64) -> Result<(), PersistError> {
    let io = |source| PersistError::Io { action: "write", path: path.display().to_string(), source };
    let tmp = path.with_extension("tmp");
    let mut file = std::fs::File::create(&tmp).map_err(io)?;
    file.write_all(&encode(state, fingerprint)).map_err(io)?;
    file.sync_data().map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)
}

/// Reads a state file; `Ok(None)` when there is none yet.
pub fn load(path: &Path, fingerprint: u64) -> Result<Option<LearningState>, PersistError> {
    match std::fs::read(path) {
        Ok(bytes) => decode(&bytes, fingerprint, &path.display().to_string()).map(Some),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(source) => Err(PersistError::Io { action: "read", path: path.display().to_string(), source }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_state() -> LearningState {
        let mut feedforward = Feedforward::zeros(10);
        feedforward.channels[0][3] = 1.5;
        feedforward.channels[2][10] = -0.25;
        LearningState {
            next_iteration: 4,
            kp: 0.7,
            kd: 0.1,
            first_error: Some(9.5),
            diverged: false,
            feedforward,
        }
    }

    #[test]
    fn round_trip() {
        let s = sample_state();
        assert_eq!(decode(&encode(&s, 42), 42, "x").unwrap(), s);
        let none = LearningState { first_error: None, ..sample_state() };
        assert_eq!(decode(&encode(&none, 1), 1, "x").unwrap(), none);
    }

    #[test]
    fn refuses_other_scenarios_and_damage() {
        let bytes = encode(&sample_state(), 42);
        assert!(matches!(decode(&bytes, 43, "x"), Err(PersistError::OtherScenario { .. })));
        assert!(matches!(decode(&bytes[..bytes.len() - 1], 42, "x"), Err(PersistError::Format { .. })));
        assert!(matches!(decode(b"garbage!garbage!", 42, "x"), Err(PersistError::Format { .. })));
        assert_ne!(fingerprint("a = 1"), fingerprint("a = 2"));
    }

    #[test]
    fn save_and_load_through_a_file() {
        let dir = std::env::temp_dir().join(format!("rlilc-persist-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("ff.bin");
        assert!(load(&path, 7).unwrap().is_none());
        save(&path, &sample_state(), 7).unwrap();
        assert_eq!(load(&path, 7).unwrap().unwrap(), sample_state());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
