//! Reading a recording back, complete or not.
//!
//! A recording that was finished (SIGINT, SIGTERM, end of run) ends in MCAP's summary section
//! and footer; one whose recorder was killed ends in the middle of a chunk; a damaged one has
//! stretches that do not read. [`Recording::read`] takes all of them: it walks the file record by
//! record (each chunk decoded whole, its CRC checked, by the `mcap` crate's sans-I/O reader),
//! skips what it cannot read and goes on with the next intact chunk, and says what it skipped
//! ([`Damage`], with the messages lost per channel where the file counts them) and how the file
//! ends ([`Cut`]). Only a file ending in its footer and end magic, with an intact summary and no
//! damage, is [`Recording::finished`].

use crate::channels::Topic;
use crate::json::{DecodeError, GapEvent, Record};
use crate::writer::{RUN_METADATA, SCENARIO_ATTACHMENT, SUMMARY_METADATA};
use mcap::records::{Record as McapRecord, op};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use rlilc_contract::config::Scenario;
use std::collections::{BTreeMap, BTreeSet};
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
    /// The file ends properly (summary section, footer, end magic) and nothing in it is damaged.
    pub finished: bool,
    /// What could not be read in the file: the damaged stretches skipped and what they held.
    /// Empty for an intact file, also for one that is only cut short (see [`Self::cut`]).
    pub damage: Damage,
    /// How the file ends when it does not end in its footer and end magic (a killed recorder,
    /// a full disk, a file cut short); `None` when it does.
    pub cut: Option<Cut>,
}

/// A stretch of a file that could not be read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Stretch {
    /// Offset of its first byte in the file.
    pub offset: u64,
    /// Its length [bytes].
    pub bytes: u64,
    /// What is wrong there.
    pub why: String,
}

/// What a recording lost to damage, as far as the file can tell.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Damage {
    /// The damaged stretches skipped, in file order: the first [`MAX_LISTED_STRETCHES`] (a
    /// file of garbage has one per byte at worst).
    pub stretches: Vec<Stretch>,
    /// Damaged stretches, listed or not.
    pub stretch_count: u64,
    /// Bytes in them.
    pub bytes: u64,
    /// Chunks lost: the summary's chunk index counts them when the summary is intact, else
    /// the damaged chunks whose records were found (a stretch may hide more).
    pub chunks: u64,
    /// Messages lost per MCAP channel id: the summary's statistics minus what was read when the
    /// summary is intact, else what the message indexes after each damaged chunk list.
    pub messages: BTreeMap<u16, u64>,
    /// `messages` counts every lost message (the summary counted them, or every damaged stretch
    /// was a chunk followed by its message indexes); `false`: at least these.
    pub messages_counted: bool,
    /// Why the summary section cannot be used, when it is damaged; the file was then read from
    /// its data section alone.
    pub summary: Option<String>,
}

impl Damage {
    /// Nothing is damaged.
    pub fn is_empty(&self) -> bool {
        self.stretch_count == 0 && self.summary.is_none()
    }

    fn skipped(&mut self, offset: usize, bytes: usize, why: String) {
        self.bytes += bytes as u64;
        // A stretch that goes on where the last ended is the same damage (a zeroed range over
        // several records the summary indexes).
        let all_listed = self.stretch_count == self.stretches.len() as u64;
        if let Some(last) = self.stretches.last_mut()
            && all_listed
            && last.offset + last.bytes == offset as u64
        {
            last.bytes += bytes as u64;
            return;
        }
        self.stretch_count += 1;
        if self.stretches.len() < MAX_LISTED_STRETCHES {
            self.stretches.push(Stretch { offset: offset as u64, bytes: bytes as u64, why });
        }
    }
}

/// How a file ends that does not end in its footer and end magic.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Cut {
    /// Offset of the first byte after the last record read whole.
    pub offset: u64,
    /// The record the end cuts short, if the file ends inside one, e.g. `"a chunk (812 of its
    /// 4120 bytes)"`.
    pub inside: Option<String>,
    /// The footer was read: only the end magic is short.
    pub after_footer: bool,
}

/// The most damaged stretches a [`Damage`] lists one by one.
pub const MAX_LISTED_STRETCHES: usize = 16;

/// The most a chunk may hold uncompressed: far above the recorder's (40 ms of samples, a few
/// kB) and other tools' (a few MB), far below what would exhaust memory.
const MAX_CHUNK_BYTES: u64 = 1 << 30;

/// Bytes the search for the next intact chunk may decode per byte of the file (plus
/// [`SEARCH_BUDGET_BASE`]) in candidates that turn out not to be chunks. A candidate that fails
/// costs its own size, so without a bound a crafted file of overlapping candidates would take
/// quadratic time; real damage costs a few candidates.
const SEARCH_BUDGET_PER_BYTE: u64 = 4;
const SEARCH_BUDGET_BASE: u64 = 1 << 20;

/// Opcode, then the record's length (u64): every MCAP record starts so.
const FRAME_BYTES: usize = 9;

/// A chunk's fixed header fields: start and end time, uncompressed size, CRC, the compression
/// string's length (then the string) and the compressed size.
const CHUNK_FIXED_BYTES: usize = 8 + 8 + 8 + 4 + 4 + 8;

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

/// One record of `bytes` as framed: opcode, body, where the next one starts.
struct Frame<'a> {
    opcode: u8,
    body: &'a [u8],
    next: usize,
}

/// An opcode MCAP defines (header to data end): anything else where a record should start is
/// damage in an rlilc recording.
fn known_opcode(opcode: u8) -> bool {
    (op::HEADER..=op::DATA_END).contains(&opcode)
}

fn u64_at(bytes: &[u8], at: usize) -> Option<u64> {
    Some(u64::from_le_bytes(bytes.get(at..at.checked_add(8)?)?.try_into().ok()?))
}

fn u32_at(bytes: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes(bytes.get(at..at.checked_add(4)?)?.try_into().ok()?))
}

/// The record at `at`, if a known opcode starts there and the length it claims ends by `end`.
fn frame_at(bytes: &[u8], at: usize, end: usize) -> Option<Frame<'_>> {
    let opcode = *bytes.get(at)?;
    let len = usize::try_from(u64_at(bytes, at + 1)?).ok()?;
    let next = at.checked_add(FRAME_BYTES)?.checked_add(len)?;
    (known_opcode(opcode) && next <= end).then(|| Frame {
        opcode,
        body: &bytes[at + FRAME_BYTES..next],
        next,
    })
}

