"""MPPI (Williams et al. 2017): a sampling model-predictive steering over the nominal model.

Each control step draws ``samples`` sequences of steering-rate commands over ``horizon``
control periods around the mean sequence of the step before (shifted by one period), in
antithetic pairs (each draw and its negative: a mirrored path sees the mirrored samples, so
the tracker is mirror-symmetric). Each rolls out on the nominal kinematic model from the
state the tracker reads: the servo's rate lag tau omega' = g u1 - omega (exact over a held
period), the wheels' angle within the steering limit's share, the CG moving at its present
speed along chi = psi + beta, beta = atan(Cl tan delta). A rollout costs, per period,
``q_lateral`` times the CG's squared distance from the path (across the path's direction
where the reference moves, to its point where it rests), ``q_heading`` times the squared
angle of its velocity to the path's, and ``r_rate`` times the command squared. The new mean
is the average of the sequences weighted by exp(-(cost - min cost) / ``temperature``); its
first command is sent.

The samples are a pure function of (``seed``, pair, step, period), a stream apart from the
sensors' noise, so a run is reproducible and a robot's samples do not depend on the other
robots of a batch. Every call of a step starts from the same base sequence (the loop asks
again for a predicted or corrected state), so the calls never compound. The speed keeps the
reference's schedule as the other path trackers' (:mod:`.geometric`). A step costs
``samples x horizon`` model periods (64 x 40 by default, about 0.2 µs each).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ackermann.core import dynamics as dyn
from ackermann.core.measurement import gaussian
from ackermann.core.params import ParameterError, check_range

from .actuation import servo_command, servo_model, wheel_angle
from .gains import G_DT, G_MODEL, G_STEER_USE, G_TRACKER_PARAMS, TRACKER_MEMORY
from .geometric import T_OWN, T_WINDOW, SpeedKeeping, keep_speed
from .path import nearest, wrap

NAME = "mppi"
# the block's slots: horizon [periods], samples, temperature, noise [rad/s], the weights, seed
MP_HORIZON, MP_SAMPLES, MP_TEMPERATURE, MP_NOISE, MP_Q_LAT, MP_Q_HEAD, MP_R, MP_SEED = range(
    T_OWN, T_OWN + 8
)
# the memory row: the nearest path point (slot 0), the step the base was set for (+1; 0:
# never), the step's base sequence (the last step's result, a period on), this step's result
M_STEP, M_BASE = 1, 2
MAX_HORIZON = (TRACKER_MEMORY - M_BASE) // 2
STREAM = np.uint64(0x6D70706973616D70)  # keeps the samples apart from the sensors' noise
CLIMB = 20  # [samples] a rollout's nearest path point moves at most this far a period


@dataclass(frozen=True)
class Settings(SpeedKeeping):
    """MPPI's keys (``controller.params.*``)."""

    horizon: int = 40  # [periods] the rollouts' length (0.4 s at the default 100 Hz)
    samples: int = 64  # rollouts per control step (even: antithetic pairs)
    temperature: float = 1.0  # [-] lambda: lower keeps only the best rollouts
    noise: float = 1.0  # [rad/s] the steering-rate samples' standard deviation
    q_lateral: float = 10000.0  # [1/m^2] the lateral distance's weight per period
    q_heading: float = 10.0  # [1/rad^2] the heading error's weight per period
    r_rate: float = 0.01  # [s^2/rad^2] the command's weight per period
    seed: int = 0  # the samples' stream

    def __post_init__(self) -> None:
        super().__post_init__()
        for key, low, high in (
            ("horizon", 1, MAX_HORIZON),
            ("samples", 2, 4096),
            ("seed", 0, None),
        ):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ParameterError(key, f"must be a whole number (got {value!r})")
            check_range(self, key, low, high)
        if self.samples % 2:
            raise ParameterError("samples", f"must be even: antithetic pairs (got {self.samples})")
        for key in ("temperature", "noise", "q_lateral"):
            check_range(self, key, 0.0, None, low_open=True)
        for key in ("q_heading", "r_rate"):
            check_range(self, key, 0.0, None)

    def pack(self, nominal: np.ndarray, dt: float, known: bool = False) -> np.ndarray:
        """The tracker's block of the gain vector."""
        block = np.zeros(T_OWN + 8)
        self.pack_speed(block, dt)
        block[MP_HORIZON], block[MP_SAMPLES] = self.horizon, self.samples
        block[MP_TEMPERATURE], block[MP_NOISE] = self.temperature, self.noise
        block[MP_Q_LAT], block[MP_Q_HEAD], block[MP_R] = self.q_lateral, self.q_heading, self.r_rate
        block[MP_SEED] = self.seed
        return block


@njit(cache=True, error_model="numpy")
def _path_cost(
    refs: np.ndarray, j: int, x: float, y: float, chi: float, block: np.ndarray
) -> float:
    """One period's path cost of a rollout at (x, y) moving along ``chi``, path point ``j``."""
    dx, dy = x - refs[j, 0], y - refs[j, 1]
    v = math.hypot(refs[j, 2], refs[j, 3])
    if v <= 1e-9:  # a resting reference: the distance to its point
        return block[MP_Q_LAT] * (dx * dx + dy * dy)
    c, s = refs[j, 2] / v, refs[j, 3] / v
    lateral = -dx * s + dy * c
    turn = wrap(chi - math.atan2(s, c))
    return block[MP_Q_LAT] * lateral * lateral + block[MP_Q_HEAD] * turn * turn


