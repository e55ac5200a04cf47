//! The recorder through the launcher: nothing lost at full lockstep speed, a finished file on a
//! stop request, every complete chunk readable after SIGKILL, and the report and export tools
//! on what the main command writes.

use crate::util::*;
use rlilc_contract::config::Scenario;
use rlilc_contract::metrics;
use rlilc_contract::trajectory::ReferenceTable;
use rlilc_contract::wire::*;
use rlilc_recorder::channels::Topic;
use rlilc_recorder::read::Recording;
use rlilc_recorder::report::ReportFigure;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The recording a launch wrote, named in its JSON summary.
fn recording_of(summary_json: &Path) -> PathBuf {
    let s = read_json(summary_json);
    PathBuf::from(s["recording"].as_str().unwrap_or_else(|| panic!("no recording in {s}")))
}

fn state_seqs(rec: &Recording) -> Vec<u64> {
    rec.decode::<State>().unwrap().iter().map(|s| s.value.seq).collect()
}

fn assert_consecutive(seqs: &[u64], what: &str) {
    let first = seqs.first().copied().unwrap_or(1);
    for (i, s) in seqs.iter().enumerate() {
        assert_eq!(*s, first + i as u64, "{what}: sample {i} has seq {s}, expected {}", first + i as u64);
    }
}

