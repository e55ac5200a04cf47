//! Monotonic time stamps and absolute-deadline sleep; wall-clock time for people and hosts.
//!
//! Stamps are `CLOCK_MONOTONIC` nanoseconds, comparable between processes on one host (a vDSO
//! call, tens of ns). Periodic loops sleep to *absolute* deadlines: a relative sleep per period
//! accumulates its wake-up error and drifts. Wall-clock (UTC) time only names things (run folders,
//! benchmark files, a recording's start) and stamps what crosses between hosts.

use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// Now, `CLOCK_MONOTONIC` [ns].
#[inline]
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until `CLOCK_MONOTONIC` reaches `deadline_ns`. Returns early (false) when a signal
/// interrupts the sleep, so the caller can look at its stop flag.
pub fn sleep_until_ns(deadline_ns: u64) -> bool {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: `ts` is a valid timespec; a null remainder is allowed with TIMER_ABSTIME.
    let rc = unsafe {
        libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut())
    };
    rc == 0
}

/// Asks the kernel to wake this process's timed sleeps on time: the default timer slack lets
/// it coalesce wake-ups up to 50 us late, which the periodic loops would feel as jitter.
pub fn tighten_timer_slack() {
    // SAFETY: PR_SET_TIMERSLACK takes one integer argument; no memory is passed.
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong, 0, 0, 0) };
}

/// Nanoseconds since the Unix epoch, UTC (the clock two hosts keep in step by NTP or PTP; 0 for a
/// system clock set before 1970).
pub fn unix_ns() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

/// Now in UTC to the second, as ISO 8601 (`2026-08-21T10:00:00Z`) and as a file-name stamp
/// (`20260821-100000`).
pub fn utc_now() -> (String, String) {
    utc_at(SystemTime::now())
}

fn utc_at(time: SystemTime) -> (String, String) {
    // humantime formats 1970 to 9999 only (and panics beyond): a clock set wildly wrong is
    // clamped into that range, never a crash.
    let last = UNIX_EPOCH + Duration::from_secs(253_402_300_799);
    let iso = humantime::format_rfc3339_seconds(time.clamp(UNIX_EPOCH, last)).to_string();
    let digits: String = iso.chars().filter(char::is_ascii_digit).collect();
    let stamp = format!("{}-{}", &digits[..8], &digits[8..14]);
    (iso, stamp)
}

/// CPU time this process has used so far (user + system) [ns].
pub fn process_cpu_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: as above.
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_and_sleeps_to_deadline() {
        let a = now_ns();
        let deadline = a + 2_000_000;
        sleep_until_ns(deadline);
        let b = now_ns();
        assert!(b >= deadline, "woke {} ns early", deadline - b);
    }

    #[test]
    fn utc_stamps_name_the_second_and_survive_a_wrong_clock() {
        let at = |secs: u64| utc_at(UNIX_EPOCH + Duration::from_secs(secs));
        assert_eq!(at(0), ("1970-01-01T00:00:00Z".into(), "19700101-000000".into()));
        assert_eq!(at(1_797_850_245), ("2026-12-21T10:50:45Z".into(), "20261221-105045".into()));
        assert_eq!(at(951_782_400).1, "20000229-000000", "a leap day");
        assert_eq!(at(u32::MAX as u64 * 100).0, "9999-12-31T23:59:59Z", "past 9999: clamped");
        assert_eq!(utc_at(UNIX_EPOCH - Duration::from_secs(5)).0, "1970-01-01T00:00:00Z");
    }
}
