//! Reading a recording back, complete or not.
//!
//! A recording that was finished (SIGINT, SIGTERM, end of run) ends in MCAP's summary section
//! and footer; one whose recorder was killed ends in the middle of a chunk. [`Recording::read`]
//! takes both: it walks the file record by record with the `mcap` crate's sans-I/O reader, keeps
//! every record up to the first one it cannot read (the truncated tail), and says how far it got.

use crate::channels::Topic;
use crate::json::{DecodeError, GapEvent, Record};
use crate::writer::{RUN_METADATA, SCENARIO_ATTACHMENT, SUMMARY_METADATA};
use mcap::records::Record as McapRecord;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use rlilc_contract::config::Scenario;
use std::collections::BTreeMap;
use std::path::Path;

/// A recording that cannot be read at all.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file cannot be read.
    #[error("read {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// Not an MCAP file (no magic, no header).
    #[error("{path} is not an MCAP file: {detail}")]
    NotMcap {
        /// The file.
        path: String,
        /// What the reader said.
        detail: String,
    },
    /// A message does not match its channel's schema.
    #[error("{topic} message {index}: {source}")]
    Decode {
        /// The channel.
        topic: &'static str,
        /// Index of the message within the channel.
        index: usize,
        /// What is wrong.
        source: DecodeError,
    },
}

/// A channel as declared in the file.
#[derive(Debug, Clone)]
pub struct ChannelInfo {
    /// The topic, e.g. `/state`.
    pub topic: String,
    /// Schema name, e.g. `rlilc::State.v1`.
    pub schema_name: String,
    /// Schema encoding (`jsonschema`).
    pub schema_encoding: String,
    /// The schema itself.
    pub schema: Vec<u8>,
    /// Message encoding (`json`).
    pub message_encoding: String,
    /// Channel metadata.
    pub metadata: BTreeMap<String, String>,
}

/// One message as stored.
#[derive(Debug, Clone)]
pub struct RawMessage {
    /// MCAP channel id.
    pub channel: u16,
    /// MCAP sequence.
    pub sequence: u32,
    /// When the recorder received it [ns].
    pub log_time: u64,
    /// When its publisher sent it [ns].
    pub publish_time: u64,
    /// The JSON.
    pub data: Vec<u8>,
}

/// A decoded message with its times.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timed<T> {
    /// When the recorder received it [ns].
    pub log_time: u64,
    /// When its publisher sent it [ns].
    pub publish_time: u64,
    /// The message.
    pub value: T,
}

/// Everything readable in a recording.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// Channels by MCAP id.
    pub channels: BTreeMap<u16, ChannelInfo>,
    /// Messages in file order.
    pub messages: Vec<RawMessage>,
    /// Metadata records by name (later records of the same name replace earlier ones).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Attachments: name -> (media type, data).
    pub attachments: BTreeMap<String, (String, Vec<u8>)>,
    /// Chunks read completely.
    pub chunks: u64,
    /// The file ends properly (summary section, footer, magic).
    pub finished: bool,
    /// Why reading stopped before the end, if it did (a killed recorder leaves a partial chunk).
    pub damage: Option<String>,
    header_seen: bool,
}

/// The most a chunk may hold uncompressed: far above the recorder's (40 ms of samples, a few
/// kB) and other tools' (a few MB), far below what would exhaust memory.
const MAX_CHUNK_BYTES: u64 = 1 << 30;

/// Why a chunk's header cannot be true, before anything is allocated for it: more than
/// [`MAX_CHUNK_BYTES`], or more than LZ4 (at most 255:1) or no compression could make of its
/// `compressed_len` bytes.
fn implausible_chunk(header: &mcap::records::ChunkHeader, compressed_len: usize) -> Option<String> {
    let claimed = header.uncompressed_size;
    let compressed = compressed_len as u64;
    let most = match header.compression.as_str() {
        "" => compressed,
        _ => compressed.saturating_mul(255).saturating_add(64),
    };
    (claimed > most.min(MAX_CHUNK_BYTES)).then(|| {
        format!(
            "it claims {claimed} bytes uncompressed from {compressed} bytes ({:?} compression)",
            header.compression
        )
    })
}

/// The records of an MCAP stream as (opcode, body), read by the `mcap` crate's sans-I/O reader
/// with `options` (whose `record_length_limit` bounds every length the stream claims).
struct RawRecords<'a> {
    unread: &'a [u8],
    reader: LinearReader,
}

