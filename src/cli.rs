//! The `rlilc` command line: one binary for every role, so a fresh `cargo run` has everything.

use crate::launch::{self, EXIT_CHILD_FAILED, LaunchArgs, LaunchError, Outcome};
use clap::{Parser, Subcommand};
use rlilc_contract::cli::{EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_USAGE, ScenarioArgs};
use rlilc_contract::log_line;
use std::process::ExitCode;

/// RL-ILC quadrotor pipeline over iceoryx2 shared memory.
///
/// Without a subcommand it runs `launch` with the built-in scenario, the main job: the learner
/// tunes the ILC gains (Bayesian optimisation; `rl.tuner` picks the paper's Q-learning) in the
/// in-process twin and deploys them; the controller
/// flies the paper's 60 s landing with PID + iterative-learning feedforward through separate
/// recorder, plant and controller processes; a summary shows the error per iteration (next to
/// feedback only and the paper's gains) and the loop latency. Launch's options work here too
/// (`rlilc --iterations 5` is `rlilc launch --iterations 5`).
#[derive(Debug, Parser)]
#[command(name = "rlilc", version, about, long_about, args_conflicts_with_subcommands = true)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,

    /// The main job's options: those of `rlilc launch`.
    #[command(flatten)]
    pub launch: LaunchArgs,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Start the pipeline's processes, supervise them, print a summary (the main job).
    ///
    /// Starts the recorder (unless --no-recorder: it writes run.mcap into the run directory), then
    /// the plant, waits until its services are up, then the controller, then (for ILC, unless
    /// --no-learner or --gains) the learner, which trains and deploys the gains the controller
    /// waits for; forwards Ctrl-C; when a
    /// child dies, names it and how, stops the others (the plant after the controller, flying
    /// its failsafe meanwhile, and the recorder last, so it records everything) and exits
    /// non-zero. A recorder or live view that dies does not stop the flight, but the launch
    /// still ends failed, naming it. Resources left by killed processes are swept first, so a
    /// launch right after a crash works. --resume reads the run directory's state files before
    /// anything starts (a damaged one, or one outside the scenario's bounds, is refused with
    /// exit 2; with none it says so and starts afresh). With --side vehicle|ground the pipeline
    /// is split over two hosts joined by Zenoh: the vehicle flies, the ground station records,
    /// learns and watches (docs/GROUND.md; the `link` feature). Each vehicle's plant and
    /// controller get a commander key of their own (RLILC_COMMANDER_KEY): the plant refuses a
    /// reset from anyone else, and a run in which it refused one or ignored foreign commands
    /// ends failed, naming them. A management file of the domain in /dev/shm that another user
    /// owns is refused before anything starts (exit 1, naming the file).
    ///
    /// Exit codes: 0 the run completed; 1 the launcher itself failed; 2 bad command line,
    /// scenario, gains or state file; 3 a child process failed, the recorder and the live view
    /// included (it is named), or another process tried to command the vehicle; 130 interrupted.
    Launch(LaunchArgs),
    /// The paper's comparison table (PID, SMC, ILC, RL-ILC) with measured numbers.
    ///
    /// Flies every method over the same seeds (common random numbers) in the in-process twin,
    /// which runs the same code as the processes; --live flies them through the processes too and
    /// checks the errors agree. Prints the table; --csv and --json write it.
    Compare(crate::compare::CompareArgs),
    /// Benchmarks: `latency` (the loop over every transport), `lag` (feedback lag against the
    /// learned feedforward).
    Bench {
        #[command(subcommand)]
        action: rlilc_bench::BenchAction,
    },
    /// Judge a plant against the plant contract (docs/PLANT_CONTRACT.md).
    ///
    /// Plays the controller: resets, hover, a step in each input (thrust, roll, pitch, yaw),
    /// command loss, NaN and infinite commands, the end of the run; then prints one line per case
    /// (PASS/FAIL, what the plant did, what the contract asks). Checks the plant running in
    /// --domain for --vehicle, or starts one with --plant-exe (the simulator is
    /// `rlilc-plant`; `bridges/python/rlilc-plant-py` is the Python plant). Every expected value
    /// comes from the scenario: pass the one the plant flies. Exit codes: 0 every case passed;
    /// 1 a case failed or the check could not run; 2 bad arguments.
    PlantCheck(crate::plant_check::PlantCheckArgs),
    /// The wire contract for peers in other languages: layouts, flags, services, QoS.
    Contract {
        #[command(subcommand)]
        action: ContractAction,
    },
    /// Print or check the effective scenario.
    Config {
        #[command(subcommand)]
        action: ConfigAction,
    },
    /// Run the plant process (normally started by `launch`).
    Plant(rlilc_plant::process::PlantArgs),
    /// A plant that flies a real vehicle: `mavlink` (PX4 offboard; `launch --plant mavlink`).
    Bridge {
        #[command(subcommand)]
        kind: BridgeKind,
    },
    /// Test peers for the bridges: `mavlink`, a PX4-like MAVLink vehicle (not PX4).
    Sim {
        #[command(subcommand)]
        kind: SimKind,
    },
    /// Run the controller process (normally started by `launch`).
    Controller(rlilc_controller::process::ControllerArgs),
    /// Tune the ILC gains (`rl.tuner`: Bayesian optimisation or Q-learning; started by `launch` for
    /// the main job).
    Learner(rlilc_learner::process::LearnerArgs),
    /// Run the recorder process (normally started by `launch`): every service into one MCAP file.
    Recorder(rlilc_recorder::process::RecorderArgs),
    /// Stream the pipeline's channels live to Foxglove (normally started by `launch --live`;
    /// needs the `live` feature).
    ///
    /// A WebSocket server (the Foxglove SDK's) with the channels, names and schemas of a
    /// recording; in Foxglove: Open connection, Foxglove WebSocket, ws://HOST:PORT. Read-only:
    /// it only subscribes. It listens on this machine only unless --expose lets --listen name
    /// another address, and then says in a WARNING line what anyone who reaches it sees. A build
    /// without the `live` cargo feature refuses it (exit 2): `cargo build --release --features live`.
    Live(crate::integrations::LiveArgs),
    /// Carry a vehicle's services to a ground station on another host over Zenoh (normally
    /// started by `launch --side vehicle|ground`; needs the `link` feature).
    ///
    /// `--side vehicle` sends the vehicle's streams (state, command, loop statistics, iteration
    /// reports, gains in force) and answers the ground's gains requests through the local
    /// controller; `--side ground` publishes them into its own domain under the same names, so
    /// recorder, learner and live view run there unchanged, and serves the gains service there.
    /// Each side names a lost link within the Zenoh lease (1 s) and counts what it missed.
    /// The link is mutual TLS with the keys that `rlilc link keys` makes, and each side lets only
    /// the other side's certificate do its part (Zenoh access control, default deny); plain TCP
    /// only with --insecure-plain-tcp. docs/GROUND.md. Exit codes: 0 stopped by a signal; 1 the session failed; 2 bad arguments,
    /// or a build without the `link` cargo feature (`cargo build --release --features link`).
    Link(crate::integrations::LinkArgs),
    /// Summarise a recording: a table, and plots as PNG and SVG.
    ///
    /// Plots: position vs reference and tracking error (chosen iterations), error per iteration
    /// (log scale), feedforward and feedback parts of each command, loop-latency histogram,
    /// feedback lag per iteration, and the learner's gain pairs coloured by reward when the
    /// recording has learner progress. Exit codes: 0 done; 1 an output could not be written;
    /// 2 the recording cannot be read or an iteration asked for was not flown.
    Report(rlilc_recorder::tools::ReportArgs),
    /// Feed a recording's commands into the simulator, open loop, and report the residual.
    ///
    /// Each recorded iteration is replayed from its recorded first state, sample by sample, with
    /// the command the plant says it applied (or its failsafe); the simulated states are compared
    /// with the recorded ones per axis (max, RMS, per iteration) into residuals.csv, summary.csv
    /// and a plot. A recording of the simulator is reproduced exactly (the disturbance is drawn
    /// again from its seed); on a flight recorded on hardware (`--noise off`) the residual is the
    /// model's error. Exit codes: 0 done; 1 an output could not be written; 2 the recording or
    /// scenario cannot be used.
    Replay(crate::replay::ReplayArgs),
    /// Convert a recording for other tools.
    Export {
        #[command(subcommand)]
        format: ExportFormat,
    },
}

