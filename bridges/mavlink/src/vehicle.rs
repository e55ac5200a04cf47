//! A MAVLink vehicle that behaves like PX4 in offboard mode, to test the bridge end to end where
//! no PX4 is installed. **It is not PX4**: the SPEC quadrotor model behind the part of PX4's
//! MAVLink interface an offboard companion uses, written from PX4's documentation and sources
//! (`docs/HIL.md` lists what it does and does not do).
//!
//! - HEARTBEAT at 1 Hz: PX4's autopilot and quadrotor types, `custom_mode` with the main mode in
//!   bits 16-23 and the sub mode in 24-31 (offboard 6; position 3; Hold = AUTO 4 / LOITER 3),
//!   `base_mode` with CUSTOM_MODE_ENABLED and SAFETY_ARMED.
//! - MAV_CMD_SET_MESSAGE_INTERVAL for ATTITUDE and LOCAL_POSITION_NED (off until asked, as the
//!   bridge must ask); COMMAND_ACK for every command.
//! - MAV_CMD_DO_SET_MODE (param2 = main mode, param3 = sub mode): offboard is refused (TEMPORARILY_REJECTED) while
//!   armed without a fresh set-point stream; MAV_CMD_COMPONENT_ARM_DISARM: arming refused
//!   without a stream in offboard (PX4's "No offboard signal"), disarming refused in the air.
//! - SET_ATTITUDE_TARGET (quaternion and normalised thrust, flown only in offboard, armed) and
//!   SET_POSITION_TARGET_LOCAL_NED (position); each one is proof of life. After
//!   `COM_OF_LOSS_T` without one, offboard falls back to position hold (`COM_OBL_RC_ACT` = 0).
//! - PARAM_REQUEST_READ of MPC_THR_HOVER and COM_OF_LOSS_T, answered with PARAM_VALUE (REAL32).
//!
//! Disarmed, the vehicle is held where it is (as if on a stand; the model has no ground). Its
//! `time_boot_ms` is the host's CLOCK_MONOTONIC in ms, so a bridge on the same host can time
//! what it receives; it records how old each attitude target is when it arrives and when it
//! is first flown.

use crate::convert::{ThrustMap, euler_from_quaternion};
use hdrhistogram::Histogram;
use mavlink::MessageData;
use mavlink::dialects::common::*;
use nalgebra::Vector3;
use rlilc_contract::config::{Pid, Scenario};
use rlilc_contract::log_line;
use rlilc_contract::random::{self, stream};
use rlilc_plant::model::{self, BodyState, Params};
use std::collections::BTreeMap;

/// PX4's modes (`px4_custom_mode.h`) that the vehicle knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MainMode {
    /// POSCTL (main mode 3): holds its position (PX4 flies it from the sticks).
    Position,
    /// OFFBOARD (6): flies the companion's set-points.
    Offboard,
    /// Hold: AUTO (4) / LOITER (3), holds its position without a radio.
    Hold,
}

impl MainMode {
    /// The heartbeat's `custom_mode`: main mode in bits 16-23, sub mode in 24-31.
    fn custom_mode(self) -> u32 {
        match self {
            Self::Position => 3 << 16,
            Self::Offboard => 6 << 16,
            Self::Hold => (4 << 16) | (3 << 24),
        }
    }
}

/// A fault the vehicle commits when told to (`rlilc sim mavlink --on-sigusr1`), as a PX4 would
/// on its own: to test how the bridge notices it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum InjectedFault {
    /// Disarm at once (as PX4 does 2 s after touching down).
    Disarm,
    /// Leave offboard for position mode (a pilot's switch).
    Position,
    /// A failsafe of its own: system status CRITICAL, holding its position.
    Failsafe,
}

/// How the vehicle was set up (`rlilc sim mavlink` options).
#[derive(Debug, Clone)]
pub struct VehicleConfig {
    /// Our MAVLink system id.
    pub system_id: u8,
    /// Our component id.
    pub component_id: u8,
    /// MPC_THR_HOVER: normalised thrust that carries the weight.
    pub hover_throttle: f64,
    /// COM_OF_LOSS_T [s].
    pub offboard_loss_s: f64,
    /// Refuse every arming request, as a failing preflight check would.
    pub refuse_arm: bool,
    /// Where the vehicle starts, local NED [m].
    pub spawn_m: [f64; 3],
}

