//! Closed-loop behaviour of the learning feedforward, flown in the twin (`SPEC.md` sections 5, 9).

use rlilc_contract::config::{IlcMode, Noise, Scenario};
use rlilc_contract::metrics::MetricDetail;
use rlilc_contract::wire::{IterationReport, Method};
use rlilc_twin::Twin;

fn quiet() -> Scenario {
    let mut s = Scenario::default();
    s.noise = Noise { position_m: 0.0, velocity_m_s: 0.0, accel_m_s2: 0.0, repeating_accel_m_s2: 0.0 };
    s
}

fn fly(s: &Scenario, iterations: u32) -> Vec<IterationReport> {
    Twin::new(s, MetricDetail::Basic).fly(iterations)
}

/// NED sign test: the paper's 10 N thrust bias leaves the vehicle below the reference (a z
/// offset); one small-gain ILC step reduces the z error, the flipped sign grows it.
#[test]
fn one_small_ilc_step_on_a_z_offset_reduces_it_and_the_flipped_sign_grows_it() {
    let mut s = quiet();
    s.ilc.kp = 0.1;
    let right = fly(&s, 2);
    s.ilc.kp = -0.1;
    let flipped = fly(&s, 2);
    let z = |r: &IterationReport| r.axis_error_m_s[2];
    assert_eq!(z(&right[0]), z(&flipped[0]), "iteration 0 is feedback only either way");
    assert!(z(&right[1]) < 0.95 * z(&right[0]), "{} -> {}", z(&right[0]), z(&right[1]));
    assert!(z(&flipped[1]) > 1.05 * z(&flipped[0]), "{} -> {}", z(&flipped[0]), z(&flipped[1]));
}

/// The paper's gains used literally (same (0.6, 0.9) on every channel, no Q-filter) diverge
/// under the default PID, and the guard catches it within 5 iterations.
#[test]
fn faithful_paper_gains_diverge_and_the_guard_drops_the_feedforward() {
    let mut s = Scenario::default();
    s.ilc.mode = IlcMode::Faithful;
    s.ilc.kp = 0.6;
    s.ilc.kd = 0.9;
    let reports = fly(&s, 6);
    let tripped = reports.iter().position(|r| r.diverged != 0).expect("the guard trips");
    assert!(tripped < 5, "guard tripped at iteration {tripped}");
    assert!(reports[1].total_error_m_s > reports[0].total_error_m_s, "the error grows before the guard");
    // After the guard: feedback only again, so the error is back to the first iteration's.
    let after = reports.last().unwrap();
    assert_eq!(after.feedforward_active, 0);
    assert!((after.total_error_m_s / reports[0].total_error_m_s - 1.0).abs() < 0.01);
}

/// The normalized PD law converges monotonically for 30 noise-free iterations.
#[test]
fn normalized_mode_converges_monotonically_for_30_iterations() {
    let mut s = quiet();
    s.ilc.mode = IlcMode::Normalized;
    let reports = fly(&s, 30);
    let e: Vec<f64> = reports.iter().map(|r| r.total_error_m_s).collect();
    for k in 1..e.len() {
        assert!(e[k] <= e[k - 1], "E grew at iteration {k}: {:?}", &e[k - 1..=k]);
    }
    assert!(e[29] < 0.01 * e[0], "E_29 / E_0 = {}", e[29] / e[0]);
}

/// The norm-optimal law (the default) removes the bias and the start-up transient in one
/// noise-free step, on both thrust biases, and stays there.
#[test]
fn norm_optimal_mode_converges_in_one_step() {
    for bias in [rlilc_contract::config::ThrustBias::Paper, rlilc_contract::config::ThrustBias::Hover] {
        let mut s = quiet();
        s.pid.u1_bias = bias;
        assert_eq!(s.ilc.mode, IlcMode::NormOptimal);
        let e: Vec<f64> = fly(&s, 6).iter().map(|r| r.total_error_m_s).collect();
        assert!(e[1] < 2e-3 * e[0], "{bias:?}: E_1 / E_0 = {}", e[1] / e[0]);
        assert!(e.iter().skip(1).all(|&v| v < 2e-3 * e[0]), "{bias:?}: {e:?}");
    }
}

