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

/// `grid.csv`: every evaluated grid point: gains, reward, diverged, last and smallest E_k.
pub fn grid_csv(learner: &Learner) -> String {
    let mut out = String::from("kp,kd,reward,diverged,final_error_m_s,min_error_m_s,first_error_m_s\n");
    for scored in learner.cache().values() {
        let e = &scored.evaluation;
        let last = e.errors.last().copied().unwrap_or(f64::NAN);
        let min = e.errors.iter().copied().fold(f64::INFINITY, f64::min);
        let first = e.errors.first().copied().unwrap_or(f64::NAN);
        let _ = writeln!(
            out,
            "{:.6},{:.6},{},{},{last},{min},{first}",
            e.kp, e.kd, scored.reward, e.diverged as u8
        );
    }
    out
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