/// A record can start at `at`: it is `end`, or a record fits there, or (at the end of the file)
/// one starts there that the end cuts short, claiming no more than a chunk may hold. Checked
/// after every record whose length nothing else confirms: a damaged length lands where no
/// record starts.
fn chains(bytes: &[u8], at: usize, end: usize) -> bool {
    let cut_short = || {
        end == bytes.len()
            && bytes.get(at).is_some_and(|&op| known_opcode(op))
            && u64_at(bytes, at + 1).is_none_or(|len| len <= MAX_CHUNK_BYTES)
    };
    let end_magic = || end == bytes.len() && mcap::MAGIC.starts_with(&bytes[at.min(end)..]);
    at == end || frame_at(bytes, at, end).is_some() || cut_short() || end_magic()
}

/// A record follows at `at`: one an intact summary indexes, or one that [`chains`].
fn follows(bytes: &[u8], at: usize, end: usize, anchors: Option<&BTreeSet<usize>>) -> bool {
    anchors.is_some_and(|a| a.contains(&at)) || chains(bytes, at, end)
}

/// The record `mcap` parses from `body`, or why not (its parser panics on some malformed
/// records: caught and named).
fn parse(opcode: u8, body: &[u8]) -> Result<McapRecord<'_>, String> {
    match quiet_panics(|| mcap::parse_record(opcode, body)) {
        Some(Ok(record)) => Ok(record),
        Some(Err(e)) => Err(e.to_string()),
        None => Err("a record the MCAP parser cannot take (malformed file)".into()),
    }
}

/// Why a chunk did not read: what is wrong, and whether its length can still be believed (its
/// compressed size agrees with it), so the next record starts where it says.
struct ChunkFault {
    why: String,
    length_agrees: bool,
}

/// The header of a chunk body, read field by field without allocating: only what could be a
/// chunk written by MCAP (a compression name of at most 4 bytes, a compressed size that fills
/// the body exactly, times in order, a plausible uncompressed size). The search for the next
/// intact chunk tries this at every byte, so it must be cheap.
fn chunk_candidate(body: &[u8]) -> bool {
    let (Some(start), Some(end), Some(uncompressed), Some(name_len)) =
        (u64_at(body, 0), u64_at(body, 8), u64_at(body, 16), u32_at(body, 28))
    else {
        return false;
    };
    let name_len = name_len as usize;
    if name_len > 4 || start > end {
        return false;
    }
    let Some(compressed) = u64_at(body, 32 + name_len) else { return false };
    let data = body.len() - (CHUNK_FIXED_BYTES + name_len).min(body.len());
    let most = if name_len == 0 { compressed } else { compressed.saturating_mul(255).saturating_add(64) };
    compressed == data as u64 && uncompressed <= most.min(MAX_CHUNK_BYTES)
}

/// Every record inside a chunk, or why not: a chunk counts only when all of it reads, its CRC
/// covering every record.
fn decode_chunk(body: &[u8]) -> Result<Vec<McapRecord<'static>>, ChunkFault> {
    let (header, data_len) = match parse(op::CHUNK, body) {
        Ok(McapRecord::Chunk { header, data }) => (header, data.len()),
        Ok(_) => return Err(ChunkFault { why: "not a chunk".into(), length_agrees: false }),
        Err(why) => return Err(ChunkFault { why, length_agrees: false }),
    };
    let after_header = body.len().saturating_sub(CHUNK_FIXED_BYTES + header.compression.len());
    let length_agrees = header.compressed_size == after_header as u64;
    let fault = |why: String| ChunkFault { why, length_agrees };
    if !length_agrees {
        return Err(fault(format!(
            "its length leaves {after_header} bytes for data, its header says {}",
            header.compressed_size
        )));
    }
    if let Some(why) = implausible_chunk(&header, data_len) {
        return Err(fault(why));
    }
    // The chunk is read again as a stream of one record, so that every record inside it is
    // bounded by the size the chunk declares (the crate's chunk reader does not bound them: a
    // record claiming a petabyte was allocated, and aborted).
    let chunk_stream = [&[op::CHUNK][..], &(body.len() as u64).to_le_bytes(), body].concat();
    let inside = LinearReaderOptions::default()
        .with_skip_start_magic(true)
        .with_skip_end_magic(true)
        .with_validate_chunk_crcs(true)
        .with_record_length_limit(header.uncompressed_size as usize);
    let decoded = quiet_panics(|| {
        RawRecords::new(&chunk_stream, inside)
            .map(|r| r.map_err(|e| e.to_string()).and_then(|(op, body)| Ok(parse(op, &body)?.into_owned())))
            .collect::<Result<Vec<McapRecord<'static>>, String>>()
    });
    match decoded {
        Some(records) => records.map_err(fault),
        None => Err(fault("a record the MCAP parser cannot take (malformed file)".into())),
    }
}

/// What an intact summary section says about the data section before it.
#[derive(Default)]
struct Index {
    /// Offsets at which records start: chunks, their message indexes, metadata, attachments,
    /// the data end. Reading resumes at the next one after damage.
    anchors: BTreeSet<usize>,
    /// Messages per channel (the statistics record).
    messages: Option<BTreeMap<u16, u64>>,
    /// Chunks indexed.
    chunks: u64,
    /// The schemas and channels it repeats.
    records: Vec<McapRecord<'static>>,
}

/// The end of a file whose footer and end magic are intact.
struct Ending {
    /// Where the data section ends (its data end record, else the summary).
    data_end: usize,
    /// The summary section's index, or why it cannot be used; `None` when there is none.
    summary: Option<Result<Index, String>>,
}

