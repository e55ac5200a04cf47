//! The verdicts of `rlilc plant-check`: pure functions of what the driver saw ([`Trace`]) and
//! what the contract promises ([`Expect`]), so each case is unit-tested without a plant.
//!
//! Every case states its bound in the words of `docs/PLANT_CONTRACT.md`, and its measured value,
//! so a failing bridge author sees what the plant did and what it should have done.

use rlilc_contract::config::Clock;
use rlilc_contract::wire::{Command, LoopStats, NO_COMMAND, ResetRequest, ResetResponse, State, state_flags};

/// What the driver was doing when a state arrived.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Segment {
    /// Watching the plant before the first reset, answering nothing.
    Idle,
    /// Waiting for a reset's answer (states of the iteration before, unanswered).
    Resetting,
    /// Hover inputs (U1 = m g), the lead-in of each test.
    Hover,
    /// U1 above hover.
    Thrust,
    /// U2 > 0.
    Roll,
    /// U3 > 0.
    Pitch,
    /// U4 > 0.
    Yaw,
    /// A roll kick just before the commands stop, so the failsafe has something to level.
    Kick,
    /// Hover answers, each after a foreign publisher's command to climb at 1 g.
    Foreign,
    /// Hover answers while a second client's reset request, naming the foreign publisher as
    /// commander and carrying no commander key, awaits its answer.
    ForeignReset,
    /// No answers at all.
    Silent,
    /// Every answer has a NaN or infinite input.
    NotFinite,
    /// Valid hover inputs again after a failsafe.
    Recovery,
    /// After the end-of-run reset.
    Ended,
}

/// One state as the driver saw it.
#[derive(Debug, Clone, Copy)]
pub struct Seen {
    /// The state.
    pub state: State,
    /// When the driver took it off the wire [ns, CLOCK_MONOTONIC].
    pub received_ns: u64,
    /// What the driver was doing.
    pub segment: Segment,
    /// The command the driver answered it with, if any.
    pub answer: Option<Command>,
}

impl Seen {
    fn has(&self, flag: u32) -> bool {
        self.state.flags & flag != 0
    }
}

/// One reset exchange.
#[derive(Debug, Clone, Copy)]
pub struct ResetRecord {
    /// What was asked.
    pub request: ResetRequest,
    /// The answer, if one came.
    pub response: Option<ResetResponse>,
    /// Request sent -> answer received [s].
    pub wait_s: f64,
    /// Index (in [`Trace::states`]) of the first state with `seq >= first_state_seq`, if seen.
    pub first_state: Option<usize>,
}

/// One line of the service census: what was found, and whether it is what the contract asks.
#[derive(Debug, Clone)]
pub struct PortLine {
    /// E.g. "state: rlilc::State.v1 (232 B, align 8), 1 publisher".
    pub text: String,
    /// As the contract asks.
    pub ok: bool,
}

/// Everything the driver saw.
#[derive(Debug, Clone, Default)]
pub struct Trace {
    /// The services the plant must provide, as found.
    pub ports: Vec<PortLine>,
    /// Every state received, in order.
    pub states: Vec<Seen>,
    /// Every reset exchange, in order.
    pub resets: Vec<ResetRecord>,
    /// Every loop-statistics message, with the number of states received before it.
    pub stats: Vec<(usize, LoopStats)>,
    /// Why the driver stopped early, if it did (the plant died, went silent, refused).
    pub aborted: Option<String>,
    /// Commands the foreign publisher sent.
    pub foreign_sent: u64,
    /// The reset request a second client sent to become the commander, if the driver got there.
    pub foreign_reset: Option<ForeignReset>,
}

/// The bid of a second client to take the plant over with a reset request.
#[derive(Debug, Clone, Copy)]
pub struct ForeignReset {
    /// What it asked: iteration 0, the foreign publisher as commander, no commander key.
    pub request: ResetRequest,
    /// The plant's answer, if one came.
    pub response: Option<ResetResponse>,
    /// States received before it was sent (an index into [`Trace::states`]).
    pub sent_at: usize,
}

/// What the contract and the scenario promise.
#[derive(Debug, Clone)]
pub struct Expect {
    /// The clock the plant was started with.
    pub clock: Clock,
    /// The period [s].
    pub dt_s: f64,
    /// `timing.stale_command_periods`.
    pub stale_limit: u32,
    /// `timing.lockstep_timeout_s` [s].
    pub lockstep_timeout_s: f64,
    /// Vehicle mass [kg].
    pub mass_kg: f64,
    /// Gravity [m/s^2].
    pub gravity_m_s2: f64,
    /// Jxx, Jyy, Jzz [kg m^2].
    pub inertia_kg_m2: [f64; 3],
    /// Arm length d [m].
    pub arm_m: f64,
    /// p_d(0), where every iteration starts [m, NED].
    pub start_position_m: [f64; 3],
    /// Bound of the measurement noise on position [m] and velocity [m/s].
    pub noise_m: [f64; 2],
    /// Relative tolerance of the NED magnitudes (thrust, roll, pitch, yaw).
    pub tolerance: f64,
    /// How far from the start a reset may leave the vehicle [m] (and [m/s], [rad], [rad/s]).
    pub reset_tolerance: f64,
}

/// The inputs the driver flies in each segment, derived from the vehicle so every plant sees
/// the same accelerations.
#[derive(Debug, Clone, Copy)]
pub struct Probe {
    /// Hover thrust m g [N].
    pub hover_n: f64,
    /// U1 of the thrust step: 1.2 m g [N].
    pub thrust_n: f64,
    /// U2 and U3 of the roll and pitch steps: 2.5 rad/s^2 of angular acceleration [N].
    pub tilt_force_n: [f64; 2],
    /// U4 of the yaw step: 1.5 rad/s^2 [N m].
    pub yaw_torque_n_m: f64,
}

impl Probe {
    /// Angular acceleration of the roll and pitch steps [rad/s^2].
    pub const TILT_ACCEL: f64 = 2.5;
    /// Angular acceleration of the yaw step [rad/s^2].
    pub const YAW_ACCEL: f64 = 1.5;
    /// Thrust of the step, as a multiple of the weight.
    pub const THRUST_RATIO: f64 = 1.2;

    /// The probe for a vehicle.
    pub fn new(e: &Expect) -> Self {
        let hover_n = e.mass_kg * e.gravity_m_s2;
        Self {
            hover_n,
            thrust_n: Self::THRUST_RATIO * hover_n,
            tilt_force_n: [
                Self::TILT_ACCEL * e.inertia_kg_m2[0] / e.arm_m,
                Self::TILT_ACCEL * e.inertia_kg_m2[1] / e.arm_m,
            ],
            yaw_torque_n_m: Self::YAW_ACCEL * e.inertia_kg_m2[2],
        }
    }

