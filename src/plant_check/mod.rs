//! `rlilc plant-check`: judges any plant (the simulator, the Python plant, a bridge to a real
//! vehicle) against the plant contract, `docs/PLANT_CONTRACT.md`.
//!
//! It plays the controller ([`driver`]): resets, hover, a step in each input, command loss,
//! NaN commands, the end of the run; and judges what it saw ([`judge`]), case by case, with the
//! measured value next to the contract's bound. It checks a plant that is already running
//! (`--domain`, `--vehicle`) or starts one (`--plant-exe`, with the arguments the launcher
//! gives a plant) and then also checks that it stops cleanly.

mod driver;
pub mod judge;

use anyhow::{Context, Result, bail};
use judge::{CASE_IDS, Case, Expect, Probe, Trace, Verdict};
use rlilc_contract::cli::{EXIT_FAILURE, EXIT_USAGE, ProcessArgs};
use rlilc_contract::commander::{CommanderKey, KEY_ENV};
use rlilc_contract::config::Scenario;
use rlilc_contract::log_line;
use rlilc_contract::services::{Endpoint, Services};
use rlilc_contract::supervise::{self, Child, Program};
use rlilc_contract::{signals, trajectory};
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// Options of `rlilc plant-check` (documented on the subcommand in [`crate::cli`]).
#[derive(Debug, Clone, clap::Args)]
pub struct PlantCheckArgs {
    /// The scenario the plant flies (vehicle, clock, timing): the check derives every expected
    /// value from it. With --plant-exe it is also handed to the plant.
    #[command(flatten)]
    pub common: ProcessArgs,

    /// Start this executable as the plant, with the arguments the launcher gives a plant
    /// (`--scenario FILE --domain D --vehicle V`), check it, then stop it. Without it, the check
    /// judges the plant already running in --domain for --vehicle.
    #[arg(long, value_name = "EXE")]
    pub plant_exe: Option<PathBuf>,

    /// One more argument for the plant started by --plant-exe (repeat for several).
    #[arg(long = "plant-arg", value_name = "ARG", allow_hyphen_values = true, requires = "plant_exe")]
    pub plant_args: Vec<OsString>,

    /// With --plant-exe, pin the plant and the check to different CPUs, as the launcher pins plant
    /// and controller (`auto`, when there are two or more), or leave placement to the scheduler
    /// (`off`). A check woken on the CPU where the plant spins to its tick answers some 300 us
    /// late.
    #[arg(long, value_enum, default_value_t = crate::launch::Pinning::Auto, value_name = "MODE")]
    pub pin: crate::launch::Pinning,

    /// Also write the verdicts as JSON to this file.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,

    /// Also write every state the check saw, with its answer, as CSV to this file (to see what
    /// a failing plant did).
    #[arg(long, value_name = "FILE")]
    pub trace_csv: Option<PathBuf>,

    /// Relative tolerance of the thrust, roll, pitch and yaw responses (0.1 = 10 %). A model is
    /// exact; a real vehicle's thrust calibration may need more.
    #[arg(long, default_value_t = 0.1, value_name = "FRACTION")]
    pub tolerance: f64,

    /// How close to the trajectory's start a reset must put the vehicle, in m (and m/s, rad,
    /// rad/s). A simulator resets exactly; a vehicle that flies back settles within some.
    #[arg(long, default_value_t = 0.05, value_name = "M")]
    pub reset_tolerance: f64,

    /// Seconds to wait for the plant to come up and for each reset's answer (a real vehicle
    /// flies back to the start before it answers).
    #[arg(long, default_value_t = 15.0, value_name = "S")]
    pub timeout: f64,

    /// Do not judge this case (repeat for several); e.g. `roll` for a bridge that cannot pass
    /// U2 to its vehicle. The table shows it as SKIP.
    #[arg(long, value_name = "CASE", value_parser = clap::builder::PossibleValuesParser::new(CASE_IDS))]
    pub skip: Vec<String>,
}

