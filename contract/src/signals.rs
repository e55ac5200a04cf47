//! SIGINT/SIGTERM as a flag every loop checks, so a signal is a clean exit from wherever the
//! process is (finish the iteration, close the file), never an abort mid-write.

use std::sync::atomic::{AtomicI32, Ordering};

static RECEIVED: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(signal: libc::c_int) {
    // Only an atomic store: async-signal-safe.
    RECEIVED.store(signal, Ordering::SeqCst);
}

/// Installs the handler for SIGINT and SIGTERM. Without `SA_RESTART`, so blocking sleeps and
/// waits return early and the loop sees the flag at once.
pub fn install() {
    for signal in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: a zeroed sigaction with a plain handler and an empty mask is valid; the handler
        // only performs an atomic store.
        unsafe {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = on_signal as *const () as usize;
            libc::sigemptyset(&mut action.sa_mask);
            libc::sigaction(signal, &action, std::ptr::null_mut());
        }
    }
}

/// True once SIGINT or SIGTERM arrived.
#[inline]
pub fn stop_requested() -> bool {
    RECEIVED.load(Ordering::Relaxed) != 0
}

/// The signal that asked to stop, if any (`libc::SIGINT` or `libc::SIGTERM`).
pub fn received() -> Option<i32> {
    match RECEIVED.load(Ordering::Relaxed) {
        0 => None,
        s => Some(s),
    }
}

/// "SIGINT", "SIGTERM" or "request" (an in-process stop), for log lines.
pub fn describe() -> &'static str {
    match received() {
        Some(libc::SIGINT) => "SIGINT",
        Some(libc::SIGTERM) => "SIGTERM",
        _ => "request",
    }
}
