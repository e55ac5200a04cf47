//! One MAVLink connection to a vehicle, on a UDP socket of its own: a receiving thread that
//! keeps the newest telemetry, a heartbeat at 1 Hz, and the request-answer exchanges (commands,
//! parameters) with retries.
//!
//! **Only the vehicle is trusted.** The peer is fixed: the configured address (`udpout:`, or
//! `udpin:` with a vehicle address), else the source of the first autopilot heartbeat, with that
//! heartbeat's system and component id. Every datagram from another address, and every message
//! from another system, is dropped and counted by sender ([`Strangers`]); what the bridge sends
//! goes to the peer only, never to the source of the last datagram. With a signing key (MAVLink
//! 2 message signing), only messages signed with it count, and everything sent is signed.
//!
//! **Bounded.** Messages other than telemetry (command answers, parameter values) wait in a
//! queue of [`INBOX_DEPTH`]; when it is full the newest are dropped and counted. Strangers are
//! tracked by name up to [`TRACKED_STRANGERS`], the rest counted together.

use anyhow::{Context, Result, bail};
use mavlink::dialects::common::*;
use mavlink::error::MessageReadError;
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion, Message as _, SigningConfig, SigningData};
use rlilc_contract::clock::now_ns;
use std::collections::BTreeMap;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Answers (COMMAND_ACK, PARAM_VALUE, ...) waiting to be read: far more than one exchange needs,
/// so only a flood fills it.
pub const INBOX_DEPTH: usize = 64;

/// Strangers tracked by name; beyond that they are counted together.
pub const TRACKED_STRANGERS: usize = 16;

/// Who sent a message: its datagram's source address and its MAVLink system and component id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Sender {
    /// The datagram's source.
    pub address: SocketAddr,
    /// MAVLink system id.
    pub system: u8,
    /// MAVLink component id.
    pub component: u8,
}

impl std::fmt::Display for Sender {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} (system {}, component {})", self.address, self.system, self.component)
    }
}

/// Messages dropped because they did not come from the vehicle.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Strangers {
    /// By sender, for the first [`TRACKED_STRANGERS`] senders.
    pub by_sender: BTreeMap<Sender, u64>,
    /// From senders beyond those.
    pub untracked: u64,
    /// From the vehicle's address and system but without a valid signature (with a key).
    pub unsigned: u64,
}

impl Strangers {
    /// Every message dropped.
    pub fn total(&self) -> u64 {
        self.by_sender.values().sum::<u64>() + self.untracked + self.unsigned
    }

    fn count(&mut self, sender: Sender) {
        if let Some(n) = self.by_sender.get_mut(&sender) {
            *n += 1;
        } else if self.by_sender.len() < TRACKED_STRANGERS {
            self.by_sender.insert(sender, 1);
        } else {
            self.untracked += 1;
        }
    }

    /// One line naming every sender and its count, the most frequent first.
    pub fn describe(&self) -> String {
        let mut senders: Vec<_> = self.by_sender.iter().collect();
        senders.sort_by(|a, b| b.1.cmp(a.1));
        let mut parts: Vec<String> = senders.iter().map(|(s, n)| format!("{n} from {s}")).collect();
        if self.untracked > 0 {
            parts.push(format!("{} from further senders", self.untracked));
        }
        if self.unsigned > 0 {
            parts.push(format!(
                "{} from the vehicle's address unsigned or with a bad signature",
                self.unsigned
            ));
        }
        parts.join(", ")
    }
}

/// The newest of each telemetry message, with the (CLOCK_MONOTONIC) time it arrived [ns].
#[derive(Debug, Clone, Default)]
pub struct Telemetry {
    /// The vehicle's newest heartbeat.
    pub heartbeat: Option<(HEARTBEAT_DATA, u64)>,
    /// The vehicle (the sender of its first heartbeat, or the configured address).
    pub vehicle: Option<Sender>,
    /// Newest ATTITUDE.
    pub attitude: Option<(ATTITUDE_DATA, u64)>,
    /// Newest LOCAL_POSITION_NED.
    pub position: Option<(LOCAL_POSITION_NED_DATA, u64)>,
    /// ATTITUDE and LOCAL_POSITION_NED received so far (the achieved stream rates).
    pub counts: [u64; 2],
    /// Heartbeats of the vehicle received so far.
    pub heartbeats: u64,
    /// What was dropped for not being the vehicle's.
    pub strangers: Strangers,
    /// Answers dropped because the inbox was full.
    pub inbox_dropped: u64,
    /// Why receiving stopped, if it did.
    pub failure: Option<String>,
}

