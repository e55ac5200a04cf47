//! `rlilc launch`: start the pipeline's processes, supervise them, summarise the run.
//!
//! Order of events: validate the scenario, refuse to share a domain with a running pipeline,
//! sweep resources that killed processes left behind, write the effective scenario into the run
//! directory (every child reads that file, so all run the same numbers), subscribe to the
//! reports, then start each child (the recorder first, unless `--no-recorder`) and wait until
//! its services are up before the next. While they run, any child that dies is named with how it
//! died; the others are stopped (the plant after a grace period in which its failsafe holds the
//! vehicle, the recorder last) and the launcher exits non-zero; an observer that dies (the
//! recorder, the live view) is reported, the flight goes on, and the launch still ends failed
//! (exit 3, a FAILED line naming it), like any child's death. When the controller finishes, the rest are stopped and the summary
//! printed. A fleet (`--vehicles N`) is N such vehicles, each its own plant and controller, with
//! one recorder and one learner; the run ends when every controller has finished. With `--side`
//! the pipeline is split over two hosts joined by a link process on each (`docs/GROUND.md`): the
//! vehicle side runs link, plants and controllers; the ground side recorder, live view, link and
//! learner, and ends when the vehicle's plants say the run is over.

use crate::integrations::{Side, ZenohArgs};
use crate::summary::{ProcessUse, Status, Summaries, Summary};
use anyhow::{Context, Result, bail};
use rlilc_contract::cli::{Override, ProcessArgs};
use rlilc_contract::config::{Clock, Scenario, WaitStrategy};
use rlilc_contract::log_line;
use rlilc_contract::services::{Depth, Endpoint, IpcContext, Services, Subscriber};
use rlilc_contract::signals;
use rlilc_contract::steal::StealMeter;
use rlilc_contract::supervise::{Child, Exit, Program, available_cpus};
use rlilc_contract::wire::{IterationReport, LoopStats, Method};
use rlilc_learner::process::{LearnerArgs, LearnerEnv};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// How often the launcher looks at its children and the reports.
const SUPERVISION_PERIOD: Duration = Duration::from_millis(50);

/// Exit code when a child process failed.
pub const EXIT_CHILD_FAILED: u8 = 3;

/// Options of `rlilc launch` (documented on the subcommand in [`crate::cli`]).
#[derive(Debug, Clone, clap::Args)]
pub struct LaunchArgs {
    #[command(flatten)]
    pub common: ProcessArgs,

    /// Iterations of the trajectory to fly (overrides `run.iterations`): 1 to 1000, and at most
    /// 6001000 samples in all (1000 iterations of the 60 s landing).
    #[arg(long, value_name = "N")]
    pub iterations: Option<u32>,

    /// Control law (overrides `run.method`).
    #[arg(long, value_enum, value_name = "METHOD")]
    pub method: Option<Method>,

    /// How the plant waits for commands (overrides `timing.plant_wait`).
    #[arg(long, value_enum, value_name = "STRATEGY")]
    pub plant_wait: Option<WaitStrategy>,

    /// How the controller waits for states (overrides `timing.controller_wait`).
    #[arg(long, value_enum, value_name = "STRATEGY")]
    pub controller_wait: Option<WaitStrategy>,

    /// Directory for this run's files (effective scenario, controller state). Default:
    /// runs/<date>-<time>-<pid>.
    #[arg(long, value_name = "DIR")]
    pub run_dir: Option<PathBuf>,

    /// Also write the summary as JSON to this file (its directory must exist; checked before the
    /// flight). Keys carry their unit (`total_error_m_s`, `rms_m`, `settling_time_s`,
    /// `latency_ns`, `wall_time_s`); counts and ratios have none.
    #[arg(long, value_name = "FILE")]
    pub summary_json: Option<PathBuf>,

    /// Which plant flies: `sim`, the built-in simulator; `mavlink`, a PX4 vehicle through
    /// `rlilc bridge mavlink` (realtime only; its options go in --plant-arg, e.g.
    /// `--plant-arg=--connect=udpin:0.0.0.0:14541`; docs/HIL.md).
    #[arg(long, value_enum, default_value_t = PlantKind::Sim, value_name = "PLANT", conflicts_with = "plant_exe")]
    pub plant: PlantKind,

    /// Run this executable as the plant instead: a bridge to a real vehicle or another
    /// simulator (bridges/python/rlilc-plant-py is the Python plant). It gets
    /// `--scenario FILE --domain D --vehicle V` and must keep the plant contract,
    /// docs/PLANT_CONTRACT.md; `rlilc plant-check --plant-exe EXE` judges one.
    #[arg(long, value_name = "EXE")]
    pub plant_exe: Option<PathBuf>,

    /// One more argument for the plant (repeat for several), e.g. a bridge's connection.
    #[arg(long = "plant-arg", value_name = "ARG", allow_hyphen_values = true)]
    pub plant_args: Vec<std::ffi::OsString>,

    /// Where plant and controller run. `auto`: on different CPUs when the machine has two or
    /// more (a process woken by its peer is otherwise often queued behind the peer's spin on the
    /// same CPU: hundreds of microseconds). `same` (realtime, at realtime priority): each
    /// vehicle's plant and controller on one CPU, the controller one priority above the plant and
    /// waiting on its event, so that a state preempts the plant at once on a CPU that is awake.
    /// On a VM whose host is busy, `same` has a 7x slower median (about 80 us) but a 10x shorter
    /// p99 and a 4x shorter p99.9, since nothing waits for the host to wake a sleeping vCPU
    /// (docs/BENCHMARKS.md). `off` leaves placement to the scheduler.
    #[arg(long, value_enum, default_value_t = Pinning::Auto, value_name = "MODE")]
    pub pin: Pinning,

    /// Realtime clock: run plant and controller at SCHED_FIFO with this priority (1-99; 0 keeps
    /// the normal scheduler), so that nothing at normal priority delays their wake-up: with two
    /// CPU hogs beside a flight it kept loop p99 at 68 us instead of 6.4 ms (docs/BENCHMARKS.md).
    /// Needs root or CAP_SYS_NICE (or an RLIMIT_RTPRIO that allows it); without it the launcher
    /// says so and they run at normal priority. Their spins are bounded (timing.tick_spin_us,
    /// timing.spin_budget_us) and the kernel's realtime throttling leaves 5 % to the rest.
    #[arg(long, default_value_t = 50, value_name = "PRIO")]
    pub realtime_priority: u8,

    /// Keep the controller's saved learning state of an earlier launch with the same --run-dir
    /// and resume from it (default: start afresh).
    #[arg(long)]
    pub resume: bool,

    /// Fly the scenario's ILC gains as they are, without training the learner first.
    #[arg(long, conflicts_with = "gains")]
    pub no_learner: bool,

    /// Fly the gains of this learned-gains file (from an earlier `rlilc learner`), no training.
    /// They must be learned for the scenario's ILC mode and lie inside its `[rl]` bounds.
    #[arg(long, value_name = "FILE")]
    pub gains: Option<PathBuf>,

    /// Where the learner flies its evaluations: `twin` (in-process, seconds) or `live`
    /// (through this pipeline's plant and controller; a fleet's vehicles fly one candidate each
    /// at once, and learn what the twin learns).
    #[arg(long, value_enum, default_value_t = LearnerEnv::Twin, value_name = "ENV")]
    pub learner_env: LearnerEnv,

