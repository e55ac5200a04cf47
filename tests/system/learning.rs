//! Learning across processes: the controller's saved feedforward, the learner's live
//! environment, deployment, refusals, and resuming a killed learner.

use crate::util::*;
use rlilc_contract::config::Scenario;
use rlilc_contract::metrics::MetricDetail;
use std::path::Path;
use std::time::Duration;

fn errors_of(summary: &serde_json::Value) -> Vec<f64> {
    summary["iterations"].as_array().unwrap().iter().map(|i| i["total_error_m_s"].as_f64().unwrap()).collect()
}

/// A controller killed mid-run and started again resumes from its saved feedforward: the
/// iterations it flies after the restart equal, bit for bit, those of an uninterrupted run.
#[test]
fn controller_restarted_mid_run_resumes_with_its_saved_feedforward() {
    let sandbox = Sandbox::new("resume-controller");
    let run_dir = sandbox.dir.join("run");
    let run_dir = run_dir.to_str().unwrap();
    let first = sandbox.start_launch(&["--no-learner", "--iterations", "40", "--run-dir", run_dir]);
    first.wait_for_line("[controller] iteration   2:", Duration::from_secs(120));
    kill(first.child_pid("controller").unwrap(), libc::SIGKILL);
    let first = first.wait(Duration::from_secs(60));
    assert_eq!(first.code, Some(3), "{}", first.log());

    let json = sandbox.dir.join("resumed.json");
    let resumed = sandbox.launch(&[
        "--no-learner",
        "--iterations",
        "40",
        "--run-dir",
        run_dir,
        "--resume",
        "--summary-json",
        json.to_str().unwrap(),
    ]);
    assert_eq!(resumed.code, Some(0), "{}", resumed.log());
    assert!(resumed.stderr.iter().any(|l| l.contains("resuming from")), "{}", resumed.log());
    let summary = read_json(&json);
    let from = summary["iterations"][0]["iteration"].as_u64().unwrap() as usize;
    assert!(from >= 3, "resumed at iteration {from}");
    let uninterrupted: Vec<f64> = rlilc_twin::Twin::new(&Scenario::default(), MetricDetail::Basic)
        .fly(40)
        .iter()
        .map(|r| r.total_error_m_s)
        .collect();
    assert_eq!(errors_of(&summary), uninterrupted[from..].to_vec());
}

/// The main job killed in flight and launched again with --resume gives the uninterrupted
/// result: the controller resumes from its state file (gains and feedforward), no learner
/// retrains or redeploys, and the run ends where the uninterrupted one did. Resuming it once more
/// says there is nothing left to do.
#[test]
fn resumed_main_job_gives_the_uninterrupted_result() {
    let sandbox = Sandbox::new("resume-main");
    let scenario = sandbox.file("small.toml", SMALL_LEARNING);
    let scenario = scenario.to_str().unwrap();
    let json = |name: &str| sandbox.dir.join(name).to_str().unwrap().to_string();
    let (a, b) = (sandbox.dir.join("a"), sandbox.dir.join("b"));
    let whole = sandbox.launch(&[
        "--scenario",
        scenario,
        "--iterations",
        "8",
        "--run-dir",
        a.to_str().unwrap(),
        "--summary-json",
        &json("whole.json"),
    ]);
    assert_eq!(whole.code, Some(0), "{}", whole.log());
    let uninterrupted = errors_of(&read_json(Path::new(&json("whole.json"))));
    assert_eq!(uninterrupted.len(), 8);

    let common = ["--scenario", scenario, "--iterations", "8", "--run-dir", b.to_str().unwrap()];
    let first = sandbox.start_launch(&common);
    first.wait_for_line("[controller] iteration   2:", Duration::from_secs(120));
    kill(first.child_pid("controller").unwrap(), libc::SIGKILL);
    assert_eq!(first.wait(Duration::from_secs(60)).code, Some(3));

    let mut again = common.to_vec();
    let resumed_json = json("resumed.json");
    again.extend(["--resume", "--summary-json", &resumed_json]);
    let resumed = sandbox.launch(&again);
    assert_eq!(resumed.code, Some(0), "{}", resumed.log());
    assert!(
        !resumed.stderr.iter().any(|l| l.contains("started learner")),
        "no learner on resume:\n{}",
        resumed.log()
    );
    let summary = read_json(Path::new(&resumed_json));
    let from = summary["iterations"][0]["iteration"].as_u64().unwrap() as usize;
    assert!((3..8).contains(&from), "resumed at iteration {from}");
    assert_eq!(errors_of(&summary), uninterrupted[from..].to_vec(), "the resumed iterations, bit for bit");

    let done = sandbox.launch(&again);
    assert_eq!(done.code, Some(1), "{}", done.log());
    assert!(done.stderr.iter().any(|l| l.contains("nothing to resume")), "{}", done.log());
}

