"""What the controller measures: the true state plus seeded, white measurement noise.

The tracking law, integral action, the disturbance observer and the residual network all read
the *measured* state; the plant integrates the true one. Each channel is the true value plus
zero-mean Gaussian noise, independent between channels and samples:

============  =====================  =========  ================================================
channel       states                 typical    where the magnitude comes from
============  =====================  =========  ================================================
position      x, y [m]               0.01       indoor localisation of a small robot (lidar scan
                                                matching or UWB fused with odometry): 1-3 cm
heading       psi [rad]              0.005      IMU-fused yaw, about 0.3 deg
speed         v_x [m/s]              0.01       wheel-encoder speed over one 10 ms period: a
                                                512-line quadrature encoder on the 0.032 m wheel
                                                resolves 0.0097 m/s a period (0.0028 m/s rms),
                                                plus wheel slip and vibration
steer         delta [rad]            0.003      the servo's potentiometer read by a 10-bit ADC
                                                over 180 deg (0.0031 rad a step) and its noise
steer rate    omega_delta [rad/s]    0.4        that angle differenced over one period:
                                                sqrt(2) 0.003 / 0.01 s
yaw rate      yaw_rate [rad/s]       0.002      a MEMS gyro (noise density about 0.014 deg/s
              (slip plant only)                 per sqrt(Hz)) over a 50 Hz bandwidth:
                                                0.1 deg/s
============  =====================  =========  ================================================

The slip plant's yaw rate is what the sideslip law reads as the gyro (the no-slip plant has no
yaw-rate state: its yaw rate is v_x tan(delta) / l); its lateral speed is not read by the law
or by the shipped feature sets, and is left exact.

Noise is a pure function of (seed, robot index, step, channel): a counter-based
generator (SplitMix64 finaliser, Box-Muller), so a run is reproducible whatever the thread
count or the order robots are stepped in, a robot of a compiled population sees exactly the
noise of its own single run, and the observer can re-measure the state of the step before
without storing it. The seed is the run's ``seed`` (the one that draws the start offset and the
surface), so points of a sweep that share a seed share their noise sequence (common random
numbers: differences between points are not noise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from . import dynamics as dyn
from .params import check_range

# packed row: five standard deviations, the seed's high and low 32 bits, the robot's index
# among the noise streams of that seed, 1.0 when any deviation is > 0, the gyro's deviation
# and 1.0 when the state has a yaw rate to measure (the slip plant)
(
    NZ_POS,
    NZ_PSI,
    NZ_V,
    NZ_DELTA,
    NZ_OMEGA,
    NZ_SEED_HI,
    NZ_SEED_LO,
    NZ_ROBOT,
    NZ_ON,
    NZ_YAW_RATE,
    NZ_GYRO,
) = range(11)
N_NOISE = 11
_MASK64 = 2**64 - 1
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_STREAM = np.uint64(0x6D65617375726521)  # keeps this stream apart from other uses of a seed


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of the measurement noise (the ``sensors`` config group; all zero:
    the controller measures the true state, the default)."""

    position_std: float = 0.0  # [m] on x and y
    heading_std: float = 0.0  # [rad] on psi
    speed_std: float = 0.0  # [m/s] on v_x
    steer_std: float = 0.0  # [rad] on the wheel angle delta
    steer_rate_std: float = 0.0  # [rad/s] on the servo rate omega_delta
    yaw_rate_std: float = 0.0  # [rad/s] on the slip plant's yaw rate (the gyro)

    def __post_init__(self) -> None:
        check_range(self, "position_std", 0.0, 1.0)
        check_range(self, "heading_std", 0.0, 0.5)
        check_range(self, "speed_std", 0.0, 1.0)
        check_range(self, "steer_std", 0.0, 0.2)
        check_range(self, "steer_rate_std", 0.0, 20.0)
        check_range(self, "yaw_rate_std", 0.0, 5.0)

    @property
    def active(self) -> bool:
        return any(
            v > 0
            for v in (
                self.position_std,
                self.heading_std,
                self.speed_std,
                self.steer_std,
                self.steer_rate_std,
                self.yaw_rate_std,
            )
        )

    def pack(self, seed: int, robot: int = 0, gyro: bool = False) -> np.ndarray:
        """The ``(N_NOISE,)`` row the compiled loop reads: the noise of robot ``robot`` of the
        run seeded ``seed`` (any integer >= 0; taken modulo 2^64); ``gyro``: the state has a
        yaw rate (the slip plant's) to measure."""
        if int(seed) < 0 or int(robot) < 0:
            raise ValueError(f"seed and robot must be >= 0 (got {seed}, {robot})")
        folded = int(seed) & _MASK64
        row = np.zeros(N_NOISE)
        row[:5] = (
            self.position_std,
            self.heading_std,
            self.speed_std,
            self.steer_std,
            self.steer_rate_std,
        )
        row[NZ_SEED_HI], row[NZ_SEED_LO] = float(folded >> 32), float(folded & 0xFFFFFFFF)
        row[NZ_ROBOT] = float(int(robot))
        row[NZ_ON] = 1.0 if self.active else 0.0
        row[NZ_YAW_RATE] = self.yaw_rate_std
        row[NZ_GYRO] = 1.0 if gyro else 0.0
        return row

    def rows(
        self, seed: int, robots: int | np.ndarray | list[int], gyro: bool = False
    ) -> np.ndarray:
        """``(B, N_NOISE)``: the rows of robots ``0 .. robots-1`` (an int) or of the given
        robot indices, of the run seeded ``seed`` (``gyro``: see :meth:`pack`)."""
        ids = range(robots) if isinstance(robots, int) else [int(r) for r in robots]
        return np.vstack([self.pack(seed, r, gyro) for r in ids]).reshape(-1, N_NOISE)


