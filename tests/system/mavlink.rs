//! The MAVLink bridge (`rlilc bridge mavlink`) against the MAVLink vehicle simulator
//! (`rlilc sim mavlink`, a PX4-like test peer, not PX4), over UDP on localhost: the handshake, a
//! short realtime ILC run that learns, controller loss held by the bridge while the vehicle stays
//! in offboard, a refused arm reported with its reason, the plant contract on the bridge; and
//! issue 29's faults, each injected on an event: the vehicle disarming, a bridge stall that
//! loses offboard, a spoofer and a flood on the link, a stop while waiting for the vehicle, a
//! signed link, a controller stall not learned from.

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
        .map(|r| r["total_error_m_s"].as_f64().unwrap())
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

/// The launcher's options for the bridge on `port` and the short scenario, plus `extra`.
fn start_short_flight(sandbox: &Sandbox, port: u16, extra: &[&str]) -> Running {
    let scenario = sandbox.file("short.toml", SHORT);
    let bridge = bridge_args(port);
    let mut args = launch_args(scenario.to_str().unwrap(), &bridge, extra);
    args.extend(["--ready-timeout", "60"]);
    sandbox.start_launch(&args)
}

/// Issue 29: a vehicle that disarmed itself got set-points for 120 s and the shutdown line said
/// "armed". Now the disarm is named at once, the plant ends with it, and the shutdown line says
/// what the last heartbeat showed.
#[test]
fn a_vehicle_that_disarms_in_flight_is_named_at_once_and_ends_the_plant() {
    let sandbox = Sandbox::new("mavlink-disarm");
    let port = free_port();
    let sim = start_sim(&sandbox, port, &["--on-sigusr1", "disarm"]);
    let run = start_short_flight(&sandbox, port, &[]);
    run.wait_for_line("[plant] at the start of iteration 0", Duration::from_secs(90));
    sandbox.wait_for_state(0, 300, Duration::from_secs(30));
    kill(sim.pid(), libc::SIGUSR1);
    let run = run.wait(Duration::from_secs(60));
    let sim = stop_sim(sim);
    assert_eq!(run.code, Some(3), "the plant failed with the vehicle:\n{}", run.log());
    let log = run.stderr.join("\n");
    assert!(
        log.contains("VEHICLE FAULT at iteration 0") && log.contains("the vehicle disarmed"),
        "{}",
        run.log()
    );
    assert!(log.contains("not switching to Hold"), "a disarmed vehicle is not commanded:\n{}", run.log());
    assert!(
        run.stderr.iter().any(|l| l.contains("vehicle last observed") && l.contains("disarmed")),
        "the shutdown line says what was observed:\n{}",
        run.log()
    );
    assert!(sim.stderr.iter().any(|l| l.contains("injected fault: Disarm")), "{}", sim.stderr.join("\n"));
}

/// Issue 29: a 0.6 s bridge stall with COM_OF_LOSS_T 0.3 s lost offboard and the controller
/// flew blind. Now the bridge names the loss, and itself as the cause.
#[test]
fn a_bridge_stall_that_loses_offboard_is_named_with_the_bridge_as_the_cause() {
    let sandbox = Sandbox::new("mavlink-stall");
    let port = free_port();
    let sim = start_sim(&sandbox, port, &["--offboard-loss", "0.3"]);
    let run = start_short_flight(&sandbox, port, &[]);
    run.wait_for_line("[plant] at the start of iteration 0", Duration::from_secs(90));
    sandbox.wait_for_state(0, 300, Duration::from_secs(30));
    let plant = run.child_pid("plant").expect("the launcher names the plant");
    kill(plant, libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(600));
    kill(plant, libc::SIGCONT);
    let run = run.wait(Duration::from_secs(60));
    let sim = stop_sim(sim);
    assert!(sim.stderr.iter().any(|l| l.contains("offboard signal lost")), "{}", sim.stderr.join("\n"));
    assert_eq!(run.code, Some(3), "{}", run.log());
    assert!(
        run.stderr.iter().any(|l| l.contains("the vehicle left offboard: it is in POSCTL")
            && l.contains("after the bridge sent nothing for")),
        "the loss is named with its cause:\n{}",
        run.log()
    );
}

/// A MAVLink sender that is not the vehicle: it claims the vehicle's system id.
struct Stranger {
    socket: std::net::UdpSocket,
    to: std::net::SocketAddr,
    sequence: u8,
}