/// How the link reaches the vehicle.
#[derive(Debug, Clone)]
enum Mode {
    /// Listen on a local address; the vehicle is `fixed`, or the first heartbeat's source.
    Listen { fixed: Option<SocketAddr> },
    /// Send to this address first (and only there).
    Send(SocketAddr),
}

/// A MAVLink 2 signing key: 32 bytes, from a file of 64 hexadecimal digits.
#[derive(Clone)]
pub struct SigningKey {
    secret: [u8; 32],
    /// The link id our signatures carry.
    pub link_id: u8,
}

impl std::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SigningKey").field("link_id", &self.link_id).finish_non_exhaustive()
    }
}

impl SigningKey {
    /// Reads a key file: 64 hexadecimal digits (the 32-byte secret PX4 keeps after SETUP_SIGNING;
    /// MAVProxy's `signing setup PASSPHRASE` uses SHA-256 of the passphrase), surrounding
    /// whitespace allowed. A file others may read is refused: the key is the link's only secret.
    pub fn read(path: &Path, link_id: u8) -> Result<Self> {
        use std::os::unix::fs::PermissionsExt as _;
        let meta =
            std::fs::metadata(path).with_context(|| format!("read the signing key {}", path.display()))?;
        if meta.len() > 1024 {
            bail!(
                "the signing key {} is {} bytes: a key file holds 64 hexadecimal digits",
                path.display(),
                meta.len()
            );
        }
        if meta.permissions().mode() & 0o077 != 0 {
            bail!(
                "the signing key {} may be read by others (mode {:o}): chmod 600 it",
                path.display(),
                meta.permissions().mode() & 0o777
            );
        }
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("read the signing key {}", path.display()))?;
        Self::parse(text.trim(), link_id).with_context(|| format!("the signing key {}", path.display()))
    }

    /// A key from its 64 hexadecimal digits.
    pub fn parse(hex: &str, link_id: u8) -> Result<Self> {
        if hex.len() != 64 || !hex.bytes().all(|b| b.is_ascii_hexdigit()) {
            bail!("expected 64 hexadecimal digits (32 bytes), got {} characters", hex.chars().count());
        }
        let mut secret = [0u8; 32];
        for (i, byte) in secret.iter_mut().enumerate() {
            *byte = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).expect("checked hexadecimal digits");
        }
        Ok(Self { secret, link_id })
    }

    /// The crate's signing state: sign what goes out, accept only what is signed with this key.
    pub fn config(&self) -> SigningConfig {
        SigningConfig::new(self.secret, self.link_id, true, false)
    }
}

