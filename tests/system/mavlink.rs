//! The MAVLink bridge (`rlilc bridge mavlink`) against the MAVLink vehicle simulator
//! (`rlilc sim mavlink`, a PX4-like test peer, not PX4), over UDP on localhost: the handshake, a
//! short realtime ILC run that learns, controller loss held by the bridge while the vehicle stays
//! in offboard, a refused arm reported with its reason, the plant contract on the bridge.

use crate::util::*;
use std::process::Command;
use std::time::Duration;

/// Short iterations, so a realtime run fits a test: the landing's first 8 s, three times.
const SHORT: &str = "[run]\niterations = 3\n[trajectory]\nduration_s = 8.0\n[timing]\nclock = \"realtime\"\n";

/// A free UDP port on localhost (the tests run side by side, each on its own link).
fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// The simulator, sending to the bridge's `port` as PX4 SITL does.
fn start_sim(sandbox: &Sandbox, port: u16, extra: &[&str]) -> Running {
    let scenario = sandbox.file("sim.toml", SHORT);
    let mut c = Command::new(rlilc());
    c.args(["sim", "mavlink", "--connect", &format!("udpout:127.0.0.1:{port}")])
        .arg("--scenario")
        .arg(&scenario)
        .args(extra)
        .current_dir(&sandbox.dir);
    let sim = Running::start(c);
    sim.wait_for_line("[sim] up", Duration::from_secs(30));
    sim
}

/// Stops the simulator as a user would (SIGTERM) and returns its log.
fn stop_sim(sim: Running) -> Finished {
    kill(sim.pid(), libc::SIGTERM);
    sim.wait(Duration::from_secs(10))
}

/// The launcher's options for the bridge on `port`; it settles quickly at each reset (a test
/// needs no second of stillness).
fn bridge_args(port: u16) -> Vec<String> {
    vec![
        "--plant".into(),
        "mavlink".into(),
        format!("--plant-arg=--connect=udpin:127.0.0.1:{port}"),
        "--plant-arg=--settle-time=0.3".into(),
        "--plant-arg=--settle-tolerance=0.2".into(),
        "--no-learner".into(),
    ]
}

fn launch_args<'a>(scenario: &'a str, bridge: &'a [String], extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec!["--scenario", scenario];
    args.extend(bridge.iter().map(String::as_str));
    args.extend_from_slice(extra);
    args
}

