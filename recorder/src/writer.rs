//! Writing a recording: one MCAP file per run.
//!
//! Layout: the header, the run metadata (`rlilc`: versions, domain, vehicle, clock), the
//! effective scenario as the attachment `scenario.toml`, and a first chunk with every channel and
//! its JSON Schema, closed at once, so all of it survives anything; then LZ4-compressed chunks of
//! JSON messages; at a clean finish the `recorder_summary` metadata (messages, gaps, restarts per
//! channel) and MCAP's summary section (statistics, chunk and message indexes).
//!
//! Chunks are closed by the writer itself, never silently by the library, so every closed chunk
//! is also handed to the operating system at once: a chunk closes when it spans
//! [`WriterOptions::chunk_span_ns`] of receive time (40 ms by default) or holds
//! [`WriterOptions::chunk_bytes`] of JSON. A recorder killed with SIGKILL therefore loses at
//! most the open chunk; everything before it reads back.
//!
//! Times: the writer is given each message's receive time (`CLOCK_MONOTONIC`), by which it closes
//! chunks; the log and publish times it writes are the run's [`TimeBase`] (wall-clock Unix time in
//! realtime, the simulated clock in lockstep: [`crate::timebase`]).
//!
//! With each vehicle's reference ([`RunInfo::references`]) it also writes Foxglove's 3D view of
//! the states it records (`/transforms`, `/scene`: [`crate::scene`]).

use crate::channels::{Recorded, Topic};
use crate::json::GapEvent;
use crate::scene::{Scene, SceneMessage};
use crate::timebase::{RunClock, SampleTime, Stamped, TimeBase};
use mcap::records::{MessageHeader, Metadata};
use rlilc_contract::gaps::{Check, Counts, Tracker};
use rlilc_contract::trajectory::RefPoint;
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::io::{Seek, Write};

/// Message encoding of every channel (MCAP's well-known name).
pub const MESSAGE_ENCODING: &str = "json";
/// Schema encoding of every channel (MCAP's well-known name).
pub const SCHEMA_ENCODING: &str = "jsonschema";
/// MCAP header profile: none of the well-known ones (ros1, ros2) applies.
pub const PROFILE: &str = "";
/// Name of the run metadata record.
pub const RUN_METADATA: &str = "rlilc";
/// Name of the summary metadata record written at a clean finish.
pub const SUMMARY_METADATA: &str = "recorder_summary";
/// Name of the attachment holding the effective scenario.
pub const SCENARIO_ATTACHMENT: &str = "scenario.toml";