/// A connection to one vehicle.
pub struct Link {
    socket: Arc<UdpSocket>,
    /// Where the vehicle is, once known: datagrams go only there.
    peer: Arc<Mutex<Option<SocketAddr>>>,
    system_id: u8,
    component_id: u8,
    sequence: Arc<AtomicU8>,
    signing: Option<Arc<SigningData>>,
    /// The vehicle's system and component id (from its heartbeat).
    pub target: (u8, u8),
    /// The address, for messages.
    pub address: String,
    inbox: Receiver<MavMessage>,
    telemetry: Arc<Mutex<Telemetry>>,
    /// When a message last went out to the vehicle [ns, CLOCK_MONOTONIC] (0: never).
    last_sent_ns: Arc<AtomicU64>,
    /// The last long gap between two messages sent: its length and when it ended [ns].
    last_long_gap: Arc<Mutex<(u64, u64)>>,
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

/// How long one receive may block: the receiving thread sees the stop flag this often.
const READ_TIMEOUT: Duration = Duration::from_millis(20);

/// Milliseconds of CLOCK_MONOTONIC, the `time_boot_ms` of what the bridge sends.
pub fn monotonic_ms() -> u32 {
    (now_ns() / 1_000_000) as u32
}

fn resolve(host: &str) -> Result<SocketAddr> {
    host.to_socket_addrs()
        .with_context(|| format!("resolve {host}"))?
        .next()
        .with_context(|| format!("{host} resolves to no address"))
}

/// Everything the receiving thread shares with the link.
struct Receiving {
    socket: Arc<UdpSocket>,
    peer: Arc<Mutex<Option<SocketAddr>>>,
    /// The configured vehicle address, if any: only it may become the peer.
    fixed: Option<SocketAddr>,
    signing: Option<Arc<SigningData>>,
    telemetry: Arc<Mutex<Telemetry>>,
    inbox: SyncSender<MavMessage>,
    stop: Arc<AtomicBool>,
}

impl Receiving {
    fn run(self) {
        // One datagram holds at most a few frames; 64 KiB is any UDP datagram.
        let mut buffer = vec![0u8; 65_536];
        while !self.stop.load(Ordering::Relaxed) {
            match self.socket.recv_from(&mut buffer) {
                Ok((n, from)) => self.datagram(&buffer[..n], from),
                // Nothing within the read timeout, or a signal (SIGSTOP and SIGCONT) interrupted
                // the wait.
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock
                            | std::io::ErrorKind::TimedOut
                            | std::io::ErrorKind::Interrupted
                    ) => {}
                // A previous send found no listener (ICMP port unreachable): not fatal for UDP.
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => {}
                Err(e) => {
                    self.telemetry.lock().expect("telemetry lock").failure = Some(format!("receive: {e}"));
                    return;
                }
            }
        }
    }

    /// Every frame of one datagram from `from`.
    fn datagram(&self, bytes: &[u8], from: SocketAddr) {
        // Checked once per datagram: a signature's timestamp may be used only once.
        let signed = self.signed(bytes);
        let mut reader = MavlinkReader::new(bytes);
        // A frame is at least 12 bytes: a 64 KiB datagram holds fewer than 8192.
        for _ in 0..8192 {
            let read = reader.read_message_signed::<MavMessage>(MavlinkVersion::V2, None);
            let (header, msg) = match read {
                Ok(m) => m,
                // The datagram is used up.
                Err(MessageReadError::Io(_)) => return,
                // A message the common dialect cannot decode (a vendor enum value): skip.
                Err(_) => continue,
            };
            let sender =
                Sender { address: from, system: header.system_id as u8, component: header.component_id };
            self.message(sender, msg, signed);
        }
    }

    fn message(&self, sender: Sender, msg: MavMessage, signed: bool) {
        let now = now_ns();
        let mut t = self.telemetry.lock().expect("telemetry lock");
        let peer = *self.peer.lock().expect("peer lock");
        // Before the vehicle is known, only an autopilot's heartbeat from an acceptable address
        // counts: it names the vehicle.
        let Some(vehicle) = t.vehicle else {
            let acceptable =
                self.fixed.is_none_or(|a| a == sender.address) && peer.is_none_or(|p| p == sender.address);
            if let MavMessage::HEARTBEAT(h) = &msg
                && h.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID
                && acceptable
                && signed
            {
                t.vehicle = Some(sender);
                t.heartbeat = Some((h.clone(), now));
                t.heartbeats += 1;
                *self.peer.lock().expect("peer lock") = Some(sender.address);
            }
            return;
        };
        if sender.address != vehicle.address || sender.system != vehicle.system {
            t.strangers.count(sender);
            return;
        }
        if !signed {
            t.strangers.unsigned += 1;
            return;
        }
        if sender.component != vehicle.component {
            // Another component of the vehicle (a camera, a gimbal): not the autopilot's word.
            return;
        }
        match msg {
            MavMessage::HEARTBEAT(h) => {
                t.heartbeat = Some((h, now));
                t.heartbeats += 1;
            }
            MavMessage::ATTITUDE(a) => {
                t.attitude = Some((a, now));
                t.counts[0] += 1;
            }
            MavMessage::LOCAL_POSITION_NED(p) => {
                t.position = Some((p, now));
                t.counts[1] += 1;
            }
            other => {
                if let Err(TrySendError::Full(_)) = self.inbox.try_send(other) {
                    t.inbox_dropped += 1;
                }
            }
        }
    }