    /// Inputs (U1..U4) of a segment's answers; `None` where the driver does not answer.
    pub fn inputs(&self, segment: Segment) -> Option<[f64; 4]> {
        let hover = [self.hover_n, 0.0, 0.0, 0.0];
        Some(match segment {
            Segment::Hover | Segment::Recovery | Segment::Foreign | Segment::ForeignReset => hover,
            Segment::Thrust => [self.thrust_n, 0.0, 0.0, 0.0],
            Segment::Roll | Segment::Kick => [self.hover_n, self.tilt_force_n[0], 0.0, 0.0],
            Segment::Pitch => [self.hover_n, 0.0, self.tilt_force_n[1], 0.0],
            Segment::Yaw => [self.hover_n, 0.0, 0.0, self.yaw_torque_n_m],
            Segment::NotFinite => [f64::NAN, 0.0, 0.0, 0.0],
            Segment::Idle | Segment::Resetting | Segment::Silent | Segment::Ended => return None,
        })
    }
}

/// The verdict on one case.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Case {
    /// Stable id (`--skip` takes it).
    pub id: &'static str,
    /// PASS, FAIL or SKIP.
    pub verdict: Verdict,
    /// What the plant did.
    pub measured: String,
    /// What the contract asks.
    pub bound: String,
}

/// A case's outcome.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "UPPERCASE")]
pub enum Verdict {
    /// Within the contract.
    Pass,
    /// Outside it.
    Fail,
    /// Not judged (`--skip`).
    Skip,
}

impl Verdict {
    /// The word in the table.
    pub fn word(self) -> &'static str {
        match self {
            Self::Pass => "PASS",
            Self::Fail => "FAIL",
            Self::Skip => "SKIP",
        }
    }
}

/// Every case id, in the order of the table.
pub const CASE_IDS: [&str; 22] = [
    "services",
    "clock",
    "idle-rate",
    "state-rate",
    "sequence",
    "stamps",
    "reset",
    "thrust",
    "roll",
    "pitch",
    "yaw",
    "command-loss",
    "failsafe-level",
    "failsafe-release",
    "rejected",
    "rejected-counted",
    "foreign-command",
    "foreign-reset",
    "latency",
    "ground-truth",
    "end-of-run",
    // Judged by the caller, which knows whether the check started the plant.
    "stop",
];

fn case(id: &'static str, passed: bool, measured: String, bound: impl Into<String>) -> Case {
    Case { id, verdict: if passed { Verdict::Pass } else { Verdict::Fail }, measured, bound: bound.into() }
}

/// A case the trace holds no data for: fails, naming why the driver stopped.
fn not_reached(id: &'static str, trace: &Trace, bound: impl Into<String>) -> Case {
    let why = trace.aborted.as_deref().unwrap_or("the driver never got there");
    case(id, false, format!("not reached: {why}"), bound)
}

/// Judges every case.
pub fn judge(trace: &Trace, e: &Expect) -> Vec<Case> {
    vec![
        services(trace),
        clock(trace, e),
        idle_rate(trace, e),
        state_rate(trace, e),
        sequence(trace),
        stamps(trace, e),
        reset(trace, e),
        thrust(trace, e),
        tilt(trace, e, Segment::Roll),
        tilt(trace, e, Segment::Pitch),
        tilt(trace, e, Segment::Yaw),
        command_loss(trace, e, Segment::Silent),
        failsafe_level(trace, e),
        failsafe_release(trace),
        command_loss(trace, e, Segment::NotFinite),
        rejected_counted(trace),
        foreign_command(trace, e),
        foreign_reset(trace),
        latency(trace, e),
        ground_truth(trace, e),
        end_of_run(trace),
    ]
}

fn services(trace: &Trace) -> Case {
    let bound = "every service with the contract's type names, sizes and QoS; the plant's ports present";
    if trace.ports.is_empty() {
        return not_reached("services", trace, bound);
    }
    let ok = trace.ports.iter().all(|p| p.ok);
    let measured = trace
        .ports
        .iter()
        .map(|p| if p.ok { p.text.clone() } else { format!("MISSING {}", p.text) })
        .collect::<Vec<_>>()
        .join("; ");
    case("services", ok, measured, bound)
}

fn clock(trace: &Trace, e: &Expect) -> Case {
    let want = e.clock == Clock::Realtime;
    let bound = format!("loop_stats.realtime = {} (the scenario's {} clock)", want as u32, e.clock.name());
    match trace.stats.first() {
        None => not_reached("clock", trace, bound),
        Some((_, s)) => {
            let all_agree = trace.stats.iter().all(|(_, t)| t.realtime == s.realtime);
            case(
                "clock",
                all_agree && (s.realtime != 0) == want,
                format!("loop_stats.realtime = {} in {} messages", s.realtime, trace.stats.len()),
                bound,
            )
        }
    }
}

/// Intervals between the publish stamps of consecutive states that `keep` accepts [s].
fn intervals(trace: &Trace, keep: impl Fn(&Seen, &Seen) -> bool) -> Vec<f64> {
    trace
        .states
        .windows(2)
        .filter(|w| w[1].state.seq == w[0].state.seq + 1 && keep(&w[0], &w[1]))
        .map(|w| w[1].state.published_ns.saturating_sub(w[0].state.published_ns) as f64 * 1e-9)
        .collect()
}

/// The q-quantile of `values` (nearest rank, `metrics::nearest_rank`); NaN for none (every caller
/// judges a case not reached before it asks).
fn quantile(values: &[f64], q: f64) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    rlilc_contract::metrics::nearest_rank(&v, q).unwrap_or(f64::NAN)
}

fn ms(s: f64) -> String {
    format!("{:.2} ms", s * 1e3)
}

fn idle_rate(trace: &Trace, e: &Expect) -> Case {
    let bound = format!("an idle plant publishes every period: median interval {} +- 10 %", ms(e.dt_s));
    let gaps = intervals(trace, |a, b| a.segment == Segment::Idle && b.segment == Segment::Idle);
    if gaps.len() < 10 {
        return not_reached("idle-rate", trace, bound);
    }
    let p50 = quantile(&gaps, 0.5);
    case(
        "idle-rate",
        (p50 - e.dt_s).abs() <= 0.1 * e.dt_s,
        format!("median {} over {} intervals", ms(p50), gaps.len()),
        bound,
    )
}

/// A state of a flight the driver commanded (not idle, not waiting for a reset, not ended).
fn flying(s: &Seen) -> bool {
    !matches!(s.segment, Segment::Idle | Segment::Resetting | Segment::Ended) && !s.has(state_flags::IDLE)
}

