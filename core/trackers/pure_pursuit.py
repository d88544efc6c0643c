"""Pure pursuit (Coulter 1992): steer the rear axle on the arc through a look-ahead point.

The rear axle's centre R (a distance lr behind the CG) finds the path's point nearest to it,
then the first point G at least L_d = max(lookahead_min, lookahead_time V) ahead. The arc
tangent to the robot's heading through R and G has curvature 2 sin(alpha) / L, alpha the
angle of G seen from the heading, L = |G - R|; the wheels' angle that drives it is

    delta = atan(2 l sin(alpha) / L),

which the angle loop steers to (``controller.k_steer``). On a circle the rear axle settles on
the path (the arc through two points of a circle tangent at one of them is that circle), so
the CG runs sqrt(R^2 + lr^2) - R outside a circle of radius R: pure pursuit's steady offset at
the CG. Where the path ends nearer than L_d, the point aimed at lies on the path's last
direction, L_d from the rear axle. The speed keeps the reference's schedule
(:mod:`.geometric`).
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
from .path import ahead, heading, nearest, wrap

NAME = "pure_pursuit"
PP_TIME, PP_MIN = T_OWN, T_OWN + 1  # the block's slots: look-ahead time [s] and minimum [m]


@dataclass(frozen=True)
class Settings(SpeedKeeping):
    """Pure pursuit's keys (``controller.params.*``)."""

    k_speed: float = 9.9  # [1/s] (tuned: benchmarks/tune_trackers.sh)
    k_along: float = 2.4  # [1/s]
    lookahead_time: float = 0.41  # [s] look-ahead distance per unit speed
    lookahead_min: float = 0.2  # [m] the look-ahead distance at standstill

    def __post_init__(self) -> None:
        super().__post_init__()
        check_range(self, "lookahead_time", 0.0, None)
        check_range(self, "lookahead_min", 0.0, None, low_open=True)

    def pack(self, nominal: np.ndarray, dt: float, known: bool = False) -> np.ndarray:
        """The tracker's block of the gain vector."""
        block = np.zeros(T_OWN + 2)
        self.pack_speed(block, dt)
        block[PP_TIME], block[PP_MIN] = self.lookahead_time, self.lookahead_min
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
    """(u1 [rad/s], u2 [V], the wheels' target angle [rad]) of pure pursuit."""
    block = gains[G_TRACKER_PARAMS:]
    psi = state[dyn.PSI]
    c, s = math.cos(psi), math.sin(psi)
    lr = p[dyn.P_REAR_DIST]
    rx, ry = state[dyn.X] - lr * c, state[dyn.Y] - lr * s
    i = nearest(refs, memory, int(block[T_WINDOW]), rx, ry)
    distance = max(block[PP_MIN], block[PP_TIME] * abs(state[dyn.VX]))
    g = ahead(refs, i, rx, ry, distance)
    gx, gy = refs[g, 0] - rx, refs[g, 1] - ry
    reach = math.hypot(gx, gy)
    if reach < distance:  # the path ends nearer: aim along its last direction past the end
        end = heading(refs, g, psi)
        gx += (distance - reach) * math.cos(end)
        gy += (distance - reach) * math.sin(end)
        reach = math.hypot(gx, gy)
    target = 0.0
    if reach > 1e-6:
        alpha = wrap(math.atan2(gy, gx) - psi)
        target = math.atan(2.0 * p[dyn.P_WHEELBASE] * math.sin(alpha) / reach)
    delta = wheel_angle(state, p, gains)
    u1 = steer_to(target, delta, state[dyn.OMEGA], p, gains)
    return u1, keep_speed(state, ref, delta, p, gains), target
