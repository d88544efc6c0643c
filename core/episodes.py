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
from .contact import N_BUMPER, blocks_near, fan_of, footprint_clearance, ray_fan_blocks
from .evaluation import lower_to_walls
from .measurement import measure
from .trackers import command


@njit(cache=True, error_model="numpy", nogil=True)
def advance_batch(
    states: np.ndarray,
    actions: np.ndarray,
    params: np.ndarray,
    substeps: np.ndarray,
    dynamic: bool,
    n_delay: int,
    dt: float,
    hold: np.ndarray,
    out: np.ndarray,
) -> None:
    """``out[b]``: robot b's state after one period under ``actions[b]`` (u1 [rad/s], u2 [V],
    saturated by the plant), ``params`` one row per robot, ``substeps[b]`` its RK4 steps;
    where ``hold[b]`` (an episode just started) its state as it is."""
    for b in range(states.shape[0]):
        if hold[b]:
            out[b] = states[b]
        else:
            dyn.advance(states, actions, params, b, dynamic, n_delay, dt, int(substeps[b]), out)


@njit(cache=True, error_model="numpy", nogil=True)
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
    blocks: np.ndarray,
    spans: np.ndarray,
    bounds: np.ndarray,
    measured: np.ndarray,
    out: np.ndarray,
) -> None:
    """Each robot's observation into ``out[b]``: its measured physical state (``n_physical``
    values; the full measured state into ``measured[b]``), then for each ``preview`` offset
    [steps] the reference's position then (held after its end) relative to the measured CG
    in the measured body frame (forward, left) [m], then its bumper ranges [m].

    ``bumper``: (front, width, field of view, max range) of the bumper array
    (:func:`~ackermann.core.contact.bumper_ranges`), seen from the true pose, against the
    ``circles``, the polygon ``edges`` by their ``blocks`` and ``spans``
    (:func:`~ackermann.core.contact.edge_blocks`) and the arena walls ``bounds`` (NaN:
    none)."""
    last = refs.shape[0] - 1
    active = np.empty(blocks.shape[0], dtype=np.bool_)
    fan = fan_of(bumper[1], bumper[2])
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
        blocks_near(x, y, psi, bumper[0], reach, blocks, active)  # (the others cannot be hit)
        row = out[b, at : at + N_BUMPER]
        ray_fan_blocks(
            x, y, psi, bumper[0], fan, bumper[3], circles, edges, blocks, spans, active, bounds,
            row,
        )  # fmt: skip


@njit(cache=True, error_model="numpy", nogil=True)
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


