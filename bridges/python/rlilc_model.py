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
import struct

import numpy as np

MASK32 = (1 << 32) - 1
MASK64 = (1 << 64) - 1
EVERY_ITERATION = MASK64
"""Iteration index of the draws that repeat in every iteration."""

# Noise streams (contract/src/random.rs `stream`): one per quantity and axis.
POSITION, VELOCITY, ACCEL, REPEATING_ACCEL = 0, 3, 6, 9

FLAG_GROUND_TRUTH = 4
FLAG_SATURATED = 8
FLAG_COMMAND_REJECTED = 16


# Noise (contract/src/random.rs): sample n of a stream is the 64-bit word at position 2 n of the
# ChaCha8 keystream whose key holds (seed, iteration) and whose 64-bit stream id is the stream,
# mapped to [-bound, bound) as rand's Uniform<f64> maps it.
_CHACHA_CONSTANTS = (0x61707865, 0x3320646E, 0x79622D32, 0x6B206574)
_BLOCK_WORDS = 16


def chacha8_blocks(key_words: np.ndarray, counters: np.ndarray, streams: np.ndarray) -> np.ndarray:
    """ChaCha8 keystream blocks (64-bit block counter, 64-bit stream id), one per column: key
    words (8, n), counters and stream ids (n,); returns the words, shape (16, n). numpy's uint32
    arithmetic wraps, as the cipher's does."""
    n = counters.shape[0]
    s = np.empty((16, n), dtype=np.uint32)
    s[0:4] = np.array(_CHACHA_CONSTANTS, dtype=np.uint32)[:, None]
    s[4:12] = key_words
    s[12] = (counters & MASK32).astype(np.uint32)
    s[13] = (counters >> np.uint64(32)).astype(np.uint32)
    s[14] = (streams & MASK32).astype(np.uint32)
    s[15] = (streams >> np.uint64(32)).astype(np.uint32)
    x = s.copy()

    def rotl(v, r):
        return (v << np.uint32(r)) | (v >> np.uint32(32 - r))

    def quarter(a, b, c, d):
        x[a] += x[b]
        x[d] = rotl(x[d] ^ x[a], 16)
        x[c] += x[d]
        x[b] = rotl(x[b] ^ x[c], 12)
        x[a] += x[b]
        x[d] = rotl(x[d] ^ x[a], 8)
        x[c] += x[d]
        x[b] = rotl(x[b] ^ x[c], 7)

    for _ in range(4):  # 8 rounds: 4 double rounds
        quarter(0, 4, 8, 12)
        quarter(1, 5, 9, 13)
        quarter(2, 6, 10, 14)
        quarter(3, 7, 11, 15)
        quarter(0, 5, 10, 15)
        quarter(1, 6, 11, 12)
        quarter(2, 7, 8, 13)
        quarter(3, 4, 9, 14)
    return x + s


def _f64(bits: int) -> float:
    return struct.unpack("<d", struct.pack("<Q", bits))[0]


def _bits(x: float) -> int:
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def _uniform_scale(bound: float):
    """rand's Uniform::new(-bound, bound): scale = high - low, lowered until the largest draw
    stays below high. None (every draw 0) for a zero or invalid bound."""
    if not (bound > 0.0 and math.isfinite(bound)):
        return None
    scale, max_rand = bound - (-bound), 1.0 - 2.220446049250313e-16
    while scale * max_rand + (-bound) > bound:
        scale = _f64(_bits(scale) - 1)
    return scale


