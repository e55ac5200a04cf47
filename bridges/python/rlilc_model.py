"""The quadrotor of SPEC section 2, written again in Python with numpy: a second, independent plant.

This is the model half of the Python plant (the process half is rlilc_plant.py), transport-free
like the Rust crate it mirrors (plant/src/model.rs, sim.rs, failsafe.rs and
contract/src/random.rs). It is written from the specification, not translated by a tool, but
every floating-point operation is done in the order the Rust code does it, so for the same
scenario and seed the two plants produce the same states bit for bit: IEEE 754 makes +, -, *
and / exact functions of their operands, numpy's element-wise operations on float64 are those
same operations, and math.sin/math.cos call the C library that Rust's f64::sin/cos call too.
"""

import math

import numpy as np

MASK64 = (1 << 64) - 1
GOLDEN = 0x9E3779B97F4A7C15
EVERY_ITERATION = MASK64
"""Iteration index of the draws that repeat in every iteration."""

# Noise streams (contract/src/random.rs `stream`): one per quantity and axis.
POSITION, VELOCITY, ACCEL, REPEATING_ACCEL = 0, 3, 6, 9

FLAG_GROUND_TRUTH = 4
FLAG_SATURATED = 8
FLAG_COMMAND_REJECTED = 16


def mix64(z: int) -> int:
    """SplitMix64's finaliser: one 64-bit mixing round."""
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK64
    return z ^ (z >> 31)


def unit_f64(bits: int) -> float:
    """64 random bits to [0, 1) with 53 bits of precision."""
    return float(bits >> 11) * (1.0 / float(1 << 53))


def stream_key(seed: int, stream: int, iteration: int) -> int:
    """The key of one (seed, stream, iteration); every draw of it derives from this."""
    rotated = ((iteration << 32) | (iteration >> 32)) & MASK64
    return mix64(mix64(mix64(seed ^ GOLDEN) ^ stream) ^ rotated)


def uniform_from_key(key: int, sample: int, bound: float) -> float:
    """Uniform in [-bound, bound) for one sample of a stream: a pure function of its arguments."""
    if bound == 0.0:
        return 0.0
    return (2.0 * unit_f64(mix64(key ^ sample)) - 1.0) * bound


def stream_keys(seed: int, iteration: int) -> list:
    """The twelve stream keys of an iteration (the repeating disturbance uses one key always)."""
    return [
        stream_key(seed, k, EVERY_ITERATION if k >= REPEATING_ACCEL else iteration) for k in range(12)
    ]


class Params:
    """The vehicle as the equations use it (scenario section [vehicle])."""

    def __init__(self, vehicle: dict):
        self.mass_kg = float(vehicle["mass_kg"])
        self.inertia_kg_m2 = (
            float(vehicle["jxx_kg_m2"]),
            float(vehicle["jyy_kg_m2"]),
            float(vehicle["jzz_kg_m2"]),
        )
        self.arm_m = float(vehicle["arm_length_m"])
        thrust_coeff = float(vehicle["thrust_coeff"])
        self.yaw_coeff_m = float(vehicle["moment_coeff"]) / thrust_coeff
        speed = float(vehicle["max_rotor_speed_rad_s"])
        self.max_rotor_force_n = thrust_coeff * speed * speed
        self.gravity_m_s2 = float(vehicle["gravity_m_s2"])


IMPLAUSIBLE_FACTOR = 10.0
"""Inputs beyond this many times the rotors' reach are refused, not clipped: no control law asks
for that; a bug or a foreign sender does (plant/src/model.rs `plausible`)."""


def plausible_inputs(p: "Params", u) -> bool:
    """Every input finite and |U1| <= 4 F, |U2|, |U3| <= F, |U4| <= 2 kappa F, F ten times the
    largest rotor force."""
    f = IMPLAUSIBLE_FACTOR * p.max_rotor_force_n
    reach = (4.0 * f, f, f, 2.0 * p.yaw_coeff_m * f)
    return all(math.isfinite(x) and abs(x) <= r for x, r in zip(u, reach))