/// The live environment gives the twin's numbers for the same gains and seed, whatever iteration
/// of the run it flies them at; gains
/// that are NaN or out of bounds are refused with the reason and the controller keeps flying
/// its previous gains.
#[test]
fn live_evaluation_matches_the_twin_and_bad_gains_are_refused() {
    let sandbox = Sandbox::new("live");
    let json = sandbox.dir.join("summary.json");
    let pipeline = sandbox.start_launch(&[
        "--no-learner",
        "--iterations",
        "40",
        "--summary-json",
        json.to_str().unwrap(),
    ]);
    pipeline.wait_for_line("[controller] up", Duration::from_secs(60));

    let evaluate =
        |pair: &str| output(&mut sandbox.command("learner", &["--env", "live", "--evaluate", pair]));
    let good = evaluate("0.8,0.1");
    assert!(good.status.success(), "{}", String::from_utf8_lossy(&good.stderr));
    let live: rlilc_learner::env::Evaluation = serde_json::from_slice(&good.stdout).unwrap();
    assert_eq!(live.errors.len(), Scenario::default().rl.iterations_per_evaluation as usize);

    for (pair, reason) in [("NaN,0.1", "NaN"), ("5.0,0.0", "outside the configured bounds")] {
        let bad = evaluate(pair);
        let err = String::from_utf8_lossy(&bad.stderr);
        assert_eq!(bad.status.code(), Some(1), "{pair}: {err}");
        assert!(err.contains("refused") && err.contains(reason), "{pair}: {err}");
    }

    let done = pipeline.wait(Duration::from_secs(180));
    assert_eq!(done.code, Some(0), "{}", done.log());
    let summary = read_json(&json);
    let flown: Vec<(u64, f64)> = summary["iterations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| (i["iteration"].as_u64().unwrap(), i["kp"].as_f64().unwrap()))
        .collect();
    let from = live.flown.as_ref().expect("a live evaluation says where it flew").from_iteration;
    assert!(from > 0, "the run had flown before the learner asked");
    for (k, kp) in &flown {
        if *k >= from as u64 {
            assert_eq!(
                *kp, 0.8,
                "iteration {k} flew K_P {kp}: refused gains must not replace the accepted ones"
            );
        }
    }

    // Flown from iteration `from` of the run, it drew the evaluation's own noise: the twin's.
    let twin = rlilc_learner::env::TwinEnv::new(&Scenario::default(), 1).evaluate_one(0.8, 0.1);
    assert_eq!(
        twin,
        rlilc_learner::env::Evaluation { flown: None, ..live },
        "twin and live give the same evaluation"
    );
}

/// Live learning (evaluations flown by the controller) killed mid-training and launched again
/// with --resume: the learner resumes from its saved episode, the controller waits for its gains
/// afresh (what it saved was a candidate's), and the result is the twin's.
#[test]
fn live_learning_killed_mid_training_resumes_to_the_twins_result() {
    let sandbox = Sandbox::new("resume-live");
    let scenario = sandbox.file("small.toml", &format!("{SMALL_LEARNING}iterations_per_evaluation = 5\n"));
    let scenario = scenario.to_str().unwrap();
    let (run_dir, twin_dir) = (sandbox.dir.join("run"), sandbox.dir.join("twin"));
    let common = [
        "--scenario",
        scenario,
        "--learner-env",
        "live",
        "--iterations",
        "2",
        "--run-dir",
        run_dir.to_str().unwrap(),
    ];
    let first = sandbox.start_launch(&common);
    let state = run_dir.join("learner-state.json");
    first.wait_for_file(&state, Duration::from_secs(120));
    kill(first.child_pid("controller").unwrap(), libc::SIGKILL);
    let first = first.wait(Duration::from_secs(60));
    assert_eq!(first.code, Some(3), "{}", first.log());
    let saved: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&state).unwrap()).unwrap();
    let episode = saved["state"]["episode"].as_u64().unwrap();
    assert!(episode < 3, "the kill came after training ended (episode {episode}); nothing was resumed");

    let json = sandbox.dir.join("resumed.json");
    let mut again = common.to_vec();
    again.extend(["--resume", "--summary-json", json.to_str().unwrap()]);
    let resumed = sandbox.launch(&again);
    assert_eq!(resumed.code, Some(0), "{}", resumed.log());
    assert!(resumed.stderr.iter().any(|l| l.contains(&format!("at episode {episode}"))), "{}", resumed.log());
    assert!(
        resumed.stderr.iter().any(|l| l.contains("the controller starts afresh")),
        "a candidate's saved state is not flown on:\n{}",
        resumed.log()
    );

    let twin = output(
        &mut sandbox.command("learner", &["--scenario", scenario, "--out", twin_dir.to_str().unwrap()]),
    );
    assert!(twin.status.success(), "{}", String::from_utf8_lossy(&twin.stderr));
    for file in ["q-table.csv", "learned-gains.toml"] {
        let read = |dir: &Path| std::fs::read_to_string(dir.join(file)).unwrap();
        assert_eq!(read(&run_dir), read(&twin_dir), "{file}: the resumed live training learned the twin's");
    }
    let summary = read_json(&json);
    let iterations = summary["iterations"].as_array().unwrap();
    for it in &iterations[iterations.len() - 2..] {
        assert_eq!((&it["kp"], &it["kd"]), (&summary["learned"]["kp"], &summary["learned"]["kd"]));
    }
}