    /// After training, the learner also evaluates every point of its grid (1,681 by default) to
    /// show the fixed-gain optimum in the summary: seconds in the twin, days of flying live.
    #[arg(long, conflicts_with_all = ["gains", "no_learner"])]
    pub grid_search: bool,

    /// Seconds to wait for each child's services to come up, in (0, 3600]. A bridge's plant
    /// comes up once its vehicle is armed at the trajectory's start: allow for the climb.
    #[arg(long, default_value_t = 15.0, value_name = "S")]
    pub ready_timeout: f64,

    /// Seconds the plant keeps flying (its failsafe) after another child died, before it is
    /// stopped too; in [0, 60].
    #[arg(long, default_value_t = 0.5, value_name = "S")]
    pub failsafe_grace: f64,

    /// Fly this many vehicles side by side (overrides `fleet.vehicles`; 1 to 16). Vehicle 1 is
    /// --vehicle and the others count on from it (quad0, quad1, ...; alpha, alpha-2, ...), each
    /// with its own plant and controller, seed `seed + k - 1` and the changes of the scenario's
    /// k-th `[[fleet.vehicle]]` entry. One recorder records them all into one file and one
    /// learner trains for all (docs/FLEET.md).
    #[arg(long, value_name = "N")]
    pub vehicles: Option<u32>,

    /// Stream the pipeline live to Foxglove: a WebSocket server on HOST:PORT (default
    /// 127.0.0.1:8765; port 0 picks a free one and logs it) with the recording's channels and
    /// schemas. In Foxglove: Open connection, Foxglove WebSocket, ws://HOST:PORT. A host other
    /// than a loopback address (127.0.0.1, ::1, localhost) needs --live-expose. Needs the `live`
    /// feature (`cargo build --release --features live`).
    #[arg(long, value_name = "HOST:PORT", num_args = 0..=1, default_missing_value = crate::integrations::DEFAULT_LISTEN)]
    pub live: Option<String>,

    /// Let --live listen on a non-loopback address (0.0.0.0, a LAN address, a host name): every
    /// channel of the pipeline is then served, read-only, to anyone who can reach it, with no
    /// authentication or encryption; the live view says so in a WARNING line.
    #[arg(long, requires = "live")]
    pub live_expose: bool,

    /// Do not record the run (by default the recorder writes every service into run.mcap in the
    /// run directory; `rlilc report` and `rlilc export csv` read it).
    #[arg(long)]
    pub no_recorder: bool,

    /// Start one side of a vehicle and its ground station on two hosts, joined over Zenoh
    /// (docs/GROUND.md): `vehicle` runs the plants and controllers and sends their streams;
    /// `ground` runs the recorder, the learner (its gains deployed across the link, acknowledged
    /// by the vehicle's controller) and the live view, and ends when the vehicle's run does.
    /// Realtime clock only. Give both sides the same scenario and learner options. The link is
    /// mutual TLS with the keys of `rlilc link keys` (--link-keys, default link-keys/). Needs the
    /// `link` feature (`cargo build --release --features link`).
    #[arg(long, value_enum, value_name = "SIDE")]
    pub side: Option<Side>,

    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// `--plant` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PlantKind {
    /// The built-in simulator (`rlilc plant`).
    Sim,
    /// A PX4 vehicle over MAVLink (`rlilc bridge mavlink`).
    Mavlink,
}

/// `--pin` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Pinning {
    /// Plant on the last CPU, controller on the one before, when there are at least two.
    Auto,
    /// Vehicle k's plant and controller both on CPU `cpus - 1 - k mod cpus`, the controller one
    /// realtime priority above its plant and waiting on its event.
    Same,
    /// No pinning.
    Off,
}

impl Pinning {
    /// The CPUs of vehicle `k`'s plant and controller on a machine with `cpus` of them.
    fn loop_cpus(self, k: usize, cpus: usize) -> (Option<usize>, Option<usize>) {
        match self {
            Self::Auto if cpus >= 2 => (Some(cpus - 1), Some(cpus - 2)),
            // The vehicles take the CPUs in turn, from the last.
            Self::Same => {
                let cpu = cpus - 1 - k % cpus;
                (Some(cpu), Some(cpu))
            }
            Self::Auto | Self::Off => (None, None),
        }
    }
}

/// A launch that could not start: bad input (exit 2) or anything else (exit 1).
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// Scenario or arguments invalid.
    #[error("{0}")]
    Usage(String),
    /// Something else failed.
    #[error(transparent)]
    Other(#[from] anyhow::Error),
}

impl LaunchArgs {
    /// The effective scenario: file or built-in, with every command-line override applied.
    pub fn scenario(&self) -> Result<Scenario, LaunchError> {
        self.common
            .scenario_with(&[
                ("--iterations", self.iterations.map(Override::Iterations)),
                ("--method", self.method.map(Override::Method)),
                ("--plant-wait", self.plant_wait.map(Override::PlantWait)),
                ("--controller-wait", self.controller_wait.map(Override::ControllerWait)),
                // A controller sharing its plant's CPU above the plant's priority must sleep
                // while it waits: spinning, it would hold the CPU the plant needs.
                (
                    "--pin same",
                    (self.pin == Pinning::Same && self.controller_wait.is_none())
                        .then_some(Override::ControllerWait(WaitStrategy::Event)),
                ),
                ("--vehicles", self.vehicles.map(Override::Vehicles)),
            ])
            .map_err(|e| LaunchError::Usage(e.to_string()))
    }
}

/// How the run ended.
#[derive(Debug)]
pub enum Outcome {
    /// Every iteration flown.
    Completed(Summaries),
    /// A child failed.
    ChildFailed(Summaries),
    /// Interrupted by a signal.
    Interrupted(Summaries),
}

