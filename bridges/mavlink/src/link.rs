//! One MAVLink connection to a vehicle: a receiving thread that keeps the newest telemetry, a
//! heartbeat at 1 Hz, and the request-answer exchanges (commands, parameters) with retries.
//!
//! The `mavlink` crate's `recv` holds the connection's reader while it blocks, so exactly one
//! thread receives (with a short read timeout, so it sees the stop flag); sending is safe from
//! any thread.

use anyhow::{Context, Result, bail};
use mavlink::dialects::common::*;
use mavlink::error::MessageReadError;
use mavlink::{Connectable, MavConnection, MavHeader, MavlinkVersion, UdpConfig, UdpMode};
use rlilc_contract::clock::now_ns;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The newest of each telemetry message, with the (CLOCK_MONOTONIC) time it arrived [ns].
#[derive(Debug, Clone, Default)]
pub struct Telemetry {
    /// The vehicle's newest heartbeat.
    pub heartbeat: Option<(HEARTBEAT_DATA, u64)>,
    /// System and component id of the vehicle (the sender of its first heartbeat).
    pub vehicle: Option<(u8, u8)>,
    /// Newest ATTITUDE.
    pub attitude: Option<(ATTITUDE_DATA, u64)>,
    /// Newest LOCAL_POSITION_NED.
    pub position: Option<(LOCAL_POSITION_NED_DATA, u64)>,
    /// ATTITUDE and LOCAL_POSITION_NED received so far (the achieved stream rates).
    pub counts: [u64; 2],
    /// Why receiving stopped, if it did.
    pub failure: Option<String>,
}

/// A connection to one vehicle.
pub struct Link {
    conn: Arc<mavlink::Connection<MavMessage>>,
    header: MavHeader,
    /// The vehicle's system and component id (from its heartbeat).
    pub target: (u8, u8),
    /// The address, for messages.
    pub address: String,
    inbox: Receiver<MavMessage>,
    telemetry: Arc<Mutex<Telemetry>>,
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

/// How long one receive may block: the receiving thread sees the stop flag this often.
const READ_TIMEOUT: Duration = Duration::from_millis(20);

/// Milliseconds of CLOCK_MONOTONIC, the `time_boot_ms` of what the bridge sends.
pub fn monotonic_ms() -> u32 {
    (now_ns() / 1_000_000) as u32
}

impl Link {
    /// Opens `address` (`udpin:HOST:PORT` listens, as for PX4 SITL's 14540; `udpout:HOST:PORT`
    /// sends first) and starts receiving and the heartbeat. `system_id`/`component_id` are ours.
    pub fn open(address: &str, system_id: u8, component_id: u8) -> Result<Self> {
        let (mode, host) = match address.split_once(':') {
            Some(("udpin", host)) => (UdpMode::Udpin, host),
            Some(("udpout", host)) => (UdpMode::Udpout, host),
            _ => bail!("MAVLink address {address:?} must be udpin:HOST:PORT or udpout:HOST:PORT"),
        };
        let mut conn = UdpConfig::new(host.to_string(), mode)
            .read_timeout(READ_TIMEOUT)
            .connect::<MavMessage>()
            .with_context(|| format!("open MAVLink {address}"))?;
        conn.set_protocol_version(MavlinkVersion::V2);
        let conn = Arc::new(conn);
        let header = MavHeader { system_id: u32::from(system_id), component_id, sequence: 0 };
        let (tx, inbox) = channel();
        let telemetry = Arc::new(Mutex::new(Telemetry::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let receiver = {
            let (conn, telemetry, stop) = (conn.clone(), telemetry.clone(), stop.clone());
            std::thread::Builder::new().name("mavlink-rx".into()).spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    match conn.recv() {
                        Ok((header, msg)) => {
                            let now = now_ns();
                            let mut t = telemetry.lock().expect("telemetry lock");
                            let sender = (header.system_id as u8, header.component_id);
                            match msg {
                                // An autopilot's heartbeat (not a ground station's): the first
                                // names the vehicle; later ones from it keep the link alive.
                                MavMessage::HEARTBEAT(h)
                                    if h.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID
                                        && t.vehicle.is_none_or(|v| v == sender) =>
                                {
                                    t.vehicle = Some(sender);
                                    t.heartbeat = Some((h, now));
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
                                    drop(t);
                                    let _ = tx.send(other);
                                }
                            }
                        }
                        // Nothing within the read timeout.
                        Err(MessageReadError::Io(e)) if e.kind() == std::io::ErrorKind::WouldBlock => {}
                        // A message the common dialect cannot decode (a vendor enum value): skip.
                        Err(MessageReadError::Parse(_)) => {}
                        Err(e) => {
                            telemetry.lock().expect("telemetry lock").failure = Some(format!("receive: {e}"));
                            return;
                        }
                    }
                }
            })?
        };
        let heartbeat = {
            let (conn, stop) = (conn.clone(), stop.clone());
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
                        let _ = conn.send(&header, &beat);
                        next += Duration::from_secs(1);
                    }
                    std::thread::sleep(Duration::from_millis(50));
                }
            })?
        };
        Ok(Self {
            conn,
            header,
            target: (0, 0),
            address: address.to_string(),
            inbox,
            telemetry,
            stop,
            threads: vec![receiver, heartbeat],
        })
    }

    /// Waits for a vehicle's heartbeat and addresses it from then on.
    pub fn wait_for_vehicle(&mut self, timeout: Duration) -> Result<HEARTBEAT_DATA> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(failure) = self.telemetry().failure {
                bail!("MAVLink {}: {failure}", self.address);
            }
            if let Some(vehicle) = self.telemetry().vehicle {
                self.target = vehicle;
                break;
            }
            if Instant::now() > deadline || rlilc_contract::signals::stop_requested() {
                bail!(
                    "no heartbeat from a vehicle on {} within {:.0} s (is PX4 running and sending to this port? \
                     PX4 SITL sends to udp port 14540+i)",
                    self.address,
                    timeout.as_secs_f64()
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        Ok(self.telemetry().heartbeat.expect("a vehicle's heartbeat came").0)
    }

    /// A copy of the newest telemetry.
    pub fn telemetry(&self) -> Telemetry {
        self.telemetry.lock().expect("telemetry lock").clone()
    }

    /// Sends a message to the vehicle.
    pub fn send(&self, msg: &MavMessage) -> Result<()> {
        self.conn.send(&self.header, msg).map(|_| ()).with_context(|| format!("send to {}", self.address))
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
