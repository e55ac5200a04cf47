//! Operating-system pieces of the harness: CPU accounting, the machine's description,
//! background load, and the peer process (CPU placement and child processes are
//! `rlilc_contract::supervise`'s).

use anyhow::{Context, Result, bail};
use rlilc_contract::supervise::{Child, Program, pin_current_thread};
use std::ffi::OsString;
use std::io::{BufRead, BufReader};
use std::os::fd::{AsRawFd, OwnedFd};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// CPU time the calling thread has used (user + system) [ns]. The driver measures its own
/// thread, so busy `--load` threads in the same process do not count as its cost.
pub fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid, writable timespec; the clock exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// The host name (empty if unknown).
pub fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname").map(|s| s.trim().to_string()).unwrap_or_default()
}

/// The CPU model from `/proc/cpuinfo` ("unknown CPU" if it has none).
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, m)| m.split_whitespace().collect::<Vec<_>>().join(" "))
        })
        .unwrap_or_else(|| "unknown CPU".into())
}

/// Busy threads that compete for the CPUs while the table is measured (`--load N`). They run at
/// normal priority on every allowed CPU: the point is to show the tail under contention.
#[derive(Debug)]
pub struct Load {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl Load {
    /// Starts `n` busy threads allowed on `cpus`.
    pub fn start(n: usize, cpus: &[usize]) -> Result<Self> {
        // Threads go into `load` as they start, so an error part-way stops those already running.
        let mut load = Self { stop: Arc::new(AtomicBool::new(false)), threads: Vec::with_capacity(n) };
        for k in 0..n {
            let (stop, cpus) = (load.stop.clone(), cpus.to_vec());
            let thread = std::thread::Builder::new()
                .name(format!("bench-load-{k}"))
                .spawn(move || {
                    // A thread inherits its creator's mask: widen it, whatever the driver pinned.
                    let _ = pin_current_thread(&cpus);
                    let mut x = 1u64;
                    while !stop.load(Ordering::Relaxed) {
                        for _ in 0..10_000 {
                            x = std::hint::black_box(
                                x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1),
                            );
                        }
                    }
                })
                .context("start a background load thread")?;
            load.threads.push(thread);
        }
        Ok(load)
    }
}

impl Drop for Load {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// What the peer reports when it has answered the end marker.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PeerReport {
    /// Process CPU time over its measured window [ns].
    pub cpu_ns: u64,
    /// Its measured window: first measured state received -> end marker received [ns].
    pub window_ns: u64,
    /// States it answered.
    pub answered: u64,
}

impl PeerReport {
    /// The peer's last stdout line.
    pub fn line(&self) -> String {
        format!("report cpu_ns={} window_ns={} answered={}", self.cpu_ns, self.window_ns, self.answered)
    }

    /// Parses [`PeerReport::line`].
    pub fn parse(line: &str) -> Option<Self> {
        let mut fields = line.strip_prefix("report ")?.split(' ');
        let mut next = |key: &str| fields.next()?.strip_prefix(key)?.strip_prefix('=')?.parse().ok();
        Some(Self { cpu_ns: next("cpu_ns")?, window_ns: next("window_ns")?, answered: next("answered")? })
    }
}

/// The line the peer prints once its ports are open.
pub const READY_LINE: &str = "ready";

/// The running peer process: its stdout lines arrive through a channel, so every wait on it has
/// a timeout. Stopped and reaped on drop if it still runs (its row failed or was interrupted):
/// SIGTERM first, so it closes its iceoryx2 node cleanly.
#[derive(Debug)]
pub struct Peer {
    child: Child,
    lines: mpsc::Receiver<String>,
}

impl Peer {
    /// Starts `exe args`, pinned to `cpu` if given, inheriting `fd` (whose number is in `args`).
    /// It gets SIGTERM if the driver dies (`PR_SET_PDEATHSIG`), as the launcher's children do.
    pub fn spawn(exe: &Path, args: &[OsString], cpu: Option<usize>, fd: Option<&OwnedFd>) -> Result<Self> {
        let program = Program {
            exe: exe.to_path_buf(),
            args: args.to_vec(),
            cpu,
            inherit_fd: fd.map(|f| f.as_raw_fd()),
            pipe_stdout: true,
            ..Program::default()
        };
        let mut child = Child::spawn("peer", &program)?;
        let stdout = child.take_stdout().context("the peer's stdout")?;
        let (tx, lines) = mpsc::channel();
        std::thread::Builder::new()
            .name("bench-peer-stdout".into())
            .spawn(move || {
                for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                    if tx.send(line).is_err() {
                        break;
                    }
                }
            })
            .context("start the peer's stdout reader")?;
        Ok(Self { child, lines })
    }

    /// Waits for a stdout line that `accept` takes, up to `timeout`.
    fn wait_line<T>(
        &mut self,
        what: &str,
        timeout: Duration,
        accept: impl Fn(&str) -> Option<T>,
    ) -> Result<T> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(line) => {
                    if let Some(v) = accept(&line) {
                        return Ok(v);
                    }
                }
                Err(mpsc::RecvTimeoutError::Timeout) => bail!("the peer did not {what} within {timeout:?}"),
                Err(mpsc::RecvTimeoutError::Disconnected) => match self.child.wait_timeout(timeout) {
                    Some(exit) => bail!("the peer {exit} before it could {what} (its error is above)"),
                    None => bail!("the peer closed its stdout before it could {what}"),
                },
            }
        }
    }

    /// Waits until the peer's ports are open.
    pub fn wait_ready(&mut self, timeout: Duration) -> Result<()> {
        self.wait_line("open its ports", timeout, |l| (l == READY_LINE).then_some(()))
    }

    /// Fails if the peer has exited.
    pub fn check_alive(&mut self) -> Result<()> {
        if let Some(exit) = self.child.poll() {
            bail!("the peer {exit} (its error is above)");
        }
        Ok(())
    }

    /// Waits for the peer's report and its successful exit.
    pub fn finish(mut self, timeout: Duration) -> Result<PeerReport> {
        let report = self.wait_line("report", timeout, PeerReport::parse)?;
        match self.child.wait_timeout(timeout) {
            Some(exit) if exit.success() => Ok(report),
            Some(exit) => bail!("the peer {exit} after its report"),
            None => bail!("the peer did not exit within {timeout:?} of its report"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peer_report_round_trip() {
        let r = PeerReport { cpu_ns: 12, window_ns: 3_400, answered: 56 };
        assert_eq!(PeerReport::parse(&r.line()), Some(r));
        for bad in
            ["ready", "report cpu_ns=1", "report cpu_ns=x window_ns=1 answered=1", "report window_ns=1"]
        {
            assert_eq!(PeerReport::parse(bad), None, "{bad}");
        }
    }

    #[test]
    fn thread_cpu_time_grows_with_work() {
        let before = thread_cpu_ns();
        let mut x = 0u64;
        for k in 0..1_000_000u64 {
            x = std::hint::black_box(x ^ k);
        }
        assert!(thread_cpu_ns() > before);
    }
}
