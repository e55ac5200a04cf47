"""rlilc's second plant: the SPEC quadrotor in Python, speaking the plant contract over iceoryx2.

The process half of the Python plant (the model is rlilc_model.py). It does what
docs/PLANT_CONTRACT.md asks of any plant, as plant/src/process.rs does for the Rust one:

- owns the clock: `realtime` ticks on absolute 100 Hz deadlines and holds the newest valid
  command (zero-order hold); `lockstep` publishes one state per command;
- serves the reset handshake, idles before the first reset and after the end of the run;
- carries out a reset only with the launch's commander key (RLILC_COMMANDER_KEY in its
  environment), or, started without one, only from the client that reset it first this run
  (until the run ends, or until that client is gone: seen when the requester is the service's
  only client); refuses (accepted = 0) and counts every other;
- flies its failsafe (level, hover thrust) after `timing.stale_command_periods` periods without
  a valid command (NaN/inf commands are refused and count as missing; lockstep waits
  `timing.lockstep_timeout_s` for a command that never comes), flags it, and releases it when
  valid commands return;
- publishes loop statistics at every reset and at the end;
- stops cleanly (exit 0) on SIGINT or SIGTERM.

Started by `rlilc launch --plant-exe bridges/python/rlilc-plant-py` (or plant-check) with the
arguments every plant gets: --scenario FILE --domain NAME --vehicle ID.
"""

import argparse
import ctypes
import hmac
import math
import os
import signal
import sys
import time
import tomllib
import traceback

import numpy as np

import iceoryx2 as iox2
import rlilc_model as model
import rlilc_wire as wire

EXIT_USAGE, EXIT_FAILURE = 2, 1


def log(line: str) -> None:
    """A status line, written whole in one call (the launcher's children share its stderr)."""
    os.write(2, (line + "\n").encode())


STOP = {"signal": None}


def _on_signal(signum, _frame):
    STOP["signal"] = signal.Signals(signum).name


def stop_requested() -> bool:
    return STOP["signal"] is not None


def now_ns() -> int:
    """CLOCK_MONOTONIC [ns]: the clock of every stamp on the wire."""
    return time.monotonic_ns()


def tighten_timer_slack() -> None:
    """Timed sleeps wake on time (the default 50 us slack would show as jitter)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(29, ctypes.c_ulong(1), 0, 0, 0)  # PR_SET_TIMERSLACK
    except OSError:
        pass


def sleep_until_ns(deadline_ns: int) -> None:
    remaining = deadline_ns - now_ns()
    if remaining > 0:
        time.sleep(remaining / 1e9)


def copy_of(sample, cls):
    """A private copy of a received payload (the shared-memory sample is released at once:
    a subscriber may hold only two)."""
    value = cls()
    ctypes.memmove(ctypes.addressof(value), sample.payload_ptr, ctypes.sizeof(cls))
    sample.delete()
    return value


class Percentiles:
    """One latency distribution, kept exactly (the Rust plant keeps an HdrHistogram)."""

    def __init__(self):
        self.values = []

    def record(self, ns: int) -> None:
        self.values.append(max(ns, 1))

    def summary(self) -> wire.LatencyPercentiles:
        if not self.values:
            return wire.LatencyPercentiles()
        v = np.sort(np.asarray(self.values, dtype=np.uint64))

        def q(p):
            return int(v[min(len(v), max(1, math.ceil(p * len(v)))) - 1])

        return wire.LatencyPercentiles(
            count=len(v), p50=q(0.5), p90=q(0.9), p99=q(0.99), p999=q(0.999), max=int(v[-1])
        )


class Services:
    """The contract's services, opened with its QoS (rlilc_wire.SERVICES and Qos)."""

    def __init__(self, node, vehicle: str):
        qos = wire.Qos
        self.ports = {}
        for name, spec in wire.SERVICES.items():
            service_name = iox2.ServiceName.new(wire.service_name(vehicle, name))
            builder = node.service_builder(service_name)
            if spec["pattern"] == "publish_subscribe":
                builder = (
                    builder.publish_subscribe(spec["payload"])
                    .history_size(spec["history"])
                    .subscriber_max_buffer_size(spec["max_buffer"])
                    .subscriber_max_borrowed_samples(qos.SUBSCRIBER_MAX_BORROWED_SAMPLES)
                    .max_publishers(qos.MAX_PUBLISHERS)
                    .max_subscribers(qos.MAX_SUBSCRIBERS)
                    .max_nodes(qos.MAX_NODES)
                    .enable_safe_overflow(qos.SAFE_OVERFLOW)
                )
            elif spec["pattern"] == "request_response":
                builder = (
                    builder.request_response(spec["request"], spec["response"])
                    .max_clients(qos.MAX_CLIENTS)
                    .max_servers(qos.MAX_SERVERS)
                    .max_nodes(qos.MAX_NODES)
                    .max_active_requests_per_client(qos.MAX_ACTIVE_REQUESTS_PER_CLIENT)
                    .max_response_buffer_size(qos.MAX_RESPONSE_BUFFER_SIZE)
                    .enable_fire_and_forget_requests(qos.FIRE_AND_FORGET)
                )
            else:
                builder = (
                    builder.event()
                    .max_notifiers(qos.MAX_NOTIFIERS)
                    .max_listeners(qos.MAX_LISTENERS)
                    .max_nodes(qos.MAX_NODES)
                )
            try:
                self.ports[name] = builder.open_or_create()
            except Exception as e:  # iceoryx2 raises its own exception types
                raise RuntimeError(
                    f"open service {wire.service_name(vehicle, name)}: {e!r} (another rlilc version running in this domain?)"
                ) from e


