//! Any bytes as a recording: `Recording::from_bytes` (what `rlilc report`, `export csv` and
//! `replay` read first) and decoding every channel must return data or an error, never panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rlilc_recorder::read::Recording;

fuzz_target!(|data: &[u8]| {
    let Ok(recording) = Recording::from_bytes(data) else { return };
    let _ = recording.incomplete();
    let _ = recording.run_metadata();
    let _ = recording.summary();
    if let Some(text) = recording.scenario_toml() {
        let _ = rlilc_contract::config::Scenario::from_toml(text, "recording");
    }
    let _ = recording.decode::<rlilc_contract::wire::State>();
    let _ = recording.decode::<rlilc_contract::wire::Command>();
    let _ = recording.decode::<rlilc_contract::wire::IterationReport>();
});