/// `rlilc export ...`.
#[derive(Debug, Subcommand)]
pub enum ExportFormat {
    /// One CSV file per channel, for pandas and MATLAB (columns: docs/RECORDINGS.md).
    Csv(rlilc_recorder::tools::ExportCsvArgs),
}

/// `rlilc bridge ...`.
#[derive(Debug, Subcommand)]
pub enum BridgeKind {
    /// The plant process for a PX4 vehicle over MAVLink (docs/HIL.md).
    ///
    /// Keeps the plant contract on the iceoryx2 side, so the controller cannot tell it from the
    /// simulator. Waits for the vehicle's heartbeat, asks for ATTITUDE and LOCAL_POSITION_NED at
    /// 100 Hz (and says what rate came), streams position set-points, switches to offboard, arms,
    /// climbs to the trajectory's start; then each command becomes SET_ATTITUDE_TARGET (roll and
    /// pitch set-points, yaw held, U1 as normalised thrust; PX4 takes no torques, so U2..U4 are
    /// not sent). Stale or refused commands: a position hold with position set-points; a reset
    /// flies back to the start and settles. Stopping switches to Hold; it never disarms.
    /// Realtime clock only. Exit codes: 0 stopped by a signal; 1 the vehicle or its link failed
    /// (named); 2 bad arguments.
    Mavlink(rlilc_mavlink::bridge::BridgeArgs),
}

