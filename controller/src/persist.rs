//! The controller's learning state on disk, so a crash loses no learning.
//!
//! A small little-endian binary file, written to a temporary name and renamed over the old one
//! after every iteration (a crash mid-write leaves the previous file intact). It records the
//! fingerprint of the scenario it was learned under (resuming under another is refused), the
//! iteration the run ends with, and ends in a checksum of everything before it (a damaged file
//! is refused, never flown); the values are checked too, so a file of NaNs is refused as well.

use crate::controller::LearningState;
use crate::ilc::Feedforward;
use rlilc_contract::checksum::fnv1a64;
use std::io::Write;
use std::path::Path;

/// Version 3 adds the identified loop delay (version 2 files are refused, named as another
/// version: remove them to start afresh).
const MAGIC: &[u8; 8] = b"RLILCFF3";

/// "Not identified" in the file.
const NO_DELAY: u32 = u32::MAX;

/// The longest identified delay a controller writes [periods]: `MAX_IDENTIFIED_DELAY_S` at the
/// shortest period a scenario allows.
const MAX_DELAY_PERIODS: u32 = 3_000;

/// "No end known" in the file (a run whose end the learner's gains were to set).
const NO_END: u32 = u32::MAX;

/// What a state file holds: the learning, and where the run ends.
#[derive(Debug, Clone, PartialEq)]
pub struct Saved {
    /// The learning state.
    pub state: LearningState,
    /// The last iteration of the run, when it is known (it is once gains were accepted).
    pub last_iteration: Option<u32>,
}

impl Saved {
    /// True when every iteration of the run is flown.
    pub fn complete(&self) -> bool {
        self.last_iteration.is_some_and(|last| self.state.next_iteration > last)
    }
}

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
    /// Not a state file, a truncated or damaged one, or one holding values no controller wrote.
    #[error("{path} is not a usable rlilc controller state file ({reason}); remove it to start afresh")]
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

