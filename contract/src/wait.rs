//! Waiting for the peer's next message with a configurable strategy.
//!
//! The strategies ([`WaitStrategy`]) trade CPU for latency. `spin` polls the subscriber in a busy
//! loop: the lowest latency, a whole core. `event` blocks on an iceoryx2 event listener that the
//! sender notifies after each send: no CPU, but waking a sleeping process costs 100+ us on a
//! small VM. `hybrid` spins for a budget first (catching the immediate answers of a lockstep
//! exchange), then blocks on the event; when messages come periodically (realtime, one per
//! period), it sleeps instead until a budget *before* the next one is due and spins from there,
//! so it gets spin-like latency for a few percent of a core. The numbers are in `docs/BENCHMARKS.md`.

use crate::config::WaitStrategy;
use crate::services::{IpcContext, IpcError};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::ipc;
use std::cell::Cell;
use std::time::{Duration, Instant};

/// Spins until `CLOCK_MONOTONIC` reaches `deadline_ns`, calling `warm` at the start and every
/// [`crate::services::WARM_UP_EVERY_POLLS`] turns, so the send path that runs at the deadline is
/// warm (the realtime plant's pre-tick spin). Returns early on a stop request.
pub fn spin_until_warm(deadline_ns: u64, mut warm: impl FnMut()) {
    let mut turns = 0u32;
    while crate::clock::now_ns() < deadline_ns && !crate::signals::stop_requested() {
        if turns.is_multiple_of(crate::services::WARM_UP_EVERY_POLLS) {
            warm();
        }
        turns = turns.wrapping_add(1);
        std::hint::spin_loop();
    }
}

/// Waits for messages on one inbox (a subscriber or server polled by the caller), woken by an
/// event listener when the strategy sleeps.
#[derive(Debug)]
pub struct Waiter {
    strategy: WaitStrategy,
    spin_budget: Duration,
    period: Duration,
    listener: Listener<ipc::Service>,
    /// Publish stamp of the last message [ns], the anchor of the next one's due time. The
    /// sender's stamp, not our detection time: a late detection would otherwise shift every
    /// later alarm by the same amount.
    last_stamp_ns: Cell<Option<u64>>,
    periodic: Cell<bool>,
    /// Whether the hybrid strategy may sleep to the alarm of periodic traffic at all.
    alarm: bool,
}

impl Waiter {
    /// A waiter with `strategy`; `period` is the expected interval of periodic traffic;
    /// `listener` is the event the peer notifies.
    pub fn new(
        strategy: WaitStrategy,
        spin_budget: Duration,
        period: Duration,
        listener: Listener<ipc::Service>,
    ) -> Self {
        Self {
            strategy,
            spin_budget,
            period,
            listener,
            last_stamp_ns: Cell::new(None),
            periodic: Cell::new(false),
            alarm: true,
        }
    }

    /// For a waiter whose messages answer its own (a plant waiting for the command that answers
    /// its state): they are never due on a schedule, so it never sleeps to an alarm. Were it to,
    /// a late answer (its peer slept through an early state) would look periodic to it, it would
    /// sleep through the next early answer in turn, and the two would keep each other at one
    /// exchange per period.
    pub fn without_alarm(mut self) -> Self {
        self.alarm = false;
        self
    }

    /// The configured strategy.
    pub fn strategy(&self) -> WaitStrategy {
        self.strategy
    }

    /// Calls `poll` until it yields a value, the timeout passes (`Ok(None)`), or a stop signal
    /// arrives (`Ok(None)`; check [`crate::signals::stop_requested`]). `stamp` gives a
    /// message's publish time [ns, `CLOCK_MONOTONIC`], if it has one, for the periodic alarm.
    pub fn wait_for<T>(
        &self,
        timeout: Duration,
        mut poll: impl FnMut() -> Result<Option<T>, IpcError>,
        stamp: impl Fn(&T) -> Option<u64>,
    ) -> Result<Option<T>, IpcError> {
        let (start, start_ns) = (Instant::now(), crate::clock::now_ns());
        let got = self.wait_inner(start, timeout, &mut poll)?;
        if let Some(stamp_ns) = got.as_ref().and_then(stamp) {
            // Periodic when the message was sent about a period after we began to wait for it
            // (realtime), not right away (lockstep: an answer). Measured from our own start, not
            // from the previous message: a waiter that slept through an early message would
            // otherwise see its sender slowed to one per period, and both sides would keep each
            // other at 100 Hz (a lockstep plant after a failsafe did).
            self.periodic.set(stamp_ns.saturating_sub(start_ns) >= self.period.as_nanos() as u64 / 2);
            self.last_stamp_ns.set(Some(stamp_ns));
        }
        Ok(got)
    }

    fn wait_inner<T>(
        &self,
        start: Instant,
        timeout: Duration,
        poll: &mut impl FnMut() -> Result<Option<T>, IpcError>,
    ) -> Result<Option<T>, IpcError> {
        if let Some(v) = poll()? {
            return Ok(Some(v));
        }
        let deadline = start + timeout;
        let spin_until = match self.strategy {
            WaitStrategy::Spin => deadline,
            WaitStrategy::Event => start,
            WaitStrategy::Hybrid => start + self.spin_budget.min(timeout),
        };
        if let Some(v) = self.spin(spin_until, poll)? {
            return Ok(Some(v));
        }
        if self.strategy == WaitStrategy::Hybrid
            && self.alarm
            && self.periodic.get()
            && let Some(last_ns) = self.last_stamp_ns.get()
        {
            {
                let due_ns = last_ns + self.period.as_nanos() as u64;
                let (now, now_ns) = (Instant::now(), crate::clock::now_ns());
                let due = now + Duration::from_nanos(due_ns.saturating_sub(now_ns));
                let wake = due.checked_sub(self.spin_budget).unwrap_or(due).min(deadline);
                // Sleep on the precise clock, not on the event: an event wait's timeout overslept
                // by milliseconds here. The price: a message that comes before it is due waits for
                // the alarm (at most one period, and only in periodic traffic).
                let now = Instant::now();
                if wake > now {
                    crate::clock::sleep_until_ns(crate::clock::now_ns() + (wake - now).as_nanos() as u64);
                }
                if let Some(v) = self.spin((due + self.spin_budget).min(deadline), poll)? {
                    return Ok(Some(v));
                }
            }
        }
        self.block(deadline, poll)
    }

    /// Polls in a tight loop until `until`.
    fn spin<T>(
        &self,
        until: Instant,
        poll: &mut impl FnMut() -> Result<Option<T>, IpcError>,
    ) -> Result<Option<T>, IpcError> {
        // `Instant::now` is a vDSO read, not a system call.
        while Instant::now() < until {
            if let Some(v) = poll()? {
                return Ok(Some(v));
            }
            if crate::signals::stop_requested() {
                return Ok(None);
            }
        }
        Ok(None)
    }

    /// Sleeps on the event until it fires or `until` passes, polling after each wake-up.
    /// Notifications are counted, so one that arrived between a poll and the wait wakes it at once.
    fn block<T>(
        &self,
        until: Instant,
        poll: &mut impl FnMut() -> Result<Option<T>, IpcError>,
    ) -> Result<Option<T>, IpcError> {
        loop {
            if crate::signals::stop_requested() {
                return Ok(None);
            }
            let now = Instant::now();
            if now >= until {
                return poll();
            }
            match self.listener.timed_wait(|_| {}, until - now) {
                Ok(_) => {}
                // A signal interrupts the wait: a stop request reaches us so; any other signal
                // (SIGCONT after a SIGSTOP, SIGWINCH, SIGCHLD) only means: wait again.
                Err(_) if crate::signals::stop_requested() => return Ok(None),
                Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => {}
                Err(e) => return Err(e).ipc(|| "wait on event listener".into()),
            }
            // Drain whatever else is pending, so the next wait does not return at once.
            self.listener.try_wait(|_| {}).ipc(|| "drain event listener".into())?;
            if let Some(v) = poll()? {
                return Ok(Some(v));
            }
        }
    }
}
