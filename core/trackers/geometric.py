"""What the path trackers (pure pursuit, Stanley, LQR) share: speed-keeping and its keys.

A path tracker steers by the path's geometry; its speed keeps the reference's schedule: the
reference's speed and tangential acceleration, with the along-track error to the reference
point of now closing the gap (:func:`~ackermann.core.trackers.actuation.speed_rate`), through
the same drive model and adhesion bound as the flatness law. The first slots of such a
tracker's block are this speed-keeping's (``T_*``); its own follow from ``T_OWN``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ackermann.core import dynamics as dyn
from ackermann.core.params import check_range

from .actuation import drive_voltage, sideslip, speed_rate
from .gains import G_SLIP, G_TRACKER_PARAMS

# slots of a path tracker's block: the speed loop's gain [1/s], the along-track gain [1/s],
# the nearest-point search's window [samples]; the tracker's own from T_OWN
T_K_SPEED, T_K_ALONG, T_WINDOW = range(3)
T_OWN = 3


@dataclass(frozen=True)
class SpeedKeeping:
    """The speed-keeping keys every path tracker has (``controller.params.*``)."""

    k_speed: float = 3.0  # [1/s] speed loop: the speed error's acceleration
    k_along: float = 1.5  # [1/s] along-track error -> speed (keeps the reference's schedule)
    search_time: float = 2.0  # [s] the nearest-point search's window ahead of the last one

    def __post_init__(self) -> None:
        check_range(self, "k_speed", 0.0, None, low_open=True)
        check_range(self, "search_time", 0.0, 600.0, low_open=True)
        check_range(self, "k_along", 0.0, None)

    def pack_speed(self, block: np.ndarray, dt: float) -> None:
        """The speed-keeping's slots of ``block``."""
        block[T_K_SPEED] = self.k_speed
        block[T_K_ALONG] = self.k_along
        block[T_WINDOW] = max(1, round(self.search_time / dt))


@njit(cache=True, error_model="numpy")
def keep_speed(
    state: np.ndarray, ref: np.ndarray, delta: float, p: np.ndarray, gains: np.ndarray
) -> float:
    """The drive voltage u2 [V] of a path tracker at the wheels' angle ``delta``
    (:func:`~ackermann.core.trackers.actuation.wheel_angle`) toward the reference ``ref`` of
    now (x, y, dx, dy, ddx, ddy)."""
    block = gains[G_TRACKER_PARAMS:]
    vx = state[dyn.VX]
    slip = gains[G_SLIP] > 0.0
    beta, tan_e, _ = sideslip(vx, delta, p, slip)
    cb = math.cos(beta)
    speed = vx / cb
    turning = vx * vx * abs(tan_e) / p[dyn.P_WHEELBASE]
    a = speed_rate(state, ref, speed, turning, p, gains, block[T_K_SPEED], block[T_K_ALONG])
    distance = math.hypot(ref[0] - state[dyn.X], ref[1] - state[dyn.Y])
    return drive_voltage(
        a * cb, state, delta, math.tan(delta), beta, slip, distance, turning, p, gains
    )
