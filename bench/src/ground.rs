//! `rlilc bench link`: the ground link as a user runs it, over plain TCP and over mutual TLS,
//! alternating in one run. Each row is a vehicle launch and its ground station launch
//! (`rlilc launch --side vehicle|ground --clock realtime --no-learner --iterations 1`, the
//! recorder on the ground) joined on loopback, each in its own iceoryx2 domain, re-executing this
//! binary as the soak does. It reads each link process's CPU from the launchers' summaries and the
//! states' age on arrival from the ground link's closing line, and judges TLS against TCP: at most
//! 10 % more CPU per side and at most 1 ms more median age (issue 28). The binary must be built
//! with the `link` feature; the bench itself is in the default build and only runs it.

use anyhow::{Context, Result, bail};
use rlilc_contract::cli::{EXIT_FAILURE, EXIT_USAGE};
use rlilc_contract::log_line;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};
use std::time::Duration;

/// Options of `rlilc bench link`.
#[derive(Debug, Clone, clap::Args)]
pub struct LinkBenchArgs {
    /// Seconds of flight per row (one iteration of a trajectory this long), 5 to 600.
    #[arg(long, default_value_t = 30, value_name = "S")]
    pub seconds: u32,

    /// Rounds, each one TCP row then one TLS row, 1 to 10: alternating, so that a machine's
    /// drift over the run falls on both.
    #[arg(long, default_value_t = 2, value_name = "N")]
    pub rounds: u32,

    /// Run directory (keys, scenario, each row's two launches). Default: runs/bench-link-<date>-<time>.
    #[arg(long, value_name = "DIR")]
    pub run_dir: Option<PathBuf>,
}

/// The goal: TLS may cost at most this much more link CPU per side than TCP [fraction].
const CPU_GOAL: f64 = 0.10;

/// The goal: TLS may add at most this much median state age [ms].
const AGE_GOAL_MS: f64 = 1.0;

/// The transports compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Transport {
    Tcp,
    Tls,
}

impl Transport {
    fn name(self) -> &'static str {
        match self {
            Transport::Tcp => "tcp",
            Transport::Tls => "tls",
        }
    }
}

/// One row's measurement.
#[derive(Debug, Clone, PartialEq)]
struct Row {
    transport: Transport,
    /// The vehicle's and the ground's link CPU [% of one core over the link's wall time].
    cpu_pct: [f64; 2],
    states: u64,
    lost: u64,
    age_p50_ms: f64,
    age_p99_ms: f64,
    wire_p50_ms: f64,
}

