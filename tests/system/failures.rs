use crate::util::*;
use std::time::Duration;

/// SIGKILL the controller mid-flight: the plant flies its failsafe within five periods and says
/// so, the launcher names the dead child, exits non-zero and leaves no orphan, and the next launch
/// in the same domain succeeds.
#[test]
fn controller_killed_mid_flight() {
    let sandbox = Sandbox::new("kill-controller");
    let run_dir = sandbox.dir.join("run");
    let running = Running::start(sandbox.command(
        "launch",
        &["--no-learner", "--clock", "realtime", "--iterations", "1", "--run-dir", run_dir.to_str().unwrap()],
    ));
    running.wait_for_line("[plant] flying from iteration 0", Duration::from_secs(60));
    sandbox.wait_for_state(0, 50, Duration::from_secs(30));
    let controller = running.child_pid("controller").expect("controller pid");
    let plant = running.child_pid("plant").expect("plant pid");
    kill(controller, libc::SIGKILL);
    let run = running.wait(Duration::from_secs(60));
    assert_eq!(run.code, Some(3), "{}", run.log());
    assert!(
        run.stderr.iter().any(|l| l.contains("controller") && l.contains("SIGKILL")),
        "the launcher names the dead child and how it died:\n{}",
        run.log()
    );
    let failsafe = run
        .stderr
        .iter()
        .find(|l| l.contains("FAILSAFE engaged"))
        .unwrap_or_else(|| panic!("the plant says it is in failsafe:\n{}", run.log()));
    let number_after = |key: &str| -> i64 {
        let rest = &failsafe[failsafe.find(key).unwrap() + key.len()..];
        rest.split(|c: char| !c.is_ascii_digit() && c != '-').next().unwrap().parse().unwrap()
    };
    let (engaged, last) = (number_after("sample "), number_after("answered sample "));
    assert!(engaged - last <= 5, "failsafe {} periods after the last command: {failsafe}", engaged - last);
    assert!(!alive(plant), "the plant (pid {plant}) outlived the launcher");
    assert!(!alive(controller));
    // The recording holds the flight and the failsafe after it; replaying its commands (and the
    // plant's failsafe where it applied none) reproduces every realtime state exactly.
    let replay = output(std::process::Command::new(rlilc()).args([
        "replay",
        run_dir.join("run.mcap").to_str().unwrap(),
        "--out",
        sandbox.dir.join("replay").to_str().unwrap(),
    ]));
    let text = String::from_utf8_lossy(&replay.stdout);
    assert!(replay.status.success() && text.contains("bit for bit"), "{replay:?}");

    let again = sandbox.launch(&["--no-learner", "--iterations", "1"]);
    assert_eq!(again.code, Some(0), "a launch right after the crash works:\n{}", again.log());
}

/// A launch into a domain where a pipeline already runs is refused, naming it.
#[test]
fn second_launch_in_a_busy_domain_is_refused() {
    let sandbox = Sandbox::new("busy");
    let run_dir = sandbox.dir.join("first");
    let first = Running::start(sandbox.command(
        "launch",
        &["--no-learner", "--clock", "realtime", "--iterations", "1", "--run-dir", run_dir.to_str().unwrap()],
    ));
    first.wait_for_line("[plant] flying", Duration::from_secs(60));
    let second = sandbox.launch(&["--no-learner", "--iterations", "1"]);
    assert_eq!(second.code, Some(1), "{}", second.log());
    assert!(second.stderr.iter().any(|l| l.contains("another pipeline is running")), "{}", second.log());
    kill(first.pid(), libc::SIGINT);
    let first = first.wait(Duration::from_secs(30));
    assert_eq!(first.code, Some(130), "an interrupted launch exits 130:\n{}", first.log());
}