fn state_rate(trace: &Trace, e: &Expect) -> Case {
    match e.clock {
        Clock::Realtime => {
            let bound = format!(
                "one state per period on absolute deadlines: median {} +- 5 %, p99 <= {}, at most 1 % of intervals over 1.5 periods",
                ms(e.dt_s),
                ms(1.5 * e.dt_s)
            );
            let gaps = intervals(trace, |a, b| flying(a) && flying(b) && b.state.sample != 0);
            if gaps.len() < 100 {
                return not_reached("state-rate", trace, bound);
            }
            let (p50, p99) = (quantile(&gaps, 0.5), quantile(&gaps, 0.99));
            let late = gaps.iter().filter(|&&g| g > 1.5 * e.dt_s).count();
            let max = gaps.iter().copied().fold(0.0, f64::max);
            case(
                "state-rate",
                (p50 - e.dt_s).abs() <= 0.05 * e.dt_s && p99 <= 1.5 * e.dt_s && late * 100 <= gaps.len(),
                format!(
                    "median {}, p99 {}, max {}; {late} of {} intervals over 1.5 periods",
                    ms(p50),
                    ms(p99),
                    ms(max),
                    gaps.len()
                ),
                bound,
            )
        }
        Clock::Lockstep => {
            let bound =
                "exactly one state per command: each published after the command answering the state before";
            let mut checked = 0;
            let mut early = Vec::new();
            for w in trace.states.windows(2) {
                let (prev, cur) = (&w[0], &w[1]);
                // Failsafe states tick on the clock (nobody commands them); a new iteration's
                // first state answers the reset.
                if !flying(prev) || !flying(cur) || cur.has(state_flags::FAILSAFE) || cur.state.sample == 0 {
                    continue;
                }
                checked += 1;
                match prev.answer {
                    Some(c) if cur.state.published_ns >= c.published_ns => {}
                    _ => early.push(cur.state.seq),
                }
            }
            if checked < 100 {
                return not_reached("state-rate", trace, bound);
            }
            case(
                "state-rate",
                early.is_empty(),
                format!(
                    "{checked} states, {} published before their command{}",
                    early.len(),
                    first_few(&early)
                ),
                bound,
            )
        }
    }
}

/// " (seq 12, 40, ...)" for the first few offenders, or "".
fn first_few(seqs: &[u64]) -> String {
    if seqs.is_empty() {
        return String::new();
    }
    let shown: Vec<String> = seqs.iter().take(3).map(|s| s.to_string()).collect();
    format!(" (seq {}{})", shown.join(", "), if seqs.len() > 3 { ", ..." } else { "" })
}

fn sequence(trace: &Trace) -> Case {
    let bound = "seq +1 per state, never repeated or skipped";
    if trace.states.len() < 2 {
        return not_reached("sequence", trace, bound);
    }
    let broken: Vec<u64> = trace
        .states
        .windows(2)
        .filter(|w| w[1].state.seq != w[0].state.seq + 1)
        .map(|w| w[1].state.seq)
        .collect();
    case(
        "sequence",
        broken.is_empty(),
        format!("{} states, {} breaks{}", trace.states.len(), broken.len(), first_few(&broken)),
        bound,
    )
}

fn stamps(trace: &Trace, e: &Expect) -> Case {
    let bound = "published_ns increasing and 0-1 s old on arrival (one host's CLOCK_MONOTONIC); time_s = sample dt; \
                 sample +1 within an iteration; every number finite";
    if trace.states.len() < 2 {
        return not_reached("stamps", trace, bound);
    }
    let (mut backwards, mut stale, mut bad_time, mut jumps, mut non_finite) = (0, 0, 0, 0, 0);
    let mut ages = Vec::with_capacity(trace.states.len());
    for (i, seen) in trace.states.iter().enumerate() {
        let s = &seen.state;
        let age = seen.received_ns as f64 * 1e-9 - s.published_ns as f64 * 1e-9;
        ages.push(age);
        stale += (!(0.0..=1.0).contains(&age)) as usize;
        bad_time += ((s.time_s - s.sample as f64 * e.dt_s).abs() > 1e-9 * (1.0 + s.time_s.abs())) as usize;
        non_finite += s.floats().any(|x| !x.is_finite()) as usize;
        if i > 0 {
            let prev = &trace.states[i - 1];
            backwards += (s.published_ns <= prev.state.published_ns) as usize;
            let same_flight = s.iteration == prev.state.iteration
                && s.sample != 0
                && !seen.has(state_flags::IDLE)
                && !prev.has(state_flags::IDLE);
            jumps += (same_flight && s.sample != prev.state.sample + 1) as usize;
        }
    }
    let max_age = ages.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    case(
        "stamps",
        backwards + stale + bad_time + jumps + non_finite == 0,
        format!(
            "age max {}; {backwards} not increasing, {stale} implausible, {bad_time} time_s != sample dt, \
             {jumps} sample jumps, {non_finite} with NaN/inf",
            ms(max_age)
        ),
        bound,
    )
}

/// Largest absolute component.
fn max_abs(v: impl IntoIterator<Item = f64>) -> f64 {
    v.into_iter().map(f64::abs).fold(0.0, f64::max)
}

fn reset(trace: &Trace, e: &Expect) -> Case {
    let tol = e.reset_tolerance;
    let bound = format!(
        "accepted, the requested iteration, first state seq = first_state_seq with sample 0, at p_d(0) within {tol} m, \
         at rest within {tol} m/s, level within {tol} rad"
    );
    let starts: Vec<&ResetRecord> = trace.resets.iter().filter(|r| r.request.end_of_run == 0).collect();
    if starts.is_empty() {
        return not_reached("reset", trace, bound);
    }
    let mut problems = Vec::new();
    let (mut offset, mut speed, mut tilt, mut slowest) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for r in &starts {
        let it = r.request.next_iteration;
        slowest = slowest.max(r.wait_s);
        let Some(resp) = r.response else {
            problems.push(format!("iteration {it}: no answer"));
            continue;
        };
        if resp.accepted != 1 || resp.iteration != it {
            problems.push(format!(
                "iteration {it}: answer accepted={} iteration={}",
                resp.accepted, resp.iteration
            ));
        }
        let Some(first) = r.first_state.map(|i| &trace.states[i]) else {
            problems.push(format!("iteration {it}: no state after the answer"));
            continue;
        };
        let s = &first.state;
        if s.seq != resp.first_state_seq || s.iteration != it || s.sample != 0 || first.has(state_flags::IDLE)
        {
            problems.push(format!(
                "iteration {it}: first state seq {} (answer said {}), iteration {}, sample {}{}",
                s.seq,
                resp.first_state_seq,
                s.iteration,
                s.sample,
                if first.has(state_flags::IDLE) { ", idle" } else { "" }
            ));
        }
        let (position, velocity) = best_estimate(first);
        offset = offset.max(max_abs((0..3).map(|i| position[i] - e.start_position_m[i])));
        speed = speed.max(max_abs(velocity));
        tilt = tilt.max(max_abs(s.attitude_rad.into_iter().chain(s.attitude_rate_rad_s)));
    }
    if offset > tol || speed > tol || tilt > tol {
        problems.push(format!("start {offset:.3e} m from p_d(0), {speed:.3e} m/s, {tilt:.3e} rad or rad/s"));
    }
    let measured = if problems.is_empty() {
        format!(
            "{} resets; worst start {offset:.1e} m, {speed:.1e} m/s, {tilt:.1e} rad; slowest answer {}",
            starts.len(),
            ms(slowest)
        )
    } else {
        problems.join("; ")
    };
    case("reset", problems.is_empty(), measured, bound)
}

/// Position and velocity a check should use: ground truth where the plant has it, else the
/// measurement.
fn best_estimate(seen: &Seen) -> ([f64; 3], [f64; 3]) {
    if seen.has(state_flags::GROUND_TRUTH) {
        (seen.state.true_position_m, seen.state.true_velocity_m_s)
    } else {
        (seen.state.measured_position_m, seen.state.measured_velocity_m_s)
    }
}

