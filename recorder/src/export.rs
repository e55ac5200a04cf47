//! `rlilc export csv`: one CSV file per channel, for pandas and MATLAB.
//!
//! Columns come from the channel's JSON Schema in the file, so any JSON channel exports, also
//! one this build does not know: `log_time_ns`, `publish_time_ns`, `run_time_s` (log time since
//! the recording's first message), for the per-sample channels `phase`, then every field in wire
//! order; a fixed-length array becomes one column per element, named for what the element is
//! ([`element_names`]: `true_position_m_x`, `_y`, `_z`; `attitude_rad_roll`; `inputs_u1`), a
//! nested object one column per field (`loop_latency_p50`). Names that are attributes of a pandas
//! `DataFrame` are renamed ([`column_name`]: `sample` is `sample_index`, `flags` is
//! `state_flags` or `command_flags`). A JSON `null` (a float that was not finite) is an empty
//! cell, which pandas and MATLAB read as NaN.
//!
//! The per-sample channels (`/state`, `/command`, `/tracking`) hold the flight rows only unless
//! all rows are asked for ([`ExportOptions::all_rows`]); their `phase` column says which a row
//! is: `flight`, `idle` (the plant waiting between iterations or after the run) or
//! `past_horizon` (a sample after the iteration's last, answered but not scored). The 3D scene's
//! channels (`/transforms`, `/scene`) are a view of `/state` for Foxglove and are not exported.
//! The columns of every channel are documented in `docs/RECORDINGS.md`.

use crate::channels::Topic;
use crate::read::Recording;
use rlilc_contract::config::Scenario;
use rlilc_contract::wire::{command_flags, state_flags};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// An export that failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// A file could not be written.
    #[error("write {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// A schema or message is not the JSON it should be.
    #[error("{topic}: {problem}")]
    Content {
        /// The channel.
        topic: String,
        /// What is wrong.
        problem: String,
    },
}

/// One CSV file written.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Exported {
    /// The channel's topic.
    pub topic: String,
    /// The file.
    pub path: PathBuf,
    /// Data rows (messages).
    pub rows: usize,
    /// Messages of the channel left out: idle and past-horizon rows without
    /// [`ExportOptions::all_rows`].
    pub left_out: usize,
    /// Columns.
    pub columns: usize,
}

/// What to export.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ExportOptions {
    /// Also the idle and past-horizon rows of the per-sample channels (default: flight rows only).
    pub all_rows: bool,
}

/// What a row of a per-sample channel is (its `phase` column).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// A sample of an iteration, scored in its metrics.
    Flight,
    /// The plant idle: before the first iteration, between the reset handshakes, after the run.
    Idle,
    /// A sample after the iteration's last (answered, not scored).
    PastHorizon,
}

impl Phase {
    /// Its `phase` cell.
    pub fn name(self) -> &'static str {
        match self {
            Self::Flight => "flight",
            Self::Idle => "idle",
            Self::PastHorizon => "past_horizon",
        }
    }
}

/// How a channel's rows are told apart: the per-sample channels by their flags and sample index.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum PhaseRule {
    /// `/state`: idle by its IDLE flag, past the horizon by its sample index (when the recording's
    /// scenario gives the horizon).
    State { horizon: Option<u64> },
    /// `/command`, `/tracking`: past the horizon by the command's PAST_HORIZON flag (`field`).
    Answer { field: &'static str },
}

impl PhaseRule {
    fn of(topic: Topic, horizon: Option<u64>) -> Option<Self> {
        match topic {
            Topic::State => Some(Self::State { horizon }),
            Topic::Command => Some(Self::Answer { field: "flags" }),
            Topic::Tracking => Some(Self::Answer { field: "command_flags" }),
            _ => None,
        }
    }