def mix(u, kappa: float) -> list:
    """Rotor forces F1..F4 ("+" layout: front, right, back, left) from U1..U4, before clipping."""
    base, yaw = u[0] / 4.0, u[3] / (4.0 * kappa)
    return [
        base + u[2] / 2.0 - yaw,
        base - u[1] / 2.0 + yaw,
        base - u[2] / 2.0 - yaw,
        base + u[1] / 2.0 + yaw,
    ]


def unmix(f, kappa: float) -> list:
    """U1..U4 produced by rotor forces."""
    return [f[0] + f[1] + f[2] + f[3], f[3] - f[1], f[0] - f[2], kappa * (f[1] + f[3] - f[0] - f[2])]


def clip_rotors(f: list, max_n: float) -> int:
    """Clips each force to [0, max_n] in place; returns how many were clipped."""
    clipped = 0
    for i, x in enumerate(f):
        if x < 0.0:
            f[i] = 0.0
            clipped += 1
        elif x > max_n:
            f[i] = max_n
            clipped += 1
    return clipped


def derivative(p: Params, body: np.ndarray, u, w) -> np.ndarray:
    """d/dt of the body state (rows: position, velocity, attitude, Euler rates) under clipped
    inputs `u` and the acceleration disturbance `w` [m/s^2]; NED, ZYX Euler (SPEC section 2)."""
    phi, theta, psi = body[2].tolist()
    dphi, dtheta, dpsi = body[3].tolist()
    sphi, cphi = math.sin(phi), math.cos(phi)
    stheta, ctheta = math.sin(theta), math.cos(theta)
    spsi, cpsi = math.sin(psi), math.cos(psi)
    thrust_per_mass = u[0] / p.mass_kg
    jxx, jyy, jzz = p.inertia_kg_m2
    accel = [
        -(cphi * stheta * cpsi + sphi * spsi) * thrust_per_mass + w[0],
        -(cphi * stheta * spsi - sphi * cpsi) * thrust_per_mass + w[1],
        p.gravity_m_s2 - cphi * ctheta * thrust_per_mass + w[2],
    ]
    angular = [
        dtheta * dpsi * (jyy - jzz) / jxx + p.arm_m * u[1] / jxx,
        dphi * dpsi * (jzz - jxx) / jyy + p.arm_m * u[2] / jyy,
        dphi * dtheta * (jxx - jyy) / jzz + u[3] / jzz,
    ]
    return np.array([body[1], accel, body[3], angular], dtype=np.float64)


def euler_step(p: Params, body: np.ndarray, u, w, dt_s: float) -> np.ndarray:
    """The paper's forward Euler: s[n+1] = s[n] + dt f(s[n], u[n])."""
    return body + dt_s * derivative(p, body, u, w)


def start_position(trajectory: dict) -> list:
    """p_d(0) of the scenario's trajectory: the landing starts at 120 m, the others at their
    altitude, all above the origin (contract/src/trajectory.rs at t = 0)."""
    if trajectory["kind"] == "landing":
        return [0.0, 0.0, -120.0]
    return [0.0, 0.0, -float(trajectory["altitude_m"])]


def failsafe_inputs(p: Params, pid: dict, body: np.ndarray) -> list:
    """What the plant flies when commands go stale: level attitude (the scenario's attitude
    gains) and the thrust that cancels gravity."""
    phi, theta, psi = body[2].tolist()
    dphi, dtheta, dpsi = body[3].tolist()
    tilt = max(math.cos(phi) * math.cos(theta), 0.5)
    jxx, jyy, jzz = p.inertia_kg_m2
    kp, kd = float(pid["attitude_kp"]), float(pid["attitude_kd"])
    ykp, ykd = float(pid["yaw_kp"]), float(pid["yaw_kd"])
    return [
        p.mass_kg * p.gravity_m_s2 / tilt,
        jxx / p.arm_m * (-kp * phi - kd * dphi),
        jyy / p.arm_m * (-kp * theta - kd * dtheta),
        jzz * (-ykp * psi - ykd * dpsi),
    ]


