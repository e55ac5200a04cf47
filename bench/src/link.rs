//! The two ends of each transport: the driver's (publishes [`State`], waits for [`Command`]) and
//! the peer's (the reverse). Every end stamps the same way the real processes do: a message's
//! `published_ns` immediately before the send, its receive time immediately after the receive
//! call returned it.

use anyhow::{Context, Result, bail};
use rlilc_contract::clock::now_ns;
use rlilc_contract::config::WaitStrategy;
use rlilc_contract::services::{
    self, Depth, Endpoint, IpcContext, IpcNode, Publisher, Services, Subscriber, WakeNotifier,
};
use rlilc_contract::signals;
use rlilc_contract::wait::Waiter;
use rlilc_contract::wire::{Command, State};
use std::os::fd::{AsRawFd, OwnedFd};
use std::time::{Duration, Instant};

/// The driver's end: the plant's role.
pub trait DriverLink {
    /// Stamps `state.published_ns` and sends it (and wakes the peer if its strategy sleeps).
    fn send_state(&mut self, state: &mut State) -> Result<()>;
    /// The next command and its receive stamp [ns], or `None` after `timeout` or on a stop signal.
    fn wait_command(&mut self, timeout: Duration) -> Result<Option<(Command, u64)>>;
    /// Touches the send and receive paths without sending, just before a tick, as the plant's
    /// warm-up does: a send after 10 ms asleep otherwise runs on cold caches.
    fn warm_up(&mut self);
}

/// The peer's end: the controller's role.
pub trait PeerLink {
    /// The next state and its receive stamp [ns], or `None` after `timeout` or on a stop signal.
    fn wait_state(&mut self, timeout: Duration) -> Result<Option<(State, u64)>>;
    /// Stamps `command.published_ns` and sends it (and wakes the driver if its strategy sleeps).
    fn send_command(&mut self, command: &mut Command) -> Result<()>;
}

/// Plain old data that crosses a socket as its own bytes.
///
/// # Safety
///
/// Implementors are `#[repr(C)]`, contain no padding (every byte of a value is initialised, so
/// viewing one as `&[u8]` is sound), and every bit pattern of their size is a valid value (so
/// bytes from a socket may be written into one).
pub unsafe trait Plain: Copy + Default {}

// `State` is #[repr(C)] and holds only u64, u32 and f64 fields and arrays of them, in an order
// that needs no padding: its size is the sum of its fields' sizes. Any bit pattern is a valid
// integer or float. If a field is added, this sum (and the type's `.vN`) must change with it.
const _: () = assert!(std::mem::size_of::<State>() == 8 + 4 + 4 + 8 + 8 + 6 * 24 + 32 + 8 + 8 + 4 + 4);
// SAFETY: see the size check above.
unsafe impl Plain for State {}
// Likewise for `Command`: 5 u64, 2 u32, [f64; 4], 2 x [f64; 3], 2 u32.
const _: () = assert!(std::mem::size_of::<Command>() == 5 * 8 + 2 * 4 + 32 + 2 * 24 + 2 * 4);
// SAFETY: see the size check above.
unsafe impl Plain for Command {}

// ---------------------------------------------------------------------------------------------
// iceoryx2

/// Spin budget and period of the contract's [`Waiter`].
#[derive(Debug, Clone, Copy)]
pub struct WaiterTiming {
    /// Spin time of `hybrid` before it blocks, and how early it wakes before a periodic message.
    pub spin_budget: Duration,
    /// The expected interval of periodic traffic.
    pub period: Duration,
}

/// The driver over iceoryx2: the plant's ports, opened through the contract's [`Services`].
#[derive(Debug)]
pub struct IoxDriver {
    // Ports first: fields drop in order, and ports must go before their services and node.
    state_pub: Publisher<State>,
    command_sub: Subscriber<Command>,
    wake_peer: WakeNotifier,
    notify_peer: bool,
    waiter: Waiter,
    _services: Services,
    _node: IpcNode,
}