impl<'a> RawRecords<'a> {
    fn new(bytes: &'a [u8], options: LinearReaderOptions) -> Self {
        RawRecords { unread: bytes, reader: LinearReader::new_with_options(options) }
    }
}

impl Iterator for RawRecords<'_> {
    type Item = Result<(u8, Vec<u8>), mcap::McapError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            match self.reader.next_event()? {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let n = need.min(self.unread.len());
                    self.reader.insert(n).copy_from_slice(&self.unread[..n]);
                    self.reader.notify_read(n);
                    self.unread = &self.unread[n..];
                }
                Ok(LinearReadEvent::Record { data, opcode }) => return Some(Ok((opcode, data.to_vec()))),
                Err(e) => return Some(Err(e)),
            }
        }
    }
}

/// Runs `f`, turning a panic into `None` without printing it (the caller reports it): the
/// `mcap` parser panics on some malformed input, which must end in an error, not a crash. Other
/// threads' panics are printed as before.
fn quiet_panics<T>(f: impl FnOnce() -> T) -> Option<T> {
    use std::cell::Cell;
    thread_local! {
        static QUIET: Cell<bool> = const { Cell::new(false) };
    }
    static HOOK: std::sync::Once = std::sync::Once::new();
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !QUIET.with(Cell::get) {
                previous(info);
            }
        }));
    });
    QUIET.with(|q| q.set(true));
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    QUIET.with(|q| q.set(false));
    result.ok()
}

impl Recording {
    /// Reads `path`.
    pub fn read(path: &Path) -> Result<Self, ReadError> {
        let bytes = std::fs::read(path)
            .map_err(|source| ReadError::Io { path: path.display().to_string(), source })?;
        Self::from_bytes(&bytes)
            .map_err(|detail| ReadError::NotMcap { path: path.display().to_string(), detail })
    }

    /// Reads a recording held in memory; `Err` only when not even the start is MCAP. Any bytes
    /// give data or an error: a chunk that claims more data than it can hold is damage (the
    /// parser would allocate what it claims), and a panic of the `mcap` parser on malformed
    /// records is caught and reported as damage too (fuzzing found some; `fuzz/`).
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, String> {
        let mut rec = Recording::default();
        let parsed = quiet_panics(|| rec.parse(bytes));
        match parsed {
            Some(result) => result?,
            None if rec.header_seen => {
                rec.damage = Some(format!(
                    "stopped after {} complete chunks: a record the MCAP parser cannot take (malformed file)",
                    rec.chunks
                ));
                rec.finished = false;
            }
            None => return Err("malformed MCAP: the parser gave up on the first records".into()),
        }
        Ok(rec)
    }

    fn parse(&mut self, bytes: &[u8]) -> Result<(), String> {
        let rec = self;
        let file = LinearReaderOptions::default()
            .with_skip_end_magic(true)
            .with_emit_chunks(true)
            .with_record_length_limit(bytes.len());
        let mut schemas: BTreeMap<u16, (String, String, Vec<u8>)> = BTreeMap::new();
        let mut any = false;
        let mut footer_seen = false;
        for record in RawRecords::new(bytes, file) {
            any = true;
            let parsed = record.and_then(|(opcode, body)| {
                let parsed = mcap::parse_record(opcode, &body)?.into_owned();
                Ok((opcode, body, parsed))
            });
            let (opcode, body, record) = match parsed {
                Ok(r) => r,
                Err(e) if !rec.header_seen => return Err(e.to_string()),
                Err(e) => {
                    rec.damage = Some(format!("stopped after {} complete chunks: {e}", rec.chunks));
                    break;
                }
            };
            match record {
                McapRecord::Header(_) => rec.header_seen = true,
                McapRecord::Chunk { header, data } => {
                    if let Some(why) = implausible_chunk(&header, data.len()) {
                        rec.damage = Some(format!("chunk {} is damaged: {why}", rec.chunks + 1));
                        break;
                    }
                    // A chunk counts only when all of it reads: its CRC covers every record. The
                    // chunk is read again as a stream of one record, so that every record inside
                    // it is bounded by the size the chunk declares (the crate's chunk reader does
                    // not bound them: a record claiming a petabyte was allocated, and aborted).
                    let chunk_stream = [&[opcode][..], &(body.len() as u64).to_le_bytes(), &body].concat();
                    let inside = LinearReaderOptions::default()
                        .with_skip_start_magic(true)
                        .with_skip_end_magic(true)
                        .with_validate_chunk_crcs(true)
                        .with_record_length_limit(header.uncompressed_size as usize);
                    let inner: Result<Vec<McapRecord<'static>>, mcap::McapError> =
                        RawRecords::new(&chunk_stream, inside)
                            .map(|r| r.and_then(|(op, body)| Ok(mcap::parse_record(op, &body)?.into_owned())))
                            .collect();
                    let inner = match inner {
                        Ok(inner) => inner,
                        Err(e) => {
                            rec.damage = Some(format!("chunk {} is damaged: {e}", rec.chunks + 1));
                            break;
                        }
                    };
                    for r in inner {
                        rec.take(r, &mut schemas);
                    }
                    rec.chunks += 1;
                }
                McapRecord::Footer(_) => footer_seen = true,
                other => rec.take(other, &mut schemas),
            }
        }
        if !any || !rec.header_seen {
            return Err("no MCAP header".into());
        }
        rec.finished = footer_seen && rec.damage.is_none();
        Ok(())
    }

