//! Bad inputs from the robustness issue, against the real binary: each one exits 2 with one
//! short line naming the key (or option) and what is allowed, before anything starts: never a
//! panic, an abort or a flight.

use crate::util::*;
use std::path::Path;

/// Runs `rlilc <sub> <args>` in the sandbox's domain and checks exit 2 with a one-line error
/// naming `needle`.
fn refused(sandbox: &Sandbox, sub: &str, args: &[&str], needle: &str) {
    is_refusal(&output(&mut sandbox.command(sub, args)), &format!("{sub} {args:?}"), needle);
}

fn is_refusal(out: &std::process::Output, what: &str, needle: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{what}: {err}");
    assert!(err.contains(needle), "{what}: expected {needle:?} in {err:?}");
    assert!(!err.contains("panicked"), "{what}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{what}: one line, got {err:?}");
    assert!(err.len() < 1000, "{what}: {} bytes of error", err.len());
}

#[test]
fn regression_scenarios_that_crashed_a_process_are_refused_by_it() {
    let sandbox = Sandbox::new("crashing-scenarios");
    for (name, toml, key, processes) in [
        // The plant panicked converting the timeout to a Duration.
        ("timeout", "[timing]\nlockstep_timeout_s = 1e300\n", "timing.lockstep_timeout_s", &["plant"][..]),
        // The controller aborted allocating 7.2 TB, or panicked on a capacity overflow.
        ("long", "[trajectory]\nduration_s = 1e9\n", "trajectory.duration_s", &["controller"][..]),
        ("longer", "[trajectory]\nduration_s = 1e17\n", "trajectory.duration_s", &["controller"][..]),
        // The learner aborted allocating 190 GB, indexed out of bounds, allocated 34 GB.
        ("step", "[rl]\nstep = 1e-9\n", "rl.step", &["learner"][..]),
        ("grid", "[rl]\nkp_min = -1e300\nkp_max = 1e300\n", "rl.kp_min", &["learner"][..]),
        (
            "evals",
            "[rl]\niterations_per_evaluation = 4294967295\n",
            "rl.iterations_per_evaluation",
            &["learner"][..],
        ),
    ] {
        let file = sandbox.file(&format!("{name}.toml"), toml);
        let file = file.to_str().unwrap();
        // `config check` is what a user runs first; it takes no --domain.
        let check = output(std::process::Command::new(rlilc()).args(["config", "check", "--scenario", file]));
        is_refusal(&check, &format!("config check {name}"), key);
        for sub in std::iter::once(&"launch").chain(processes) {
            refused(&sandbox, sub, &["--scenario", file], key);
        }
    }
}

#[test]
fn regression_scenarios_that_gave_nan_summaries_are_refused() {
    let sandbox = Sandbox::new("nan-scenarios");
    for (toml, key) in [
        ("[noise]\naccel_m_s2 = 1e308\n", "noise.accel_m_s2"),
        ("[trajectory]\nkind = \"circle\"\nradius_m = 1.7e308\n", "trajectory.radius_m"),
        ("[trajectory]\nkind = \"circle\"\nlap_period_s = 1e-320\n", "trajectory.lap_period_s"),
        ("[vehicle]\nmass_kg = 1e-300\n", "vehicle.mass_kg"),
        ("[rl]\npaper_precision = [nan, 0.5]\n", "rl.paper_precision"),
        ("[rl]\nprecision_weight = 1e308\n", "rl.precision_weight"),
        ("[rl]\nsettling_weight = 1e308\n", "rl.settling_weight"),
        ("[timing]\ndt_s = 30.0\n", "timing.dt_s"),
    ] {
        let file = sandbox.file("nan.toml", toml);
        refused(&sandbox, "launch", &["--scenario", file.to_str().unwrap()], key);
    }
}

#[test]
fn launch_options_are_checked_before_anything_starts() {
    let sandbox = Sandbox::new("launch-options");
    let run_dir = sandbox.dir.join("never");
    let run_dir = run_dir.to_str().unwrap();
    let missing = sandbox.dir.join("no-such-dir").join("s.json");
    let summary_dir = sandbox.dir.to_str().unwrap();
    for (args, needle) in [
        (&["--ready-timeout", "inf"][..], "--ready-timeout"),
        (&["--ready-timeout", "1e300"][..], "--ready-timeout"),
        (&["--ready-timeout", "0"][..], "--ready-timeout"),
        (&["--ready-timeout", "nan"][..], "--ready-timeout"),
        (&["--failsafe-grace", "inf"][..], "--failsafe-grace"),
        (&["--failsafe-grace", "61"][..], "--failsafe-grace"),
        (&["--failsafe-grace=-1"][..], "--failsafe-grace"),
        (&["--iterations", "100000000"][..], "--iterations"),
        (&["--iterations", "0"][..], "--iterations"),
        (&["--realtime-priority", "100"][..], "--realtime-priority"),
        // One CPU per loop needs the controller to preempt its plant: realtime, at priority.
        (&["--pin", "same"][..], "--pin same"),
        (&["--pin", "same", "--clock", "realtime", "--realtime-priority", "0"][..], "--pin same"),
        (&["--pin", "same", "--clock", "realtime", "--controller-wait", "hybrid"][..], "--pin same"),
        (&["--summary-json", summary_dir][..], "--summary-json"),
        (&["--summary-json", missing.to_str().unwrap()][..], "--summary-json"),
    ] {
        let mut all = vec!["--run-dir", run_dir, "--no-learner"];
        all.extend_from_slice(args);
        refused(&sandbox, "launch", &all, needle);
        assert!(!Path::new(run_dir).exists(), "{args:?}: the launch started before refusing");
    }
    assert!(!missing.parent().unwrap().exists());
}

