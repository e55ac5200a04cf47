//! Property test of scenario validation: random scenario files, many of them absurd (NaN, 1e308,
//! 5e-324, u32::MAX, values just past a bound), go through what `rlilc config check` runs
//! (`Scenario::from_toml`: parse, then validate). Nothing may panic, a refusal is one short line,
//! and a scenario that passes flies in the twin (shortened to a few hundred samples, so the test
//! takes seconds) with a summary, baselines and rewards that are all finite numbers.
//!
//! `PROPTEST_CASES=20000 cargo test --release --test scenario_properties` searches longer;
//! `PROPTEST_RNG_SEED=N` another part of the space (the default seed is fixed, so CI is
//! repeatable).

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use rlilc::summary::{Baselines, Summary};
use rlilc_contract::config::{self, Scenario};
use rlilc_contract::gains_file::GainBounds;
use rlilc_contract::metrics::MetricDetail;
use rlilc_contract::wire::IterationReport;
use std::collections::BTreeMap;

/// What a key holds, and the range its sane values come from.
#[derive(Debug, Clone, Copy)]
enum Kind {
    /// A float, sane in [lo, hi].
    F(f64, f64),
    /// An unsigned integer, sane in [0, max].
    U(u64),
    /// One of these words.
    E(&'static [&'static str]),
    /// Two floats, each sane in [lo, hi].
    Pair(f64, f64),
}

use Kind::*;

/// Every key of the scenario ("" is the top level), with its kind.
const KEYS: &[(&str, &str, Kind)] = &[
    ("", "seed", U(u64::MAX)),
    ("run", "method", E(&["pid", "ilc", "smc", "hold"])),
    ("run", "iterations", U(1000)),
    ("vehicle", "mass_kg", F(0.01, 1000.0)),
    ("vehicle", "jxx_kg_m2", F(1e-6, 1e4)),
    ("vehicle", "jyy_kg_m2", F(1e-6, 1e4)),
    ("vehicle", "jzz_kg_m2", F(1e-6, 1e4)),
    ("vehicle", "arm_length_m", F(0.01, 10.0)),
    ("vehicle", "thrust_coeff", F(1e-10, 1.0)),
    ("vehicle", "moment_coeff", F(1e-12, 1.0)),
    ("vehicle", "max_rotor_speed_rad_s", F(1.0, 1e5)),
    ("vehicle", "gravity_m_s2", F(0.1, 100.0)),
    ("trajectory", "kind", E(&["landing", "hover", "circle", "figure-eight"])),
    ("trajectory", "duration_s", F(0.02, 3600.0)),
    ("trajectory", "altitude_m", F(0.0, 10_000.0)),
    ("trajectory", "radius_m", F(1e-3, 1000.0)),
    ("trajectory", "lap_period_s", F(1.0, 3600.0)),
    ("trajectory", "ramp_s", F(1e-3, 3600.0)),
    ("noise", "position_m", F(0.0, 100.0)),
    ("noise", "velocity_m_s", F(0.0, 100.0)),
    ("noise", "accel_m_s2", F(0.0, 100.0)),
    ("noise", "repeating_accel_m_s2", F(0.0, 100.0)),
    ("pid", "kpz", F(0.0, 1e4)),
    ("pid", "kiz", F(0.0, 1e4)),
    ("pid", "kdz", F(0.0, 1e4)),
    ("pid", "kpxy", F(0.0, 1e4)),
    ("pid", "kixy", F(0.0, 1e4)),
    ("pid", "kdxy", F(0.0, 1e4)),
    ("pid", "attitude_kp", F(0.0, 1e4)),
    ("pid", "attitude_kd", F(0.0, 1e4)),
    ("pid", "yaw_kp", F(0.0, 1e4)),
    ("pid", "yaw_kd", F(0.0, 1e4)),
    ("pid", "max_tilt_rad", F(0.0, std::f64::consts::FRAC_PI_2)),
    ("pid", "u1_bias", E(&["paper", "hover"])),
    ("pid", "feedback_delay_samples", U(1)),
    ("ilc", "mode", E(&["norm-optimal", "normalized", "faithful"])),
    ("ilc", "kp", F(-100.0, 100.0)),
    ("ilc", "kd", F(-100.0, 100.0)),
    ("ilc", "form", E(&["difference", "derivative"])),
    ("ilc", "lead_z", U(100)),
    ("ilc", "lead_xy", U(100)),
    ("ilc", "q_cutoff_hz", F(0.0, 5000.0)),
    ("ilc", "q_cutoff_xy_hz", F(0.0, 5000.0)),
    ("ilc", "divergence_factor", F(1.0, 1e6)),
    ("ilc", "basis_spacing_samples", U(1000)),
    ("ilc", "averaging_after", U(1000)),
    ("smc", "lambda", F(0.0, 1000.0)),
    ("smc", "k", F(0.0, 1000.0)),
    ("smc", "c", F(0.0, 1000.0)),
    ("smc", "boundary_layer", F(1e-6, 1000.0)),
    ("smc", "switching", E(&["sign", "boundary-layer"])),
    ("rl", "kp_min", F(-100.0, 100.0)),
    ("rl", "kp_max", F(-100.0, 100.0)),
    ("rl", "kd_min", F(-100.0, 100.0)),
    ("rl", "kd_max", F(-100.0, 100.0)),
    ("rl", "step", F(1e-3, 200.0)),
    ("rl", "start_kp", F(-100.0, 100.0)),
    ("rl", "start_kd", F(-100.0, 100.0)),
    ("rl", "alpha", F(0.0, 1.0)),
    ("rl", "gamma", F(0.0, 1.0)),
    ("rl", "epsilon", F(0.0, 1.0)),
    ("rl", "episodes", U(10_000)),
    ("rl", "actions_per_episode", U(10_000)),
    ("rl", "iterations_per_evaluation", U(100)),
    ("rl", "reward", E(&["outcome", "bounded", "paper"])),
    ("rl", "precision_weight", F(-1000.0, 1000.0)),
    ("rl", "settling_weight", F(-1000.0, 1000.0)),
    ("rl", "divergence_penalty", F(-1e6, 1e6)),
    ("rl", "initial_q", F(-1e6, 1e6)),
    ("rl", "paper_precision", Pair(0.0, 1000.0)),
    ("rl", "paper_stability", Pair(0.0, 1000.0)),
    ("timing", "clock", E(&["lockstep", "realtime"])),
    ("timing", "dt_s", F(1e-4, 0.1)),
    ("timing", "stale_command_periods", U(10_000)),
    ("timing", "lockstep_timeout_s", F(1e-3, 3600.0)),
    ("timing", "stale_state_periods", U(10_000)),
    ("timing", "plant_wait", E(&["spin", "event", "hybrid"])),
    ("timing", "controller_wait", E(&["spin", "event", "hybrid"])),
    ("timing", "spin_budget_us", U(1_000_000)),
    ("timing", "tick_spin_us", U(100_000)),
];

