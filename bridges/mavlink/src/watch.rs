//! What the bridge watches on the vehicle the whole time it flies it, pure: the mode, the armed
//! state and the system status of each heartbeat, and the attitude of each state. Anything that
//! means the vehicle no longer flies the bridge's set-points is a [`Fault`], named with its
//! cause; the bridge flags it to the controller and ends the plant with it.

use mavlink::dialects::common::{HEARTBEAT_DATA, MavModeFlag, MavState};
use std::time::Duration;

/// PX4's main modes (`px4_custom_mode.h`): bits 16-23 of the heartbeat's `custom_mode`, the sub
/// mode in bits 24-31.
pub const MAIN_MODE_OFFBOARD: u32 = 6;
/// AUTO: its sub modes are LOITER (Hold), LAND, RTL, ...
pub const MAIN_MODE_AUTO: u32 = 4;
/// Hold is AUTO / LOITER: a position hold that needs no radio (POSCTL does).
pub const SUB_MODE_AUTO_LOITER: u32 = 3;
/// AUTO / LAND: PX4 lands where it is and disarms on the ground.
pub const SUB_MODE_AUTO_LAND: u32 = 6;

/// The name of a PX4 `custom_mode` (`px4_custom_mode.h`), e.g. `POSCTL` or `AUTO.LOITER`.
pub fn mode_name(custom_mode: u32) -> String {
    let (main, sub) = ((custom_mode >> 16) & 0xff, (custom_mode >> 24) & 0xff);
    let main_name = match main {
        1 => "MANUAL",
        2 => "ALTCTL",
        3 => "POSCTL",
        4 => "AUTO",
        5 => "ACRO",
        6 => "OFFBOARD",
        7 => "STABILIZED",
        8 => "RATTITUDE",
        _ => return format!("mode {main}.{sub}"),
    };
    if main != MAIN_MODE_AUTO {
        return main_name.to_string();
    }
    let sub_name = match sub {
        1 => "READY",
        2 => "TAKEOFF",
        3 => "LOITER",
        4 => "MISSION",
        5 => "RTL",
        6 => "LAND",
        8 => "FOLLOW_TARGET",
        9 => "PRECLAND",
        _ => return format!("AUTO.{sub}"),
    };
    format!("AUTO.{sub_name}")
}

/// What the vehicle's newest heartbeat says about it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Status {
    /// PX4's `custom_mode` (main and sub mode).
    pub custom_mode: u32,
    /// The SAFETY_ARMED bit of `base_mode`.
    pub armed: bool,
    /// MAV_STATE: PX4 says CRITICAL while a failsafe of its own is active, EMERGENCY when it
    /// terminates the flight.
    pub system_status: MavState,
}

impl Status {
    /// From a heartbeat.
    pub fn of(h: &HEARTBEAT_DATA) -> Self {
        Self {
            custom_mode: h.custom_mode,
            armed: h.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
            system_status: h.system_status,
        }
    }

    /// In offboard mode.
    pub fn offboard(&self) -> bool {
        (self.custom_mode >> 16) & 0xff == MAIN_MODE_OFFBOARD
    }

    /// In Hold (AUTO.LOITER).
    pub fn holding(&self) -> bool {
        self.custom_mode >> 16 == MAIN_MODE_AUTO | SUB_MODE_AUTO_LOITER << 8
    }
}

impl std::fmt::Display for Status {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let status = format!("{:?}", self.system_status);
        write!(
            f,
            "{}, {}, {}",
            mode_name(self.custom_mode),
            if self.armed { "armed" } else { "disarmed" },
            status.strip_prefix("MAV_STATE_").unwrap_or(&status)
        )
    }
}

/// Why the vehicle no longer flies the bridge's set-points.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Fault {
    /// The vehicle switched out of offboard.
    #[error(
        "the vehicle left offboard: it is in {now}{cause}; the bridge does not take it back (a pilot's or \
         the vehicle's decision)"
    )]
    LeftOffboard {
        /// What the heartbeat shows now.
        now: Status,
        /// Why, as far as the bridge can tell (its own silence, or nothing known).
        cause: String,
    },
    /// The vehicle disarmed (it landed and disarmed itself, or was disarmed).
    #[error("the vehicle disarmed: it is {now}")]
    Disarmed {
        /// What the heartbeat shows now.
        now: Status,
    },
    /// The vehicle runs a failsafe of its own (PX4: CRITICAL), or terminates (EMERGENCY).
    #[error("the vehicle reports a failsafe of its own: it is {now}")]
    VehicleFailsafe {
        /// What the heartbeat shows now.
        now: Status,
    },
    /// The vehicle's attitude is beyond anything the bridge commands: it is tumbling.
    #[error(
        "the vehicle is tumbling: roll {roll_rad:.2} rad, pitch {pitch_rad:.2} rad (the bridge commands at most {limit_rad:.2})"
    )]
    Tumbling {
        /// Its roll.
        roll_rad: f64,
        /// Its pitch.
        pitch_rad: f64,
        /// The tilt limit the bridge commands within.
        limit_rad: f64,
    },
}