@njit(cache=True, error_model="numpy", nogil=True)
def outcome_batch(
    states: np.ndarray,
    after: np.ndarray,
    steps: np.ndarray,
    refs: np.ndarray,
    footprint: np.ndarray,
    circles: np.ndarray,
    edges: np.ndarray,
    starts: np.ndarray,
    bounds: np.ndarray,
    settings: np.ndarray,
    hold: np.ndarray,
    rewards: np.ndarray,
    terminated: np.ndarray,
    truncated: np.ndarray,
) -> None:
    """Each robot's reward and flags for the period from ``states[b]`` (at step
    ``steps[b]``) to ``after[b]``: the error to the reference at the new step, the CG's
    displacement along the reference's direction, contact of the footprint (rear, front,
    half width) with the course (circles, polygon edges and starts, arena ``bounds``, NaN:
    none). ``settings``: the error, progress and collision weights, dt [s], the reference's
    arrival [s], the home tolerance [m], the speed [m/s] below which the robot is at rest,
    and 1 where reaching home ends the episode. Where ``hold[b]`` (an episode just started:
    it took no action) the reward is zero and neither flag is set."""
    n_steps = refs.shape[0] - 1
    w_error, w_progress, w_collision = settings[0], settings[1], settings[2]
    dt, arrival, tolerance, still = settings[3], settings[4], settings[5], settings[6]
    home_ends = settings[7] == 1.0
    poses = np.empty((states.shape[0], 3))
    for b in range(states.shape[0]):
        poses[b, 0], poses[b, 1], poses[b, 2] = after[b, dyn.X], after[b, dyn.Y], after[b, dyn.PSI]
    clearance = footprint_clearance(
        poses, footprint[0], footprint[1], footprint[2], circles, edges, starts
    )
    if not math.isnan(bounds[0]):
        lower_to_walls(poses, footprint[0], footprint[1], footprint[2], bounds, clearance)
    for b in range(states.shape[0]):
        if hold[b]:
            rewards[b], terminated[b], truncated[b] = 0.0, False, False
            continue
        k = min(steps[b], n_steps)
        speed = math.hypot(refs[k, 2], refs[k, 3])
        tx, ty = 0.0, 0.0
        if speed > 1e-9:
            tx, ty = refs[k, 2] / max(speed, 1e-12), refs[k, 3] / max(speed, 1e-12)
        progress = (after[b, dyn.X] - states[b, dyn.X]) * tx + (
            after[b, dyn.Y] - states[b, dyn.Y]
        ) * ty
        step = steps[b] + 1
        k = min(step, n_steps)
        error = math.hypot(after[b, dyn.X] - refs[k, 0], after[b, dyn.Y] - refs[k, 1])
        contact = clearance[b] < 0.0
        home = (
            step * dt >= arrival
            and math.hypot(after[b, dyn.X] - refs[n_steps, 0], after[b, dyn.Y] - refs[n_steps, 1])
            <= tolerance
            and abs(after[b, dyn.VX]) < still
        )
        hit = 1.0 if contact else 0.0
        rewards[b] = -w_error * error * dt + w_progress * progress - w_collision * hit
        terminated[b] = contact or (home and home_ends)
        truncated[b] = step >= n_steps and not terminated[b]


@njit(cache=True, error_model="numpy", nogil=True)
def step_chunk(
    i0: int,
    i1: int,
    states: np.ndarray,
    actions: np.ndarray,
    params: np.ndarray,
    substeps: np.ndarray,
    dynamic: bool,
    n_delay: int,
    dt: float,
    hold: np.ndarray,
    after: np.ndarray,
    steps: np.ndarray,
    ahead: np.ndarray,
    refs: np.ndarray,
    footprint: np.ndarray,
    circles: np.ndarray,
    edges: np.ndarray,
    starts: np.ndarray,
    bounds: np.ndarray,
    settings: np.ndarray,
    rewards: np.ndarray,
    terminated: np.ndarray,
    truncated: np.ndarray,
    noise: np.ndarray,
    preview: np.ndarray,
    n_physical: int,
    bumper: np.ndarray,
    blocks: np.ndarray,
    spans: np.ndarray,
    measured: np.ndarray,
    obs: np.ndarray,
    nominal: np.ndarray,
    gains: np.ndarray,
    memory: np.ndarray,
    intended: np.ndarray,
    tracked: np.ndarray,
) -> None:
    """Robots ``i0 .. i1`` through one agent step in one call: :func:`advance_batch` from
    ``states`` into ``after``, :func:`outcome_batch`, then :func:`observe_batch` and
    :func:`tracker_batch` of ``after`` at the steps ``ahead`` (the arguments are theirs)."""
    s = slice(i0, i1)
    advance_batch(
        states[s], actions[s], params[s], substeps[s], dynamic, n_delay, dt, hold[s], after[s]
    )
    outcome_batch(
        states[s], after[s], steps[s], refs, footprint, circles, edges, starts, bounds,
        settings, hold[s], rewards[s], terminated[s], truncated[s],
    )  # fmt: skip
    observe_batch(
        after[s], noise[s], ahead[s], refs, preview, n_physical, bumper, circles, edges, blocks,
        spans, bounds, measured[s], obs[s],
    )  # fmt: skip
    tracker_batch(measured[s], ahead[s], refs, nominal, gains, memory[s], intended[s], tracked[s])