/// Runs the whole launch.
pub fn launch(args: &LaunchArgs) -> Result<Outcome, LaunchError> {
    let scenario = args.scenario()?;
    let endpoint = args.common.endpoint().map_err(|e| LaunchError::Usage(e.to_string()))?;
    // Every option is checked before anything starts: a bad one never costs a flight.
    if args.plant == PlantKind::Mavlink && scenario.timing.clock != Clock::Realtime {
        return Err(LaunchError::Usage(
            "--plant mavlink flies a real vehicle, which cannot wait for commands: add --clock realtime"
                .into(),
        ));
    }
    if let Err(e) = endpoint.fleet(scenario.fleet.vehicles) {
        return Err(LaunchError::Usage(format!(
            "invalid value for --vehicle: the ids of {} vehicles derive from it, and {e}",
            scenario.fleet.vehicles
        )));
    }
    #[cfg(feature = "live")]
    if let Some(listen) = &args.live {
        rlilc_live::check_listen(listen, args.live_expose, LAUNCH_LIVE_OPTIONS)
            .map_err(LaunchError::Usage)?;
    }
    #[cfg(not(feature = "live"))]
    if args.live.is_some() || args.live_expose {
        return Err(LaunchError::Usage(crate::integrations::LIVE_OFF.into()));
    }
    check_side(args, &scenario)?;
    if args.resume && scenario.fleet.vehicles > 1 {
        return Err(LaunchError::Usage(
            "--resume continues one vehicle's run; a fleet's (--vehicles or fleet.vehicles above 1) cannot be resumed yet"
                .into(),
        ));
    }
    if args.pin == Pinning::Same
        && (scenario.timing.clock != Clock::Realtime || !(1..=98).contains(&args.realtime_priority))
    {
        return Err(LaunchError::Usage(
            "--pin same puts each plant and its controller on one CPU, which works only when the \
             controller preempts the plant: it needs --clock realtime and a --realtime-priority of 1 to 98"
                .into(),
        ));
    }
    if args.pin == Pinning::Same && scenario.timing.controller_wait != WaitStrategy::Event {
        return Err(LaunchError::Usage(format!(
            "--pin same needs a controller that waits on its event: one that spins ({}) holds the CPU its \
             plant needs (drop --controller-wait or give event)",
            scenario.timing.controller_wait.name()
        )));
    }
    if args.realtime_priority > 99 {
        return Err(LaunchError::Usage(format!(
            "invalid value for --realtime-priority: must lie in [0, 99], got {}",
            args.realtime_priority
        )));
    }
    if !(args.ready_timeout > 0.0 && args.ready_timeout <= 3600.0) {
        return Err(LaunchError::Usage(format!(
            "invalid value for --ready-timeout: must lie in (0, 3600] s, got {:?}",
            args.ready_timeout
        )));
    }
    if !(0.0..=60.0).contains(&args.failsafe_grace) {
        return Err(LaunchError::Usage(format!(
            "invalid value for --failsafe-grace: must lie in [0, 60] s, got {:?}",
            args.failsafe_grace
        )));
    }
    if let Some(path) = &args.summary_json {
        let bad = |why: &str| {
            let shown = rlilc_contract::config::shorten(&path.display().to_string());
            Err(LaunchError::Usage(format!("invalid value for --summary-json: {shown} {why}")))
        };
        let parent = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => std::path::Path::new("."),
        };
        if path.is_dir() {
            return bad("is a directory; give a file name");
        }
        if !parent.is_dir() {
            return bad("is in a directory that does not exist");
        }
        // Can the file be written? Open it without truncating (or create it and remove it again).
        let existed = path.exists();
        if let Err(e) = std::fs::OpenOptions::new().append(true).create(true).open(path) {
            return bad(&format!("cannot be written: {e}"));
        }
        if !existed {
            let _ = std::fs::remove_file(path);
        }
    }
    if let Some(path) = &args.gains {
        rlilc_contract::gains_file::LearnedGains::read_for(path, &scenario)
            .map_err(|e| LaunchError::Usage(format!("invalid value for --gains: {e}")))?;
    }
    let run_dir = args.run_dir.clone().unwrap_or_else(rlilc_contract::cli::default_run_dir);
    let resume = if args.resume {
        let learner_runs = scenario.run.method == Method::Ilc && !args.no_learner && args.gains.is_none();
        Some(Resume::read(&run_dir, &scenario, learner_runs)?)
    } else {
        None
    };
    let outcome = supervise(args, &scenario, &endpoint, run_dir, resume)?;
    let (Outcome::Completed(summary) | Outcome::ChildFailed(summary) | Outcome::Interrupted(summary)) =
        &outcome;
    if let Some(what) = summary.non_finite() {
        return Err(LaunchError::Other(anyhow::anyhow!(
            "the run gave a result that is not a finite number: {what}"
        )));
    }
    Ok(outcome)
}

/// How `launch` names the live view's options.
#[cfg(feature = "live")]
const LAUNCH_LIVE_OPTIONS: rlilc_live::ListenOptions =
    rlilc_live::ListenOptions { listen: "--live", expose: "--live-expose" };

/// The controller's learning state in the run directory (each vehicle's directory in a fleet).
const CONTROLLER_STATE_FILE: &str = "controller-state.bin";

/// What `--resume` found in the run directory, read and held to the scenario's bounds before
/// anything starts: a file that is damaged, foreign or out of bounds is bad input (exit 2).
struct Resume {
    /// The controller's saved learning, if there is a state file.
    controller: Option<rlilc_controller::persist::Saved>,
    /// The learner's state is there and the learner is to resume from it (the controller has
    /// no run to fly on from).
    learner: bool,
}

impl Resume {
    /// Reads the state files of the single-vehicle run in `run_dir` (a fleet is not resumed; the
    /// learner's only when `learner_runs`, the launch training one) and says in one line when
    /// there is nothing to resume: the launch then starts afresh, as a crash-and-restart loop
    /// that always passes `--resume` expects of its first launch.
    fn read(run_dir: &std::path::Path, scenario: &Scenario, learner_runs: bool) -> Result<Self, LaunchError> {
        let usage = |e: String| LaunchError::Usage(format!("--resume: {e}"));
        let vehicle = scenario.fleet_scenarios().map_err(|e| usage(e.to_string()))?.remove(0);
        let controller_file = run_dir.join(CONTROLLER_STATE_FILE);
        let expected = rlilc_controller::persist::Expected::of(&vehicle);
        let controller = rlilc_controller::persist::load(&controller_file, &expected).map_err(|e| {
            if e.is_bad_file() { usage(e.to_string()) } else { LaunchError::Other(anyhow::Error::new(e)) }
        })?;
        // The learner runs again only when the controller has no run to fly on from (no file, or
        // one saved during the learner's live evaluations): only then is its file read.
        let learner_file = run_dir.join(rlilc_learner::process::LEARNER_STATE_FILE);
        let learner = match &controller {
            _ if !learner_runs => false,
            Some(saved) if saved.last_iteration.is_some() => false,
            _ => rlilc_learner::process::read_state(&learner_file, &vehicle)
                .map_err(|e| match e.downcast_ref::<rlilc_learner::output::BadStateFile>() {
                    Some(bad) => usage(bad.to_string()),
                    None => LaunchError::Other(e),
                })?
                .is_some(),
        };
        match (&controller, learner) {
            (None, false) => log_line!(
                "[launch] --resume: nothing to resume in {} (no {CONTROLLER_STATE_FILE}, no {}): starting afresh",
                run_dir.display(),
                rlilc_learner::process::LEARNER_STATE_FILE
            ),
            (None, true) => log_line!(
                "[launch] --resume: no {CONTROLLER_STATE_FILE} in {}: the learner resumes its training from {}, \
                 the controller starts afresh",
                run_dir.display(),
                rlilc_learner::process::LEARNER_STATE_FILE
            ),
            (Some(_), _) => {}
        }
        Ok(Self { controller, learner })
    }
}

/// `--side` and the Zenoh options in a build without the ground link: refused.
#[cfg(not(feature = "link"))]
fn check_side(args: &LaunchArgs, _: &Scenario) -> Result<(), LaunchError> {
    if args.side.is_some() || args.zenoh != ZenohArgs::default() {
        return Err(LaunchError::Usage(crate::integrations::LINK_OFF.into()));
    }
    Ok(())
}