/// The newest set-point of a kind, and when it came [ms].
#[derive(Debug, Clone, Copy)]
enum Setpoint {
    /// Roll, pitch, yaw [rad] and normalised thrust.
    Attitude { euler: [f64; 3], thrust: f64 },
    /// A position to hold, local NED [m].
    Position([f64; 3]),
}

/// The simulated vehicle.
#[derive(Debug)]
pub struct Vehicle {
    config: VehicleConfig,
    params: Params,
    gains: Pid,
    thrust: ThrustMap,
    dt_s: f64,
    seed: u64,
    accel_noise_m_s2: f64,
    samples: u64,
    body: BodyState,
    armed: bool,
    mode: MainMode,
    setpoint: Option<(Setpoint, u64)>,
    /// Where position mode holds.
    hold_m: [f64; 3],
    /// Stream intervals by message id [ms].
    streams: BTreeMap<u32, (u64, u64)>,
    next_heartbeat_ms: u64,
    /// The heartbeat's interval: 1 s, unless asked otherwise (MAV_CMD_SET_MESSAGE_INTERVAL) [ms].
    heartbeat_interval_ms: u64,
    /// A failsafe of its own is active (system status CRITICAL).
    failsafe: bool,
    /// Age of each attitude target on arrival, and when the first step flies it [ms] (the
    /// bridge stamps CLOCK_MONOTONIC ms, as this vehicle's clock is).
    target_age_ms: [Histogram<u64>; 2],
    /// The newest attitude target's stamp, until a step has flown it.
    unflown_target_ms: Option<u32>,
    last_target_stamp_ms: Option<u32>,
}

/// MAVLink's "no such stream" interval.
const DISABLE: f32 = -1.0;

/// PX4's position-control limits at their defaults (`mc_pos_control_params`): horizontal speed
/// (MPC_XY_CRUISE) [m/s], climb (MPC_Z_VEL_MAX_UP) and descent (MPC_Z_VEL_MAX_DN) [m/s], and the
/// collective thrust it commands, as fractions of the largest (MPC_THR_MIN, MPC_THR_MAX).
const XY_SPEED_MAX_M_S: f64 = 5.0;
const Z_SPEED_UP_M_S: f64 = 3.0;
const Z_SPEED_DOWN_M_S: f64 = 1.5;
const THRUST_MIN: f64 = 0.12;
const THRUST_MAX: f64 = 1.0;

/// Rotor forces for the inputs U within 0..`max_n` each, as PX4's control allocation keeps them
/// (sequential desaturation, airmode off): roll and pitch torque first (scaled down only when
/// they alone do not fit), then collective thrust (moved to where those torques fit), yaw torque
/// last (as much as is left). Clipping each rotor instead, a saturated collective leaves no
/// torque at all, and a vehicle that is still turning keeps turning.
fn allocate(u: &[f64; 4], yaw_coeff_m: f64, max_n: f64) -> [f64; 4] {
    // "+" layout (`model::mix`): roll and pitch differentials, then the yaw pattern.
    let mut tilt = [u[2] / 2.0, -u[1] / 2.0, -u[2] / 2.0, u[1] / 2.0];
    let yaw_sign = [-1.0, 1.0, -1.0, 1.0];
    let (low, high) = tilt.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| (l.min(x), h.max(x)));
    if high - low > max_n {
        let scale = max_n / (high - low);
        tilt = tilt.map(|x| x * scale);
    }
    let (low, high) = tilt.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| (l.min(x), h.max(x)));
    let base = (u[0] / 4.0).clamp(-low, (max_n - high).max(-low));
    let f = tilt.map(|x| base + x);
    // Yaw: y added where the sign is +, taken where it is -, each rotor within 0..max.
    let (mut y_low, mut y_high) = (f64::NEG_INFINITY, f64::INFINITY);
    for (fi, s) in f.iter().zip(yaw_sign) {
        let (a, b) = (-fi * s, (max_n - fi) * s);
        y_low = y_low.max(a.min(b));
        y_high = y_high.min(a.max(b));
    }
    let yaw = (u[3] / (4.0 * yaw_coeff_m)).clamp(y_low.min(0.0), y_high.max(0.0));
    std::array::from_fn(|i| (f[i] + yaw_sign[i] * yaw).clamp(0.0, max_n))
}

