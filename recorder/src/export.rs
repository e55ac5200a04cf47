//! `rlilc export csv`: one CSV file per channel, for pandas and MATLAB.
//!
//! Columns come from the channel's JSON Schema in the file, so any JSON channel exports, also
//! one this build does not know: `log_time_ns`, `publish_time_ns`, then every field in wire
//! order; a fixed-length array becomes one column per element (`true_position_m_0`, `_1`,
//! `_2`: x, y, z), a nested object one column per field (`loop_latency_p50`). A JSON `null` (a
//! float that was not finite) is an empty cell, which pandas and MATLAB read as NaN. The columns
//! of every channel are documented in `docs/RECORDINGS.md`.

use crate::read::Recording;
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
    /// Columns.
    pub columns: usize,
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

/// The data columns of a message schema (without the two time columns), in wire order.
pub fn columns(schema: &Value) -> Result<Vec<Column>, String> {
    let mut out = Vec::new();
    flatten(schema, String::new(), Vec::new(), &mut out)?;
    Ok(out)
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
        for i in 0..n {
            let mut p = path.clone();
            p.push(Step::Index(i));
            flatten(items, format!("{name}_{i}"), p, out)?;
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

/// Writes one CSV file per channel of `recording` into `dir` (created if needed).
pub fn export_csv(recording: &Recording, dir: &Path) -> Result<Vec<Exported>, ExportError> {
    std::fs::create_dir_all(dir)
        .map_err(|source| ExportError::Io { path: dir.display().to_string(), source })?;
    let mut written = Vec::new();
    for (id, channel) in &recording.channels {
        let content = |problem: String| ExportError::Content { topic: channel.topic.clone(), problem };
        if channel.message_encoding != "json" || channel.schema_encoding != "jsonschema" {
            return Err(content(format!(
                "cannot export {} messages with a {:?} schema",
                channel.message_encoding, channel.schema_encoding
            )));
        }
        let schema: Value = serde_json::from_slice(&channel.schema)
            .map_err(|e| content(format!("schema is not JSON: {e}")))?;
        let cols = columns(&schema).map_err(content)?;
        let path = dir.join(file_name(&channel.topic));
        let io = |source| ExportError::Io { path: path.display().to_string(), source };
        let csv_io = |e: csv::Error| io(e.into());
        let mut out = csv::Writer::from_writer(std::fs::File::create(&path).map_err(io)?);
        let header =
            ["log_time_ns", "publish_time_ns"].into_iter().chain(cols.iter().map(|c| c.name.as_str()));
        out.write_record(header).map_err(csv_io)?;
        // One record and one cell buffer, reused for every message.
        let mut record = csv::StringRecord::new();
        let mut text = String::new();
        let mut rows = 0;
        for m in recording.messages.iter().filter(|m| m.channel == *id) {
            let message: Value = serde_json::from_slice(&m.data)
                .map_err(|e| content(format!("message {rows} is not JSON: {e}")))?;
            record.clear();
            record.push_field(itoa::Buffer::new().format(m.log_time));
            record.push_field(itoa::Buffer::new().format(m.publish_time));
            for c in &cols {
                cell(lookup(&message, &c.path), &mut text);
                record.push_field(&text);
            }
            out.write_record(&record).map_err(csv_io)?;
            rows += 1;
        }
        out.flush().map_err(io)?;
        written.push(Exported { topic: channel.topic.clone(), path, rows, columns: cols.len() + 2 });
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::channels::Topic;

    #[test]
    fn file_names() {
        assert_eq!(file_name("/state"), "state.csv");
        assert_eq!(file_name("/recorder/gaps"), "recorder_gaps.csv");
        assert_eq!(file_name("weird topic!"), "weird_topic_.csv");
        assert_eq!(file_name("/"), "channel.csv");
    }

    #[test]
    fn columns_flatten_arrays_and_objects_in_wire_order() {
        let names =
            |t: Topic| -> Vec<String> { columns(&t.schema()).unwrap().into_iter().map(|c| c.name).collect() };
        let state = names(Topic::State);
        assert_eq!(
            &state[..6],
            ["seq", "iteration", "sample", "published_ns", "time_s", "measured_position_m_0"]
        );
        assert_eq!(state.len(), 5 + 6 * 3 + 4 + 4);
        let stats = names(Topic::LoopStats);
        assert_eq!(&stats[..4], ["iteration", "realtime", "loop_latency_count", "loop_latency_p50"]);
        assert!(stats.contains(&"period_jitter_max".to_string()));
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
        for topic in Topic::ALL {
            let file = file_name(topic.name());
            let start = doc.find(&format!("### `{file}`")).unwrap_or_else(|| panic!("no section for {file}"));
            let section = &doc[start + 4..];
            let section = &section[..section.find("\n### ").unwrap_or(section.len())];
            for field in topic.schema()["required"].as_array().unwrap() {
                let field = field.as_str().unwrap();
                assert!(section.contains(&format!("`{field}")), "{file}: column {field} is not documented");
            }
        }
    }
}
