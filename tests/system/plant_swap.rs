//! Swapping the plant: `rlilc plant-check` on the Rust plant, on deliberately broken ones and on
//! the Python plant; the Python plant flying the default run like the Rust one; replay.

use crate::util::*;
use rlilc_contract::services::{Depth, Endpoint, IpcContext, Services};
use rlilc_contract::wire::{Command, LoopStats, ResetRequest, State, port_id_halves, state_flags};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Cases the check judges (with --plant-exe; without, all but `stop`).
const CASES: usize = rlilc::plant_check::judge::CASE_IDS.len();

fn rust_plant() -> &'static str {
    env!("CARGO_BIN_EXE_rlilc-plant")
}

/// Runs `rlilc plant-check` in the sandbox; returns how it ended and its JSON verdicts.
fn plant_check(sandbox: &Sandbox, exe: &str, extra: &[&str]) -> (Finished, serde_json::Value) {
    let json = sandbox.dir.join(format!("check-{}.json", next_id()));
    let mut args = vec!["--plant-exe", exe, "--json", json.to_str().unwrap()];
    args.extend_from_slice(extra);
    let run = Running::start(sandbox.command("plant-check", &args)).wait(Duration::from_secs(120));
    let verdicts = if json.exists() { read_json(&json) } else { serde_json::Value::Null };
    (run, verdicts)
}

fn next_id() -> u32 {
    static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    N.fetch_add(1, std::sync::atomic::Ordering::SeqCst)
}

/// The ids of the cases with this verdict.
fn cases_with(verdicts: &serde_json::Value, verdict: &str) -> Vec<String> {
    verdicts["cases"]
        .as_array()
        .map(|cases| {
            cases
                .iter()
                .filter(|c| c["verdict"] == verdict)
                .map(|c| c["id"].as_str().unwrap().to_string())
                .collect()
        })
        .unwrap_or_default()
}

/// The clocks a system test checks a plant in, with the cases it leaves out: the latency bound
/// and realtime's period bounds are timing goals, which a test on a shared machine must not judge
/// (the tests run beside each other); `docs/BENCHMARKS.md` has them measured on an idle machine.
/// Every other case (lockstep's one state per command, realtime's hold, stale periods, failsafe,
/// resets on the tick) is judged.
const CLOCKS: [(&str, &[&str]); 2] =
    [("lockstep", &["--skip", "latency"]), ("realtime", &["--skip", "state-rate", "--skip", "latency"])];

#[test]
fn plant_check_passes_the_rust_plant_in_both_clocks() {
    let sandbox = Sandbox::new("check-rust");
    for (clock, skip) in CLOCKS {
        let mut args = vec!["--clock", clock];
        args.extend_from_slice(skip);
        let (run, verdicts) = plant_check(&sandbox, rust_plant(), &args);
        assert_eq!(run.code, Some(0), "{clock}: failed {:?}\n{}", cases_with(&verdicts, "FAIL"), run.log());
        assert_eq!(cases_with(&verdicts, "PASS").len(), CASES - skip.len() / 2, "{}", run.log());
    }
}

/// Without --plant-exe the check judges the plant already running in the domain (every case
/// but the stop, which only a plant the check started can be judged on; the latency bound is a
/// timing goal, and this plant is not pinned).
#[test]
fn plant_check_judges_a_running_plant() {
    let sandbox = Sandbox::new("check-running");
    let plant = Running::start(sandbox.command("plant", &[]));
    let run =
        Running::start(sandbox.command("plant-check", &["--skip", "latency"])).wait(Duration::from_secs(120));
    assert_eq!(run.code, Some(0), "{}", run.log());
    assert!(
        run.stdout.contains("the running plant")
            && run.stdout.contains(&format!("{} of {} cases passed", CASES - 2, CASES - 1)),
        "{}",
        run.log()
    );
    kill(plant.pid(), libc::SIGTERM);
    assert_eq!(plant.wait(Duration::from_secs(10)).code, Some(0));
}

