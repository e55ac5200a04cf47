//! Who may command a plant: the launch's commander key.
//!
//! The plant obeys the command publisher that the last reset request named, so whoever can send
//! it a reset request can become its commander. The launcher therefore draws a key for each
//! launch from the operating system's randomness and hands it to each plant and controller it
//! starts in the environment ([`KEY_ENV`]; the environment, not the command line: another user
//! can read `/proc/PID/cmdline`, only the owner `/proc/PID/environ`). The controller puts it in
//! every reset request ([`crate::wire::ResetRequest::key`]); a plant that has a key refuses every
//! reset without it. A plant started by hand has none and binds the commander to the first
//! client that resets it instead (`docs/PLANT_CONTRACT.md`).
//!
//! The key stops a process that only opens the `reset` service. It does not stop one of the same
//! user that reads the plant's environment or memory: separate users are the boundary for that
//! (ARCHITECTURE.md, "Trust model").

use std::fmt;

/// The environment variable that carries the key to a plant and its controller: 32 hexadecimal
/// digits.
pub const KEY_ENV: &str = "RLILC_COMMANDER_KEY";

/// A launch's commander key: 128 random bits, never zero (a zero key on the wire means "none").
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct CommanderKey([u64; 2]);

/// Why a key could not be made or read.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    /// The environment variable is set but is not a key (its value is not printed: it may be
    /// most of one).
    #[error("{KEY_ENV} must be 32 hexadecimal digits, a 128-bit key that is not zero; it holds {0}")]
    Malformed(String),
    /// The operating system gave no randomness.
    #[error("draw a commander key from the operating system's randomness: {0}")]
    NoRandomness(std::io::Error),
}

impl fmt::Debug for CommanderKey {
    // Never the bits: a key in a log line is a key given away.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("CommanderKey(..)")
    }
}

impl CommanderKey {
    /// A fresh key from the kernel's randomness (`getrandom(2)`).
    pub fn generate() -> Result<Self, KeyError> {
        loop {
            let mut bytes = [0u8; 16];
            let mut filled = 0;
            while filled < bytes.len() {
                // SAFETY: writes at most the remaining length into the buffer it points into.
                let n =
                    unsafe { libc::getrandom(bytes[filled..].as_mut_ptr().cast(), bytes.len() - filled, 0) };
                if n < 0 {
                    let error = std::io::Error::last_os_error();
                    if error.kind() == std::io::ErrorKind::Interrupted {
                        continue;
                    }
                    return Err(KeyError::NoRandomness(error));
                }
                filled += n as usize;
            }
            let hi = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes"));
            let lo = u64::from_le_bytes(bytes[8..].try_into().expect("8 bytes"));
            // Zero means "no key" on the wire: draw again (once in 2^128).
            if let Some(key) = Self::from_halves([hi, lo]) {
                return Ok(key);
            }
        }
    }

    /// The key of these halves (as [`crate::wire::ResetRequest::key`] carries it); `None` for
    /// zero, which is no key.
    pub fn from_halves(halves: [u64; 2]) -> Option<Self> {
        (halves != [0, 0]).then_some(Self(halves))
    }

    /// The key in [`KEY_ENV`], if the variable is set; an error when it is set but malformed.
    pub fn from_env() -> Result<Option<Self>, KeyError> {
        match std::env::var_os(KEY_ENV) {
            None => Ok(None),
            Some(value) => match value.to_str() {
                Some(text) => Self::parse(text).map(Some),
                None => Err(KeyError::Malformed("bytes that are not UTF-8".into())),
            },
        }
    }

    /// A key from its 32 hexadecimal digits.
    pub fn parse(text: &str) -> Result<Self, KeyError> {
        let malformed = |what: String| Err(KeyError::Malformed(what));
        if text.len() != 32 {
            return malformed(format!("{} characters", text.chars().count()));
        }
        if !text.bytes().all(|b| b.is_ascii_hexdigit()) {
            return malformed("a character that is not a hexadecimal digit".into());
        }
        let half = |digits: &str| u64::from_str_radix(digits, 16).expect("16 hexadecimal digits");
        match Self::from_halves([half(&text[..16]), half(&text[16..])]) {
            Some(key) => Ok(key),
            None => malformed("zero, which is no key".into()),
        }
    }

    /// The value of [`KEY_ENV`] that carries this key.
    pub fn env_value(&self) -> String {
        format!("{:016x}{:016x}", self.0[0], self.0[1])
    }

    /// The key as the wire carries it.
    pub fn halves(&self) -> [u64; 2] {
        self.0
    }

    /// True when `halves` is this key. Compares every bit whatever the first difference, so the
    /// time a refusal takes says nothing about how much of a guess was right.
    pub fn matches(&self, halves: [u64; 2]) -> bool {
        ((self.0[0] ^ halves[0]) | (self.0[1] ^ halves[1])) == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_key_survives_the_environment_and_matches_only_itself() {
        let key = CommanderKey::generate().unwrap();
        let back = CommanderKey::parse(&key.env_value()).unwrap();
        assert_eq!(back, key);
        assert!(key.matches(key.halves()));
        assert!(!key.matches([0, 0]));
        assert!(!key.matches([key.halves()[0], key.halves()[1] ^ 1]));
        assert_ne!(CommanderKey::generate().unwrap(), key, "each launch draws its own");
    }

    #[test]
    fn malformed_keys_are_named_without_their_value() {
        let check = |text: &str, says: &str| {
            let e = CommanderKey::parse(text).unwrap_err().to_string();
            assert!(e.contains(says), "{text:?}: {e}");
            assert!(text.len() < 4 || !e.contains(text), "{e} must not echo the value");
        };
        check("", "0 characters");
        check("abc", "3 characters");
        check(&"g".repeat(32), "not a hexadecimal digit");
        check(&"0".repeat(32), "zero");
        check(&"1".repeat(33), "33 characters");
        assert_eq!(CommanderKey::parse("0000000000000001000000000000000a").unwrap().halves(), [1, 10]);
    }

    #[test]
    fn the_key_is_never_printed() {
        let key = CommanderKey::generate().unwrap();
        assert_eq!(format!("{key:?}"), "CommanderKey(..)");
    }
}