/// The acceptance run: ten lockstep iterations (60,010 flight states) at full speed
/// with the recorder; the file holds every state and every command, in order, with zero gaps,
/// and the states reproduce each iteration's error exactly as the controller computed it.
#[test]
fn ten_lockstep_iterations_are_recorded_without_a_gap() {
    let sandbox = Sandbox::new("record-lockstep");
    let (run, json) = sandbox.fly(10, &["--clock", "lockstep"]);
    assert_eq!(run.code, Some(0), "{}", run.log());
    let path = recording_of(&json);
    assert!(run.stdout.contains(&format!("recording: {}", path.display())), "{}", run.log());
    assert!(
        run.stderr
            .iter()
            .any(|l| l.contains("[recorder] wrote") && l.contains(" 0 gaps (0 samples missing)")),
        "{}",
        run.log()
    );

    let bytes = std::fs::read(&path).unwrap();
    // The mcap crate's own reader: the summary section and every message.
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a finished file has a summary");
    let stats = summary.stats.unwrap();
    let mut streamed = 0;
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        assert_eq!(message.unwrap().channel.message_encoding, "json");
        streamed += 1;
    }
    assert_eq!(streamed as u64, stats.message_count);

    let rec = Recording::from_bytes(&bytes).unwrap();
    assert!(rec.finished, "{:?}", rec.damage);
    assert_eq!(rec.messages.len() as u64, stats.message_count);
    let recorder = rec.summary().expect("the recorder's summary");
    assert_eq!((recorder["gaps"].as_str(), recorder["missing"].as_str()), ("0", "0"), "{recorder:?}");
    assert_eq!(rec.count(Topic::Gaps), 0);

    // Every state from the plant's first, in order.
    let states = rec.decode::<State>().unwrap();
    let seqs: Vec<u64> = states.iter().map(|s| s.value.seq).collect();
    assert_eq!(seqs.first(), Some(&1), "the recorder starts before the plant");
    assert_consecutive(&seqs, "states");
    let flying: Vec<&State> =
        states.iter().map(|s| &s.value).filter(|s| s.flags & state_flags::IDLE == 0).collect();
    assert!(flying.len() >= 60_010, "{} flight states", flying.len());
    for k in 0..10 {
        let samples: BTreeSet<u32> = flying.iter().filter(|s| s.iteration == k).map(|s| s.sample).collect();
        assert!((0..=6000).all(|n| samples.contains(&n)), "iteration {k} misses samples");
    }

    // Every command, in order, and each flight state answered exactly once.
    let commands = rec.decode::<Command>().unwrap();
    let cseqs: Vec<u64> = commands.iter().map(|c| c.value.seq).collect();
    assert_consecutive(&cseqs, "commands");
    let answered: Vec<u64> = commands.iter().map(|c| c.value.state_seq).collect();
    let flying_seqs: Vec<u64> = flying.iter().map(|s| s.seq).collect();
    assert_eq!(answered, flying_seqs, "one command per flight state");

    // The recorded ground truth gives each iteration's total error bit for bit.
    let scenario = Scenario::from_toml(rec.scenario_toml().unwrap(), "recording").unwrap();
    let horizon = scenario.horizon_samples();
    let reference = ReferenceTable::new(&scenario.trajectory, scenario.timing.dt_s, horizon);
    let reports = rec.decode::<IterationReport>().unwrap();
    assert_eq!(reports.len(), 10);
    for r in &reports {
        let errors: Vec<[f64; 3]> = flying
            .iter()
            .filter(|s| s.iteration == r.value.iteration && s.sample as usize <= horizon)
            .map(|s| {
                let p = reference.at(s.sample as usize).position_m;
                std::array::from_fn(|i| p[i] - s.true_position_m[i])
            })
            .collect();
        let (total, _) = metrics::total_error(&errors, scenario.timing.dt_s);
        assert_eq!(total, r.value.total_error_m_s, "iteration {}", r.value.iteration);
    }
    let last_stats = rec.decode::<LoopStats>().unwrap().last().unwrap().value;
    assert!(last_stats.loop_latency.count >= 60_010, "{last_stats:?}");

    // The controller's own reference and error, one per command: the scenario's reference, and
    // errors that give each iteration's reported total exactly.
    let tracking = rec.decode::<Tracking>().unwrap();
    let tracked: Vec<u64> = tracking.iter().map(|t| t.value.command_seq).collect();
    assert_eq!(tracked, cseqs, "one tracking sample per command");
    for t in tracking.iter().map(|t| &t.value) {
        assert_eq!(t.reference_position_m, reference.at(t.sample as usize).position_m, "{t:?}");
    }
    for r in &reports {
        let errors: Vec<[f64; 3]> = tracking
            .iter()
            .map(|t| &t.value)
            .filter(|t| {
                t.iteration == r.value.iteration && t.command_flags & command_flags::PAST_HORIZON == 0
            })
            .map(|t| t.true_position_error_m)
            .collect();
        assert_eq!(errors.len(), horizon + 1, "iteration {}", r.value.iteration);
        let (total, _) = metrics::total_error(&errors, scenario.timing.dt_s);
        assert_eq!(total, r.value.total_error_m_s, "iteration {} from /tracking", r.value.iteration);
    }

    // One time base: a simulated clock from the first state's wall-clock time, 10 ms a state,
    // so the 60 s iterations play 60 s each; a command and its tracking sample at their state's.
    assert_eq!(rec.run_metadata().unwrap()["time_base"], "simulated");
    let start = states[0].log_time;
    assert!(start > 1_700_000_000_000_000_000, "Unix time, not CLOCK_MONOTONIC: {start}");
    for s in &states {
        assert_eq!(s.log_time, start + (s.value.seq - 1) * 10_000_000, "state {}", s.value.seq);
    }
    let at_state = |seq: u64| start + (seq - 1) * 10_000_000;
    assert!(
        commands.iter().all(|c| c.log_time == at_state(c.value.state_seq) && c.publish_time == c.log_time)
    );
    assert!(tracking.iter().all(|t| t.log_time == at_state(t.value.state_seq)));
    let played_s = (states.last().unwrap().log_time - start) as f64 / 1e9;
    assert!(played_s >= 10.0 * 60.0, "the run plays {played_s} s");

    // Foxglove's 3D view: the vehicle's pose at every state, and each iteration's path.
    let poses = rec.raw("/transforms").filter(|m| m.data.windows(11).any(|w| w == b"\"base_link\"")).count();
    assert_eq!(poses, states.len());
    let scene: Vec<String> =
        rec.raw("/scene").map(|m| String::from_utf8_lossy(&m.data).into_owned()).collect();
    for k in 0..10 {
        let id = format!("\"id\":\"iteration {k}\"");
        assert!(scene.iter().any(|u| u.contains(&id)), "the path of iteration {k}");
    }
    assert!(scene.iter().any(|u| u.contains("\"id\":\"reference\"")), "the reference path");
}