/// `rlilc sim ...`.
#[derive(Debug, Subcommand)]
pub enum SimKind {
    /// A MAVLink vehicle that behaves like PX4 in offboard mode: a test peer, NOT PX4.
    ///
    /// The scenario's quadrotor model behind the part of PX4's interface an offboard companion
    /// uses: heartbeat with base and custom mode, message intervals, PX4's preconditions for
    /// offboard and arming (a set-point stream), attitude set-points with normalised thrust
    /// tracked by an inner attitude loop, position set-points, the offboard-loss fallback after
    /// COM_OF_LOSS_T, and MPC_THR_HOVER/COM_OF_LOSS_T over PARAM_REQUEST_READ. By default it
    /// sends to 127.0.0.1:14540, where `rlilc bridge mavlink` listens, as PX4 SITL does. Exit
    /// codes: 0 stopped by a signal; 1 the socket failed; 2 bad arguments.
    Mavlink(rlilc_mavlink::sim::SimArgs),
}

/// `rlilc contract ...`.
#[derive(Debug, Subcommand)]
pub enum ContractAction {
    /// Write the contract out, generated from the Rust definitions: `--python` (the ctypes module
    /// of bridges/python/rlilc_wire.py), `--markdown` (the tables of docs/PLANT_CONTRACT.md) or
    /// `--json`.
    Export(crate::contract_export::ExportArgs),
}

/// `rlilc config ...`.
#[derive(Debug, Subcommand)]
pub enum ConfigAction {
    /// Print the effective scenario as TOML: every key, with the defaults filled in.
    Show(ScenarioArgs),
    /// Validate a scenario; exit 2 naming the first bad key.
    Check(ScenarioArgs),
}

/// Runs the parsed command line.
pub fn run(cli: Cli) -> ExitCode {
    match cli.command {
        None => run_launch(&cli.launch),
        Some(Command::Launch(args)) => run_launch(&args),
        Some(Command::Config { action }) => config(action),
        Some(Command::Contract { action: ContractAction::Export(args) }) => {
            crate::contract_export::run(&args)
        }
        Some(Command::Compare(args)) => run_compare(&args),
        Some(Command::Plant(args)) => rlilc_plant::process::main(args),
        Some(Command::Bridge { kind: BridgeKind::Mavlink(args) }) => rlilc_mavlink::bridge::main(args),
        Some(Command::Sim { kind: SimKind::Mavlink(args) }) => rlilc_mavlink::sim::main(args),
        Some(Command::PlantCheck(args)) => crate::plant_check::main(args),
        Some(Command::Controller(args)) => rlilc_controller::process::main(args),
        Some(Command::Learner(args)) => rlilc_learner::process::main(args),
        Some(Command::Bench { action }) => rlilc_bench::run(action),
        Some(Command::Recorder(args)) => rlilc_recorder::process::main(args),
        Some(Command::Live(args)) => crate::integrations::live(args),
        Some(Command::Link(args)) => crate::integrations::link(args),
        Some(Command::Report(args)) => rlilc_recorder::tools::report_main(args),
        Some(Command::Replay(args)) => crate::replay::main(args),
        Some(Command::Export { format: ExportFormat::Csv(args) }) => {
            rlilc_recorder::tools::export_csv_main(args)
        }
    }
}