/// The footer at the end of `bytes`, with the summary it names, if the file ends in its footer
/// and end magic.
fn ending(bytes: &[u8], header_end: usize) -> Option<Ending> {
    let magic_at = bytes.len().checked_sub(mcap::MAGIC.len())?;
    let footer_at = magic_at.checked_sub(FRAME_BYTES + 20)?;
    if footer_at < header_end || &bytes[magic_at..] != mcap::MAGIC {
        return None;
    }
    let frame =
        frame_at(bytes, footer_at, magic_at).filter(|f| f.opcode == op::FOOTER && f.next == magic_at)?;
    let Ok(McapRecord::Footer(footer)) = parse(op::FOOTER, frame.body) else { return None };
    if footer.summary_start == 0 {
        return Some(Ending { data_end: data_end_before(bytes, footer_at), summary: None });
    }
    let start = match usize::try_from(footer.summary_start) {
        Ok(start) if (header_end..=footer_at).contains(&start) => start,
        _ => {
            let why = format!("the footer places it at byte {}, outside the file", footer.summary_start);
            return Some(Ending { data_end: footer_at, summary: Some(Err(why)) });
        }
    };
    let data_end = data_end_before(bytes, start);
    // The CRC covers the summary and the footer up to the CRC itself.
    let crc_end = footer_at + FRAME_BYTES + 16;
    let crc = crc32fast::hash(&bytes[start..crc_end]);
    if footer.summary_crc != 0 && crc != footer.summary_crc {
        let why = format!("its CRC is {crc:#010x}, the footer says {:#010x}", footer.summary_crc);
        return Some(Ending { data_end, summary: Some(Err(why)) });
    }
    Some(Ending { data_end, summary: Some(summary_index(bytes, start, footer_at, data_end)) })
}

/// The offset of the data end record that ends at `at`, else `at`.
fn data_end_before(bytes: &[u8], at: usize) -> usize {
    let data_end_at = at.saturating_sub(FRAME_BYTES + 4);
    match frame_at(bytes, data_end_at, at) {
        Some(f) if f.opcode == op::DATA_END && f.next == at => data_end_at,
        _ => at,
    }
}

/// The records of the summary section `bytes[start..end]`, every one of which must read.
fn summary_index(bytes: &[u8], start: usize, end: usize, data_end: usize) -> Result<Index, String> {
    let mut index = Index::default();
    let mut at = start;
    let mut anchor = |offset: u64| {
        if let Ok(offset) = usize::try_from(offset)
            && offset < data_end
        {
            index.anchors.insert(offset);
        }
    };
    let mut records = Vec::new();
    while at < end {
        let frame = frame_at(bytes, at, end).ok_or_else(|| format!("no record fits at byte {at}"))?;
        match parse(frame.opcode, frame.body).map_err(|e| format!("the record at byte {at}: {e}"))? {
            McapRecord::ChunkIndex(c) => {
                anchor(c.chunk_start_offset);
                c.message_index_offsets.values().for_each(|&o| anchor(o));
                index.chunks += 1;
            }
            McapRecord::MetadataIndex(m) => anchor(m.offset),
            McapRecord::AttachmentIndex(a) => anchor(a.offset),
            McapRecord::Statistics(s) => index.messages = Some(s.channel_message_counts),
            r @ (McapRecord::Schema { .. } | McapRecord::Channel(_)) => records.push(r.into_owned()),
            _ => {}
        }
        at = frame.next;
    }
    index.anchors.insert(data_end);
    index.records = records;
    Ok(index)
}

/// Reads one file record by record, resuming after damage at the next intact chunk.
struct Reader<'a> {
    bytes: &'a [u8],
    rec: Recording,
    schemas: BTreeMap<u16, (String, String, Vec<u8>)>,
    /// Chunk records met, read or not (to name them: "chunk 3").
    chunks_met: u64,
    /// The last chunk was damaged and no message index of it came yet.
    awaiting_index: bool,
    /// The last chunk was damaged: the message indexes after it count its messages.
    after_damaged_chunk: bool,
    /// Messages per channel of damaged chunks, from their message indexes.
    indexed_loss: BTreeMap<u16, u64>,
    /// Damaged stretches whose messages no index counts.
    uncounted: u64,
    /// What the search for the next intact chunk may still decode ([`SEARCH_BUDGET_PER_BYTE`]).
    search_budget: u64,
    footer_seen: bool,
}

impl<'a> Reader<'a> {
    fn new(bytes: &'a [u8]) -> Self {
        Reader {
            bytes,
            rec: Recording::default(),
            schemas: BTreeMap::new(),
            chunks_met: 0,
            awaiting_index: false,
            after_damaged_chunk: false,
            indexed_loss: BTreeMap::new(),
            uncounted: 0,
            search_budget: SEARCH_BUDGET_BASE
                .saturating_add((bytes.len() as u64).saturating_mul(SEARCH_BUDGET_PER_BYTE)),
            footer_seen: false,
        }
    }

    /// Where the header record ends, or why the file is not MCAP.
    /// Where the header record ends. Its length has no CRC: when what it claims is not followed
    /// by a record, the header's own two strings (profile, library) say where it ends, so that
    /// one damaged length byte does not lose the records after it (or the whole file).
    fn header(&mut self) -> Result<usize, String> {
        let bytes = self.bytes;
        if !bytes.starts_with(mcap::MAGIC) {
            return Err("no MCAP magic at its start".into());
        }
        let start = mcap::MAGIC.len();
        if bytes.get(start) != Some(&op::HEADER) {
            return Err("no MCAP header".into());
        }
        let body = start + FRAME_BYTES;
        let by_strings = (|| {
            let profile = usize::try_from(u32_at(bytes, body)?).ok()?;
            let library_at = body.checked_add(4)?.checked_add(profile)?;
            let library = usize::try_from(u32_at(bytes, library_at)?).ok()?;
            library_at.checked_add(4)?.checked_add(library).filter(|&next| next <= bytes.len())
        })();
        let claimed = frame_at(bytes, start, bytes.len()).map(|f| f.next);
        let damaged_length = |reader: &mut Self, next: usize| {
            let why = "the header's length is damaged (its strings say where it ends)";
            reader.rec.damage.skipped(start + 1, 8, why.into());
            next
        };
        let next = match (claimed, by_strings) {
            // Agreeing, or what the header claims is followed by a record: the header is whole
            // (whatever follows it the walk judges).
            (Some(next), Some(strings)) if next == strings => next,
            (Some(next), _) if chains(bytes, next, bytes.len()) => next,
            (_, Some(next)) if chains(bytes, next, bytes.len()) => damaged_length(self, next),
            (Some(next), _) => next,
            (None, Some(next)) => damaged_length(self, next),
            (None, None) => {
                return Err("no MCAP header (neither its length nor its strings fit the file)".into());
            }
        };
        match parse(op::HEADER, &bytes[body..next]) {
            Ok(_) => Ok(next),
            Err(e) => Err(format!("malformed MCAP header: {e}")),
        }
    }