/// SIGKILL the recorder mid-flight: the flight goes on, the launcher names the dead recorder and
/// exits non-zero, and every chunk closed before the kill reads back, states in order, from the
/// plant's first.
#[test]
fn a_recorder_killed_mid_run_leaves_every_complete_chunk_readable() {
    let sandbox = Sandbox::new("record-kill");
    let scenario = sandbox.file("short.toml", "[trajectory]\nduration_s = 4.0\n");
    let run_dir = sandbox.dir.join("run");
    let running = Running::start(sandbox.command(
        "launch",
        &[
            "--no-learner",
            "--scenario",
            scenario.to_str().unwrap(),
            "--clock",
            "realtime",
            "--iterations",
            "2",
            "--run-dir",
            run_dir.to_str().unwrap(),
        ],
    ));
    running.wait_for_line("[plant] flying from iteration 0", Duration::from_secs(60));
    let path = run_dir.join("run.mcap");
    // Wait until a few chunks of flight data are on disk (each holds at most a second).
    let deadline = Instant::now() + Duration::from_secs(60);
    let before = loop {
        let rec = Recording::from_bytes(&std::fs::read(&path).unwrap_or_default()).ok();
        if let Some(rec) = rec.filter(|r| r.chunks >= 3 && r.count(Topic::State) >= 150) {
            break rec;
        }
        assert!(
            Instant::now() < deadline,
            "no chunks in {}:\n{}",
            path.display(),
            running.lines().join("\n")
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let recorder = running.child_pid("recorder").expect("recorder pid");
    kill(recorder, libc::SIGKILL);
    let run = running.wait(Duration::from_secs(120));
    assert_eq!(run.code, Some(3), "a failed child is reported:\n{}", run.log());
    assert!(
        run.stderr
            .iter()
            .any(|l| l.contains("recorder") && l.contains("SIGKILL") && l.contains("flight goes on")),
        "{}",
        run.log()
    );
    assert!(
        run.stderr.iter().any(|l| l.contains("[controller] run complete")),
        "the flight went on:\n{}",
        run.log()
    );
    assert!(!alive(recorder));
    assert!(
        run.stdout.contains("FAILED: the recorder (pid") && run.stdout.contains("run.mcap INCOMPLETE"),
        "the summary says what was lost:\n{}",
        run.log()
    );

    let bytes = std::fs::read(&path).unwrap();
    let rec = Recording::from_bytes(&bytes).unwrap();
    assert!(!rec.finished, "a killed recorder cannot have finished the file");
    assert!(rec.chunks >= before.chunks, "{} chunks after the kill, {} before", rec.chunks, before.chunks);
    let seqs = state_seqs(&rec);
    assert!(seqs.len() >= state_seqs(&before).len());
    assert_eq!(seqs.first(), Some(&1));
    assert_consecutive(&seqs, "states");
    assert_consecutive(
        &rec.decode::<Command>().unwrap().iter().map(|c| c.value.seq).collect::<Vec<_>>(),
        "commands",
    );
    assert_eq!(rec.scenario_toml().map(|t| t.contains("duration_s = 4.0")), Some(true));
    assert!(rec.run_metadata().is_some_and(|m| m["clock"] == "realtime"));

    // The mcap crate reads the same messages, stopping where the file ends.
    let recovered = mcap::io::MessageReader::new_with_options(
        std::io::Cursor::new(&bytes),
        mcap::sans_io::LinearReaderOptions::default().with_skip_end_magic(true),
    )
    .map_while(Result::ok)
    .count();
    assert_eq!(recovered, rec.messages.len());

    // Every reader reads what there is and says the file is incomplete.
    let out = output(&mut sandbox.tool("report", &[path.to_str().unwrap()]));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("INCOMPLETE"));
    for reader in ["export", "replay"] {
        let mut command = match reader {
            "export" => sandbox.tool("export", &["csv", path.to_str().unwrap()]),
            _ => sandbox.tool("replay", &[path.to_str().unwrap()]),
        };
        let out = output(&mut command);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            out.status.success() && err.contains("is incomplete") && err.contains("what came after is lost"),
            "{reader}: {err}"
        );
    }
}

