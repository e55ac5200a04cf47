//! JSON encoding of the recorded messages, their JSON Schemas, and decoding back.
//!
//! All three come from the serde and schemars derives on the wire structs in
//! `rlilc_contract::wire`, so the schema cannot disagree with the encoder and a field added to a
//! wire type is recorded without a line here: the JSON field names are the Rust field names, and
//! the schemas' descriptions are the fields' doc comments (one source, also rustdoc's).
//!
//! Numbers: integers as JSON integers; floats in shortest round-trip form; a float that is not
//! finite (a NaN command the plant rejected, for instance) becomes `null` (serde_json writes every
//! non-finite float so), which the schemas permit, and decodes back to NaN ([`Record::from_json`]).

use rlilc_contract::wire::*;
use schemars::generate::SchemaSettings;
use schemars::transform::RecursiveTransform;
use schemars::{JsonSchema, Schema};
use serde::de::{
    self, DeserializeOwned, DeserializeSeed, Error as _, IntoDeserializer, MapAccess, SeqAccess, Visitor,
};
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// The JSON Schema dialect of every schema (what Foxglove and PlotJuggler read).
pub const SCHEMA_DIALECT: &str = "https://json-schema.org/draft/2020-12/schema";

/// A message whose JSON does not match its schema.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    /// Not JSON at all.
    #[error("not JSON: {0}")]
    Syntax(#[from] serde_json::Error),
    /// A field is missing or has the wrong type or range.
    #[error("field `{field}`: {problem}")]
    Field {
        /// The field's path: `kp`, `inputs[2]`, `loop_latency.p50`; `(message)` for the whole.
        field: String,
        /// What is wrong with it, in serde's words.
        problem: String,
    },
}

impl de::Error for DecodeError {
    fn custom<T: std::fmt::Display>(problem: T) -> Self {
        DecodeError::Field { field: String::new(), problem: problem.to_string() }
    }

    fn missing_field(field: &'static str) -> Self {
        DecodeError::Field { field: field.into(), problem: "missing".into() }
    }
}

impl DecodeError {
    /// The error, as seen from the object or array that holds the value: `step` (a field name
    /// or `[i]`) is prepended to the path.
    fn within(self, step: &str) -> Self {
        match self {
            DecodeError::Field { field, problem } => {
                let field = match field.chars().next() {
                    None => step.to_owned(),
                    Some('[') => format!("{step}{field}"),
                    Some(_) => format!("{step}.{field}"),
                };
                DecodeError::Field { field, problem }
            }
            syntax => syntax,
        }
    }
}

/// A struct recorded as one JSON object on a channel.
pub trait Record: Serialize + DeserializeOwned + JsonSchema {
    /// Name of the schema: the iceoryx2 `type_name` for wire types (`rlilc::State.v1`), so the
    /// file says which contract version produced it.
    fn type_name() -> &'static str;

    /// Appends the JSON object to `out` (the writer reuses one buffer: no allocation once it
    /// has grown).
    fn encode(&self, out: &mut Vec<u8>) {
        // Writing into a Vec cannot fail, nor can serializing numbers, arrays, structs and
        // strings (serde_json refuses only maps with non-string keys, which no record has).
        serde_json::to_writer(out, self).expect("a record serializes");
    }

    /// The complete JSON Schema document of a channel carrying this record: draft 2020-12,
    /// nested structs inline, `title` the [`Record::type_name`].
    fn schema() -> Value {
        let generator = SchemaSettings::draft2020_12()
            .with(|s| s.inline_subschemas = true)
            .with_transform(RecursiveTransform(as_recorded))
            .into_generator();
        let mut schema = generator.into_root_schema_for::<Self>();
        schema.insert("title".into(), Self::type_name().into());
        schema.to_value()
    }

    /// Parses a message's bytes; `null` where a float belongs reads as NaN. An error names the
    /// field (its path).
    fn from_json(bytes: &[u8]) -> Result<Self, DecodeError> {
        let value: Value = serde_json::from_slice(bytes)?;
        Self::deserialize(Json(&value)).map_err(|e| match e {
            DecodeError::Field { field, problem } if field.is_empty() => {
                DecodeError::Field { field: "(message)".into(), problem }
            }
            e => e,
        })
    }
}