impl IoxDriver {
    /// Opens the plant's ports in `endpoint`; `peer` is how the peer waits (whether to notify it).
    pub fn open(
        endpoint: &Endpoint,
        driver: WaitStrategy,
        peer: WaitStrategy,
        timing: WaiterTiming,
    ) -> Result<Self> {
        let node = endpoint.node("bench-driver")?;
        let services = Services::open(&node, endpoint)?;
        Ok(Self {
            state_pub: services.state.publisher()?,
            command_sub: services.command.subscriber(Depth::Newest)?,
            wake_peer: services.wake_controller.notifier()?,
            notify_peer: peer.needs_notification(),
            waiter: Waiter::new(driver, timing.spin_budget, timing.period, services.wake_plant.listener()?)
                .without_alarm(),
            _services: services,
            _node: node,
        })
    }
}

impl DriverLink for IoxDriver {
    fn send_state(&mut self, state: &mut State) -> Result<()> {
        state.published_ns = now_ns();
        self.state_pub.send_copy(*state).ipc(|| "publish state".into())?;
        if self.notify_peer {
            self.wake_peer.notify().ipc(|| "notify the peer".into())?;
        }
        Ok(())
    }

    fn wait_command(&mut self, timeout: Duration) -> Result<Option<(Command, u64)>> {
        let sub = &self.command_sub;
        Ok(self.waiter.wait_for(
            timeout,
            || Ok(sub.receive().ipc(|| "receive command".into())?.map(|c| (*c, now_ns()))),
            |(c, _)| Some(c.published_ns),
        )?)
    }

    fn warm_up(&mut self) {
        // The plant's warm-up (`plant::process`).
        services::warm_up(&self.state_pub);
        let _ = self.command_sub.has_samples();
    }
}

/// The peer over iceoryx2: the controller's ports.
#[derive(Debug)]
pub struct IoxPeer {
    state_sub: Subscriber<State>,
    command_pub: Publisher<Command>,
    wake_driver: WakeNotifier,
    notify_driver: bool,
    waiter: Waiter,
    _services: Services,
    _node: IpcNode,
}

impl IoxPeer {
    /// Opens the controller's ports in `endpoint`; `driver` is how the driver waits.
    pub fn open(
        endpoint: &Endpoint,
        peer: WaitStrategy,
        driver: WaitStrategy,
        timing: WaiterTiming,
    ) -> Result<Self> {
        let node = endpoint.node("bench-peer")?;
        let services = Services::open(&node, endpoint)?;
        Ok(Self {
            state_sub: services.state.subscriber(Depth::Newest)?,
            command_pub: services.command.publisher()?,
            wake_driver: services.wake_plant.notifier()?,
            notify_driver: driver.needs_notification(),
            waiter: Waiter::new(
                peer,
                timing.spin_budget,
                timing.period,
                services.wake_controller.listener()?,
            ),
            _services: services,
            _node: node,
        })
    }
}

impl PeerLink for IoxPeer {
    fn wait_state(&mut self, timeout: Duration) -> Result<Option<(State, u64)>> {
        let (sub, publisher) = (&self.state_sub, &self.command_pub);
        let mut polls = 0u32;
        Ok(self.waiter.wait_for(
            timeout,
            || {
                // As the controller does: keep the command's send path warm while spinning.
                polls = polls.wrapping_add(1);
                if polls.is_multiple_of(services::WARM_UP_EVERY_POLLS) {
                    services::warm_up(publisher);
                }
                Ok(sub.receive().ipc(|| "receive state".into())?.map(|s| (*s, now_ns())))
            },
            |(s, _)| Some(s.published_ns),
        )?)
    }