    fn read(mut self) -> Result<Recording, String> {
        let header_end = self.header()?;
        let len = self.bytes.len();
        match ending(self.bytes, header_end) {
            Some(Ending { data_end, summary: Some(Ok(index)) }) => {
                self.walk(header_end, data_end, Some(&index.anchors));
                for record in index.records {
                    self.take(record);
                }
                self.tally(Some((index.messages, index.chunks)));
                self.rec.finished = self.rec.damage.is_empty();
            }
            Some(Ending { data_end, summary }) => {
                self.rec.damage.summary = summary.and_then(Result::err).map(|why| {
                    format!("its summary section is damaged ({why}); it was read from its data section")
                });
                self.walk(header_end, data_end, None);
                self.tally(None);
                self.rec.finished = self.rec.damage.is_empty();
            }
            None => {
                let end = self.walk(header_end, len, None);
                self.tally(None);
                self.rec.cut = Some(Cut { after_footer: self.footer_seen, ..end });
                self.rec.finished = false;
            }
        }
        Ok(self.rec)
    }

    /// The loss per channel, once every record was read: from the summary's statistics and
    /// chunk index when `index` has them, else from the message indexes of damaged chunks.
    fn tally(&mut self, index: Option<(Option<BTreeMap<u16, u64>>, u64)>) {
        self.close_damaged_chunk();
        let damage = &mut self.rec.damage;
        match index {
            Some((Some(expected), chunks)) => {
                let mut read = BTreeMap::<u16, u64>::new();
                for m in &self.rec.messages {
                    *read.entry(m.channel).or_default() += 1;
                }
                damage.messages = expected
                    .into_iter()
                    .map(|(channel, n)| (channel, n.saturating_sub(read.get(&channel).copied().unwrap_or(0))))
                    .filter(|&(_, lost)| lost > 0)
                    .collect();
                damage.messages_counted = true;
                damage.chunks = chunks.saturating_sub(self.rec.chunks);
            }
            _ => {
                damage.messages = std::mem::take(&mut self.indexed_loss);
                damage.messages.retain(|_, n| *n > 0);
                damage.messages_counted = self.uncounted == 0;
            }
        }
    }

    /// A damaged chunk that no message index followed holds messages nobody counts.
    fn close_damaged_chunk(&mut self) {
        if std::mem::take(&mut self.awaiting_index) {
            self.uncounted += 1;
        }
        self.after_damaged_chunk = false;
    }

    /// Reads the records in `start..end`, resuming after damage at the next of `anchors` (an
    /// intact summary's) or else at the next intact chunk. Returns where the file stops reading
    /// when it ends inside a record (only at the end of the file).
    fn walk(&mut self, start: usize, end: usize, anchors: Option<&BTreeSet<usize>>) -> Cut {
        let bytes = self.bytes;
        let mut at = start;
        while at < end {
            let Some(frame) = frame_at(bytes, at, end) else {
                let why = match bytes[at] {
                    op if known_opcode(op) => "a record whose length runs past the end".to_string(),
                    op => format!("no record starts here (opcode {op:#04x})"),
                };
                // Damage, if anything intact follows; else the end of a file cut short there.
                match self.resume_after(at, end, anchors) {
                    Ok(resume) => at = self.skip(at, resume, why),
                    Err(gave_up) => match self.cut_short(at, end, anchors.is_none()) {
                        Some(cut) => return cut,
                        None => at = self.skip(at, end, format!("{why}; {gave_up}")),
                    },
                }
                continue;
            };
            // A record may not span a record the summary indexes: its length is damaged.
            let spans_an_anchor = anchors.is_some_and(|a| a.range(at + 1..frame.next).next().is_some());
            let result = match spans_an_anchor {
                true => Err(ChunkFault { why: "a record spanning others".into(), length_agrees: false }),
                false => self.record(&frame, end, anchors),
            };
            match result {
                Ok(()) => at = frame.next,
                Err(fault) if fault.length_agrees && follows(bytes, frame.next, end, anchors) => {
                    self.rec.damage.skipped(at, frame.next - at, fault.why);
                    at = frame.next;
                }
                Err(fault) => {
                    at = match self.resume_after(at, end, anchors) {
                        Ok(resume) => self.skip(at, resume, fault.why),
                        Err(gave_up) => self.skip(at, end, format!("{}; {gave_up}", fault.why)),
                    }
                }
            }
        }
        Cut { offset: at as u64, inside: None, after_footer: false }
    }

    /// The file ends inside the record at `at`: the end of a file without its footer, not
    /// damage (a killed recorder's last chunk). Only at the end of the file, and only for what
    /// could start a record (a known opcode, or the end magic after the footer).
    fn cut_short(&self, at: usize, end: usize, at_file_end: bool) -> Option<Cut> {
        let rest = &self.bytes[at..end];
        if !at_file_end || end != self.bytes.len() {
            return None;
        }
        let cut = |inside: String| Some(Cut { offset: at as u64, inside: Some(inside), after_footer: false });
        if self.footer_seen && mcap::MAGIC.starts_with(rest) {
            return cut(format!("its end magic ({} of its {} bytes)", rest.len(), mcap::MAGIC.len()));
        }
        let name = match rest.first().copied()? {
            op::CHUNK => "a chunk",
            op if known_opcode(op) => "a record",
            _ => return None,
        };
        match u64_at(rest, 1) {
            Some(len) => cut(format!(
                "{name} ({} of its {} bytes)",
                rest.len(),
                len.saturating_add(FRAME_BYTES as u64)
            )),
            None => cut(format!("{name} ({} bytes, before its length ends)", rest.len())),
        }
    }

    /// Where reading resumes after damage at `at`: the next record an intact summary indexes,
    /// or the next intact chunk; or why nothing intact follows.
    fn resume_after(
        &mut self,
        at: usize,
        end: usize,
        anchors: Option<&BTreeSet<usize>>,
    ) -> Result<usize, String> {
        match anchors {
            Some(anchors) => anchors
                .range(at + 1..end)
                .next()
                .copied()
                .ok_or_else(|| "nothing indexed follows".to_string()),
            None => self.search(at + 1, end),
        }
    }

    /// Records the damaged stretch `at..resume`, whose messages no index counts, and returns
    /// `resume`.
    fn skip(&mut self, at: usize, resume: usize, why: String) -> usize {
        self.close_damaged_chunk();
        self.uncounted += 1;
        self.rec.damage.skipped(at, resume - at, why);
        resume
    }