    fn take(&mut self, record: McapRecord<'_>, schemas: &mut BTreeMap<u16, (String, String, Vec<u8>)>) {
        match record {
            McapRecord::Schema { header, data } => {
                schemas.insert(header.id, (header.name, header.encoding, data.into_owned()));
            }
            McapRecord::Channel(c) => {
                let (schema_name, schema_encoding, schema) =
                    schemas.get(&c.schema_id).cloned().unwrap_or_default();
                self.channels.entry(c.id).or_insert(ChannelInfo {
                    topic: c.topic,
                    schema_name,
                    schema_encoding,
                    schema,
                    message_encoding: c.message_encoding,
                    metadata: c.metadata,
                });
            }
            McapRecord::Message { header, data } => self.messages.push(RawMessage {
                channel: header.channel_id,
                sequence: header.sequence,
                log_time: header.log_time,
                publish_time: header.publish_time,
                data: data.into_owned(),
            }),
            McapRecord::Metadata(m) => {
                self.metadata.insert(m.name, m.metadata);
            }
            McapRecord::Attachment { header, data, .. } => {
                self.attachments.insert(header.name, (header.media_type, data.into_owned()));
            }
            _ => {}
        }
    }

    /// Why the file is not a complete recording, for every reader to say: damaged, or ending
    /// without its summary section (the recorder was killed or its disk filled); `None` when
    /// complete.
    pub fn incomplete(&self) -> Option<String> {
        let last_ms = |rec: &Self| {
            let (first, last) = (rec.messages.first()?.log_time, rec.messages.last()?.log_time);
            Some((last.saturating_sub(first)) as f64 / 1e6)
        };
        let held = match last_ms(self) {
            Some(ms) => format!(
                "{} messages in {} complete chunks, {ms:.0} ms of log time",
                self.messages.len(),
                self.chunks
            ),
            None => format!("no messages in {} complete chunks", self.chunks),
        };
        match (&self.damage, self.finished) {
            (_, true) => None,
            (Some(why), false) => Some(format!("{why}; it holds {held}, what came after is lost")),
            (None, false) => Some(format!(
                "it ends without its summary (the recorder was killed, or its disk filled); it holds {held}, \
                 what came after is lost"
            )),
        }
    }

    /// The MCAP channel id of `topic`, if the file declares it.
    pub fn channel_id(&self, topic: &str) -> Option<u16> {
        self.channels.iter().find(|(_, c)| c.topic == topic).map(|(id, _)| *id)
    }

    /// The raw messages of `topic`, in file order.
    pub fn raw(&self, topic: &str) -> impl Iterator<Item = &RawMessage> {
        let id = self.channel_id(topic);
        self.messages.iter().filter(move |m| Some(m.channel) == id)
    }

    /// Decodes every message of `T`'s channel (an empty list if the channel is absent).
    pub fn decode<T: Record + crate::channels::Recorded>(&self) -> Result<Vec<Timed<T>>, ReadError> {
        let topic = T::TOPIC;
        self.raw(topic.name())
            .enumerate()
            .map(|(index, m)| {
                T::from_json(&m.data)
                    .map(|value| Timed { log_time: m.log_time, publish_time: m.publish_time, value })
                    .map_err(|source| ReadError::Decode { topic: topic.name(), index, source })
            })
            .collect()
    }

