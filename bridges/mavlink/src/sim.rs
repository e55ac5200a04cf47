//! `rlilc sim mavlink`: the MAVLink vehicle simulator ([`crate::vehicle`]) on a UDP socket, in
//! real time: one step of the model every `timing.dt_s`, the companion's messages answered in
//! between. A test peer for the bridge, **not PX4**.

use crate::link::SigningKey;
use crate::vehicle::{InjectedFault, Vehicle, VehicleConfig};
use anyhow::{Context, Result, bail};
use mavlink::dialects::common::MavMessage;
use mavlink::error::MessageReadError;
use mavlink::{Connectable, MavConnection, MavHeader, MavlinkVersion, UdpConfig, UdpMode};
use rlilc_contract::cli::{EXIT_FAILURE, EXIT_USAGE};
use rlilc_contract::clock::{now_ns, sleep_until_ns};
use rlilc_contract::config::Scenario;
use rlilc_contract::{log_line, signals, trajectory};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// Options of `rlilc sim mavlink`.
///
/// A MAVLink vehicle that behaves like PX4 in offboard mode, to test `rlilc bridge mavlink`
/// where PX4 is not installed. It is NOT PX4: the scenario's quadrotor model behind the part of
/// PX4's interface an offboard companion uses (heartbeat and modes, message intervals, arming
/// and offboard preconditions, attitude and position set-points, the offboard-loss fallback,
/// MPC_THR_HOVER and COM_OF_LOSS_T). See docs/HIL.md.
#[derive(Debug, Clone, clap::Args)]
pub struct SimArgs {
    /// The scenario whose vehicle (mass, inertia, rotors), gains, period, noise and start point
    /// the simulator flies. Default: the built-in scenario.
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,

    /// Where to talk: `udpout:127.0.0.1:14540` sends to the bridge's default port, as PX4 SITL
    /// does; `udpin:HOST:PORT` waits for the bridge to send first.
    #[arg(long, default_value = "udpout:127.0.0.1:14540", value_name = "ADDR")]
    pub connect: String,

    /// Listen on HOST:PORT instead (the same as `--connect udpin:HOST:PORT`); the bridge then
    /// connects with `--connect udpout:HOST:PORT`.
    #[arg(long, value_name = "HOST:PORT", conflicts_with = "connect")]
    pub listen: Option<String>,

    /// The vehicle's MAVLink system id.
    #[arg(long, default_value_t = 1, value_name = "ID")]
    pub system_id: u8,

    /// The autopilot's component id.
    #[arg(long, default_value_t = 1, value_name = "ID")]
    pub component_id: u8,

    /// MPC_THR_HOVER: normalised thrust that carries the weight. Default: the scenario's
    /// weight over its four rotors' largest force.
    #[arg(long, value_name = "F")]
    pub hover_throttle: Option<f64>,

    /// COM_OF_LOSS_T: seconds without a set-point before offboard falls back to position hold.
    #[arg(long, default_value_t = 1.0, value_name = "S")]
    pub offboard_loss: f64,

    /// Refuse every arming request (MAV_RESULT_TEMPORARILY_REJECTED, as a failing preflight
    /// check does), to test how a bridge reports it.
    #[arg(long)]
    pub refuse_arm: bool,

    /// Where the vehicle starts, local NED [m]. Default: the scenario's trajectory start (PX4
    /// would start on the ground).
    #[arg(long, value_name = "X,Y,Z", value_parser = crate::convert::parse_point_m)]
    pub spawn: Option<[f64; 3]>,

    /// Commit this fault each time SIGUSR1 arrives (a test injects it when the flight is where
    /// it wants it): `disarm`, `position` (leave offboard), `failsafe` (its own, CRITICAL).
    #[arg(long, value_enum, value_name = "FAULT")]
    pub on_sigusr1: Option<InjectedFault>,

    /// MAVLink 2 signing with this key file (64 hexadecimal digits, readable by its owner
    /// only), as the bridge's `--signing-key`: everything sent is signed, only signed messages
    /// are taken.
    #[arg(long, value_name = "FILE")]
    pub signing_key: Option<PathBuf>,
}

/// SIGUSR1 arrived (and the fault it asks for is not yet committed).
static SIGUSR1: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

extern "C" fn on_sigusr1(_: libc::c_int) {
    SIGUSR1.store(true, std::sync::atomic::Ordering::SeqCst);
}

fn install_sigusr1() {
    // SAFETY: a zeroed sigaction with a plain handler that only stores an atomic is valid and
    // async-signal-safe.
    unsafe {
        let mut action: libc::sigaction = std::mem::zeroed();
        action.sa_sigaction = on_sigusr1 as *const () as usize;
        libc::sigemptyset(&mut action.sa_mask);
        libc::sigaction(libc::SIGUSR1, &action, std::ptr::null_mut());
    }
}