impl Stranger {
    fn new(port: u16) -> Self {
        let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        socket.set_nonblocking(true).unwrap();
        Self { socket, to: ([127, 0, 0, 1], port).into(), sequence: 0 }
    }

    fn send(&mut self, msg: &mavlink::dialects::common::MavMessage) {
        let header = mavlink::MavHeader { system_id: 1, component_id: 1, sequence: self.sequence };
        self.sequence = self.sequence.wrapping_add(1);
        let mut frame = Vec::new();
        mavlink::write_v2_msg(&mut frame, header, msg).unwrap();
        let _ = self.socket.send_to(&frame, self.to);
    }

    /// Datagrams the bridge sent to us.
    fn received(&self) -> usize {
        let mut buffer = [0u8; 512];
        std::iter::from_fn(|| self.socket.recv_from(&mut buffer).ok()).count()
    }
}

/// The resident memory of process `pid` [kB].
fn rss_kb(pid: i32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let line = status.lines().find(|l| l.starts_with("VmRSS:")).unwrap();
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

/// Issue 29: any UDP sender diverted the set-points (750 of the bridge's SET_ATTITUDE_TARGETs
/// went to a 50 Hz spoofer) and its telemetry was flown and learned; a COMMAND_LONG flood grew
/// the bridge from 9.7 MB to 140 MB. Now a stranger gets nothing, its telemetry is dropped and
/// counted by sender, the iteration it disturbed is not learned from and is flown again, and a
/// flood leaves the bridge's memory where it was.
#[test]
fn a_spoofer_and_a_flood_get_nothing_and_are_not_learned_from() {
    use mavlink::dialects::common::*;
    let sandbox = Sandbox::new("mavlink-spoof");
    let port = free_port();
    let sim = start_sim(&sandbox, port, &[]);
    let json = sandbox.dir.join("summary.json");
    let run = start_short_flight(&sandbox, port, &["--summary-json", json.to_str().unwrap()]);
    run.wait_for_line("[plant] at the start of iteration 1", Duration::from_secs(120));
    sandbox.wait_for_state(1, 100, Duration::from_secs(30));
    let plant = run.child_pid("plant").expect("the launcher names the plant");
    let rss_before = rss_kb(plant);
    let mut stranger = Stranger::new(port);
    let heartbeat = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 6 << 16,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    });
    let spoofed = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
        time_boot_ms: 0,
        x: 0.0,
        y: 0.0,
        z: -200.0,
        vx: 0.0,
        vy: 0.0,
        vz: 7.4,
    });
    let flood = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command: MavCmd::MAV_CMD_DO_SET_MODE,
        target_system: 245,
        target_component: 191,
        param2: 4.0,
        ..COMMAND_LONG_DATA::default()
    });
    // 2 s at 50 Hz of spoofed telemetry, with 40 COMMAND_LONGs after each: 2000 Hz of flood.
    for _ in 0..100 {
        stranger.send(&heartbeat);
        stranger.send(&spoofed);
        for _ in 0..40 {
            stranger.send(&flood);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let rss_after = rss_kb(plant);
    let run = run.wait(Duration::from_secs(240));
    stop_sim(sim);
    assert_eq!(run.code, Some(0), "{}", run.log());
    assert_eq!(stranger.received(), 0, "the bridge sent to the stranger:\n{}", run.log());
    let log = run.stderr.join("\n");
    assert!(log.contains("dropping messages from 127.0.0.1:"), "the stranger is named:\n{}", run.log());
    assert!(log.contains("messages not from the vehicle"), "and counted at the end:\n{}", run.log());
    assert!(
        rss_after < 20 * 1024 && rss_after < rss_before + 4 * 1024,
        "the bridge grew from {rss_before} kB to {rss_after} kB under the flood"
    );
    let summary = read_json(&json);
    let learned = summary["iterations"].as_array().unwrap();
    assert_eq!(learned.len(), 3, "three iterations learned from:\n{}", run.log());
    let again = summary["not_learned"].as_array().unwrap();
    assert!(
        again
            .iter()
            .any(|n| n["iteration"] == 1 && n["flaws"].as_str().unwrap().contains("untrusted traffic")),
        "iteration 1 is flown again: {summary}"
    );
    // No spoofed position was flown: the landing's first 8 s stay between 120 and 112 m up.
    let states =
        rlilc_recorder::read::Recording::read(&sandbox.dir.join(find_run_dir(&sandbox)).join("run.mcap"))
            .unwrap()
            .decode::<rlilc_contract::wire::State>()
            .unwrap();
    let highest = states.iter().map(|s| -s.value.measured_position_m[2]).fold(0.0, f64::max);
    assert!(highest < 125.0, "a spoofed altitude was flown: {highest} m");
}

/// The run directory the sandbox's launch made.
fn find_run_dir(sandbox: &Sandbox) -> std::path::PathBuf {
    std::fs::read_dir(&sandbox.dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.join("run.mcap").exists())
        .expect("a run directory with a recording")
}

/// Issue 29: SIGTERM while waiting for a heartbeat exited 1; its help says 0.
#[test]
fn a_stop_while_waiting_for_the_vehicle_exits_0() {
    let sandbox = Sandbox::new("mavlink-wait-stop");
    let port = free_port();
    let mut bridge = Command::new(env!("CARGO_BIN_EXE_rlilc-bridge-mavlink"));
    bridge
        .args(["--domain", &sandbox.domain, "--clock", "realtime"])
        .args(["--connect", &format!("udpin:127.0.0.1:{port}"), "--heartbeat-timeout", "60"])
        .current_dir(&sandbox.dir);
    let waiting = Running::start(bridge);
    waiting.wait_for_line("waiting for a vehicle's heartbeat", Duration::from_secs(30));
    kill(waiting.pid(), libc::SIGTERM);
    let stopped = waiting.wait(Duration::from_secs(30));
    assert_eq!(stopped.code, Some(0), "{}", stopped.log());
    assert!(stopped.stderr.iter().any(|l| l.contains("stopped while waiting")), "{}", stopped.log());
}

/// MAVLink 2 signing: a vehicle and a bridge with one key fly; a bridge with another key takes
/// no vehicle at all, and says why.
#[test]
fn a_signed_link_flies_and_a_wrong_key_finds_no_vehicle() {
    use std::os::unix::fs::PermissionsExt as _;
    let sandbox = Sandbox::new("mavlink-signing");
    let key = |name: &str, hex: &str| {
        let path = sandbox.file(name, hex);
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
        path
    };
    let right = key("right.key", &"5a".repeat(32));
    let wrong = key("wrong.key", &"a5".repeat(32));
    let port = free_port();
    let sim = start_sim(&sandbox, port, &["--signing-key", right.to_str().unwrap()]);
    let mut bridge = Command::new(env!("CARGO_BIN_EXE_rlilc-bridge-mavlink"));
    bridge
        .args(["--domain", &sandbox.domain, "--clock", "realtime"])
        .args(["--connect", &format!("udpin:127.0.0.1:{port}"), "--heartbeat-timeout", "3"])
        .arg("--signing-key")
        .arg(&wrong)
        .current_dir(&sandbox.dir);
    let refused = Running::start(bridge).wait(Duration::from_secs(30));
    assert_eq!(refused.code, Some(1), "{}", refused.log());
    assert!(
        refused.stderr.iter().any(|l| l.contains("only a vehicle signing with that key counts")),
        "{}",
        refused.log()
    );
    let json = sandbox.dir.join("summary.json");
    let signed = format!("--plant-arg=--signing-key={}", right.display());
    let one = sandbox.file(
        "one.toml",
        "[run]\niterations = 1\n[trajectory]\nduration_s = 4.0\n[timing]\nclock = \"realtime\"\n",
    );
    let bridge = bridge_args(port);
    let mut args =
        launch_args(one.to_str().unwrap(), &bridge, &[&signed, "--summary-json", json.to_str().unwrap()]);
    args.extend(["--ready-timeout", "60"]);
    let run = sandbox.start_launch(&args).wait(Duration::from_secs(120));
    stop_sim(sim);
    assert_eq!(run.code, Some(0), "{}", run.log());
    assert!(run.stderr.iter().any(|l| l.contains("MAVLink 2 signing")), "{}", run.log());
    assert_eq!(read_json(&json)["iterations"].as_array().unwrap().len(), 1);
}

/// Issue 29 item 5, for every plant (here the direct one): after a controller stall the plant
/// flew its failsafe; that iteration was learned (4.07 m s next, against 0.23). Now it is not
/// learned from, it is flown again, and the summary counts it.
#[test]
fn a_controller_stall_is_not_learned_from_and_is_flown_again() {
    let sandbox = Sandbox::new("stall-not-learned");
    let scenario = sandbox.file(
        "short.toml",
        "[run]\niterations = 3\n[trajectory]\nduration_s = 4.0\n[timing]\nclock = \"realtime\"\n",
    );
    let json = sandbox.dir.join("summary.json");
    let running = sandbox.start_launch(&[
        "--no-learner",
        "--no-recorder",
        "--scenario",
        scenario.to_str().unwrap(),
        "--summary-json",
        json.to_str().unwrap(),
    ]);
    running.wait_for_line("[plant] flying from iteration 0", Duration::from_secs(60));
    sandbox.wait_for_state(1, 100, Duration::from_secs(60));
    let controller = running.child_pid("controller").expect("the controller is named");
    kill(controller, libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(500));
    kill(controller, libc::SIGCONT);
    let run = running.wait(Duration::from_secs(120));
    assert_eq!(run.code, Some(0), "{}", run.log());
    assert!(
        run.stderr.iter().any(|l| l.contains("NOT LEARNED (failsafe") && l.contains("flown again")),
        "{}",
        run.log()
    );
    let summary = read_json(&json);
    let learned: Vec<u64> =
        summary["iterations"].as_array().unwrap().iter().map(|r| r["iteration"].as_u64().unwrap()).collect();
    assert_eq!(learned, [0, 1, 2], "{summary}");
    // A busy machine may add an iteration with stale commands; the stalled one is always there.
    let again = summary["not_learned"].as_array().unwrap();
    assert!(
        again.iter().any(|n| n["iteration"] == 1 && n["flaws"].as_str().unwrap().contains("failsafe")),
        "{summary}"
    );
    assert!(
        run.stdout.contains("flown again, not learned from:") && run.stdout.contains("1 (failsafe"),
        "{}",
        run.stdout
    );
}

/// The processes whose command line names `needle` (the sandbox's domain) and still run.
fn processes_naming(needle: &str) -> Vec<String> {
    std::fs::read_dir("/proc")
        .unwrap()
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<i32>().ok())
        .filter(|&pid| alive(pid))
        .filter_map(|pid| {
            let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).ok()?;
            let cmdline = String::from_utf8_lossy(&cmdline).replace('\0', " ");
            cmdline.contains(needle).then(|| format!("{pid}: {cmdline}"))
        })
        .collect()
}