    /// Number of messages on `topic`.
    pub fn count(&self, topic: Topic) -> usize {
        self.raw(topic.name()).count()
    }

    /// The run metadata (`rlilc`): versions, endpoint, clock.
    pub fn run_metadata(&self) -> Option<&BTreeMap<String, String>> {
        self.metadata.get(RUN_METADATA)
    }

    /// The recorder's final summary, present when it finished cleanly.
    pub fn summary(&self) -> Option<&BTreeMap<String, String>> {
        self.metadata.get(SUMMARY_METADATA)
    }

    /// The vehicles of a fleet's recording, in fleet order (empty for one vehicle's, whose
    /// channels are `/state` and so on).
    pub fn vehicles(&self) -> Vec<String> {
        let mut vehicles: Vec<String> = Vec::new();
        for c in self.channels.values() {
            if let Some(v) = c.metadata.get("vehicle")
                && !vehicles.contains(v)
            {
                vehicles.push(v.clone());
            }
        }
        vehicles
    }

    /// One vehicle of a fleet's recording, as if it had been recorded alone: its channels under
    /// their single-vehicle names (`/quad1/state` as `/state`), the gap log's entries of its
    /// channels, its scenario, and the recorder's counts of its channels. `None` if the file
    /// holds no such vehicle.
    pub fn vehicle(&self, vehicle: &str) -> Option<Recording> {
        let prefix = format!("/{vehicle}");
        let gaps = self.channel_id(Topic::Gaps.name());
        let channels: BTreeMap<u16, ChannelInfo> = self
            .channels
            .iter()
            .filter_map(|(id, c)| {
                let topic = if Some(*id) == gaps {
                    c.topic.clone()
                } else {
                    c.topic.strip_prefix(&prefix)?.to_string()
                };
                topic.starts_with('/').then(|| (*id, ChannelInfo { topic, ..c.clone() }))
            })
            .collect();
        if channels.len() <= 1 {
            return None;
        }
        // A gap entry is this vehicle's when it names one of its channels; it is kept under the
        // channel's single-vehicle name, encoded as the writer encodes it.
        let own = |m: &RawMessage| -> Option<RawMessage> {
            if Some(m.channel) != gaps {
                return channels.contains_key(&m.channel).then(|| m.clone());
            }
            let mut gap = GapEvent::from_json(&m.data).ok()?;
            gap.topic = gap.topic.strip_prefix(&prefix).filter(|t| t.starts_with('/'))?.to_string();
            let mut data = Vec::new();
            gap.encode(&mut data);
            Some(RawMessage { data, ..m.clone() })
        };
        let messages = self.messages.iter().filter_map(own).collect();
        let mut metadata = self.metadata.clone();
        if let Some(run) = metadata.get_mut(RUN_METADATA) {
            run.insert("vehicle".into(), vehicle.into());
        }
        if let Some(summary) = metadata.get_mut(SUMMARY_METADATA) {
            let own: BTreeMap<String, String> = summary
                .iter()
                .filter_map(|(k, v)| Some((k.strip_prefix(&prefix)?.to_string(), v.clone())))
                .collect();
            for total in ["gaps", "missing", "messages"] {
                let sum: u64 = own
                    .iter()
                    .filter(|(k, _)| k.ends_with(&format!(".{total}")))
                    .filter_map(|(_, v)| v.parse::<u64>().ok())
                    .sum();
                summary.insert(total.into(), sum.to_string());
            }
            summary.retain(|k, _| !k.starts_with('/'));
            summary.extend(own);
        }
        let mut attachments = self.attachments.clone();
        if let Some(own) = self.attachments.get(&format!("{vehicle}/{SCENARIO_ATTACHMENT}")) {
            attachments.insert(SCENARIO_ATTACHMENT.into(), own.clone());
            let seed =
                std::str::from_utf8(&own.1).ok().and_then(|t| Scenario::from_toml(t, "recording").ok());
            if let (Some(run), Some(scenario)) = (metadata.get_mut(RUN_METADATA), seed) {
                run.insert("seed".into(), scenario.seed.to_string());
            }
        }
        Some(Recording {
            channels,
            messages,
            metadata,
            attachments,
            chunks: self.chunks,
            finished: self.finished,
            damage: self.damage.clone(),
            header_seen: self.header_seen,
        })
    }