/// The busy check is per vehicle: a pipeline of another vehicle flies beside a running one in
/// the same domain, each on its own services (the same vehicle is refused, above).
#[test]
fn a_second_vehicle_flies_beside_the_first_in_one_domain() {
    let sandbox = Sandbox::new("two-vehicles");
    let scenario =
        sandbox.file("short.toml", "[trajectory]\nduration_s = 4.0\n[timing]\nclock = \"realtime\"\n");
    let start = |vehicle: &str| {
        let run_dir = sandbox.dir.join(vehicle);
        let json = sandbox.dir.join(format!("{vehicle}.json"));
        // Normal priority: two realtime pipelines at SCHED_FIFO pinned to the same two CPUs once
        // held the parallel suite up (this test timed out and a lockstep controller of another
        // test stalled for 18 s); what the busy check is tested for does not need it.
        let scenario = scenario.to_str().unwrap();
        let args = [
            "--no-learner",
            "--no-recorder",
            "--iterations",
            "2",
            "--realtime-priority",
            "0",
            "--scenario",
            scenario,
        ];
        let paths = [
            "--vehicle",
            vehicle,
            "--run-dir",
            run_dir.to_str().unwrap(),
            "--summary-json",
            json.to_str().unwrap(),
        ];
        (Running::start(sandbox.command("launch", &[&args[..], &paths[..]].concat())), json)
    };
    let (first, first_json) = start("alpha");
    first.wait_for_line("[plant] flying", Duration::from_secs(60));
    let (second, second_json) = start("beta");
    let (second, first) = (second.wait(Duration::from_secs(120)), first.wait(Duration::from_secs(120)));
    for (run, json, vehicle) in [(&first, &first_json, "alpha"), (&second, &second_json, "beta")] {
        assert_eq!(run.code, Some(0), "{vehicle}:\n{}", run.log());
        let summary = read_json(json);
        assert_eq!(summary["iterations"].as_array().map(Vec::len), Some(2), "{vehicle}: {summary}");
    }
}

/// In lockstep too, a controller that dies leaves the plant flying its failsafe: it engages after
/// `timing.lockstep_timeout_s` without a command, and the launcher's grace counts from there.
#[test]
fn controller_killed_in_lockstep_leaves_the_plant_in_failsafe() {
    let sandbox = Sandbox::new("kill-controller-lockstep");
    let running = sandbox.start_launch(&["--no-learner", "--no-recorder", "--iterations", "200"]);
    running.wait_for_line("[plant] flying from iteration 0", Duration::from_secs(60));
    sandbox.wait_for_state(0, 10, Duration::from_secs(30));
    kill(running.child_pid("controller").expect("controller pid"), libc::SIGKILL);
    let run = running.wait(Duration::from_secs(60));
    assert_eq!(run.code, Some(3), "{}", run.log());
    assert!(
        run.stderr.iter().any(|l| l.contains("FAILSAFE engaged")),
        "the plant flies its failsafe:\n{}",
        run.log()
    );
}

/// Another user reaches nothing of a running pipeline: iceoryx2 keeps a domain's files owner-only
/// (the trust model in ARCHITECTURE.md). Needs root to act as `nobody`; skipped otherwise.
#[test]
fn another_user_cannot_reach_the_pipeline() {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 || !std::path::Path::new("/usr/bin/setpriv").exists() {
        skip("root", "acting as another user needs root and /usr/bin/setpriv");
        return;
    }
    let sandbox = Sandbox::new("other-user");
    let plant = Running::start(sandbox.command("plant", &[]));
    plant.wait_for_line("[plant] up", Duration::from_secs(30));
    let as_nobody = |program: &str, args: &[&str]| {
        output(
            std::process::Command::new("/usr/bin/setpriv")
                .args(["--reuid=65534", "--regid=65534", "--clear-groups", program])
                .args(args),
        )
    };
    let check = as_nobody(rlilc(), &["plant-check", "--domain", &sandbox.domain, "--timeout", "2"]);
    let text =
        format!("{}{}", String::from_utf8_lossy(&check.stdout), String::from_utf8_lossy(&check.stderr));
    assert_eq!(check.status.code(), Some(1), "{text}");
    assert!(text.contains("create iceoryx2 node"), "{text}");
    let segments: Vec<_> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with(&sandbox.domain))
        .filter(|p| p.extension().is_some_and(|x| x == "data"))
        .collect();
    assert!(!segments.is_empty(), "the plant's data segments are in /dev/shm");
    for segment in segments {
        let read = as_nobody("/bin/cat", &[segment.to_str().unwrap()]);
        assert!(!read.status.success(), "nobody could read {}", segment.display());
    }
    kill(plant.pid(), libc::SIGTERM);
    assert_eq!(plant.wait(Duration::from_secs(10)).code, Some(0), "the plant flew on, undisturbed");
}