/// Floats no physics should ever see.
const ABSURD: &[f64] = &[
    0.0,
    -0.0,
    -1.0,
    5e-324,
    1e-320,
    1e-300,
    1e-9,
    1e9,
    1e17,
    1e300,
    1.7e308,
    f64::MAX,
    -1e300,
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
];

/// A TOML float: NaN and the infinities spelled as TOML has them, every other value exactly.
fn toml_float(x: f64) -> String {
    if x.is_nan() {
        "nan".into()
    } else if x.is_infinite() {
        if x > 0.0 { "inf".into() } else { "-inf".into() }
    } else {
        format!("{x:?}")
    }
}

/// Mostly a sane value (log-uniform over a positive range), often a bound or just past it,
/// sometimes something absurd.
fn float(lo: f64, hi: f64) -> BoxedStrategy<f64> {
    let sane = if lo > 0.0 { (lo.ln()..=hi.ln()).prop_map(f64::exp).boxed() } else { (lo..=hi).boxed() };
    prop_oneof![
        6 => sane,
        1 => Just(lo),
        1 => Just(hi),
        1 => Just(hi * (1.0 + 1e-9) + 1e-12),
        1 => Just(lo - (lo.abs() * 1e-9 + 1e-12)),
        2 => prop::sample::select(ABSURD),
    ]
    .boxed()
}

/// The TOML text of one value of `kind`.
fn value(kind: Kind) -> BoxedStrategy<String> {
    match kind {
        F(lo, hi) => float(lo, hi).prop_map(toml_float).boxed(),
        Pair(lo, hi) => (float(lo, hi), float(lo, hi))
            .prop_map(|(a, b)| format!("[{}, {}]", toml_float(a), toml_float(b)))
            .boxed(),
        U(max) => prop_oneof![
            6 => 0..=max,
            1 => Just(max),
            1 => Just(max.saturating_add(1)),
            1 => prop::sample::select(&[0, 1, 2, u32::MAX as u64, u32::MAX as u64 + 1, u64::MAX][..]),
        ]
        .prop_map(|n| n.to_string())
        .boxed(),
        E(words) => prop_oneof![
            9 => prop::sample::select(words).prop_map(|w| format!("{w:?}")),
            1 => Just("\"no-such-word\"".to_string()),
        ]
        .boxed(),
    }
}

