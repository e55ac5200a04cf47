//! The byte layout of every wire type, as data: field names, kinds, counts and offsets.
//!
//! iceoryx2 compares only a type's *name*, size and alignment when a service is opened, never
//! its fields. A peer written in another language (the Python plant in `bridges/python/`, a
//! bridge in C) must therefore lay its structs out exactly as [`crate::wire`] does. This module
//! states that layout once, from the Rust definitions themselves (`offset_of!`, `size_of`), so
//! generators (`rlilc contract export`) and tests read it instead of a hand-written copy.
//! Each declaration destructures its struct without `..`: a field added to a wire type is a
//! compile error here until its layout is declared too.

use crate::wire::*;
use iceoryx2::prelude::ZeroCopySend;
use std::mem::{align_of, offset_of, size_of};

/// The kind of one field's elements.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FieldKind {
    /// Unsigned 32-bit integer.
    U32,
    /// Unsigned 64-bit integer.
    U64,
    /// IEEE 754 double.
    F64,
    /// A nested wire struct (by its Rust name).
    Struct(&'static str),
}

impl FieldKind {
    /// The Rust spelling of one element (`u64`, `f64`, `LatencyPercentiles`).
    pub fn rust_name(self) -> &'static str {
        match self {
            Self::U32 => "u32",
            Self::U64 => "u64",
            Self::F64 => "f64",
            Self::Struct(name) => name,
        }
    }
}

/// One field of a wire type.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldLayout {
    /// The field's name (the same in Rust, in recordings and in generated bindings).
    pub name: &'static str,
    /// Kind of its elements.
    pub kind: FieldKind,
    /// Number of elements: 1 for a scalar, N for `[T; N]`.
    pub count: usize,
    /// Offset from the start of the struct [bytes].
    pub offset: usize,
    /// Size of the whole field [bytes].
    pub size: usize,
    /// One line: what it means, the unit in brackets (also the recordings' JSON Schema text).
    pub doc: &'static str,
}

/// The layout of one wire type.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TypeLayout {
    /// The Rust name, e.g. `State`.
    pub rust_name: &'static str,
    /// One line: who sends it to whom, and what it is.
    pub doc: &'static str,
    /// The iceoryx2 type name every peer must declare, e.g. `rlilc::State.v1`.
    pub type_name: &'static str,
    /// `size_of` [bytes].
    pub size: usize,
    /// `align_of` [bytes].
    pub align: usize,
    /// Fields in declaration (and memory) order.
    pub fields: Vec<FieldLayout>,
}

/// A wire type whose layout is declared here.
pub trait WireLayout {
    /// Its layout.
    fn layout() -> TypeLayout;
}

/// What a field's Rust type says about its elements.
trait FieldType {
    const KIND: FieldKind;
    const COUNT: usize;
}

impl FieldType for u32 {
    const KIND: FieldKind = FieldKind::U32;
    const COUNT: usize = 1;
}
impl FieldType for u64 {
    const KIND: FieldKind = FieldKind::U64;
    const COUNT: usize = 1;
}
impl FieldType for f64 {
    const KIND: FieldKind = FieldKind::F64;
    const COUNT: usize = 1;
}
impl<const N: usize> FieldType for [f64; N] {
    const KIND: FieldKind = FieldKind::F64;
    const COUNT: usize = N;
}
impl<const N: usize> FieldType for [u64; N] {
    const KIND: FieldKind = FieldKind::U64;
    const COUNT: usize = N;
}
impl FieldType for LatencyPercentiles {
    const KIND: FieldKind = FieldKind::Struct("LatencyPercentiles");
    const COUNT: usize = 1;
}

/// The layout entry of the field that `_select` picks (its type gives kind and count).
fn field<S, F: FieldType>(
    name: &'static str,
    doc: &'static str,
    offset: usize,
    _select: fn(&S) -> &F,
) -> FieldLayout {
    FieldLayout { name, doc, kind: F::KIND, count: F::COUNT, offset, size: size_of::<F>() }
}