    /// Without a key everything passes; with one, only a datagram whose every frame carries a
    /// valid signature (a datagram is checked as a whole: PX4 sends one frame per datagram).
    fn signed(&self, datagram: &[u8]) -> bool {
        let Some(signing) = &self.signing else { return true };
        let mut reader = MavlinkReader::new(datagram);
        let mut any = false;
        for _ in 0..8192 {
            match reader.read_raw_message_signed::<MavMessage>(MavlinkVersion::V2, Some(signing)) {
                Ok(_) => any = true,
                Err(MessageReadError::Io(_)) => return any,
                Err(_) => return false,
            }
        }
        any
    }
}

impl Link {
    /// Opens `address` (`udpin:HOST:PORT` listens, as for PX4 SITL's 14540; `udpout:HOST:PORT`
    /// sends first) and starts receiving and the heartbeat. `system_id`/`component_id` are ours;
    /// `vehicle_address` fixes the vehicle's address in `udpin` mode; `signing` signs and checks.
    pub fn open(
        address: &str,
        system_id: u8,
        component_id: u8,
        vehicle_address: Option<&str>,
        signing: Option<&SigningKey>,
    ) -> Result<Self> {
        let (mode, bind) = match address.split_once(':') {
            Some(("udpin", host)) => {
                let fixed = vehicle_address.map(resolve).transpose()?;
                (Mode::Listen { fixed }, resolve(host)?)
            }
            Some(("udpout", host)) => {
                if vehicle_address.is_some() {
                    bail!("--vehicle-address is for udpin: udpout already names the vehicle's address");
                }
                let to = resolve(host)?;
                let any: SocketAddr =
                    if to.is_ipv4() { "0.0.0.0:0" } else { "[::]:0" }.parse().expect("an address");
                (Mode::Send(to), any)
            }
            _ => bail!("MAVLink address {address:?} must be udpin:HOST:PORT or udpout:HOST:PORT"),
        };
        let socket = UdpSocket::bind(bind).with_context(|| format!("open MAVLink {address}"))?;
        socket.set_read_timeout(Some(READ_TIMEOUT))?;
        let socket = Arc::new(socket);
        let (peer, fixed) = match mode {
            Mode::Send(to) => (Some(to), Some(to)),
            Mode::Listen { fixed } => (None, fixed),
        };
        let peer = Arc::new(Mutex::new(peer));
        let signing = signing.map(|k| Arc::new(SigningData::from_config(k.config())));
        let (tx, inbox) = sync_channel(INBOX_DEPTH);
        let telemetry = Arc::new(Mutex::new(Telemetry::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let receiving = Receiving {
            socket: socket.clone(),
            peer: peer.clone(),
            fixed,
            signing: signing.clone(),
            telemetry: telemetry.clone(),
            inbox: tx,
            stop: stop.clone(),
        };
        let receiver =
            std::thread::Builder::new().name("mavlink-rx".into()).spawn(move || receiving.run())?;
        let mut link = Self {
            socket,
            peer,
            system_id,
            component_id,
            sequence: Arc::new(AtomicU8::new(0)),
            signing,
            target: (0, 0),
            address: address.to_string(),
            inbox,
            telemetry,
            last_sent_ns: Arc::new(AtomicU64::new(0)),
            last_long_gap: Arc::new(Mutex::new((0, 0))),
            stop,
            threads: vec![receiver],
        };
        let heartbeat = {
            let sender = link.sender();
            let stop = link.stop.clone();
            std::thread::Builder::new().name("mavlink-heartbeat".into()).spawn(move || {
                // MAVROS and MAVSDK send 1 Hz; a ground station watches for it.
                let beat = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                    custom_mode: 0,
                    mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
                    autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
                    base_mode: MavModeFlag::empty(),
                    system_status: MavState::MAV_STATE_ACTIVE,
                    mavlink_version: 3,
                });
                let mut next = Instant::now();
                while !stop.load(Ordering::Relaxed) {
                    if Instant::now() >= next {
                        // Before the vehicle is known (udpin) there is nowhere to send it.
                        let _ = sender.send(&beat);
                        next += Duration::from_secs(1);
                    }
                    std::thread::sleep(Duration::from_millis(50));
                }
            })?
        };
        link.threads.push(heartbeat);
        Ok(link)
    }