/// The check can fail: each deliberately broken plant fails the case that names its fault.
#[test]
fn plant_check_fails_each_broken_plant_on_its_case() {
    let sandbox = Sandbox::new("check-broken");
    for (fault, expected) in [
        ("flip-thrust", vec!["thrust"]),
        ("no-failsafe", vec!["command-loss", "rejected"]),
        ("skip-seq", vec!["sequence"]),
    ] {
        let arg = format!("--plant-arg=--break-contract={fault}");
        let (run, verdicts) = plant_check(&sandbox, rust_plant(), &[&arg]);
        assert_eq!(run.code, Some(1), "{fault}:\n{}", run.log());
        let failed = cases_with(&verdicts, "FAIL");
        for case in &expected {
            assert!(
                failed.contains(&case.to_string()),
                "{fault} must fail {case}; failed {failed:?}\n{}",
                run.log()
            );
        }
        assert!(!failed.contains(&"services".to_string()), "{fault}: {failed:?}");
    }
}

#[test]
fn plant_check_refuses_bad_arguments_and_names_a_missing_plant() {
    let sandbox = Sandbox::new("check-args");
    let out = output(&mut sandbox.command("plant-check", &["--tolerance", "nan"]));
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("--tolerance"), "{out:?}");
    let out = output(&mut sandbox.command("plant-check", &["--timeout", "0.3"]));
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    assert!(String::from_utf8_lossy(&out.stdout).contains("is a plant running?"), "{out:?}");
}

/// A publisher that answers every state with NaN thrust drives the plant into its failsafe
/// within the contract's stale limit, each refusal counted and flagged, in both clocks.
#[test]
fn nan_commands_drive_the_plant_into_failsafe() {
    for clock in ["lockstep", "realtime"] {
        nan_commands_in(clock);
    }
}

fn nan_commands_in(clock: &str) {
    let sandbox = Sandbox::new(&format!("nan-{clock}"));
    let scenario = sandbox.file("scenario.toml", &format!("[timing]\nclock = \"{clock}\"\n"));
    let plant = Running::start(sandbox.command("plant", &["--scenario", scenario.to_str().unwrap()]));
    let endpoint = Endpoint { domain: sandbox.domain.clone(), vehicle: "quad0".into() };
    let node = endpoint.node("test-nan").unwrap();
    let services = Services::open(&node, &endpoint).unwrap();
    let states = services.state.subscriber(Depth::Every).unwrap();
    let stats = services.loop_stats.subscriber(Depth::Every).unwrap();
    let commands = services.command.publisher().unwrap();
    let reset = services.reset.client().unwrap();
    let wake_plant = services.wake_plant.notifier().unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    while services.state.publishers() == 0 {
        assert!(Instant::now() < deadline, "the plant did not come up:\n{}", plant.lines().join("\n"));
        std::thread::sleep(Duration::from_millis(5));
    }
    let next_state = || -> State {
        let deadline = Instant::now() + Duration::from_secs(5);
        loop {
            if let Some(s) = states.receive().ipc(|| "receive".into()).unwrap() {
                return *s;
            }
            assert!(Instant::now() < deadline, "no state");
            std::thread::sleep(Duration::from_micros(100));
        }
    };
    let ask = |request: ResetRequest| -> u64 {
        let pending = reset.loan_uninit().unwrap().write_payload(request).send().unwrap();
        wake_plant.notify().unwrap();
        let deadline = Instant::now() + Duration::from_secs(5);
        loop {
            if let Some(r) = pending.receive().unwrap() {
                return r.first_state_seq;
            }
            assert!(Instant::now() < deadline, "no answer to {request:?}");
            std::thread::sleep(Duration::from_micros(100));
        }
    };
    let commander = port_id_halves(commands.id().value());
    let noise = rlilc_contract::random::NoiseKey::of_run(rlilc_contract::config::Scenario::default().seed, 0);
    let first = ask(ResetRequest::start(0, noise, commander));
    let mut state = next_state();
    while state.seq < first {
        state = next_state();
    }
    // An answer sent after the plant's next tick (this thread stalled on a loaded machine: the
    // failsafe ticks every period, in lockstep too) cannot be flagged in that tick's state.
    let (mut sent, mut failsafe_after, mut flagged, mut late) = (0u64, None, 0, 0);
    for k in 0..40 {
        // NaN thrust answers the first 30 states, then valid hover commands.
        let thrust = if k < 30 { f64::NAN } else { 14.715 };
        sent += (k < 30) as u64;
        let now = rlilc_contract::clock::now_ns();
        let c = Command {
            seq: k + 1,
            state_seq: state.seq,
            state_published_ns: state.published_ns,
            received_ns: now,
            published_ns: now,
            inputs: [thrust, 0.0, 0.0, 0.0],
            ..Command::default()
        };
        commands.send_copy(c).unwrap();
        wake_plant.notify().unwrap();
        state = next_state();
        flagged += (k < 30 && state.flags & state_flags::COMMAND_REJECTED != 0) as u64;
        late += (k < 30 && state.published_ns < now) as u64;
        if failsafe_after.is_none() && state.flags & state_flags::FAILSAFE != 0 {
            failsafe_after = Some(k + 1);
            assert_eq!(state.stale_periods, 3, "{clock}: stale periods counted up to the failsafe");
        }
        if k == 32 {
            assert_eq!(
                state.flags & state_flags::FAILSAFE,
                0,
                "{clock}: released once valid commands returned"
            );
        }
    }
    // The third rejected answer engages the failsafe (timing.stale_command_periods = 3).
    assert_eq!(failsafe_after, Some(3), "{clock}: FAILSAFE after the contract's 3 stale periods");
    assert!(
        flagged <= sent && flagged + late >= sent && late < 10,
        "{clock}: every rejected command in time flagged in the state after it: {flagged} of {sent}, {late} late"
    );
    ask(ResetRequest::end_of_run(commander));
    let mut last: Option<LoopStats> = None;
    while let Some(s) = stats.receive().unwrap() {
        last = Some(*s);
    }
    let last = last.expect("loop stats at the end of the run");
    assert_eq!(last.rejected_commands, sent, "{clock}");
    assert_eq!(last.failsafe_entries, 1, "{clock}");
    // Rejected answers are counted as rejected, not as deadline misses (at most the 10 valid
    // ones could be late on a busy machine).
    assert!(last.deadline_misses < sent, "{clock}: {} deadline misses", last.deadline_misses);
    kill(plant.pid(), libc::SIGTERM);
    assert_eq!(plant.wait(Duration::from_secs(10)).code, Some(0), "{clock}");
}