    fn phase(self, message: &Value) -> Phase {
        let bits = |field: &str| message.get(field).and_then(Value::as_u64).unwrap_or(0);
        match self {
            Self::State { .. } if bits("flags") & u64::from(state_flags::IDLE) != 0 => Phase::Idle,
            Self::State { horizon: Some(horizon) } if bits("sample") > horizon => Phase::PastHorizon,
            Self::State { .. } => Phase::Flight,
            Self::Answer { field } if bits(field) & u64::from(command_flags::PAST_HORIZON) != 0 => {
                Phase::PastHorizon
            }
            Self::Answer { .. } => Phase::Flight,
        }
    }
}

/// The CSV file name of a topic: `/state` -> `state.csv`, `/recorder/gaps` -> `recorder_gaps.csv`.
pub fn file_name(topic: &str) -> String {
    let stem: String = topic
        .trim_start_matches('/')
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() || c == '_' { c } else { '_' })
        .collect();
    format!("{}.csv", if stem.is_empty() { "channel" } else { &stem })
}

/// A column: its name and the path to its value inside a message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Column {
    /// CSV header name.
    pub name: String,
    path: Vec<Step>,
}

#[derive(Debug, Clone, PartialEq, Eq)]
enum Step {
    Key(String),
    Index(usize),
}

/// The data columns of a message schema (without the time and phase columns), in wire order.
/// `stem` is the channel's file stem (`state`), which a renamed `flags` column takes.
pub fn columns(schema: &Value, stem: &str) -> Result<Vec<Column>, String> {
    let mut out = Vec::new();
    flatten(schema, String::new(), Vec::new(), &mut out)?;
    for c in &mut out {
        c.name = column_name(&c.name, stem);
    }
    Ok(out)
}

/// The names of a fixed-length array's elements, after its field's name: what each element is
/// (`contract/src/wire.rs` says it for each field). Three elements are x, y, z unless named
/// otherwise; any other array is numbered from 0.
pub fn element_names(field: &str, len: usize) -> Vec<String> {
    let named: Option<&[&str]> = match (field, len) {
        ("attitude_rad" | "attitude_rate_rad_s", 3) => Some(&["roll", "pitch", "yaw"]),
        // U1's part [N], the pitch and roll set-points' [rad].
        ("feedback" | "feedforward", 3) => Some(&["thrust_n", "pitch_rad", "roll_rad"]),
        ("inputs" | "chattering", 4) => Some(&["u1", "u2", "u3", "u4"]),
        ("rotor_force_n", 4) => Some(&["f1", "f2", "f3", "f4"]),
        (_, 3) => Some(&["x", "y", "z"]),
        _ => None,
    };
    match named {
        Some(names) => names.iter().map(|n| n.to_string()).collect(),
        None => (0..len).map(|i| i.to_string()).collect(),
    }
}

/// Columns whose field name is an attribute of a pandas `DataFrame` (`df.sample` is a method,
/// `df.flags` a property), renamed so that `df.sample_index` and `df.state_flags` mean the
/// column: `sample` is `sample_index`, `flags` is `<stem>_flags` (`state_flags`,
/// `command_flags`). Every other name is the field's.
pub fn column_name(name: &str, stem: &str) -> String {
    match name {
        "sample" => "sample_index".to_string(),
        "flags" => format!("{stem}_flags"),
        _ => name.to_string(),
    }
}

fn flatten(schema: &Value, name: String, path: Vec<Step>, out: &mut Vec<Column>) -> Result<(), String> {
    let kind = schema.get("type");
    if kind == Some(&Value::from("object")) {
        let properties =
            schema.get("properties").and_then(Value::as_object).ok_or("object without properties")?;
        // `required` keeps the declaration order; JSON objects do not.
        let order: Vec<&str> = match schema.get("required").and_then(Value::as_array) {
            Some(r) => r.iter().filter_map(Value::as_str).collect(),
            None => properties.keys().map(String::as_str).collect(),
        };
        for key in order {
            let sub = properties.get(key).ok_or_else(|| format!("required field {key} has no schema"))?;
            let mut p = path.clone();
            p.push(Step::Key(key.to_string()));
            flatten(sub, if name.is_empty() { key.to_string() } else { format!("{name}_{key}") }, p, out)?;
        }
    } else if kind == Some(&Value::from("array")) {
        let n = schema.get("maxItems").and_then(Value::as_u64).ok_or("array without maxItems")? as usize;
        let items = schema.get("items").ok_or("array without items")?;
        for (i, element) in element_names(&name, n).into_iter().enumerate() {
            let mut p = path.clone();
            p.push(Step::Index(i));
            flatten(items, format!("{name}_{element}"), p, out)?;
        }
    } else {
        out.push(Column { name, path });
    }
    Ok(())
}