/// A learning state that cannot be written (a full disk, here a directory in the way) does not
/// stop the flight: the controller says so once and flies every iteration.
#[test]
fn a_state_file_that_cannot_be_written_does_not_stop_the_flight() {
    let sandbox = Sandbox::new("unwritable-state");
    let run_dir = sandbox.dir.join("run");
    std::fs::create_dir_all(run_dir.join("controller-state.tmp")).unwrap();
    let (run, json) = sandbox.fly(3, &["--no-recorder", "--run-dir", run_dir.to_str().unwrap()]);
    assert_eq!(run.code, Some(0), "{}", run.log());
    assert_eq!(read_json(&json)["iterations"].as_array().unwrap().len(), 3);
    let said = run.stderr.iter().filter(|l| l.contains("cannot save the learning state")).count();
    assert_eq!(said, 1, "said once:\n{}", run.log());
}

/// Issue 28's takeover: a second process of the same user opens the plant's `reset` service as
/// another client while a launch flies, asks for a reset naming its own command publisher as the
/// commander, and then commands the vehicle to cut its thrust. The plant refuses the reset
/// (it carries no commander key) and ignores the commands; the vehicle flies its normal error;
/// the launch ends FAILED with exit 3, naming the refused reset and the ignored commands.
#[test]
fn a_stranger_cannot_take_the_vehicle_over_through_reset() {
    use rlilc_contract::random::NoiseKey;
    use rlilc_contract::services::{Depth, Endpoint, Services};
    use rlilc_contract::wire::{Command, ResetRequest, port_id_halves, state_flags};
    use std::time::Instant;
    let sandbox = Sandbox::new("takeover");
    let scenario =
        sandbox.file("short.toml", "[trajectory]\nduration_s = 8.0\n[timing]\nclock = \"realtime\"\n");
    let json = sandbox.dir.join("summary.json");
    let running = sandbox.start_launch(&[
        "--no-learner",
        "--iterations",
        "1",
        "--scenario",
        scenario.to_str().unwrap(),
        "--summary-json",
        json.to_str().unwrap(),
    ]);
    // Its node only once the launch is past its check for a busy domain, which would count it.
    running.wait_for_line("[plant] flying from iteration 0", Duration::from_secs(60));
    let endpoint = Endpoint { domain: sandbox.domain.clone(), vehicle: "quad0".into() };
    let node = endpoint.node("test-stranger").unwrap();
    let services = Services::open(&node, &endpoint).unwrap();
    let states = services.state.subscriber(Depth::Newest).unwrap();
    // The bid starts on an event, the first state of the flight, not after a sleep.
    let deadline = Instant::now() + Duration::from_secs(60);
    let first = loop {
        if let Some(s) = states.receive().unwrap()
            && s.flags & state_flags::IDLE == 0
        {
            break *s;
        }
        assert!(Instant::now() < deadline, "the flight did not start:\n{}", running.lines().join("\n"));
        std::thread::sleep(Duration::from_micros(200));
    };
    let commands = services.command.publisher().unwrap();
    let reset = services.reset.client().unwrap();
    let own = port_id_halves(commands.id().value());
    let request = ResetRequest::start(first.iteration, NoiseKey::of_run(1, 0), own);
    let pending = reset.loan_uninit().unwrap().write_payload(request).send().unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    let answer = loop {
        if let Some(r) = pending.receive().unwrap() {
            break *r;
        }
        assert!(Instant::now() < deadline, "no answer to the stranger's reset");
        std::thread::sleep(Duration::from_micros(200));
    };
    assert_eq!(answer.accepted, 0, "the stranger's reset was carried out: {answer:?}");
    // Then it commands the vehicle to fall, answering 50 states.
    let mut sent = 0;
    while sent < 50 && Instant::now() < deadline {
        let Some(s) = states.receive().unwrap() else {
            std::thread::sleep(Duration::from_micros(200));
            continue;
        };
        let now = rlilc_contract::clock::now_ns();
        let fall = Command {
            seq: sent + 1,
            state_seq: s.seq,
            state_published_ns: s.published_ns,
            received_ns: now,
            published_ns: now,
            iteration: s.iteration,
            sample: s.sample,
            inputs: [0.0; 4],
            ..Command::default()
        };
        commands.send_copy(fall).unwrap();
        sent += 1;
    }
    let run = running.wait(Duration::from_secs(120));
    assert_eq!(run.code, Some(3), "{}", run.log());
    let log = run.log();
    assert!(log.contains("REFUSED reset request 1 from client"), "the plant says it refused:\n{log}");
    assert!(
        log.contains("FAILED") && log.contains("refused 1 reset request(s) on rlilc/v1/quad0/reset"),
        "the launch fails naming the refused reset:\n{log}"
    );
    assert!(log.contains("on rlilc/v1/quad0/command from another publisher"), "and the commands:\n{log}");
    let summary = read_json(&json);
    assert_eq!(summary["status"], "failed", "{summary}");
    assert_eq!(summary["refused_resets"], 1, "{summary}");
    let max_error = summary["iterations"][0]["max_error_m"].as_f64().unwrap();
    // The takeover on main dropped the vehicle 19.6 m; the controller's own flight stays within
    // its usual tracking error.
    assert!(max_error < 1.0, "max error {max_error} m: the vehicle was not flown by its controller");
}