class Waiter:
    """Waits for the answer to the state just published: spins (`spin`), blocks on the
    wake_plant event (`event`), or spins for the budget first (`hybrid`). Answers are never due
    on a schedule, so there is no periodic alarm (contract/src/wait.rs `without_alarm`)."""

    def __init__(self, strategy: str, spin_budget_s: float, listener):
        self.strategy = strategy
        self.spin_budget_s = spin_budget_s
        self.listener = listener

    def wait(self, deadline_ns: int, poll):
        got = poll()
        if got is not None:
            return got
        spin_until = {
            "spin": deadline_ns,
            "event": now_ns(),
            "hybrid": min(deadline_ns, now_ns() + int(self.spin_budget_s * 1e9)),
        }[self.strategy]
        while now_ns() < spin_until:
            got = poll()
            if got is not None or stop_requested():
                return got
        while not stop_requested():
            remaining = deadline_ns - now_ns()
            if remaining <= 0:
                return poll()
            # Slices of at most 50 ms, so a stop request is seen soon.
            try:
                self.listener.timed_wait(iox2.Duration.from_nanos(min(remaining, 50_000_000)))
            except Exception as e:
                # A signal interrupts the wait: a stop request, or one that only means "wait
                # again" (SIGCONT after a SIGSTOP, SIGWINCH).
                if stop_requested():
                    return None
                if "InterruptSignal" not in repr(e):
                    raise
            got = poll()
            if got is not None:
                return got
        return None


IDLE, FLYING, FAILSAFE = "idle", "flying", "failsafe"
ANSWER_NONE, ANSWER_VALID, ANSWER_REJECTED = 0, 1, 2


