//! `rlilc bridge mavlink`: the plant that flies a MAVLink vehicle (PX4 in offboard mode) for the
//! controller, which cannot tell it from the simulator: the plant process
//! (`rlilc_plant::process`) keeps the contract, this module is its [`MavVehicle`].
//!
//! - **Connection**: MAVLink 2 over UDP, our own system and component id, HEARTBEAT at 1 Hz; it
//!   waits for the vehicle's heartbeat and addresses that system explicitly from then on.
//! - **Streams**: ATTITUDE and LOCAL_POSITION_NED at 100 Hz (MAV_CMD_SET_MESSAGE_INTERVAL, each
//!   acknowledged); the rate actually achieved is measured and reported.
//! - **State**: built at each of the plant's ticks from the newest ATTITUDE and the newest
//!   LOCAL_POSITION_NED (each as received, their ages logged; no interpolation), positions moved
//!   into the trajectory's frame (`--offset`), `GROUND_TRUTH` clear: `true_*` carries the
//!   vehicle's estimate, the same as `measured_*`.
//! - **Command**: SET_ATTITUDE_TARGET from the controller's roll and pitch set-points (feedback
//!   plus feedforward, within the tilt limit), yaw held, and U1 as normalised thrust
//!   ([`ThrustMap`]: the vehicle's `MPC_THR_HOVER` carries m g). PX4 takes no torque or motor
//!   commands over MAVLink, so U2..U4 are not sent: the vehicle's own attitude loop flies the
//!   set-points.
//! - **Handshake**: position set-points streamed first (PX4 needs a running stream), then
//!   offboard mode (MAV_CMD_DO_SET_MODE) and arming (MAV_CMD_COMPONENT_ARM_DISARM), both
//!   confirmed in the heartbeat, then a climb to the trajectory's start; a reset flies back there
//!   and settles before it is answered.
//! - **Faults**: the plant's failsafe is a position hold with position set-points, so the stream
//!   never stops and PX4 never leaves offboard through COM_OF_LOSS_T; a vehicle silent for
//!   `--link-timeout` ends the plant with an error naming it; refused commands name the
//!   COMMAND_ACK's result; the end of the run holds position, and stopping switches the vehicle
//!   to Hold (AUTO.LOITER, which needs no radio). It never disarms.
//! - **Watch**: from arming to the end, every heartbeat (asked for at 4 Hz) and every state is
//!   checked ([`crate::watch`]): a vehicle that leaves offboard, disarms, runs its own failsafe
//!   or tumbles is named at once with the cause, flagged `VEHICLE_FAULT` in the next state, and
//!   the plant ends with it; the bridge then leaves the vehicle in the mode it chose. Messages
//!   from anyone but the vehicle are dropped, counted by sender, named when a sender first
//!   appears and flagged `UNTRUSTED_TRAFFIC` ([`crate::link`]).
//!
//! Realtime only: a vehicle cannot wait for commands.

use crate::convert::{Frame, ThrustMap, quaternion_from_euler};
use crate::link::{Link, SigningKey, monotonic_ms};
use crate::watch::{self, Fault, MAIN_MODE_AUTO, MAIN_MODE_OFFBOARD, SUB_MODE_AUTO_LOITER, Status};
use anyhow::{Context, Result, bail};
use hdrhistogram::Histogram;
use mavlink::MessageData;
use mavlink::dialects::common::*;
use rlilc_contract::cli::{EXIT_FAILURE, EXIT_USAGE, ProcessArgs};
use rlilc_contract::config::{Clock, Scenario};
use rlilc_contract::log_line;
use rlilc_contract::random::NoiseKey;
use rlilc_contract::wire::{Command, State, state_flags};
use rlilc_contract::{signals, trajectory};
use rlilc_plant::model::{self, Params};
use rlilc_plant::vehicle::{Control, Vehicle};
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// The plant process for a PX4 vehicle over MAVLink (`rlilc bridge mavlink`): docs/HIL.md.
#[derive(Debug, Clone, clap::Parser)]
#[command(name = "rlilc-bridge-mavlink", version, about, long_about = None)]
pub struct BridgeArgs {
    /// The plant's arguments: the scenario it flies, the domain, the vehicle id.
    #[command(flatten)]
    pub common: ProcessArgs,

    /// The vehicle's MAVLink address: `udpin:0.0.0.0:14540` listens where PX4 SITL sends its
    /// offboard link (14540+i for instance i); `udpout:HOST:PORT` sends first.
    #[arg(long, default_value = "udpin:0.0.0.0:14540", value_name = "ADDR")]
    pub connect: String,

    /// Our MAVLink system id (MAVSDK's companion default).
    #[arg(long, default_value_t = 245, value_name = "ID")]
    pub system_id: u8,

    /// Our MAVLink component id (MAV_COMP_ID_ONBOARD_COMPUTER).
    #[arg(long, default_value_t = 191, value_name = "ID")]
    pub component_id: u8,

    /// With `udpin`: the vehicle's address (HOST:PORT). Only datagrams from it count; without
    /// it, the source of the first autopilot heartbeat is the vehicle from then on.
    #[arg(long, value_name = "HOST:PORT")]
    pub vehicle_address: Option<String>,

