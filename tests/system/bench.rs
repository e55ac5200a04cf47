//! `rlilc bench latency`: a tiny table over every transport and pacing. No timing assertions
//! (speed goals are shown by the benchmark itself); only that every row ran with its samples.

use crate::util::*;
use std::process::Command;
use std::time::Duration;

/// Every default row: (transport label, CSV name, wait pair).
const ROWS: [(&str, &str, &str); 9] = [
    ("iceoryx2", "iceoryx2", "hybrid/spin"),
    ("iceoryx2", "iceoryx2", "hybrid/hybrid"),
    ("iceoryx2", "iceoryx2", "event/event"),
    ("iceoryx2", "iceoryx2", "spin/spin"),
    ("uds seqpacket", "uds", "block/block"),
    ("uds seqpacket", "uds", "poll/poll"),
    ("udp loopback", "udp", "block/block"),
    ("udp loopback", "udp", "poll/poll"),
    ("shm floor", "shm", "spin/spin"),
];

fn bench(sandbox: &Sandbox, args: &[&str]) -> Finished {
    let mut command = Command::new(rlilc());
    command.args(["bench", "latency", "--domain", &sandbox.domain]).args(args).current_dir(&sandbox.dir);
    Running::start(command).wait(Duration::from_secs(180))
}

#[test]
fn latency_table_and_csv_have_every_row_with_its_sample_count() {
    let sandbox = Sandbox::new("bench-latency");
    let csv = sandbox.dir.join("latency.csv");
    let run = bench(
        &sandbox,
        &["--samples", "5", "--b2b-samples", "50", "--warmup", "3", "--csv", csv.to_str().unwrap()],
    );
    assert_eq!(run.code, Some(0), "{}", run.log());

    for (pacing, n) in [("100hz", "5"), ("b2b", "50")] {
        for (label, _, waits) in ROWS {
            let found = run.stdout.lines().any(|l| {
                let cols: Vec<&str> = l.split_whitespace().collect();
                l.starts_with(label) && cols.contains(&pacing) && cols.contains(&waits) && cols.contains(&n)
            });
            assert!(found, "no table row for {label} {pacing} {waits} with n = {n}:\n{}", run.log());
        }
    }
    assert!(run.stdout.contains("goals at 100hz"), "{}", run.log());

    let text = std::fs::read_to_string(&csv)
        .unwrap_or_else(|e| panic!("read {}: {e}\n{}", csv.display(), run.log()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col =
        |name: &str| header.iter().position(|c| *c == name).unwrap_or_else(|| panic!("no {name} column"));
    // The CPU model may be quoted and hold commas: index the fields from the end of the line.
    let from_end = |name: &str| header.len() - col(name);
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    // Per pacing, the 9 rows split (on two CPUs or more) and free, and on one CPU the 4 where
    // neither side spins.
    let split = if std::thread::available_parallelism().map_or(1, |n| n.get()) >= 2 { 9 } else { 0 };
    assert_eq!(rows.len(), 2 * (split + 9 + 4), "{text}");
    for (pacing, n) in [("100hz", "5"), ("b2b", "50")] {
        for (_, transport, waits) in ROWS {
            let (driver, peer) = waits.split_once('/').unwrap();
            let field = |r: &Vec<&str>, name: &str| r[r.len() - from_end(name)].to_string();
            let row = rows.iter().find(|r| {
                [
                    field(r, "transport"),
                    field(r, "pacing"),
                    field(r, "wait_driver"),
                    field(r, "wait_peer"),
                    field(r, "placement"),
                ] == [transport, pacing, driver, peer, "free"]
            });
            let row = row.unwrap_or_else(|| panic!("no CSV row {transport} {pacing} {waits}:\n{text}"));
            assert_eq!(field(row, "n"), n, "{transport} {pacing} {waits}");
            assert!(field(row, "p50_us").parse::<f64>().unwrap() > 0.0, "{transport} {pacing} {waits}");
        }
    }
}

#[test]
fn latency_refuses_a_wait_pair_that_does_not_fit_its_transport() {
    let sandbox = Sandbox::new("bench-bad-pair");
    let run = bench(&sandbox, &["--iceoryx2-wait", "block/spin"]);
    assert_eq!(run.code, Some(2), "{}", run.log());
    assert!(run.stderr.iter().any(|l| l.contains("--iceoryx2-wait block/spin")), "{}", run.log());
}

#[test]
fn bench_help_lists_latency_but_hides_its_peer() {
    let out = output(Command::new(rlilc()).args(["bench", "--help"]));
    let help = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && help.contains("latency"), "{help}");
    assert!(!help.contains("latency-peer"), "{help}");
    let out = output(Command::new(rlilc()).args(["bench", "latency", "--help"]));
    let help = String::from_utf8_lossy(&out.stdout);
    for option in [
        "--transport",
        "--pacing",
        "--samples",
        "--warmup",
        "--load",
        "--csv",
        "--iceoryx2-wait",
        "--placement",
    ] {
        assert!(help.contains(option), "bench latency --help lacks {option}:\n{help}");
    }
}

#[test]
fn soak_refuses_a_length_it_cannot_fly() {
    for minutes in ["0", "601"] {
        let out = output(Command::new(rlilc()).args(["bench", "soak", "--minutes", minutes]));
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "--minutes {minutes}: {err}");
        assert!(err.contains("--minutes must lie in [1, 600]"), "{err}");
    }
}
