//! What the learner writes: the Q-table, every evaluation, the grid search, its resumable state.
//! CSV with a header row; columns are documented in `docs/LEARNING.md`.

use crate::grid::ACTIONS;
use crate::qlearning::Learner;
use std::fmt::Write as _;
use std::path::Path;

/// Writes `text` to `path` atomically (temporary file, then rename).
pub fn write_atomic(path: &Path, text: &str) -> std::io::Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text)?;
    std::fs::rename(tmp, path)
}

/// The format tag of `learner-state.json`.
const STATE_FORMAT: &str = "rlilc learner state v2";

/// `learner-state.json`: the learner, with the fingerprint of the scenario it learned under and
/// a checksum of the learner's part, so a resume refuses a foreign or damaged file. The checksum
/// covers the learner's JSON as serde_json writes it back from the file (key order sorted), so
/// it is checked on exactly what is parsed.
pub fn encode_state(learner: &Learner, scenario_fingerprint: u64) -> String {
    let state = serde_json::to_value(learner).expect("the learner serializes");
    let canonical = serde_json::to_string(&state).expect("JSON serializes");
    let envelope = serde_json::json!({
        "format": STATE_FORMAT,
        "scenario_fingerprint": format!("{scenario_fingerprint:016x}"),
        "checksum": format!("{:016x}", rlilc_contract::checksum::fnv1a64(canonical.as_bytes())),
        "state": state,
    });
    serde_json::to_string(&envelope).expect("JSON serializes")
}

/// Reads back what [`encode_state`] wrote, refusing a file of another format, another
/// scenario, or one damaged since; `path` names the file in errors.
pub fn decode_state(
    text: &str,
    rl: &rlilc_contract::config::Rl,
    scenario_fingerprint: u64,
    path: &Path,
) -> Result<Learner, String> {
    let file = path.display();
    let value: serde_json::Value =
        serde_json::from_str(text).map_err(|e| format!("{file} is not a learner state (not JSON: {e})"))?;
    if value["format"] != STATE_FORMAT {
        return Err(format!("{file} is not a learner state of this version (format {})", value["format"]));
    }
    if value["scenario_fingerprint"] != format!("{scenario_fingerprint:016x}") {
        return Err(format!("{file} was learned under another scenario; remove it to train afresh"));
    }
    let canonical = serde_json::to_string(&value["state"]).expect("JSON serializes");
    if value["checksum"] != format!("{:016x}", rlilc_contract::checksum::fnv1a64(canonical.as_bytes())) {
        return Err(format!("{file} is damaged (checksum mismatch); remove it to train afresh"));
    }
    Learner::from_json(&canonical, rl).map_err(|e| format!("{file}: {e}"))
}

/// `q-table.csv`: one row per grid point, `kp,kd,q_<dkp>_<dkd>` for the 9 actions.
pub fn q_table_csv(learner: &Learner) -> String {
    let mut out = String::from("kp,kd");
    for (di, dj) in ACTIONS {
        let _ = write!(out, ",q_{di:+}_{dj:+}");
    }
    out.push('\n');
    for p in learner.grid().points() {
        let (kp, kd) = learner.grid().gains(p);
        let _ = write!(out, "{kp:.6},{kd:.6}");
        for q in learner.q(p) {
            let _ = write!(out, ",{q}");
        }
        out.push('\n');
    }
    out
}

/// `evaluations.csv`: one row per action taken, in order: episode, action, the gains it led to,
/// reward, diverged, cached (evaluation reused), first iteration flown, then E_k and tau_k.
pub fn evaluations_csv(learner: &Learner, iterations: u32) -> String {
    let mut out = String::from("episode,action,kp,kd,reward,diverged,cached,first_iteration");
    for k in 0..iterations {
        let _ = write!(out, ",error_{k}_m_s");
    }
    for k in 0..iterations {
        let _ = write!(out, ",settling_{k}_s");
    }
    out.push('\n');
    for step in learner.steps() {
        let scored = &learner.cache()[&step.to];
        let e = &scored.evaluation;
        let _ = write!(
            out,
            "{},{},{:.6},{:.6},{},{},{},{}",
            step.episode,
            step.action,
            e.kp,
            e.kd,
            step.reward,
            e.diverged as u8,
            step.cached as u8,
            e.first_iteration
        );
        append_padded(&mut out, &e.errors, iterations);
        append_padded(&mut out, &e.settling, iterations);
        out.push('\n');
    }
    out
}

/// `grid.csv`: every evaluated grid point: gains, reward, diverged, last, smallest and first
/// E_k (the header is [`GridRow`]'s field names).
pub fn grid_csv(learner: &Learner) -> anyhow::Result<String> {
    let mut writer = csv::Writer::from_writer(Vec::new());
    for scored in learner.cache().values() {
        let e = &scored.evaluation;
        writer.serialize(GridRow {
            kp: e.kp,
            kd: e.kd,
            reward: scored.reward,
            diverged: e.diverged as u8,
            final_error_m_s: e.errors.last().copied(),
            min_error_m_s: e.errors.iter().copied().reduce(f64::min),
            first_error_m_s: e.errors.first().copied(),
        })?;
    }
    Ok(String::from_utf8(writer.into_inner()?)?)
}

/// One line of `grid.csv` (empty errors: no iteration was flown).
#[derive(Debug, serde::Serialize)]
struct GridRow {
    kp: f64,
    kd: f64,
    reward: f64,
    diverged: u8,
    final_error_m_s: Option<f64>,
    min_error_m_s: Option<f64>,
    first_error_m_s: Option<f64>,
}

/// Values, padded with empty cells up to `n` (a diverged run stops early).
fn append_padded(out: &mut String, values: &[f64], n: u32) {
    for k in 0..n as usize {
        match values.get(k) {
            Some(v) => {
                let _ = write!(out, ",{v}");
            }
            None => out.push(','),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rlilc_contract::config::Rl;

    #[test]
    fn the_state_file_round_trips_and_refuses_foreign_or_damaged_files() {
        let rl = Rl::default();
        let learner = Learner::new(&rl, 7);
        let path = Path::new("learner-state.json");
        let text = encode_state(&learner, 42);
        let back = decode_state(&text, &rl, 42, path).unwrap();
        assert_eq!(back.to_json(), learner.to_json());
        assert!(decode_state(&text, &rl, 43, path).unwrap_err().contains("another scenario"));
        // Damage inside the learner's part: one digit of the exploration generator changed.
        let at = text.find("\"rng\"").expect("the generator is saved");
        let digit = at + text[at..].find(|c: char| c.is_ascii_digit()).unwrap();
        let mut damaged = text.clone().into_bytes();
        damaged[digit] = if damaged[digit] == b'1' { b'2' } else { b'1' };
        let e = decode_state(std::str::from_utf8(&damaged).unwrap(), &rl, 42, path).unwrap_err();
        assert!(e.contains("checksum"), "{e}");
        assert!(decode_state("{}", &rl, 42, path).unwrap_err().contains("not a learner state"));
        assert!(decode_state("not json", &rl, 42, path).is_err());
    }
}