/// `--side` and the Zenoh options: what each side runs, and that the link can be configured.
#[cfg(feature = "link")]
fn check_side(args: &LaunchArgs, scenario: &Scenario) -> Result<(), LaunchError> {
    let usage = |why: String| Err(LaunchError::Usage(why));
    let Some(side) = args.side else {
        if args.zenoh != ZenohArgs::default() {
            return usage(
                "the --zenoh options configure the link of --side vehicle|ground; add --side".into(),
            );
        }
        return Ok(());
    };
    if scenario.timing.clock != Clock::Realtime {
        return usage(format!(
            "--side {} flies a vehicle in real time (a lockstep plant is paced by its recorder, which is on \
             the other host): add --clock realtime",
            side.name()
        ));
    }
    if args.resume {
        return usage(
            "--resume continues a run on one host; a vehicle and ground pair cannot be resumed yet".into(),
        );
    }
    if side == Side::Vehicle && args.live.is_some() {
        return usage("--live runs on the ground station: give it to --side ground".into());
    }
    if side == Side::Ground
        && (args.plant_exe.is_some() || args.plant != PlantKind::Sim || !args.plant_args.is_empty())
    {
        return usage(
            "the plant runs on the vehicle: give --plant, --plant-exe and --plant-arg to --side vehicle"
                .into(),
        );
    }
    rlilc_link::config::zenoh_config(&args.zenoh, side).map(drop).map_err(LaunchError::Usage)
}

fn supervise(
    args: &LaunchArgs,
    scenario: &Scenario,
    endpoint: &Endpoint,
    run_dir: PathBuf,
    resume: Option<Resume>,
) -> Result<Outcome> {
    let started = Instant::now();
    signals::install();
    // A fleet of one is the single-vehicle run: its files and services as they always were.
    let fleet_scenarios = scenario.fleet_scenarios()?;
    let endpoints = endpoint.fleet(scenario.fleet.vehicles).map_err(anyhow::Error::msg)?;
    let fleet = endpoints.len() > 1;
    // Before any node: a management file another user planted would stop the first one with
    // nothing but UnableToGenerateUniqueNodeId.
    let shm = std::path::Path::new(rlilc_contract::domain::SHM_DIR);
    rlilc_contract::domain::secure_management_files(shm, &endpoint.domain)?;
    for member in &endpoints {
        member.ensure_vacant("pipeline")?;
    }
    let swept = endpoint.remove_stale_resources()?;
    if swept > 0 {
        log_line!(
            "[launch] removed resources left by {swept} dead process(es) in domain {:?}",
            endpoint.domain
        );
    }

    std::fs::create_dir_all(&run_dir)
        .with_context(|| format!("create run directory {}", run_dir.display()))?;
    // Recorder and learner read the fleet's scenario; a single vehicle's is its own (its
    // `[[fleet.vehicle]]` entry applied), which every process then reads.
    let scenario_file = run_dir.join("scenario.toml");
    let shared = if fleet { scenario } else { &fleet_scenarios[0] };
    std::fs::write(&scenario_file, shared.to_toml())
        .with_context(|| format!("write {}", scenario_file.display()))?;
    log_line!("[launch] run directory {}", run_dir.display());
    if fleet {
        log_line!(
            "[launch] a fleet of {} vehicles: {}",
            endpoints.len(),
            endpoints.iter().map(|e| e.vehicle.as_str()).collect::<Vec<_>>().join(", ")
        );
    }

    let node = endpoint.node("launcher")?;
    // The launcher's node made the management file if there was none: owner-only from now on.
    rlilc_contract::domain::secure_management_files(shm, &endpoint.domain)?;
    let mut members = Vec::with_capacity(endpoints.len());
    for (member_endpoint, member_scenario) in endpoints.into_iter().zip(fleet_scenarios) {
        // Each vehicle of a fleet keeps its files in its own directory.
        let dir = if fleet { run_dir.join(&member_endpoint.vehicle) } else { run_dir.clone() };
        let scenario_file = if fleet {
            std::fs::create_dir_all(&dir).with_context(|| format!("create {}", dir.display()))?;
            let file = dir.join("scenario.toml");
            std::fs::write(&file, member_scenario.to_toml())
                .with_context(|| format!("write {}", file.display()))?;
            file
        } else {
            scenario_file.clone()
        };
        let services = Services::open(&node, &member_endpoint)?;
        let inbox = Inbox {
            reports_sub: services.iteration_report.subscriber(Depth::Every)?,
            stats_sub: services.loop_stats.subscriber(Depth::Every)?,
            reports: Vec::new(),
            last_stats: None,
            run_ended: false,
        };
        members.push(Member {
            label: if fleet { format!(" of {}", member_endpoint.vehicle) } else { String::new() },
            endpoint: member_endpoint,
            scenario: member_scenario,
            scenario_file,
            state_file: dir.join(CONTROLLER_STATE_FILE),
            services,
            inbox,
            done: false,
        });
    }

    let state_file = members[0].state_file.clone();
    if !args.resume {
        for member in &members {
            if member.state_file.exists() {
                std::fs::remove_file(&member.state_file)
                    .with_context(|| format!("remove {}", member.state_file.display()))?;
            }
        }
    }
    // On --resume, what the interrupted run saved says what is left to do. A controller that
    // had flown resumes from its state file, gains and feedforward included: its learner's work
    // (train, deploy) is done, and deploying again would reset the feedforward and stretch the run.
    let resumed = resume.as_ref().and_then(|r| r.controller.clone());
    // A state saved while a live learner's evaluations flew has no run length yet (only the
    // deployment sets it) and holds a candidate's gains: nothing to fly on from. The learner
    // resumes its training instead, and the controller waits for the learned gains afresh.
    let resumed = match resumed {
        Some(saved) if saved.last_iteration.is_none() => {
            log_line!(
                "[launch] {} was saved during the learner's live evaluations: the learner resumes its training, the controller starts afresh",
                state_file.display()
            );
            std::fs::remove_file(&state_file).with_context(|| format!("remove {}", state_file.display()))?;
            None
        }
        resumed => resumed,
    };
    if let Some(saved) = resumed.as_ref().filter(|s| s.complete()) {
        bail!(
            "the run in {} is complete: every iteration up to {} was flown; nothing to resume (drop --resume to fly it again)",
            run_dir.display(),
            saved.last_iteration.unwrap_or(0)
        );
    }
    let me = std::env::current_exe().context("locate the rlilc executable")?;
    let cpus = available_cpus();
    // Plant and controller run at SCHED_FIFO in realtime; the learner's training and grid search
    // use every CPU but, beside a realtime plant that ticks while they run, only the time the
    // loop leaves: the loop's processes preempt it the moment they wake. Every vehicle of a
    // fleet is placed alike: the plants share one CPU, the controllers the other (or, with
    // `--pin same`, each vehicle's loop shares one CPU, the vehicles taking the CPUs in turn).
    let realtime = scenario.timing.clock == Clock::Realtime;
    let fifo = (realtime && args.realtime_priority > 0).then_some(i32::from(args.realtime_priority));
    let program = |role: Role, exe: &std::path::Path, argv: Vec<std::ffi::OsString>| Program {
        exe: exe.to_path_buf(),
        args: argv,
        // Plants and controllers are placed per vehicle below (`Pinning::loop_cpus`); the
        // recorder sleeps between polls and takes whichever CPU is free, as do the others.
        cpu: None,
        background: role == Role::Learner && realtime,
        ..Program::default()
    };
    let subcommand = |role: Role, child_args: Vec<std::ffi::OsString>| {
        let words = role.subcommand(args.plant).iter().map(Into::into);
        program(role, &me, words.chain(child_args).collect())
    };
    // The main job: an ILC run trains the learner first (unless told otherwise); the controllers
    // wait for the learned gains and fly them.
    let learning = scenario.run.method == rlilc_contract::wire::Method::Ilc
        && !args.no_learner
        && args.gains.is_none()
        && resumed.is_none();
    // Recorder and learner serve the whole fleet: they read the fleet's scenario (the learner
    // trains on vehicle 1's and deploys to every vehicle); each plant and controller its own.
    let common = args.common.for_child(&scenario_file);
    let mut vehicle_programs = Vec::with_capacity(members.len());
    for (k, member) in members.iter().enumerate() {
        let mut common = args.common.for_child(&member.scenario_file);
        common.vehicle = member.endpoint.vehicle.clone();
        let mut plant_args = match (&args.plant_exe, args.plant) {
            (Some(_), _) | (None, PlantKind::Mavlink) => common.to_args(),
            (None, PlantKind::Sim) => {
                rlilc_plant::process::PlantArgs { common: common.clone(), wait: None, break_contract: None }
                    .to_args()
            }
        };
        plant_args.extend(args.plant_args.iter().cloned());
        let mut plant_program = match &args.plant_exe {
            Some(exe) => program(Role::Plant, exe, plant_args),
            None => subcommand(Role::Plant, plant_args),
        };
        let mut controller_program = subcommand(
            Role::Controller,
            rlilc_controller::process::ControllerArgs {
                common,
                wait: None,
                state_file: Some(member.state_file.clone()),
                gains: args.gains.clone(),
                await_gains: learning,
            }
            .to_args(),
        );
        (plant_program.cpu, controller_program.cpu) = args.pin.loop_cpus(k, cpus);
        // Each vehicle's own key: its plant obeys resets from its own controller only.
        let key = rlilc_contract::commander::CommanderKey::generate()?;
        for program in [&mut plant_program, &mut controller_program] {
            program.env.push((rlilc_contract::commander::KEY_ENV.into(), key.env_value().into()));
            // In a fleet, every status line of a vehicle's processes names the vehicle.
            if fleet {
                program
                    .env
                    .push((rlilc_contract::log::TAG_ENV.into(), member.endpoint.vehicle.clone().into()));
            }
        }
        vehicle_programs.push((plant_program, controller_program));
    }
    let learner_program = subcommand(
        Role::Learner,
        LearnerArgs {
            common: common.clone(),
            env: args.learner_env,
            out: Some(run_dir.clone()),
            // Training interrupted, or done but not yet flown: continue from learner-state.json
            // (read and checked above; with none, the launch said so and the learner starts afresh).
            resume: resume.as_ref().is_some_and(|r| r.learner),
            deploy: true,
            grid_search: args.grid_search,
            threads: None,
            evaluate: None,
        }
        .to_args(),
    );
    // A pair of hosts: the vehicle flies, the ground records, learns and watches.
    let (on_vehicle, on_ground) = (args.side != Some(Side::Ground), args.side != Some(Side::Vehicle));
    if args.side == Some(Side::Vehicle) {
        log_line!("[launch] vehicle side: the ground station records the run and trains the learner");
    }
    let recording = (on_ground && !args.no_recorder).then(|| unused_path(&run_dir, "run", "mcap"));
    let recorder_program = recording.as_ref().map(|path| {
        let recorder = rlilc_recorder::process::RecorderArgs {
            common: common.clone(),
            output: path.clone(),
            poll_ms: None,
        };
        subcommand(Role::Recorder, recorder.to_args())
    });
    // A build without an integration refused its options in `launch`: it starts none.
    #[cfg(feature = "live")]
    let live_program = args.live.as_ref().map(|listen| {
        let live =
            rlilc_live::LiveArgs { common: common.clone(), listen: listen.clone(), expose: args.live_expose };
        subcommand(Role::Live, live.to_args())
    });
    #[cfg(not(feature = "live"))]
    let live_program: Option<Program> = None;
    #[cfg(feature = "link")]
    let link_program = args.side.map(|side| {
        let link = rlilc_link::LinkArgs {
            command: None,
            common: common.clone(),
            side: Some(side),
            zenoh: args.zenoh.clone(),
            poll_ms: rlilc_link::DEFAULT_POLL_MS,
        };
        subcommand(Role::Link, link.to_args())
    });
    #[cfg(not(feature = "link"))]
    let link_program: Option<Program> = None;

    let mut run = Supervisor {
        args,
        fifo,
        run_dir: run_dir.clone(),
        scenario,
        started,
        steal: StealMeter::start(),
        members,
        children: Vec::new(),
        recording,
        recorder_lost: false,
        live_lost: false,
        link_lost: false,
        why_failed: None,
    };
    // The recorder first, so it records from the first sample; then each vehicle's plant (it
    // owns the clock) and controller (it starts flying as soon as it is up); the learner last.
    // A link is an observer on the vehicle (before the plants, to send from their first sample)
    // and the source of the streams on the ground (after the recorder, to record its first).
    let mut steps: Vec<(Role, usize, &Program)> = Vec::new();
    if let Some(recorder) = &recorder_program {
        steps.push((Role::Recorder, 0, recorder));
    }
    if let Some(live) = &live_program {
        steps.push((Role::Live, 0, live));
    }
    if let Some(link) = &link_program {
        steps.push((Role::Link, 0, link));
    }
    if on_vehicle {
        for (k, (plant, controller)) in vehicle_programs.iter().enumerate() {
            steps.push((Role::Plant, k, plant));
            steps.push((Role::Controller, k, controller));
        }
    }
    if learning && on_ground {
        steps.push((Role::Learner, 0, &learner_program));
    }
    for (role, member, program) in steps {
        if let Some(outcome) = run.start(role, member, program)? {
            return Ok(outcome);
        }
    }
    run.supervise()
}

