//! The physical floor: a state/command ping-pong on one 64-byte cache line of shared memory,
//! both sides spinning on it. Nothing is faster between two processes on this machine than a
//! cache line moving from one core to the other and back, so this row is the limit any
//! transport is measured against.
//!
//! The line lives in a `memfd` (anonymous shared memory, gone when the last process closes it:
//! nothing to clean up after a crash); the peer inherits the descriptor. It carries the same
//! stamps as the other transports, not the structs' full bytes: the driver builds its
//! [`State`] and the peer its [`Command`] as everywhere else, and only the sequence numbers and
//! the stamps cross, so the row costs exactly the line transfers plus the clock reads.

use crate::link::{DriverLink, PeerLink};
use anyhow::{Context, Result, bail};
use rlilc_contract::clock::now_ns;
use rlilc_contract::signals;
use rlilc_contract::wire::{Command, State};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::ptr::NonNull;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// The shared cache line. The driver writes the state fields and then `state_seq` (release);
/// the peer, having seen a new `state_seq` (acquire), writes the command fields and then
/// `command_seq` (release), which the driver spins on.
#[repr(C, align(64))]
#[derive(Debug, Default)]
struct Line {
    /// `State::seq` of the newest state.
    state_seq: AtomicU64,
    /// `State::published_ns` [ns].
    state_published_ns: AtomicU64,
    /// `State::iteration` (high half) and `State::sample` (low half).
    iteration_sample: AtomicU64,
    /// `Command::state_seq` of the newest command: the answer is in when it equals `state_seq`.
    command_seq: AtomicU64,
    /// `Command::seq`.
    command_own_seq: AtomicU64,
    /// `Command::received_ns` [ns].
    received_ns: AtomicU64,
    /// `Command::published_ns` [ns].
    published_ns: AtomicU64,
}

const _: () = assert!(std::mem::size_of::<Line>() == 64 && std::mem::align_of::<Line>() == 64);

/// Bytes mapped: one page (the line sits at its start, so it is page- and thus line-aligned).
const MAPPED_BYTES: usize = 4096;

/// Spin iterations between two looks at the clock and the stop flag: the loop itself is a single
/// load, so it stays as tight as the hardware allows.
const CHECK_EVERY: u32 = 1024;

/// One process's mapping of the line.
#[derive(Debug)]
pub struct Floor {
    line: NonNull<Line>,
    _fd: OwnedFd,
}

impl Floor {
    /// Creates the shared segment (close-on-exec: the caller hands the descriptor to the peer).
    pub fn create() -> Result<(Self, OwnedFd)> {
        // SAFETY: a valid NUL-terminated name; flags are plain bits.
        let raw = unsafe { libc::memfd_create(c"rlilc-bench-floor".as_ptr(), libc::MFD_CLOEXEC) };
        if raw < 0 {
            return Err(std::io::Error::last_os_error()).context("create the shared-memory segment (memfd)");
        }
        // SAFETY: memfd_create returned a fresh descriptor that nothing else owns.
        let fd = unsafe { OwnedFd::from_raw_fd(raw) };
        // SAFETY: a valid descriptor; the new length is a small positive size.
        if unsafe { libc::ftruncate(fd.as_raw_fd(), MAPPED_BYTES as libc::off_t) } != 0 {
            return Err(std::io::Error::last_os_error()).context("size the shared-memory segment");
        }
        let other = fd.try_clone().context("duplicate the shared-memory descriptor")?;
        Ok((Self::map(fd)?, other))
    }

    /// Maps a segment made by [`Floor::create`] (in the peer: the inherited descriptor).
    pub fn map(fd: OwnedFd) -> Result<Self> {
        // SAFETY: maps MAPPED_BYTES of a descriptor at least that long, shared and writable; the
        // kernel chooses the address.
        let ptr = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                MAPPED_BYTES,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                fd.as_raw_fd(),
                0,
            )
        };
        if ptr == libc::MAP_FAILED {
            return Err(std::io::Error::last_os_error()).context("map the shared-memory segment");
        }
        let line = NonNull::new(ptr.cast::<Line>()).context("mmap returned null")?;
        Ok(Self { line, _fd: fd })
    }

    fn line(&self) -> &Line {
        // SAFETY: the mapping is page-aligned (so aligned for `Line`), at least a `Line` long and
        // alive as long as `self`. A fresh memfd reads as zeros, a valid `Line` (all atomics
        // zero). Both processes only touch it through atomics, so sharing it is sound.
        unsafe { self.line.as_ref() }
    }

    /// Spins until `ready` yields, `timeout` passes or a stop signal arrives.
    fn spin<T>(&self, timeout: Duration, mut ready: impl FnMut(&Line) -> Option<T>) -> Option<T> {
        let line = self.line();
        let deadline = Instant::now() + timeout;
        loop {
            for _ in 0..CHECK_EVERY {
                if let Some(v) = ready(line) {
                    return Some(v);
                }
            }
            if signals::stop_requested() || Instant::now() >= deadline {
                return None;
            }
        }
    }
}