    /// MAVLink 2 message signing: a file holding the 32-byte secret key as 64 hexadecimal
    /// digits, readable only by its owner (docs/HIL.md). Everything sent is signed; only messages
    /// signed with it are taken.
    #[arg(long, value_name = "FILE")]
    pub signing_key: Option<std::path::PathBuf>,

    /// The link id our signatures carry (with --signing-key).
    #[arg(long, default_value_t = 0, value_name = "ID", requires = "signing_key")]
    pub signing_link_id: u8,

    /// Seconds to wait for the vehicle's first heartbeat.
    #[arg(long, default_value_t = 10.0, value_name = "S")]
    pub heartbeat_timeout: f64,

    /// Seconds without ATTITUDE or LOCAL_POSITION_NED after which the vehicle counts as lost, as
    /// it does after 3.5 s without a heartbeat (the plant then stops with an error naming it,
    /// and the launcher stops the run).
    #[arg(long, default_value_t = 1.0, value_name = "S")]
    pub link_timeout: f64,

    /// Normalised thrust that carries the vehicle's weight, instead of reading MPC_THR_HOVER.
    #[arg(long, value_name = "F")]
    pub hover_throttle: Option<f64>,

    /// The trajectory's frame in the vehicle's local NED frame: local = trajectory - OFFSET
    /// [m, m, m]; e.g. `0,0,-110` flies the landing from 120 m as from 10 m above home.
    #[arg(long, value_name = "X,Y,Z", value_parser = crate::convert::parse_point_m, default_value = "0,0,0")]
    pub offset: [f64; 3],

    /// A reset is done when the vehicle is this close to the start and this slow [m, m/s].
    #[arg(long, default_value_t = 0.1, value_name = "M")]
    pub settle_tolerance: f64,

    /// ... and stays so for this long [s].
    #[arg(long, default_value_t = 1.0, value_name = "S")]
    pub settle_time: f64,

    /// Longest a climb or a reset may take before the bridge gives up [s].
    #[arg(long, default_value_t = 120.0, value_name = "S")]
    pub fly_back_timeout: f64,
}