/// A scenario file: the defaults with a few keys set.
fn scenario_text() -> impl Strategy<Value = String> {
    let entry = (0..KEYS.len()).prop_flat_map(|k| value(KEYS[k].2).prop_map(move |v| (k, v)));
    prop::collection::vec(entry, 0..8).prop_map(|entries| {
        let mut sections = Sections::new();
        for (k, v) in entries {
            let (section, key, _) = KEYS[k];
            sections.entry(section).or_default().insert(key, v);
        }
        render(sections)
    })
}

/// Keys by section ("" the top level), values as TOML text.
type Sections = BTreeMap<&'static str, BTreeMap<&'static str, String>>;

/// The scenario file of `sections`.
fn render(mut sections: Sections) -> String {
    let mut text = String::new();
    for (key, v) in sections.remove("").unwrap_or_default() {
        text += &format!("{key} = {v}\n");
    }
    for (section, keys) in sections {
        text += &format!("[{section}]\n");
        for (key, v) in keys {
            text += &format!("{key} = {v}\n");
        }
    }
    text
}

/// Longest samples per iteration the twin flies here, and most iterations: enough for the
/// learning law, the divergence guard and every metric to act, fast enough for CI.
const FLOWN_SAMPLES: usize = 300;
const FLOWN_ITERATIONS: u32 = 3;

/// Flies `iterations` of `s` in the twin: the reports and the launcher's summary of them.
fn fly_twin(s: &Scenario, iterations: u32, detail: MetricDetail) -> (Vec<IterationReport>, Summary) {
    let reports = rlilc_twin::Twin::new(s, detail).fly(iterations);
    let summary = Summary::new(
        s.timing.clock.name(),
        s.run.method.name(),
        s.seed,
        s.u1_bias_n(),
        &reports,
        None,
        0.0,
        Vec::new(),
    );
    (reports, summary)
}

/// Flies a valid scenario in the twin (shortened) and checks every number that comes out.
fn fly_and_check(scenario: &Scenario) -> Result<(), TestCaseError> {
    let mut s = scenario.clone();
    if s.horizon_samples() > FLOWN_SAMPLES {
        s.trajectory.duration_s = FLOWN_SAMPLES as f64 * s.timing.dt_s;
    }
    s.run.iterations = s.run.iterations.min(FLOWN_ITERATIONS);
    prop_assert!(s.validate().is_ok(), "shortening made it invalid: {:?}", s.validate());

    let (reports, mut summary) = fly_twin(&s, s.run.iterations, MetricDetail::Full);
    summary.baselines = Baselines::compute(&s, &reports);
    prop_assert_eq!(summary.non_finite(), None, "summary of {}", s.to_toml());
    let rendered = summary.render();
    prop_assert!(!rendered.contains("NaN") && !rendered.contains("inf"), "{}", rendered);

    // The learner's side of the same numbers: its grid, its reward, the gains service's rule.
    let grid = rlilc_learner::grid::Grid::new(&s.rl);
    prop_assert!(grid.len() as u64 <= config::MAX_GRID_POINTS);
    let corner = grid.gains(rlilc_learner::grid::Point { i: grid.shape().0 - 1, j: grid.shape().1 - 1 });
    prop_assert!(GainBounds::of(&s.rl).check(corner.0, corner.1).is_ok(), "grid corner {:?}", corner);
    prop_assert!(GainBounds::of(&s.rl).check(s.rl.start_kp, s.rl.start_kd).is_ok());
    let errors: Vec<f64> = reports.iter().map(|r| r.total_error_m_s).collect();
    let settling: Vec<f64> = reports.iter().map(|r| r.settling_time_s).collect();
    let reward = rlilc_learner::reward::reward(&s.rl, &errors, &settling);
    prop_assert!(reward.is_finite(), "reward {} of errors {:?}", reward, errors);
    Ok(())
}