/// What the bridge needs of a vehicle it flies: offboard, armed, no failsafe of its own.
/// `silent_for` is how long the bridge itself had sent nothing when the mode changed, and
/// `offboard_loss` the vehicle's COM_OF_LOSS_T if known: together they say whether the bridge's
/// own silence is the cause.
pub fn check(now: &Status, silent_for: Option<Duration>, offboard_loss: Option<Duration>) -> Option<Fault> {
    if !now.armed {
        return Some(Fault::Disarmed { now: *now });
    }
    if !now.offboard() {
        let cause = match (silent_for, offboard_loss) {
            (Some(silent), Some(limit)) if silent > limit => format!(
                " after the bridge sent nothing for {:.2} s (COM_OF_LOSS_T {:.2} s: its offboard-loss action)",
                silent.as_secs_f64(),
                limit.as_secs_f64()
            ),
            _ => " (its offboard-loss action after COM_OF_LOSS_T without set-points, a failsafe, or a pilot's or \
                  ground station's switch)"
                .to_string(),
        };
        return Some(Fault::LeftOffboard { now: *now, cause });
    }
    if matches!(now.system_status, MavState::MAV_STATE_CRITICAL | MavState::MAV_STATE_EMERGENCY) {
        return Some(Fault::VehicleFailsafe { now: *now });
    }
    None
}

/// A vehicle tilted past twice the tilt limit the bridge commands within (and at least 1 rad) is
/// out of control: no set-point the bridge sends asks for it.
pub fn tumbling(roll_rad: f64, pitch_rad: f64, limit_rad: f64) -> Option<Fault> {
    let bound = (2.0 * limit_rad).max(1.0);
    (roll_rad.abs() > bound || pitch_rad.abs() > bound || !roll_rad.is_finite() || !pitch_rad.is_finite())
        .then_some(Fault::Tumbling { roll_rad, pitch_rad, limit_rad })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn status(main: u32, sub: u32, armed: bool, system_status: MavState) -> Status {
        Status { custom_mode: (main << 16) | (sub << 24), armed, system_status }
    }

    #[test]
    fn modes_have_px4s_names() {
        assert_eq!(mode_name(6 << 16), "OFFBOARD");
        assert_eq!(mode_name(3 << 16), "POSCTL");
        assert_eq!(mode_name((4 << 16) | (3 << 24)), "AUTO.LOITER");
        assert_eq!(mode_name((4 << 16) | (6 << 24)), "AUTO.LAND");
        assert_eq!(mode_name(77 << 16), "mode 77.0");
        let s = status(4, 3, false, MavState::MAV_STATE_STANDBY);
        assert_eq!(s.to_string(), "AUTO.LOITER, disarmed, STANDBY");
        assert!(s.holding() && !s.offboard());
    }

    #[test]
    fn every_way_out_of_the_bridges_hands_is_a_fault_with_its_cause() {
        let flying = status(6, 0, true, MavState::MAV_STATE_ACTIVE);
        assert_eq!(check(&flying, None, None), None);
        let disarmed = status(6, 0, false, MavState::MAV_STATE_STANDBY);
        assert!(matches!(check(&disarmed, None, None), Some(Fault::Disarmed { .. })));
        let position = status(3, 0, true, MavState::MAV_STATE_ACTIVE);
        let ours =
            check(&position, Some(Duration::from_millis(620)), Some(Duration::from_millis(300))).unwrap();
        assert!(
            ours.to_string().contains("after the bridge sent nothing for 0.62 s (COM_OF_LOSS_T 0.30 s"),
            "{ours}"
        );
        let theirs =
            check(&position, Some(Duration::from_millis(10)), Some(Duration::from_millis(300))).unwrap();
        assert!(theirs.to_string().contains("POSCTL") && theirs.to_string().contains("pilot"), "{theirs}");
        let critical = status(6, 0, true, MavState::MAV_STATE_CRITICAL);
        assert!(matches!(check(&critical, None, None), Some(Fault::VehicleFailsafe { .. })));
    }

    #[test]
    fn a_tilt_past_twice_the_limit_is_a_tumble() {
        assert_eq!(tumbling(0.5, -0.6, 0.6), None);
        assert!(tumbling(0.1, 1.3, 0.6).is_some());
        assert!(tumbling(f64::NAN, 0.0, 0.6).is_some());
        assert_eq!(tumbling(0.9, 0.0, 0.3), None, "at least 1 rad");
    }
}