/// Entry point: exit 0 stopped by a signal (also while waiting for the vehicle, or climbing); 1
/// the vehicle or its link failed; 2 bad arguments.
pub fn main(args: BridgeArgs) -> ExitCode {
    let (scenario, endpoint) = match args.common.start_process("plant", &[]) {
        Ok(v) => v,
        Err(code) => return code,
    };
    rlilc_contract::clock::tighten_timer_slack();
    if let Err(e) = validate(&args, &scenario) {
        log_line!("[plant] error: {e}");
        return ExitCode::from(EXIT_USAGE);
    }
    let signing =
        match args.signing_key.as_deref().map(|p| SigningKey::read(p, args.signing_link_id)).transpose() {
            Ok(key) => key,
            Err(e) => {
                log_line!("[plant] error: {e:#}");
                return ExitCode::from(EXIT_USAGE);
            }
        };
    let run = || -> Result<()> {
        let Some(mut vehicle) = MavVehicle::connect(&scenario, &args, signing.as_ref())? else {
            return Ok(());
        };
        let flown = vehicle
            .take_off()
            .and_then(|()| rlilc_plant::process::run_vehicle(&scenario, &endpoint, &mut vehicle, None));
        vehicle.shut_down();
        flown
    };
    let outcome = run();
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        // A stop asked for while the bridge waited or climbed is a stop, not a failure.
        Err(e) if signals::stop_requested() && e.downcast_ref::<Stopped>().is_some() => {
            log_line!("[plant] stopping on {} ({e})", signals::describe());
            ExitCode::SUCCESS
        }
        Err(e) => {
            log_line!("[plant] error: {e:#}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}

/// A stop was asked for before the flight began (the climb to the start).
#[derive(Debug, thiserror::Error)]
#[error("stopped before the flight began")]
struct Stopped;

fn validate(args: &BridgeArgs, scenario: &Scenario) -> Result<(), String> {
    if scenario.timing.clock != Clock::Realtime {
        return Err("a MAVLink vehicle cannot run lockstep (it flies on its own clock and cannot wait for \
                    commands): use --clock realtime"
            .into());
    }
    let bounded = |name: &str, v: f64, lo: f64, hi: f64| {
        if v.is_finite() && v > lo && v <= hi {
            Ok(())
        } else {
            Err(format!("--{name} must lie in ({lo}, {hi}], got {v}"))
        }
    };
    bounded("heartbeat-timeout", args.heartbeat_timeout, 0.0, 600.0)?;
    bounded("link-timeout", args.link_timeout, 0.0, 60.0)?;
    bounded("settle-tolerance", args.settle_tolerance, 0.0, 100.0)?;
    bounded("settle-time", args.settle_time, 0.0, 60.0)?;
    bounded("fly-back-timeout", args.fly_back_timeout, 0.0, 3600.0)?;
    if let Some(h) = args.hover_throttle {
        bounded("hover-throttle", h, 0.0, 1.0)?;
    }
    Ok(())
}

/// A vehicle whose 1 Hz heartbeat stops for this long is lost (three missed, and some slack).
const HEARTBEAT_LOSS: Duration = Duration::from_millis(3500);

/// The stream rate asked for: one message every period of 100 Hz [us].
const STREAM_INTERVAL_US: f32 = 10_000.0;

/// The heartbeat rate asked for, so a change of mode is seen within a quarter second, not a
/// second [us]. A vehicle that refuses keeps its 1 Hz.
const HEARTBEAT_INTERVAL_US: f32 = 250_000.0;

/// What the vehicle last said about itself, in its local NED frame.
#[derive(Debug, Clone, Copy)]
struct Estimate {
    position_m: [f64; 3],
    velocity_m_s: [f64; 3],
    /// Roll, pitch, yaw.
    attitude_rad: [f64; 3],
    rate_rad_s: [f64; 3],
}

/// The MAVLink vehicle, as the plant process flies it.
#[derive(Debug)]
pub struct MavVehicle {
    link: Link,
    params: Params,
    thrust: ThrustMap,
    frame: Frame,
    dt_s: f64,
    max_tilt_rad: f64,
    /// p_d(0) in the vehicle's local frame.
    start_local_m: [f64; 3],
    link_timeout: Duration,
    settle_tolerance: f64,
    settle_time: Duration,
    fly_back_timeout: Duration,
    iteration: u32,
    sample: u32,
    /// Where a position hold holds (the failsafe, idle).
    hold_local_m: [f64; 3],
    yaw_hold_rad: f64,
    in_failsafe: bool,
    /// The reset flown back for: since when the vehicle is settled, and since when it flies back.
    settled_since: Option<Instant>,
    resetting_since: Option<Instant>,
    /// Thrust last commanded [N] (the state's rotor forces: a quarter each).
    last_thrust_n: f64,
    /// Whether that thrust had to be clipped to 0..1.
    thrust_clipped: bool,
    /// The last command sent on (its seq and message), resent at each tick it is held.
    forwarded: Option<(u64, MavMessage)>,
    send_failures: u64,
    /// Age of the telemetry each state is built from, by the vehicle's stamps [ms].
    telemetry_age_ms: Histogram<u64>,
    last_flags: u32,
    rejection_pending: bool,
    rejected: u64,
    saturated: u64,
    /// Stream counts and time at the start of the flight, for the achieved rate.
    counts_at_start: ([u64; 2], Instant),
    /// Watching the vehicle (from arming on): see [`crate::watch`].
    watching: bool,
    /// What the watch found, and whether a published state has flagged it yet.
    fault: Option<Fault>,
    fault_flagged: bool,
    /// The heartbeats checked so far.
    heartbeats_checked: u64,
    /// The vehicle's COM_OF_LOSS_T, if it answered.
    offboard_loss: Option<Duration>,
    /// Strangers' messages seen, and senders named, so far.
    strangers_seen: u64,
    strangers_named: usize,
    unsigned_named: bool,
    /// The iteration flown so far, for the hover throttle it implies: the sum of the commanded
    /// normalised thrust's vertical part over its commanded periods, their count, and the
    /// vertical velocity at its first one [m/s, NED].
    thrust_sum: f64,
    thrust_periods: u32,
    climb_at_start_m_s: Option<f64>,
}

impl MavVehicle {
    /// Connects: the vehicle's heartbeat, the streams, the thrust calibration. `None` when a stop
    /// was asked for before a vehicle answered. [`Self::take_off`] flies it to the start.
    pub fn connect(
        scenario: &Scenario,
        args: &BridgeArgs,
        signing: Option<&SigningKey>,
    ) -> Result<Option<Self>> {
        let mut link = Link::open(
            &args.connect,
            args.system_id,
            args.component_id,
            args.vehicle_address.as_deref(),
            signing,
        )?;
        log_line!(
            "[plant] mavlink: waiting for a vehicle's heartbeat on {}{} (we are system {}, component {}{})",
            args.connect,
            args.vehicle_address.as_ref().map_or(String::new(), |a| format!(" from {a}")),
            args.system_id,
            args.component_id,
            if signing.is_some() { "; MAVLink 2 signing" } else { "" }
        );
        let Some(heartbeat) = link.wait_for_vehicle(Duration::from_secs_f64(args.heartbeat_timeout))? else {
            log_line!("[plant] mavlink: stopped while waiting for the vehicle's heartbeat");
            return Ok(None);
        };
        log_line!(
            "[plant] mavlink: vehicle system {} component {} at {} ({:?}, {:?}; {}); only it is listened to",
            link.target.0,
            link.target.1,
            link.peer().map_or("?".to_string(), |p| p.to_string()),
            heartbeat.autopilot,
            heartbeat.mavtype,
            Status::of(&heartbeat)
        );
        let ack = Duration::from_secs(1);
        for id in [ATTITUDE_DATA::ID, LOCAL_POSITION_NED_DATA::ID] {
            let params = [id as f32, STREAM_INTERVAL_US, 0.0, 0.0, 0.0, 0.0, 0.0];
            let result = link.command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, params, ack, &mut |_| Ok(()))?;
            if result != MavResult::MAV_RESULT_ACCEPTED {
                bail!("the vehicle refused the 100 Hz stream of message {id}: {result:?}");
            }
        }
        let heartbeat_rate = [0.0, HEARTBEAT_INTERVAL_US, 0.0, 0.0, 0.0, 0.0, 0.0];
        match link.command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, heartbeat_rate, ack, &mut |_| Ok(())) {
            Ok(MavResult::MAV_RESULT_ACCEPTED) => {}
            other => log_line!(
                "[plant] mavlink: the vehicle keeps its own heartbeat rate ({}): a change of mode is seen within one heartbeat",
                other.map_or_else(|e| format!("{e:#}"), |r| format!("{r:?}"))
            ),
        }
        let offboard_loss = match link.param("COM_OF_LOSS_T", ack) {
            Ok(s) if (0.0..=60.0).contains(&s) => Some(Duration::from_secs_f32(s)),
            _ => None,
        };
        let hover_throttle = match args.hover_throttle {
            Some(h) => h,
            None => {
                let h = f64::from(
                    link.param("MPC_THR_HOVER", ack)
                        .context("read the hover throttle (pass --hover-throttle to give it instead)")?,
                );
                if !(h > 0.0 && h < 1.0) {
                    bail!("the vehicle's MPC_THR_HOVER is {h}: not a normalised thrust");
                }
                h
            }
        };
        let params = Params::from_vehicle(&scenario.vehicle);
        let thrust = ThrustMap { hover_throttle, hover_thrust_n: params.mass_kg * params.gravity_m_s2 };
        log_line!(
            "[plant] mavlink: thrust calibration: {hover_throttle:.3} (MPC_THR_HOVER) carries m g = {:.3} N",
            thrust.hover_thrust_n
        );
        let frame = Frame { offset_m: args.offset };
        let start_world = trajectory::evaluate(&scenario.trajectory, 0.0).position_m;
        let mut vehicle = Self {
            link,
            params,
            thrust,
            frame,
            dt_s: scenario.timing.dt_s,
            max_tilt_rad: scenario.pid.max_tilt_rad,
            start_local_m: frame.to_local(start_world),
            link_timeout: Duration::from_secs_f64(args.link_timeout),
            settle_tolerance: args.settle_tolerance,
            settle_time: Duration::from_secs_f64(args.settle_time),
            fly_back_timeout: Duration::from_secs_f64(args.fly_back_timeout),
            iteration: 0,
            sample: 0,
            hold_local_m: [0.0; 3],
            yaw_hold_rad: 0.0,
            in_failsafe: false,
            settled_since: None,
            resetting_since: None,
            last_thrust_n: params.mass_kg * params.gravity_m_s2,
            thrust_clipped: false,
            forwarded: None,
            send_failures: 0,
            telemetry_age_ms: Histogram::new_with_bounds(1, 60_000, 3).expect("valid bounds"),
            last_flags: 0,
            rejection_pending: false,
            rejected: 0,
            saturated: 0,
            counts_at_start: ([0; 2], Instant::now()),
            watching: false,
            fault: None,
            fault_flagged: false,
            heartbeats_checked: 0,
            offboard_loss,
            strangers_seen: 0,
            strangers_named: 0,
            unsigned_named: false,
            thrust_sum: 0.0,
            thrust_periods: 0,
            climb_at_start_m_s: None,
        };
        vehicle.measure_streams()?;
        Ok(Some(vehicle))
    }

    /// Checks the vehicle's newest heartbeat and attitude while watching; a new fault is named
    /// at once (the state that flags it and the end of the plant follow).
    fn watch(&mut self) {
        let t = self.link.telemetry();
        self.note_strangers(&t.strangers);
        if !self.watching || self.fault.is_some() {
            return;
        }
        let mut fault = None;
        if let Some((h, _)) = t.heartbeat
            && t.heartbeats != self.heartbeats_checked
        {
            self.heartbeats_checked = t.heartbeats;
            // A silence that ended within a loss timeout and two heartbeats of now can be the
            // cause of what this heartbeat shows.
            let window = self.offboard_loss.unwrap_or(Duration::ZERO) + Duration::from_secs(2);
            let silence = self.link.recent_silence(window);
            fault = watch::check(&Status::of(&h), silence, self.offboard_loss);
        }
        if fault.is_none()
            && let Some((a, _)) = t.attitude
        {
            fault = watch::tumbling(f64::from(a.roll), f64::from(a.pitch), self.max_tilt_rad);
        }
        if let Some(fault) = fault {
            log_line!(
                "[plant] mavlink: VEHICLE FAULT at iteration {} sample {}: {fault}",
                self.iteration,
                self.sample
            );
            self.fault = Some(fault);
        }
    }

    /// Names each new stranger once (up to the link's tracking bound) and notes new drops.
    fn note_strangers(&mut self, strangers: &crate::link::Strangers) {
        if strangers.by_sender.len() > self.strangers_named {
            for (sender, n) in strangers.by_sender.iter().skip(self.strangers_named) {
                log_line!(
                    "[plant] mavlink: dropping messages from {sender}, not the vehicle ({n} so far; later ones are counted)"
                );
            }
            self.strangers_named = strangers.by_sender.len();
        }
        if strangers.unsigned > 0 && !self.unsigned_named {
            self.unsigned_named = true;
            log_line!(
                "[plant] mavlink: dropping messages from the vehicle's address that are unsigned or wrongly signed (later ones are counted)"
            );
        }
    }

    /// The newest local position, velocity, attitude and rates, or an error when none came
    /// within the link timeout.
    fn current(&self) -> Result<Estimate> {
        let t = self.link.telemetry();
        let now = rlilc_contract::clock::now_ns();
        let age = |at: u64| Duration::from_nanos(now.saturating_sub(at));
        if let Some((_, at)) = t.heartbeat
            && age(at) > HEARTBEAT_LOSS
        {
            bail!(
                "vehicle link lost: no heartbeat from system {} on {} for {:.1} s",
                self.link.target.0,
                self.link.address,
                age(at).as_secs_f64()
            );
        }
        let fresh = |at: u64| age(at) <= self.link_timeout;
        match (t.position, t.attitude) {
            (Some((p, pt)), Some((a, at))) if fresh(pt) && fresh(at) => Ok(Estimate {
                position_m: [p.x, p.y, p.z].map(f64::from),
                velocity_m_s: [p.vx, p.vy, p.vz].map(f64::from),
                attitude_rad: [a.roll, a.pitch, a.yaw].map(f64::from),
                rate_rad_s: [a.rollspeed, a.pitchspeed, a.yawspeed].map(f64::from),
            }),
            _ => bail!(
                "vehicle link lost: no ATTITUDE and LOCAL_POSITION_NED from system {} on {} for {:.1} s{}",
                self.link.target.0,
                self.link.address,
                self.link_timeout.as_secs_f64(),
                t.failure.map(|f| format!(" ({f})")).unwrap_or_default()
            ),
        }
    }

    /// Counts a second of telemetry and says what rate came.
    fn measure_streams(&mut self) -> Result<()> {
        let (before, t0) = (self.link.telemetry().counts, Instant::now());
        while t0.elapsed() < Duration::from_secs(1) {
            std::thread::sleep(Duration::from_millis(20));
        }
        let after = self.link.telemetry().counts;
        let hz = |k: usize| (after[k] - before[k]) as f64 / t0.elapsed().as_secs_f64();
        log_line!(
            "[plant] mavlink: streams ATTITUDE {:.1} Hz, LOCAL_POSITION_NED {:.1} Hz (asked 100)",
            hz(0),
            hz(1)
        );
        if after[1] == before[1] || after[0] == before[0] {
            bail!("the vehicle acknowledged the streams but sends no ATTITUDE or LOCAL_POSITION_NED");
        }
        Ok(())
    }

    /// A position set-point (local NED), yaw held.
    fn position_target(&self, local_m: [f64; 3]) -> MavMessage {
        position_target(local_m, self.yaw_hold_rad, self.link.target, monotonic_ms())
    }

    /// Sends a position set-point (local NED), yaw held.
    fn hold_at(&self, local_m: [f64; 3]) -> Result<()> {
        self.link.send(&self.position_target(local_m))
    }

    /// Sends a command and waits for its answer while the position set-point stream goes on
    /// (PX4 leaves offboard, or refuses it, without one); `what` names it in errors.
    fn command_holding(&self, command: MavCmd, params: [f32; 7], what: &str) -> Result<()> {
        let hold = self.position_target(self.hold_local_m);
        let result =
            self.link.command(command, params, Duration::from_secs(1), &mut |link| link.send(&hold))?;
        if result != MavResult::MAV_RESULT_ACCEPTED {
            bail!("{what} refused by the vehicle: {result:?}");
        }
        Ok(())
    }

    /// PX4's safe sequence: set-points streamed for more than a second, offboard, arm (each
    /// confirmed in the heartbeat), then the climb to the trajectory's start. Watched from the
    /// arming on.
    pub fn take_off(&mut self) -> Result<()> {
        let now = self.current()?;
        let here = now.position_m;
        self.hold_local_m = here;
        self.yaw_hold_rad = now.attitude_rad[2];
        let streaming = Instant::now();
        while streaming.elapsed() < Duration::from_millis(1200) {
            self.hold_at(here)?;
            std::thread::sleep(Duration::from_millis(20));
        }
        self.command_holding(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, MAIN_MODE_OFFBOARD as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
            "offboard mode",
        )?;
        self.wait_in_heartbeat("offboard mode", |h| (h.custom_mode >> 16) & 0xff == MAIN_MODE_OFFBOARD)?;
        self.command_holding(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            "arming",
        )?;
        self.wait_in_heartbeat("armed", |h| h.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED))?;
        self.watching = true;
        self.heartbeats_checked = self.link.telemetry().heartbeats;
        log_line!("[plant] mavlink: offboard and armed; climbing to the trajectory's start");
        let start = self.start_local_m;
        self.fly_to(start)?;
        self.hold_local_m = start;
        self.counts_at_start = (self.link.telemetry().counts, Instant::now());
        Ok(())
    }

    /// Keeps the set-point stream up until the vehicle's heartbeat shows `what`.
    fn wait_in_heartbeat(&self, what: &str, shows: impl Fn(&HEARTBEAT_DATA) -> bool) -> Result<()> {
        let deadline = Instant::now() + Duration::from_secs(3);
        while Instant::now() < deadline {
            if self.link.telemetry().heartbeat.is_some_and(|(h, _)| shows(&h)) {
                return Ok(());
            }
            self.hold_at(self.hold_local_m)?;
            std::thread::sleep(Duration::from_millis(20));
        }
        bail!("the vehicle acknowledged {what}, but its heartbeat does not show it within 3 s")
    }

    /// Flies to `local_m` with position set-points until settled there (blocking: the climb).
    fn fly_to(&mut self, local_m: [f64; 3]) -> Result<()> {
        let started = Instant::now();
        self.settled_since = None;
        while !self.settled_at(local_m)? {
            if started.elapsed() > self.fly_back_timeout {
                bail!("the vehicle did not settle at {local_m:?} within {:?}", self.fly_back_timeout);
            }
            if signals::stop_requested() {
                return Err(Stopped.into());
            }
            self.watch();
            if let Some(fault) = &self.fault {
                bail!("{fault} (before the flight began)");
            }
            self.hold_at(local_m)?;
            std::thread::sleep(Duration::from_secs_f64(self.dt_s));
        }
        Ok(())
    }

    /// True once the vehicle has been within the settle tolerance of `local_m`, and that slow,
    /// for the settle time.
    fn settled_at(&mut self, local_m: [f64; 3]) -> Result<bool> {
        let Estimate { position_m: p, velocity_m_s: v, .. } = self.current()?;
        let off = (0..3).map(|i| (p[i] - local_m[i]).abs()).fold(0.0, f64::max);
        let speed = v.iter().map(|x| x.abs()).fold(0.0, f64::max);
        if off > self.settle_tolerance || speed > self.settle_tolerance {
            self.settled_since = None;
            return Ok(false);
        }
        let since = *self.settled_since.get_or_insert_with(Instant::now);
        Ok(since.elapsed() >= self.settle_time)
    }

    /// Stopping: the vehicle holds its position on its own (Hold mode), never disarmed.
    pub fn shut_down(&mut self) {
        let t = self.link.telemetry();
        let (counts, t0) = self.counts_at_start;
        let s = t0.elapsed().as_secs_f64().max(1e-3);
        log_line!(
            "[plant] mavlink: streams over the flight: ATTITUDE {:.1} Hz, LOCAL_POSITION_NED {:.1} Hz (asked 100)",
            (t.counts[0] - counts[0]) as f64 / s,
            (t.counts[1] - counts[1]) as f64 / s
        );
        for (name, k) in [("ATTITUDE", 0), ("LOCAL_POSITION_NED", 1)] {
            let hz = (t.counts[k] - counts[k]) as f64 / s;
            if hz < 0.9 * 1e6 / f64::from(STREAM_INTERVAL_US) {
                log_line!(
                    "[plant] mavlink: WARNING: {name} came at {hz:.1} Hz, below 90 % of the 100 Hz asked: states were built \
                     from telemetry up to {:.0} ms old (PX4: raise the link's rate, MAV_0_RATE, or use a faster link)",
                    1e3 / hz.max(1e-3)
                );
            }
        }
        let ages = &self.telemetry_age_ms;
        if !ages.is_empty() {
            log_line!(
                "[plant] mavlink: telemetry age at each state (vehicle stamps, 1 ms resolution): p50 {} ms p99 {} ms max {} ms over {} states",
                ages.value_at_quantile(0.5),
                ages.value_at_quantile(0.99),
                ages.max(),
                ages.len()
            );
        }
        if self.send_failures > 0 {
            log_line!("[plant] mavlink: {} set-points could not be sent", self.send_failures);
        }
        if t.strangers.total() > 0 || t.inbox_dropped > 0 {
            log_line!(
                "[plant] mavlink: dropped {} messages not from the vehicle ({}); {} answers for want of room in the inbox",
                t.strangers.total(),
                t.strangers.describe(),
                t.inbox_dropped
            );
        }
        self.watch();
        match &self.fault {
            // The vehicle chose its mode (a pilot, its failsafe, its landing): not overruled.
            Some(fault) if !matches!(fault, Fault::Tumbling { .. }) => {
                log_line!("[plant] mavlink: not switching to Hold: {fault}")
            }
            _ => self.hold_at_the_end(),
        }
        let t = self.link.telemetry();
        match t.heartbeat {
            Some((h, at)) => log_line!(
                "[plant] mavlink: vehicle last observed {} (heartbeat {:.1} s ago)",
                Status::of(&h),
                Duration::from_nanos(rlilc_contract::clock::now_ns().saturating_sub(at)).as_secs_f64()
            ),
            None => log_line!("[plant] mavlink: no heartbeat of the vehicle was ever observed"),
        }
    }

    /// The end: Hold (AUTO.LOITER), confirmed in the heartbeat.
    fn hold_at_the_end(&mut self) {
        if let Ok(Estimate { position_m: p, .. }) = self.current() {
            self.hold_local_m = p;
        }
        let hold = [1.0, MAIN_MODE_AUTO as f32, SUB_MODE_AUTO_LOITER as f32, 0.0, 0.0, 0.0, 0.0];
        match self
            .command_holding(MavCmd::MAV_CMD_DO_SET_MODE, hold, "Hold mode")
            .and_then(|()| self.wait_in_heartbeat("Hold mode", |h| Status::of(h).holding()))
        {
            Ok(()) => log_line!("[plant] mavlink: vehicle in Hold mode, holding its position"),
            Err(e) => log_line!(
                "[plant] mavlink: {e:#}; the vehicle's offboard-loss action (COM_OBL_RC_ACT) follows"
            ),
        }
    }
}