/// Ctrl-C (SIGINT to the launcher) mid-flight: the recording is finished properly, with the
/// recorder's summary and the plant's last loop statistics.
#[test]
fn an_interrupted_launch_leaves_a_finished_recording() {
    let sandbox = Sandbox::new("record-interrupt");
    let run_dir = sandbox.dir.join("run");
    let running = Running::start(sandbox.command(
        "launch",
        &["--no-learner", "--clock", "realtime", "--iterations", "1", "--run-dir", run_dir.to_str().unwrap()],
    ));
    running.wait_for_line("[plant] flying from iteration 0", Duration::from_secs(60));
    sandbox.wait_for_state(0, 150, Duration::from_secs(30));
    kill(running.pid(), libc::SIGINT);
    let run = running.wait(Duration::from_secs(60));
    assert_eq!(run.code, Some(130), "{}", run.log());
    let rec = Recording::read(&run_dir.join("run.mcap")).unwrap();
    assert!(rec.finished, "{:?}\n{}", rec.damage, run.log());
    // Realtime: wall-clock Unix time, within the test's own span of it.
    assert_eq!(rec.run_metadata().unwrap()["time_base"], "wall");
    let unix_now = rlilc_contract::clock::unix_ns();
    for s in rec.decode::<State>().unwrap() {
        assert!(s.log_time > unix_now - 600_000_000_000 && s.log_time <= unix_now, "{}", s.log_time);
        assert!(s.publish_time <= s.log_time + 1_000_000, "published before it was received");
    }
    let summary = rec.summary().expect("summary metadata");
    assert_eq!(summary["gaps"], "0", "{summary:?}");
    assert!(summary["ended"] == "SIGINT" || summary["ended"] == "SIGTERM", "{summary:?}");
    assert_consecutive(&state_seqs(&rec), "states");
    // The plant publishes its statistics when it stops, after the recorder was told to stop.
    let stats = rec.decode::<LoopStats>().unwrap();
    assert!(stats.len() >= 2, "{stats:?}");
}

