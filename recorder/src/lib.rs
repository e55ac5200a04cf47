//! The recorder: every publish-subscribe service of a pipeline, losslessly, into one MCAP file
//! per run that Foxglove and PlotJuggler open without plugins; and the tools that read it back.
//!
//! - [`json`]: JSON encoding of each wire message, its JSON Schema, decoding back.
//! - [`channels`]: the channels of a recording (one per service, plus the gap log).
//! - [`scene`]: Foxglove's 3D view (frame tree, the vehicle's pose, reference and flown paths).
//! - [`timebase`]: the log times a viewer plays (wall clock in realtime, simulated in lockstep).
//! - [`writer`]: the MCAP file (metadata, scenario, schemas, bounded LZ4 chunks, summary).
//! - [`read`]: reading a recording back, also one whose recorder was killed or a damaged one.
//! - [`report`], [`plot`]: `rlilc report`, a summary table and PNG + SVG plots.
//! - [`export`]: `rlilc export csv`, one CSV file per channel.
//! - [`tools`]: the `rlilc report` and `rlilc export csv` commands.
//! - [`process`]: the recorder process (the only module that touches iceoryx2 ports).
//!
//! ```
//! use rlilc_contract::wire::State;
//! use rlilc_recorder::{read::Recording, writer::{RecordingWriter, RunInfo, WriterOptions}};
//!
//! let mut file = std::io::Cursor::new(Vec::new());
//! let mut w = RecordingWriter::create(&mut file, &RunInfo::default(), WriterOptions::default()).unwrap();
//! for seq in 1..=3 {
//!     w.write(seq * 10_000_000, &State { seq, ..State::default() }).unwrap();
//! }
//! let (_, totals) = w.finish("end").unwrap();
//! assert_eq!(totals.gaps(), 0);
//!
//! let rec = Recording::from_bytes(file.get_ref()).unwrap();
//! let states = rec.decode::<State>().unwrap();
//! assert_eq!(states.iter().map(|s| s.value.seq).collect::<Vec<_>>(), [1, 2, 3]);
//! assert!(rec.finished);
//! ```

pub mod channels;
pub mod export;
pub mod json;
pub mod plot;
pub mod process;
pub mod read;
pub mod report;
pub mod scene;
pub mod timebase;
pub mod tools;
pub mod writer;