/// Subscriptions of the launcher and what came through them.
struct Inbox {
    reports_sub: Subscriber<IterationReport>,
    stats_sub: Subscriber<LoopStats>,
    reports: Vec<IterationReport>,
    last_stats: Option<LoopStats>,
    /// The plant published its end-of-run statistics (its final ones, when it stops, may follow).
    run_ended: bool,
}

impl Inbox {
    fn drain(&mut self) -> Result<()> {
        while let Some(r) = self.reports_sub.receive().ipc(|| "receive iteration report".into())? {
            self.reports.push(*r);
        }
        while let Some(s) = self.stats_sub.receive().ipc(|| "receive loop stats".into())? {
            self.run_ended |= s.end_of_run != 0;
            self.last_stats = Some(*s);
        }
        Ok(())
    }
}

/// One vehicle of the launch (a single-vehicle run has one).
struct Member {
    endpoint: Endpoint,
    /// Its own scenario ([`Scenario::fleet_scenarios`]) and the file its processes read.
    scenario: Scenario,
    scenario_file: PathBuf,
    state_file: PathBuf,
    /// What log lines add to a role's name: "" alone, " of <vehicle>" in a fleet.
    label: String,
    services: Services,
    inbox: Inbox,
    /// Its controller has flown every iteration.
    done: bool,
}

/// A child of the launch.
struct Running {
    role: Role,
    /// The vehicle it serves ([`Supervisor::members`]; 0 for the recorder and the learner).
    member: usize,
    /// "plant", or "plant of quad-2" in a fleet: how log lines and the summary name it.
    label: String,
    child: Child,
}

