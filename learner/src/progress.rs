//! Progress of long training on stderr: a self-updating line on a terminal, a line every few
//! seconds otherwise (logs, CI).

use rlilc_contract::log_line;
use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

/// Training progress display.
#[derive(Debug)]
pub struct Progress {
    started: Instant,
    last_line: Instant,
    total: u64,
    first: u64,
    unit: &'static str,
    terminal: bool,
}

/// Interval between plain lines when stderr is not a terminal.
const LINE_EVERY: Duration = Duration::from_secs(5);

impl Progress {
    /// Progress over `total` parts (episodes, evaluations: `unit`), starting at `first`
    /// (resumed runs).
    pub fn new(first: u64, total: u64, unit: &'static str) -> Self {
        let now = Instant::now();
        Self { started: now, last_line: now, total, first, unit, terminal: std::io::stderr().is_terminal() }
    }

    /// Shows the state after `done` parts, with the flight time the evaluations took.
    pub fn update(&mut self, done: u64, evaluations: u64, best: Option<(f64, f64, f64)>, flown_s: f64) {
        let finished = done >= self.total;
        if !self.terminal && !finished && self.last_line.elapsed() < LINE_EVERY {
            return;
        }
        self.last_line = Instant::now();
        let elapsed = self.started.elapsed().as_secs_f64();
        let rate = done.saturating_sub(self.first) as f64 / elapsed.max(1e-9);
        let eta = if rate > 0.0 { self.total.saturating_sub(done) as f64 / rate } else { f64::INFINITY };
        let width = 24usize;
        let filled = (done.min(self.total) as usize * width) / self.total.max(1) as usize;
        let bar: String = "#".repeat(filled) + &".".repeat(width - filled);
        let best = match best {
            Some((kp, kd, r)) => format!("best reward {r:.3} at ({kp:.2}, {kd:.2})"),
            None => "no reward yet".into(),
        };
        let line = format!(
            "[learner] {} {done}/{} [{bar}] {evaluations} evaluations ({:.1} h of flight), {best}, {:.0} s, ETA {}",
            self.unit,
            self.total,
            flown_s / 3600.0,
            elapsed,
            if eta.is_finite() { format!("{eta:.0} s") } else { "?".into() }
        );
        if self.terminal {
            // Redraw in place; one write, so a sibling's line cannot split the escape sequence.
            let newline = if finished { "\n" } else { "" };
            let mut err = std::io::stderr().lock();
            let _ = err.write_all(format!("\r\x1b[2K{line}{newline}").as_bytes());
            let _ = err.flush();
        } else {
            log_line!("{line}");
        }
    }
}