/// `rlilc report` and `rlilc export csv` on the main command's output: plots as PNG and SVG,
/// one CSV per channel with a row per message.
#[test]
fn report_and_export_read_what_the_launcher_records() {
    let sandbox = Sandbox::new("record-report");
    let (run, json) = sandbox.fly(2, &[]);
    assert_eq!(run.code, Some(0), "{}", run.log());
    let path = recording_of(&json);
    let out_dir = sandbox.dir.join("report");
    let out =
        output(&mut sandbox.tool("report", &[path.to_str().unwrap(), "--out", out_dir.to_str().unwrap()]));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("file: complete"), "{stdout}");
    assert_eq!(stdout.matches("= reported").count(), 2, "{stdout}");
    for figure in ReportFigure::ALL {
        for ext in ["png", "svg"] {
            let file = out_dir.join(format!("{}.{ext}", figure.stem()));
            // Every figure, but the learner's: no learner ran.
            let written = std::fs::metadata(&file).map(|m| m.len() > 1000).unwrap_or(false);
            assert_eq!(written, !figure.needs_learner(), "{}", file.display());
        }
    }

    // Every row with --all-rows: one per message of every channel but the 3D scene's (a view of
    // /state). The flight rows only by default. (Before issue 30 every file held every message.)
    let rec = Recording::read(&path).unwrap();
    let export = |dir: &Path, all_rows: bool| {
        let mut args = vec!["csv", path.to_str().unwrap(), "--out", dir.to_str().unwrap()];
        if all_rows {
            args.push("--all-rows");
        }
        let out = output(&mut sandbox.tool("export", &args));
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let csv_dir = sandbox.dir.join("csv");
    export(&csv_dir, true);
    for topic in Topic::ALL {
        let file = csv_dir.join(rlilc_recorder::export::file_name(topic.name()));
        if topic.is_scene() {
            assert!(!file.exists(), "{}", file.display());
            continue;
        }
        let text = std::fs::read_to_string(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        assert_eq!(&header[..3], ["log_time_ns", "publish_time_ns", "run_time_s"]);
        assert_eq!(lines.clone().count(), rec.count(topic), "{}", file.display());
        assert!(lines.all(|l| l.split(',').count() == header.len()), "{}", file.display());
    }
    let flight_dir = sandbox.dir.join("csv-flight");
    let said = export(&flight_dir, false);
    assert!(said.contains("idle or past-horizon rows left out: --all-rows"), "{said}");
    let read_csv = |name: &str| -> (Vec<String>, Vec<Vec<String>>) {
        let text = std::fs::read_to_string(flight_dir.join(name)).unwrap();
        let mut lines = text.lines().map(|l| l.split(',').map(str::to_string).collect::<Vec<_>>());
        (lines.next().unwrap(), lines.collect())
    };
    let (header, rows) = read_csv("state.csv");
    let column =
        |name: &str| header.iter().position(|h| h == name).unwrap_or_else(|| panic!("{name}: {header:?}"));
    for name in
        ["true_position_m_x", "true_position_m_y", "true_position_m_z", "attitude_rad_yaw", "sample_index"]
    {
        column(name);
    }
    assert!(!header.iter().any(|h| h == "sample" || h == "flags" || h.ends_with("_0")), "{header:?}");
    let scenario = Scenario::from_toml(rec.scenario_toml().unwrap(), "recording").unwrap();
    let horizon = scenario.horizon_samples();
    assert_eq!(rows.len(), 2 * (horizon + 1), "two iterations' flight rows, nothing else");
    assert!(rows.iter().all(|r| r[column("phase")] == "flight"));
    // One time column over the whole run: the second iteration goes on where the first ended.
    let run_time = |r: &Vec<String>| r[column("run_time_s")].parse::<f64>().unwrap();
    assert!(rows.windows(2).all(|w| run_time(&w[1]) > run_time(&w[0])), "run_time_s never restarts");
    let second = &rows[horizon + 1];
    assert!(run_time(second) >= (horizon as f64 + 1.0) * scenario.timing.dt_s - 1e-9, "{second:?}");
    // The controller's error, per axis, from tracking.csv: the report's total error.
    let (header, rows) = read_csv("tracking.csv");
    let column =
        |name: &str| header.iter().position(|h| h == name).unwrap_or_else(|| panic!("{name}: {header:?}"));
    let reports = rec.decode::<IterationReport>().unwrap();
    for r in &reports {
        let errors: Vec<[f64; 3]> = rows
            .iter()
            .filter(|row| row[column("iteration")] == r.value.iteration.to_string())
            .map(|row| {
                ["x", "y", "z"].map(|a| row[column(&format!("true_position_error_m_{a}"))].parse().unwrap())
            })
            .collect();
        let (total, _) = metrics::total_error(&errors, scenario.timing.dt_s);
        assert_eq!(total, r.value.total_error_m_s, "iteration {} from tracking.csv", r.value.iteration);
    }
}

/// `--no-recorder` flies without one; a recorder refuses to overwrite an existing file.
#[test]
fn no_recorder_and_no_overwrite() {
    let sandbox = Sandbox::new("record-none");
    let (run, json) = sandbox.fly(1, &["--no-recorder"]);
    assert_eq!(run.code, Some(0), "{}", run.log());
    assert!(read_json(&json)["recording"].is_null());
    assert!(!run.stderr.iter().any(|l| l.contains("[recorder]")), "{}", run.log());

    let existing = sandbox.file("taken.mcap", "not a recording");
    let out = output(&mut sandbox.command("recorder", &["--output", existing.to_str().unwrap()]));
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("never overwritten"));
    assert_eq!(std::fs::read_to_string(&existing).unwrap(), "not a recording");

    let out = output(&mut sandbox.tool("report", &[existing.to_str().unwrap()]));
    assert_eq!(out.status.code(), Some(2), "a file that is not MCAP is bad input");

    let out = output(std::process::Command::new(env!("CARGO_BIN_EXE_rlilc-recorder")).arg("--help"));
    let help = String::from_utf8_lossy(&out.stdout);
    for option in ["--output", "--poll-ms", "--scenario", "--domain"] {
        assert!(help.contains(option), "rlilc-recorder --help lacks {option}:\n{help}");
    }
}