/// A recording that cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// The MCAP library or the file failed.
    #[error("write MCAP: {0}")]
    Mcap(#[from] mcap::McapError),
    /// The file failed.
    #[error("write recording: {0}")]
    Io(#[from] std::io::Error),
}

/// Chunking of a recording.
#[derive(Debug, Clone, Copy)]
pub struct WriterOptions {
    /// Close a chunk once its messages span this much receive time [ns].
    pub chunk_span_ns: u64,
    /// Close a chunk once it holds this much uncompressed data [bytes].
    pub chunk_bytes: u64,
}

impl Default for WriterOptions {
    fn default() -> Self {
        // 40 ms of data bounds what a SIGKILL can lose (four realtime periods); 1 MiB bounds a
        // chunk in lockstep, where 40 ms of log time hold thousands of samples.
        Self { chunk_span_ns: 40_000_000, chunk_bytes: 1 << 20 }
    }
}

/// What describes a run, written before any message.
#[derive(Debug, Clone, Default)]
pub struct RunInfo {
    /// The effective scenario (TOML).
    pub scenario_toml: String,
    /// Versions, endpoint, clock and the like (key -> value).
    pub metadata: BTreeMap<String, String>,
    /// When the recording started [ns, `CLOCK_MONOTONIC`].
    pub started_ns: u64,
    /// A fleet's vehicles, each with its own scenario (TOML), in fleet order: their channels are
    /// `/<vehicle>/state` and so on, their scenarios the attachments `<vehicle>/scenario.toml`.
    /// Empty for one vehicle, whose channels are `/state` and so on.
    pub fleet: Vec<(String, String)>,
    /// How log and publish times are made ([`crate::timebase`]).
    pub time_base: TimeBase,
    /// Each vehicle's reference at every sample of an iteration, in fleet order, for the 3D
    /// scene ([`crate::scene`]); a vehicle without one gets no scene.
    pub references: Vec<Vec<RefPoint>>,
}

/// Per-channel counts of a finished recording.
#[derive(Debug, Clone, Default)]
pub struct Totals {
    /// Counts per vehicle and channel, each indexed like [`Topic::ALL`] (the gap log is the
    /// first vehicle's: a fleet has one).
    pub vehicles: Vec<[Counts; Topic::ALL.len()]>,
    /// Each vehicle's id in a fleet; one `None` for one vehicle (see [`Topic::channel`]).
    pub fleet: Vec<Option<String>>,
    /// Chunks written.
    pub chunks: u64,
}

impl Totals {
    /// Counts of one channel, summed over the vehicles.
    pub fn get(&self, topic: Topic) -> Counts {
        let mut sum = Counts::default();
        for c in self.vehicles.iter().map(|v| &v[topic.index()]) {
            sum.messages += c.messages;
            sum.gaps += c.gaps;
            sum.missing += c.missing;
            sum.restarts += c.restarts;
            sum.first_key = sum.first_key.or(c.first_key);
            sum.last_key = c.last_key.or(sum.last_key);
        }
        sum
    }
    /// Gaps over all channels.
    pub fn gaps(&self) -> u64 {
        self.vehicles.iter().flatten().map(|c| c.gaps).sum()
    }
    /// Samples missing over all channels.
    pub fn missing(&self) -> u64 {
        self.vehicles.iter().flatten().map(|c| c.missing).sum()
    }
    /// Messages over all channels except the gap log.
    pub fn messages(&self) -> u64 {
        Topic::ALL.into_iter().filter(|t| *t != Topic::Gaps).map(|t| self.get(t).messages).sum()
    }
}

/// Writes one recording.
pub struct RecordingWriter<W: Write + Seek> {
    mcap: mcap::Writer<W>,
    /// Per vehicle: the MCAP channel of each topic (one gap log for all).
    channel_ids: Vec<[u16; Topic::ALL.len()]>,
    /// Per vehicle: its id in a fleet ([`Totals::fleet`]).
    vehicles: Vec<Option<String>>,
    /// Sequence checks per vehicle and topic, one per publisher seen on it, each sequence
    /// checked on its own: a second sender's messages (a foreign commander, a plant restarted
    /// before its predecessor left) cannot show as gaps in the first's.
    trackers: Vec<Vec<Vec<(u128, Tracker)>>>,
    /// Per vehicle, the iterations new gains applied from ([`Recorded::gains_from_iteration`]):
    /// its iteration reports may jump to them.
    gains_from: Vec<std::collections::BTreeSet<u64>>,
    /// Per-channel message counter, the MCAP `sequence` of channels without their own.
    counters: Vec<[u32; Topic::ALL.len()]>,
    /// Per vehicle: its clock (log and publish times) and its 3D scene, if it has a reference.
    clocks: Vec<RunClock>,
    scenes: Vec<Option<Scene>>,
    /// What a state added to the scene, reused.
    scene_out: Vec<SceneMessage>,
    options: WriterOptions,
    buf: Vec<u8>,
    /// Log time of the open chunk's first message, and its uncompressed size.
    chunk_first_ns: Option<u64>,
    chunk_size: u64,
    chunks: u64,
}

impl<W: Write + Seek> std::fmt::Debug for RecordingWriter<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordingWriter").field("chunks", &self.chunks).finish_non_exhaustive()
    }
}