    /// The effective scenario the run flew, as TOML.
    pub fn scenario_toml(&self) -> Option<&str> {
        self.attachments.get(SCENARIO_ATTACHMENT).and_then(|(_, d)| std::str::from_utf8(d).ok())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::writer::{RecordingWriter, RunInfo, WriterOptions};
    use rlilc_contract::wire::*;
    use std::cell::RefCell;
    use std::io::{Cursor, Seek, SeekFrom, Write};
    use std::rc::Rc;

    /// A file whose bytes the test can look at while the writer still owns it, the way another
    /// process sees a file whose writer is killed at that moment.
    #[derive(Clone, Default)]
    struct SharedFile(Rc<RefCell<Cursor<Vec<u8>>>>);

    impl Write for SharedFile {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.borrow_mut().write(buf)
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    impl Seek for SharedFile {
        fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
            self.0.borrow_mut().seek(pos)
        }
    }

    impl SharedFile {
        fn bytes(&self) -> Vec<u8> {
            self.0.borrow().get_ref().clone()
        }
    }

    fn run_info() -> RunInfo {
        let mut metadata = BTreeMap::new();
        metadata.insert("clock".to_string(), "lockstep".to_string());
        RunInfo { scenario_toml: "seed = 3\n".into(), metadata, started_ns: 5, fleet: Vec::new() }
    }

    /// A fleet's file: a channel set per vehicle, one gap log; each vehicle reads back as if
    /// recorded alone, its gaps, counts and scenario its own.
    #[test]
    fn each_vehicle_of_a_fleet_reads_back_as_if_recorded_alone() {
        let fleet =
            vec![("a".to_string(), "seed = 7\n".to_string()), ("b".to_string(), "seed = 8\n".to_string())];
        let file = SharedFile::default();
        let mut w =
            RecordingWriter::create(file.clone(), &RunInfo { fleet, ..run_info() }, WriterOptions::default())
                .unwrap();
        for seq in 0..10 {
            w.write_vehicle(0, seq * 10_000_000, &state(seq), 1).unwrap();
        }
        for seq in [0, 1, 2, 5, 6] {
            let gap = w.write_vehicle(1, seq * 10_000_000 + 1, &state(seq), 2).unwrap();
            assert_eq!(gap.map(|g| g.topic), (seq == 5).then(|| "/b/state".to_string()));
        }
        w.finish("test").unwrap();
        let rec = Recording::from_bytes(&file.bytes()).unwrap();
        assert_eq!(rec.vehicles(), ["a", "b"]);
        assert!(rec.channel_id("/a/state").is_some() && rec.channel_id("/state").is_none());
        assert_eq!(rec.summary().unwrap()["/b/state.gaps"], "1");
        let (a, b) = (rec.vehicle("a").unwrap(), rec.vehicle("b").unwrap());
        assert_eq!((a.count(Topic::State), b.count(Topic::State)), (10, 5));
        assert_eq!((a.count(Topic::Gaps), b.count(Topic::Gaps)), (0, 1));
        let gap: serde_json::Value =
            serde_json::from_slice(&b.raw(Topic::Gaps.name()).next().unwrap().data).unwrap();
        assert_eq!(gap["topic"], "/state");
        assert_eq!(
            (a.summary().unwrap()["gaps"].as_str(), b.summary().unwrap()["gaps"].as_str()),
            ("0", "1")
        );
        assert_eq!(b.summary().unwrap()["/state.missing"], "2");
        assert_eq!((a.scenario_toml(), b.scenario_toml()), (Some("seed = 7\n"), Some("seed = 8\n")));
        assert_eq!(b.run_metadata().unwrap()["vehicle"], "b");
        assert!(rec.vehicle("c").is_none());
        assert_eq!(
            b.decode::<State>().unwrap().iter().map(|m| m.value.seq).collect::<Vec<_>>(),
            [0, 1, 2, 5, 6]
        );
    }

    fn state(seq: u64) -> State {
        State {
            seq,
            sample: seq as u32,
            published_ns: seq * 10_000_000,
            time_s: seq as f64 * 0.01,
            ..State::default()
        }
    }

    /// A second publisher on a channel (a foreign commander sending made-up sequence numbers)
    /// is one restart, its messages recorded; it breaks neither its own sequence nor the first's.
    #[test]
    fn each_publisher_is_checked_on_its_own() {
        let file = SharedFile::default();
        let mut w = RecordingWriter::create(file.clone(), &run_info(), WriterOptions::default()).unwrap();
        let (commander, foreign) = (11u128, 99u128);
        for seq in 1..=100 {
            let c = Command { seq, state_seq: seq, ..Command::default() };
            w.write_from(seq * 10_000_000, &c, commander).unwrap();
            let bogus = Command { seq: 1_000_000 + seq * 7, ..Command::default() };
            if seq >= 50 {
                w.write_from(seq * 10_000_000 + 1, &bogus, foreign).unwrap();
            }
        }
        let (_, totals) = w.finish("end of test").unwrap();
        let c = totals.get(Topic::Command);
        assert_eq!((c.messages, c.restarts), (151, 1));
        // The foreign sequence advances by 7: its own gaps, never the commander's.
        assert_eq!(c.gaps, 50, "the foreign sender's 50 jumps, none of the commander's");
        assert_eq!(c.first_key, Some(1));
        let rec = Recording::from_bytes(&file.bytes()).unwrap();
        assert_eq!(rec.count(Topic::Command), 151);
    }

    #[test]
    fn a_finished_recording_reads_back_with_the_mcap_crate_and_ours() {
        let file = SharedFile::default();
        let mut w = RecordingWriter::create(file.clone(), &run_info(), WriterOptions::default()).unwrap();
        for seq in (1..=500).chain(503..=600) {
            let s = state(seq);
            w.write(s.published_ns + 1000, &s).unwrap();
            let c = Command { seq, state_seq: seq, published_ns: s.published_ns + 500, ..Command::default() };
            w.write(s.published_ns + 2000, &c).unwrap();
        }
        w.write(
            7_000_000_000,
            &IterationReport { iteration: 0, total_error_m_s: 54.2, ..Default::default() },
        )
        .unwrap();
        let (_, totals) = w.finish("end of test").unwrap();
        // 501 and 502 missing on both channels.
        assert_eq!((totals.gaps(), totals.missing()), (2, 4));
        let bytes = file.bytes();

        // The mcap crate's strict reader: summary, indexes, every message.
        let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary section");
        let stats = summary.stats.as_ref().unwrap();
        assert_eq!(stats.channel_count, Topic::ALL.len() as u32);
        assert_eq!(stats.message_count, 598 * 2 + 1 + 2, "states, commands, one report, two gap events");
        assert!(stats.chunk_count >= 6, "chunks span at most a second of log time: {}", stats.chunk_count);
        let mut topics = BTreeMap::<String, usize>::new();
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            assert_eq!(m.channel.message_encoding, "json");
            let schema = m.channel.schema.as_ref().unwrap();
            assert_eq!(schema.encoding, "jsonschema");
            *topics.entry(m.channel.topic.clone()).or_default() += 1;
        }
        assert_eq!(topics["/state"], 598);
        assert_eq!(topics["/recorder/gaps"], 2);

        // Ours.
        let rec = Recording::from_bytes(&bytes).unwrap();
        assert!(rec.finished && rec.damage.is_none());
        assert_eq!(rec.chunks, stats.chunk_count as u64);
        assert_eq!(rec.scenario_toml(), Some("seed = 3\n"));
        assert_eq!(rec.run_metadata().unwrap()["clock"], "lockstep");
        let summary = rec.summary().unwrap();
        assert_eq!(summary["/state.gaps"], "1");
        assert_eq!(summary["/state.missing"], "2");
        assert_eq!(summary["/command.missing"], "2");
        assert_eq!(summary["ended"], "end of test");
        let states = rec.decode::<State>().unwrap();
        assert_eq!(states.len(), 598);
        assert_eq!(states[10].value, state(11));
        assert_eq!(states[10].publish_time, state(11).published_ns);
        assert_eq!(states[10].log_time, state(11).published_ns + 1000);
        let gaps = rec.decode::<crate::json::GapEvent>().unwrap();
        assert_eq!(gaps.len(), 2);
        assert_eq!(
            (gaps[0].value.topic.as_str(), gaps[0].value.expected, gaps[0].value.received),
            ("/state", 501, 503)
        );
    }

