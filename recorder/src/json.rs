//! JSON encoding of the recorded messages, their JSON Schemas, and decoding back.
//!
//! One declaration per message ([`record!`]) produces all three, so the schema cannot disagree
//! with the encoder: the JSON field names are the Rust field names of the wire structs (their doc
//! comments in `rlilc_contract::wire` are the full reference), and the encoder destructures each
//! struct without `..`, so a field added to a wire type fails to compile here until it is
//! recorded too.
//!
//! Numbers: integers as JSON integers; floats in shortest round-trip form; a float that is not
//! finite (a NaN command the plant rejected, for instance) becomes `null`, which JSON allows and
//! the schemas say, and decodes back to NaN.

use rlilc_contract::layout::WireLayout;
use rlilc_contract::wire::*;
use serde_json::{Map, Value, json};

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
        /// The field's name.
        field: &'static str,
        /// What is wrong with it.
        problem: &'static str,
    },
}

fn bad(field: &'static str, problem: &'static str) -> DecodeError {
    DecodeError::Field { field, problem }
}

/// A value that can be a field of a recorded message.
pub trait JsonField: Sized {
    /// The field's JSON Schema, with `description`.
    fn field_schema(description: &str) -> Value;
    /// Appends the field's JSON to `out`.
    fn encode_field(&self, out: &mut Vec<u8>);
    /// Reads the field back (`field` names it in errors).
    fn decode_field(value: &Value, field: &'static str) -> Result<Self, DecodeError>;
}

impl JsonField for u64 {
    fn field_schema(description: &str) -> Value {
        json!({"type": "integer", "minimum": 0, "description": description})
    }
    fn encode_field(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(itoa::Buffer::new().format(*self).as_bytes());
    }
    fn decode_field(value: &Value, field: &'static str) -> Result<Self, DecodeError> {
        value.as_u64().ok_or_else(|| bad(field, "expected an unsigned integer"))
    }
}

impl JsonField for u32 {
    fn field_schema(description: &str) -> Value {
        json!({"type": "integer", "minimum": 0, "maximum": u32::MAX, "description": description})
    }
    fn encode_field(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(itoa::Buffer::new().format(*self).as_bytes());
    }
    fn decode_field(value: &Value, field: &'static str) -> Result<Self, DecodeError> {
        value
            .as_u64()
            .and_then(|v| u32::try_from(v).ok())
            .ok_or_else(|| bad(field, "expected an unsigned 32-bit integer"))
    }
}

impl JsonField for f64 {
    fn field_schema(description: &str) -> Value {
        json!({"type": ["number", "null"], "description": description})
    }
    fn encode_field(&self, out: &mut Vec<u8>) {
        if self.is_finite() {
            out.extend_from_slice(ryu::Buffer::new().format_finite(*self).as_bytes());
        } else {
            out.extend_from_slice(b"null");
        }
    }
    fn decode_field(value: &Value, field: &'static str) -> Result<Self, DecodeError> {
        match value {
            Value::Null => Ok(f64::NAN),
            v => v.as_f64().ok_or_else(|| bad(field, "expected a number or null")),
        }
    }
}

impl<const N: usize> JsonField for [f64; N] {
    fn field_schema(description: &str) -> Value {
        json!({
            "type": "array",
            "items": {"type": ["number", "null"]},
            "minItems": N,
            "maxItems": N,
            "description": description,
        })
    }
    fn encode_field(&self, out: &mut Vec<u8>) {
        out.push(b'[');
        for (i, v) in self.iter().enumerate() {
            if i > 0 {
                out.push(b',');
            }
            v.encode_field(out);
        }
        out.push(b']');
    }
    fn decode_field(value: &Value, field: &'static str) -> Result<Self, DecodeError> {
        let items = value.as_array().ok_or_else(|| bad(field, "expected an array"))?;
        if items.len() != N {
            return Err(bad(field, "array of the wrong length"));
        }
        let mut out = [0.0; N];
        for (o, v) in out.iter_mut().zip(items) {
            *o = f64::decode_field(v, field)?;
        }
        Ok(out)
    }
}

impl JsonField for String {
    fn field_schema(description: &str) -> Value {
        json!({"type": "string", "description": description})
    }
    fn encode_field(&self, out: &mut Vec<u8>) {
        // serde_json escapes; writing into a Vec cannot fail.
        serde_json::to_writer(&mut *out, self).expect("a string serializes");
    }
    fn decode_field(value: &Value, field: &'static str) -> Result<Self, DecodeError> {
        value.as_str().map(str::to_owned).ok_or_else(|| bad(field, "expected a string"))
    }
}

/// A struct recorded as one JSON object (a message, or a nested object inside one).
pub trait Record: Sized {
    /// Name of the schema: the iceoryx2 `type_name` for wire types (`rlilc::State.v1`), so the
    /// file says which contract version produced it.
    fn type_name() -> &'static str;
    /// One-line description.
    fn description() -> &'static str;
    /// The object's schema, without the `$schema` keyword (it also nests).
    fn object_schema() -> Value;
    /// Appends the JSON object to `out`.
    fn encode(&self, out: &mut Vec<u8>);
    /// Reads the object back.
    fn decode(value: &Value) -> Result<Self, DecodeError>;

    /// The complete JSON Schema document of a channel carrying this record.
    fn schema() -> Value {
        let mut schema = Self::object_schema();
        let object = schema.as_object_mut().expect("a record schema is an object");
        object.insert("$schema".into(), SCHEMA_DIALECT.into());
        object.insert("title".into(), Self::type_name().into());
        schema
    }

    /// Parses a message's bytes.
    fn from_json(bytes: &[u8]) -> Result<Self, DecodeError> {
        Self::decode(&serde_json::from_slice(bytes)?)
    }
}

/// The schema of the field that `_field` selects (its type drives the schema).
fn field_schema<R, F: JsonField>(_field: fn(&R) -> &F, description: &str) -> Value {
    F::field_schema(description)
}

/// Declares how a struct is recorded: its description and every field with a one-line
/// description (the unit in brackets). The list must name every field of the struct.
macro_rules! record {
    // A wire type: its name and every description come from its layout in the contract.
    ($ty:ty { $($field:ident),+ $(,)? }) => {
        record!($ty, wire_name::<$ty>(), <$ty as WireLayout>::layout().doc, {
            $($field: field_doc::<$ty>(stringify!($field))),+
        });
    };
    ($ty:ty, $name:expr, $doc:expr, { $($field:ident : $desc:expr),+ $(,)? }) => {
        impl Record for $ty {
            fn type_name() -> &'static str {
                $name
            }
            fn description() -> &'static str {
                $doc
            }
            fn object_schema() -> Value {
                let mut properties = Map::new();
                $(properties.insert(
                    stringify!($field).into(),
                    field_schema(|r: &$ty| &r.$field, $desc),
                );)+
                json!({
                    "type": "object",
                    "description": $doc,
                    "properties": properties,
                    "required": [$(stringify!($field)),+],
                    "additionalProperties": false,
                })
            }
            fn encode(&self, out: &mut Vec<u8>) {
                // No `..`: a field added to the struct is a compile error here.
                let Self { $($field),+ } = self;
                out.push(b'{');
                $(
                    out.extend_from_slice(concat!("\"", stringify!($field), "\":").as_bytes());
                    JsonField::encode_field($field, out);
                    out.push(b',');
                )+
                // Every field wrote a trailing comma; the last one closes the object instead.
                *out.last_mut().expect("at least one field") = b'}';
            }
            fn decode(value: &Value) -> Result<Self, DecodeError> {
                let object = value.as_object().ok_or_else(|| bad("(message)", "expected an object"))?;
                Ok(Self {
                    $($field: JsonField::decode_field(
                        object.get(stringify!($field)).ok_or_else(|| bad(stringify!($field), "missing"))?,
                        stringify!($field),
                    )?,)+
                })
            }
        }
    };
}

/// The iceoryx2 type name of a wire type.
fn wire_name<T: rlilc_contract::services::Payload>() -> &'static str {
    rlilc_contract::layout::type_name_of::<T>()
}

/// The contract's one-line description of a wire type's field.
fn field_doc<T: WireLayout>(field: &str) -> &'static str {
    T::layout()
        .fields
        .iter()
        .find(|f| f.name == field)
        .map(|f| f.doc)
        .expect("the record lists only fields of the wire type")
}

impl<T: Record> JsonField for T {
    fn field_schema(description: &str) -> Value {
        let mut schema = T::object_schema();
        schema["description"] = description.into();
        schema
    }
    fn encode_field(&self, out: &mut Vec<u8>) {
        self.encode(out)
    }
    fn decode_field(value: &Value, _field: &'static str) -> Result<Self, DecodeError> {
        T::decode(value)
    }
}

record!(LatencyPercentiles { count, p50, p90, p99, p999, max });

record!(State {
    seq,
    iteration,
    sample,
    published_ns,
    time_s,
    measured_position_m,
    measured_velocity_m_s,
    true_position_m,
    true_velocity_m_s,
    attitude_rad,
    attitude_rate_rad_s,
    rotor_force_n,
    applied_command_seq,
    saturation_count,
    stale_periods,
    flags,
});

record!(Command {
    seq,
    state_seq,
    state_published_ns,
    received_ns,
    published_ns,
    iteration,
    sample,
    inputs,
    feedback,
    feedforward,
    method,
    flags,
});

record!(LoopStats {
    iteration,
    realtime,
    loop_latency,
    plant_to_controller,
    controller_compute,
    controller_to_plant,
    period_jitter,
    deadline_misses,
    missed_ticks,
    failsafe_entries,
    rejected_commands,
    foreign_commands,
    saturation_count,
    end_of_run,
    reserved,
});

record!(IterationReport {
    iteration,
    method,
    kp,
    kd,
    total_error_m_s,
    axis_error_m_s,
    rms_m,
    max_error_m,
    settling_time_s,
    time_above_fraction,
    lag_ls_s,
    lag_xcorr_s,
    chattering,
    samples,
    diverged,
    feedforward_active,
    end_of_run,
    wall_ns,
});

record!(CurrentGains { kp, kd, from_iteration, method });

record!(LearnerProgress {
    episode,
    episodes,
    actions,
    evaluations,
    kp,
    kd,
    reward,
    best_reward,
    best_kp,
    best_kd,
    done,
    reserved,
});

/// What the recorder writes on `/recorder/gaps` whenever a channel's sequence breaks.
#[derive(Debug, Clone, PartialEq, Eq)]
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

record!(GapEvent, "rlilc::recorder::GapEvent.v1", "Recorder: a break in a channel's sequence numbers", {
    topic: "topic of the channel",
    kind: "gap (samples missing) or restart (sequence went back)",
    expected: "sequence key expected next (seq, or iteration)",
    received: "sequence key received instead",
    missing: "samples (or iterations) missing; 0 for a restart",
});

#[cfg(test)]
mod tests {
    use super::*;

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
        for i in 0..20_000 {
            let v = if i % 2 == 0 {
                f64::from_bits(next())
            } else {
                (next() as f64 / u64::MAX as f64 - 0.5) * 300.0
            };
            if !v.is_finite() {
                continue;
            }
            let mut out = Vec::new();
            v.encode_field(&mut out);
            let back = f64::decode_field(&serde_json::from_slice(&out).unwrap(), "v").unwrap();
            assert_eq!(back.to_bits(), v.to_bits(), "{v:e} -> {}", String::from_utf8_lossy(&out));
        }
    }

    #[test]
    fn decoding_names_the_bad_field() {
        for (json, field) in [
            (r#"{"kp":1.0,"kd":2.0,"from_iteration":-1,"method":2}"#, "from_iteration"),
            (r#"{"kp":1.0,"kd":2.0,"method":2}"#, "from_iteration"),
            (r#"{"kp":"x","kd":2.0,"from_iteration":1,"method":2}"#, "kp"),
            (r#"{"kp":1.0,"kd":2.0,"from_iteration":4294967296,"method":2}"#, "from_iteration"),
        ] {
            match CurrentGains::from_json(json.as_bytes()) {
                Err(DecodeError::Field { field: f, .. }) => assert_eq!(f, field, "{json}"),
                other => panic!("{json}: {other:?}"),
            }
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
        assert_eq!(LoopStats::schema()["properties"]["loop_latency"]["properties"]["p50"]["type"], "integer");
    }
}