/// The Python plant's interpreter and executable, or `None` (the test then says it is skipped)
/// when the environment `bridges/python/setup.sh` makes is not there. The tests never install it:
/// that needs PyPI, and `cargo test` stays off the network (`.ci/run` runs setup.sh first).
fn python_plant() -> Option<(PathBuf, PathBuf)> {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR"));
    // Where setup.sh puts it and rlilc-plant-py looks for it, unless RLILC_PYTHON says otherwise.
    let python = std::env::var_os("RLILC_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo.join("target/python-venv/bin/python"));
    let ready = std::process::Command::new(&python)
        .args(["-c", "import sys, iceoryx2, numpy; sys.exit(0 if sys.version_info >= (3, 11) else 1)"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ready {
        skip(
            "python",
            &format!(
                "no Python 3.11+ plant environment with iceoryx2 and numpy at {} (run bridges/python/setup.sh, \
                 or set RLILC_PYTHON)",
                python.display()
            ),
        );
        return None;
    }
    Some((python, repo.join("bridges/python/rlilc-plant-py")))
}

#[test]
fn python_bindings_lay_out_as_the_rust_wire_types() {
    let Some((python, _)) = python_plant() else { return };
    let json = output(std::process::Command::new(rlilc()).args(["contract", "export", "--json"]));
    assert!(json.status.success());
    let mut check = std::process::Command::new(python)
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("bridges/python/check_wire.py"))
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    use std::io::Write;
    check.stdin.take().unwrap().write_all(&json.stdout).unwrap();
    let out = check.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && text.contains("0 differences"), "{text}");
}

#[test]
fn plant_check_passes_the_python_plant() {
    let Some((python, exe)) = python_plant() else { return };
    let sandbox = Sandbox::new("check-python");
    for (clock, skip) in CLOCKS {
        let mut args = vec!["--plant-exe", exe.to_str().unwrap(), "--clock", clock];
        args.extend_from_slice(skip);
        let mut command = sandbox.command("plant-check", &args);
        command.env("RLILC_PYTHON", &python);
        let run = Running::start(command).wait(Duration::from_secs(120));
        assert_eq!(run.code, Some(0), "{clock}:\n{}", run.log());
        let passed = format!("{} of {CASES} cases passed", CASES - skip.len() / 2);
        assert!(run.stdout.contains(&passed), "{}", run.log());
    }
}

/// The default ILC run, ten lockstep iterations through the launcher: the Python plant's errors
/// equal the Rust plant's bit for bit (same model, same counter-based noise, the same libm).
#[test]
fn python_plant_flies_the_default_run_like_the_rust_plant() {
    let Some((python, exe)) = python_plant() else { return };
    let sandbox = Sandbox::new("python-run");
    let fly = |plant: Option<&Path>, name: &str| -> serde_json::Value {
        let json = sandbox.dir.join(format!("{name}.json"));
        let mut args = vec!["--no-learner", "--no-recorder", "--summary-json", json.to_str().unwrap()];
        if let Some(exe) = plant {
            args.extend(["--plant-exe", exe.to_str().unwrap()]);
        }
        let run_dir = sandbox.dir.join(name);
        args.extend(["--run-dir", run_dir.to_str().unwrap()]);
        let mut command = sandbox.command("launch", &args);
        command.env("RLILC_PYTHON", &python);
        let run = Running::start(command).wait(Duration::from_secs(180));
        assert_eq!(run.code, Some(0), "{name}:\n{}", run.log());
        read_json(&json)
    };
    let (py, rs) = (fly(Some(&exe), "python"), fly(None, "rust"));
    let metrics = |s: &serde_json::Value| -> Vec<(f64, f64, f64)> {
        s["iterations"]
            .as_array()
            .unwrap()
            .iter()
            .map(|i| {
                (
                    i["total_error_m_s"].as_f64().unwrap(),
                    i["rms_m"].as_f64().unwrap(),
                    i["max_error_m"].as_f64().unwrap(),
                )
            })
            .collect()
    };
    assert_eq!(metrics(&py).len(), 10);
    assert_eq!(metrics(&py), metrics(&rs), "per-iteration errors, Python plant vs Rust plant");
    let e = metrics(&py);
    assert!(e[9].0 < 0.01 * e[0].0, "it learns: {e:?}");
}

/// Replay feeds a run's recorded commands into the simulator and reproduces every state.
#[test]
fn replay_reproduces_a_simulated_run_exactly() {
    let sandbox = Sandbox::new("replay");
    let run_dir = sandbox.dir.join("run");
    let run = sandbox.launch(&["--no-learner", "--iterations", "2", "--run-dir", run_dir.to_str().unwrap()]);
    assert_eq!(run.code, Some(0), "{}", run.log());
    let recording = run_dir.join("run.mcap");
    let out_dir = sandbox.dir.join("replay");
    let replay_of = |extra: &[&str]| {
        output(
            std::process::Command::new(rlilc())
                .args(["replay", recording.to_str().unwrap(), "--out", out_dir.to_str().unwrap()])
                .args(extra),
        )
    };
    let replay = replay_of(&[]);
    let text = String::from_utf8_lossy(&replay.stdout);
    assert!(replay.status.success(), "{replay:?}");
    assert!(text.contains("2 flights") && text.contains("bit for bit"), "{text}");
    let summary = std::fs::read_to_string(out_dir.join("summary.csv")).unwrap();
    let rows: Vec<&str> = summary.lines().skip(1).collect();
    assert_eq!(rows.len(), 2 * 9, "{summary}");
    for row in rows {
        let f: Vec<&str> = row.split(',').collect();
        let zero = |x: &str| x.parse::<f64>().is_ok_and(|v| v == 0.0);
        assert!(zero(f[4]) && zero(f[5]) && f[6] == "true", "{row}");
    }
    for file in ["residuals.csv", "residual.png", "residual.svg"] {
        assert!(out_dir.join(file).metadata().unwrap().len() > 100, "{file}");
    }
    // The model alone (no disturbance) drifts from the recorded flight: the residual shows it.
    let off = replay_of(&["--noise", "off"]);
    assert!(String::from_utf8_lossy(&off.stdout).contains("noise off"), "{off:?}");
    assert!(!String::from_utf8_lossy(&off.stdout).contains("bit for bit"), "{off:?}");
}