    /// The offset of the next chunk in `from..end` that reads whole, or why none was found: one
    /// cheap look at every byte, a decode only for what could be a chunk, within the budget.
    fn search(&mut self, from: usize, end: usize) -> Result<usize, String> {
        let bytes = self.bytes;
        for at in from..end {
            if bytes[at] != op::CHUNK {
                continue;
            }
            let Some(frame) = frame_at(bytes, at, end) else { continue };
            if !chunk_candidate(frame.body) || !chains(bytes, frame.next, end) {
                continue;
            }
            let uncompressed = u64_at(frame.body, 16).unwrap_or(0);
            let cost = (frame.body.len() as u64).saturating_add(uncompressed);
            if cost > self.search_budget {
                return Err(format!(
                    "the search for the next intact chunk gave up at byte {at} (its budget spent)"
                ));
            }
            self.search_budget -= cost;
            if decode_chunk(frame.body).is_ok() {
                return Ok(at);
            }
        }
        Err("no intact chunk follows".into())
    }

    /// Takes one top-level record; a chunk's records only when all of them read. A record other
    /// than a chunk (whose CRC and compressed size confirm its length) must be followed by one
    /// (see [`chains`]).
    fn record(
        &mut self,
        frame: &Frame<'_>,
        end: usize,
        anchors: Option<&BTreeSet<usize>>,
    ) -> Result<(), ChunkFault> {
        let whole = |why: String| ChunkFault { why, length_agrees: true };
        if frame.opcode != op::CHUNK && !follows(self.bytes, frame.next, end, anchors) {
            return Err(ChunkFault { why: "a record not followed by one".into(), length_agrees: false });
        }
        match frame.opcode {
            op::CHUNK => {
                self.close_damaged_chunk();
                self.chunks_met += 1;
                match decode_chunk(frame.body) {
                    Ok(records) => {
                        for r in records {
                            self.take(r);
                        }
                        self.rec.chunks += 1;
                        Ok(())
                    }
                    Err(fault) => {
                        self.rec.damage.chunks += 1;
                        self.awaiting_index = true;
                        self.after_damaged_chunk = true;
                        Err(ChunkFault {
                            why: format!("chunk {} is damaged: {}", self.chunks_met, fault.why),
                            ..fault
                        })
                    }
                }
            }
            // Only a damaged chunk's indexes are read: they count what it held.
            op::MESSAGE_INDEX if self.after_damaged_chunk => {
                match parse(frame.opcode, frame.body).map_err(whole)? {
                    McapRecord::MessageIndex(index) => {
                        *self.indexed_loss.entry(index.channel_id).or_default() += index.records.len() as u64;
                        self.awaiting_index = false;
                        Ok(())
                    }
                    _ => Ok(()),
                }
            }
            op::MESSAGE_INDEX => Ok(()),
            opcode => {
                let record = parse(opcode, frame.body).map_err(whole)?.into_owned();
                self.footer_seen |= matches!(record, McapRecord::Footer(_));
                self.take(record);
                Ok(())
            }
        }
    }

    fn take(&mut self, record: McapRecord<'_>) {
        let rec = &mut self.rec;
        match record {
            McapRecord::Schema { header, data } => {
                self.schemas.insert(header.id, (header.name, header.encoding, data.into_owned()));
            }
            McapRecord::Channel(c) => {
                let (schema_name, schema_encoding, schema) =
                    self.schemas.get(&c.schema_id).cloned().unwrap_or_default();
                rec.channels.entry(c.id).or_insert(ChannelInfo {
                    topic: c.topic,
                    schema_name,
                    schema_encoding,
                    schema,
                    message_encoding: c.message_encoding,
                    metadata: c.metadata,
                });
            }
            McapRecord::Message { header, data } => rec.messages.push(RawMessage {
                channel: header.channel_id,
                sequence: header.sequence,
                log_time: header.log_time,
                publish_time: header.publish_time,
                data: data.into_owned(),
            }),
            McapRecord::Metadata(m) => {
                rec.metadata.insert(m.name, m.metadata);
            }
            McapRecord::Attachment { header, data, .. } => {
                rec.attachments.insert(header.name, (header.media_type, data.into_owned()));
            }
            _ => {}
        }
    }
}

impl Recording {
    /// Reads `path`.
    pub fn read(path: &Path) -> Result<Self, ReadError> {
        let bytes = std::fs::read(path)
            .map_err(|source| ReadError::Io { path: path.display().to_string(), source })?;
        Self::from_bytes(&bytes)
            .map_err(|detail| ReadError::NotMcap { path: path.display().to_string(), detail })
    }

    /// Reads a recording held in memory; `Err` only when not even the start is MCAP (magic and
    /// header). Any bytes give data or an error, never a panic: a damaged record or chunk is
    /// skipped and reading goes on with the next intact chunk (the summary's index says where
    /// when the summary is intact, else the next chunk that decodes whole is searched for), and
    /// what was skipped is in [`Self::damage`]; a file that ends early says how in [`Self::cut`].
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, String> {
        Reader::new(bytes).read()
    }

    /// One line on what damage cost, `None` when nothing is damaged: the stretches skipped and
    /// the messages lost per channel, for every reader to say.
    pub fn loss(&self) -> Option<String> {
        let d = &self.damage;
        if d.is_empty() {
            return None;
        }
        let mut parts = Vec::new();
        if d.stretch_count > 0 {
            let first = &d.stretches[0];
            let more = match d.stretch_count {
                1 => String::new(),
                n => format!(", and {} more", n - 1),
            };
            parts.push(format!(
                "damaged: {} stretch{} of {} bytes skipped ({} bytes at byte {}: {}{more}), {}{} chunk{} lost",
                d.stretch_count,
                if d.stretch_count == 1 { "" } else { "es" },
                d.bytes,
                first.bytes,
                first.offset,
                first.why,
                if d.messages_counted { "" } else { "at least " },
                d.chunks,
                if d.chunks == 1 { "" } else { "s" },
            ));
            let named = |(id, n): (&u16, &u64)| match self.channels.get(id) {
                Some(c) => format!("{} {n}", c.topic),
                None => format!("channel {id} {n}"),
            };
            let lost: Vec<String> = d.messages.iter().map(named).collect();
            parts.push(match (d.messages_counted, lost.is_empty()) {
                (true, true) => "no messages lost".into(),
                (true, false) => format!("messages lost: {}", lost.join(", ")),
                (false, true) => "messages lost: unknown (no index counts them)".into(),
                (false, false) => {
                    format!(
                        "messages lost: at least {} (not every damaged stretch is indexed)",
                        lost.join(", ")
                    )
                }
            });
        }
        if let Some(summary) = &d.summary {
            parts.push(summary.clone());
        }
        Some(parts.join("; "))
    }