/// The whole verdict.
#[derive(Debug, serde::Serialize)]
pub struct Report {
    /// What was checked: the executable, or "the running plant".
    pub plant: String,
    /// iceoryx2 domain.
    pub domain: String,
    /// Vehicle id.
    pub vehicle: String,
    /// `lockstep` or `realtime`.
    pub clock: &'static str,
    /// True when no case failed.
    pub passed: bool,
    /// Every case, in table order.
    pub cases: Vec<Case>,
    /// CPU the plant used while checked, as a fraction of one core (when the check started it).
    pub plant_cpu_fraction: Option<f64>,
    /// Wall time of the check [s].
    pub wall_s: f64,
}

impl Report {
    /// The table printed on stdout.
    pub fn render(&self) -> String {
        let mut out = format!(
            "rlilc plant-check: {} in domain {}, vehicle {}, {} clock\n",
            self.plant, self.domain, self.vehicle, self.clock
        );
        out += &format!("  {:<17} {:<6} {:<70} bound\n", "case", "result", "measured");
        for c in &self.cases {
            out += &format!("  {:<17} {:<6} {:<70} {}\n", c.id, c.verdict.word(), c.measured, c.bound);
        }
        let count = |v: Verdict| self.cases.iter().filter(|c| c.verdict == v).count();
        out += &format!(
            "{} of {} cases passed, {} failed, {} skipped",
            count(Verdict::Pass),
            self.cases.len(),
            count(Verdict::Fail),
            count(Verdict::Skip)
        );
        if let Some(cpu) = self.plant_cpu_fraction {
            out += &format!("; the plant used {:.1} % of a core", cpu * 100.0);
        }
        out += &format!(" ({:.1} s)\n", self.wall_s);
        out
    }
}

/// Entry point: exit 0 when every case passes, 1 when one fails (or the check could not run),
/// 2 for bad arguments.
pub fn main(args: PlantCheckArgs) -> ExitCode {
    signals::install();
    rlilc_contract::clock::tighten_timer_slack();
    let setup = args.common.load().map_err(|e| e.to_string()).and_then(|loaded| {
        validate(&args)?;
        judged_physics(&loaded.0)?;
        Ok(loaded)
    });
    let (scenario, endpoint) = match setup {
        Ok(v) => v,
        Err(e) => {
            log_line!("rlilc plant-check: {e}");
            return ExitCode::from(EXIT_USAGE);
        }
    };
    let report = match check(&args, &scenario, &endpoint) {
        Ok(r) => r,
        Err(e) => {
            log_line!("rlilc plant-check: {e:#}");
            return ExitCode::from(EXIT_FAILURE);
        }
    };
    print!("{}", report.render());
    if let Some(path) = &args.json {
        let json = serde_json::to_string_pretty(&report).expect("the report serializes");
        if let Err(e) = std::fs::write(path, json + "\n") {
            log_line!("rlilc plant-check: cannot write {}: {e}", path.display());
            return ExitCode::from(EXIT_FAILURE);
        }
    }
    if report.passed { ExitCode::SUCCESS } else { ExitCode::from(EXIT_FAILURE) }
}

fn validate(args: &PlantCheckArgs) -> Result<(), String> {
    if !(args.tolerance > 0.0 && args.tolerance <= 1.0) {
        return Err(format!("--tolerance must lie in (0, 1], got {}", args.tolerance));
    }
    if !(args.reset_tolerance > 0.0 && args.reset_tolerance <= 100.0) {
        return Err(format!("--reset-tolerance must lie in (0, 100] m, got {}", args.reset_tolerance));
    }
    if !(args.timeout > 0.0 && args.timeout <= 3600.0) {
        return Err(format!("--timeout must lie in (0, 3600] s, got {}", args.timeout));
    }
    Ok(())
}