    #[test]
    fn a_killed_recorder_leaves_every_closed_chunk_readable() {
        let file = SharedFile::default();
        let options = WriterOptions { chunk_span_ns: 1_000_000_000, chunk_bytes: 1 << 20 };
        let mut w = RecordingWriter::create(file.clone(), &run_info(), options).unwrap();
        // 100 states per second of log time: a chunk closes every 100 states.
        let mut snapshots = Vec::new();
        for seq in 1..=1050 {
            let s = state(seq);
            w.write(s.published_ns, &s).unwrap();
            snapshots.push((seq, w.totals().chunks, file.bytes()));
        }
        for (seq, chunks, bytes) in snapshots.iter().step_by(7).chain(snapshots.last()) {
            let rec = Recording::from_bytes(bytes).unwrap();
            assert!(!rec.finished);
            assert_eq!(rec.chunks, *chunks, "after state {seq}");
            let seqs: Vec<u64> = rec.decode::<State>().unwrap().iter().map(|s| s.value.seq).collect();
            // Exactly the states of the closed chunks, in order, none missing.
            assert_eq!(seqs, (1..=seqs.len() as u64).collect::<Vec<_>>(), "after state {seq}");
            assert!(
                seqs.len() as u64 <= *seq && *seq - (seqs.len() as u64) <= 100,
                "after state {seq}: {}",
                seqs.len()
            );
            // Metadata, scenario and channels come before any chunk.
            assert_eq!(rec.scenario_toml(), Some("seed = 3\n"));
            assert_eq!(rec.channels.len(), Topic::ALL.len());
        }
        // Cut anywhere, even mid-record: never an error, always a prefix.
        let full = &snapshots.last().unwrap().2;
        for cut in (0..full.len()).step_by(997) {
            if let Ok(rec) = Recording::from_bytes(&full[..cut]) {
                let seqs: Vec<u64> = rec.decode::<State>().unwrap().iter().map(|s| s.value.seq).collect();
                assert_eq!(seqs, (1..=seqs.len() as u64).collect::<Vec<_>>(), "cut at {cut}");
            }
        }
    }