/// A recorder whose disk fills says so at once and stops; the flight goes on to its end (the
/// controller's state file, on the same full disk, does not stop it either), the launcher names
/// the lost recorder, and what was written reads back. Needs root to mount a small tmpfs.
#[test]
fn a_full_disk_stops_the_recording_not_the_flight() {
    let sandbox = Sandbox::new("full-disk");
    let tiny = sandbox.dir.join("tiny");
    std::fs::create_dir_all(&tiny).unwrap();
    let mounted = std::process::Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=1m", "tmpfs", tiny.to_str().unwrap()])
        .output()
        .is_ok_and(|o| o.status.success());
    if !mounted {
        skip("root", "mounting a small tmpfs needs root");
        return;
    }
    struct Unmount(PathBuf);
    impl Drop for Unmount {
        fn drop(&mut self) {
            let _ = std::process::Command::new("umount").arg(&self.0).status();
        }
    }
    let _unmount = Unmount(tiny.clone());
    let run_dir = tiny.join("run");
    // Ten iterations: 1 MB fills within the first few, so "at once" holds with a margin even when
    // the recorder (at nice 10) is starved by parallel tests while a lockstep flight races on.
    let run = sandbox.launch(&["--no-learner", "--iterations", "10", "--run-dir", run_dir.to_str().unwrap()]);
    assert_eq!(run.code, Some(3), "the lost recorder makes the run fail:\n{}", run.log());
    let said = run
        .stderr
        .iter()
        .position(|l| l.contains("[recorder] error: cannot write") && l.contains("No space left"));
    let last_iteration = run.stderr.iter().position(|l| l.contains("[controller] iteration   9:"));
    assert!(said.is_some() && last_iteration.is_some(), "{}", run.log());
    assert!(said < last_iteration, "said during the flight, not at its end:\n{}", run.log());
    assert!(run.stdout.contains("10 iterations"), "{}", run.log());
    assert!(
        run.stdout.contains("run.mcap INCOMPLETE"),
        "the summary does not pass the recording off as whole:\n{}",
        run.log()
    );
    let recording = Recording::read(&run_dir.join("run.mcap")).unwrap();
    assert!(!recording.finished && recording.chunks > 0 && recording.incomplete().is_some());
}