/// The judge's probes predict the paper's rigid body with the true vehicle's mass, inertia and
/// arm (`[plant]` may change those); rotor lag, delays, a thrust coefficient or offset, drag and
/// air move the responses in ways it does not predict, so a scenario with them is refused here,
/// by name, rather than a correct plant failed.
fn judged_physics(scenario: &Scenario) -> Result<(), String> {
    let unjudged = scenario.terms_beyond_the_paper();
    if unjudged.is_empty() {
        return Ok(());
    }
    Err(format!(
        "the scenario's true vehicle has {}, which the judge's probes do not predict; plant-check judges \
         the contract on the paper's rigid body (mass, inertia and arm may differ from [vehicle]): remove them \
         from the scenario it is given",
        unjudged.join(", ")
    ))
}

/// What the contract promises for this scenario: the true vehicle's (`[plant]` over `[vehicle]`).
fn expect(args: &PlantCheckArgs, scenario: &Scenario) -> Expect {
    let v = &scenario.true_vehicle();
    Expect {
        clock: scenario.timing.clock,
        dt_s: scenario.timing.dt_s,
        stale_limit: scenario.timing.stale_command_periods,
        lockstep_timeout_s: scenario.timing.lockstep_timeout_s,
        mass_kg: v.mass_kg,
        gravity_m_s2: v.gravity_m_s2,
        inertia_kg_m2: [v.jxx_kg_m2, v.jyy_kg_m2, v.jzz_kg_m2],
        arm_m: v.arm_length_m,
        start_position_m: trajectory::evaluate(&scenario.trajectory, 0.0).position_m,
        noise_m: [scenario.noise.position_m, scenario.noise.velocity_m_s],
        tolerance: args.tolerance,
        reset_tolerance: args.reset_tolerance,
    }
}

/// A plant the check started: its process and the directory holding its scenario file.
struct Started {
    child: Child,
    dir: PathBuf,
    /// The commander key it was given.
    key: CommanderKey,
}

