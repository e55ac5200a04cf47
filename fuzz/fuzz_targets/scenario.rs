//! Any bytes as a scenario file: parsing and validation (what every process does at start) must
//! return a scenario or a short one-line error, never panic; a valid scenario must survive its
//! own TOML round trip and build the learner's grid shape without overflow.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rlilc_contract::config::{self, Scenario};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    match Scenario::from_toml(text, "fuzz.toml") {
        Ok(scenario) => {
            let again =
                Scenario::from_toml(&scenario.to_toml(), "round trip").expect("a valid scenario re-reads");
            assert_eq!(again, scenario);
            let (n_kp, n_kd) = scenario.rl.grid_shape();
            assert!(n_kp * n_kd <= config::MAX_GRID_POINTS);
            assert!(scenario.horizon_samples() <= config::MAX_HORIZON_SAMPLES);
        }
        Err(e) => {
            let message = e.to_string();
            assert!(!message.contains('\n'), "{message}");
            assert!(message.len() < 2000, "{} bytes", message.len());
        }
    }
});