impl<W: Write + Seek> RecordingWriter<W> {
    /// Starts a recording on `out`: header, run metadata, scenario, channels.
    pub fn create(out: W, run: &RunInfo, options: WriterOptions) -> Result<Self, WriteError> {
        let mut mcap = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Lz4))
            .profile(PROFILE)
            .library(format!("rlilc-recorder/{} {}", env!("CARGO_PKG_VERSION"), mcap::LIBRARY_IDENTIFIER))
            // Chunks are closed here, by span or size, and flushed at once (see the module doc).
            .chunk_size(None)
            .create(out)?;
        mcap.write_metadata(&Metadata { name: RUN_METADATA.into(), metadata: run.metadata.clone() })?;
        let started = RunClock::new(run.time_base).at(run.started_ns, SampleTime::Latest).log_ns;
        mcap.attach(&mcap::Attachment {
            log_time: started,
            create_time: started,
            name: SCENARIO_ATTACHMENT.into(),
            media_type: "application/toml".into(),
            data: Cow::Borrowed(run.scenario_toml.as_bytes()),
        })?;
        for (vehicle, scenario_toml) in &run.fleet {
            mcap.attach(&mcap::Attachment {
                log_time: started,
                create_time: started,
                name: format!("{vehicle}/{SCENARIO_ATTACHMENT}"),
                media_type: "application/toml".into(),
                data: Cow::Borrowed(scenario_toml.as_bytes()),
            })?;
        }
        let vehicles: Vec<Option<&str>> = match run.fleet.as_slice() {
            [] => vec![None],
            fleet => fleet.iter().map(|(vehicle, _)| Some(vehicle.as_str())).collect(),
        };
        let mut schema_ids = [0; Topic::ALL.len()];
        for topic in Topic::ALL {
            let schema = serde_json::to_vec(&topic.schema()).expect("a schema serializes");
            schema_ids[topic.index()] = mcap.add_schema(topic.schema_name(), SCHEMA_ENCODING, &schema)?;
        }
        let mut channel_ids = vec![[0; Topic::ALL.len()]; vehicles.len()];
        for (k, vehicle) in vehicles.iter().enumerate() {
            for topic in Topic::ALL {
                if topic == Topic::Gaps && k > 0 {
                    channel_ids[k][topic.index()] = channel_ids[0][topic.index()];
                    continue;
                }
                let mut metadata = BTreeMap::new();
                if let Some(service) = topic.service() {
                    metadata.insert("service".to_string(), service.to_string());
                }
                if !run.fleet.is_empty() && topic != Topic::Gaps {
                    metadata.insert("vehicle".to_string(), run.fleet[k].0.clone());
                }
                metadata.insert("sequence_check".to_string(), format!("{:?}", topic.rule()).to_lowercase());
                let name = topic.channel(*vehicle);
                channel_ids[k][topic.index()] =
                    mcap.add_channel(schema_ids[topic.index()], &name, MESSAGE_ENCODING, &metadata)?;
            }
        }
        // The library puts schemas and channels in a chunk; close it, so the file so far is
        // readable on its own, whatever happens next.
        mcap.flush()?;
        Ok(Self {
            mcap,
            channel_ids,
            trackers: vehicles.iter().map(|_| Topic::ALL.into_iter().map(|_| Vec::new()).collect()).collect(),
            gains_from: vehicles.iter().map(|_| Default::default()).collect(),
            counters: vec![[0; Topic::ALL.len()]; vehicles.len()],
            clocks: vec![RunClock::new(run.time_base); vehicles.len()],
            scenes: (0..vehicles.len())
                .map(|k| run.references.get(k).map(|reference| Scene::new(reference, vehicles[k])))
                .collect(),
            scene_out: Vec::new(),
            vehicles: vehicles.iter().map(|v| v.map(str::to_string)).collect(),
            options,
            buf: Vec::with_capacity(2048),
            chunk_first_ns: None,
            chunk_size: 0,
            chunks: 1,
        })
    }

    /// Records a message taken off the wire at `received_ns` (`CLOCK_MONOTONIC`; its log time is
    /// the run's [`TimeBase`]'s). A break in the channel's sequence is also recorded on
    /// `/recorder/gaps` and returned.
    pub fn write<R: Recorded>(
        &mut self,
        received_ns: u64,
        message: &R,
    ) -> Result<Option<GapEvent>, WriteError> {
        self.write_from(received_ns, message, 0)
    }

    /// [`Self::write`] for a message from the publisher with iceoryx2 id `publisher`. A
    /// publisher new to a channel that had one before (a restarted plant, a second sender) is
    /// recorded as a restart.
    pub fn write_from<R: Recorded>(
        &mut self,
        received_ns: u64,
        message: &R,
        publisher: u128,
    ) -> Result<Option<GapEvent>, WriteError> {
        self.write_vehicle(0, received_ns, message, publisher)
    }

    /// [`Self::write_from`] for a message of the fleet's vehicle number `vehicle` (0-based, in
    /// the order of [`RunInfo::fleet`]; out of range is the last).
    pub fn write_vehicle<R: Recorded>(
        &mut self,
        vehicle: usize,
        received_ns: u64,
        message: &R,
        publisher: u128,
    ) -> Result<Option<GapEvent>, WriteError> {
        let vehicle = vehicle.min(self.vehicles.len() - 1);
        let topic = R::TOPIC;
        let key = message.sequence_key();
        if let Some(from) = message.gains_from_iteration() {
            self.gains_from[vehicle].insert(from);
        }
        let check = self.observe(vehicle, topic, publisher, key);
        let stamped = self.clocks[vehicle].stamp(received_ns, message);
        self.append(vehicle, received_ns, stamped, message, key)?;
        if let Some(state) = message.as_state() {
            self.draw(vehicle, received_ns, stamped.log_ns, state)?;
        }
        let channel = || topic.channel(self.vehicles[vehicle].as_deref());
        let event = match check {
            Check::First | Check::InOrder => None,
            Check::Gap { expected, received, missing } => {
                Some(GapEvent { topic: channel(), kind: "gap".into(), expected, received, missing })
            }
            Check::Restart { expected, received } => {
                Some(GapEvent { topic: channel(), kind: "restart".into(), expected, received, missing: 0 })
            }
        };
        if let Some(e) = &event {
            self.observe(0, Topic::Gaps, 0, None);
            let at = Stamped { log_ns: stamped.log_ns, publish_ns: stamped.log_ns };
            self.append(0, received_ns, at, e, None)?;
        }
        Ok(event)
    }

    /// Writes what `state` adds to `vehicle`'s 3D scene, at the state's log time.
    fn draw(
        &mut self,
        vehicle: usize,
        received_ns: u64,
        log_ns: u64,
        state: &rlilc_contract::wire::State,
    ) -> Result<(), WriteError> {
        let Some(scene) = &mut self.scenes[vehicle] else { return Ok(()) };
        let mut out = std::mem::take(&mut self.scene_out);
        scene.on_state(state, log_ns, &mut out);
        let at = Stamped { log_ns, publish_ns: log_ns };
        let written = out.drain(..).try_for_each(|m| match m {
            SceneMessage::Transform(t) => {
                self.observe(vehicle, Topic::Transforms, 0, None);
                self.append(vehicle, received_ns, at, &t, None)
            }
            SceneMessage::Update(u) => {
                self.observe(vehicle, Topic::Scene, 0, None);
                self.append(vehicle, received_ns, at, &u, None)
            }
        });
        self.scene_out = out;
        written
    }

    /// Checks `key` against the sequence of `publisher` on `vehicle`'s `topic`.
    fn observe(&mut self, vehicle: usize, topic: Topic, publisher: u128, key: Option<u64>) -> Check {
        let trackers = &mut self.trackers[vehicle][topic.index()];
        let gains_from = &self.gains_from[vehicle];
        let may_jump_to = |k: u64| topic == Topic::IterationReport && gains_from.contains(&k);
        if let Some((_, tracker)) = trackers.iter_mut().find(|(p, _)| *p == publisher) {
            return tracker.observe_allowing(key, may_jump_to);
        }
        let before = trackers.last().and_then(|(_, t)| t.counts().last_key);
        let mut tracker = Tracker::new(topic.rule());
        tracker.observe(key);
        trackers.push((publisher, tracker));
        match (before, key) {
            (Some(last), Some(received)) => Check::Restart { expected: last + 1, received },
            _ => Check::First,
        }
    }

    /// Writes one message at `at`; `received_ns` (`CLOCK_MONOTONIC`) times the chunks.
    fn append<R: Recorded>(
        &mut self,
        vehicle: usize,
        received_ns: u64,
        at: Stamped,
        message: &R,
        key: Option<u64>,
    ) -> Result<(), WriteError> {
        let i = R::TOPIC.index();
        let counter = &mut self.counters[vehicle][i];
        *counter = counter.wrapping_add(1);
        let counter = *counter;
        self.buf.clear();
        message.encode(&mut self.buf);
        let header = MessageHeader {
            channel_id: self.channel_ids[vehicle][i],
            // MCAP's sequence is 32 bits: the low bits of the wire's own sequence where there is one.
            sequence: key.map(|k| k as u32).unwrap_or(counter),
            log_time: at.log_ns,
            publish_time: at.publish_ns,
        };
        self.mcap.write_to_known_channel(&header, &self.buf)?;
        // Message record: opcode, length, header (22 bytes), data.
        self.chunk_size += 9 + 22 + self.buf.len() as u64;
        let first = *self.chunk_first_ns.get_or_insert(received_ns);
        if self.chunk_size >= self.options.chunk_bytes
            || received_ns.saturating_sub(first) >= self.options.chunk_span_ns
        {
            self.close_chunk()?;
        }
        Ok(())
    }

    /// Closes the open chunk if it is older than the span at `now_ns`: call it when no message
    /// came for a while, so a quiet pipeline's last messages reach the disk too.
    pub fn tick(&mut self, now_ns: u64) -> Result<(), WriteError> {
        match self.chunk_first_ns {
            Some(first) if now_ns.saturating_sub(first) >= self.options.chunk_span_ns => self.close_chunk(),
            _ => Ok(()),
        }
    }

    /// Closes the open chunk and hands it to the operating system.
    pub fn close_chunk(&mut self) -> Result<(), WriteError> {
        if self.chunk_first_ns.take().is_some() {
            self.mcap.flush()?;
            self.chunks += 1;
            self.chunk_size = 0;
        }
        Ok(())
    }

    /// The counts so far.
    pub fn totals(&self) -> Totals {
        let mut totals = Totals {
            vehicles: vec![Default::default(); self.vehicles.len()],
            fleet: self.vehicles.clone(),
            chunks: self.chunks,
        };
        for (counts, vehicle) in totals.vehicles.iter_mut().zip(&self.trackers) {
            for (slot, trackers) in counts.iter_mut().zip(vehicle) {
                for (k, (_, tracker)) in trackers.iter().enumerate() {
                    let c = tracker.counts();
                    slot.messages += c.messages;
                    slot.gaps += c.gaps;
                    slot.missing += c.missing;
                    // Every publisher after the first is a restart (or a second sender).
                    slot.restarts += c.restarts + (k > 0) as u64;
                    slot.first_key = slot.first_key.or(c.first_key);
                    slot.last_key = c.last_key.or(slot.last_key);
                }
            }
        }
        totals
    }

    /// Finishes the file: the last chunk, the summary metadata (`ended`: how the recording
    /// ended, e.g. "SIGTERM"), MCAP's summary section and footer. Returns the output and the
    /// totals.
    pub fn finish(mut self, ended: &str) -> Result<(W, Totals), WriteError> {
        self.close_chunk()?;
        let totals = self.totals();
        self.mcap.write_metadata(&Metadata {
            name: SUMMARY_METADATA.into(),
            metadata: summary_metadata(&totals, ended),
        })?;
        self.mcap.finish()?;
        Ok((self.mcap.into_inner(), totals))
    }
}