impl MavVehicle {
    /// Adds the period's commanded thrust, as flown, to the iteration's sum.
    fn note_thrust(&mut self) {
        let Ok(now) = self.current() else { return };
        let (thrust, _) = self.thrust.normalise(self.last_thrust_n);
        let [roll, pitch, _] = now.attitude_rad;
        self.thrust_sum += thrust * roll.cos() * pitch.cos();
        self.thrust_periods += 1;
        self.climb_at_start_m_s.get_or_insert(now.velocity_m_s[2]);
    }

    /// The hover throttle the iteration just flown implies, said when it is not the one assumed:
    /// over the iteration, mean(thrust cos(roll) cos(pitch)) carried m (g - a_z), a_z the mean
    /// vertical acceleration (NED), so the throttle that carries m g is that mean times
    /// g / (g - a_z). A learned feedforward that makes up for a wrong MPC_THR_HOVER shows here.
    fn report_hover_throttle(&mut self) {
        let (sum, periods, start) = (self.thrust_sum, self.thrust_periods, self.climb_at_start_m_s.take());
        (self.thrust_sum, self.thrust_periods) = (0.0, 0);
        let (Some(start), Ok(now)) = (start, self.current()) else { return };
        if periods < 100 {
            return;
        }
        let g = self.params.gravity_m_s2;
        let accel_z = (now.velocity_m_s[2] - start) / (f64::from(periods) * self.dt_s);
        let implied = sum / f64::from(periods) * g / (g - accel_z);
        let assumed = self.thrust.hover_throttle;
        if implied.is_finite() && ((implied - assumed) / assumed).abs() > 0.02 {
            log_line!(
                "[plant] mavlink: iteration {} implies a hover throttle of {implied:.3}, not the {assumed:.3} assumed: \
                 set MPC_THR_HOVER (or --hover-throttle) to it, and the feedforward need not learn the difference",
                self.iteration
            );
        }
    }

