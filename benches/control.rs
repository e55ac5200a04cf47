//! Micro-benchmarks of the hot paths: plant step, controller step, ILC update, Q-filter, one
//! 60 s flight in-process (whole, and its steps alone), one learner evaluation. Seeded inputs,
//! the default scenario.
//!
//! `cargo bench --bench control`

use criterion::{Criterion, black_box, criterion_group, criterion_main};
use rlilc_contract::config::{IlcMode, Scenario};
use rlilc_contract::metrics::MetricDetail;
use rlilc_contract::wire::State;
use rlilc_controller::Controller;
use rlilc_controller::ilc::{Feedforward, Ilc};
use rlilc_controller::qfilter::ZeroPhaseFilter;
use rlilc_plant::sim::Simulator;
use rlilc_twin::Twin;

fn plant_step(c: &mut Criterion) {
    let scenario = Scenario::default();
    let mut sim = Simulator::new(&scenario);
    let mut state = State::default();
    let hover = [14.715, 0.001, -0.001, 0.0];
    c.bench_function("plant step (observe + integrate)", |b| {
        b.iter(|| {
            if sim.sample() as usize >= 6000 {
                sim.reset(0);
            }
            sim.observe(&mut state);
            sim.step(black_box(&hover))
        })
    });
}

fn controller_step(c: &mut Criterion) {
    let scenario = Scenario::default();
    let mut controller = Controller::new(&scenario, MetricDetail::Basic);
    let mut sim = Simulator::new(&scenario);
    let mut states = Vec::new();
    let mut state = State::default();
    for _ in 0..6001 {
        sim.observe(&mut state);
        states.push(state);
        sim.step(&[14.715, 0.0, 0.0, 0.0]);
    }
    controller.begin_iteration(0);
    let mut n = 0;
    c.bench_function("controller step (PID + ILC feedforward, recording)", |b| {
        b.iter(|| {
            if n == states.len() {
                controller.end_iteration();
                controller.begin_iteration(0);
                n = 0;
            }
            let command = controller.step(black_box(&states[n]), 0);
            n += 1;
            command
        })
    });
}

fn ilc_update(c: &mut Criterion) {
    let errors: Vec<[f64; 3]> =
        (0..=6000).map(|n| [0.01 * (n as f64 * 0.01).sin(), 0.002, -0.3 + 1e-5 * n as f64]).collect();
    for (mode, name) in [
        (IlcMode::Normalized, "ILC update, 3 channels x 6001 samples (normalized, Q-filter)"),
        (IlcMode::NormOptimal, "ILC update, 3 channels x 6001 samples (norm-optimal, 301 knots)"),
    ] {
        let mut scenario = Scenario::default();
        scenario.ilc.mode = mode;
        let mut ilc = Ilc::new(&scenario);
        let mut ff = Feedforward::zeros(scenario.horizon_samples());
        c.bench_function(name, |b| b.iter(|| ilc.update(&mut ff, black_box(&errors))));
    }
}

fn q_filter(c: &mut Criterion) {
    let mut filter = ZeroPhaseFilter::new(0.2, 100.0, 6001);
    let mut x: Vec<f64> = (0..6001).map(|n| (n as f64 * 0.37).sin()).collect();
    c.bench_function("Q-filter, zero-phase Butterworth over 6001 samples", |b| {
        b.iter(|| filter.apply(black_box(&mut x)))
    });
}

fn flight(c: &mut Criterion) {
    let scenario = Scenario::default();
    let mut twin = Twin::new(&scenario, MetricDetail::Basic);
    c.bench_function("60 s flight in-process (6001 plant + controller steps, ILC update, metrics)", |b| {
        b.iter(|| twin.fly_iteration())
    });
}

/// The same 6001 steps without the learning update and the metrics at the end: the share of the
/// flight that is plant + controller alone.
fn flight_steps(c: &mut Criterion) {
    let scenario = Scenario::default();
    let mut sim = Simulator::new(&scenario);
    let mut controller = Controller::new(&scenario, MetricDetail::Basic);
    let mut state = State::default();
    c.bench_function("60 s of plant + controller steps in-process (no ILC update, no metrics)", |b| {
        b.iter(|| {
            sim.reset(0);
            controller.begin_iteration(0);
            for _ in 0..=scenario.horizon_samples() {
                sim.observe(&mut state);
                state.seq += 1;
                let command = controller.step(&state, 0);
                sim.step(&command.inputs);
            }
            black_box(sim.body().position_m)
        })
    });
}

fn learner_evaluation(c: &mut Criterion) {
    let scenario = Scenario::default();
    let env = rlilc_learner::env::TwinEnv::new(&scenario, 1);
    let mut group = c.benchmark_group("learner");
    group.sample_size(20);
    group.bench_function("one evaluation (5 ILC iterations of the landing)", |b| {
        b.iter(|| env.evaluate_one(black_box(1.0), black_box(0.0)))
    });
    group.finish();
}

criterion_group!(
    benches,
    plant_step,
    controller_step,
    ilc_update,
    q_filter,
    flight,
    flight_steps,
    learner_evaluation
);
criterion_main!(benches);