/// The running launch.
struct Supervisor<'a> {
    args: &'a LaunchArgs,
    /// The `SCHED_FIFO` priority of plants and controllers (realtime, when asked for).
    fifo: Option<i32>,
    run_dir: PathBuf,
    scenario: &'a Scenario,
    started: Instant,
    /// The host's steal since the launch began, for the summary of a realtime run.
    steal: StealMeter,
    members: Vec<Member>,
    children: Vec<Running>,
    /// The recorder's file, when recording.
    recording: Option<PathBuf>,
    /// The recorder died before the end: the recording is incomplete.
    recorder_lost: bool,
    /// The live view died: reported, the flight goes on, the run counts as failed.
    live_lost: bool,
    /// The vehicle's link died: reported, the flight goes on, the run counts as failed.
    link_lost: bool,
    /// Why the run failed, in the words of the log line that said so.
    why_failed: Option<String>,
}

impl Supervisor<'_> {
    /// Starts a child and waits until its services are up; `Some(outcome)` if the launch ends here.
    fn start(&mut self, role: Role, member: usize, program: &Program) -> Result<Option<Outcome>> {
        // State subscribers before the child: see `subscribed_since`.
        let subscribers_before: Vec<usize> =
            self.members.iter().map(|m| m.services.state.subscribers()).collect();
        let child = Child::spawn(role.name(), program)?;
        let label = match role {
            Role::Plant | Role::Controller => format!("{role}{}", self.members[member].label),
            Role::Recorder | Role::Live | Role::Link | Role::Learner => role.name().to_string(),
        };
        log_line!("[launch] started {label} (pid {})", child.pid);
        self.children.push(Running { role, member, label: label.clone(), child });
        let deadline = Instant::now() + Duration::from_secs_f64(self.args.ready_timeout);
        loop {
            // A vehicle started before may be flying (in lockstep, done) by now: a report left
            // in the queue of a controller that exits is lost with its publisher.
            self.drain()?;
            let running = self.children.last_mut().expect("pushed above");
            if let Some(exit) = running.child.poll() {
                log_line!("[launch] {label} {exit} before it came up");
                self.why_failed = Some(format!("the {label} {exit} before it came up"));
                return self.finish(End::Failed).map(Some);
            }
            let ready = match role {
                Role::Recorder | Role::Live => self.subscribed_since(&subscribers_before),
                // A vehicle's link observes like the recorder; the ground's publishes the streams.
                Role::Link if self.args.side == Some(Side::Vehicle) => {
                    self.subscribed_since(&subscribers_before)
                }
                Role::Link => self.members.iter().all(|m| m.services.state.publishers() > 0),
                Role::Plant => self.members[member].services.state.publishers() > 0,
                // Its command publisher is the last port it opens.
                Role::Controller => self.members[member].services.command.publishers() > 0,
                // Nothing waits for it: it trains first.
                Role::Learner => true,
            };
            if ready {
                // Realtime priority from here on, not during its start (see `raise_to_fifo`).
                let fifo = match role {
                    Role::Plant => self.fifo,
                    // Above its plant on their shared CPU: its state preempts the plant.
                    Role::Controller if self.args.pin == Pinning::Same => self.fifo.map(|p| p + 1),
                    Role::Controller => self.fifo,
                    _ => None,
                };
                if let Some(priority) = fifo {
                    let pid = self.children.last().expect("pushed above").child.pid;
                    rlilc_contract::supervise::raise_to_fifo(pid, priority);
                    match rlilc_contract::supervise::fifo_priority_of(pid) {
                        Some(p) if p == priority => log_line!("[launch] {label} runs at SCHED_FIFO {p}"),
                        _ => log_line!(
                            "[launch] {label} could not get SCHED_FIFO {priority} (needs root, CAP_SYS_NICE or an \
                             RLIMIT_RTPRIO of {priority}): it runs at normal priority"
                        ),
                    }
                }
                return Ok(None);
            }
            if signals::stop_requested() {
                return self.finish(End::Interrupted).map(Some);
            }
            if Instant::now() > deadline {
                let why =
                    format!("the {label} did not bring its services up within {} s", self.args.ready_timeout);
                log_line!("[launch] {why}");
                self.why_failed = Some(why);
                return self.finish(End::Failed).map(Some);
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// An observer is up once it subscribes to every vehicle's states (it opens every vehicle's
    /// ports, in fleet order, states last): more subscribers than `before` on each.
    fn subscribed_since(&self, before: &[usize]) -> bool {
        self.members.iter().zip(before).all(|(m, &n)| m.services.state.subscribers() > n)
    }

    fn drain(&mut self) -> Result<()> {
        self.members.iter_mut().try_for_each(|m| m.inbox.drain())
    }

    /// Watches the children until the run ends one way or another.
    fn supervise(&mut self) -> Result<Outcome> {
        loop {
            self.drain()?;
            if signals::stop_requested() {
                log_line!("[launch] {}: stopping the pipeline", signals::describe());
                return self.finish(End::Interrupted);
            }
            // A learner that trained and deployed its gains is done; it may end before the run,
            // as may a vehicle's controller that has flown its iterations. A recorder already
            // reported lost does not end it either.
            if self.args.side == Some(Side::Ground) {
                // The vehicle's plants say when its run is over: their last loop statistics.
                for m in &mut self.members {
                    m.done |= m.inbox.run_ended;
                }
                if self.members.iter().all(|m| m.done) {
                    log_line!("[launch] the vehicle's run is over");
                    // What the link published just before, still queued for the launcher.
                    std::thread::sleep(SUPERVISION_PERIOD);
                    self.drain()?;
                    return self.finish(End::Completed);
                }
            }
            let (lost, live_lost, link_lost) = (self.recorder_lost, self.live_lost, self.link_lost);
            let done: Vec<bool> = self.members.iter().map(|m| m.done).collect();
            let ended = self
                .children
                .iter_mut()
                .filter(|r| {
                    !(lost && r.role == Role::Recorder
                        || live_lost && r.role == Role::Live
                        || link_lost && r.role == Role::Link)
                })
                .filter(|r| !(r.role == Role::Learner && r.child.exit.is_some_and(Exit::success)))
                .filter(|r| !(r.role == Role::Controller && done[r.member]))
                .find_map(|r| {
                    r.child.poll().map(|exit| (r.role, r.member, r.label.clone(), r.child.pid, exit))
                })
                .filter(|&(role, _, _, _, exit)| !(role == Role::Learner && exit.success()));
            match ended {
                Some((Role::Controller, member, _, _, exit)) if exit.success() => {
                    self.members[member].done = true;
                    if self.members.iter().all(|m| m.done) {
                        return self.finish(End::Completed);
                    }
                }
                Some((Role::Recorder, _, _, pid, exit)) => {
                    // An observer died: the flight goes on; the launch reports it at the end.
                    log_line!(
                        "[launch] recorder (pid {pid}) {exit}; the flight goes on, unrecorded from here \
                         (what it wrote reads back: rlilc report)"
                    );
                    self.recorder_lost = true;
                    self.why_failed.get_or_insert_with(|| {
                        format!("the recorder (pid {pid}) {exit} during the run; the flight went on, unrecorded from there")
                    });
                }
                Some((Role::Link, _, _, pid, exit)) if self.args.side == Some(Side::Vehicle) => {
                    // The loop never depends on the link: the vehicle flies its run to the end.
                    log_line!(
                        "[launch] link (pid {pid}) {exit}; the vehicle flies on, no longer seen from the ground"
                    );
                    self.link_lost = true;
                    self.why_failed
                        .get_or_insert_with(|| format!("the link (pid {pid}) {exit} during the run"));
                }
                Some((Role::Live, _, _, pid, exit)) => {
                    // Only a view: the flight and its recording go on, and the launch fails at
                    // the end, as when the recorder dies: every child's death is a failed run.
                    log_line!(
                        "[launch] live view (pid {pid}) {exit}; the flight goes on, no longer streamed"
                    );
                    self.live_lost = true;
                    self.why_failed.get_or_insert_with(|| {
                        format!("the live view (pid {pid}) {exit} during the run; the flight went on, no longer streamed")
                    });
                }
                Some((_, _, label, pid, exit)) => {
                    log_line!("[launch] {label} (pid {pid}) {exit}; stopping the pipeline");
                    self.why_failed = Some(format!("the {label} (pid {pid}) {exit}"));
                    return self.finish(End::Failed);
                }
                None => {}
            }
            // The launcher is a third process on a 2-core machine: wake rarely, so it never steals
            // a CPU from the loop at the wrong moment.
            std::thread::sleep(SUPERVISION_PERIOD);
        }
    }

    /// Stops what still runs and builds the outcome.
    fn finish(&mut self, end: End) -> Result<Outcome> {
        let already_ended: Vec<i32> =
            self.children.iter_mut().filter_map(|r| r.child.poll().map(|_| r.child.pid)).collect();
        match end {
            End::Completed => {
                // Collect the plants' final statistics before stopping them.
                let deadline = Instant::now() + Duration::from_secs(2);
                while self.members.iter().any(|m| !m.inbox.run_ended) && Instant::now() < deadline {
                    self.drain()?;
                    std::thread::sleep(Duration::from_millis(2));
                }
                let observer = |role: Role| matches!(role, Role::Recorder | Role::Live | Role::Link);
                for r in self.children.iter_mut().filter(|r| !observer(r.role)) {
                    r.child.stop(STOP_GRACE);
                }
            }
            End::Failed | End::Interrupted => {
                if end == End::Interrupted {
                    // Each child leads its own process group (`supervise::Child::spawn`): neither
                    // a terminal's Ctrl-C nor a `kill` of the launcher reached them. Forward it.
                    for r in &mut self.children {
                        r.child.signal(libc::SIGINT);
                    }
                }
                // Everyone but the plants first; the plants keep flying (their failsafe once
                // commands stop) for the grace period, then stop too.
                let loop_or_observer =
                    |role: Role| matches!(role, Role::Plant | Role::Recorder | Role::Live | Role::Link);
                for r in self.children.iter_mut().filter(|r| !loop_or_observer(r.role)) {
                    r.child.stop(STOP_GRACE);
                }
                // A lockstep plant engages its failsafe only after waiting lockstep_timeout_s for
                // the command that never comes: the grace starts from there.
                let timing = &self.scenario.timing;
                let grace = self.args.failsafe_grace
                    + if timing.clock == Clock::Lockstep { timing.lockstep_timeout_s } else { 0.0 };
                let plants_flying =
                    self.children.iter_mut().any(|r| r.role == Role::Plant && r.child.poll().is_none());
                if plants_flying {
                    std::thread::sleep(Duration::from_secs_f64(grace));
                    for r in self.children.iter_mut().filter(|r| r.role == Role::Plant) {
                        r.child.stop(STOP_GRACE);
                    }
                }
            }
        }
        // The observers last, once everything they see has stopped publishing; the recorder may
        // still be writing out a backlog (lockstep runs faster than JSON encoding).
        if let Some(r) = self.children.iter_mut().find(|r| r.role == Role::Live) {
            r.child.stop(STOP_GRACE);
        }
        // The vehicle's link once it has sent the last samples; the ground's before the recorder.
        #[cfg(feature = "link")]
        if let Some(r) = self.children.iter_mut().find(|r| r.role == Role::Link) {
            std::thread::sleep(Duration::from_millis(4 * rlilc_link::DEFAULT_POLL_MS));
            r.child.stop(STOP_GRACE);
        }
        if let Some(r) = self.children.iter_mut().find(|r| r.role == Role::Recorder) {
            r.child.stop(RECORDER_STOP_GRACE);
        }
        self.drain()?;
        let mut failed = end == End::Failed || self.recorder_lost || self.live_lost || self.link_lost;
        if let Some(bids) = self.bids_to_command() {
            // The flight may look normal (the plant refused them), but someone tried to take the
            // vehicle over: never a completed run.
            log_line!("[launch] {bids}");
            self.why_failed = Some(match self.why_failed.take() {
                Some(why) => format!("{why}; {bids}"),
                None => bids,
            });
            failed = true;
        }
        for r in self.children.iter().filter(|r| !already_ended.contains(&r.child.pid)) {
            if let Some(exit) = r.child.exit
                && !exit.success()
                && exit != Exit::Signal(libc::SIGTERM)
            {
                log_line!("[launch] {} (pid {}) {exit}", r.label, r.child.pid);
                self.why_failed
                    .get_or_insert_with(|| format!("the {} (pid {}) {exit}", r.label, r.child.pid));
                failed = true;
            }
        }
        let (status, status_reason) = match end {
            End::Interrupted => (Status::Interrupted, Some(format!("stopped by {}", signals::describe()))),
            _ if failed => (Status::Failed, self.why_failed.clone()),
            _ => (Status::Completed, None),
        };
        let learned = self.run_dir.join(rlilc_learner::process::LEARNED_GAINS_FILE);
        let learned = rlilc_contract::gains_file::LearnedGains::read(&learned).ok();
        let mut vehicles: Vec<Summary> = (0..self.members.len()).map(|k| self.summary(k)).collect();
        let host_steal = self.steal.so_far().filter(|_| self.scenario.timing.clock == Clock::Realtime);
        for summary in &mut vehicles {
            (summary.status, summary.status_reason) = (status, status_reason.clone());
            summary.host_steal = host_steal.clone();
            summary.learned = learned.clone().filter(|_| end == End::Completed);
        }
        if end == End::Completed {
            for (summary, member) in vehicles.iter_mut().zip(&self.members) {
                let learned: Vec<IterationReport> =
                    member.inbox.reports.iter().filter(|r| r.not_learned == 0).copied().collect();
                summary.baselines = crate::summary::Baselines::compute(&member.scenario, &learned);
            }
        }
        let summaries = Summaries {
            status,
            status_reason,
            wall_time_s: self.started.elapsed().as_secs_f64(),
            processes: self.children.iter().map(process_use).collect(),
            recording: vehicles[0].recording.clone(),
            vehicles,
        };
        Ok(match end {
            End::Interrupted => Outcome::Interrupted(summaries),
            _ if failed => Outcome::ChildFailed(summaries),
            _ => Outcome::Completed(summaries),
        })
    }

    /// What other processes sent to command a plant, as its newest loop statistics count them:
    /// reset requests it refused and commands it ignored, with the services they came on.
    fn bids_to_command(&self) -> Option<String> {
        let bids: Vec<String> = self
            .members
            .iter()
            .filter_map(|m| {
                let s = m.inbox.last_stats.as_ref()?;
                let mut what = Vec::new();
                if s.refused_resets > 0 {
                    what.push(format!(
                        "refused {} reset request(s) on {} (without the launch's commander key)",
                        s.refused_resets,
                        m.endpoint.service_name("reset")
                    ));
                }
                if s.foreign_commands > 0 {
                    what.push(format!(
                        "ignored {} command(s) on {} from another publisher than its controller's",
                        s.foreign_commands,
                        m.endpoint.service_name("command")
                    ));
                }
                (!what.is_empty()).then(|| format!("the plant{} {}", m.label, what.join(" and ")))
            })
            .collect();
        (!bids.is_empty())
            .then(|| format!("another process tried to command the vehicle: {}", bids.join("; ")))
    }

    /// The summary of vehicle `k`: its plant and controller, and (alone) the shared processes.
    fn summary(&self, k: usize) -> Summary {
        let member = &self.members[k];
        let alone = self.members.len() == 1;
        let processes = self
            .children
            .iter()
            .filter(|r| alone || (r.member == k && matches!(r.role, Role::Plant | Role::Controller)))
            .map(|r| ProcessUse { role: r.role.name().to_string(), ..process_use(r) })
            .collect();
        let s = &member.scenario;
        let mut summary = Summary::new(
            s.timing.clock.name(),
            s.run.method.name(),
            s.seed,
            s.u1_bias_n(),
            &member.inbox.reports,
            member.inbox.last_stats.as_ref(),
            self.started.elapsed().as_secs_f64(),
            processes,
        );
        summary.vehicle = member.endpoint.vehicle.clone();
        summary.recording = self.recording.as_ref().map(|p| p.display().to_string());
        summary.recording_incomplete = self.recorder_lost;
        summary.planned_iterations = s.run.iterations;
        summary
    }
}

/// How a child used the machine, named by its label.
fn process_use(r: &Running) -> ProcessUse {
    ProcessUse {
        role: r.label.clone(),
        cpu_s: r.child.cpu.as_secs_f64(),
        wall_s: r.child.ran.as_secs_f64(),
        exit: r.child.exit.map(|e| e.to_string()).unwrap_or_else(|| "running".into()),
    }
}

/// How a launch ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum End {
    Completed,
    Failed,
    Interrupted,
}

/// How long a child gets to stop after SIGTERM before it is killed.
const STOP_GRACE: Duration = Duration::from_secs(5);

/// How long the recorder gets: it finishes writing its backlog first (a few seconds after a long
/// lockstep run).
const RECORDER_STOP_GRACE: Duration = Duration::from_secs(60);

/// `dir/stem.ext`, or `dir/stem-2.ext`, ... if taken: a recording is never overwritten (a
/// resumed launch reuses its run directory).
fn unused_path(dir: &std::path::Path, stem: &str, ext: &str) -> PathBuf {
    std::iter::once(dir.join(format!("{stem}.{ext}")))
        .chain((2..).map(|n| dir.join(format!("{stem}-{n}.{ext}"))))
        .find(|p| !p.exists())
        .expect("an unbounded sequence has an unused name")
}

/// The processes a launch starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Records every service (first, so it records from the first sample).
    Recorder,
    /// Streams every service to Foxglove (`--live`), before the plants too.
    Live,
    /// Carries the services to the other host (`--side`): an observer on the vehicle, the
    /// streams' source on the ground.
    Link,
    /// The simulator or a bridge to a vehicle: it owns the clock.
    Plant,
    /// Flies the control law; its end is the run's end.
    Controller,
    /// Trains and deploys the ILC gains, then ends.
    Learner,
}