/// The default tuner (Bayesian optimisation) trained live through the processes on a vehicle that
/// is not the controller's model (three times its roll and pitch inertia, 40 ms of command
/// delay): the plant process flies the true vehicle, the controller keeps the nominal model, and
/// the learner deploys what the twin of that vehicle learns, evaluation for evaluation.
#[test]
fn live_bayesian_learning_on_a_mismatched_vehicle_deploys_the_twins_gains() {
    let sandbox = Sandbox::new("bayes-live");
    let scenario = sandbox.file(
        "mismatch.toml",
        "[trajectory]\nkind = \"circle\"\nduration_s = 4.0\n\
         [plant]\njxx_kg_m2 = 0.05235\njyy_kg_m2 = 0.05235\ncommand_delay_s = 0.04\n\
         [rl]\nbudget = 8\niterations_per_evaluation = 3\n",
    );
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
    assert!(run.stderr.iter().any(|l| l.contains("Bayesian optimisation, 8 evaluations")), "{}", run.log());
    let twin = output(
        &mut sandbox.command("learner", &["--scenario", scenario, "--out", twin_dir.to_str().unwrap()]),
    );
    assert!(twin.status.success(), "{}", String::from_utf8_lossy(&twin.stderr));

    let read = |dir: &Path, name: &str| std::fs::read_to_string(dir.join(name)).unwrap();
    assert_eq!(read(&live_dir, "learned-gains.toml"), read(&twin_dir, "learned-gains.toml"));
    // The same pairs in the same order with the same errors; only where they flew differs
    // (the vehicle and iteration columns, 5 and 6; the twin's are empty).
    let rows = |dir: &Path| -> Vec<Vec<String>> {
        let text = read(dir, "evaluations.csv");
        text.lines().skip(1).map(|l| l.split(',').map(str::to_string).collect()).collect()
    };
    let (live, twin) = (rows(&live_dir), rows(&twin_dir));
    assert_eq!(live.len(), 8);
    let without_place = |r: &[String]| [&r[..5], &r[7..]].concat();
    for (l, t) in live.iter().zip(&twin) {
        assert_eq!(without_place(l), without_place(t));
        assert!(t[5].is_empty() && l[5] == "quad0", "{l:?}");
    }
    let learned = |dir: &Path| -> (f64, f64) {
        let text = read(dir, "learned-gains.toml");
        let v: toml::Value = toml::from_str(&text).unwrap();
        (v["kp"].as_float().unwrap(), v["kd"].as_float().unwrap())
    };
    // The run's 2 iterations after the evaluations flown on it.
    let summary = read_json(&json);
    let iterations = summary["iterations"].as_array().unwrap();
    for it in &iterations[iterations.len() - 2..] {
        assert_eq!((it["kp"].as_f64().unwrap(), it["kd"].as_f64().unwrap()), learned(&twin_dir));
    }
    // The plant flew the true vehicle, not the model: the twin of the nominal vehicle learns from
    // other errors.
    let nominal = sandbox.file(
        "nominal.toml",
        "[trajectory]\nkind = \"circle\"\nduration_s = 4.0\n[rl]\nbudget = 8\niterations_per_evaluation = 3\n",
    );
    let nominal_dir = sandbox.dir.join("nominal");
    let out = output(&mut sandbox.command(
        "learner",
        &["--scenario", nominal.to_str().unwrap(), "--out", nominal_dir.to_str().unwrap()],
    ));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_ne!(
        rows(&nominal_dir)[0][7..],
        twin[0][7..],
        "the start's errors on the model and on the vehicle"
    );
}