    /// What sends for this link (shared with the heartbeat thread).
    fn sender(&self) -> Outgoing {
        Outgoing {
            socket: self.socket.clone(),
            peer: self.peer.clone(),
            header: (self.system_id, self.component_id),
            sequence: self.sequence.clone(),
            signing: self.signing.clone(),
            last_sent_ns: self.last_sent_ns.clone(),
            last_long_gap: self.last_long_gap.clone(),
        }
    }

    /// Waits for a vehicle's heartbeat and addresses it from then on. `Ok(None)` when a stop was
    /// requested first.
    pub fn wait_for_vehicle(&mut self, timeout: Duration) -> Result<Option<HEARTBEAT_DATA>> {
        let deadline = Instant::now() + timeout;
        loop {
            let t = self.telemetry();
            if let Some(failure) = t.failure {
                bail!("MAVLink {}: {failure}", self.address);
            }
            if let (Some(vehicle), Some((heartbeat, _))) = (t.vehicle, t.heartbeat) {
                self.target = (vehicle.system, vehicle.component);
                return Ok(Some(heartbeat));
            }
            if rlilc_contract::signals::stop_requested() {
                return Ok(None);
            }
            if Instant::now() > deadline {
                bail!(
                    "no heartbeat from a vehicle on {} within {:.0} s (is PX4 running and sending to this port? \
                     PX4 SITL sends to udp port 14540+i{})",
                    self.address,
                    timeout.as_secs_f64(),
                    if self.signing.is_some() {
                        "; with --signing-key, only a vehicle signing with that key counts"
                    } else {
                        ""
                    }
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The vehicle's address, once known.
    pub fn peer(&self) -> Option<SocketAddr> {
        *self.peer.lock().expect("peer lock")
    }

    /// True when messages are signed and checked.
    pub fn signed(&self) -> bool {
        self.signing.is_some()
    }

    /// A copy of the newest telemetry.
    pub fn telemetry(&self) -> Telemetry {
        self.telemetry.lock().expect("telemetry lock").clone()
    }

    /// The longest the bridge sent nothing to the vehicle within the last `within`, up to now
    /// (None before anything was sent): a stalled bridge is its own vehicle's offboard loss.
    pub fn recent_silence(&self, within: Duration) -> Option<Duration> {
        let last = self.last_sent_ns.load(Ordering::Relaxed);
        if last == 0 {
            return None;
        }
        let now = now_ns();
        let (gap, ended) = *self.last_long_gap.lock().expect("gap lock");
        let recent = if now.saturating_sub(ended) <= within.as_nanos() as u64 { gap } else { 0 };
        Some(Duration::from_nanos(recent.max(now.saturating_sub(last))))
    }

    /// Sends a message to the vehicle.
    pub fn send(&self, msg: &MavMessage) -> Result<()> {
        self.sender().send(msg).with_context(|| format!("send to {}", self.address))
    }

    /// Sends a COMMAND_LONG and waits for its COMMAND_ACK (up to three tries of `timeout`),
    /// calling `meanwhile` every 20 ms (to keep a set-point stream alive); returns the result.
    pub fn command(
        &self,
        command: MavCmd,
        params: [f32; 7],
        timeout: Duration,
        meanwhile: &mut dyn FnMut(&Self) -> Result<()>,
    ) -> Result<MavResult> {
        for confirmation in 0..3u8 {
            self.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: params[0],
                param2: params[1],
                param3: params[2],
                param4: params[3],
                param5: params[4],
                param6: params[5],
                param7: params[6],
                command,
                target_system: self.target.0,
                target_component: self.target.1,
                confirmation,
            }))?;
            let deadline = Instant::now() + timeout;
            while Instant::now() < deadline {
                match self.inbox.recv_timeout(Duration::from_millis(20)) {
                    Ok(MavMessage::COMMAND_ACK(ack)) if ack.command == command => return Ok(ack.result),
                    Ok(_) | Err(RecvTimeoutError::Timeout) => {}
                    Err(RecvTimeoutError::Disconnected) => {
                        bail!("MAVLink {}: the receiver stopped", self.address)
                    }
                }
                meanwhile(self)?;
            }
        }
        bail!(
            "no COMMAND_ACK for {command:?} from system {} on {} after three tries",
            self.target.0,
            self.address
        )
    }

    /// Reads a float parameter (PARAM_REQUEST_READ, answered with PARAM_VALUE).
    pub fn param(&self, name: &str, timeout: Duration) -> Result<f32> {
        for _ in 0..3 {
            self.send(&MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                param_index: -1,
                target_system: self.target.0,
                target_component: self.target.1,
                param_id: name.into(),
            }))?;
            let deadline = Instant::now() + timeout;
            while Instant::now() < deadline {
                if let Ok(MavMessage::PARAM_VALUE(v)) = self.inbox.recv_timeout(Duration::from_millis(20))
                    && v.param_id.to_str().unwrap_or("") == name
                {
                    return Ok(v.param_value);
                }
            }
        }
        bail!("the vehicle did not answer a read of parameter {name} after three tries")
    }
}