    /// SET_ATTITUDE_TARGET for a command: roll and pitch set-points (feedback plus
    /// feedforward, within the tilt limit), yaw held, U1 as normalised thrust. Counts a thrust
    /// that had to be clipped.
    fn attitude_target(&mut self, c: &Command) -> MavMessage {
        let roll = (c.feedback[2] + c.feedforward[2]).clamp(-self.max_tilt_rad, self.max_tilt_rad);
        let pitch = (c.feedback[1] + c.feedforward[1]).clamp(-self.max_tilt_rad, self.max_tilt_rad);
        let (thrust, clipped) = self.thrust.normalise(c.inputs[0]);
        self.thrust_clipped = clipped;
        if clipped {
            self.saturated += 1;
        }
        self.last_thrust_n = self.thrust.newtons(thrust);
        let q = quaternion_from_euler(roll, pitch, self.yaw_hold_rad).map(|x| x as f32);
        MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
            time_boot_ms: monotonic_ms(),
            q,
            body_roll_rate: 0.0,
            body_pitch_rate: 0.0,
            body_yaw_rate: 0.0,
            thrust: thrust as f32,
            target_system: self.link.target.0,
            target_component: self.link.target.1,
            type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
        })
    }

    /// Sends a set-point; a failed send is said once (a link that stays down is caught by
    /// `health` through the telemetry).
    fn send_or_log(&mut self, msg: &MavMessage) {
        if let Err(e) = self.link.send(msg) {
            self.send_failures += 1;
            if self.send_failures == 1 {
                log_line!("[plant] mavlink: {e:#} (further send failures are counted)");
            }
        }
    }

    /// How old, by the vehicle's own stamps, the telemetry is that the state of this tick is
    /// built from [ms] (the vehicle's `time_boot_ms` and ours are both CLOCK_MONOTONIC on one
    /// host, as with the simulator; on another host only the spread means something).
    fn record_telemetry_age(&mut self) {
        let t = self.link.telemetry();
        let now_ms = monotonic_ms();
        if let (Some((a, _)), Some((p, _))) = (t.attitude, t.position) {
            let age_ms = now_ms.wrapping_sub(a.time_boot_ms.min(p.time_boot_ms));
            // Past a minute, the clocks are not the same one: nothing to learn.
            if age_ms < 60_000 {
                let _ = self.telemetry_age_ms.record(u64::from(age_ms));
            }
        }
    }
}

