"""Stanley (Thrun et al. 2006): the front axle's heading and cross-track errors.

The front axle's centre F (a distance lf ahead of the CG) finds the path's point nearest to
it; with the path's heading theta_p there and F's signed cross-track error e (positive left
of the path), the wheels' angle is

    delta = (theta_p - psi) + atan(-k e / (k_soft + V)),

which the angle loop steers to (``controller.k_steer``). On a straight line with the wheels
at that angle, F's error obeys e' = -V sin(atan(k e / (k_soft + V))), i.e. e' = -k e V /
(k_soft + V) for a small error: an exponential approach at the rate ``gain`` where
k_soft << V. The speed keeps the reference's schedule (:mod:`.geometric`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ackermann.core import dynamics as dyn
from ackermann.core.params import check_range

from .actuation import steer_to, wheel_angle
from .gains import G_TRACKER_PARAMS
from .geometric import T_OWN, T_WINDOW, SpeedKeeping, keep_speed
from .path import heading, nearest, wrap

NAME = "stanley"
ST_GAIN, ST_SOFT = T_OWN, T_OWN + 1  # the block's slots: k [1/s], k_soft [m/s]


@dataclass(frozen=True)
class Settings(SpeedKeeping):
    """Stanley's keys (``controller.params.*``)."""

    k_speed: float = 5.6  # [1/s] (tuned: benchmarks/tune_trackers.sh)
    k_along: float = 4.7  # [1/s]
    gain: float = 3.4  # [1/s] k: the cross-track error's gain
    softening: float = 0.4  # [m/s] k_soft: keeps the law gentle at low speed

    def __post_init__(self) -> None:
        super().__post_init__()
        check_range(self, "gain", 0.0, None, low_open=True)
        check_range(self, "softening", 0.0, None, low_open=True)

    def pack(self, nominal: np.ndarray, dt: float, known: bool = False) -> np.ndarray:
        """The tracker's block of the gain vector."""
        block = np.zeros(T_OWN + 2)
        self.pack_speed(block, dt)
        block[ST_GAIN], block[ST_SOFT] = self.gain, self.softening
        return block


@njit(cache=True, error_model="numpy")
def command(
    state: np.ndarray,
    ref: np.ndarray,
    refs: np.ndarray,
    p: np.ndarray,
    gains: np.ndarray,
    memory: np.ndarray,
) -> tuple[float, float, float]:
    """(u1 [rad/s], u2 [V], the wheels' target angle [rad]) of the Stanley law."""
    block = gains[G_TRACKER_PARAMS:]
    psi = state[dyn.PSI]
    c, s = math.cos(psi), math.sin(psi)
    lf = p[dyn.P_FRONT_DIST]
    fx, fy = state[dyn.X] + lf * c, state[dyn.Y] + lf * s
    i = nearest(refs, memory, int(block[T_WINDOW]), fx, fy)
    theta = heading(refs, i, psi)
    e = -(fx - refs[i, 0]) * math.sin(theta) + (fy - refs[i, 1]) * math.cos(theta)
    target = wrap(theta - psi) + math.atan2(
        -block[ST_GAIN] * e, block[ST_SOFT] + abs(state[dyn.VX])
    )
    delta = wheel_angle(state, p, gains)
    u1 = steer_to(target, delta, state[dyn.OMEGA], p, gains)
    return u1, keep_speed(state, ref, delta, p, gains), target