/// The sending half: to the peer only, numbered, signed when there is a key.
struct Outgoing {
    socket: Arc<UdpSocket>,
    peer: Arc<Mutex<Option<SocketAddr>>>,
    header: (u8, u8),
    sequence: Arc<AtomicU8>,
    signing: Option<Arc<SigningData>>,
    last_sent_ns: Arc<AtomicU64>,
    last_long_gap: Arc<Mutex<(u64, u64)>>,
}

impl Outgoing {
    fn send(&self, msg: &MavMessage) -> Result<()> {
        let Some(peer) = *self.peer.lock().expect("peer lock") else {
            bail!("no vehicle to send to yet (no heartbeat came)");
        };
        let header = MavHeader {
            system_id: u32::from(self.header.0),
            component_id: self.header.1,
            sequence: self.sequence.fetch_add(1, Ordering::Relaxed),
        };
        // The largest MAVLink 2 frame is 280 bytes.
        let mut frame = Vec::with_capacity(280);
        mavlink::write_v2_msg_signed(&mut frame, header, msg, self.signing.as_deref())
            .map_err(|e| anyhow::anyhow!("encode {}: {e}", msg.message_name()))?;
        self.socket
            .send_to(&frame, peer)
            .with_context(|| format!("send {} to {peer}", msg.message_name()))?;
        let now = now_ns();
        let before = self.last_sent_ns.swap(now, Ordering::Relaxed);
        // Only gaps longer than a few periods are worth keeping (the stream runs at 100 Hz).
        if before != 0 && now.saturating_sub(before) > 50_000_000 {
            *self.last_long_gap.lock().expect("gap lock") = (now - before, now);
        }
        Ok(())
    }
}

impl std::fmt::Debug for Link {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Link")
            .field("address", &self.address)
            .field("target", &self.target)
            .finish_non_exhaustive()
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sender(port: u16, system: u8) -> Sender {
        Sender { address: SocketAddr::from(([127, 0, 0, 1], port)), system, component: 1 }
    }

    #[test]
    fn strangers_are_counted_by_sender_and_bounded() {
        let mut s = Strangers::default();
        for _ in 0..3 {
            s.count(sender(9000, 7));
        }
        s.count(sender(9001, 1));
        assert_eq!(s.by_sender[&sender(9000, 7)], 3);
        for port in 0..100 {
            s.count(sender(10_000 + port, 1));
        }
        assert_eq!(s.by_sender.len(), TRACKED_STRANGERS);
        assert_eq!(s.total(), 104);
        assert!(
            s.describe().starts_with("3 from 127.0.0.1:9000 (system 7, component 1)"),
            "{}",
            s.describe()
        );
        assert!(s.describe().contains("from further senders"), "{}", s.describe());
    }

    #[test]
    fn signing_keys_are_64_hex_digits() {
        assert!(SigningKey::parse(&"ab".repeat(32), 0).is_ok());
        for bad in ["", "ab", &"zz".repeat(32), &"ab".repeat(33)] {
            assert!(SigningKey::parse(bad, 0).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn a_key_file_others_may_read_is_refused() {
        use std::os::unix::fs::PermissionsExt as _;
        let dir = std::env::temp_dir().join(format!("rlilc-key-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("key");
        std::fs::write(&path, format!("{}\n", "0f".repeat(32))).unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        let refused = SigningKey::read(&path, 0).unwrap_err().to_string();
        assert!(refused.contains("chmod 600"), "{refused}");
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
        assert!(SigningKey::read(&path, 0).is_ok());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