/// The `recorder_summary` metadata: `<channel>.messages`, `.gaps`, `.missing`, `.restarts`,
/// `.first`, `.last` per channel, and the totals.
pub fn summary_metadata(totals: &Totals, ended: &str) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    let channels =
        totals.fleet.iter().zip(&totals.vehicles).enumerate().flat_map(|(k, (vehicle, counts))| {
            Topic::ALL
                .into_iter()
                .filter(move |t| k == 0 || *t != Topic::Gaps)
                .map(move |t| (t.channel(vehicle.as_deref()), t, &counts[t.index()]))
        });
    for (t, topic, c) in channels {
        m.insert(format!("{t}.messages"), c.messages.to_string());
        if topic.rule() != rlilc_contract::gaps::GapRule::Unchecked {
            m.insert(format!("{t}.gaps"), c.gaps.to_string());
            m.insert(format!("{t}.missing"), c.missing.to_string());
            m.insert(format!("{t}.restarts"), c.restarts.to_string());
            if let (Some(first), Some(last)) = (c.first_key, c.last_key) {
                m.insert(format!("{t}.first"), first.to_string());
                m.insert(format!("{t}.last"), last.to_string());
            }
        }
    }
    m.insert("gaps".into(), totals.gaps().to_string());
    m.insert("missing".into(), totals.missing().to_string());
    m.insert("messages".into(), totals.messages().to_string());
    m.insert("chunks".into(), totals.chunks.to_string());
    m.insert("ended".into(), ended.into());
    m
}
