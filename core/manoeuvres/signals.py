"""What a manoeuvre measures, per direction: the run's signals in the start frame, and the
right-hand run mirrored onto the left (so that a symmetric robot gives the same numbers).

Every manoeuvre runs twice, first to the left (u1 > 0, delta > 0, the paper's left branch)
and then mirrored to the right. :func:`signals_of` reads one run; :meth:`Signals.mirrored`
flips the signs of everything that changes sign under the mirror y -> -y (lateral position,
heading, steering, yaw rate, lateral acceleration, the steering command), so a right-hand
run's metrics are computed exactly as the left's, and a symmetric robot's agree to rounding.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ackermann.core import dynamics as dyn
from ackermann.core.rollout import Trajectory

DIRECTIONS = ("left", "right")
# the fields that change sign under the mirror y -> -y
MIRRORED = ("y", "psi", "delta", "omega_delta", "yaw_rate", "a_lat", "u1", "y_ref")


@dataclass(frozen=True)
class Signals:
    """One run of a manoeuvre over its K+1 sample times, in the start frame (the start pose
    at the origin, heading along +x). Units SI: m, rad, m/s, rad/s, m/s^2, V.

    ``u1``, ``u2`` hold the command from each sample to the next (NaN at the last sample);
    ``x_ref``, ``y_ref`` and ``error`` (the CG's distance to the reference point at the same
    time) are NaN for an open-loop manoeuvre.
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    psi: np.ndarray
    v_x: np.ndarray
    delta: np.ndarray
    omega_delta: np.ndarray
    yaw_rate: np.ndarray
    a_lat: np.ndarray
    u1: np.ndarray
    u2: np.ndarray
    x_ref: np.ndarray
    y_ref: np.ndarray
    error: np.ndarray

    def mirrored(self) -> Signals:
        """The same run seen in the mirror y -> -y (a right-hand run read as a left one)."""
        return dataclasses.replace(self, **{name: -getattr(self, name) for name in MIRRORED})

    def at(self, time: float) -> int:
        """Index of the first sample at or after ``time`` [s] (to rounding; clipped to the
        run)."""
        return int(
            np.clip(np.searchsorted(self.t, time - 1e-9 * max(1.0, abs(time))), 0, len(self.t) - 1)
        )


def lateral_acceleration(
    t: np.ndarray, x: np.ndarray, y: np.ndarray, psi: np.ndarray
) -> np.ndarray:
    """``(K+1,)`` the CG's body-lateral acceleration [m/s^2] from the second differences of
    its path (numpy's gradient twice, second-order at the ends too, rotated into the body)."""
    if len(t) < 3:
        return np.zeros(len(t))
    ax = np.gradient(np.gradient(x, t, edge_order=2), t, edge_order=2)
    ay = np.gradient(np.gradient(y, t, edge_order=2), t, edge_order=2)
    return -np.sin(psi) * ax + np.cos(psi) * ay


def signals_of(run: Trajectory, b: int, error: np.ndarray | None = None) -> Signals:
    """Robot ``b`` of ``run`` in its start frame (its first pose at the origin, heading +x).

    The yaw rate is the slip plant's own state; on the no-slip plant, where the yaw rate is
    v_x tan(delta_w) / l and not a state, the heading's central differences (exact to O(dt^2)
    for the smooth heading of a manoeuvre)."""
    names = run.state_names
    states = run.states[:, b]
    x0, y0, psi0 = states[0, dyn.X], states[0, dyn.Y], states[0, dyn.PSI]
    c, s = math.cos(psi0), math.sin(psi0)
    dx, dy = states[:, dyn.X] - x0, states[:, dyn.Y] - y0
    x, y = c * dx + s * dy, -s * dx + c * dy
    psi = np.unwrap(states[:, dyn.PSI]) - psi0
    if "yaw_rate" in names:
        yaw_rate = states[:, names.index("yaw_rate")].copy()
    else:
        yaw_rate = np.gradient(psi, run.t, edge_order=2) if len(run.t) > 2 else np.zeros(len(run.t))
    n = len(run.t)
    u = np.full((n, 2), np.nan)
    u[: len(run.commands)] = run.commands[:, b]
    nan = np.full(n, np.nan)
    x_ref, y_ref = nan, nan
    if run.references is not None:
        rx, ry = run.references[:, b, 0] - x0, run.references[:, b, 1] - y0
        x_ref, y_ref = c * rx + s * ry, -s * rx + c * ry
    return Signals(
        t=run.t,
        x=x,
        y=y,
        psi=psi,
        v_x=states[:, dyn.VX].copy(),
        delta=states[:, dyn.DELTA].copy(),
        omega_delta=states[:, dyn.OMEGA].copy(),
        yaw_rate=yaw_rate,
        a_lat=lateral_acceleration(run.t, x, y, psi),
        u1=u[:, dyn.STEER_CMD].copy(),
        u2=u[:, dyn.DRIVE_CMD].copy(),
        x_ref=x_ref,
        y_ref=y_ref,
        error=nan if error is None else np.asarray(error, dtype=float),
    )


def asymmetry_index(left: float, right: float) -> float:
    """(left - right) / mean(|left|, |right|) [-]: 0 for a mirror-symmetric result, +-2 where
    one side is zero; 0 where both are; NaN where either is not finite."""
    if not (math.isfinite(left) and math.isfinite(right)):
        return math.nan
    scale = 0.5 * (abs(left) + abs(right))
    return 0.0 if scale == 0.0 else (left - right) / scale


def crossing_time(t: np.ndarray, values: np.ndarray, level: float, start: int = 0) -> float:
    """The first time [s] at or after sample ``start`` that ``values`` reaches ``level`` from
    below, linearly interpolated between samples; NaN if it never does."""
    above = np.flatnonzero(values[start:] >= level)
    if not above.size:
        return math.nan
    k = start + int(above[0])
    if k == start or values[k] == values[k - 1]:
        return float(t[k])
    w = (level - values[k - 1]) / (values[k] - values[k - 1])
    return float(t[k - 1] + w * (t[k] - t[k - 1]))


def mirrored_commands(angle: np.ndarray, dt: float, drive_voltage: float) -> np.ndarray:
    """``(K, 2, 2)`` open-loop commands from a nominal steering angle [rad] at the K+1 sample
    times: row 0 steers by it (to the left first), row 1 by its mirror image; each period's
    u1 is the angle's change over it divided by ``dt`` (so the nominal servo's angle meets
    it at every sample), u2 the held ``drive_voltage`` [V]."""
    rate = np.diff(angle) / dt
    out = np.zeros((len(rate), 2, 2))
    out[:, 0, dyn.STEER_CMD], out[:, 1, dyn.STEER_CMD] = rate, -rate
    out[:, :, dyn.DRIVE_CMD] = drive_voltage
    return out
