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
    ($ty:ty, $name:expr, $doc:literal { $($field:ident : $desc:literal),+ $(,)? }) => {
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
fn wire_name<T: iceoryx2::prelude::ZeroCopySend>() -> &'static str {
    // SAFETY: reading the name has no preconditions; the trait's `unsafe` is the implementer's
    // promise about the layout, which the derive in `rlilc_contract::wire` makes.
    unsafe { <T as iceoryx2::prelude::ZeroCopySend>::type_name() }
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

record!(LatencyPercentiles, wire_name::<LatencyPercentiles>(), "Percentiles of one latency distribution" {
    count: "number of samples",
    p50: "median [ns]",
    p90: "90th percentile [ns]",
    p99: "99th percentile [ns]",
    p999: "99.9th percentile [ns]",
    max: "largest sample [ns]",
});

record!(State, wire_name::<State>(), "Plant -> all: one sample of the vehicle (100 Hz); NED, z down" {
    seq: "plant sequence number, +1 per state",
    iteration: "iteration (trial) index",
    sample: "sample index n within the iteration (t = n dt)",
    published_ns: "CLOCK_MONOTONIC time the plant published this state [ns]",
    time_s: "simulated time since the iteration started [s]",
    measured_position_m: "measured position x, y, z (truth plus noise) [m]",
    measured_velocity_m_s: "measured velocity [m/s]",
    true_position_m: "ground-truth position (flag GROUND_TRUTH) [m]",
    true_velocity_m_s: "ground-truth velocity [m/s]",
    attitude_rad: "roll, pitch, yaw (ZYX Euler) [rad]",
    attitude_rate_rad_s: "roll, pitch, yaw rates [rad/s]",
    rotor_force_n: "rotor forces F1..F4 after clipping [N]",
    applied_command_seq: "seq of the command applied in the step (18446744073709551615: none)",
    saturation_count: "rotor-force clip events since the plant started",
    stale_periods: "consecutive periods without a fresh command",
    flags: "bits: 1 failsafe, 2 idle, 4 ground truth, 8 saturated, 16 command rejected",
});

record!(Command, wire_name::<Command>(), "Controller -> plant: the control inputs answering one state" {
    seq: "controller sequence number, +1 per command",
    state_seq: "seq of the answered state",
    state_published_ns: "the answered state's publish time [ns]",
    received_ns: "time the controller took the state off the wire [ns]",
    published_ns: "time the controller published this command [ns]",
    iteration: "the answered state's iteration",
    sample: "the answered state's sample index",
    inputs: "U1 thrust [N], U2 roll force difference [N], U3 pitch force difference [N], U4 yaw torque [N m]",
    feedback: "feedback part of U1 [N], pitch set-point [rad], roll set-point [rad]",
    feedforward: "feedforward part of U1 [N], pitch set-point [rad], roll set-point [rad]",
    method: "control law: 1 pid, 2 ilc, 3 smc, 4 hold",
    flags: "bits: 1 feedforward active, 2 diverged, 4 past horizon",
});

record!(LoopStats, wire_name::<LoopStats>(), "Plant -> all: loop timing since the plant started, at every iteration boundary and at the end" {
    iteration: "iteration that just ended",
    realtime: "1 realtime, 0 lockstep",
    loop_latency: "state published -> command received at the plant",
    plant_to_controller: "state published -> state received by the controller",
    controller_compute: "state received -> command published, in the controller",
    controller_to_plant: "command published -> command received at the plant",
    period_jitter: "|actual - scheduled tick| (realtime)",
    deadline_misses: "periods whose command arrived after the next tick (realtime)",
    failsafe_entries: "times the plant entered the failsafe",
    rejected_commands: "commands rejected as NaN or infinite",
    saturation_count: "rotor-force clip events",
    end_of_run: "1 for the final report of the run",
    reserved: "padding, 0",
});

record!(IterationReport, wire_name::<IterationReport>(), "Controller -> all: the metrics of one finished iteration, from ground truth" {
    iteration: "iteration index (0: zero feedforward)",
    method: "control law: 1 pid, 2 ilc, 3 smc",
    kp: "learning gain K_P in force",
    kd: "learning gain K_D in force",
    total_error_m_s: "sum over samples and axes of |e| dt [m s]",
    axis_error_m_s: "per-axis total error x, y, z [m s]",
    rms_m: "RMS of the error norm [m]",
    max_error_m: "largest error norm [m]",
    settling_time_s: "time after which the error norm stays below 0.05 m [s]",
    time_above_fraction: "fraction of samples with error norm above 0.05 m",
    lag_ls_s: "least-squares feedback lag, positive: the vehicle trails [s]",
    lag_xcorr_s: "velocity cross-correlation lag [s]",
    chattering: "total variation per second of U1..U4 [N/s, N/s, N/s, N m/s]",
    samples: "samples in the iteration",
    diverged: "1 when the divergence guard tripped",
    feedforward_active: "1 when a learned feedforward was applied",
    end_of_run: "1 for the last report of the run",
    wall_ns: "wall time of the iteration in the controller [ns]",
});

record!(CurrentGains, wire_name::<CurrentGains>(), "Controller -> all: the ILC gains in force" {
    kp: "K_P",
    kd: "K_D",
    from_iteration: "iteration from which they apply",
    method: "control law: 1 pid, 2 ilc, 3 smc",
});

record!(LearnerProgress, wire_name::<LearnerProgress>(), "Learner -> all: training progress after every evaluation" {
    episode: "current episode (0-based)",
    episodes: "episodes planned",
    actions: "actions taken so far",
    evaluations: "distinct evaluations (ILC runs) flown",
    kp: "K_P evaluated by the last action",
    kd: "K_D evaluated by the last action",
    reward: "reward of the last action",
    best_reward: "best reward so far",
    best_kp: "K_P of the best reward",
    best_kd: "K_D of the best reward",
    done: "1 when training is over",
    reserved: "padding, 0",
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

record!(GapEvent, "rlilc::recorder::GapEvent.v1", "Recorder: a break in a channel's sequence numbers" {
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
