//! The channels of a recording: one per publish-subscribe service of the pipeline, plus the
//! recorder's own gap log.
//!
//! Request-response services (reset, gains) cannot be recorded: iceoryx2 delivers a request to
//! one server and its response to one client, and a third party sees neither. Their effects are
//! recorded all the same: a reset shows as the plant's loop stats (published at every reset
//! request) and as sample 0 of the next iteration; accepted gains show on `/current_gains`.
//! The recorder's own progress (for lockstep pacing) is not recorded: the file is its progress.

use crate::json::{GapEvent, Record};
use crate::scene::{FrameTransform, SceneUpdate};
use crate::timebase::SampleTime;
use rlilc_contract::gaps::GapRule;
use rlilc_contract::wire::*;
use serde_json::Value;

/// A channel of a recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Topic {
    /// `/state`: the plant's state samples.
    State,
    /// `/command`: the controller's commands.
    Command,
    /// `/tracking`: the controller's reference and error, one per command.
    Tracking,
    /// `/loop_stats`: the plant's loop timing at iteration boundaries.
    LoopStats,
    /// `/iteration_report`: the controller's metrics per iteration.
    IterationReport,
    /// `/current_gains`: the ILC gains in force.
    CurrentGains,
    /// `/learner_progress`: the learner's evaluations.
    LearnerProgress,
    /// `/transforms`: Foxglove's frame tree and the vehicle's pose ([`crate::scene`]), made from
    /// `/state`.
    Transforms,
    /// `/scene`: the reference path and each iteration's flown path as Foxglove lines.
    Scene,
    /// `/recorder/gaps`: every break in another channel's sequence.
    Gaps,
}

impl Topic {
    /// Every channel, in the order they are declared in a recording.
    pub const ALL: [Topic; 10] = [
        Topic::State,
        Topic::Command,
        Topic::Tracking,
        Topic::LoopStats,
        Topic::IterationReport,
        Topic::CurrentGains,
        Topic::LearnerProgress,
        Topic::Transforms,
        Topic::Scene,
        Topic::Gaps,
    ];

    /// The MCAP topic.
    pub fn name(self) -> &'static str {
        match self {
            Topic::State => "/state",
            Topic::Command => "/command",
            Topic::Tracking => "/tracking",
            Topic::LoopStats => "/loop_stats",
            Topic::IterationReport => "/iteration_report",
            Topic::CurrentGains => "/current_gains",
            Topic::LearnerProgress => "/learner_progress",
            Topic::Transforms => "/transforms",
            Topic::Scene => "/scene",
            Topic::Gaps => "/recorder/gaps",
        }
    }

    /// The channel of this topic for a vehicle of a fleet (`/quad1/state`); `None` is one
    /// vehicle's, [`Topic::name`]. The gap log is one for a whole fleet.
    pub fn channel(self, fleet_vehicle: Option<&str>) -> String {
        match fleet_vehicle {
            Some(vehicle) if self != Topic::Gaps => format!("/{vehicle}{}", self.name()),
            _ => self.name().to_string(),
        }
    }

    /// The topic of an MCAP channel name, if it is one of ours.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.name() == name)
    }

    /// The pipeline service it records (`rlilc/v1/<vehicle>/<service>`); none for the gap log
    /// and the 3D scene's channels, which the recorder makes itself.
    pub fn service(self) -> Option<&'static str> {
        Some(match self {
            Topic::State => "state",
            Topic::Command => "command",
            Topic::Tracking => "tracking",
            Topic::LoopStats => "loop_stats",
            Topic::IterationReport => "iteration_report",
            Topic::CurrentGains => "current_gains",
            Topic::LearnerProgress => "learner_progress",
            Topic::Transforms | Topic::Scene | Topic::Gaps => return None,
        })
    }

    /// Name of the channel's schema (the wire `type_name`).
    pub fn schema_name(self) -> &'static str {
        match self {
            Topic::State => State::type_name(),
            Topic::Command => Command::type_name(),
            Topic::Tracking => Tracking::type_name(),
            Topic::LoopStats => LoopStats::type_name(),
            Topic::IterationReport => IterationReport::type_name(),
            Topic::CurrentGains => CurrentGains::type_name(),
            Topic::LearnerProgress => LearnerProgress::type_name(),
            Topic::Transforms => FrameTransform::type_name(),
            Topic::Scene => SceneUpdate::type_name(),
            Topic::Gaps => GapEvent::type_name(),
        }
    }

    /// The channel's JSON Schema.
    pub fn schema(self) -> Value {
        match self {
            Topic::State => State::schema(),
            Topic::Command => Command::schema(),
            Topic::Tracking => Tracking::schema(),
            Topic::LoopStats => LoopStats::schema(),
            Topic::IterationReport => IterationReport::schema(),
            Topic::CurrentGains => CurrentGains::schema(),
            Topic::LearnerProgress => LearnerProgress::schema(),
            Topic::Transforms => FrameTransform::schema(),
            Topic::Scene => SceneUpdate::schema(),
            Topic::Gaps => GapEvent::schema(),
        }
    }

    /// How the channel's sequence is checked.
    pub fn rule(self) -> GapRule {
        match self {
            Topic::State | Topic::Command | Topic::Tracking => GapRule::Consecutive,
            // One report per iteration; a repeat means the controller restarted and flies the
            // iteration again, which the tracker counts as a restart.
            Topic::IterationReport => GapRule::Consecutive,
            Topic::LoopStats => GapRule::NonDecreasing,
            Topic::CurrentGains | Topic::LearnerProgress | Topic::Transforms | Topic::Scene | Topic::Gaps => {
                GapRule::Unchecked
            }
        }
    }

    /// True for the channels of Foxglove's 3D view, made from the recorded states (a view of
    /// `/state`, not data of their own: `rlilc export csv` leaves them out).
    pub fn is_scene(self) -> bool {
        matches!(self, Topic::Transforms | Topic::Scene)
    }

    /// Position in [`Topic::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }
}