/// The iceoryx2 type name of a wire type.
pub fn type_name_of<T: ZeroCopySend>() -> &'static str {
    // SAFETY: reading the name has no preconditions; the trait's `unsafe` is the implementer's
    // promise about the layout, which the derive in `crate::wire` makes.
    unsafe { <T as ZeroCopySend>::type_name() }
}

/// A wire type that is nothing but its bytes: `#[repr(C)]`, fields of `u32`, `u64` and `f64`
/// (and arrays and wire structs of them) tiling it without padding. Every byte of a value is
/// initialised and every bit pattern is a valid value, so it converts to and from bytes freely
/// ([`to_bytes`], [`from_bytes`]): what a carrier other than shared memory (the Zenoh link) sends.
///
/// # Safety
/// Implemented only by `wire_layout!` below, for the types whose layout it declares; the tests
/// `fields_tile_every_struct_without_hidden_padding` and `element_sizes_agree_with_kinds` check
/// the two conditions for each of them.
pub unsafe trait PlainBytes: Copy + WireLayout + ZeroCopySend {}

/// The bytes of a wire value, as they lie in shared memory.
pub fn to_bytes<T: PlainBytes>(value: &T) -> &[u8] {
    // SAFETY: `T: PlainBytes` has no padding, so all `size_of::<T>()` bytes are initialised.
    unsafe { std::slice::from_raw_parts((value as *const T).cast::<u8>(), size_of::<T>()) }
}

/// A wire value from bytes that came from outside (a network peer): the length must be the
/// type's size; any content is a valid value, so the caller checks what the values mean.
pub fn from_bytes<T: PlainBytes>(bytes: &[u8]) -> Result<T, String> {
    if bytes.len() != size_of::<T>() {
        return Err(format!("{} bytes where a {} has {}", bytes.len(), type_name_of::<T>(), size_of::<T>()));
    }
    // SAFETY: the length is checked above, every bit pattern is a valid `T` (`PlainBytes`), and
    // the read is unaligned (a network buffer has no alignment).
    Ok(unsafe { std::ptr::read_unaligned(bytes.as_ptr().cast::<T>()) })
}

macro_rules! wire_layout {
    ($ty:ident, $doc:literal { $($field:ident : $field_doc:literal),+ $(,)? }) => {
        // SAFETY: its layout is declared below, and the tests check that it tiles the struct
        // with u32/u64/f64 elements only (see `PlainBytes`).
        unsafe impl PlainBytes for $ty {}
        impl WireLayout for $ty {
            fn layout() -> TypeLayout {
                // No `..`: a field added to the struct is a compile error here.
                #[allow(dead_code)]
                fn every_field_is_declared(value: &$ty) {
                    let $ty { $($field: _),+ } = value;
                }
                TypeLayout {
                    rust_name: stringify!($ty),
                    doc: $doc,
                    type_name: type_name_of::<$ty>(),
                    size: size_of::<$ty>(),
                    align: align_of::<$ty>(),
                    fields: vec![$(field(
                        stringify!($field),
                        $field_doc,
                        offset_of!($ty, $field),
                        |v: &$ty| &v.$field,
                    )),+],
                }
            }
        }
    };
}