impl Drop for Started {
    fn drop(&mut self) {
        if self.child.poll().is_none() {
            self.child.stop(Duration::from_secs(5));
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Runs the check.
pub fn check(args: &PlantCheckArgs, scenario: &Scenario, endpoint: &Endpoint) -> Result<Report> {
    let began = Instant::now();
    let e = expect(args, scenario);
    let timeout = Duration::from_secs_f64(args.timeout);
    let node = endpoint.node("plant-check")?;
    let mut started = match &args.plant_exe {
        Some(exe) => Some(start_plant(args, scenario, endpoint, exe)?),
        None => None,
    };
    let mut trace = Trace::default();
    // A plant the check started has its key; a running one started by hand has none and binds
    // to the check's client.
    let key = started.as_ref().map(|s| s.key);
    match Services::open(&node, endpoint) {
        Err(err) => {
            trace.ports.push(judge::PortLine { text: err.to_string(), ok: false });
            trace.aborted = Some("the services could not be opened with the contract's types".into());
        }
        Ok(services) => {
            let mut gone = || started.as_mut().and_then(|s| s.child.poll()).map(|exit| exit.to_string());
            match wait_for_plant(&services, scenario, timeout, &mut gone) {
                Err(why) => trace.aborted = Some(why),
                Ok(()) => {
                    let probe = Probe::new(&e);
                    match driver::Driver::new(&services, scenario, key, probe, timeout, &mut gone) {
                        Err(why) => bail!(why),
                        Ok(mut d) => {
                            let outcome = d.run();
                            trace = std::mem::take(&mut d.trace);
                            trace.aborted = outcome.err();
                        }
                    }
                }
            }
        }
    }
    if let Some(why) = &trace.aborted {
        log_line!("[plant-check] stopped early: {why}");
    }
    if let Some(path) = &args.trace_csv {
        std::fs::write(path, trace_csv(&trace)?).with_context(|| format!("write {}", path.display()))?;
    }
    let mut cases = judge::judge(&trace, &e);
    let mut plant_cpu_fraction = None;
    if let Some(s) = started.as_mut() {
        let (stop_case, cpu) = stop_plant(s);
        cases.push(stop_case);
        plant_cpu_fraction = cpu;
    }
    for c in cases.iter_mut().filter(|c| args.skip.iter().any(|s| s == c.id)) {
        c.verdict = Verdict::Skip;
    }
    Ok(Report {
        plant: args
            .plant_exe
            .as_ref()
            .map_or_else(|| "the running plant".into(), |p| p.display().to_string()),
        domain: endpoint.domain.clone(),
        vehicle: endpoint.vehicle.clone(),
        clock: scenario.timing.clock.name(),
        passed: cases.iter().all(|c| c.verdict != Verdict::Fail),
        cases,
        plant_cpu_fraction,
        wall_s: began.elapsed().as_secs_f64(),
    })
}

/// Starts the plant under test in its own scenario directory, refusing a busy domain the way the
/// launcher does.
fn start_plant(
    args: &PlantCheckArgs,
    scenario: &Scenario,
    endpoint: &Endpoint,
    exe: &Path,
) -> Result<Started> {
    endpoint.ensure_vacant("pipeline")?;
    endpoint.remove_stale_resources()?;
    let dir = std::env::temp_dir().join(format!("rlilc-plant-check-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("create {}", dir.display()))?;
    let scenario_file = dir.join("scenario.toml");
    std::fs::write(&scenario_file, scenario.to_toml())
        .with_context(|| format!("write {}", scenario_file.display()))?;
    let mut plant_args = args.common.for_child(&scenario_file).to_args();
    plant_args.extend(args.plant_args.iter().cloned());
    // The launcher's placement: the plant on the last CPU, its controller (here: the check) on the
    // one before.
    let cpus = supervise::available_cpus();
    let pinned = args.pin == crate::launch::Pinning::Auto && cpus >= 2;
    if pinned {
        supervise::pin_current_thread(&[cpus - 2])?;
    }
    // A key, as a launch gives one: the check's own resets carry it, the stranger's do not.
    let key = CommanderKey::generate()?;
    let program = Program {
        exe: exe.to_path_buf(),
        args: plant_args,
        cpu: pinned.then_some(cpus - 1),
        env: vec![(KEY_ENV.into(), key.env_value().into())],
        ..Program::default()
    };
    let child = Child::spawn("plant", &program)?;
    log_line!("[plant-check] started {} (pid {})", exe.display(), child.pid);
    Ok(Started { child, dir, key })
}

/// Waits until something publishes states (the plant is up).
fn wait_for_plant(
    services: &Services,
    scenario: &Scenario,
    timeout: Duration,
    gone: &mut dyn FnMut() -> Option<String>,
) -> Result<(), String> {
    let deadline = Instant::now() + timeout;
    while services.state.publishers() == 0 {
        if let Some(why) = gone() {
            return Err(format!("the plant {why} before it published states"));
        }
        if Instant::now() > deadline || signals::stop_requested() {
            return Err(format!(
                "nothing published states within {:.1} s: is a plant running?",
                timeout.as_secs_f64()
            ));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    // The contract asks for the state publisher last; a plant that opens its ports in another
    // order gets a moment for the rest before the census counts them.
    let grace = Instant::now() + Duration::from_secs(2);
    while !driver::plant_ports_up(services, scenario) && Instant::now() < grace {
        std::thread::sleep(Duration::from_millis(5));
    }
    Ok(())
}

/// Stops a plant the check started (SIGTERM) and judges how: it must exit 0 within 5 s. Also
/// returns the CPU it used, as a fraction of a core.
fn stop_plant(s: &mut Started) -> (Case, Option<f64>) {
    let bound = "exits 0 within 5 s of SIGTERM".to_string();
    let measured = match s.child.poll() {
        Some(exit) => Err(format!("had already ended: {exit}")),
        None => {
            let asked = Instant::now();
            let exit = s.child.stop(Duration::from_secs(5));
            let took = asked.elapsed().as_secs_f64();
            if exit.success() {
                Ok(format!("exited 0 after {:.0} ms", took * 1e3))
            } else {
                Err(format!("{exit} after {took:.1} s"))
            }
        }
    };
    let cpu = (s.child.ran > Duration::ZERO).then(|| s.child.cpu.as_secs_f64() / s.child.ran.as_secs_f64());
    let case = match measured {
        Ok(m) => Case { id: "stop", verdict: Verdict::Pass, measured: m, bound },
        Err(m) => Case { id: "stop", verdict: Verdict::Fail, measured: m, bound },
    };
    (case, cpu)
}

/// The trace as CSV: one row per state, with the segment and the answer's inputs (the header is
/// [`TraceRow`]'s field names).
fn trace_csv(trace: &Trace) -> Result<String> {
    let mut writer = csv::Writer::from_writer(Vec::new());
    for seen in &trace.states {
        let s = &seen.state;
        let (p, v) = if s.flags & rlilc_contract::wire::state_flags::GROUND_TRUTH != 0 {
            (s.true_position_m, s.true_velocity_m_s)
        } else {
            (s.measured_position_m, s.measured_velocity_m_s)
        };
        let (a, w) = (s.attitude_rad, s.attitude_rate_rad_s);
        let u = seen.answer.map(|c| c.inputs);
        writer.serialize(TraceRow {
            seq: s.seq,
            iteration: s.iteration,
            sample: s.sample,
            published_ns: s.published_ns,
            received_ns: seen.received_ns,
            segment: format!("{:?}", seen.segment),
            flags: s.flags,
            stale_periods: s.stale_periods,
            applied_command_seq: (s.applied_command_seq != rlilc_contract::wire::NO_COMMAND)
                .then_some(s.applied_command_seq),
            x_m: p[0],
            y_m: p[1],
            z_m: p[2],
            vx_m_s: v[0],
            vy_m_s: v[1],
            vz_m_s: v[2],
            roll_rad: a[0],
            pitch_rad: a[1],
            yaw_rad: a[2],
            roll_rate_rad_s: w[0],
            pitch_rate_rad_s: w[1],
            yaw_rate_rad_s: w[2],
            answer_seq: seen.answer.map(|c| c.seq),
            u1_n: u.map(|u| u[0]),
            u2_n: u.map(|u| u[1]),
            u3_n: u.map(|u| u[2]),
            u4_n_m: u.map(|u| u[3]),
        })?;
    }
    Ok(String::from_utf8(writer.into_inner()?)?)
}

/// One state of the trace and the command that answered it (empty cells: none did).
#[derive(Debug, serde::Serialize)]
struct TraceRow {
    seq: u64,
    iteration: u32,
    sample: u32,
    published_ns: u64,
    received_ns: u64,
    segment: String,
    flags: u32,
    stale_periods: u32,
    applied_command_seq: Option<u64>,
    x_m: f64,
    y_m: f64,
    z_m: f64,
    vx_m_s: f64,
    vy_m_s: f64,
    vz_m_s: f64,
    roll_rad: f64,
    pitch_rad: f64,
    yaw_rad: f64,
    roll_rate_rad_s: f64,
    pitch_rate_rad_s: f64,
    yaw_rate_rad_s: f64,
    answer_seq: Option<u64>,
    u1_n: Option<f64>,
    u2_n: Option<f64>,
    u3_n: Option<f64>,
    u4_n_m: Option<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_true_vehicle_is_judged_by_its_mass_and_physics_the_probes_cannot_predict_are_refused() {
        let heavier = Scenario::from_toml("[plant]\nmass_kg = 1.875\n", "test").unwrap();
        assert_eq!(judged_physics(&heavier), Ok(()));
        let late =
            Scenario::from_toml("[plant]\ncommand_delay_s = 0.04\nrotor_drag_s_m = 0.01\n", "test").unwrap();
        let refused = judged_physics(&late).unwrap_err();
        assert!(refused.contains("command_delay_s, rotor_drag_s_m"), "{refused}");
    }
}