/// A cell's text: numbers as JSON wrote them, booleans as 1 and 0, nothing for `null`.
fn cell(value: Option<&Value>, out: &mut String) {
    out.clear();
    match value {
        None | Some(Value::Null) => {}
        Some(Value::String(s)) => out.push_str(s),
        Some(Value::Bool(b)) => out.push_str(if *b { "1" } else { "0" }),
        Some(v) => {
            use std::fmt::Write as _;
            let _ = write!(out, "{v}");
        }
    }
}

fn lookup<'a>(message: &'a Value, path: &[Step]) -> Option<&'a Value> {
    path.iter().try_fold(message, |v, step| match step {
        Step::Key(k) => v.get(k),
        Step::Index(i) => v.get(i),
    })
}

/// The horizon (last sample index) of the vehicle whose channel has `metadata`, from its
/// scenario in the recording; `None` without one that reads.
fn horizon_of(recording: &Recording, metadata: &std::collections::BTreeMap<String, String>) -> Option<u64> {
    let name = match metadata.get("vehicle") {
        Some(vehicle) => format!("{vehicle}/{}", crate::writer::SCENARIO_ATTACHMENT),
        None => crate::writer::SCENARIO_ATTACHMENT.to_string(),
    };
    let toml = std::str::from_utf8(&recording.attachments.get(&name)?.1).ok()?;
    Some(Scenario::from_toml(toml, "recording").ok()?.horizon_samples() as u64)
}

/// The channel's topic without a fleet vehicle's prefix (`/quad1/state` is `/state`).
fn own_topic(topic: &str, metadata: &std::collections::BTreeMap<String, String>) -> Option<Topic> {
    let own = match metadata.get("vehicle") {
        Some(vehicle) => topic.strip_prefix(&format!("/{vehicle}"))?,
        None => topic,
    };
    Topic::from_name(own)
}