    /// Why the file is not a complete recording, for every reader to say in one line: damaged
    /// (what was lost, per channel), or ending without its summary section (the recorder was
    /// killed, its disk filled, the file was cut short); `None` when complete.
    pub fn incomplete(&self) -> Option<String> {
        if self.finished {
            return None;
        }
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
        let mut parts: Vec<String> = self.loss().into_iter().collect();
        match &self.cut {
            Some(cut) => {
                let inside = cut.inside.as_ref().map(|i| format!(", inside {i} at byte {}", cut.offset));
                let inside = inside.unwrap_or_default();
                if cut.after_footer {
                    // Only the end magic is short: everything before it was read.
                    parts.push(format!("it ends after its footer without its whole end magic{inside}"));
                    parts.push(format!("it holds {held}"));
                } else {
                    parts.push(format!(
                        "it ends without its summary (the recorder was killed, or its disk filled, or the file \
                         was cut){inside}"
                    ));
                    parts.push(format!("it holds {held}, what came after is lost"));
                }
            }
            None => parts.push(format!("it holds {held}")),
        }
        Some(parts.join("; "))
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
        let own_losses = self
            .damage
            .messages
            .iter()
            .filter(|(id, _)| channels.contains_key(id))
            .map(|(&id, &n)| (id, n))
            .collect();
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
            damage: Damage { messages: own_losses, ..self.damage.clone() },
            cut: self.cut.clone(),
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
        RunInfo {
            scenario_toml: "seed = 3\n".into(),
            metadata,
            started_ns: 5,
            fleet: Vec::new(),
            ..RunInfo::default()
        }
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
        assert!(rec.finished && rec.damage.is_empty() && rec.cut.is_none());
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
        let damage = rec.loss().unwrap();
        assert!(damage.contains("chunk 1 is damaged") && damage.contains("claims"), "{damage}");
        // The rest reads: the summary repeats the channels the damaged chunk declared.
        assert_eq!(rec.count(Topic::State), 300, "{damage}");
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
        assert!(rec.loss().unwrap().contains("cannot take"), "{:?}", rec.damage);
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

    /// A finished recording of about ten chunks of a second of log time each (100 states; a
    /// command beside each state from state 301 on, so the first three hold states only), and
    /// the same file as its recorder left it had it been killed after its last chunk.
    fn damageable() -> (Vec<u8>, Vec<u8>) {
        let file = SharedFile::default();
        let options = WriterOptions { chunk_span_ns: 1_000_000_000, chunk_bytes: 1 << 20 };
        let mut w = RecordingWriter::create(file.clone(), &run_info(), options).unwrap();
        for seq in 1..=1000 {
            let s = state(seq);
            w.write(s.published_ns, &s).unwrap();
            if seq > 300 {
                let c =
                    Command { seq, state_seq: seq, published_ns: s.published_ns + 500, ..Command::default() };
                w.write(s.published_ns + 2000, &c).unwrap();
            }
        }
        w.close_chunk().unwrap();
        let killed = file.bytes();
        w.finish("end of test").unwrap();
        (file.bytes(), killed)
    }

    /// The chunk indexes of a finished file: the first is the channels' chunk.
    fn chunk_indexes(bytes: &[u8]) -> Vec<mcap::records::ChunkIndex> {
        mcap::Summary::read(bytes).unwrap().unwrap().chunk_indexes
    }

    fn in_chunk(m: &RawMessage, chunk: &mcap::records::ChunkIndex) -> bool {
        (chunk.message_start_time..=chunk.message_end_time).contains(&m.log_time)
    }

    /// Messages as compared: channel, sequence, log time, data.
    fn ids(messages: &[RawMessage]) -> Vec<(u16, u32, u64, &[u8])> {
        messages.iter().map(|m| (m.channel, m.sequence, m.log_time, m.data.as_slice())).collect()
    }

    /// Messages of `intact` outside `lost` chunks, per channel id.
    fn lost_in(intact: &Recording, lost: &[&mcap::records::ChunkIndex]) -> BTreeMap<u16, u64> {
        let mut out = BTreeMap::new();
        for m in intact.messages.iter().filter(|m| lost.iter().any(|c| in_chunk(m, c))) {
            *out.entry(m.channel).or_default() += 1;
        }
        out
    }

    fn kept(intact: &Recording, lost: &[&mcap::records::ChunkIndex]) -> Vec<RawMessage> {
        intact.messages.iter().filter(|m| !lost.iter().any(|c| in_chunk(m, c))).cloned().collect()
    }

    /// The report: one flipped byte in an early chunk lost every chunk after it. Now only
    /// that chunk is lost, counted on its channel (from the summary's statistics in a finished
    /// file, from the chunk's message indexes in a killed recorder's), and said.
    #[test]
    fn a_flipped_byte_in_a_chunk_loses_that_chunk_only_and_counts_it_on_its_channel() {
        let (finished, killed) = damageable();
        let intact = Recording::from_bytes(&finished).unwrap();
        let chunks = chunk_indexes(&finished);
        assert!(chunks.len() >= 10, "{}", chunks.len());
        let state = intact.channel_id("/state").unwrap();
        // Chunk 3 (the second of states): states only.
        let victim = &chunks[2];
        let lost = lost_in(&intact, &[victim]);
        assert_eq!(lost.keys().collect::<Vec<_>>(), [&state], "states only");
        let said = format!("messages lost: /state {}", lost[&state]);
        for (name, bytes) in [("finished", &finished), ("killed", &killed)] {
            let mut damaged = bytes.clone();
            let at = (victim.compressed_data_offset().unwrap() + victim.compressed_size / 2) as usize;
            damaged[at] ^= 0x10;
            let rec = Recording::from_bytes(&damaged).unwrap();
            assert!(!rec.finished, "{name}");
            assert_eq!(ids(&rec.messages), ids(&kept(&intact, &[victim])), "{name}: every other chunk reads");
            assert_eq!(rec.damage.messages, lost, "{name}");
            assert!(rec.damage.messages_counted, "{name}");
            assert_eq!((rec.damage.chunks, rec.damage.stretch_count), (1, 1), "{name}");
            assert_eq!(rec.damage.stretches[0].offset, victim.chunk_start_offset, "{name}");
            let why = rec.incomplete().unwrap();
            assert!(why.contains("chunk 3 is damaged") && why.contains(&said), "{name}: {why}");
            assert_eq!(rec.summary().is_some(), name == "finished");
        }
    }

    /// A flipped byte in a chunk's length: the record no longer ends where the next starts. A
    /// finished file resumes at the next record its summary indexes, a killed recorder's at the
    /// next chunk that decodes whole; either way only that chunk is lost.
    #[test]
    fn a_damaged_chunk_length_loses_that_chunk_only() {
        let (finished, killed) = damageable();
        let intact = Recording::from_bytes(&finished).unwrap();
        let chunks = chunk_indexes(&finished);
        let victim = &chunks[4];
        let length_at = victim.chunk_start_offset as usize + 1;
        // A high byte (far past the end) and the lowest (a few bytes off).
        for (byte, flip) in [(5, 0x01), (0, 0x03)] {
            for (name, bytes) in [("finished", &finished), ("killed", &killed)] {
                let mut damaged = bytes.clone();
                damaged[length_at + byte] ^= flip;
                let rec = Recording::from_bytes(&damaged).unwrap();
                let what = format!("{name}, length byte {byte}");
                assert!(!rec.finished, "{what}");
                assert_eq!(ids(&rec.messages), ids(&kept(&intact, &[victim])), "{what}");
                let first = &rec.damage.stretches[0];
                // In a killed recorder's file the chunk's predecessor (a message index) may go
                // too: nothing shows it ends where it claims.
                assert!(
                    (first.offset..first.offset + first.bytes).contains(&victim.chunk_start_offset)
                        && (name == "killed" || first.offset == victim.chunk_start_offset),
                    "{what}: {first:?}"
                );
                let why = rec.loss().unwrap();
                if name == "finished" {
                    // The summary counts what the skipped stretch held.
                    let lost = lost_in(&intact, &[victim]);
                    assert_eq!(rec.damage.messages, lost, "{what}");
                    assert!(rec.damage.messages_counted && rec.damage.chunks == 1, "{what}");
                    let (state, command) =
                        (rec.channel_id("/state").unwrap(), rec.channel_id("/command").unwrap());
                    let said = format!("messages lost: /state {}, /command {}", lost[&state], lost[&command]);
                    assert!(why.contains(&said), "{what}: {why}");
                } else {
                    // Its message indexes went with it: the loss is not counted, and says so.
                    assert!(!rec.damage.messages_counted, "{what}");
                    assert!(
                        why.contains("messages lost: unknown") || why.contains("at least"),
                        "{what}: {why}"
                    );
                }
            }
        }
    }

    /// Cut 1 byte, 100 bytes, half the file: never complete, and every chunk before the cut
    /// reads.
    #[test]
    fn a_file_cut_short_is_never_complete_and_reads_up_to_the_cut() {
        let (finished, _) = damageable();
        let intact = Recording::from_bytes(&finished).unwrap();
        let chunks = chunk_indexes(&finished);
        for cut in [1, 100, finished.len() / 2] {
            let kept_len = finished.len() - cut;
            let rec = Recording::from_bytes(&finished[..kept_len]).unwrap();
            let why = rec.incomplete().unwrap_or_else(|| panic!("cut {cut}: reported complete"));
            assert!(!rec.finished && rec.damage.is_empty(), "cut {cut}: {why}");
            let cut_off: Vec<&mcap::records::ChunkIndex> = chunks
                .iter()
                .filter(|c| (c.chunk_start_offset + c.chunk_length) as usize > kept_len)
                .collect();
            assert_eq!(ids(&rec.messages), ids(&kept(&intact, &cut_off)), "cut {cut}");
            assert_eq!(why.contains("what came after is lost"), cut != 1, "cut {cut}: {why}");
            let end = rec.cut.as_ref().unwrap();
            match cut {
                1 => {
                    assert!(end.after_footer && why.contains("end magic (7 of its 8 bytes)"), "{why}");
                    assert_eq!(rec.messages.len(), intact.messages.len());
                    assert_eq!(rec.summary(), intact.summary(), "the data section is whole");
                }
                100 => {
                    assert!(!end.after_footer && why.contains("without its summary"), "{why}");
                    assert_eq!(rec.messages.len(), intact.messages.len());
                }
                _ => {
                    assert!(why.contains("inside a chunk"), "{why}");
                    assert!(!cut_off.is_empty() && rec.chunks < chunks.len() as u64);
                }
            }
        }
    }

    /// Zeros over a stretch in the middle (the end of one chunk to the start of the one after
    /// next): the chunks it touches are lost, every other reads.
    #[test]
    fn a_zeroed_stretch_loses_the_chunks_it_touches() {
        let (finished, killed) = damageable();
        let intact = Recording::from_bytes(&finished).unwrap();
        let chunks = chunk_indexes(&finished);
        let (first, last) = (&chunks[4], &chunks[6]);
        let from = (first.compressed_data_offset().unwrap() + first.compressed_size / 2) as usize;
        let to = last.chunk_start_offset as usize + 20;
        let touched = [&chunks[4], &chunks[5], &chunks[6]];
        for (name, bytes) in [("finished", &finished), ("killed", &killed)] {
            let mut damaged = bytes.clone();
            damaged[from..to].fill(0);
            let rec = Recording::from_bytes(&damaged).unwrap();
            assert!(!rec.finished, "{name}");
            assert_eq!(ids(&rec.messages), ids(&kept(&intact, &touched)), "{name}");
            assert!(rec.damage.bytes as usize >= to - from, "{name}: {:?}", rec.damage);
            let why = rec.incomplete().unwrap();
            assert!(why.contains("chunk 5 is damaged"), "{name}: {why}");
            if name == "finished" {
                assert_eq!(rec.damage.messages, lost_in(&intact, &touched), "{name}");
                assert_eq!(rec.damage.chunks, 3);
            } else {
                assert!(!rec.damage.messages_counted, "{name}: {why}");
            }
        }
    }

    /// A damaged summary section (its CRC fails): the file is read from its data, all of it, and
    /// not reported finished.
    #[test]
    fn a_damaged_summary_is_read_from_the_data() {
        let (finished, _) = damageable();
        let intact = Recording::from_bytes(&finished).unwrap();
        let summary_start = {
            let footer_at = finished.len() - 8 - 29;
            u64::from_le_bytes(finished[footer_at + 9..footer_at + 17].try_into().unwrap()) as usize
        };
        let mut damaged = finished.clone();
        damaged[summary_start + 40] ^= 0x04;
        let rec = Recording::from_bytes(&damaged).unwrap();
        assert!(!rec.finished && rec.cut.is_none());
        assert_eq!(ids(&rec.messages), ids(&intact.messages));
        assert_eq!(rec.summary(), intact.summary());
        let why = rec.incomplete().unwrap();
        assert!(
            why.contains("summary section is damaged") && why.contains("read from its data section"),
            "{why}"
        );
        assert_eq!(rec.damage.stretch_count, 0, "{why}");
    }

    /// A byte flipped in turn (each of the first 512, where the header and the first records
    /// are, then every 29th: a stride prime to every record size, in the finished file and the
    /// killed one): never a panic, never a message that was not written, at most one chunk's
    /// messages lost, and never a loss that goes unsaid. (Every 7th byte took 45 s of CI.)
    #[test]
    fn any_flipped_byte_loses_at_most_one_chunk_and_never_silently() {
        let (finished, killed) = damageable();
        let intact = Recording::from_bytes(&finished).unwrap();
        let most_per_chunk = chunk_indexes(&finished)
            .iter()
            .map(|c| intact.messages.iter().filter(|m| in_chunk(m, c)).count())
            .max()
            .unwrap();
        let written = ids(&intact.messages);
        for (name, bytes) in [("finished", &finished), ("killed", &killed)] {
            for at in (0..bytes.len()).filter(|&at| at < 512 || at % 29 == 0) {
                let mut damaged = bytes.clone();
                damaged[at] ^= 0x5a;
                let rec = match Recording::from_bytes(&damaged) {
                    Ok(rec) => rec,
                    Err(e) => {
                        assert!(
                            at < 64,
                            "{name}: byte {at} is past the header, yet the file is refused: {e}"
                        );
                        continue;
                    }
                };
                let read = ids(&rec.messages);
                // In file order, each one written.
                let mut rest = written.iter();
                assert!(
                    read.iter().all(|m| rest.any(|w| w == m)),
                    "{name}: byte {at}: a message not written"
                );
                let lost = written.len() - read.len().min(written.len());
                assert!(lost <= most_per_chunk, "{name}: byte {at}: {lost} lost ({:?})", rec.damage);
                if lost > 0 {
                    assert!(
                        !rec.finished && rec.loss().is_some() && rec.incomplete().is_some(),
                        "{name}: byte {at}: {lost} lost silently"
                    );
                }
                if name == "killed" {
                    assert!(!rec.finished, "{name}: byte {at}");
                }
            }
        }
    }

    /// A fleet's vehicle keeps the losses of its own channels.
    #[test]
    fn a_vehicle_view_keeps_its_own_losses() {
        let fleet =
            vec![("a".to_string(), "seed = 7\n".to_string()), ("b".to_string(), "seed = 8\n".to_string())];
        let file = SharedFile::default();
        let options = WriterOptions { chunk_span_ns: 1_000_000_000, chunk_bytes: 1 << 20 };
        let mut w = RecordingWriter::create(file.clone(), &RunInfo { fleet, ..run_info() }, options).unwrap();
        for seq in 1..=400 {
            let vehicle = if seq <= 200 { 0 } else { 1 };
            w.write_vehicle(vehicle, seq * 10_000_000, &state(seq), 1).unwrap();
        }
        w.finish("test").unwrap();
        let mut bytes = file.bytes();
        let victim = &chunk_indexes(&bytes)[1];
        bytes[(victim.compressed_data_offset().unwrap() + 10) as usize] ^= 0x01;
        let rec = Recording::from_bytes(&bytes).unwrap();
        let a_state = rec.channel_id("/a/state").unwrap();
        let lost = rec.damage.messages[&a_state];
        assert_eq!(rec.damage.messages.len(), 1, "{:?}", rec.damage);
        let (a, b) = (rec.vehicle("a").unwrap(), rec.vehicle("b").unwrap());
        assert!(a.loss().unwrap().contains(&format!("messages lost: /state {lost}")), "{:?}", a.loss());
        assert!(b.damage.messages.is_empty() && !b.finished);
        assert_eq!((a.count(Topic::State) as u64 + lost, b.count(Topic::State)), (200, 200));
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
            push(Topic::Tracking, &|b| {
                Tracking { true_position_error_m: [0.5, f64::NAN, -1.0], ..Tracking::default() }.encode(b)
            });
            push(Topic::LoopStats, &|b| stats.encode(b));
            push(Topic::IterationReport, &|b| IterationReport { kp: 0.6, ..Default::default() }.encode(b));
            push(Topic::CurrentGains, &|b| {
                CurrentGains { kp: 0.6, kd: 0.9, from_iteration: 1, method: 2 }.encode(b)
            });
            push(Topic::LearnerProgress, &|b| {
                LearnerProgress { reward: -3.5, ..Default::default() }.encode(b)
            });
            // The 3D scene's messages, as a state of a flight makes them.
            let reference = [rlilc_contract::trajectory::RefPoint::default(); 3];
            let mut scene = crate::scene::Scene::new(&reference, Some("quad1"));
            let mut made = Vec::new();
            scene.on_state(
                &State { attitude_rad: [0.1, -0.2, 0.3], ..state(3) },
                1_800_000_000_000_000_000,
                &mut made,
            );
            for m in &made {
                match m {
                    crate::scene::SceneMessage::Transform(t) => push(Topic::Transforms, &|b| t.encode(b)),
                    crate::scene::SceneMessage::Update(u) => push(Topic::Scene, &|b| u.encode(b)),
                }
            }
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
        // Each channel at least once (the scene makes two transforms: the frame tree and the pose).
        assert_eq!(messages.len(), Topic::ALL.len() + 1);
        for (topic, bytes) in messages {
            let schema = topic.schema();
            jsonschema::meta::validate(&schema)
                .unwrap_or_else(|e| panic!("{}: invalid schema: {e}", topic.name()));
            let validator = jsonschema::validator_for(&schema).unwrap();
            let message: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
            let errors: Vec<String> = validator.iter_errors(&message).map(|e| e.to_string()).collect();
            assert!(errors.is_empty(), "{}: {errors:?}\n{message}", topic.name());
            // And a message without a field does not validate, nor (ours) one with a field more:
            // the schemas say something. Foxglove's admit fields they do not name.
            let mut short = message.clone();
            let first = schema["required"][0].as_str().unwrap();
            short.as_object_mut().unwrap().remove(first);
            assert!(!validator.is_valid(&short), "{} without {first}", topic.name());
            let mut wrong = message.clone();
            wrong.as_object_mut().unwrap().insert("unexpected".into(), 1.into());
            assert_eq!(validator.is_valid(&wrong), topic.is_scene(), "{}", topic.name());
        }
    }
}