/// SET_POSITION_TARGET_LOCAL_NED for `target` (system, component): fly to `local_m` (local NED)
/// and hold `yaw_rad`; velocity, acceleration and yaw rate ignored.
pub(crate) fn position_target(
    local_m: [f64; 3],
    yaw_rad: f64,
    target: (u8, u8),
    time_boot_ms: u32,
) -> MavMessage {
    use PositionTargetTypemask as M;
    let mask = M::POSITION_TARGET_TYPEMASK_VX_IGNORE
        | M::POSITION_TARGET_TYPEMASK_VY_IGNORE
        | M::POSITION_TARGET_TYPEMASK_VZ_IGNORE
        | M::POSITION_TARGET_TYPEMASK_AX_IGNORE
        | M::POSITION_TARGET_TYPEMASK_AY_IGNORE
        | M::POSITION_TARGET_TYPEMASK_AZ_IGNORE
        | M::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE;
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms,
        x: local_m[0] as f32,
        y: local_m[1] as f32,
        z: local_m[2] as f32,
        vx: 0.0,
        vy: 0.0,
        vz: 0.0,
        afx: 0.0,
        afy: 0.0,
        afz: 0.0,
        yaw: yaw_rad as f32,
        yaw_rate: 0.0,
        type_mask: mask,
        target_system: target.0,
        target_component: target.1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
    })
}