/// A message type recorded on one channel.
pub trait Recorded: Record {
    /// Its channel.
    const TOPIC: Topic;
    /// Where it sits on the run's clock ([`crate::timebase`]): a state advances it, a command or
    /// tracking sample carries its state's time, anything else the latest state's.
    fn sample_time(&self) -> SampleTime {
        SampleTime::Latest
    }
    /// Its sequence key for gap checking (see [`Topic::rule`]).
    fn sequence_key(&self) -> Option<u64> {
        None
    }
    /// The message as a state, if it is one (the writer draws the 3D scene from states).
    fn as_state(&self) -> Option<&State> {
        None
    }
    /// The iteration new gains apply from, if the message announces it: the iteration in flight
    /// when they came is abandoned without a report, so the reports may jump to this one.
    fn gains_from_iteration(&self) -> Option<u64> {
        None
    }
}

impl Recorded for State {
    const TOPIC: Topic = Topic::State;
    fn sample_time(&self) -> SampleTime {
        SampleTime::State { seq: self.seq, published_ns: self.published_ns }
    }
    fn as_state(&self) -> Option<&State> {
        Some(self)
    }
    fn sequence_key(&self) -> Option<u64> {
        Some(self.seq)
    }
}

impl Recorded for Command {
    const TOPIC: Topic = Topic::Command;
    fn sample_time(&self) -> SampleTime {
        SampleTime::Answers { state_seq: self.state_seq, published_ns: Some(self.published_ns) }
    }
    fn sequence_key(&self) -> Option<u64> {
        Some(self.seq)
    }
}

impl Recorded for Tracking {
    const TOPIC: Topic = Topic::Tracking;
    fn sample_time(&self) -> SampleTime {
        SampleTime::Answers { state_seq: self.state_seq, published_ns: None }
    }
    fn sequence_key(&self) -> Option<u64> {
        Some(self.command_seq)
    }
}

impl Recorded for LoopStats {
    const TOPIC: Topic = Topic::LoopStats;
    fn sequence_key(&self) -> Option<u64> {
        Some(self.iteration.into())
    }
}

impl Recorded for IterationReport {
    const TOPIC: Topic = Topic::IterationReport;
    fn sequence_key(&self) -> Option<u64> {
        Some(self.iteration.into())
    }
}

impl Recorded for CurrentGains {
    const TOPIC: Topic = Topic::CurrentGains;
    fn gains_from_iteration(&self) -> Option<u64> {
        Some(self.from_iteration.into())
    }
}

impl Recorded for LearnerProgress {
    const TOPIC: Topic = Topic::LearnerProgress;
}

impl Recorded for FrameTransform {
    const TOPIC: Topic = Topic::Transforms;
}

impl Recorded for SceneUpdate {
    const TOPIC: Topic = Topic::Scene;
}

impl Recorded for GapEvent {
    const TOPIC: Topic = Topic::Gaps;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topics_are_distinct_and_found_by_name() {
        for (i, t) in Topic::ALL.into_iter().enumerate() {
            assert_eq!(t.index(), i);
            assert_eq!(Topic::from_name(t.name()), Some(t));
            assert_eq!(t.schema()["title"], t.schema_name());
        }
        assert_eq!(Topic::from_name("/nope"), None);
    }

    #[test]
    fn every_pub_sub_service_of_the_contract_is_recorded() {
        // The contract's service list minus request-response (unobservable), events (no data)
        // and the recorder's own progress.
        let endpoint = rlilc_contract::services::Endpoint::default();
        let unrecordable = ["reset", "gains", "wake_controller", "wake_plant", "recorder_progress"];
        for name in rlilc_contract::services::Services::names(&endpoint) {
            let service = name.rsplit('/').next().unwrap();
            let recorded = Topic::ALL.into_iter().any(|t| t.service() == Some(service));
            assert!(recorded || unrecordable.contains(&service), "service {name} is not recorded");
        }
    }
}