/// The main job with a small schedule: the learner trains in the twin, deploys, and the
/// controller flies the learned gains through the processes.
#[test]
fn main_job_trains_deploys_and_flies_the_learned_gains() {
    let sandbox = Sandbox::new("main-job");
    let scenario = sandbox.file(
        "small.toml",
        "[run]\niterations = 3\n[trajectory]\nduration_s = 20.0\n\
         [rl]\nepisodes = 4\nactions_per_episode = 10\niterations_per_evaluation = 2\n",
    );
    let json = sandbox.dir.join("summary.json");
    let run =
        sandbox.launch(&["--scenario", scenario.to_str().unwrap(), "--summary-json", json.to_str().unwrap()]);
    assert_eq!(run.code, Some(0), "{}", run.log());
    let s = read_json(&json);
    let learned = &s["learned"];
    assert!(learned["kp"].is_f64(), "{}", run.log());
    for it in s["iterations"].as_array().unwrap() {
        assert_eq!(it["kp"], learned["kp"]);
        assert_eq!(it["kd"], learned["kd"]);
    }
    assert_eq!(s["baselines"]["feedback_only_m_s"].as_array().unwrap().len(), 3);
    assert!(run.stdout.contains("learned gains"), "{}", run.log());
}

/// A learner killed mid-training and started again with --resume ends with exactly the files
/// of an uninterrupted training.
#[test]
fn learner_killed_mid_training_resumes_from_its_saved_episode() {
    // Both tuners: Q-learning saves after every episode, the Bayesian search after every round.
    for (tuner, unit, files) in [
        ("q-learning", "episode", &["evaluations.csv", "q-table.csv", "learned-gains.toml"][..]),
        ("bayes", "evaluation", &["evaluations.csv", "learned-gains.toml"][..]),
    ] {
        let sandbox = Sandbox::new(&format!("resume-learner-{tuner}"));
        let scenario = sandbox.file(
            "small.toml",
            &format!(
                "[trajectory]\nduration_s = 20.0\n[rl]\ntuner = \"{tuner}\"\niterations_per_evaluation = 3\n"
            ),
        );
        let scenario = scenario.to_str().unwrap();
        let (a, b) = (sandbox.dir.join("a"), sandbox.dir.join("b"));
        let common = ["--scenario", scenario, "--threads", "1"];
        let whole = output(sandbox.command("learner", &common).args(["--out".as_ref(), a.as_os_str()]));
        assert!(whole.status.success(), "{}", String::from_utf8_lossy(&whole.stderr));

        let interrupted = Running::start({
            let mut c = sandbox.command("learner", &common);
            c.args(["--out".as_ref(), b.as_os_str()]);
            c
        });
        let state = b.join("learner-state.json");
        interrupted.wait_for_file(&state, Duration::from_secs(120));
        kill(interrupted.pid(), libc::SIGKILL);
        let _ = interrupted.wait(Duration::from_secs(30));
        let saved: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&state).unwrap()).unwrap();
        assert_eq!(saved["tuner"], tuner);
        let done = match tuner {
            "q-learning" => saved["state"]["episode"].as_u64().unwrap(),
            _ => saved["state"]["history"].as_array().unwrap().len() as u64,
        };
        let total = if tuner == "q-learning" { 100 } else { 30 };
        assert!(
            done < total,
            "{tuner}: the kill came after training ended ({unit} {done}); nothing was resumed"
        );

        let resumed = output(sandbox.command("learner", &common).args([
            "--out".as_ref(),
            b.as_os_str(),
            "--resume".as_ref(),
        ]));
        let err = String::from_utf8_lossy(&resumed.stderr);
        assert!(resumed.status.success(), "{err}");
        assert!(err.contains(&format!("at {unit} {done}")), "{err}");
        for file in files {
            let (x, y) = (
                std::fs::read_to_string(a.join(file)).unwrap(),
                std::fs::read_to_string(b.join(file)).unwrap(),
            );
            assert!(x == y, "{tuner}: {file} differs after resuming");
        }
    }
}