wire_layout!(State, "Plant -> all: one sample of the vehicle (100 Hz); NED, z down" {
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
    stale_periods: "consecutive periods without a valid command (missing or rejected)",
    flags: "bits: 1 failsafe, 2 idle, 4 ground truth, 8 saturated, 16 command rejected, 32 foreign command",
});
wire_layout!(Command, "Controller -> plant: the control inputs answering one state" {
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
wire_layout!(ResetRequest, "Controller -> plant: start another iteration from the initial state, or end the run" {
    next_iteration: "iteration the plant shall fly next (ignored when end_of_run is 1)",
    end_of_run: "1: the run is over; publish the final loop statistics and idle",
    commander: "iceoryx2 id (u128, high and low halves) of the requester's command publisher: the only one the plant obeys from now on",
    noise_seed: "a simulated plant draws the noise of (noise_seed, noise_iteration) in the next iteration; a real vehicle ignores it",
    noise_iteration: "see noise_seed",
    reserved: "padding, 0",
    key: "the launch's commander key (high and low halves; 0 and 0: none): a plant started with a key refuses a request without it",
});
wire_layout!(ResetResponse, "Plant -> controller: answer to a reset request" {
    iteration: "the iteration the plant now flies",
    accepted: "1 when the request was carried out; 0: refused (no or a wrong commander key, or not the bound client), the rest 0",
    first_state_seq: "seq the first state of the new iteration carries",
    state_publisher: "iceoryx2 id (u128, high and low halves) of the plant's state publisher: the only one the controller listens to",
});
wire_layout!(LatencyPercentiles, "Percentiles of one latency distribution" {
    count: "number of samples",
    p50: "median [ns]",
    p90: "90th percentile [ns]",
    p99: "99th percentile [ns]",
    p999: "99.9th percentile [ns]",
    max: "largest sample [ns]",
});
wire_layout!(LoopStats, "Plant -> all: loop timing since the plant started, at every iteration boundary and at the end" {
    iteration: "iteration that just ended",
    realtime: "1 realtime, 0 lockstep",
    loop_latency: "state published -> command received at the plant",
    plant_to_controller: "state published -> state received by the controller",
    controller_compute: "state received -> command published, in the controller",
    controller_to_plant: "command published -> command received at the plant",
    period_jitter: "|actual - scheduled tick| (realtime)",
    deadline_misses: "periods, flying or in the failsafe, whose command had not arrived by the next tick (realtime)",
    missed_ticks: "periods the plant itself slept through: it woke a period or more late (realtime)",
    failsafe_entries: "times the plant entered the failsafe",
    rejected_commands: "commands rejected: NaN/inf input, input beyond ten times the rotors' reach, or stamps that do not fit",
    foreign_commands: "commands ignored: from a publisher other than the commander of the last reset",
    saturation_count: "rotor-force clip events",
    end_of_run: "1 for the final report of the run",
    refused_resets: "reset requests refused: without the launch's commander key, or from another client than the bound one",
});
wire_layout!(IterationReport, "Controller -> all: the metrics of one finished iteration, from ground truth" {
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
    not_learned: "0 when learned from; else why not (bits: 1 failsafe, 2 stale commands in over 1 % of the states, 4 a vehicle's fault, 8 a stranger's traffic): the feedforward stayed as it was and the iteration is flown again",
    reserved: "padding, 0",
    wall_ns: "wall time of the iteration in the controller [ns]",
});
wire_layout!(GainsRequest, "Learner -> controller: use these ILC learning gains from the next iteration on" {
    kp: "K_P",
    kd: "K_D",
    reset_feedforward: "1: also clear the learned feedforward",
    evaluation_noise: "1: an evaluation: the k-th iteration with these gains draws the noise of (noise_seed, k); 0: the run's own noise",
    noise_seed: "the seed of an evaluation's noise",
});
wire_layout!(GainsResponse, "Controller -> learner: answer to a gains request" {
    accepted: "1 when the gains were accepted",
    applies_from_iteration: "iteration from which accepted gains apply",
    refusal: "0 accepted, 1 not finite, 2 out of bounds, 3 not learning",
    reserved: "padding, 0",
    kp: "K_P in force after the request",
    kd: "K_D in force after the request",
});
wire_layout!(CurrentGains, "Controller -> all: the ILC gains in force" {
    kp: "K_P",
    kd: "K_D",
    from_iteration: "iteration from which they apply",
    method: "control law: 1 pid, 2 ilc, 3 smc",
});
wire_layout!(LearnerProgress, "Learner -> all: training progress after every evaluation" {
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
wire_layout!(Tracking, "Controller -> all: the reference and the error of one sample, after its command" {
    command_seq: "seq of the command this sample belongs to",
    state_seq: "seq of the answered state",
    iteration: "the answered state's iteration",
    sample: "the answered state's sample index",
    reference_position_m: "reference position p_d x, y, z, NED [m]",
    reference_velocity_m_s: "reference velocity v_d x, y, z, NED [m/s]",
    reference_yaw_rad: "reference yaw (held at 0, north) [rad]",
    position_error_m: "p_d - measured position x, y, z: the feedback loop's error [m]",
    velocity_error_m_s: "v_d - measured velocity x, y, z [m/s]",
    yaw_error_rad: "reference yaw - yaw [rad]",
    true_position_error_m: "p_d - true position x, y, z: the error the metrics score [m]",
    command_flags: "the command's flags: 1 feedforward active, 2 diverged, 4 past horizon",
    reserved: "padding, 0",
});
wire_layout!(RecorderProgress, "Recorder -> lockstep plant: how far the recorder has taken the streams off the wire" {
    state_seq: "seq of the last state the recorder received (0: none yet)",
    command_seq: "seq of the last command the recorder received (0: none yet)",
    backlog: "samples the recorder holds in memory, not yet written",
});

/// Every wire type, nested ones before the types that contain them (the order a C or Python
/// binding must declare them in).
pub fn all() -> Vec<TypeLayout> {
    vec![
        LatencyPercentiles::layout(),
        State::layout(),
        Command::layout(),
        ResetRequest::layout(),
        ResetResponse::layout(),
        LoopStats::layout(),
        IterationReport::layout(),
        GainsRequest::layout(),
        GainsResponse::layout(),
        CurrentGains::layout(),
        LearnerProgress::layout(),
        Tracking::layout(),
        RecorderProgress::layout(),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Fields tile the struct: in order, without overlap, no implicit padding (every wire type
    /// pads explicitly with a `reserved` field, so another language needs no packing rules).
    #[test]
    fn fields_tile_every_struct_without_hidden_padding() {
        for t in all() {
            let mut end = 0;
            for f in &t.fields {
                assert_eq!(
                    f.offset, end,
                    "{}.{} starts at {} after a field ending at {end}",
                    t.rust_name, f.name, f.offset
                );
                end = f.offset + f.size;
            }
            assert_eq!(end, t.size, "{} has {} bytes of trailing padding", t.rust_name, t.size - end);
            assert!(t.type_name.starts_with("rlilc::") && t.type_name.contains(".v"), "{}", t.type_name);
        }
    }

    #[test]
    fn element_sizes_agree_with_kinds() {
        let layouts = all();
        let size_of_kind = |k: FieldKind| match k {
            FieldKind::U32 => 4,
            FieldKind::U64 | FieldKind::F64 => 8,
            FieldKind::Struct(name) => layouts.iter().find(|t| t.rust_name == name).unwrap().size,
        };
        for t in &layouts {
            for f in &t.fields {
                assert_eq!(f.size, f.count * size_of_kind(f.kind), "{}.{}", t.rust_name, f.name);
            }
        }
    }

    #[test]
    fn wire_values_survive_the_trip_through_bytes_and_wrong_lengths_are_named() {
        let state =
            State { seq: 7, time_s: 0.25, true_position_m: [1.0, -2.0, f64::NAN], ..State::default() };
        let bytes = to_bytes(&state).to_vec();
        assert_eq!(bytes.len(), 232);
        let back: State = from_bytes(&bytes).unwrap();
        assert_eq!((back.seq, back.time_s, back.true_position_m[1]), (7, 0.25, -2.0));
        assert!(back.true_position_m[2].is_nan());
        // An odd offset: a network buffer is not aligned.
        let mut shifted = vec![0u8];
        shifted.extend_from_slice(to_bytes(&GainsResponse { kp: 0.5, ..Default::default() }));
        assert_eq!(from_bytes::<GainsResponse>(&shifted[1..]).unwrap().kp, 0.5);
        let err = from_bytes::<State>(&bytes[..231]).unwrap_err();
        assert_eq!(err, "231 bytes where a rlilc::State.v1 has 232");
    }

    #[test]
    fn state_layout_is_what_bridges_were_told() {
        let s = State::layout();
        assert_eq!((s.size, s.align, s.type_name), (232, 8, "rlilc::State.v1"));
        assert_eq!((Command::layout().size, Command::layout().align), (136, 8));
        let flags = s.fields.last().unwrap();
        assert_eq!((flags.name, flags.offset, flags.kind), ("flags", 228, FieldKind::U32));
    }
}