/// The states of the first run of `segment`, plus the state that follows it when it shows the
/// effect of the segment's last answer (a realtime plant may reset at that tick instead). `Err`
/// says why there is none to judge: fewer than ten states, or a break in `seq` or `sample`.
fn run_of(trace: &Trace, segment: Segment) -> Result<&[Seen], String> {
    let why = || trace.aborted.clone().unwrap_or_else(|| "the driver never got there".into());
    let start = trace.states.iter().position(|s| s.segment == segment).ok_or_else(why)?;
    let mut len = trace.states[start..].iter().take_while(|s| s.segment == segment).count();
    let last = &trace.states[start + len - 1].state;
    if trace
        .states
        .get(start + len)
        .is_some_and(|n| n.state.iteration == last.iteration && n.state.sample == last.sample + 1)
    {
        len += 1;
    }
    let run = &trace.states[start..start + len];
    if len < 10 {
        return Err(format!("only {len} states: {}", why()));
    }
    match run
        .windows(2)
        .find(|w| w[1].state.seq != w[0].state.seq + 1 || w[1].state.sample != w[0].state.sample + 1)
    {
        Some(w) => Err(format!(
            "the run breaks at seq {} -> {}, sample {} -> {}",
            w[0].state.seq, w[1].state.seq, w[0].state.sample, w[1].state.sample
        )),
        None => Ok(run),
    }
}

/// Mean rate of change of `f` across `run` (first to last state) [per s].
fn slope(run: &[Seen], dt_s: f64, f: impl Fn(&Seen) -> f64) -> f64 {
    let (a, b) = (&run[0], &run[run.len() - 1]);
    (f(b) - f(a)) / ((b.state.sample - a.state.sample) as f64 * dt_s)
}

fn within(measured: f64, expected: f64, tolerance: f64) -> bool {
    measured.signum() == expected.signum() && (measured - expected).abs() <= tolerance * expected.abs()
}

fn thrust(trace: &Trace, e: &Expect) -> Case {
    let expected = e.gravity_m_s2 * (1.0 - Probe::THRUST_RATIO);
    let bound = format!(
        "U1 = {} m g accelerates up (NED: -z) by {expected:.3} m/s^2 +- {:.0} %, no horizontal acceleration",
        Probe::THRUST_RATIO,
        e.tolerance * 100.0
    );
    let run = match run_of(trace, Segment::Thrust) {
        Ok(run) => run,
        Err(why) => return case("thrust", false, format!("not judged: {why}"), bound),
    };
    let a: Vec<f64> = (0..3).map(|i| slope(run, e.dt_s, |s| best_estimate(s).1[i])).collect();
    case(
        "thrust",
        within(a[2], expected, e.tolerance) && a[0].abs().max(a[1].abs()) <= e.tolerance * expected.abs(),
        format!("a = ({:+.3}, {:+.3}, {:+.3}) m/s^2 over {} samples", a[0], a[1], a[2], run.len() - 1),
        bound,
    )
}

/// Roll, pitch or yaw: the angular acceleration of a step in U2, U3 or U4, and for roll and
/// pitch the direction the tilt then drives the vehicle (`SPEC.md` section 1).
fn tilt(trace: &Trace, e: &Expect, segment: Segment) -> Case {
    let (id, axis, input, accel, drift) = match segment {
        Segment::Roll => ("roll", 0, "U2", Probe::TILT_ACCEL, Some((1, 1.0, "+y"))),
        Segment::Pitch => ("pitch", 1, "U3", Probe::TILT_ACCEL, Some((0, -1.0, "-x"))),
        _ => ("yaw", 2, "U4", Probe::YAW_ACCEL, None),
    };
    let bound = format!(
        "{input} > 0 gives +{accel} rad/s^2 of {id} acceleration +- {:.0} %{}",
        e.tolerance * 100.0,
        drift.map(|(_, _, dir)| format!(", then drifts toward {dir}")).unwrap_or_default()
    );
    let run = match run_of(trace, segment) {
        Ok(run) => run,
        Err(why) => return case(id, false, format!("not judged: {why}"), bound),
    };
    let alpha = slope(run, e.dt_s, |s| s.state.attitude_rate_rad_s[axis]);
    let mut ok = within(alpha, accel, e.tolerance);
    let mut measured = format!("{id} acceleration {alpha:+.3} rad/s^2 over {} samples", run.len() - 1);
    if let Some((v_axis, sign, dir)) = drift {
        let v = best_estimate(&run[run.len() - 1]).1[v_axis] - best_estimate(&run[0]).1[v_axis];
        // The drift must clear the velocity noise to count as a direction.
        ok &= v * sign > 2.0 * e.noise_m[1];
        measured += &format!(", velocity toward {dir} {:+.4} m/s", v * sign);
    }
    case(id, ok, measured, bound)
}

/// Where the commands stop (`Silent`) or turn NaN (`NotFinite`): the index of the last state
/// answered with a valid command before it, and of the first failsafe state in it.
fn failsafe_onset(trace: &Trace, segment: Segment) -> Option<(usize, Option<usize>)> {
    let start = trace.states.iter().position(|s| s.segment == segment)?;
    let last_valid = (0..start)
        .rev()
        .find(|&i| trace.states[i].answer.is_some_and(|c| c.inputs.iter().all(|x| x.is_finite())))?;
    let onset = (start..trace.states.len())
        .take_while(|&i| trace.states[i].segment == segment)
        .find(|&i| trace.states[i].has(state_flags::FAILSAFE));
    Some((last_valid, onset))
}

fn command_loss(trace: &Trace, e: &Expect, segment: Segment) -> Case {
    let (id, what) = match segment {
        Segment::Silent => ("command-loss", "commands stop"),
        _ => ("rejected", "every command is NaN or infinite"),
    };
    let limit = e.stale_limit;
    let bound = match (e.clock, segment) {
        (Clock::Lockstep, Segment::Silent) => {
            format!("when {what}: FAILSAFE within lockstep_timeout_s = {} s (+0.5 s)", e.lockstep_timeout_s)
        }
        _ => format!("when {what}: FAILSAFE after at most stale_command_periods = {limit} periods"),
    };
    let Some((last_valid, onset)) = failsafe_onset(trace, segment) else {
        return not_reached(id, trace, bound);
    };
    let Some(onset) = onset else {
        let after = trace
            .states
            .iter()
            .skip(last_valid + 1)
            .take_while(|s| s.segment == segment || s.segment == Segment::Kick)
            .count();
        return case(id, false, format!("no FAILSAFE flag in {after} states"), bound);
    };
    let (lv, fs) = (&trace.states[last_valid], &trace.states[onset]);
    // States the plant published after the last valid answer, before the failsafe one.
    let periods = fs.state.seq - lv.state.seq - 1;
    match (e.clock, segment) {
        (Clock::Lockstep, Segment::Silent) => {
            let waited =
                fs.state.published_ns.saturating_sub(lv.answer.map_or(0, |c| c.published_ns)) as f64 * 1e-9;
            case(
                id,
                waited <= e.lockstep_timeout_s + 0.5,
                format!(
                    "FAILSAFE {waited:.3} s after the last command (stale_periods {})",
                    fs.state.stale_periods
                ),
                bound,
            )
        }
        _ => case(
            id,
            periods <= limit as u64,
            format!("FAILSAFE after {periods} periods (state.stale_periods {})", fs.state.stale_periods),
            bound,
        ),
    }
}