/// The controller's internal model (`rlilc_controller::model`) is the simulator's response:
/// an impulse of feedforward on each channel, flown on the nonlinear twin while hovering,
/// moves the error as the Markov parameters say, within 1 % of the response's peak.
#[test]
fn the_lifted_model_matches_an_impulse_flown_on_the_simulator() {
    struct Trace(Vec<[f64; 3]>);
    impl rlilc_twin::Observer for Trace {
        fn sample(&mut self, state: &rlilc_contract::wire::State, _: &rlilc_contract::wire::Command) {
            self.0.push(state.true_position_m);
        }
    }
    let mut s = quiet();
    s.run.method = Method::Ilc;
    s.trajectory.kind = rlilc_contract::config::TrajectoryKind::Hover;
    s.trajectory.duration_s = 20.0;
    s.pid.u1_bias = rlilc_contract::config::ThrustBias::Hover;
    let model = rlilc_controller::model::ClosedLoopModel::new(&s);
    let (at, size) = (100, [1.0, 0.01, 0.01]);
    for (channel, axis) in [(0, 2), (1, 0), (2, 1)] {
        let run = |impulse: bool| {
            let mut twin = Twin::new(&s, MetricDetail::Basic);
            if impulse {
                let mut state = twin.controller().learning_state();
                state.feedforward.channels[channel][at] = size[channel];
                twin.controller_mut().restore(state).unwrap();
            }
            let mut trace = Trace(Vec::new());
            twin.fly_iteration_observed(&mut trace);
            trace.0
        };
        let (base, kicked) = (run(false), run(true));
        let h = &model.markov[channel];
        let peak = h.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for (j, &hj) in h.iter().enumerate().take(base.len() - at) {
            // e = p_d - y: the error moves opposite to the position.
            let measured = -(kicked[at + j][axis] - base[at + j][axis]) / size[channel];
            assert!((measured - hj).abs() < 0.01 * peak, "channel {channel}, sample {j}: {measured} vs {hj}");
        }
    }
}

/// A unit impulse in the thrust feedforward first moves z two samples later, by -dt^2/m.
#[test]
fn thrust_feedforward_impulse_reaches_z_two_samples_later() {
    struct Trace(Vec<f64>);
    impl rlilc_twin::Observer for Trace {
        fn sample(&mut self, state: &rlilc_contract::wire::State, _: &rlilc_contract::wire::Command) {
            self.0.push(state.true_position_m[2]);
        }
    }
    // Hovering level, so the whole 1 N acts along z (tilted, it would be scaled by cos(tilt)).
    let mut s = quiet();
    s.run.method = Method::Ilc;
    s.trajectory.kind = rlilc_contract::config::TrajectoryKind::Hover;
    s.pid.u1_bias = rlilc_contract::config::ThrustBias::Hover;
    let run = |impulse: bool| {
        let mut twin = Twin::new(&s, MetricDetail::Basic);
        if impulse {
            let mut state = twin.controller().learning_state();
            state.feedforward.channels[0][100] = 1.0;
            twin.controller_mut().restore(state).unwrap();
        }
        let mut trace = Trace(Vec::new());
        twin.fly_iteration_observed(&mut trace);
        trace.0
    };
    let (base, kicked) = (run(false), run(true));
    assert_eq!(base[..=101], kicked[..=101]);
    assert!((kicked[102] - base[102] + 0.01 * 0.01 / 1.5).abs() < 1e-12, "{}", kicked[102] - base[102]);
}

/// Same scenario, same seed: the same numbers, bit for bit.
#[test]
fn twin_is_deterministic() {
    let s = Scenario::default();
    assert_eq!(fly(&s, 3), fly(&s, 3));
    let mut other = s.clone();
    other.seed = 2;
    assert_ne!(fly(&s, 2)[1].total_error_m_s, fly(&other, 2)[1].total_error_m_s);
}

/// On a vehicle 40 ms late, a controller that identifies the delay learns with it, and one
/// resumed from its saved learning state flies on exactly as the uninterrupted one.
#[test]
fn an_identified_delay_is_learned_with_and_survives_a_resume() {
    let mut s = Scenario::default();
    s.trajectory.duration_s = 20.0;
    s.plant.command_delay_s = Some(0.04);
    s.ilc.identify_delay = true;
    let mut whole = Twin::new(&s, MetricDetail::Basic);
    let uninterrupted: Vec<f64> = (0..4).map(|_| whole.fly_iteration().report.total_error_m_s).collect();
    assert_eq!(whole.controller().identified_delay(), Some(4), "40 ms at 10 ms periods");
    let mut first = Twin::new(&s, MetricDetail::Basic);
    first.fly(2);
    let saved = first.controller().learning_state();
    assert_eq!(saved.identified_delay, Some(4));
    let mut resumed = Twin::new(&s, MetricDetail::Basic).starting_at(2);
    resumed.controller_mut().restore(saved).unwrap();
    let after: Vec<f64> = (0..2).map(|_| resumed.fly_iteration().report.total_error_m_s).collect();
    assert_eq!(after, uninterrupted[2..], "the resumed law is the rebuilt one");
    // Without the identification the model misses the delay: the learned error is larger.
    s.ilc.identify_delay = false;
    let blind: Vec<f64> = fly(&s, 4).iter().map(|r| r.total_error_m_s).collect();
    assert!(uninterrupted[3] < blind[3], "identified {uninterrupted:?}, blind {blind:?}");
}