/// Writes one CSV file per channel of `recording` into `dir` (created if needed), except the 3D
/// scene's ([`Topic::is_scene`]).
pub fn export_csv(
    recording: &Recording,
    dir: &Path,
    options: ExportOptions,
) -> Result<Vec<Exported>, ExportError> {
    std::fs::create_dir_all(dir)
        .map_err(|source| ExportError::Io { path: dir.display().to_string(), source })?;
    // The run's clock starts at the recording's first message.
    let start_ns = recording.messages.iter().map(|m| m.log_time).min().unwrap_or(0);
    let mut written = Vec::new();
    for (id, channel) in &recording.channels {
        let topic = own_topic(&channel.topic, &channel.metadata);
        if topic.is_some_and(Topic::is_scene) {
            continue;
        }
        let content = |problem: String| ExportError::Content { topic: channel.topic.clone(), problem };
        if channel.message_encoding != "json" || channel.schema_encoding != "jsonschema" {
            return Err(content(format!(
                "cannot export {} messages with a {:?} schema",
                channel.message_encoding, channel.schema_encoding
            )));
        }
        let schema: Value = serde_json::from_slice(&channel.schema)
            .map_err(|e| content(format!("schema is not JSON: {e}")))?;
        let file = file_name(&channel.topic);
        // A renamed `flags` column takes the service's name (`state_flags`), else the file's.
        let stem = topic.and_then(Topic::service).unwrap_or_else(|| file.trim_end_matches(".csv"));
        let cols = columns(&schema, stem).map_err(content)?;
        let phases = topic.and_then(|t| PhaseRule::of(t, horizon_of(recording, &channel.metadata)));
        let path = dir.join(&file);
        let io = |source| ExportError::Io { path: path.display().to_string(), source };
        let csv_io = |e: csv::Error| io(e.into());
        let mut out = csv::Writer::from_writer(std::fs::File::create(&path).map_err(io)?);
        let times = ["log_time_ns", "publish_time_ns", "run_time_s"];
        let phase_column = phases.map(|_| "phase");
        let header = times.into_iter().chain(phase_column).chain(cols.iter().map(|c| c.name.as_str()));
        out.write_record(header).map_err(csv_io)?;
        // One record and one cell buffer, reused for every message.
        let mut record = csv::StringRecord::new();
        let mut text = String::new();
        let (mut rows, mut left_out) = (0, 0);
        for m in recording.messages.iter().filter(|m| m.channel == *id) {
            let message: Value = serde_json::from_slice(&m.data)
                .map_err(|e| content(format!("message {} is not JSON: {e}", rows + left_out)))?;
            let phase = phases.map(|rule| rule.phase(&message));
            if !options.all_rows && phase.is_some_and(|p| p != Phase::Flight) {
                left_out += 1;
                continue;
            }
            record.clear();
            record.push_field(itoa::Buffer::new().format(m.log_time));
            record.push_field(itoa::Buffer::new().format(m.publish_time));
            // Whole nanoseconds as seconds: exact to the nanosecond over some 104 days.
            cell(Some(&Value::from(m.log_time.saturating_sub(start_ns) as f64 / 1e9)), &mut text);
            record.push_field(&text);
            if let Some(phase) = phase {
                record.push_field(phase.name());
            }
            for c in &cols {
                cell(lookup(&message, &c.path), &mut text);
                record.push_field(&text);
            }
            out.write_record(&record).map_err(csv_io)?;
            rows += 1;
        }
        out.flush().map_err(io)?;
        let columns = cols.len() + times.len() + phase_column.iter().count();
        written.push(Exported { topic: channel.topic.clone(), path, rows, left_out, columns });
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_names() {
        assert_eq!(file_name("/state"), "state.csv");
        assert_eq!(file_name("/recorder/gaps"), "recorder_gaps.csv");
        assert_eq!(file_name("weird topic!"), "weird_topic_.csv");
        assert_eq!(file_name("/"), "channel.csv");
    }

    fn names(t: Topic) -> Vec<String> {
        columns(&t.schema(), t.service().unwrap_or("gaps")).unwrap().into_iter().map(|c| c.name).collect()
    }

    #[test]
    fn columns_flatten_arrays_and_objects_in_wire_order() {
        let state = names(Topic::State);
        assert_eq!(
            &state[..8],
            [
                "seq",
                "iteration",
                "sample_index",
                "published_ns",
                "time_s",
                "measured_position_m_x",
                "measured_position_m_y",
                "measured_position_m_z"
            ]
        );
        assert_eq!(state.len(), 5 + 6 * 3 + 4 + 4);
        for name in ["attitude_rad_roll", "attitude_rate_rad_s_yaw", "rotor_force_n_f4", "state_flags"] {
            assert!(state.contains(&name.to_string()), "{name} in {state:?}");
        }
        let command = names(Topic::Command);
        for name in
            ["inputs_u1", "feedback_thrust_n", "feedforward_roll_rad", "command_flags", "sample_index"]
        {
            assert!(command.contains(&name.to_string()), "{name} in {command:?}");
        }
        let tracking = names(Topic::Tracking);
        assert!(tracking.contains(&"true_position_error_m_z".to_string()), "{tracking:?}");
        assert!(names(Topic::IterationReport).contains(&"axis_error_m_s_y".to_string()));
        let stats = names(Topic::LoopStats);
        assert_eq!(&stats[..4], ["iteration", "realtime", "loop_latency_count", "loop_latency_p50"]);
        assert!(stats.contains(&"period_jitter_max".to_string()));
        assert_eq!(element_names("commander", 2), ["0", "1"]);
    }

    /// No column is an attribute of a pandas DataFrame, so `df.<column>` is the column (the
    /// attributes and methods of pandas 2 whose names are short words like ours).
    #[test]
    fn no_column_shadows_a_pandas_attribute() {
        const PANDAS: &[&str] = &[
            "T", "abs", "add", "all", "any", "at", "attrs", "axes", "count", "cov", "diff", "div", "dot",
            "drop", "dtypes", "empty", "eq", "eval", "filter", "first", "flags", "get", "head", "iat",
            "iloc", "index", "info", "items", "keys", "kurt", "last", "loc", "max", "mean", "median", "melt",
            "min", "mod", "mode", "mul", "ndim", "pipe", "plot", "pop", "pow", "prod", "product", "query",
            "rank", "round", "sample", "sem", "shape", "size", "skew", "std", "style", "sub", "sum", "tail",
            "values", "var", "where",
        ];
        for topic in Topic::ALL.into_iter().filter(|t| !t.is_scene()) {
            for name in names(topic) {
                assert!(!PANDAS.contains(&name.as_str()), "{}: column {name}", topic.name());
            }
        }
    }

    #[test]
    fn rows_are_told_apart_by_phase() {
        let state = |flags: u32, sample: u32| serde_json::json!({ "flags": flags, "sample": sample });
        let rule = PhaseRule::State { horizon: Some(6000) };
        assert_eq!(rule.phase(&state(state_flags::GROUND_TRUTH, 6000)), Phase::Flight);
        assert_eq!(rule.phase(&state(state_flags::IDLE | state_flags::GROUND_TRUTH, 0)), Phase::Idle);
        assert_eq!(rule.phase(&state(0, 6001)), Phase::PastHorizon);
        assert_eq!(PhaseRule::State { horizon: None }.phase(&state(0, 6001)), Phase::Flight);
        let answer = PhaseRule::of(Topic::Tracking, None).unwrap();
        let past = command_flags::PAST_HORIZON | command_flags::FEEDFORWARD_ACTIVE;
        assert_eq!(answer.phase(&serde_json::json!({ "command_flags": past })), Phase::PastHorizon);
        assert_eq!(answer.phase(&serde_json::json!({ "command_flags": 1 })), Phase::Flight);
        assert_eq!(PhaseRule::of(Topic::LoopStats, None), None);
    }

    #[test]
    fn cells_quote_strings_and_leave_nulls_empty() {
        let mut writer = csv::Writer::from_writer(Vec::new());
        let mut text = String::new();
        let mut record = csv::StringRecord::new();
        let values = [Value::Null, "a,b".into(), "say \"hi\"".into(), 1.5.into(), 7u64.into(), true.into()];
        for v in &values {
            cell(Some(v), &mut text);
            record.push_field(&text);
        }
        writer.write_record(&record).unwrap();
        let line = String::from_utf8(writer.into_inner().unwrap()).unwrap();
        assert_eq!(line, ",\"a,b\",\"say \"\"hi\"\"\",1.5,7,1\n");
    }

    /// The CSV columns are documented: every field of every channel appears in its section of
    /// docs/RECORDINGS.md.
    #[test]
    fn every_column_is_documented() {
        let doc = include_str!("../../docs/RECORDINGS.md");
        for topic in Topic::ALL.into_iter().filter(|t| !t.is_scene()) {
            let file = file_name(topic.name());
            let start = doc.find(&format!("### `{file}`")).unwrap_or_else(|| panic!("no section for {file}"));
            let section = &doc[start + 4..];
            let section = &section[..section.find("\n### ").unwrap_or(section.len())];
            for field in topic.schema()["required"].as_array().unwrap() {
                let field = column_name(field.as_str().unwrap(), topic.service().unwrap_or("gaps"));
                assert!(section.contains(&format!("`{field}")), "{file}: column {field} is not documented");
            }
            if PhaseRule::of(topic, None).is_some() {
                assert!(section.contains("`phase`"), "{file}: the phase column is not documented");
            }
        }
    }
}