/// `rlilc compare --live` flies the rows through the processes and finds the same errors: the
/// feedback laws, the PD-type learning law and the norm-optimal one (the default `ilc` row).
#[test]
fn compare_live_matches_in_process() {
    let sandbox = Sandbox::new("compare-live");
    let out = output(&mut sandbox.command(
        "compare",
        &[
            "--live",
            "--seeds",
            "1",
            "--iterations",
            "3",
            "--noise",
            "1",
            "--rows",
            "pid,smc-bl,ilc-paper,ilc",
        ],
    ));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    for key in ["pid", "smc-bl", "ilc-paper", "ilc"] {
        assert!(stdout.contains(&format!("live check {key}: processes match")), "{stdout}");
    }
}

/// `--resume` with nothing saved in the run directory says so in one line and starts afresh
/// (what a crash-and-restart loop that always passes `--resume` expects of its first launch).
#[test]
fn resume_with_no_state_file_says_so_and_starts_afresh() {
    let sandbox = Sandbox::new("resume-nothing");
    let scenario = sandbox.file("short.toml", "[trajectory]\nduration_s = 2.0\n");
    let run_dir = sandbox.dir.join("run");
    let run = sandbox.launch(&[
        "--no-learner",
        "--no-recorder",
        "--iterations",
        "1",
        "--scenario",
        scenario.to_str().unwrap(),
        "--run-dir",
        run_dir.to_str().unwrap(),
        "--resume",
    ]);
    assert_eq!(run.code, Some(0), "{}", run.log());
    let said: Vec<&String> = run.stderr.iter().filter(|l| l.contains("--resume")).collect();
    assert_eq!(said.len(), 1, "one line:\n{}", run.log());
    assert!(
        said[0].starts_with("[launch] --resume: nothing to resume in")
            && said[0].contains("no controller-state.bin, no learner-state.json")
            && said[0].ends_with("starting afresh"),
        "{}",
        said[0]
    );
    assert!(run.stderr.iter().any(|l| l.contains("[controller] run complete")), "{}", run.log());
    assert!(run_dir.join("controller-state.bin").exists(), "the fresh run saves its state");
}