class Simulator:
    """The vehicle with seeded noise and iteration bookkeeping (plant/src/sim.rs)."""

    def __init__(self, scenario: dict):
        self.params = Params(scenario["vehicle"])
        noise = scenario["noise"]
        self.noise_position_m = float(noise["position_m"])
        self.noise_velocity_m_s = float(noise["velocity_m_s"])
        self.noise_accel_m_s2 = float(noise["accel_m_s2"])
        self.noise_repeating_m_s2 = float(noise["repeating_accel_m_s2"])
        self.seed = int(scenario["seed"])
        self.dt_s = float(scenario["timing"]["dt_s"])
        self.initial = np.zeros((4, 3), dtype=np.float64)
        self.initial[0] = start_position(scenario["trajectory"])
        self.body = self.initial.copy()
        self.iteration = 0
        self.sample = 0
        hover = [self.params.mass_kg * self.params.gravity_m_s2, 0.0, 0.0, 0.0]
        self.last_valid_inputs = hover
        self.last_rotor_force_n = mix(hover, self.params.yaw_coeff_m)
        self.last_flags = 0
        self.rejection_pending = False
        self.saturation_count = 0
        self.rejected_count = 0
        self.keys = stream_keys(self.seed, 0)

    def reset(self, iteration: int) -> None:
        """Back to the initial state, sample 0 of `iteration`."""
        self.body = self.initial.copy()
        # Nothing was applied to reach a reset state: it reports hover, as the first state does.
        hover = [self.params.mass_kg * self.params.gravity_m_s2, 0.0, 0.0, 0.0]
        self.last_valid_inputs = hover
        self.last_rotor_force_n = mix(hover, self.params.yaw_coeff_m)
        self.iteration = iteration
        self.keys = stream_keys(self.seed, iteration)
        self.sample = 0
        self.last_flags = 0
        self.rejection_pending = False

    def admit(self, inputs) -> bool:
        """False (refused: counted, flagged in the next state) for a NaN or infinite input, or
        one beyond IMPLAUSIBLE_FACTOR times what the rotors can produce."""
        plausible = plausible_inputs(self.params, inputs)
        if not plausible:
            self.refuse()
        return plausible

    def refuse(self) -> None:
        """Counts a refused command and flags it in the next state."""
        self.rejected_count += 1
        self.rejection_pending = True

    def observe(self, state) -> None:
        """Writes what the sensors see into a ctypes State (the transport fields are the
        caller's)."""
        n = self.sample
        position, velocity = self.body[0].tolist(), self.body[1].tolist()
        for i in range(3):
            pos_noise = uniform_from_key(self.keys[POSITION + i], n, self.noise_position_m)
            vel_noise = uniform_from_key(self.keys[VELOCITY + i], n, self.noise_velocity_m_s)
            state.measured_position_m[i] = position[i] + pos_noise
            state.measured_velocity_m_s[i] = velocity[i] + vel_noise
            state.true_position_m[i] = position[i]
            state.true_velocity_m_s[i] = velocity[i]
        state.iteration = self.iteration
        state.sample = n
        state.time_s = n * self.dt_s
        for i, (a, r) in enumerate(zip(self.body[2].tolist(), self.body[3].tolist())):
            state.attitude_rad[i] = a
            state.attitude_rate_rad_s[i] = r
        for i, f in enumerate(self.last_rotor_force_n):
            state.rotor_force_n[i] = f
        state.saturation_count = self.saturation_count
        state.flags = FLAG_GROUND_TRUTH | self.last_flags

    def step(self, inputs) -> None:
        """One period under U1..U4: clip the rotors, add this sample's disturbance, integrate."""
        if self.admit(inputs):
            self.last_valid_inputs = list(inputs)
        kappa = self.params.yaw_coeff_m
        forces = mix(self.last_valid_inputs, kappa)
        clipped = clip_rotors(forces, self.params.max_rotor_force_n)
        self.saturation_count += clipped
        applied = unmix(forces, kappa)
        n = self.sample
        w = [
            uniform_from_key(self.keys[ACCEL + i], n, self.noise_accel_m_s2)
            + uniform_from_key(self.keys[REPEATING_ACCEL + i], n, self.noise_repeating_m_s2)
            for i in range(3)
        ]
        self.body = euler_step(self.params, self.body, applied, w, self.dt_s)
        self.sample += 1
        self.last_rotor_force_n = forces
        self.last_flags = (FLAG_SATURATED if clipped else 0) | (
            FLAG_COMMAND_REJECTED if self.rejection_pending else 0
        )
        self.rejection_pending = False