class NoiseBank:
    """The twelve noise streams of one (seed, iteration), indexed like the stream constants (the
    repeating disturbance draws the same in every iteration). A draw is a pure function of
    (seed, stream, iteration, sample). The keystream is computed for every stream at once, 16
    blocks (128 samples) per call, so a draw costs a list lookup and the cipher's cost is spread
    evenly; `bounds`: position, velocity, fresh and repeating acceleration."""

    BLOCKS_PER_BATCH = 16

    def __init__(self, seed: int, bounds, iteration: int):
        position, velocity, accel, repeating = bounds
        self.lows, self.scales, keys = [], [], []
        for k in range(12):
            if k >= REPEATING_ACCEL:
                bound, it = repeating, EVERY_ITERATION
            elif k >= ACCEL:
                bound, it = accel, iteration
            elif k >= VELOCITY:
                bound, it = velocity, iteration
            else:
                bound, it = position, iteration
            self.lows.append(-bound)
            self.scales.append(_uniform_scale(bound))
            keys.append(struct.unpack("<8I", struct.pack("<QQ", seed, it) + bytes(16)))
        per = self.BLOCKS_PER_BATCH
        self.key_words = np.repeat(np.array(keys, dtype=np.uint32).T, per, axis=1)
        self.streams = np.repeat(np.arange(12, dtype=np.uint64), per)
        self.batch, self.words = -1, None

    def draw(self, stream: int, sample: int) -> float:
        scale = self.scales[stream]
        if scale is None:
            return 0.0
        per = self.BLOCKS_PER_BATCH
        batch, word = divmod(2 * sample, per * _BLOCK_WORDS)
        if batch != self.batch:
            counters = np.tile(np.arange(batch * per, (batch + 1) * per, dtype=np.uint64), 12)
            blocks = chacha8_blocks(self.key_words, counters, self.streams)
            # Per stream, its blocks' words in keystream order.
            self.words = blocks.T.reshape(12, per * _BLOCK_WORDS).tolist()
            self.batch = batch
        w = self.words[stream]
        bits = w[word] | (w[word + 1] << 32)
        value0_1 = _f64((bits >> 12) | 0x3FF0000000000000) - 1.0
        return value0_1 * scale + self.lows[stream]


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
    inputs `u` and the acceleration disturbance `w` [m/s^2]; NED, ZYX Euler (SPEC section 2).
    The operations are nalgebra's, in its order: the body z axis is the third column of
    Rotation3::from_euler_angles, and J rate' = torque - rate x (J rate) with J diagonal."""
    phi, theta, psi = body[2].tolist()
    r0, r1, r2 = body[3].tolist()
    sr, cr = math.sin(phi), math.cos(phi)
    sp, cp = math.sin(theta), math.cos(theta)
    sy, cy = math.sin(psi), math.cos(psi)
    body_z = (cy * sp * cr + sy * sr, sy * sp * cr - cy * sr, cp * cr)
    thrust_per_mass = u[0] / p.mass_kg
    g = p.gravity_m_s2
    accel = [
        0.0 * g - body_z[0] * thrust_per_mass + w[0],
        0.0 * g - body_z[1] * thrust_per_mass + w[1],
        1.0 * g - body_z[2] * thrust_per_mass + w[2],
    ]
    jxx, jyy, jzz = p.inertia_kg_m2
    j0, j1, j2 = jxx * r0, jyy * r1, jzz * r2
    gyro = (r1 * j2 - r2 * j1, r2 * j0 - r0 * j2, r0 * j1 - r1 * j0)
    torque = (p.arm_m * u[1], p.arm_m * u[2], u[3])
    angular = [
        (1.0 / jxx) * (torque[0] - gyro[0]),
        (1.0 / jyy) * (torque[1] - gyro[1]),
        (1.0 / jzz) * (torque[2] - gyro[2]),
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
    # The angular acceleration of a PD law on each angle, times the inertia: the torque.
    torque = (jxx * (-kp * phi - kd * dphi), jyy * (-kp * theta - kd * dtheta), jzz * (-ykp * psi - ykd * dpsi))
    return [p.mass_kg * p.gravity_m_s2 / tilt, torque[0] / p.arm_m, torque[1] / p.arm_m, torque[2]]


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
        self.noise_bounds = (
            self.noise_position_m,
            self.noise_velocity_m_s,
            self.noise_accel_m_s2,
            self.noise_repeating_m_s2,
        )
        self.noise = NoiseBank(self.seed, self.noise_bounds, 0)

    def reset(self, iteration: int, noise_seed: int, noise_iteration: int) -> None:
        """Back to the initial state, sample 0 of `iteration`, drawing the noise of (noise_seed,
        noise_iteration), as Simulator::reset_with_noise in plant/src/sim.rs."""
        self.body = self.initial.copy()
        # Nothing was applied to reach a reset state: it reports hover, as the first state does.
        hover = [self.params.mass_kg * self.params.gravity_m_s2, 0.0, 0.0, 0.0]
        self.last_valid_inputs = hover
        self.last_rotor_force_n = mix(hover, self.params.yaw_coeff_m)
        self.iteration = iteration
        self.noise = NoiseBank(noise_seed, self.noise_bounds, noise_iteration)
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
            pos_noise = self.noise.draw(POSITION + i, n)
            vel_noise = self.noise.draw(VELOCITY + i, n)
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
            self.noise.draw(ACCEL + i, n) + self.noise.draw(REPEATING_ACCEL + i, n)
            for i in range(3)
        ]
        self.body = euler_step(self.params, self.body, applied, w, self.dt_s)
        self.sample += 1
        self.last_rotor_force_n = forces
        self.last_flags = (FLAG_SATURATED if clipped else 0) | (
            FLAG_COMMAND_REJECTED if self.rejection_pending else 0
        )
        self.rejection_pending = False