/// Issue 29 item 4: a plant wrapper that does not `exec` left the bridge streaming to a vehicle
/// in OFFBOARD after the launch had stopped the wrapper and reported exit 0. The launcher stops
/// the whole process group: the bridge gets the stop too, holds the vehicle, and is gone.
#[test]
fn a_plant_wrapper_that_does_not_exec_leaves_no_bridge_behind() {
    use std::os::unix::fs::PermissionsExt as _;
    let sandbox = Sandbox::new("mavlink-wrapper");
    let port = free_port();
    let sim = start_sim(&sandbox, port, &[]);
    let wrapper = sandbox.file(
        "bridge.sh",
        &format!(
            "#!/bin/sh\n{} \"$@\"\necho the wrapper is done >&2\n",
            env!("CARGO_BIN_EXE_rlilc-bridge-mavlink")
        ),
    );
    std::fs::set_permissions(&wrapper, std::fs::Permissions::from_mode(0o755)).unwrap();
    let one = sandbox.file(
        "one.toml",
        "[run]\niterations = 1\n[trajectory]\nduration_s = 4.0\n[timing]\nclock = \"realtime\"\n",
    );
    let connect = format!("--plant-arg=--connect=udpin:127.0.0.1:{port}");
    let run = sandbox
        .start_launch(&[
            "--scenario",
            one.to_str().unwrap(),
            "--plant-exe",
            wrapper.to_str().unwrap(),
            &connect,
            "--plant-arg=--settle-time=0.3",
            "--plant-arg=--settle-tolerance=0.2",
            "--no-learner",
            "--ready-timeout",
            "60",
        ])
        .wait(Duration::from_secs(120));
    assert_eq!(run.code, Some(0), "{}", run.log());
    let left = processes_naming(&sandbox.domain);
    let sim = stop_sim(sim);
    assert!(left.is_empty(), "left running after the launch: {left:?}\n{}", run.log());
    assert!(
        run.stderr.iter().any(|l| l.contains("vehicle in Hold mode")),
        "the bridge itself was stopped, and held the vehicle:\n{}",
        run.log()
    );
    assert!(sim.stderr.iter().any(|l| l.contains("Offboard -> Hold")), "{}", sim.stderr.join("\n"));
}
