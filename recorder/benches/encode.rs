//! The recorder's JSON encoding, per recorded message type: what the writer thread spends on
//! each message before compression (`encode`), and what `rlilc report` / `export csv` spend
//! reading one back (`decode`). Seeded messages with full-precision floats, as a flight makes.
//!
//! `cargo bench -p rlilc-recorder --bench encode`

use criterion::{Criterion, black_box, criterion_group, criterion_main};
use rlilc_contract::wire::*;
use rlilc_recorder::json::{GapEvent, Record};

/// Seeded floats at the physics' scales (17 significant digits, like a flight's).
struct Floats(u64);

impl Floats {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 as f64 / u64::MAX as f64 - 0.5) * 30.0
    }
    fn array<const N: usize>(&mut self) -> [f64; N] {
        std::array::from_fn(|_| self.next())
    }
}

fn percentiles(base: u64) -> LatencyPercentiles {
    LatencyPercentiles {
        count: 60_010,
        p50: base,
        p90: base + 400,
        p99: base * 2,
        p999: base * 40,
        max: base * 4000,
    }
}

fn encode_into<R: Record>(message: &R, out: &mut Vec<u8>) {
    message.encode(out);
}

fn decode<R: Record>(bytes: &[u8]) -> R {
    R::from_json(bytes).expect("the message decodes")
}

fn bench<R: Record>(c: &mut Criterion, name: &str, message: R) {
    let mut out = Vec::with_capacity(2048);
    c.bench_function(&format!("encode {name}"), |b| {
        b.iter(|| {
            out.clear();
            encode_into(black_box(&message), &mut out);
            out.len()
        })
    });
    let bytes = out.clone();
    c.bench_function(&format!("decode {name}"), |b| b.iter(|| decode::<R>(black_box(&bytes))));
}

fn messages(c: &mut Criterion) {
    let mut f = Floats(0x9e37_79b9_7f4a_7c15);
    let state = State {
        seq: 1_234_567,
        iteration: 12,
        sample: 4321,
        published_ns: 98_765_432_101_234,
        time_s: 43.21,
        measured_position_m: f.array(),
        measured_velocity_m_s: f.array(),
        true_position_m: f.array(),
        true_velocity_m_s: f.array(),
        attitude_rad: f.array(),
        attitude_rate_rad_s: f.array(),
        rotor_force_n: f.array(),
        applied_command_seq: 1_234_566,
        saturation_count: 3,
        stale_periods: 0,
        flags: state_flags::GROUND_TRUTH,
    };
    bench(c, "State", state);
    let command = Command {
        seq: 1_234_566,
        state_seq: 1_234_567,
        state_published_ns: 98_765_432_101_234,
        received_ns: 98_765_432_103_534,
        published_ns: 98_765_432_111_234,
        iteration: 12,
        sample: 4321,
        inputs: f.array(),
        feedback: f.array(),
        feedforward: f.array(),
        method: Method::Ilc as u32,
        flags: command_flags::FEEDFORWARD_ACTIVE,
    };
    bench(c, "Command", command);
    let stats = LoopStats {
        iteration: 12,
        realtime: 1,
        loop_latency: percentiles(23_000),
        plant_to_controller: percentiles(9_000),
        controller_compute: percentiles(4_000),
        controller_to_plant: percentiles(8_000),
        period_jitter: percentiles(51_000),
        deadline_misses: 2,
        missed_ticks: 0,
        failsafe_entries: 0,
        rejected_commands: 0,
        foreign_commands: 0,
        saturation_count: 3,
        end_of_run: 0,
        refused_resets: 0,
    };
    bench(c, "LoopStats", stats);
    let report = IterationReport {
        iteration: 12,
        method: Method::Ilc as u32,
        kp: f.next(),
        kd: f.next(),
        total_error_m_s: f.next(),
        axis_error_m_s: f.array(),
        rms_m: f.next(),
        max_error_m: f.next(),
        settling_time_s: f.next(),
        time_above_fraction: f.next(),
        lag_ls_s: f.next(),
        lag_xcorr_s: f.next(),
        chattering: f.array(),
        samples: 6000,
        diverged: 0,
        feedforward_active: 1,
        end_of_run: 0,
        not_learned: 0,
        reserved: 0,
        wall_ns: 60_000_123_456,
    };
    bench(c, "IterationReport", report);
    bench(c, "CurrentGains", CurrentGains { kp: f.next(), kd: f.next(), from_iteration: 12, method: 2 });
    let progress = LearnerProgress {
        episode: 3,
        episodes: 20,
        actions: 57,
        evaluations: 41,
        kp: f.next(),
        kd: f.next(),
        reward: f.next(),
        best_reward: f.next(),
        best_kp: f.next(),
        best_kd: f.next(),
        done: 0,
        reserved: 0,
    };
    bench(c, "LearnerProgress", progress);
    let gap = GapEvent {
        topic: "/state".into(),
        kind: "gap".into(),
        expected: 1_234_567,
        received: 1_234_590,
        missing: 23,
    };
    bench(c, "GapEvent", gap);
}

criterion_group!(benches, messages);
criterion_main!(benches);
