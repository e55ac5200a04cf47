//! What crosses the link and under which Zenoh keys.
//!
//! Data keys are the iceoryx2 service names (`rlilc/v1/<vehicle>/<service>`), so a plain Zenoh
//! subscriber (Python `eclipse-zenoh`, `z_sub`) sees the same names, and each payload is the
//! wire type's bytes (`rlilc_contract::layout::to_bytes`; `docs/PLANT_CONTRACT.md` gives the
//! layouts). Each sample carries a [`Stamp`] as its attachment.

use rlilc_contract::services::{self, Endpoint};

/// The streams the vehicle sends to the ground: everything its plant and controller publish
/// that the recorder, the learner and the live view read. The reset service and the wake-up
/// events stay on the vehicle (the loop's own); the recorder's progress and the learner's
/// progress stay on the ground (their publishers are there). The ground's dispatch matches on
/// this exhaustively, so a stream added here is a compile error there until it is published.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Downlink {
    /// `state`, 100 Hz.
    State,
    /// `command`, one per state.
    Command,
    /// `loop_stats`, per iteration and at the end of the run.
    LoopStats,
    /// `iteration_report`, per iteration.
    IterationReport,
    /// `current_gains`, on each change.
    CurrentGains,
    /// `tracking`, one per command: the controller's reference and error.
    Tracking,
}

impl Downlink {
    /// Every downlink stream.
    pub const ALL: [Downlink; 6] = [
        Self::State,
        Self::Command,
        Self::LoopStats,
        Self::IterationReport,
        Self::CurrentGains,
        Self::Tracking,
    ];

    /// Its service name (the last segment of the key).
    pub fn service(self) -> &'static str {
        match self {
            Self::State => services::STATE.0,
            Self::Command => services::COMMAND.0,
            Self::LoopStats => services::LOOP_STATS.0,
            Self::IterationReport => services::ITERATION_REPORT.0,
            Self::CurrentGains => services::CURRENT_GAINS.0,
            Self::Tracking => services::TRACKING.0,
        }
    }

    /// The stream a data key belongs to, by its last segment; `None` for any other key.
    pub fn of_key(key: &str) -> Option<Self> {
        let service = key.rsplit('/').next()?;
        Self::ALL.into_iter().find(|d| d.service() == service)
    }
}

/// The key of a vehicle's service.
pub fn data(endpoint: &Endpoint, service: &str) -> String {
    endpoint.service_name(service)
}

/// One selector for every downlink key of a vehicle (its gains key matches too, but carries no
/// samples: only queries).
pub fn downlink_selector(endpoint: &Endpoint) -> String {
    endpoint.service_name("*")
}

/// The key of the gains queryable (the vehicle answers, the ground asks).
pub fn gains(endpoint: &Endpoint) -> String {
    endpoint.service_name(services::GAINS)
}

/// The liveliness token a side holds for a vehicle while its link process runs.
pub fn presence(endpoint: &Endpoint, side: crate::Side) -> String {
    endpoint.service_name(&format!("link/{}", side.name()))
}

/// What the vehicle side attaches to each sample, 16 bytes little-endian.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stamp {
    /// When the vehicle's link put the sample on Zenoh [ns since the Unix epoch].
    pub sent_unix_ns: u64,
    /// How long the sample had waited on the vehicle before that [ns]: since the plant published
    /// it, for states (`State::published_ns`); 0 for the other streams.
    pub waited_ns: u64,
}

impl Stamp {
    /// Its 16 bytes.
    pub fn to_bytes(self) -> [u8; 16] {
        let mut out = [0; 16];
        out[..8].copy_from_slice(&self.sent_unix_ns.to_le_bytes());
        out[8..].copy_from_slice(&self.waited_ns.to_le_bytes());
        out
    }

    /// From an attachment; `None` unless it is exactly 16 bytes.
    pub fn from_bytes(bytes: &[u8]) -> Option<Self> {
        let bytes: &[u8; 16] = bytes.try_into().ok()?;
        let word = |k: usize| u64::from_le_bytes(bytes[k..k + 8].try_into().expect("8 bytes"));
        Some(Self { sent_unix_ns: word(0), waited_ns: word(8) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_the_service_names_and_stamps_round_trip() {
        let quad = Endpoint { vehicle: "quad3".into(), ..Endpoint::default() };
        assert_eq!(data(&quad, "state"), "rlilc/v1/quad3/state");
        assert_eq!(Downlink::of_key(&data(&quad, "loop_stats")), Some(Downlink::LoopStats));
        assert_eq!(Downlink::of_key(&gains(&quad)), None);
        assert_eq!(Downlink::of_key(&data(&quad, "reset")), None, "the loop's own");
        assert_eq!(gains(&quad), "rlilc/v1/quad3/gains");
        assert_eq!(presence(&quad, crate::Side::Ground), "rlilc/v1/quad3/link/ground");
        let stamp = Stamp { sent_unix_ns: 1_800_000_000_123_456_789, waited_ns: 1_250_000 };
        assert_eq!(Stamp::from_bytes(&stamp.to_bytes()), Some(stamp));
        assert_eq!(Stamp::from_bytes(&[0; 15]), None);
    }
}