/// The report: one flipped byte a quarter into a real recording lost every chunk after
/// it, and a file missing its last byte passed for complete. Now `export csv` and `report` read
/// every other chunk, exit 0 as documented and say in one line what was lost, per channel; the
/// file cut by a byte is incomplete.
#[test]
fn a_damaged_recording_loses_only_its_damaged_chunk_and_says_so() {
    let sandbox = Sandbox::new("record-damage");
    // Realtime: a chunk per 40 ms of log time, so the file has about a hundred.
    let scenario =
        sandbox.file("short.toml", "[trajectory]\nduration_s = 4.0\n[timing]\nclock = \"realtime\"\n");
    let (run, json) = sandbox.fly(1, &["--scenario", scenario.to_str().unwrap()]);
    assert_eq!(run.code, Some(0), "{}", run.log());
    let bytes = std::fs::read(recording_of(&json)).unwrap();
    let intact = Recording::from_bytes(&bytes).unwrap();
    assert!(intact.finished, "{:?}", intact.damage);

    // A byte a quarter into the file, moved into the compressed data of the chunk there.
    let chunks = mcap::Summary::read(&bytes).unwrap().unwrap().chunk_indexes;
    assert!(chunks.len() > 20, "{} chunks", chunks.len());
    let quarter = bytes.len() as u64 / 4;
    let victim = chunks.iter().find(|c| c.chunk_start_offset + c.chunk_length > quarter).unwrap();
    let data_start = victim.compressed_data_offset().unwrap();
    let at = quarter.clamp(data_start, data_start + victim.compressed_size - 1) as usize;
    let mut damaged = bytes.clone();
    damaged[at] ^= 0x20;
    let damaged_path = sandbox.dir.join("damaged.mcap");
    std::fs::write(&damaged_path, &damaged).unwrap();
    let rec = Recording::read(&damaged_path).unwrap();
    assert!(!rec.finished && rec.damage.chunks == 1 && rec.damage.messages_counted, "{:?}", rec.damage);
    let lost: u64 = rec.damage.messages.values().sum();
    assert!(lost > 0, "{:?}", rec.damage);
    assert_eq!(rec.messages.len() as u64 + lost, intact.messages.len() as u64);
    let state_lost = rec.damage.messages.get(&rec.channel_id("/state").unwrap()).copied().unwrap_or(0);
    assert_eq!(rec.count(Topic::State) as u64 + state_lost, intact.count(Topic::State) as u64);

    let damaged_arg = damaged_path.to_str().unwrap();
    let csv_dir = sandbox.dir.join("csv");
    let out = output(
        &mut sandbox.tool("export", &["csv", damaged_arg, "--all-rows", "--out", csv_dir.to_str().unwrap()]),
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let said: Vec<&str> = err.lines().filter(|l| l.contains("messages lost")).collect();
    assert_eq!(said.len(), 1, "one line:\n{err}");
    assert!(said[0].contains("is incomplete") && said[0].contains("damaged: 1 stretch"), "{err}");
    if state_lost > 0 {
        assert!(said[0].contains(&format!("/state {state_lost}")), "{err}");
    }
    let rows = std::fs::read_to_string(csv_dir.join("state.csv")).unwrap().lines().count() - 1;
    assert_eq!(rows, rec.count(Topic::State), "every state of every other chunk is exported");

    let report_dir = sandbox.dir.join("report");
    let out = output(&mut sandbox.tool("report", &[damaged_arg, "--out", report_dir.to_str().unwrap()]));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    let said: Vec<&str> = stdout.lines().filter(|l| l.contains("messages lost")).collect();
    assert!(said.len() == 1 && said[0].contains("file: INCOMPLETE"), "{stdout}");

    // One byte short: the end magic is cut, and nothing passes it off as complete.
    let cut_path = sandbox.dir.join("cut.mcap");
    std::fs::write(&cut_path, &bytes[..bytes.len() - 1]).unwrap();
    let out = output(
        &mut sandbox.tool("report", &[cut_path.to_str().unwrap(), "--out", report_dir.to_str().unwrap()]),
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && stdout.contains("file: INCOMPLETE") && stdout.contains("end magic"),
        "{stdout}"
    );
    assert!(!stdout.contains("file: complete"), "{stdout}");
    let out = output(&mut sandbox.tool(
        "export",
        &["csv", cut_path.to_str().unwrap(), "--all-rows", "--out", csv_dir.to_str().unwrap()],
    ));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && err.contains("is incomplete"), "{err}");
    let rows = std::fs::read_to_string(csv_dir.join("state.csv")).unwrap().lines().count() - 1;
    assert_eq!(rows, intact.count(Topic::State), "the data section is whole");
}