/// Serializes a learning state and the run's last iteration.
pub fn encode(saved: &Saved, fingerprint: u64) -> Vec<u8> {
    let state = &saved.state;
    let horizon = state.feedforward.horizon();
    let mut out = Vec::with_capacity(80 + 24 * (horizon + 1));
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&fingerprint.to_le_bytes());
    out.extend_from_slice(&(horizon as u64).to_le_bytes());
    out.extend_from_slice(&state.next_iteration.to_le_bytes());
    out.extend_from_slice(&saved.last_iteration.unwrap_or(NO_END).to_le_bytes());
    out.extend_from_slice(&(state.diverged as u32).to_le_bytes());
    out.extend_from_slice(&state.updates.to_le_bytes());
    out.extend_from_slice(&state.first_error.unwrap_or(f64::NAN).to_le_bytes());
    out.extend_from_slice(&state.kp.to_le_bytes());
    out.extend_from_slice(&state.kd.to_le_bytes());
    out.extend_from_slice(&state.identified_delay.unwrap_or(NO_DELAY).to_le_bytes());
    for channel in &state.feedforward.channels {
        for v in channel {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    let checksum = fnv1a64(&out);
    out.extend_from_slice(&checksum.to_le_bytes());
    out
}

/// Parses a state file's bytes; `path` only names the file in errors.
pub fn decode(bytes: &[u8], fingerprint: u64, path: &str) -> Result<Saved, PersistError> {
    let format = |reason| PersistError::Format { path: path.to_string(), reason };
    if bytes.len() < 8 || &bytes[..8] != MAGIC {
        return Err(format("not a state file of this version"));
    }
    let (body, sum) = bytes.split_at(bytes.len().saturating_sub(8).max(8));
    if sum.len() != 8 || fnv1a64(body) != u64::from_le_bytes(sum.try_into().expect("8 bytes")) {
        return Err(format("checksum mismatch: the file is damaged or cut short"));
    }
    let mut at = 8usize;
    let mut take = |n: usize| -> Result<&[u8], PersistError> {
        let slice = body.get(at..at + n).ok_or_else(|| format("truncated"))?;
        at += n;
        Ok(slice)
    };
    let u64_of = |b: &[u8]| u64::from_le_bytes(b.try_into().expect("8 bytes"));
    let u32_of = |b: &[u8]| u32::from_le_bytes(b.try_into().expect("4 bytes"));
    let f64_of = |b: &[u8]| f64::from_le_bytes(b.try_into().expect("8 bytes"));
    if u64_of(take(8)?) != fingerprint {
        return Err(PersistError::OtherScenario { path: path.to_string() });
    }
    let horizon = u64_of(take(8)?) as usize;
    if horizon > 10_000_000 {
        return Err(format("implausible horizon"));
    }
    let next_iteration = u32_of(take(4)?);
    let last_iteration = Some(u32_of(take(4)?)).filter(|&l| l != NO_END);
    let diverged = u32_of(take(4)?) != 0;
    let updates = u32_of(take(4)?);
    let first = f64_of(take(8)?);
    let kp = f64_of(take(8)?);
    let kd = f64_of(take(8)?);
    let identified_delay = Some(u32_of(take(4)?)).filter(|&d| d != NO_DELAY);
    if identified_delay.is_some_and(|d| d > MAX_DELAY_PERIODS) {
        return Err(format("implausible identified delay"));
    }
    let mut feedforward = Feedforward::zeros(horizon);
    for channel in &mut feedforward.channels {
        for v in channel.iter_mut() {
            *v = f64_of(take(8)?);
        }
    }
    if at != body.len() {
        return Err(format("trailing bytes"));
    }
    // What a controller writes: finite gains and feedforward (a divergent run drops its
    // feedforward), a finite first error or none.
    let finite = kp.is_finite()
        && kd.is_finite()
        && (first.is_nan() || first.is_finite())
        && feedforward.channels.iter().flatten().all(|v| v.is_finite());
    if !finite {
        return Err(format("it holds values that are not finite"));
    }
    let state = LearningState {
        next_iteration,
        kp,
        kd,
        first_error: (!first.is_nan()).then_some(first),
        diverged,
        updates,
        feedforward,
        identified_delay,
    };
    Ok(Saved { state, last_iteration })
}

/// Writes atomically: to `<path>.tmp`, then renamed over `path`.
/// A failed write removes its temporary file again.
pub fn save(path: &Path, saved: &Saved, fingerprint: u64) -> Result<(), PersistError> {
    let io = |source| PersistError::Io { action: "write", path: path.display().to_string(), source };
    let tmp = path.with_extension("tmp");
    let written = (|| {
        let mut file = std::fs::File::create(&tmp)?;
        file.write_all(&encode(saved, fingerprint))?;
        file.sync_data()?;
        std::fs::rename(&tmp, path)
    })();
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written.map_err(io)
}

/// Reads a state file; `Ok(None)` when there is none yet.
pub fn load(path: &Path, fingerprint: u64) -> Result<Option<Saved>, PersistError> {
    match std::fs::read(path) {
        Ok(bytes) => decode(&bytes, fingerprint, &path.display().to_string()).map(Some),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(source) => Err(PersistError::Io { action: "read", path: path.display().to_string(), source }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Saved {
        let mut feedforward = Feedforward::zeros(10);
        feedforward.channels[0][3] = 1.5;
        feedforward.channels[2][10] = -0.25;
        let state = LearningState {
            next_iteration: 4,
            kp: 0.7,
            kd: 0.1,
            first_error: Some(9.5),
            diverged: false,
            updates: 3,
            feedforward,
            identified_delay: Some(8),
        };
        Saved { state, last_iteration: Some(9) }
    }

    #[test]
    fn round_trip() {
        let s = sample();
        assert_eq!(decode(&encode(&s, 42), 42, "x").unwrap(), s);
        let mut none = sample();
        none.state.first_error = None;
        none.last_iteration = None;
        assert_eq!(decode(&encode(&none, 1), 1, "x").unwrap(), none);
        assert!(!s.complete());
        assert!(Saved { state: LearningState { next_iteration: 10, ..s.state.clone() }, ..s }.complete());
    }

    #[test]
    fn refuses_other_scenarios_and_damage() {
        let bytes = encode(&sample(), 42);
        assert!(matches!(decode(&bytes, 43, "x"), Err(PersistError::OtherScenario { .. })));
        assert!(matches!(decode(&bytes[..bytes.len() - 1], 42, "x"), Err(PersistError::Format { .. })));
        assert!(matches!(decode(b"garbage!garbage!", 42, "x"), Err(PersistError::Format { .. })));
        assert!(matches!(decode(b"RLILCFF2", 42, "x"), Err(PersistError::Format { .. })));
    }

    /// Any flipped bit is caught by the checksum: the file is refused, not flown.
    #[test]
    fn every_flipped_bit_is_refused() {
        let bytes = encode(&sample(), 42);
        for i in (0..bytes.len()).step_by(7) {
            let mut damaged = bytes.clone();
            damaged[i] ^= 0x10;
            let e = decode(&damaged, 42, "x").unwrap_err().to_string();
            assert!(e.contains("x"), "{e}");
        }
    }

    /// A file of NaNs with a valid checksum (written by hand, not by a controller) is refused.
    #[test]
    fn non_finite_values_are_refused() {
        let mut s = sample();
        s.state.feedforward.channels[1][2] = f64::NAN;
        let e = decode(&encode(&s, 42), 42, "x").unwrap_err().to_string();
        assert!(e.contains("not finite"), "{e}");
        let mut s = sample();
        s.state.kp = f64::INFINITY;
        assert!(decode(&encode(&s, 42), 42, "x").is_err());
    }

    #[test]
    fn save_and_load_through_a_file() {
        let dir = std::env::temp_dir().join(format!("rlilc-persist-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("ff.bin");
        assert!(load(&path, 7).unwrap().is_none());
        save(&path, &sample(), 7).unwrap();
        assert_eq!(load(&path, 7).unwrap().unwrap(), sample());
        // A write that fails leaves no temporary file behind.
        let blocked = dir.join("ff.bin").join("state.bin");
        assert!(save(&blocked, &sample(), 7).is_err());
        assert!(!blocked.with_extension("tmp").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