/// What schemars derives, as the recorder writes it: a float may be `null` (not finite), an
/// object has exactly its fields, a `u32` says its maximum, and descriptions are plain text
/// (rustdoc's line breaks and link brackets dropped). schemars's `format` annotations (`double`,
/// `uint64`: not formats JSON Schema defines) are left out; the bounds say the same.
fn as_recorded(schema: &mut Schema) {
    let Some(object) = schema.as_object_mut() else { return };
    if object.get("type").and_then(Value::as_str) == Some("number") {
        object.insert("type".into(), serde_json::json!(["number", "null"]));
    }
    if object.remove("format").as_ref().and_then(Value::as_str) == Some("uint32") {
        object.insert("maximum".into(), u32::MAX.into());
    }
    if object.contains_key("properties") {
        object.insert("additionalProperties".into(), false.into());
    }
    if let Some(Value::String(description)) = object.get_mut("description") {
        *description = plain_text(description);
    }
}

/// A doc comment as one paragraph per line: rustdoc's wrapped lines joined, intra-doc links
/// (``[`State`]``) written as code (`` `State` ``); units in brackets (`[m/s]`) stay.
fn plain_text(doc: &str) -> String {
    doc.split("\n\n")
        .map(|paragraph| paragraph.split('\n').map(str::trim).collect::<Vec<_>>().join(" "))
        .collect::<Vec<_>>()
        .join("\n")
        .replace("[`", "`")
        .replace("`]", "`")
}

/// Reads a parsed message into a record: serde_json's own reading of a [`Value`], except that
/// `null` is a float's NaN, and that an error says where it is.
#[derive(Debug, Clone, Copy)]
struct Json<'a>(&'a Value);

impl<'de> de::Deserializer<'de> for Json<'de> {
    type Error = DecodeError;

    fn deserialize_any<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DecodeError> {
        match self.0 {
            Value::Null => visitor.visit_unit(),
            Value::Bool(b) => visitor.visit_bool(*b),
            Value::Number(n) => match (n.as_u64(), n.as_i64(), n.as_f64()) {
                (Some(u), _, _) => visitor.visit_u64(u),
                (None, Some(i), _) => visitor.visit_i64(i),
                (None, None, Some(f)) => visitor.visit_f64(f),
                // Only with serde_json's arbitrary precision, which this crate does not enable.
                (None, None, None) => Err(DecodeError::custom(format!("unreadable number {n}"))),
            },
            Value::String(s) => visitor.visit_borrowed_str(s),
            Value::Array(items) => {
                let mut seq = Elements { items: items.iter(), index: 0 };
                let value = visitor.visit_seq(&mut seq)?;
                match seq.items.len() {
                    0 => Ok(value),
                    _ => Err(DecodeError::invalid_length(items.len(), &"fewer elements in array")),
                }
            }
            Value::Object(map) => visitor.visit_map(Fields { entries: map.iter(), value: None }),
        }
    }

    fn deserialize_f64<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DecodeError> {
        match self.0 {
            Value::Null => visitor.visit_f64(f64::NAN),
            _ => self.deserialize_any(visitor),
        }
    }

    fn deserialize_option<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DecodeError> {
        match self.0 {
            Value::Null => visitor.visit_none(),
            _ => visitor.visit_some(self),
        }
    }

    /// A struct only from an object (serde would also take an array, field by field).
    fn deserialize_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        _fields: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, DecodeError> {
        match self.0 {
            Value::Object(_) => self.deserialize_any(visitor),
            other => Err(DecodeError::invalid_type(unexpected(other), &visitor)),
        }
    }

    fn deserialize_newtype_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        visitor: V,
    ) -> Result<V::Value, DecodeError> {
        visitor.visit_newtype_struct(self)
    }

    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 char str string bytes byte_buf unit
        unit_struct seq tuple tuple_struct map enum identifier ignored_any
    }
}

/// What a value is, for an error message.
fn unexpected(value: &Value) -> de::Unexpected<'_> {
    match value {
        Value::Null => de::Unexpected::Unit,
        Value::Bool(b) => de::Unexpected::Bool(*b),
        Value::Number(n) => match (n.as_u64(), n.as_i64()) {
            (Some(u), _) => de::Unexpected::Unsigned(u),
            (None, Some(i)) => de::Unexpected::Signed(i),
            (None, None) => de::Unexpected::Float(n.as_f64().unwrap_or(f64::NAN)),
        },
        Value::String(s) => de::Unexpected::Str(s),
        Value::Array(_) => de::Unexpected::Seq,
        Value::Object(_) => de::Unexpected::Map,
    }
}

/// The elements of a JSON array, each read with [`Json`].
struct Elements<'a> {
    items: std::slice::Iter<'a, Value>,
    index: usize,
}

impl<'de> SeqAccess<'de> for Elements<'de> {
    type Error = DecodeError;

    fn next_element_seed<T: DeserializeSeed<'de>>(
        &mut self,
        seed: T,
    ) -> Result<Option<T::Value>, DecodeError> {
        let Some(item) = self.items.next() else { return Ok(None) };
        let index = self.index;
        self.index += 1;
        seed.deserialize(Json(item)).map(Some).map_err(|e| e.within(&format!("[{index}]")))
    }

    fn size_hint(&self) -> Option<usize> {
        Some(self.items.len())
    }
}

/// The fields of a JSON object, each value read with [`Json`].
struct Fields<'a> {
    entries: serde_json::map::Iter<'a>,
    value: Option<(&'a str, &'a Value)>,
}

impl<'de> MapAccess<'de> for Fields<'de> {
    type Error = DecodeError;

    fn next_key_seed<K: DeserializeSeed<'de>>(&mut self, seed: K) -> Result<Option<K::Value>, DecodeError> {
        let Some((key, value)) = self.entries.next() else { return Ok(None) };
        self.value = Some((key, value));
        seed.deserialize(key.as_str().into_deserializer()).map(Some)
    }

    fn next_value_seed<V: DeserializeSeed<'de>>(&mut self, seed: V) -> Result<V::Value, DecodeError> {
        let (key, value) = self.value.take().ok_or_else(|| DecodeError::custom("a value without its key"))?;
        seed.deserialize(Json(value)).map_err(|e| e.within(key))
    }

    fn size_hint(&self) -> Option<usize> {
        Some(self.entries.len())
    }
}

/// The wire types recorded on a channel, named by their iceoryx2 type name.
macro_rules! wire_records {
    ($($ty:ty),+ $(,)?) => {
        $(impl Record for $ty {
            fn type_name() -> &'static str {
                rlilc_contract::layout::type_name_of::<$ty>()
            }
        })+
    };
}

wire_records!(State, Command, Tracking, LoopStats, IterationReport, CurrentGains, LearnerProgress);

/// Recorder: a break in a channel's sequence numbers (what it writes on `/recorder/gaps`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct GapEvent {
    /// Topic of the channel, e.g. `/state`.
    pub topic: String,
    /// `gap` (samples missing) or `restart` (the sequence went back: the publisher restarted).
    pub kind: String,
    /// Sequence key expected next (seq, or iteration for report channels).
    pub expected: u64,
    /// Sequence key received instead.
    pub received: u64,
    /// Samples (or iterations) missing; 0 for a restart.
    pub missing: u64,
}

impl Record for GapEvent {
    fn type_name() -> &'static str {
        "rlilc::recorder::GapEvent.v1"
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn round_trip<R: Record + PartialEq + std::fmt::Debug>(r: &R) -> Value {
        let mut out = Vec::new();
        r.encode(&mut out);
        let back = R::from_json(&out).unwrap();
        assert_eq!(&back, r);
        serde_json::from_slice(&out).unwrap()
    }