fn config() -> Config {
    let mut c = Config::with_cases(2048);
    if std::env::var_os("PROPTEST_CASES").is_some() {
        c.cases = Config::default().cases;
    }
    c.rng_seed = match Config::default().rng_seed {
        RngSeed::Random => RngSeed::Fixed(0x5eed),
        from_env => from_env,
    };
    // Minimal failing inputs are printed; no regression files in the source tree.
    c.failure_persistence = None;
    c
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn random_scenarios_never_panic_and_valid_ones_fly_finite(text in scenario_text()) {
        match Scenario::from_toml(&text, "random.toml") {
            Ok(scenario) => {
                let again = Scenario::from_toml(&scenario.to_toml(), "round trip");
                prop_assert_eq!(again.as_ref().ok(), Some(&scenario), "{:?}", again);
                fly_and_check(&scenario)?;
            }
            Err(e) => {
                let message = e.to_string();
                prop_assert!(!message.contains('\n'), "one line: {}", message);
                prop_assert!(message.len() < 1000, "short: {}", message);
            }
        }
    }
}

/// Combined corners of the bounds, flown in full: each must be valid and stay finite.
#[test]
fn the_corners_of_the_bounds_fly_finite() {
    let corners = [
        // The heaviest vehicle in the strongest gravity on the largest, fastest circle, every
        // noise at its bound, sliding mode.
        "[vehicle]\n\
         mass_kg = 1000.0\n\
         gravity_m_s2 = 100.0\n\
         thrust_coeff = 1.0\n\
         max_rotor_speed_rad_s = 500.0\n\
         arm_length_m = 10.0\n\
         jxx_kg_m2 = 1e4\n\
         jyy_kg_m2 = 1e4\n\
         jzz_kg_m2 = 1e4\n\
         moment_coeff = 1.0\n\
         [trajectory]\n\
         kind = \"circle\"\n\
         radius_m = 1000.0\n\
         lap_period_s = 1.0\n\
         ramp_s = 0.001\n\
         altitude_m = 10000.0\n\
         duration_s = 120.0\n\
         [noise]\n\
         position_m = 100.0\n\
         velocity_m_s = 100.0\n\
         accel_m_s2 = 100.0\n\
         repeating_accel_m_s2 = 100.0\n\
         [run]\n\
         method = \"smc\"\n\
         [pid]\n\
         u1_bias = \"hover\"\n\
         [smc]\n\
         lambda = 40.0\n\
         c = 40.0\n\
         k = 1000.0\n\
         boundary_layer = 1e-6\n\
         switching = \"boundary-layer\"",
        // The finest period, a figure-eight, negative learning gains of the faithful law, the longest lead.
        "[timing]\n\
         dt_s = 0.0001\n\
         tick_spin_us = 0\n\
         [trajectory]\n\
         kind = \"figure-eight\"\n\
         duration_s = 2.0\n\
         [ilc]\n\
         mode = \"faithful\"\n\
         kp = -100.0\n\
         kd = -100.0\n\
         lead_z = 100\n\
         lead_xy = 0",
        // The longest horizon (an hour at 100 Hz) with the slowest Q-filter.
        "[trajectory]\n\
         kind = \"hover\"\n\
         duration_s = 3600.0\n\
         [run]\n\
         iterations = 2\n\
         [ilc]\n\
         kp = 100.0\n\
         q_cutoff_hz = 0.001",
    ];
    for text in corners {
        let s = Scenario::from_toml(text, "corner").unwrap_or_else(|e| panic!("{text}: {e}"));
        let (_, summary) = fly_twin(&s, s.run.iterations.min(3), MetricDetail::Basic);
        assert_eq!(summary.non_finite(), None, "{text}");
    }
}

/// Every bound on its own (each float key at its smallest and largest allowed value, the rest
/// default), flown for a few seconds: those the other keys allow must stay finite.
#[test]
fn each_bound_alone_flies_finite() {
    let mut flown = 0;
    for &(section, key, kind) in KEYS {
        let F(lo, hi) = kind else { continue };
        for x in [lo, hi] {
            let mut sections = Sections::new();
            sections.entry("trajectory").or_default().insert("duration_s", "5.0".into());
            sections.entry("run").or_default().insert("iterations", "3".into());
            sections.entry(section).or_default().insert(key, toml_float(x));
            let text = render(sections);
            let Ok(s) = Scenario::from_toml(&text, "bound") else { continue };
            let (_, summary) = fly_twin(&s, s.run.iterations.min(3), MetricDetail::Full);
            assert_eq!(summary.non_finite(), None, "{text}");
            flown += 1;
        }
    }
    assert!(flown >= 40, "only {flown} bounds were valid on their own");
}