@njit(cache=True, error_model="numpy")
def command(
    state: np.ndarray,
    ref: np.ndarray,
    refs: np.ndarray,
    p: np.ndarray,
    gains: np.ndarray,
    memory: np.ndarray,
    k: int,
) -> tuple[float, float, float]:
    """(u1 [rad/s], u2 [V], the wheels' angle after one period of the sent command [rad]) of
    MPPI at control step ``k``."""
    block = gains[G_TRACKER_PARAMS:]
    horizon, samples = int(block[MP_HORIZON]), int(block[MP_SAMPLES])
    base = memory[M_BASE : M_BASE + horizon]
    mean = memory[M_BASE + MAX_HORIZON : M_BASE + MAX_HORIZON + horizon]
    if memory[M_STEP] != k + 1:  # a new step: its base is the last step's result, a period on
        shift = int(k + 1 - memory[M_STEP]) if memory[M_STEP] > 0.0 else 0
        for h in range(horizon):
            base[h] = mean[min(h + shift, horizon - 1)] if shift > 0 else 0.0
        memory[M_STEP] = k + 1
    # every call of a step starts from the same base (the loop may ask again for a corrected
    # or a predicted state): the calls do not compound, and the last one's result carries on
    for h in range(horizon):
        mean[h] = base[h]
    dt = gains[G_DT]
    l = p[dyn.P_WHEELBASE]
    cl = p[dyn.P_REAR_DIST] / l
    tau, g = servo_model(p, gains[G_MODEL] == 1.0)
    a = math.exp(-dt / tau)
    max_delta = gains[G_STEER_USE] * p[dyn.P_MAX_STEER]
    max_rate = p[dyn.P_MAX_STEER_CMD]
    delta0 = wheel_angle(state, p, gains)
    speed = max(state[dyn.VX], 0.0)
    start = nearest(refs, memory, int(block[T_WINDOW]), state[dyn.X], state[dyn.Y])
    seed = np.uint64(int(block[MP_SEED])) ^ STREAM
    last = refs.shape[0] - 1
    costs = np.empty(samples)
    noise = np.empty((samples, horizon))
    for s_ in range(samples):
        x, y, psi = state[dyn.X], state[dyn.Y], state[dyn.PSI]
        delta, omega = delta0, state[dyn.OMEGA]
        j = start
        cost = 0.0
        for h in range(horizon):
            e = block[MP_NOISE] * gaussian(seed, s_ // 2, k, h)
            if s_ % 2 == 1:  # the antithetic draw
                e = -e
            u = min(max(mean[h] + e, -max_rate), max_rate)
            noise[s_, h] = u - mean[h]
            target = g * u
            omega_next = target + (omega - target) * a
            # the angle over the period under the rate lag (exact), within the limit's share
            delta = min(
                max(delta + target * dt + (omega - target) * tau * (1.0 - a), -max_delta), max_delta
            )
            omega = omega_next
            tan_d = math.tan(delta)
            beta = math.atan(cl * tan_d)
            vx = speed * math.cos(beta)
            chi = psi + beta
            x += speed * math.cos(chi) * dt
            y += speed * math.sin(chi) * dt
            psi += vx * tan_d / l * dt
            climbed = 0  # the path point nearest the rollout: forward while not farther
            while (
                climbed < CLIMB
                and j < last
                and (refs[j + 1, 0] - x) ** 2 + (refs[j + 1, 1] - y) ** 2
                <= (refs[j, 0] - x) ** 2 + (refs[j, 1] - y) ** 2
            ):
                j += 1
                climbed += 1
            cost += _path_cost(refs, j, x, y, psi + beta, block) + block[MP_R] * u * u
        costs[s_] = cost
    best = costs.min()
    total = 0.0
    for s_ in range(samples):
        costs[s_] = math.exp(-(costs[s_] - best) / block[MP_TEMPERATURE])
    for s_ in range(0, samples, 2):  # summed by pairs: a mirrored path gives the negated sums
        total += costs[s_] + costs[s_ + 1]
    for h in range(horizon):
        step = 0.0
        for s_ in range(0, samples, 2):
            step += costs[s_] * noise[s_, h] + costs[s_ + 1] * noise[s_ + 1, h]
        mean[h] = min(max(mean[h] + step / total, -max_rate), max_rate)
    u1 = servo_command(mean[0], state[dyn.OMEGA], p, gains)
    aim = min(max(delta0 + g * mean[0] * dt, -max_delta), max_delta)
    return u1, keep_speed(state, ref, delta0, p, gains), aim


@njit(cache=True, error_model="numpy")
def drive(state: np.ndarray, ref: np.ndarray, p: np.ndarray, gains: np.ndarray) -> float:
    """u2 [V] of :func:`command`, which its optimisation does not change: the shared speed
    loop at the wheels' present angle."""
    return keep_speed(state, ref, wheel_angle(state, p, gains), p, gains)