impl Drop for Floor {
    fn drop(&mut self) {
        // SAFETY: unmaps exactly the mapping made in `map`; no reference to it outlives `self`.
        unsafe { libc::munmap(self.line.as_ptr().cast(), MAPPED_BYTES) };
    }
}

/// The driver's mapping.
#[derive(Debug)]
pub struct FloorDriver(pub Floor);

impl DriverLink for FloorDriver {
    fn send_state(&mut self, state: &mut State) -> Result<()> {
        let line = self.0.line();
        state.published_ns = now_ns();
        line.state_published_ns.store(state.published_ns, Ordering::Relaxed);
        line.iteration_sample.store((state.iteration as u64) << 32 | state.sample as u64, Ordering::Relaxed);
        line.state_seq.store(state.seq, Ordering::Release);
        Ok(())
    }

    fn wait_command(&mut self, timeout: Duration) -> Result<Option<(Command, u64)>> {
        let want = self.0.line().state_seq.load(Ordering::Relaxed);
        Ok(self.0.spin(timeout, |line| {
            (line.command_seq.load(Ordering::Acquire) == want).then(|| {
                let received = now_ns();
                let (iteration, sample) = split(line.iteration_sample.load(Ordering::Relaxed));
                let command = Command {
                    seq: line.command_own_seq.load(Ordering::Relaxed),
                    state_seq: want,
                    state_published_ns: line.state_published_ns.load(Ordering::Relaxed),
                    received_ns: line.received_ns.load(Ordering::Relaxed),
                    published_ns: line.published_ns.load(Ordering::Relaxed),
                    iteration,
                    sample,
                    ..Command::default()
                };
                (command, received)
            })
        }))
    }

    fn warm_up(&mut self) {
        // The counterpart of the plant's warm-up: bring the line into this core's cache.
        let _ = self.0.line().command_seq.load(Ordering::Acquire);
    }
}

/// The peer's mapping; remembers the last state it answered.
#[derive(Debug)]
pub struct FloorPeer {
    floor: Floor,
    answered: u64,
}

impl FloorPeer {
    /// Wraps the peer's mapping.
    pub fn new(floor: Floor) -> Self {
        Self { floor, answered: 0 }
    }
}

impl PeerLink for FloorPeer {
    fn wait_state(&mut self, timeout: Duration) -> Result<Option<(State, u64)>> {
        let answered = self.answered;
        let got = self.floor.spin(timeout, |line| {
            let seq = line.state_seq.load(Ordering::Acquire);
            (seq != answered).then(|| {
                let received = now_ns();
                let (iteration, sample) = split(line.iteration_sample.load(Ordering::Relaxed));
                let state = State {
                    seq,
                    iteration,
                    sample,
                    published_ns: line.state_published_ns.load(Ordering::Relaxed),
                    ..State::default()
                };
                (state, received)
            })
        });
        if let Some((state, _)) = &got {
            self.answered = state.seq;
        }
        Ok(got)
    }

    fn send_command(&mut self, command: &mut Command) -> Result<()> {
        let line = self.floor.line();
        if command.state_seq != line.state_seq.load(Ordering::Relaxed) {
            bail!("the floor answers only the newest state (got an answer to {})", command.state_seq);
        }
        line.command_own_seq.store(command.seq, Ordering::Relaxed);
        line.received_ns.store(command.received_ns, Ordering::Relaxed);
        command.published_ns = now_ns();
        line.published_ns.store(command.published_ns, Ordering::Relaxed);
        line.command_seq.store(command.state_seq, Ordering::Release);
        Ok(())
    }
}

fn split(v: u64) -> (u32, u32) {
    ((v >> 32) as u32, v as u32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ping_pong_between_two_mappings() {
        let (driver, peer_fd) = Floor::create().unwrap();
        let mut driver = FloorDriver(driver);
        let peer = std::thread::spawn(move || {
            let mut peer = FloorPeer::new(Floor::map(peer_fd).unwrap());
            for k in 1..=100u64 {
                let (s, received_ns) = peer.wait_state(Duration::from_secs(10)).unwrap().expect("a state");
                assert_eq!((s.seq, s.sample), (k, k as u32 + 1000));
                let mut c = Command {
                    seq: k + 7,
                    state_seq: s.seq,
                    state_published_ns: s.published_ns,
                    received_ns,
                    iteration: s.iteration,
                    sample: s.sample,
                    ..Command::default()
                };
                peer.send_command(&mut c).unwrap();
            }
        });
        for k in 1..=100u64 {
            let mut s = State { seq: k, iteration: 2, sample: k as u32 + 1000, ..State::default() };
            driver.send_state(&mut s).unwrap();
            let (c, received_ns) = driver.wait_command(Duration::from_secs(10)).unwrap().expect("a command");
            assert_eq!((c.seq, c.state_seq, c.iteration, c.sample), (k + 7, k, 2, k as u32 + 1000));
            assert_eq!(c.state_published_ns, s.published_ns);
            assert!(s.published_ns <= c.received_ns && c.received_ns <= c.published_ns);
            assert!(c.published_ns <= received_ns);
        }
        peer.join().unwrap();
    }
}
