use crate::util::*;

/// The acceptance run: three lockstep iterations of the 60 s landing through two
/// processes, a summary with every field, >= 18000 latency samples, exit 0.
#[test]
fn lockstep_flies_three_iterations_through_the_processes() {
    let sandbox = Sandbox::new("lockstep");
    let (run, json) = sandbox.fly(3, &["--clock", "lockstep"]);
    assert_eq!(run.code, Some(0), "{}", run.log());
    assert!(run.stdout.contains("loop latency"), "{}", run.log());
    let s = read_json(&json);
    assert_eq!(s["clock"], "lockstep");
    let iterations = s["iterations"].as_array().unwrap();
    assert_eq!(iterations.len(), 3);
    for it in iterations {
        for key in ["total_error_m_s", "rms_m", "max_error_m", "settling_time_s", "lag_s"] {
            assert!(it[key].as_f64().unwrap().is_finite(), "{key} in {it}");
        }
        assert_eq!(it["samples"], 6001);
    }
    // The learned feedforward cuts the error at once and keeps it down. From iteration 1 on the
    // default law sits at the noise floor, where the next iteration's error is as likely a
    // little up as down (which it is depends on the seed's draws).
    let e: Vec<f64> = iterations.iter().map(|i| i["total_error_m_s"].as_f64().unwrap()).collect();
    assert!(e[1] < 0.2 * e[0] && e[2] < 0.2 * e[0], "{e:?}");
    let latency = &s["latency_ns"];
    assert!(latency["count"].as_u64().unwrap() >= 18_000, "{latency}");
    for key in ["p50", "p90", "p99", "p999", "max"] {
        assert!(latency[key].as_u64().unwrap() > 0, "{key} in {latency}");
    }
    assert!(latency["p50"].as_u64() <= latency["p99"].as_u64());
    assert_eq!(s["failsafe_entries"], 0, "lockstep never flies the failsafe while the controller lives");
}

/// The same seed gives the same numbers through the processes as in-process, bit for bit.
#[test]
fn processes_match_the_in_process_twin_exactly() {
    let sandbox = Sandbox::new("twin");
    let (run, json) = sandbox.fly(3, &["--seed", "7"]);
    assert_eq!(run.code, Some(0), "{}", run.log());
    let through_processes: Vec<f64> = read_json(&json)["iterations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["total_error_m_s"].as_f64().unwrap())
        .collect();
    let mut scenario = rlilc_contract::config::Scenario::default();
    scenario.seed = 7;
    let in_process: Vec<f64> = rlilc_twin::Twin::new(&scenario, rlilc_contract::metrics::MetricDetail::Basic)
        .fly(3)
        .iter()
        .map(|r| r.total_error_m_s)
        .collect();
    assert_eq!(through_processes, in_process);
}

/// A 1 s realtime flight at `--realtime-priority 10` with `extra` options; it must complete,
/// and the launcher must say for each `(role, priority)` whether it got SCHED_FIFO (read back
/// from the kernel) or not.
fn fly_at_realtime_priority(name: &str, extra: &[&str], priorities: [(&str, u8); 2]) -> Finished {
    let sandbox = Sandbox::new(name);
    let scenario =
        sandbox.file("short.toml", "[trajectory]\nduration_s = 1.0\n[timing]\nclock = \"realtime\"\n");
    let mut args = vec!["--no-learner", "--no-recorder", "--iterations", "1", "--realtime-priority", "10"];
    args.extend_from_slice(extra);
    args.extend(["--scenario", scenario.to_str().unwrap()]);
    let run = sandbox.launch(&args);
    assert_eq!(run.code, Some(0), "{}", run.log());
    for (role, priority) in priorities {
        let got = format!("[launch] {role} runs at SCHED_FIFO {priority}");
        let refused = format!("[launch] {role} could not get SCHED_FIFO {priority}");
        assert!(run.stderr.iter().any(|l| l.contains(&got) || l.contains(&refused)), "{role}: {}", run.log());
    }
    run
}

/// `--realtime-priority`: the loop's processes run at SCHED_FIFO where the system allows it, and
/// the launcher says which it got; the flight completes either way.
#[test]
fn realtime_priority_is_applied_or_named() {
    fly_at_realtime_priority("rt-priority", &[], [("plant", 10), ("controller", 10)]);
}

/// `--pin same`: a vehicle's plant and controller on one CPU, the controller one priority above
/// the plant (so that its state preempts the plant) and waiting on its event.
#[test]
fn pin_same_puts_the_controller_above_its_plant_and_lets_it_sleep() {
    let run = fly_at_realtime_priority("pin-same", &["--pin", "same"], [("plant", 10), ("controller", 11)]);
    assert!(
        run.stderr.iter().any(|l| l.contains("[controller] up:") && l.contains("waiting with event")),
        "{}",
        run.log()
    );
}
