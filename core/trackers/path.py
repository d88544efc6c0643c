"""The reference as a path: the geometric trackers' view of it (compiled).

A reference is sampled in time, ``(K+1, 6)`` rows of x, y, dx, dy, ddx, ddy; its positions are
the path. A geometric tracker finds the path's point nearest to its own reference point (the
rear axle, the front axle or the CG), searching forward from where it was last (so a path
that passes by itself again is never cut short), and reads the path's heading and curvature
there from the reference's velocity and acceleration.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .gains import M_NEAREST

SCAN = 500  # [samples] how far :func:`heading` looks for where a resting reference moves


@njit(cache=True, error_model="numpy")
def nearest(refs: np.ndarray, memory: np.ndarray, window: int, px: float, py: float) -> int:
    """The index of the path's point nearest to (px, py) among the ``window`` samples from
    the one last found (``memory[M_NEAREST]``, which it updates); the first of equals."""
    start = int(memory[M_NEAREST])
    stop = min(start + window + 1, refs.shape[0])
    best, best_d2 = start, math.inf
    for i in range(start, stop):
        d2 = (refs[i, 0] - px) ** 2 + (refs[i, 1] - py) ** 2
        if d2 < best_d2:
            best, best_d2 = i, d2
    memory[M_NEAREST] = best
    return best


@njit(cache=True, error_model="numpy")
def ahead(refs: np.ndarray, start: int, px: float, py: float, distance: float) -> int:
    """The first index from ``start`` whose point is at least ``distance`` [m] from
    (px, py): the look-ahead point (the path's last point if none is)."""
    d2 = distance * distance
    for i in range(start, refs.shape[0]):
        if (refs[i, 0] - px) ** 2 + (refs[i, 1] - py) ** 2 >= d2:
            return i
    return refs.shape[0] - 1


@njit(cache=True, error_model="numpy")
def heading(refs: np.ndarray, i: int, fallback: float) -> float:
    """[rad] the path's direction at index ``i``: of the reference's velocity there; where the
    reference rests, toward the next point it moves to, or after its last move the direction
    it last moved in (each looked for within ``SCAN`` samples); else ``fallback``."""
    if math.hypot(refs[i, 2], refs[i, 3]) > 1e-9:
        return math.atan2(refs[i, 3], refs[i, 2])
    for j in range(i + 1, min(i + SCAN, refs.shape[0])):
        dx, dy = refs[j, 0] - refs[i, 0], refs[j, 1] - refs[i, 1]
        if math.hypot(dx, dy) > 1e-6:
            return math.atan2(dy, dx)
    for j in range(i - 1, max(i - SCAN, -1), -1):
        if math.hypot(refs[j, 2], refs[j, 3]) > 1e-9:
            return math.atan2(refs[j, 3], refs[j, 2])
    return fallback


@njit(cache=True, error_model="numpy")
def curvature(refs: np.ndarray, i: int) -> float:
    """[1/m] the path's curvature at index ``i`` (positive: turning left), from the
    reference's velocity and acceleration: (x' y'' - y' x'') / |v|^3; 0 where it rests."""
    v = math.hypot(refs[i, 2], refs[i, 3])
    if v < 1e-3:
        return 0.0
    return (refs[i, 2] * refs[i, 5] - refs[i, 3] * refs[i, 4]) / (v * v * v)


@njit(cache=True, error_model="numpy")
def wrap(angle: float) -> float:
    """``angle`` [rad] into [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi
