//! Fault injection: over several cycles in one domain, SIGKILL or SIGSTOP one process of a
//! running lockstep pipeline at a random moment, and check after each that it ended safely and
//! said why: the plant flew its failsafe where it should, the launcher named the fault, nothing
//! was left running, the recording reads back, a resumed run gives the uninterrupted result, and
//! the next launch in the domain works.
//!
//! The short variant runs in CI (one cycle of each fault). The long one is the same test with
//! more cycles: `RLILC_FAULT_CYCLES=60 cargo test --release --test system faults -- --nocapture`
//! (`RLILC_FAULT_SEED` picks other moments).

use crate::util::*;
use rlilc_contract::config::Scenario;
use rlilc_contract::metrics::MetricDetail;
use rlilc_contract::random::SplitMix64;
use rlilc_recorder::read::Recording;
use std::time::Duration;

/// What is done to which process.
#[derive(Debug, Clone, Copy)]
enum Fault {
    Kill(&'static str),
    /// Stop for this long, then continue.
    Stop(&'static str, Duration),
}

const FAULTS: [Fault; 6] = [
    Fault::Kill("controller"),
    Fault::Kill("plant"),
    Fault::Kill("recorder"),
    Fault::Stop("controller", Duration::from_millis(1500)),
    Fault::Stop("plant", Duration::from_millis(1000)),
    Fault::Stop("recorder", Duration::from_millis(1000)),
];

/// Iterations of each cycle's flight: long enough (some 2 s in lockstep) to be hit in flight.
const ITERATIONS: u32 = 60;

#[test]
fn faults_end_safely_and_say_why() {
    let cycles =
        std::env::var("RLILC_FAULT_CYCLES").ok().and_then(|c| c.parse().ok()).unwrap_or(FAULTS.len());
    let seed = std::env::var("RLILC_FAULT_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(1);
    let mut rng = SplitMix64::new(seed);
    let sandbox = Sandbox::new("faults");
    let uninterrupted: Vec<f64> = rlilc_twin::Twin::new(&Scenario::default(), MetricDetail::Basic)
        .fly(ITERATIONS)
        .iter()
        .map(|r| r.total_error_m_s)
        .collect();
    for cycle in 0..cycles {
        let fault = FAULTS[cycle % FAULTS.len()];
        // Somewhere in iterations 3 to 32 of the 60 (a random sample of a 6001-sample iteration).
        let (iteration, sample) = (3 + rng.below(30) as u32, rng.below(6000) as u32);
        eprintln!("cycle {cycle}: {fault:?} at iteration {iteration}, sample {sample}");
        let run_dir = sandbox.dir.join(format!("cycle{cycle}"));
        let json = sandbox.dir.join(format!("cycle{cycle}.json"));
        let iterations = ITERATIONS.to_string();
        let args = [
            "--no-learner",
            "--iterations",
            &iterations,
            "--run-dir",
            run_dir.to_str().unwrap(),
            "--summary-json",
            json.to_str().unwrap(),
        ];
        let running = sandbox.start_launch(&args);
        running.wait_for_line("[plant] flying from iteration 0", Duration::from_secs(60));
        sandbox.wait_for_state(iteration, sample, Duration::from_secs(60));
        let roles = ["recorder", "plant", "controller"];
        let pids: Vec<i32> = roles.iter().map(|r| running.child_pid(r).expect("every child named")).collect();
        let pid_of = |role: &str| pids[roles.iter().position(|r| *r == role).unwrap()];
        match fault {
            Fault::Kill(role) => kill(pid_of(role), libc::SIGKILL),
            Fault::Stop(role, pause) => {
                kill(pid_of(role), libc::SIGSTOP);
                std::thread::sleep(pause);
                kill(pid_of(role), libc::SIGCONT);
            }
        }
        let run = running.wait(Duration::from_secs(180));
        for (role, pid) in roles.iter().zip(&pids) {
            assert!(
                !alive(*pid),
                "cycle {cycle}: the {role} (pid {pid}) outlived the launcher:\n{}",
                run.log()
            );
        }
        let has = |needle: &str| run.stderr.iter().any(|l| l.contains(needle));
        let summary = read_json(&json);
        match fault {
            Fault::Kill("controller") => {
                assert_eq!(run.code, Some(3), "cycle {cycle}:\n{}", run.log());
                assert!(
                    has("controller (pid") && has("SIGKILL"),
                    "the launcher names the fault:\n{}",
                    run.log()
                );
                assert!(has("FAILSAFE engaged"), "the plant flies its failsafe:\n{}", run.log());
                assert!(
                    run.stdout.contains("FAILED: the controller (pid"),
                    "the summary says the run failed:\n{}",
                    run.log()
                );
                assert_eq!(summary["status"], "failed", "{summary}");
                // Resumed, the run ends as the uninterrupted one would have.
                let resumed_json = sandbox.dir.join(format!("cycle{cycle}-resumed.json"));
                let mut again = args.to_vec();
                again[6] = resumed_json.to_str().unwrap();
                again.push("--resume");
                let resumed = sandbox.launch(&again);
                assert_eq!(resumed.code, Some(0), "cycle {cycle}: resume:\n{}", resumed.log());
                let s = read_json(&resumed_json);
                let flown: Vec<f64> = s["iterations"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|i| i["total_error_m_s"].as_f64().unwrap())
                    .collect();
                let from = s["iterations"][0]["iteration"].as_u64().unwrap() as usize;
                assert_eq!(flown, uninterrupted[from..].to_vec(), "cycle {cycle}: resumed from {from}");
            }
            Fault::Kill(role) => {
                assert_eq!(run.code, Some(3), "cycle {cycle}:\n{}", run.log());
                assert!(
                    has(&format!("{role} (pid")) && has("SIGKILL"),
                    "the launcher names the fault:\n{}",
                    run.log()
                );
                if role == "recorder" {
                    assert!(
                        has("[controller] run complete"),
                        "the flight goes on without its recorder:\n{}",
                        run.log()
                    );
                }
            }
            Fault::Stop(role, _) => {
                assert_eq!(run.code, Some(0), "cycle {cycle}: a stopped {role} resumes:\n{}", run.log());
                assert_eq!(summary["iterations"].as_array().unwrap().len(), ITERATIONS as usize);
                if role == "controller" {
                    // Stopped for longer than timing.lockstep_timeout_s: the plant held it.
                    assert!(summary["failsafe_entries"].as_u64().unwrap() >= 1, "{}", run.log());
                }
            }
        }
        // Whatever happened, the recording reads back, its states without a gap.
        let rec = Recording::read(&run_dir.join("run.mcap")).unwrap();
        let seqs: Vec<u64> =
            rec.decode::<rlilc_contract::wire::State>().unwrap().iter().map(|s| s.value.seq).collect();
        assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1), "cycle {cycle}: states recorded without a gap");
    }
    // The domain is clean for the next launch.
    let last = sandbox.launch(&["--no-learner", "--no-recorder", "--iterations", "1"]);
    assert_eq!(last.code, Some(0), "{}", last.log());
}

/// Realtime: a stopped controller costs a deadline miss for every period without its command,
/// and a stopped plant counts the ticks it slept through (not one miss, not none).
#[test]
fn realtime_stops_are_counted_period_by_period() {
    let sandbox = Sandbox::new("rt-stops");
    let scenario =
        sandbox.file("short.toml", "[trajectory]\nduration_s = 4.0\n[timing]\nclock = \"realtime\"\n");
    for role in ["controller", "plant"] {
        let json = sandbox.dir.join(format!("{role}.json"));
        let run_dir = sandbox.dir.join(role);
        let running = sandbox.start_launch(&[
            "--no-learner",
            "--no-recorder",
            "--iterations",
            "1",
            "--scenario",
            scenario.to_str().unwrap(),
            "--run-dir",
            run_dir.to_str().unwrap(),
            "--summary-json",
            json.to_str().unwrap(),
        ]);
        running.wait_for_line("[plant] flying from iteration 0", Duration::from_secs(60));
        sandbox.wait_for_state(0, 50, Duration::from_secs(30));
        let pid = running.child_pid(role).expect("child named");
        kill(pid, libc::SIGSTOP);
        std::thread::sleep(Duration::from_secs(1));
        kill(pid, libc::SIGCONT);
        let run = running.wait(Duration::from_secs(120));
        assert_eq!(run.code, Some(0), "a stopped {role} resumes:\n{}", run.log());
        let summary = read_json(&json);
        // 1 s is 100 periods; a slow machine only adds to it.
        let (key, at_least) = match role {
            "controller" => ("deadline_misses", 50),
            _ => ("missed_ticks", 50),
        };
        let counted = summary[key].as_u64().unwrap();
        assert!(counted >= at_least, "{role} stopped for 1 s: {key} = {counted}:\n{}", run.log());
        assert!(run.stdout.contains("ticks missed by the plant"), "{}", run.stdout);
        // What the host took is said beside them, one figure per CPU.
        let steal = summary["host_steal"].as_array().expect("a realtime summary has host_steal");
        assert!(!steal.is_empty(), "{summary}");
        assert!(steal.iter().all(|c| c["stolen_ms"].as_f64().is_some_and(|ms| ms >= 0.0)), "{summary}");
        assert!(run.stdout.contains("host steal"), "{}", run.stdout);
    }
}