impl Role {
    /// The name in log lines and the summary.
    pub fn name(self) -> &'static str {
        match self {
            Role::Recorder => "recorder",
            Role::Live => "live",
            Role::Link => "link",
            Role::Plant => "plant",
            Role::Controller => "controller",
            Role::Learner => "learner",
        }
    }

    /// The `rlilc` subcommand that runs it (a test parses each with [`crate::cli::Cli`]).
    pub fn subcommand(self, plant: PlantKind) -> &'static [&'static str] {
        match (self, plant) {
            (Role::Recorder, _) => &["recorder"],
            (Role::Live, _) => &["live"],
            (Role::Link, _) => &["link"],
            (Role::Plant, PlantKind::Sim) => &["plant"],
            (Role::Plant, PlantKind::Mavlink) => &["bridge", "mavlink"],
            (Role::Controller, _) => &["controller"],
            (Role::Learner, _) => &["learner"],
        }
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::{Pinning, PlantKind, Role, unused_path};
    use clap::Parser;

    /// Each role's subcommand is one the `rlilc` binary runs.
    #[test]
    fn every_role_runs_an_rlilc_subcommand() {
        use crate::cli::{BridgeKind, Cli, Command};
        let parse = |role: Role, plant: PlantKind| {
            let words = std::iter::once("rlilc").chain(role.subcommand(plant).iter().copied());
            Cli::try_parse_from(words).map(|cli| cli.command).unwrap_or_else(|e| panic!("{role}: {e}"))
        };
        assert!(matches!(parse(Role::Recorder, PlantKind::Sim), Some(Command::Recorder(_))));
        assert!(matches!(parse(Role::Live, PlantKind::Sim), Some(Command::Live(_))));
        assert!(matches!(
            Cli::try_parse_from(["rlilc", "link", "--side", "ground"]).map(|c| c.command),
            Ok(Some(Command::Link(_)))
        ));
        assert_eq!(Role::Link.subcommand(PlantKind::Sim), ["link"]);
        assert!(matches!(parse(Role::Plant, PlantKind::Sim), Some(Command::Plant(_))));
        assert!(matches!(
            parse(Role::Plant, PlantKind::Mavlink),
            Some(Command::Bridge { kind: BridgeKind::Mavlink(_) })
        ));
        assert!(matches!(parse(Role::Controller, PlantKind::Sim), Some(Command::Controller(_))));
        assert!(matches!(parse(Role::Learner, PlantKind::Sim), Some(Command::Learner(_))));
    }

    #[test]
    fn loops_are_placed_apart_or_together_per_vehicle() {
        assert_eq!(Pinning::Auto.loop_cpus(5, 4), (Some(3), Some(2)), "every vehicle alike");
        assert_eq!(Pinning::Auto.loop_cpus(0, 1), (None, None));
        assert_eq!(
            (0..3).map(|k| Pinning::Same.loop_cpus(k, 2).0).collect::<Vec<_>>(),
            [Some(1), Some(0), Some(1)]
        );
        assert_eq!(Pinning::Same.loop_cpus(0, 1), (Some(0), Some(0)));
        assert_eq!(Pinning::Off.loop_cpus(0, 2), (None, None));
    }

    #[test]
    fn recordings_get_unused_names() {
        let dir = std::env::temp_dir().join(format!("rlilc-unused-path-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        assert_eq!(unused_path(&dir, "run", "mcap"), dir.join("run.mcap"));
        std::fs::write(dir.join("run.mcap"), "").unwrap();
        std::fs::write(dir.join("run-2.mcap"), "").unwrap();
        assert_eq!(unused_path(&dir, "run", "mcap"), dir.join("run-3.mcap"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