impl Vehicle {
    /// The scenario's quadrotor at `config.spawn_m`, disarmed, in position mode.
    pub fn new(scenario: &Scenario, config: VehicleConfig) -> Self {
        let params = Params::from_vehicle(&scenario.vehicle);
        let thrust = ThrustMap {
            hover_throttle: config.hover_throttle,
            hover_thrust_n: params.mass_kg * params.gravity_m_s2,
        };
        let body = BodyState::at_rest(config.spawn_m);
        let histogram = || Histogram::new_with_bounds(1, 60_000, 3).expect("valid bounds");
        Self {
            hold_m: config.spawn_m,
            config,
            params,
            gains: scenario.pid.clone(),
            thrust,
            dt_s: scenario.timing.dt_s,
            seed: scenario.seed,
            accel_noise_m_s2: scenario.noise.accel_m_s2,
            samples: 0,
            body,
            armed: false,
            mode: MainMode::Position,
            setpoint: None,
            streams: BTreeMap::new(),
            next_heartbeat_ms: 0,
            heartbeat_interval_ms: 1000,
            failsafe: false,
            target_age_ms: [histogram(), histogram()],
            unflown_target_ms: None,
            last_target_stamp_ms: None,
        }
    }

    /// The normalised thrust that carries the weight of a vehicle of `scenario` whose rotors give
    /// at most `max_rotor_speed_rad_s`: m g over four rotors' largest force.
    pub fn hover_throttle_of(scenario: &Scenario) -> f64 {
        let v = &scenario.vehicle;
        v.hover_thrust_n() / (4.0 * v.max_rotor_force_n())
    }

    /// Armed?
    pub fn armed(&self) -> bool {
        self.armed
    }

    /// The main mode.
    pub fn mode(&self) -> MainMode {
        self.mode
    }

    /// Ages of the attitude targets [ms]: on arrival, and when first flown.
    pub fn target_ages(&self) -> &[Histogram<u64>; 2] {
        &self.target_age_ms
    }

    fn fresh(&self, now_ms: u64) -> bool {
        self.setpoint
            .is_some_and(|(_, t)| now_ms.saturating_sub(t) as f64 <= 1e3 * self.config.offboard_loss_s)
    }

    fn addressed(&self, target_system: u8) -> bool {
        target_system == self.config.system_id || target_system == 0
    }

