"""Compiled batch steps for an agent's loop: each robot at its own step of its own episode.

The closed loop (:mod:`ackermann.core.closed_loop`) runs every robot of a batch through the
same steps at once; an agent (a Gymnasium environment, ``ackermann.env``) steps robots whose
episodes started at different times. These kernels take each robot's step ``k[b]`` and do, for
every robot in one call (no Python per robot):

- :func:`advance_batch`: one control period of the plant under the agent's commands;
- :func:`observe_batch`: what the robot senses: its measured state (the noise of its stream
  at its own step), a preview of its reference in its own frame, its 16 bumper ranges;
- :func:`tracker_batch`: the commands the configured tracker would send now (the agent's
  baseline; the same commands as the closed loop without compensation, predictor or
  estimator).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import dynamics as dyn
from .contact import N_BUMPER, edges_near, ray_fan
from .measurement import measure
from .trackers import command


@njit(cache=True, error_model="numpy")
def advance_batch(
    states: np.ndarray,
    actions: np.ndarray,
    params: np.ndarray,
    substeps: np.ndarray,
    dynamic: bool,
    n_delay: int,
    dt: float,
    out: np.ndarray,
) -> None:
    """``out[b]``: robot b's state after one period under ``actions[b]`` (u1 [rad/s], u2 [V],
    saturated by the plant), ``params`` one row per robot, ``substeps[b]`` its RK4 steps."""
    for b in range(states.shape[0]):
        dyn.advance(states, actions, params, b, dynamic, n_delay, dt, int(substeps[b]), out)


@njit(cache=True, error_model="numpy")
def observe_batch(
    states: np.ndarray,
    noise: np.ndarray,
    steps: np.ndarray,
    refs: np.ndarray,
    preview: np.ndarray,
    n_physical: int,
    bumper: np.ndarray,
    circles: np.ndarray,
    edges: np.ndarray,
    measured: np.ndarray,
    out: np.ndarray,
) -> None:
    """Each robot's observation into ``out[b]``: its measured physical state (``n_physical``
    values; the full measured state into ``measured[b]``), then for each ``preview`` offset
    [steps] the reference's position then (held after its end) relative to the measured CG
    in the measured body frame (forward, left) [m], then its bumper ranges [m].

    ``bumper``: (front, width, field of view, max range) of the bumper array
    (:func:`~ackermann.core.contact.bumper_ranges`), seen from the true pose."""
    last = refs.shape[0] - 1
    near = np.empty(edges.shape[0], dtype=np.bool_)
    reach = 0.5 * bumper[1] + bumper[3]  # no ray reaches farther from the bumper's centre
    for b in range(states.shape[0]):
        k = int(steps[b])
        measure(states[b], noise[b], k, measured[b])
        for i in range(n_physical):
            out[b, i] = measured[b, i]
        x, y, psi = measured[b, dyn.X], measured[b, dyn.Y], measured[b, dyn.PSI]
        c, s = math.cos(psi), math.sin(psi)
        at = n_physical
        for j in range(preview.shape[0]):
            r = min(k + int(preview[j]), last)
            dx, dy = refs[r, 0] - x, refs[r, 1] - y
            out[b, at] = c * dx + s * dy
            out[b, at + 1] = -s * dx + c * dy
            at += 2
        x, y, psi = states[b, dyn.X], states[b, dyn.Y], states[b, dyn.PSI]
        edges_near(x, y, psi, bumper[0], reach, edges, near)  # (the others cannot be hit)
        row = out[b, at : at + N_BUMPER]
        ray_fan(x, y, psi, bumper[0], bumper[1], bumper[2], bumper[3], circles, edges, near, row)


@njit(cache=True, error_model="numpy")
def tracker_batch(
    measured: np.ndarray,
    steps: np.ndarray,
    refs: np.ndarray,
    nominal: np.ndarray,
    gains: np.ndarray,
    memory: np.ndarray,
    intended: np.ndarray,
    out: np.ndarray,
) -> None:
    """``out[b]``: the configured tracker's commands for robot b at its step from its measured
    state (clipped as the closed loop clips them), its tracker ``memory[b]`` and flatness
    target ``intended[b]`` updated: call it once per step, as the loop does."""
    last = refs.shape[0] - 1
    for b in range(measured.shape[0]):
        k = int(steps[b])
        u1, u2, d = command(
            measured[b], refs[min(k, last)], refs, nominal, gains, memory[b], intended[b], k
        )
        limit = nominal[dyn.P_MAX_STEER_CMD]
        out[b, dyn.STEER_CMD] = min(max(u1, -limit), limit)
        out[b, dyn.DRIVE_CMD] = min(max(u2, 0.0), nominal[dyn.P_MAX_VOLTAGE])
        intended[b] = d
