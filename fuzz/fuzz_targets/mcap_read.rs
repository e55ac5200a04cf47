//! Any bytes as a recording: `Recording::from_bytes` (what `rlilc report`, `export csv` and
//! `replay` read first, resuming after damage at the next intact chunk) and everything said
//! about what it read, lost and where it ends, and decoding every channel, must return data or
//! an error, never panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rlilc_recorder::read::Recording;

fuzz_target!(|data: &[u8]| {
    let Ok(recording) = Recording::from_bytes(data) else { return };
    // What was skipped is within the file, and a damaged or cut file is never finished.
    let damage = &recording.damage;
    assert!(damage.bytes <= data.len() as u64);
    assert!(damage.stretches.iter().all(|s| s.offset + s.bytes <= data.len() as u64));
    assert!(!recording.finished || (damage.is_empty() && recording.cut.is_none()));
    assert_eq!(recording.incomplete().is_none(), recording.finished);
    let _ = recording.loss();
    let _ = recording.run_metadata();
    let _ = recording.summary();
    if let Some(text) = recording.scenario_toml() {
        let _ = rlilc_contract::config::Scenario::from_toml(text, "recording");
    }
    let _ = recording.decode::<rlilc_contract::wire::State>();
    let _ = recording.decode::<rlilc_contract::wire::Command>();
    let _ = recording.decode::<rlilc_contract::wire::IterationReport>();
    for vehicle in recording.vehicles() {
        if let Some(view) = recording.vehicle(&vehicle) {
            let _ = view.loss();
            let _ = view.incomplete();
        }
    }
});