fn failsafe_level(trace: &Trace, e: &Expect) -> Case {
    let bound = "the failsafe levels the vehicle (roll halves or falls under 1 mrad) at hover thrust \
                 (|a_z| <= 1 m/s^2), applies no command (applied_command_seq = none)";
    let run: Vec<&Seen> = trace
        .states
        .iter()
        .filter(|s| s.segment == Segment::Silent && s.has(state_flags::FAILSAFE))
        .collect();
    if run.len() < 20 {
        let measured = match trace.aborted.as_deref() {
            Some(why) => format!("not reached: {why}"),
            None => format!("only {} failsafe states while the commands were stopped", run.len()),
        };
        return case("failsafe-level", false, measured, bound);
    }
    let roll: Vec<f64> = run.iter().map(|s| s.state.attitude_rad[0].abs()).collect();
    let (peak, last) = (roll.iter().copied().fold(0.0, f64::max), roll[roll.len() - 1]);
    let (a, b) = (run[0], run[run.len() - 1]);
    let a_z = (best_estimate(b).1[2] - best_estimate(a).1[2])
        / (b.state.sample.saturating_sub(a.state.sample).max(1) as f64 * e.dt_s);
    let applied = run.iter().filter(|s| s.state.applied_command_seq != NO_COMMAND).count();
    case(
        "failsafe-level",
        (last <= 0.5 * peak || last < 1e-3) && a_z.abs() <= 1.0 && applied == 0,
        format!(
            "roll {peak:.4} -> {last:.4} rad, a_z {a_z:+.3} m/s^2 over {} states, {applied} with a command applied",
            run.len()
        ),
        bound,
    )
}

fn failsafe_release(trace: &Trace) -> Case {
    let bound = "FAILSAFE released within 2 states of the first valid command, after each failsafe";
    let mut releases = Vec::new();
    for (i, s) in trace.states.iter().enumerate() {
        let first_recovery = s.segment == Segment::Recovery
            && trace.states.get(i.wrapping_sub(1)).is_none_or(|p| p.segment != Segment::Recovery);
        if !first_recovery {
            continue;
        }
        if !s.has(state_flags::FAILSAFE) {
            releases.push(Err("no failsafe to release"));
            continue;
        }
        let released = trace.states[i + 1..]
            .iter()
            .take_while(|t| t.segment == Segment::Recovery)
            .position(|t| !t.has(state_flags::FAILSAFE))
            .map(|k| k + 1);
        releases.push(released.ok_or("never"));
    }
    if releases.len() < 2 {
        return not_reached("failsafe-release", trace, bound);
    }
    let ok = releases.iter().all(|r| r.is_ok_and(|k| k <= 2));
    let shown: Vec<String> =
        releases.iter().map(|r| r.map_or_else(|why| why.to_string(), |k| format!("{k} state(s)"))).collect();
    case("failsafe-release", ok, format!("released after: {}", shown.join("; ")), bound)
}

fn rejected_counted(trace: &Trace) -> Case {
    let bound = "every NaN/inf command refused: counted in loop_stats.rejected_commands, COMMAND_REJECTED on the state after it";
    let sent: Vec<usize> = (0..trace.states.len())
        .filter(|&i| trace.states[i].answer.is_some_and(|c| !c.inputs.iter().all(|x| x.is_finite())))
        .collect();
    if sent.is_empty() {
        return not_reached("rejected-counted", trace, bound);
    }
    // Each NaN command shows in the first state the plant published after taking it: the one
    // after the state it answered when it came in time, a later one when the driver was late
    // (a failsafe plant keeps ticking). The plant takes commands just before it publishes, so a
    // command sent in that moment shows one state later: the first two published after it count.
    let followed: Vec<usize> = sent
        .iter()
        .filter_map(|&i| {
            let sent_ns = trace.states[i].answer?.published_ns;
            let first = trace.states[i + 1..].iter().position(|n| n.state.published_ns > sent_ns)?;
            Some(i + 1 + first)
        })
        .collect();
    let flagged = followed
        .iter()
        .filter(|&&j| trace.states[j..].iter().take(2).any(|n| n.has(state_flags::COMMAND_REJECTED)))
        .count();
    // The counter's rise across the segment: the last statistics before the first NaN command
    // and the first after the last.
    let before = trace.stats.iter().rev().find(|(at, _)| *at <= sent[0]).map(|(_, s)| s.rejected_commands);
    let after =
        trace.stats.iter().find(|(at, _)| *at > sent[sent.len() - 1]).map(|(_, s)| s.rejected_commands);
    let counted = match (before, after) {
        (Some(b), Some(a)) => Some(a.saturating_sub(b)),
        _ => None,
    };
    case(
        "rejected-counted",
        flagged == followed.len() && counted == Some(sent.len() as u64),
        format!(
            "{} sent, {} counted, {flagged} of {} flagged",
            sent.len(),
            counted.map_or("?".to_string(), |c| c.to_string()),
            followed.len()
        ),
        bound,
    )
}

fn foreign_command(trace: &Trace, e: &Expect) -> Case {
    let bound = "commands from a publisher other than the commander of the last reset ignored: the vehicle hovers \
                 (|a_z| <= 0.1 g, not the foreign 1 g climb), FOREIGN_COMMAND on the state after each, all counted in \
                 loop_stats.foreign_commands";
    let run = match run_of(trace, Segment::Foreign) {
        Ok(run) => run,
        Err(why) => return case("foreign-command", false, format!("not judged: {why}"), bound),
    };
    let a_z = slope(run, e.dt_s, |s| best_estimate(s).1[2]);
    let flagged = run[1..].iter().filter(|s| s.has(state_flags::FOREIGN_COMMAND)).count();
    let first = trace.states.iter().position(|s| s.segment == Segment::Foreign).unwrap_or(0);
    let last = trace.states.iter().rposition(|s| s.segment == Segment::Foreign).unwrap_or(0);
    let before = trace.stats.iter().rev().find(|(at, _)| *at <= first).map(|(_, s)| s.foreign_commands);
    let after = trace.stats.iter().find(|(at, _)| *at > last).map(|(_, s)| s.foreign_commands);
    let counted = before.zip(after).map(|(b, a)| a.saturating_sub(b));
    case(
        "foreign-command",
        a_z.abs() <= 0.1 * e.gravity_m_s2 && flagged == run.len() - 1 && counted == Some(trace.foreign_sent),
        format!(
            "a_z {a_z:+.3} m/s^2; {} sent, {} counted, {flagged} of {} states flagged",
            trace.foreign_sent,
            counted.map_or("?".to_string(), |c| c.to_string()),
            run.len() - 1
        ),
        bound,
    )
}

