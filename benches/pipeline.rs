//! The pipeline through its real processes: how fast lockstep flies, and the loop latency at
//! 100 Hz in realtime mode for each waiting strategy, with the CPU each process used.
//!
//! `cargo bench --bench pipeline` (about 2 minutes; `RLILC_BENCH_REALTIME_S` sets the flight
//! length of each realtime row, default 20 s). Writes `target/bench-pipeline.csv`.

use serde_json::Value;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

fn launch(dir: &Path, name: &str, args: &[&str]) -> Value {
    let summary = dir.join(format!("{name}.json"));
    let status = Command::new(env!("CARGO_BIN_EXE_rlilc"))
        .arg("launch")
        .args(["--no-learner", "--domain", &format!("rlbench{}_", std::process::id())])
        .args(["--run-dir".as_ref(), dir.join(name).as_os_str()])
        .args(["--summary-json".as_ref(), summary.as_os_str()])
        .args(args)
        .stderr(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .status()
        .expect("start rlilc");
    assert!(status.success(), "rlilc launch {args:?} failed: {status}");
    serde_json::from_str(&std::fs::read_to_string(&summary).expect("summary written"))
        .expect("summary is JSON")
}

fn us(v: &Value) -> f64 {
    v.as_u64().unwrap_or(0) as f64 / 1e3
}

/// The CSV's latency columns: count, p50, p90, p99, p99.9, max [us].
fn latency_csv(l: &Value) -> String {
    let [p50, p90, p99, p999, max] = ["p50", "p90", "p99", "p999", "max"].map(|k| us(&l[k]));
    format!("{},{p50},{p90},{p99},{p999},{max}", l["count"])
}

fn cpu_percent(summary: &Value, role: &str) -> f64 {
    let p = summary["processes"].as_array().unwrap().iter().find(|p| p["role"] == role).unwrap();
    100.0 * p["cpu_s"].as_f64().unwrap() / p["wall_s"].as_f64().unwrap()
}

fn main() {
    let dir =
        PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("bench-pipeline-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut csv = String::from(
        "clock,plant_wait,controller_wait,samples,p50_us,p90_us,p99_us,p999_us,max_us,flight_ms_median,deadline_misses,jitter_p99_us,plant_cpu_pct,controller_cpu_pct\n",
    );

    println!("lockstep: 60 s landing through the processes, 20 iterations per row");
    println!(
        "  plant/controller wait   flight median [ms]   fastest [ms]   x real time   loop p50 / p99 [us]"
    );
    for (pw, cw) in [("hybrid", "hybrid"), ("event", "event")] {
        let s = launch(
            &dir,
            &format!("lockstep-{pw}-{cw}"),
            &["--iterations", "20", "--plant-wait", pw, "--controller-wait", cw],
        );
        let mut walls: Vec<f64> =
            s["iterations"].as_array().unwrap().iter().map(|i| i["wall_s"].as_f64().unwrap() * 1e3).collect();
        walls.sort_by(f64::total_cmp);
        let median = walls[walls.len() / 2];
        let l = &s["latency_ns"];
        println!(
            "  {:<21}   {:>18.1}   {:>12.1}   {:>11.0}   {:.1} / {:.1}",
            format!("{pw}/{cw}"),
            median,
            walls[0],
            60e3 / median,
            us(&l["p50"]),
            us(&l["p99"])
        );
        let _ = writeln!(
            csv,
            "lockstep,{pw},{cw},{},{median},,,{:.1},{:.1}",
            latency_csv(l),
            cpu_percent(&s, "plant"),
            cpu_percent(&s, "controller")
        );
    }

    let seconds: f64 =
        std::env::var("RLILC_BENCH_REALTIME_S").ok().and_then(|v| v.parse().ok()).unwrap_or(20.0);
    let scenario = dir.join("realtime.toml");
    std::fs::write(&scenario, format!("[trajectory]\nduration_s = {seconds}\n")).unwrap();
    println!(
        "\nrealtime at 100 Hz: {seconds} s of the landing per row; loop = state published -> command at the plant"
    );
    println!(
        "  plant/controller wait   samples   p50 [us]   p90 [us]   p99 [us]  p99.9 [us]   max [us]   misses   jitter p99 [us]   CPU plant / controller"
    );
    for (pw, cw) in
        [("hybrid", "spin"), ("hybrid", "hybrid"), ("event", "event"), ("spin", "event"), ("event", "spin")]
    {
        let s = launch(
            &dir,
            &format!("realtime-{pw}-{cw}"),
            &[
                "--clock",
                "realtime",
                "--iterations",
                "1",
                "--scenario",
                scenario.to_str().unwrap(),
                "--plant-wait",
                pw,
                "--controller-wait",
                cw,
            ],
        );
        let l = &s["latency_ns"];
        let (plant, controller) = (cpu_percent(&s, "plant"), cpu_percent(&s, "controller"));
        println!(
            "  {:<21}   {:>7}   {:>8.1}   {:>8.1}   {:>8.1}   {:>9.1}   {:>8.1}   {:>6}   {:>15.1}   {:>5.1} % / {:>5.1} %",
            format!("{pw}/{cw}"),
            l["count"],
            us(&l["p50"]),
            us(&l["p90"]),
            us(&l["p99"]),
            us(&l["p999"]),
            us(&l["max"]),
            s["deadline_misses"],
            us(&s["period_jitter_ns"]["p99"]),
            plant,
            controller
        );
        let _ = writeln!(
            csv,
            "realtime,{pw},{cw},{},,{},{},{plant:.1},{controller:.1}",
            latency_csv(l),
            s["deadline_misses"],
            us(&s["period_jitter_ns"]["p99"])
        );
    }
    let out = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("../bench-pipeline.csv");
    std::fs::write(&out, csv).unwrap();
    println!("\nwrote {}", out.display());
    let _ = std::fs::remove_dir_all(&dir);
}