    #[test]
    fn state_round_trips_with_rust_field_names() {
        let s = State {
            seq: 7,
            iteration: 2,
            sample: 6000,
            published_ns: 1_234_567_890_123,
            time_s: 60.0,
            true_position_m: [144.0, 38.197_186_342_054_88, -1e-12],
            rotor_force_n: [1.5, 2.5, 3.5, 4.5],
            applied_command_seq: NO_COMMAND,
            flags: state_flags::GROUND_TRUTH | state_flags::SATURATED,
            ..State::default()
        };
        let v = round_trip(&s);
        assert_eq!(v["seq"], 7);
        assert_eq!(v["true_position_m"][1], 38.197_186_342_054_88);
        assert_eq!(v["applied_command_seq"], u64::MAX);
        assert_eq!(v.as_object().unwrap().len(), 16);
    }

    /// The encoder writes fields in wire order, floats in shortest round-trip form, no spaces:
    /// what the hand-written encoder before serde wrote, byte for byte.
    #[test]
    fn the_encoding_is_compact_and_in_wire_order() {
        let gains = CurrentGains { kp: 0.6, kd: -1e-12, from_iteration: 3, method: 2 };
        let mut out = b"left over".to_vec();
        out.clear();
        gains.encode(&mut out);
        assert_eq!(out, br#"{"kp":0.6,"kd":-1e-12,"from_iteration":3,"method":2}"#);
        let gap =
            GapEvent { topic: "/a\"b".into(), kind: "gap".into(), expected: 1, received: 3, missing: 2 };
        out.clear();
        gap.encode(&mut out);
        assert_eq!(out, br#"{"topic":"/a\"b","kind":"gap","expected":1,"received":3,"missing":2}"#);
    }

    #[test]
    fn nested_percentiles_round_trip() {
        let mut s = LoopStats::default();
        s.loop_latency = LatencyPercentiles {
            count: 60_010,
            p50: 2300,
            p90: 2700,
            p99: 4000,
            p999: 85_000,
            max: 9_445_000,
        };
        s.end_of_run = 1;
        let v = round_trip(&s);
        assert_eq!(v["loop_latency"]["p999"], 85_000);
    }

    #[test]
    fn non_finite_floats_become_null_and_decode_to_nan() {
        let c = Command { inputs: [f64::NAN, f64::INFINITY, 1.0, -0.0], ..Command::default() };
        let mut out = Vec::new();
        c.encode(&mut out);
        let v: Value = serde_json::from_slice(&out).unwrap();
        assert_eq!(v["inputs"], json!([null, null, 1.0, -0.0]));
        let back = Command::from_json(&out).unwrap();
        assert!(back.inputs[0].is_nan() && back.inputs[1].is_nan());
        assert_eq!(back.inputs[2], 1.0);
        assert_eq!(back.inputs[3].to_bits(), (-0.0f64).to_bits());
    }

    /// Every float of every channel may be `null` in a message, and reads back as NaN: a
    /// float field that would refuse `null` fails here, whichever type it is added to.
    #[test]
    fn every_float_of_every_record_reads_null_as_nan() {
        /// The message's JSON with `null` wherever the schema says a float goes.
        fn nulled(value: &mut Value, schema: &Value) {
            match value {
                Value::Object(fields) => {
                    for (name, field) in fields.iter_mut() {
                        nulled(field, &schema["properties"][name]);
                    }
                }
                Value::Array(items) => items.iter_mut().for_each(|item| nulled(item, &schema["items"])),
                v if schema["type"] == json!(["number", "null"]) => *v = Value::Null,
                _ => {}
            }
        }
        fn check<R: Record + Default>() -> usize {
            let mut out = Vec::new();
            R::default().encode(&mut out);
            let mut value: Value = serde_json::from_slice(&out).unwrap();
            nulled(&mut value, &R::schema());
            let text = value.to_string();
            let back = R::from_json(text.as_bytes()).unwrap_or_else(|e| panic!("{}: {e}", R::type_name()));
            out.clear();
            back.encode(&mut out);
            // NaN is written as null again, so the round trip is the nulled message itself.
            assert_eq!(serde_json::from_slice::<Value>(&out).unwrap(), value, "{}", R::type_name());
            text.matches("null").count()
        }
        assert_eq!(check::<State>(), 1 + 6 * 3 + 4);
        assert_eq!(check::<Command>(), 4 + 3 + 3);
        assert_eq!(check::<Tracking>(), 3 + 3 + 1 + 3 + 3 + 1 + 3);
        assert_eq!(check::<LoopStats>(), 0);
        assert_eq!(check::<IterationReport>(), 2 + 1 + 3 + 6 + 4);
        assert_eq!(check::<CurrentGains>(), 2);
        assert_eq!(check::<LearnerProgress>(), 6);
    }

    #[test]
    fn floats_round_trip_bit_for_bit() {
        // Pseudo-random bit patterns over the whole finite range, and the physics' typical scales.
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        let mut out = Vec::new();
        for i in 0..20_000 {
            let v = if i % 2 == 0 {
                f64::from_bits(next())
            } else {
                (next() as f64 / u64::MAX as f64 - 0.5) * 300.0
            };
            if !v.is_finite() {
                continue;
            }
            out.clear();
            CurrentGains { kp: v, ..CurrentGains::default() }.encode(&mut out);
            let back = CurrentGains::from_json(&out).unwrap().kp;
            assert_eq!(back.to_bits(), v.to_bits(), "{v:e} -> {}", String::from_utf8_lossy(&out));
        }
    }

    #[test]
    fn decoding_names_the_bad_field() {
        fn decode<R: Record>(json: &str) -> Result<(), DecodeError> {
            R::from_json(json.as_bytes()).map(drop)
        }
        let gains = decode::<CurrentGains>;
        let edited = |value: Value, edit: &dyn Fn(&mut Value)| {
            let mut value = value;
            edit(&mut value);
            value.to_string()
        };
        let stats = serde_json::to_value(LoopStats::default()).unwrap();
        let command = serde_json::to_value(Command::default()).unwrap();
        for (result, field) in [
            (gains(r#"{"kp":1.0,"kd":2.0,"from_iteration":-1,"method":2}"#), "from_iteration"),
            (gains(r#"{"kp":1.0,"kd":2.0,"method":2}"#), "from_iteration"),
            (gains(r#"{"kp":"x","kd":2.0,"from_iteration":1,"method":2}"#), "kp"),
            (gains(r#"{"kp":1.0,"kd":2.0,"from_iteration":4294967296,"method":2}"#), "from_iteration"),
            (gains(r#"{"kp":1.0,"kd":2.0,"from_iteration":1.5,"method":2}"#), "from_iteration"),
            (gains("[1.0, 2.0, 1, 2]"), "(message)"),
            (gains("7"), "(message)"),
            (
                decode::<LoopStats>(&edited(stats.clone(), &|v| v["loop_latency"]["p50"] = "x".into())),
                "loop_latency.p50",
            ),
            (
                decode::<LoopStats>(&edited(stats.clone(), &|v| {
                    v["period_jitter"].as_object_mut().unwrap().remove("max");
                })),
                "period_jitter.max",
            ),
            (decode::<Command>(&edited(command.clone(), &|v| v["inputs"] = json!([1.0, 2.0]))), "inputs"),
            (
                decode::<Command>(&edited(command.clone(), &|v| v["inputs"] = json!([1, 2, 3, 4, 5]))),
                "inputs",
            ),
            (
                decode::<Command>(&edited(command.clone(), &|v| v["inputs"] = json!([1, 2, true, 4]))),
                "inputs[2]",
            ),
            (
                decode::<GapEvent>(r#"{"topic":1,"kind":"gap","expected":1,"received":3,"missing":2}"#),
                "topic",
            ),
        ] {
            match result {
                Err(DecodeError::Field { field: f, problem }) => {
                    assert_eq!(f, field, "{problem}");
                    assert!(!problem.is_empty());
                }
                other => panic!("{field}: {other:?}"),
            }
        }
        assert!(matches!(gains(r#"{"kp":"#), Err(DecodeError::Syntax(_))));
        let e = gains(r#"{"kp":1.0,"kd":2.0,"method":2}"#).unwrap_err();
        assert_eq!(e.to_string(), "field `from_iteration`: missing");
    }

    /// Whatever the bytes, decoding answers (an error or a record), never panics.
    #[test]
    fn decoding_arbitrary_bytes_does_not_panic() {
        let good = {
            let mut out = Vec::new();
            LoopStats::default().encode(&mut out);
            out
        };
        let mut x = 0x2545_f491_4f6c_dd1du64;
        for _ in 0..20_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let mut bytes = good.clone();
            let at = (x % bytes.len() as u64) as usize;
            match x >> 60 {
                0..=5 => bytes[at] = b"{}[],:\"0-.en"[(x >> 8) as usize % 12],
                6..=10 => bytes.truncate(at),
                _ => bytes.insert(at, (x >> 16) as u8),
            }
            let _ = LoopStats::from_json(&bytes);
            let _ = GapEvent::from_json(&bytes);
        }
    }

    #[test]
    fn schema_lists_every_field_in_order_with_a_description() {
        let schema = State::schema();
        assert_eq!(schema["$schema"], SCHEMA_DIALECT);
        assert_eq!(schema["title"], "rlilc::State.v1");
        let properties = schema["properties"].as_object().unwrap();
        let required: Vec<&str> =
            schema["required"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
        // `properties` is a JSON object (unordered); `required` keeps the wire order.
        let mut names: Vec<&str> = properties.keys().map(String::as_str).collect();
        let mut sorted = required.clone();
        names.sort_unstable();
        sorted.sort_unstable();
        assert_eq!(names, sorted);
        assert_eq!(required.first(), Some(&"seq"));
        assert_eq!(required[4], "time_s");
        assert_eq!(required.last(), Some(&"flags"));
        assert!(properties.values().all(|p| p["description"].as_str().is_some_and(|d| !d.is_empty())));
        assert_eq!(properties["rotor_force_n"]["minItems"], 4);
        assert_eq!(properties["rotor_force_n"]["items"]["type"], json!(["number", "null"]));
        assert_eq!(properties["iteration"]["maximum"], u32::MAX);
        assert_eq!(properties["seq"]["minimum"], 0);
        let nested = &LoopStats::schema()["properties"]["loop_latency"];
        assert_eq!(nested["properties"]["p50"]["type"], "integer");
        assert_eq!(nested["additionalProperties"], false);
        assert_eq!(nested["description"], "State published -> command received at the plant.");
    }

    /// The descriptions are the wire types' doc comments, as plain text.
    #[test]
    fn descriptions_are_the_doc_comments_as_plain_text() {
        let schema = State::schema();
        assert_eq!(
            schema["description"],
            "One sample of the vehicle, published by the plant once per period (100 Hz)."
        );
        assert_eq!(
            schema["properties"]["true_position_m"]["description"],
            "Ground-truth position (see `state_flags::GROUND_TRUTH`); metrics use this [m, NED]."
        );
        assert_eq!(
            schema["properties"]["applied_command_seq"]["description"],
            "Sequence number of the command applied in the step that produced this state (`u64::MAX` when \
             none was: idle, failsafe or first sample)."
        );
        let command = Command::schema();
        assert_eq!(
            command["description"],
            "Control inputs answering one `State`, published by the controller.\nThe loop-latency stamps travel \
             with it: the plant subtracts `state_published_ns` from its own receive time, and splits the total \
             with `received_ns` and `published_ns`."
        );
        assert_eq!(plain_text("a [`b`] [m/s]\nc\n\nd"), "a `b` [m/s] c\nd");
    }

    /// The flags and method fields spell out their bits and codes, as the contract's tables have them.
    #[test]
    fn flag_and_method_descriptions_follow_the_tables() {
        let description = |schema: Value, field: &str| {
            schema["properties"][field]["description"].as_str().unwrap().to_owned()
        };
        let words = |name: &str| name.to_lowercase().replace('_', " ");
        for (text, table) in [
            (description(State::schema(), "flags"), state_flags::ALL),
            (description(Command::schema(), "flags"), command_flags::ALL),
        ] {
            for &(name, bit, _) in table {
                assert!(text.contains(&format!("{bit} {}", words(name))), "{text} lacks {name}");
            }
        }
        for text in [
            description(Command::schema(), "method"),
            description(IterationReport::schema(), "method"),
            description(CurrentGains::schema(), "method"),
        ] {
            for m in Method::ALL {
                assert!(text.contains(&format!("{} {m}", m as u32)), "{text} lacks {m}");
            }
        }
    }
}