@njit(cache=True, error_model="numpy")
def _mix(z: np.uint64) -> np.uint64:
    """The SplitMix64 finaliser: a bijection of 64-bit words that scrambles every bit."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(cache=True, error_model="numpy")
def gaussian(seed: np.uint64, robot: int, step: int, channel: int) -> float:
    """A standard normal number, a pure function of its four arguments."""
    z = _mix(seed ^ _STREAM)
    z = _mix(z + _GOLDEN * np.uint64(robot + 1))
    z = _mix(z + _GOLDEN * np.uint64(step + 1))
    z = _mix(z + _GOLDEN * np.uint64(2 * channel + 1))
    w = _mix(z + _GOLDEN)
    u1 = (np.float64(z >> _S11) + 0.5) * (1.0 / 9007199254740992.0)  # (0, 1)
    u2 = np.float64(w >> _S11) * (1.0 / 9007199254740992.0)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@njit(cache=True, error_model="numpy")
def measure(state: np.ndarray, row: np.ndarray, step: int, out: np.ndarray) -> None:
    """The measured state at ``step`` into ``out``: a copy of ``state`` with the noise of
    ``row`` (its standard deviations, seed and robot index) added."""
    for i in range(state.shape[0]):
        out[i] = state[i]
    if row[NZ_ON] == 0.0:
        return
    seed = (np.uint64(np.int64(row[NZ_SEED_HI])) << np.uint64(32)) | np.uint64(
        np.int64(row[NZ_SEED_LO])
    )
    robot = np.int64(row[NZ_ROBOT])
    out[dyn.X] += row[NZ_POS] * gaussian(seed, robot, step, 0)
    out[dyn.Y] += row[NZ_POS] * gaussian(seed, robot, step, 1)
    out[dyn.PSI] += row[NZ_PSI] * gaussian(seed, robot, step, 2)
    out[dyn.VX] += row[NZ_V] * gaussian(seed, robot, step, 3)
    out[dyn.DELTA] += row[NZ_DELTA] * gaussian(seed, robot, step, 4)
    out[dyn.OMEGA] += row[NZ_OMEGA] * gaussian(seed, robot, step, 5)
    if row[NZ_GYRO] > 0.0 and row[NZ_YAW_RATE] > 0.0:
        out[dyn.YAW_RATE] += row[NZ_YAW_RATE] * gaussian(seed, robot, step, 6)


@njit(cache=True, error_model="numpy")
def measure_batch(states: np.ndarray, rows: np.ndarray, step: int, out: np.ndarray) -> None:
    """``out[b]``: the measured ``states[b]`` (``(B, n)``) at ``step``, robot b by ``rows[b]``."""
    for b in range(states.shape[0]):
        measure(states[b], rows[b], step, out[b])


@njit(cache=True, error_model="numpy")
def _measured_states(states: np.ndarray, rows: np.ndarray) -> np.ndarray:
    out = np.empty_like(states)
    for k in range(states.shape[0]):
        measure_batch(states[k], rows, k, out[k])
    return out


def measured_states(states: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``(K+1, B, n)`` what the controller measured of a recorded run's true ``states``,
    robot b with ``rows[b]`` (``rows`` ``(B, N_NOISE)``: :meth:`SensorNoise.rows`)."""
    states = np.ascontiguousarray(states, dtype=float)
    rows = np.ascontiguousarray(rows, dtype=float)
    if states.ndim != 3 or rows.shape != (states.shape[1], N_NOISE):
        raise ValueError(
            f"rows must be ({states.shape[1] if states.ndim == 3 else 'B'}, "
            f"{N_NOISE}) for states {states.shape}, got {rows.shape}"
        )
    return _measured_states(states, rows)