impl Vehicle for MavVehicle {
    fn observe(&mut self, state: &mut State) {
        // A link lost between two ticks is reported by `health`; meanwhile the last values stand.
        if let Ok(now) = self.current() {
            let world = self.frame.to_world(now.position_m);
            state.measured_position_m = world;
            state.measured_velocity_m_s = now.velocity_m_s;
            // No ground truth: the vehicle's estimate is the best there is.
            state.true_position_m = world;
            state.true_velocity_m_s = now.velocity_m_s;
            state.attitude_rad = now.attitude_rad;
            state.attitude_rate_rad_s = now.rate_rad_s;
        }
        state.iteration = self.iteration;
        state.sample = self.sample;
        state.time_s = self.sample as f64 * self.dt_s;
        state.rotor_force_n = [self.last_thrust_n / 4.0; 4];
        state.saturation_count = self.saturated;
        state.flags = self.last_flags;
        if self.fault.is_some() {
            state.flags |= state_flags::VEHICLE_FAULT;
            self.fault_flagged = true;
        }
        let strangers = self.link.telemetry().strangers.total();
        if strangers != self.strangers_seen {
            self.strangers_seen = strangers;
            state.flags |= state_flags::UNTRUSTED_TRAFFIC;
        }
    }

    fn admit(&mut self, command: &Command) -> bool {
        let ok = model::plausible(&self.params, &command.inputs)
            && command.feedback.iter().chain(&command.feedforward).all(|x| x.is_finite());
        if !ok {
            self.refuse();
        }
        ok
    }