#[test]
fn bridge_and_simulator_fly_a_realtime_ilc_run_that_learns() {
    let sandbox = Sandbox::new("mavlink-run");
    let port = free_port();
    let sim = start_sim(&sandbox, port, &[]);
    let scenario = sandbox.file("short.toml", SHORT);
    let json = sandbox.dir.join("summary.json");
    let bridge = bridge_args(port);
    let run = sandbox.launch(&launch_args(
        scenario.to_str().unwrap(),
        &bridge,
        &["--summary-json", json.to_str().unwrap()],
    ));
    let sim = stop_sim(sim);
    assert_eq!(run.code, Some(0), "{}", run.log());
    let log = run.stderr.join("\n");
    for said in
        ["vehicle system 1 component 1", "streams ATTITUDE", "offboard and armed", "vehicle in Hold mode"]
    {
        assert!(log.contains(said), "the bridge did not say {said:?}:\n{}", run.log());
    }
    let sim_log = sim.stderr.join("\n");
    assert!(sim_log.contains("mode Position -> Offboard") && sim_log.contains("armed"), "{sim_log}");
    assert!(!sim_log.contains("offboard signal lost"), "the vehicle fell out of offboard:\n{sim_log}");
    let summary = read_json(&json);
    let errors: Vec<f64> = summary["iterations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["total_error_m_s"].as_f64().unwrap())
        .collect();
    assert_eq!(errors.len(), 3, "{}", run.log());
    assert!(
        errors[2] < 0.5 * errors[0],
        "ILC through MAVLink must learn: E_0 {} m s, E_2 {} m s\n{}",
        errors[0],
        errors[2],
        run.log()
    );
}

/// Issue 29: BENCHMARKS.md's scenario (the landing's first 15 s, realtime), three iterations,
/// the bridge's own settle defaults. Each fly-back starts 22 m north of the start and 19 m below
/// it; the test vehicle once tumbled there in every run (its saturated position hold left no
/// torque to stop a pitch rate). Every iteration is flown, the vehicle never tilts past what its
/// position hold may command plus a margin, and the ILC learns.
#[test]
fn the_test_vehicle_flies_three_15_s_landings_back_to_back_without_tumbling() {
    let sandbox = Sandbox::new("mavlink-three");
    let port = free_port();
    let landing = "[run]\niterations = 3\n[trajectory]\nduration_s = 15.0\n[timing]\nclock = \"realtime\"\n";
    let scenario = sandbox.file("landing.toml", landing);
    let sim = {
        let mut c = Command::new(rlilc());
        c.args(["sim", "mavlink", "--connect", &format!("udpout:127.0.0.1:{port}")])
            .arg("--scenario")
            .arg(&scenario)
            .current_dir(&sandbox.dir);
        let sim = Running::start(c);
        sim.wait_for_line("[sim] up", Duration::from_secs(30));
        sim
    };
    let json = sandbox.dir.join("summary.json");
    let run_dir = sandbox.dir.join("run");
    let connect = format!("--plant-arg=--connect=udpin:127.0.0.1:{port}");
    let run = sandbox
        .start_launch(&[
            "--scenario",
            scenario.to_str().unwrap(),
            "--plant",
            "mavlink",
            &connect,
            "--no-learner",
            "--ready-timeout",
            "60",
            "--run-dir",
            run_dir.to_str().unwrap(),
            "--summary-json",
            json.to_str().unwrap(),
        ])
        .wait(Duration::from_secs(400));
    let sim = stop_sim(sim);
    assert_eq!(run.code, Some(0), "{}\n--- sim\n{}", run.log(), sim.stderr.join("\n"));
    let errors: Vec<f64> = read_json(&json)["iterations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["total_error"].as_f64().unwrap())
        .collect();
    assert_eq!(errors.len(), 3, "{}", run.log());
    assert!(errors[2] < 0.2 * errors[0], "ILC must learn: {errors:?}\n{}", run.log());
    let recording = rlilc_recorder::read::Recording::read(&run_dir.join("run.mcap")).unwrap();
    let states = recording.decode::<rlilc_contract::wire::State>().unwrap();
    let tilt_limit = rlilc_contract::config::Scenario::default().pid.max_tilt_rad;
    let worst = states
        .iter()
        .map(|s| s.value.attitude_rad[0].abs().max(s.value.attitude_rad[1].abs()))
        .fold(0.0, f64::max);
    assert!(worst < tilt_limit + 0.3, "the vehicle tilted to {worst} rad (limit {tilt_limit})");
}

#[test]
fn controller_loss_is_held_by_the_bridge_and_the_vehicle_stays_in_offboard() {
    let sandbox = Sandbox::new("mavlink-loss");
    let port = free_port();
    let sim = start_sim(&sandbox, port, &[]);
    let scenario = sandbox.file("short.toml", SHORT);
    let bridge = bridge_args(port);
    // The plant flies its failsafe for 3 s after the controller dies: three times COM_OF_LOSS_T.
    let run =
        sandbox.start_launch(&launch_args(scenario.to_str().unwrap(), &bridge, &["--failsafe-grace", "3"]));
    run.wait_for_line("[plant] at the start of iteration 0", Duration::from_secs(60));
    sandbox.wait_for_state(0, 200, Duration::from_secs(30));
    let controller = run.child_pid("controller").expect("the launcher names the controller's pid");
    kill(controller, libc::SIGKILL);
    let run = run.wait(Duration::from_secs(60));
    let sim = stop_sim(sim);
    assert_eq!(run.code, Some(3), "a dead controller is a failed child:\n{}", run.log());
    let log = run.stderr.join("\n");
    assert!(
        log.contains("FAILSAFE engaged") && log.contains("holding position with position set-points"),
        "the bridge must hold position itself:\n{}",
        run.log()
    );
    assert!(
        log.contains("vehicle in Hold mode"),
        "stopped, the bridge leaves the vehicle holding:\n{}",
        run.log()
    );
    let sim_log = sim.stderr.join("\n");
    assert!(
        !sim_log.contains("offboard signal lost") && !sim_log.contains("Offboard -> Position"),
        "the vehicle must never leave offboard through COM_OF_LOSS_T:\n{sim_log}"
    );
    assert!(sim_log.contains("Offboard -> Hold"), "{sim_log}");
}

#[test]
fn a_refused_arm_is_reported_with_the_reason() {
    let sandbox = Sandbox::new("mavlink-arm");
    let port = free_port();
    let sim = start_sim(&sandbox, port, &["--refuse-arm"]);
    let scenario = sandbox.file("short.toml", SHORT);
    let bridge = bridge_args(port);
    let run = sandbox.launch(&launch_args(scenario.to_str().unwrap(), &bridge, &[]));
    stop_sim(sim);
    assert_eq!(run.code, Some(3), "{}", run.log());
    assert!(
        run.stderr
            .iter()
            .any(|l| l.contains("arming refused by the vehicle: MAV_RESULT_TEMPORARILY_REJECTED")),
        "{}",
        run.log()
    );
}

#[test]
fn the_bridge_refuses_lockstep_and_names_a_silent_address() {
    let sandbox = Sandbox::new("mavlink-usage");
    let lockstep = sandbox.launch(&["--plant", "mavlink"]);
    assert_eq!(lockstep.code, Some(2), "{}", lockstep.log());
    assert!(lockstep.stderr.iter().any(|l| l.contains("--clock realtime")), "{}", lockstep.log());

    let port = free_port();
    let address = format!("udpin:127.0.0.1:{port}");
    let mut bridge = Command::new(env!("CARGO_BIN_EXE_rlilc-bridge-mavlink"));
    bridge
        .args(["--domain", &sandbox.domain, "--clock", "realtime"])
        .args(["--connect", &address, "--heartbeat-timeout", "0.5"])
        .current_dir(&sandbox.dir);
    let silent = Running::start(bridge).wait(Duration::from_secs(30));
    assert_eq!(silent.code, Some(1), "{}", silent.log());
    assert!(
        silent.stderr.iter().any(|l| l.contains("no heartbeat") && l.contains(&address)),
        "the error must name the address:\n{}",
        silent.log()
    );
}

#[test]
fn plant_check_passes_the_bridge_with_the_cases_a_vehicle_supports() {
    let sandbox = Sandbox::new("mavlink-check");
    let port = free_port();
    let sim = start_sim(&sandbox, port, &[]);
    let json = sandbox.dir.join("check.json");
    let connect = format!("--plant-arg=--connect=udpin:127.0.0.1:{port}");
    let run = Running::start(sandbox.command(
        "plant-check",
        &[
            "--plant-exe",
            env!("CARGO_BIN_EXE_rlilc-bridge-mavlink"),
            &connect,
            "--plant-arg=--settle-time=0.3",
            "--plant-arg=--settle-tolerance=0.1",
            "--clock",
            "realtime",
            "--reset-tolerance",
            "0.2",
            // PX4 takes no torques over MAVLink: U2..U4 cannot be passed on (docs/HIL.md).
            "--skip",
            "roll",
            "--skip",
            "pitch",
            "--skip",
            "yaw",
            // Timing goals, judged by the benchmarks on an idle machine, not beside other tests.
            "--skip",
            "state-rate",
            "--skip",
            "latency",
            "--json",
            json.to_str().unwrap(),
        ],
    ))
    .wait(Duration::from_secs(180));
    stop_sim(sim);
    assert_eq!(run.code, Some(0), "{}", run.log());
    let verdicts = read_json(&json);
    let passed = verdicts["cases"].as_array().unwrap().iter().filter(|c| c["verdict"] == "PASS").count();
    assert!(passed >= 16, "{}", run.log());
}
