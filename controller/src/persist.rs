//! The controller's learning state on disk, so a crash loses no learning.
//!
//! A small little-endian binary file, written to a temporary name and renamed over the old one
//! after every iteration (a crash mid-write leaves the previous file intact). It records the
//! fingerprint of the scenario it was learned under (resuming under another is refused), the
//! iteration the run ends with, and ends in a checksum of everything before it (a damaged file
//! is refused, never flown). A checksum catches damage, not a file written by hand with a
//! checksum to match, so every value is also held to the bounds the scenario's own inputs are
//! ([`Expected`]): the gains to the gains service's rule, the feedforward to what the vehicle can
//! fly, the lengths to the scenario's horizon. A file outside them is refused, naming the field.

use crate::controller::LearningState;
use crate::ilc::Feedforward;
use rlilc_contract::checksum::fnv1a64;
use rlilc_contract::config::Scenario;
use rlilc_contract::gains_file::GainBounds;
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
    /// A value no controller of this scenario writes: out of its bounds, not finite, or of
    /// another length than its horizon.
    #[error(
        "{path}: {field} {reason}; no controller of this scenario writes that: remove it to start afresh"
    )]
    Field {
        /// The file.
        path: String,
        /// Which value, as the file's layout names it (`kp, kd`, `feedforward`, ...).
        field: &'static str,
        /// What is wrong with it.
        reason: String,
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

impl PersistError {
    /// True when the file is at fault (damaged, foreign or out of bounds: bad input, exit 2), not
    /// the reading or writing of it.
    pub fn is_bad_file(&self) -> bool {
        !matches!(self, Self::Io { .. })
    }
}

/// What a state file may hold for one scenario: the bounds its loaded values must keep.
#[derive(Debug, Clone, PartialEq)]
pub struct Expected {
    /// The scenario's fingerprint ([`rlilc_contract::checksum::scenario_fingerprint`]).
    pub fingerprint: u64,
    /// The horizon N: the feedforward holds N + 1 samples per channel.
    pub horizon: usize,
    /// The gains a controller of the scenario starts with (`ilc.kp`, `ilc.kd`).
    pub scenario_gains: (f64, f64),
    /// The gains service's rule for every other pair ([`GainBounds`], the scenario's `[rl]`).
    pub gain_bounds: GainBounds,
    /// The largest |feedforward| per channel ([`rlilc_contract::limits::feedforward_limits`]).
    pub feedforward_limits: [f64; 3],
}

impl Expected {
    /// The bounds of `scenario`.
    pub fn of(scenario: &Scenario) -> Self {
        Self {
            fingerprint: rlilc_contract::checksum::scenario_fingerprint(scenario),
            horizon: scenario.horizon_samples(),
            scenario_gains: (scenario.ilc.kp, scenario.ilc.kd),
            gain_bounds: GainBounds::of(&scenario.rl),
            feedforward_limits: rlilc_contract::limits::feedforward_limits(scenario),
        }
    }

    /// Checks the values of a state of the expected horizon; the error names the field.
    fn check(&self, state: &LearningState) -> Result<(), (&'static str, String)> {
        let (kp, kd) = (state.kp, state.kd);
        // Either the scenario's own gains or a pair the gains service would accept: nothing else
        // reaches a controller.
        if (kp, kd) != self.scenario_gains
            && let Err(why) = self.gain_bounds.check(kp, kd)
        {
            return Err((
                "kp, kd",
                format!(
                    "= ({}, {}): {why} (the scenario's rl.kp_min..rl.kp_max, rl.kd_min..rl.kd_max, the \
                     gains service's rule), and not the scenario's ilc.kp, ilc.kd",
                    Shown(kp),
                    Shown(kd)
                ),
            ));
        }
        if let Some(first) = state.first_error
            && !(first.is_finite() && first >= 0.0)
        {
            return Err((
                "first_error",
                format!("= {}: a total error is finite and not negative", Shown(first)),
            ));
        }
        if let Some((c, n, v)) = state.feedforward.beyond(&self.feedforward_limits) {
            let (name, unit) = [("thrust", "N"), ("pitch", "rad"), ("roll", "rad")][c];
            let limit = self.feedforward_limits[c];
            let why = if v.is_finite() {
                format!(
                    "beyond {limit:.3} {unit}, {} times what the vehicle's rotors give: the plant would refuse \
                     the commands (rlilc_contract::limits)",
                    rlilc_contract::limits::IMPLAUSIBLE_FACTOR
                )
            } else {
                "not a finite number".to_string()
            };
            return Err(("feedforward", format!("{name} sample {n} = {} {unit}: {why}", Shown(v))));
        }
        Ok(())
    }
}

/// A value from a file as an error shows it: a number, or what a non-finite one is (an error
/// never prints NaN).
struct Shown(f64);

impl std::fmt::Display for Shown {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.0 {
            v if v.is_nan() => f.write_str("not a number"),
            v if v.is_infinite() => f.write_str(if v > 0.0 { "infinity" } else { "-infinity" }),
            // Debug: the shortest digits that read back, 1e300 rather than 301 of them.
            v => write!(f, "{v:?}"),
        }
    }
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

/// Parses a state file's bytes and holds its values to `expected`; `path` only names the file
/// in errors.
pub fn decode(bytes: &[u8], expected: &Expected, path: &str) -> Result<Saved, PersistError> {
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
    if u64_of(take(8)?) != expected.fingerprint {
        return Err(PersistError::OtherScenario { path: path.to_string() });
    }
    let field = |field, reason| PersistError::Field { path: path.to_string(), field, reason };
    let horizon = u64_of(take(8)?);
    // Checked before the feedforward is allocated for it.
    if horizon != expected.horizon as u64 {
        return Err(field(
            "horizon",
            format!(
                "= {horizon}: the scenario's horizon is {} (its feedforward {} samples per channel)",
                expected.horizon,
                expected.horizon + 1
            ),
        ));
    }
    let horizon = expected.horizon;
    let next_iteration = u32_of(take(4)?);
    let last_iteration = Some(u32_of(take(4)?)).filter(|&l| l != NO_END);
    let diverged = u32_of(take(4)?) != 0;
    let updates = u32_of(take(4)?);
    let first = f64_of(take(8)?);
    let kp = f64_of(take(8)?);
    let kd = f64_of(take(8)?);
    let identified_delay = Some(u32_of(take(4)?)).filter(|&d| d != NO_DELAY);
    if let Some(d) = identified_delay.filter(|&d| d > MAX_DELAY_PERIODS) {
        return Err(field("identified_delay", format!("= {d} periods: at most {MAX_DELAY_PERIODS}")));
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
    // NaN in the file is "no first error yet"; what else it holds is checked below.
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
    expected.check(&state).map_err(|(name, reason)| field(name, reason))?;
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

/// Reads a state file, held to `expected`; `Ok(None)` when there is none yet.
pub fn load(path: &Path, expected: &Expected) -> Result<Option<Saved>, PersistError> {
    match std::fs::read(path) {
        Ok(bytes) => decode(&bytes, expected, &path.display().to_string()).map(Some),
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

    /// The default scenario's bounds with the sample's horizon, under `fingerprint`.
    fn expected(fingerprint: u64) -> Expected {
        Expected { fingerprint, horizon: 10, ..Expected::of(&Scenario::default()) }
    }

    #[test]
    fn round_trip() {
        let s = sample();
        assert_eq!(decode(&encode(&s, 42), &expected(42), "x").unwrap(), s);
        let mut none = sample();
        none.state.first_error = None;
        none.last_iteration = None;
        assert_eq!(decode(&encode(&none, 1), &expected(1), "x").unwrap(), none);
        assert!(!s.complete());
        assert!(Saved { state: LearningState { next_iteration: 10, ..s.state.clone() }, ..s }.complete());
    }

    #[test]
    fn refuses_other_scenarios_and_damage() {
        let bytes = encode(&sample(), 42);
        assert!(matches!(decode(&bytes, &expected(43), "x"), Err(PersistError::OtherScenario { .. })));
        assert!(matches!(
            decode(&bytes[..bytes.len() - 1], &expected(42), "x"),
            Err(PersistError::Format { .. })
        ));
        assert!(matches!(decode(b"garbage!garbage!", &expected(42), "x"), Err(PersistError::Format { .. })));
        assert!(matches!(decode(b"RLILCFF2", &expected(42), "x"), Err(PersistError::Format { .. })));
    }

    /// Any flipped bit is caught by the checksum: the file is refused, not flown.
    #[test]
    fn every_flipped_bit_is_refused() {
        let bytes = encode(&sample(), 42);
        for i in (0..bytes.len()).step_by(7) {
            let mut damaged = bytes.clone();
            damaged[i] ^= 0x10;
            let e = decode(&damaged, &expected(42), "x").unwrap_err().to_string();
            assert!(e.contains("x"), "{e}");
        }
    }

    /// A file written by hand with a checksum to match (what `encode` gives) but values no
    /// controller of the scenario writes is refused at load, naming the file and the field: the
    /// gains to the gains service's rule, the feedforward to what the vehicle can fly, the
    /// lengths to the scenario's horizon.
    #[test]
    fn values_outside_the_scenarios_bounds_are_refused_with_a_consistent_checksum() {
        let refused = |change: &dyn Fn(&mut Saved), field: &str, says: &str| {
            let mut s = sample();
            change(&mut s);
            let e = decode(&encode(&s, 42), &expected(42), "run/controller-state.bin").unwrap_err();
            assert!(matches!(e, PersistError::Field { .. }) && e.is_bad_file(), "{field}: {e:?}");
            let shown = e.to_string();
            assert!(
                shown.starts_with(&format!("run/controller-state.bin: {field} ")) && shown.contains(says),
                "{field}: {shown}"
            );
        };
        let ff = |channel: usize, n: usize, v: f64| {
            move |s: &mut Saved| s.state.feedforward.channels[channel][n] = v
        };
        refused(&|s| (s.state.kp, s.state.kd) = (1e300, -5.0), "kp, kd", "outside the configured bounds");
        refused(&|s| s.state.kp = 2.01, "kp, kd", "rl.kp_min");
        refused(&|s| s.state.kd = -0.01, "kp, kd", "rl.kd_min");
        refused(&|s| s.state.kp = f64::INFINITY, "kp, kd", "NaN or infinite");
        refused(&|s| s.state.kd = f64::NAN, "kp, kd", "NaN or infinite");
        refused(&ff(0, 3, 1e300), "feedforward", "thrust sample 3 = 1e300 N: beyond 442.000 N");
        refused(&ff(0, 0, -443.0), "feedforward", "thrust sample 0");
        refused(
            &ff(0, 10, f64::INFINITY),
            "feedforward",
            "thrust sample 10 = infinity N: not a finite number",
        );
        refused(&ff(1, 2, f64::NAN), "feedforward", "pitch sample 2 = not a number rad: not a finite number");
        refused(&ff(2, 2, f64::NEG_INFINITY), "feedforward", "roll sample 2 = -infinity rad");
        refused(&|s| s.state.first_error = Some(f64::INFINITY), "first_error", "finite");
        refused(&|s| s.state.first_error = Some(-1.0), "first_error", "not negative");
        refused(
            &|s| s.state.feedforward = Feedforward::zeros(11),
            "horizon",
            "= 11: the scenario's horizon is 10",
        );
        refused(&|s| s.state.feedforward = Feedforward::zeros(9), "horizon", "= 9");
        refused(&|s| s.state.identified_delay = Some(MAX_DELAY_PERIODS + 1), "identified_delay", "at most");
        refused(&|s| s.state.feedforward = Feedforward::zeros(0), "horizon", "= 0");
    }

    /// What a controller of the scenario flies is accepted: the bounds inclusive, the scenario's
    /// own gains even outside `[rl]` (a scenario may start from `ilc.kp` up to 100).
    #[test]
    fn what_a_controller_writes_is_accepted() {
        let accepted = |change: &dyn Fn(&mut Saved), expected: &Expected| {
            let mut s = sample();
            change(&mut s);
            assert_eq!(decode(&encode(&s, 42), expected, "x").unwrap(), s);
        };
        let plain = expected(42);
        accepted(&|s| (s.state.kp, s.state.kd) = (2.0, 0.0), &plain);
        accepted(&|s| s.state.feedforward.channels[0][0] = -441.9, &plain);
        // An angle flies clamped by the attitude limiter however large: learning in saturation
        // grows it past the limit (`rlilc compare` reaches 15.5 rad).
        accepted(&|s| s.state.feedforward.channels[1][0] = 1e300, &plain);
        accepted(&|s| s.state.feedforward.channels[2][9] = -15.5, &plain);
        accepted(&|s| s.state.first_error = Some(0.0), &plain);
        let own_gains = Expected { scenario_gains: (5.0, 3.0), ..plain };
        accepted(&|s| (s.state.kp, s.state.kd) = (5.0, 3.0), &own_gains);
    }

    #[test]
    fn save_and_load_through_a_file() {
        let dir = std::env::temp_dir().join(format!("rlilc-persist-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("ff.bin");
        assert!(load(&path, &expected(7)).unwrap().is_none());
        save(&path, &sample(), 7).unwrap();
        assert_eq!(load(&path, &expected(7)).unwrap().unwrap(), sample());
        // A write that fails leaves no temporary file behind.
        let blocked = dir.join("ff.bin").join("state.bin");
        let e = save(&blocked, &sample(), 7).unwrap_err();
        assert!(!e.is_bad_file());
        assert!(!blocked.with_extension("tmp").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
