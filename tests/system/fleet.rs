//! Several vehicles in one launch (`--vehicles`, `[fleet]`), and launches of different vehicles
//! in one domain.

use crate::util::*;
use std::time::Duration;

/// A fleet's live learner flies one candidate per vehicle at once, and learns what the twin
/// learns for the same seed: every evaluation draws its own noise, wherever it flies. The learned
/// gains are deployed to every vehicle.
#[test]
fn a_fleet_learns_live_what_the_twin_learns() {
    let sandbox = Sandbox::new("fleet-learning");
    // The small learning problem, 2 iterations of 4 s per evaluation.
    let text = format!(
        "[trajectory]\nduration_s = 4.0\n[fleet]\nvehicles = 3\n{SMALL_LEARNING}iterations_per_evaluation = 2\n"
    );
    let scenario = sandbox.file("fleet.toml", &text);
    let scenario = scenario.to_str().unwrap();
    let (live_dir, twin_dir) = (sandbox.dir.join("live"), sandbox.dir.join("twin"));
    let json = sandbox.dir.join("summary.json");
    let run = sandbox.launch(&[
        "--scenario",
        scenario,
        "--learner-env",
        "live",
        "--iterations",
        "2",
        "--no-recorder",
        "--run-dir",
        live_dir.to_str().unwrap(),
        "--summary-json",
        json.to_str().unwrap(),
    ]);
    assert_eq!(run.code, Some(0), "{}", run.log());
    assert!(run.stderr.iter().any(|l| l.contains("live environment (3 at once)")), "{}", run.log());
    let twin = output(&mut sandbox.command(
        "learner",
        &["--scenario", scenario, "--threads", "1", "--out", twin_dir.to_str().unwrap()],
    ));
    assert!(twin.status.success(), "{}", String::from_utf8_lossy(&twin.stderr));

    let read = |dir: &std::path::Path, name: &str| std::fs::read_to_string(dir.join(name)).unwrap();
    for file in ["q-table.csv", "grid.csv", "learned-gains.toml"] {
        assert_eq!(
            read(&live_dir, file),
            read(&twin_dir, file),
            "{file}: the live fleet learned what the twin did"
        );
    }
    // The same evaluations, flown on more than one vehicle (the vehicle and iteration columns,
    // 7 and 8, say where; the twin's are empty).
    let rows = |dir: &std::path::Path| -> Vec<Vec<String>> {
        read(dir, "evaluations.csv")
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(str::to_string).collect())
            .collect()
    };
    let (live, twin) = (rows(&live_dir), rows(&twin_dir));
    assert_eq!(live.len(), twin.len());
    let without_place = |r: &[String]| [&r[..7], &r[9..]].concat();
    for (l, t) in live.iter().zip(&twin) {
        assert_eq!(without_place(l), without_place(t));
        assert!(t[7].is_empty() && !l[7].is_empty(), "{l:?}");
    }
    let mut flew: Vec<&str> = live.iter().filter(|r| r[6] == "0").map(|r| r[7].as_str()).collect();
    flew.sort();
    flew.dedup();
    assert!(flew.len() > 1, "evaluations spread over the fleet: {flew:?}");

    let summary = read_json(&json);
    let learned = &summary["vehicles"][0]["learned"];
    assert!(learned["kp"].is_f64(), "{summary}");
    for v in summary["vehicles"].as_array().unwrap() {
        // The run's 2 iterations after the evaluations flown on it.
        let iterations = v["iterations"].as_array().unwrap();
        for it in &iterations[iterations.len() - 2..] {
            assert_eq!(
                (&it["kp"], &it["kd"]),
                (&learned["kp"], &learned["kd"]),
                "{}: deployed",
                v["vehicle"]
            );
        }
    }
}