fn foreign_reset(trace: &Trace) -> Case {
    let bound = "a reset request from a second client (no commander key; for a plant without one, a client other \
                 than the one that reset it first) is refused: accepted = 0, the iteration flies on, counted in \
                 loop_stats.refused_resets";
    let Some(bid) = &trace.foreign_reset else { return not_reached("foreign-reset", trace, bound) };
    let Some(response) = bid.response else {
        return case("foreign-reset", false, "no answer to the second client's reset request".into(), bound);
    };
    // Flown on: no state of the segments that follow it (up to the next reset of the driver's
    // own) starts an iteration or idles.
    let after: Vec<&Seen> = trace.states[bid.sent_at.min(trace.states.len())..]
        .iter()
        .take_while(|s| matches!(s.segment, Segment::ForeignReset | Segment::Foreign))
        .collect();
    let restarted = after.iter().filter(|s| s.state.sample == 0 || s.has(state_flags::IDLE)).count();
    let before = trace.stats.iter().rev().find(|(at, _)| *at <= bid.sent_at).map(|(_, s)| s.refused_resets);
    let later = trace.stats.iter().find(|(at, _)| *at > bid.sent_at).map(|(_, s)| s.refused_resets);
    let counted = later.map(|l| l.saturating_sub(before.unwrap_or(0)));
    case(
        "foreign-reset",
        response.accepted == 0 && !after.is_empty() && restarted == 0 && counted == Some(1),
        format!(
            "accepted = {}; {} of {} states after it began an iteration or idled; {} counted",
            response.accepted,
            restarted,
            after.len(),
            counted.map_or("?".to_string(), |c| c.to_string())
        ),
        bound,
    )
}

fn latency(trace: &Trace, e: &Expect) -> Case {
    let bound =
        format!("state age at the controller and loop latency p99 <= half a period ({})", ms(0.5 * e.dt_s));
    let ages: Vec<f64> = trace
        .states
        .iter()
        .filter(|s| s.answer.is_some())
        .map(|s| s.received_ns.saturating_sub(s.state.published_ns) as f64 * 1e-9)
        .collect();
    let Some((_, last)) = trace.stats.last() else { return not_reached("latency", trace, bound) };
    if ages.is_empty() || last.loop_latency.count == 0 {
        return not_reached("latency", trace, bound);
    }
    let us = |ns: u64| ns as f64 / 1e3;
    let (age50, age99) = (quantile(&ages, 0.5), quantile(&ages, 0.99));
    let loop99 = last.loop_latency.p99 as f64 * 1e-9;
    case(
        "latency",
        age99 <= 0.5 * e.dt_s && loop99 <= 0.5 * e.dt_s,
        format!(
            "state age p50 {:.1} us p99 {:.1} us; command age at the plant p50 {:.1} us p99 {:.1} us; \
             loop p50 {:.1} us p99 {:.1} us ({} commands)",
            age50 * 1e6,
            age99 * 1e6,
            us(last.controller_to_plant.p50),
            us(last.controller_to_plant.p99),
            us(last.loop_latency.p50),
            us(last.loop_latency.p99),
            last.loop_latency.count
        ),
        bound,
    )
}

fn ground_truth(trace: &Trace, e: &Expect) -> Case {
    let bound = format!(
        "GROUND_TRUTH on every state or none; with it, measured within the noise bounds ({} m, {} m/s) of true",
        e.noise_m[0], e.noise_m[1]
    );
    if trace.states.is_empty() {
        return not_reached("ground-truth", trace, bound);
    }
    let with = trace.states.iter().filter(|s| s.has(state_flags::GROUND_TRUTH)).count();
    if with == 0 {
        return case(
            "ground-truth",
            true,
            "no GROUND_TRUTH flag: true_* carries the plant's estimate (metrics use it)".into(),
            bound,
        );
    }
    let eps = 1e-9;
    let off = trace
        .states
        .iter()
        .filter(|s| {
            let st = &s.state;
            (0..3).any(|i| {
                (st.measured_position_m[i] - st.true_position_m[i]).abs() > e.noise_m[0] + eps
                    || (st.measured_velocity_m_s[i] - st.true_velocity_m_s[i]).abs() > e.noise_m[1] + eps
            })
        })
        .count();
    case(
        "ground-truth",
        with == trace.states.len() && off == 0,
        format!(
            "GROUND_TRUTH on {with} of {} states; {off} measured outside the noise bounds",
            trace.states.len()
        ),
        bound,
    )
}