/// Entry point: usage errors exit 2, a failed row 1.
pub fn main(args: &LinkBenchArgs) -> ExitCode {
    if !(5..=600).contains(&args.seconds) || !(1..=10).contains(&args.rounds) {
        log_line!("rlilc: --seconds must lie in [5, 600] and --rounds in [1, 10]");
        return ExitCode::from(EXIT_USAGE);
    }
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            log_line!("rlilc: {e:#}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}

fn run(args: &LinkBenchArgs) -> Result<()> {
    let (_, stamp) = rlilc_contract::clock::utc_now();
    let dir =
        args.run_dir.clone().unwrap_or_else(|| PathBuf::from("runs").join(format!("bench-link-{stamp}")));
    std::fs::create_dir_all(&dir).with_context(|| format!("create {}", dir.display()))?;
    let exe = std::env::current_exe().context("locate the rlilc executable")?;
    let keys = dir.join("link-keys");
    if !keys.join("ca.pem").is_file() {
        let status =
            Command::new(&exe).arg("link").arg("keys").arg(&keys).status().context("run rlilc link keys")?;
        if !status.success() {
            bail!(
                "rlilc link keys {} ended with {status} (is this binary built with --features link?)",
                keys.display()
            );
        }
    }
    let scenario = dir.join("scenario.toml");
    std::fs::write(
        &scenario,
        format!("[trajectory]\nduration_s = {}.0\n[timing]\nclock = \"realtime\"\n", args.seconds),
    )
    .with_context(|| format!("write {}", scenario.display()))?;
    let mut rows = Vec::new();
    for round in 1..=args.rounds {
        for transport in [Transport::Tcp, Transport::Tls] {
            log_line!(
                "[bench] round {round}/{}: {} link, {} s of flight",
                args.rounds,
                transport.name(),
                args.seconds
            );
            let row_dir = dir.join(format!("{}-{round}", transport.name()));
            let row = fly(&exe, &scenario, &keys, &row_dir, transport).with_context(|| {
                format!("the {} row of round {round} ({})", transport.name(), row_dir.display())
            })?;
            rows.push(row);
        }
    }
    print!("{}", table(&rows));
    Ok(())
}

/// A free TCP port on loopback (bound and released: the vehicle's Zenoh listens on it next).
fn free_port() -> Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0").context("find a free port")?.local_addr()?.port())
}

/// One vehicle launch and its ground launch over `transport`; what they measured.
fn fly(exe: &Path, scenario: &Path, keys: &Path, dir: &Path, transport: Transport) -> Result<Row> {
    std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
    let endpoint = format!("{}/127.0.0.1:{}", transport.name(), free_port()?);
    let pid = std::process::id();
    let side = |side: &str, zenoh: [&str; 2]| -> Result<std::process::Child> {
        let log = std::fs::File::create(dir.join(format!("{side}.log")))?;
        let mut command = Command::new(exe);
        command
            .arg("launch")
            .args(["--side", side, "--clock", "realtime", "--no-learner", "--iterations", "1"])
            .arg("--domain")
            .arg(format!("bl{pid}{}_", &side[..1]))
            .arg("--scenario")
            .arg(scenario)
            .arg("--run-dir")
            .arg(dir.join(side))
            .arg("--summary-json")
            .arg(dir.join(format!("{side}.json")))
            .args(zenoh)
            .stdout(Stdio::null())
            .stderr(log);
        match transport {
            Transport::Tcp => command.arg("--insecure-plain-tcp"),
            Transport::Tls => command.arg("--link-keys").arg(keys),
        };
        command.spawn().with_context(|| format!("start the {side} launch"))
    };
    let mut vehicle = side("vehicle", ["--zenoh-listen", &endpoint])?;
    // The vehicle's link first, as on a real vehicle: the ground connects to it.
    std::thread::sleep(Duration::from_secs(1));
    let ground = side("ground", ["--zenoh-connect", &endpoint]);
    let mut ground = match ground {
        Ok(g) => g,
        Err(e) => {
            let _ = vehicle.kill();
            let _ = vehicle.wait();
            return Err(e);
        }
    };
    let (v, g) = (vehicle.wait()?, ground.wait()?);
    if !v.success() || !g.success() {
        bail!("the vehicle's launch ended with {v}, the ground's with {g}: see vehicle.log and ground.log");
    }
    let cpu = |side: &str| link_cpu_pct(&dir.join(format!("{side}.json")));
    let log = std::fs::read_to_string(dir.join("ground.log")).context("read ground.log")?;
    let line = log
        .lines()
        .find(|l| l.contains("states received"))
        .context("the ground link's closing line (states received ...) is not in ground.log")?;
    let mut row = parse_reception(line).with_context(|| format!("read the ground link's line {line:?}"))?;
    row.transport = transport;
    row.cpu_pct = [cpu("vehicle")?, cpu("ground")?];
    Ok(row)
}

/// The link process's CPU in a launcher's summary [% of one core over its wall time].
fn link_cpu_pct(summary: &Path) -> Result<f64> {
    let text = std::fs::read_to_string(summary).with_context(|| format!("read {}", summary.display()))?;
    let json: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("parse {}", summary.display()))?;
    let link = json["processes"]
        .as_array()
        .and_then(|p| p.iter().find(|p| p["role"] == "link"))
        .with_context(|| format!("{}: no link process", summary.display()))?;
    match (link["cpu_s"].as_f64(), link["wall_s"].as_f64()) {
        (Some(cpu), Some(wall)) if wall > 0.0 && cpu.is_finite() => Ok(100.0 * cpu / wall),
        _ => bail!("{}: the link's cpu_s and wall_s are not usable: {link}", summary.display()),
    }
}

/// The ground link's closing line (`health::Reception::describe` in rlilc-link):
/// `N states received, M lost in G gap(s); state age on arrival p50 A ms, p99 B ms, max C ms (on
/// the wire p50 D ms)`.
fn parse_reception(line: &str) -> Result<Row> {
    let before = |word: &str| -> Result<f64> {
        let at = line.find(word).with_context(|| format!("no {word:?}"))?;
        let number = line[..at].split_whitespace().last().context("no number")?;
        number.parse::<f64>().with_context(|| format!("{number:?} before {word:?}"))
    };
    let after = |word: &str| -> Result<f64> {
        let at = line.find(word).with_context(|| format!("no {word:?}"))? + word.len();
        let number = line[at..].split_whitespace().next().context("no number")?;
        number.parse::<f64>().with_context(|| format!("{number:?} after {word:?}"))
    };
    Ok(Row {
        transport: Transport::Tcp,
        cpu_pct: [0.0; 2],
        states: before(" states received")? as u64,
        lost: before(" lost in")? as u64,
        age_p50_ms: after("on arrival p50")?,
        age_p99_ms: after(", p99")?,
        wire_p50_ms: after("on the wire p50")?,
    })
}

fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    let n = values.len();
    if n == 0 {
        return 0.0;
    }
    if n % 2 == 1 { values[n / 2] } else { (values[n / 2 - 1] + values[n / 2]) / 2.0 }
}

/// The rows, then each transport's medians and the goals.
fn table(rows: &[Row]) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "\n| link | states at the ground | lost | state age p50 / p99 | on the wire p50 | link CPU, vehicle / ground |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|");
    for r in rows {
        let _ = writeln!(
            out,
            "| {} | {} | {} | {:.2} / {:.2} ms | {:.2} ms | {:.2} % / {:.2} % |",
            r.transport.name(),
            r.states,
            r.lost,
            r.age_p50_ms,
            r.age_p99_ms,
            r.wire_p50_ms,
            r.cpu_pct[0],
            r.cpu_pct[1]
        );
    }
    let of = |t: Transport, f: &dyn Fn(&Row) -> f64| {
        median(rows.iter().filter(|r| r.transport == t).map(f).collect())
    };
    let age = |t| of(t, &|r| r.age_p50_ms);
    let cpu = |t, side: usize| of(t, &|r| r.cpu_pct[side]);
    let _ = writeln!(out);
    for (side, name) in [(0, "vehicle"), (1, "ground")] {
        let (tcp, tls) = (cpu(Transport::Tcp, side), cpu(Transport::Tls, side));
        let more = if tcp > 0.0 { tls / tcp - 1.0 } else { f64::INFINITY };
        let _ = writeln!(
            out,
            "goal {}: TLS link CPU on the {name} {tls:.2} % against TCP {tcp:.2} %: {:+.1} % (at most +{:.0} %)",
            if more <= CPU_GOAL { "met" } else { "MISSED" },
            100.0 * more,
            100.0 * CPU_GOAL
        );
    }
    let added = age(Transport::Tls) - age(Transport::Tcp);
    let _ = writeln!(
        out,
        "goal {}: median state age TLS {:.2} ms against TCP {:.2} ms: {added:+.2} ms (at most +{AGE_GOAL_MS:.1} ms)",
        if added <= AGE_GOAL_MS { "met" } else { "MISSED" },
        age(Transport::Tls),
        age(Transport::Tcp)
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ground_links_closing_line_is_read_back() {
        let line = "[link] quad0: stopped on SIGTERM: 5911 states received, 3 lost in 1 gap(s); state age on \
                    arrival p50 1.06 ms, p99 1.99 ms, max 3.98 ms (on the wire p50 0.21 ms); link lost 0 time(s), 0.0 s down";
        let row = parse_reception(line).unwrap();
        assert_eq!((row.states, row.lost), (5911, 3));
        assert_eq!((row.age_p50_ms, row.age_p99_ms, row.wire_p50_ms), (1.06, 1.99, 0.21));
        assert!(parse_reception("[link] quad0: 0 states received, 0 lost in 0 gap(s)").is_err(), "no ages");
    }

    #[test]
    fn the_goals_compare_medians_of_each_transport() {
        let row = |transport, cpu: f64, age| Row {
            transport,
            cpu_pct: [cpu, cpu],
            states: 100,
            lost: 0,
            age_p50_ms: age,
            age_p99_ms: age,
            wire_p50_ms: 0.2,
        };
        let met = table(&[row(Transport::Tcp, 2.0, 1.0), row(Transport::Tls, 2.1, 1.5)]);
        assert!(
            met.contains("goal met: TLS link CPU on the vehicle 2.10 % against TCP 2.00 %: +5.0 %"),
            "{met}"
        );
        assert!(
            met.contains("goal met: median state age TLS 1.50 ms against TCP 1.00 ms: +0.50 ms"),
            "{met}"
        );
        let missed = table(&[row(Transport::Tcp, 2.0, 1.0), row(Transport::Tls, 3.0, 2.5)]);
        assert!(missed.contains("goal MISSED: TLS link CPU on the ground 3.00 %"), "{missed}");
        assert!(missed.contains("goal MISSED: median state age"), "{missed}");
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(vec![4.0, 1.0, 2.0, 3.0]), 2.5);
    }
}