/// Issue 28's blocked domain: iceoryx2 creates the domain's management file in /dev/shm with mode
/// 0666. After a launch it is owner-only, so another user cannot write into it; one that another
/// user planted (here with 16 random bytes, which stop every node with
/// UnableToGenerateUniqueNodeId) makes the launch refuse before it starts anything, naming the
/// file and what to do. Needs root and useradd, to act as another user; skipped otherwise.
#[test]
fn another_user_cannot_block_a_domain() {
    const USER: &str = "rlilc-test-other";
    // SAFETY: geteuid has no preconditions.
    let root = unsafe { libc::geteuid() } == 0;
    let tools = ["/usr/sbin/useradd", "/usr/sbin/runuser"].iter().all(|t| std::path::Path::new(t).exists());
    if !root || !tools {
        skip("root", "acting as another user needs root, useradd and runuser");
        return;
    }
    let exists = std::process::Command::new("id").arg(USER).output().is_ok_and(|o| o.status.success());
    if !exists {
        let made = output(std::process::Command::new("/usr/sbin/useradd").args([
            "--system",
            "--no-create-home",
            "--shell",
            "/usr/sbin/nologin",
            USER,
        ]));
        assert!(made.status.success() || made.status.code() == Some(9), "useradd: {made:?}");
    }
    let as_other = |script: &str| {
        output(
            std::process::Command::new("/usr/sbin/runuser").args(["-u", USER, "--", "/bin/sh", "-c", script]),
        )
    };
    let sandbox = Sandbox::new("blocked-domain");
    let scenario = sandbox.file("short.toml", "[trajectory]\nduration_s = 2.0\n");
    let (run, _) = sandbox.fly(1, &["--no-recorder", "--scenario", scenario.to_str().unwrap()]);
    assert_eq!(run.code, Some(0), "{}", run.log());
    let files =
        rlilc_contract::domain::management_files(std::path::Path::new("/dev/shm"), &sandbox.domain).unwrap();
    assert_eq!(files.len(), 1, "one management file of the domain: {files:?}");
    let file = &files[0];
    use std::os::unix::fs::MetadataExt;
    assert_eq!(std::fs::metadata(file).unwrap().mode() & 0o777, 0o600, "owner-only after a launch");
    let shown = file.to_str().unwrap();
    let write = as_other(&format!("printf 'xxxxxxxxxxxxxxxx' 1<> {shown}"));
    assert!(!write.status.success(), "{USER} wrote into {shown}");

    // Another user's file in its place, before the domain's next launch.
    std::fs::remove_file(file).unwrap();
    let planted = as_other(&format!("umask 077; head -c 16 /dev/urandom > {shown}"));
    assert!(planted.status.success(), "{planted:?}");
    let blocked = sandbox.launch(&["--no-learner", "--no-recorder", "--iterations", "1"]);
    let _ = std::fs::remove_file(file);
    assert_eq!(blocked.code, Some(1), "{}", blocked.log());
    let log = blocked.log();
    assert!(
        log.contains(shown) && log.contains("belongs to another user") && log.contains("--domain"),
        "the launch names the file and what to do:\n{log}"
    );
    assert!(!log.contains("[plant]") && !log.contains("[recorder]"), "nothing was started:\n{log}");
    assert!(!log.contains("create iceoryx2 node"), "not iceoryx2's bare error:\n{log}");
}