/// Three vehicles in one lockstep launch: a plant and a controller each, per-vehicle seeds and
/// changes, a summary row per vehicle and one recording that holds every vehicle's channels.
/// Vehicle 1 without changes is exactly the single-vehicle run of the same scenario.
#[test]
fn three_vehicles_fly_in_one_lockstep_launch_into_one_recording() {
    let sandbox = Sandbox::new("fleet-three");
    let scenario = sandbox.file(
        "fleet.toml",
        "[trajectory]\nduration_s = 4.0\n[fleet]\nvehicles = 3\n\
         [[fleet.vehicle]]\n[[fleet.vehicle]]\nvehicle = { mass_kg = 0.55 }\n",
    );
    let scenario = scenario.to_str().unwrap();
    let run_dir = sandbox.dir.join("fleet");
    let (run, json) = sandbox.fly(2, &["--scenario", scenario, "--run-dir", run_dir.to_str().unwrap()]);
    assert_eq!(run.code, Some(0), "{}", run.log());
    let summary = read_json(&json);
    let vehicles = summary["vehicles"].as_array().unwrap_or_else(|| panic!("a fleet summary: {summary}"));
    let ids: Vec<&str> = vehicles.iter().map(|v| v["vehicle"].as_str().unwrap()).collect();
    assert_eq!(ids, ["quad0", "quad1", "quad2"]);
    let seeds: Vec<u64> = vehicles.iter().map(|v| v["seed"].as_u64().unwrap()).collect();
    assert_eq!(seeds, [1, 2, 3]);
    let errors = |v: &serde_json::Value| -> Vec<f64> {
        v["iterations"].as_array().unwrap().iter().map(|r| r["total_error_m_s"].as_f64().unwrap()).collect()
    };
    for v in vehicles {
        assert_eq!(errors(v).len(), 2, "{}: {v}", v["vehicle"]);
    }
    // The heavier vehicle starts further off (its thrust bias is the same).
    assert!(errors(&vehicles[1])[0] > 1.5 * errors(&vehicles[0])[0], "{summary}");
    for line in ["quad0", "quad1", "quad2", "a fleet of 3 vehicles"] {
        assert!(run.stdout.contains(line), "the summary has a row per vehicle:\n{}", run.log());
    }
    // Each vehicle's processes name it in their status lines.
    for vehicle in ["quad0", "quad1", "quad2"] {
        for role in ["plant", "controller"] {
            let tag = format!("[{role} {vehicle}] ");
            assert!(run.stderr.iter().any(|l| l.starts_with(&tag)), "no {tag:?} line:\n{}", run.log());
        }
    }

    // One recording, every vehicle in it, each reported as if recorded alone.
    let recording = run_dir.join("run.mcap");
    for vehicle in ["quad0", "quad1", "quad2"] {
        let out = sandbox.dir.join(format!("report-{vehicle}"));
        let report = output(std::process::Command::new(rlilc()).args([
            "report",
            recording.to_str().unwrap(),
            "--vehicle",
            vehicle,
            "--out",
            out.to_str().unwrap(),
        ]));
        let text = String::from_utf8_lossy(&report.stdout);
        assert!(report.status.success(), "{vehicle}: {report:?}");
        let channel = |name: &str| -> Vec<String> {
            let line =
                text.lines().find(|l| l.trim_start().starts_with(name)).unwrap_or_else(|| panic!("{text}"));
            line.split_whitespace().map(str::to_string).collect()
        };
        // 2 iterations of 401 samples (and the plant's states between them), no gap.
        let states = channel("/state");
        assert!(states[1].parse::<u32>().unwrap() >= 802 && states[2] == "0", "{vehicle}:\n{text}");
        assert_eq!(channel("/iteration_report")[1..3], ["2", "0"], "{vehicle}:\n{text}");
        assert!(text.contains("the recorder counted 0 gaps"), "{vehicle}:\n{text}");
    }
    let unknown = output(std::process::Command::new(rlilc()).args([
        "report",
        recording.to_str().unwrap(),
        "--vehicle",
        "quad9",
    ]));
    let said = String::from_utf8_lossy(&unknown.stderr);
    assert!(unknown.status.code() == Some(2) && said.contains("quad0, quad1, quad2"), "{unknown:?}");

    // Vehicle 1 is the single-vehicle run, bit for bit.
    let single_dir = sandbox.dir.join("single");
    let single_json = sandbox.dir.join("single.json");
    let single = sandbox.launch(&[
        "--no-learner",
        "--no-recorder",
        "--iterations",
        "2",
        "--vehicles",
        "1",
        "--scenario",
        scenario,
        "--run-dir",
        single_dir.to_str().unwrap(),
        "--summary-json",
        single_json.to_str().unwrap(),
    ]);
    assert_eq!(single.code, Some(0), "{}", single.log());
    assert_eq!(errors(&read_json(&single_json)), errors(&vehicles[0]));
}

/// The busy check is per vehicle: a fleet that would fly a vehicle another launch flies is
/// refused before it starts anything, naming the vehicle.
#[test]
fn a_fleet_is_refused_when_one_of_its_vehicles_is_flying() {
    let sandbox = Sandbox::new("fleet-busy");
    let first = sandbox.start_launch(&[
        "--no-learner",
        "--no-recorder",
        "--clock",
        "realtime",
        "--realtime-priority",
        "0",
        "--iterations",
        "1",
        "--vehicle",
        "quad1",
    ]);
    first.wait_for_line("[plant] flying", Duration::from_secs(60));
    let fleet = sandbox.launch(&["--no-learner", "--no-recorder", "--vehicles", "2", "--iterations", "1"]);
    kill(first.pid(), libc::SIGINT);
    let first = first.wait(Duration::from_secs(60));
    assert_ne!(fleet.code, Some(0), "{}", fleet.log());
    assert!(fleet.log().contains("another pipeline is running for vehicle \"quad1\""), "{}", fleet.log());
    assert!(!fleet.log().contains("[launch] started"), "nothing started:\n{}", fleet.log());
    assert!(first.code.is_some(), "{}", first.log());
}