    /// Answers one message from the companion; returns what goes back.
    pub fn handle(&mut self, msg: &MavMessage, now_ms: u64) -> Vec<MavMessage> {
        match msg {
            MavMessage::COMMAND_LONG(c) if self.addressed(c.target_system) => {
                let result = self.command(c, now_ms);
                vec![MavMessage::COMMAND_ACK(COMMAND_ACK_DATA { command: c.command, result })]
            }
            MavMessage::PARAM_REQUEST_READ(r) if self.addressed(r.target_system) => {
                let name = r.param_id.to_str().unwrap_or("");
                let (index, value) = match name {
                    "MPC_THR_HOVER" => (0, self.config.hover_throttle),
                    "COM_OF_LOSS_T" => (1, self.config.offboard_loss_s),
                    // PX4 answers nothing for a parameter it does not have.
                    _ => return Vec::new(),
                };
                vec![MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
                    param_value: value as f32,
                    param_count: 2,
                    param_index: index,
                    param_id: name.into(),
                    param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
                })]
            }
            MavMessage::SET_ATTITUDE_TARGET(t) if self.addressed(t.target_system) => {
                let q = t.q.map(f64::from);
                let ignore_attitude =
                    t.type_mask.contains(AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE);
                if let (Some(euler), false) = (euler_from_quaternion(q), ignore_attitude) {
                    let thrust = f64::from(t.thrust).clamp(0.0, 1.0);
                    self.setpoint = Some((Setpoint::Attitude { euler, thrust }, now_ms));
                    // A companion sends a held set-point again each period with its old stamp:
                    // only a new stamp is a new target to time.
                    if self.last_target_stamp_ms != Some(t.time_boot_ms) {
                        self.last_target_stamp_ms = Some(t.time_boot_ms);
                        let _ =
                            self.target_age_ms[0].record(now_ms.saturating_sub(u64::from(t.time_boot_ms)));
                        self.unflown_target_ms = Some(t.time_boot_ms);
                    }
                }
                Vec::new()
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(t)
                if self.addressed(t.target_system) && t.coordinate_frame == MavFrame::MAV_FRAME_LOCAL_NED =>
            {
                let ignored = PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE
                    | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Y_IGNORE
                    | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE;
                let p = [t.x, t.y, t.z].map(f64::from);
                if !t.type_mask.intersects(ignored) && p.iter().all(|v| v.is_finite()) {
                    self.setpoint = Some((Setpoint::Position(p), now_ms));
                }
                Vec::new()
            }
            _ => Vec::new(),
        }
    }

    fn command(&mut self, c: &COMMAND_LONG_DATA, now_ms: u64) -> MavResult {
        match c.command {
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL if c.param1 as u32 == HEARTBEAT_DATA::ID => {
                // PX4 streams its heartbeat like any other message; at most 50 Hz here.
                self.heartbeat_interval_ms =
                    if c.param2 <= 0.0 { 1000 } else { ((c.param2 / 1000.0) as u64).max(20) };
                MavResult::MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                let id = c.param1 as u32;
                if ![ATTITUDE_DATA::ID, LOCAL_POSITION_NED_DATA::ID].contains(&id) {
                    return MavResult::MAV_RESULT_UNSUPPORTED;
                }
                if c.param2 == DISABLE {
                    self.streams.remove(&id);
                } else {
                    // 0 asks for the default rate: 50 Hz here.
                    let interval_ms =
                        if c.param2 <= 0.0 { 20 } else { ((c.param2 / 1000.0).round() as u64).max(1) };
                    self.streams.insert(id, (interval_ms, now_ms));
                }
                MavResult::MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_DO_SET_MODE => match c.param2 as u32 {
                6 if self.armed && !self.fresh(now_ms) => {
                    log_line!("[sim] offboard refused: armed without a set-point stream");
                    MavResult::MAV_RESULT_TEMPORARILY_REJECTED
                }
                6 => {
                    self.set_mode(MainMode::Offboard);
                    MavResult::MAV_RESULT_ACCEPTED
                }
                3 | 4 => {
                    if c.param2 as u32 == 4 && c.param3 as u32 != 3 {
                        // AUTO's other sub modes (takeoff, mission, land, return) are not here.
                        return MavResult::MAV_RESULT_UNSUPPORTED;
                    }
                    self.hold_m = self.body.position_m.into();
                    self.set_mode(if c.param2 as u32 == 3 { MainMode::Position } else { MainMode::Hold });
                    MavResult::MAV_RESULT_ACCEPTED
                }
                _ => MavResult::MAV_RESULT_UNSUPPORTED,
            },
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM if c.param1.round() == 1.0 => {
                if self.config.refuse_arm {
                    log_line!("[sim] arming refused (--refuse-arm: a failing preflight check)");
                    MavResult::MAV_RESULT_TEMPORARILY_REJECTED
                } else if self.mode == MainMode::Offboard && !self.fresh(now_ms) {
                    log_line!("[sim] arming refused: No offboard signal");
                    MavResult::MAV_RESULT_TEMPORARILY_REJECTED
                } else {
                    if !self.armed {
                        log_line!("[sim] armed");
                    }
                    self.armed = true;
                    self.hold_m = self.body.position_m.into();
                    MavResult::MAV_RESULT_ACCEPTED
                }
            }
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM if c.param1.round() == 0.0 => {
                // Always in the air here (the model has no ground): refused unless forced.
                if self.armed && c.param2 != 21196.0 {
                    log_line!("[sim] disarm refused: in the air");
                    MavResult::MAV_RESULT_DENIED
                } else {
                    self.armed = false;
                    MavResult::MAV_RESULT_ACCEPTED
                }
            }
            _ => MavResult::MAV_RESULT_UNSUPPORTED,
        }
    }

    /// Commits `fault` now.
    pub fn inject(&mut self, fault: InjectedFault) {
        log_line!("[sim] injected fault: {fault:?}");
        match fault {
            InjectedFault::Disarm => self.armed = false,
            InjectedFault::Position | InjectedFault::Failsafe => {
                self.failsafe = fault == InjectedFault::Failsafe;
                self.hold_m = self.body.position_m.into();
                self.set_mode(MainMode::Position);
            }
        }
    }

    fn set_mode(&mut self, mode: MainMode) {
        if mode != self.mode {
            log_line!("[sim] mode {:?} -> {mode:?}", self.mode);
            self.mode = mode;
        }
    }

    /// One period of flight at `now_ms`.
    pub fn step(&mut self, now_ms: u64) {
        if self.mode == MainMode::Offboard && self.armed && !self.fresh(now_ms) {
            // COM_OBL_RC_ACT = 0: position hold where the signal was lost.
            log_line!("[sim] offboard signal lost for {} s: position hold", self.config.offboard_loss_s);
            self.hold_m = self.body.position_m.into();
            self.set_mode(MainMode::Position);
        }
        if !self.armed {
            return;
        }
        let (euler, thrust_n) = match (self.mode, self.setpoint) {
            (MainMode::Offboard, Some((Setpoint::Attitude { euler, thrust }, _))) => {
                if let Some(sent_ms) = self.unflown_target_ms.take() {
                    let _ = self.target_age_ms[1].record(now_ms.saturating_sub(u64::from(sent_ms)));
                }
                (euler, self.thrust.newtons(thrust))
            }
            (MainMode::Offboard, Some((Setpoint::Position(p), _))) => self.position_control(p),
            _ => self.position_control(self.hold_m),
        };
        let u = self.attitude_control(euler, thrust_n);
        let forces = allocate(&u, self.params.yaw_coeff_m, self.params.max_rotor_force_n);
        let applied = model::unmix(&forces, self.params.yaw_coeff_m);
        let w = Vector3::from_fn(|i, _| {
            random::uniform_symmetric(
                self.seed,
                stream::ACCEL + i as u64,
                0,
                self.samples,
                self.accel_noise_m_s2,
            )
        });
        self.body = model::euler_step(&self.params, &self.body, &applied, &w, self.dt_s);
        self.samples += 1;
    }

    /// PX4's inner loop here: the same attitude law as the controller's (the scenario's gains).
    fn attitude_control(&self, [roll, pitch, yaw]: [f64; 3], thrust_n: f64) -> [f64; 4] {
        let g = &self.gains;
        let d = self.params.arm_m;
        let [phi, theta, psi] = self.body.attitude_rad.into();
        let [dphi, dtheta, dpsi] = self.body.rate_rad_s.into();
        let angular_accel = Vector3::new(
            g.attitude_kp * (roll - phi) - g.attitude_kd * dphi,
            g.attitude_kp * (pitch - theta) - g.attitude_kd * dtheta,
            g.yaw_kp * (yaw - psi) - g.yaw_kd * dpsi,
        );
        let torque_n_m = self.params.inertia_kg_m2 * angular_accel;
        [thrust_n, torque_n_m.x / d, torque_n_m.y / d, torque_n_m.z]
    }

    /// Position hold, PX4's cascade: the position error gives a velocity set-point, limited to
    /// PX4's speeds ([`XY_SPEED_MAX_M_S`], [`Z_SPEED_UP_M_S`], [`Z_SPEED_DOWN_M_S`]), the
    /// velocity error an acceleration, flown as tilt (within the tilt limit) and thrust (within
    /// [`THRUST_MIN`]..[`THRUST_MAX`] of the collective), yaw held at 0. Its gains are the
    /// scenario's position PD, a = kp e - kd v = kd ((kp / kd) e - v), so unlimited it is that PD.
    fn position_control(&self, target_m: [f64; 3]) -> ([f64; 3], f64) {
        let g = &self.gains;
        let (p, v) = (self.body.position_m, self.body.velocity_m_s);
        // A velocity loop needs a gain: PX4's MPC_XY_VEL_P_ACC is 1.8, its MPC_Z_VEL_P_ACC 4.
        let (kv_xy, kv_z) = (g.kdxy.max(1.0), g.kdz.max(1.0));
        let mut v_xy = [g.kpxy / kv_xy * (target_m[0] - p[0]), g.kpxy / kv_xy * (target_m[1] - p[1])];
        let speed_xy = v_xy[0].hypot(v_xy[1]);
        if speed_xy > XY_SPEED_MAX_M_S {
            v_xy = v_xy.map(|c| c * XY_SPEED_MAX_M_S / speed_xy);
        }
        // NED: up is negative.
        let v_z = (g.kpz / kv_z * (target_m[2] - p[2])).clamp(-Z_SPEED_UP_M_S, Z_SPEED_DOWN_M_S);
        let a = [kv_xy * (v_xy[0] - v[0]), kv_xy * (v_xy[1] - v[1]), kv_z * (v_z - v[2])];
        let gravity = self.params.gravity_m_s2;
        let pitch = (-a[0] / gravity).clamp(-g.max_tilt_rad, g.max_tilt_rad);
        let roll = (a[1] / gravity).clamp(-g.max_tilt_rad, g.max_tilt_rad);
        let [phi, theta, _] = self.body.attitude_rad.into();
        let tilt = (phi.cos() * theta.cos()).max(0.5);
        let collective_n = self.thrust.newtons(1.0);
        let thrust_n = (self.params.mass_kg * (gravity - a[2]) / tilt)
            .clamp(THRUST_MIN * collective_n, THRUST_MAX * collective_n);
        ([roll, pitch, 0.0], thrust_n)
    }

    /// What is due to go out at `now_ms`: the heartbeat once a second, each requested stream at
    /// its interval.
    pub fn telemetry(&mut self, now_ms: u64) -> Vec<MavMessage> {
        let mut out = Vec::new();
        if now_ms >= self.next_heartbeat_ms {
            self.next_heartbeat_ms = now_ms + self.heartbeat_interval_ms;
            let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
            if self.armed {
                base |=
                    MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED;
            }
            out.push(MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: self.mode.custom_mode(),
                mavtype: MavType::MAV_TYPE_QUADROTOR,
                autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
                base_mode: base,
                system_status: match (self.armed, self.failsafe) {
                    (true, true) => MavState::MAV_STATE_CRITICAL,
                    (true, false) => MavState::MAV_STATE_ACTIVE,
                    (false, _) => MavState::MAV_STATE_STANDBY,
                },
                mavlink_version: 3,
            }));
        }
        let time_boot_ms = now_ms as u32;
        let b = self.body;
        // Called once a period: a message due within half a period goes out now, so an interval
        // of one period is met at every tick despite the millisecond clock's rounding.
        let half_period_ms = (500.0 * self.dt_s) as u64;
        for (&id, (interval_ms, next_ms)) in self.streams.iter_mut() {
            if now_ms + half_period_ms < *next_ms {
                continue;
            }
            *next_ms += *interval_ms;
            if *next_ms <= now_ms {
                // Far behind (the process was descheduled): start the schedule again from now.
                *next_ms = now_ms + *interval_ms;
            }
            out.push(match id {
                ATTITUDE_DATA::ID => MavMessage::ATTITUDE(ATTITUDE_DATA {
                    time_boot_ms,
                    roll: b.attitude_rad[0] as f32,
                    pitch: b.attitude_rad[1] as f32,
                    yaw: b.attitude_rad[2] as f32,
                    // The model keeps Euler-angle rates (SPEC's simplification); PX4 sends body
                    // rates, equal to them at small angles.
                    rollspeed: b.rate_rad_s[0] as f32,
                    pitchspeed: b.rate_rad_s[1] as f32,
                    yawspeed: b.rate_rad_s[2] as f32,
                }),
                _ => MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                    time_boot_ms,
                    x: b.position_m[0] as f32,
                    y: b.position_m[1] as f32,
                    z: b.position_m[2] as f32,
                    vx: b.velocity_m_s[0] as f32,
                    vy: b.velocity_m_s[1] as f32,
                    vz: b.velocity_m_s[2] as f32,
                }),
            });
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vehicle(refuse_arm: bool) -> Vehicle {
        let scenario = Scenario::default();
        let config = VehicleConfig {
            system_id: 1,
            component_id: 1,
            hover_throttle: Vehicle::hover_throttle_of(&scenario),
            offboard_loss_s: 1.0,
            refuse_arm,
            spawn_m: [0.0, 0.0, -120.0],
        };
        Vehicle::new(&scenario, config)
    }

    fn command(command: MavCmd, param1: f32, param2: f32) -> MavMessage {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1,
            param2,
            param3: 0.0,
            param4: 0.0,
            param5: 0.0,
            param6: 0.0,
            param7: 0.0,
            command,
            target_system: 1,
            target_component: 1,
            confirmation: 0,
        })
    }

    fn result(replies: Vec<MavMessage>) -> MavResult {
        match replies.as_slice() {
            [MavMessage::COMMAND_ACK(a)] => a.result,
            other => panic!("not one ACK: {other:?}"),
        }
    }

    fn hold(z: f32) -> MavMessage {
        crate::bridge::position_target([0.0, 0.0, f64::from(z)], 0.0, (1, 1), 0)
    }

    /// PX4's order: a set-point stream, offboard, arm; without the stream arming is refused.
    #[test]
    fn offboard_and_arming_follow_px4s_preconditions() {
        let mut v = vehicle(false);
        let set_mode = command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 6.0);
        let arm = command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0);
        assert_eq!(result(v.handle(&set_mode, 0)), MavResult::MAV_RESULT_ACCEPTED, "disarmed: allowed");
        assert_eq!(result(v.handle(&arm, 0)), MavResult::MAV_RESULT_TEMPORARILY_REJECTED, "no signal");
        v.handle(&hold(-120.0), 10);
        assert_eq!(result(v.handle(&arm, 20)), MavResult::MAV_RESULT_ACCEPTED);
        assert!(v.armed() && v.mode() == MainMode::Offboard);
        let disarm = command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 0.0);
        assert_eq!(result(v.handle(&disarm, 30)), MavResult::MAV_RESULT_DENIED, "never disarmed in the air");
        assert_eq!(result(vehicle(true).handle(&arm, 0)), MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    }

    #[test]
    fn offboard_loss_falls_back_to_position_hold() {
        let mut v = vehicle(false);
        v.handle(&hold(-125.0), 0);
        v.handle(&command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 6.0), 0);
        v.handle(&command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0), 0);
        for k in 0..100 {
            v.handle(&hold(-125.0), k * 10);
            v.step(k * 10);
        }
        assert_eq!(v.mode(), MainMode::Offboard);
        assert!(v.body.position_m[2] < -120.5, "climbing toward the set-point: {:?}", v.body.position_m);
        for k in 100..300 {
            v.step(k * 10);
        }
        assert_eq!(v.mode(), MainMode::Position, "1 s without a set-point");
    }

    #[test]
    fn streams_come_at_their_interval_once_asked() {
        let mut v = vehicle(false);
        assert!(
            v.telemetry(0).iter().all(|m| matches!(m, MavMessage::HEARTBEAT(_))),
            "nothing but the heartbeat"
        );
        let ask = command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, ATTITUDE_DATA::ID as f32, 10_000.0);
        assert_eq!(result(v.handle(&ask, 0)), MavResult::MAV_RESULT_ACCEPTED);
        let count: usize = (0..100)
            .map(|k| v.telemetry(k * 10).iter().filter(|m| matches!(m, MavMessage::ATTITUDE(_))).count())
            .sum();
        assert_eq!(count, 100);
        let odd = command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 999.0, 10_000.0);
        assert_eq!(result(v.handle(&odd, 0)), MavResult::MAV_RESULT_UNSUPPORTED);
    }

    #[test]
    fn the_heartbeat_comes_as_often_as_asked_and_shows_injected_faults() {
        let mut v = vehicle(false);
        let beats = |v: &mut Vehicle, from: u64| -> Vec<HEARTBEAT_DATA> {
            (from..from + 100)
                .flat_map(|k| v.telemetry(k * 10))
                .filter_map(|m| if let MavMessage::HEARTBEAT(h) = m { Some(h) } else { None })
                .collect()
        };
        assert_eq!(beats(&mut v, 0).len(), 1, "1 Hz by default");
        let ask = command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, HEARTBEAT_DATA::ID as f32, 250_000.0);
        assert_eq!(result(v.handle(&ask, 1000)), MavResult::MAV_RESULT_ACCEPTED);
        assert_eq!(beats(&mut v, 100).len(), 4, "4 Hz once asked");
        v.handle(&hold(-120.0), 2000);
        v.handle(&command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 6.0), 2000);
        v.handle(&command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0), 2000);
        v.inject(InjectedFault::Failsafe);
        let last = beats(&mut v, 200).last().unwrap().clone();
        assert_eq!(last.system_status, MavState::MAV_STATE_CRITICAL);
        assert_eq!(last.custom_mode, MainMode::Position.custom_mode());
        v.inject(InjectedFault::Disarm);
        let last = beats(&mut v, 300).last().unwrap().clone();
        assert!(!last.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED));
    }

    #[test]
    fn hover_throttle_holds_the_vehicle_up() {
        let mut v = vehicle(false);
        let attitude = MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
            time_boot_ms: 0,
            q: [1.0, 0.0, 0.0, 0.0],
            body_roll_rate: 0.0,
            body_pitch_rate: 0.0,
            body_yaw_rate: 0.0,
            thrust: v.config.hover_throttle as f32,
            target_system: 1,
            target_component: 1,
            type_mask: AttitudeTargetTypemask::empty(),
        });
        v.handle(&attitude, 0);
        v.handle(&command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 6.0), 0);
        v.handle(&command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0), 0);
        for k in 0..100 {
            v.handle(&attitude, k * 10);
            v.step(k * 10);
        }
        // f32 thrust: within a few millimetres per second after a second.
        assert!(v.body.velocity_m_s[2].abs() < 0.05, "{:?}", v.body.velocity_m_s);
    }

    #[test]
    fn allocation_keeps_roll_and_pitch_torque_when_the_collective_saturates() {
        let p = Params::from_vehicle(&Scenario::default().vehicle);
        let (k, max) = (p.yaw_coeff_m, p.max_rotor_force_n);
        let within = [14.715, 0.3, -0.2, 0.001];
        let f = allocate(&within, k, max);
        for (a, b) in f.iter().zip(model::mix(&within, k)) {
            assert!((a - b).abs() < 1e-12, "inside the limits it is the mixer: {f:?}");
        }
        for u in [[200.0, 0.0, 2.0, 0.0], [0.0, -1.5, 0.0, 0.0], [200.0, 1.0, -2.0, 0.05]] {
            let f = allocate(&u, k, max);
            assert!(f.iter().all(|x| (0.0..=max).contains(x)), "{u:?}: {f:?}");
            let back = model::unmix(&f, k);
            assert!((back[1] - u[1]).abs() < 1e-9 && (back[2] - u[2]).abs() < 1e-9, "{u:?}: {back:?}");
        }
        // Torque beyond what the rotors can give: scaled, its direction kept.
        let back = model::unmix(&allocate(&[20.0, 0.0, 50.0, 0.0], k, max), k);
        assert!((back[2] - max).abs() < 1e-9, "{back:?}");
    }

    /// Issue 29: at the end of a 15 s landing the vehicle is 22.5 m north of the start and
    /// 18.75 m below it, falling at 2.25 m/s, and may still be pitching at 2 rad/s. Flown back
    /// to the start with a position set-point, the imitation once asked for 200 N of a 44 N
    /// collective: every rotor clipped, no torque was left to stop the pitch, and the vehicle
    /// tumbled (pitch to 30 rad, z to +70 km). A PX4 limits its speeds and keeps its attitude
    /// authority (the mixer gives up collective thrust before roll and pitch torque).
    #[test]
    fn flown_back_from_the_end_of_a_landing_it_never_tumbles() {
        for pitch_rate in [-2.0, 0.0, 2.0, 3.0] {
            let mut v = vehicle(false);
            v.handle(&hold(-120.0), 0);
            v.handle(&command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 6.0), 0);
            v.handle(&command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0), 0);
            v.body.position_m = Vector3::new(22.5, 2.9, -101.25);
            v.body.velocity_m_s = Vector3::new(2.7, 0.38, 2.25);
            v.body.attitude_rad = Vector3::new(0.1, -0.2, 0.0);
            v.body.rate_rad_s = Vector3::new(0.5, pitch_rate, 0.0);
            let mut worst_tilt = 0.0_f64;
            for k in 0..6000 {
                v.handle(&hold(-120.0), k * 10);
                v.step(k * 10);
                worst_tilt = worst_tilt.max(v.body.attitude_rad[0].abs()).max(v.body.attitude_rad[1].abs());
            }
            assert!(worst_tilt < 1.2, "pitch rate {pitch_rate}: tilted to {worst_tilt} rad");
            let off = (v.body.position_m - Vector3::new(0.0, 0.0, -120.0)).norm();
            assert!(off < 0.1, "pitch rate {pitch_rate}: {off} m from the start after 60 s");
            assert!(v.body.velocity_m_s.norm() < 0.05, "{:?}", v.body.velocity_m_s);
        }
    }
}