    #[test]
    fn chunks_close_by_size_too() {
        let file = SharedFile::default();
        let limit = 64 << 10;
        let options = WriterOptions { chunk_span_ns: u64::MAX, chunk_bytes: limit };
        let mut w = RecordingWriter::create(file.clone(), &run_info(), options).unwrap();
        for seq in 1..=2000 {
            w.write(seq, &state(seq)).unwrap();
        }
        let (_, totals) = w.finish("end").unwrap();
        let bytes = file.bytes();
        let rec = Recording::from_bytes(&bytes).unwrap();
        assert_eq!(rec.count(Topic::State), 2000);
        assert_eq!(rec.chunks, totals.chunks);
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert_eq!(summary.chunk_indexes.len() as u64, totals.chunks);
        assert!(totals.chunks > 5, "{}", totals.chunks);
        for index in &summary.chunk_indexes {
            // A chunk closes with the message that crosses the limit.
            assert!(index.uncompressed_size <= limit + 2048, "{index:?}");
        }
    }

    /// Any bytes give data or an error (the fuzz target's finding, and the cases behind it).
    #[test]
    fn malformed_files_are_damage_not_a_crash() {
        // Found by fuzzing: a record inside a chunk claiming ~1e15 bytes, which the crate's chunk
        // reader allocated (and aborted the process).
        let found_by_fuzzing = include_bytes!("../../fuzz/regressions/mcap_read-huge-chunk.mcap");
        if let Ok(rec) = Recording::from_bytes(found_by_fuzzing) {
            assert!(rec.incomplete().is_some());
        }

        // A real recording whose first chunk claims far more than it holds.
        let file = SharedFile::default();
        let mut w = RecordingWriter::create(file.clone(), &run_info(), WriterOptions::default()).unwrap();
        for seq in 1..=300 {
            let s = state(seq);
            w.write(s.published_ns, &s).unwrap();
        }
        w.finish("end").unwrap();
        let mut bytes = file.bytes();
        let chunk = top_level_records(&bytes).into_iter().find(|&(op, _)| op == 0x06).unwrap().1;
        // Opcode, length, then message start and end times: the uncompressed size.
        let size = chunk + 1 + 8 + 16;
        bytes[size..size + 8].copy_from_slice(&(u64::MAX / 2).to_le_bytes());
        let rec = Recording::from_bytes(&bytes).unwrap();
        let damage = rec.damage.as_deref().unwrap();
        assert!(damage.contains("chunk 1 is damaged") && damage.contains("claims"), "{damage}");
        assert!(!rec.finished && rec.incomplete().is_some());

        // An attachment that ends before its CRC: the mcap parser panics on it; caught, named.
        let mut bytes = b"\x89MCAP0\r\n".to_vec();
        let string = |s: &str| [&(s.len() as u32).to_le_bytes()[..], s.as_bytes()].concat();
        let record = |bytes: &mut Vec<u8>, op: u8, body: &[u8]| {
            bytes.push(op);
            bytes.extend((body.len() as u64).to_le_bytes());
            bytes.extend(body);
        };
        record(&mut bytes, 0x01, &[string("rlilc"), string("test")].concat());
        record(&mut bytes, 0x09, &[&[0u8; 16][..], &string("a"), &string("b"), &0u64.to_le_bytes()].concat());
        let rec = Recording::from_bytes(&bytes).unwrap();
        assert!(rec.damage.as_deref().unwrap().contains("cannot take"), "{:?}", rec.damage);
    }