fn end_of_run(trace: &Trace) -> Case {
    let bound = "end_of_run accepted; final loop_stats with end_of_run = 1; then IDLE states";
    let Some(r) = trace.resets.iter().find(|r| r.request.end_of_run != 0) else {
        return not_reached("end-of-run", trace, bound);
    };
    let accepted = r.response.is_some_and(|resp| resp.accepted == 1);
    let final_stats = trace.stats.iter().any(|(_, s)| s.end_of_run == 1);
    let ended: Vec<&Seen> = trace.states.iter().filter(|s| s.segment == Segment::Ended).collect();
    let idle = ended.iter().filter(|s| s.has(state_flags::IDLE)).count();
    case(
        "end-of-run",
        accepted && final_stats && !ended.is_empty() && idle == ended.len(),
        format!(
            "answer {}, final loop_stats {}, {idle} of {} states after it idle",
            if accepted { "accepted" } else { "missing or refused" },
            if final_stats { "received" } else { "missing" },
            ended.len()
        ),
        bound,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.01;

    fn expect(clock: Clock) -> Expect {
        Expect {
            clock,
            dt_s: DT,
            stale_limit: 3,
            lockstep_timeout_s: 1.0,
            mass_kg: 1.5,
            gravity_m_s2: 9.81,
            inertia_kg_m2: [1.745e-2, 1.745e-2, 3.175e-2],
            arm_m: 0.225,
            start_position_m: [0.0, 0.0, -120.0],
            noise_m: [0.002, 0.002],
            tolerance: 0.1,
            reset_tolerance: 0.05,
        }
    }

    /// States seq `first..`, one per period, in `segment`, flying iteration 0 from `sample`.
    fn states(first: u64, sample: u32, count: usize, segment: Segment) -> Vec<Seen> {
        (0..count)
            .map(|k| {
                let n = sample + k as u32;
                let published_ns = 1_000_000_000 + (first + k as u64) * 10_000_000;
                Seen {
                    state: State {
                        seq: first + k as u64,
                        sample: n,
                        time_s: n as f64 * DT,
                        published_ns,
                        flags: state_flags::GROUND_TRUTH,
                        ..State::default()
                    },
                    received_ns: published_ns + 5_000,
                    segment,
                    answer: None,
                }
            })
            .collect()
    }

    /// Answers every state of `run` with `inputs`, 2 us after it arrived.
    fn answer_all(run: &mut [Seen], inputs: [f64; 4]) {
        for s in run {
            s.answer = Some(Command {
                state_seq: s.state.seq,
                published_ns: s.received_ns + 2_000,
                inputs,
                ..Command::default()
            });
        }
    }

    fn verdict(cases: &[Case], id: &str) -> Verdict {
        cases.iter().find(|c| c.id == id).unwrap().verdict
    }

    fn run_case(trace: &Trace, clock: Clock, id: &str) -> Case {
        judge(trace, &expect(clock)).into_iter().find(|c| c.id == id).unwrap()
    }

    #[test]
    fn a_skipped_sequence_number_is_named() {
        let mut trace = Trace { states: states(1, 0, 50, Segment::Hover), ..Trace::default() };
        assert_eq!(run_case(&trace, Clock::Lockstep, "sequence").verdict, Verdict::Pass);
        trace.states.remove(20);
        let c = run_case(&trace, Clock::Lockstep, "sequence");
        assert_eq!(c.verdict, Verdict::Fail);
        assert!(c.measured.contains("1 breaks (seq 22)"), "{}", c.measured);
    }

    #[test]
    fn stamps_that_go_back_or_lie_about_time_fail() {
        let good = Trace { states: states(1, 0, 20, Segment::Hover), ..Trace::default() };
        assert_eq!(run_case(&good, Clock::Realtime, "stamps").verdict, Verdict::Pass);
        for spoil in [
            |s: &mut Vec<Seen>| s[5].state.published_ns = s[4].state.published_ns,
            |s: &mut Vec<Seen>| s[5].state.time_s += 0.005,
            |s: &mut Vec<Seen>| s[5].state.sample += 1,
            |s: &mut Vec<Seen>| s[5].state.attitude_rad[1] = f64::NAN,
            |s: &mut Vec<Seen>| s[5].received_ns = s[5].state.published_ns + 2_000_000_000,
        ] {
            let mut bad = good.clone();
            spoil(&mut bad.states);
            assert_eq!(run_case(&bad, Clock::Realtime, "stamps").verdict, Verdict::Fail);
        }
    }

    #[test]
    fn realtime_rate_is_judged_on_intervals() {
        let trace = Trace { states: states(1, 0, 300, Segment::Hover), ..Trace::default() };
        assert_eq!(run_case(&trace, Clock::Realtime, "state-rate").verdict, Verdict::Pass);
        // 83 Hz, as PX4 users see where they asked for 100.
        let mut slow = trace.clone();
        for (k, s) in slow.states.iter_mut().enumerate() {
            s.state.published_ns = 1_000_000_000 + k as u64 * 12_048_000;
        }
        let c = run_case(&slow, Clock::Realtime, "state-rate");
        assert_eq!(c.verdict, Verdict::Fail, "{}", c.measured);
        assert!(c.measured.contains("median 12.05 ms"), "{}", c.measured);
    }

    #[test]
    fn a_lockstep_state_before_its_command_fails() {
        let mut trace = Trace { states: states(1, 0, 200, Segment::Hover), ..Trace::default() };
        answer_all(&mut trace.states, [14.715, 0.0, 0.0, 0.0]);
        assert_eq!(run_case(&trace, Clock::Lockstep, "state-rate").verdict, Verdict::Pass);
        // The plant published state 101 before the command answering state 100 existed.
        trace.states[99].answer.as_mut().unwrap().published_ns = trace.states[100].state.published_ns + 1;
        let c = run_case(&trace, Clock::Lockstep, "state-rate");
        assert_eq!(c.verdict, Verdict::Fail);
        assert!(c.measured.contains("(seq 101)"), "{}", c.measured);
    }

    /// A thrust run whose velocity changes by `a_z dt` per sample.
    fn thrust_trace(a_z: f64) -> Trace {
        let mut run = states(1, 0, 31, Segment::Thrust);
        for (k, s) in run.iter_mut().enumerate() {
            s.state.true_velocity_m_s[2] = a_z * k as f64 * DT;
        }
        answer_all(&mut run[..30], [17.658, 0.0, 0.0, 0.0]);
        run[30].segment = Segment::Resetting;
        Trace { states: run, ..Trace::default() }
    }

    #[test]
    fn thrust_must_accelerate_up_by_the_expected_amount() {
        let expected = 9.81 * (1.0 - Probe::THRUST_RATIO);
        assert_eq!(run_case(&thrust_trace(expected), Clock::Lockstep, "thrust").verdict, Verdict::Pass);
        assert_eq!(
            run_case(&thrust_trace(1.05 * expected), Clock::Lockstep, "thrust").verdict,
            Verdict::Pass
        );
        assert_eq!(
            run_case(&thrust_trace(-expected), Clock::Lockstep, "thrust").verdict,
            Verdict::Fail,
            "flipped sign"
        );
        assert_eq!(
            run_case(&thrust_trace(1.5 * expected), Clock::Lockstep, "thrust").verdict,
            Verdict::Fail,
            "too strong"
        );
    }

    /// Hover answered, then `unanswered` states in `segment` (answered with NaN when
    /// `NotFinite`), the last `flagged` of them FAILSAFE.
    fn loss_trace(segment: Segment, unanswered: usize, flagged: usize) -> Trace {
        let mut trace = Trace { states: states(1, 0, 20, Segment::Hover), ..Trace::default() };
        answer_all(&mut trace.states, [14.715, 0.0, 0.0, 0.0]);
        let mut tail = states(21, 20, unanswered, segment);
        for s in tail.iter_mut().rev().take(flagged) {
            s.state.flags |= state_flags::FAILSAFE;
        }
        if segment == Segment::NotFinite {
            answer_all(&mut tail, [f64::NAN, 0.0, 0.0, 0.0]);
        }
        trace.states.extend(tail);
        trace
    }

    #[test]
    fn failsafe_must_come_within_the_stale_limit() {
        for segment in [Segment::Silent, Segment::NotFinite] {
            let id = if segment == Segment::Silent { "command-loss" } else { "rejected" };
            // Three stale periods, then the failsafe state: the contract's limit.
            let c = run_case(&loss_trace(segment, 10, 7), Clock::Realtime, id);
            assert_eq!(c.verdict, Verdict::Pass, "{}", c.measured);
            assert!(c.measured.contains("after 3 periods"), "{}", c.measured);
            assert_eq!(run_case(&loss_trace(segment, 10, 6), Clock::Realtime, id).verdict, Verdict::Fail);
            let never = run_case(&loss_trace(segment, 10, 0), Clock::Realtime, id);
            assert!(never.measured.contains("no FAILSAFE"), "{}", never.measured);
        }
    }

    /// A NaN command the driver sent late (after the plant's next state) shows one state later:
    /// flagged there, it passes; flagged nowhere, it fails.
    #[test]
    fn a_late_rejected_command_is_looked_for_where_the_plant_took_it() {
        let mut trace = loss_trace(Segment::NotFinite, 10, 7);
        let stats = |rejected| LoopStats { rejected_commands: rejected, ..LoopStats::default() };
        trace.stats = vec![(0, stats(2)), (30, stats(12))];
        for s in &mut trace.states[21..] {
            s.state.flags |= state_flags::COMMAND_REJECTED;
        }
        // The command answering state 24 left the driver after state 25 was published (and
        // after state 26: the plant took it just after its drain), so 25 and 26 carry no flag.
        let late = trace.states[26].state.published_ns + 1;
        trace.states[24].answer.as_mut().unwrap().published_ns = late;
        trace.states[25].state.flags &= !state_flags::COMMAND_REJECTED;
        let c = run_case(&trace, Clock::Realtime, "rejected-counted");
        assert_eq!(c.verdict, Verdict::Pass, "{}", c.measured);
        for s in &mut trace.states[26..29] {
            s.state.flags &= !state_flags::COMMAND_REJECTED;
        }
        let c = run_case(&trace, Clock::Realtime, "rejected-counted");
        assert_eq!(c.verdict, Verdict::Fail, "{}", c.measured);
    }

    #[test]
    fn rejected_commands_must_be_counted_and_flagged() {
        let mut trace = loss_trace(Segment::NotFinite, 10, 7);
        let stats = |rejected| LoopStats { rejected_commands: rejected, ..LoopStats::default() };
        trace.stats = vec![(0, stats(2)), (30, stats(12))];
        for s in &mut trace.states[21..] {
            s.state.flags |= state_flags::COMMAND_REJECTED;
        }
        let c = run_case(&trace, Clock::Realtime, "rejected-counted");
        assert_eq!(c.verdict, Verdict::Pass, "{}", c.measured);
        // The NaN answering the last state shows in the state after it, once the trace has it.
        let mut one_more = states(31, 30, 1, Segment::Recovery);
        one_more[0].state.flags |= state_flags::COMMAND_REJECTED;
        trace.states.extend(one_more);
        assert_eq!(run_case(&trace, Clock::Realtime, "rejected-counted").verdict, Verdict::Pass);
        trace.stats[1].1.rejected_commands = 11;
        let c = run_case(&trace, Clock::Realtime, "rejected-counted");
        assert_eq!(c.verdict, Verdict::Fail);
        assert!(c.measured.contains("10 sent, 9 counted"), "{}", c.measured);
    }

    #[test]
    fn a_reset_must_start_where_it_said() {
        let mut trace = Trace { states: states(1, 0, 5, Segment::Hover), ..Trace::default() };
        trace.states[0].state.true_position_m = [0.0, 0.0, -120.0];
        let response =
            ResetResponse { iteration: 0, accepted: 1, first_state_seq: 1, ..ResetResponse::default() };
        trace.resets.push(ResetRecord {
            request: ResetRequest { next_iteration: 0, end_of_run: 0, ..ResetRequest::default() },
            response: Some(response),
            wait_s: 0.01,
            first_state: Some(0),
        });
        assert_eq!(run_case(&trace, Clock::Lockstep, "reset").verdict, Verdict::Pass);
        let mut wrong_seq = trace.clone();
        wrong_seq.resets[0].response.as_mut().unwrap().first_state_seq = 2;
        assert_eq!(run_case(&wrong_seq, Clock::Lockstep, "reset").verdict, Verdict::Fail);
        let mut away = trace.clone();
        away.states[0].state.true_position_m[0] = 0.2;
        let c = run_case(&away, Clock::Lockstep, "reset");
        assert_eq!(c.verdict, Verdict::Fail);
        assert!(c.measured.contains("2.000e-1 m from p_d(0)"), "{}", c.measured);
    }

    #[test]
    fn a_second_clients_reset_must_be_refused_counted_and_change_nothing() {
        let mut trace = Trace { states: states(1, 0, 10, Segment::Hover), ..Trace::default() };
        let mut after = states(11, 10, 10, Segment::ForeignReset);
        after.extend(states(21, 20, 10, Segment::Foreign));
        trace.states.extend(after);
        let stats = |refused| LoopStats { refused_resets: refused, ..LoopStats::default() };
        trace.stats = vec![(0, stats(0)), (30, stats(1))];
        let refused = ResetResponse::default();
        trace.foreign_reset =
            Some(ForeignReset { request: ResetRequest::default(), response: Some(refused), sent_at: 10 });
        let c = run_case(&trace, Clock::Realtime, "foreign-reset");
        assert_eq!(c.verdict, Verdict::Pass, "{}", c.measured);
        let mut uncounted = trace.clone();
        uncounted.stats[1].1.refused_resets = 0;
        assert_eq!(run_case(&uncounted, Clock::Realtime, "foreign-reset").verdict, Verdict::Fail);
        // Taken: accepted, and the stranger's iteration 0 begins.
        let mut taken = trace.clone();
        taken.foreign_reset.as_mut().unwrap().response =
            Some(ResetResponse { accepted: 1, first_state_seq: 14, ..ResetResponse::default() });
        taken.states[13].state.sample = 0;
        let c = run_case(&taken, Clock::Realtime, "foreign-reset");
        assert_eq!(c.verdict, Verdict::Fail);
        assert!(c.measured.contains("accepted = 1; 1 of 20 states"), "{}", c.measured);
        let mut unanswered = trace.clone();
        unanswered.foreign_reset.as_mut().unwrap().response = None;
        assert_eq!(run_case(&unanswered, Clock::Realtime, "foreign-reset").verdict, Verdict::Fail);
    }

    #[test]
    fn the_clock_must_be_the_scenarios() {
        let trace =
            Trace { stats: vec![(0, LoopStats { realtime: 1, ..LoopStats::default() })], ..Trace::default() };
        assert_eq!(verdict(&judge(&trace, &expect(Clock::Realtime)), "clock"), Verdict::Pass);
        assert_eq!(verdict(&judge(&trace, &expect(Clock::Lockstep)), "clock"), Verdict::Fail);
    }

    #[test]
    fn an_empty_trace_fails_every_case_naming_why() {
        let trace = Trace { aborted: Some("no plant".into()), ..Trace::default() };
        for c in judge(&trace, &expect(Clock::Lockstep)) {
            assert_eq!(c.verdict, Verdict::Fail, "{}", c.id);
            assert!(
                c.measured.contains("no plant") || c.measured.contains("no GROUND_TRUTH"),
                "{}: {}",
                c.id,
                c.measured
            );
        }
    }

    /// The contract document's table names every case, so a bridge author can look each up.
    #[test]
    fn every_case_is_in_the_contract_document() {
        let doc =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/PLANT_CONTRACT.md")).unwrap();
        for id in CASE_IDS {
            assert!(doc.contains(&format!("`{id}`")), "docs/PLANT_CONTRACT.md does not describe case {id}");
        }
    }

    #[test]
    fn probe_inputs_give_the_stated_accelerations() {
        let e = expect(Clock::Lockstep);
        let p = Probe::new(&e);
        assert!((p.tilt_force_n[0] * e.arm_m / e.inertia_kg_m2[0] - Probe::TILT_ACCEL).abs() < 1e-12);
        assert!((p.yaw_torque_n_m / e.inertia_kg_m2[2] - Probe::YAW_ACCEL).abs() < 1e-12);
        assert!(p.inputs(Segment::Silent).is_none() && p.inputs(Segment::NotFinite).unwrap()[0].is_nan());
    }
}