fn config(action: ConfigAction) -> ExitCode {
    let (args, show) = match action {
        ConfigAction::Show(a) => (a, true),
        ConfigAction::Check(a) => (a, false),
    };
    match args.scenario() {
        Ok(scenario) => {
            if show {
                print!("{}", scenario.to_annotated_toml());
            } else {
                println!("scenario is valid");
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            log_line!("rlilc: {e}");
            ExitCode::from(EXIT_USAGE)
        }
    }
}

fn run_launch(args: &LaunchArgs) -> ExitCode {
    let outcome = match launch::launch(args) {
        Ok(o) => o,
        Err(LaunchError::Usage(e)) => {
            log_line!("rlilc: {e}");
            return ExitCode::from(EXIT_USAGE);
        }
        Err(LaunchError::Other(e)) => {
            log_line!("rlilc: {e:#}");
            return ExitCode::from(EXIT_FAILURE);
        }
    };
    let (summary, code) = match outcome {
        Outcome::Completed(s) => (s, ExitCode::SUCCESS),
        Outcome::ChildFailed(s) => (s, ExitCode::from(EXIT_CHILD_FAILED)),
        Outcome::Interrupted(s) => (s, ExitCode::from(EXIT_INTERRUPTED)),
    };
    print!("{}", summary.render());
    if let Some(path) = &args.summary_json {
        let json = serde_json::to_string_pretty(&summary.to_json()).expect("the summary serializes");
        if let Err(e) = std::fs::write(path, json + "\n") {
            log_line!("rlilc: cannot write {}: {e}", path.display());
            return ExitCode::from(EXIT_FAILURE);
        }
    }
    code
}

/// `rlilc compare --suite mismatch` (`crate::suite`).
fn run_suite(args: &crate::compare::CompareArgs, started: std::time::Instant) -> ExitCode {
    if args.live || args.csv.is_some() || args.json.is_some() || !args.rows.is_empty() || args.gains.is_some()
    {
        log_line!(
            "rlilc: --suite flies its own rows and trains its own learner in the twin; it takes only \
             --seeds, --iterations, --threads and --scenario (not --live, --csv, --json, --rows or --gains)"
        );
        return ExitCode::from(EXIT_USAGE);
    }
    let threads = args.threads.unwrap_or_else(rlilc_contract::supervise::available_cpus);
    let result = args
        .common
        .scenario()
        .map_err(anyhow::Error::from)
        .and_then(|base| crate::suite::run(&base, args.seeds, args.iterations, threads));
    match result {
        Ok(table) => {
            print!("{}", table.render());
            log_line!("[compare] mismatch suite: {:.1} s", started.elapsed().as_secs_f64());
            ExitCode::SUCCESS
        }
        Err(e) => {
            log_line!("rlilc: {e:#}");
            ExitCode::from(EXIT_USAGE)
        }
    }
}

fn run_compare(args: &crate::compare::CompareArgs) -> ExitCode {
    let started = std::time::Instant::now();
    if args.suite.is_some() {
        return run_suite(args, started);
    }
    let mut comparison = match crate::compare::compare(args) {
        Ok(c) => c,
        Err(e) => {
            log_line!("rlilc: {e:#}");
            return ExitCode::from(EXIT_USAGE);
        }
    };
    if args.live
        && let Err(e) = crate::compare::check_live(&mut comparison, args)
    {
        log_line!("rlilc: {e:#}");
        return ExitCode::from(EXIT_FAILURE);
    }
    print!("{}", comparison.render());
    log_line!("[compare] {:.2} s", started.elapsed().as_secs_f64());
    if let Err(e) = crate::compare::write_outputs(&comparison, args) {
        log_line!("rlilc: {e:#}");
        return ExitCode::from(EXIT_FAILURE);
    }
    if comparison.live_identical.iter().any(|(_, same)| !same) {
        log_line!("rlilc: the processes and the twin disagree");
        return ExitCode::from(EXIT_FAILURE);
    }
    ExitCode::SUCCESS
}