class Plant:
    def __init__(self, scenario: dict, vehicle: str, domain: str, key):
        self.timing = scenario["timing"]
        self.pid = scenario["pid"]
        self.clock = self.timing["clock"]
        self.dt_ns = round(float(self.timing["dt_s"]) * 1e9)
        self.stale_limit = int(self.timing["stale_command_periods"])
        self.sim = model.Simulator(scenario)

        config = iox2.config.global_config()
        config.global_cfg.prefix = iox2.FileName.new(domain)
        self.node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(wire.node_name(vehicle, "plant")))
            .config(config)
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
        ports = Services(self.node, vehicle).ports
        self.command_sub = ports["command"].subscriber_builder().buffer_size(wire.Qos.SHALLOW_BUFFER).create()
        self.reset_service = ports["reset"]
        self.reset_server = ports["reset"].server_builder().create()
        self.stats_pub = ports["loop_stats"].publisher_builder().create()
        self.progress_sub = ports["recorder_progress"].subscriber_builder().buffer_size(wire.Qos.SHALLOW_BUFFER).create()
        self.wake_controller = ports["wake_controller"].notifier_builder().create()
        self.notify_controller = self.timing["controller_wait"] != "spin"
        self.waiter = Waiter(
            self.timing["plant_wait"],
            float(self.timing["spin_budget_us"]) * 1e-6,
            ports["wake_plant"].listener_builder().create(),
        )
        # The state publisher last: a launcher takes it as the sign that the plant is up.
        self.state_pub = ports["state"].publisher_builder().create()
        self.services_text = wire.service_name(vehicle, "*")

        self.mode = IDLE
        self.state = wire.State()
        self.seq = 0
        self.held = None
        self.answer = ANSWER_NONE
        # The publisher the last reset request introduced: the only one whose commands count.
        self.commander = None
        self.foreign_commands = 0
        self.foreign_since_publish = False
        # Who may reset: requests carrying the launch's key, or without one the bound client.
        self.key = key
        self.bound_client = None
        self.refused_resets = 0
        self.stale_periods = 0
        self.latency = {k: Percentiles() for k in ("loop", "p2c", "compute", "c2p")}
        self.jitter = Percentiles()
        self.deadline_misses = 0
        self.missed_ticks = 0
        self.failsafe_entries = 0
        # Lockstep pacing: stay within RECORDER_WINDOW states of a running recorder.
        self.recorder_confirmed = None
        self.next_progress_look = 0

    # -- publishing ------------------------------------------------------------------------

    def publish(self) -> None:
        if self.clock == "lockstep":
            self.pace_recorder(self.seq + 1)
        s = self.state
        self.sim.observe(s)
        self.seq += 1
        s.seq = self.seq
        s.stale_periods = self.stale_periods
        s.applied_command_seq = self.held.seq if (self.held is not None and self.mode == FLYING) else wire.NO_COMMAND
        s.flags |= {IDLE: wire.StateFlags.IDLE, FAILSAFE: wire.StateFlags.FAILSAFE, FLYING: 0}[self.mode]
        if self.foreign_since_publish:
            s.flags |= wire.StateFlags.FOREIGN_COMMAND
            self.foreign_since_publish = False
        self.answer = ANSWER_NONE
        s.published_ns = now_ns()
        self.state_pub.send_copy(s)
        if self.notify_controller:
            self.wake_controller.notify()

    def stats(self, end_of_run: bool) -> wire.LoopStats:
        return wire.LoopStats(
            iteration=self.sim.iteration,
            realtime=int(self.clock == "realtime"),
            loop_latency=self.latency["loop"].summary(),
            plant_to_controller=self.latency["p2c"].summary(),
            controller_compute=self.latency["compute"].summary(),
            controller_to_plant=self.latency["c2p"].summary(),
            period_jitter=self.jitter.summary(),
            deadline_misses=self.deadline_misses,
            missed_ticks=self.missed_ticks,
            failsafe_entries=self.failsafe_entries,
            rejected_commands=self.sim.rejected_count,
            foreign_commands=self.foreign_commands,
            saturation_count=self.sim.saturation_count,
            end_of_run=int(end_of_run),
            refused_resets=self.refused_resets,
        )

    def pace_recorder(self, seq: int) -> None:
        """Lockstep only: wait (0.2 ms sleeps) while a recorder lags RECORDER_WINDOW states
        behind, for at most 5 s without progress; a recorder that never reported is not waited
        for."""
        window = wire.Qos.RECORDER_WINDOW
        if seq < self.next_progress_look:
            return
        self._take_progress()
        stalled_since, seen = time.monotonic(), self.recorder_confirmed
        while self.recorder_confirmed is not None and seq - self.recorder_confirmed >= window:
            if stop_requested() or time.monotonic() - stalled_since > 5.0:
                log(f"[plant] the recorder made no progress for 5 s at state {self.recorder_confirmed}: no longer waiting for it")
                self.next_progress_look = 1 << 63
                return
            time.sleep(0.0002)
            self._take_progress()
            if self.recorder_confirmed != seen:
                stalled_since, seen = time.monotonic(), self.recorder_confirmed
        base = self.recorder_confirmed if self.recorder_confirmed is not None else seq
        self.next_progress_look = max(base + window // 2, seq + 1)

    def _take_progress(self) -> None:
        while (sample := self.progress_sub.receive()) is not None:
            self.recorder_confirmed = copy_of(sample, wire.RecorderProgress).state_seq

    # -- commands --------------------------------------------------------------------------

    def drain_commands(self) -> int:
        """Takes every pending command, keeps the newest valid one; returns what answered the
        state last published. Only the commander's commands count: others are ignored,
        counted and flagged, never timed."""
        while (sample := self.command_sub.receive()) is not None:
            received = now_ns()
            sender = sample.header.publisher_id.value
            c = copy_of(sample, wire.Command)
            if self.mode == IDLE:
                continue
            if sender != self.commander:
                self.foreign_commands += 1
                self.foreign_since_publish = True
                continue
            answers_last = c.state_seq == self.seq
            if not (answers_last or self.held is None or c.state_seq > self.held.state_seq):
                continue
            stamps_fit = self.stamps_fit(c, received)
            if not stamps_fit:
                self.sim.refuse()
            if not (stamps_fit and self.sim.admit(list(c.inputs))):
                if answers_last and self.answer == ANSWER_NONE:
                    self.answer = ANSWER_REJECTED
                continue
            self.latency["loop"].record(received - c.state_published_ns)
            self.latency["p2c"].record(c.received_ns - c.state_published_ns)
            self.latency["compute"].record(c.published_ns - c.received_ns)
            self.latency["c2p"].record(received - c.published_ns)
            self.held = c
            if answers_last:
                self.answer = ANSWER_VALID
        return self.answer

    def stamps_fit(self, c, arrived_ns: int) -> bool:
        """The stamps tell a possible story: an answer to a state already published (the last
        one with its very stamp), received and sent in order, before it arrived here."""
        return (
            c.state_seq <= self.seq
            and (c.state_seq != self.seq or c.state_published_ns == self.state.published_ns)
            and c.state_published_ns <= c.received_ns <= c.published_ns <= arrived_ns
        )

    def wait_for_answer(self, deadline_ns: int) -> str:
        """Until the answer to the last state or a reset request arrives, or the deadline."""

        def poll():
            if self.drain_commands() != ANSWER_NONE:
                return "answer"
            if self.reset_server.has_requests:
                return "reset"
            return None

        return self.waiter.wait(deadline_ns, poll)

    def integrate(self) -> None:
        if self.answer == ANSWER_VALID:
            if self.mode == FAILSAFE:
                log(f"[plant] commands back at iteration {self.sim.iteration} sample {self.sim.sample}: failsafe released")
                self.mode = FLYING
            self.stale_periods = 0
        elif self.stale_periods >= self.stale_limit and self.mode == FLYING:
            self.mode = FAILSAFE
            self.failsafe_entries += 1
            last = self.held.sample if self.held is not None else -1
            log(
                f"[plant] FAILSAFE engaged at iteration {self.sim.iteration} sample {self.sim.sample}: "
                f"no command for {self.stale_periods} periods (last valid command answered sample {last}); "
                "holding level attitude and hover thrust"
            )
        if self.mode == FAILSAFE or self.held is None:
            inputs = model.failsafe_inputs(self.sim.params, self.pid, self.sim.body)
        else:
            inputs = list(self.held.inputs)
        self.sim.step(inputs)

    def serve_resets(self) -> bool:
        """Answers pending reset requests; True when one acted (the new state is published)."""
        acted = False
        while (active := self.reset_server.receive()) is not None:
            request = copy_of_request(active)
            client = active.origin.value
            refusal = self.admit_reset(request, client)
            if refusal is not None:
                self.refused_resets += 1
                if power_of_ten(self.refused_resets):
                    named = (request.commander[0] << 64) | request.commander[1]
                    log(
                        f"[plant] REFUSED reset request {self.refused_resets} from client {client:x} "
                        f"(naming publisher {named:x} as commander): {refusal}; the commander stays"
                    )
                active.send_copy(wire.ResetResponse())
                active.delete()
                continue
            self.commander = (request.commander[0] << 64) | request.commander[1]
            self.stats_pub.send_copy(self.stats(request.end_of_run != 0))
            if request.end_of_run != 0:
                self.mode = IDLE
                self.bound_client = None  # the next run may be another client's
                log(f"[plant] end of run after iteration {self.sim.iteration}; idle")
            else:
                # The noise the commander asks for: the run's own, or a learner's evaluation's.
                self.sim.reset(request.next_iteration, request.noise_seed, request.noise_iteration)
                if self.mode == IDLE:
                    log(f"[plant] flying from iteration {request.next_iteration}")
                self.mode = FLYING
            self.held = None
            self.answer = ANSWER_NONE
            self.stale_periods = 0
            state_publisher = self.state_pub.id.value
            response = wire.ResetResponse(iteration=self.sim.iteration, accepted=1, first_state_seq=self.seq + 1)
            response.state_publisher[0] = state_publisher >> 64
            response.state_publisher[1] = state_publisher & model.MASK64
            active.send_copy(response)
            active.delete()
            acted = True
        if acted:
            self.publish()
        return acted

    def admit_reset(self, request: wire.ResetRequest, client: int):
        """None when the request may be carried out, else why not (see the module's doc)."""
        if self.key is not None:
            carried = request.key[0].to_bytes(8, "big") + request.key[1].to_bytes(8, "big")
            wanted = self.key[0].to_bytes(8, "big") + self.key[1].to_bytes(8, "big")
            # Every byte compared whatever the first difference: the time says nothing of a guess.
            return None if hmac.compare_digest(carried, wanted) else "it does not carry the launch's commander key"
        # Without a key: the first client of the run is bound. The bindings cannot list the
        # clients, only count them: the bound one is gone when the requester is the only one.
        if (
            self.bound_client is not None
            and self.bound_client != client
            and self.reset_service.dynamic_config.number_of_clients > 1
        ):
            return f"the plant is bound to client {self.bound_client:x}, the first to reset it this run"
        self.bound_client = client
        return None

    # -- the loop --------------------------------------------------------------------------

    def run(self) -> None:
        log(
            f"[plant] up (Python): {self.clock} clock, waiting with {self.timing['plant_wait']}, "
            f"services {self.services_text}; "
            + ("resets only with the launch's commander key" if self.key is not None
               else "no commander key: the first client to reset it is the only one until the run ends")
        )
        lead_ns = int(self.timing["tick_spin_us"]) * 1000
        lockstep_timeout_ns = int(float(self.timing["lockstep_timeout_s"]) * 1e9)
        next_tick = now_ns() + self.dt_ns
        self.publish()
        while not stop_requested():
            if self.mode == FLYING and self.clock == "lockstep":
                # No deadline, only a watchdog: a descheduled controller must not change physics.
                got = self.wait_for_answer(now_ns() + lockstep_timeout_ns)
                if got == "answer":
                    if self.answer == ANSWER_REJECTED:
                        self.stale_periods += 1
                    self.integrate()
                    self.publish()
                elif got == "reset":
                    self.serve_resets()
                elif stop_requested():
                    break
                else:
                    self.stale_periods = self.stale_limit
                    self.integrate()
                    self.publish()
                    next_tick = now_ns() + self.dt_ns
                continue
            # Realtime, idle or failsafe: one tick per period on absolute deadlines.
            if self.mode != IDLE and self.answer == ANSWER_NONE:
                self.wait_for_answer(next_tick)
            sleep_until_ns(next_tick - lead_ns)
            while now_ns() < next_tick and not stop_requested():
                pass  # the pre-tick spin: timer wake-ups are late by 100+ us on a VM
            if stop_requested():
                break
            woke = now_ns()
            if self.clock == "realtime" and self.mode != IDLE:
                self.jitter.record(abs(woke - next_tick))
            next_tick += self.dt_ns
            if woke > next_tick:
                # Overslept a period or more: count the ticks slept through, re-anchor on now.
                if self.clock == "realtime" and self.mode != IDLE:
                    self.missed_ticks += (woke - next_tick) // self.dt_ns + 1
                next_tick = woke + self.dt_ns
            self.drain_commands()
            if self.serve_resets():
                continue
            if self.mode != IDLE:
                if self.answer != ANSWER_VALID:
                    self.stale_periods += 1
                    if self.answer == ANSWER_NONE and self.clock == "realtime":
                        self.deadline_misses += 1
                self.integrate()
            self.publish()
        self.stats_pub.send_copy(self.stats(False))
        log(f"[plant] stopping on {STOP['signal']}")


KEY_ENV = "RLILC_COMMANDER_KEY"


def commander_key_from_env():
    """The launch's commander key as (high, low), or None when the variable is not set. A value
    that is not 32 hexadecimal digits of a non-zero key is an error, named without the value."""
    text = os.environ.get(KEY_ENV)
    if text is None:
        return None
    if len(text) != 32:
        raise ValueError(f"{KEY_ENV} must be 32 hexadecimal digits, a 128-bit key that is not zero; it holds {len(text)} characters")
    if not all(c in "0123456789abcdefABCDEF" for c in text):
        raise ValueError(f"{KEY_ENV} must be 32 hexadecimal digits; it holds a character that is not a hexadecimal digit")
    key = (int(text[:16], 16), int(text[16:], 16))
    if key == (0, 0):
        raise ValueError(f"{KEY_ENV} must not be zero, which is no key")
    return key


def power_of_ten(n: int) -> bool:
    """1, 10, 100, ...: the refusal counts worth a log line."""
    while n >= 10 and n % 10 == 0:
        n //= 10
    return n == 1


def copy_of_request(active) -> wire.ResetRequest:
    value = wire.ResetRequest()
    ctypes.memmove(ctypes.addressof(value), active.payload_ptr, ctypes.sizeof(wire.ResetRequest))
    return value


def load_scenario(args) -> dict:
    with open(args.scenario, "rb") as f:
        scenario = tomllib.load(f)
    if args.clock is not None:
        scenario["timing"]["clock"] = args.clock
    if args.seed is not None:
        scenario["seed"] = args.seed
    if args.wait is not None:
        scenario["timing"]["plant_wait"] = args.wait
    for section, keys in {
        "timing": ("clock", "dt_s", "stale_command_periods", "lockstep_timeout_s", "plant_wait", "controller_wait", "spin_budget_us", "tick_spin_us"),
        "vehicle": ("mass_kg", "jxx_kg_m2", "jyy_kg_m2", "jzz_kg_m2", "arm_length_m", "thrust_coeff", "moment_coeff", "max_rotor_speed_rad_s", "gravity_m_s2"),
        "noise": ("position_m", "velocity_m_s", "accel_m_s2", "repeating_accel_m_s2"),
        "trajectory": ("kind", "altitude_m"),
        "pid": ("attitude_kp", "attitude_kd", "yaw_kp", "yaw_kd"),
    }.items():
        for key in keys:
            if key not in scenario.get(section, {}):
                raise ValueError(
                    f"the scenario has no `{section}.{key}`: the Python plant reads a complete scenario "
                    "(`rlilc config show` prints one; the launcher hands its children one)"
                )
    if "seed" not in scenario:
        raise ValueError("the scenario has no `seed`")
    # The Rust simulator's true-vehicle physics (rotor lag, delays, drag, wind: [plant], [air],
    # and the lag and delay keys of [vehicle]) are not modelled here: refuse them rather than fly
    # the model and call it the true vehicle.
    extras = [f"[{section}]" for section in ("plant", "air") if scenario.get(section)]
    extras += [
        f"vehicle.{key}" for key in ("motor_time_constant_s", "command_delay_s") if scenario.get("vehicle", {}).get(key)
    ]
    if extras:
        raise ValueError(
            f"the Python plant flies the paper's model only, not {', '.join(extras)}: "
            "use the Rust plant (the default) for a true vehicle that differs from its model"
        )
    if scenario["timing"]["clock"] not in ("lockstep", "realtime"):
        raise ValueError(f"timing.clock must be lockstep or realtime, got {scenario['timing']['clock']!r}")
    if scenario["timing"]["plant_wait"] not in ("spin", "event", "hybrid"):
        raise ValueError(f"timing.plant_wait must be spin, event or hybrid, got {scenario['timing']['plant_wait']!r}")
    return scenario


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="rlilc-plant-py",
        description="rlilc's plant in Python: the SPEC quadrotor over the plant contract "
        "(docs/PLANT_CONTRACT.md). Started by `rlilc launch --plant-exe` with the arguments every plant gets.",
    )
    parser.add_argument("--scenario", required=True, help="the scenario TOML (complete: every key, as the launcher writes it)")
    parser.add_argument("--domain", default=wire.DEFAULT_DOMAIN, help="iceoryx2 domain (file prefix)")
    parser.add_argument("--vehicle", default=wire.DEFAULT_VEHICLE, help="vehicle id: the namespace of the service names")
    parser.add_argument("--clock", choices=["lockstep", "realtime"], help="override timing.clock")
    parser.add_argument("--seed", type=int, help="override seed")
    parser.add_argument("--wait", choices=["spin", "event", "hybrid"], help="override timing.plant_wait")
    args = parser.parse_args(argv)

    try:
        scenario = load_scenario(args)
        key = commander_key_from_env()
    except (OSError, ValueError, KeyError, tomllib.TOMLDecodeError) as e:
        log(f"[plant] error: {e}")
        return EXIT_USAGE
    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    tighten_timer_slack()
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    try:
        Plant(scenario, args.vehicle, args.domain, key).run()
    except Exception as e:  # a failure at run time: name it and where, exit 1
        where = traceback.extract_tb(e.__traceback__)[-1]
        log(f"[plant] error: {e!r} (rlilc_plant.py line {where.lineno}, in {where.name})")
        return EXIT_FAILURE
    return 0


if __name__ == "__main__":
    sys.exit(main())