    /// (opcode, offset) of each record outside chunks.
    fn top_level_records(bytes: &[u8]) -> Vec<(u8, usize)> {
        let mut at = 8;
        let mut out = Vec::new();
        while at + 9 <= bytes.len() {
            let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
            out.push((bytes[at], at));
            at += 9 + len;
        }
        out
    }

    #[test]
    fn not_mcap_is_an_error() {
        assert!(Recording::from_bytes(b"hello, world").is_err());
        assert!(Recording::from_bytes(b"").is_err());
    }

    /// Every schema is a valid JSON Schema (checked against its meta-schema) and every message
    /// the encoder writes validates against its channel's schema.
    #[test]
    fn schemas_are_valid_json_schema_and_messages_match_them() {
        let mut stats = LoopStats::default();
        stats.loop_latency.p50 = 2000;
        let messages: Vec<(Topic, Vec<u8>)> = {
            let mut out = Vec::new();
            let mut push = |t: Topic, f: &dyn Fn(&mut Vec<u8>)| {
                let mut buf = Vec::new();
                f(&mut buf);
                out.push((t, buf));
            };
            use crate::json::Record;
            push(Topic::State, &|b| State { applied_command_seq: NO_COMMAND, ..state(3) }.encode(b));
            push(Topic::Command, &|b| {
                Command { inputs: [f64::NAN, 1.0, 2.0, 3.0], ..Command::default() }.encode(b)
            });
            push(Topic::LoopStats, &|b| stats.encode(b));
            push(Topic::IterationReport, &|b| IterationReport { kp: 0.6, ..Default::default() }.encode(b));
            push(Topic::CurrentGains, &|b| {
                CurrentGains { kp: 0.6, kd: 0.9, from_iteration: 1, method: 2 }.encode(b)
            });
            push(Topic::LearnerProgress, &|b| {
                LearnerProgress { reward: -3.5, ..Default::default() }.encode(b)
            });
            push(Topic::Gaps, &|b| {
                crate::json::GapEvent {
                    topic: "/state".into(),
                    kind: "gap".into(),
                    expected: 1,
                    received: 3,
                    missing: 2,
                }
                .encode(b)
            });
            out
        };
        assert_eq!(messages.len(), Topic::ALL.len());
        for (topic, bytes) in messages {
            let schema = topic.schema();
            jsonschema::meta::validate(&schema)
                .unwrap_or_else(|e| panic!("{}: invalid schema: {e}", topic.name()));
            let validator = jsonschema::validator_for(&schema).unwrap();
            let message: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
            let errors: Vec<String> = validator.iter_errors(&message).map(|e| e.to_string()).collect();
            assert!(errors.is_empty(), "{}: {errors:?}\n{message}", topic.name());
            // And a message with a wrong field does not validate: the schemas say something.
            let mut wrong = message.clone();
            wrong.as_object_mut().unwrap().insert("unexpected".into(), 1.into());
            assert!(!validator.is_valid(&wrong), "{}", topic.name());
        }
    }
}