/// A state file written by hand with a checksum to match (the regression: gains (1e300, -5) were
/// accepted, a 1e300 feedforward flown for an iteration) is refused at load, naming the file and
/// the field, with exit 2: by the launcher's --resume before anything starts, and by the
/// controller and the learner themselves.
#[test]
fn state_files_out_of_the_scenarios_bounds_are_refused_with_exit_2() {
    use rlilc_controller::persist::{self, Expected, Saved};
    let sandbox = Sandbox::new("resume-bounds");
    let text = "[run]\niterations = 2\n[trajectory]\nduration_s = 2.0\n";
    let scenario_file = sandbox.file("short.toml", text);
    let scenario = Scenario::from_toml(text, "short.toml").unwrap();
    let run_dir = sandbox.dir.join("run");
    std::fs::create_dir_all(&run_dir).unwrap();
    let state_file = run_dir.join("controller-state.bin");
    let expected = Expected::of(&scenario);
    let horizon = scenario.horizon_samples();
    let fresh = rlilc_controller::controller::LearningState {
        next_iteration: 1,
        kp: 1.0,
        kd: 0.0,
        first_error: Some(5.0),
        diverged: false,
        updates: 1,
        feedforward: rlilc_controller::ilc::Feedforward::zeros(horizon),
        identified_delay: None,
    };
    // With the learner, so that the launch reads both files (nothing flies: it refuses first).
    let launch = || {
        let args = ["--no-recorder", "--scenario", scenario_file.to_str().unwrap()];
        sandbox.launch(&[&args[..], &["--run-dir", run_dir.to_str().unwrap(), "--resume"]].concat())
    };
    type Change = Box<dyn Fn(&mut Saved)>;
    let cases: [(&str, Change, &str); 4] = [
        (
            "gains",
            Box::new(|s| (s.state.kp, s.state.kd) = (1e300, -5.0)),
            "kp, kd = (1e300, -5.0): gains outside",
        ),
        (
            "feedforward",
            Box::new(|s| s.state.feedforward.channels[0][7] = 1e300),
            "feedforward thrust sample 7",
        ),
        (
            "non-finite",
            Box::new(|s| s.state.feedforward.channels[2][0] = f64::NAN),
            "roll sample 0 = not a number",
        ),
        (
            "lengths",
            Box::new(move |s| s.state.feedforward = rlilc_controller::ilc::Feedforward::zeros(horizon + 1)),
            "horizon = 201",
        ),
    ];
    for (case, change, says) in cases {
        let mut saved = Saved { state: fresh.clone(), last_iteration: Some(1) };
        change(&mut saved);
        std::fs::write(&state_file, persist::encode(&saved, expected.fingerprint)).unwrap();
        let run = launch();
        assert_eq!(run.code, Some(2), "{case}: {}", run.log());
        let line = format!("rlilc: --resume: {}: ", state_file.display());
        assert!(run.stderr.iter().any(|l| l.starts_with(&line) && l.contains(says)), "{case}: {}", run.log());
        assert!(
            !run.stderr.iter().any(|l| l.contains("[launch] started")),
            "{case}: nothing starts:\n{}",
            run.log()
        );
        let controller = output(&mut sandbox.command(
            "controller",
            &["--scenario", scenario_file.to_str().unwrap(), "--state-file", state_file.to_str().unwrap()],
        ));
        let err = String::from_utf8_lossy(&controller.stderr);
        assert_eq!(controller.status.code(), Some(2), "{case}: {err}");
        assert!(
            err.contains(&format!("[controller] error: {}: ", state_file.display())) && err.contains(says),
            "{case}: {err}"
        );
    }
    std::fs::remove_file(&state_file).unwrap();

    // The learner's file: an evaluation of gains outside the grid's bounds, checksum consistent.
    let learner_file = run_dir.join("learner-state.json");
    let training = rlilc_learner::tuner::Training::new(&scenario.rl, scenario.seed);
    let mut file: serde_json::Value =
        serde_json::from_str(&rlilc_learner::output::encode_state(&training, expected.fingerprint)).unwrap();
    file["state"]["history"] = serde_json::json!([[{"i": 0, "j": 0}, {
        "evaluation": {"kp": 1e300, "kd": -5.0, "errors": [1.0], "settling": [1.0], "diverged": false},
        "reward": 1.0
    }]]);
    let canonical = serde_json::to_string(&file["state"]).unwrap();
    file["checksum"] = format!("{:016x}", rlilc_contract::checksum::fnv1a64(canonical.as_bytes())).into();
    std::fs::write(&learner_file, file.to_string()).unwrap();
    let says =
        "history[0] at Point { i: 0, j: 0 }: evaluation.kp, evaluation.kd = (1e300, -5.0): gains outside";
    let run = launch();
    assert_eq!(run.code, Some(2), "{}", run.log());
    let line = format!("rlilc: --resume: {}: ", learner_file.display());
    assert!(run.stderr.iter().any(|l| l.starts_with(&line) && l.contains(says)), "{}", run.log());
    let learner = output(&mut sandbox.command(
        "learner",
        &["--scenario", scenario_file.to_str().unwrap(), "--out", run_dir.to_str().unwrap(), "--resume"],
    ));
    let err = String::from_utf8_lossy(&learner.stderr);
    assert_eq!(learner.status.code(), Some(2), "{err}");
    assert!(err.contains(&learner_file.display().to_string()) && err.contains(says), "{err}");
}