/// Entry point: exit 0 on SIGINT/SIGTERM, 1 when the socket fails, 2 for bad arguments.
pub fn main(args: SimArgs) -> ExitCode {
    signals::install();
    rlilc_contract::clock::tighten_timer_slack();
    let scenario = match args.scenario.as_deref().map(Scenario::from_file).transpose() {
        Ok(s) => s.unwrap_or_default(),
        Err(e) => {
            log_line!("[sim] error: {e}");
            return ExitCode::from(EXIT_USAGE);
        }
    };
    let hover_throttle = args.hover_throttle.unwrap_or_else(|| Vehicle::hover_throttle_of(&scenario));
    let invalid = if !(hover_throttle > 0.0 && hover_throttle < 1.0) {
        Some(format!("--hover-throttle must lie in (0, 1), got {hover_throttle}"))
    } else if !(args.offboard_loss > 0.0 && args.offboard_loss <= 60.0) {
        Some(format!(
            "--offboard-loss must lie in (0, 60] s (PX4's COM_OF_LOSS_T range), got {}",
            args.offboard_loss
        ))
    } else {
        None
    };
    if let Some(e) = invalid {
        log_line!("[sim] error: {e}");
        return ExitCode::from(EXIT_USAGE);
    }
    let signing = match args.signing_key.as_deref().map(|p| SigningKey::read(p, 0)).transpose() {
        Ok(key) => key,
        Err(e) => {
            log_line!("[sim] error: {e:#}");
            return ExitCode::from(EXIT_USAGE);
        }
    };
    if args.on_sigusr1.is_some() {
        install_sigusr1();
    }
    let config = VehicleConfig {
        system_id: args.system_id,
        component_id: args.component_id,
        hover_throttle,
        offboard_loss_s: args.offboard_loss,
        refuse_arm: args.refuse_arm,
        spawn_m: args.spawn.unwrap_or_else(|| trajectory::evaluate(&scenario.trajectory, 0.0).position_m),
    };
    let address = args.listen.as_ref().map_or_else(|| args.connect.clone(), |l| format!("udpin:{l}"));
    match run(&scenario, config, &address, args.on_sigusr1, signing.as_ref()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            log_line!("[sim] error: {e:#}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}

fn run(
    scenario: &Scenario,
    config: VehicleConfig,
    address: &str,
    on_sigusr1: Option<InjectedFault>,
    signing: Option<&SigningKey>,
) -> Result<()> {
    let (mode, host) = match address.split_once(':') {
        Some(("udpin", host)) => (UdpMode::Udpin, host),
        Some(("udpout", host)) => (UdpMode::Udpout, host),
        _ => bail!("MAVLink address {address:?} must be udpin:HOST:PORT or udpout:HOST:PORT"),
    };
    let mut conn = UdpConfig::new(host.to_string(), mode)
        .read_timeout(Duration::from_millis(1))
        .connect::<MavMessage>()
        .with_context(|| format!("open MAVLink {address}"))?;
    conn.set_protocol_version(MavlinkVersion::V2);
    if let Some(key) = signing {
        conn.setup_signing(Some(key.config()));
    }
    let header =
        MavHeader { system_id: u32::from(config.system_id), component_id: config.component_id, sequence: 0 };
    log_line!(
        "[sim] up: MAVLink vehicle (a test peer, not PX4) system {} on {address}, hover throttle {:.3}, COM_OF_LOSS_T {} s",
        config.system_id,
        config.hover_throttle,
        config.offboard_loss_s
    );
    let mut vehicle = Vehicle::new(scenario, config);
    let period_ns = (scenario.timing.dt_s * 1e9).round() as u64;
    let mut next_tick = now_ns();
    while !signals::stop_requested() {
        if let Some(fault) = on_sigusr1
            && SIGUSR1.swap(false, std::sync::atomic::Ordering::SeqCst)
        {
            vehicle.inject(fault);
        }
        let now_ms = now_ns() / 1_000_000;
        for msg in vehicle.telemetry(now_ms) {
            let _ = conn.send(&header, &msg);
        }
        next_tick += period_ns;
        while now_ns() < next_tick && !signals::stop_requested() {
            match conn.recv() {
                Ok((_, msg)) => {
                    for reply in vehicle.handle(&msg, now_ns() / 1_000_000) {
                        let _ = conn.send(&header, &reply);
                    }
                }
                Err(MessageReadError::Io(e)) if e.kind() == std::io::ErrorKind::WouldBlock => {}
                Err(MessageReadError::Parse(_)) => {}
                Err(e) => bail!("receive on {address}: {e}"),
            }
        }
        sleep_until_ns(next_tick);
        vehicle.step(now_ns() / 1_000_000);
        if now_ns() > next_tick + period_ns {
            next_tick = now_ns();
        }
    }
    for (ages, when) in vehicle.target_ages().iter().zip(["on arrival", "when first flown"]) {
        if !ages.is_empty() {
            log_line!(
                "[sim] attitude targets: {}, age {when} p50 {} ms p99 {} ms max {} ms (1 ms resolution)",
                ages.len(),
                ages.value_at_quantile(0.5),
                ages.value_at_quantile(0.99),
                ages.max()
            );
        }
    }
    log_line!("[sim] stopping on {}", signals::describe());
    Ok(())
}