#[test]
fn gains_files_the_gains_service_would_refuse_are_not_flown() {
    let sandbox = Sandbox::new("gains-bounds");
    let run_dir = sandbox.dir.join("never");
    for kp in ["-1.0", "2.5", "1e300"] {
        let gains = sandbox.file(
            "gains.toml",
            &format!(
                "kp = {kp}\nkd = 0.0\nmode = \"norm-optimal\"\nreward = 1.0\nsource = \"test\"\nseed = 1\n\
                 evaluations = 1\nactions = 1\n"
            ),
        );
        let gains = gains.to_str().unwrap();
        let needle = "outside the configured bounds";
        refused(&sandbox, "launch", &["--run-dir", run_dir.to_str().unwrap(), "--gains", gains], needle);
        refused(&sandbox, "controller", &["--gains", gains], needle);
        let compare = output(&mut sandbox.tool("compare", &["--gains", gains, "--rows", "pid"]));
        is_refusal(&compare, &format!("compare --gains {gains}"), needle);
        assert!(!run_dir.exists(), "kp = {kp}: the launch started");
    }
}

#[test]
fn a_plant_wait_override_is_validated_like_the_file() {
    let sandbox = Sandbox::new("plant-wait");
    let spinning = sandbox.file("spinning.toml", "[timing]\ncontroller_wait = \"spin\"\n");
    let spinning = spinning.to_str().unwrap();
    refused(&sandbox, "plant", &["--scenario", spinning, "--wait", "spin"], "timing.controller_wait");
}

#[test]
fn oversized_scenario_files_are_refused_before_parsing() {
    let sandbox = Sandbox::new("big-scenarios");
    refused(&sandbox, "launch", &["--scenario", "/dev/zero"], "larger than");
    let huge = sandbox.file("huge.toml", &format!("seed = \"{}\"\n", "a".repeat(50 << 20)));
    refused(&sandbox, "launch", &["--scenario", huge.to_str().unwrap()], "larger than");
    // Under the size limit, a long value is quoted in part only.
    let long = sandbox.file("long.toml", &format!("[run]\nmethod = \"{}\"\n", "a".repeat(900_000)));
    refused(&sandbox, "launch", &["--scenario", long.to_str().unwrap()], "unknown variant");
}

#[test]
fn a_comparison_that_overflows_names_the_flight_instead_of_printing_nan() {
    let sandbox = Sandbox::new("compare-nan");
    let mut compare = std::process::Command::new(rlilc());
    compare.args(["compare", "--noise", "1e300", "--seeds", "1", "--iterations", "2", "--rows", "pid"]);
    let out = output(compare.current_dir(&sandbox.dir));
    is_refusal(&out, "compare --noise 1e300", "row pid at noise x1e300, seed 1, iteration 0");
    assert!(out.stdout.is_empty(), "no table: {}", String::from_utf8_lossy(&out.stdout));
    // Counts that would fly for days are refused before the first flight.
    for (option, value) in [("--iterations", "100000000"), ("--seeds", "18446744073709551615")] {
        let mut compare = std::process::Command::new(rlilc());
        compare.args(["compare", option, value, "--rows", "pid"]);
        is_refusal(&output(compare.current_dir(&sandbox.dir)), &format!("compare {option} {value}"), option);
    }
}

/// Issue 28: an allowed `duration_s = 3600` landing ran away (14,400 km) and did not finish: its
/// commands outgrew the rotors, the plant refused them and flew its failsafe, and a lockstep plant
/// in the failsafe keeps the failsafe's 100 Hz (20 minutes for the rest of the hour). Refused
/// now by everything that reads the scenario, naming the key and the bound; an hour of hover
/// stays allowed.
#[test]
fn a_landing_longer_than_its_touchdown_is_refused() {
    let sandbox = Sandbox::new("runaway-landing");
    let landing = sandbox.file("landing.toml", "[trajectory]\nduration_s = 3600.0\n");
    let landing = landing.to_str().unwrap();
    let check = output(std::process::Command::new(rlilc()).args(["config", "check", "--scenario", landing]));
    is_refusal(&check, "config check", "trajectory.duration_s");
    assert!(String::from_utf8_lossy(&check.stderr).contains("at most 60 s"), "{check:?}");
    for sub in ["launch", "plant", "controller"] {
        refused(&sandbox, sub, &["--scenario", landing], "trajectory.duration_s");
    }
    let hover = sandbox.file("hover.toml", "[trajectory]\nkind = \"hover\"\nduration_s = 3600.0\n");
    let check = output(std::process::Command::new(rlilc()).args([
        "config",
        "check",
        "--scenario",
        hover.to_str().unwrap(),
    ]));
    assert!(check.status.success(), "an hour of hover is allowed: {check:?}");
}