    fn send_command(&mut self, command: &mut Command) -> Result<()> {
        command.published_ns = now_ns();
        self.command_pub.send_copy(*command).ipc(|| "publish command".into())?;
        if self.notify_driver {
            self.wake_driver.notify().ipc(|| "notify the driver".into())?;
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// Sockets

/// How long one blocking `recv` may sleep before the loop looks at its deadline and the stop
/// flag (`SO_RCVTIMEO`). Data wakes it at once; this only bounds how late a timeout is noticed.
const RECV_SLICE: Duration = Duration::from_millis(20);

/// One connected datagram-style socket (a Unix SOCK_SEQPACKET or a UDP socket): both transports
/// share this code, so they differ only in the kernel path. Each message is one struct's bytes.
#[derive(Debug)]
pub struct SocketLink {
    fd: OwnedFd,
    /// Busy-poll with `MSG_DONTWAIT` instead of blocking.
    poll: bool,
    what: &'static str,
}

impl SocketLink {
    /// Wraps a connected socket; `poll` selects busy-polling; `what` names it in errors.
    pub fn new(fd: OwnedFd, poll: bool, what: &'static str) -> Result<Self> {
        let tv = libc::timeval { tv_sec: 0, tv_usec: RECV_SLICE.as_micros() as libc::suseconds_t };
        // SAFETY: a valid socket fd and a timeval of the size passed.
        let rc = unsafe {
            libc::setsockopt(
                fd.as_raw_fd(),
                libc::SOL_SOCKET,
                libc::SO_RCVTIMEO,
                (&tv as *const libc::timeval).cast(),
                std::mem::size_of::<libc::timeval>() as libc::socklen_t,
            )
        };
        if rc != 0 {
            return Err(std::io::Error::last_os_error())
                .with_context(|| format!("set the {what} receive timeout"));
        }
        Ok(Self { fd, poll, what })
    }

    fn send<T: Plain>(&self, value: &T) -> Result<()> {
        let len = std::mem::size_of::<T>();
        loop {
            // SAFETY: `value` is `len` initialised bytes (`Plain`: no padding), alive for the call.
            let n = unsafe { libc::send(self.fd.as_raw_fd(), (value as *const T).cast(), len, 0) };
            if n == len as isize {
                return Ok(());
            }
            let e = std::io::Error::last_os_error();
            if n < 0 && e.kind() == std::io::ErrorKind::Interrupted && !signals::stop_requested() {
                continue;
            }
            if n >= 0 {
                bail!("{}: sent {n} of {len} bytes", self.what);
            }
            return Err(e).with_context(|| format!("send on the {} (peer gone?)", self.what));
        }
    }

    fn recv<T: Plain>(&self, timeout: Duration) -> Result<Option<(T, u64)>> {
        let deadline = Instant::now() + timeout;
        let len = std::mem::size_of::<T>();
        // MSG_TRUNC: return the datagram's real length, so a message of another size is caught
        // instead of silently truncated.
        let flags = libc::MSG_TRUNC | if self.poll { libc::MSG_DONTWAIT } else { 0 };
        let mut value = T::default();
        loop {
            // SAFETY: `value` is `len` writable bytes, and any bytes form a valid `T` (`Plain`).
            let n = unsafe { libc::recv(self.fd.as_raw_fd(), (&mut value as *mut T).cast(), len, flags) };
            if n == len as isize {
                return Ok(Some((value, now_ns())));
            }
            if n == 0 {
                bail!("the {} was closed by the other side", self.what);
            }
            if n > 0 {
                bail!("{}: a {n}-byte message, expected {len} (another build on the other end?)", self.what);
            }
            let e = std::io::Error::last_os_error();
            match e.kind() {
                // Nothing yet (poll), the receive slice expired (block), or a signal.
                std::io::ErrorKind::WouldBlock | std::io::ErrorKind::Interrupted => {}
                _ => return Err(e).with_context(|| format!("receive on the {} (peer gone?)", self.what)),
            }
            if signals::stop_requested() || Instant::now() >= deadline {
                return Ok(None);
            }
        }
    }
}

impl DriverLink for SocketLink {
    fn send_state(&mut self, state: &mut State) -> Result<()> {
        state.published_ns = now_ns();
        self.send(state)
    }

    fn wait_command(&mut self, timeout: Duration) -> Result<Option<(Command, u64)>> {
        self.recv(timeout)
    }

    fn warm_up(&mut self) {
        // The socket counterpart of the plant's loan-and-return: one non-blocking peek walks the
        // receive path (system call, socket lock) without taking anything.
        let mut byte = 0u8;
        // SAFETY: one writable byte; MSG_PEEK leaves any queued message in place.
        let _ = unsafe {
            libc::recv(
                self.fd.as_raw_fd(),
                (&mut byte as *mut u8).cast(),
                1,
                libc::MSG_PEEK | libc::MSG_DONTWAIT,
            )
        };
    }
}

impl PeerLink for SocketLink {
    fn wait_state(&mut self, timeout: Duration) -> Result<Option<(State, u64)>> {
        self.recv(timeout)
    }

    fn send_command(&mut self, command: &mut Command) -> Result<()> {
        command.published_ns = now_ns();
        self.send(command)
    }
}

/// A connected pair of Unix SOCK_SEQPACKET sockets (close-on-exec; the caller hands one end to
/// the peer). Sequenced packets: message boundaries like datagrams, reliable and in order, and a
/// closed end reads as end-of-file, so a side whose peer died gets an error instead of a hang.
pub fn uds_pair() -> Result<(OwnedFd, OwnedFd)> {
    let mut fds = [0; 2];
    // SAFETY: `fds` has room for the two descriptors socketpair writes.
    let rc = unsafe {
        libc::socketpair(libc::AF_UNIX, libc::SOCK_SEQPACKET | libc::SOCK_CLOEXEC, 0, fds.as_mut_ptr())
    };
    if rc != 0 {
        return Err(std::io::Error::last_os_error()).context("create a Unix SOCK_SEQPACKET socket pair");
    }
    use std::os::fd::FromRawFd;
    // SAFETY: socketpair succeeded: both are fresh descriptors that nothing else owns.
    Ok(unsafe { (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1])) })
}

/// Two UDP sockets on 127.0.0.1 connected to each other (std opens them close-on-exec).
pub fn udp_pair() -> Result<(OwnedFd, OwnedFd)> {
    let bind = || std::net::UdpSocket::bind("127.0.0.1:0").context("bind a UDP socket on 127.0.0.1");
    let (a, b) = (bind()?, bind()?);
    a.connect(b.local_addr()?).context("connect UDP socket")?;
    b.connect(a.local_addr()?).context("connect UDP socket")?;
    Ok((a.into(), b.into()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn exchange(pair: (OwnedFd, OwnedFd), poll: bool) {
        let mut driver = SocketLink::new(pair.0, poll, "driver socket").unwrap();
        let mut peer = SocketLink::new(pair.1, poll, "peer socket").unwrap();
        let mut state = State { seq: 7, sample: 3, ..State::default() };
        state.measured_position_m = [1.0, -2.5, f64::MAX];
        driver.send_state(&mut state).unwrap();
        let (got, received_ns) = peer.wait_state(Duration::from_secs(5)).unwrap().expect("a state");
        assert_eq!(got, state);
        assert!(received_ns >= state.published_ns);
        let mut command = Command { state_seq: got.seq, received_ns, ..Command::default() };
        peer.send_command(&mut command).unwrap();
        let (answer, _) = driver.wait_command(Duration::from_secs(5)).unwrap().expect("a command");
        assert_eq!(answer, command);
        driver.warm_up();
        assert!(driver.wait_command(Duration::from_millis(1)).unwrap().is_none(), "nothing else queued");
    }

    #[test]
    fn uds_and_udp_carry_the_structs_bytes_exactly() {
        for poll in [false, true] {
            exchange(uds_pair().unwrap(), poll);
            exchange(udp_pair().unwrap(), poll);
        }
    }

    #[test]
    fn a_message_of_another_size_is_refused() {
        for (a, b) in [uds_pair().unwrap(), udp_pair().unwrap()] {
            let driver = SocketLink::new(a, false, "driver socket").unwrap();
            let peer = SocketLink::new(b, false, "peer socket").unwrap();
            driver.send(&Command::default()).unwrap();
            let e = peer.recv::<State>(Duration::from_secs(5)).unwrap_err();
            assert!(e.to_string().contains("136-byte message, expected 232"), "{e}");
            // Longer than the buffer: MSG_TRUNC reports the real length instead of truncating.
            driver.send(&State::default()).unwrap();
            let e = peer.recv::<Command>(Duration::from_secs(5)).unwrap_err();
            assert!(e.to_string().contains("232-byte message, expected 136"), "{e}");
        }
    }

    #[test]
    fn a_closed_peer_is_an_error_not_a_hang() {
        let (a, b) = uds_pair().unwrap();
        let driver = SocketLink::new(a, false, "driver socket").unwrap();
        drop(b);
        assert!(driver.recv::<Command>(Duration::from_secs(5)).is_err());
    }
}