    fn refuse(&mut self) {
        self.rejected += 1;
        self.rejection_pending = true;
    }

    fn failsafe_action(&self) -> &'static str {
        "holding position with position set-points (the vehicle stays in offboard)"
    }

    fn forward(&mut self, command: &Command) {
        // Sent on at once: the vehicle runs its own loop, and waiting for our next tick would
        // add a period to every command.
        let target = self.attitude_target(command);
        self.send_or_log(&target);
        self.forwarded = Some((command.seq, target));
    }

    fn step(&mut self, control: Control<'_>) {
        let mut flags = if self.rejection_pending { state_flags::COMMAND_REJECTED } else { 0 };
        self.rejection_pending = false;
        self.record_telemetry_age();
        match control {
            Control::Command(c) => {
                self.in_failsafe = false;
                self.note_thrust();
                // Normally forwarded on arrival; sent again each tick all the same (PX4 counts
                // every set-point as proof of life).
                if self.forwarded.as_ref().is_none_or(|(seq, _)| *seq != c.seq) {
                    self.forward(c);
                } else if let Some((_, target)) = &self.forwarded {
                    let target = target.clone();
                    self.send_or_log(&target);
                }
                if self.thrust_clipped {
                    flags |= state_flags::SATURATED;
                }
            }
            Control::Failsafe => {
                // Hold where the commands stopped: the vehicle's own position loop flies it.
                if !self.in_failsafe {
                    self.in_failsafe = true;
                    if let Ok(Estimate { position_m: p, .. }) = self.current() {
                        self.hold_local_m = p;
                    }
                }
                self.last_thrust_n = self.thrust.hover_thrust_n;
                let hold = self.position_target(self.hold_local_m);
                self.send_or_log(&hold);
            }
        }
        self.last_flags = flags;
        self.sample += 1;
    }

    fn begin_reset(&mut self, iteration: u32, _noise: NoiseKey) -> bool {
        self.report_hover_throttle();
        // A real vehicle's noise is its own.
        self.iteration = iteration;
        self.settled_since = None;
        self.resetting_since = Some(Instant::now());
        self.in_failsafe = false;
        false
    }

    fn continue_reset(&mut self) -> bool {
        let start = self.start_local_m;
        let _ = self.hold_at(start);
        if !self.settled_at(start).unwrap_or(false) {
            return false;
        }
        self.sample = 0;
        self.hold_local_m = start;
        self.resetting_since = None;
        self.last_flags = 0;
        true
    }

    fn idle(&mut self) {
        let _ = self.hold_at(self.hold_local_m);
    }

    fn end_run(&mut self) {
        if let Ok(Estimate { position_m: p, .. }) = self.current() {
            self.hold_local_m = p;
        }
    }

    fn health(&mut self) -> Result<()> {
        self.current()?;
        self.watch();
        // Ended once a published state has told the controller.
        if let Some(fault) = self.fault.as_ref().filter(|_| self.fault_flagged) {
            bail!("{fault}");
        }
        if let Some(since) = self.resetting_since
            && since.elapsed() > self.fly_back_timeout
        {
            bail!("the vehicle did not settle at the start within {:?}", self.fly_back_timeout);
        }
        Ok(())
    }

    fn iteration(&self) -> u32 {
        self.iteration
    }

    fn sample(&self) -> u32 {
        self.sample
    }

    fn rejected_count(&self) -> u64 {
        self.rejected
    }

    fn saturation_count(&self) -> u64 {
        self.saturated
    }
}
